"""The run's estimators without scipy.stats / statsmodels equal the library functions bit for bit."""

import numpy as np
import pytest
import statsmodels
from scipy import stats
from statsmodels.stats.proportion import proportion_confint

from tolerance.statistics.estimators import (
    moment_shape,
    normal_quantile,
    quantile_ranks,
    t_quantile,
    wilson_interval,
)


@pytest.mark.parametrize("conf", [0.9, 0.95, 0.99, 0.9973])
def test_quantiles_and_wilson_are_the_libraries(conf):
    for df in (1, 4, 49, 999, 99_999, 10_000_000):
        assert t_quantile(0.5 + conf / 2, df) == float(stats.t.ppf(0.5 + conf / 2, df))
    assert normal_quantile(0.5 + conf / 2) == float(stats.norm.ppf(0.5 + conf / 2))
    for n in (1, 10, 50, 2000, 100_000, 10**8):
        for k in {0, 1, n // 3, n - 1, n}:
            lo, hi = proportion_confint(k, n, alpha=1 - conf, method="wilson")
            # statsmodels' numbers, so within a tolerance: before 0.15 it gave the lower end at k = 0 as
            # -3.5e-18 (its formula's rounding) where the interval starts at 0
            assert wilson_interval(k, n, conf) == pytest.approx((float(lo), float(hi)), rel=1e-12, abs=1e-15)


@pytest.mark.skipif(tuple(int(v) for v in statsmodels.__version__.split(".")[:2]) < (0, 15),
                    reason="statsmodels before 0.15 rounds the lower end at k = 0 below 0")
def test_the_one_wilson_interval_is_statsmodels_bit_for_bit():
    """The allocation's verification and the diff's paired rates called statsmodels before they
    called this function: on many counts, sizes and levels it gives the same bits, so none of
    their numbers moved."""
    rng = np.random.default_rng(21)
    confs = [0.5, 0.6827, 0.9, 0.95, 0.99, 0.997, 0.9973, 0.999, *rng.uniform(0.01, 0.999, 20)]
    for conf in confs:
        for n in (1, 2, 3, 7, 100, 4096, 20_000, 200_000, 10**6, *rng.integers(1, 10**7, 20)):
            n = int(n)
            for k in {0, 1, n - 1, n, *(int(v) for v in rng.integers(0, n + 1, 10))}:
                lo, hi = proportion_confint(k, n, alpha=1 - conf, method="wilson")
                assert wilson_interval(k, n, float(conf)) == (float(lo), float(hi)), (k, n, conf)


def test_quantile_interval_ranks_are_scipys_order_statistics():
    rng = np.random.default_rng(3)
    for n in (5, 40, 333, 5000, 100_000):
        x = np.arange(n, dtype=float)  # value = rank, so the interval ends read as ranks
        rng.shuffle(x)
        for p in (0.025, 0.5, 0.975, 0.99865):
            for conf in (0.9, 0.95):
                ci = stats.quantile_test(x, q=float(np.quantile(x, p)), p=p).confidence_interval(conf)
                want = tuple(None if not np.isfinite(v) else int(v) for v in (ci.low, ci.high))
                assert quantile_ranks(n, p, conf) == want, (n, p, conf)


def test_moment_shape_is_scipys_biased_skewness_and_kurtosis():
    rng = np.random.default_rng(8)
    for x in (rng.lognormal(-3, 0.4, 100_000), rng.normal(0.05, 0.01, 777), rng.gamma(2.0, 0.01, 4096)):
        assert moment_shape(x) == (float(stats.skew(x)), float(stats.kurtosis(x, fisher=True)))


def test_a_run_imports_neither_scipy_stats_nor_statsmodels_nor_pandas(tmp_path):
    """They cost about 0.9 s of a 10^5-rotor run's 1.2 s; a test keeps them out of the run path."""
    import subprocess
    import sys

    from .conftest import STUDY_FILE

    code = ("import sys; from tolerance.cli import main; "
            f"rc = main(['run', {str(STUDY_FILE)!r}, '-o', {str(tmp_path / 'r')!r}, '--samples', '3000', "
            "'--no-report', '-q']); "
            "print(rc, sorted(m for m in ('scipy.stats', 'statsmodels', 'pandas') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "0 []", out
    assert (tmp_path / "r" / "samples.parquet").is_file()
