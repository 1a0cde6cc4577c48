"""Figures of a sensitivity result: Sobol bars, Morris μ*–σ panels, convergence (reports.md).

Built from ``sensitivity.json`` content without pyplot's global state. Indices are
drawn within [0, 1]; values at or below an output's noise floor are drawn as 0; an
unreliable output gets no panel (methods §8.6). Point labels are placed one by one,
by the renderer's text extents, where they overlap nothing drawn before them.
"""

from __future__ import annotations

import math

import numpy as np

from ..quantities import output_label
from ..summaries.sensitivity_numbers import reliable, sig3
from .plotting import figure as _figure
from .plotting import grid as _grid
from .plotting import mode_color
from .plotting import style as _style
from .text_limits import clip_label

__all__ = ["sobol_bars", "morris_plot", "convergence", "shown_outputs", "place_labels", "renderer"]


def shown_outputs(entries: dict) -> list[str]:
    """The outputs of a mode that get a panel: not constant and reliable."""
    return [o for o, e in entries.items() if not e.get("constant") and reliable(e)]


def renderer(fig):
    """The figure's renderer (an Agg canvas is attached if it has none): text extents in pixels."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    return fig.canvas.get_renderer()


def _panels(n: int, height_per_row: float = 62.0, top: float = 11.0):
    ncol = 2 if n > 1 else 1
    nrow = -(-n // ncol)
    fig = _figure(170, height_per_row * nrow)
    axes = _grid(fig, nrow, ncol, left=30.0, right=7.0, wgap=30.0, hgap=19.0, top=top).ravel()
    for ax in axes[n:]:
        ax.set_axis_off()
    return fig, axes[:n]


def _overlaps(bb, boxes, pad: float = 1.0) -> bool:
    return any(bb.x0 < b.x1 + pad and b.x0 < bb.x1 + pad and bb.y0 < b.y1 + pad and b.y0 < bb.y1 + pad
               for b in boxes)


def place_labels(ax, points, texts, *, fontsize: float = 6.0, others=()) -> list:
    """Label the data ``points`` with ``texts``, in order, greedily: each label goes to the first
    offset (8 directions at growing distances, a leader line from the third ring on) where its
    box stays inside the axes and overlaps neither a marker (of ``points`` or of the unlabelled
    ``others``) nor a label already placed. A label that fits nowhere is left out. Returns the
    labels placed."""
    fig = ax.figure
    rend = renderer(fig)
    frame = ax.get_window_extent(rend)
    px = fig.dpi / 72.0
    from matplotlib.text import Text
    from matplotlib.transforms import Bbox

    marks = []
    for x, y in [*points, *others]:
        cx, cy = ax.transData.transform((x, y))
        marks.append(Bbox.from_extents(cx - 2 * px, cy - 2 * px, cx + 2 * px, cy + 2 * px))
    taken = marks
    placed = []
    dirs = [(1, 1), (-1, 1), (1, -1), (-1, -1), (1, 0), (-1, 0), (0, 1), (0, -1)]
    for (x, y), text in zip(points, [clip_label(t) for t in texts], strict=True):
        done = False
        for ring, r in enumerate((4.0, 9.0, 16.0, 26.0, 38.0)):
            for dx, dy in dirs:
                norm = math.hypot(dx, dy)
                ox, oy = r * dx / norm, r * dy / norm
                ha = "left" if dx > 0 else ("right" if dx < 0 else "center")
                va = "bottom" if dy > 0 else ("top" if dy < 0 else "center")
                arrow = {"arrowstyle": "-", "color": "0.55", "linewidth": 0.4, "shrinkA": 0, "shrinkB": 2} \
                    if ring >= 2 else None
                t = ax.annotate(text, (x, y), xytext=(ox, oy), textcoords="offset points", ha=ha, va=va,
                                fontsize=fontsize, arrowprops=arrow, annotation_clip=False, parse_math=False)
                t.update_positions(rend)
                bb = Text.get_window_extent(t, rend)  # the text's own box, without the leader line
                inside = (bb.x0 >= frame.x0 and bb.x1 <= frame.x1 and bb.y0 >= frame.y0 and bb.y1 <= frame.y1)
                if inside and not _overlaps(bb, taken):
                    taken.append(bb)
                    placed.append(t)
                    done = True
                    break
                t.remove()
            if done:
                break
    return placed


def _legend_top(fig, handles, names):
    fig.legend(handles, names, fontsize=7, frameon=False, loc="upper center", ncols=len(names),
               bbox_to_anchor=(0.5, 1.0), borderaxespad=0.2)


def _clipped_interval(v, c):
    """Estimate and interval of a Sobol index, clipped to [0, 1] (arrays)."""
    shown = np.clip(v, 0.0, 1.0)
    lo = np.clip(v - c, 0.0, 1.0)
    hi = np.clip(v + c, 0.0, 1.0)
    return shown, np.maximum(shown - lo, 0.0), np.maximum(hi - shown, 0.0)


def _upper(values, floor: float = 0.1) -> float:
    """The right end of an index axis: the largest value shown, rounded up to a tenth, in [floor, 1]."""
    hi = float(np.nanmax(np.r_[values, 0.0]))
    return min(1.0, max(floor, math.ceil(hi * 1.04 * 10.0 - 1e-9) / 10.0))


def sobol_bars(mode: str, entries: dict, labels: dict, top: int = 10):
    """Ranked total (ST) and first-order (S1) Sobol indices with their bootstrap intervals,
    one panel per reliable output; diamonds mark the linear (RSS) shares. Estimates and
    intervals are clipped to [0, 1] (the tables mark the clipped ones)."""
    outs = shown_outputs(entries)
    fig, axes = _panels(len(outs))
    for ax, out in zip(axes, outs, strict=True):
        e_out = entries[out]
        floor = e_out.get("noise_floor", 0.0)
        rank = e_out["ranking"][:top]
        y = np.arange(len(rank))[::-1]

        def arr(key, rank=rank, floor=floor):
            a = np.array([np.nan if e[key] is None else e[key] for e in rank], dtype=float)
            return np.where(np.abs(a) <= floor, 0.0, a)

        st, stl, sth = _clipped_interval(arr("ST"), arr("ST_conf"))
        s1, s1l, s1h = _clipped_interval(arr("S1"), arr("S1_conf"))
        color = mode_color(mode)  # colours mean modes; ST full, S1 a lighter shade of the same
        ax.barh(y + 0.19, st, height=0.38, color=color, label="total ST")
        ax.errorbar(st, y + 0.19, xerr=[stl, sth], fmt="none", ecolor="black", capsize=1.5, linewidth=0.6)
        ax.barh(y - 0.19, s1, height=0.38, color=color, alpha=0.4, label="first-order S1")
        ax.errorbar(s1, y - 0.19, xerr=[s1l, s1h], fmt="none", ecolor="black", capsize=1.5, linewidth=0.6)
        lin = [e.get("linear_share") for e in rank]
        if any(v is not None for v in lin):
            ax.plot([np.nan if v is None else v for v in lin], y, "D", color="black", markersize=3,
                    label="linear share")
        ax.set_yticks(y, [labels.get(e["input"], e["input"]) for e in rank], fontsize=6.5)
        ax.set_ylim(-0.6, len(rank) - 0.4)
        ax.set_xlim(0.0, _upper(np.r_[st + sth, s1 + s1h, [v for v in lin if v is not None]]))
        ax.set_title(f"{mode}: {output_label(out)}", fontsize=7.5)
        ax.set_xlabel("Sobol index", fontsize=7)
        _style(ax, numeric_y=False)
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.grid(False, axis="y")
    if outs:
        handles, names = axes[0].get_legend_handles_labels()
        for ax in axes[1:]:  # the linear share may appear in a later panel only
            for h, n in zip(*ax.get_legend_handles_labels(), strict=True):
                if n not in names:
                    handles, names = [*handles, h], [*names, n]
        _legend_top(fig, handles, names)
    return fig


def _morris_bars(ax, rank, mu, conf, labels, top, color):
    """μ* ranking as bars: for an output whose σ is 0 for every input."""
    k = min(top, len(rank))
    y = np.arange(k)[::-1]
    ax.barh(y, mu[:k], height=0.6, color=color)
    ax.errorbar(mu[:k], y, xerr=conf[:k], fmt="none", ecolor="black", capsize=1.5, linewidth=0.6)
    ax.set_yticks(y, [labels.get(e["input"], e["input"]) for e in rank[:k]], fontsize=6.5)
    ax.set_ylim(-0.6, k - 0.4)
    ax.set_xlim(0.0, float(np.nanmax(mu[:k] + conf[:k])) * 1.08 or 1.0)
    ax.grid(False, axis="y")


def morris_plot(mode: str, entries: dict, labels: dict, units: dict, annotate: int = 5, top: int = 10):
    """Morris μ* against σ per reliable output, with μ*'s bootstrap interval; the top inputs
    named. Values at or below the output's noise floor are 0. An output whose σ is 0 for
    every input (linear in the inputs) is shown as its μ* ranking in bars, and says so; a
    σ axis far shorter than the μ* axis says by how much."""
    outs = shown_outputs(entries)
    fig, axes = _panels(len(outs), height_per_row=70.0, top=12.0)
    for ax, out in zip(axes, outs, strict=True):
        e_out = entries[out]
        rank = e_out["ranking"]
        f, unit = units.get(out, (1.0, ""))
        floor = f * e_out.get("noise_floor", 0.0)

        def arr(key, rank=rank, f=f, floor=floor):
            a = f * np.array([np.nan if e[key] is None else e[key] for e in rank], dtype=float)
            return np.where(np.abs(a) <= floor, 0.0, a)

        mu, conf, sig = arr("mu_star"), arr("mu_star_conf"), arr("sigma")
        u = f" ({unit})" if unit else ""
        title = f"{mode}: {output_label(out)}"
        if not np.any(sig > 0):
            _morris_bars(ax, rank, mu, conf, labels, top, mode_color(mode))
            ax.set_title(f"{title}\nσ = 0 for every input: linear, no interactions", fontsize=7)
            ax.set_xlabel(f"μ*{u}", fontsize=7)
            _style(ax, numeric_y=False)
            from matplotlib.ticker import MaxNLocator

            ax.xaxis.set_major_locator(MaxNLocator(5))
            continue
        ax.errorbar(mu, sig, xerr=conf, fmt="o", markersize=2.5, color=mode_color(mode), ecolor="0.6",
                    linewidth=0.6)
        xhi = float(np.nanmax(mu + conf)) * 1.1
        yhi = float(np.nanmax(sig)) * 1.25
        ax.set_xlim(0, xhi)
        ax.set_ylim(0, yhi)
        ax.plot([0, xhi], [0, xhi], color="0.5", linewidth=0.6, linestyle=":")  # σ = μ*; clipped to the frame
        ratio = float(np.nanmax(sig) / np.nanmax(mu)) if np.nanmax(mu) > 0 else np.inf
        if ratio < 0.1:  # the σ axis is magnified: say so
            title += f"\nσ ≤ {sig3(ratio)}·max μ*: nearly linear"
        ax.set_title(title, fontsize=7)
        ax.set_xlabel(f"μ*{u}", fontsize=7)
        ax.set_ylabel(f"σ{u}", fontsize=7)
        _style(ax)
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.yaxis.set_major_locator(MaxNLocator(5))
        k = min(annotate, len(rank))
        place_labels(ax, list(zip(mu[:k], sig[:k], strict=True)),
                     [labels.get(e["input"], e["input"]) for e in rank[:k]], fontsize=6.0,
                     others=list(zip(mu[k:], sig[k:], strict=True)))
    return fig


def convergence(mode: str, out: str, entry: dict, labels: dict, top: int = 5):
    """Total indices of the top inputs at N/8, N/4, N/2, N with their intervals, within [0, 1]."""
    fig = _figure(170, 62)
    ax = _grid(fig, left=16.0, right=44.0, top=6.0)[0, 0]
    conv = entry["convergence"]
    order = entry["input_order"]
    floor = entry.get("noise_floor", 0.0)
    ns = np.array([c["N"] for c in conv])
    highs = []
    for i, e in enumerate(entry["ranking"][:top]):
        j = order.index(e["input"])
        st = np.array([np.nan if c["ST"][j] is None else c["ST"][j] for c in conv], dtype=float)
        ci = np.array([np.nan if c["ST_conf"][j] is None else c["ST_conf"][j] for c in conv], dtype=float)
        st = np.where(np.abs(st) <= floor, 0.0, st)
        shown, lo, hi = _clipped_interval(st, ci)
        # inputs told apart by marker and line style in the mode's colour: colours mean modes
        color = mode_color(mode)
        ax.plot(ns, shown, linestyle=("-", "--", ":", "-.", (0, (5, 1)))[i % 5], marker="osD^v"[i % 5], color=color,
                markersize=3, linewidth=1.0, label=labels.get(e["input"], e["input"]))
        ax.fill_between(ns, shown - lo, shown + hi, color=color, alpha=0.08, linewidth=0)
        highs.append(shown + hi)
    ax.set_xscale("log", base=2)
    ax.set_xticks(ns, [str(n) for n in ns])
    ax.minorticks_off()
    ax.set_ylim(0.0, _upper(np.concatenate(highs) if highs else np.r_[1.0]))
    ax.set_xlabel("base samples N", fontsize=7.5)
    ax.set_ylabel(f"total index ST of {output_label(out)}", fontsize=7.5)
    ax.set_title(f"{mode}: convergence", fontsize=7.5)
    _style(ax, numeric_x=False)
    ax.legend(fontsize=6.5, frameon=False, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return fig
