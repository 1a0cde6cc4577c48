"""Figures of an allocation report: the cost/target trade-off, its Pareto front, the contributors, the change
per variable. Colours mean modes only (:func:`~.plotting.mode_color`); other series are told apart by
greys, hatches and markers, and every caption says which."""

from __future__ import annotations

import numpy as np

from .plotting import figure, grid, mode_color, style

__all__ = ["tradeoff_curves", "contributors", "tolerance_changes", "pareto_front"]


def _geomean_ratio(point: dict, variables: list[dict], prefix: tuple[str, ...]) -> float | None:
    start = {v["name"]: v["start"] for v in variables}
    r = [point["tolerances"][n]["value"] / start[n] for n in point["tolerances"]
         if not n.startswith(prefix)]
    return float(np.exp(np.mean(np.log(r)))) if r else None


def tradeoff_curves(alloc: dict):
    """Left: least cost against the target qualified rate, per mode. Right: how far the
    static D-H tolerances relax (geometric mean of allocated/start) at each target."""
    pts = alloc["tradeoff"]
    modes = list(dict.fromkeys(p["mode"] for p in pts))
    targets = sorted({p["target"] for p in pts})
    fig = figure(170, 72)
    ax, ax2 = grid(fig, 1, 2, top=6.0, wgap=20.0, left=16.0).ravel()
    x = np.arange(len(targets))
    for mode in modes:
        color = mode_color(mode)
        row = {p["target"]: p for p in pts if p["mode"] == mode}
        cost = [row[t]["cost"] if row.get(t) and row[t]["feasible"] else np.nan for t in targets]
        ax.plot(x, cost, marker="o", color=color, linewidth=1.2, markersize=4, label=mode)
        for xi, t in zip(x, targets, strict=True):
            if row.get(t) and not row[t]["feasible"]:
                ax.annotate("infeasible", (xi, ax.get_ylim()[1]), fontsize=6, color=color, ha="center")
            elif row.get(t) and not (row[t]["passed"] and row[t].get("converged", True)):
                ax.plot([xi], [row[t]["cost"]], marker="x", color="black", markersize=6)
        relax = [_geomean_ratio(row[t], alloc["variables"], ("drive.", "identification")) if row.get(t) and
                 row[t]["feasible"] else np.nan for t in targets]
        ax2.plot(x, relax, marker="s", color=color, linewidth=1.2, markersize=3.5, label=mode)
    for a in (ax, ax2):
        a.set_xticks(x, [f"{100 * t:g} %" for t in targets], fontsize=7)
        a.set_xlabel("target qualified rate", fontsize=8)
        style(a, numeric_x=False)
    ax.set_ylabel("least cost (cost units)", fontsize=8)
    ax.legend(fontsize=7, frameon=False, title="mode", title_fontsize=7)
    ax2.set_yscale("log")
    ax2.axhline(1.0, color="0.4", linewidth=0.7, linestyle="--")
    ax2.set_ylabel("static tolerances: allocated / start\n(geometric mean)", fontsize=8)
    return fig


def contributors(alloc: dict, top: int = 12):
    """Share of the gap variance per design variable at the allocated tolerances, per mode."""
    per = alloc["contributions"]
    modes = list(per)
    fig = figure(170, 12 + 5.2 * top * len(modes) / max(1, len(modes)) + 8)
    axes = grid(fig, 1, len(modes), left=44.0, wgap=46.0, top=6.0, bottom=12.0).ravel()
    for ax, mode in zip(axes, modes, strict=True):
        fixed = [kv for kv in per[mode].items() if kv[0].startswith("fixed part")]
        rest = sorted((kv for kv in per[mode].items() if not kv[0].startswith("fixed part")), key=lambda kv: -kv[1])
        items = (rest[:top - len(fixed)] + fixed)[::-1] if fixed else rest[:top][::-1]  # the fixed part always drawn
        items = sorted(items, key=lambda kv: kv[1])
        names = [k for k, _ in items]
        vals = np.array([v for _, v in items])
        colors = ["#bdbdbd" if n.startswith("fixed part") else "#525252" for n in names]  # greys: colours mean modes
        ax.barh(np.arange(len(names)), 100 * vals, color=colors, height=0.7)
        ax.set_yticks(np.arange(len(names)), names, fontsize=6.5)
        for y, v in enumerate(vals):
            ax.annotate(f"{100 * v:.1f} %", (100 * v, y), xytext=(2, 0), textcoords="offset points",
                        va="center", fontsize=6)
        ax.set_xlim(0, 100 * float(vals.max()) * 1.25 if vals.size else 1)
        ax.set_xlabel(f"share of the gap variance, {mode} (%)", fontsize=7.5)
        style(ax, numeric_y=False)
    return fig


