"""Statistics of a run from its merged block summaries and a second pass (methods §7.8).

The statistics are those of :mod:`tolerance.statistics.indexes`, with the same objects
(:class:`~tolerance.statistics.indexes.IndexStatistics`, ``ModeStatistics``):

* **moments** from the power sums about the run's mean
  (:func:`~tolerance.statistics.block_summary.power_sums`): within 1e-12 relative of
  numpy's and scipy's on the same values (tested), not bit-identical;
* **counts, min, max**: exact;
* **percentiles** exact, numpy's linear interpolation (Eq. 47): each needed rank (the two
  neighbours of every percentile, the ranks of U's distribution-free interval) is located
  in the merged histogram; :func:`rank_windows` names the bins that hold them, the second
  pass keeps only the values in those bins, and the order statistics follow from them and
  the counts below each bin (:func:`order_statistic`).

The same summary gives the distribution data a report draws its histograms and CDFs from when
the run kept no per-rotor samples (:func:`summary_distributions`): the merged fine histogram, the
exact p99.9 and the lognormal fit from the log moments.
"""

from __future__ import annotations

import math

import numpy as np

from ..quantities import HISTOGRAM_TOP, INDEXES, UPPER_KINDS
from .block_summary import (
    MANTISSA_BITS,
    BlockSummary,
    SeriesSummary,
    log_moments,
    power_sums,
)
from .capability import P_UPPER, capability_of, quantile_interval_ranks
from .estimators import normal_quantile, t_quantile, wilson_interval
from .indexes import IndexStatistics, ModeStatistics, with_declines

__all__ = ["percentile_levels", "percentile_ranks", "interpolate", "series_ranks", "rank_windows",
           "order_statistic", "series_statistics", "summary_statistics", "series_distribution",
           "summary_distributions"]

#: The fixed percentile levels of every index (methods §7.1).
FIXED_LEVELS = (2.5, 50.0, 97.5)


def percentile_levels(index: str, confidence: float, upper_limit: str) -> list[float]:
    """Percentile levels (in %) a series needs: p2.5, p50, p97.5, U's level if U is a
    percentile, and p99.865 for the capability of max(Δ)."""
    levels = list(FIXED_LEVELS)
    if upper_limit == "percentile":
        q_up = 100 * (0.5 + confidence / 2)
        if q_up not in levels:
            levels.append(q_up)
    if index == "max_gap" and P_UPPER not in levels:
        levels.append(P_UPPER)
    return levels


def percentile_ranks(n: int, level: float) -> tuple[int, int, float]:
    """``(previous, next, gamma)``: the 0-based ranks and the weight numpy's linear method
    interpolates with for the ``level`` % percentile of ``n`` values."""
    virtual = (n - 1) * (np.float64(level) / 100)
    prev = math.floor(virtual)
    nxt = prev + 1
    if virtual >= n - 1:
        prev = nxt = -1
    elif virtual < 0:
        prev = nxt = 0
    gamma = float(virtual - prev)
    return prev % n, nxt % n, gamma


def interpolate(a: float, b: float, t: float) -> float:
    """numpy's linear interpolation between neighbours ``a ≤ b`` with weight ``t``."""
    diff = b - a
    return float(b - diff * (1 - t)) if t >= 0.5 else float(a + diff * t)


def series_ranks(n: int, index: str, confidence: float, upper_limit: str) -> set[int]:
    """Every 0-based rank a series' statistics need, and those of :data:`~tolerance.quantities.HISTOGRAM_TOP`
    for its distribution data."""
    ranks = set()
    for level in (*percentile_levels(index, confidence, upper_limit), HISTOGRAM_TOP):
        prev, nxt, _ = percentile_ranks(n, level)
        ranks.update((prev, nxt))
    if upper_limit == "percentile":
        q_up = 100 * (0.5 + confidence / 2)
        ranks.update(r for r in quantile_interval_ranks(n, q_up / 100.0, confidence) if 0 <= r < n)
    return ranks


def _bin_of_rank(ser: SeriesSummary, ranks) -> np.ndarray:
    cum = np.cumsum(ser.counts)
    return np.unique(ser.bins[np.searchsorted(cum, np.asarray(sorted(ranks), dtype=np.int64), side="right")])


