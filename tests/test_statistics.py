"""Statistics against scipy.stats / statsmodels and hand formulas."""

import numpy as np
import pytest
from scipy import stats
from statsmodels.stats.proportion import proportion_confint

from tolerance.statistics.indexes import decline_pct, describe, mode_statistics


@pytest.fixture
def sample():
    return np.random.default_rng(42).gamma(4.0, 0.01, 5000)


def test_describe_matches_scipy(sample):
    s = describe(sample)
    assert s.n == 5000
    assert s.mean == pytest.approx(np.mean(sample), rel=1e-14)
    assert s.std == pytest.approx(np.std(sample, ddof=1), rel=1e-14)
    assert s.skewness == pytest.approx(stats.skew(sample), rel=1e-12)
    assert s.excess_kurtosis == pytest.approx(stats.kurtosis(sample), rel=1e-12)
    ci = stats.t.interval(0.95, len(sample) - 1, loc=np.mean(sample), scale=stats.sem(sample))
    np.testing.assert_allclose(s.mean_ci, ci, rtol=1e-12)
    np.testing.assert_allclose([s.p2_5, s.p50, s.p97_5], np.percentile(sample, [2.5, 50, 97.5]))
    assert s.upper == s.p97_5


def test_normal_upper_limit(sample):
    s = describe(sample, upper_limit="normal")
    assert s.upper == pytest.approx(np.mean(sample) + 1.959963985 * np.std(sample, ddof=1), rel=1e-9)
    with pytest.raises(ValueError, match="upper"):
        describe(sample, upper_limit="p95")


def test_gamma_shape_is_recovered():
    """Skewness 2/√k and excess kurtosis 6/k of a gamma(k) sample, within MC error."""
    x = np.random.default_rng(1).gamma(4.0, 1.0, 400_000)
    s = describe(x)
    assert s.skewness == pytest.approx(1.0, abs=0.03)
    assert s.excess_kurtosis == pytest.approx(1.5, abs=0.15)


def test_mode_statistics_wilson_and_declines():
    rng = np.random.default_rng(2)
    a = rng.normal(0.078, 0.014, 20_000)
    b = 0.4 * a
    samples = {"none": {"max_gap": a, "std_gap": a / 3.1}, "I": {"max_gap": b, "std_gap": b / 3.1}}
    st = mode_statistics(samples, threshold=0.08)
    k = int(np.sum(a <= 0.08))
    assert st["none"].qualified_count == k
    assert st["none"].qualified_rate == k / 20_000
    np.testing.assert_allclose(st["none"].qualified_rate_ci, proportion_confint(k, 20_000, 0.05, "wilson"))
    # Wilson by hand
    n, p, z = 20_000, k / 20_000, stats.norm.ppf(0.975)
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    np.testing.assert_allclose(st["none"].qualified_rate_ci, (centre - half, centre + half), rtol=1e-12)
    assert st["none"].max_gap.decline_mean_pct is None
    assert st["I"].max_gap.decline_mean_pct == pytest.approx(60.0, abs=1e-9)
    assert st["I"].max_gap.decline_upper_pct == pytest.approx(60.0, abs=1e-9)
    assert st["I"].std_gap.decline_mean_pct == pytest.approx(60.0, abs=1e-9)
    assert decline_pct(0.078, 0.031) == pytest.approx(60.256, abs=1e-3)
