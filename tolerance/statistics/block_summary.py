"""Per-block summaries of a run: what the statistics need, without the per-rotor arrays (methods §7.8).

A chunk of random blocks is summarised where it is simulated (in the worker), into a
fixed schema per mode and index (max(Δ), σ(Δ)):

* **moments**: per random block of :data:`~tolerance.quantities.RNG_BLOCK` rotors
  the row ``(n, Σx, C1, C2, C3, C4)``, ``Ck = Σ(x − m)^k`` about the block's own mean
  ``m = Σx / n`` (its fixed shift). A row depends only on the block's rotors, never on the
  chunking; the run's power sums follow from the rows by the binomial expansion about the
  run's mean and :func:`math.fsum` (:func:`power_sums`), so they do not depend on the order
  in which blocks are combined either;
* **log moments**: per random block the row ``(n, Σy, C1, C2)`` of ``y = ln x`` over the block's
  positive values, about their own mean, merged the same way (:func:`log_moments`): the
  lognormal fit of a report's histogram without the per-rotor values;
* **histogram**: integer counts on the fixed fine grid :func:`bin_of` (relative bin width
  2⁻¹² over every float64, no value lies beyond it), stored sparse (occupied bins only);
* **min** and **max**, exact;
* per mode the **qualified** count (max(Δ) ≤ threshold) and the **in-limits** count.

:func:`merge` combines the summaries of a run (in any order: counts are integers, min and
max exact, moment rows kept per block and sorted by block); :func:`select` keeps the values
that lie in given bins, for the exact percentiles of the second pass.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..quantities import INDEXES, RNG_BLOCK

__all__ = ["MANTISSA_BITS", "BIN_SHIFT", "SeriesSummary", "ModeSummary", "BlockSummary", "bin_of",
           "summarise", "merge", "power_sums", "log_moments", "select", "merge_selected", "SUMMARY_BYTES_PER_BLOCK"]

#: Mantissa bits of a float64 kept in its histogram bin: a bin spans a relative width of 2⁻¹²
#: (about 0.024 %) of its values, 4096 bins per octave.
MANTISSA_BITS = 12
#: ``bin_of(x) = key(x) >> BIN_SHIFT``, ``key`` the order-preserving integer of the float64.
BIN_SHIFT = 52 - MANTISSA_BITS
#: Columns of a moment row: n, Σx, C1, C2, C3, C4.
_ROW = 6
#: Columns of a log-moment row: n, Σy, C1, C2 of y = ln x over the positive values.
_LOG_ROW = 4
#: Bytes of moment and log-moment rows per random block and mode (2 indexes × 10 float64), for the memory guard.
SUMMARY_BYTES_PER_BLOCK = 2 * (_ROW + _LOG_ROW) * 8


def bin_of(x) -> np.ndarray:
    """Histogram bin of each float64 value: the top 1 + 11 + :data:`MANTISSA_BITS` bits of its
    order-preserving integer key, so that ``x ≤ y`` implies ``bin_of(x) ≤ bin_of(y)``.

    The grid covers every float64 (±0, subnormals, ±inf): a bin holds the values whose
    sign, exponent and first 12 mantissa bits agree. NaN has bins beyond +inf (or below −inf).
    """
    b = np.ascontiguousarray(x, dtype=np.float64).view(np.int64)
    key = b ^ ((b >> 63) & np.int64(0x7FFFFFFFFFFFFFFF))  # negative floats: flip all but the sign bit
    return key >> BIN_SHIFT


@dataclass(frozen=True, eq=False)
class SeriesSummary:
    """One index in one mode: moment rows per block, sparse histogram, min and max."""

    rows: np.ndarray  #: (blocks, 6): n, Σx, C1, C2, C3, C4 about the block's mean
    bins: np.ndarray  #: occupied bins (int64, increasing)
    counts: np.ndarray  #: rotors per bin (int64)
    min: float
    max: float
    log_rows: np.ndarray  #: (blocks, 4): n, Σy, C1, C2 of y = ln x over the block's positive values

    @property
    def n(self) -> int:
        return int(self.counts.sum())


@dataclass(frozen=True, eq=False)
class ModeSummary:
    """A mode: both indexes, the qualified and in-limits counts."""

    max_gap: SeriesSummary
    std_gap: SeriesSummary
    qualified: int  #: rotors with max(Δ) ≤ threshold
    in_limits: int  #: rotors whose NC command stayed within the joint limits


@dataclass(frozen=True, eq=False)
class BlockSummary:
    """Random blocks ``[first, last)`` of a run: ``n`` rotors, per mode a :class:`ModeSummary`."""

    first: int
    last: int
    n: int
    threshold: float
    modes: dict[str, ModeSummary]


def _central(v: np.ndarray, orders: int) -> np.ndarray:
    """Per row of ``v`` (``(blocks, values)``, one random block each): n, Σv and the central sums
    Σd … Σdᵏ (k = ``orders``, 2 or 4) about the row's own mean. A reduction along a contiguous
    row is the same pairwise summation as ``np.sum`` of that row alone, so every number equals
    the block-by-block sums."""
    s = v.sum(axis=1)
    d = v - (s / v.shape[1])[:, None]
    d2 = d * d
    cols = [np.full(v.shape[0], float(v.shape[1])), s, d.sum(axis=1), d2.sum(axis=1)]
    if orders == 4:
        cols += [(d2 * d).sum(axis=1), (d2 * d2).sum(axis=1)]
    return np.column_stack(cols)


def _by_block(x: np.ndarray) -> list[np.ndarray]:
    """``x`` (rotors from a block start) as ``(blocks, RNG_BLOCK)`` whole blocks, then the partial one."""
    full = x.size // RNG_BLOCK * RNG_BLOCK
    return [v for v in (x[:full].reshape(-1, RNG_BLOCK), x[full:].reshape(1, -1)) if v.size]


def _rows(x: np.ndarray, lo: int) -> np.ndarray:
    """Moment rows of the random blocks that ``x`` (rotors from ``lo``, a block start) spans."""
    parts = [_central(v, 4) for v in _by_block(x)]
    return np.concatenate(parts) if parts else np.zeros((0, _ROW))


def _log_rows(x: np.ndarray) -> np.ndarray:
    """Log-moment rows of the random blocks that ``x`` spans (a block without a positive value: zeros)."""
    if x.size and x.min() > 0:  # every value positive (the gaps of a docking): whole blocks at once
        return np.concatenate([_central(v, 2) for v in _by_block(np.log(x))])
    parts = []
    for a in range(0, x.size, RNG_BLOCK):  # the positive values of each block
        v = x[a : a + RNG_BLOCK]
        y = np.log(v[v > 0])
        parts.append(_central(y[None, :], 2) if y.size else np.zeros((1, _LOG_ROW)))
    return np.concatenate(parts) if parts else np.zeros((0, _LOG_ROW))


def _histogram(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    b = bin_of(x)
    lo, hi = int(b.min()), int(b.max())
    if hi - lo <= 8 * b.size + 65536:
        counts = np.bincount(b - lo)
        nz = np.flatnonzero(counts)
        return nz.astype(np.int64) + lo, counts[nz].astype(np.int64)
    bins, counts = np.unique(b, return_counts=True)  # values over very many octaves
    return bins.astype(np.int64), counts.astype(np.int64)


def _series(x, lo: int) -> SeriesSummary:
    x = np.ascontiguousarray(x, dtype=np.float64)
    bins, counts = _histogram(x)
    return SeriesSummary(_rows(x, lo), bins, counts, float(x.min()), float(x.max()), _log_rows(x))


def summarise(lo: int, res: dict, threshold: float) -> BlockSummary:
    """The summary of one simulated range ``(lo, {mode: (max_gap, std_gap, in_limits)})`` as
    :func:`~tolerance.simulation.monte_carlo.simulate_blocks` returns it; ``lo`` is a block start."""
    if lo % RNG_BLOCK:
        raise ValueError(f"a summarised range must start at a random block; got rotor {lo}")
    modes, n = {}, None
    for name, (mx, sd, ok) in res.items():
        mx, sd = np.asarray(mx, dtype=np.float64), np.asarray(sd, dtype=np.float64)
        if not (np.isfinite(mx).all() and np.isfinite(sd).all()):
            raise ValueError(f"mode {name}: the simulation returned non-finite gaps for rotors from {lo}")
        n = mx.size
        modes[name] = ModeSummary(_series(mx, lo), _series(sd, lo), int(np.count_nonzero(mx <= threshold)),
                                  int(np.count_nonzero(ok)))
    first = lo // RNG_BLOCK
    return BlockSummary(first, first + -(-n // RNG_BLOCK), n, float(threshold), modes)


class _Histogram:
    """A dense integer accumulator over the occupied range of bins, grown as needed."""

    def __init__(self):
        self.lo, self.acc = 0, np.zeros(0, dtype=np.int64)

    def add(self, bins: np.ndarray, counts: np.ndarray) -> None:
        if bins.size == 0:
            return
        lo, hi = int(bins[0]), int(bins[-1]) + 1
        if self.acc.size == 0:
            self.lo, self.acc = lo, np.zeros(hi - lo, dtype=np.int64)
        elif lo < self.lo or hi > self.lo + self.acc.size:
            new_lo, new_hi = min(lo, self.lo), max(hi, self.lo + self.acc.size)
            if new_hi - new_lo > 1 << 26:  # values over very many octaves: fall back to sparse merging
                raise OverflowError
            grown = np.zeros(new_hi - new_lo, dtype=np.int64)
            grown[self.lo - new_lo : self.lo - new_lo + self.acc.size] = self.acc
            self.lo, self.acc = new_lo, grown
        self.acc[bins - self.lo] += counts  # bins are distinct within one summary

    def sparse(self) -> tuple[np.ndarray, np.ndarray]:
        nz = np.flatnonzero(self.acc)
        return nz.astype(np.int64) + self.lo, self.acc[nz]


def _sparse_merge(parts) -> tuple[np.ndarray, np.ndarray]:
    bins = np.concatenate([b for b, _ in parts])
    counts = np.concatenate([c for _, c in parts])
    order = np.argsort(bins, kind="stable")
    bins, counts = bins[order], counts[order]
    starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    return bins[starts], np.add.reduceat(counts, starts)


def merge(summaries: Iterable[BlockSummary]) -> BlockSummary:
    """One summary of a run from the summaries of its ranges, in any order (consumed one at a
    time, so an iterator of many ranges needs the memory of one). The ranges must tile
    ``[first, last)`` without gaps or overlaps; the result does not depend on their order."""
    pieces, hist, sparse, ext, counts, meta = [], {}, {}, {}, {}, None
    for s in summaries:
        if meta is None:
            meta = (tuple(s.modes), s.threshold)
        elif (tuple(s.modes), s.threshold) != meta:
            raise ValueError("summaries of different modes or thresholds cannot be merged")
        pieces.append((s.first, s.last, s.n, {k: tuple((ser.rows, ser.log_rows) for ser in (m.max_gap, m.std_gap))
                                              for k, m in s.modes.items()}))
        for name, m in s.modes.items():
            q, ok = counts.get(name, (0, 0))
            counts[name] = (q + m.qualified, ok + m.in_limits)
            for index in INDEXES:
                ser: SeriesSummary = getattr(m, index)
                key = (name, index)
                lo, hi = ext.get(key, (math.inf, -math.inf))
                ext[key] = (min(lo, ser.min), max(hi, ser.max))
                if key in sparse:
                    sparse[key].append((ser.bins, ser.counts))
                    continue
                h = hist.setdefault(key, _Histogram())
                try:
                    h.add(ser.bins, ser.counts)
                except OverflowError:
                    sparse[key] = [h.sparse(), (ser.bins, ser.counts)]
                    del hist[key]
    if meta is None:
        raise ValueError("nothing to merge")
    pieces.sort(key=lambda p: p[0])
    for (_, last, _, _), (first, _, _, _) in zip(pieces, pieces[1:], strict=False):
        if first != last:
            raise ValueError(f"summaries must tile the run's blocks: block {last} is followed by block {first}")
    modes = {}
    for name in meta[0]:
        series = {}
        for i, index in enumerate(INDEXES):
            key = (name, index)
            bins, cnt = hist[key].sparse() if key in hist else _sparse_merge(sparse[key])
            rows = np.concatenate([p[3][name][i][0] for p in pieces])
            log_rows = np.concatenate([p[3][name][i][1] for p in pieces])
            series[index] = SeriesSummary(rows, bins, cnt, *ext[key], log_rows)
        modes[name] = ModeSummary(series["max_gap"], series["std_gap"], *counts[name])
    last_piece = pieces[-1]
    return BlockSummary(pieces[0][0], last_piece[1], sum(p[2] for p in pieces), meta[1], modes)


def power_sums(rows: np.ndarray) -> tuple[int, float, tuple[float, float, float, float]]:
    """``(n, mean, (S1, S2, S3, S4))`` of a series from its moment rows: the mean is the
    correctly rounded sum of the block sums (``math.fsum``) over n, ``Sk = Σ(x − mean)^k``
    the ``fsum`` of each block's terms, moved from the block's mean to the run's by the
    binomial expansion. Neither depends on the order of the rows."""
    n_b, s_b, c1, c2, c3, c4 = (rows[:, j] for j in range(_ROW))
    n = int(math.fsum(n_b))
    mean = math.fsum(s_b) / n
    d = s_b / n_b - mean  # block mean − run mean
    d2 = d * d
    t1 = c1 + n_b * d
    t2 = c2 + 2.0 * d * c1 + n_b * d2
    t3 = c3 + 3.0 * d * c2 + 3.0 * d2 * c1 + n_b * d2 * d
    t4 = c4 + 4.0 * d * c3 + 6.0 * d2 * c2 + 4.0 * d2 * d * c1 + n_b * d2 * d2
    return n, mean, tuple(math.fsum(t) for t in (t1, t2, t3, t4))


def log_moments(log_rows: np.ndarray) -> tuple[int, float, float]:
    """``(n, mean, sd)`` of ``ln x`` over the positive values of a series, from its log-moment rows:
    the mean as in :func:`power_sums`, the SD with the divisor n (ddof = 0) from the sums about it,
    moved by the binomial expansion and added by ``math.fsum``; independent of the order of the rows.
    ``(0, nan, nan)`` without a positive value."""
    rows = log_rows[log_rows[:, 0] > 0]
    if rows.shape[0] == 0:
        return 0, math.nan, math.nan
    n_b, s_b, c1, c2 = (rows[:, j] for j in range(_LOG_ROW))
    n = int(math.fsum(n_b))
    mean = math.fsum(s_b) / n
    d = s_b / n_b - mean
    s1 = math.fsum(c1 + n_b * d)
    s2 = math.fsum(c2 + 2.0 * d * c1 + n_b * d * d)
    a = s1 / n  # the residual of the mean
    return n, mean, math.sqrt(max(s2 / n - a * a, 0.0))


def select(res: dict, windows: dict) -> dict:
    """The values of ``res`` (``{mode: (max_gap, std_gap, …)}``) that lie in the bins of
    ``windows`` (``{mode: {index: increasing int64 bins}}``): ``{mode: {index: values}}``."""
    out = {}
    for name, want in windows.items():
        arrays = dict(zip(INDEXES, res[name][:2], strict=True))
        out[name] = {}
        for index, bins in want.items():
            x = np.asarray(arrays[index], dtype=np.float64)
            b = bin_of(x)
            at = np.minimum(np.searchsorted(bins, b), bins.size - 1)
            out[name][index] = x[bins[at] == b] if bins.size else x[:0]
    return out


def merge_selected(parts: Iterable[dict]) -> dict:
    """The selections of several ranges, concatenated and sorted per series."""
    acc: dict = {}
    for part in parts:
        for name, per in part.items():
            for index, v in per.items():
                acc.setdefault(name, {}).setdefault(index, []).append(v)
    return {name: {index: np.sort(np.concatenate(v)) for index, v in per.items()} for name, per in acc.items()}
