"""The allocation report: context and figures of an allocation result (``allocation.json``).

Page 1 carries the verdict (PASS only when the verification shows the target and the optimiser
converged, :func:`~tolerance.analysis.allocation.rig_study.verdict`), the warnings (variables that no
requirement constrains), the convergence, the cost with its model and unit, and the drawing values;
the decision page follows (:mod:`.allocation_decision`)."""

from __future__ import annotations

from ..errors import ReportError
from ..summaries.allocation import UNIT_LABEL, verdict_of
from . import allocation_figures as AF
from .allocation_decision import decision_context
from .formatting import kv
from .plotting import to_svg

__all__ = ["allocation_context", "allocation_figures", "check_allocation"]


def _pct(v, digits: int = 2) -> str:
    return "—" if v is None else f"{100 * v:.{digits}f}"


def _ci(ci, digits: int = 2) -> str:
    return "—" if ci is None else f"{100 * ci[0]:.{digits}f}–{100 * ci[1]:.{digits}f}"


def _t(v: float, unit: str) -> str:
    return f"{v:.4g} {UNIT_LABEL[unit]}"


def check_allocation(a: dict) -> None:
    """Every value the report shows is present (else :class:`ReportError` naming it)."""
    for i, v in enumerate(a["variables"]):
        for k in ("name", "unit", "start", "allocated", "cost", "cost_start", "change_pct", "bounds"):
            if v.get(k) is None:
                raise ReportError(f"report: value variables[{i}].{k} is missing from the results (got None)")
    ver = a["verification"]
    for k in ("samples", "seed", "qualified_rate", "qualified_rate_ci"):
        if ver.get(k) is None:
            raise ReportError(f"report: value verification.{k} is missing from the results (got None)")


def _verdict(a: dict) -> tuple[str, str]:
    ver = a["verification"]
    lo = ver["qualified_rate_ci"][0]
    v = verdict_of(a)
    conv = a.get("convergence") or {}
    rounded = "" if not a.get("drawing") else " These are drawing values, verified as rounded."
    if v["passed"]:
        return "PASS", (f"the allocated tolerances reach the target: {_pct(ver['qualified_rate'])} % qualified in a fresh "
                        f"Monte Carlo of {ver['samples']:,} dockings, whose lower {100 * a['confidence']:g} % Wilson "
                        f"bound {_pct(lo)} % lies above {100 * a['target']:g} %; the optimiser "
                        f"{conv.get('short', 'converged')}.{rounded}")
    if ver["passed"]:  # shown, but not a least-cost result
        return "NOT SHOWN", (f"{v['reason']}. The verification itself shows {_pct(ver['qualified_rate'])} % qualified "
                             f"(lower bound {_pct(lo)} % against {100 * a['target']:g} %).")
    return "NOT SHOWN", (f"the fresh Monte Carlo does not show the target: {_pct(ver['qualified_rate'])} % qualified, "
                         f"lower bound {_pct(lo)} % against {100 * a['target']:g} %.")


def _glance(a: dict, verdict: str) -> dict:
    ver, base = a["verification"], a["baseline"]
    rec = a["optimiser_record"]
    unit = a.get("cost_unit", "cost units")
    rows = [
        ("Requirement", f"max(Δ) ≤ {a['threshold_mm']:g} mm in ≥ {100 * a['target']:g} % of the dockings, in "
                        f"{', '.join(a['modes'])}"),
        ("Method", f"{a['method']} on the {a['optimiser']} (common random numbers: {rec['crn_samples']:,} dockings; "
                   f"{rec['iterations']} iterations, {rec['evaluations']:,} evaluations)"),
    ]
    if a.get("convergence"):
        rows.append(("Convergence", a["convergence"]["text"]))
    rows.append(("Cost", f"{a['cost']:.4g} {unit} (start tolerances {a['start_cost']:.4g})"
                 + ("" if base is None else f"; baseline {base['cost']:.4g}, saving {base['saving_pct']:.1f} %")))
    if a.get("cost_model"):
        rows.append(("Cost model", f"{a['cost_model']}, in {unit}. {a.get('cost_note') or ''}".strip()))
    d = a.get("drawing")
    if d:
        rows.append(("Drawing values", f"{d['rule']}: the rounded set is the result and is what was verified "
                                       f"(cost {d['cost_before']:.4g} before rounding, {d['cost']:.4g} after)"
                     + ("" if d["rounded"] else f"; NOT rounded: {d['note']}")))
    rows += [
        ("Verification", f"{_pct(ver['qualified_rate'])} % qualified (Wilson {_ci(ver['qualified_rate_ci'])} %), "
                         f"{ver['samples']:,} fresh dockings, seed {ver['seed']}"),
        ("Verdict", verdict),
        ("Seed", f"{a['seed']}"),
    ]
    return kv("Allocation at a glance", rows)


