"""The accuracy report of a run folder: its template context and its figures.

:func:`build_context` turns what a run saved (``results.json``, ``provenance.json``,
the resolved study, the rig copy, the per-rotor samples or, without them, the streamed
counts of ``distributions.json.gz``) into a context of *formatted strings*; nothing is
recomputed.
"""

from __future__ import annotations

import datetime as _dt
import math

from .. import __version__
from ..errors import ReportError
from ..quantities import ARCSEC, upper_label
from ..results.inputs_record import simulated_inputs
from ..results.names import DISTRIBUTIONS, RESULTS, STUDY
from ..results.run_folder import RunFolder
from ..summaries.accuracy import (
    FEW_ROTORS,
    adaptive_cap_warning,
    adaptive_line,
    capability_table,
    few_rotors_warning,
    fmt_delta,
    fmt_interval,
)
from . import figures as F
from .figure_cache import FigureCache, file_stamp
from .formatting import arcsec, deg, f_decline, f_mm, f_num, f_pct, g, kv, need
from .provenance import provenance_rows

__all__ = ["build_context", "check_results", "make_figures"]


def _result_tables(results: dict) -> list[dict]:
    conf = f"{100 * results['confidence']:g}"
    tables = []
    for key, sym in (("max_gap_mm", "max(Δ)"), ("std_gap_mm", "σ(Δ)")):
        rows = []
        for name, m in results["modes"].items():
            s = m[key]
            where = f"modes.{name}.{key}"
            mean_text, _, mean_ci = fmt_interval(need(s["mean"], f"{where}.mean"), need(s["mean_ci"][0], where),
                                                 need(s["mean_ci"][1], where), digits=4, most=6).partition(" (")
            row = [
                name,
                mean_text,
                mean_ci.rstrip(")"),
                f_decline(s["decline_mean_pct"]),
                f_mm(s["upper"], f"{where}.upper"),
                f_decline(s["decline_upper_pct"]),
                f_mm(s["std"], f"{where}.std"),
                f_num(s["skewness"], f"{where}.skewness"),
                f_num(s["excess_kurtosis"], f"{where}.excess_kurtosis"),
            ]
            if key == "max_gap_mm":
                lo, hi = m["qualified_rate_ci"]
                text = fmt_interval(100 * need(m["qualified_rate"], f"modes.{name}.qualified_rate"), 100 * lo, 100 * hi)
                value, _, ci = text.partition(" (")
                row += [value, ci.rstrip(")")]
            rows.append(row)
        header = [
            "mode", "mean (mm)", f"{conf} % CI of mean (mm)", "decline (%)", "U95 (mm)",
            "decline (%)", "SD (mm)", "skewness", "excess kurtosis",
        ]
        if key == "max_gap_mm":
            header += ["qualified (%)", f"{conf} % CI (%)"]
        tables.append({
            "caption": f"{sym} over {results['samples']:,} rotors, per compensation mode",
            "header": header,
            "rows": rows,
            "kv": False,
            "left": 1,
            "note": "",
        })
    cap = capability_table(results)
    if cap is not None:
        tables.append({"caption": cap.title[0].upper() + cap.title[1:], "header": list(cap.header),
                       "rows": [list(r) for r in cap.rows], "kv": False, "left": 1,
                       "note": "Nonconforming ppm = 10⁶·(1 − qualified rate), with the qualified rate's Wilson interval. "
                               "Ppu normal = (USL − mean)/(3·SD); Ppu percentile (ISO 22514-4 style, for the skewed "
                               "max(Δ)) = (USL − median)/(p99.865 − median). U95's interval is distribution-free "
                               "(order statistics). Methods §7.6."})
    return tables


def verdict_rows(results: dict, target: float) -> list[list[str]]:
    """Page 1: per mode the qualified rate with its interval, the target, PASS / FAIL / NOT SHOWN
    (the interval straddles the target), ppm and Ppu."""
    rows = []
    for name, m in results["modes"].items():
        lo, hi = m["qualified_rate_ci"]
        verdict = "PASS" if lo >= target else ("FAIL" if hi < target else "NOT SHOWN")
        c = m.get("capability") or {}
        ppm = "—" if not c else fmt_interval(c["nonconforming_ppm"], *c["nonconforming_ppm_ci"], digits=0, most=2, thousands=True)
        ppu = "—" if not c else " / ".join("—" if c[k] is None else f"{c[k]:.2f}" for k in ("ppu_normal",
                                                                                          "ppu_percentile"))
        rows.append([name, fmt_interval(100 * m["qualified_rate"], 100 * lo, 100 * hi), f"≥ {100 * target:g}",
                     verdict, ppm, ppu])
    return rows


