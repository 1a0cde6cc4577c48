"""PDF accuracy reports of a run folder, from jinja2 templates, rendered by weasyprint.

A report is built from what a run saved (``results.json``, ``provenance.json``, the
resolved ``study.toml``, the ``rig.toml`` copy and the per-rotor samples), never by
recomputing. :func:`build_context` turns those into a context of *formatted strings*
(numbers with their units); the templates in ``report_templates/`` hold layout only
and are rendered with :class:`jinja2.StrictUndefined`, so a value the template asks
for and the context lacks is an error (:class:`ReportError`), never a blank.

Figures are matplotlib SVG files written to ``figures/`` beside the report and
embedded as vector graphics.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from .errors import DataFileError, ToleranceError
from .io import PROVENANCE, RESULTS, RIG, STUDY, atomic_write_bytes, atomic_write_text

__all__ = [
    "ReportError",
    "RunFolder",
    "load_run",
    "build_context",
    "render_html",
    "write_report",
    "template_dir",
    "REPORT_PDF",
    "REPORT_HTML",
]

REPORT_PDF = "report.pdf"
REPORT_HTML = "report.html"
FIGURES = "figures"
TEMPLATE = "accuracy.html.j2"

_ARCSEC = math.pi / 648000.0


class ReportError(ToleranceError):
    """A report could not be built: a missing value, file or template."""


# --------------------------------------------------------------------------- templates


def template_dir() -> Path:
    """Folder of the report templates.

    ``$TOLERANCE_TEMPLATES`` if set; else ``report_templates/`` of the source tree
    (editable installs, a checkout) or of ``<prefix>/share/tolerance`` (wheels).
    """
    env = os.environ.get("TOLERANCE_TEMPLATES")
    if env:
        if not (Path(env) / TEMPLATE).is_file():
            raise ReportError(f"$TOLERANCE_TEMPLATES = {env}: no {TEMPLATE} there")
        return Path(env)
    candidates = [
        Path(__file__).resolve().parents[1] / "report_templates",
        Path(sys.prefix) / "share" / "tolerance" / "report_templates",
    ]
    for c in candidates:
        if (c / TEMPLATE).is_file():
            return c
    raise ReportError(f"report templates not found (looked in {', '.join(map(str, candidates))})")


def _environment(folder: Path | None = None):
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(folder or template_dir())),
        undefined=jinja2.StrictUndefined,
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
    )


def render_template(name: str, context: dict, folder: Path | None = None) -> str:
    """Render template ``name`` with ``context``; a missing value raises :class:`ReportError`."""
    import jinja2

    try:
        return _environment(folder).get_template(name).render(**context)
    except jinja2.UndefinedError as exc:
        raise ReportError(f"report template {name}: {exc.message} (the report context lacks this value)") from None
    except jinja2.TemplateNotFound as exc:
        raise ReportError(f"report template not found: {exc.name}") from None
    except jinja2.TemplateSyntaxError as exc:
        raise ReportError(f"report template {exc.filename or name}, line {exc.lineno}: {exc.message}") from None


# --------------------------------------------------------------------------- run folder


@dataclass
class RunFolder:
    """What a run saved, read back for reporting."""

    path: Path
    results: dict
    provenance: dict
    study: object  # tolerance.study.Study, loaded from the resolved study.toml
    rig_raw: dict
    samples: object | None = None  # pandas DataFrame or None
    extra: dict = field(default_factory=dict)

    def mode_samples(self, index: str) -> dict | None:
        """``{mode: array}`` of ``max_gap_mm`` or ``std_gap_mm``, or None without samples."""
        if self.samples is None:
            return None
        return {m: self.samples[f"{m}.{index}"].to_numpy() for m in self.results["modes"]}


def read_json(path: Path, command: str = "tolerance run") -> dict:
    """A result file of ``command``; a missing or broken file is a DataFileError."""
    if not path.is_file():
        raise DataFileError(f"{path}: not found; is {path.parent} a results folder of '{command}'?")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{path}: not valid JSON ({exc})") from None


def load_run(run_dir) -> RunFolder:
    """Read a results folder written by ``tolerance run``."""
    from .study import load_study

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise DataFileError(f"{run_dir}: no such results folder")
    results = read_json(run_dir / RESULTS)
    for key in ("schema_version", "modes", "samples", "seed", "threshold_mm"):
        if key not in results:
            raise DataFileError(f"{run_dir / RESULTS}: field {key!r} missing; not a results file of tolerance")
    if results["schema_version"] != 1:
        raise DataFileError(f"{run_dir / RESULTS}: schema_version {results['schema_version']!r} is not supported (1)")
    provenance = read_json(run_dir / PROVENANCE)
    if not (run_dir / STUDY).is_file():
        raise DataFileError(f"{run_dir / STUDY}: not found; the report needs the run's resolved study")
    study = load_study(run_dir / STUDY)
    rig_path = run_dir / RIG
    rig_raw = tomllib.loads(rig_path.read_text(encoding="utf-8")) if rig_path.is_file() else {}
    samples = None
    if (run_dir / "samples.parquet").is_file():
        import pandas as pd

        samples = pd.read_parquet(run_dir / "samples.parquet")
    elif (run_dir / "samples.csv").is_file():
        import pandas as pd

        samples = pd.read_csv(run_dir / "samples.csv")
    if samples is not None:
        need = [f"{m}.{i}" for m in results["modes"] for i in ("max_gap_mm", "std_gap_mm")]
        missing = [c for c in need if c not in samples.columns]
        if missing:
            raise DataFileError(f"{run_dir}: samples file lacks column(s) {', '.join(missing)}")
    return RunFolder(run_dir, results, provenance, study, rig_raw, samples)


# --------------------------------------------------------------------------- formatting


def _need(value, what: str):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        raise ReportError(f"report: value {what} is missing from the results (got {value!r})")
    return value


def f_mm(v, what="a length", digits=4) -> str:
    return f"{_need(v, what):.{digits}f}"


def f_pct(v, what="a percentage", digits=1) -> str:
    return f"{_need(v, what):.{digits}f}"


def f_decline(v) -> str:
    """Decline rate in percent; ``—`` for the reference mode (None by definition)."""
    return "—" if v is None else f"{v:.1f}"


def f_num(v, what="a number", digits=2) -> str:
    return f"{_need(v, what):.{digits}f}"


def _g(v, unit: str = "") -> str:
    text = f"{v:.6g}"
    return f"{text} {unit}".strip()


def _arcsec(rad: float) -> str:
    return f"{rad / _ARCSEC:.2f}"


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):.6g}"


# --------------------------------------------------------------------------- context


def _result_tables(results: dict) -> list[dict]:
    conf = f"{100 * results['confidence']:g}"
    tables = []
    for key, sym in (("max_gap_mm", "max(Δ)"), ("std_gap_mm", "σ(Δ)")):
        rows = []
        for name, m in results["modes"].items():
            s = m[key]
            where = f"modes.{name}.{key}"
            row = [
                name,
                f_mm(s["mean"], f"{where}.mean"),
                f"{f_mm(s['mean_ci'][0], where)}–{f_mm(s['mean_ci'][1], where)}",
                f_decline(s["decline_mean_pct"]),
                f_mm(s["upper_95"], f"{where}.upper_95"),
                f_decline(s["decline_upper_pct"]),
                f_mm(s["std"], f"{where}.std"),
                f_num(s["skewness"], f"{where}.skewness"),
                f_num(s["excess_kurtosis"], f"{where}.excess_kurtosis"),
            ]
            if key == "max_gap_mm":
                lo, hi = m["qualified_rate_ci"]
                row += [f_pct(100 * m["qualified_rate"], f"modes.{name}.qualified_rate"),
                        f"{f_pct(100 * lo)}–{f_pct(100 * hi)}"]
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
    return tables


def _kv(caption: str, rows: list[tuple[str, str]], note: str = "") -> dict:
    return {"caption": caption, "header": None, "rows": [list(r) for r in rows], "kv": True, "left": 2, "note": note}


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
    from .statistics import upper_label

    return upper_label(results["upper_limit"], results["confidence"])


def _conclusion(results: dict, target: float) -> list[str]:
    modes = results["modes"]
    ref = results.get("reference_mode")
    thr = results["threshold_mm"]
    lines = []
    best = min(modes, key=lambda m: modes[m]["max_gap_mm"]["mean"])
    b = modes[best]
    text = (
        f"Best mode: {b.get('label', best)} ({best}), with mean max(Δ) {f_mm(b['max_gap_mm']['mean'])} mm, "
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
    by_rate = max(modes, key=lambda m: modes[m]["qualified_rate"])
    if by_rate != best:
        lines.append(
            f"The highest qualified rate is that of {by_rate} ({f_pct(100 * modes[by_rate]['qualified_rate'])} %)."
        )
    for name, m in modes.items():
        rate, (lo, hi) = m["qualified_rate"], m["qualified_rate_ci"]
        if lo >= target:
            verdict = "meets"
            why = f"the whole interval {f_pct(100 * lo)}–{f_pct(100 * hi)} % lies above it"
        elif hi < target:
            verdict = "does not meet"
            why = f"the whole interval {f_pct(100 * lo)}–{f_pct(100 * hi)} % lies below it"
        else:
            verdict = "is not shown to meet"
            why = f"the interval {f_pct(100 * lo)}–{f_pct(100 * hi)} % contains the target"
        lines.append(
            f"{m.get('label', name)} ({name}): qualified rate {f_pct(100 * rate)} % {verdict} the target of "
            f"{100 * target:g} %; {why}."
        )
    out = {n: m.get("out_of_limits", 0) for n, m in modes.items() if m.get("out_of_limits")}
    if out:
        lines.append(
            "Warning: some NC commands fell outside the joint limits ("
            + ", ".join(f"{n}: {c} rotors" for n, c in out.items()) + ")."
        )
    return lines


def _rig_tables(study, rig_raw: dict) -> list[dict]:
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
            _deg(th), _g(d), _g(a), _deg(al), _deg(be), lim,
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
    e = rig.static_errors.reshape(chain.n_links, 5)
    rows = []
    for i in range(chain.n_links):
        slot = int(chain.joint_slots[i])
        cells = [
            _arcsec(e[i, 0]), f"{1000 * e[i, 1]:.2f}", f"{1000 * e[i, 2]:.2f}", _arcsec(e[i, 3]), _arcsec(e[i, 4]),
        ]
        cells[slot] = "motion"
        rows.append([str(i + 1), rig.joint_names[i], *cells])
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
    drives = rig_raw.get("drives", [])
    sigmas = rig.drives.precision_sigmas
    rows = []
    for dr in drives:
        prec = [(k, v) for k, v in dr.items() if k.startswith("precision_")]
        text = ", ".join(f"± {v:g} {_unit_label(k.removeprefix('precision_'))}" for k, v in prec) or "—"
        if dr.get("kind") == "elevator_pair":
            what = (f"elevator pair → {dr['translation_joint']}, {dr['pitch_joint']} "
                    f"(spacing {dr['spacing_mm']:g} mm, Eq. 17)")
        else:
            what = f"joint {dr.get('joint', '?')}"
        rows.append([dr.get("name", "?"), what, text + " each" if dr.get("kind") == "elevator_pair" else text])
    jsig = rig.drives.joint_sigma()
    sig_text = "; ".join(
        f"{n} {(1000 * s):.3g} µm" if u == "mm" else f"{n} {s / _ARCSEC:.3g}″"
        for n, s, u in zip(rig.joint_names, jsig, rig.joint_units, strict=True)
    )
    tables.append({
        "caption": "Drive precisions (random motion errors)",
        "header": ["drive", "acts on", "precision"],
        "rows": rows,
        "kv": False,
        "left": 2,
        "note": f"A precision ±p is read as p = {sigmas:g}·σ (normal). Resulting σ of each joint's motion error: {sig_text}.",
    })
    return tables


def _unit_label(unit: str) -> str:
    return {"arcsec": "″", "deg": "°", "um": "µm"}.get(unit, unit)


def _scenario_tables(study, results: dict) -> list[dict]:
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
        {"key": "Pre-docking stand-off", "value": f"{sc.standoff:g} mm"},
        {"key": "Fixed-part position scatter σ (x, y, z)", "value": f"{sc.sigma_position:g} mm"},
        {"key": "Fixed-part tilt scatter σ (α, β)", "value": f"{math.degrees(sc.sigma_tilt):g}°"},
        {"key": "Fixed-part roll scatter σ (γ)", "value": f"{math.degrees(sc.sigma_roll):g}°"},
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
    return [_kv("Docking task, model and compensation", [(r["key"], r["value"]) for r in rows])]


def _provenance_rows(p: dict, rows: list[tuple], path: Path, api: str, wall: str | None = None) -> list[dict]:
    """Provenance table: the kind-specific ``rows`` ``(key, value, monospace)`` first,
    then what every result folder records (start, wall time, versions, command, folder)."""
    rows = [("Study file", p.get("study_file") or "—", True),
            ("Study file SHA-256", p.get("study_sha256") or "—", True), *rows]
    rows += [
        ("Run started (UTC)", p.get("started_utc", "—"), False),
        ("Wall time", wall or (f"{p['wall_time_s']:.1f} s" if "wall_time_s" in p else "—"), False),
        ("Package and libraries", ", ".join(f"{k} {v}" for k, v in p.get("versions", {}).items() if v), False),
        ("Command", " ".join(p["command"]) if p.get("command") else f"Python API ({api})", True),
        ("Results folder", str(path), True),
    ]
    return [{"key": k, "value": v, "mono": mono} for k, v, mono in rows]


def _provenance(run: RunFolder) -> list[dict]:
    p = run.provenance
    rng = p.get("rng", {})
    wall = (f"{p['wall_time_s']:.2f} s (simulation {p.get('simulation_time_s', float('nan')):.2f} s)"
            if "wall_time_s" in p else "—")
    return _provenance_rows(p, [
        ("Rig file", p.get("rig_file") or "—", True),
        ("Rig file SHA-256", p.get("rig_sha256") or "—", True),
        ("Seed", f"{p.get('seed', run.results['seed'])} ({p.get('seed_source', '?')})", False),
        ("Rotors", f"{run.results['samples']:,}", False),
        ("Random numbers", f"{rng.get('bit_generator', '?')}, {rng.get('seeding', '?')}, "
                           f"{rng.get('block_rotors', '?')} rotors per block", False),
        ("Engine", f"{p.get('engine', '?')}, chunk {p.get('chunk_size', '?')} rotors, {p.get('workers', '?')} worker(s)", False),
        ("Platform", p.get("platform", "—"), False),
    ], run.path, "run_study", wall)


_STAT_FIELDS = ("mean", "std", "skewness", "excess_kurtosis", "upper_95")


def check_results(results: dict, where: str = RESULTS) -> None:
    """Every value the report shows is present and finite (else :class:`ReportError`
    naming the field); decline rates may be None only for the reference mode."""
    ref = results.get("reference_mode")
    for name, m in results["modes"].items():
        for key in ("max_gap_mm", "std_gap_mm"):
            if not isinstance(m.get(key), dict):
                raise ReportError(f"{where}: modes.{name}.{key} is missing")
            for f in _STAT_FIELDS:
                _need(m[key].get(f), f"modes.{name}.{key}.{f}")
            ci = m[key].get("mean_ci") or [None, None]
            for v in ci:
                _need(v, f"modes.{name}.{key}.mean_ci")
            if name != ref and ref is not None:
                for f in ("decline_mean_pct", "decline_upper_pct"):
                    _need(m[key].get(f), f"modes.{name}.{key}.{f}")
        _need(m.get("qualified_rate"), f"modes.{name}.qualified_rate")
        for v in m.get("qualified_rate_ci") or [None, None]:
            _need(v, f"modes.{name}.qualified_rate_ci")


def build_context(
    run: RunFolder, figures: list[dict] | None = None, report_date: str | None = None, sensitivity: dict | None = None,
    validation: dict | None = None,
) -> dict:
    """The template context of an accuracy report: formatted strings only."""
    res = run.results
    check_results(res, str(run.path / RESULTS))
    study = run.study
    title = res["study"].get("title") or res["study"]["name"]
    date = report_date or _dt.date.today().isoformat()
    upper = _upper(res)
    glance = _kv("Run at a glance", [
        ("Rig", f"{study.rig.name}: {study.rig.title}"),
        ("Rotors simulated", f"{res['samples']:,} (seed {res['seed']})"),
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
        "model_notes": _model_notes(study, res),
        "results_intro": (
            f"Gaps Δ between the rotor end faces at {res['model']['measuring_points']} points on a circle of "
            f"R = {res['model']['radius_mm']:g} mm ({res['model']['gap']} gap). Per rotor, max(Δ) and σ(Δ) "
            f"(n−1 divisor); per mode, their statistics over the {res['samples']:,} rotors."
        ),
        "result_tables": _result_tables(res),
        "results_notes": (
            "Modes: " + "; ".join(f"{n} = {m.get('label', n)}" for n, m in res["modes"].items()) + ". "
            f"U95 = {upper}. Decline rates (%) = 100·(1 − mode/{ref}), for the mean and for U95"
            + ("" if ref else " (no reference mode in this study)")
            + f". Qualified: max(Δ) ≤ {res['threshold_mm']:g} mm, with a Wilson interval. "
            "Skewness and excess kurtosis are the sample (biased) moments, 0 for a normal distribution."
        ),
        "figures": figures or [],
        "no_figures_reason": "" if run.samples is not None else (
            "This run saved no per-rotor samples (output.samples_format = \"none\"), so the histograms and "
            "distribution functions cannot be drawn without recomputing; re-run with samples_format = \"parquet\"."
        ),
        "input_tables": _rig_tables(study, run.rig_raw) + _scenario_tables(study, res),
        "provenance": _provenance(run),
        "sensitivity": sensitivity,
        "validation": validation,
        "secno": {s["id"]: s["number"] for s in sections},
        "reproduce": (
            f"Reproduce: tolerance run {run.path / STUDY} -o NEW_DIR (the resolved study holds seed "
            f"{res['seed']} and {res['samples']:,} rotors; the numbers do not depend on chunk size or workers)."
        ),
    }


# --------------------------------------------------------------------------- figures


def make_figures(run: RunFolder) -> list[tuple[str, str, str, str]]:
    """``(file name, title, caption, svg text)`` of every figure the run's data allow."""
    from . import figures as F

    res = run.results
    out = []
    thr = res["threshold_mm"]
    smax, sstd = run.mode_samples("max_gap_mm"), run.mode_samples("std_gap_mm")
    bins = run.study.histogram_bins
    if smax is not None:
        out.append(("hist_max.svg", "Histograms of max(Δ)",
                    f"Distribution of max(Δ) per mode (density), with the fitted normal (mean, SD), the threshold "
                    f"{thr:g} mm (dashed) and U95 (dotted); cf. the paper's Fig. 7.",
                    F.to_svg(F.histograms(res, smax, "max", bins=bins))))
        out.append(("hist_std.svg", "Histograms of σ(Δ)",
                    "Distribution of σ(Δ) per mode (density), with the fitted normal and U95 (dotted).",
                    F.to_svg(F.histograms(res, sstd, "std", bins=bins))))
        out.append(("ecdf.svg", "Empirical CDFs",
                    f"Empirical cumulative distributions of max(Δ) (left, threshold {thr:g} mm dashed) and σ(Δ) "
                    "(right) of all modes.",
                    F.to_svg(F.ecdf(res, smax, sstd))))
    out.append(("qualified.svg", "Qualified rates",
                f"Qualified rate per mode (max(Δ) ≤ {thr:g} mm) with its {100 * res['confidence']:g} % Wilson "
                f"interval; dashed: the target {100 * run.study.qualified_rate_target:g} %.",
                F.to_svg(F.qualified_rates(res, target=run.study.qualified_rate_target))))
    if res.get("reference_mode") and len(res["modes"]) > 1:
        out.append(("decline.svg", "Decline rates",
                    f"Decline rates against {res['reference_mode']}: of the mean and of U95, for max(Δ) and σ(Δ).",
                    F.to_svg(F.decline_rates(res))))
    return out


