"""The validation report: context and figures of a validation result (``validation.json``)."""

from __future__ import annotations

from ..summaries.validation import CRITERION_NAMES as _CRIT
from ..summaries.validation import (
    VERDICT_LABELS,
    interpretation,
    overall_verdict,
    streamed_note,
    verdict_text,
)
from . import validation_figures as VF
from .formatting import kv
from .plotting import to_svg

__all__ = ["validation_context", "validation_figures"]


def _p(t: dict | None, key: str) -> str:
    if not t or key not in t:
        return "—"
    def fmt(p: float) -> str:
        return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"

    p = t[key]["pvalue"]
    text = fmt(p)
    if t[key].get("pvalue_capped"):
        text = ("≤" if p <= 0.001 else "≥") + text
    elif "pvalue_bounds" in t[key] and (lo := fmt(t[key]["pvalue_bounds"][0])) != text:
        text = f"{lo}–{text}"  # bracketed by the streamed histogram
    return text


def validation_context(val: dict, figures: list[dict]) -> dict:
    s = val["settings"]
    m = val["measurements"]
    sim = val["simulation"]
    glance = kv("Validation at a glance", [
        ("Measurements", f"{m['file']} ({m['dockings']} dockings, {m['points_per_docking']} points each; "
                         + ", ".join(f"{g}: {n}" for g, n in m["groups"].items()) + ")"),
        ("Simulation", f"{sim['samples']:,} rotors, seed {sim['seed']}, "
                       + ("simulated for this validation" if sim["source"] == "run" else f"from {sim['source']}")),
        ("Criteria", "; ".join(_CRIT[c] for c in s["criteria"])),
        ("Limits", f"deviation < {100 * s['deviation_max']:g} %, decline difference < {s['decline_deviation_max_pts']:g} "
                   f"points (over their {100 * s['confidence']:g} % intervals), qualified ≥ "
                   f"{100 * s['qualified_rate_min']:g} % (compensated groups; the one-sided "
                   f"{100 * s['confidence']:g} % Clopper–Pearson lower bound), TOST margin "
                   f"±{100 * s['equivalence_margin']:g} %, α = {s['alpha']:g}"),
        ("Verdict", overall_verdict(val)),
    ])
    tables = []
    for key, sym in (("max_gap_mm", "max(Δ)"), ("std_gap_mm", "σ(Δ)")):
        rows = []
        for g, e in val["groups"].items():
            v = e[key]
            me = v["measured"]
            q = e["qualified"]
            dec = ("—" if "decline_measured_pct" not in v else
                   f"{v['decline_measured_pct']:.1f} / {v['decline_simulated_pct']:.1f} ({v['decline_deviation_pts']:.1f})")
            row = [g, str(e["n"]), f"{me['mean']:.4f} ({me['mean_ci'][0]:.4f}–{me['mean_ci'][1]:.4f})",
                   f"{me['std']:.4f}", f"{v['simulated']['mean']:.4f}", f"{100 * v['deviation_rate']:.1f}", dec]
            if key == "max_gap_mm":
                row += [f"{100 * q['rate']:.1f} ({100 * q['bounds'][0]:.1f}–{100 * q['bounds'][1]:.1f}) / "
                        f"{100 * e['simulated_qualified_rate']:.1f}"]
            rows.append(row)
        header = ["group", "n", f"mean ({100 * s['confidence']:g} % t-CI) (mm)", "SD (mm)", "sim. mean (mm)",
                  "dev. (%)", "decline exp / sim (diff.) (%)"]
        if key == "max_gap_mm":
            header += [f"qualified exp (CP {100 * s['confidence']:g} % one-sided bounds) / sim (%)"]
        tables.append({"caption": f"Measured {sym} against the simulation, per group", "header": header, "rows": rows,
                       "kv": False, "left": 1, "note": ""})
    rows = []
    for g, e in val["groups"].items():
        row = [g]
        for key in ("max_gap_mm", "std_gap_mm"):
            t = e[key].get("tests")
            row += [_p(t, "ks"), _p(t, "anderson"), _p(t, "welch"), _p(t, "equivalence")]
        rows.append(row)
    if any(e["max_gap_mm"].get("tests") for e in val["groups"].values()):
        tables.append({"caption": "p-values of the tests against the simulated distribution",
                       "header": ["group"] + [f"{t} {sym}" for sym in ("max(Δ)", "σ(Δ)")
                                              for t in ("KS", "AD", "Welch", "TOST")],
                       "rows": rows, "kv": False, "left": 1, "note": ""})
    if (said := streamed_note(val)) and tables:
        tables[-1]["note"] = f"{tables[-1]['note']} {said[0].upper() + said[1:]}".strip()
    verdicts = [{"verdict": v["verdict"], "label": VERDICT_LABELS[v["verdict"]],
                 "css": v["verdict"].replace(" ", ""), "criterion": _CRIT[v["criterion"]], "group": v["group"],
                 "text": verdict_text(v, val)}
                for v in val["verdicts"]]
    ad_capped = any(e[k].get("tests", {}).get("anderson", {}).get("pvalue_capped")
                    for e in val["groups"].values() for k in ("max_gap_mm", "std_gap_mm"))
    return {
        "glance": glance,
        "comments": m.get("comments", []),
        "verdicts": verdicts,
        "verdict": val["verdict"],
        "interpretation": interpretation(val),
        "tables": tables,
        "figures": figures,
        "notes": (
            "Deviation = |measured − simulated| / simulated mean. Decline = 100·(1 − mean/mean of "
            f"{s['reference_group']}), measured and simulated. Qualified: max(Δ) ≤ {val['threshold_mm']:g} mm with "
            f"exact one-sided Clopper–Pearson bounds at {100 * s['confidence']:g} %; the verdict compares the lower "
            "one. Deviation and decline difference: a verdict is pass or fail only when the whole "
            f"{100 * s['confidence']:g} % interval (from the measured mean's t-interval; from Fieller's interval of "
            "the ratio of the means) lies on one side of the limit, else not shown. KS: two-sample Kolmogorov–Smirnov; AD: k-sample Anderson–Darling"
            + (" (scipy caps its p-value to [0.001, 0.25])" if ad_capped else "")
            + "; Welch: two-sample t-test without equal variances; TOST: two one-sided tests of the mean "
            f"difference within ±{100 * s['equivalence_margin']:g} % of the simulated mean (equivalent if p < α). KS, AD "
            "and Welch can show a difference (fail) but never agreement (not shown)."
        ),
    }


def validation_figures(val: dict) -> list[tuple[str, str, str, str]]:
    out = [("validation_means.svg", "Measured and simulated means",
            "Mean max(Δ) (left) and σ(Δ) (right) per group: simulated (light) and measured with its "
            f"{100 * val['settings']['confidence']:g} % t-interval; labels: deviation rates (cf. the paper's Fig. 9).",
            to_svg(VF.validation_means(val["groups"])))]
    ref = val["settings"]["reference_group"]
    if any("decline_measured_pct" in e["max_gap_mm"] for e in val["groups"].values()):
        out.append(("validation_declines.svg", "Decline rates",
                    f"Decline rates of the group means against {ref}, simulated and measured.",
                    to_svg(VF.validation_declines(val["groups"], ref))))
    if "_measured_max" in val:
        out.append(("validation_ecdf.svg", "Distributions",
                    "Empirical CDF of the measured max(Δ) per group (steps) against the simulated distribution; "
                    f"dashed: the threshold {val['threshold_mm']:g} mm.",
                    to_svg(VF.validation_ecdf(val["_measured_max"], val.get("_sim_quantiles"), val["threshold_mm"]))))
    return out
