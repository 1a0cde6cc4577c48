"""The distribution data of a run folder, ``distributions.json.gz`` (docs/results-schema.md).

Per mode and index, what a report's histograms and CDFs need when the run kept no per-rotor
samples, as the streaming statistics computed it from the merged block summaries (methods §7.8):
the merged fine histogram (integer counts in the occupied bins of a fixed float64 grid), n, min,
max, the exact p99.9 (``top``) and the lognormal fit. It is gzip-compressed JSON (the gzip header
without a time stamp), so that the same run writes the same bytes; its SHA-256 is in
``provenance.files``.

The grid: with ``m`` = ``grid.mantissa_bits``, bin ``b`` holds the float64 values whose
order-preserving 64-bit key (the bits as a signed integer, all but the sign bit flipped for a
negative value) shifted right by ``52 − m`` equals ``b`` (:func:`bin_lower_edges`).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..quantities import HISTOGRAM_TOP, INDEXES, index_field
from .folder import atomic_write_bytes, json_safe
from .folder_reads import inflate, read_own
from .names import DISTRIBUTIONS, SCHEMA_VERSION

__all__ = ["SeriesCounts", "bin_lower_edges", "distributions_bytes", "write_distributions", "read_distributions",
           "counts_below", "counts_quantiles"]

_SIGN_OFF = np.int64(0x7FFFFFFFFFFFFFFF)


def bin_lower_edges(bins, mantissa_bits: int) -> np.ndarray:
    """The smallest float64 of each grid bin (its lower edge; bin ``b + 1`` starts where ``b`` ends)."""
    key = np.asarray(bins, dtype=np.int64) << np.int64(52 - int(mantissa_bits))
    return (key ^ ((key >> np.int64(63)) & _SIGN_OFF)).view(np.float64)


@dataclass(frozen=True, eq=False)
class SeriesCounts:
    """One index of one mode, read back: the streamed counts a figure is drawn from without samples."""

    n: int
    min: float
    max: float
    top: float  #: the exact HISTOGRAM_TOP percentile (numpy's linear interpolation)
    lognormal: tuple[int, float, float]  #: positive values, mean and ddof-0 SD of their logarithms
    bins: np.ndarray  #: occupied bins (int64, increasing)
    counts: np.ndarray  #: values per bin (int64)
    mantissa_bits: int

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper grid edges of the occupied bins: bin ``i`` holds its values in ``[lower, upper)``."""
        return (bin_lower_edges(self.bins, self.mantissa_bits), bin_lower_edges(self.bins + 1, self.mantissa_bits))


def _series_doc(d: dict) -> dict:
    bins = np.asarray(d["bins"], dtype=np.int64)
    head = json_safe({"n": d["n"], "min": d["min"], "max": d["max"], "top": d["top"], "lognormal": d["lognormal"]})
    return {**head, "bin_steps": np.diff(bins, prepend=np.int64(0)).tolist(),  # Python ints: no json_safe walk
            "counts": np.asarray(d["counts"], dtype=np.int64).tolist()}


