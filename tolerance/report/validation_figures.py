"""Figures of a validation report: measured against simulated means, declines and distributions.

Each function returns a :class:`matplotlib.figure.Figure` built from ``validation.json``
content (and the measured and simulated max(Δ) the report loads beside it).
"""

from __future__ import annotations

import numpy as np

from .plotting import figure as _figure
from .plotting import grid as _grid
from .plotting import mode_color
from .plotting import style as _style

__all__ = ["validation_means", "validation_declines", "validation_ecdf"]


def validation_means(groups: dict):
    """Measured mean (with its t-interval) against the simulated mean per group, for
    max(Δ) and σ(Δ), with the deviation rates (the paper's Fig. 9)."""
    names = list(groups)
    fig = _figure(170, 70)
    axes = _grid(fig, 1, 2, top=6.0, wgap=18.0).ravel()
    x = np.arange(len(names))
    for ax, (key, label) in zip(axes, (("max_gap_mm", "max(Δ)"), ("std_gap_mm", "σ(Δ)")), strict=True):
        meas = np.array([groups[g][key]["measured"]["mean"] for g in names])
        ci = np.array([groups[g][key]["measured"]["mean_ci"] for g in names])
        sim = np.array([groups[g][key]["simulated"]["mean"] for g in names])
        colors = [mode_color(g) for g in names]  # a group is a compensation mode: its colour
        ax.bar(x - 0.18, sim, width=0.36, color="white", edgecolor=colors, hatch="////", linewidth=0.8,
               label="simulated mean")
        ax.bar(x + 0.18, meas, width=0.36, color=colors, alpha=0.85, label="measured mean")
        ax.errorbar(x + 0.18, meas, yerr=[meas - ci[:, 0], ci[:, 1] - meas], fmt="none", ecolor="black",
                    capsize=2.5, linewidth=0.8)
        for xi, g in zip(x, names, strict=True):
            dev = 100 * groups[g][key]["deviation_rate"]
            top = max(ci[list(names).index(g), 1], sim[list(names).index(g)])
            ax.annotate(f"{dev:.1f} %", (xi, top), xytext=(0, 3), textcoords="offset points", ha="center", fontsize=6.5)
        ax.set_xticks(x, names, fontsize=8)
        ax.set_ylabel(f"mean {label} (mm)", fontsize=8)
        ax.set_ylim(0, 1.18 * float(max(ci[:, 1].max(), sim.max())))
        _style(ax, numeric_x=False)
    axes[0].legend(fontsize=7, frameon=False, loc="upper right")
    return fig


def validation_declines(groups: dict, reference: str):
    """Decline rates against the reference group, measured and simulated."""
    names = [g for g in groups if "decline_measured_pct" in groups[g]["max_gap_mm"]]
    fig = _figure(170, 58)
    ax = _grid(fig, top=9.0)[0, 0]
    x = np.arange(len(names))
    # greys and hatches: colours mean modes in every figure, so the four series get none
    series = [("max_gap_mm", "decline_simulated_pct", "simulated, max(Δ)", "#525252", ""),
              ("max_gap_mm", "decline_measured_pct", "measured, max(Δ)", "#bdbdbd", ""),
              ("std_gap_mm", "decline_simulated_pct", "simulated, σ(Δ)", "#525252", "////"),
              ("std_gap_mm", "decline_measured_pct", "measured, σ(Δ)", "#bdbdbd", "////")]
    w = 0.8 / len(series)
    for k, (key, field, label, color, hatch) in enumerate(series):
        ax.bar(x + (k - 1.5) * w, [groups[g][key][field] for g in names], width=w, color=color, hatch=hatch,
               edgecolor="white", linewidth=0.5, label=label)
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylabel(f"decline of the mean vs {reference} (%)", fontsize=8)
    ax.legend(fontsize=6.5, frameon=False, ncols=4, loc="upper center", bbox_to_anchor=(0.5, 1.2))
    _style(ax, numeric_x=False)
    return fig


def validation_ecdf(measured: dict, simulated: dict | None, threshold: float):
    """Empirical CDFs of max(Δ): measured dockings (steps) against the simulation, whose
    ``simulated[group]`` are its quantiles at (i + ½)/n."""
    names = list(measured)
    ncol = min(4, len(names))
    nrow = -(-len(names) // ncol)
    fig = _figure(170, 52 * nrow)
    axes = _grid(fig, nrow, ncol, left=13.0, wgap=8.0, top=5.0).ravel()
    hi = max(float(np.max(measured[g])) for g in names) * 1.15
    for i, (ax, g) in enumerate(zip(axes, names, strict=False)):
        x = np.sort(np.asarray(measured[g]))
        ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", color=mode_color(g), linewidth=1.2,
                label="measured")
        if simulated is not None and g in simulated:
            q = np.asarray(simulated[g])
            ax.plot(q, (np.arange(q.size) + 0.5) / q.size, color="black", linestyle="--", linewidth=0.8, label="simulated")
        ax.axvline(threshold, color="#b22222", linestyle="--", linewidth=0.8)
        ax.set_xlim(0, max(hi, 1.05 * threshold))
        ax.set_ylim(0, 1)
        ax.set_title(g, fontsize=7.5)
        ax.set_xlabel("max(Δ) (mm)", fontsize=7)
        if i % ncol == 0:
            ax.set_ylabel("cumulative fraction", fontsize=7)
        _style(ax)
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(4))
    for ax in axes[len(names):]:
        ax.set_axis_off()
    axes[0].legend(fontsize=6, frameon=False, loc="lower right")
    return fig
