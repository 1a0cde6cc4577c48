"""Validation: Eq. 18 vs Eq. 3, measurement-file checks, comparison statistics, verdicts, CLI."""

import json
import math

import numpy as np
import pytest
from scipy import stats

from tolerance.analysis.validation.comparison import compare
from tolerance.analysis.validation.simulated import Simulation
from tolerance.cli import main
from tolerance.errors import DataFileError
from tolerance.model.docking import gap_indexes, gaps, measured_gaps
from tolerance.study.measurements import load_measurements
from tolerance.study.study_file import load_study

from .conftest import ROOT, STUDY_FILE

BENCH = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"
HEADER = "group,docking,point,fixed_x_mm,fixed_y_mm,fixed_z_mm,work_x_mm,work_y_mm,work_z_mm"


@pytest.fixture(scope="module")
def study():
    return load_study(STUDY_FILE)


def _points_from_pose(rig, scenario, rng, standoff):
    """CMM points of one docking with a known pose error E = tT⁻¹·T_W (tT = T_F·Trans(z, −s))."""
    from tolerance.model.kinematics import exp_se3
    from tolerance.simulation.draws import targets

    T_F = targets(rig, scenario, rng.standard_normal((1, 6)))[0]
    tT = T_F.copy()
    tT[:3, 3] -= standoff * tT[:3, 2]
    eps = np.array([0.01, -0.02, 0.03, 1e-4, -2e-4, 3e-4]) * rng.uniform(0.5, 1.5, 6)
    E = exp_se3(eps)
    T_W = tT @ E
    p = scenario.circle.points()
    return (T_F @ p.T).T[:, :3], (T_W @ p.T).T[:, :3], T_F[:3, 2], E


@pytest.mark.parametrize("standoff", [0.0, 2.0, -1.5])
def test_eq18_equals_eq3_for_a_known_pose(study, standoff):
    rng = np.random.default_rng(4)
    for _ in range(5):
        QF, QW, axis, E = _points_from_pose(study.rig, study.scenario, rng, standoff)
        exp = measured_gaps(QF, QW, axis=axis, standoff=standoff)
        sim = gaps(E, study.scenario.circle, "axial")
        np.testing.assert_allclose(exp, sim, atol=1e-9)


def _write(path, rows, header=HEADER):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def _docking_rows(group, docking, QF, QW, n=12, skip=()):
    out = []
    for j in range(n):
        if j + 1 in skip:
            continue
        out.append(f"{group},{docking},{j + 1}," + ",".join(f"{v:.6f}" for v in (*QF[j], *QW[j])))
    return out


@pytest.fixture
def good_rows(study):
    rng = np.random.default_rng(1)
    rows, expect = [], []
    for d in range(3):
        QF, QW, axis, E = _points_from_pose(study.rig, study.scenario, rng, 0.0)
        QF[:, :2] += 0  # axis ≈ +z: the file gives no axis column, so use the default n_F = +z
        rows += _docking_rows("II-2", f"d{d}", QF, QW)
        expect.append(gap_indexes(measured_gaps(QF, QW)))
    return rows, expect


def test_good_file_and_units(tmp_path, good_rows):
    rows, expect = good_rows
    m = load_measurements(_write(tmp_path / "m.csv", rows), n_points=12, groups=["none", "II-2"])
    np.testing.assert_allclose(m.dockings["max_gap_mm"], [e[0] for e in expect], atol=2e-6)  # file keeps 1e-6 mm
    np.testing.assert_allclose(m.dockings["std_gap_mm"], [e[1] for e in expect], atol=2e-6)
    # the same file in µm gives the same gaps
    um = []
    for r in rows:
        f = r.split(",")
        um.append(",".join(f[:3] + [f"{1000 * float(v):.3f}" for v in f[3:]]))
    header = HEADER.replace("_mm", "_um")
    m2 = load_measurements(_write(tmp_path / "u.csv", um, header), n_points=12)
    np.testing.assert_allclose(m2.dockings["max_gap_mm"], m.dockings["max_gap_mm"], atol=1e-6)


