"""The results table of an accuracy study, in the paper's form: one row per mode."""

from __future__ import annotations

import numpy as np

from ..quantities import INDEX_SYMBOL, upper_label
from .layout import Summary, Table

__all__ = ["accuracy_summary", "capability_table", "few_rotors_warning", "FEW_ROTORS", "fmt_interval", "fmt_mm", "fmt_pct",
           "adaptive_line", "adaptive_cap_warning", "fmt_delta"]


#: Below this many rotors the tails (U95, p99.865, ppm) and the qualified rate's interval mean little.
FEW_ROTORS = 1000


def few_rotors_warning(samples: int) -> str:
    return (f"warning: only {samples:,} rotors; U95, the percentile Ppu and the nonconforming ppm rest on the tail "
            f"of the distribution and are not meaningful below about {FEW_ROTORS:,} rotors")


def fmt_mm(v: float) -> str:
    return f"{v:.4f}"


def fmt_pct(v: float | None, digits: int = 1) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def fmt_interval(value: float, lo: float | None, hi: float | None, digits: int = 1, most: int = 4,
                 thousands: bool = False) -> str:
    """``value (lo–hi)`` with the fewest decimals (from ``digits`` up to ``most``) at which the
    interval does not collapse: its ends differ from each other and from the value where they
    differ at all. An end that is None (too few values for a bound at this confidence) reads
    ``no bound``; ``thousands`` groups digits with commas (ppm)."""
    sep = "," if thousands else ""
    tie = 1e-9 * max(1.0, abs(value))  # an end that is the value up to rounding (a Wilson bound at 0 or n)
    d = digits
    for d in range(digits, most + 1):
        a, b, c = (f"{v:{sep}.{d}f}" if v is not None else None for v in (lo, value, hi))
        if ((lo is None or a != b or abs(lo - value) <= tie)
                and (hi is None or b != c or abs(hi - value) <= tie)):
            break
    ends = ["no bound" if v is None else f"{v:{sep}.{d}f}" for v in (lo, hi)]
    return f"{value:{sep}.{d}f} ({ends[0]}–{ends[1]})"


#: The checked quantities of an adaptive run (results.json adaptive.modes.*.two_s), in words.
_QUANTITY = {"mean": "mean", "std": "SD", "low": "interval low end", "high": "U95"}


def fmt_delta(d: float) -> str:
    """A numerical tolerance ½ × 10^l as written: 0.00005, not 5e-05."""
    return np.format_float_positional(d, trim="-")


def _worst(a: dict) -> str:
    w = a.get("worst")
    if not w:
        return ""
    index = w["index"].removesuffix("_mm")
    delta = a["modes"][w["mode"]][w["index"]]["delta"]
    return (f"largest 2·s/δ {w['ratio']:.2f} ({w['mode']}, {_QUANTITY[w['quantity']]} of "
            f"{INDEX_SYMBOL.get(index, index)}, δ = {fmt_delta(delta)} mm)")


def adaptive_line(res: dict) -> str | None:
    """One line on an adaptive run (results.json ``adaptive``): the rule, the blocks, what stopped it."""
    a = res.get("adaptive")
    if not a:
        return None
    r = a["rule"]
    hw = r["qualified_half_width"]
    text = (f"adaptive (JCGM 101:2008 7.9, n_dig = {r['significant_digits']}"
            + (f", qualified rate ±{100 * hw:g} %" if hw is not None else "")
            + f", cap {r['max_samples']:,}): {a['blocks']} blocks of {a['block_rotors']:,} = {a['samples']:,} rotors; ")
    if a["capped"]:
        return text + "STOPPED AT THE CAP before the tolerances were met; " + _worst(a)
    rules = " and ".join({"numerical_tolerance": "2·s ≤ δ", "qualified_half_width": "qualified half-width"}[k]
                         for k in a.get("limiting_rule") or [])
    return text + f"stopped when every rule held (met last: {rules}); " + _worst(a)