def _model_notes(study, results: dict) -> list[str]:
    """What a reader must know to judge the numbers: calibrations and model choices."""
    notes = []
    comp = study.compensation
    if (comp.kappa, comp.lam) != (1.0, 1.0):
        notes.append(
            f"Compensation gains: κ = {comp.kappa:g} (method I) and λ = {comp.lam:g} (method II) are "
            "calibration values, chosen so the simulation reproduces a published pattern of decline rates; "
            "they are not recovered mathematics. With the principled gains κ = λ = 1 every compensated mode "
            "removes the known systematic error almost completely and the modes coincide."
        )
    if study.static_scale != 1.0:
        notes.append(
            f"Static errors are the rig file's values × {study.static_scale:g} (errors.static_scale), "
            "a calibration of the study, not a property of the rig."
        )
    if results["model"]["pose_error"] == "first_order":
        notes.append(
            "Pose errors use the first-order differential model (Eq. 11); the exact perturbed chain "
            "(model.pose_error = \"exact\") differs from it at second order in the errors."
        )
    return notes


def _upper(results: dict) -> str:
    return upper_label(results["upper_limit"], results["confidence"])


def _conclusion(results: dict, target: float) -> list[str]:
    modes = results["modes"]
    ref = results.get("reference_mode")
    thr = results["threshold_mm"]
    lines = []
    # one rule, so that ties name one best mode every time: the least mean max(Δ), then the
    # highest qualified rate, then the study's order of the modes
    order = {m: i for i, m in enumerate(modes)}
    best = min(modes, key=lambda m: (modes[m]["max_gap_mm"]["mean"], -modes[m]["qualified_rate"], order[m]))
    b = modes[best]
    tied = [m for m in modes if m != best and modes[m]["max_gap_mm"]["mean"] == b["max_gap_mm"]["mean"]]
    text = (
        f"Best mode: {b.get('label', best)} ({best})"
        + (f" (tied on mean max(Δ) with {', '.join(tied)}; named first by its qualified rate, then by the "
           "study's order)" if tied else "")
        + f", with mean max(Δ) {f_mm(b['max_gap_mm']['mean'])} mm, "
        f"mean σ(Δ) {f_mm(b['std_gap_mm']['mean'])} mm and {f_pct(100 * b['qualified_rate'])} % of rotors "
        f"qualified (max(Δ) ≤ {thr:g} mm)"
    )
    if ref is not None and best != ref:
        text += (
            f"; against {ref}, mean max(Δ) declines by {f_decline(b['max_gap_mm']['decline_mean_pct'])} % "
            f"and its upper limit U95 ({_upper(results)}) by {f_decline(b['max_gap_mm']['decline_upper_pct'])} %."
        )
    else:
        text += "."
    lines.append(text)
    top_rate = max(m["qualified_rate"] for m in modes.values())
    if b["qualified_rate"] < top_rate:
        highest = [m for m in modes if modes[m]["qualified_rate"] == top_rate]
        lines.append(
            f"The highest qualified rate, {f_pct(100 * top_rate)} %, is that of {' and '.join(highest)}."
        )
    for name, m in modes.items():
        rate, (lo, hi) = m["qualified_rate"], m["qualified_rate_ci"]
        value, _, ci = fmt_interval(100 * rate, 100 * lo, 100 * hi).partition(" (")
        interval = ci.rstrip(")")
        if lo >= target:
            verdict, why = "meets", f"the whole interval {interval} % lies above it"
        elif hi < target:
            verdict, why = "does not meet", f"the whole interval {interval} % lies below it"
        else:
            verdict, why = "is not shown to meet", f"the interval {interval} % contains the target"
        lines.append(
            f"{m.get('label', name)} ({name}): qualified rate {value} % {verdict} the target of "
            f"{100 * target:g} %; {why}."
        )
    if results["samples"] < FEW_ROTORS:
        lines.append(few_rotors_warning(results["samples"]).replace("warning: o", "Warning: o") + ".")
    if (results.get("adaptive") or {}).get("capped"):
        lines.append(adaptive_cap_warning(results).replace("warning: t", "Warning: t", 1) + ".")
    out = {n: m.get("out_of_limits", 0) for n, m in modes.items() if m.get("out_of_limits")}
    if out:
        lines.append(
            "Warning: some NC commands fell outside the joint limits ("
            + ", ".join(f"{n}: {c} rotors" for n, c in out.items()) + ")."
        )
    return lines


