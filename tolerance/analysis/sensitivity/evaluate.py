"""The docking model on a sensitivity design: each row docked as the Monte Carlo docks a rotor (methods §8.2).

The rows go through the engine the Monte Carlo uses (:func:`~tolerance.simulation.engines.select_engine`:
the compiled kernel where it applies, else NumPy), by the adapter the allocation's docking model uses
too (:mod:`tolerance.simulation.design_rows`), and through the run's backend
(:mod:`tolerance.simulation.backends`: this process, local worker processes or a Dask
cluster) as jobs of contiguous row ranges. A job receives its rows of the design and a
:class:`RowTask` (the same object in every job, so a Dask backend sends it to each worker
once); the results are stored in row order, whatever order the jobs finish in. A row's
numbers do not depend on the job it is in, so neither the backend, the workers, the
threads nor the job size changes them.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass, replace

import numpy as np

from ...quantities import POSE_OUTPUTS
from ...simulation.backends import DASK_MIN_CHUNK, Backend, DaskBackend, LocalBackend, overlap
from ...simulation.design_rows import DesignColumns, DesignDocking, dock_design_rows
from ...simulation.engines import select_engine
from .design import SensitivitySetup

__all__ = ["evaluate", "linear_contributions", "RowTask", "row_task", "dock_rows", "row_ranges", "ROW_CHUNK"]

#: Design rows per job in this process or a local worker process (memory bound; never changes the numbers).
ROW_CHUNK = 16384


@dataclass(frozen=True)
class RowTask:
    """What docking design rows needs, apart from the rows: small and picklable, the same for every job.

    ``docking`` is the model and where each design column goes (:class:`~tolerance.simulation.design_rows.DesignDocking`);
    ``threads`` are the compiled kernel's threads in the process that runs the job (1: the serial kernel).
    """

    docking: DesignDocking
    threshold: float
    outputs: tuple[str, ...]
    engine: str = "auto"
    threads: int = 1


def row_task(su: SensitivitySetup, *, engine: str = "auto", threads: int = 1) -> RowTask:
    """The :class:`RowTask` of a setup (``engine`` as requested: each job selects it again)."""
    study = su.study

    def cols(kind):
        return tuple((j, int(i.index)) for j, i in enumerate(su.inputs) if i.kind == kind)

    columns = DesignColumns(static=cols("static"), known=su.known_static, joints=cols("motion"),
                            fixed_part=cols("fixed_part"))
    docking = DesignDocking(study.rig, study.scenario, tuple(su.modes), study.compensation, study.options, columns)
    return RowTask(docking, float(study.threshold), tuple(su.outputs), engine, int(threads))


def dock_rows(task: RowTask, x: np.ndarray, lo: int = 0):
    """Dock the design rows ``x`` ``(n, D)`` (rows ``lo … lo+n-1`` of the design):
    ``(lo, {mode: {output: (n,)}}, {mode: rows outside the joint limits})``.

    Top level, so that a worker process or a Dask worker runs it; a row's numbers do not
    depend on the other rows of ``x``.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    pose = any(o in POSE_OUTPUTS for o in task.outputs)
    res = dock_design_rows(task.docking, x, engine=task.engine, threads=task.threads, pose=pose)
    out, outside = {}, {}
    for m in task.docking.modes:
        mx, sd, ok = res[m.name][:3]
        values = {}
        for o in task.outputs:
            if o in POSE_OUTPUTS:
                values[o] = np.ascontiguousarray(res[m.name][3][:, POSE_OUTPUTS.index(o)])
            elif o == "pass":
                values[o] = (mx <= task.threshold).astype(float)
            else:
                values[o] = mx if o == "max_gap" else sd
        out[m.name] = values
        outside[m.name] = int(n - np.count_nonzero(ok))
    return lo, out, outside


