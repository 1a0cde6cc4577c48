"""The sensitivity report: context and figures of a sensitivity result (``sensitivity.json``).

Used for the stand-alone sensitivity report and for the sensitivity section of an
accuracy report (``tolerance report RUN_DIR --sensitivity SENS_DIR``). As for the
accuracy report, every value reaches the template formatted, with its unit.
"""

from __future__ import annotations

from ..errors import ReportError
from ..quantities import OUTPUTS, output_label
from ..summaries.sensitivity_numbers import clip_note, index_cell, reliability_text, reliable, sig3
from . import sensitivity_figures as F
from .folder_files import figure_file
from .formatting import kv
from .plotting import to_svg

__all__ = ["input_labels", "check_sensitivity", "sensitivity_context", "sensitivity_figures"]

#: output → (short label, display factor, display unit), from :data:`tolerance.quantities.OUTPUTS`
_OUT = {k: (output_label(k), factor, unit) for k, (_, _, unit, factor) in OUTPUTS.items()}


def input_labels(sens: dict) -> dict:
    out = {}
    for i in sens["inputs"]:
        alias = i["alias"]
        out[i["name"]] = f"{alias} (motion)" if i["kind"] == "motion" else alias
    return out


def _index(x: dict, key: str, floor: float, marks: list) -> str:
    """``ST ± CI`` cell: 3 significant figures, 0 below the floor, clipped to [0, 1] with a mark."""
    text, mark = index_cell(x[key], x[f"{key}_conf"], floor)
    marks.append(mark)
    return f"{text}{mark} ± {sig3(x[f'{key}_conf'], floor)}"


def _sentence(text: str) -> str:
    return f" {text[0].upper()}{text[1:]}" if text else ""


def _unreliable(sens: dict) -> list[str]:
    """One line per unreliable output: why it shows no indices, with its counts."""
    return [f"{mode}, {_OUT[out][0]}: {reliability_text(e, out, sens['method'])}."
            for mode, per in sens["modes"].items() for out, e in per.items()
            if not e.get("constant") and not reliable(e)]


def _shown(e: dict) -> bool:
    return not e.get("constant") and reliable(e)


def _sum_s1_note(total: float) -> str:
    """Σ S1 and what it says: 1 − Σ S1 is the interactions' share when it is ≥ 0; above 1 it
    is the estimators' sampling error (the output is then additive within it)."""
    if total > 1:
        return (f"Σ S1 = {sig3(total)}: above 1 by sampling error of the estimates, so the output is additive "
                "(no measurable interactions).")
    return f"Σ S1 = {sig3(total)}: interactions account for about {sig3(1 - total)} of the variance."


def _sobol_tables(sens: dict, top: int) -> list[dict]:
    labels = input_labels(sens)
    tol = {i["name"]: i["given_as"].split(" (")[0] for i in sens["inputs"]}
    tables = []
    for mode, per in sens["modes"].items():
        for out, e in per.items():
            label, _, unit = _OUT[out]
            if not _shown(e):
                continue
            floor = e["noise_floor"]
            rows, marks = [], []
            for r, x in enumerate(e["ranking"][:top], start=1):
                rows.append([
                    str(r), labels[x["input"]], x["input"], tol[x["input"]],
                    _index(x, "ST", floor, marks), _index(x, "S1", floor, marks),
                    "—" if x.get("linear_share") is None else sig3(x["linear_share"], floor),
                ])
            lin = "" if e.get("linear_rss") is None else (
                f" Linear (RSS) standard deviation {sig3(e['linear_rss'] * _OUT[out][1])} {unit}; "
                f"simulated {sig3(e['variance'] ** 0.5 * _OUT[out][1])} {unit}.")
            tables.append({
                "caption": f"{mode}: {label} — top {len(rows)} of {len(e['ranking'])} inputs by total index",
                "header": ["#", "mechanism", "parameter", "tolerance", "total ST ± CI", "first-order S1 ± CI",
                           "linear"],
                "rows": rows, "kv": False, "left": 4,
                "note": (_sum_s1_note(e["sum_S1"]) if e.get("sum_S1") is not None else "") + lin
                        + _sentence(clip_note(m for m in marks if m))
                        + (" SALib: " + "; ".join(e["salib_warnings"]) if e.get("salib_warnings") else ""),
            })
    return tables


