"""The trade-off of a rig allocation: one allocation per mode and target (methods §10.4), its Pareto
front and the marginal cost of the target.

Every point is made as the main allocation is (:func:`~.rig_optimise.optimise_rig`: the same CRN
draws, iterations, restarts until it converges, drawing values, and the margin and verification of
the main allocation's N_v fresh dockings), for its mode alone, warm-started from the main
allocation's optimum. The point at the main allocation's own mode and target *is* the main
allocation (when it has one mode), so the two cannot disagree. A mode is charged only for the
inputs it uses: mode ``none`` does not use the identification (:func:`~.rig.rig_inputs`).

A point is *Pareto-optimal* when no other verified, converged point reaches at least its target at
no more cost (one of the two strictly); it must itself be verified and converged. The marginal cost of the target between two targets r1 < r2 of
one mode is (C(r2) − C(r1)) / (100·(r2 − r1)): cost per percentage point of qualified rate.
"""

from __future__ import annotations

import dataclasses
from contextlib import closing
from dataclasses import dataclass

from .blas import blas_threads_set
from .rig import rig_drawing, rig_model, rig_requirement
from .rig_optimise import RigSearch, optimise_rig
from .rig_variables import design_variables
from .verify import Verification, verify

__all__ = ["TradeoffPoint", "TradeoffJob", "tradeoff_point", "headline_point", "run_tradeoff", "pareto",
           "marginal_costs"]


@dataclass(frozen=True)
class TradeoffPoint:
    """One point of the cost against target-rate curve: a mode and a target, its cost and verification."""

    mode: str
    target: float
    feasible: bool
    cost: float | None
    verified_rate: float | None
    verified_ci: tuple[float, float] | None
    passed: bool  #: its verification shows the target (its verdict also needs ``converged``)
    tolerances: dict  #: design variable → tolerance (internal units)
    best_reachable: float | None = None
    converged: bool = False
    convergence: str = ""
    not_used: tuple[str, ...] = ()  #: design variables of the main allocation this mode does not use (not costed)
    headline: bool = False  #: the main allocation itself

    def to_dict(self) -> dict:
        return {"mode": self.mode, "target": self.target, "feasible": self.feasible, "cost": self.cost,
                "qualified_rate": self.verified_rate,
                "qualified_rate_ci": None if self.verified_ci is None else list(self.verified_ci),
                "passed": self.passed, "best_reachable": self.best_reachable, "converged": self.converged,
                "convergence": self.convergence, "not_used": list(self.not_used), "headline": self.headline}


@dataclass(frozen=True)
class TradeoffJob:
    """What one trade-off point needs besides the study (picklable: a job of a worker process or a Dask
    worker): the mode and target, the search (its start: the main optimum, {design variable: tolerance}), the
    verification seed, the engine and kernel threads, OpenBLAS's threads, and the main allocation's
    design variables (to name those this mode does not use)."""

    mode: str
    target: float
    search: RigSearch
    vseed: int
    engine: str
    threads: int | None
    blas: int | None = None
    variables: tuple[str, ...] = ()


def tradeoff_point(study, job: TradeoffJob) -> TradeoffPoint:
    """One trade-off point: the allocation of one mode at one target, verified in the process that runs
    it (top level, so that a worker process or a Dask worker can run it as a job; the same numbers in
    any process). ``job.threads`` is the compiled kernel's (1 in a worker), ``job.blas`` OpenBLAS's
    threads in the process that made the job (:mod:`~tolerance.analysis.allocation.blas`: SciPy's
    optimiser depends on it in its last bits)."""
    import scipy.optimize  # noqa: F401 - loads SciPy's OpenBLAS, so that blas_threads_set finds it

    with blas_threads_set(job.blas):
        return _tradeoff_point(study, job)


def _tradeoff_point(study, job: TradeoffJob) -> TradeoffPoint:
    model, inputs = rig_model(study, [job.mode], engine=job.engine, threads=job.threads)
    req = rig_requirement(study, job.target)
    names = {inp.group or inp.name for inp in inputs if not inp.fixed}
    start = job.search.start
    if isinstance(start, (tuple, dict)):
        start = {k: v for k, v in dict(start).items() if k in names}
    search = dataclasses.replace(job.search, start=start, drawing=rig_drawing(study, model, inputs), baseline=False)
    r, _, _, _ = optimise_rig(model, inputs, req, search)
    used = {name for name, _ in design_variables(inputs)}
    not_used = tuple(n for n in job.variables if n not in used)
    if not r.feasible:
        return TradeoffPoint(job.mode, job.target, False, None, None, None, False, {}, r.best_reachable,
                             not_used=not_used)
    v = verify(model, inputs, req, r.tolerances, samples=search.verify_samples, seed=job.vseed)
    tol = {name: float(r.tolerances[inputs[idx[0]].name]) for name, idx in design_variables(inputs)}
    return TradeoffPoint(job.mode, job.target, True, float(r.cost), v.rate, v.rate_ci, bool(v.passed), tol,
                         converged=r.converged, convergence=r.convergence.describe(), not_used=not_used)


def headline_point(mode: str, target: float, result, verification: Verification, tolerances: dict) -> TradeoffPoint:
    """The main allocation as the trade-off point of its mode and target."""
    return TradeoffPoint(mode, float(target), True, float(result.cost), verification.rate, verification.rate_ci,
                         bool(verification.passed), dict(tolerances), converged=result.converged,
                         convergence=result.convergence.describe(), headline=True)


def run_tradeoff(backend, study, jobs: list, progress, n_steps: int, headline=None) -> list[TradeoffPoint]:
    """The trade-off points, one job per mode and target on ``backend`` (the study, the same object in
    every job, travels once), in job order; ``headline``: (index, point) of the main allocation, which
    takes its place in the order without a job."""
    points = []
    if jobs:
        with closing(backend.map_ordered(tradeoff_point, [(study, job) for job in jobs])) as done:
            for point in done:  # in job order
                points.append(point)
                if progress is not None:
                    progress("allocations", 1, n_steps)
    if headline is not None:
        points.insert(*headline)
    return points


def pareto(points: list[TradeoffPoint]) -> list[bool]:
    """Per point: on the Pareto front of (target ↑, cost ↓) over the verified points (module docstring)."""
    ok = [p.feasible and p.passed and p.converged and p.cost is not None for p in points]
    out = []
    for p, good in zip(points, ok, strict=True):
        if not good:
            out.append(False)
            continue
        out.append(not any(g and q.target >= p.target and q.cost <= p.cost and (q.target > p.target or q.cost < p.cost)
                           for q, g in zip(points, ok, strict=True)))
    return out


def marginal_costs(points: list[TradeoffPoint]) -> list[dict]:
    """Per mode, between consecutive feasible targets: Δcost / Δtarget (cost per percentage point)."""
    out = []
    for mode in dict.fromkeys(p.mode for p in points):
        row = sorted((p for p in points if p.mode == mode and p.feasible and p.cost is not None), key=lambda p: p.target)
        for a, b in zip(row, row[1:], strict=False):
            out.append({"mode": mode, "from": a.target, "to": b.target, "cost_from": a.cost, "cost_to": b.cost,
                        "per_point": (b.cost - a.cost) / (100.0 * (b.target - a.target))})
    return out
