"""Sensitivity engine: Sobol against linear shares and Ishigami, Morris, seeds, bad input."""

import json
import math
import shutil
from dataclasses import replace

import numpy as np
import pytest

from tolerance.analysis.sensitivity.design import setup as sensitivity_setup
from tolerance.analysis.sensitivity.evaluate import evaluate, linear_contributions
from tolerance.analysis.sensitivity.inputs import UncertainInput
from tolerance.analysis.sensitivity.run import run_sensitivity
from tolerance.cli import main
from tolerance.errors import StudyFileError

# not imported as `setup`: pytest 8.0 would call a module-level setup() as the module's xunit setup
from tolerance.simulation.execution import ExecutionOptions
from tolerance.study.study_file import load_study

from .conftest import ROOT

SENS = ROOT / "studies" / "zhou2022-sensitivity.toml"


@pytest.fixture(scope="module")
def sens_study():
    return load_study(SENS)


def _small(su, names, **kw):
    """The setup restricted to some inputs (by canonical name)."""
    inputs = tuple(i for i in su.inputs if i.name in names)
    assert len(inputs) == len(names)
    return replace(su, inputs=inputs, **kw)


def test_paper_sensitivity_study_has_30_inputs(sens_study):
    su = sensitivity_setup(sens_study)
    assert len(su.inputs) == 30
    assert sum(i.kind == "static" for i in su.inputs) == 24 and sum(i.kind == "motion" for i in su.inputs) == 6
    assert [m.name for m in su.modes] == ["none", "II-2"]
    assert su.rows == 1024 * 62
    alpha = next(i for i in su.inputs if i.alias == "alpha")
    assert alpha.name == "link5.dtheta" and alpha.kind == "motion"
    assert alpha.std == pytest.approx(math.radians(72 / 3600) / 3)


def test_names_by_link_and_by_mechanism_agree(sens_study):
    from tolerance.analysis.sensitivity.inputs import parse_parameter as _parse_parameter

    rig = sens_study.rig
    assert _parse_parameter("link3.dtheta", rig) == _parse_parameter("beta", rig)
    assert _parse_parameter("Y.da", rig) == _parse_parameter("link4.da", rig) == ("link4.da", "Y.da", "static", 17)


def test_linear_shares_from_the_error_jacobian(sens_study):
    """Mode none, nominal pose: dz = J[2,:]·Δp exactly, so the model's gradient is J's row."""
    su = sensitivity_setup(sens_study)
    lin = linear_contributions(su)["none"]["axial"]
    J = sens_study.rig.chain.error_jacobian(sens_study.scenario.nominal_q)
    idx = [i.index if i.kind == "static" else sens_study.rig.chain.joint_indices[i.index] for i in su.inputs]
    np.testing.assert_allclose(lin["gradient"], J[2, idx], rtol=1e-6, atol=1e-12)
    assert lin["share"].sum() == pytest.approx(1.0)


def test_sobol_first_order_equals_linear_shares_for_the_axial_error(sens_study):
    names = ["link1.dalpha", "link4.da", "link2.da", "link4.dbeta", "link3.dtheta", "link1.dd"]
    su = _small(sensitivity_setup(sens_study, samples=512), names, modes=(sens_study.modes[0],), outputs=("axial",),
                second_order=False)
    res = run_sensitivity(su)
    entry = res.indices["none"]["axial"]
    assert entry["linear_rss"] == pytest.approx(entry["variance"] ** 0.5, rel=0.05)
    for e in entry["ranking"]:
        assert abs(e["S1"] - e["linear_share"]) <= e["S1_conf"], e
        assert abs(e["ST"] - e["linear_share"]) <= e["ST_conf"], e
    assert sum(e["linear_share"] for e in entry["ranking"]) == pytest.approx(1.0)


def _ishigami(X, a=7.0, b=0.1):
    return np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])