def _morris_tables(sens: dict, top: int) -> list[dict]:
    labels = input_labels(sens)
    given = {i["name"]: i["given_as"].split(" (")[0] for i in sens["inputs"]}
    tables = []
    for mode, per in sens["modes"].items():
        for out, e in per.items():
            label, f, unit = _OUT[out]
            if not _shown(e):
                continue
            fl = f * e["noise_floor"]

            def v(x, key, f=f, fl=fl):
                return sig3(f * x[key], fl)

            rows = []
            for r, x in enumerate(e["ranking"][:top], start=1):
                rows.append([
                    str(r), labels[x["input"]], given[x["input"]],
                    f"{v(x, 'mu_star')} ± {v(x, 'mu_star_conf')}",
                    f"{v(x, 'mu')} [{v(x, 'mu_low')}, {v(x, 'mu_high')}]",
                    f"{v(x, 'sigma')} [{v(x, 'sigma_low')}, {v(x, 'sigma_high')}]",
                ])
            u = f" ({unit})" if unit else ""
            zero = all(abs(f * x["sigma_high"]) <= fl for x in e["ranking"])
            tables.append({
                "caption": f"{mode}: {label} — top {len(rows)} of {len(e['ranking'])} inputs by μ*",
                "header": ["#", "mechanism", "tolerance", f"μ*{u} ± CI", f"μ{u} [CI]", f"σ{u} [CI]"],
                "rows": rows, "kv": False, "left": 3,
                "note": ("σ = 0 for every input: the output is linear in the inputs over the design (no "
                         "interactions, no non-linearity). " if zero else "")
                        + f"Values at or below {sig3(fl)}{' ' + unit if unit else ''} (the noise floor of this "
                          "output) are shown as 0.",
            })
    return tables


def _convergence_tables(sens: dict, top: int = 6) -> list[dict]:
    labels = input_labels(sens)
    tables = []
    for mode, per in sens["modes"].items():
        out = next((o for o in ("max_gap", "std_gap", *per) if o in per and _shown(per[o])), None)
        if out is None:
            continue
        e = per[out]
        order = e["input_order"]
        conv = e["convergence"]
        floor = e["noise_floor"]
        rows, marks = [], []
        for x in e["ranking"][:top]:
            j = order.index(x["input"])
            rows.append([labels[x["input"]]] + [
                "—" if c["ST"][j] is None else _index({"ST": c["ST"][j], "ST_conf": c["ST_conf"][j]}, "ST", floor,
                                                      marks)
                for c in conv])
        tables.append({
            "caption": f"{mode}: convergence of the total indices of {_OUT[out][0]} (top {len(rows)} inputs)",
            "header": ["mechanism"] + [f"N = {c['N']}" for c in conv],
            "rows": rows, "kv": False, "left": 1,
            "note": "Indices from the first N/8, N/4, N/2 and all N base samples of the same design; "
                    "N is enough when the last columns agree within their intervals."
                    + _sentence(clip_note(m for m in marks if m)),
        })
    return tables


def _s2_tables(sens: dict, top: int = 6) -> list[dict]:
    labels = input_labels(sens)
    tables = []
    for mode, per in sens["modes"].items():
        e = per.get("max_gap")
        if not e or not _shown(e) or "S2" not in e:
            continue
        marks = []
        rows = [[labels[p["a"]], labels[p["b"]], _index(p, "S2", e["noise_floor"], marks)] for p in e["S2"][:top]]
        tables.append({"caption": f"{mode}: largest second-order indices S2 of max(Δ)",
                       "header": ["input a", "input b", "S2 ± CI"], "rows": rows, "kv": False, "left": 2,
                       "note": _sentence(clip_note(m for m in marks if m)).strip()})
    return tables