BAD = [
    # (edit function, words in the message)
    (lambda rows: (HEADER.replace(",work_z_mm", ""), [",".join(r.split(",")[:-1]) for r in rows]), ["missing column work_z_mm"]),
    (lambda rows: (HEADER, [",".join(rows[0].split(",")[:4] + ["abc"] + rows[0].split(",")[5:])] + rows[1:]),
     ["line 2", "column fixed_y_mm", 'non-numeric value "abc"']),
    (lambda rows: (HEADER, [",".join(rows[3].split(",")[:8] + ["nan"])] + rows[:3] + rows[4:]),
     ["line 2", "column work_z_mm", "NaN"]),
    (lambda rows: (HEADER, rows[:5] + rows[6:]), ["docking 'd0'", "has 11 points, expected 12", "missing point(s) 6"]),
    (lambda rows: (HEADER, rows + [rows[0]]), ["duplicate point 1", "docking 'd0'", "lines 2, 38"]),
    (lambda rows: (HEADER, [r.replace("II-2,", "II-9,", 1) for r in rows]), ["column group", '"II-9"', "not a mode"]),
    (lambda rows: (HEADER, [r.replace(",1,", ",0,", 1) if r.split(",")[2] == "1" else r for r in rows]),
     ["column point", "whole number ≥ 1"]),
]


@pytest.mark.parametrize("edit, words", BAD, ids=["missing-column", "non-numeric", "nan", "wrong-count", "duplicate",
                                                   "unknown-group", "bad-index"])