def adaptive_cap_warning(res: dict) -> str:
    """The warning of an adaptive run that its cap stopped before its tolerances were met."""
    a = res["adaptive"]
    r = a["rule"]
    unmet = [m for m, v in a["modes"].items() if not v["qualified_rate"]["met"]]
    numerical = [f"{m} {INDEX_SYMBOL.get(i.removesuffix('_mm'), i)}" for m, v in a["modes"].items()
                 for i in ("max_gap_mm", "std_gap_mm") if not v[i]["met"]]
    parts = []
    if numerical:
        parts.append("2·s > δ for " + ", ".join(numerical) + " (" + _worst(a) + ")")
    if unmet:
        parts.append(f"qualified-rate half-width above ±{100 * r['qualified_half_width']:g} % for " + ", ".join(unmet))
    return (f"warning: the adaptive run stopped at its cap, adaptive.max_samples = {r['max_samples']:,} "
            f"({a['blocks']} blocks, {a['samples']:,} rotors), before its tolerances were met: " + "; ".join(parts)
            + "; the results carry fewer significant digits than asked (raise adaptive.max_samples or lower "
              "adaptive.significant_digits)")


def _ppu(v) -> str:
    return "—" if v is None else f"{v:.2f}"


def capability_table(res: dict) -> Table | None:
    """Nonconforming ppm (interval), Ppu by both methods and U95 of max(Δ) (interval), per mode."""
    rows = []
    for name, st in res["modes"].items():
        c = st.get("capability")
        if not c:
            return None
        m = st["max_gap_mm"]
        lo, hi = c["nonconforming_ppm_ci"]
        u = m["upper"]
        u_ci = m.get("upper_ci")
        rows.append((name, fmt_interval(c["nonconforming_ppm"], lo, hi, digits=0, most=2, thousands=True),
                     _ppu(c["ppu_normal"]), _ppu(c["ppu_percentile"]),
                     fmt_mm(u) if not u_ci else fmt_interval(u, u_ci[0], u_ci[1], digits=4, most=6)))
    conf = f"{100 * res['confidence']:g} %"
    return Table(("mode", f"nonconforming ppm ({conf} CI)", "Ppu normal", "Ppu pct.", f"U95 max(Δ) mm ({conf} CI)"),
                 rows, title=f"capability against USL = {res['threshold_mm']:g} mm (max(Δ); Ppu pct. = "
                             "(USL − median)/(p99.865 − median))")


def accuracy_summary(res: dict) -> Summary:
    """Mean, upper limit, declines, qualified rate and shape per mode, from ``results.json`` content."""
    header = ("mode", "mean max(Δ)", "decl.%", "U95 max(Δ)", "decl.%", "mean σ(Δ)", "decl.%", "U95 σ(Δ)",
              "decl.%", "qualified % (CI)", "skew", "ex.kurt")
    rows = []
    for name, st in res["modes"].items():
        m, d = st["max_gap_mm"], st["std_gap_mm"]
        lo, hi = st["qualified_rate_ci"]
        rows.append((
            name,
            fmt_mm(m["mean"]), fmt_pct(m["decline_mean_pct"]), fmt_mm(m["upper"]), fmt_pct(m["decline_upper_pct"]),
            fmt_mm(d["mean"]), fmt_pct(d["decline_mean_pct"]), fmt_mm(d["upper"]), fmt_pct(d["decline_upper_pct"]),
            fmt_interval(100 * st["qualified_rate"], 100 * lo, 100 * hi),
            f"{m['skewness']:.2f}", f"{m['excess_kurtosis']:.2f}",
        ))
    model = res["model"]
    upper = upper_label(res["upper_limit"], res["confidence"])
    blocks = [
        f"{res['samples']:,} rotors, seed {res['seed']}; gaps in mm ({model['gap']} gap, {model['measuring_points']} "
        f"points, R = {model['radius_mm']:g} mm); U95 = {upper}; qualified: max(Δ) ≤ {res['threshold_mm']:g} mm; "
        f"decline vs none; skew/ex.kurt of max(Δ)",
        Table(header, rows),
    ]
    if res["samples"] < FEW_ROTORS:
        blocks.append(few_rotors_warning(res["samples"]))
    if res.get("adaptive"):
        blocks.append(adaptive_line(res))
        if res["adaptive"]["capped"]:
            blocks.append(adaptive_cap_warning(res))
    cap = capability_table(res)
    if cap is not None:
        blocks += ["", cap]
    bad = {n: st["out_of_limits"] for n, st in res["modes"].items() if st.get("out_of_limits")}
    if bad:
        blocks.append("warning: NC commands outside the joint limits: " + ", ".join(f"{n}: {c}" for n, c in bad.items()))
    return Summary(res["study"]["title"], blocks)
