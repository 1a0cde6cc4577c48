"""The estimators of the project, without importing scipy.stats or statsmodels (methods §7).

Importing ``scipy.stats`` takes about 0.45 s and ``statsmodels`` (with pandas) about
0.25 s, most of a short run's wall time. The few functions a run uses are therefore
computed here from numpy and ``scipy.special`` alone, each **equal bit for bit** to
the library function it stands for (tests compare them on many inputs):

* :func:`t_quantile`, :func:`normal_quantile` — ``scipy.stats.t.ppf`` / ``norm.ppf``
  (the same special functions they call);
* :func:`wilson_interval` — ``statsmodels ... proportion_confint(method="wilson")``: the one
  Wilson score interval, of a run's qualified rate, an adaptive run's stopping rule, an
  allocation's verification and a diff's paired rates;
* :func:`quantile_ranks` — the order statistics of ``scipy.stats.quantile_test(...)
  .confidence_interval()``, the distribution-free interval of a quantile;
* :func:`moment_shape` — ``scipy.stats.skew`` and ``kurtosis`` (``bias=True``).

:func:`required_rate` inverts the Wilson lower end (the allocation's margin, methods §10.1).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..errors import UnconfirmableRateError

__all__ = ["t_quantile", "normal_quantile", "wilson_interval", "required_rate", "quantile_ranks", "moment_shape"]


def t_quantile(p: float, df: float) -> float:
    """The ``p``-quantile of Student's t with ``df`` degrees of freedom."""
    from scipy.special import stdtrit

    return float(stdtrit(df, p))


def normal_quantile(p: float) -> float:
    """The ``p``-quantile of the standard normal distribution."""
    from scipy.special import ndtri

    return float(ndtri(p))


def wilson_interval(count: int, n: int, confidence: float) -> tuple[float, float]:
    """Wilson's score interval of a binomial proportion ``count / n`` (two-sided), clipped to [0, 1]."""
    from scipy.special import ndtri

    q = count / n
    crit = -ndtri(0.5 * (1.0 - confidence))  # norm.isf(α/2), as statsmodels has it
    crit2 = crit**2
    denom = 1 + crit2 / n
    center = (q + crit2 / (2 * n)) / denom
    dist = crit * np.sqrt(q * (1.0 - q) / n + crit2 / (4.0 * n**2))
    dist /= denom
    return float(np.clip(center - dist, 0, 1)), float(np.clip(center + dist, 0, 1))


def required_rate(rate: float, n: int, confidence: float) -> float:
    """The smallest observed rate at ``n`` samples whose Wilson lower end (two-sided, at
    ``confidence``) reaches ``rate``; :class:`~tolerance.errors.AllocationError` if none does.

    The root is found on the lower end in its closed form ``(c − z·√(p(1−p)/n + z²/4n²))/d``,
    ``z = Φ⁻¹(½ + confidence/2)``: the arithmetic of :func:`wilson_interval` (``c/d − …/d``,
    ``z = −Φ⁻¹((1 − confidence)/2)``) rounds differently in the last bit for about a quarter of the
    inputs, which would move the root by up to ~6e-15 relative and with it the allocations built
    on it, so the margin keeps the form it was defined with.
    """
    from scipy.optimize import brentq
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2))

    def lower_end(p: float) -> float:
        d = 1 + z * z / n
        c = p + z * z / (2 * n)
        return (c - z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))) / d

    if lower_end(1.0) - rate < 0:
        raise UnconfirmableRateError(f"{n:,} samples cannot confirm a rate of {rate:g} at {confidence:g} confidence "
                              f"(even with every sample inside); use more samples")
    return float(brentq(lambda p: lower_end(p) - rate, rate, 1.0, xtol=1e-14))


def _bracket(n: int, p: float) -> tuple[int, int]:
    """A range of k around the binomial's mean, ±12 SD (+2), that bisection starts from; the
    callers check that it holds the answer and fall back to [-1, n] if not."""
    mean, sd = n * p, math.sqrt(n * p * (1.0 - p))
    return max(-1, int(mean - 12 * sd) - 2), min(n, int(mean + 12 * sd) + 2)


def _binom_ppf(q: float, n: int, p: float) -> int:
    """Smallest k with P(K ≤ k) ≥ q for K ~ Binomial(n, p) (bisection on the exact CDF)."""
    from scipy.special import bdtr

    def cdf(k):
        return 0.0 if k < 0 else 1.0 if k >= n else bdtr(k, n, p)

    lo, hi = _bracket(n, p)
    if not (cdf(lo) < q <= cdf(hi)):
        lo, hi = -1, n  # P(K ≤ -1) = 0 < q ≤ P(K ≤ n) = 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if cdf(mid) >= q:
            hi = mid
        else:
            lo = mid
    return hi


def _binom_isf(q: float, n: int, p: float) -> int:
    """Smallest k with P(K > k) ≤ q for K ~ Binomial(n, p)."""
    from scipy.special import bdtrc

    def sf(k):
        return 1.0 if k < 0 else 0.0 if k >= n else bdtrc(k, n, p)

    lo, hi = _bracket(n, p)
    if not (sf(lo) > q >= sf(hi)):
        lo, hi = -1, n  # P(K > n) = 0 ≤ q
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if sf(mid) <= q:
            hi = mid
        else:
            lo = mid
    return hi


@functools.lru_cache(maxsize=256)
def quantile_ranks(n: int, p: float, confidence: float) -> tuple[int | None, int | None]:
    """0-based ranks of the order statistics that bound the distribution-free two-sided
    interval of the ``p``-quantile of ``n`` values (None where the interval is open)."""
    alpha = (1.0 - confidence) / 2
    low, high = _binom_ppf(alpha, n, p) - 1, _binom_isf(alpha, n, p)
    return (low if low >= 0 else None), (high if high < n else None)


def moment_shape(x: np.ndarray) -> tuple[float, float]:
    """Skewness and excess kurtosis from the central moments (the biased estimators)."""
    x = np.asarray(x, dtype=float)
    d = x - x.mean()
    d2 = d**2
    m2, m3, m4 = d2.mean(), (d2 * d).mean(), (d2**2).mean()
    return float(m3 / m2**1.5), float(m4 / m2**2 - 3.0)