def test_bad_measurement_files(tmp_path, good_rows, edit, words, capsys):
    rows, _ = good_rows
    header, new = edit(list(rows))
    path = _write(tmp_path / "bad.csv", new, header)
    with pytest.raises(DataFileError) as info:
        load_measurements(path, n_points=12, groups=["none", "I", "II-1", "II-2", "II-3"])
    msg = str(info.value)
    assert msg.startswith(str(path)), msg
    for w in words:
        assert w in msg, msg
    # command line: one error line, exit 1, nothing written
    out = tmp_path / "out"
    assert main(["validate", str(STUDY_FILE), "--measurements", str(path), "-o", str(out), "--samples", "500",
                 "--no-report", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err and not out.exists()


def test_per_docking_standoff_must_be_constant(tmp_path, good_rows):
    rows, _ = good_rows
    new = [r + (",2.0" if i else ",1.0") for i, r in enumerate(rows)]
    path = _write(tmp_path / "s.csv", new, HEADER + ",standoff_mm")
    with pytest.raises(DataFileError, match=r"line 3: column standoff_mm: differs within docking 'd0'"):
        load_measurements(path, n_points=12)


def _sim(n=4000, seed=0, shift=1.0):
    rng = np.random.default_rng(seed)
    samples, modes = {}, {}
    for g, scale in (("none", 0.08), ("II-2", 0.026)):
        mx = rng.gamma(9.0, scale / 9.0, n)
        sd = mx / 3.1 * rng.uniform(0.9, 1.1, n)
        samples[g] = {"max_gap": mx, "std_gap": sd}
    from tolerance.statistics.indexes import mode_statistics

    st = mode_statistics({g: {"max_gap": v["max_gap"], "std_gap": v["std_gap"]} for g, v in samples.items()}, threshold=0.08)
    modes = {g: s.to_dict() for g, s in st.items()}
    results = {"modes": modes, "samples": n, "seed": seed, "threshold_mm": 0.08}
    return Simulation(results, samples, "test")


def test_group_equal_to_the_simulation_passes_every_criterion_that_can_pass(study):
    """Measured = simulated (4000 each): deviation, decline, qualified and TOST are shown; KS, AD
    and Welch find no difference, which shows no agreement, so the overall verdict is not shown."""
    sim = _sim()
    spec = replace_spec(study.validation, criteria=["deviation", "decline", "qualified", "equivalence", "ks",
                                                    "anderson", "welch"], qualified_rate_min=0.5)
    measured = {g: (v["max_gap"], v["std_gap"]) for g, v in sim.samples.items()}
    res = compare(measured, sim, spec, threshold=0.08)
    got = {(v["criterion"], v["verdict"]) for v in res["verdicts"]}
    assert got == {("deviation", "pass"), ("decline", "pass"), ("qualified", "pass"), ("equivalence", "pass"),
                   ("ks", "not shown"), ("anderson", "not shown"), ("welch", "not shown")}
    assert res["verdict"] == "not shown"
    assert not res["observations"]["tests"]["differ"] and not res["observations"]["qualified_differ"]


def replace_spec(spec, **kw):
    import dataclasses

    return dataclasses.replace(spec, **kw)


def test_shifted_group_fails_the_deviation_criterion(study):
    sim = _sim()
    measured = {g: (1.3 * v["max_gap"], 1.3 * v["std_gap"]) for g, v in sim.samples.items()}
    res = compare(measured, sim, study.validation, threshold=0.08)
    dev = [v for v in res["verdicts"] if v["criterion"] == "deviation"]
    assert dev and all(v["verdict"] == "fail" for v in dev)
    assert all(v["value"] == pytest.approx(0.3) for v in dev)
    # the decline rates are unchanged by a common 30 % shift: that criterion still passes
    assert all(v["verdict"] == "pass" for v in res["verdicts"] if v["criterion"] == "decline")
    assert res["verdict"] == "fail"
    # every group biased upwards: a systematic offset, with its sign
    assert all(b["same_sign"] and b["sign"] == 1 for b in res["observations"]["bias"].values())


def test_statistics_against_scipy_and_statsmodels_directly(study):
    from statsmodels.stats.proportion import proportion_confint
    from statsmodels.stats.weightstats import ttost_ind

    sim = _sim(seed=3)
    rng = np.random.default_rng(9)
    x = rng.gamma(9.0, 0.03 / 9.0, 50)
    xr = rng.gamma(9.0, 0.085 / 9.0, 50)
    measured = {"none": (xr, xr / 3), "II-2": (x, x / 3)}
    res = compare(measured, sim, study.validation, threshold=0.08)
    e = res["groups"]["II-2"]["max_gap_mm"]
    y = sim.samples["II-2"]["max_gap"]
    # hand-computed deviation and decline rates
    sm = sim.results["modes"]["II-2"]["max_gap_mm"]["mean"]
    assert e["deviation_rate"] == pytest.approx(abs(x.mean() - sm) / sm, rel=1e-12)
    assert e["decline_measured_pct"] == pytest.approx(100 * (1 - x.mean() / xr.mean()), rel=1e-12)
    ds = 100 * (1 - sm / sim.results["modes"]["none"]["max_gap_mm"]["mean"])
    assert e["decline_simulated_pct"] == pytest.approx(ds, rel=1e-12)
    assert e["decline_deviation_pts"] == pytest.approx(abs(e["decline_measured_pct"] - ds), rel=1e-12)
    # t-interval of the measured mean
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    np.testing.assert_allclose(e["measured"]["mean_ci"], [lo, hi], rtol=1e-12)
    t = e["tests"]
    assert t["ks"]["pvalue"] == pytest.approx(stats.ks_2samp(x, y).pvalue, rel=1e-12)
    assert t["welch"]["pvalue"] == pytest.approx(stats.ttest_ind(x, y, equal_var=False).pvalue, rel=1e-12)
    with pytest.warns(UserWarning, match="p-value"):  # scipy caps the AD p-value and says so
        try:  # SciPy ≥ 1.17 names the (default) midrank statistic with `variant`; older ones have no such argument
            ad = stats.anderson_ksamp([x, y], variant="midrank")
        except TypeError:
            ad = stats.anderson_ksamp([x, y])
    assert t["anderson"]["statistic"] == pytest.approx(ad.statistic, rel=1e-12)
    assert t["anderson"]["pvalue"] == pytest.approx(ad.pvalue, rel=1e-12)
    p = ttost_ind(x, y, -0.2 * y.mean(), 0.2 * y.mean(), usevar="unequal")[0]
    assert t["equivalence"]["pvalue"] == pytest.approx(p, rel=1e-12)
    assert res["groups"]["II-2"]["simulated_qualified_rate"] == pytest.approx(np.mean(y <= 0.08), rel=1e-12)
    q = res["groups"]["II-2"]["qualified"]
    k = int((x <= 0.08).sum())
    assert q["count"] == k
    np.testing.assert_allclose(q["ci"], proportion_confint(k, 50, alpha=0.05, method="beta"), rtol=1e-12)
    assert q["ci"][0] == pytest.approx(stats.beta.ppf(0.025, k, 50 - k + 1) if k else 0.0, rel=1e-9)


def test_bench_data_set_is_labelled_synthetic_and_complete():
    m = load_measurements(BENCH, n_points=12)
    assert any("SYNTHETIC" in c for c in m.comments)
    assert m.dockings.groupby("group").size().to_dict() == {"none": 50, "I": 50, "II-1": 50, "II-2": 50}
    assert (m.dockings["standoff_mm"] == 2.0).all()


def test_validate_cli_end_to_end(tmp_path, capsys):
    sim = tmp_path / "sim"
    assert main(["run", str(STUDY_FILE), "-o", str(sim), "--samples", "20000", "--no-progress", "--no-report", "-q"]) == 0
    out = tmp_path / "val"
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(sim), "-o", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "VERDICT" in printed and "deviation" in printed
    v = json.loads((out / "validation.json").read_text())
    assert set(v["groups"]) == {"none", "I", "II-1", "II-2"} and v["simulation"]["samples"] == 20000
    assert v["settings"]["qualified_rate_min"] == 0.98
    for g in v["groups"].values():
        assert math.isfinite(g["max_gap_mm"]["deviation_rate"]) and g["n"] == 50
    assert (out / "report.pdf").is_file() and (out / "validation_table.csv").is_file()
    assert {p.name for p in (out / "figures").iterdir()} == {"validation_means.svg", "validation_declines.svg",
                                                             "validation_ecdf.svg"}
    pypdf = pytest.importorskip("pypdf")
    text = "\n".join(p.extract_text() for p in pypdf.PdfReader(out / "report.pdf").pages)
    assert "SYNTHETIC DATA" in text and "Validation report" in text
    assert f"{100 * v['groups']['II-1']['max_gap_mm']['deviation_rate']:.1f}" in text
    # 50 of 50 cannot show 98 %: not shown, with the one-sided bound compared and the dockings that would
    q = next(d for d in v["verdicts"] if d["criterion"] == "qualified")
    assert q["verdict"] == "not shown" and q["interval"][0] == pytest.approx(0.05 ** (1 / 50), rel=1e-12)
    assert (q["dockings_to_show"], q["more_to_show"]) == (149, 99)
    assert v["verdict"] == "not shown" and "passed" not in v
    flat = " ".join(text.split())
    assert "NOT SHOWN" in flat and "149 consecutive qualified dockings" in flat and "lower 94.2 % < 98 %" in flat
    assert "≤ 20 %" not in flat and "deviation < 20 %" in flat
    # the interpretation: tests that disagree, a bias of one sign, none's 32 % against the simulated rate
    obs = v["observations"]
    assert obs["tests"]["disagree"] and obs["bias"]["max_gap"]["same_sign"] and obs["qualified_differ"] == ["none"]
    assert "Interpretation." in flat and "systematic offset" in flat and "32.0 % measured against" in flat
    assert "VERDICT: not shown" in printed and "systematic offset" in " ".join(printed.split())
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(sim), "-o",
                 str(tmp_path / "v1"), "--no-report", "--check", "-q"]) == 3
    assert capsys.readouterr().out.splitlines()[-1] == "VERDICT: not shown"
    # --check turns a failed criterion into exit status 3
    strict = tmp_path / "strict.toml"
    strict.write_text(STUDY_FILE.read_text().replace('rig = "../data/rigs/zhou2022.toml"',
                                                     f'rig = "{ROOT / "data" / "rigs" / "zhou2022.toml"}"')
                      .replace("deviation_max = 0.20", "deviation_max = 0.01"))
    assert main(["validate", str(strict), "--measurements", str(BENCH), "--simulation", str(sim), "-o",
                 str(tmp_path / "v2"), "--no-report", "--check", "-q"]) == 3
    assert "VERDICT: fail" in capsys.readouterr().out


