"""The lane kernel (tolerance.simulation.numba_lanes) against the scalar kernel, byte for byte,
and the lane operations (tolerance.simulation.lanes) against their scalar twins."""

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from numba import njit  # noqa: E402

from tolerance.model.compensation import Compensation, parse_mode  # noqa: E402
from tolerance.model.scenario import ModelOptions  # noqa: E402
from tolerance.simulation import compiled, numba_engine  # noqa: E402
from tolerance.simulation.draws import motion_errors, targets  # noqa: E402
from tolerance.simulation.lanes import (  # noqa: E402
    any_zero,
    fma,
    lane,
    like,
    pack,
    splat,
    where_eq,
    where_gt,
    where_lt,
    where_ne,
)
from tolerance.simulation.numba_kernels import link_constants  # noqa: E402
from tolerance.simulation.random import block_normals  # noqa: E402

MODES = tuple(parse_mode(m) for m in ("none", "I", "II-1", "II-2", "II-3"))
OUT = ("out_max", "out_std", "out_ok", "out_pose")


def _inputs(rig, scenario, n, seed=7):
    z = block_normals(seed, 0, n, 6 + len(rig.drives.sources))
    return targets(rig, scenario, z[:, :6]), motion_errors(rig, z[:, 6:])


def _narrow_limits(rig, tT):
    """Joint limits that cut through the middle of the commands' joint values (about three
    quarters of the rotors outside): the joint-limit test then gives both answers within a group of four."""
    from tolerance.model import ik_zhou2022

    with np.errstate(invalid="ignore"):  # a test's NaN target
        q = ik_zhou2022.solve(rig.chain, tT)
    mid = np.nanmedian(q, axis=0)
    limits = np.tile([-np.inf, np.inf], (6, 1))
    limits[0, 1], limits[3, 0] = mid[0], mid[3]  # q0 ≤ its median, q3 ≥ its median
    return limits


def _both(rig, scenario, modes, opts, tT, dq, *, fm, pose, chunk=None, **kw):
    """Outputs of the scalar reference and of the lane kernel (serial, or numba's parallel kernel in
    chunks of ``chunk`` rotors: ranges that start and end off the lanes' groups of four); joint
    limits through the middle of the joint values."""
    limits = _narrow_limits(rig, tT)
    outs = []
    for fn in (numba_engine.run_reference, numba_engine.run_parallel if chunk else numba_engine.run_serial):
        a = compiled.kernel_args(rig, scenario, modes, Compensation(0.73, 0.60), opts, tT, dq, pose=pose,
                                 link_constants=link_constants, **kw)
        a.inputs["fm"] = fm
        a.inputs["limits"] = limits
        for k in ("out_max", "out_std", "out_pose"):
            a.outputs[k].fill(np.nan)
        w = -(-a.N // chunk) if chunk and fn is not numba_engine.run_reference else 1
        fn(*a.named(a.work(w)).values(), chunk or a.N)
        outs.append(a.outputs)
    return outs


def _assert_same_bytes(ref, got, what=""):
    for k in OUT:
        assert ref[k].dtype == got[k].dtype and ref[k].shape == got[k].shape
        assert ref[k].tobytes() == got[k].tobytes(), f"{what} {k}"


#: The scalar reference kernel takes ~20 s to compile on a fresh clone: the comparisons with it run in
#: the slow step of .ci/run (python -m pytest -m slow); the lane kernel meets the NumPy engine in the suite.
SCALAR = pytest.mark.slow


@SCALAR
@pytest.mark.parametrize("gap", ["axial", "distance"])
@pytest.mark.parametrize("fm", [True, False], ids=["fma", "no-fma"])
@pytest.mark.parametrize("pose", [False, True], ids=["", "pose"])
def test_lane_kernel_is_the_scalar_kernel_byte_for_byte(rig, scenario, gap, fm, pose):
    """Every output of every mode, N = 603 (the last group of four padded), both gap kinds, both
    multiply-add settings, with and without the pose."""
    tT, dq = _inputs(rig, scenario, 603)
    ref, got = _both(rig, scenario, MODES, ModelOptions(gap=gap), tT, dq, fm=fm, pose=pose)
    _assert_same_bytes(ref, got, f"{gap} fm={fm} pose={pose}")
    assert np.isfinite(got["out_max"]).all() and got["out_ok"].any() and not got["out_ok"].all()


@SCALAR
def test_ranges_off_the_groups_of_four_and_per_rotor_errors(rig, scenario):
    """Chunks of 37 rotors (every range starts and ends inside a group), per-rotor static and known
    errors, and rotors whose known errors are zero beside rotors whose are not: ε_s = 0 takes
    H(e)'s small-angle branch, so the lanes of a group take different branches."""
    n = 401
    tT, dq = _inputs(rig, scenario, n, seed=3)
    rng = np.random.default_rng(2)
    static = rig.static_errors * (1 + 0.5 * rng.standard_normal((n, 30)))
    known = static + 1e-4 * rng.standard_normal((n, 30)) * (static != 0)
    known[::3] = 0.0
    for modes in (MODES, (parse_mode("II-2"),), (parse_mode("none"),), (parse_mode("I"), parse_mode("none"))):
        ref, got = _both(rig, scenario, modes, ModelOptions(), tT, dq, fm=True, pose=True, chunk=37,
                         static=static, known=known)
        _assert_same_bytes(ref, got, [m.name for m in modes])


@SCALAR
def test_a_bad_rotor_stays_in_its_lane(rig, scenario):
    """A rotor with a NaN target: its outputs are the scalar kernel's (NaN gaps, out of limits), and
    its neighbours in the same group of four keep every bit."""
    tT, dq = _inputs(rig, scenario, 12)
    tT[5, 0, 3] = np.nan
    tT[6, 1, 1] = np.inf
    ref, got = _both(rig, scenario, MODES, ModelOptions(), tT, dq, fm=True, pose=False)
    for k in ("out_max", "out_std", "out_ok"):
        np.testing.assert_array_equal(got[k], ref[k])
        good = np.r_[0:5, 7:12]
        assert ref[k][:, good].tobytes() == got[k][:, good].tobytes()
    assert np.isnan(got["out_max"][:, 5]).all() and not got["out_ok"][:, 5].any()


# --------------------------------------------------------------------------- lane operations

SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, np.nextafter(1.0, 2.0), np.nextafter(-1.0, -2.0), 1e-300, -5e-324,
                    1e-9, 0.7, -2.5, 3.0e8, np.inf, -np.inf, np.nan, 1e-16, np.nextafter(1e-16, 0.0), 0.5])


