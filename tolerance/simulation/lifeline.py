"""How the processes of a command end: its workers with it, and on SIGTERM or SIGHUP as on Ctrl-C.

* **Workers end with their parent.** A worker of a ``ProcessPoolExecutor`` (``--workers N``,
  forked or spawned) waits on its call queue for the next job; when its parent is killed
  (``kill -9``, the out-of-memory killer) nothing ever closes that queue, so the worker waits
  for ever, with its memory, the parent's stdout and stderr, and the pipe that keeps the
  ``multiprocessing`` resource tracker alive. :func:`watch_parent`, the pool's initializer,
  starts a daemon thread in each worker that looks at ``os.getppid()`` every
  :data:`POLL_S` seconds and ends the worker (``os._exit``) once the parent is gone (a process
  whose parent died is adopted by init or a subreaper, so its parent id changes). The resource
  tracker then sees its pipe close and exits too. Not ``prctl(PR_SET_PDEATHSIG)``: that is
  Linux's only, and it fires when the *thread* that started the worker ends, which for a pool
  started from a job thread (or re-started by the pool's manager thread) is not the death of
  the process.
* **SIGTERM and SIGHUP end a command as Ctrl-C does.** :func:`signals_as_interrupt` (around a
  command, :func:`tolerance.cli.main`) turns them into :class:`Terminated`, a
  ``KeyboardInterrupt``, so that the same clean-up runs: the jobs are cancelled, the workers and
  a local cluster stopped, the claim and the partial results folder removed
  (:mod:`tolerance.results.output`). A signal that was ignored when the command started
  (``nohup``) stays ignored. A second signal during that clean-up is ignored, so that the
  clean-up finishes (``kill -9`` still ends everything, and the next run into the folder removes
  what a killed run left). :func:`watch_parent` puts both signals back to their default in a
  forked worker, which would otherwise inherit the handler: the pool's own ``terminate()`` of a
  worker must end it, not raise in its job.
* **A step that cannot be broken off** (a local Dask cluster's start) runs within
  :func:`signals_deferred`: a signal that comes meanwhile is delivered as it ends.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from contextlib import contextmanager

__all__ = ["POLL_S", "Terminated", "watch_parent", "signals_as_interrupt", "signals_deferred"]

#: Seconds between a worker's looks at its parent.
POLL_S = 0.25
#: The signals that end a command as Ctrl-C does, with the word its message starts with.
SIGNALS = {getattr(signal, name): word for name, word in (("SIGTERM", "terminated"), ("SIGHUP", "hung up"))
           if hasattr(signal, name)}


class Terminated(KeyboardInterrupt):
    """A command ended by a signal (SIGTERM, SIGHUP): handled wherever Ctrl-C is."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def word(self) -> str:
        """How the command's one line names it: ``terminated``, ``hung up``."""
        return SIGNALS.get(self.signum, "terminated")

    @property
    def exit_status(self) -> int:
        """128 + the signal's number, as a shell reports a process ended by it (143 for SIGTERM)."""
        return 128 + self.signum


def watch_parent(parent: int | None) -> None:
    """Pool initializer: end this worker when the process ``parent`` (the pool's owner; None: the
    parent this worker has now, e.g. a fork server) is no longer its parent. Also puts
    SIGTERM and SIGHUP back to their default (see the module docstring)."""
    for signum in SIGNALS:
        if callable(signal.getsignal(signum)):  # a handler of the parent's; one it ignores (nohup) stays ignored
            signal.signal(signum, signal.SIG_DFL)
    expected = os.getppid() if parent is None else int(parent)
    if os.getppid() != expected:  # the parent died before this worker got here
        os._exit(1)
    threading.Thread(target=_watch, args=(expected,), name="tolerance-parent-watch", daemon=True).start()


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL_S)
    os._exit(1)  # nothing of this worker is needed without its parent: no clean-up, no flush


@contextmanager
def signals_as_interrupt():
    """Within: SIGTERM and SIGHUP raise :class:`Terminated` in the main thread (see the module
    docstring); afterwards the handlers before. Does nothing outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {s: signal.getsignal(s) for s in SIGNALS}
    caught = [s for s, h in before.items() if h is signal.SIG_DFL]  # not one that was ignored (nohup) or taken

    def handler(signum, frame):
        for s in caught:  # once: a second signal must not break off the clean-up of the first
            signal.signal(s, signal.SIG_IGN)
        raise Terminated(signum)

    for s in caught:
        signal.signal(s, handler)
    try:
        yield
    finally:
        for s in caught:
            signal.signal(s, before[s])


@contextmanager
def signals_deferred():
    """Within: Ctrl-C, SIGTERM and SIGHUP are held and delivered again as the block ends, to the
    handlers from before; a second one is delivered at once (the block may hang: the user insists).
    Around a step that an exception in its middle leaves in a state nothing can close: a local
    Dask cluster whose workers are still starting cannot be closed (Dask's ``atexit`` hook then
    prints an AssertionError), so its start is let finish and then closed as usual. Does nothing
    outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, *SIGNALS)}
    taken = [s for s, h in before.items() if h not in (signal.SIG_IGN, None)]  # None: not set from Python

    def restore():
        for s in taken:
            signal.signal(s, before[s])

    def hold(signum, frame):
        held.append(signum)
        if len(held) > 1:
            restore()
            signal.raise_signal(signum)  # runs the handler from before as this one returns

    for s in taken:
        signal.signal(s, hold)
    try:
        yield
    finally:
        restore()
        if len(held) == 1:
            signal.raise_signal(held[0])  # to the handler from before, as if it came now
