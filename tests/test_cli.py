"""End-to-end runs through the command line, in-process via main([...])."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from tolerance import run_study
from tolerance.cli import main

from .conftest import STUDY_FILE

KEYS = {"mean", "mean_ci", "std", "skewness", "excess_kurtosis", "p2_5", "p50", "p97_5", "upper",
        "decline_mean_pct", "decline_upper_pct"}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "small"
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "3000", "--seed", "7", "--no-progress",
                 "--no-report"]) == 0
    return out


def test_run_writes_results_folder(run_dir, capsys):
    names = sorted(p.name for p in run_dir.iterdir())
    assert names == [".tolerance-results", "distributions.json.gz", "provenance.json", "results.json", "rig.toml",
                     "samples.parquet", "study.toml"]
    res = json.loads((run_dir / "results.json").read_text())
    assert res["samples"] == 3000 and res["seed"] == 7 and res["threshold_mm"] == 0.08
    assert list(res["modes"]) == ["none", "I", "II-1", "II-2", "II-3"]
    for mode, entry in res["modes"].items():
        for index in ("max_gap_mm", "std_gap_mm"):
            assert KEYS <= set(entry[index]), (mode, index)
        assert 0 <= entry["qualified_rate"] <= 1
        lo, hi = entry["qualified_rate_ci"]
        assert lo <= entry["qualified_rate"] <= hi
    assert res["modes"]["none"]["max_gap_mm"]["decline_mean_pct"] is None
    prov = res["provenance"]
    assert prov["seed"] == 7 and prov["seed_source"] == "override" and prov["samples"] == 3000
    assert len(prov["study_sha256"]) == 64 and prov["versions"]["numpy"]
    assert prov["wall_time_s"] > 0


def test_samples_file_matches_results(run_dir):
    res = json.loads((run_dir / "results.json").read_text())
    frame = pd.read_parquet(run_dir / "samples.parquet")
    assert len(frame) == 3000
    for mode, entry in res["modes"].items():
        x = frame[f"{mode}.max_gap_mm"].to_numpy()
        assert x.mean() == pytest.approx(entry["max_gap_mm"]["mean"], rel=1e-12)
        assert np.mean(x <= 0.08) == entry["qualified_rate"]
        assert frame[f"{mode}.std_gap_mm"].mean() == pytest.approx(entry["std_gap_mm"]["mean"], rel=1e-12)


def test_same_seed_same_numbers_and_resolved_study_reproduces(run_dir, tmp_path):
    res = json.loads((run_dir / "results.json").read_text())
    again = run_study(STUDY_FILE, samples=3000, seed=7)
    assert again.to_dict()["modes"] == res["modes"]
    # the run folder's own study.toml (with its copy of the rig) re-runs the same numbers
    assert main(["run", str(run_dir / "study.toml"), "-o", str(tmp_path / "rerun"), "--no-progress", "--no-report"]) == 0
    rerun = json.loads((tmp_path / "rerun" / "results.json").read_text())
    assert rerun["modes"] == res["modes"]
    assert rerun["provenance"]["seed_source"] == "study"


def test_existing_folder_is_not_overwritten(run_dir, capsys):
    before = (run_dir / "results.json").read_bytes()
    assert main(["run", str(STUDY_FILE), "-o", str(run_dir), "--samples", "500", "--seed", "1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--force" in err and "Traceback" not in err
    assert (run_dir / "results.json").read_bytes() == before


def test_force_replaces_folder(tmp_path):
    out = tmp_path / "r"
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "300", "--seed", "1", "-q", "--no-report"]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "400", "--seed", "2", "-q", "--force", "--no-report"]) == 0
    assert json.loads((out / "results.json").read_text())["samples"] == 400
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no temporary folders left


def test_printed_table(tmp_path, capsys):
    assert main(["run", str(STUDY_FILE), "-o", str(tmp_path / "t"), "--samples", "2000", "--seed", "3", "--no-report"]) == 0
    out = capsys.readouterr().out
    res = json.loads((tmp_path / "t" / "results.json").read_text())
    for mode, entry in res["modes"].items():
        row = next(line for line in out.splitlines() if line.startswith(mode + " "))
        assert f"{entry['max_gap_mm']['mean']:.4f}" in row
        assert f"{100 * entry['qualified_rate']:.1f}" in row


@pytest.mark.parametrize("argv", [
    ["run", str(STUDY_FILE), "--samples", "0"],
    ["run", str(STUDY_FILE), "--samples", "many"],
    ["run", str(STUDY_FILE), "--seed", "-1"],
    ["run"],
    ["frobnicate"],
    [],
])
def test_usage_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2


def test_python_dash_m(tmp_path):
    for module in ("tolerance", "tolerance.cli"):  # the benchmarks run `python -m tolerance.cli run …`
        out = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True)
        assert out.returncode == 0 and out.stdout.startswith("tolerance "), module


def test_the_command_line_is_a_package_of_one_module_per_command():
    """tolerance.cli:main (the console script of pyproject.toml) and a module per command, each
    registering its parser and what it does, in the order `tolerance --help` lists them."""
    import importlib
    import tomllib

    from tolerance.cli import parser

    script = tomllib.loads((STUDY_FILE.parents[1] / "pyproject.toml").read_text())["project"]["scripts"]["tolerance"]
    module, name = script.split(":")
    assert getattr(importlib.import_module(module), name) is main
    assert [m.__name__.rsplit(".", 1)[1] for m in parser.COMMANDS] == ["run", "sensitivity", "validate", "allocate",
                                                                       "diff", "report"]
    for m in parser.COMMANDS:
        assert callable(m.register) and callable(m.execute)
    for m in parser.COMMANDS:
        name = m.__name__.rsplit(".", 1)[1]
        argv = {"validate": ["s", "--measurements", "m"], "diff": ["a", "b"]}.get(name, ["s"])
        assert parser.build_parser().parse_args([name, *argv]).func is m.execute


def test_csv_samples_and_frame(tmp_path):
    text = STUDY_FILE.read_text().replace('samples_format = "parquet"', 'samples_format = "csv"')
    text = text.replace('rig = "../data/rigs/zhou2022.toml"', f'rig = "{STUDY_FILE.parent.parent / "data/rigs/zhou2022.toml"}"')
    study = tmp_path / "s.toml"
    study.write_text(text)
    assert main(["run", str(study), "-o", str(tmp_path / "c"), "--samples", "250", "--seed", "4", "-q", "--no-report"]) == 0
    frame = pd.read_csv(tmp_path / "c" / "samples.csv")
    assert list(frame.columns[:3]) == ["rotor", "none.max_gap_mm", "none.std_gap_mm"]
    result = run_study(study, samples=250, seed=4)
    df = result.to_frame()
    assert list(df.index) == ["none", "I", "II-1", "II-2", "II-3"]
    assert df.loc["II-2", ("max_gap_mm", "mean")] == pytest.approx(frame["II-2.max_gap_mm"].mean(), rel=1e-8)
    assert df.loc["I", ("qualified", "rate")] == result.statistics["I"].qualified_rate


def test_threads_option_does_not_change_numbers(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out, extra in ((a, ["--threads", "1"]), (b, ["--threads", "2"])):
        assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "5000", "--seed", "2", "--no-report", "-q",
                     *extra]) == 0
    ra, rb = (json.loads((p / "results.json").read_text()) for p in (a, b))
    assert ra["modes"] == rb["modes"]
    assert ra["provenance"]["threads"] == 1
    assert rb["provenance"]["threads"] in (1, 2)  # capped by the cores numba sees


def test_a_seed_of_5000_digits_is_one_line_wherever_it_is_given(tmp_path, capsys):
    """Issue 20, defect 9: Python reads no integer of more than 4300 digits from text, and the
    study file, --set and the Python API each stumbled on it differently."""
    from tolerance.errors import ArgumentError

    seed = "9" * 5000
    rule = "must be a whole number in 0..2**63-1"
    study = tmp_path / "study.toml"
    study.write_text(STUDY_FILE.read_text().replace("seed = 20220427", f"seed = {seed}")
                     .replace('rig = "../data/rigs/', f'rig = "{STUDY_FILE.parents[1]}/data/rigs/'))
    assert main(["run", str(study), "-o", str(tmp_path / "o"), "--no-report"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {study}: study.seed: line 13: a whole number of 5,000 "
                                                   "digits;") and rule in err and "unexpected" not in err, err
    assert main(["run", str(STUDY_FILE), "--set", f"study.seed={seed}", "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: --set study.seed=999") and "a whole number of 5,000 digits" in err and rule in err
    with pytest.raises(SystemExit) as e:
        main(["run", str(STUDY_FILE), "--seed", seed, "-o", str(tmp_path / "o")])
    assert e.value.code == 2 and f"argument --seed: {rule}" in capsys.readouterr().err
    with pytest.raises(ArgumentError, match=r"^seed=\(a whole number of 5,000 digits\): must be a whole"):
        run_study(STUDY_FILE, samples=100, seed=int(seed[:4000]) * 10**1000 + 1)
    assert not (tmp_path / "o").exists()
