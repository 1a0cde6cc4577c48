"""Accuracy reports: PDF text against results.json, HTML without weasyprint, loud failures."""

import hashlib
import json
import sys

import pytest

from tolerance.cli import main
from tolerance.errors import ReportError
from tolerance.report.accuracy import build_context
from tolerance.report.render import write_report
from tolerance.report.templates import render_template
from tolerance.results.run_folder import load_run

from .conftest import STUDY_FILE


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "run"
    args = ["run", str(STUDY_FILE), "-o", str(out), "--samples", "2000", "--seed", "3", "--no-progress"]
    assert main(args) == 0
    return out


def _pdf_text(path):
    pypdf = pytest.importorskip("pypdf")
    return "\n".join(page.extract_text() for page in pypdf.PdfReader(path).pages)


def test_page_one_verdicts_and_capability_carry_the_results_numbers(run_dir):
    """Page 1: one verdict row per mode (PASS / FAIL / NOT SHOWN from the interval against the
    target) with ppm and Ppu; the capability table repeats results.json's numbers."""
    from pypdf import PdfReader

    res = json.loads((run_dir / "results.json").read_text())
    study_target = 0.97  # report.qualified_rate_target of the paper study
    page1 = PdfReader(str(run_dir / "report.pdf")).pages[0].extract_text()
    assert "Verdict per mode" in page1
    for name, m in res["modes"].items():
        lo, hi = m["qualified_rate_ci"]
        want = "PASS" if lo >= study_target else ("FAIL" if hi < study_target else "NOT SHOWN")
        line = next(ln for ln in page1.splitlines() if ln.startswith(name + " "))
        assert want in line and f"{m['capability']['nonconforming_ppm']:,.0f}" in line, line
        assert f"{m['capability']['ppu_normal']:.2f}" in line
    text = _pdf_text(run_dir / "report.pdf")
    assert "Capability against USL = 0.08 mm" in text


def test_run_writes_report_with_the_tables_numbers(run_dir):
    pdf = run_dir / "report.pdf"
    assert pdf.is_file() and pdf.read_bytes()[:5] == b"%PDF-"
    assert {p.name for p in (run_dir / "figures").iterdir() if p.suffix == ".svg"} == {
        "hist_max.svg", "hist_std.svg", "ecdf.svg", "qualified.svg", "decline.svg"}
    assert (run_dir / "figures" / ".cache.json").is_file()
    text = _pdf_text(pdf)
    res = json.loads((run_dir / "results.json").read_text())
    assert res["study"]["name"] in text and res["study"]["title"].split(":")[0] in text
    assert f"{res['samples']:,}" in text and str(res["seed"]) in text
    for name, m in res["modes"].items():
        for key in ("max_gap_mm", "std_gap_mm"):
            s = m[key]
            for value in (s["mean"], s["upper"], s["std"]):
                assert f"{value:.4f}" in text, (name, key, value)
            if s["decline_mean_pct"] is not None:
                assert f"{s['decline_mean_pct']:.1f}" in text
        assert f"{100 * m['qualified_rate']:.1f}" in text
    assert res["provenance"]["study_sha256"][:32] in text.replace("\n", "")
    assert "Page 1 of" in text


def test_report_rerenders_without_touching_results(run_dir, capsys):
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in run_dir.iterdir() if p.is_file()}
    assert main(["report", str(run_dir), "--html"]) == 0
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in run_dir.iterdir() if p.is_file()}
    for name in ("results.json", "provenance.json", "samples.parquet", "study.toml", "rig.toml"):
        assert after[name] == before[name]
    html = (run_dir / "report.html").read_text()
    assert 'src="figures/hist_max.svg"' in html
    assert str(run_dir / "report.pdf") in capsys.readouterr().out


def test_html_renders_without_weasyprint(run_dir, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "weasyprint", None)  # import fails
    out = write_report(run_dir, html=True, pdf=False, out_dir=tmp_path)
    html = out["html"].read_text()
    res = json.loads((run_dir / "results.json").read_text())
    assert f"{res['modes']['II-2']['max_gap_mm']['mean']:.4f}" in html
    assert "<img" in html and (tmp_path / "figures" / "ecdf.svg").read_text().startswith("<?xml")
    with pytest.raises(ReportError, match="weasyprint"):
        write_report(run_dir, pdf=True, out_dir=tmp_path)