def test_line_numbers_survive_blank_lines_and_bad_rows(tmp_path, good_rows):
    rows, _ = good_rows
    bad = ",".join(rows[3].split(",")[:4] + ["x"] + rows[3].split(",")[5:])
    text = "# comment\n" + HEADER + "\n" + rows[0] + "\n\n" + rows[1] + "\n" + rows[2] + "\n\n" + bad + "\n"
    path = tmp_path / "b.csv"
    path.write_text(text)
    with pytest.raises(DataFileError, match=r"line 8: column fixed_y_mm: non-numeric value \"x\""):
        load_measurements(path)
    path.write_text(HEADER + "\n" + rows[0] + ",7\n")
    with pytest.raises(DataFileError, match=r"line 2: 10 fields, but the header \(line 1\) has 9 columns"):
        load_measurements(path)


def test_unknown_and_repeated_columns_are_errors(tmp_path, good_rows):
    rows, _ = good_rows
    path = _write(tmp_path / "u.csv", [r + ",2" for r in rows], HEADER + ",standof_mm")
    with pytest.raises(DataFileError, match="unknown column.*standof_mm"):
        load_measurements(path)
    m = load_measurements(_write(tmp_path / "e.csv", [r + ",A. Smith" for r in rows], HEADER + ",extra_operator"))
    assert list(m.dockings["extra_operator"]) == ["A. Smith"] * 3
    path = _write(tmp_path / "d.csv", [r + ",1.0" for r in rows], HEADER + ",fixed_x_mm")
    with pytest.raises(DataFileError, match="line 1: column.*fixed_x_mm given twice"):
        load_measurements(path)


