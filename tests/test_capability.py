"""Capability against the one-sided limit: ppm with its Wilson interval, Ppu by the normal and
the percentile method against closed forms, and the distribution-free interval of U."""

import numpy as np
import pytest
from scipy import stats
from statsmodels.stats.proportion import proportion_confint

from tolerance.statistics.capability import capability, quantile_interval
from tolerance.statistics.indexes import mode_statistics


def _modes(x, threshold):
    return mode_statistics({"m": {"max_gap": x, "std_gap": x / 3}}, threshold=threshold, reference=None)["m"]


def test_normal_sample_both_methods_agree_with_the_closed_form():
    rng = np.random.default_rng(1)
    mu, sigma, usl, n = 0.03, 0.01, 0.07, 400_000
    c = _modes(rng.normal(mu, sigma, n), usl).capability
    exact = (usl - mu) / (3 * sigma)  # 1.333
    # SE of (USL − x̄)/(3s) is about Ppu·sqrt(1/(2n)) plus the mean's term: < 0.003 here; the
    # percentile method's p99.865 has a larger SE (a tail quantile): about 1 %
    assert c.ppu_normal == pytest.approx(exact, abs=0.004)
    assert c.ppu_percentile == pytest.approx(exact, rel=0.02)


def test_skewed_sample_percentile_method_against_the_lognormal():
    rng = np.random.default_rng(2)
    dist = stats.lognorm(s=0.5, scale=0.025)
    usl, n = 0.08, 400_000
    c = _modes(dist.rvs(n, random_state=rng), usl).capability
    med, hi = dist.ppf(0.5), dist.ppf(0.99865)
    assert c.ppu_percentile == pytest.approx((usl - med) / (hi - med), rel=0.02)
    assert c.ppu_normal > c.ppu_percentile  # the normal method is optimistic for a right-skewed gap


def test_ppm_and_its_interval_are_the_qualified_rate_s():
    x = np.r_[np.full(9_990, 0.01), np.full(10, 0.2)]
    st = _modes(x, 0.08)
    c = st.capability
    assert c.nonconforming_ppm == 1000.0
    lo, hi = proportion_confint(9_990, 10_000, alpha=0.05, method="wilson")
    assert c.nonconforming_ppm_ci == pytest.approx((1e6 * (1 - hi), 1e6 * (1 - lo)))
    assert st.capability.to_dict()["nonconforming_ppm_ci"][0] < 1000 < st.capability.to_dict()["nonconforming_ppm_ci"][1]


def test_quantile_interval_covers_the_true_quantile():
    """Coverage of the order-statistic interval of the 97.5th percentile, 400 samples of 400
    exponentials: at least 95 % less 3 binomial SEs (3·sqrt(0.95·0.05/400) ≈ 3.3 points)."""
    rng = np.random.default_rng(3)
    q = stats.expon.ppf(0.975)
    hits = 0
    for _ in range(400):
        lo, hi = quantile_interval(rng.exponential(size=400), 0.975, 0.95)
        hits += lo <= q <= hi
    assert hits / 400 >= 0.95 - 0.033


def test_degenerate_samples_give_none_not_infinity():
    c = capability(np.full(100, 0.01), 0.08, mean=0.01, sd=0.0, qualified=100, rate_ci=(0.96, 1.0))
    assert c.ppu_normal is None and c.ppu_percentile is None and c.nonconforming_ppm == 0.0


def test_intervals_print_with_the_fewest_digits_that_keep_them_apart():
    from tolerance.summaries.accuracy import fmt_interval

    assert fmt_interval(99.8, 99.75, 99.84) == "99.80 (99.75–99.84)"  # 1 decimal would collapse it
    assert fmt_interval(56.2, 55.5, 56.9) == "56.2 (55.5–56.9)"
    # all qualified: the upper Wilson bound is 100 up to rounding, and must not force 4 decimals
    assert fmt_interval(100.0, 72.2467, 100.0 - 1e-12) == "100.0 (72.2–100.0)"
    assert fmt_interval(0.0, 1e-13, 27.75) == "0.0 (0.0–27.8)"


def test_too_few_values_leave_the_quantile_interval_open_not_at_the_extreme():
    """Below 146 values no order statistic bounds the 97.5th percentile from above at 95 %
    (0.975^n > 0.025): scipy's interval is open there, and so is ours."""
    import math

    from scipy import stats

    from tolerance.statistics.capability import quantile_interval

    need = math.ceil(math.log(0.025) / math.log(0.975))
    rng = np.random.default_rng(2)
    for n in (10, need - 1, need, 400):
        x = rng.lognormal(-3, 0.4, n)
        lo, hi = quantile_interval(x, 0.975, 0.95)
        ci = stats.quantile_test(x, q=float(np.quantile(x, 0.975)), p=0.975).confidence_interval(0.95)
        assert (hi is None) == (not np.isfinite(ci.high)) == (n < need)
        assert hi is None or hi == ci.high
        assert lo == ci.low
