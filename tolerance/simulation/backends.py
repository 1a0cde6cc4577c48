"""Where the jobs of a run execute: this process, worker processes, or a Dask cluster (docs/cluster.md).

One small interface, :class:`Backend`: ``map_ordered(fn, jobs)`` calls ``fn(*job)`` for
every job and yields the results **in job order**, whatever order they finish in, so
that a caller that reduces them (stores per-rotor arrays, adds per-block statistics)
does so in block order and gets the same numbers on every backend. A backend is a
context manager: leaving it cancels what is still running and closes what it opened.

* :class:`LocalBackend` — ``workers = 1``: in this process; ``workers > 1``: a
  ``ProcessPoolExecutor``, of the default start method or of ``mp_context`` (``"spawn"`` for a caller that has run
  numba's threaded kernel before: a fork after GNU OpenMP has started its threads is not
  safe). Opened as a context manager (``with``, as :func:`open_backend`'s callers do), it
  keeps its pool from the first job list that needs one to :meth:`~Backend.close`, so
  that the later job lists of a run do not start processes again. Its workers end when
  this process dies, ``kill -9`` included (:func:`.lifeline.watch_parent`).
* :class:`DaskBackend` — the jobs as ``dask.distributed`` tasks. An argument that is the
  same object in every job (the run's :class:`~tolerance.simulation.monte_carlo.BlockTask`)
  is sent once, as the result of one task that every job depends on, not pickled into every
  task. Any other argument travels in its task (a job's rows of a sensitivity design, ~16 MB
  for 64k rows of 30 inputs). Either way the scheduler keeps the argument with a task, so
  that what a lost worker held is made again elsewhere (scattered data would be lost with
  the last worker that held it). Results are fetched in
  job order (a finished task's result waits on its worker until it is its turn), so the
  client holds one result at a time. A task of a lost worker is run again elsewhere by
  the scheduler; a job is a pure function of its arguments (random blocks regenerated
  from the seed), so the rerun returns the same numbers.

``--cluster`` values are parsed in one place, :func:`parse_cluster`; :func:`open_backend`
starts or reaches the cluster before any work, with a short connect timeout, and reports
a bad value or an unreachable cluster as one :class:`~tolerance.errors.ClusterError` line.
Nothing here imports dask until a Dask backend is asked for.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..errors import ClusterArgumentError, ClusterError
from ..limits import WORKERS
from . import cancel, lifeline
from .engines import resolve_threads

__all__ = ["Backend", "LocalBackend", "DaskBackend", "ClusterSpec", "parse_cluster", "open_backend",
           "chunks_here", "dask_setup", "restore_environ", "CONNECT_TIMEOUT", "DASK_MIN_CHUNK", "CLUSTER_FORMS", "MAX_LOCAL_WORKERS",
           "overlap", "OVERLAP", "same_object"]

#: Seconds to reach a scheduler (and for it to have a worker) before giving up with one line.
CONNECT_TIMEOUT = 5.0
#: Fewest rotors per task on Dask by default (16 random blocks): scheduler overhead stays at a few percent.
DASK_MIN_CHUNK = 16 * 4096
#: The forms a ``--cluster`` value may take, as the error messages name them.
CLUSTER_FORMS = "local, local:N, tcp://HOST:PORT, tls://HOST:PORT or the path of a scheduler file (JSON)"
#: Most workers of ``local:N``: worker processes of this machine (:data:`tolerance.limits.WORKERS`).
MAX_LOCAL_WORKERS = WORKERS.hi


class Backend:
    """Runs ``fn(*job)`` for each job; :meth:`map_ordered` yields the results in job order."""

    def describe(self) -> dict:  # pragma: no cover - overridden
        """What provenance records as ``backend``: ``{"kind": "local" | "dask", "workers": …, …}``."""
        raise NotImplementedError

    @property
    def workers(self) -> int:  # pragma: no cover - overridden
        """Processes (or Dask workers) that run jobs at once."""
        raise NotImplementedError

    def map_ordered(self, fn: Callable, jobs: Iterable[tuple], *, overlap: int = 1) -> Iterator:  # pragma: no cover
        """``fn(*job)`` of every job (``fn`` a picklable top-level function), yielded in job order;
        closing the generator early cancels the jobs not yet yielded. ``overlap``: in one process
        (a :class:`LocalBackend` of one worker), up to that many jobs at once on threads, for jobs
        that release the GIL for most of their work (the compiled kernel, NumPy); other backends
        run their jobs in parallel anyway and ignore it."""
        raise NotImplementedError

    def kernel_threads(self, engine: str, threads: int | None = None) -> int:  # pragma: no cover - overridden
        """Compiled-kernel threads each job runs (:func:`~tolerance.simulation.engines.resolve_threads`)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release what this backend opened (nothing for a backend handed in by the caller)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class LocalBackend(Backend):
    """This process (``workers = 1``, or a single job) or a pool of ``workers`` processes.

    ``mp_context`` — a start method (``"fork"``, ``"spawn"``, ``"forkserver"``) or a
    ``multiprocessing`` context for the pool; None: the platform's default. Inside ``with``
    the pool is kept between :meth:`map_ordered` calls until :meth:`close`; outside, each
    call starts and ends its own.
    """

    def __init__(self, workers: int = 1, *, mp_context=None):
        if int(workers) < 1:
            raise ValueError(f"workers must be ≥ 1; got {workers}")
        self._workers = int(workers)
        self._context = mp_context
        self._keep = False  # inside `with`: the pool outlives a map_ordered call
        self._pool = None

    def __enter__(self):
        self._keep = True
        return self

    def close(self) -> None:
        self._keep = False
        pool, self._pool = self._pool, None
        if pool is not None:  # what is still queued is dropped, not run to the end
            pool.shutdown(wait=True, cancel_futures=True)

    def _new_pool(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        ctx = self._context
        ctx = multiprocessing.get_context(ctx) if ctx is None or isinstance(ctx, str) else ctx
        # a fork server, not this process, is the parent of its workers (and ends when this process does)
        parent = None if ctx.get_start_method() == "forkserver" else os.getpid()
        return ProcessPoolExecutor(max_workers=self._workers, mp_context=ctx, initializer=lifeline.watch_parent,
                                   initargs=(parent,))

    @property
    def workers(self) -> int:
        return self._workers

    def describe(self) -> dict:
        return {"kind": "local", "workers": self._workers}

    def kernel_threads(self, engine: str, threads: int | None = None) -> int:
        return resolve_threads(engine, self._workers, threads)

    def map_ordered(self, fn, jobs, *, overlap: int = 1):
        jobs = list(jobs)
        if self._workers == 1 and overlap > 1 and len(jobs) > 1:
            yield from _overlapped(fn, jobs, int(overlap))
            return
        if self._workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield fn(*job)
            return
        if self._keep:
            if self._pool is None:
                self._pool = self._new_pool()
            # closing this early cancels the jobs not yet started (Executor.map does); the pool stays
            yield from self._pool.map(fn, *zip(*jobs, strict=True))
            return
        pool = self._new_pool()
        finished = False
        try:
            yield from pool.map(fn, *zip(*jobs, strict=True))
            finished = True
        finally:  # on an interruption the queued jobs are dropped, not run to the end
            pool.shutdown(wait=True, cancel_futures=not finished)


#: jobs that one process runs at once when each job's kernel is threaded (:func:`overlap`)
OVERLAP = 2


def overlap(kernel_threads: int) -> int:
    """The ``overlap`` of :meth:`Backend.map_ordered` for jobs whose compiled kernel runs on
    ``kernel_threads`` threads: :data:`OVERLAP` if more than one, so that while one job docks on
    them the next draws or builds its inputs and the last is summarised (threaded kernels take
    turns, :mod:`.compiled`); else 1 (``--threads 1`` stays on one core). Never changes the
    numbers: a job is a function of its arguments, and the results are taken in job order."""
    return OVERLAP if int(kernel_threads) > 1 else 1


def _overlapped(fn, jobs: list[tuple], depth: int):
    """``fn(*job)`` of every job on ``depth`` threads of this process, at most ``depth`` jobs
    started and not yet yielded (so memory holds ``depth`` jobs' results at most), yielded in
    job order. On an early close, an exception or Ctrl-C the jobs not started are dropped, the
    running ones are told to stop (:mod:`.cancel`: the compiled kernel stops within one chunk of
    rotors) and end before this returns: nothing runs on after it.

    The first job runs alone, in the calling thread: it makes the imports and loads that a job
    makes on first use (numba, the compiled kernel), which threads must not race on (a thread
    that looks up a module another thread is still importing finds it half initialised). Each
    job runs in a copy of the caller's context (NumPy's ``errstate`` is a context variable)."""
    import contextvars
    import threading
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    yield fn(*jobs[0])
    stop = threading.Event()
    pool = ThreadPoolExecutor(max_workers=depth, thread_name_prefix="tolerance-job", initializer=cancel.use,
                              initargs=(stop,))
    running: deque = deque()
    finished = False
    try:
        for job in jobs[1:]:
            running.append(pool.submit(contextvars.copy_context().run, fn, *job))
            if len(running) >= depth:
                yield running.popleft().result()
        while running:
            yield running.popleft().result()
        finished = True
    finally:
        if not finished:
            stop.set()
        for f in running:
            f.cancel()
        pool.shutdown(wait=True)


@dataclass(frozen=True)
class ClusterSpec:
    """A parsed ``--cluster`` value: ``kind`` is ``"local"`` (``n_workers``, None = the cores),
    ``"address"`` (``address``) or ``"scheduler_file"`` (``path``)."""

    text: str
    kind: str
    n_workers: int | None = None
    address: str | None = None
    path: str | None = None


def parse_cluster(value) -> ClusterSpec:
    """A ``--cluster`` value (``local``, ``local:N``, ``tcp://HOST:PORT``, ``tls://HOST:PORT`` or the
    path of a scheduler file) as a :class:`ClusterSpec`; anything else is a :class:`ClusterError`."""
    if isinstance(value, ClusterSpec):
        return value
    text = str(value).strip()

    def bad(reason: str) -> ClusterArgumentError:
        return ClusterArgumentError("cluster", text[:60] + ("…" if len(text) > 60 else ""), reason)

    if text == "local":
        return ClusterSpec(text, "local")
    if text.startswith("local:"):
        n = text[len("local:"):].replace("_", "")
        if not n.isdigit() or not 1 <= int(n) <= MAX_LOCAL_WORKERS:
            raise bad(f"local:N needs N a whole number 1 … {MAX_LOCAL_WORKERS}")
        return ClusterSpec(text, "local", n_workers=int(n))
    if "://" in text:
        from urllib.parse import urlsplit

        scheme = text.split("://", 1)[0].lower()
        if scheme not in ("tcp", "tls"):
            raise bad(f"the scheduler address must be tcp://HOST:PORT or tls://HOST:PORT (got the scheme {scheme!r})")
        try:
            parts = urlsplit(text)
            port = parts.port
        except ValueError:
            port, parts = None, None
        if parts is None or not parts.hostname or port is None or parts.path not in ("", "/") or parts.query:
            raise bad(f"the scheduler address must be {scheme}://HOST:PORT, e.g. {scheme}://127.0.0.1:8786")
        return ClusterSpec(text, "address", address=text.rstrip("/"))
    path = Path(text).expanduser()
    if text and path.is_file():
        return ClusterSpec(text, "scheduler_file", path=str(path))
    why = "no such scheduler file" if text and (text.endswith(".json") or os.sep in text) else "not a cluster"
    raise bad(f"{why}; use {CLUSTER_FORMS}")


class DaskBackend(Backend):
    """The jobs as tasks of a ``dask.distributed`` client (see the module docstring).

    ``owns`` says whether :meth:`close` closes the client (and ``cluster``, a cluster this
    backend started); a client handed in by the caller stays open.
    """

    def __init__(self, client, *, owns: bool = False, cluster=None, spec: str | None = None,
                 environ: dict | None = None):
        self.client = client
        self._environ = environ  # the environment before a cluster this backend started
        self._owns = owns
        self._cluster = cluster
        self._spec = spec
        self._live: set = set()  # futures of jobs not yet yielded, cancelled on close
        self._sent: dict = {}  # SHA-256 of a pickled object → the future of the task that holds it: sent once

    @property
    def workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def describe(self) -> dict:
        info = self.client.scheduler_info().get("workers", {})
        out = {"kind": "dask", "workers": len(info), "threads": sum(int(w.get("nthreads", 0)) for w in info.values()),
               "scheduler": self.client.scheduler.address}
        if self._spec is not None:
            out["cluster"] = self._spec
        return out

    def kernel_threads(self, engine: str, threads: int | None = None) -> int:
        """1: every Dask worker thread runs one task on the single-threaded kernel (more threads per
        worker are ``dask worker --nthreads``); numba's parallel kernel is not started from them."""
        if threads is not None and int(threads) != 1:
            raise ClusterArgumentError("threads", threads, "applies to one process; on a Dask cluster every task "
                                       "runs one thread (give the workers more with `dask worker --nthreads`)")
        return 1

    def _shared(self, jobs: list[tuple]) -> list[tuple]:
        """``jobs`` with every argument that is the same (non-scalar) object in all of them
        replaced by the future of one task that holds it."""
        if len(jobs) < 2:
            return jobs
        first = jobs[0]
        same = [i for i, a in enumerate(first)
                if not isinstance(a, (int, float, str, bytes, bool, type(None)))
                and all(len(j) == len(first) and j[i] is a for j in jobs)]
        if not same:
            return jobs
        sent = {i: self._held(first[i]) for i in same}
        return [tuple(sent.get(i, a) for i, a in enumerate(job)) for job in jobs]

    def _held(self, obj):
        """The future of a task that returns ``obj``, submitted at its first use by this backend and
        keyed by its pickled bytes, so that a run that maps many times (an adaptive run, round by
        round, or the second pass of a streaming run) sends an equal object once.

        Not ``client.scatter``: scattered data has no task to make it again, so a worker lost while
        it held the only copy loses it and every job that needs it is cancelled; the scheduler's
        active memory manager drops a broadcast's extra copies within seconds, so broadcasting does
        not protect it. The object travels in its task's spec instead, which the scheduler keeps: a
        lost copy is made again from it."""
        try:
            digest = hashlib.sha256(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)).hexdigest()
        except Exception:  # noqa: BLE001 - not picklable by pickle (a closure: dask uses cloudpickle): not kept
            digest = None
        future = self._sent.get(digest) if digest is not None else None
        if future is not None and future.status not in ("pending", "finished"):
            future = None  # cancelled or lost (a restarted cluster): send it again
        if future is None:
            future = self.client.submit(same_object, obj, key=f"shared-{uuid.uuid4().hex[:12]}", pure=False)
            if digest is not None:
                self._sent[digest] = future
        return future

    def map_ordered(self, fn, jobs, *, overlap: int = 1):  # the cluster's threads run its tasks at once
        from dask.utils import funcname
        from distributed import as_completed

        jobs = list(jobs)
        if not jobs:
            return
        run = f"{funcname(fn)}-{uuid.uuid4().hex[:12]}"  # a partial is named after its function
        futures = []
        try:
            with warnings.catch_warnings():  # a task that carries its rows: as intended (see the module docstring)
                warnings.filterwarnings("ignore", message="Sending large graph", category=UserWarning)
                for i, job in enumerate(self._shared(jobs)):  # earlier jobs first: the results are used in order
                    futures.append(self.client.submit(fn, *job, key=f"{run}-{i}", priority=len(jobs) - i))
            self._live.update(futures)
            position = {f.key: i for i, f in enumerate(futures)}
            done: set[int] = set()
            nxt = 0
            for fut in as_completed(futures, loop=self.client.loop):
                done.add(position[fut.key])
                while nxt in done:
                    f = futures[nxt]
                    result = _result(f)
                    self._live.discard(f)
                    futures[nxt] = None  # the worker may drop the result now
                    nxt += 1
                    yield result
        finally:
            rest = [f for f in futures if f is not None]
            if rest:
                self.client.cancel(rest)
                self._live.difference_update(rest)

    def close(self) -> None:
        self._sent.clear()
        if self._live:
            try:
                self.client.cancel(list(self._live))
            finally:
                self._live.clear()
        if self._owns:
            try:
                self.client.close()
            finally:
                if self._cluster is not None:
                    self._cluster.close()
                if self._environ is not None:  # a restarted worker's nanny set it again
                    restore_environ(self._environ)


