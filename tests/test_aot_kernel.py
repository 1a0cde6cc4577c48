"""The ahead-of-time docking kernel (tolerance.simulation.kernel.aot) against numba's JIT kernel."""

import json
import os
import shutil
import subprocess
import sys
import types

import numpy as np
import pytest

pytest.importorskip("numba")
pytest.importorskip("llvmlite")
#: Building the ahead-of-time object is some 9 s of LLVM code generation (once per module): the whole
#: module runs in .ci/run's slow step (python -m pytest -m slow), not in the README's test command.
pytestmark = pytest.mark.slow

from tolerance.model.compensation import Compensation, parse_mode  # noqa: E402
from tolerance.model.scenario import ModelOptions  # noqa: E402
from tolerance.simulation.draws import motion_errors, targets  # noqa: E402
from tolerance.simulation.kernel import aot, args, chunks, last_loader, simulate_dockings_numba  # noqa: E402  # noqa: E402
from tolerance.simulation.random import block_normals  # noqa: E402

from .conftest import ROOT, STUDY_FILE  # noqa: E402

MODES = tuple(parse_mode(m) for m in ("none", "I", "II-1", "II-2", "II-3"))
N = 601  # odd, and not a multiple of the chunk below


def _paper_signature() -> list:
    """The kernel's argument signature for the paper rig's arguments (what a run of the study builds)."""
    from tolerance.simulation.kernel.jit import link_constants
    from tolerance.study.study_file import load_study

    st = load_study(STUDY_FILE)
    tT = np.broadcast_to(np.eye(4), (1, 4, 4))
    dq = np.zeros((1, st.rig.chain.n_links))
    a = args.kernel_args(st.rig, st.scenario, st.modes, st.compensation, st.options, tT, dq,
                         link_constants=link_constants)
    return aot.signature(a)


@pytest.fixture(scope="module")
def kernel_cache(tmp_path_factory):
    """A kernel cache of this module's own with the kernel built in it."""
    cache = tmp_path_factory.mktemp("kernels")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TOLERANCE_KERNEL_CACHE", str(cache))
        mp.setenv("TOLERANCE_AOT", "1")
        aot.build(_paper_signature())
        assert aot.load(refresh=True) is not None
    return cache


@pytest.fixture
def aot_on(kernel_cache, monkeypatch):
    monkeypatch.setenv("TOLERANCE_KERNEL_CACHE", str(kernel_cache))
    monkeypatch.setenv("TOLERANCE_AOT", "1")
    monkeypatch.setattr(aot, "_pending", {"sig": "not here"})  # no kernel saved at exit
    return kernel_cache


def _inputs(rig, scenario, n=N, seed=11):
    z = block_normals(seed, 0, n, 6 + len(rig.drives.sources))
    return targets(rig, scenario, z[:, :6]), motion_errors(rig, z[:, 6:])


def _both(monkeypatch, call, threads):
    """(numba JIT result, AOT result) of ``call(parallel)``; the AOT run on ``threads`` threads."""
    monkeypatch.setenv("TOLERANCE_AOT", "0")
    ref = call(False)
    assert last_loader() == "jit"
    monkeypatch.setenv("TOLERANCE_AOT", "1")
    monkeypatch.setattr(chunks, "CHUNK", 97)  # several chunks per thread
    monkeypatch.setattr(chunks, "requested_threads", lambda: threads)
    got = call(True)
    assert last_loader() == "aot"
    return ref, got


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("fm", [True, False])
@pytest.mark.parametrize("gap", ["axial", "distance"])
def test_aot_is_bit_identical_to_numba(rig, scenario, aot_on, monkeypatch, threads, fm, gap):
    monkeypatch.setattr(args, "matmul_uses_fma", lambda: fm)
    tT, dq = _inputs(rig, scenario)
    rng = np.random.default_rng(3)
    s0 = np.asarray(rig.static_errors, float)
    per_rotor = dict(static=s0 * (1 + 0.3 * rng.standard_normal((N, s0.size))),
                     known=s0 * (1 + 0.3 * rng.standard_normal((N, s0.size))))
    comp = Compensation(0.73, 0.60)
    for pose in (False, True):
        for kw in ({}, per_rotor):
            def call(parallel, pose=pose, kw=kw):
                return simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(gap=gap), tT, dq,
                                               pose=pose, parallel=parallel, **kw)

            ref, got = _both(monkeypatch, call, threads)
            assert list(got) == list(ref)
            for mode in ref:
                assert len(got[mode]) == len(ref[mode]) == (4 if pose else 3)
                for x, y in zip(ref[mode], got[mode], strict=True):
                    assert x.dtype == y.dtype and x.shape == y.shape
                    assert x.tobytes() == y.tobytes(), f"{mode} pose={pose} per_rotor={bool(kw)}"