def _adaptive_note(results: dict) -> str:
    """The paragraph on an adaptive run: its rule, the blocks it used and the tolerances it reached."""
    a = results.get("adaptive")
    if not a:
        return ""
    r = a["rule"]
    ends = (f"the {g(r['interval_percentiles'][0])}th and {g(r['interval_percentiles'][1])}th percentiles"
            if r["interval"] == "percentile" else "the ends mean ∓ z·SD")
    deltas = "; ".join(
        f"{sym} " + " / ".join(fmt_delta(d) for d in sorted({m[key]["delta"] for m in a["modes"].values()})) + " mm"
        for key, sym in (("max_gap_mm", "max(Δ)"), ("std_gap_mm", "σ(Δ)")))
    hw = r["qualified_half_width"]
    text = (
        f"The number of rotors was chosen by the adaptive Monte Carlo procedure of JCGM 101:2008 7.9 "
        f"(methods §6.6): blocks of M = {a['block_rotors']:,} rotors (J = {r['J']:,} for p = {r['coverage_probability']:g}; "
        f"M = max(J, 10⁴) in whole random blocks, 7.9.4 b) were added until, for the mean, the SD and {ends} of "
        f"max(Δ) and σ(Δ) in every mode, twice the standard deviation of the average of the block values was at most "
        f"the numerical tolerance δ of the SD at {r['significant_digits']} significant digit"
        f"{'s' if r['significant_digits'] != 1 else ''} (7.9.2; δ: {deltas})"
        + (f", and the Wilson half-width of every mode's qualified rate at most ±{100 * hw:g} %" if hw is not None else "")
        + f". Cap: {r['max_samples']:,} rotors. "
    )
    if a["capped"]:
        return text + adaptive_cap_warning(results).replace("warning: t", "Warning: t", 1) + "."
    line = adaptive_line(results).split(": ", 1)[1]
    return text + line[0].upper() + line[1:] + "."


def _rig_tables(study, simulated: dict) -> list[dict]:
    """The D-H table (the geometry of the folder's study) and the inputs as simulated (``results.json``)."""
    rig = study.rig
    chain = rig.chain
    tables = []
    rows = []
    for i in range(chain.n_links):
        th, d, a, al, be = chain.nominal[i]
        lo, hi = rig.limits[i]
        unit = rig.joint_units[i]
        if unit == "rad":
            lim = f"{math.degrees(lo):.6g} … {math.degrees(hi):.6g} °"
        else:
            lim = f"{lo:.6g} … {hi:.6g} mm"
        rows.append([
            str(i + 1), rig.joint_names[i], chain.joint_types[i],
            deg(th), g(d), g(a), deg(al), deg(be), lim,
        ])
    tables.append({
        "caption": f"Rig {rig.name}: D-H table (five-parameter links Rz(θ)·Tz(d)·Tx(a)·Rx(α)·Ry(β))",
        "header": ["link", "joint", "type", "θ (°)", "d (mm)", "a (mm)", "α (°)", "β (°)", "joint limits"],
        "rows": rows,
        "kv": False,
        "left": 3,
        "note": (rig.title + (f". {rig.reference}" if rig.reference else "")
                 + ". The joint variable is added to θ (revolute) or d (prismatic)."),
    })
    inputs = simulated["static_errors"]
    rows = []
    for i, link in enumerate(inputs["links"]):
        e = link["values"]
        cells = [arcsec(e[0]), f"{1000 * e[1]:.2f}", f"{1000 * e[2]:.2f}", arcsec(e[3]), arcsec(e[4])]
        cells[inputs["parameters"].index(link["motion"])] = "motion"
        rows.append([str(i + 1), link["joint"], *cells])
    tables.append({
        "caption": "Static (systematic) parameter errors",
        "header": ["link", "joint", "Δθ (″)", "Δd (µm)", "Δa (µm)", "Δα (″)", "Δβ (″)"],
        "rows": rows,
        "kv": False,
        "left": 2,
        "note": (
            f"Values as simulated: the rig file's static errors × static_scale = {study.static_scale:g}. "
            "“motion” marks the joint parameter, whose error is the drive's random motion error."
        ),
    })
    tables.append(_drive_table(simulated["motion_errors"]))
    return tables


