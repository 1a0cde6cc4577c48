"""--set KEY=VALUE: the same numbers as an edited file, one-line errors naming the option, recorded."""

import json
import tomllib

import pandas as pd
import pytest

from tolerance.cli import main
from tolerance.errors import StudyFileError, ToleranceError
from tolerance.simulation.execution import ExecutionOptions
from tolerance.study.overrides import flatten, parse_override
from tolerance.study.study_file import load_study

from .conftest import RIG_FILE, STUDY_FILE

SETS = ["--set", "compensation.kappa=0.8", "--set", "rig.links.Z.static_errors.dalpha_arcsec=-20.0"]
RUN = ["--samples", "3000", "--seed", "11", "--no-progress", "--no-report", "-q"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A run with --set, a run of edited copies of the study and rig files, and a plain run."""
    tmp = tmp_path_factory.mktemp("set")
    rig = RIG_FILE.read_text(encoding="utf-8")
    old = "static_errors = { dtheta_arcsec = 12.6, da_mm = 0.0175, dalpha_arcsec = -8.7, dbeta_arcsec = 6.8 }"
    assert rig.count(old) == 1
    (tmp / "rig.toml").write_text(rig.replace(old, old.replace("dalpha_arcsec = -8.7", "dalpha_arcsec = -20.0")),
                                  encoding="utf-8")
    study = STUDY_FILE.read_text(encoding="utf-8")
    assert study.count("kappa = 0.73") == 1 and study.count('rig = "../data/rigs/zhou2022.toml"') == 1
    (tmp / "study.toml").write_text(study.replace("kappa = 0.73", "kappa = 0.8").replace(
        'rig = "../data/rigs/zhou2022.toml"', 'rig = "rig.toml"'), encoding="utf-8")
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "set"), *SETS, *RUN]) == 0
    assert main(["run", str(tmp / "study.toml"), "-o", str(tmp / "edited"), *RUN]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "plain"), *RUN]) == 0
    return tmp


def test_set_gives_the_numbers_of_an_edited_file(runs):
    a = pd.read_parquet(runs / "set" / "samples.parquet")
    b = pd.read_parquet(runs / "edited" / "samples.parquet")
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    ra = json.loads((runs / "set" / "results.json").read_text())
    rb = json.loads((runs / "edited" / "results.json").read_text())
    assert ra["modes"] == rb["modes"]
    plain = pd.read_parquet(runs / "plain" / "samples.parquet")
    assert not plain["I.max_gap_mm"].equals(a["I.max_gap_mm"])  # the change did change the numbers
    assert not plain["none.max_gap_mm"].equals(a["none.max_gap_mm"])  # the rig's change too (no compensation)


def test_set_is_recorded_in_provenance_and_resolved_files(runs):
    prov = json.loads((runs / "set" / "provenance.json").read_text())
    assert prov["set"] == ["compensation.kappa=0.8", "rig.links.Z.static_errors.dalpha_arcsec=-20.0"]
    assert json.loads((runs / "plain" / "provenance.json").read_text())["set"] == []
    study = tomllib.loads((runs / "set" / "study.toml").read_text())
    assert study["compensation"]["kappa"] == 0.8
    assert "--set compensation.kappa=0.8" in (runs / "set" / "study.toml").read_text()
    rig = tomllib.loads((runs / "set" / "rig.toml").read_text())
    assert rig["links"][0]["static_errors"]["dalpha_arcsec"] == -20.0
    # the plain run copies the rig file byte for byte
    assert (runs / "plain" / "rig.toml").read_bytes() == RIG_FILE.read_bytes()


def test_resolved_folder_reruns_to_the_same_numbers(runs, tmp_path):
    assert main(["run", str(runs / "set" / "study.toml"), "-o", str(tmp_path / "again"), *RUN]) == 0
    pd.testing.assert_frame_equal(pd.read_parquet(runs / "set" / "samples.parquet"),
                                  pd.read_parquet(tmp_path / "again" / "samples.parquet"), check_exact=True)


@pytest.mark.parametrize("text, field, rule", [
    ("compensation.kappa=-1", "compensation.kappa", "must be > 0 and ≤ 2; got -1"),
    ("compensation.iterations=3", "compensation.iterations", "unknown key"),
    ("study.samples=1", "study.samples", "must be ≥ 2"),
    ("samples=20000", "samples", "did you mean study.samples"),
    ("rig.links.Z.a_mm=abc", "rig.links[0].a_mm", 'must be a number; got "abc"'),
    ("rig.links.Q.a_mm=1", None, 'no item with joint or name "Q"'),
    ("rig.links[9].a_mm=1", None, "has 6 items"),
    ("rig.drives.alpha.precision_arcsec=-1", "rig.drives[3].precision_arcsec", "must be ≥ 0"),
    ("compensation.modes=[none, I]", "compensation.modes", "must be an array"),
    ("study.samples.x=1", None, "is a value, not a table"),
    ("=1", None, "the key before '=' is empty"),
])
def test_bad_set_is_one_line_naming_the_option(text, field, rule, tmp_path, capsys):
    assert main(["run", str(STUDY_FILE), "-o", str(tmp_path / "x"), "--set", text, *RUN]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: --set {text}: " + (f"{field}: " if field else "")), err
    assert rule in err, err
    assert not (tmp_path / "x").exists()


def test_set_on_the_other_commands(tmp_path, capsys):
    """sensitivity, validate and allocate take --set; a check after loading names the option too."""
    sens = STUDY_FILE.parent / "zhou2022-sensitivity.toml"
    assert main(["sensitivity", str(sens), "-o", str(tmp_path / "s"), "--set", "sensitivity.samples=3"]) == 1
    assert capsys.readouterr().err.startswith("error: --set sensitivity.samples=3: sensitivity.samples: Sobol")
    assert main(["validate", str(STUDY_FILE), "--measurements", str(STUDY_FILE), "-o", str(tmp_path / "v"),
                 "--set", "validation.alpha=2"]) == 1
    assert capsys.readouterr().err.startswith("error: --set validation.alpha=2: validation.alpha: must be")
    alloc = STUDY_FILE.parent / "zhou2022-allocation.toml"
    assert main(["allocate", str(alloc), "-o", str(tmp_path / "a"), "--set", "allocation.target=1.5"]) == 1
    assert capsys.readouterr().err.startswith("error: --set allocation.target=1.5: allocation.target: must be")


def test_values_are_toml_with_a_bare_string_fallback():
    assert parse_override("a.b=0.01").value == 0.01
    assert parse_override("a.b=20_000").value == 20000
    assert parse_override("a.b=true").value is True
    assert parse_override('a.b=["none", "I"]').value == ["none", "I"]
    assert parse_override("a.b={ da_mm = 0.01 }").value == {"da_mm": 0.01}
    assert parse_override("study.title=My what-if run").value == "My what-if run"
    assert parse_override('a.b="0.01"').value == "0.01"
    o = parse_override("rig.links[2].static_errors.da_mm=1")
    assert (o.file, o.path) == ("rig", ("links", 2, "static_errors", "da_mm"))


def test_set_study_values_through_the_api():
    s = load_study(STUDY_FILE, ["study.samples=2000", "report.histogram_bins=40", "scenario.measuring_circle.points=8"])
    assert (s.samples, s.histogram_bins, s.scenario.circle.n_points) == (2000, 40, 8)
    assert s.overrides == ("study.samples=2000", "report.histogram_bins=40", "scenario.measuring_circle.points=8")
    assert s.rig_raw is None
    with pytest.raises(StudyFileError, match=r'^overrides item "errors\.static_scale=-1": errors\.static_scale: must be ≥ 0'):
        load_study(STUDY_FILE, ["errors.static_scale=-1"])


def test_flatten_uses_the_set_syntax():
    rig = tomllib.loads(RIG_FILE.read_text(encoding="utf-8"))
    flat = flatten(rig, "rig.")
    assert flat["rig.links.Z.static_errors.da_mm"] == 0.0175
    assert flat["rig.drives.alpha.precision_arcsec"] == 72.0
    assert flat["rig.links.X.limits_mm"] == [300.0, 900.0]
    # every flattened key can be given back to --set and addresses the same value
    s = load_study(STUDY_FILE, ["rig.links.Z.static_errors.da_mm=0.0175", "rig.drives.alpha.precision_arcsec=72.0"])
    assert s.rig_raw["links"][0]["static_errors"]["da_mm"] == 0.0175


def test_set_of_a_value_the_sensitivity_design_draws_is_refused(tmp_path, capsys):
    """A listed static error is drawn from its tolerance: setting it in the rig would change
    nothing, so it is refused in one line instead of being recorded as a change."""
    sens = STUDY_FILE.parent / "zhou2022-sensitivity.toml"
    out = tmp_path / "s"
    assert main(["sensitivity", str(sens), "-o", str(out), "--samples", "16", "--no-report", "-q",
                 "--set", "rig.links.Z.static_errors.da_mm=5.0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Z.da is an input of the sensitivity design" in err and not out.exists()
    # the same value by the link's index (the regex of before expected "links.[0]" and let it through)
    assert main(["sensitivity", str(sens), "-o", str(out), "--samples", "16", "--no-report", "-q",
                 "--set", "rig.links[0].static_errors.da_mm=5.0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "link1.da is an input of the sensitivity design" in err and not out.exists()


def test_the_rig_parameters_an_override_sets_are_named_as_the_design_names_its_inputs():
    """study/overrides.py: a static error by joint or by index, a drive's precision; nothing else."""
    from tolerance.study.overrides import parse_override, refuse_drawn_overrides, rig_parameters

    assert rig_parameters(parse_override("rig.links.Z.static_errors.da_mm=0.02")) == {"Z.da"}
    assert rig_parameters(parse_override("rig.links[0].static_errors.dtheta_deg=0.01")) == {"link1.dtheta"}
    assert rig_parameters(parse_override("rig.drives.alpha.precision_arcsec=5")) == {"alpha"}
    for other in ("rig.links.Z.a_mm=1", "rig.drive_model.precision_sigmas=3", "compensation.kappa=0.8"):
        assert rig_parameters(parse_override(other)) == set(), other
    refuse_drawn_overrides(["rig.links.X.static_errors.da_mm=0.1"], {"Z.da", "alpha"})  # not drawn: kept
    with pytest.raises(ToleranceError, match=r"^--set rig\.drives\.alpha\.precision_arcsec=5: alpha is an input"):
        refuse_drawn_overrides(["rig.drives.alpha.precision_arcsec=5"], {"Z.da", "alpha"})


@pytest.mark.parametrize("argv", [["--set", "compensation.kappa", "0.9"], ["--set", "kappa"],
                                  ["--set", "compensation.kappa", "=", "0.9"]])
def test_set_without_equals_is_a_usage_error_that_says_how(argv, tmp_path, capsys):
    """`--set K V` (a space for the '='): argparse alone would say `unrecognized arguments: 0.9`."""
    with pytest.raises(SystemExit) as e:
        main(["run", str(STUDY_FILE), "-o", str(tmp_path / "x"), *argv, *RUN])
    assert e.value.code == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("tolerance run: error: argument --set: write KEY=VALUE as one argument"), err
    assert "--set compensation.kappa=0.9" in last and f"got {argv[1]!r}" in last, err
    assert "unrecognized" not in err and not (tmp_path / "x").exists()


@pytest.mark.parametrize("overrides, label, says", [
    (["compensation.kapa=0.9"], 'overrides item "compensation.kapa=0.9": compensation.kapa', "unknown key"),
    (["compensation.kappa=-1"], 'overrides item "compensation.kappa=-1": compensation.kappa', "must be > 0"),
    (["rig.links.Q.a_mm=1"], 'overrides item "rig.links.Q.a_mm=1"', 'no item with joint or name "Q"'),
    (["kappa"], 'overrides item "kappa"', "must be KEY=VALUE"),
    ("compensation.kappa=0.9", 'overrides item "compensation.kappa=0.9"', "a list of"),
])
def test_python_overrides_are_named_as_the_caller_wrote_them(overrides, label, says):
    """From Python there is no --set: an error names the item of the overrides argument."""
    with pytest.raises(StudyFileError) as e:
        load_study(STUDY_FILE, overrides=overrides)
    assert str(e.value).startswith(label + ": "), str(e.value)
    assert says in str(e.value) and "--set" not in str(e.value)


def test_python_arguments_are_named_as_the_caller_wrote_them():
    from tolerance.analysis.accuracy import run_study
    from tolerance.errors import ArgumentError

    with pytest.raises(ArgumentError, match=r"^samples=1: must be a whole number ≥ 2") as e:
        run_study(STUDY_FILE, samples=1)
    assert (e.value.argument, e.value.value) == ("samples", 1) and "study.samples" not in str(e.value)
    with pytest.raises(ArgumentError, match=r"^seed=-1: "):
        run_study(STUDY_FILE, samples=100, seed=-1)
    with pytest.raises(ArgumentError, match=r"^cluster='bogus': not a cluster"):
        run_study(STUDY_FILE, samples=100, execution=ExecutionOptions(cluster="bogus"))
    # and the command line names its options for the same errors
    assert e.value.as_option("--samples") == "--samples 1: " + e.value.reason