def same_object(obj):
    """The task that holds an argument shared by a job list (:meth:`DaskBackend._held`)."""
    return obj


def _result(future):
    """A task's result; a task that killed its workers or a lost scheduler as one line."""
    from distributed import CancelledError
    from distributed.scheduler import KilledWorker

    try:
        return future.result()
    except KilledWorker as exc:
        raise ClusterError(f"cluster: a task was running on every worker that died during it ({exc}); the run "
                           "was stopped (see the workers' logs; docs/cluster.md#faults)") from None
    except CancelledError:
        raise ClusterError("cluster: the run's tasks were cancelled (the scheduler went away or another client "
                           "cancelled them); nothing was written") from None
    except OSError as exc:
        raise ClusterError(f"cluster: lost the connection to the scheduler during the run ({exc}); nothing was "
                           "written") from None


def chunks_here(*, workers: int = 1, cluster=None, client=None) -> int:
    """Chunks this machine holds at once (for the memory check): ``workers`` local processes,
    N for ``local:N`` (its workers are processes here), else 1 (the client takes one result at a time)."""
    if cluster is None and client is None:
        return max(1, int(workers))
    if isinstance(cluster, (str, ClusterSpec)):
        spec = parse_cluster(cluster)
        if spec.kind == "local":
            return spec.n_workers or os.cpu_count() or 1
    return 1


