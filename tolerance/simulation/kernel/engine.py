"""The compiled docking engine: :func:`simulate_dockings_numba`, the NumPy engine's twin for the
first-order model, and the choice of the kernel's loader (numba-free).

The kernel's arguments (:func:`~.args.kernel_args`) go to one of two loaders of the same
kernel, run over rotor chunks by the same driver (:func:`~.chunks.run_chunks`):

* ``"aot"``: the kernel compiled ahead of time into an object file (:mod:`.aot`), loaded
  without importing numba;
* ``"jit"``: numba's dispatcher (:mod:`.jit`: numba's cache, or compiled on first use). After a
  run on it the ahead-of-time object is built once, at the exit of the process.

Both run the same machine code on the same arguments: the results are bit-identical.
``TOLERANCE_AOT=0`` turns the ahead-of-time loader off.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

from ...model.compensation import Compensation, Mode
from ...model.rig import Rig
from .. import cancel
from .args import KernelArgs, kernel_args, raise_for_status
from .chunks import PARALLEL, current_threads, run_chunks

__all__ = ["simulate_dockings_numba", "last_loader"]

_last = {"loader": None}
_compiled: list = []  # numba's dispatcher has compiled (or loaded) the kernel in this process


def last_loader() -> str | None:
    """``"aot"`` or ``"jit"``: which loader ran the last compiled docking of this process (None: none yet)."""
    return _last["loader"]


def _jit_binder(a: KernelArgs):
    """``bind()`` for :func:`~.chunks.run_chunks` on numba's dispatcher, compiled (or loaded) in the
    calling thread by the first docking of the process, not in the threads."""
    from .jit import run_range

    if not _compiled:
        raise_for_status(run_range(0, 0, a.rotors, a.shared, a.work(), a.outputs))
        _compiled.append(True)

    def bind():
        work = a.work()
        return lambda lo, hi: run_range(lo, hi, a.rotors, a.shared, work, a.outputs)

    return bind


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
    and y in rad); it does not change the other three. ``parallel=True`` spreads rotor
    chunks over threads (as many as ``numba.get_num_threads()`` of the calling thread, or
    :func:`~tolerance.simulation.engines.numba_threads`'s count); the results are
    bit-identical to one thread's.

    The kernel is the ahead-of-time object of :mod:`.aot` when one for these sources and this
    machine is in the kernel cache (no numba import), else numba's (:func:`last_loader` says
    which ran). It agrees with the NumPy engine within 1e-12 mm: it follows NumPy's order of
    operations, its fused multiply-adds in small matrix products included (:mod:`.fma_probe`);
    LAPACK's LU for method I and NumPy's SIMD ``arcsin`` move the gaps by ≲1e-13 mm.

    Raises
    ------
    NotImplementedError
        ``options.pose_error`` is not ``"first_order"``, or the rig has no closed-form
        inverse kinematics (use the NumPy engine then).
    """
    from . import aot

    kernel = aot.load()
    lc_fn = kernel.link_constants if kernel is not None else None
    if lc_fn is None:
        from .jit import link_constants as lc_fn
    a = kernel_args(rig, scenario, modes, comp, options, tT, dq, static=static, known=known, pose=pose,
                    link_constants=lc_fn)
    if a.modes and a.N:
        with PARALLEL if parallel else contextlib.nullcontext():
            cancel.check()  # a run stopped while this job waited for its turn
            threads = current_threads() if parallel else 1
            if kernel is not None and kernel.accepts(a):
                _last["loader"] = "aot"
                raise_for_status(run_chunks(kernel.binder(a), a.N, threads))
            else:
                _last["loader"] = "jit"
                raise_for_status(run_chunks(_jit_binder(a), a.N, threads))
                from .jit import mark_compiled

                mark_compiled()
                aot.build_at_exit(a)
    return a.result(pose)
