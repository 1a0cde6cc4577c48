"""How a run executes, never what it computes: :class:`ExecutionOptions` (docs/cluster.md).

The engine and its threads, the worker processes or the Dask cluster, the rotors per chunk,
the memory limit and the progress callback are one frozen object, checked once when it is
made, so that every entry point (``run_study``, ``run_sensitivity``, ``run_validation``,
``allocate``, ``run_allocation``) takes the same ``execution=`` and refuses a bad value in the
same words: an :class:`~tolerance.errors.ArgumentError` that names the field as the caller
wrote it (``workers=0: must be a whole number ≥ 1 …``), which the command line names by its
option (``--workers 0: …``). The limits are those of :mod:`tolerance.limits`.

None of these options changes a number; the engine changes the last bits of a gap at most
(≲1e-13 mm, methods §6.5).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace

from ..errors import ArgumentError, ClusterArgumentError, ClusterError
from ..limits import CHUNK_SIZE, THREADS, WORKERS
from .backends import (
    DASK_MIN_CHUNK,
    Backend,
    DaskBackend,
    LocalBackend,
    chunks_here,
    open_backend,
    parse_cluster,
)
from .engines import ENGINES

__all__ = ["ExecutionOptions"]


@dataclass(frozen=True)
class ExecutionOptions:
    """Where and how a run executes (none of it changes a number).

    Attributes
    ----------
    engine : ``"auto"``, ``"numpy"`` or ``"numba"``
        The docking engine; ``auto`` uses the compiled kernel where it applies.
    threads : int, optional
        Compiled-kernel threads in one process (default: all of numba's); worker processes and
        Dask tasks run one each.
    workers : int
        Local worker processes (default 1: this process).
    chunk_size : int, optional
        Rotors per chunk, the memory bound of a Monte Carlo run (default: the study's
        ``output.chunk_size``; at least 65,536 on a Dask cluster).
    cluster : str or dask cluster, optional
        A Dask cluster: ``"local"`` or ``"local:N"`` starts one for the run; ``"tcp://HOST:PORT"``,
        ``"tls://HOST:PORT"`` or the path of a scheduler file reaches a running one, as does a
        cluster object (e.g. ``LocalCluster``). A string is parsed here (a
        :class:`~.backends.ClusterSpec` is kept); reaching it waits for the run.
    client : distributed.Client, optional
        Run on this client's cluster (left open).
    max_memory : int, optional
        Bytes the run may use (default: 80 % of the memory available); a run that would need
        more is refused before it allocates anything.
    progress : callable, optional
        Called as the work advances: ``progress(rotors)`` in ``run_study`` and
        ``run_validation``, ``progress(stage, advance, total)`` in ``run_sensitivity`` and
        ``run_allocation``.
    backend : Backend, optional
        A backend that is already open (:func:`~tolerance.simulation.backends.open_backend`,
        left open), instead of ``workers`` / ``cluster`` / ``client``.

    ``workers`` other than 1 excludes ``cluster`` and ``client``, which exclude each other;
    ``backend`` excludes all three.
    """

    engine: str = "auto"
    threads: int | None = None
    workers: int = 1
    chunk_size: int | None = None
    cluster: object = None
    client: object = None
    max_memory: int | None = None
    progress: Callable | None = None
    backend: Backend | None = None

    def __post_init__(self):
        if self.engine not in ENGINES:
            raise ArgumentError("engine", self.engine, f"must be one of {', '.join(ENGINES)}")
        set_ = object.__setattr__
        set_(self, "workers", WORKERS.check("workers", self.workers))
        if self.threads is not None:
            set_(self, "threads", THREADS.check("threads", self.threads))
        if self.chunk_size is not None:
            set_(self, "chunk_size", CHUNK_SIZE.check("chunk_size", self.chunk_size))
        if self.max_memory is not None:
            set_(self, "max_memory", _bytes(self.max_memory))
        if self.progress is not None and not callable(self.progress):
            raise ArgumentError("progress", self.progress, "must be a function or None")
        if self.cluster is not None and not hasattr(self.cluster, "scheduler_address"):
            set_(self, "cluster", parse_cluster(self.cluster))  # a bad value: one line, before any work
        self._check_where()

    def _check_where(self) -> None:
        if self.backend is not None:
            if not isinstance(self.backend, Backend):
                raise ArgumentError("backend", self.backend, "must be an open Backend (tolerance.simulation.backends)")
            if self.cluster is not None or self.client is not None or self.workers != 1:
                raise ClusterError("give either backend= or workers= / cluster= / client=, not both")
        if self.client is not None and self.cluster is not None:
            raise ClusterError("give either cluster= or client=, not both")
        if (self.cluster is not None or self.client is not None) and self.workers != 1:
            raise ClusterArgumentError("workers", self.workers, "cannot be combined with a cluster: on a cluster the "
                                       "workers are its Dask workers (local:N starts N)")

    @classmethod
    def of(cls, execution: ExecutionOptions | None) -> ExecutionOptions:
        """``execution``, or the defaults for None (an entry point's ``execution=None``)."""
        if execution is None:
            return cls()
        if not isinstance(execution, cls):
            raise ArgumentError("execution", execution, "must be an ExecutionOptions (tolerance.ExecutionOptions)")
        return execution

    def refuse_unused(self, names, what: str) -> None:
        """An :class:`~tolerance.errors.ArgumentError` for the first of the fields ``names`` given
        (not its default) that does not apply to ``what`` (e.g. ``"an allocation"``), rather than
        an option that silently does nothing."""
        for name in names:
            value = getattr(self, name)
            if value != _DEFAULTS[name]:
                raise ArgumentError(name, value, f"does not apply to {what}")

    @property
    def dask(self) -> bool:
        """True if the work runs on a Dask cluster."""
        return self.cluster is not None or self.client is not None or isinstance(self.backend, DaskBackend)

    def chunk_rotors(self, study_chunk: int) -> int:
        """Rotors per chunk of a run whose study says ``study_chunk``: :attr:`chunk_size` if given,
        else the study's, at least :data:`~.backends.DASK_MIN_CHUNK` on a Dask cluster."""
        if self.chunk_size is not None:
            return self.chunk_size
        return max(int(study_chunk), DASK_MIN_CHUNK) if self.dask else int(study_chunk)

    def chunks_here(self) -> int:
        """Chunks this machine holds at once (for the memory check; :func:`~.backends.chunks_here`)."""
        if self.backend is not None:
            return self.backend.workers if isinstance(self.backend, LocalBackend) else 1
        return chunks_here(workers=self.workers, cluster=self.cluster, client=self.client)

    @contextmanager
    def opened(self, *, mp_context=None) -> Iterator[Backend]:
        """The backend of the run, opened (a cluster started or reached) before any work and closed
        after it; :attr:`backend` as it is (left open). ``mp_context``: the start method of local
        worker processes (:class:`~.backends.LocalBackend`)."""
        if self.backend is not None:
            yield self.backend
            return
        with open_backend(workers=self.workers, cluster=self.cluster, client=self.client,
                          mp_context=mp_context) as backend:
            yield backend

    def on(self, backend: Backend, **changes) -> ExecutionOptions:
        """These options with the work on the open ``backend`` (and ``changes``), as an entry point
        hands them to the functions it calls."""
        return replace(self, workers=1, cluster=None, client=None, backend=backend, **changes)


#: The default of each field, for :meth:`ExecutionOptions.refuse_unused`.
_DEFAULTS = {"engine": "auto", "threads": None, "workers": 1, "chunk_size": None, "cluster": None, "client": None,
             "max_memory": None, "progress": None, "backend": None}


def _bytes(value) -> int:
    if isinstance(value, bool):
        raise ArgumentError("max_memory", value, "must be a number of bytes")
    if isinstance(value, str):
        from .memory import parse_size

        try:
            return parse_size(value)
        except ValueError as exc:
            raise ArgumentError("max_memory", value, str(exc).split("; got")[0]) from None
    try:
        n = operator.index(value)
    except TypeError:
        raise ArgumentError("max_memory", value, "must be a number of bytes or a size such as 8G") from None
    if n < 0:
        raise ArgumentError("max_memory", value, "must be a number of bytes ≥ 0")
    return n
