"""Plain-text rendering of results: the paper's table, one row per mode."""

from __future__ import annotations

__all__ = ["results_table", "fmt_mm", "fmt_pct"]


def fmt_mm(v: float) -> str:
    return f"{v:.4f}"


def fmt_pct(v: float | None, digits: int = 1) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def results_table(result) -> str:
    """The results table (mean, upper limit, declines, qualified rate, shape)."""
    s = result.study
    head = [
        ("mode", "<"), ("mean max(Δ)", ">"), ("decl.%", ">"), ("U95 max(Δ)", ">"), ("decl.%", ">"),
        ("mean σ(Δ)", ">"), ("decl.%", ">"), ("U95 σ(Δ)", ">"), ("decl.%", ">"),
        ("qualified % (CI)", ">"), ("skew", ">"), ("ex.kurt", ">"),
    ]
    rows = []
    for name, st in result.statistics.items():
        m, d = st.max_gap_mm, st.std_gap_mm
        lo, hi = st.qualified_rate_ci
        rows.append([
            name,
            fmt_mm(m.mean), fmt_pct(m.decline_mean_pct), fmt_mm(m.upper_95), fmt_pct(m.decline_upper_pct),
            fmt_mm(d.mean), fmt_pct(d.decline_mean_pct), fmt_mm(d.upper_95), fmt_pct(d.decline_upper_pct),
            f"{100 * st.qualified_rate:.1f} ({100 * lo:.1f}–{100 * hi:.1f})",
            f"{m.skewness:.2f}", f"{m.excess_kurtosis:.2f}",
        ])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, (h, _) in enumerate(head)]

    def line(cells):
        return "  ".join(f"{c:{a}{w}}" for c, (_, a), w in zip(cells, head, widths, strict=True))

    from .statistics import upper_label

    upper = upper_label(s.upper, s.confidence)
    out = [
        f"{s.title}",
        f"{s.samples:,} rotors, seed {s.seed}; gaps in mm ({s.options.gap} gap, {s.scenario.circle.n_points} points, "
        f"R = {s.scenario.circle.radius:g} mm); U95 = {upper}; qualified: max(Δ) ≤ {s.threshold:g} mm; "
        f"decline vs none; skew/ex.kurt of max(Δ)",
        line([h for h, _ in head]),
        line(["-" * w for w in widths]),
        *(line(r) for r in rows),
    ]
    bad = {n: st.out_of_limits for n, st in result.statistics.items() if st.out_of_limits}
    if bad:
        out.append("warning: NC commands outside the joint limits: " + ", ".join(f"{n}: {c}" for n, c in bad.items()))
    return "\n".join(out)