def _drive_table(motion: dict) -> dict:
    """Drive precisions and the joints each acts on (Eq. 17), from ``inputs.motion_errors``."""
    drives: dict[str, list[dict]] = {}
    for src in motion["sources"]:
        drives.setdefault(src["drive"], []).append(src)
    rows = []
    for name, sources in drives.items():
        joints = list(dict.fromkeys(j for src in sources for j in src["gains"]))
        acts = f"joint {joints[0]}" if len(sources) == 1 and len(joints) == 1 else (
            f"{len(sources)} sources → {', '.join(joints)} (Eq. 17)")
        precision = ", ".join(dict.fromkeys(_precision(src) for src in sources))
        rows.append([name, acts, precision + (" each" if len(sources) > 1 else "")])
    sig_text = "; ".join(
        f"{j['joint']} {(1000 * j['sigma']):.3g} µm" if j["unit"] == "mm" else f"{j['joint']} {j['sigma'] / ARCSEC:.3g}″"
        for j in motion["joints"]
    )
    return {
        "caption": "Drive precisions (random motion errors)",
        "header": ["drive", "acts on", "precision"],
        "rows": rows,
        "kv": False,
        "left": 2,
        "note": (f"A precision ±p is read as p = {motion['precision_sigmas']:g}·σ (normal). Resulting σ of each "
                 f"joint's motion error: {sig_text}."),
    }


def _precision(source: dict) -> str:
    p = source["precision"]
    return f"± {1000 * p:g} µm" if source["kind"] == "length" else f"± {p / ARCSEC:g}″"


def _scenario_tables(study, results: dict, fixed: dict) -> list[dict]:
    sc = study.scenario
    rig = study.rig
    nominal = ", ".join(
        f"{n} = {q:.6g} mm" if u == "mm" else f"{n} = {math.degrees(q):.6g}°"
        for n, q, u in zip(rig.joint_names, sc.nominal_q, rig.joint_units, strict=True)
    )
    circ = sc.circle
    model = results["model"]
    comp = study.compensation
    upper = _upper(results)
    rows = [
        {"key": "Nominal docking configuration", "value": nominal},
        {"key": "Pre-docking stand-off", "value": f"{fixed['standoff_mm']:g} mm"},
        {"key": "Fixed-part position scatter σ (x, y, z)", "value": f"{fixed['sigma_position_mm']:g} mm"},
        {"key": "Fixed-part tilt scatter σ (α, β)", "value": f"{math.degrees(fixed['sigma_tilt_rad']):g}°"},
        {"key": "Fixed-part roll scatter σ (γ)", "value": f"{math.degrees(fixed['sigma_roll_rad']):g}°"},
        {"key": "Measuring circle", "value": f"{circ.n_points} points on R = {circ.radius:g} mm, phase {math.degrees(circ.phase):g}°"},
        {"key": "Gap", "value": {"axial": "axial (normal distance between end faces, Eq. 3)",
                                 "distance": "3-D point distance"}[model["gap"]]},
        {"key": "Pose error", "value": {"first_order": "first-order differential model (Eq. 11)",
                                        "exact": "exact perturbed chain"}[model["pose_error"]]},
        {"key": "Compensation modes", "value": ", ".join(f"{m.name} ({m.label})" for m in study.modes)},
        {"key": "Gains κ (method I), λ (method II)", "value": f"κ = {comp.kappa:g}, λ = {comp.lam:g}"
         + (" (calibrated to the paper; 1 = principled)" if (comp.kappa, comp.lam) != (1.0, 1.0) else " (principled)")},
        {"key": "β excluded from compensation", "value": "yes" if comp.exclude_beta else "no"},
        {"key": "Qualified", "value": f"max(Δ) ≤ {results['threshold_mm']:g} mm; target rate {100 * study.qualified_rate_target:g} %"},
        {"key": f"Upper limit of the {100 * results['confidence']:g} % interval (U95)", "value": upper},
        {"key": "Confidence level of intervals", "value": f"{100 * results['confidence']:g} % (mean: Student t; rate: Wilson)"},
    ]
    return [kv("Docking task, model and compensation", [(r["key"], r["value"]) for r in rows])]


