"""Monte Carlo engine: random streams, block-size and worker invariance, Eq. 16-17."""

import numpy as np
import pytest

from tolerance.model.compensation import Compensation, parse_mode
from tolerance.model.scenario import ModelOptions
from tolerance.simulation.draws import motion_errors, targets
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.monte_carlo import monte_carlo
from tolerance.simulation.numpy_engine import simulate_dockings
from tolerance.simulation.random import RNG_BLOCK, block_normals

from .conftest import Q_NOM

MODES = tuple(parse_mode(m) for m in ("none", "I", "II-1", "II-2"))
COMP = Compensation(0.73, 0.60)


def _mc(rig, scenario, samples, **execution):
    execution.setdefault("engine", "numpy")
    return monte_carlo(rig, scenario, MODES, COMP, ModelOptions(), samples=samples, seed=99,
                       execution=ExecutionOptions(**execution))


def _assert_same(a, b, n=None):
    for mode in a:
        for key in ("max_gap", "std_gap", "in_limits"):
            x, y = a[mode][key], b[mode][key]
            if n is not None:
                x, y = x[:n], y[:n]
            np.testing.assert_array_equal(x, y, err_msg=f"{mode}.{key}")


def test_results_do_not_depend_on_chunk_size(rig, scenario):
    n = 2 * RNG_BLOCK + 123
    ref = _mc(rig, scenario, n, chunk_size=10 * RNG_BLOCK)
    for chunk in (1, RNG_BLOCK, 3 * RNG_BLOCK):
        _assert_same(ref, _mc(rig, scenario, n, chunk_size=chunk))


def test_results_do_not_depend_on_workers(rig, scenario):
    n = 3 * RNG_BLOCK
    _assert_same(_mc(rig, scenario, n, chunk_size=RNG_BLOCK), _mc(rig, scenario, n, chunk_size=RNG_BLOCK, workers=2))


def test_smaller_run_is_prefix_of_larger(rig, scenario):
    small = _mc(rig, scenario, 1000)
    big = _mc(rig, scenario, RNG_BLOCK + 500)
    _assert_same(small, big, n=1000)


def test_seed_changes_numbers(rig, scenario):
    a = monte_carlo(rig, scenario, MODES, COMP, ModelOptions(), samples=500, seed=1, execution=ExecutionOptions(engine="numpy"))
    b = monte_carlo(rig, scenario, MODES, COMP, ModelOptions(), samples=500, seed=2, execution=ExecutionOptions(engine="numpy"))
    assert not np.array_equal(a["none"]["max_gap"], b["none"]["max_gap"])


def test_engine_in_a_loop_equals_batch(rig, scenario):
    """Batch equals loop: docking rotors one at a time gives the same numbers."""
    z = block_normals(5, 0, 40, 12)
    tT, dq = targets(rig, scenario, z[:, :6]), motion_errors(rig, z[:, 6:])
    batch = simulate_dockings(rig, scenario, MODES, COMP, ModelOptions(), tT, dq)
    for i in range(40):
        one = simulate_dockings(rig, scenario, MODES, COMP, ModelOptions(), tT[i : i + 1], dq[i : i + 1])
        for mode in batch:
            assert one[mode][0][0] == pytest.approx(batch[mode][0][i], abs=1e-15)
            assert one[mode][1][0] == pytest.approx(batch[mode][1][i], abs=1e-15)