def test_simulation_of_another_model_is_refused(tmp_path, capsys):
    sim = tmp_path / "sim"
    other = tmp_path / "other.toml"
    other.write_text(STUDY_FILE.read_text().replace('rig = "../data/rigs/zhou2022.toml"',
                                                    f'rig = "{ROOT / "data" / "rigs" / "zhou2022.toml"}"')
                     .replace("kappa = 0.73", "kappa = 1.0"))
    assert main(["run", str(other), "-o", str(sim), "--samples", "300", "--no-report", "-q"]) == 0
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(sim),
                 "-o", str(tmp_path / "v"), "--no-report"]) == 1
    err = capsys.readouterr().err
    assert "compensation.kappa = 1.0" in err and "0.73" in err
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(sim),
                 "--samples", "500", "-o", str(tmp_path / "v")]) == 1
    assert "cannot be combined" in capsys.readouterr().err
    other.write_text(other.read_text().replace("kappa = 1.0", "kappa = 0.73").replace("sigma_tilt_deg = 0.1",
                                                                                      "sigma_tilt_deg = 0.2"))
    assert main(["run", str(other), "-o", str(sim), "--samples", "300", "--no-report", "-q", "--force"]) == 0
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(sim),
                 "-o", str(tmp_path / "v"), "--no-report"]) == 1
    assert "scenario.fixed_part_scatter" in capsys.readouterr().err


def test_validation_folder_records_the_simulation_it_used(tmp_path):
    out = tmp_path / "v"
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--samples", "3000", "--seed", "5",
                 "-o", str(out), "--no-report", "-q"]) == 0
    import tomllib

    resolved = tomllib.loads((out / "study.toml").read_text())
    assert resolved["study"]["samples"] == 3000 and resolved["study"]["seed"] == 5
    assert (out / "simulation" / "results.json").is_file()
    assert "tolerance validate" in (out / "study.toml").read_text().splitlines()[1]


def test_fixed_part_pose_columns_are_checked_and_carried(tmp_path, good_rows):
    rows, _ = good_rows
    cols = ",fixed_pose_x_mm,fixed_pose_y_mm,fixed_pose_z_mm,fixed_pose_alpha_deg,fixed_pose_beta_deg,fixed_pose_gamma_deg"
    pose = ",1000.1,400.2,1400.3,0.01,-0.02,0.5"
    m = load_measurements(_write(tmp_path / "p.csv", [r + pose for r in rows], HEADER + cols))
    assert list(m.dockings["fixed_pose_gamma_deg"]) == [0.5] * 3
    bad = [r + (pose if i else pose.replace("0.5", "0.6")) for i, r in enumerate(rows)]
    with pytest.raises(DataFileError, match="column fixed_pose_gamma_deg: differs within docking 'd0'"):
        load_measurements(_write(tmp_path / "q.csv", bad, HEADER + cols))


def test_bom_quoted_newline_blank_preamble_and_trailing_comma(tmp_path, good_rows):
    rows, expect = good_rows
    text = "\n# exported\n\n" + HEADER + ",notes\n" + "\n".join(r + ',"line one\nline two"' for r in rows) + "\n"
    path = tmp_path / "x.csv"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    m = load_measurements(path)
    assert m.comments == ["exported"] and list(m.dockings["notes"]) == ["line one\nline two"] * 3
    np.testing.assert_allclose(m.dockings["max_gap_mm"], [e[0] for e in expect], atol=2e-6)
    path.write_text(HEADER + ",\n" + "\n".join(r + "," for r in rows) + "\n")
    with pytest.raises(DataFileError, match="line 1: column 10 of the header has no name"):
        load_measurements(path)


def test_parquet_null_and_float_ids(tmp_path):
    import pandas as pd

    m = load_measurements(BENCH)
    frame = pd.read_csv(BENCH, comment="#")
    bad = frame.copy()
    bad.loc[bad["docking"] == "none-02", "docking"] = None
    bad.to_parquet(tmp_path / "n.parquet")
    with pytest.raises(DataFileError, match=r"row 13.*column docking: empty value"):
        load_measurements(tmp_path / "n.parquet")
    ids = frame.copy()
    ids["docking"] = ids["docking"].str[-2:].astype(float)
    ids.to_parquet(tmp_path / "f.parquet")
    got = load_measurements(tmp_path / "f.parquet")
    assert got.dockings["docking"].iloc[0] == "1"
    np.testing.assert_allclose(got.dockings["max_gap_mm"], m.dockings["max_gap_mm"])


def test_no_applicable_criterion_is_not_a_pass(study):
    sim = _sim()
    spec = replace_spec(study.validation, criteria=["decline", "qualified"])
    res = compare({"none": (sim.samples["none"]["max_gap"], sim.samples["none"]["std_gap"])}, sim, spec, threshold=0.08)
    assert res["verdict"] == "not shown" and res["verdicts"][0]["criterion"] == "none"