def rank_windows(summary: BlockSummary, confidence: float, upper_limit: str) -> dict:
    """The bins the second pass keeps: ``{mode: {index: increasing int64 bins}}``, those that
    hold a needed rank."""
    return {name: {index: _bin_of_rank(getattr(m, index), series_ranks(summary.n, index, confidence, upper_limit))
                   for index in INDEXES} for name, m in summary.modes.items()}


def order_statistic(ser: SeriesSummary, window_bins: np.ndarray, values: np.ndarray, rank: int) -> float:
    """The ``rank``-th smallest value (0-based) of a series: in the bin the histogram puts it, from
    ``values``, the sorted values of the series that lie in ``window_bins``."""
    cum = np.cumsum(ser.counts)
    j = int(np.searchsorted(cum, rank, side="right"))
    b = ser.bins[j]
    w = int(np.searchsorted(window_bins, b))
    if w >= window_bins.size or window_bins[w] != b:
        raise ValueError(f"rank {rank} lies in bin {b}, which the second pass did not keep")
    below_in_window = int(ser.counts[np.isin(ser.bins, window_bins[:w])].sum())
    at = below_in_window + rank - int(cum[j] - ser.counts[j])
    if values.size != int(ser.counts[np.isin(ser.bins, window_bins)].sum()):
        raise ValueError("the second pass kept a different number of values than the histogram counts in its bins")
    return float(values[at])


def _moments(rows: np.ndarray):
    """mean, SD (n − 1), skewness and excess kurtosis (scipy's bias=True estimators)."""
    n, mean, (s1, s2, s3, s4) = power_sums(rows)
    a = s1 / n  # the residual of the mean: Σ(x − mean)/n, ~1e-19 of the values
    m2 = s2 / n - a * a
    m3 = s3 / n - 3.0 * a * s2 / n + 2.0 * a**3
    m4 = s4 / n - 4.0 * a * s3 / n + 6.0 * a * a * s2 / n - 3.0 * a**4
    sd = math.sqrt(max(s2 - s1 * s1 / n, 0.0) / (n - 1))
    zero = m2 <= (np.finfo(np.float64).resolution * mean) ** 2  # scipy's test for a constant sample
    skew = math.nan if zero else m3 / m2**1.5
    kurt = math.nan if zero else m4 / (m2 * m2) - 3.0
    return n, mean, sd, skew, kurt


def series_statistics(ser: SeriesSummary, window_bins: np.ndarray, values: np.ndarray, index: str, *,
                      confidence: float, upper_limit: str) -> tuple[IndexStatistics, dict]:
    """The :class:`IndexStatistics` of one series, and its percentiles by level."""
    n, mean, sd, skew, kurt = _moments(ser.rows)
    if n != ser.n:
        raise ValueError(f"the moment rows count {n} values and the histogram {ser.n}")

    def rank(r: int) -> float:
        return ser.min if r < 0 else ser.max if r >= n else order_statistic(ser, window_bins, values, r)

    pct = {}
    for level in percentile_levels(index, confidence, upper_limit):
        prev, nxt, gamma = percentile_ranks(n, level)
        pct[level] = interpolate(rank(prev), rank(nxt), gamma)
    tq = t_quantile(0.5 + confidence / 2, n - 1)
    sem = sd / np.sqrt(n)
    upper_ci = None
    if upper_limit == "percentile":
        q_up = 100 * (0.5 + confidence / 2)
        up = pct[q_up]
        lo, hi = quantile_interval_ranks(n, q_up / 100.0, confidence)
        upper_ci = (rank(lo) if lo >= 0 else None, rank(hi) if hi < n else None)  # None: an open end
    else:
        up = mean + normal_quantile(0.5 + confidence / 2) * sd
    st = IndexStatistics(
        n=n, mean=mean, mean_ci=(mean - tq * sem, mean + tq * sem), std=sd, skewness=float(skew),
        excess_kurtosis=float(kurt), min=ser.min, p2_5=pct[2.5], p50=pct[50.0], p97_5=pct[97.5], max=ser.max,
        upper=up, upper_ci=upper_ci,
    )
    return st, pct


