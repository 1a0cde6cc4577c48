"""One result API: tolerance exports the three runs; each result is frozen and has
summary() (text, HTML), to_frame() and to_dict(); the package has no import circles."""

import dataclasses
import json
import subprocess
import sys

import pandas as pd
import pytest

import tolerance
from tolerance.summaries import Summary

from .conftest import ROOT, STUDY_FILE

SENS = ROOT / "studies" / "zhou2022-sensitivity.toml"
BENCH = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"


@pytest.fixture(scope="module")
def results():
    run = tolerance.run_study(STUDY_FILE, samples=3000, seed=11)
    sens = tolerance.run_sensitivity(SENS, method="morris", samples=4, seed=2)
    val = tolerance.run_validation(STUDY_FILE, BENCH, samples=3000, seed=11)
    return {"run": run, "sens": sens, "val": val}


@pytest.mark.parametrize("kind", ["run", "sens", "val"])
def test_every_result_has_the_same_verbs(results, kind):
    res = results[kind]
    s = res.summary()
    assert isinstance(s, Summary)
    text = str(s)
    assert text.splitlines()[0] and len(text.splitlines()) > 3
    html = s.as_html()
    assert html.startswith("<div") and "<table>" in html and s._repr_html_() == html
    assert isinstance(res.to_frame(), pd.DataFrame) and len(res.to_frame()) > 0
    d = res.to_dict()
    json.dumps(_safe(d))
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.provenance = {}


def _safe(d):
    from tolerance.results.folder import json_safe

    return json_safe(d)


def test_summary_numbers_are_the_results_numbers(results):
    run = results["run"]
    text = str(run.summary())
    for name, st in run.statistics.items():
        row = next(line for line in text.splitlines() if line.startswith(name + " "))
        assert f"{st.max_gap.mean:.4f}" in row and f"{st.std_gap.upper:.4f}" in row
    val = results["val"]
    vtext = str(val.summary())
    assert vtext.splitlines()[-1].startswith(f"VERDICT: {val.verdict} (") and val.passed == (val.verdict == "pass")
    labels = [line.split("  ")[0] for line in vtext.splitlines() if line.startswith(("PASS ", "FAIL ", "NOT SHOWN "))]
    assert labels == [{"pass": "PASS", "fail": "FAIL", "not shown": "NOT SHOWN"}[v["verdict"]]
                      for v in val.comparison["verdicts"]]


def test_provenance_records_the_command_passed_in(results):
    assert results["run"].provenance["command"] is None  # Python API
    res = tolerance.run_study(STUDY_FILE, samples=100, seed=1, command=["tolerance", "run", "x"])
    assert res.provenance["command"] == ["tolerance", "run", "x"]


def test_top_level_exports():
    for name in ("run_study", "run_sensitivity", "run_validation", "StudyResult", "SensitivityResult",
                 "ValidationResult", "load_study", "load_rig", "Study", "Rig"):
        assert name in tolerance.__all__ and getattr(tolerance, name) is not None
    with pytest.raises(AttributeError):
        tolerance.no_such_name  # noqa: B018


def test_import_tolerance_stays_light():
    """``import tolerance`` loads neither scipy, pandas, matplotlib, SALib nor numba."""
    code = ("import sys, tolerance; heavy = [m for m in ('scipy', 'pandas', 'matplotlib', 'SALib', 'numba') "
            "if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_report_layer_never_imports_analysis_or_simulation():
    """Layering: report/ and results/ import neither tolerance.analysis nor tolerance.simulation."""
    import ast

    for sub in ("report", "results", "summaries"):
        for f in (ROOT / "tolerance" / sub).glob("*.py"):
            tree = ast.parse(f.read_text(encoding="utf-8"))
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and node.module:
                    target = node.module
                    assert not target.startswith(("analysis", "simulation")), (f, target)
                    assert not (node.level >= 2 and target.split(".")[0] in ("analysis", "simulation")), (f, target)