def test_drive_map_eq17(rig):
    """Eq. 17: Δd2 = e_r, Δθ3 = (e_f − e_r)/L, σ_β = √2·p/(3L); others direct."""
    z = np.eye(6)
    dq = motion_errors(rig, z)
    s = 0.010 / 3
    np.testing.assert_allclose(dq[0], [s, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(dq[1], [0, s, -s / 400, 0, 0, 0])
    np.testing.assert_allclose(dq[2], [0, 0, s / 400, 0, 0, 0])
    np.testing.assert_allclose(dq[4], [0, 0, 0, 0, np.radians(0.02) / 3, 0])
    np.testing.assert_allclose(rig.drives.joint_sigma()[2], np.sqrt(2) * 0.010 / (3 * 400))
    assert rig.drives.sources == ("Z", "elevators.rear", "elevators.front", "Y", "alpha", "gamma")


def test_fixed_part_scatter_eq16(rig, scenario):
    """Target poses scatter with the study's σ about T(q_nom), rotations orthonormal."""
    z = np.random.default_rng(0).standard_normal((20_000, 6))
    tT = targets(rig, scenario, z)
    T0 = rig.forward(Q_NOM)
    dp = tT[:, :3, 3] - T0[:3, 3]
    np.testing.assert_allclose(dp.std(axis=0), 1.0, rtol=0.03)
    R = tT[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    # relative rotation Rx(α)Ry(β)Rz(γ): γ_F ≈ atan2(M10, M00), σ 1°
    M = R @ T0[:3, :3].T
    gamma = np.arctan2(M[:, 1, 0], M[:, 0, 0])
    assert np.degrees(gamma).std() == pytest.approx(1.0, rel=0.03)
    assert np.degrees(np.arcsin(M[:, 0, 2])).std() == pytest.approx(0.1, rel=0.03)


def test_standoff_cancels_in_gaps(rig, scenario):
    from dataclasses import replace

    z = block_normals(3, 0, 200, 12)
    dq = motion_errors(rig, z[:, 6:])
    base = simulate_dockings(rig, scenario, MODES, COMP, ModelOptions(), targets(rig, scenario, z[:, :6]), dq)
    off = replace(scenario, standoff=5.0)
    moved = simulate_dockings(rig, off, MODES, COMP, ModelOptions(), targets(rig, off, z[:, :6]), dq)
    for mode in base:
        # the command moves 5 mm along Z; the static-error effect barely depends on it
        np.testing.assert_allclose(moved[mode][0], base[mode][0], atol=1e-5)


def test_exact_chain_agrees_with_first_order(rig, scenario):
    """Spec correction 3: individual gaps within ~6e-5 mm, means within 1e-5 mm."""
    z = block_normals(8, 0, 2000, 12)
    tT, dq = targets(rig, scenario, z[:, :6]), motion_errors(rig, z[:, 6:])
    a = simulate_dockings(rig, scenario, MODES, COMP, ModelOptions(), tT, dq)
    b = simulate_dockings(rig, scenario, MODES, COMP, ModelOptions(pose_error="exact"), tT, dq)
    for mode in a:
        assert np.abs(a[mode][0] - b[mode][0]).max() < 1e-4
        assert abs(a[mode][0].mean() - b[mode][0].mean()) < 1e-5


def test_bad_arguments(rig, scenario):
    with pytest.raises(ValueError, match="samples"):
        _mc(rig, scenario, 0)
    with pytest.raises(ValueError, match="engine"):
        _mc(rig, scenario, 10, engine="gpu")


def test_targets_closed_form_equals_the_matrix_products(rig, scenario):
    """tT = Rx(α)·Ry(β)·Rz(γ)·R_nom and p_nom + σ·(x, y, z), as the stacked products give."""
    from dataclasses import replace

    from tolerance.model.kinematics import rot_x, rot_y, rot_z

    z = block_normals(4, 0, 500, 12)[:, :6]
    for sc in (scenario, replace(scenario, standoff=5.0)):
        T_nom = rig.forward(sc.nominal_q)
        R = rot_x(sc.sigma_tilt * z[:, 3]) @ rot_y(sc.sigma_tilt * z[:, 4]) @ rot_z(sc.sigma_roll * z[:, 5])
        want = np.zeros((len(z), 4, 4))
        want[:, :3, :3] = R @ T_nom[:3, :3]
        want[:, :3, 3] = T_nom[:3, 3] + sc.sigma_position * z[:, :3] - sc.standoff * want[:, :3, 2]
        want[:, 3, 3] = 1.0
        got = targets(rig, sc, z)
        assert got.flags.c_contiguous
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)  # mm; rotations agree to ~1e-16
        np.testing.assert_allclose(got[:, :3, :3], want[:, :3, :3], rtol=0, atol=4e-16)


def test_motion_errors_equal_the_matrix_product(rig):
    z = block_normals(6, 0, 300, 12)[:, 6:]
    np.testing.assert_allclose(motion_errors(rig, z), (z * rig.drives.sigma) @ rig.drives.G.T, rtol=1e-15, atol=1e-20)


def test_a_range_of_blocks_is_that_slice_of_the_whole_run(rig, scenario):
    n = 3 * RNG_BLOCK + 100
    whole = monte_carlo(rig, scenario, MODES, COMP, ModelOptions(), samples=n, seed=7, execution=ExecutionOptions(chunk_size=RNG_BLOCK))
    part = monte_carlo(rig, scenario, MODES, COMP, ModelOptions(), samples=n, seed=7, blocks=(1, 4))
    for m in whole:
        for k in ("max_gap", "std_gap", "in_limits"):
            np.testing.assert_array_equal(part[m][k], whole[m][k][RNG_BLOCK:])
    with pytest.raises(ValueError, match="blocks must be a range"):
        monte_carlo(rig, scenario, MODES, COMP, ModelOptions(), samples=n, seed=7, blocks=(2, 9))
