"""Figures of a Monte Carlo run, built without pyplot's global state.

Each function returns a :class:`matplotlib.figure.Figure`; :func:`to_svg` turns it
into SVG text for the report. Inputs are the saved results (``results.json`` as a
dict) and per-rotor samples, so a report re-renders from a run folder without
recomputing anything. A run that kept no samples gives the histograms and CDFs its
streamed counts instead (:class:`~tolerance.results.distributions.SeriesCounts`, the merged
fine histograms of ``distributions.json.gz``): :func:`~tolerance.results.distributions.counts_below` and
:func:`~tolerance.results.distributions.counts_quantiles` read them.
"""

from __future__ import annotations

import numpy as np

from ..quantities import HISTOGRAM_TOP, INDEX_SYMBOL, index_field
from ..results.distributions import SeriesCounts, counts_below, counts_quantiles
from .plotting import figure as _figure
from .plotting import grid as _grid
from .plotting import mode_color, to_svg
from .plotting import style as _style

__all__ = ["histograms", "histogram_edges", "ecdf", "qualified_rates", "decline_rates", "adaptive_convergence", "to_svg",
           "lognormal_density", "lognormal_pdf"]


def _top(d) -> float:
    """The percentile at which the histograms end, of samples or of counts (exact in both)."""
    return d.top if isinstance(d, SeriesCounts) else float(np.percentile(d, HISTOGRAM_TOP))


def histogram_edges(threshold: float, tops, index: str, bins: int) -> tuple[float, np.ndarray]:
    """``(hi, edges)`` of the histograms: the axis ends at the largest of the modes' ``tops`` (their
    p99.9; for max(Δ) at least 1.1 × the limit), ``bins`` equal bins, for max(Δ) with the limit on an edge."""
    hi = max(tops)
    if index == "max_gap":
        hi = max(hi, 1.1 * threshold)
    edges = np.linspace(0.0, hi, bins + 1)
    if index == "max_gap" and 0 < threshold < hi:  # the limit on a bin edge: the shaded tail starts at it
        width = threshold / max(1, round(bins * threshold / hi))
        edges = width * np.arange(0, int(np.ceil(hi / width)) + 1)
    return hi, edges