def test_kernel_error_is_the_same_exception_on_both_loaders(rig, scenario, aot_on, monkeypatch):
    """One measuring point: the std's n − 1 is zero inside the kernel."""
    tT, dq = _inputs(rig, scenario, n=10)
    pts1 = scenario.circle.points()[:1]
    sc = types.SimpleNamespace(circle=types.SimpleNamespace(points=lambda: pts1))
    comp = Compensation(0.73, 0.60)
    monkeypatch.setattr(chunks, "CHUNK", 3)
    monkeypatch.setattr(chunks, "requested_threads", lambda: 2)
    # either loader on one thread and on two
    for on, parallel in (("0", False), ("0", True), ("1", False), ("1", True)):
        monkeypatch.setenv("TOLERANCE_AOT", on)
        with pytest.raises(ZeroDivisionError, match="division by zero"):
            simulate_dockings_numba(rig, sc, MODES, comp, ModelOptions(), tT, dq, parallel=parallel)
        assert last_loader() == ("aot" if on == "1" else "jit")


def test_a_stopped_run_docks_no_more_chunks(rig, scenario, aot_on, monkeypatch):
    """A job of a stopped job list (its thread's cancel flag set) raises Cancelled instead of
    returning incomplete outputs: the ahead-of-time kernel between its rotor chunks, either
    loader before its turn at the threaded kernel; without the flag set it docks as before."""
    import threading

    from tolerance.simulation import cancel

    tT, dq = _inputs(rig, scenario, n=40)
    comp = Compensation(0.73, 0.60)
    monkeypatch.setattr(chunks, "requested_threads", lambda: 2)
    flag = threading.Event()
    cancel.use(flag)
    try:
        for on in ("1", "0"):
            monkeypatch.setenv("TOLERANCE_AOT", on)
            flag.clear()
            ref = simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(), tT, dq, parallel=True)
            assert set(ref) == {m.name for m in MODES}
            flag.set()
            with pytest.raises(cancel.Cancelled):
                simulate_dockings_numba(rig, scenario, MODES, comp, ModelOptions(), tT, dq, parallel=True)
        # the kernel itself, past the turn's check: no chunk taken once the flag is set
        monkeypatch.setenv("TOLERANCE_AOT", "1")
        k = aot.load()
        a = args.kernel_args(rig, scenario, MODES, comp, ModelOptions(), tT, dq,
                             link_constants=k.link_constants)
        with pytest.raises(cancel.Cancelled):
            chunks.run_chunks(k.binder(a), a.N, threads=2, chunk=8)
        flag.clear()
        assert chunks.run_chunks(k.binder(a), a.N, threads=2, chunk=8) == args.OK
    finally:
        cancel.use(None)


def test_argument_checks_before_the_call(aot_on):
    k = aot.load()
    sig = [["x", "array", "float64", 2]]
    with pytest.raises(TypeError, match="C-contiguous"):
        aot._c_values(sig, [np.zeros((5, 4))[:, :3]])  # a (n, 3) view of an (n, 4) array
    with pytest.raises(TypeError):
        aot._c_values(sig, [np.zeros((5, 3), dtype=np.float32)])
    assert aot._c_values(sig, [np.zeros((5, 3))])[1:] == [5, 3]
    with pytest.raises(TypeError):
        k.link_constants(np.zeros((6, 5)), np.zeros(6, dtype=np.int32), np.zeros((6, 6)))


def _copy(kernel_cache, tmp_path):
    (d,) = [p for p in kernel_cache.iterdir() if p.name.startswith("docking-")]
    shutil.copytree(d, tmp_path / d.name)
    return tmp_path / d.name


def _falls_back(rig, scenario, cache, monkeypatch):
    """The kernel cache at ``cache`` is refused, and a docking runs on numba's JIT instead."""
    monkeypatch.setenv("TOLERANCE_KERNEL_CACHE", str(cache))
    assert aot.load(refresh=True) is None
    tT, dq = _inputs(rig, scenario, n=5)
    simulate_dockings_numba(rig, scenario, MODES, Compensation(), ModelOptions(), tT, dq)
    assert last_loader() == "jit"


