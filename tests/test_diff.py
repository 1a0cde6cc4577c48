"""tolerance diff: paired differences of two runs on common random numbers, and their intervals."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
from scipy import stats

from tolerance.analysis.diff.compare import diff_runs
from tolerance.analysis.diff.intervals import (
    paired_mean_interval,
    paired_rate_interval,
    unpaired_rate_interval,
    welch_interval,
)
from tolerance.cli import main
from tolerance.errors import PairingError
from tolerance.results.run_folder import load_run, read_samples

from .conftest import STUDY_FILE

RUN = ["--no-progress", "--no-report", "-q"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("diff")
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "base"), "--samples", "3000", "--seed", "7", *RUN]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "kappa"), "--samples", "3000", "--seed", "7",
                 "--set", "compensation.kappa=0.9", "--set", "rig.drives.Y.precision_mm=0.02", *RUN]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "short"), "--samples", "2000", "--seed", "7", *RUN]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "seed8"), "--samples", "3000", "--seed", "8", *RUN]) == 0
    return tmp


def test_diff_of_a_run_with_itself_is_exactly_zero(runs):
    run = load_run(runs / "base")
    d = diff_runs(run, run).to_dict()
    assert d["paired"] and d["rotors"] == 3000 and d["changes"] == []
    for entry in d["modes"].values():
        for key in ("max_gap_mm", "std_gap_mm"):
            v = entry[key]
            assert v["difference"] == 0.0 and v["sd_difference"] == 0.0 and v["ci"] == [0.0, 0.0]
            assert v["ci_unpaired"][0] < 0 < v["ci_unpaired"][1]
        q = entry["qualified"]
        assert q["difference"] == 0.0 and q["a_only"] == 0 and q["b_only"] == 0
        # no discordant rotor among n still allows a small population rate: the score interval is not empty
        assert q["ci"][0] < 0 < q["ci"][1] and q["ci"][1] - q["ci"][0] < q["ci_unpaired"][1] - q["ci_unpaired"][0]


def test_mean_difference_is_the_mean_of_the_per_rotor_differences(runs):
    d = diff_runs(load_run(runs / "base"), load_run(runs / "kappa")).to_dict()
    sa, sb = read_samples(runs / "base"), read_samples(runs / "kappa")
    for mode, entry in d["modes"].items():
        for key in ("max_gap_mm", "std_gap_mm"):
            diff = sb[f"{mode}.{key}"].to_numpy() - sa[f"{mode}.{key}"].to_numpy()
            assert entry[key]["difference"] == np.mean(diff)
            ci = stats.ttest_rel(sb[f"{mode}.{key}"], sa[f"{mode}.{key}"]).confidence_interval(0.95)
            assert entry[key]["ci"] == pytest.approx([ci.low, ci.high], rel=1e-9, abs=1e-15)
        qa, qb = sa[f"{mode}.max_gap_mm"] <= 0.08, sb[f"{mode}.max_gap_mm"] <= 0.08
        q = entry["qualified"]
        assert (q["a_only"], q["b_only"]) == (int((qa & ~qb).sum()), int((~qa & qb).sum()))
        assert q["difference"] == pytest.approx(qb.mean() - qa.mean(), abs=1e-15)
    keys = {c["key"]: (c["a"], c["b"]) for c in d["changes"]}
    assert keys == {"compensation.kappa": (0.73, 0.9), "rig.drives.Y.precision_mm": (0.01, 0.02)}


def test_paired_intervals_are_narrower_than_unpaired(runs):
    d = diff_runs(load_run(runs / "base"), load_run(runs / "kappa")).to_dict()
    e = d["modes"]["I"]
    for key in ("max_gap_mm", "std_gap_mm"):
        v = e[key]
        assert v["difference"] < 0  # a gain closer to 1 compensates more
        assert v["ci"][1] - v["ci"][0] < 0.5 * (v["ci_unpaired"][1] - v["ci_unpaired"][0])
    assert all(v["qualified"]["ci"][1] - v["qualified"]["ci"][0]
               < v["qualified"]["ci_unpaired"][1] - v["qualified"]["ci_unpaired"][0] for v in d["modes"].values())


def test_different_sizes_pair_the_common_first_rotors(runs):
    d = diff_runs(load_run(runs / "base"), load_run(runs / "short")).to_dict()
    assert d["rotors"] == 2000 and any("first 2,000" in n for n in d["notes"])
    assert all(e[k]["difference"] == 0.0 for e in d["modes"].values() for k in ("max_gap_mm", "std_gap_mm"))
    assert [c["key"] for c in d["changes"]] == ["study.samples"]


def test_mismatched_seed_is_refused_in_one_line(runs, tmp_path, capsys):
    assert main(["diff", str(runs / "base"), str(runs / "seed8"), "-o", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "seed 8 differs from the seed 7" in err
    assert "--unpaired" in err and not (tmp_path / "d").exists()
    assert main(["diff", str(runs / "base"), str(runs / "seed8"), "-o", str(tmp_path / "u"), "--unpaired", "-q"]) == 0
    d = json.loads((tmp_path / "u" / "diff.json").read_text())
    assert not d["paired"] and d["modes"]["none"]["qualified"]["a_only"] is None
    v = d["modes"]["none"]["max_gap_mm"]
    ci = stats.ttest_ind(read_samples(runs / "seed8")["none.max_gap_mm"], read_samples(runs / "base")["none.max_gap_mm"],
                         equal_var=False).confidence_interval(0.95)
    assert v["ci"] == pytest.approx([ci.low, ci.high], rel=1e-9)


def test_other_random_numbers_are_refused(runs, tmp_path):
    a = load_run(runs / "base")
    shutil.copytree(runs / "base", tmp_path / "twin")
    twin = load_run(tmp_path / "twin")
    other = dataclasses.replace(twin, provenance={**twin.provenance, "rng": {
        **twin.provenance["rng"], "draw_order": twin.provenance["rng"]["draw_order"][::-1]}})
    # the folder whose provenance departs from its own rig is the one named, whichever is A
    for x, y in ((a, other), (other, a)):
        with pytest.raises(PairingError, match=f"^{tmp_path / 'twin'}: .*rng.draw_order .*its provenance.json does "
                                               "not match the drives of its rig.toml"):
            diff_runs(x, y)
    old = dataclasses.replace(twin, provenance={**twin.provenance, "rng": {**twin.provenance["rng"], "block_rotors": 1024}})
    for x, y in ((a, old), (old, a)):
        with pytest.raises(PairingError, match=f"^{tmp_path / 'twin'}: .*rng.block_rotors 1024 against 4096"):
            diff_runs(x, y)


def test_cli_writes_diff_json_and_refuses_to_overwrite(runs, tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "compensation.kappa" in text and "mean gap, B − A" in text and "qualified rate" in text
    d = json.loads((out / "diff.json").read_text())
    assert d["schema_version"] == 1 and d["kind"] == "diff" and d["paired"]
    assert set(d["modes"]) == {"none", "I", "II-1", "II-2", "II-3"}
    assert sorted(p.name for p in out.iterdir()) == [".tolerance-results", "diff.json", "provenance.json"]
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(out)]) == 1
    assert "pass --force" in capsys.readouterr().err
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(out), "--force", "-q"]) == 0
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(runs / "base" / "x")]) == 1
    assert "inside the run folder" in capsys.readouterr().err


def test_diff_report_renders(runs, tmp_path):
    from tolerance.report.render import write_report

    out = tmp_path / "d"
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(out), "-q"]) == 0
    html = (write_report(out, html=True, pdf=False)["html"]).read_text()
    assert "Mode II-3" in html and "rig.drives.Y.precision_mm" in html and "Newcombe" in html


# --------------------------------------------------------------------------- the intervals


def test_newcombe_paired_interval_reproduces_the_published_example():
    """Cavo et al. (2012) complete response before/after consolidation, table [[59, 6], [16, 80]]:
    Newcombe's square-and-add interval −0.0621 (95 % CI −0.1186 to −0.0046) in Fagerland, Lydersen
    and Laake, Statistical Analysis of Contingency Tables (2017), ch. 8 (the R package
    contingencytables checks the same numbers)."""
    est, lo, hi = paired_rate_interval(both=59, a_only=16, b_only=6, neither=80)
    assert round(est, 4) == -0.0621 and round(lo, 4) == -0.1186 and round(hi, 4) == -0.0046


def test_newcombe_paired_interval_is_antisymmetric_and_within_bounds():
    est, lo, hi = paired_rate_interval(40, 3, 11, 46, 0.9)
    est2, lo2, hi2 = paired_rate_interval(40, 11, 3, 46, 0.9)
    assert (est2, lo2, hi2) == pytest.approx((-est, -hi, -lo))
    assert -1 <= lo < est < hi <= 1
    assert paired_rate_interval(0, 0, 10, 0)[2] == 1.0
    # φ ≥ 0: the paired interval is no wider than the independent one of the same margins
    u = unpaired_rate_interval(40 + 3, 100, 40 + 11, 100, 0.9)
    assert hi - lo <= u[2] - u[1]


def test_mean_intervals_match_scipy():
    rng = np.random.default_rng(3)
    a = rng.normal(1.0, 0.2, 200)
    b = a + rng.normal(0.05, 0.02, 200)
    m, sd, lo, hi = paired_mean_interval(a, b, 0.9)
    ci = stats.ttest_rel(b, a).confidence_interval(0.9)
    assert (lo, hi) == pytest.approx((ci.low, ci.high), rel=1e-12)
    assert sd == pytest.approx(np.std(b - a, ddof=1))
    est, lo, hi = welch_interval(a[:150], b, 0.9)
    ci = stats.ttest_ind(b, a[:150], equal_var=False).confidence_interval(0.9)
    assert (lo, hi) == pytest.approx((ci.low, ci.high), rel=1e-12)


# --------------------------------------------------------------------------- what a diff reads


def _tampered(src, dest, file="results.json", **changes):
    """A copy of run folder ``src`` whose ``file`` has ``changes`` (dotted keys) applied."""
    shutil.copytree(src, dest)
    doc = json.loads((dest / file).read_text())
    for key, value in changes.items():
        *parents, last = key.split(".")
        node = doc
        for p in parents:
            node = node[p]
        node[last] = value
    (dest / file).write_text(json.dumps(doc))
    return dest


def _rename(entry: dict, old: str, new: str) -> dict:
    return {new if k == old else k: v for k, v in entry.items()}


_RANGE = "must be a number > 0 and ≤ 1000 (mm)"
_STUDY = "but the run's resolved study.toml has"


@pytest.mark.parametrize("side", ["A", "B"])
@pytest.mark.parametrize(("changes", "expected"), [
    pytest.param({"threshold_mm": float("nan")}, f"results.json: threshold_mm {_RANGE}; got NaN", id="threshold-nan"),
    pytest.param({"threshold_mm": 1e308}, f"results.json: threshold_mm {_RANGE}; got 1e+308", id="threshold-1e308"),
    pytest.param({"threshold_mm": 0.09}, f"results.json: threshold_mm is 0.09, {_STUDY} study.threshold_mm = 0.08",
                 id="threshold-other"),
    pytest.param({"samples": 999999}, "results.json: samples is 999,999, but samples.parquet holds 3,000 rotors (rows)",
                 id="samples-999999"),
    pytest.param({"samples": -5}, "results.json: samples must be a whole number ≥ 2", id="samples-negative"),
    pytest.param({"samples": "3000"}, "results.json: samples must be a whole number ≥ 2", id="samples-string"),
    pytest.param({"seed": 8}, f"results.json: seed is 8, {_STUDY} study.seed = 7", id="seed-other"),
    pytest.param({"confidence": float("inf")}, "results.json: confidence must be a number in (0, 1); got Infinity",
                 id="confidence-inf"),
    pytest.param({"study.name": "evil\x1b]0;pwned\x07"},
                 f"results.json: study.name is 'evil\\x1b]0;pwned\\x07', {_STUDY} study.name = 'zhou2022'",
                 id="name-escapes"),
    pytest.param({"schema_version": 99}, "results.json: schema_version 99 is not supported", id="schema-version"),
    pytest.param({"modes": 5}, "results.json: field 'modes' must be a table of one table per mode", id="modes-number"),
])
def test_a_tampered_results_file_is_refused_in_its_own_name(runs, tmp_path, capsys, side, changes, expected):
    bad = _tampered(runs / "base", tmp_path / "tampered", **changes)
    a, b = (bad, runs / "kappa") if side == "A" else (runs / "kappa", bad)
    assert main(["diff", str(a), str(b), "-o", str(tmp_path / "d"), "-q"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {bad}/") and "unexpected" not in err, err
    assert expected in err and str(runs / "kappa") not in err and "\x1b" not in err
    assert not (tmp_path / "d").exists()


def test_renamed_modes_and_units_are_refused_naming_the_mismatch(runs, tmp_path, capsys):
    r = json.loads((runs / "base" / "results.json").read_text())
    cases = {
        "mode": ({"modes": _rename(r["modes"], "II-1", "II-9")},
                 "results.json: mode(s) II-9 no longer match the columns of samples.parquet"),
        "unit": ({"modes.II-1": _rename(r["modes"]["II-1"], "max_gap_mm", "max_gap_um")},
                 "results.json: modes.II-1 has no max_gap_mm table"),
        "order": ({"modes": dict(reversed(r["modes"].items()))},
                  "results.json: its modes (II-3, II-2, II-1, I, none) no longer match compensation.modes of the run's "
                  "resolved study.toml (none, I, II-1, II-2, II-3)"),
    }
    for name, (changes, expected) in cases.items():
        bad = _tampered(runs / "base", tmp_path / name, **changes)
        assert main(["diff", str(runs / "kappa"), str(bad), "-o", str(tmp_path / "d"), "-q"]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"error: {bad}/results.json: ") and expected in err, err


def test_samples_rows_are_read_from_the_file_not_trusted(runs, tmp_path, capsys):
    """A CSV samples file: its rows are counted (no footer); the claimed samples must match."""
    from tolerance.results.run_folder import samples_rows

    assert samples_rows(runs / "short" / "samples.parquet") == 2000
    csv = tmp_path / "csv"
    assert main(["run", str(STUDY_FILE), "-o", str(csv), "--samples", "300", "--seed", "7",
                 "--set", 'output.samples_format="csv"', *RUN]) == 0
    assert samples_rows(csv / "samples.csv") == 300
    (tmp_path / "x.csv").write_text("rotor\n0\n1")  # no newline at the end
    assert samples_rows(tmp_path / "x.csv") == 2
    d = diff_runs(load_run(runs / "base"), load_run(csv)).to_dict()
    assert d["rotors"] == 300
    capsys.readouterr()
    bad = _tampered(csv, tmp_path / "bad", samples=3000)
    doc = (bad / "study.toml").read_text().replace("samples = 300\n", "samples = 3000\n")
    (bad / "study.toml").write_text(doc)  # study.toml agrees: the file's rows still do not
    assert main(["diff", str(runs / "base"), str(bad), "-o", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err
    assert f"error: {bad}/results.json: samples is 3,000, but samples.csv holds 300 rotors (rows)" in err


def test_tampered_provenance_is_refused_in_its_own_name(runs, tmp_path, capsys):
    rng = json.loads((runs / "base" / "provenance.json").read_text())["rng"]
    for i, changes in enumerate([{"rng.block_rotors": "4096"}, {"set": 5}, {"rng": [1]}, {"engine": {"x": 1}},
                                 {"rng.draw_order": list(reversed(rng["draw_order"]))}]):
        bad = _tampered(runs / "base", tmp_path / f"p{i}", "provenance.json", **changes)
        for a, b in ((bad, runs / "kappa"), (runs / "kappa", bad)):
            assert main(["diff", str(a), str(b), "-o", str(tmp_path / "d"), "-q"]) == 1
            err = capsys.readouterr().err
            assert err.count("\n") == 1, err
            assert err.startswith((f"error: {bad}: ", f"error: {bad}/provenance.json: ")), err


def test_diff_does_not_replace_a_folder_of_another_kind(runs, tmp_path, capsys):
    sens = tmp_path / "sens"
    sens.mkdir()
    for name in (".tolerance-results", "sensitivity.json", "provenance.json"):
        (sens / name).write_text("{}")
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(sens), "--force", "-q"]) == 1
    err = capsys.readouterr().err
    assert err == (f"error: {sens}: is a sensitivity folder (it holds sensitivity.json); a diff folder would replace "
                   "it, and --force replaces only a folder of the same kind; choose another -o\n")
    assert sorted(p.name for p in sens.iterdir()) == [".tolerance-results", "provenance.json", "sensitivity.json"]
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(tmp_path / "d"), "-q"]) == 0
    assert main(["diff", str(runs / "base"), str(runs / "kappa"), "-o", str(tmp_path / "d"), "-q", "--force"]) == 0