def row_ranges(rows: int, backend: Backend) -> list[tuple[int, int]]:
    """The ``[lo, hi)`` row ranges of the jobs: at least :data:`~tolerance.simulation.backends.DASK_MIN_CHUNK`
    rows per task on Dask (scheduler and transfer overhead stay small); locally :data:`ROW_CHUNK`
    rows in this process, and for ``W`` worker processes at most ``rows / 2W`` so that every worker
    gets about two jobs."""
    if rows <= 0:
        return []
    if isinstance(backend, DaskBackend):
        per = DASK_MIN_CHUNK
    elif backend.workers > 1:
        per = min(ROW_CHUNK, max(1, -(-rows // (2 * backend.workers))))
    else:
        per = ROW_CHUNK
    return [(lo, min(lo + per, rows)) for lo in range(0, rows, per)]


def evaluate(su: SensitivitySetup, X, *, engine: str = "auto", threads: int | None = None,
             backend: Backend | None = None, progress: Callable[[int], None] | None = None) -> dict:
    """Dock every row of the design ``X`` ``(N, D)`` (input values, internal units).

    Returns ``{mode: {output: (N,), "_outside_limits": rows outside the joint limits}}``.
    ``engine`` (``auto``, ``numpy``, ``numba``) as for the Monte Carlo; ``backend`` runs the
    jobs (default: this process, with ``threads`` compiled-kernel threads, by default all of
    numba's); ``progress(n)`` after each job of ``n`` rows. The numbers do not depend on the
    backend, the workers, the threads or the job size; the two engines agree as the
    Monte Carlo's do (≲1e-13 mm on the gaps, methods §6.5).
    """
    study = su.study
    _, used = select_engine(study.options, engine, study.rig)  # a bad or unsupported engine before any work
    run = backend if backend is not None else LocalBackend(1)
    task = row_task(su, engine=engine, threads=run.kernel_threads(used, threads))
    X = np.asarray(X, dtype=float)
    N = X.shape[0]
    out = {m.name: {o: np.empty(N) for o in su.outputs} for m in su.modes}
    outside = {m.name: 0 for m in su.modes}
    ranges = row_ranges(N, run)
    jobs = [(task, X[lo:hi], lo) for lo, hi in ranges]  # each job carries its own rows only
    with closing(run.map_ordered(dock_rows, jobs, overlap=overlap(task.threads))) as results:  # in row order
        for (lo, hi), (got, values, off) in zip(ranges, results, strict=True):
            assert got == lo
            for m in su.modes:
                for o in su.outputs:
                    out[m.name][o][lo:hi] = values[m.name][o]
                outside[m.name] += off[m.name]
            if progress is not None:
                progress(hi - lo)
    for m in su.modes:
        out[m.name]["_outside_limits"] = outside[m.name]
    return out


def linear_contributions(su: SensitivitySetup, *, engine: str = "auto") -> dict:
    """First-order (RSS) variance shares: ``share_i = (g_i σ_i)² / Σ_j (g_j σ_j)²``.

    ``g_i`` is the derivative of the output with respect to input ``i`` at the
    nominal point (all inputs zero), by central differences of the same model with
    step ±σ_i (exact for a linear output, a secant over ±1σ otherwise). Only for the
    smooth outputs :data:`~tolerance.quantities.POSE_OUTPUTS`; max(Δ), σ(Δ) and the pass indicator are
    not linear in the errors (they have a kink at zero error). Its 2D rows are docked in
    this process by the serial kernel of ``engine``.
    Returns ``{mode: {output: {"gradient": (D,), "sigma": (D,), "share": (D,), "rss": float}}}``.
    """
    outs = [o for o in su.outputs if o in POSE_OUTPUTS]
    if not outs:
        return {}
    d = len(su.inputs)
    sig = np.array([i.std for i in su.inputs])
    X = np.zeros((2 * d, d))
    X[np.arange(d), np.arange(d)] = sig
    X[d + np.arange(d), np.arange(d)] = -sig
    sub = replace(su, outputs=tuple(outs))
    Y = evaluate(sub, X, engine=engine, threads=1)
    res = {}
    for m in su.modes:
        res[m.name] = {}
        for o in outs:
            y = Y[m.name][o]
            g = (y[:d] - y[d:]) / (2.0 * sig)
            c = (g * sig) ** 2
            total = c.sum()
            res[m.name][o] = {
                "gradient": g, "sigma": sig, "share": c / total if total > 0 else np.full(d, np.nan),
                "rss": float(np.sqrt(total)),
            }
    return res