def _findings(sens: dict) -> list[str]:
    labels = input_labels(sens)
    lines = []
    for mode, per in sens["modes"].items():
        for out in ("max_gap", "std_gap", "axial"):
            e = per.get(out)
            if not e:
                continue
            label = _OUT[out][0]
            if e.get("constant"):
                lines.append(f"{mode}, {label}: constant over the design; no indices.")
                continue
            if not reliable(e):
                continue  # worded below, with the other unreliable outputs
            rank = e["ranking"]
            if sens["method"] == "sobol":
                top = ", ".join(f"{labels[x['input']]} (ST {''.join(index_cell(x['ST'], x['ST_conf'], e['noise_floor']))})"
                                for x in rank[:3])
            else:
                f, unit = _OUT[out][1], f" {_OUT[out][2]}" if _OUT[out][2] else ""
                top = ", ".join(f"{labels[x['input']]} (μ* {sig3(f * x['mu_star'], f * e['noise_floor'])}{unit})"
                                for x in rank[:3])
            text = f"{mode}, {label}: the largest contributors are {top}."
            if sens["method"] == "sobol":
                null = [labels[x["input"]] for x in rank if x["ST"] is not None and x["ST"] - x["ST_conf"] <= 0.005]
                if null:
                    text += (f" {len(null)} of {len(rank)} inputs have a total index indistinguishable from 0 "
                             f"(≤ 0.005 within the interval): their tolerances could be relaxed.")
                if e.get("sum_S1") is not None:
                    text += f" Σ S1 = {sig3(e['sum_S1'])}" + (
                        " (mostly additive)." if e["sum_S1"] > 0.9 else " (interactions matter).")
            lines.append(text)
    return lines + _unreliable(sens)


def sensitivity_context(sens: dict, figures: list[dict], top: int = 10) -> dict:
    """Template values of a sensitivity result (formatted strings)."""
    t = sens.get("timing_s", {})
    prov = sens.get("provenance", {})
    method = sens["method"]
    glance = kv("Sensitivity run at a glance", [
        ("Method", "Sobol (Saltelli design, Jansen/Saltelli estimators, SALib)" if method == "sobol"
         else f"Morris elementary effects (SALib, {sens.get('levels') or '?'}-level grid)"),
        ("Inputs", f"{len(sens['inputs'])} ({', '.join(sorted({i['kind'] for i in sens['inputs']}))})"),
        ("Design", f"{sens['samples']} {'base samples' if method == 'sobol' else 'trajectories'}, "
                   f"{sens['rows']:,} model evaluations"
                   + (", with second-order indices" if sens.get("second_order") else "")),
        ("Compensation modes", ", ".join(sens["modes"])),
        ("Outputs", ", ".join(_OUT[o][0] for o in sens["outputs"])),
        ("Intervals", f"{100 * sens['confidence']:g} %, bootstrap with {sens['bootstrap']} resamples"),
        ("Fixed-part pose", "held at its nominal pose" if sens["fixed_part"] == "nominal" else "six extra inputs"),
        ("Compensator knows", "each row's static errors (identified rig)" if sens["known_static"] == "inputs"
         else "the rig file's static errors only"),
        ("Seed", f"{sens['seed']} ({prov.get('seed_source', '?')})"),
        ("Time", f"sampling {t.get('sampling', 0):.2f} s, model {t.get('model', 0):.2f} s, "
                 f"analysis {t.get('analysis', 0):.2f} s"),
    ])
    inputs = {
        "caption": "Inputs and their distributions", "header": ["parameter", "mechanism", "kind", "tolerance"],
        "rows": [[i["name"], input_labels(sens)[i["name"]], i["kind"], i["given_as"]] for i in sens["inputs"]],
        "kv": False, "left": 3,
        "note": "Static errors not listed keep the rig's values; motion errors not listed are zero.",
    }
    tables = _sobol_tables(sens, top) if method == "sobol" else _morris_tables(sens, top)
    return {
        "method": method,
        "glance": glance,
        "findings": _findings(sens),
        "index_tables": tables,
        "convergence_tables": _convergence_tables(sens) if method == "sobol" else [],
        "s2_tables": _s2_tables(sens) if method == "sobol" else [],
        "input_table": inputs,
        "unreliable": _unreliable(sens),
        "numbers": ("Numbers have 3 significant figures; a value at or below its output's noise floor (√ε ≈ 1.5e-8 "
                    "times the output's scale: 1 for a Sobol index, the largest μ* for Morris) is shown as 0. An "
                    "output that is almost constant over the design is flagged unreliable and shows no indices "
                    "(methods §8.6)."),
        "figures": figures,
        "explain": (
            "ST (total index): share of the output variance that disappears if the input is fixed, interactions "
            "included; S1 (first order): its share alone. The linear share is the first-order (RSS) variance share "
            "(g_i·σ_i)²/Σ(g_j·σ_j)² from the derivative g_i at nominal, shown for the smooth outputs only; for a "
            "linear output it equals S1. Estimates outside [0, 1] are sampling noise and are shown clipped, with a "
            "mark (the raw values are in sensitivity.json)."
            if method == "sobol" else
            "μ*: mean absolute elementary effect, the output change per unit of the input's unit-scaled level "
            "u ∈ [0, 1], which spans its tolerance band ±t (through the quantile function for non-uniform inputs) "
            "(screening measure of importance); μ: its signed mean; σ: spread of the effects (non-linearity or "
            "interactions). Points near the dotted line σ = μ* act mainly through interactions or non-linearly."
        ),
    }


