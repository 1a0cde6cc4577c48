"""Rendering reports: HTML from the templates, PDF through weasyprint, files written atomically.

A report is built from what a results folder saved, never by recomputing: the
accuracy report of a run folder (with optional sensitivity and validation
sections), or the stand-alone report of a sensitivity or validation folder. Figures
are matplotlib SVG files written to ``figures/`` beside the report and embedded as
vector graphics. The PDF renderer reads those figures and nothing else
(:mod:`tolerance.report.url_fetcher`); ``figures/`` must be a real folder, and every
write replaces a planted link rather than following it (:mod:`tolerance.report.folder_files`).
"""

from __future__ import annotations

import datetime as _dt
import time
from pathlib import Path

from .. import __version__
from ..errors import ReportError
from ..results.allocation_folder import load_allocation
from ..results.diff_folder import load_diff
from ..results.folder import atomic_write_bytes
from ..results.names import RESULTS, SENSITIVITY_JSON, VALIDATION_JSON
from ..results.output import folder_kind
from ..results.run_folder import RunFolder, load_run
from ..results.sensitivity_folder import load_sensitivity
from ..results.validation_folder import load_validation
from .accuracy import build_context, check_results, make_figures
from .allocation import allocation_context, allocation_figures, check_allocation
from .combined import page_one
from .diff import render_diff_html
from .figure_cache import MANIFEST, FigureCache
from .folder_files import SAFE_NAME, check_figures_dir
from .provenance import provenance_rows
from .sensitivity import check_sensitivity, sensitivity_context, sensitivity_figures
from .templates import TEMPLATE, render_template
from .validation import validation_context, validation_figures

__all__ = ["render_html", "render_sensitivity_html", "render_validation_html", "render_allocation_html",
           "write_report", "REPORT_PDF",
           "REPORT_HTML", "FIGURES"]

REPORT_PDF = "report.pdf"
REPORT_HTML = "report.html"
#: The accuracy report with --sensitivity / --validation sections (the plain report stays).
COMBINED_PDF = "report-combined.pdf"
COMBINED_HTML = "report-combined.html"
FIGURES = "figures"


def render_html(
    run: RunFolder, figure_dir: str = FIGURES, report_date: str | None = None, sensitivity: dict | None = None,
    validation: dict | None = None, cache: FigureCache | None = None, sensitivity_path: Path | None = None,
    validation_path: Path | None = None,
) -> tuple[str, list]:
    """HTML of the accuracy report and its figures ``[(file name, svg text)]``
    (referenced as ``figure_dir/<name>``); ``sensitivity`` (a loaded
    ``sensitivity.json``) adds the sensitivity section. With a ``cache``, unchanged
    accuracy figures are not redrawn."""
    check_results(run.results, str(run.path / RESULTS))
    figs = make_figures(run, cache)
    sens_ctx = None
    if sensitivity is not None:
        check_sensitivity(sensitivity)
        sfigs = sensitivity_figures(sensitivity)
        sens_ctx = sensitivity_context(
            sensitivity, [{"src": f"{figure_dir}/{n}", "title": t, "caption": c} for n, t, c, _ in sfigs])
        figs = figs + sfigs
    val_ctx = None
    if validation is not None:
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
        page_one=page_one(sensitivity, validation),
        more_provenance=[
            *([("Sensitivity section", sensitivity_provenance(sensitivity, sensitivity_path or Path("—")))]
              if sensitivity is not None else []),
            *([("Validation section", validation_provenance(validation, validation_path or Path("—")))]
              if validation is not None else []),
        ],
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


def sensitivity_provenance(sens: dict, path: Path) -> list[dict]:
    """Provenance rows of a sensitivity result."""
    p = sens.get("provenance", {})
    return provenance_rows(p, [
        ("Rig file", p.get("rig_file") or "—", True),
        ("Rig file SHA-256", p.get("rig_sha256") or "—", True),
        ("Seed", f"{p.get('seed', sens['seed'])} ({p.get('seed_source', '?')})", False),
        ("Sampler", p.get("sampler", "—"), True),
        ("Analyzer", p.get("analyzer", "—"), True),
    ], path, "run_sensitivity")


def render_sensitivity_html(sens: dict, path: Path, figure_dir: str = FIGURES, report_date: str | None = None):
    """HTML of a stand-alone sensitivity report and its figures."""
    check_sensitivity(sens)
    return _standalone("sensitivity.html.j2", sens, sensitivity_figures(sens), "sens", sensitivity_context,
                       sensitivity_provenance(sens, path), figure_dir, report_date)


def validation_provenance(val: dict, path: Path) -> list[dict]:
    """Provenance rows of a validation result."""
    p = val.get("provenance", {})
    return provenance_rows(p, [
        ("Measurement file", p.get("measurements_file") or "—", True),
        ("Measurement file SHA-256", p.get("measurements_sha256") or "—", True),
        ("Simulation", f"{p.get('simulation', '?')} ({p.get('simulation_samples', '?'):,} rotors, seed "
                       f"{p.get('simulation_seed', '?')})" if isinstance(p.get("simulation_samples"), int) else "—", True),
    ], path, "run_validation")


def render_validation_html(val: dict, path: Path, figure_dir: str = FIGURES, report_date: str | None = None):
    """HTML of a stand-alone validation report and its figures."""
    return _standalone("validation.html.j2", val, validation_figures(val), "val", validation_context,
                       validation_provenance(val, path), figure_dir, report_date)


