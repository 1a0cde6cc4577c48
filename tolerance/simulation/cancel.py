"""Stopping the jobs of a run that its caller has given up on (Ctrl-C, an error, an early close).

A job that runs on a thread of :func:`~tolerance.simulation.backends.LocalBackend.map_ordered`'s
overlap carries the stop flag of its job list, :func:`current`; the compiled kernel looks at it
between rotor chunks and before it takes its turn (:mod:`.kernel.chunks`, :mod:`.kernel.engine`), so that
an interrupted run stops within one chunk of 2,048 rotors instead of finishing the chunks in
flight. A job in the calling thread has no flag: an interrupt reaches it directly.
"""

from __future__ import annotations

import threading

__all__ = ["Cancelled", "current", "use", "check"]

_local = threading.local()


class Cancelled(Exception):
    """Raised by a job whose job list was stopped; its result is never used."""


def use(flag: threading.Event | None) -> None:
    """Make ``flag`` the stop flag of the calling thread's jobs (a thread pool's initializer)."""
    _local.flag = flag


def current() -> threading.Event | None:
    """The calling thread's stop flag, or None."""
    return getattr(_local, "flag", None)


def check(flag: threading.Event | None = None) -> None:
    """Raise :class:`Cancelled` if ``flag`` (default: the calling thread's) is set."""
    flag = current() if flag is None else flag
    if flag is not None and flag.is_set():
        raise Cancelled("the run's jobs were stopped")
