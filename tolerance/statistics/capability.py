"""Capability against the one-sided limit: nonconforming ppm, Ppu by two methods (methods §7.6).

The qualification limit is an upper specification limit on max(Δ), USL = threshold:

* nonconforming ppm = 10⁶ · (1 − qualified rate), its interval from the qualified rate's
  Wilson interval;
* Ppu, normal method = (USL − mean) / (3·SD);
* Ppu, percentile method (ISO 22514-4 style, for a distribution that is not normal) =
  (USL − median) / (p99.865 − median), the percentiles by numpy's linear interpolation;
  ``None`` when p99.865 equals the median;
* the upper limit U of the interval, when it is a percentile, with a distribution-free
  interval from the order statistics (``scipy.stats.quantile_test``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .estimators import quantile_ranks

__all__ = ["Capability", "capability", "capability_of", "quantile_interval", "quantile_interval_ranks", "P_UPPER"]

#: The percentile that stands for "3σ above the median" in the percentile method.
P_UPPER = 99.865


@dataclass(frozen=True)
class Capability:
    """Capability of max(Δ) against USL (mm)."""

    usl: float
    nonconforming_ppm: float
    nonconforming_ppm_ci: tuple[float, float]
    ppu_normal: float | None
    ppu_percentile: float | None
    p50: float
    p99_865: float

    def to_dict(self) -> dict:
        d = asdict(self)
        d["nonconforming_ppm_ci"] = list(self.nonconforming_ppm_ci)
        return d


def quantile_interval(x, p: float, confidence: float) -> tuple[float | None, float | None]:
    """Distribution-free interval of the ``p``-quantile of sample ``x`` (order statistics;
    the interval of ``scipy.stats.quantile_test``, :func:`~tolerance.statistics.estimators.quantile_ranks`).

    An end is None when the sample is too small to bound the quantile on that side at
    this confidence (e.g. no upper bound of the 97.5th percentile at 95 % below 146
    values): the sample's extreme is not a bound with that coverage.
    """
    x = np.asarray(x, dtype=float)
    low, high = quantile_ranks(x.size, p, confidence)
    ranks = [r for r in (low, high) if r is not None]
    part = np.partition(x, ranks) if ranks else x  # two order statistics, not a full sort
    return (float(part[low]) if low is not None else None), (float(part[high]) if high is not None else None)


def quantile_interval_ranks(n: int, p: float, confidence: float) -> tuple[int, int]:
    """0-based ranks of the order statistics that bound :func:`quantile_interval` in a sample of
    ``n`` (as ``scipy.stats.quantile_test(...).confidence_interval`` picks them); ``-1`` or ``n``
    where that end is open (too few values to bound the quantile on that side)."""
    low, high = quantile_ranks(n, p, confidence)
    return (-1 if low is None else low), (n if high is None else high)


def capability(x, usl: float, *, mean: float, sd: float, qualified: int, rate_ci: tuple[float, float]) -> Capability:
    """Capability of the max(Δ) sample ``x`` against ``usl``, with its mean and SD, the
    number of ``qualified`` rotors and the qualified rate's interval, as already computed."""
    x = np.asarray(x, dtype=float)
    p50, p_hi = (float(v) for v in np.percentile(x, [50.0, P_UPPER]))
    return capability_of(x.size, usl, p50=p50, p_hi=p_hi, mean=mean, sd=sd, qualified=qualified, rate_ci=rate_ci)


def capability_of(n: int, usl: float, *, p50: float, p_hi: float, mean: float, sd: float, qualified: int,
                  rate_ci: tuple[float, float]) -> Capability:
    """:func:`capability` of a sample of ``n`` given by its median ``p50``, its p99.865 ``p_hi``, its
    mean and SD (as the streaming statistics have them)."""
    lo, hi = rate_ci
    return Capability(
        usl=float(usl),
        nonconforming_ppm=1e6 * (n - qualified) / n,
        # a Wilson bound of 1 (no nonconforming rotor) is 1 only up to rounding: its ppm is 0, not 1e-10
        nonconforming_ppm_ci=tuple(0.0 if abs(1.0 - v) < 1e-12 else 1e6 * (1.0 - v) for v in (hi, lo)),
        ppu_normal=(usl - mean) / (3.0 * sd) if sd > 0 else None,
        ppu_percentile=(usl - p50) / (p_hi - p50) if p_hi > p50 else None,
        p50=p50,
        p99_865=p_hi,
    )