def allocation_context(a: dict, figures: list[dict]) -> dict:
    """Template values of an allocation result (formatted strings)."""
    check_allocation(a)
    ver, base = a["verification"], a["baseline"]
    verdict, verdict_text = _verdict(a)
    modes = ", ".join(a["modes"])
    glance = _glance(a, verdict)
    inputs = {
        "caption": "Design variables and their cost models", "header": ["variable", "start ±", "bounds", "cost model"],
        "rows": [[v["name"], _t(v["start"], v["unit"]),
                  f"{v['bounds'][0]:.4g} … {v['bounds'][1]:.4g} {UNIT_LABEL[v['unit']]}", v.get("cost_model", "—")]
                 for v in a["variables"]],
        "kv": False, "left": 1,
        "note": (a.get("cost_note") or "")
        + " Start: each static error ±|its value in the rig file| (× static_scale), each drive its precision."
          " Static errors are drawn per docking from normal distributions with σ = t/k; the compensator knows them "
          "up to the identification error; the fixed part scatters as in the study.",
    }
    drawn = bool(a.get("drawing"))
    allocated = {
        "caption": "Allocated against start tolerances",
        "header": ["variable", "start ±", *(["optimum ±"] if drawn else []), "allocated ±", "change", "cost at start",
                   "cost"],
        "rows": [[v["name"], _t(v["start"], v["unit"]), *([_t(v["unrounded"], v["unit"])] if drawn else []),
                  _t(v["allocated"], v["unit"]), f"{v['change_pct']:+.0f} %", f"{v['cost_start']:.4g}",
                  f"{v['cost']:.4g}"] for v in a["variables"]],
        "kv": False, "left": 1,
        "note": f"Total cost {a['cost']:.4g} {a.get('cost_unit', 'cost units')} against {a['start_cost']:.4g} at the "
                "start tolerances." + (" Optimum: the optimiser's value; allocated: the drawing value, the result."
                                       if drawn else ""),
    }
    per_mode = ver.get("per_mode", {})
    verification = {
        "caption": "Verification on fresh dockings (docking model, compiled engine)",
        "header": ["tolerances", "mode", "qualified (%)", "Wilson CI (%)", "verdict"],
        "rows": [["allocated", m, _pct(o["qualified_rate"]), _ci(o["qualified_rate_ci"]),
                  "PASS" if o["passed"] else "NOT SHOWN"] for m, o in per_mode.items()]
        + ([] if base is None or base.get("qualified_rate") is None else
           [[f"baseline (×{base['scale']:.3g})", modes, _pct(base["qualified_rate"]), _ci(base["qualified_rate_ci"]),
             "PASS" if base["passed"] else "NOT SHOWN"]]),
        "kv": False, "left": 2,
        "note": (f"{ver['samples']:,} dockings drawn with seed {ver['seed']}, independent of the optimiser's draws. "
                 "PASS: the lower end of the interval reaches the target."),
    }
    tradeoff = _tradeoff_table(a)
    rec = a["optimiser_record"]
    notes = list(rec.get("notes", []))
    if a.get("convergence"):
        notes.insert(0, f"SLSQP: {a['convergence']['text']} (SciPy status {a['convergence'].get('status')}: "
                        f"{a['convergence'].get('message') or '—'})")
    for c in rec.get("surrogate_corrections", []):
        notes.append(f"surrogate check on the CRN draws: surrogate target {c['surrogate_target']:.6g}, surrogate rate "
                     f"{c['surrogate_rate']:.6g}, docking model {c['engine_rate']:.6g}")
    return {
        "glance": glance, "verdict": verdict, "verdict_text": verdict_text, "input_table": inputs,
        "allocated_table": allocated, "verification_table": verification, "tradeoff_table": tradeoff,
        "figures": figures, "notes": notes, "warnings": list(a.get("warnings") or []),
        "decision": decision_context(a),
    }