def _figure_source(run: RunFolder) -> str:
    """What the histograms and CDFs are drawn from, in words (Provenance and the Figures section)."""
    if run.has_samples:
        return f"the per-rotor samples ({run.samples_file.name})"
    if run.distributions_file is not None:
        return (f"the streamed counts ({DISTRIBUTIONS}: the merged fine histograms of the block summaries, "
                "methods §7.8), not from samples: the run kept none")
    return "— (the run saved neither samples nor distribution data)"


def _provenance(run: RunFolder) -> list[dict]:
    p = run.provenance
    rng = p.get("rng", {})
    wall = (f"{p['wall_time_s']:.2f} s (simulation {p.get('simulation_time_s', float('nan')):.2f} s)"
            if "wall_time_s" in p else "—")
    files = [(f"{name} SHA-256", f.get("sha256") or "—", True) for name, f in (p.get("files") or {}).items()]
    return provenance_rows(p, [
        ("Rig file", p.get("rig_file") or "—", True),
        ("Rig file SHA-256", p.get("rig_sha256") or "—", True),
        ("Seed", f"{p.get('seed', run.results['seed'])} ({p.get('seed_source', '?')})", False),
        ("Rotors", f"{run.results['samples']:,}", False),
        ("Random numbers", f"{rng.get('bit_generator', '?')}, {rng.get('seeding', '?')}, "
                           f"{rng.get('block_rotors', '?')} rotors per block", False),
        ("Engine", f"{p.get('engine', '?')}, chunk {p.get('chunk_size', '?')} rotors, {p.get('workers', '?')} worker(s)", False),
        ("Platform", p.get("platform", "—"), False),
        *files,
        ("Histograms and CDFs drawn from", _figure_source(run), False),
    ], run.path, "run_study", wall)


_STAT_FIELDS = ("mean", "std", "skewness", "excess_kurtosis", "upper")


def check_results(results: dict, where: str = RESULTS) -> None:
    """Every value the report shows is present and finite (else :class:`ReportError`
    naming the field); decline rates may be None only for the reference mode."""
    ref = results.get("reference_mode")
    for name, m in results["modes"].items():
        for key in ("max_gap_mm", "std_gap_mm"):
            if not isinstance(m.get(key), dict):
                raise ReportError(f"{where}: modes.{name}.{key} is missing")
            for f in _STAT_FIELDS:
                need(m[key].get(f), f"modes.{name}.{key}.{f}")
            ci = m[key].get("mean_ci") or [None, None]
            for v in ci:
                need(v, f"modes.{name}.{key}.mean_ci")
            if name != ref and ref is not None:
                for f in ("decline_mean_pct", "decline_upper_pct"):
                    need(m[key].get(f), f"modes.{name}.{key}.{f}")
        need(m.get("qualified_rate"), f"modes.{name}.qualified_rate")
        for v in m.get("qualified_rate_ci") or [None, None]:
            need(v, f"modes.{name}.qualified_rate_ci")


