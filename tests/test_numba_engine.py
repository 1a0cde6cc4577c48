"""The compiled (numba) engine against the NumPy engine it mirrors."""

import numpy as np
import pytest

pytest.importorskip("numba")

from tolerance.model.compensation import Compensation, parse_mode  # noqa: E402
from tolerance.model.scenario import ModelOptions  # noqa: E402
from tolerance.simulation.draws import motion_errors, targets  # noqa: E402
from tolerance.simulation.engines import resolve_engine  # noqa: E402
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.kernel import simulate_dockings_numba  # noqa: E402
from tolerance.simulation.monte_carlo import monte_carlo  # noqa: E402
from tolerance.simulation.numpy_engine import simulate_dockings  # noqa: E402
from tolerance.simulation.random import block_normals  # noqa: E402

MODES = tuple(parse_mode(m) for m in ("none", "I", "II-1", "II-2", "II-3"))


def _inputs(rig, scenario, n=600, seed=7):
    z = block_normals(seed, 0, n, 6 + len(rig.drives.sources))
    return targets(rig, scenario, z[:, :6]), motion_errors(rig, z[:, 6:])


@pytest.mark.parametrize("gap", ["axial", "distance"])
@pytest.mark.parametrize("comp", [Compensation(0.73, 0.60), Compensation(1.0, 1.0)], ids=["calibrated", "principled"])
def test_numba_agrees_with_numpy(rig, scenario, gap, comp):
    tT, dq = _inputs(rig, scenario)
    opts = ModelOptions(gap=gap)
    ref = simulate_dockings(rig, scenario, MODES, comp, opts, tT, dq)
    got = simulate_dockings_numba(rig, scenario, MODES, comp, opts, tT, dq)
    assert set(got) == set(ref)
    for mode in ref:
        np.testing.assert_allclose(got[mode][0], ref[mode][0], rtol=0, atol=1e-12, err_msg=f"{mode} max")
        np.testing.assert_allclose(got[mode][1], ref[mode][1], rtol=0, atol=1e-12, err_msg=f"{mode} std")
        np.testing.assert_array_equal(got[mode][2], ref[mode][2], err_msg=f"{mode} in_limits")


def test_parallel_kernel_is_bit_identical_to_serial(rig, scenario):
    tT, dq = _inputs(rig, scenario, n=1000)
    comp = Compensation(0.73, 0.60)
    a = simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(), tT, dq)
    b = simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(), tT, dq, parallel=True)
    for mode in a:
        for x, y in zip(a[mode], b[mode], strict=True):
            np.testing.assert_array_equal(x, y)


def test_mode_subset_and_order_do_not_change_a_mode(rig, scenario):
    """II-2 alone equals II-2 computed beside the other modes."""
    tT, dq = _inputs(rig, scenario, n=200)
    comp = Compensation(0.73, 0.60)
    full = simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(), tT, dq)
    alone = simulate_dockings_numba(rig, scenario, [parse_mode("II-2")], comp, ModelOptions(), tT, dq)
    np.testing.assert_array_equal(alone["II-2"][0], full["II-2"][0])


def test_exact_chain_is_left_to_numpy(rig, scenario):
    tT, dq = _inputs(rig, scenario, n=5)
    with pytest.raises(NotImplementedError):
        simulate_dockings_numba(rig, scenario, MODES, Compensation(), ModelOptions(pose_error="exact"), tT, dq)
    assert resolve_engine(ModelOptions(pose_error="exact"), "auto") == "numpy"
    assert resolve_engine(ModelOptions(), "auto") == "numba"


def test_monte_carlo_engines_agree(rig, scenario):
    comp = Compensation(0.73, 0.60)
    kw = dict(samples=3000, seed=11)
    a = monte_carlo(rig, scenario, MODES, comp, ModelOptions(), **kw, execution=ExecutionOptions(engine="numpy"))
    b = monte_carlo(rig, scenario, MODES, comp, ModelOptions(), **kw, execution=ExecutionOptions(engine="numba", chunk_size=1000))
    for mode in a:
        np.testing.assert_allclose(b[mode]["max_gap"], a[mode]["max_gap"], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b[mode]["in_limits"], a[mode]["in_limits"])


def test_explicit_numba_on_an_unsupported_model_is_an_error_not_a_silent_fallback(rig, scenario):
    from tolerance.errors import ToleranceError

    with pytest.raises(ToleranceError, match="first_order"):
        monte_carlo(rig, scenario, MODES, Compensation(), ModelOptions(pose_error="exact"),
                    samples=10, seed=1, execution=ExecutionOptions(engine="numba"))
    assert resolve_engine(ModelOptions(), "auto", rig) == "numba"


@pytest.mark.parametrize("threads", [1, 2])
def test_parallel_kernel_is_bit_identical_whatever_the_thread_count(rig, scenario, threads):
    import numba

    tT, dq = _inputs(rig, scenario, n=700)
    comp = Compensation(0.73, 0.60)
    serial = simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(gap="distance"), tT, dq)
    prev = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        par = simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(gap="distance"), tT, dq, parallel=True)
    finally:
        numba.set_num_threads(prev)
    for mode in serial:
        for x, y in zip(serial[mode], par[mode], strict=True):
            np.testing.assert_array_equal(x, y)