def open_backend(*, workers: int = 1, cluster=None, client=None, connect_timeout: float | None = None,
                 mp_context=None) -> Backend:
    """The backend of a run, ready to use (a context manager that closes what it opened).

    ``client`` — a ``distributed.Client``: its cluster (left open). ``cluster`` — a
    ``--cluster`` value (:func:`parse_cluster`), a :class:`ClusterSpec`, or a running
    Dask cluster object (with ``scheduler_address``): started (``local[:N]``) or reached
    within ``connect_timeout`` seconds (default :data:`CONNECT_TIMEOUT`), else a
    :class:`ClusterError`. Neither: :class:`LocalBackend` of ``workers`` processes
    (started by ``mp_context``, see :class:`LocalBackend`).
    """
    if client is not None and cluster is not None:
        raise ClusterError("give either cluster= or client=, not both")
    if client is not None:
        return DaskBackend(client)
    if cluster is None:
        return LocalBackend(workers, mp_context=mp_context)
    if int(workers) != 1:
        raise ClusterArgumentError("workers", workers, "cannot be combined with a cluster: on a cluster the "
                                   "workers are its Dask workers (local:N starts N)")
    timeout = CONNECT_TIMEOUT if connect_timeout is None else float(connect_timeout)
    if hasattr(cluster, "scheduler_address"):  # a running dask cluster object
        return _connect(cluster.scheduler_address, timeout, spec=None, what=f"cluster {cluster.scheduler_address}")
    spec = parse_cluster(cluster)
    if spec.kind == "local":
        return _start_local(spec, timeout)
    if spec.kind == "scheduler_file":
        address = _scheduler_file_address(spec.path)
        return _connect(address, timeout, spec=spec.text, what=f"cluster {spec.text!r} (scheduler {address})")
    return _connect(spec.address, timeout, spec=spec.text, what=f"cluster {spec.text!r}")