def test_ishigami_through_the_same_engine(sens_study):
    """Known indices (a = 7, b = 0.1): S1 = .3139 .4424 0; ST = .5576 .4424 .2437."""
    base = sensitivity_setup(sens_study, samples=4096)
    inputs = tuple(UncertainInput(f"x{j + 1}", f"x{j + 1}", "custom", j, "uniform", math.pi, 3.0, "rad") for j in range(3))
    su = replace(base, inputs=inputs, modes=(base.modes[0],), outputs=("axial",), second_order=True)
    res = run_sensitivity(su, model=lambda X: {"none": {"axial": _ishigami(X)}})
    e = {r["input"]: r for r in res.indices["none"]["axial"]["ranking"]}
    S1 = [0.3139, 0.4424, 0.0]
    ST = [0.5576, 0.4424, 0.2437]
    for j in range(3):
        r = e[f"x{j + 1}"]
        assert abs(r["S1"] - S1[j]) < max(2 * r["S1_conf"], 0.02), r
        assert abs(r["ST"] - ST[j]) < max(2 * r["ST_conf"], 0.02), r
    s2 = {(p["a"], p["b"]): p for p in res.indices["none"]["axial"]["S2"]}
    assert abs(s2[("x1", "x3")]["S2"] - 0.2437) < max(2 * s2[("x1", "x3")]["S2_conf"], 0.03)
    conv = res.indices["none"]["axial"]["convergence"]
    assert [c["N"] for c in conv] == [512, 1024, 2048, 4096]


def test_morris_on_a_linear_model_and_its_effects(sens_study):
    base = sensitivity_setup(sens_study, method="morris", samples=40)
    inputs = tuple(UncertainInput(f"x{j + 1}", f"x{j + 1}", "custom", j, "uniform", 1.0, 3.0, "mm") for j in range(4))
    su = replace(base, inputs=inputs, modes=(base.modes[0],), outputs=("axial",))
    coef = np.array([3.0, -1.0, 0.5, 0.0])
    res = run_sensitivity(su, model=lambda X: {"none": {"axial": X @ coef}})
    e = {r["input"]: r for r in res.indices["none"]["axial"]["ranking"]}
    for j, c in enumerate(coef):
        r = e[f"x{j + 1}"]  # effects per unit of the unit-scaled level = c · (band width 2)
        assert r["mu"] == pytest.approx(2 * c) and r["mu_star"] == pytest.approx(abs(2 * c))
        assert r["sigma"] == pytest.approx(0.0, abs=1e-9)
        assert r["mu_low"] <= r["mu"] <= r["mu_high"]


def test_morris_effects_match_salib_mu_star(sens_study):
    from tolerance.analysis.sensitivity.morris import analyse_morris as _morris_one

    base = sensitivity_setup(sens_study, method="morris", samples=20)
    su = _small(base, ["link1.dalpha", "link5.dtheta", "link4.da"])
    from SALib.sample import morris as ms

    U = ms.sample(su.problem, 20, num_levels=4, seed=5)
    X = np.column_stack([inp.ppf(U[:, j], bounded=True) for j, inp in enumerate(su.inputs)])
    y = evaluate(su, X)["none"]["max_gap"]
    out = _morris_one((su.problem, U, y, 100, 0.95, 4, 5))
    np.testing.assert_allclose(out["ee_check"], out["mu_star"], rtol=1e-12)


def test_same_seed_same_indices_other_seed_differs(sens_study):
    names = ["link1.dalpha", "link5.dtheta", "link4.da", "link6.dbeta"]
    su = _small(sensitivity_setup(sens_study, samples=64), names, outputs=("max_gap", "axial"))
    a = run_sensitivity(su).to_dict()["modes"]
    b = run_sensitivity(su).to_dict()["modes"]
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    c = run_sensitivity(replace(su, seed=su.seed + 1)).to_dict()["modes"]
    assert c["none"]["max_gap"]["ranking"][0]["ST"] != a["none"]["max_gap"]["ranking"][0]["ST"]


