"""The chunked Monte Carlo driver: whole random blocks per chunk, any workers or threads (methods §6).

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
from .engines import numba_threads, resolve_threads, select_engine
from .memory import CACHE_BYTES, CACHED_BYTES_PER_ROTOR_MODE
from .random import N_POSE_NORMALS, RNG_BLOCK, fill_blocks

__all__ = ["monte_carlo", "BlockTask", "simulate_blocks", "chunk_ranges", "summarise_blocks", "select_blocks",
           "SummarisedRun", "summarise_run"]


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


def monte_carlo(
    rig: Rig,
    scenario: Scenario,
    modes: Sequence[Mode],
    comp: Compensation,
    options: ModelOptions,
    *,
    samples: int,
    seed: int,
    chunk_size: int = 4 * RNG_BLOCK,
    workers: int = 1,
    engine: str = "auto",
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
    blocks: tuple[int, int] | None = None,
    backend: Backend | None = None,
):
    """Monte Carlo over ``samples`` rotors in chunks of whole random blocks.

    Memory is bounded by ``chunk_size`` (rounded up to whole random blocks) times
    the number of chunks in flight (the workers, or two in one process whose kernel is
    threaded: :func:`~.backends.overlap`), plus the per-rotor outputs. The numbers do not depend on
    ``chunk_size``, ``workers`` or ``threads``. Returns ``{mode: {"max_gap": (M,),
    "std_gap": (M,), "in_limits": (M,) bool}}``.

    With the numba engine and one process the compiled kernel spreads each chunk
    over ``threads`` numba threads (default: all; see :func:`resolve_threads`);
    worker processes (``workers > 1``) each run the single-threaded kernel.

    ``blocks = (first, last)`` simulates only the rotors of random blocks ``[first, last)``
    of the ``samples``-rotor run (the same numbers as that slice of the whole run).

    ``backend`` (:mod:`tolerance.simulation.backends`, e.g. a Dask cluster) runs the
    chunks instead of ``workers`` local processes; the results are stored in block
    order whatever order the chunks finish in, so the numbers do not depend on it.
    """
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1; got {samples}")
    if workers < 1:
        raise ValueError(f"workers must be ≥ 1; got {workers}")
    _, used = select_engine(options, engine, rig)  # fail early on a bad or unsupported engine
    run = backend if backend is not None else LocalBackend(workers)
    n_threads = run.kernel_threads(used, threads)
    modes = tuple(modes)
    n_blocks = -(-samples // RNG_BLOCK)
    if blocks is not None and not 0 <= blocks[0] < blocks[1] <= n_blocks:
        raise ValueError(f"blocks must be a range within [0, {n_blocks}]; got {blocks}")
    start = 0 if blocks is None else blocks[0] * RNG_BLOCK
    size = samples - start if blocks is None else min(samples, blocks[1] * RNG_BLOCK) - start
    out = {
        m.name: {
            "max_gap": np.empty(size),
            "std_gap": np.empty(size),
            "in_limits": np.empty(size, dtype=bool),
        }
        for m in modes
    }
    task = BlockTask(rig, scenario, modes, comp, options, seed, samples, engine, n_threads)
    jobs = [(task, first, last) for first, last in chunk_ranges(samples, chunk_size, blocks)]

    def store(lo, res):
        lo -= start
        for name, (mx, sd, ok) in res.items():
            hi = lo + len(mx)
            out[name]["max_gap"][lo:hi] = mx
            out[name]["std_gap"][lo:hi] = sd
            out[name]["in_limits"][lo:hi] = ok
        if progress is not None:
            progress(len(mx))

    with closing(run.map_ordered(simulate_blocks, jobs, overlap=overlap(task.threads))) as results:  # in block order
        for lo, res in results:
            store(lo, res)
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
    chunk_size: int = 4 * RNG_BLOCK,
    workers: int = 1,
    engine: str = "auto",
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
    on_block: Callable[[int, dict], None] | None = None,
    keep: bool | None = None,
    backend: Backend | None = None,
    reread: Callable[[], Callable[[], Iterable[dict]] | None] | None = None,
) -> SummarisedRun:
    """The first pass of a streaming run: every chunk summarised where it is simulated, the
    summaries merged as they arrive, in block order.

    ``on_block(lo, res)`` receives each chunk's per-rotor results in rotor order (to write the
    samples file block by block). ``keep`` keeps the per-rotor arrays in memory: True, False, or
    None (default) for "if they take at most :data:`CACHE_BYTES`". Memory is bounded by the
    chunks in flight and the summaries, not by ``samples``, unless the arrays are kept. The
    numbers do not depend on ``chunk_size``, ``workers``, ``threads`` or the ``backend``
    (:mod:`tolerance.simulation.backends`, e.g. a Dask cluster), which runs both passes.

    ``reread()``, called after the first pass when the arrays were not kept, may return a
    source of the per-rotor results ``on_block`` wrote (``SamplesWriter.read_back``): the
    second pass then reads them instead of simulating the blocks again (the same bits).
    """
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1; got {samples}")
    if workers < 1:
        raise ValueError(f"workers must be ≥ 1; got {workers}")
    _, used = select_engine(options, engine, rig)  # fail early on a bad or unsupported engine
    n_threads = resolve_threads(used, workers, threads) if backend is None else backend.kernel_threads(used, threads)
    modes = tuple(modes)
    if keep is None:
        keep = samples * len(modes) * CACHED_BYTES_PER_ROTOR_MODE <= CACHE_BYTES
    task = BlockTask(rig, scenario, modes, comp, options, seed, samples, engine, n_threads)
    ranges = tuple(chunk_ranges(samples, chunk_size))
    ship = keep or on_block is not None
    args = [(task, first, last, float(threshold), ship) for first, last in ranges]
    out = {m.name: {"max_gap": np.empty(samples), "std_gap": np.empty(samples),
                    "in_limits": np.empty(samples, dtype=bool)} for m in modes} if keep else None

    def summaries():
        for summary, block in _ordered(backend, workers, summarise_blocks, args, overlap(task.threads)):
            if block is not None:
                lo, res = block
                if on_block is not None:
                    on_block(lo, res)
                if out is not None:
                    for name, (mx, sd, ok) in res.items():
                        hi = lo + len(mx)
                        out[name]["max_gap"][lo:hi], out[name]["std_gap"][lo:hi] = mx, sd
                        out[name]["in_limits"][lo:hi] = ok
            if progress is not None:
                progress(summary.n)
            yield summary

    merged = merge(summaries())
    source = reread() if reread is not None and out is None else None
    return SummarisedRun(merged, out, task, ranges, workers, backend, source)