def _scheduler_file_address(path: str) -> str:
    try:
        info = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ClusterArgumentError("cluster", path, f"not a readable scheduler file ({exc}); `dask scheduler "
                                   "--scheduler-file FILE` writes one") from None
    address = info.get("address") if isinstance(info, dict) else None
    if not isinstance(address, str) or "://" not in address:
        raise ClusterArgumentError("cluster", path, "a scheduler file holds {\"address\": \"tcp://HOST:PORT\", …}; "
                                   "this one has no address")
    return address


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ClusterError("a Dask cluster needs dask.distributed: pip install \"dask[distributed]\"") from None
    return distributed


def _client_within(distributed, address: str, timeout: float):
    """``distributed.Client(address)``, or TimeoutError if it is not made within ``timeout`` s plus
    a short grace. Dask's own connect timeout leaves out the handshake, so a client pointed at a
    port where something else listens (the dashboard's 8787, a web server) waits forever; the
    client is therefore made in a daemon thread that is abandoned at the deadline.

    A client whose start fails or is abandoned is closed here (:func:`_discard`): left to the
    garbage collector, a half-made client closes itself from ``Client.__del__``, which waits 10 s
    on its stopped event loop and prints a traceback, also at the interpreter's exit."""
    import threading

    made: dict = {}
    lock = threading.Lock()

    class Tracked(distributed.Client):
        def start(self, **kwargs):  # before it connects: the caller can close it if that fails or hangs
            with lock:
                made["half"] = self
            return super().start(**kwargs)

    def half_made():
        with lock:  # exactly one of the two threads closes it
            return made.pop("half", None)

    def make():
        try:
            client = Tracked(address, timeout=timeout, set_as_default=False)
        except BaseException as exc:  # handed to the caller's thread
            made["error"] = exc
            _discard(half_made())
        else:
            with lock:
                made["client"] = made.pop("half", client)

    thread = threading.Thread(target=make, name="tolerance-dask-connect", daemon=True)
    thread.start()
    try:
        thread.join(timeout + 3.0)
    except BaseException:  # Ctrl-C, SIGTERM: the client still starting is not wanted
        _discard(half_made())
        raise
    if thread.is_alive():
        _discard(half_made())
        raise _NoHandshake("something accepts connections there but sent no Dask handshake")
    if "error" in made:
        raise made["error"]
    return made["client"]