@njit(cache=False)
def _lane_ops(a, b, c, out):
    """Each lane operation on the 4-wide slices of a, b, c (into out[k, i])."""
    for i in range(0, a.shape[0], 4):
        x, y, z = pack(a[i], a[i + 1], a[i + 2], a[i + 3]), pack(b[i], b[i + 1], b[i + 2], b[i + 3]), \
            pack(c[i], c[i + 1], c[i + 2], c[i + 3])
        res = (x + y, x - y, x * y, x / y, -x, fma(x, y, z), fma(x, 2.5, z), abs(x), math.sqrt(x),
               math.cos(x), math.sin(x), math.asin(x), math.atan2(x, y),
               where_gt(x, 1.0, 1.0, where_lt(x, -1.0, -1.0, x)), where_gt(y, x, y, x),
               where_lt(x, 1e-16, y, z), 1.0 - x / 6.0, x * 3, where_gt(x, y, z, y), where_eq(x, y, z, y),
               where_ne(x, 0.0, y, z), splat(1.0 if any_zero(x) else 0.0), like(a[i], x) + like(3, x))
        for k in range(len(res)):
            for j in range(4):
                out[k, i + j] = lane(res[k], j)


@njit(cache=False)
def any_zero4(a, i):
    """Some value of ``a``'s group of four holding ``a[i]`` is ±0."""
    g = i - i % 4
    return a[g] == 0.0 or a[g + 1] == 0.0 or a[g + 2] == 0.0 or a[g + 3] == 0.0


@njit(cache=False)
def _scalar_ops(a, b, c, out):
    """The scalar code that each lane operation stands for."""
    for i in range(a.shape[0]):
        x, y, z = a[i], b[i], c[i]
        s = x
        if s > 1.0:
            s = 1.0
        elif s < -1.0:
            s = -1.0
        m = x
        if y > m:
            m = y
        res = (x + y, x - y, x * y, x / y if y != 0.0 else (np.nan if x != x or x == 0.0 else np.copysign(np.inf, x) * np.copysign(1.0, y)),
               -x, fma(x, y, z), fma(x, 2.5, z), abs(x), math.sqrt(x) if x >= 0.0 or x != x else np.nan,
               math.cos(x) if abs(x) < np.inf else np.nan, math.sin(x) if abs(x) < np.inf else np.nan,
               math.asin(x) if abs(x) <= 1.0 or x != x else np.nan, math.atan2(x, y), s, m,
               y if x < 1e-16 else z, 1.0 - x / 6.0, x * 3, z if x > y else y, z if x == y else y,
               y if x != 0.0 else z, 1.0 if any_zero4(a, i) else 0.0, like(a[i - i % 4], x) + like(3, x))
        for k in range(len(res)):
            out[k, i] = res[k]


def test_lane_width_is_the_one_the_work_arrays_are_sized_for():
    from tolerance.simulation.lanes import WIDTH

    assert compiled._LANES == WIDTH


