"""OpenBLAS's thread count, read and set at run time, so that a job computes as its caller would.

SciPy's SLSQP (the optimiser of a tolerance allocation) calls BLAS, and OpenBLAS on one
thread gives it other last bits than OpenBLAS on several (measured with SciPy 1.17's
OpenBLAS 0.3.30: 2, 3, 4 or 8 threads agree bit for bit, 1 thread does not; the optimum
then agrees to about 1e-7 relative, after one iteration more or fewer). A process's count
is OpenBLAS's default (the cores) or ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS``, and
Dask's nannies start their workers with ``OPENBLAS_NUM_THREADS=1``
(``distributed.nanny.pre-spawn-environ``). A job that optimises therefore runs inside
:func:`blas_threads_set` with the count of the process that made it (:func:`blas_threads`),
and gives that process's numbers on any worker.

The libraries are the OpenBLAS builds loaded in this process (NumPy's and SciPy's wheels
each bundle one; a system or conda ``libopenblas`` too), found in ``/proc/self/maps``:
Linux only. Elsewhere, or with another BLAS (MKL, Accelerate), both functions do nothing
(:func:`blas_threads` returns None).
"""

from __future__ import annotations

import ctypes
import os
import threading
from contextlib import contextmanager

__all__ = ["blas_threads", "blas_threads_set"]

_LOCK = threading.Lock()
_STATE: dict = {"blocks": 0, "restore": []}  # blocks running now; (library, count before) to put back

#: (get, set) function names of the OpenBLAS builds: plain, 64-bit-integer and SciPy's prefixed ones.
_SYMBOLS = (
    ("openblas_get_num_threads", "openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
)


def _libraries() -> list[tuple]:
    """``(get, set)`` functions of every OpenBLAS loaded in this process (Linux), in load order."""
    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            paths = [line.split(None, 5)[5].strip() for line in f if len(line.split(None, 5)) == 6]
    except OSError:
        return []
    out, seen = [], set()
    for path in paths:
        if path in seen or "openblas" not in os.path.basename(path).lower() or not os.path.isfile(path):
            continue
        seen.add(path)
        try:
            lib = ctypes.CDLL(path)  # loaded already: the same library, not a second copy
        except OSError:
            continue
        for get, put in _SYMBOLS:
            if hasattr(lib, get) and hasattr(lib, put):
                fg, fs = getattr(lib, get), getattr(lib, put)
                fg.restype, fg.argtypes = ctypes.c_int, []
                fs.restype, fs.argtypes = None, [ctypes.c_int]
                out.append((fg, fs))
                break
    return out


def blas_threads() -> int | None:
    """OpenBLAS's thread count in this process (the largest of its loaded builds), None if none is found."""
    counts = [int(get()) for get, _ in _libraries()]
    return max(counts) if counts else None


@contextmanager
def blas_threads_set(n: int | None):
    """Every loaded OpenBLAS on ``n`` threads inside the block (as before once no block is left);
    None: unchanged.

    Only the builds loaded when the first block starts are set: import what loads them first.
    The count is the process's, so blocks in several threads (a Dask worker with ``--nthreads``
    above 1) share it: it is set when the first starts and put back when the last ends. Blocks
    that ask for different counts at once get the first one's."""
    if n is None:
        yield
        return
    with _LOCK:
        if _STATE["blocks"] == 0:
            libs = _libraries()
            before = [int(get()) for get, _ in libs]
            for (_, put), was in zip(libs, before, strict=True):
                if was != n:
                    put(int(n))
            _STATE["restore"] = list(zip(libs, before, strict=True))
        _STATE["blocks"] += 1
    try:
        yield
    finally:
        with _LOCK:
            _STATE["blocks"] -= 1
            if _STATE["blocks"] == 0:
                for (get, put), was in _STATE["restore"]:
                    if int(get()) != was:
                        put(was)
                _STATE["restore"] = []
