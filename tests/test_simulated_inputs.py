"""results.json records the inputs as simulated, and the report prints those (issue 21, item 5).

The recorded values are checked against the rig file read here on its own (arcseconds and µm
converted by hand, times the study's static_scale; σ = precision / precision_sigmas; the elevator
pair's gains ±1/spacing), and the report is shown to print what results.json says."""

import json
import math
import re
import shutil
import tomllib

import pytest

from tolerance.cli import main
from tolerance.errors import DataFileError
from tolerance.results.run_folder import load_run

from .conftest import STUDY_FILE

ARCSEC = math.pi / (180 * 3600)
UNITS = {"dtheta_arcsec": (0, ARCSEC), "dd_mm": (1, 1.0), "da_mm": (2, 1.0), "dalpha_arcsec": (3, ARCSEC),
         "dbeta_arcsec": (4, ARCSEC), "da_um": (2, 1e-3), "dd_um": (1, 1e-3)}


@pytest.fixture(scope="module")
def run_dir(small_run_dir):
    return small_run_dir


def test_the_recorded_inputs_are_the_rig_files_as_the_study_scales_them(run_dir):
    study = tomllib.loads(STUDY_FILE.read_text())
    rig = tomllib.loads((STUDY_FILE.parent / study["study"]["rig"]).read_text())
    scale = study["errors"]["static_scale"]
    inputs = json.loads((run_dir / "results.json").read_text())["inputs"]
    links = inputs["static_errors"]["links"]
    assert [link["joint"] for link in links] == [link["joint"] for link in rig["links"]]
    for rec, raw in zip(links, rig["links"], strict=True):
        want = [0.0] * 5
        for key, value in raw.get("static_errors", {}).items():
            slot, unit = UNITS[key]
            want[slot] = value * unit * scale
        assert rec["values"] == pytest.approx(want, rel=1e-15, abs=0), rec["joint"]
        assert rec["motion"] == ("d" if raw["type"] == "prismatic" else "theta")
    k = rig["drive_model"]["precision_sigmas"]
    motion = inputs["motion_errors"]
    assert motion["precision_sigmas"] == k
    by_source = {s["source"]: s for s in motion["sources"]}
    pair = next(d for d in rig["drives"] if d.get("kind") == "elevator_pair")
    rear, front = by_source[f"{pair['name']}.rear"], by_source[f"{pair['name']}.front"]
    assert rear["gains"] == {pair["translation_joint"]: 1.0, pair["pitch_joint"]: pytest.approx(-1 / pair["spacing_mm"])}
    assert front["gains"] == {pair["pitch_joint"]: pytest.approx(1 / pair["spacing_mm"])}
    for s in motion["sources"]:
        assert s["sigma"] == pytest.approx(s["precision"] / k, rel=1e-15)
    sigma = {j["joint"]: j["sigma"] for j in motion["joints"]}
    assert sigma[pair["pitch_joint"]] == pytest.approx(math.hypot(rear["sigma"], front["sigma"]) / pair["spacing_mm"])
    fixed = inputs["fixed_part"]
    sc = study["scenario"]["fixed_part_scatter"]
    assert fixed["sigma_position_mm"] == sc["sigma_position_mm"]
    assert fixed["sigma_tilt_rad"] == pytest.approx(math.radians(sc["sigma_tilt_deg"]), rel=1e-15)
    assert fixed["sigma_roll_rad"] == pytest.approx(math.radians(sc["sigma_roll_deg"]), rel=1e-15)
    assert fixed["standoff_mm"] == study["scenario"]["standoff_mm"]


def test_the_report_prints_the_inputs_of_results_json(run_dir, tmp_path):
    """A σ changed in results.json (and only there) is the σ the report prints."""
    d = tmp_path / "copy"
    shutil.copytree(run_dir, d)
    doc = json.loads((d / "results.json").read_text())
    doc["inputs"]["fixed_part"]["sigma_position_mm"] = 7.25
    doc["inputs"]["motion_errors"]["joints"][0]["sigma"] = 0.0123
    (d / "results.json").write_text(json.dumps(doc))
    assert main(["report", str(d), "--html", "--no-pdf"]) == 0
    text = re.sub(r"<[^>]+>", " ", (d / "report.html").read_text())
    assert re.search(r"Fixed-part position scatter σ \(x, y, z\)\s+7\.25 mm", text)
    assert f"{doc['inputs']['motion_errors']['joints'][0]['joint']} 12.3 µm" in text


def test_a_folder_without_recorded_inputs_reports_them_from_its_study(run_dir, tmp_path):
    d = tmp_path / "old"
    shutil.copytree(run_dir, d)
    doc = json.loads((d / "results.json").read_text())
    del doc["inputs"]
    (d / "results.json").write_text(json.dumps(doc))
    assert main(["report", str(d), "--html", "--no-pdf"]) == 0
    new = tmp_path / "new"
    shutil.copytree(run_dir, new)
    assert main(["report", str(new), "--html", "--no-pdf"]) == 0
    def inputs_of(folder):
        text = re.sub(r"<[^>]+>", " ", (folder / "report.html").read_text())
        start = text.index("Static (systematic) parameter errors")
        return text[start:text.index("Provenance", start)]

    assert "Drive precisions" in inputs_of(new) and inputs_of(d) == inputs_of(new)


@pytest.mark.parametrize("where, value", [
    (("static_errors", "links", 0, "values"), [1.0, 2.0]),
    (("motion_errors", "sources", 1, "sigma"), "wide"),
    (("fixed_part", "sigma_tilt_rad"), float("inf")),
    (("motion_errors", "joints", 0, "unit"), "furlong"),
])
def test_inputs_of_another_shape_are_one_line(run_dir, tmp_path, where, value):
    d = tmp_path / "bad"
    shutil.copytree(run_dir, d)
    doc = json.loads((d / "results.json").read_text())
    node = doc["inputs"]
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    (d / "results.json").write_text(json.dumps(doc))
    with pytest.raises(DataFileError) as info:
        load_run(d)
    text = str(info.value)
    assert "\n" not in text and f"field inputs.{'.'.join(map(str, where))}" in text