def test_template_missing_value_fails_loudly(tmp_path):
    (tmp_path / "t.html.j2").write_text("<p>{{ study.name }} {{ not_given }}</p>")
    with pytest.raises(ReportError, match="not_given"):
        render_template("t.html.j2", {"study": {"name": "x"}}, folder=tmp_path)
    (tmp_path / "u.html.j2").write_text("<p>{{ study.nope }}</p>")
    with pytest.raises(ReportError, match="nope"):
        render_template("u.html.j2", {"study": {"name": "x"}}, folder=tmp_path)


def test_missing_result_value_fails_loudly(run_dir):
    run = load_run(run_dir)
    run.results["modes"]["I"]["max_gap_mm"]["mean"] = None
    with pytest.raises(ReportError, match=r"modes\.I\.max_gap_mm\.mean"):
        build_context(run)


def test_report_of_a_non_run_folder_is_a_clean_error(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and "results.json" in err and "Traceback" not in err
    assert main(["report", str(tmp_path / "nope")]) == 1


def test_no_report_flag_and_conclusion(tmp_path, run_dir):
    out = tmp_path / "r"
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "300", "--no-progress", "--no-report", "-q"]) == 0
    assert not (out / "report.pdf").exists() and not (out / "figures").exists()
    ctx = build_context(load_run(run_dir))
    lines = " ".join(ctx["conclusion"])
    assert "Best mode:" in lines and "target of 97 %" in lines
    assert "does not meet" in lines  # uncompensated docking is far below 97 %


def test_failed_report_keeps_the_results(tmp_path, monkeypatch, capsys):
    def broken(*a, **k):
        raise ReportError("report template accuracy.html.j2: 'x' is undefined")

    import tolerance.report.render as render

    monkeypatch.setattr(render, "write_report", broken)
    out = tmp_path / "r"
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "300", "--no-progress", "-q"]) == 1
    err = capsys.readouterr().err
    assert "report not written" in err and f"tolerance report {out}" in err
    assert (out / "results.json").is_file() and not (out / "report.pdf").exists()


@pytest.fixture(scope="module")
def sens_dir(tmp_path_factory):
    from .conftest import ROOT

    out = tmp_path_factory.mktemp("sens") / "s"
    study = ROOT / "studies" / "zhou2022-sensitivity.toml"
    assert main(["sensitivity", str(study), "--samples", "32", "-o", str(out), "--no-progress", "-q"]) == 0
    return out


def _st_cell(x, floor):
    """The report's ST cell: 3 significant figures, clipped to [0, 1] with its mark (methods §8.6)."""
    from tolerance.summaries.sensitivity_numbers import index_cell, sig3

    return "".join(index_cell(x["ST"], x["ST_conf"], floor)) + f" ± {sig3(x['ST_conf'], floor)}"


def test_sensitivity_folder_gets_its_own_report(sens_dir):
    text = _pdf_text(sens_dir / "report.pdf")
    data = json.loads((sens_dir / "sensitivity.json").read_text())
    assert "Sensitivity report" in text and data["study"]["name"] in text
    e = data["modes"]["II-2"]["max_gap"]
    assert _st_cell(e["ranking"][0], e["noise_floor"]) in text
    assert "Convergence" in text and "N = 32" in text
    assert {p.name for p in (sens_dir / "figures").iterdir()} >= {"sobol_none.svg", "convergence_II-2.svg"}


def test_accuracy_report_with_a_sensitivity_section(run_dir, sens_dir, tmp_path):
    """The HTML of the report (the PDF of a combined report is read in the test of page 1 below)."""
    import html
    import re

    out = write_report(run_dir, html=True, pdf=False, out_dir=tmp_path, sensitivity=sens_dir)
    text = html.unescape(re.sub(r"<[^>]+>", "", out["html"].read_text()))
    assert "Docking-accuracy report" in text and "Sensitivity" in text
    data = json.loads((sens_dir / "sensitivity.json").read_text())
    e = data["modes"]["none"]["axial"]
    assert _st_cell(e["ranking"][0], e["noise_floor"]) in text
    assert "6. Provenance" in text  # sensitivity became section 5, provenance moved to 6


