"""The lane kernel (tolerance.simulation.kernel.stages) against the scalar oracle (tests/scalar_oracle.py),
byte for byte, and the lane operations (kernel.lanes) against their scalar twins."""

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from numba import njit  # noqa: E402

from tolerance.model.compensation import Compensation, parse_mode  # noqa: E402
from tolerance.model.scenario import ModelOptions  # noqa: E402
from tolerance.simulation.draws import motion_errors, targets  # noqa: E402
from tolerance.simulation.kernel import args as kargs  # noqa: E402
from tolerance.simulation.kernel import jit  # noqa: E402
from tolerance.simulation.kernel.chunks import run_chunks  # noqa: E402
from tolerance.simulation.kernel.jit import link_constants  # noqa: E402
from tolerance.simulation.kernel.lanes import (  # noqa: E402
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
from tolerance.simulation.random import block_normals  # noqa: E402

from .scalar_oracle import run_oracle  # noqa: E402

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


def _lanes(a, chunk=None) -> None:
    """The lane kernel on every rotor of ``a``: one call, or chunks of ``chunk`` rotors on two threads."""
    def bind():
        work = a.work()
        return lambda lo, hi: jit.run_range(lo, hi, a.rotors, a.shared, work, a.outputs)

    kargs.raise_for_status(run_chunks(bind, a.N, threads=2 if chunk else 1, chunk=chunk))


def _both(rig, scenario, modes, opts, tT, dq, *, fm, pose, chunk=None, **kw):
    """Outputs of the scalar oracle and of the lane kernel (one call, or chunks of ``chunk`` rotors on
    two threads: ranges that start and end off the lanes' groups of four); joint limits through the
    middle of the joint values."""
    limits = _narrow_limits(rig, tT)
    outs = []
    for lanes in (False, True):
        a = kargs.kernel_args(rig, scenario, modes, Compensation(0.73, 0.60), opts, tT, dq, pose=pose,
                              link_constants=link_constants, **kw)
        a.shared = a.shared._replace(fm=fm, limits=limits)
        for k in ("out_max", "out_std", "out_pose"):
            getattr(a.outputs, k).fill(np.nan)
        if lanes:
            _lanes(a, chunk)
        else:
            run_oracle(a)
        outs.append(a.outputs._asdict())
    return outs


def _assert_same_bytes(ref, got, what=""):
    for k in OUT:
        assert ref[k].dtype == got[k].dtype and ref[k].shape == got[k].shape
        assert ref[k].tobytes() == got[k].tobytes(), f"{what} {k}"


#: The scalar oracle takes ~20 s to compile on a fresh clone: the comparisons with it run in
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
    from tolerance.simulation.kernel.lanes import WIDTH

    assert kargs.LANES == WIDTH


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


def _run(kernel, a, work=None):
    if kernel == "oracle":
        run_oracle(a)
    else:
        kargs.raise_for_status(jit.run_range(0, a.N, a.rotors, a.shared, work or a.work(), a.outputs))


@pytest.mark.parametrize("kernel", ["lanes", pytest.param("oracle", marks=SCALAR)])
def test_the_kernel_refuses_what_it_cannot_dock_as_the_scalar_oracle_would(rig, scenario, kernel):
    """A method II mode of zero iterations built directly (parse_mode refuses "II-0"); work arrays
    without room for four rotors; fewer than two measuring points (the σ divides by n − 1); a
    singular method I system (a zero pivot)."""
    from tolerance.model.compensation import Mode

    tT, dq = _inputs(rig, scenario, 9)
    with pytest.raises(ValueError, match="K ≥ 1"):
        kargs.kernel_args(rig, scenario, [Mode("II-0", "II", 0)], Compensation(), ModelOptions(), tT, dq,
                          link_constants=link_constants)
    a = kargs.kernel_args(rig, scenario, MODES, Compensation(), ModelOptions(), tT, dq,
                          link_constants=link_constants)
    if kernel == "lanes":
        with pytest.raises(ValueError, match="four rotors"):
            _run(kernel, a, a.work()._replace(g=np.empty(scenario.circle.points().shape[0])))  # one rotor's size
    singular = kargs.kernel_args(rig, scenario, MODES, Compensation(), ModelOptions(), tT, dq,
                                 link_constants=link_constants)
    singular.shared.mcols[0, 2] = 0.0  # joint 3 moves nothing: J has a zero column, a zero pivot
    a.shared = a.shared._replace(pts=np.ascontiguousarray(a.shared.pts[:1]))
    for args in (a, singular):
        with pytest.raises(ZeroDivisionError, match="division by zero"):
            _run(kernel, args)


def test_every_source_of_the_kernel_keys_its_numba_cache(tmp_path):
    """Numba keys a function's cache on its own file and its closure: the entry points carry the digest of
    every file the kernel is compiled from, which changes with any of them; the helpers they inline are
    never cached on their own (a stale helper could not be linked in)."""
    import inspect

    from tolerance.simulation.kernel import lanes, primitives, sources, stages

    if jit.cache_folder() is None:
        pytest.skip("numba JIT disabled")
    for entry in (jit.run_range, jit.link_constants):
        assert [c.cell_contents for c in entry.py_func.__closure__] == [sources.digest()]
        assert entry.stats.cache_path is not None
    helpers = [f for m in (lanes, primitives, stages) for _, f in inspect.getmembers(m)
               if hasattr(f, "stats") and getattr(f, "__module__", "") == m.__name__]
    assert len(helpers) > 20 and all(f.stats.cache_path is None for f in helpers)
    for name in sources.COMPILED:
        (tmp_path / name).write_text(f"# {name}\n")
    before = sources.digest(here=tmp_path)
    for name in sources.COMPILED:
        (tmp_path / name).write_text(f"# {name} changed\n")
        after = sources.digest(here=tmp_path)
        assert after != before, name
        before = after


def test_importing_the_kernel_deletes_nothing(tmp_path):
    """No cache file is removed at import, whatever its name (the former way to drop a stale kernel)."""
    import subprocess
    import sys

    from .conftest import ROOT

    files = [tmp_path / "stages.run_range-316.py311.nbi", tmp_path / "jit.run_range-1.py311.1.nbc",
             tmp_path / "tolerance-kernel-sources.sha256"]
    for f in files:
        f.write_text("x")
    subprocess.run([sys.executable, "-c", "import tolerance.simulation.kernel.jit"], check=True, cwd=ROOT,
                   env={**__import__("os").environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)})
    assert all(f.read_text() == "x" for f in files)
