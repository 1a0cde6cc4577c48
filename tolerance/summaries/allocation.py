"""The console summary of a rig allocation: allocated against start tolerances, cost, verification, trade-off."""

from __future__ import annotations

from .layout import Summary, Table

__all__ = ["allocation_summary", "verdict_of", "UNIT_LABEL"]

UNIT_LABEL = {"um": "µm", "arcsec": "″", "mm": "mm", "deg": "°", "urad": "µrad", "rad": "rad"}


def _pct(v) -> str:
    return "—" if v is None else f"{100 * v:.2f}"


def _ci(ci) -> str:
    return "—" if ci is None else f"{100 * ci[0]:.2f}–{100 * ci[1]:.2f}"


def verdict_of(a: dict) -> dict:
    """``{"passed", "reason"}`` of an ``allocation.json``: its ``verdict``, or, for a file written before it
    recorded the optimiser's convergence, NOT SHOWN (whether that optimiser converged is not known)."""
    if a.get("verdict"):
        return a["verdict"]
    return {"passed": False, "reason": "the file does not record whether the optimiser converged (written before "
                                       "allocation.json had a convergence record); run the allocation again"}


def allocation_summary(a: dict) -> Summary:
    """From ``allocation.json`` content."""
    modes = ", ".join(a["modes"])
    rows = [(v["name"], f"{v['start']:.4g} {UNIT_LABEL[v['unit']]}", f"{v['allocated']:.4g} {UNIT_LABEL[v['unit']]}",
             f"{v['change_pct']:+.0f}", f"{v['cost_start']:.4g}", f"{v['cost']:.4g}") for v in a["variables"]]
    ver = a["verification"]
    base = a["baseline"]
    verdict = verdict_of(a)
    unit = a.get("cost_unit")
    blocks = [
        f"target: qualified (max(Δ) ≤ {a['threshold_mm']:g} mm) ≥ {100 * a['target']:g} % in {modes}, shown by the "
        f"lower {100 * a['confidence']:g} % Wilson bound of a fresh Monte Carlo; {a['method']} on the "
        f"{a['optimiser']}, seed {a['seed']}",
    ]
    if a.get("convergence"):
        blocks.append(f"optimiser: {a['convergence']['text']}")
    blocks.append(Table(("design variable", "start ±", "allocated ±", "change %", "cost start", "cost"), rows,
                        align=("<", ">", ">", ">", ">", ">")))
    if a.get("drawing"):
        d = a["drawing"]
        blocks.append(f"drawing values: {d['rule']}; cost {d['cost_before']:.4g} before rounding, {d['cost']:.4g} as "
                      "rounded (the result, verified as rounded)" + ("" if d["rounded"] else f"; NOT rounded: {d['note']}"))
    blocks += [
        f"cost {a['cost']:.4g}{' ' + unit if unit else ''} (start {a['start_cost']:.4g})"
        + ("" if base is None else f"; baseline (uniform scaling ×{base['scale']:.3g}) {base['cost']:.4g}: saving "
           f"{base['saving_pct']:.1f} %"),
        f"verification: {ver['samples']:,} fresh dockings (seed {ver['seed']}): qualified {_pct(ver['qualified_rate'])} % "
        f"(Wilson {_ci(ver['qualified_rate_ci'])} %) against {100 * a['target']:g} %: "
        + ("PASS" if verdict["passed"] else "NOT SHOWN" + (f" ({verdict['reason']})" if ver["passed"] else "")),
    ]
    if base is not None and base.get("qualified_rate") is not None:
        blocks.append(f"baseline verification: qualified {_pct(base['qualified_rate'])} % "
                      f"(Wilson {_ci(base['qualified_rate_ci'])} %)")
    for w in a.get("warnings") or []:
        blocks.append(f"warning: {w}")
    if a["tradeoff"]:
        trows = [(p["mode"], f"{100 * p['target']:g}", "infeasible" if not p["feasible"] else f"{p['cost']:.4g}",
                  _pct(p["qualified_rate"]), _ci(p["qualified_rate_ci"]),
                  "—" if not p["feasible"] else ("NOT SHOWN (not converged)" if not p.get("converged", True) else
                                                 "PASS" if p["passed"] else "NOT SHOWN"),
                  ("main" if p.get("headline") else "") + (" Pareto" if p.get("pareto") else ""))
                 for p in a["tradeoff"]]
        blocks += ["", Table(("mode", "target %", "cost", "verified %", "Wilson CI %", "verdict", ""),
                             [(*r[:-1], r[-1].strip()) for r in trows],
                             title="trade-off: least cost against the target qualified rate")]
        unused = sorted({n for p in a["tradeoff"] for n in p.get("not_used", [])})
        if unused:
            which = ", ".join(sorted({p["mode"] for p in a["tradeoff"] if p.get("not_used")}))
            blocks.append(f"each mode is charged only for the inputs it uses: {which} does not use (or pay for) "
                          f"{', '.join(unused)}")
    if a.get("cost_note"):
        blocks += ["", f"note: {a['cost_note']}"]
    return Summary(a["study"]["title"], blocks)
