"""The chunked Monte Carlo driver: whole random blocks per chunk, any workers or threads (methods §6).

One chunk driver (:func:`_drive`) runs the jobs of every pass that simulates, in block order on
the backend of the run's :class:`~.execution.ExecutionOptions`: :func:`monte_carlo` keeps the
per-rotor outputs, :func:`summarise_run` summarises each chunk where it is simulated (the
streaming first pass), and :meth:`SummarisedRun.select` is the second pass.

The numbers depend only on the seed and the number of rotors, never on the chunk
size, the worker processes or the threads (see :mod:`tolerance.simulation.random`).
Every mode sees the same random numbers (common random numbers).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from contextlib import closing
from dataclasses import dataclass

import numpy as np

from ..model.compensation import Compensation, Mode
from ..model.rig import Rig
from ..model.scenario import ModelOptions, Scenario
from ..statistics.block_summary import BlockSummary, merge, merge_selected, select, summarise
from .backends import Backend, LocalBackend, overlap
from .draws import motion_errors, targets
from .engines import numba_threads, select_engine
from .execution import ExecutionOptions
from .memory import CACHE_BYTES, CACHED_BYTES_PER_ROTOR_MODE
from .random import N_POSE_NORMALS, RNG_BLOCK, fill_blocks

__all__ = ["monte_carlo", "BlockTask", "simulate_blocks", "chunk_ranges", "summarise_blocks", "select_blocks",
           "SummarisedRun", "summarise_run", "DEFAULT_CHUNK"]

#: Rotors per chunk when the execution options give none (4 random blocks).
DEFAULT_CHUNK = 4 * RNG_BLOCK


@dataclass(frozen=True)
class BlockTask:
    """What a run simulates, apart from which random blocks: small and picklable, so that a
    worker process (or a cluster worker) regenerates its blocks' random numbers from the seed."""

    rig: Rig
    scenario: Scenario
    modes: tuple
    comp: Compensation
    options: ModelOptions
    seed: int
    samples: int
    engine: str = "auto"
    threads: int = 1


def simulate_blocks(task: BlockTask, first: int, last: int):
    """Simulate random blocks ``[first, last)`` of ``task``: ``(lo, {mode: (max_gap, std_gap, in_limits)})``,
    ``lo`` the index of the first rotor. The numbers of a rotor do not depend on the range.

    ``task.threads > 1`` runs the numba engine's ``parallel=True`` kernel on that many
    numba threads (bit-identical to the serial kernel).
    """
    rig = task.rig
    fn, name = select_engine(task.options, task.engine, rig)
    lo, z = fill_blocks(task.seed, first, last, task.samples, N_POSE_NORMALS + len(rig.drives.sources))
    tT = targets(rig, task.scenario, z[:, :N_POSE_NORMALS])
    dq = motion_errors(rig, z[:, N_POSE_NORMALS:])
    if name == "numba" and task.threads > 1:
        with numba_threads(task.threads):
            return lo, fn(rig, task.scenario, task.modes, task.comp, task.options, tT, dq, parallel=True)
    return lo, fn(rig, task.scenario, task.modes, task.comp, task.options, tT, dq)