def build_context(
    run: RunFolder, figures: list[dict] | None = None, report_date: str | None = None, sensitivity: dict | None = None,
    validation: dict | None = None, page_one: dict | None = None, more_provenance: list | None = None,
) -> dict:
    """The template context of an accuracy report: formatted strings only. ``page_one``
    (:func:`tolerance.report.combined.page_one`) adds the other sections' verdicts to
    the conclusion; ``more_provenance`` ``[(title, rows)]`` their provenance tables."""
    res = run.results
    check_results(res, str(run.path / RESULTS))
    study = run.study
    simulated = res.get("inputs") or simulated_inputs(study)  # a results.json of before it recorded them
    title = res["study"].get("title") or res["study"]["name"]
    date = report_date or _dt.date.today().isoformat()
    upper = _upper(res)
    glance = kv("Run at a glance", [
        ("Rig", f"{study.rig.name}: {study.rig.title}"),
        ("Rotors simulated", f"{res['samples']:,} (seed {res['seed']})" + (
            "" if not res.get("adaptive") else f"; adaptive, JCGM 101 7.9: {res['adaptive']['blocks']} blocks"
            + (", STOPPED AT THE CAP" if res["adaptive"]["capped"] else ""))),
        ("Compensation modes", ", ".join(res["modes"])),
        ("Qualified when", f"max(Δ) ≤ {res['threshold_mm']:g} mm (target rate {100 * study.qualified_rate_target:g} %)"),
        ("Run", f"{run.provenance.get('started_utc', '—')}, tolerance "
                f"{run.provenance.get('versions', {}).get('tolerance', '?')}"),
    ])
    titles = [("conclusion", "Conclusion"), ("results", "Results"), ("figures", "Figures"), ("inputs", "Inputs")]
    if sensitivity is not None:
        titles.append(("sensitivity", "Sensitivity"))
    if validation is not None:
        titles.append(("validation", "Validation against measurements"))
    titles.append(("provenance", "Provenance"))
    sections = [{"id": k, "number": i, "title": t} for i, (k, t) in enumerate(titles, start=1)]
    ref = res.get("reference_mode")
    return {
        "title": title,
        "running_name": f"{res['study']['name']}: {title}",
        "report_date": date,
        "tool_version": __version__,
        "study": {"name": res["study"]["name"], "description": res["study"].get("description", "")},
        "glance": glance,
        "sections": sections,
        "conclusion": _conclusion(res, study.qualified_rate_target),
        "verdict_table": {
            "caption": f"Verdict per mode: qualified (max(Δ) ≤ {res['threshold_mm']:g} mm) against the target",
            "header": ["mode", f"qualified % ({100 * res['confidence']:g} % CI)", "target %", "verdict",
                       "nonconforming ppm (CI)", "Ppu normal / pct."],
            "rows": verdict_rows(res, study.qualified_rate_target), "kv": False, "left": 1,
            "note": "PASS: the whole interval lies at or above the target; FAIL: below it; NOT SHOWN: the interval "
                    "contains the target.",
        },
        "model_notes": _model_notes(study, res),
        "results_intro": (
            f"Gaps Δ between the rotor end faces at {res['model']['measuring_points']} points on a circle of "
            f"R = {res['model']['radius_mm']:g} mm ({res['model']['gap']} gap). Per rotor, max(Δ) and σ(Δ) "
            f"(n−1 divisor); per mode, their statistics over the {res['samples']:,} rotors."
        ),
        "result_tables": _result_tables(res),
        "adaptive_note": _adaptive_note(res),
        "adaptive_capped": bool((res.get("adaptive") or {}).get("capped")),
        "results_notes": (
            "Modes: " + "; ".join(f"{n} = {m.get('label', n)}" for n, m in res["modes"].items()) + ". "
            f"U95 = {upper}. Decline rates (%) = 100·(1 − mode/{ref}), for the mean and for U95"
            + ("" if ref else " (no reference mode in this study)")
            + f". Qualified: max(Δ) ≤ {res['threshold_mm']:g} mm, with a Wilson interval. "
            "Skewness and excess kurtosis are the sample (biased) moments, 0 for a normal distribution."
        ),
        "figures": figures or [],
        "figures_note": _figures_note(run),
        "input_tables": _rig_tables(study, simulated) + _scenario_tables(study, res, simulated["fixed_part"]),
        "provenance": _provenance(run),
        "more_provenance": [{"title": t, "rows": rows} for t, rows in (more_provenance or [])],
        "page_one": page_one,
        "sensitivity": sensitivity,
        "validation": validation,
        "secno": {s["id"]: s["number"] for s in sections},
        "reproduce": (
            f"Reproduce: tolerance run {run.path / STUDY} -o NEW_DIR (the resolved study holds seed "
            f"{res['seed']} and {res['samples']:,} rotors; the numbers do not depend on chunk size or workers)."
        ),
    }


def _figures_note(run: RunFolder) -> str:
    """The note above the figures of a run without samples: what they are drawn from, or why some are missing."""
    if run.has_samples:
        return ""
    if run.distributions_file is not None:
        return (f"This run kept no per-rotor samples: its histograms and distribution functions are drawn from the "
                f"streamed counts ({DISTRIBUTIONS}), the merged histograms of the block summaries on a fine grid "
                "(bins 2⁻¹² ≈ 0.024 % wide relative to their values; methods §7.8), not from samples. The bins are "
                "those the samples would give; a bar is exact but for the fine bin at each of its edges, whose count "
                "is shared out in proportion; a CDF point lies within the fine bins of its ranks. The lognormal fit "
                "(from the log moments of the summaries), the share beyond the limit and every statistic are those "
                "of the samples.")
    return ("This run saved no per-rotor samples and no distribution data (a folder written before "
            f"{DISTRIBUTIONS} existed), so the histograms and distribution functions cannot be drawn without "
            "recomputing; re-run it with its study.toml.")


# --------------------------------------------------------------------------- figures