def test_pooled_qualified_rate(study):
    sim = _sim()
    x = np.linspace(0.02, 0.04, 50)
    y = x.copy()
    y[:2] = 0.09  # 2 failures in one group: 96 % there, 98 % pooled
    spec = replace_spec(study.validation, criteria=["qualified"], qualified_rate_min=0.98)
    measured = {"none": (x, x / 3), "II-2": (y, y / 3)}
    sim.results["modes"]["I"] = sim.results["modes"]["II-2"]
    sim.samples["I"] = sim.samples["II-2"]
    measured["I"] = (x, x / 3)
    # 98/100 pooled cannot show 98 % (the lower bound is below it), nor can 50/50 or 48/50
    assert [v["verdict"] for v in compare(measured, sim, spec, threshold=0.08)["verdicts"]] == ["not shown"] * 2
    pooled = compare(measured, sim, replace_spec(spec, qualified_pooled=True), threshold=0.08)["verdicts"]
    assert len(pooled) == 1 and pooled[0]["value"] == pytest.approx(0.98) and pooled[0]["verdict"] == "not shown"
    assert (pooled[0]["count"], pooled[0]["n"], pooled[0]["pooled"]) == (98, 100, ["II-2", "I"])
    # at 90 %: 48/50 alone still not shown (lower bound 88 %), 50/50 and 98/100 pooled shown
    spec = replace_spec(spec, qualified_rate_min=0.9)
    assert [v["verdict"] for v in compare(measured, sim, spec, threshold=0.08)["verdicts"]] == ["not shown", "pass"]
    pooled = compare(measured, sim, replace_spec(spec, qualified_pooled=True), threshold=0.08)
    assert pooled["verdict"] == "pass" and pooled["verdicts"][0]["interval"][0] == pytest.approx(
        stats.beta.ppf(0.05, 98, 3), rel=1e-12)


# --------------------------------------------------------------------------- hardening

@pytest.mark.parametrize("value, words", [
    ("inf", ["column work_z_mm", "must be ≥ -100000 and ≤ 100000 (mm); got inf"]),
    ("-Infinity", ["got -Infinity"]),
    ("1e300", ["got 1e300"]),
    ("1\x002", ['non-numeric value "1\\x002"']),
])
def test_measurement_values_finite_in_range_and_printable(tmp_path, good_rows, value, words):
    rows, _ = good_rows
    bad = rows[0].rsplit(",", 1)[0] + "," + value
    path = _write(tmp_path / "m.csv", [bad] + rows[1:])
    with pytest.raises(DataFileError) as info:
        load_measurements(path, n_points=12)
    msg = str(info.value)
    assert msg.startswith(f"{path}: line 2: ") and msg.isprintable() and "NaN" not in msg, msg
    for w in words:
        assert w in msg, msg


def test_measurement_path_is_a_directory(tmp_path):
    with pytest.raises(DataFileError, match=r"is a directory, not a measurement file"):
        load_measurements(tmp_path)
    with pytest.raises(DataFileError, match=r"measurement file not found"):
        load_measurements(tmp_path / "none.csv")


def test_measurement_header_names_are_escaped(tmp_path, good_rows):
    rows, _ = good_rows
    path = _write(tmp_path / "m.csv", rows, HEADER.replace("work_z_mm", "work\x00z_mm"))
    with pytest.raises(DataFileError) as info:
        load_measurements(path, n_points=12)
    assert "work\\x00z_mm" in str(info.value) and str(info.value).isprintable()


# --------------------------------------------------------------------------- three-valued verdicts

from tolerance.analysis.validation import bounds as B  # noqa: E402
from tolerance.analysis.validation.criteria import at_least, below_limit, difference_shown, overall  # noqa: E402


@pytest.mark.parametrize("target, conf", [(0.98, 0.95), (0.95, 0.95), (0.99, 0.9), (0.9973, 0.99), (0.5, 0.8)])
def test_consecutive_dockings_to_show_a_rate(target, conf):
    """The fewest all-qualified dockings whose one-sided lower bound reaches the target: the
    closed form ⌈ln(1 − c)/ln(target)⌉, and the exact beta bound crosses the target there."""
    from statsmodels.stats.proportion import proportion_confint

    n = B.dockings_to_show(target, conf)
    assert n == math.ceil(math.log(1 - conf) / math.log(target))
    assert stats.beta.ppf(1 - conf, n, 1) >= target > stats.beta.ppf(1 - conf, n - 1, 1)
    # the one-sided bound at c is the lower end of the two-sided interval at 2c − 1 (statsmodels)
    assert proportion_confint(n, n, alpha=2 * (1 - conf), method="beta")[0] >= target
    assert B.more_dockings_to_show(n, n, target, conf) == 0
    assert B.more_dockings_to_show(n - 1, n - 1, target, conf) == 1