def test_distributions_have_the_stated_spread():
    from scipy import stats

    u = (np.arange(200_000) + 0.5) / 200_000
    for dist in ("uniform", "normal", "truncnorm", "triangular"):
        inp = UncertainInput("p", "p", "static", 0, dist, 2.0, 3.0, "mm")
        x = inp.ppf(u)
        assert x.std() == pytest.approx(inp.std, rel=2e-3), dist
        if dist != "normal":
            assert x.min() >= -2.0 and x.max() <= 2.0
    assert UncertainInput("p", "p", "static", 0, "normal", 3.0, 3.0, "mm").std == 1.0
    tn = stats.truncnorm(-3, 3, scale=1.0)
    assert UncertainInput("p", "p", "static", 0, "truncnorm", 3.0, 3.0, "mm").std == pytest.approx(tn.std())
    # Morris levels of a normal input stay inside ±t
    b = UncertainInput("p", "p", "static", 0, "normal", 3.0, 3.0, "mm").ppf(np.array([0.0, 1.0]), bounded=True)
    np.testing.assert_allclose(b, [-3.0, 3.0])


@pytest.fixture
def sens_copy(tmp_path):
    (tmp_path / "rigs").mkdir()
    shutil.copy(ROOT / "data" / "rigs" / "zhou2022.toml", tmp_path / "rigs" / "rig.toml")
    text = SENS.read_text().replace('rig = "../data/rigs/zhou2022.toml"', 'rig = "rigs/rig.toml"')
    path = tmp_path / "sens.toml"
    path.write_text(text)
    return path


BAD = [
    ('parameter = "link1.dtheta"', 'parameter = "link9.dtheta"', "sensitivity.inputs[0].parameter", ["links 1..6", '"link9.dtheta"']),
    ('parameter = "link1.dtheta"', 'parameter = "Z.dgamma"', "sensitivity.inputs[0].parameter", ["unknown parameter", '"Z.dgamma"']),
    ('parameter = "link1.dtheta"', 'parameter = "spindle"', "sensitivity.inputs[0].parameter", ["unknown parameter", "joints: Z, X"]),
    ('parameter = "link1.dtheta"', 'parameter = "link1.dalpha"', "sensitivity.inputs[2].parameter", ["already input 0"]),
    ("tolerance_arcsec = 12.6", "tolerance_arcsec = -12.6", "sensitivity.inputs[0].tolerance_arcsec", ["must be > 0 and ≤ 3600 (arcsec)", "got -12.6"]),
    ("tolerance_arcsec = 12.6", "tolerance_mm = 1.26", "sensitivity.inputs[0].tolerance_mm", ["angle error", "1.26"]),
    ("tolerance_arcsec = 12.6", "tolerance_mm = 12.6", "sensitivity.inputs[0].tolerance_mm", ["must be > 0 and ≤ 10 (mm)", "got 12.6"]),
    ("tolerance_arcsec = 12.6", "tolerance_arcsec = 12.6\ntolerance_deg = 0.1", "sensitivity.inputs[0]", ["exactly one", "tolerance_deg"]),
    ("samples = 1024 ", "samples = 1000 ", "sensitivity.samples", ["power of two", "1000"]),
    ('outputs = ["max_gap"', 'outputs = ["max_gapp"', "sensitivity.outputs[0]", ["max_gap", '"max_gapp"']),
    ('distribution = "uniform"', 'distribution = "gauss"', "sensitivity.distribution", ["uniform", '"gauss"']),
    ("morris_levels = 4", "morris_levels = 5", "sensitivity.morris_levels", ["even", "5"]),
    ('fixed_part = "nominal"', 'fixed_part = "free"', "sensitivity.fixed_part", ["nominal", '"free"']),
    ("bootstrap = 100 ", "bootstrap = 3 ", "sensitivity.bootstrap", ["10", "3"]),
    ('modes = ["none", "II-2"]\noutputs', 'modes = ["none", "III"]\noutputs', "sensitivity.modes", ["II-K", '"III"']),
    ("k = 3.0\n", "k = 0.0\n", "sensitivity.inputs[24].k", ["must be > 0 and ≤ 10", "got 0.0"]),
]