def sensitivity_figures(sens: dict) -> list[tuple[str, str, str, str]]:
    """``(file name, title, caption, svg)`` of the sensitivity figures (reliable outputs only)."""
    labels = input_labels(sens)
    out = []
    for mode, per in sens["modes"].items():
        shown = F.shown_outputs(per)
        if not shown:
            continue
        left = [_OUT[o][0] for o, e in per.items() if not e.get("constant") and not reliable(e)]
        skipped = f" Not shown, being unreliable: {', '.join(left)}." if left else ""
        if sens["method"] == "sobol":
            out.append((figure_file("sobol", mode), f"Sobol indices, {mode}",
                        f"{mode}: total (dark) and first-order (light) Sobol indices of the top inputs with their "
                        f"{100 * sens['confidence']:g} % bootstrap intervals, within [0, 1] (estimates and intervals "
                        f"beyond are drawn clipped); diamonds: linear (RSS) shares.{skipped}",
                        to_svg(F.sobol_bars(mode, per, labels))))
            key = next(o for o in ("max_gap", "std_gap", *per) if o in shown)
            out.append((figure_file("convergence", mode), f"Convergence, {mode}",
                        f"{mode}: total indices of {_OUT[key][0]} at N/8, N/4, N/2 and N base samples, "
                        "with their intervals (shaded), within [0, 1].",
                        to_svg(F.convergence(mode, key, per[key], labels))))
        else:
            units = {o: (_OUT[o][1], _OUT[o][2]) for o in per}
            out.append((figure_file("morris", mode), f"Morris μ*–σ, {mode}",
                        f"{mode}: Morris μ* against σ per output, with μ*'s {100 * sens['confidence']:g} % bootstrap "
                        "interval; dotted: σ = μ*; the top 5 inputs are named where a label fits without covering "
                        "another (a crowded panel names fewer; the table lists every input). A panel whose σ axis is much "
                        "shorter than its μ* axis says so in its title; an output with σ = 0 for every input "
                        f"(linear in the inputs) shows its μ* ranking as bars.{skipped}",
                        to_svg(F.morris_plot(mode, per, labels, units))))
    return out


def check_sensitivity(sens: dict) -> None:
    """Every index the report shows is present (else :class:`ReportError` naming it)."""
    for mode, per in sens["modes"].items():
        for out, e in per.items():
            if e.get("constant"):
                continue
            for key in ("ranking", "noise_floor", "reliability"):
                if key not in e:
                    raise ReportError(f"report: value modes.{mode}.{out}.{key} is missing from the results")
            keys = (("ST", "ST_conf", "S1", "S1_conf") if sens["method"] == "sobol" else
                    ("mu_star", "mu_star_conf", "mu", "mu_low", "mu_high", "sigma", "sigma_low", "sigma_high"))
            for x in e["ranking"]:
                for k in keys:
                    if x.get(k) is None:
                        raise ReportError(f"report: value modes.{mode}.{out}.{x.get('input', '?')}.{k} is missing "
                                          "from the results (got None)")