def histograms(results: dict, samples: dict, index: str = "max_gap", bins: int = 70):
    """Histogram per mode with a lognormal fit, the threshold and the share beyond it shaded (paper Fig. 7).

    ``samples`` maps mode → 1-D array of the index (``max`` or ``std``), mm, or → the mode's
    :class:`~tolerance.results.distributions.SeriesCounts` (a run without samples): the bars are then the
    counts between the edges (:func:`counts_below`), the fit is the one of the log moments, the share beyond
    the limit is the results' qualified count.
    """
    key, label = index_field(index), INDEX_SYMBOL[index]
    modes = list(results["modes"])
    ncol = 2 if len(modes) > 1 else 1
    nrow = -(-len(modes) // ncol)
    fig = _figure(170, 50 * nrow)
    axes = _grid(fig, nrow, ncol).ravel()
    threshold = results["threshold_mm"]
    hi, edges = histogram_edges(threshold, [_top(samples[m]) for m in modes], index, bins)
    for ax, mode in zip(axes, modes, strict=False):
        d = samples[mode]
        counted = isinstance(d, SeriesCounts)
        x = None if counted else np.asarray(d)
        st = results["modes"][mode][key]
        color = mode_color(mode)
        if counted:  # the counts between the edges, drawn as hist draws samples
            below = counts_below(d, edges)
            ax.hist(edges[:-1], bins=edges, weights=np.diff(below), density=True, color=color, alpha=0.55,
                    linewidth=0, histtype="stepfilled")
        else:
            ax.hist(x, bins=edges, density=True, color=color, alpha=0.55, linewidth=0, histtype="stepfilled")
        grid = np.linspace(hi / 800, hi, 400)
        mu = st["mean"]
        # a fit on the gap's own support (> 0), not a normal one
        if counted:
            fit = lognormal_pdf(d.lognormal[1], d.lognormal[2], grid) if d.lognormal[0] >= 10 else None
        else:
            fit = lognormal_density(x, grid)
        if fit is not None:
            ax.plot(grid, fit, color="black", linewidth=0.9, label="lognormal fit")
        if index == "max_gap":
            ax.axvline(threshold, color="#b22222", linewidth=1.0, linestyle="--", label=f"limit {threshold:g} mm")
            if counted:
                n_beyond = d.n - results["modes"][mode]["qualified_count"]
                if n_beyond > 0:
                    tail = np.diff(np.maximum(below, counts_below(d, threshold)))
                    ax.hist(edges[:-1], bins=edges, weights=tail / (d.n * np.diff(edges)[0]), color="black",
                            alpha=0.55, linewidth=0, histtype="stepfilled")
                share = 100.0 * (n_beyond / d.n)
            else:
                beyond = x > threshold
                if beyond.any():
                    ax.hist(x[beyond], bins=edges,
                            weights=np.full(int(beyond.sum()), 1.0 / (x.size * np.diff(edges)[0])),
                            color="black", alpha=0.55, linewidth=0, histtype="stepfilled")
                share = 100.0 * beyond.mean()
            # beside the line, in the tail when it has room for the label (about 40 % of the axes),
            # else before the line; a white ground keeps it legible over the bars
            left = threshold > 0.6 * hi
            ax.annotate(f"beyond the limit: {share:.2f} %" if share < 10 else f"beyond the limit: {share:.1f} %",
                        (threshold, 0.62), xycoords=("data", "axes fraction"), xytext=(-3 if left else 3, 0),
                        textcoords="offset points", fontsize=6.5, color="black", va="center",
                        ha="right" if left else "left",
                        bbox={"boxstyle": "square,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.85})
        ax.axvline(st["upper"], color=color, linewidth=0.8, linestyle=":", label="U95")
        ax.set_title(f"{mode}: mean {mu:.4f} mm, skewness {st['skewness']:.2f}, "
                     f"excess kurtosis {st['excess_kurtosis']:.2f}", fontsize=7)
        ax.set_xlim(0.0, hi)
        ax.set_xlabel(f"{label} (mm)", fontsize=7.5)
        ax.set_ylabel("density (1/mm)", fontsize=7.5)
        _style(ax)
    handles, labels = axes[0].get_legend_handles_labels()
    for ax in axes[len(modes):]:
        ax.set_axis_off()
    if len(axes) > len(modes):  # the legend in the empty cell
        axes[-1].legend(handles, labels, fontsize=7.5, frameon=False, loc="center")
    else:
        axes[0].legend(fontsize=6.5, frameon=False)
    return fig


def lognormal_density(x: np.ndarray, grid: np.ndarray):
    """Density of a lognormal fitted to the positive sample ``x`` (location 0), on ``grid``.

    The maximum-likelihood fit with the location fixed at 0 is closed-form: μ and σ
    are the mean and the (ddof = 0) standard deviation of ln x, as
    ``scipy.stats.lognorm.fit(x, floc=0)`` returns them (tested); so the report need
    not import scipy.stats.
    """
    pos = x[x > 0]
    if pos.size < 10:
        return None
    logs = np.log(pos)
    return lognormal_pdf(float(logs.mean()), float(logs.std()), grid)


def lognormal_pdf(mu: float, sigma: float, grid: np.ndarray):
    """Density on ``grid`` of the lognormal whose logarithm has mean ``mu`` and SD ``sigma``; None if
    ``sigma`` is not positive (a run without samples passes the log moments of its block summaries)."""
    if not sigma > 0:
        return None
    z = (np.log(grid) - mu) / sigma
    return np.exp(-0.5 * z * z) / (grid * sigma * np.sqrt(2.0 * np.pi))


def ecdf(results: dict, samples_max: dict, samples_std: dict | None = None, points: int = 600):
    """Empirical CDFs of every mode on one plot (max(Δ), and σ(Δ) beside it). A mode's samples may be its
    :class:`~tolerance.results.distributions.SeriesCounts` (a run without samples): the quantiles are then
    read from the counts (:func:`counts_quantiles`)."""
    panels = [("max_gap", samples_max)] + ([("std_gap", samples_std)] if samples_std is not None else [])
    fig = _figure(170, 70)
    axes = _grid(fig, 1, len(panels), top=4.0).ravel()
    prob = (np.arange(points) + 0.5) / points
    for ax, (index, samples) in zip(axes, panels, strict=True):
        label = INDEX_SYMBOL[index]
        for mode in results["modes"]:
            d = samples[mode]  # CDF drawn through 600 quantiles
            q = counts_quantiles(d, prob) if isinstance(d, SeriesCounts) else np.quantile(np.asarray(d), prob)
            ax.plot(q, prob, color=mode_color(mode), linewidth=1.1, label=mode)
        if index == "max_gap":
            ax.axvline(results["threshold_mm"], color="#b22222", linestyle="--", linewidth=1.0)
        ax.set_xlabel(f"{label} (mm)", fontsize=8)
        ax.set_ylabel("cumulative fraction of rotors", fontsize=8)
        ax.set_ylim(0, 1)
        ax.set_xlim(left=0)
        _style(ax)
    axes[-1].legend(fontsize=7, frameon=False, loc="lower right")
    return fig


def qualified_rates(results: dict, target: float | None = None):
    """Nonconforming rotors per mode, in ppm on a log axis, with the interval of the qualified
    rate (so that 99.2 % and 99.9 % are far apart) and the target's ppm as a labelled line.
    A mode without a nonconforming rotor has no point on a log axis: it is drawn as its upper
    bound (a downward triangle: "at most this"), never as a made-up value. Each mode keeps its
    colour of every other figure; a label that would cross the target line goes below the point."""
    modes = list(results["modes"])
    fig = _figure(170, 66)
    ax = _grid(fig, top=5.0, left=18.0, right=26.0)[0, 0]
    ppm = np.array([1e6 * (1 - results["modes"][m]["qualified_rate"]) for m in modes])
    ci = np.array([[1e6 * (1 - v) for v in results["modes"][m]["qualified_rate_ci"][::-1]] for m in modes])
    ci[ci < 1e-6] = 0.0  # 1 − a Wilson bound of exactly 1, up to rounding
    lo, hi = ci[:, 0], ci[:, 1]
    t = 1e6 * (1 - target) if target is not None else None
    positive = np.r_[ppm[ppm > 0], lo[lo > 0], hi[hi > 0], [t] if t else []]
    bottom = positive.min() / 4 if positive.size else 1.0
    top = (positive.max() if positive.size else 10.0) * 6
    ax.set_yscale("log")
    ax.set_ylim(bottom, top)
    x = np.arange(len(modes))
    for i, mode in enumerate(modes):
        color = mode_color(mode)
        if ppm[i] > 0:
            ax.errorbar([x[i]], [ppm[i]], yerr=[[ppm[i] - max(lo[i], bottom)], [hi[i] - ppm[i]]], fmt="o",
                        color=color, ecolor=color, capsize=4, markersize=5, linewidth=1.2)
            label = f"{ppm[i]:,.0f} ppm\n({100 - ppm[i] / 1e4:.2f} %)"
        else:  # none nonconforming: only the upper bound is known
            ax.plot([x[i]], [hi[i]], marker="v", color=color, markersize=6, linestyle="none")
            ax.vlines(x[i], bottom, hi[i], color=color, linewidth=1.2, linestyle=":")
            label = f"0 ppm observed\n(≤ {hi[i]:,.0f})"
        above = t is None or not (hi[i] < t < hi[i] * 12)  # room above the point without crossing the target
        ax.annotate(label, (x[i], hi[i] if above else max(lo[i], bottom) if ppm[i] > 0 else bottom),
                    xytext=(0, 4 if above else -4), textcoords="offset points", ha="center",
                    va="bottom" if above else "top", fontsize=6.5)
    if t is not None:
        ax.axhline(t, color="#b22222", linestyle="--", linewidth=1.0)
        ax.annotate(f"target\n{100 * target:g} %\n({t:,.0f} ppm)", (1.0, t), xycoords=("axes fraction", "data"),
                    xytext=(4, 0), textcoords="offset points", va="center", ha="left", fontsize=6.5, color="#b22222")
    ax.set_xticks(x, modes, fontsize=8)
    ax.set_xlim(-0.6, len(modes) - 0.4)
    ax.set_ylabel(f"nonconforming rotors (ppm),\nmax(Δ) > {results['threshold_mm']:g} mm", fontsize=8)
    _style(ax, numeric_x=False, numeric_y=False)
    return fig


def decline_rates(results: dict):
    """Decline rates against the reference mode: means and upper limits, both indexes."""
    ref = results.get("reference_mode")
    modes = [m for m in results["modes"] if m != ref]
    fig = _figure(170, 62)
    ax = _grid(fig, top=10.0)[0, 0]
    series = [
        ("max_gap_mm", "decline_mean_pct", "mean max(Δ)"),
        ("max_gap_mm", "decline_upper_pct", "U95 max(Δ)"),
        ("std_gap_mm", "decline_mean_pct", "mean σ(Δ)"),
        ("std_gap_mm", "decline_upper_pct", "U95 σ(Δ)"),
    ]
    width = 0.8 / len(series)
    x = np.arange(len(modes))
    for k, (index, field, label) in enumerate(series):
        vals = [results["modes"][m][index][field] for m in modes]
        vals = [np.nan if v is None else v for v in vals]
        # greys and hatches: colours mean modes in every figure, so statistics get none
        ax.bar(x + (k - 1.5) * width, vals, width=width, label=label, color=["#525252", "#bdbdbd"][k % 2],
               hatch="" if k < 2 else "////", edgecolor="white", linewidth=0.5)
    ax.set_xticks(x, modes, fontsize=8)
    ax.set_ylabel(f"decline vs {ref} (%)", fontsize=8)
    ax.legend(fontsize=7, frameon=False, ncols=4, loc="upper center", bbox_to_anchor=(0.5, 1.17))
    _style(ax, numeric_x=False)
    return fig


#: How the convergence figure names the four quantities of the JCGM 101 7.9 rule.
_QUANTITY_LABEL = {"mean": "mean", "std": "u", "low": "low end", "high": "high end"}


def adaptive_convergence(results: dict):
    """An adaptive run's stopping rule (JCGM 101:2008 7.9, methods §6.6) block by block, and where each mode
    ended. Left: after each block, the largest ratio 2·s/δ over every mode, index and quantity (the rule holds
    when it is ≤ 1), and with a qualified-rate rule the largest half-width over its target. Right: per mode
    and index, the final largest 2·s/δ, labelled with the quantity that sets it."""
    from matplotlib.patches import Patch
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    a = results["adaptive"]
    hist = a["history"]
    fig = _figure(170, 74)
    left, right = _grid(fig, 1, 2, top=11.0, left=15.0, right=3.0, bottom=12.0, wgap=14.0)[0]
    rotors = np.array([h["samples"] for h in hist], dtype=float)
    ratio = np.array([np.nan if h["worst_ratio"] is None else h["worst_ratio"] for h in hist], dtype=float)
    target = a["rule"].get("qualified_half_width")
    left.set_yscale("log")
    left.plot(rotors, ratio, color="#252525", marker="o", markersize=2.5, linewidth=1.0,
              label="largest 2·s/δ (numerical tolerance)")
    series = [ratio]
    if target:
        hw = np.array([h["qualified_half_width"] for h in hist], dtype=float) / target
        left.plot(rotors, hw, color="#737373", marker="s", markersize=2.5, linewidth=1.0, linestyle="--",
                  label="qualified-rate half-width / target")
        series.append(hw)
    left.axhline(1.0, color="#b22222", linestyle="--", linewidth=1.0)
    finite = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in series])
    lo = min(0.5, finite.min() / 1.5) if finite.size else 0.5
    hi = max(2.0, finite.max() * 1.5) if finite.size else 2.0
    left.set_ylim(lo, hi)
    left.annotate("rule met below", (1.0, 1.0), xycoords=("axes fraction", "data"), xytext=(-2, -3),
                  textcoords="offset points", ha="right", va="top", fontsize=6.5, color="#b22222")
    stop = "stopped at the cap" if a["capped"] else "rule met"
    above = a["capped"] is False  # the last point is at or below 1: room above it; a capped run's is above 1
    left.annotate(f"{stop}: {a['blocks']} blocks,\n{a['samples']:,} rotors", (rotors[-1], series[0][-1]),
                  xytext=(-4, 10 if above else -10), textcoords="offset points", ha="right",
                  va="bottom" if above else "top", fontsize=6.5)
    left.set_xlim(0, rotors[-1] * 1.04)
    left.set_xlabel(f"rotors, thousands (blocks of {a['block_rotors']:,})", fontsize=8)
    left.set_ylabel("ratio to the tolerance", fontsize=8)
    left.legend(fontsize=6.5, frameon=False, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=2)
    _style(left, numeric_y=False)
    left.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:,.0f}"))
    left.yaxis.set_major_locator(FixedLocator([t for t in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100) if lo <= t <= hi]))
    left.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    left.yaxis.set_minor_formatter(NullFormatter())
    modes = list(a["modes"])
    width = 0.38
    x = np.arange(len(modes))
    tops = []
    for k, (index, hatch) in enumerate(((index_field("max_gap"), ""), (index_field("std_gap"), "////"))):
        for i, m in enumerate(modes):
            e = a["modes"][m][index]
            if not e["two_s"]:
                continue
            q, v = max(((q, t / e["delta"]) for q, t in e["two_s"].items()), key=lambda qv: qv[1])
            tops.append(v)
            ax_x = x[i] + (k - 0.5) * width
            right.bar(ax_x, v, width=width, color=mode_color(m), hatch=hatch, edgecolor="white", linewidth=0.5)
            right.annotate(_QUANTITY_LABEL[q], (ax_x, v), xytext=(0, 2), textcoords="offset points", ha="center",
                           va="bottom", fontsize=5.5, rotation=90)
    right.axhline(1.0, color="#b22222", linestyle="--", linewidth=1.0)
    right.set_ylim(0, max([1.0, *tops]) * 1.3)
    right.set_xticks(x, modes, fontsize=8)
    right.set_ylabel("final largest 2·s/δ", fontsize=8)
    handles = [Patch(facecolor="#969696", hatch=h, edgecolor="white", label=lab)
               for h, lab in (("", "max(Δ)"), ("////", "σ(Δ)"))]
    right.legend(handles=handles, fontsize=6.5, frameon=False, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=2)
    _style(right, numeric_x=False)
    return fig