def test_monte_carlo_numbers_do_not_depend_on_threads_workers_or_chunks(rig, scenario):
    comp = Compensation(0.73, 0.60)
    kw = dict(samples=2 * 4096 + 77, seed=5)
    ref = monte_carlo(rig, scenario, MODES, comp, ModelOptions(), **kw,
                      execution=ExecutionOptions(engine="numba", threads=1, chunk_size=4096))
    for extra in (dict(threads=2), dict(), dict(threads=2, chunk_size=100_000), dict(workers=2, chunk_size=4096)):
        got = monte_carlo(rig, scenario, MODES, comp, ModelOptions(), **kw,
                          execution=ExecutionOptions(**{"engine": "numba", "chunk_size": 4096, **extra}))
        for mode in ref:
            for key in ("max_gap", "std_gap", "in_limits"):
                np.testing.assert_array_equal(got[mode][key], ref[mode][key], err_msg=f"{extra} {mode}.{key}")


def test_resolve_threads():
    import numba

    from tolerance.simulation.engines import resolve_threads

    assert resolve_threads("numpy") == 1
    assert resolve_threads("numba", workers=2) == 1  # worker processes: single-threaded kernel
    assert resolve_threads("numba") == numba.get_num_threads()
    assert resolve_threads("numba", threads=1) == 1
    assert resolve_threads("numba", threads=10_000) == numba.config.NUMBA_NUM_THREADS
    with pytest.raises(ValueError, match="threads"):
        resolve_threads("numba", threads=0)


def test_run_study_records_threads_and_versions_are_cached(paper_study):
    from tolerance.analysis.accuracy import run_study
    from tolerance.analysis.provenance import package_versions

    res = run_study(paper_study, samples=300, seed=3, execution=ExecutionOptions(engine="numba", threads=1))
    assert res.provenance["engine"] == "numba" and res.provenance["threads"] == 1
    assert run_study(paper_study, samples=300, seed=3, execution=ExecutionOptions(engine="numpy")).provenance["threads"] == 1
    v = package_versions()
    v["numpy"] = "changed"
    assert package_versions()["numpy"] == np.__version__  # a copy each call


def test_compile_note_needs_the_marker_of_a_docking_on_these_sources(tmp_path, monkeypatch):
    """The 'compiling once' note is due unless numba's cache folder of the kernel holds the marker that a
    docking on the current sources leaves (a marker of other sources does not count); a folder numba
    does not use (NUMBA_CACHE_DIR) or no JIT at all: no note. Judged without numba's own file names."""
    from tolerance.simulation.engines import compile_pending
    from tolerance.simulation.kernel import jit, sources

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)
    assert compile_pending(tmp_path)  # nothing there
    (tmp_path / sources.ready_marker("0" * 64)).touch()  # other sources
    (tmp_path / "jit.run_range-60.py311.nbi").touch()  # numba's files are not read
    assert compile_pending(tmp_path)
    (tmp_path / sources.ready_marker()).touch()
    assert not compile_pending(tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not compile_pending(tmp_path / "empty")  # a cache elsewhere: nothing to judge from
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    # a docking on numba's JIT leaves the marker where numba caches the kernel
    monkeypatch.setattr(jit, "cache_folder", lambda: str(tmp_path / "numba"))
    monkeypatch.setattr(jit, "_marked", [])
    (tmp_path / "numba").mkdir()
    assert compile_pending(tmp_path / "numba")
    jit.mark_compiled()
    assert not compile_pending(tmp_path / "numba")


@pytest.mark.parametrize("gap", ["axial", "distance"])
@pytest.mark.parametrize("per_rotor", [False, True], ids=["rig-static", "per-rotor-static-known"])
def test_pose_output_agrees_with_numpy(rig, scenario, gap, per_rotor):
    """``pose=True``: the fourth element [E[2,3], E[2,1], −E[2,0]] agrees with the NumPy engine's as the gaps
    do (≤ 1e-12 mm, rad), serial and parallel alike; the first three elements keep every bit."""
    n = 400
    tT, dq = _inputs(rig, scenario, n=n, seed=3)
    comp = Compensation(0.73, 0.60)
    opts = ModelOptions(gap=gap)
    kw = {}
    if per_rotor:  # as a sensitivity design docks its rows: per-row static errors, known to the compensator
        rng = np.random.default_rng(2)
        static = rig.static_errors * (1 + 0.5 * rng.standard_normal((n, 30)))
        kw = dict(static=static, known=static + 1e-4 * rng.standard_normal((n, 30)) * (static != 0))
    ref = simulate_dockings(rig, scenario, MODES, comp, opts, tT, dq, pose=True, **kw)
    plain = simulate_dockings_numba(rig, scenario, MODES, comp, opts, tT, dq, **kw)
    for parallel in (False, True):
        got = simulate_dockings_numba(rig, scenario, MODES, comp, opts, tT, dq, pose=True, parallel=parallel, **kw)
        for mode in ref:
            assert len(got[mode]) == 4 and got[mode][3].shape == (n, 3)
            np.testing.assert_allclose(got[mode][3], ref[mode][3], rtol=0, atol=1e-12, err_msg=f"{mode} pose")
            for x, y in zip(got[mode][:3], plain[mode], strict=True):
                np.testing.assert_array_equal(x, y)
    assert all(len(v) == 3 for v in plain.values())
    assert np.ptp(ref["none"][3][:, 0]) > 1e-3  # dz varies over the rotors: the comparison compares something