def test_lane_operations_are_their_scalar_operations_bit_for_bit():
    """±0, ±1 and their neighbours, subnormals, ±inf and NaN, in every pairing the three operands
    take; NaN compared as NaN (which NaN, its sign and payload, is not promised), every other value
    as bytes."""
    n = SPECIAL.size
    a = np.repeat(SPECIAL, n * n)
    b = np.tile(np.repeat(SPECIAL, n), n)
    c = np.tile(SPECIAL, n * n)
    pad = (-a.size) % 4
    a, b, c = (np.r_[v, np.zeros(pad)] for v in (a, b, c))
    got, ref = np.empty((23, a.size)), np.empty((23, a.size))
    with np.errstate(all="ignore"):
        _lane_ops(a, b, c, got)
        _scalar_ops(a, b, c, ref)
    nan = np.isnan(ref)
    np.testing.assert_array_equal(np.isnan(got), nan)
    assert got[~nan].tobytes() == ref[~nan].tobytes()
    assert np.signbit(got[4][a == 0.0]).tolist() == (~np.signbit(a[a == 0.0])).tolist()  # -(±0) = ∓0


@pytest.mark.parametrize("kernel", ["run_serial", pytest.param("run_reference", marks=SCALAR)])
def test_the_kernel_refuses_what_it_cannot_dock_as_the_scalar_kernel_would(rig, scenario, kernel):
    """A method II mode of zero iterations built directly (parse_mode refuses "II-0"); work arrays
    without room for four rotors; fewer than two measuring points (the σ divides by n − 1); a
    singular method I system (a zero pivot)."""
    from tolerance.model.compensation import Mode

    tT, dq = _inputs(rig, scenario, 9)
    with pytest.raises(ValueError, match="K ≥ 1"):
        compiled.kernel_args(rig, scenario, [Mode("II-0", "II", 0)], Compensation(), ModelOptions(), tT, dq,
                             link_constants=link_constants)
    a = compiled.kernel_args(rig, scenario, MODES, Compensation(), ModelOptions(), tT, dq,
                             link_constants=link_constants)
    work = a.work(1)
    work["g"] = np.empty((1, scenario.circle.points().shape[0]))  # the scalar kernel's size
    with pytest.raises(ValueError, match="four rotors"):
        numba_engine.run_serial(*a.named(work).values(), a.N)
    singular = compiled.kernel_args(rig, scenario, MODES, Compensation(), ModelOptions(), tT, dq,
                                    link_constants=link_constants)
    singular.inputs["mcols"][0, 2] = 0.0  # joint 3 moves nothing: J has a zero column, a zero pivot
    a.inputs["pts"] = np.ascontiguousarray(a.inputs["pts"][:1])
    for args in (a, singular):
        with pytest.raises(ZeroDivisionError, match="division by zero"):
            getattr(numba_engine, kernel)(*args.named(args.work(1)).values(), args.N)


def test_numba_cache_of_the_kernel_is_dropped_when_any_of_its_sources_changes(tmp_path):
    """Numba keys a function's cache on its own file; the kernel inlines four files' code, so
    a changed helper file alone must drop the kernels' cache files (and only theirs)."""
    from tolerance.simulation import kernel_cache

    src, cache = tmp_path / "pkg", tmp_path / "pkg" / "__pycache__"
    src.mkdir()
    for name in kernel_cache.SOURCES:
        (src / name).write_text(f"# {name}\n")
    assert not kernel_cache.drop_stale(cache, src)  # no cache yet: the stamp is written
    assert (cache / kernel_cache.STAMP).read_text().strip() == kernel_cache.sources_digest(src)
    kernel = [cache / "numba_engine.run_serial-241.py311.nbi", cache / "numba_engine.run_serial-241.py311.1.nbc",
              cache / "numba_lanes.run_range-316.py311.nbi", cache / "lanes.x-1.py311.nbi"]
    other = [cache / "allocation.f-3.py311.nbi", cache / "numba_engine.cpython-311.pyc"]
    for f in kernel + other:
        f.write_bytes(b"x")
    assert not kernel_cache.drop_stale(cache, src)  # the same sources: the cache stays
    assert all(f.exists() for f in kernel + other)
    (src / "numba_lanes.py").write_text("# changed\n")
    assert kernel_cache.drop_stale(cache, src)
    assert not any(f.exists() for f in kernel) and all(f.exists() for f in other)
    assert not kernel_cache.drop_stale(cache, src)  # stamped again


def test_the_package_kernel_cache_carries_the_stamp_of_its_sources():
    """Importing the kernel's helpers leaves numba's cache folder of the kernel stamped with the
    current sources (so that a stale kernel is never loaded)."""
    from tolerance.simulation import kernel_cache, numba_kernels

    folder = getattr(getattr(numba_kernels.link_constants, "_cache", None), "_cache_path", None)
    if folder is None:
        pytest.skip("numba JIT disabled")
    from pathlib import Path

    assert (Path(folder) / kernel_cache.STAMP).read_text().strip() == kernel_cache.sources_digest()