def test_149_dockings_show_98_percent_and_a_rate_of_1_never():
    assert B.dockings_to_show(0.98, 0.95) == 149
    assert B.more_dockings_to_show(50, 50, 0.98, 0.95) == 99
    assert B.dockings_to_show(1.0, 0.95) is None and B.more_dockings_to_show(50, 50, 1.0, 0.95) is None
    # with failures: the least m with L((k+m)/(n+m)) ≥ target, checked on both sides with scipy's beta
    k, n = 47, 50
    m = B.more_dockings_to_show(k, n, 0.98, 0.95)
    assert stats.beta.ppf(0.05, k + m, n - k + 1) >= 0.98 > stats.beta.ppf(0.05, k + m - 1, n - k + 1)


def test_one_sided_clopper_pearson_bounds_against_statsmodels():
    from statsmodels.stats.proportion import proportion_confint

    for k, n in [(0, 20), (3, 20), (16, 50), (50, 50), (147, 150)]:
        lo, hi = B.clopper_pearson_bounds(k, n, 0.95)
        np.testing.assert_allclose((lo, hi), proportion_confint(k, n, alpha=0.10, method="beta"), rtol=1e-12)


def test_limits_at_the_value_itself():
    """'< limit' is strict: an interval ending exactly at the limit is not below it, one starting
    there is not below it anywhere. '≥ target' is inclusive: a lower bound exactly at the target passes."""
    assert below_limit((0.1, 0.2 - 1e-12), 0.2) == "pass"
    assert below_limit((0.1, 0.2), 0.2) == "not shown"
    assert below_limit((0.2, 0.3), 0.2) == "fail"
    assert at_least((0.98, 1.0), 0.98) == "pass"
    assert at_least((0.90, 0.98), 0.98) == "not shown"
    assert at_least((0.90, 0.98 - 1e-12), 0.98) == "fail"
    assert overall([]) == "not shown"
    assert overall([{"verdict": "pass"}, {"verdict": "not shown"}]) == "not shown"
    assert overall([{"verdict": "fail"}, {"verdict": "not shown"}, {"verdict": "pass"}]) == "fail"
    assert overall([{"verdict": "pass"}] * 3) == "pass"


def test_limits_at_the_value_through_compare(study):
    """The same rules on real verdicts: a limit set to an end of the computed interval."""
    sim = _sim()
    rng = np.random.default_rng(2)
    x = rng.gamma(9.0, 0.03 / 9.0, 50)
    measured = {"none": (sim.samples["none"]["max_gap"][:50], sim.samples["none"]["std_gap"][:50]), "II-2": (x, x / 3)}
    base = replace_spec(study.validation, criteria=["deviation", "qualified"], indexes=["max_gap"])
    e = compare(measured, sim, base, threshold=0.08)
    dev = next(v for v in e["verdicts"] if v["criterion"] == "deviation" and v["group"] == "II-2")
    lo, hi = dev["interval"]
    sm = sim.results["modes"]["II-2"]["max_gap_mm"]["mean"]
    t_lo, t_hi = stats.t.interval(0.95, 49, loc=x.mean(), scale=stats.sem(x))
    want = (0.0 if t_lo <= sm <= t_hi else min(abs(t_lo - sm), abs(t_hi - sm)) / sm, max(abs(t_lo - sm), abs(t_hi - sm)) / sm)
    np.testing.assert_allclose((lo, hi), want, rtol=1e-12)

    def verdict_of(crit, **kw):
        res = compare(measured, sim, replace_spec(base, **kw), threshold=0.08)
        return next(v["verdict"] for v in res["verdicts"] if v["criterion"] == crit and v["group"] == "II-2")

    assert verdict_of("deviation", deviation_max=hi) == "not shown"
    assert verdict_of("deviation", deviation_max=np.nextafter(hi, 1)) == "pass"
    if lo > 0:
        assert verdict_of("deviation", deviation_max=lo) == "fail"
    q = next(v for v in e["verdicts"] if v["criterion"] == "qualified")
    assert verdict_of("qualified", qualified_rate_min=q["interval"][0]) == "pass"
    assert verdict_of("qualified", qualified_rate_min=np.nextafter(q["interval"][0], 1)) == "not shown"