def tolerance_changes(alloc: dict):
    """Allocated over start tolerance per design variable (log scale), bounds hit marked."""
    var = alloc["variables"]
    fig = figure(170, 78)
    ax = grid(fig, 1, 1, bottom=30.0, left=16.0)[0, 0]
    ratio = np.array([v["allocated"] / v["start"] for v in var])
    x = np.arange(len(var))
    colors = ["#525252" if r >= 1 else "#bdbdbd" for r in ratio]  # greys and hatches: colours mean modes
    ax.bar(x, ratio - 1.0, color=colors, hatch=["" if r >= 1 else "////" for r in ratio], edgecolor="0.35",
           linewidth=0.4, width=0.7, bottom=1.0)  # from 1: looser up, tighter down
    ax.set_ylim(min(0.8, float(ratio.min()) / 1.3), max(1.25, float(ratio.max()) * 1.3))
    at_bound = [i for i, v in enumerate(var) if v.get("at_bound")] if any("at_bound" in v for v in var) else [
        i for i, v in enumerate(var) if any(abs(v["allocated"] - b) <= 1e-3 * max(1e-12, b) for b in v["bounds"])]
    ax.plot(at_bound, ratio[at_bound], linestyle="none", marker="v", color="black", markersize=3.5,
            label="at a bound")
    ax.set_yscale("log")
    ax.axhline(1.0, color="0.3", linewidth=0.8)
    ax.set_xticks(x, [v["name"] for v in var], rotation=70, ha="right", fontsize=6)
    ax.set_ylabel("allocated / start tolerance", fontsize=8)
    ax.legend(fontsize=7, frameon=False, loc="upper left")
    style(ax, numeric_x=False, numeric_y=False)
    return fig


def pareto_front(alloc: dict):
    """Least cost against the target, every mode: Pareto-optimal points filled, dominated ones open, points
    their verification does not show crossed, the main allocation starred."""
    pts = [p for p in alloc["tradeoff"] if p["feasible"] and p.get("cost") is not None]
    fig = figure(170, 70)
    ax = grid(fig, 1, 1, top=6.0, left=16.0, right=40.0)[0, 0]
    for mode in dict.fromkeys(p["mode"] for p in alloc["tradeoff"]):
        color = mode_color(mode)
        row = sorted((p for p in pts if p["mode"] == mode), key=lambda p: p["target"])
        x = [100 * p["target"] for p in row]
        ax.plot(x, [p["cost"] for p in row], color=color, linewidth=1.0, label=mode)
        for p in row:
            filled = bool(p.get("pareto"))
            ax.plot([100 * p["target"]], [p["cost"]], marker="o", markersize=5, color=color,
                    markerfacecolor=color if filled else "white", linestyle="none")
            if not (p["passed"] and p.get("converged", True)):
                ax.plot([100 * p["target"]], [p["cost"]], marker="x", color="black", markersize=6, linestyle="none")
            if p.get("headline"):
                ax.plot([100 * p["target"]], [p["cost"]], marker="*", color="black", markersize=9, linestyle="none")
    front = sorted((p for p in pts if p.get("pareto")), key=lambda p: p["target"])
    if front:
        ax.step([100 * p["target"] for p in front], [p["cost"] for p in front], where="post", color="0.5",
                linewidth=0.8, linestyle=":", label="Pareto front")
    ax.set_xlabel("target qualified rate (%)", fontsize=8)
    ax.set_ylabel(f"least cost ({alloc.get('cost_unit', 'cost units')})", fontsize=8)
    ax.legend(fontsize=7, frameon=False, loc="upper left", bbox_to_anchor=(1.02, 1.0), title="mode",
              title_fontsize=7)
    style(ax)
    return fig
