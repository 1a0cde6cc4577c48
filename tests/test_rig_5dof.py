"""Rigs of other than the Zhou topology: the least-squares Newton IK (methods §2.4) on the
5-DOF rig without roll (data/rigs/zhou2022-5dof.toml), on singular and on other 6-link
chains, and the 5-DOF study end to end (run with its report, report, sensitivity,
allocation model, engine choice, chunk invariance)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from tolerance.analysis.allocation.rig import linear_pose_surrogate, rig_model
from tolerance.analysis.sensitivity.inputs import parse_parameter
from tolerance.cli import main
from tolerance.errors import InverseKinematicsError
from tolerance.model.compensation import Compensation, _joint_correction, nc_instruction, parse_mode
from tolerance.model.ik import least_squares_solve, newton_ik
from tolerance.model.kinematics import Chain, inverse_transform, rot_z, vee
from tolerance.simulation.draws import targets
from tolerance.simulation.engines import resolve_engine
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.monte_carlo import monte_carlo
from tolerance.study.rig_file import load_rig
from tolerance.study.study_file import load_study

from .conftest import Q_NOM, ROOT

RIG5 = ROOT / "data" / "rigs" / "zhou2022-5dof.toml"
STUDY5 = ROOT / "studies" / "zhou2022-5dof.toml"
Q5 = Q_NOM[:5]
SPAN5 = np.array([100.0, 100.0, 0.05, 100.0, 0.05])


@pytest.fixture(scope="module")
def rig5():
    return load_rig(RIG5)


@pytest.fixture(scope="module")
def study5():
    return load_study(STUDY5)


def _configs(n, seed, centre=Q5, span=SPAN5):
    return centre + np.random.default_rng(seed).uniform(-1.0, 1.0, (n, len(centre))) * span


def _residual(chain, q, T):
    return vee(inverse_transform(chain.forward(q)) @ T)


def _puma():
    """PUMA 560 (classical D-H, mm): six revolute joints, not the Zhou topology."""
    deg = math.pi / 2
    nominal = [[0, 0, 0, deg, 0], [0, 0, 431.8, 0, 0], [0, 150.05, 20.3, -deg, 0],
               [0, 431.8, 0, deg, 0], [0, 0, 0, -deg, 0], [0, 56.25, 0, 0, 0]]
    return Chain(np.array(nominal, dtype=float), ("revolute",) * 6)


# --------------------------------------------------------------------------- the rig


def test_5dof_rig_is_the_paper_chain_with_gamma_locked(rig, rig5):
    assert rig5.chain.n_links == 5 and rig5.closed_form is None and rig.closed_form is not None
    assert rig5.joint_names == ("Z", "X", "beta", "Y", "alpha")
    q = _configs(64, 0)
    T6 = rig.forward(np.column_stack([q, np.zeros(len(q))]))
    np.testing.assert_allclose(rig5.forward(q), T6, atol=1e-9)
    np.testing.assert_allclose(rig5.forward(Q5)[:3, 3], [1000.0, 400.0, 1400.0], atol=1e-9)
    assert np.count_nonzero(rig5.static_errors) == 20
    assert rig5.drives.sources == ("Z", "elevators.rear", "elevators.front", "Y", "alpha")
    assert rig5.drives.G.shape == (5, 5)


# --------------------------------------------------------------------------- Newton IK


def test_newton_reaches_reachable_poses_of_the_5dof_chain(rig5):
    q = _configs(400, 1)
    T = rig5.forward(q)
    res = newton_ik(rig5.chain, T, full_output=True)
    assert res.reached.all() and res.converged.all()
    assert res.iterations.max() <= 6
    np.testing.assert_allclose(res.q, q, atol=1e-9)
    back = rig5.forward(res.q)
    assert np.abs(back[:, :3, 3] - T[:, :3, 3]).max() < 1e-9  # mm
    assert np.abs(back[:, :3, :3] - T[:, :3, :3]).max() < 1e-9  # rad
    np.testing.assert_array_equal(rig5.inverse(T), res.q)
    # one pose is the batch of one, and a batch's poses do not depend on each other
    np.testing.assert_array_equal(newton_ik(rig5.chain, T[7]), res.q[7])


def test_unreachable_pose_gives_the_least_squares_joint_values(rig5):
    rng = np.random.default_rng(2)
    q_true = _configs(60, 3)
    T = rig5.forward(q_true)
    T[:, :3, :3] = T[:, :3, :3] @ rot_z(rng.normal(0.0, 0.05, len(T)))  # a roll the chain cannot make
    res = newton_ik(rig5.chain, T, full_output=True)
    assert res.converged.all() and not res.reached.any()
    np.testing.assert_allclose(res.residual, _residual(rig5.chain, res.q, T), rtol=0, atol=1e-12)
    cost = np.einsum("ij,ij->i", res.residual, res.residual)
    # the residual is orthogonal to the columns of its Jacobian (central differences)
    h = np.array([1e-4, 1e-4, 1e-7, 1e-4, 1e-7])
    J = np.stack([(_residual(rig5.chain, res.q + h * e, T) - _residual(rig5.chain, res.q - h * e, T)) / (2 * hj)
                  for e, hj in zip(np.eye(5), h, strict=True)], axis=-1)
    grad = np.einsum("nij,ni->nj", J, res.residual)
    assert np.all(np.abs(grad) <= 1e-6 * np.linalg.norm(J, axis=1) * np.sqrt(cost)[:, None])
    # and no nearby joint values leave a smaller residual
    for scale in (1e-2, 1e-4):
        for _ in range(10):
            dq = rng.normal(size=q_true.shape) * scale * np.array([1.0, 1.0, 1e-3, 1.0, 1e-3])
            r = _residual(rig5.chain, res.q + dq, T)
            assert np.all(np.einsum("ij,ij->i", r, r) >= cost * (1.0 - 1e-12))
    # the roll the chain cannot make is what remains (to first order)
    assert np.all(np.abs(res.residual[:, 5]) > 0.9 * np.linalg.norm(res.residual, axis=1))


def test_the_studys_targets_are_reached_up_to_a_second_order_roll(study5):
    rig, sc = study5.rig, study5.scenario
    tT = targets(rig, sc, np.random.default_rng(4).normal(size=(2000, 6)))
    res = rig.inverse_kinematics(tT)
    assert res.converged.all()
    assert np.abs(res.residual[:, :3]).max() < 1e-9  # mm
    assert np.abs(res.residual[:, 3:5]).max() < 1e-6  # tilts, rad
    assert np.abs(res.residual[:, 5]).max() < 1e-4  # roll of two composed tilts, rad


def test_singular_jacobians_do_not_raise():
    # two coaxial revolute joints: J_q (6×6) is singular everywhere
    half = math.pi / 2
    chain = Chain(np.array([[0, 0, 0, 0, 0], [0, 100, 0, half, 0], [0, 200, 0, 0, 0], [0, 0, 300, -half, 0],
                            [0, 200, 0, half, 0], [0, 0, 0, 0, 0]], dtype=float),
                  ("revolute", "revolute", "prismatic", "revolute", "revolute", "revolute"))
    q = _configs(50, 5, np.zeros(6), np.array([0.3, 0.3, 30.0, 0.3, 0.3, 0.3]))
    assert np.linalg.matrix_rank(chain.joint_jacobian(q[0])) == 5
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.solve(chain.joint_jacobian(np.zeros(6)), np.ones(6))  # what the undamped Newton step did
    T = chain.forward(q)
    res = newton_ik(chain, T, full_output=True)
    assert res.converged.all()
    assert np.abs(chain.forward(res.q) - T).max() < 1e-9
    # a wrist singularity at the start (PUMA at q = 0: J_q has rank 5 there)
    puma = _puma()
    assert np.linalg.matrix_rank(puma.joint_jacobian(np.zeros(6))) == 5
    qp = _configs(50, 6, np.zeros(6), np.full(6, 0.3))
    res = newton_ik(puma, puma.forward(qp), full_output=True)
    assert res.reached.all() and np.abs(puma.forward(res.q) - puma.forward(qp)).max() < 1e-9
    # least squares of a singular J: the minimum-norm (scaled) solution, no error
    J = puma.joint_jacobian(np.zeros(6))
    x = least_squares_solve(J, J @ np.arange(6.0))
    np.testing.assert_allclose(J @ x, J @ np.arange(6.0), atol=1e-9)
    # a non-finite target: no exception from newton_ik, a one-line error from Rig.inverse
    bad = np.array(T[:3])
    bad[1, 0, 3] = np.nan
    res = newton_ik(chain, bad, full_output=True)
    assert res.converged.tolist() == [True, False, True] and np.isnan(res.q[1]).all()


def test_rig_inverse_reports_a_pose_that_does_not_converge(rig5):
    T = rig5.forward(_configs(4, 7))
    T[2, 0, 0] = np.inf
    with pytest.raises(InverseKinematicsError, match=r"zhou2022-5dof.toml: links: rig 'zhou2022-5dof': .* did not converge for 1 of 4 "):
        rig5.inverse(T)
    assert rig5.inverse_kinematics(T).converged.tolist() == [True, True, False, True]


def test_newton_solves_a_6_link_chain_of_another_topology():
    puma = _puma()
    centre = np.array([0.3, -0.6, 0.4, 0.2, 0.8, -0.3])
    q = _configs(200, 8, centre, np.full(6, 0.3))
    T = puma.forward(q)
    res = newton_ik(puma, T, q0=centre, full_output=True)
    assert res.reached.all() and np.median(res.iterations) <= 6 and res.iterations.max() <= 20
    np.testing.assert_allclose(res.q, q, atol=1e-9)


def test_a_6_link_rig_without_closed_form_docks_like_the_paper_rig(tmp_path, rig, paper_study):
    """The 5-DOF rig with a roll joint added at the end face is kinematically the paper
    rig but fails the closed form's check: Newton (square J_q) must dock as the closed form."""
    text = RIG5.read_text(encoding="utf-8").replace('name = "zhou2022-5dof"', 'name = "roll-at-face"')
    text += ('\n[[links]]\njoint = "gamma"\ntype = "revolute"\ntheta_deg = 0.0\nd_mm = 0.0\na_mm = 0.0\n'
             'alpha_deg = 0.0\nlimits_deg = [-180.0, 180.0]\n\n'
             '[[drives]]\nname = "gamma"\njoint = "gamma"\nprecision_arcsec = 72.0\n')
    path = tmp_path / "roll-at-face.toml"
    path.write_text(text, encoding="utf-8")
    rig6 = load_rig(path).scaled(0.0)
    assert rig6.chain.n_links == 6 and rig6.closed_form is None
    q = _configs(32, 9, Q_NOM, np.r_[SPAN5, 1.0])
    np.testing.assert_allclose(rig6.inverse(rig.forward(q)), q, atol=1e-9)
    modes = [parse_mode(m) for m in ("none", "I", "II-2")]
    sc = dataclasses.replace(paper_study.scenario)  # roll scatter 1°: followed by the roll joint
    kw = dict(samples=600, seed=11, execution=ExecutionOptions(engine="numpy"))
    a = monte_carlo(rig6, sc, modes, paper_study.compensation, paper_study.options, **kw)
    b = monte_carlo(rig.scaled(0.0), sc, modes, paper_study.compensation, paper_study.options, **kw)
    for m in ("none", "I", "II-2"):
        np.testing.assert_allclose(a[m]["max_gap"], b[m]["max_gap"], rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- compensation


def test_method_I_takes_the_least_squares_joint_correction(rig5):
    q0 = _configs(5, 10)
    Jq = rig5.chain.joint_jacobian(q0)
    eps = np.random.default_rng(11).normal(size=(5, 6)) * [0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4]
    want = np.stack([np.linalg.lstsq(J, e, rcond=None)[0] for J, e in zip(Jq, eps, strict=True)])
    np.testing.assert_allclose(_joint_correction(Jq, eps), want, rtol=1e-9, atol=1e-15)
    q = nc_instruction(rig5, rig5.forward(Q5), "I", Compensation())
    assert q.shape == (5,) and np.all(np.isfinite(q))


# --------------------------------------------------------------------------- the study end to end


def test_5dof_study_end_to_end_through_the_cli(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(STUDY5), "-o", str(out), "--samples", "3000", "--no-progress", "-q"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert list(res["modes"]) == ["none", "I", "II-2"] and res["samples"] == 3000
    assert res["provenance"]["engine"] == "numpy"
    none, one = res["modes"]["none"]["max_gap_mm"]["mean"], res["modes"]["I"]["max_gap_mm"]["mean"]
    assert 0.0 < one < none < 0.08
    assert (out / "report.pdf").stat().st_size > 10_000
    # re-rendered from the folder (as HTML: the PDF of this rig is the one above)
    assert main(["report", str(out), "--html", "--no-pdf"]) == 0 and (out / "report.html").stat().st_size > 10_000
    sens = tmp_path / "sens"
    assert main(["sensitivity", str(STUDY5), "-o", str(sens), "--samples", "32", "--no-report", "--no-progress",
                 "-q"]) == 0
    s = json.loads((sens / "sensitivity.json").read_text())
    assert "link5.dbeta" in json.dumps(s) and "gamma" not in {i["alias"] for i in s["inputs"]}


def test_numba_is_refused_in_one_line_and_auto_falls_back(tmp_path, capsys, study5):
    assert resolve_engine(study5.options, "auto", study5.rig) == "numpy"
    code = main(["run", str(STUDY5), "-o", str(tmp_path / "r"), "--samples", "100", "--engine", "numba",
                 "--no-progress", "--no-report"])
    err = capsys.readouterr().err
    assert code == 1
    assert err == ("error: --engine numba: cannot run this study: rig 'zhou2022-5dof' has no closed-form inverse "
                   "kinematics; use numpy or auto\n")


def test_numpy_results_do_not_depend_on_the_chunk_size(study5):
    st = study5
    kw = dict(samples=5000, seed=12)
    a = monte_carlo(st.rig, st.scenario, st.modes, st.compensation, st.options, **kw,
                    execution=ExecutionOptions(engine="auto", chunk_size=4096))
    b = monte_carlo(st.rig, st.scenario, st.modes, st.compensation, st.options, **kw,
                    execution=ExecutionOptions(engine="auto", chunk_size=8192))
    for m in a:
        for key in ("max_gap", "std_gap", "in_limits"):
            np.testing.assert_array_equal(a[m][key], b[m][key])


def test_parameter_names_and_allocation_inputs_resolve_for_5_links(study5):
    rig = study5.rig
    assert parse_parameter("alpha.da", rig) == ("link5.da", "alpha.da", "static", 22)
    assert parse_parameter("alpha", rig)[2] == "motion"
    with pytest.raises(ValueError, match=r"has links 1\.\.5"):
        parse_parameter("link6.da", rig)
    with pytest.raises(ValueError, match="joints: Z, X, beta, Y, alpha"):
        parse_parameter("gamma", rig)
    model, inputs = rig_model(study5)
    names = [i.name for i in inputs]
    assert len([n for n in names if not n.startswith(("drive.", "fixed_part."))]) == 20
    assert [n for n in names if n.startswith("drive.")] == [f"drive.{s}" for s in rig.drives.sources]
    assert not any("gamma" in n for n in names)
    # the linear-pose surrogate matches the docking model for small errors
    sur = linear_pose_surrogate(model, inputs)
    X = np.random.default_rng(13).normal(size=(64, len(inputs))) * np.array([i.tolerance / 3.0 for i in inputs])
    np.testing.assert_allclose(sur(X), model(X), atol=2e-4)