def test_fieller_interval_against_references():
    rng = np.random.default_rng(5)
    x = rng.normal(3.0, 0.5, 40)
    # a reference known exactly: the t-interval of x, divided by its mean
    y = np.full(30, 6.0)
    lo, hi = B.fieller_ratio_interval(x, y, 0.95)
    t_lo, t_hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    np.testing.assert_allclose((lo, hi), (t_lo / 6.0, t_hi / 6.0), rtol=1e-10)
    # coverage of the true ratio 0.5 over repeated normal samples
    hits = 0
    for _ in range(1500):
        a, b = rng.normal(3.0, 0.9, 50), rng.normal(6.0, 1.5, 50)
        lo, hi = B.fieller_ratio_interval(a, b, 0.95)
        hits += lo <= 0.5 <= hi
    assert abs(hits / 1500 - 0.95) < 0.02
    # a reference mean not significantly away from 0: unbounded
    assert B.fieller_ratio_interval(x, np.array([-1.0, 1.0, -0.5, 0.6, 0.1]), 0.95) == (-math.inf, math.inf)


def test_tost_three_values_against_scipy(study):
    from tolerance.analysis.validation.tests import two_sample_tests

    rng = np.random.default_rng(8)
    y = rng.gamma(9.0, 0.03 / 9.0, 5000)
    m = 0.2 * y.mean()
    cases = {"pass": rng.gamma(9.0, 0.03 / 9.0, 200), "fail": 1.6 * rng.gamma(9.0, 0.03 / 9.0, 200),
             "not shown": 1.2 * rng.gamma(9.0, 0.03 / 9.0, 20)}
    for want, x in cases.items():
        t = two_sample_tests(x, y, 0.2)["equivalence"]
        beyond = min(stats.ttest_ind(x + m, y, equal_var=False, alternative="less").pvalue,
                     stats.ttest_ind(x - m, y, equal_var=False, alternative="greater").pvalue)
        assert t["pvalue_beyond"] == pytest.approx(beyond, rel=1e-9)
        got = "pass" if t["pvalue"] < 0.05 else ("fail" if t["pvalue_beyond"] < 0.05 else "not shown")
        assert got == want, (want, t)
        assert difference_shown("equivalence", t, 0.05) == (want == "fail")


def test_tests_of_difference_fail_or_show_nothing():
    assert difference_shown("ks", {"pvalue": 0.049}, 0.05) and not difference_shown("ks", {"pvalue": 0.05}, 0.05)
    # scipy's capped Anderson–Darling p-value is a bound: ≤ 0.001 shows a difference at 0.05, not at 0.0005
    assert difference_shown("anderson", {"pvalue": 0.001, "pvalue_capped": True}, 0.05)
    assert not difference_shown("anderson", {"pvalue": 0.001, "pvalue_capped": True}, 0.0005)
    assert not difference_shown("anderson", {"pvalue": 0.25, "pvalue_capped": True}, 0.3)


def test_qualified_rate_against_the_simulated_one_is_fishers_exact_test():
    from tolerance.analysis.validation.tests import qualified_vs_simulated

    k, n, ks, ns = 16, 50, 11236, 20000
    c = qualified_vs_simulated(k, n, ks, ns, 0.05)
    h = stats.hypergeom(n + ns, k + ks, n)  # the measured count given the margins
    pmf = h.pmf(np.arange(0, n + 1))
    want = pmf[pmf <= h.pmf(k) * (1 + 1e-7)].sum()
    assert c["pvalue"] == pytest.approx(want, rel=1e-6) and c["differs"]
    assert c["difference"] == pytest.approx(16 / 50 - ks / ns)
    assert not qualified_vs_simulated(50, 50, 19921, 20000, 0.05)["differs"]


def test_samples_or_seed_with_a_given_simulation_is_named_as_written(tmp_path, capsys):
    """A simulation folder fixes the rotors and seed: samples= or seed= beside it is an error that
    names the argument from Python and the option on the command line, before any work."""
    from tolerance.analysis.validation.run import run_validation
    from tolerance.errors import ArgumentError
    from tolerance.results.run_folder import load_run

    bench = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"
    run = tmp_path / "run"
    assert main(["run", str(STUDY_FILE), "-o", str(run), "--samples", "500", "--no-report", "-q"]) == 0
    sim = Simulation.from_folder(load_run(run))
    for kw, shown in ((dict(samples=10), "samples=10: "), (dict(seed=4), "seed=4: ")):
        with pytest.raises(ArgumentError, match=f"^{shown}sets up a simulation run now"):
            run_validation(STUDY_FILE, bench, simulation=sim, **kw)
    capsys.readouterr()
    assert main(["validate", str(STUDY_FILE), "--measurements", str(bench), "--simulation", str(run),
                 "--samples", "5000", "-o", str(tmp_path / "v"), "--no-report"]) == 1
    assert capsys.readouterr().err.startswith("error: --samples 5000: sets up a simulation run now")
    assert not (tmp_path / "v").exists()