# --------------------------------------------------------------------------- writing


def render_html(
    run: RunFolder, figure_dir: str = FIGURES, report_date: str | None = None, sensitivity: dict | None = None,
    validation: dict | None = None,
) -> tuple[str, list]:
    """HTML of the accuracy report and its figures ``[(file name, svg text)]``
    (referenced as ``figure_dir/<name>``); ``sensitivity`` (a loaded
    ``sensitivity.json``) adds the sensitivity section."""
    check_results(run.results, str(run.path / RESULTS))
    figs = make_figures(run)
    sens_ctx = None
    if sensitivity is not None:
        from .sensitivity_report import check, sensitivity_context, sensitivity_figures

        check(sensitivity)
        sfigs = sensitivity_figures(sensitivity)
        sens_ctx = sensitivity_context(
            sensitivity, [{"src": f"{figure_dir}/{n}", "title": t, "caption": c} for n, t, c, _ in sfigs])
        figs = figs + sfigs
    val_ctx = None
    if validation is not None:
        from .validation_report import validation_context, validation_figures

        vfigs = validation_figures(validation)
        val_ctx = validation_context(
            validation, [{"src": f"{figure_dir}/{n}", "title": t, "caption": c} for n, t, c, _ in vfigs])
        figs = figs + vfigs
    context = build_context(
        run,
        figures=[{"src": f"{figure_dir}/{name}", "title": title, "caption": cap} for name, title, cap, _ in figs
                 if not name.startswith(("sobol_", "convergence_", "morris_", "validation_"))],
        report_date=report_date,
        sensitivity=sens_ctx,
        validation=val_ctx,
    )
    return render_template(TEMPLATE, context), [(name, svg) for name, _, _, svg in figs]