@pytest.mark.parametrize("old, new, field, words", BAD, ids=[b[2] + ":" + b[1][:18] for b in BAD])
def test_bad_sensitivity_field(sens_copy, old, new, field, words, capsys):
    text = sens_copy.read_text()
    assert old in text, old
    text = text.replace(old, new, 1)
    if field == "sensitivity.morris_levels":  # the grid only matters for Morris
        text = text.replace('method = "sobol"', 'method = "morris"', 1)
    sens_copy.write_text(text)
    with pytest.raises(StudyFileError) as info:
        sensitivity_setup(load_study(sens_copy))
    msg = str(info.value)
    assert msg.startswith(f"{sens_copy}: {field}"), msg
    for w in words:
        assert w in msg, msg
    out = sens_copy.parent / "out"
    assert main(["sensitivity", str(sens_copy), "-o", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.strip() == f"error: {msg}" and not out.exists()


def test_samples_override_must_be_a_power_of_two(capsys):
    assert main(["sensitivity", str(SENS), "--samples", "100", "-o", "/nonexistent/x"]) == 1
    err = capsys.readouterr().err
    assert "--samples" in err and "power of two" in err and "100" in err


def test_study_without_sensitivity_table(capsys):
    assert main(["sensitivity", str(ROOT / "studies" / "zhou2022.toml"), "-o", "/nonexistent/x"]) == 1
    assert "no [sensitivity] table" in capsys.readouterr().err


def test_cli_sobol_and_morris_end_to_end(tmp_path, capsys):
    out = tmp_path / "sobol"
    assert main(["sensitivity", str(SENS), "--samples", "32", "-o", str(out), "--no-progress", "--no-report"]) == 0
    printed = capsys.readouterr().out
    assert "[II-2] max(Δ): top contributors" in printed and "alpha" in printed
    data = json.loads((out / "sensitivity.json").read_text())
    assert data["method"] == "sobol" and data["samples"] == 32 and data["seed"] == 20221212
    assert data["rows"] == 32 * 62 and len(data["inputs"]) == 30
    e = data["modes"]["none"]["max_gap"]
    assert {"ST", "ST_conf", "S1", "S1_conf", "linear_share"} <= set(e["ranking"][0])
    assert [c["N"] for c in e["convergence"]] == [4, 8, 16, 32]
    import pandas as pd

    table = pd.read_csv(out / "sensitivity_sobol.csv")
    first = table[(table["mode"] == "none") & (table["output"] == "max_gap")]
    assert list(first["rank"][:3]) == [1, 2, 3] and first["ST"].is_monotonic_decreasing
    assert set(data["timing_s"]) >= {"sampling", "model", "analysis"}
    # Morris
    out2 = tmp_path / "morris"
    assert main(["sensitivity", str(SENS), "--method", "morris", "--samples", "10", "-o", str(out2),
                 "--no-progress", "--no-report", "-q"]) == 0
    m = json.loads((out2 / "sensitivity.json").read_text())
    r = m["modes"]["II-2"]["max_gap"]["ranking"][0]
    assert m["method"] == "morris" and m["rows"] == 10 * 31
    assert r["alias"] == "alpha" and {"mu_star", "mu_star_conf", "mu", "mu_low", "sigma", "sigma_high"} <= set(r)


def test_fixed_part_as_inputs_adds_six_pose_inputs(sens_study):
    from tolerance.study.study_file import study_from_dict

    raw = sens_study.raw
    raw = {**raw, "sensitivity": {**raw["sensitivity"], "fixed_part": "inputs"}}
    st = study_from_dict(raw, base_dir=SENS.parent, path=SENS)
    su = sensitivity_setup(st, samples=16)
    pose = [i for i in su.inputs if i.kind == "fixed_part"]
    assert [i.name for i in pose] == [f"fixed_part.{a}" for a in ("x", "y", "z", "alpha", "beta", "gamma")]
    assert pose[0].std == pytest.approx(st.scenario.sigma_position)
    assert pose[3].std == pytest.approx(st.scenario.sigma_tilt)
    # a fixed-part offset moves the target, and the uncompensated docking follows it: the gaps barely change
    X = np.zeros((2, len(su.inputs)))
    X[1, [su.inputs.index(i) for i in pose]] = [i.std for i in pose]
    y = evaluate(replace(su, outputs=("max_gap",)), X)["none"]["max_gap"]
    assert y[1] == pytest.approx(y[0], abs=2e-3)
    # a fixed part 2 m further along z needs Z = 2500 mm, beyond the slide's 0…1200 mm: counted, still docked
    X[1, su.inputs.index(pose[2])] = 2000.0
    res = evaluate(replace(su, outputs=("max_gap",)), X)
    assert res["none"]["_outside_limits"] == 1 and res["II-2"]["_outside_limits"] == 1


def test_morris_folder_report_renders(tmp_path):
    from tolerance.report.render import write_report

    out = tmp_path / "m"
    assert main(["sensitivity", str(SENS), "--method", "morris", "--samples", "6", "-o", str(out),
                 "--no-progress", "--no-report", "-q"]) == 0
    written = write_report(out, html=True, pdf=False)
    html = written["html"].read_text()
    assert "Morris" in html and "μ*" in html and (out / "figures" / "morris_none.svg").is_file()


def test_sensitivity_folder_records_overrides(tmp_path):
    import tomllib

    out = tmp_path / "m"
    assert main(["sensitivity", str(SENS), "--method", "morris", "--samples", "5", "--seed", "9", "-o", str(out),
                 "--no-progress", "--no-report", "-q"]) == 0
    resolved = tomllib.loads((out / "study.toml").read_text())["sensitivity"]
    assert resolved["method"] == "morris" and resolved["morris_trajectories"] == 5 and resolved["seed"] == 9
    data = json.loads((out / "sensitivity.json").read_text())
    assert data["levels"] == 4
    assert list(data["modes"]["none"]) == ["max_gap", "std_gap", "pass", "axial", "tilt_x", "tilt_y"]
    # re-running the resolved study gives the same numbers
    again = tmp_path / "again"
    assert main(["sensitivity", str(out / "study.toml"), "-o", str(again), "--no-progress", "--no-report", "-q"]) == 0
    assert json.loads((again / "sensitivity.json").read_text())["modes"] == data["modes"]


def test_seed_zero_is_reproducible_too(sens_study):
    names = ["link1.dalpha", "link5.dtheta", "link4.da"]
    su = _small(sensitivity_setup(sens_study, samples=16, seed=0), names, outputs=("axial",))
    a, b = (json.dumps(run_sensitivity(su).to_dict()["modes"], sort_keys=True) for _ in range(2))
    assert a == b


def test_known_static_rig_means_unidentified_deviations(sens_study):
    su = sensitivity_setup(sens_study, samples=16)
    X = np.zeros((1, len(su.inputs)))
    ident = evaluate(su, X)  # every static error is 0 and known
    rig = evaluate(replace(su, known_static="rig"), X)  # the rig's values, known; no deviation
    assert ident["II-2"]["max_gap"][0] < 1e-12
    # with no deviation the "rig" row is the paper rig at its identified static errors: the Monte Carlo's premise
    from tolerance.simulation.draws import targets
    from tolerance.simulation.numpy_engine import simulate_dockings

    st = sens_study
    tT = targets(st.rig, st.scenario, np.zeros((1, 6)))
    ref = simulate_dockings(st.rig, st.scenario, su.modes, st.compensation, st.options, tT, np.zeros((1, 6)))
    assert rig["II-2"]["max_gap"][0] == pytest.approx(ref["II-2"][0][0], rel=1e-9)


def test_bounded_normal_stays_in_band_for_large_k():
    for k in (3.0, 8.0, 8.5, 10.0, 20.0):
        x = UncertainInput("p", "p", "static", 0, "normal", 1.0, k, "mm").ppf(np.array([0, 1 / 3, 2 / 3, 1.0]), bounded=True)
        assert np.all(np.isfinite(x)) and x[0] == pytest.approx(-1.0) and x[-1] == pytest.approx(1.0)
        assert x[1] == pytest.approx(-x[2])


def test_workers_do_not_change_numbers(sens_study):
    """Two worker processes dock the rows (about two jobs each) and run the analyses: the numbers of one process."""
    su = _small(sensitivity_setup(sens_study, samples=16), ["link1.dalpha", "link5.dtheta", "link4.da"], outputs=("max_gap", "axial"))
    one = run_sensitivity(su, execution=ExecutionOptions(workers=1))
    two = run_sensitivity(su, execution=ExecutionOptions(workers=2))
    assert json.dumps(one.to_dict()["modes"], sort_keys=True) == json.dumps(two.to_dict()["modes"], sort_keys=True)
    assert one.provenance["backend"] == {"kind": "local", "workers": 1}
    assert two.provenance["backend"] == {"kind": "local", "workers": 2} and two.provenance["threads"] == 1


def _fixed_part_inputs(sens_study, modes):
    from tolerance.study.study_file import study_from_dict

    raw = sens_study.raw
    raw = {**raw, "sensitivity": {**raw["sensitivity"], "fixed_part": "inputs", "modes": list(modes)}}
    return study_from_dict(raw, base_dir=SENS.parent, path=SENS)


# the distance gap in .ci/run's slow step: the NumPy engine docks the design's rows slowly
@pytest.mark.parametrize("gap", ["axial", pytest.param("distance", marks=pytest.mark.slow)])
def test_compiled_and_numpy_engines_agree_on_a_sobol_design(sens_study, gap):
    """Every row of a small Sobol design (static, motion and fixed-part inputs; modes none, I, II-1, II-2):
    the gaps and dz within 1e-12 mm and the tilts within 1e-12 rad of the NumPy engine's, the agreement of
    the engines (methods §6.5); the pass indicator and the rows outside the joint limits exactly. (Most
    rows agree bit for bit; on this design a few differ in the last bits of max/σ(Δ) or a tilt.)"""
    pytest.importorskip("numba")
    from tolerance.analysis.sensitivity.design import sample

    st = _fixed_part_inputs(sens_study, ["none", "I", "II-1", "II-2"])
    st = replace(st, options=replace(st.options, gap=gap))
    su = sensitivity_setup(st, samples=32)
    _, X = sample(su)
    X[::97, su.inputs.index(next(i for i in su.inputs if i.name == "fixed_part.z"))] = 2000.0  # beyond the Z slide
    ref = evaluate(su, X, engine="numpy")
    got = evaluate(su, X, engine="numba")
    for m in ref:
        for o in su.outputs:
            np.testing.assert_allclose(got[m][o], ref[m][o], rtol=0, atol=1e-12, err_msg=f"{m} {o}")
        np.testing.assert_array_equal(got[m]["pass"], ref[m]["pass"])
        assert got[m]["_outside_limits"] == ref[m]["_outside_limits"] > 0
    assert 0 < ref["none"]["pass"].mean() < 1  # both values of the indicator occur: a flip would show
    assert run_sensitivity(su, execution=ExecutionOptions(engine="numpy")).provenance["engine"] == "numpy"


def test_rows_do_not_depend_on_jobs_workers_threads(sens_study, monkeypatch):
    """The same arrays, bit for bit, from one job, many jobs, two worker processes, one or two numba
    threads; progress advances by each job's rows, in row order."""
    pytest.importorskip("numba")
    from tolerance.analysis.sensitivity import evaluate as evaluate_module
    from tolerance.analysis.sensitivity.design import sample
    from tolerance.simulation.backends import LocalBackend

    su = sensitivity_setup(_fixed_part_inputs(sens_study, ["none", "II-2"]), samples=16)
    _, X = sample(su)
    ref = evaluate(su, X, threads=1)
    monkeypatch.setattr(evaluate_module, "ROW_CHUNK", 300)
    seen = []
    runs = [evaluate(su, X, threads=2, progress=seen.append), evaluate(su, X, backend=LocalBackend(2)),
            evaluate(su, X, engine="numpy")]
    assert seen == [300] * (len(X) // 300) + [len(X) % 300]
    for got in runs:
        for m in ref:
            for o in su.outputs:
                np.testing.assert_array_equal(got[m][o], ref[m][o], err_msg=f"{m} {o}")


def test_cli_engine_numba_on_an_unsupported_model_is_one_line(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sensitivity", str(SENS), "--samples", "16", "--engine", "numba", "--set",
                 'model.pose_error="exact"', "-o", str(out), "--no-progress", "--no-report"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == ('error: --engine numba: cannot run this study: it implements pose_error = "first_order" only '
                   '(got "exact"); use numpy or auto') and not out.exists()