def test_sensitivity_subfolder_joins_the_accuracy_report(run_dir, sens_dir, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    shutil.copytree(sens_dir, run / "sensitivity")
    out = write_report(run, html=True, pdf=False)
    assert "5. Sensitivity" in out["html"].read_text()


def test_upper_limit_label_follows_the_confidence(tmp_path):
    from .conftest import ROOT

    study = tmp_path / "c90.toml"
    study.write_text(STUDY_FILE.read_text().replace("confidence = 0.95", "confidence = 0.90").replace(
        'rig = "../data/rigs/zhou2022.toml"', f'rig = "{ROOT / "data" / "rigs" / "zhou2022.toml"}"'))
    out = tmp_path / "r"
    assert main(["run", str(study), "-o", str(out), "--samples", "2000", "--no-report", "-q"]) == 0
    html = write_report(out, html=True, pdf=False)["html"].read_text()
    assert "95th percentile" in html and "97.5th" not in html and "90 % interval" in html


def test_sensitivity_report_with_a_missing_index_fails_loudly(sens_dir):
    from tolerance.report.sensitivity import check_sensitivity as check
    from tolerance.results.sensitivity_folder import load_sensitivity

    sens = load_sensitivity(sens_dir)
    sens["modes"]["none"]["max_gap"]["ranking"][0]["ST_conf"] = None
    with pytest.raises(ReportError, match=r"modes\.none\.max_gap\..*\.ST_conf is missing"):
        check(sens)


@pytest.fixture(scope="module")
def val_dir(tmp_path_factory):
    from .conftest import ROOT

    out = tmp_path_factory.mktemp("val") / "v"
    bench = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"
    assert main(["validate", str(STUDY_FILE), "--measurements", str(bench), "--samples", "2000", "-o", str(out),
                 "--no-report", "--no-progress", "-q"]) in (0, 1)
    return out


def test_combined_report_page_one_and_provenance_of_every_section(run_dir, sens_dir, val_dir, tmp_path):
    """Page 1 carries the validation verdict, the top sensitivity drivers and the synthetic-data
    warning; the provenance names every section's files, hashes and seeds."""
    from pypdf import PdfReader

    from tolerance.report.combined import sensitivity_findings, validation_findings

    out = write_report(run_dir, out_dir=tmp_path, sensitivity=sens_dir, validation=val_dir)
    assert out["pdf"].name == "report-combined.pdf"
    pages = [p.extract_text() for p in PdfReader(str(out["pdf"])).pages]
    page1 = " ".join(pages[0].split())
    sens = json.loads((sens_dir / "sensitivity.json").read_text())
    val = json.loads((val_dir / "validation.json").read_text())
    assert "Synthetic data." in page1 and "SYNTHETIC DATA" in page1
    assert " ".join(validation_findings(val)["verdict"].split()) in page1
    top = sens["modes"]["II-2"]["max_gap"]["ranking"][0]
    assert top["alias"] in " ".join(sensitivity_findings(sens)[-1].split()) and "II-2: max(Δ) is driven" in page1
    tail = " ".join(" ".join(pages[-3:]).split())
    for sha in (val["provenance"]["measurements_sha256"], sens["provenance"]["rig_sha256"]):
        assert sha[:40] in tail.replace(" ", "")
    assert "Sensitivity section" in tail and "Validation section" in tail and str(sens["seed"]) in tail
    assert len(pages[-1].split()) > 30  # the report does not end on a page of one line


def test_plain_report_has_no_section_findings(run_dir):
    text = _pdf_text(run_dir / "report.pdf")
    assert "Synthetic data." not in text and "Sensitivity section" not in text


def test_tied_modes_name_one_best_mode_by_one_rule(run_dir):
    """Equal means: the higher qualified rate wins, then the study's order; a tie on the highest
    qualified rate names every mode that has it, never one of them at random."""
    import copy

    from tolerance.report.accuracy import build_context

    run = load_run(run_dir)
    res = copy.deepcopy(run.results)
    a, b = list(res["modes"])[-2:]
    res["modes"][b] = copy.deepcopy(res["modes"][a])  # b ties a on everything
    run.results = res
    first = " ".join(build_context(run)["conclusion"])
    assert f"({a}) (tied on mean max(Δ) with {b};" in first
    res["modes"][b]["qualified_rate"] = res["modes"][a]["qualified_rate"] + 1e-6  # b: same mean, more qualified
    second = " ".join(build_context(run)["conclusion"])
    assert f"({b}) (tied on mean max(Δ) with {a};" in second
    res["modes"][b]["max_gap_mm"]["mean"] *= 1.5  # a best by mean; b's higher rate is named as such
    res["modes"][a]["qualified_rate"] = res["modes"][b]["qualified_rate"] = 1.0
    others = [m for m in res["modes"] if m not in (a, b)]
    for m in others:
        res["modes"][m]["qualified_rate"] = 0.5
    third = " ".join(build_context(run)["conclusion"])
    assert f"Best mode: {res['modes'][a].get('label', a)} ({a})," in third
    assert "The highest qualified rate" not in third  # the best mode has it (tied with b)
    res["modes"][a]["qualified_rate"] = 0.99
    fourth = " ".join(build_context(run)["conclusion"])
    assert f"The highest qualified rate, 100.0 %, is that of {b}." in fourth