def _tradeoff_table(a: dict) -> dict | None:
    if not a["tradeoff"]:
        return None
    unused = sorted({n for p in a["tradeoff"] for n in p.get("not_used", [])})

    def verdict(p):
        if not p["feasible"]:
            return "—"
        if not p.get("converged", True):
            return "NOT SHOWN (not converged)"
        return "PASS" if p["passed"] else "NOT SHOWN"

    def mark(p):
        return ("main allocation" if p.get("headline") else "") + (" · Pareto" if p.get("pareto") else "")

    note = ("Each point is an allocation of its own at that target and mode (the main allocation's iterations, "
            "restarts, drawing values and verification size, warm-started from its optimum), verified on fresh "
            "dockings; the point of the main allocation's mode and target is the main allocation itself. Pareto: no "
            "other verified point reaches at least its target for no more cost.")
    if unused:
        modes = sorted({p["mode"] for p in a["tradeoff"] if p.get("not_used")})
        note += (f" Each mode is charged only for the inputs it uses: {', '.join(modes)} does not use "
                 f"{', '.join(unused)}, which it neither optimises nor pays for.")
    return {
        "caption": "Trade-off: least cost against the target qualified rate", "header": [
            "mode", "target (%)", "cost", "verified (%)", "Wilson CI (%)", "verdict", ""],
        "rows": [[p["mode"], f"{100 * p['target']:g}", f"{p['cost']:.4g}" if p["feasible"] else "infeasible",
                  _pct(p["qualified_rate"]), _ci(p["qualified_rate_ci"]), verdict(p), mark(p).strip(" ·")]
                 for p in a["tradeoff"]],
        "kv": False, "left": 1, "note": note,
    }


def allocation_figures(a: dict) -> list[tuple[str, str, str, str]]:
    """``(file name, title, caption, svg)`` of the allocation figures."""
    out = [("allocation_changes.svg", "Allocated against start tolerances",
            "Allocated over start tolerance per design variable (log scale): dark grey bars loosen, light hatched "
            "bars tighten; triangles: the optimiser's value is at a bound.", to_svg(AF.tolerance_changes(a)))]
    if a.get("contributions"):
        out.append(("allocation_contributors.svg", "Contributors at the optimum",
                    "Share of the gap variance per design variable at the allocated tolerances (linear in the errors, "
                    "averaged over the measuring circle): the largest shares in dark grey, and the fixed part's "
                    "scatter, not allocated, in light grey (always drawn, however small).",
                    to_svg(AF.contributors(a))))
    if a["tradeoff"]:
        out.append(("allocation_pareto.svg", "Cost Pareto",
                    "Least cost against the target qualified rate, every mode of the trade-off (colour: mode). "
                    "Filled markers: on the Pareto front (no other verified point reaches at least that target for "
                    "no more cost); open markers: dominated; ×: not shown by its verification; the star: the main "
                    "allocation.", to_svg(AF.pareto_front(a))))
        out.append(("allocation_tradeoff.svg", "Cost against target",
                    "Left: least cost per target qualified rate and mode (×: not shown by its verification). Right: "
                    "geometric mean of the allocated static D-H tolerances over their start values: how far "
                    "compensation lets them relax.", to_svg(AF.tradeoff_curves(a))))
    return out