def _standalone(template: str, data: dict, figs: list, key: str, make_context, provenance: list[dict],
                figure_dir: str, report_date: str | None):
    """HTML of a stand-alone (sensitivity or validation) report and its figures."""
    ctx = {
        "title": data["study"].get("title") or data["study"]["name"],
        "report_date": report_date or _dt.date.today().isoformat(),
        "tool_version": __version__,
        "study": {"name": data["study"]["name"], "description": data["study"].get("description", "")},
        key: make_context(data, [{"src": f"{figure_dir}/{n}", "title": t, "caption": c} for n, t, c, _ in figs]),
        "provenance": provenance,
    }
    return render_template(template, ctx), [(n, svg) for n, _, _, svg in figs]


def render_sensitivity_html(sens: dict, path: Path, figure_dir: str = FIGURES, report_date: str | None = None):
    """HTML of a stand-alone sensitivity report and its figures."""
    from .sensitivity_report import check, sensitivity_context, sensitivity_figures

    check(sens)
    p = sens.get("provenance", {})
    prov = _provenance_rows(p, [
        ("Rig file SHA-256", p.get("rig_sha256") or "—", True),
        ("Seed", f"{p.get('seed', sens['seed'])} ({p.get('seed_source', '?')})", False),
        ("Sampler", p.get("sampler", "—"), True),
        ("Analyzer", p.get("analyzer", "—"), True),
    ], path, "run_sensitivity")
    return _standalone("sensitivity.html.j2", sens, sensitivity_figures(sens), "sens", sensitivity_context, prov,
                       figure_dir, report_date)


