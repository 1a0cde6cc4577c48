"""The kernel's entry points on numba's JIT: :func:`run_range` and :func:`link_constants`, compiled
on first use or loaded from numba's on-disk cache.

Both are closures over :func:`.sources.digest` of every file the kernel is compiled from:
numba's cache key includes a closure's cells, so a kernel cached from other sources is never
loaded (numba alone would notice a change of this file only). The helpers they inline are never
cached on their own.

:func:`run_range` releases the GIL (``nogil``): Python threads run rotor chunks side by side
(:mod:`.chunks`). It takes unmanaged views of its arguments (:func:`borrow`), so that the
views the stages take of them cost no atomic reference counting.
"""

from __future__ import annotations

import math

from numba import njit
from numba.core import types as nbt
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from . import sources, stages

__all__ = ["run_range", "link_constants", "borrow", "cache_folder", "mark_compiled"]


def _unmanaged(context, builder, ty, value):
    """``value`` of type ``ty`` with every array in it (itself, or the members of a tuple) as an
    unmanaged view: same data, shape and strides, no meminfo."""
    if isinstance(ty, nbt.Array):
        src = make_array(ty)(context, builder, value=value)
        dst = make_array(ty)(context, builder)
        populate_array(dst, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                       meminfo=None)
        return dst._getvalue()
    if isinstance(ty, nbt.BaseTuple):
        for i, t in enumerate(ty.types):
            value = builder.insert_value(value, _unmanaged(context, builder, t, builder.extract_value(value, i)), i)
    return value


@intrinsic
def borrow(typingctx, x):
    """``x`` (an array, or a tuple holding arrays) with its arrays as unmanaged views, as numba's
    gufunc wrappers build theirs. Every view a kernel takes of a managed array (``A[i]`` …)
    increments and decrements its reference count with an atomic instruction; of an unmanaged
    array it does not. Only for arrays that the caller keeps alive for the whole call."""
    if not isinstance(x, (nbt.Array, nbt.BaseTuple)):
        return None

    def codegen(context, builder, signature, args):
        return _unmanaged(context, builder, signature.args[0], args[0])

    return x(x), codegen


def _entries(key: str):
    """The entry points, keyed on ``key`` (their closure)."""

    def run_range(lo, hi, rotors, shared, work, out):
        """:func:`.stages.run_range` of the rotors ``lo .. hi-1``: its status."""
        key  # noqa: B018 - in the closure, and so in numba's cache key
        return stages.run_range(lo, hi, borrow(rotors), borrow(shared), borrow(work), borrow(out))

    def link_constants(nominal, slots, lc):
        """Per-link constants of the chain into ``lc`` (n, 6): ``cos θ, sin θ`` (of a prismatic
        link's constant θ; zero for a revolute link, whose θ varies), ``cos α, sin α, cos β,
        sin β``; compiled ``math.cos``/``math.sin`` as inside the kernel."""
        key  # noqa: B018 - in the closure, and so in numba's cache key
        for i in range(nominal.shape[0]):
            if slots[i] == 0:
                lc[i, 0] = 0.0
                lc[i, 1] = 0.0
            else:
                lc[i, 0] = math.cos(nominal[i, 0])
                lc[i, 1] = math.sin(nominal[i, 0])
            lc[i, 2] = math.cos(nominal[i, 3])
            lc[i, 3] = math.sin(nominal[i, 3])
            lc[i, 4] = math.cos(nominal[i, 4])
            lc[i, 5] = math.sin(nominal[i, 4])

    return (njit(cache=True, fastmath=False, nogil=True)(run_range),
            njit(cache=True, fastmath=False)(link_constants))


run_range, link_constants = _entries(sources.digest())


def cache_folder() -> str | None:
    """The folder of numba's cache of :func:`run_range` (None without one, e.g. JIT disabled)."""
    stats = getattr(run_range, "stats", None)
    return getattr(stats, "cache_path", None)


def mark_compiled() -> None:
    """Leave :func:`.sources.ready_marker` in numba's cache folder: a docking on these sources ran
    here, so numba has the kernel cached (what :func:`~tolerance.simulation.engines.compile_pending`
    reads). A folder that cannot be written is left alone."""
    from pathlib import Path

    folder = cache_folder()
    if folder and not _marked:
        _marked.append(folder)
        try:
            (Path(folder) / sources.ready_marker()).touch()
        except OSError:
            pass


_marked: list = []  # once per process