def make_figures(run: RunFolder, cache: FigureCache | None = None) -> list[tuple[str, str, str, str]]:
    """``(file name, title, caption, svg text)`` of every figure the run's data allow.

    With a ``cache`` (the report's figures folder), a figure whose inputs are
    unchanged is taken from it, and the samples are read only if one must be drawn.
    The histograms and CDFs are drawn from the samples if the run kept them, else from the
    streamed counts of ``distributions.json.gz`` (the same figures, :func:`_figures_note`).
    """
    cache = cache if cache is not None else FigureCache(None)
    res = run.results
    out = []
    thr = res["threshold_mm"]
    n = res["samples"]
    bins = int(min(run.study.histogram_bins, max(5, round(2 * n ** (1 / 3)))))  # Rice's rule caps small samples
    target = run.study.qualified_rate_target
    inputs = {"results": res, "bins": bins, "target": target}
    if run.has_samples:
        with_samples = {**inputs, "samples": file_stamp(run.samples_file)}
        data, counted = run.mode_samples, ""
    else:
        with_samples = {**inputs, "samples": None, "distributions": file_stamp(run.distributions_file)}
        data, counted = run.mode_counts, " Drawn from the streamed counts, not from samples (see above)."

    def svg(name, draw, samples=False):
        return cache.svg(name, with_samples if samples else inputs, lambda: F.to_svg(draw()))

    if run.has_samples or run.distributions_file is not None:
        out.append(("hist_max.svg", "Histograms of max(Δ)",
                    f"Distribution of max(Δ) per mode (density), with a fitted lognormal (on the gap's own support, "
                    f"> 0), the threshold {thr:g} mm (dashed), the rotors beyond it (dark, with their share) and U95 "
                    f"(dotted); cf. the paper's Fig. 7.{counted}",
                    svg("hist_max.svg", lambda: F.histograms(res, data("max_gap"), "max_gap", bins=bins), True)))
        out.append(("hist_std.svg", "Histograms of σ(Δ)",
                    f"Distribution of σ(Δ) per mode (density), with a fitted lognormal and U95 (dotted).{counted}",
                    svg("hist_std.svg", lambda: F.histograms(res, data("std_gap"), "std_gap", bins=bins), True)))
        out.append(("ecdf.svg", "Empirical CDFs",
                    f"Empirical cumulative distributions of max(Δ) (left, threshold {thr:g} mm dashed) and σ(Δ) "
                    f"(right) of all modes.{counted}",
                    svg("ecdf.svg", lambda: F.ecdf(res, data("max_gap"), data("std_gap")), True)))
    out.append(("qualified.svg", "Nonconforming rotors",
                f"Nonconforming rotors per mode (max(Δ) > {thr:g} mm) in ppm on a log axis, with the "
                f"{100 * res['confidence']:g} % Wilson interval of the qualified rate and the qualified % in "
                f"brackets; a mode without a nonconforming rotor is drawn at its upper bound (▼); dashed: the "
                f"target {100 * target:g} %.",
                svg("qualified.svg", lambda: F.qualified_rates(res, target=target))))
    if res.get("adaptive"):
        a = res["adaptive"]
        rule = (f"{a['rule']['significant_digits']} significant digits"
                + (f", qualified-rate half-width ≤ {a['rule']['qualified_half_width']:g}"
                   if a["rule"].get("qualified_half_width") else ""))
        out.append(("adaptive.svg", "Adaptive run: the stopping rule",
                    f"JCGM 101:2008 7.9 ({rule}). Left: after each block of {a['block_rotors']:,} rotors, the "
                    "largest 2·s/δ over every mode, index and quantity (s: the standard deviation of the block "
                    "values of the mean, u and both interval ends; δ: the numerical tolerance); the rule holds "
                    f"at or below 1 (dashed). Right: per mode the final largest 2·s/δ of max(Δ) (solid) and σ(Δ) "
                    f"(hatched), labelled with the quantity that sets it. "
                    + ("The run stopped at its cap, before the rule held." if a["capped"] else
                       f"The run stopped after {a['blocks']} blocks ({a['samples']:,} rotors)."),
                    svg("adaptive.svg", lambda: F.adaptive_convergence(res))))
    if res.get("reference_mode") and len(res["modes"]) > 1:
        out.append(("decline.svg", "Decline rates",
                    f"Decline rates against {res['reference_mode']}: of the mean and of U95, for max(Δ) and σ(Δ).",
                    svg("decline.svg", lambda: F.decline_rates(res))))
    return out
