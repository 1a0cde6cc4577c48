"""The decision page of an allocation report: what to buy and what it costs to ask for more.

From ``allocation.json``: per design variable the change from its start to its allocated tolerance
(tighten, loosen or keep) and, at a bound, why; the inputs at a bound grouped by their reason; the
constraints at the optimum with their multipliers; the marginal cost of the target from the
trade-off; the Pareto front of the trade-off is the decision figure (:mod:`.allocation_figures`).
Older files without these keys give a page with what they have.
"""

from __future__ import annotations

from ..summaries.allocation import UNIT_LABEL

__all__ = ["decision_context", "REASON_LABEL"]

#: Short labels of the reasons of :mod:`tolerance.analysis.allocation.binding`.
REASON_LABEL = {"unconstrained": "no requirement constrains it", "bound": "its bound holds it",
                "requirement": "the requirement binds it", "unexplained": "no requirement sees it"}
ACTION = {"tighten": "tighten", "loosen": "loosen", "keep": "keep"}


def _t(v: float, unit: str) -> str:
    return f"{v:.4g} {UNIT_LABEL[unit]}"


def _changes(a: dict) -> dict:
    rows = []
    for v in a["variables"]:
        at = v.get("at_bound")
        why = "" if not at else f"{at} bound: {REASON_LABEL.get(v.get('bound_reason'), v.get('bound_reason') or '?')}"
        rows.append([v["name"], _t(v["start"], v["unit"]), _t(v["allocated"], v["unit"]), f"{v['change_pct']:+.0f} %",
                     ACTION.get(v.get("direction"), "—"), why])
    n = {d: sum(v.get("direction") == d for v in a["variables"]) for d in ACTION}
    return {"caption": "What to buy: each design variable from its start to its allocated tolerance",
            "header": ["variable", "from ±", "to ±", "change", "action", "at a bound"], "rows": rows, "kv": False,
            "left": 1, "note": f"{n['tighten']} to tighten, {n['loosen']} to loosen, {n['keep']} kept. The start "
                               "tolerances are the rig file's static errors and drive precisions, not a design."}


def _bounds(a: dict) -> list[str]:
    """One sentence per reason: the variables at a bound that share it."""
    groups: dict[str, list[dict]] = {}
    for v in a["variables"]:
        if v.get("at_bound"):
            groups.setdefault(v.get("bound_reason") or "?", []).append(v)
    out = []
    for reason in ("unconstrained", "bound", "requirement", "unexplained", "?"):
        rows = groups.get(reason, [])
        if not rows:
            continue
        if reason == "unconstrained":
            out.append(f"At the upper bound, no requirement constrains them ({len(rows)}): "
                       f"{', '.join(v['name'] for v in rows)}. Their effect on every requirement of the study is zero "
                       "within the Monte Carlo noise: the bound alone sets the tolerance.")
            continue
        for v in rows:
            out.append(f"{v['name']} ({v['at_bound']} bound): {v.get('bound_text') or reason}.")
    return out


def _constraints(a: dict) -> dict | None:
    cons = a.get("constraints") or []
    if not cons:
        return None
    rec = a["optimiser_record"]
    rows = [[c["mode"], "—" if c.get("crn_rate") is None else f"{100 * c['crn_rate']:.2f}",
             f"{100 * rec['crn_target']:.2f}" if rec.get("crn_target") is not None else "—",
             "binding" if c["active"] else "slack", f"{c['multiplier']:.4g}"] for c in cons]
    return {"caption": "Constraints at the optimum (CRN dockings)",
            "header": ["requirement (mode)", "CRN rate of the result (%)", "internal target (%)", "state",
                       "multiplier λ"],
            "rows": rows, "kv": False, "left": 1,
            "note": "A binding constraint holds the allocation: without it the tolerances would relax. The state and λ "
                    "are those of the optimiser's solution, before rounding to drawing values; λ is its marginal cost "
                    f"of the constraint ({a.get('cost_unit', 'cost units')} per unit of the normalised exceedance "
                    "quantile); the marginal cost of the target in rate terms is below."}


def _marginal(a: dict) -> tuple[dict | None, str]:
    m = a.get("marginal_costs") or []
    if not m:
        return None, ""
    unit = a.get("cost_unit", "cost units")
    rows = [[r["mode"], f"{100 * r['from']:g} → {100 * r['to']:g} %", f"{r['cost_from']:.4g} → {r['cost_to']:.4g}",
             f"{r['per_point']:.3g}"] for r in m]
    head = [r for r in m if r["mode"] in a["modes"] and (r["from"] == a["target"] or r["to"] == a["target"])]
    text = []
    for r in head:
        delta = r["cost_to"] - r["cost_from"]
        if r["from"] == a["target"]:
            text.append(f"Raising the target from {100 * r['from']:g} % to {100 * r['to']:g} % in {r['mode']} costs "
                        f"{delta:.4g} {unit} more ({r['per_point']:.3g} per percentage point).")
        else:
            text.append(f"Lowering the target from {100 * r['to']:g} % to {100 * r['from']:g} % in {r['mode']} saves "
                        f"{delta:.4g} {unit} ({r['per_point']:.3g} per percentage point).")
    table = {"caption": "Marginal cost of the target (from the trade-off)",
             "header": ["mode", "target", "cost", f"Δcost per point ({unit})"], "rows": rows, "kv": False, "left": 1,
             "note": "Δcost / Δtarget between consecutive targets of the trade-off, per percentage point of qualified "
                     "rate. Each mode is charged only for the inputs it uses."}
    return table, " ".join(text)


def decision_context(a: dict) -> dict:
    """Template values of the decision page."""
    marginal, marginal_text = _marginal(a)
    return {"changes": _changes(a), "bounds": _bounds(a), "constraints": _constraints(a), "marginal": marginal,
            "marginal_text": marginal_text}