def summary_statistics(
    summary: BlockSummary,
    windows: dict,
    selected: dict,
    *,
    confidence: float = 0.95,
    upper_limit: str = "percentile",
    reference: str | None = "none",
    labels: dict[str, str] | None = None,
) -> dict[str, ModeStatistics]:
    """Statistics of every mode from the run's merged ``summary``, the ``windows`` of
    :func:`rank_windows` and the values the second pass ``selected`` in them; declines against
    ``reference`` if it is present. The same objects as
    :func:`~tolerance.statistics.indexes.mode_statistics`."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    if upper_limit not in UPPER_KINDS:
        raise ValueError(f"upper_limit must be one of {UPPER_KINDS}; got {upper_limit!r}")
    if summary.n < 2:
        raise ValueError(f"need a sample of at least 2 values; got {summary.n}")
    labels = labels or {}
    base, pcts = {}, {}
    for name, m in summary.modes.items():
        per = [series_statistics(getattr(m, i), windows[name][i], selected[name][i], i, confidence=confidence,
                                 upper_limit=upper_limit) for i in INDEXES]
        base[name] = (per[0][0], per[1][0])
        pcts[name] = per[0][1]
    ref = base.get(reference) if reference is not None else None
    out = {}
    n = summary.n
    for name, m in summary.modes.items():
        mx, sd = base[name]
        if ref is not None and name != reference:
            mx, sd = with_declines(mx, ref[0]), with_declines(sd, ref[1])
        count = m.qualified
        lo, hi = wilson_interval(count, n, confidence)
        out[name] = ModeStatistics(
            mode=name,
            label=labels.get(name, name),
            max_gap=mx,
            std_gap=sd,
            qualified_rate=count / n,
            qualified_rate_ci=(float(lo), float(hi)),
            qualified_count=count,
            out_of_limits=int(n - m.in_limits),
            capability=capability_of(n, summary.threshold, p50=pcts[name][50.0], p_hi=pcts[name][P_UPPER],
                                     mean=mx.mean, sd=mx.std, qualified=count, rate_ci=(float(lo), float(hi))),
        )
    return out


def _order_value(ser: SeriesSummary, window_bins: np.ndarray, values: np.ndarray, level: float) -> float:
    prev, nxt, gamma = percentile_ranks(ser.n, level)
    return interpolate(order_statistic(ser, window_bins, values, prev), order_statistic(ser, window_bins, values, nxt),
                       gamma)


def series_distribution(ser: SeriesSummary, window_bins: np.ndarray, values: np.ndarray) -> dict:
    """What a report's figures need of one series, from its merged summary and the second pass (never
    from per-rotor arrays): ``n``, ``min``, ``max``, ``top``, the exact p99.9 (numpy's percentile at
    :data:`~tolerance.quantities.HISTOGRAM_TOP`, where a report's histograms end), the
    ``lognormal`` fit with location 0 (``n`` positive values, ``mu`` and ``sigma``: mean and ddof-0 SD
    of their logarithms, as ``scipy.stats.lognorm.fit(x, floc=0)`` gives them), and the merged fine
    histogram ``bins``, ``counts`` (int64)."""
    log_n, mu, sigma = log_moments(ser.log_rows)
    return {"n": ser.n, "min": ser.min, "max": ser.max,
            "top": _order_value(ser, window_bins, values, HISTOGRAM_TOP),
            "lognormal": {"n": log_n, "mu": mu, "sigma": sigma}, "bins": ser.bins, "counts": ser.counts}


def summary_distributions(summary: BlockSummary, windows: dict, selected: dict) -> dict:
    """The distribution data of a run (the content of its ``distributions.json.gz``, docs/results-schema.md):
    the grid, and per mode and index :func:`series_distribution`."""
    return {"grid": {"mantissa_bits": MANTISSA_BITS}, "histogram_top_pct": HISTOGRAM_TOP,
            "modes": {name: {index: series_distribution(getattr(m, index), windows[name][index], selected[name][index])
                             for index in INDEXES} for name, m in summary.modes.items()}}
