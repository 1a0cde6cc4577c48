"""The compiled docking engine's front, free of numba: the kernel's arguments and the choice of loader.

:func:`simulate_dockings_numba` sets up the
arguments of the rotor-range kernel ``numba_lanes.run_range`` (the lane kernel) once (:func:`kernel_args`)
and hands them to one of two loaders of the same kernel:

* ``"aot"``: the kernel compiled ahead of time into an object file
  (:mod:`.aot_kernel`), loaded without importing numba and run on Python threads
  (ctypes releases the GIL);
* ``"jit"``: numba's own dispatchers (``run_serial`` / ``run_parallel``, from numba's
  cache or compiled on first use). After a run on this loader the ahead-of-time object
  is built once, at the exit of the process (:func:`.aot_kernel.build_at_exit`).

Both run the same machine code on the same arguments: the results are bit-identical.
``TOLERANCE_AOT=0`` turns the ahead-of-time loader off (numba's JIT path only).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..model.compensation import Compensation, Mode, link_differentials, parse_mode
from ..model.ik_zhou2022 import R_HOME, ZHOU2022, closed_form_constants
from ..model.rig import Rig
from . import cancel
from .fma_probe import matmul_uses_fma

__all__ = ["simulate_dockings_numba", "kernel_args", "KernelArgs", "matmul_uses_fma", "default_threads",
           "current_threads", "requested_threads", "last_loader"]

_MODE_NONE, _MODE_I, _MODE_II = 0, 1, 2
_GAP_KINDS = {"axial": 0, "distance": 1}
#: Rotors per work chunk of numba's parallel kernel (results never depend on it).
_PAR_CHUNK = 256
#: Rotors per chunk that a thread of the ahead-of-time loader takes at a time.
_AOT_CHUNK = 2048
#: Rotors per lane vector of the lane kernel (``lanes.WIDTH``; its work arrays hold this many rotors').
_LANES = 4

# --------------------------------------------------------------------------- threads

_local = threading.local()
# one threaded (``parallel=True``) docking at a time in this process: a run that overlaps the
# chunks of a Monte Carlo (``map_ordered(..., overlap=2)``) has one chunk's kernel on every
# thread asked for while the next chunk draws its random numbers and the last is summarised;
# numba's workqueue threading layer also aborts on concurrent parallel launches. Single-threaded
# dockings (a Dask worker's threads) do not take it.
_PARALLEL = threading.Lock()


def default_threads() -> int:
    """``numba.get_num_threads()`` of a process that has not changed it, without importing
    numba: ``NUMBA_NUM_THREADS`` if set, else the CPUs this process may run on."""
    env = os.environ.get("NUMBA_NUM_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def current_threads() -> int:
    """The threads a ``parallel=True`` docking of the calling thread runs on: :func:`requested_threads`,
    else ``numba.get_num_threads()`` if numba is imported, else :func:`default_threads`."""
    n = requested_threads()
    if n is not None:
        return int(n)
    get = getattr(sys.modules.get("numba"), "get_num_threads", None)  # None while another thread imports it
    return int(get()) if get is not None else default_threads()


def requested_threads() -> int | None:
    """The thread count that :func:`~.engines.numba_threads` set for the calling thread (None: not set)."""
    return getattr(_local, "threads", None)


def set_requested_threads(n: int | None) -> None:
    _local.threads = n


def last_loader() -> str | None:
    """``"aot"`` or ``"jit"``: which loader ran the last compiled docking of this process (None: none yet)."""
    return _last["loader"]


_last = {"loader": None}


# --------------------------------------------------------------------------- arguments


def _per_rotor(e_links, N: int) -> np.ndarray:
    """Link differentials as ``(1, n, 6)`` (shared by every rotor) or ``(N, n, 6)``."""
    e = np.asarray(e_links, dtype=np.float64)
    if e.ndim == 2:
        e = e[None]
    if e.shape[0] not in (1, N):
        raise ValueError(f"per-rotor static/known errors need {N} rows; got {e.shape[0]}")
    return np.ascontiguousarray(e)


@dataclass
class KernelArgs:
    """Everything ``run_range(lo, hi, c, ...)`` takes after ``(lo, hi, c)``, by name, in its order:
    ``inputs``, then the work arrays of :meth:`work` (one set per concurrently running loop,
    leading dimension ``w``), then ``outputs``."""

    modes: list
    N: int
    inputs: dict
    work_shapes: dict
    outputs: dict

    def work(self, w: int) -> dict:
        """``w`` sets of work arrays (uninitialised)."""
        return {k: np.empty((w, *s)) for k, s in self.work_shapes.items()}

    def named(self, work: dict) -> dict:
        return {**self.inputs, **work, **self.outputs}

    def result(self, pose: bool) -> dict:
        out_max, out_std, out_ok, out_pose = (self.outputs[k] for k in ("out_max", "out_std", "out_ok", "out_pose"))
        if pose:
            return {m.name: (out_max[i], out_std[i], out_ok[i], out_pose[i]) for i, m in enumerate(self.modes)}
        return {m.name: (out_max[i], out_std[i], out_ok[i]) for i, m in enumerate(self.modes)}


def kernel_args(rig: Rig, scenario, modes, comp: Compensation, options, tT, dq, *, static=None, known=None,
                pose: bool = False, link_constants=None) -> KernelArgs:
    """The arguments of the rotor-range kernel for these inputs (checked as
    :func:`simulate_dockings_numba` documents). ``link_constants(nominal, slots, lc)`` fills
    the per-link constants (the compiled kernel's, so that they are its bits)."""
    if options.pose_error != "first_order":
        raise NotImplementedError(
            f"the numba engine implements pose_error='first_order' only; got {options.pose_error!r}"
        )
    if options.gap not in _GAP_KINDS:
        raise ValueError(f"gap kind must be one of {tuple(_GAP_KINDS)}; got {options.gap!r}")
    chain = rig.chain
    n = chain.n_links
    if rig.closed_form != ZHOU2022:
        raise NotImplementedError(
            "the numba engine needs the Zhou 2022 closed-form inverse kinematics (rig.closed_form)"
        )
    if n != 6:  # implied by the closed form; the kernel's chain is unrolled over 6 links
        raise NotImplementedError(f"the numba engine needs a 6-link chain; got {n} links")
    modes = [parse_mode(m) if isinstance(m, str) else m for m in modes]
    for m in modes:  # parse_mode's rule, for a Mode built directly: the kernel has no II-0 stage
        if m.method == "II" and m.iterations < 1:
            raise ValueError(f"method II needs K ≥ 1 iterations; got {m.iterations} ({m.name!r})")
    # C-contiguous and writable: a read-only array is another type to numba, another ~20 s compile
    tT = np.require(tT, dtype=np.float64, requirements=("C", "W"))
    dq = np.require(dq, dtype=np.float64, requirements=("C", "W"))
    if tT.ndim != 3 or tT.shape[1:] != (4, 4):
        raise ValueError(f"tT must have shape (N, 4, 4); got {tT.shape}")
    N = tT.shape[0]
    if dq.shape != (N, n):
        raise ValueError(f"dq must have shape ({N}, {n}); got {dq.shape}")

    nominal = np.ascontiguousarray(chain.nominal, dtype=np.float64)
    slots = np.ascontiguousarray(chain.joint_slots, dtype=np.int64)
    lc = np.empty((n, 6))
    link_constants(nominal, slots, lc)
    mcols = np.ascontiguousarray(chain.D[np.arange(n), :, chain.joint_slots])[None]  # (1, n, 6)
    e_known = _per_rotor(link_differentials(rig, comp.known_static(rig) if known is None else known), N)
    e_static = _per_rotor(link_differentials(rig, rig.static_errors if static is None else static), N)
    k = closed_form_constants(chain)
    ikc = np.array([k[key] for key in ("a1", "a2", "a3", "a4", "d5", "d6", "o1", "o2", "o4")],
                   dtype=np.float64)
    Rh = np.ascontiguousarray(R_HOME, dtype=np.float64)
    limits = np.ascontiguousarray(rig.limits, dtype=np.float64)
    pts = np.ascontiguousarray(scenario.circle.points(), dtype=np.float64)

    n_modes = len(modes)
    mode_kind = np.array(
        [{"none": _MODE_NONE, "I": _MODE_I, "II": _MODE_II}[m.method] for m in modes],
        dtype=np.int64,
    )
    mode_iter = np.array([m.iterations if m.method == "II" else 0 for m in modes], dtype=np.int64)
    k_max = int(max((m.iterations for m in modes if m.method == "II"), default=0))
    need_eps0 = any(m.method != "none" for m in modes)
    inputs = dict(tT=tT, dq=dq, nominal=nominal, slots=slots, lc=lc, mcols=mcols, e_known=e_known,
                  e_static=e_static, ikc=ikc, Rh=Rh, limits=limits, pts=pts, gap_kind=_GAP_KINDS[options.gap],
                  mode_kind=mode_kind, mode_iter=mode_iter, kappa=float(comp.kappa), lam=float(comp.lam),
                  k_max=k_max, need_eps0=bool(need_eps0), fm=bool(matmul_uses_fma()))
    # the augmented system of method I, its solution, the gaps
    # (the lane kernel keeps its system and solution in x: 6 rows of n + 1, then n, per lane)
    work_shapes = dict(Ab=(6, n + 1), x=(_LANES * (6 * (n + 1) + n),), g=(_LANES * pts.shape[0],))
    outputs = dict(out_max=np.empty((n_modes, N)), out_std=np.empty((n_modes, N)),
                   out_ok=np.empty((n_modes, N), dtype=np.bool_), want_pose=bool(pose),
                   out_pose=np.empty((n_modes, N if pose else 0, 3)))  # never touched without ``pose``
    return KernelArgs(modes, N, inputs, work_shapes, outputs)


# --------------------------------------------------------------------------- loaders


def _run_jit(a: KernelArgs, parallel: bool) -> None:
    from . import aot_kernel
    from .numba_engine import run_parallel, run_serial

    N = a.N
    chunk = _PAR_CHUNK if parallel else N
    w = -(-N // chunk)  # one set of work arrays per chunk
    args = (*a.named(a.work(w)).values(), chunk)
    n = requested_threads() if parallel else None
    try:
        if n is not None:
            import numba

            prev = numba.get_num_threads()
            numba.set_num_threads(n)
            try:
                run_parallel(*args)
            finally:
                numba.set_num_threads(prev)
        else:
            (run_parallel if parallel else run_serial)(*args)
    except SystemError:
        if not parallel:
            raise
        # numba's parallel kernel reports an exception raised inside it (a ZeroDivisionError, say)
        # as a SystemError; the serial kernel, on the same rotors, raises it as it is, as the
        # ahead-of-time kernel does on any number of threads
        run_serial(*a.named(a.work(1)).values(), N)
        raise
    aot_kernel.build_at_exit(a)


def simulate_dockings_numba(
    rig: Rig,
    scenario,
    modes: Sequence[Mode | str],
    comp: Compensation,
    options,
    tT,
    dq,
    *,
    static=None,
    known=None,
    pose: bool = False,
    parallel: bool = False,
):
    """Compiled twin of :func:`tolerance.simulation.numpy_engine.simulate_dockings`.

    Same arguments and return value: ``{mode name: (max (N,), std (N,), in_limits
    (N,) bool)}``; ``static`` (true static errors) and ``known`` (what the compensator
    knows) are ``(5n,)`` or per rotor ``(N, 5n)``, by default the rig's. ``pose=True``
    adds, as the NumPy engine does, a fourth element ``(N, 3)`` per mode:
    ``[E[2,3], E[2,1], −E[2,0]]`` of ``E = tT⁻¹·T_actual`` (dz in mm, the tilts about x
    and y in rad); it does not change the other three. ``parallel=True`` spreads rotors
    over threads (as many as ``numba.get_num_threads()`` of the calling thread, or
    :func:`~.engines.numba_threads`'s count); the results are bit-identical to the serial loop.

    The kernel is the ahead-of-time object of :mod:`.aot_kernel` when one for these
    sources and this machine is in the kernel cache (no numba import), else numba's
    (:func:`last_loader` says which ran).

    Raises
    ------
    NotImplementedError
        ``options.pose_error`` is not ``"first_order"``, or the rig has no closed-form
        inverse kinematics (use the NumPy engine then).
    """
    from . import aot_kernel

    kernel = aot_kernel.load()
    lc_fn = kernel.link_constants if kernel is not None else None
    if lc_fn is None:
        from .numba_kernels import link_constants as lc_fn
    a = kernel_args(rig, scenario, modes, comp, options, tT, dq, static=static, known=known, pose=pose,
                    link_constants=lc_fn)
    if a.modes and a.N:
        with _PARALLEL if parallel else contextlib.nullcontext():
            cancel.check()  # a run stopped while this job waited for its turn
            if kernel is not None and kernel.accepts(a):
                _last["loader"] = "aot"
                kernel.run(a, threads=current_threads() if parallel else 1, chunk=_AOT_CHUNK)
            else:
                _last["loader"] = "jit"
                _run_jit(a, parallel)
    return a.result(pose)