def render_allocation_html(alloc: dict, path: Path, figure_dir: str = FIGURES, report_date: str | None = None):
    """HTML of an allocation report and its figures."""
    check_allocation(alloc)
    p = alloc.get("provenance", {})
    prov = provenance_rows(p, [
        ("Rig file", p.get("rig_file") or "—", True),
        ("Rig file SHA-256", p.get("rig_sha256") or "—", True),
        ("Seed", f"{p.get('seed', alloc['seed'])} ({p.get('seed_source', '?')}); verification seed "
                 f"{p.get('verification_seed', '?')}", False),
        ("Dockings", f"{p.get('crn_samples', '?'):,} CRN, {p.get('verify_samples', '?'):,} verification"
         if isinstance(p.get("crn_samples"), int) and isinstance(p.get("verify_samples"), int) else "—", False),
        ("Optimiser", f"{p.get('optimiser', '?')}; engine {p.get('engine', '?')}", False),
    ], path, "run_allocation")
    return _standalone("allocation.html.j2", alloc, allocation_figures(alloc), "alloc", allocation_context, prov,
                       figure_dir, report_date)


#: The report of each kind of results folder that stands alone (:func:`~tolerance.results.output.folder_kind`,
#: by the result file it holds): its loader and its renderer. A run folder gets the accuracy report.
STANDALONE = {
    "sensitivity": (load_sensitivity, render_sensitivity_html),
    "validation": (load_validation, render_validation_html),
    "allocation": (load_allocation, render_allocation_html),
    "diff": (load_diff, render_diff_html),
}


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
    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir
    check_figures_dir(run_dir / FIGURES)  # before the cache reads from it
    check_figures_dir(out / FIGURES)
    shown = Path(shown_as) if shown_as is not None else run_dir
    combined = sensitivity is not None or validation is not None
    cache = None
    kind = folder_kind(run_dir)
    if combined and kind not in (None, "run"):
        raise ReportError(f"{run_dir}: is a {kind} folder; --sensitivity and --validation add sections to the "
                          "accuracy report of a 'tolerance run' folder")
    if kind in STANDALONE:
        load, render = STANDALONE[kind]
        text, figs = render(load(run_dir), shown, report_date=report_date)
    else:
        run = load_run(run_dir)
        run.path = shown
        cache = FigureCache(run_dir / FIGURES)
        # a sensitivity or validation result kept inside the run folder joins the report by itself
        if sensitivity is None and (run_dir / "sensitivity" / SENSITIVITY_JSON).is_file():
            sensitivity = run_dir / "sensitivity"
        if validation is None and (run_dir / "validation" / VALIDATION_JSON).is_file():
            validation = run_dir / "validation"
        sens = load_sensitivity(sensitivity) if sensitivity is not None else None
        val = load_validation(validation) if validation is not None else None
        text, figs = render_html(run, report_date=report_date, sensitivity=sens, validation=val, cache=cache,
                                 sensitivity_path=Path(sensitivity) if sensitivity is not None else None,
                                 validation_path=Path(validation) if validation is not None else None)
    _write_figures(out / FIGURES, run_dir / FIGURES, figs, cache)
    written = {}
    # a report with sections named on the command line is written beside the plain one
    pdf_name, html_name = (COMBINED_PDF, COMBINED_HTML) if combined else (REPORT_PDF, REPORT_HTML)
    if html:
        _write(out / html_name, text.encode("utf-8"))
        written["html"] = out / html_name
    if pdf:
        try:
            import weasyprint  # noqa: F401 - first, so that a missing weasyprint reads as such

            from .url_fetcher import render_pdf
        except (ImportError, OSError) as exc:  # OSError: pango/cairo libraries missing
            raise ReportError(
                f"PDF rendering needs weasyprint and its system libraries (pango): {exc}; "
                "use --html for an HTML report"
            ) from None
        data = render_pdf(text, out, str(shown / html_name), [f"{FIGURES}/{name}" for name, _ in figs])
        _write(out / pdf_name, data)
        written["pdf"] = out / pdf_name
    written["seconds"] = time.perf_counter() - t0
    return written


def _write_figures(fig_dir: Path, cache_dir: Path, figs: list, cache: FigureCache | None) -> None:
    """Write the figures (each atomically: a link planted under a figure's name is replaced, not
    followed) and the cache's manifest into ``fig_dir``, a real folder; a figure the cache took
    from ``cache_dir`` unchanged is not rewritten there."""
    check_figures_dir(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    check_figures_dir(fig_dir)
    for name, svg in figs:
        if not SAFE_NAME.fullmatch(name):  # pragma: no cover - every name is made by figure_file or fixed
            raise ReportError(f"report: figure file name {name!r} is not a safe name")
        if cache is None or name not in cache.hits or fig_dir != cache_dir:
            _write(fig_dir / name, svg.encode("utf-8"))
    if cache is not None:
        _write(fig_dir / MANIFEST, cache.manifest.encode("utf-8"))


def _write(path: Path, data: bytes) -> None:
    """One file of the report, atomically; a name taken by a folder (or a folder that cannot be
    written) is a one-line :class:`ReportError` naming it."""
    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        raise ReportError(f"{path}: cannot be written ({exc.strerror or exc}); the report writes it there "
                          "(remove what is in the way and re-render)") from None
