"""Rotor chunks of one compiled docking over Python threads, and the thread count they run on.

Both loaders of the kernel (numba's JIT, :mod:`.jit`; the ahead-of-time object, :mod:`.aot`)
release the GIL for the whole call, so one driver serves both: :func:`run_chunks` runs all rotors
in one call on one thread, or hands out chunks of :data:`CHUNK` rotors on demand to ``threads``
Python threads, each with its own work arrays. Each rotor is independent, so the results are
bit-identical whatever the threads and the chunks.
"""

from __future__ import annotations

import itertools
import os
import sys
import threading

from .. import cancel

__all__ = ["CHUNK", "PARALLEL", "run_chunks", "default_threads", "current_threads", "requested_threads",
           "set_requested_threads"]

#: Rotors per chunk that a thread takes at a time.
CHUNK = 2048
#: One threaded docking at a time in this process: a run that overlaps the chunks of a Monte Carlo
#: (``map_ordered(..., overlap=2)``) has one chunk's kernel on every thread asked for while the next
#: chunk draws its random numbers and the last is summarised. Single-threaded dockings do not take it.
PARALLEL = threading.Lock()

_local = threading.local()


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
    """The thread count that :func:`~tolerance.simulation.engines.numba_threads` set for the calling
    thread (None: not set)."""
    return getattr(_local, "threads", None)


def set_requested_threads(n: int | None) -> None:
    _local.threads = n


def run_chunks(bind, N: int, threads: int = 1, chunk: int | None = None) -> int:
    """Dock the rotors ``0 .. N-1``; ``bind()`` gives one thread's ``call(lo, hi) -> status`` with work
    arrays of its own. Returns the first failed status (0: none failed).

    One thread (or one chunk): one call of all rotors in the calling thread. Otherwise ``threads``
    threads take chunks of ``chunk`` rotors until none is left, a call fails, the run this docking
    belongs to is stopped (:mod:`..cancel`: raised as :class:`~..cancel.Cancelled` once the running
    chunks are done) or the caller is interrupted (the running chunks finish first, since their
    arrays must outlive them). ``chunk`` is :data:`CHUNK` by default."""
    chunk = CHUNK if chunk is None else int(chunk)
    nchunks = -(-N // chunk)
    w = max(1, min(int(threads), nchunks))
    flag = cancel.current()
    if w == 1:
        status = bind()(0, N)
        cancel.check(flag)
        return status
    calls = [bind() for _ in range(w)]
    status, errors = [0] * w, [None] * w
    counter = itertools.count()  # next() is atomic under the GIL: chunks on demand
    stop = []

    def go(t):
        try:
            while status[t] == 0 and not stop and not (flag is not None and flag.is_set()):
                i = next(counter)
                if i >= nchunks:
                    return
                status[t] = calls[t](i * chunk, min(N, (i + 1) * chunk))
        except BaseException as e:  # noqa: BLE001 - raised in the caller's thread
            errors[t] = e
            stop.append(True)

    ts = [threading.Thread(target=go, args=(t,), daemon=True) for t in range(w)]
    for t in ts:
        t.start()
    try:
        for t in ts:
            t.join()
    except BaseException:  # e.g. Ctrl-C: no new chunks, and the arrays outlive the running ones
        stop.append(True)
        for t in ts:
            t.join()
        raise
    for e in errors:
        if e is not None:
            raise e
    cancel.check(flag)  # stopped between chunks: the outputs are incomplete, not a result
    return next((s for s in status if s), 0)