def test_stale_key_is_ignored(rig, scenario, aot_on, tmp_path, monkeypatch):
    d = _copy(aot_on, tmp_path)
    meta = json.loads((d / "meta.json").read_text())
    meta["key"]["source_sha256"] = "0" * 64  # built from other sources
    (d / "meta.json").write_text(json.dumps(meta))
    _falls_back(rig, scenario, tmp_path, monkeypatch)


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_corrupt_object_is_ignored(rig, scenario, aot_on, tmp_path, monkeypatch, damage):
    d = _copy(aot_on, tmp_path)
    obj = (d / "kernel.o").read_bytes()
    if damage == "truncated":
        (d / "kernel.o").write_bytes(obj[: len(obj) // 2])
    else:  # not an object at all, with a hash that matches it
        bad = b"not an object" * 100
        (d / "kernel.o").write_bytes(bad)
        meta = json.loads((d / "meta.json").read_text())
        import hashlib

        meta["object_sha256"] = hashlib.sha256(bad).hexdigest()
        (d / "meta.json").write_text(json.dumps(meta))
    _falls_back(rig, scenario, tmp_path, monkeypatch)


def test_off_switch(aot_on, monkeypatch):
    monkeypatch.setenv("TOLERANCE_AOT", "0")
    assert aot.load() is None


_RUN = """
import sys
from tolerance.cli import main
main(sys.argv[1:])
print("numba imported:", "numba" in sys.modules)
"""


def test_run_with_a_built_kernel_does_not_import_numba(aot_on, tmp_path):
    env = {**os.environ, "TOLERANCE_KERNEL_CACHE": str(aot_on), "PYTHONPATH": str(ROOT)}
    outs = {}
    for on in ("1", "0"):
        out = tmp_path / f"run{on}"
        p = subprocess.run([sys.executable, "-c", _RUN, "run", str(STUDY_FILE), "--no-report", "-q",
                            "--samples", "3000", "-o", str(out)], cwd=tmp_path, capture_output=True, text=True,
                           env={**env, "TOLERANCE_AOT": on}, timeout=300)
        assert p.returncode == 0, p.stderr
        assert p.stderr == ""  # no note, no traceback
        assert f"numba imported: {on == '0'}" in p.stdout
        prov = json.loads((out / "provenance.json").read_text())
        assert prov["engine"] == "numba" and prov["engine_loader"] == ("aot" if on == "1" else "jit")
        res = json.loads((out / "results.json").read_text())
        res.pop("provenance", None)  # times, command, loader
        outs[on] = res
    assert outs["1"] == outs["0"]


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_a_run_on_numbas_jit_saves_the_kernel_once_quietly(tmp_path):
    cache = tmp_path / "kernels"
    env = {**os.environ, "TOLERANCE_KERNEL_CACHE": str(cache), "PYTHONPATH": str(ROOT), "TOLERANCE_AOT": "1"}
    for turn, loader in enumerate(("jit", "aot")):
        out = tmp_path / f"run{turn}"
        p = subprocess.run([sys.executable, "-c", _RUN, "run", str(STUDY_FILE), "--no-report", "-q",
                            "--samples", "50", "-o", str(out)], cwd=tmp_path, capture_output=True, text=True,
                           env=env, timeout=300)
        assert p.returncode == 0, p.stderr
        assert p.stderr == ""  # -q: no note of the saving either
        assert json.loads((out / "provenance.json").read_text())["engine_loader"] == loader
        (folder,) = cache.iterdir()  # saved at the exit of the first run, loaded by the second
        assert sorted(f.name for f in folder.iterdir()) == ["kernel.o", "meta.json"]


def _jit_reference(rig, scenario, monkeypatch):
    monkeypatch.setenv("TOLERANCE_AOT", "0")
    tT, dq = _inputs(rig, scenario, n=41)
    ref = simulate_dockings_numba(rig, scenario, MODES, Compensation(0.73, 0.60), ModelOptions(), tT, dq)
    monkeypatch.setenv("TOLERANCE_AOT", "1")
    return tT, dq, ref


def _same(got, ref):
    assert list(got) == list(ref)
    for mode in ref:
        assert all(x.tobytes() == y.tobytes() for x, y in zip(got[mode], ref[mode], strict=True))


def test_a_numba_without_the_build_s_internals_saves_nothing_and_docks_on_its_jit(rig, scenario, tmp_path,
                                                                                monkeypatch):
    """The build takes the object code that numba's own cache stores (``serialize_using_object_code`` of
    numba's code library, numba's codegen API): a numba without it saves no kernel and fails nothing,
    and the dockings run on numba's JIT with the same numbers."""
    from numba.core import codegen

    tT, dq, ref = _jit_reference(rig, scenario, monkeypatch)
    monkeypatch.setenv("TOLERANCE_KERNEL_CACHE", str(tmp_path))
    monkeypatch.delattr(codegen.CPUCodeLibrary, "serialize_using_object_code")
    assert aot.build_quietly(_paper_signature()) is None
    assert list(tmp_path.iterdir()) == [] and aot.load(refresh=True) is None
    monkeypatch.setattr(aot, "_pending", {"sig": "not here"})
    _same(simulate_dockings_numba(rig, scenario, MODES, Compensation(0.73, 0.60), ModelOptions(), tT, dq), ref)
    assert last_loader() == "jit"


def test_an_llvmlite_without_orcjit_loads_no_kernel_and_docks_on_numbas_jit(rig, scenario, aot_on, monkeypatch):
    """A saved kernel is linked by llvmlite's OrcJIT library builder: without it (another llvmlite) the
    kernel does not load and the dockings run on numba's JIT, with the same numbers."""
    import llvmlite.binding as ll

    tT, dq, ref = _jit_reference(rig, scenario, monkeypatch)
    assert aot.load(refresh=True) is not None
    builder = ll.JITLibraryBuilder
    monkeypatch.delattr(ll, "JITLibraryBuilder")
    assert aot.load(refresh=True) is None
    _same(simulate_dockings_numba(rig, scenario, MODES, Compensation(0.73, 0.60), ModelOptions(), tT, dq), ref)
    assert last_loader() == "jit"
    monkeypatch.setattr(ll, "JITLibraryBuilder", builder, raising=False)
    assert aot.load(refresh=True) is not None