class _NoHandshake(TimeoutError):
    """A TCP connection was accepted but no Dask handshake came back in time."""


def _discard(client) -> None:
    """Close a client that never finished starting, quietly and at once (see :func:`_client_within`)."""
    if client is None:
        return
    try:
        client.close(timeout=2)
    except Exception:  # noqa: BLE001 - it never worked; nothing of it is needed
        pass


def _not_a_scheduler(what: str, why: str = "a scheduler listens on port 8786 unless told otherwise, "
                     "its dashboard on 8787") -> ClusterError:
    return ClusterError(f"{what}: something answered there but not as a Dask scheduler ({why}); check the "
                        "address (docs/cluster.md)")


def _tls_missing(what: str) -> str:
    return (f"{what}: tls:// needs the client's certificates: set distributed.comm.tls.ca-file, "
            "distributed.comm.tls.client.cert and .key in the Dask configuration (docs/cluster.md#tls)")


def _connect(address: str, timeout: float, *, spec: str | None, what: str) -> DaskBackend:
    """A client of the scheduler at ``address`` that has at least one worker, within ``timeout`` s."""
    distributed = _import_distributed()
    if address.startswith("tls://"):
        from distributed.security import Security

        tls = Security()  # the client's side, from the Dask configuration
        if not (tls.tls_ca_file and tls.tls_client_cert):
            # refused before any client is made: a client whose start failed closes itself later, when it
            # is garbage-collected, and can deadlock a cluster being closed then
            raise ClusterError(_tls_missing(what))
    try:
        client = _client_within(distributed, address, timeout)
    except distributed.comm.CommClosedError:  # connected, then closed before any handshake
        raise _not_a_scheduler(what, "it closed the connection without a Dask handshake") from None
    except (OSError, TimeoutError) as exc:  # nothing listens, an unroutable host, or a silent listener
        reason = " ".join(str(exc).split()) or type(exc).__name__
        why = f" ({reason})" if isinstance(exc, _NoHandshake) or "timed out" not in reason.lower() else ""
        raise ClusterError(f"{what}: no Dask scheduler answered within {timeout:g} s{why}; start one with "
                           "`dask scheduler` and `dask worker` (docs/cluster.md) or check the address") from None
    except (ValueError, TypeError) as exc:  # e.g. tls:// without a TLS configuration (a TypeError in distributed)
        reason = " ".join(str(exc).split())
        if address.startswith("tls://") and ("ssl" in reason.lower() or "tls" in reason.lower()):
            raise ClusterError(_tls_missing(what)) from None
        raise _not_a_scheduler(what) from None
    except Exception:  # noqa: BLE001 - a reply that is not Dask's protocol: e.g. an HTTP status line read as
        raise _not_a_scheduler(what) from None  # the length of a 3 EiB frame (a MemoryError)
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (OSError, TimeoutError):
        client.close()
        raise ClusterError(f"{what}: the scheduler has no workers after {timeout:g} s; start some with "
                           f"`dask worker {client.scheduler.address}` (docs/cluster.md)") from None
    return DaskBackend(client, owns=True, spec=spec)