def render_validation_html(val: dict, path: Path, figure_dir: str = FIGURES, report_date: str | None = None):
    """HTML of a stand-alone validation report and its figures."""
    from .validation_report import validation_context, validation_figures

    p = val.get("provenance", {})
    prov = _provenance_rows(p, [
        ("Measurement file", p.get("measurements_file") or "—", True),
        ("Measurement file SHA-256", p.get("measurements_sha256") or "—", True),
        ("Simulation", f"{p.get('simulation', '?')} ({p.get('simulation_samples', '?'):,} rotors, seed "
                       f"{p.get('simulation_seed', '?')})" if isinstance(p.get("simulation_samples"), int) else "—", True),
    ], path, "run_validation")
    return _standalone("validation.html.j2", val, validation_figures(val), "val", validation_context, prov,
                       figure_dir, report_date)


def write_report(
    run_dir, *, html: bool = False, pdf: bool = True, out_dir=None, report_date=None, shown_as=None,
    sensitivity=None, validation=None,
) -> dict:
    """Render the report of a results folder; returns ``{"pdf": path, "html": path, "seconds": t}``.

    ``run_dir`` is a Monte Carlo results folder (accuracy report), a sensitivity
    folder or a validation folder. ``sensitivity`` / ``validation`` (such folders)
    add their sections to an accuracy report; subfolders ``sensitivity/`` and
    ``validation/`` of the run folder are added without being named. Files go into ``out_dir`` (default:
    the folder itself): ``report.pdf``, ``report.html`` if ``html``, and the figures
    in ``figures/``. Each file is written atomically; nothing else in the folder is
    touched. ``shown_as`` is the folder name the report prints (for a folder still
    being assembled under a temporary name).
    """
    from .io import SENSITIVITY_JSON, VALIDATION_JSON
    from .sensitivity_report import load_sensitivity
    from .validation_report import load_validation

    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir
    shown = Path(shown_as) if shown_as is not None else run_dir
    if (run_dir / SENSITIVITY_JSON).is_file() and not (run_dir / RESULTS).is_file():
        text, figs = render_sensitivity_html(load_sensitivity(run_dir), shown, report_date=report_date)
    elif (run_dir / VALIDATION_JSON).is_file() and not (run_dir / RESULTS).is_file():
        text, figs = render_validation_html(load_validation(run_dir), shown, report_date=report_date)
    else:
        run = load_run(run_dir)
        run.path = shown
        # a sensitivity or validation result kept inside the run folder joins the report by itself
        if sensitivity is None and (run_dir / "sensitivity" / SENSITIVITY_JSON).is_file():
            sensitivity = run_dir / "sensitivity"
        if validation is None and (run_dir / "validation" / VALIDATION_JSON).is_file():
            validation = run_dir / "validation"
        sens = load_sensitivity(sensitivity) if sensitivity is not None else None
        val = load_validation(validation) if validation is not None else None
        text, figs = render_html(run, report_date=report_date, sensitivity=sens, validation=val)
    fig_dir = out / FIGURES
    fig_dir.mkdir(parents=True, exist_ok=True)
    for name, svg in figs:
        atomic_write_text(fig_dir / name, svg)
    written = {}
    if html:
        atomic_write_text(out / REPORT_HTML, text)
        written["html"] = out / REPORT_HTML
    if pdf:
        try:
            import weasyprint
        except (ImportError, OSError) as exc:  # OSError: pango/cairo libraries missing
            raise ReportError(
                f"PDF rendering needs weasyprint and its system libraries (pango): {exc}; "
                "use --html for an HTML report"
            ) from None
        data = weasyprint.HTML(string=text, base_url=str(out.resolve()) + "/").write_pdf()
        atomic_write_bytes(out / REPORT_PDF, data)
        written["pdf"] = out / REPORT_PDF
    written["seconds"] = time.perf_counter() - t0
    return written