def chunk_ranges(samples: int, chunk_size: int, blocks: tuple[int, int] | None = None) -> list[tuple[int, int]]:
    """The ``(first, last)`` block ranges of a run of ``samples`` rotors in chunks of about
    ``chunk_size`` rotors (rounded up to whole random blocks); within ``blocks`` if given."""
    per = max(1, -(-int(chunk_size) // RNG_BLOCK))
    first, last = blocks if blocks is not None else (0, -(-samples // RNG_BLOCK))
    return [(b, min(b + per, last)) for b in range(first, last, per)]


def _arrays(modes, size: int) -> dict:
    """Per-rotor arrays of ``size`` rotors for every mode: ``{mode: {"max_gap", "std_gap", "in_limits"}}``."""
    return {m.name: {"max_gap": np.empty(size), "std_gap": np.empty(size), "in_limits": np.empty(size, dtype=bool)}
            for m in modes}


def _store(out: dict, lo: int, res: dict) -> None:
    """A chunk's per-rotor results ``res`` (rotors from ``lo`` of ``out``) into the arrays ``out``."""
    for name, (mx, sd, ok) in res.items():
        hi = lo + len(mx)
        out[name]["max_gap"][lo:hi], out[name]["std_gap"][lo:hi] = mx, sd
        out[name]["in_limits"][lo:hi] = ok


def _block_task(rig, scenario, modes, comp, options, samples: int, seed: int, execution: ExecutionOptions,
                backend: Backend | None) -> BlockTask:
    """What a run simulates, with its engine checked (a bad or unsupported one fails before any
    work) and the kernel threads each job runs on ``backend`` (default: ``execution.workers``
    local processes)."""
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1; got {samples}")
    _, used = select_engine(options, execution.engine, rig)
    run = backend if backend is not None else LocalBackend(execution.workers)
    n_threads = run.kernel_threads(used, execution.threads)
    return BlockTask(rig, scenario, tuple(modes), comp, options, seed, samples, execution.engine, n_threads)


def _drive(task: BlockTask, fn, jobs: list, backend: Backend | None, workers: int, *, out: dict | None = None,
           start: int = 0, on_block: Callable[[int, dict], None] | None = None,
           progress: Callable[[int], None] | None = None):
    """The chunk driver of every pass that simulates: ``fn(*job)`` of each job on ``backend``
    (default: this process, or ``workers`` local processes), in block order. ``fn`` returns
    ``(lo, res)`` (:func:`simulate_blocks`) or ``(BlockSummary, (lo, res) or None)``
    (:func:`summarise_blocks`); each chunk's per-rotor ``res`` goes to ``on_block(lo, res)`` and
    into ``out`` (rotors from ``start``), its rotors to ``progress``. Yields each chunk's summary
    (None for ``simulate_blocks``). An error here (Ctrl-C in ``progress``) cancels what is queued."""
    run = backend if backend is not None else LocalBackend(workers)
    with closing(run.map_ordered(fn, jobs, overlap=overlap(task.threads))) as results:  # a LocalBackend made here keeps no pool
        for result in results:
            summary, block = result if isinstance(result[0], BlockSummary) else (None, result)
            if block is not None:
                lo, res = block
                if on_block is not None:
                    on_block(lo, res)
                if out is not None:
                    _store(out, lo - start, res)
            if progress is not None:
                progress(summary.n if summary is not None else len(next(iter(block[1].values()))[0]))
            yield summary


def monte_carlo(
    rig: Rig,
    scenario: Scenario,
    modes: Sequence[Mode],
    comp: Compensation,
    options: ModelOptions,
    *,
    samples: int,
    seed: int,
    execution: ExecutionOptions | None = None,
    blocks: tuple[int, int] | None = None,
):
    """Monte Carlo over ``samples`` rotors in chunks of whole random blocks.

    ``execution`` (:class:`~.execution.ExecutionOptions`) says how: the engine, the chunk size
    (default 4 random blocks), the worker processes or the open ``backend`` (e.g. a Dask
    cluster), the kernel threads and ``progress(rotors)`` after each chunk. Memory is bounded by
    the chunk size (rounded up to whole random blocks) times the chunks in flight (the workers,
    or two in one process whose kernel is threaded: :func:`~.backends.overlap`), plus the
    per-rotor outputs. None of these changes the numbers; the results are stored in block order
    whatever order the chunks finish in. Returns ``{mode: {"max_gap": (M,), "std_gap": (M,),
    "in_limits": (M,) bool}}``.

    With the numba engine and one process the compiled kernel spreads each chunk over
    ``execution.threads`` numba threads (default: all; see :func:`~.engines.resolve_threads`); worker
    processes each run the single-threaded kernel.

    ``blocks = (first, last)`` simulates only the rotors of random blocks ``[first, last)``
    of the ``samples``-rotor run (the same numbers as that slice of the whole run).
    """
    execution = ExecutionOptions.of(execution)
    backend = execution.backend
    task = _block_task(rig, scenario, modes, comp, options, samples, seed, execution, backend)
    n_blocks = -(-samples // RNG_BLOCK)
    if blocks is not None and not 0 <= blocks[0] < blocks[1] <= n_blocks:
        raise ValueError(f"blocks must be a range within [0, {n_blocks}]; got {blocks}")
    start = 0 if blocks is None else blocks[0] * RNG_BLOCK
    size = samples - start if blocks is None else min(samples, blocks[1] * RNG_BLOCK) - start
    out = _arrays(task.modes, size)
    chunk = execution.chunk_size or DEFAULT_CHUNK
    jobs = [(task, first, last) for first, last in chunk_ranges(samples, chunk, blocks)]
    for _ in _drive(task, simulate_blocks, jobs, backend, execution.workers, out=out, start=start,
                    progress=execution.progress):
        pass
    return out


def summarise_blocks(task: BlockTask, first: int, last: int, threshold: float, keep: bool = False):
    """Job of the first pass: simulate blocks ``[first, last)`` and summarise them where they were
    simulated: ``(BlockSummary, (lo, res) or None)``, the per-rotor ``res`` of
    :func:`simulate_blocks` only with ``keep``."""
    lo, res = simulate_blocks(task, first, last)
    return summarise(lo, res, threshold), ((lo, res) if keep else None)


def select_blocks(task: BlockTask, first: int, last: int, windows: dict) -> dict:
    """Job of the second pass: simulate blocks ``[first, last)`` again and keep only the values in
    ``windows`` (``{mode: {index: bins}}``, see :func:`~tolerance.statistics.block_summary.select`)."""
    return select(simulate_blocks(task, first, last)[1], windows)


def _ordered(backend: Backend | None, workers: int, fn, args: list, depth: int = 1):
    """``fn(*a)`` for each ``a`` of ``args``, in order, on ``backend`` (default: this process, or
    ``workers`` local processes), ``depth`` at once in one process."""
    run = backend if backend is not None else LocalBackend(workers)
    with closing(run.map_ordered(fn, args, overlap=depth)) as results:  # a LocalBackend made here keeps no pool
        yield from results


@dataclass(frozen=True, eq=False)
class SummarisedRun:
    """The first pass of a run: its merged :class:`BlockSummary`, and the per-rotor arrays if they
    were kept in memory (``{mode: {"max_gap", "std_gap", "in_limits"}}``), else None.
    :meth:`select` is the second pass."""

    summary: BlockSummary
    per_rotor: dict | None
    task: BlockTask
    ranges: tuple
    workers: int
    backend: Backend | None = None
    #: ``reread()`` yields the first pass's per-rotor results again, exactly, chunk by chunk in rotor
    #: order (``{mode: (max_gap, std_gap)}``: the kept samples file), or None
    reread: Callable[[], Iterable[dict]] | None = None

    @property
    def regenerates(self) -> bool:
        """True if the second pass simulates the blocks again (neither arrays nor a samples file kept)."""
        return self.per_rotor is None and self.reread is None

    @property
    def second_pass_source(self) -> str:
        """Where the second pass reads the values: ``"memory"``, ``"samples file"`` or ``"simulation"``."""
        return "memory" if self.per_rotor is not None else "samples file" if self.reread is not None else "simulation"

    def select(self, windows: dict, progress: Callable[[int], None] | None = None) -> dict:
        """The values of every series in its ``windows`` bins, sorted: ``{mode: {index: values}}``;
        from the kept arrays, else read back from the samples file, else regenerated block by block
        (the same numbers). ``progress(rotors)`` follows the blocks read or regenerated."""
        if self.per_rotor is not None:
            got = select({m: (v["max_gap"], v["std_gap"]) for m, v in self.per_rotor.items()}, windows)
            return merge_selected([got])

        def counted(parts, rotors):
            for part, n in zip(parts, rotors, strict=True):
                if progress is not None:
                    progress(n)
                yield part

        rotors = [min(self.task.samples, last * RNG_BLOCK) - first * RNG_BLOCK for first, last in self.ranges]
        if self.reread is not None:
            return merge_selected(counted((select(res, windows) for res in self.reread()), rotors))
        args = [(self.task, first, last, windows) for first, last in self.ranges]
        return merge_selected(counted(_ordered(self.backend, self.workers, select_blocks, args, overlap(self.task.threads)),
                                      rotors))


def summarise_run(
    rig: Rig,
    scenario: Scenario,
    modes: Sequence[Mode],
    comp: Compensation,
    options: ModelOptions,
    *,
    samples: int,
    seed: int,
    threshold: float,
    execution: ExecutionOptions | None = None,
    on_block: Callable[[int, dict], None] | None = None,
    keep: bool | None = None,
    reread: Callable[[], Callable[[], Iterable[dict]] | None] | None = None,
) -> SummarisedRun:
    """The first pass of a streaming run: every chunk summarised where it is simulated, the
    summaries merged as they arrive, in block order (``execution`` as for :func:`monte_carlo`).

    ``on_block(lo, res)`` receives each chunk's per-rotor results in rotor order (to write the
    samples file block by block). ``keep`` keeps the per-rotor arrays in memory: True, False, or
    None (default) for "if they take at most :data:`CACHE_BYTES`". Memory is bounded by the
    chunks in flight and the summaries, not by ``samples``, unless the arrays are kept. The
    numbers do not depend on the chunk size, the workers, the threads or the backend, which
    runs both passes.

    ``reread()``, called after the first pass when the arrays were not kept, may return a
    source of the per-rotor results ``on_block`` wrote (``SamplesWriter.read_back``): the
    second pass then reads them instead of simulating the blocks again (the same bits).
    """
    execution = ExecutionOptions.of(execution)
    backend, workers = execution.backend, execution.workers
    task = _block_task(rig, scenario, modes, comp, options, samples, seed, execution, backend)
    if keep is None:
        keep = samples * len(task.modes) * CACHED_BYTES_PER_ROTOR_MODE <= CACHE_BYTES
    ranges = tuple(chunk_ranges(samples, execution.chunk_size or DEFAULT_CHUNK))
    ship = keep or on_block is not None
    args = [(task, first, last, float(threshold), ship) for first, last in ranges]
    out = _arrays(task.modes, samples) if keep else None
    merged = merge(_drive(task, summarise_blocks, args, backend, workers, out=out, on_block=on_block,
                          progress=execution.progress))
    source = reread() if reread is not None and out is None else None
    return SummarisedRun(merged, out, task, ranges, workers, backend, source)