def dask_setup(worker) -> None:
    """Preload of the workers of ``local[:N]`` (Dask calls it in each worker process at its start,
    also when a lost worker is restarted): SIGINT ignored. Ctrl-C in a terminal reaches the whole
    process group; this process then cancels the tasks and stops the cluster, rather than every
    worker dying with a traceback of its own."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start_local(spec: ClusterSpec, timeout: float) -> DaskBackend:
    """A LocalCluster of ``spec.n_workers`` single-threaded worker processes (default: the cores)."""
    import logging
    import warnings

    distributed = _import_distributed()
    n = spec.n_workers or os.cpu_count() or 1
    environ = dict(os.environ)
    backend = None
    try:
        with lifeline.signals_deferred():  # a cluster whose workers are still starting cannot be closed
            try:
                with warnings.catch_warnings(), _environ_kept(environ):
                    # its HTTP server moves off a busy port 8787 with a warning: not ours to show
                    warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
                    cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                       dashboard_address=None, silence_logs=logging.CRITICAL,
                                                       preload=[__name__])
            except Exception as exc:  # a cluster that cannot start is one line, like one that cannot be reached
                raise ClusterError(f"cluster {spec.text}: could not start a local Dask cluster "
                                   f"({type(exc).__name__}: {' '.join(str(exc).split())})") from None
            try:
                client = distributed.Client(cluster, timeout=max(timeout, 30.0), set_as_default=False)
            except BaseException:
                cluster.close()
                raise
            backend = DaskBackend(client, owns=True, cluster=cluster, spec=spec.text, environ=environ)
    except BaseException:  # e.g. Ctrl-C held during the start, delivered at its end
        if backend is not None:
            backend.close()
        raise
    return backend


@contextmanager
def _environ_kept(environ: dict):
    """``os.environ`` as ``environ`` again afterwards: Dask's nannies set OMP_NUM_THREADS=1,
    OPENBLAS_NUM_THREADS=1, PYTHONHASHSEED … in this process's environment before they spawn
    their workers (``distributed.nanny.pre-spawn-environ``), and processes this one starts later
    (e.g. the allocation's worker processes) must not inherit them."""
    try:
        yield
    finally:
        restore_environ(environ)


def restore_environ(environ: dict) -> None:
    """Set ``os.environ`` back to the snapshot ``environ``."""
    for key in [k for k in os.environ if k not in environ]:
        del os.environ[key]
    for key, value in environ.items():
        if os.environ.get(key) != value:
            os.environ[key] = value