def distributions_bytes(data: dict, samples: int) -> bytes:
    """The file's bytes for ``data`` (:func:`~tolerance.statistics.streaming.summary_distributions`) of a run of
    ``samples`` rotors: JSON with ``schema_version`` first, gzip-compressed without a time stamp."""
    doc = {"schema_version": SCHEMA_VERSION[DISTRIBUTIONS], "kind": "distributions", "samples": int(samples),
           "grid": json_safe(data["grid"]), "histogram_top_pct": float(data["histogram_top_pct"]),
           "modes": {m: {index_field(i): _series_doc(per[i]) for i in INDEXES} for m, per in data["modes"].items()}}
    text = json.dumps(doc, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return gzip.compress(text.encode("utf-8"), compresslevel=4, mtime=0)


def write_distributions(folder, data: dict, samples: int) -> dict:
    """Write ``distributions.json.gz`` into ``folder`` atomically; returns ``{"sha256", "bytes"}`` of the file."""
    raw = distributions_bytes(data, samples)
    atomic_write_bytes(Path(folder) / DISTRIBUTIONS, raw)
    return {"sha256": hashlib.sha256(raw).hexdigest(), "bytes": len(raw)}


def read_distributions(path) -> dict[str, dict[str, SeriesCounts]]:
    """``{mode: {index: SeriesCounts}}`` of a ``distributions.json.gz``; a broken file or one of another
    schema version is a :class:`~tolerance.errors.DataFileError`."""
    path = Path(path)
    try:
        raw = read_own(path.parent, path.name)
        if raw is None:
            raise DataFileError(f"{path}: not found")
        doc = json.loads(inflate(raw, path).decode("utf-8"))
    except (OSError, EOFError, zlib.error, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataFileError(f"{path}: the distribution data cannot be read ({type(exc).__name__}: {exc})") from None
    except RecursionError:  # nested beyond what Python's parser follows
        raise DataFileError(f"{path}: the distribution data cannot be read (JSON nested too deeply); not a "
                            "distributions file of tolerance") from None
    want = SCHEMA_VERSION[DISTRIBUTIONS]
    if not isinstance(doc, dict) or doc.get("kind") != "distributions":
        raise DataFileError(f"{path}: not a distributions file of tolerance")
    if doc.get("schema_version") != want:
        raise DataFileError(f"{path}: schema_version {doc.get('schema_version')!r} is not supported (this tolerance "
                            f"reads {want}; re-run with 'tolerance run')")
    if doc.get("histogram_top_pct") != HISTOGRAM_TOP:
        raise DataFileError(f"{path}: holds the {doc.get('histogram_top_pct')}th percentile, not the "
                            f"{HISTOGRAM_TOP:g}th the report's histograms end at; re-run with 'tolerance run'")
    out = {}
    try:
        bits = int(doc["grid"]["mantissa_bits"])
        for mode, per in doc["modes"].items():
            out[mode] = {}
            for index in INDEXES:
                s = per[index_field(index)]
                bins = np.cumsum(np.asarray(s["bin_steps"], dtype=np.int64))
                counts = np.asarray(s["counts"], dtype=np.int64)
                if bins.shape != counts.shape or int(counts.sum()) != s["n"]:
                    raise DataFileError(f"{path}: modes.{mode}.{index_field(index)}: the counts do not add up to n")
                ln = s["lognormal"]
                out[mode][index] = SeriesCounts(
                    int(s["n"]), float(s["min"]), float(s["max"]), float(s["top"]),
                    (int(ln["n"]), *(float("nan") if ln[k] is None else float(ln[k]) for k in ("mu", "sigma"))),
                    bins, counts, bits)
    except (KeyError, TypeError, ValueError, RecursionError) as exc:
        raise DataFileError(f"{path}: not a distributions file of tolerance ({type(exc).__name__}: {exc})") from None
    return out


def _clamped_edges(d: SeriesCounts) -> tuple[np.ndarray, np.ndarray]:
    """Grid edges of the occupied bins, the first lower edge raised to the minimum and the last upper edge
    lowered to the maximum (no value lies beyond them)."""
    lower, upper = d.edges()
    lower[0], upper[-1] = max(lower[0], d.min), min(upper[-1], d.max)
    return lower, upper


def counts_below(d: SeriesCounts, x) -> np.ndarray:
    """Number of values below each ``x``, from the fine histogram ``d``: exact where no occupied bin holds
    ``x`` inside it (``x`` on a grid edge, in an empty stretch, below the minimum or above the maximum);
    inside an occupied bin, its count shared out linearly between its edges, so off by less than that
    bin's count."""
    lower, upper = _clamped_edges(d)
    cum = np.concatenate([[0], np.cumsum(d.counts)]).astype(np.float64)
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    j = np.searchsorted(upper, x, side="right")  # the first bin that ends above x: the bins before lie below it
    out = cum[j]
    inside = j < d.bins.size
    jj = j[inside]
    width = upper[jj] - lower[jj]
    frac = np.where(width > 0, (x[inside] - lower[jj]) / np.where(width > 0, width, 1.0), 0.0)
    out[inside] += d.counts[jj] * np.clip(frac, 0.0, 1.0)
    return out


def counts_quantiles(d: SeriesCounts, prob) -> np.ndarray:
    """Quantiles at ``prob`` of the fine histogram ``d``, numpy's (linear) quantile read from the counts: the
    rank position (n − 1)·p, on the piecewise-linear CDF through the bins' edges (rank r at count r + ½). The
    result and the sample quantile both lie between the lower edge of the bin that holds rank ⌊(n − 1)·p⌋ and
    the upper edge of the bin of the next rank: within one fine bin (2⁻¹² relative) when they share it."""
    lower, upper = _clamped_edges(d)
    cum = np.concatenate([[0], np.cumsum(d.counts)])
    t = (d.n - 1) * np.asarray(prob, dtype=np.float64) + 0.5
    j = np.clip(np.searchsorted(cum, t, side="right") - 1, 0, d.bins.size - 1)
    frac = np.clip((t - cum[j]) / d.counts[j], 0.0, 1.0)
    return lower[j] + frac * (upper[j] - lower[j])
