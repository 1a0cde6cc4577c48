"""Tolerance allocation of a study's rig: :func:`run_allocation` → :class:`RigAllocation` (methods §10.2–§10.4).

The optimiser works on the rig's linear-pose surrogate (:class:`LinearPoseSurrogate`,
common random numbers); the docking model itself, on the compiled engine, checks the
allocation on the same draws (a shortfall of the surrogate raises the surrogate's
target and the allocation is repeated), verifies it on fresh dockings, and verifies the
baseline and every point of the trade-off. With ``optimiser = "engine"`` the optimiser
evaluates the docking model directly (slower, no surrogate).

Where it runs (docs/allocation.md#where-it-runs): the optimiser in this process, on the
threaded kernel; the trade-off points (one job per mode and target) and, with more than one
worker, the verification's blocks on the backend of the execution options (``workers``,
``cluster``, ``client``: :class:`~tolerance.simulation.execution.ExecutionOptions`), on the
single-threaded kernel. The numbers do not depend on it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from contextlib import closing
from dataclasses import dataclass, field

import numpy as np

from ...errors import AllocationError, ArgumentError, InfeasibleRequirementError, StudyFileError
from ...limits import CRN_SAMPLES, TARGETS, VERIFY_SAMPLES, shown
from ...simulation.engines import resolve_engine, resolve_threads
from ...simulation.execution import ExecutionOptions
from ...simulation.memory import check_memory, design_bytes
from ...study.spec import Study
from ...study.study_file import load_study
from ..provenance import Clock, choose_seed, provenance
from .allocate import allocate
from .blas import blas_threads, blas_threads_set
from .criteria import crn_rate_target
from .montecarlo import crn_rate
from .result import AllocationResult
from .rig import RigModel, display_unit, linear_pose_surrogate, rig_model, rig_requirement
from .sampling import verification_seed
from .settings import AllocationSettings
from .values import not_a_number
from .verify import VERIFY_CHUNK, Verification, verify

__all__ = ["run_allocation", "RigAllocation", "TradeoffPoint", "CORRECTIONS", "describe_cost"]

#: Surrogate corrections at most (each repeats the surrogate allocation at a stricter target).
CORRECTIONS = 3
#: Optimiser iterations of a trade-off point (the main allocation uses the table's maxiter).
TRADEOFF_MAXITER = 12
#: Fresh dockings verifying a trade-off point: a quarter of the main verification's, at least this many.
TRADEOFF_VERIFY_MIN = 20_000


@dataclass(frozen=True)
class TradeoffPoint:
    """One point of the cost against target-rate curve: a mode and a target, its cost and verification."""

    mode: str
    target: float
    feasible: bool
    cost: float | None
    verified_rate: float | None
    verified_ci: tuple[float, float] | None
    passed: bool
    tolerances: dict  #: design variable → tolerance (internal units)
    best_reachable: float | None = None

    def to_dict(self) -> dict:
        return {"mode": self.mode, "target": self.target, "feasible": self.feasible, "cost": self.cost,
                "qualified_rate": self.verified_rate,
                "qualified_rate_ci": None if self.verified_ci is None else list(self.verified_ci),
                "passed": self.passed, "best_reachable": self.best_reachable}


def _variables(inputs) -> list[tuple[str, list[int]]]:
    """Design variables: (name, indices of the inputs they set), in input order; groups once."""
    out: dict[str, list[int]] = {}
    for i, inp in enumerate(inputs):
        if inp.fixed:
            continue
        key = inp.group or inp.name
        if inp.group and inp.group.startswith("identification"):
            key = inp.group
        elif inp.group:
            key = f"drive.{inp.group}"
        out.setdefault(key, []).append(i)
    return list(out.items())



@dataclass(frozen=True, eq=False)
class RigAllocation:
    """The allocation of a study's rig, its verification, baseline, trade-off and contributions."""

    study: Study
    modes: tuple[str, ...]
    target: float
    result: AllocationResult  #: the optimiser's result (on the surrogate, unless optimiser = "engine")
    verification: Verification  #: fresh dockings on the docking model
    baseline_verification: Verification | None
    tradeoff: tuple[TradeoffPoint, ...]
    variables: tuple  #: (name, quantity, start, allocated, bounds, cost at start, cost allocated, inputs, cost model)
    contributions: dict  #: mode → {design variable: share of the gap variance at the optimum}
    corrections: tuple  #: (surrogate target, surrogate CRN rate, engine CRN rate) per pass
    optimiser: str
    seed: int
    seed_source: str
    timing: dict
    provenance: dict = field(default_factory=dict)

    @property
    def cost(self) -> float:
        return self.result.cost

    @property
    def tolerances(self) -> dict:
        """Design variable → allocated tolerance (internal units: mm or rad)."""
        return {v[0]: v[3] for v in self.variables}

    @property
    def passed(self) -> bool:
        return self.verification.passed

    def to_dict(self) -> dict:
        """The JSON-safe ``allocation.json`` content (schema: docs/results-schema.md)."""
        st = self.study
        spec = st.allocation
        v = self.verification
        base = self.result.baseline
        bv = self.baseline_verification

        quantity = {v[0]: v[1] for v in self.variables}

        def tol(value, q):
            unit, f = display_unit(q)
            return {"value": value / f, "unit": unit}

        return {
            "kind": "allocation",
            "study": {"name": st.name, "title": st.title, "description": st.description},
            "method": self.result.method,
            "optimiser": self.optimiser,
            "modes": list(self.modes),
            "target": self.target,
            "threshold_mm": st.threshold,
            "confidence": spec.confidence,
            "seed": self.seed,
            "cost": self.result.cost,
            "start_cost": self.result.start_cost,
            "cost_note": spec.cost_note,
            "feasible": self.result.feasible,
            "tolerances": {name: tol(alloc, q) for name, q, _, alloc, *_ in self.variables},
            "variables": [
                {"name": name, "quantity": q, "unit": display_unit(q)[0], "cost_model": model,
                 "start": start / display_unit(q)[1],
                 "allocated": alloc / display_unit(q)[1],
                 "bounds": [b / display_unit(q)[1] for b in bounds], "cost_start": c0, "cost": c1,
                 "change_pct": 100.0 * (alloc / start - 1.0), "inputs": list(members)}
                for name, q, start, alloc, bounds, c0, c1, members, model in self.variables
            ],
            "baseline": None if base is None else {
                "scale": base.scale, "cost": base.cost, "feasible": base.feasible,
                "saving_pct": None if not base.cost else 100.0 * (1.0 - self.result.cost / base.cost),
                "qualified_rate": None if bv is None else bv.rate,
                "qualified_rate_ci": None if bv is None else list(bv.rate_ci),
                "passed": None if bv is None else bv.passed,
            },
            "verification": {
                "samples": v.samples, "seed": v.seed, "confidence": v.confidence,
                "qualified_rate": v.rate, "qualified_rate_ci": list(v.rate_ci), "passed": v.passed,
                "per_mode": {m: {"qualified_rate": o.rate, "qualified_rate_ci": list(o.rate_ci), "passed": o.passed,
                                 "mean_max_gap_mm": o.mean}
                             for m, o in zip(self.modes, v.outputs, strict=True)},
            },
            "optimiser_record": {
                "iterations": self.result.iterations, "evaluations": self.result.evaluations,
                "crn_samples": self.result.samples, "crn_target": self.result.target, "margin": self.result.margin,
                "notes": list(self.result.notes),
                "surrogate_corrections": [{"surrogate_target": a, "surrogate_rate": b, "engine_rate": c}
                                          for a, b, c in self.corrections],
            },
            "contributions": self.contributions,
            "tradeoff": [{**p.to_dict(), "tolerances": {n: tol(v, quantity[n]) for n, v in p.tolerances.items()}}
                         for p in self.tradeoff],
            "settings": dataclasses.asdict(spec),
            "timing_s": self.timing,
            "provenance": self.provenance,
        }

    def to_frame(self):
        """One row per design variable: start and allocated tolerance (µm or ″), change, cost."""
        import pandas as pd

        d = self.to_dict()
        return pd.DataFrame([{k: v for k, v in row.items() if k != "inputs"} for row in d["variables"]])

    def summary(self):
        """Allocated against start tolerances, cost, baseline, verification and trade-off (:class:`~tolerance.summaries.Summary`)."""
        from ...summaries.allocation import allocation_summary

        return allocation_summary(self.to_dict())


def describe_cost(cost, quantity: str) -> str:
    """A cost model in the display unit of its tolerance: ``100/t`` (t in µm)."""
    unit, f = display_unit(quantity)
    label = {"um": "µm", "arcsec": "″"}[unit]
    if cost.kind == "reciprocal_power":
        B = cost.B / f**cost.k
        body = f"{B:.4g}/t" + ("" if cost.k == 1 else f"^{cost.k:g}")
        return (f"{cost.A:g} + " if cost.A else "") + body + f" (t in {label})"
    if cost.kind == "exponential":
        return f"{cost.A:.4g}·exp(−{cost.B * f:.4g}·t) (t in {label})"
    return "custom"


def _contributions(surrogate, inputs, tolerances: np.ndarray, variables, radius: float) -> list[dict]:
    """Per mode, each design variable's share of the gap variance, linear in the errors:
    input i adds σ_i²·(a_dz,i² + R²·(a_tx,i² + a_ty,i²)/2) (averaged over the circle)."""
    sig = np.array([t / (i.k if i.distribution == "normal" else math.sqrt(3.0)) for t, i in zip(tolerances, inputs,
                                                                                                 strict=True)])
    A = surrogate.A  # (m, 3, D)
    var = sig**2 * (A[:, 0] ** 2 + radius**2 * (A[:, 1] ** 2 + A[:, 2] ** 2) / 2.0)  # (m, D)
    out = []
    for m in range(A.shape[0]):
        total = var[m].sum()
        shares = {name: float(var[m, idx].sum() / total) if total > 0 else 0.0 for name, idx in variables}
        fixed = float(var[m, [i for i, inp in enumerate(inputs) if inp.fixed]].sum() / total) if total > 0 else 0.0
        out.append({**shares, "fixed part (not allocated)": fixed})
    return out


def _optimise(model: RigModel, inputs, requirement, *, optimiser: str, samples: int, seed: int, maxiter: int,
              method: str, baseline: bool, verify_samples: int):
    """The allocation on the surrogate (with its corrections) or on the engine."""
    settings = AllocationSettings(maxiter=maxiter, start="upper", baseline=baseline, on_infeasible="return")
    if optimiser == "engine":
        res = allocate(model, inputs, requirement, method, samples=samples, seed=seed, verify=False,
                       verify_samples=verify_samples, settings=settings)
        return res, (), None, 0.0
    t0 = time.perf_counter()
    surrogate = linear_pose_surrogate(model, inputs)
    build = time.perf_counter() - t0
    corrections = []
    req, res, used = requirement, None, requirement  # used: the target that produced res
    for _ in range(CORRECTIONS + 1):
        r = allocate(surrogate, inputs, req, method, samples=samples, seed=seed, verify=False,
                     verify_samples=verify_samples, settings=settings)
        if res is not None and not r.feasible:
            break  # a raised target out of reach: keep the last feasible allocation
        res, used = r, req
        if not r.feasible or method != "monte_carlo":
            break
        s_rate = float(np.min(crn_rate(surrogate, inputs, req, r.tolerances, samples=samples, seed=seed)))
        e_rate = float(np.min(crn_rate(model, inputs, req, r.tolerances, samples=samples, seed=seed)))
        corrections.append((req.rate, s_rate, e_rate))
        if e_rate >= s_rate - 0.5 / samples:  # the engine meets what the surrogate promised (to one row)
            break
        new = min(1.0 - 0.5 / samples, req.rate + (s_rate - e_rate))
        if new <= req.rate:
            break
        req = req.with_target(new)
    if used is not requirement:
        res = dataclasses.replace(res, requirement=requirement,
                                  notes=res.notes + (f"surrogate target raised to {used.rate:.6g} so that the docking "
                                                     "model meets the requirement on the CRN draws",))
    return res, tuple(corrections), surrogate, build


def tradeoff_point(study, mode, target, optimiser, samples, seed, vseed, verify_samples, engine, threads,
                   blas=None) -> TradeoffPoint:
    """One trade-off point: the allocation of one mode at one target, verified in the process
    that runs it (top level, so that a worker process or a Dask worker can run it as a job; the
    same numbers in any process). ``threads`` is the compiled kernel's (1 in a worker), ``blas``
    OpenBLAS's threads in the process that made the job (:mod:`~tolerance.analysis.allocation.blas`:
    SciPy's optimiser depends on it in its last bits)."""
    import scipy.optimize  # noqa: F401 - loads SciPy's OpenBLAS, so that blas_threads_set finds it

    with blas_threads_set(blas):
        return _tradeoff_point(study, mode, target, optimiser, samples, seed, vseed, verify_samples, engine, threads)


def _tradeoff_point(study, mode, target, optimiser, samples, seed, vseed, verify_samples, engine,
                    threads) -> TradeoffPoint:
    spec = study.allocation
    model, inputs = rig_model(study, [mode], engine=engine, threads=threads)
    req = rig_requirement(study, target)
    r, _, _, _ = _optimise(model, inputs, req, optimiser=optimiser, samples=samples, seed=seed,
                           maxiter=min(spec.maxiter, TRADEOFF_MAXITER), method=spec.method, baseline=False,
                           verify_samples=verify_samples)
    if not r.feasible:
        return TradeoffPoint(mode, target, False, None, None, None, False, {}, r.best_reachable)
    v = verify(model, inputs, req, r.tolerances, samples=verify_samples, seed=vseed)
    tol = {name: float(r.tolerances[inputs[idx[0]].name]) for name, idx in _variables(inputs)}
    return TradeoffPoint(mode, target, True, float(r.cost), v.rate, v.rate_ci, v.passed, tol)


def _sizes(spec, samples, verify_samples, targets) -> tuple[int, int, tuple[float, ...]]:
    """The CRN dockings, verification dockings and trade-off targets of a run: the table's, or the
    arguments' within the limits the study file has (:mod:`tolerance.limits`; an ArgumentError
    ``samples=…: …`` otherwise, which the command line names as its option)."""
    samples = spec.samples if samples is None else CRN_SAMPLES.check("samples", samples)
    verify_samples = spec.verify_samples if verify_samples is None else VERIFY_SAMPLES.check("verify_samples",
                                                                                             verify_samples)
    if targets is None:
        return samples, verify_samples, tuple(spec.tradeoff_targets)
    targets = TARGETS.check("targets", [targets] if isinstance(targets, int | float | str) else targets)
    for t in targets:
        if not_a_number(t) is not None or not 0 < float(t) < 1:
            raise ArgumentError("targets", shown(targets), f"must be rates in (0, 1); got {t!r}")
    return samples, verify_samples, tuple(float(t) for t in targets)


def run_allocation(study, *, samples: int | None = None, seed: int | None = None, targets=None,
                   verify_samples: int | None = None, optimiser: str = "surrogate", tradeoff: bool = True,
                   command: list[str] | None = None, execution: ExecutionOptions | None = None) -> RigAllocation:
    """Allocate the tolerances of a study's ``[allocation]`` table (docs/allocation.md).

    ``samples`` (CRN rows), ``seed``, ``targets`` (the trade-off's target rates) and
    ``verify_samples`` override the table. ``optimiser`` is ``"surrogate"`` (default)
    or ``"engine"``.

    ``execution`` (:class:`~tolerance.simulation.execution.ExecutionOptions`): the ``engine``
    of the docking model, ``max_memory``, ``progress(stage, advance, total)`` (called as the
    allocations advance) and where the Monte Carlo evaluations run (docs/cluster.md):
    ``workers`` local processes, or a Dask cluster (``cluster`` or ``client``), or an open
    ``backend``. The backend is opened once, before any work (an unreachable cluster is a
    :class:`~tolerance.errors.ClusterError`). Its jobs are the trade-off points (one per mode
    and target) and, with more than one worker, the blocks of the verifications of the
    allocation and of the baseline; the optimiser runs in this process, on the threaded
    kernel. None of this changes a number.
    """
    execution = ExecutionOptions.of(execution)
    execution.refuse_unused(("threads", "chunk_size"), "an allocation")
    if optimiser not in ("surrogate", "engine"):
        raise ValueError(f'optimiser must be "surrogate" or "engine"; got {optimiser!r}')
    if not isinstance(study, Study):
        study = load_study(study)
    model, inputs = rig_model(study, engine=execution.engine)  # checks the [allocation] table
    if optimiser == "surrogate" and study.options.gap != "axial":
        raise StudyFileError(study.path or "<study>", "model.gap",
                             'the allocation surrogate needs the axial gap; got "distance" (use --optimiser engine)')
    spec = study.allocation
    clock = Clock()
    seed, seed_source = choose_seed(seed, spec.seed, "allocation", study.seed)
    samples, verify_samples, targets = _sizes(spec, samples, verify_samples, targets)
    _check_memory(spec, len(inputs), samples, verify_samples, execution)
    requirement = rig_requirement(study)
    sizes = _Sizes(samples, verify_samples, max(TRADEOFF_VERIFY_MIN, verify_samples // 4), verification_seed(seed))
    _check_shown(study, sizes, targets if tradeoff else ())
    used_engine = resolve_engine(study.options, execution.engine, study.rig)
    threads = resolve_threads(used_engine)  # this process: the threaded kernel
    n_steps = 1 + (len(targets) * len(spec.tradeoff_modes) if tradeoff else 0)
    progress = execution.progress
    # spawn: this process runs the threaded (OpenMP) kernel before the jobs, and a fork after that is not safe
    with execution.opened(mp_context="spawn") as backend:
        job_threads = backend.kernel_threads(used_engine)  # a job's: 1 in a worker, else this process's
        backend_info = backend.describe()
        main = _allocation(study, model, inputs, requirement, sizes, seed, optimiser, backend, clock)
        if progress is not None:
            progress("allocations", 1, n_steps)
        variables = _variable_rows(model, inputs, main.result)
        contrib = _contribution_shares(study, model, inputs, main) if study.options.gap == "axial" else {}
        t2 = clock.elapsed()
        import scipy.optimize  # noqa: F401 - SciPy's OpenBLAS is loaded (it is, after the optimiser)

        blas = blas_threads()  # the trade-off's jobs optimise on as many OpenBLAS threads as this process
        jobs = [(study, mode, float(target), optimiser, samples, seed, sizes.vseed, sizes.tradeoff_verify,
                 execution.engine, job_threads, blas) for mode in spec.tradeoff_modes for target in targets] \
            if tradeoff else []
        points = _tradeoff_points(backend, jobs, progress, n_steps)
        main.timing["tradeoff"] = round(clock.elapsed() - t2, 3)
        main.timing["total"] = round(clock.elapsed(), 3)
    prov = provenance(study, clock, command=command,
                      rig_file=os.path.normpath(study.rig.source) if study.rig.source else None,
                      rig_sha256=study.rig.sha256, seed=seed, seed_source=seed_source,
                      verification_seed=sizes.vseed, crn_samples=samples, verify_samples=verify_samples,
                      tradeoff_verify_samples=sizes.tradeoff_verify if tradeoff else None,
                      workers=execution.workers, optimiser=optimiser, engine=execution.engine, threads=threads,
                      job_threads=job_threads, blas_threads=blas, backend=backend_info)
    return RigAllocation(
        study=study, modes=tuple(spec.modes), target=spec.target, result=main.result, verification=main.verification,
        baseline_verification=main.baseline_verification, tradeoff=tuple(points), variables=tuple(variables),
        contributions=contrib, corrections=main.corrections, optimiser=optimiser, seed=int(seed),
        seed_source=seed_source, timing=main.timing, provenance=prov,
    )


@dataclass(frozen=True)
class _Sizes:
    """The dockings of an allocation run: CRN rows, verification rows (of the allocation and of
    a trade-off point) and the verification seed."""

    crn: int
    verify: int
    tradeoff_verify: int
    vseed: int


def _check_memory(spec, d: int, samples: int, verify_samples: int, execution: ExecutionOptions) -> None:
    """Refuse an allocation that would need more memory than ``execution.max_memory``, before any work.

    This process: the CRN design and a verification block; worker processes of this machine
    (--workers, local:N): a block, or a trade-off point's CRN design and block, each, and the
    verification's outputs, which may wait in full until their turn."""
    m = len(spec.modes)
    block = design_bytes(min(verify_samples, VERIFY_CHUNK), d, m)
    need = design_bytes(samples, d, 2 * m) + block
    here = execution.chunks_here()
    if here > 1:
        per_job = max(block, design_bytes(samples, d, 2) + design_bytes(min(verify_samples, VERIFY_CHUNK), d, 1))
        need += here * per_job + verify_samples * m * 8
    check_memory(need, what=f"an allocation on {samples:,} CRN dockings of {d} inputs", limit=execution.max_memory,
                 options="use fewer CRN dockings (--samples)" + (" or fewer workers" if here > 1 else ""))


def _check_shown(study: Study, sizes: _Sizes, targets) -> None:
    """Before any work: can these sizes show the target rate, and each trade-off target, at all?"""
    spec = study.allocation
    checks = [(spec.target, sizes.verify, "allocation.target")]
    checks += [(t, sizes.tradeoff_verify, "allocation.tradeoff_targets") for t in targets]
    for rate, n_verify, field_name in checks:
        try:
            crn_rate_target(float(rate), sizes.crn, n_verify, spec.confidence)
        except AllocationError as exc:
            raise StudyFileError(study.path or "<study>", field_name,
                                 f"{rate:g} cannot be shown with {sizes.crn:,} CRN and {n_verify:,} verification "
                                 f"dockings ({exc}); raise --samples / --verify-samples or lower it") from None


@dataclass
class _Main:
    """The main allocation of a run and its verifications."""

    result: AllocationResult
    corrections: tuple
    surrogate: object
    verification: Verification
    baseline_verification: Verification | None
    timing: dict


def _allocation(study: Study, model: RigModel, inputs, requirement, sizes: _Sizes, seed: int, optimiser: str,
                backend, clock: Clock) -> _Main:
    """The allocation at the table's target, on the optimiser, then verified on fresh dockings
    (with more than one worker, in blocks on ``backend``: model.for_workers(), the single-threaded
    kernel), and its baseline verified too."""
    spec = study.allocation
    t0 = clock.elapsed()
    try:
        res, corrections, surrogate, build = _optimise(model, inputs, requirement, optimiser=optimiser,
                                                       samples=sizes.crn, seed=seed, maxiter=spec.maxiter,
                                                       method=spec.method, baseline=True,
                                                       verify_samples=sizes.verify)
    except InfeasibleRequirementError:
        raise
    except AllocationError as exc:
        raise AllocationError(f"{study.path or '<study>'}: [allocation]: {exc}") from None
    if not res.feasible:
        raise InfeasibleRequirementError(
            f"{study.path or '<study>'}: allocation.target: {spec.target:g} cannot be reached within the bounds: with "
            f"every design tolerance at its lower bound the qualified rate in {', '.join(spec.modes)} is at best "
            f"{res.best_reachable:.6g} on {sizes.crn:,} CRN dockings (loosen the lower bounds, or lower the target)",
            measure="rate", best=float(res.best_reachable), limit=spec.target)
    timing = {"surrogate": round(build, 3), "optimiser": round(clock.elapsed() - t0 - build, 3)}
    t1 = clock.elapsed()
    ver = verify(model, inputs, requirement, res.tolerances, samples=sizes.verify, seed=sizes.vseed, backend=backend)
    base_ver = None
    if res.baseline is not None and res.baseline.feasible:
        base_ver = verify(model, inputs, requirement, res.baseline.tolerances, samples=sizes.verify,
                          seed=sizes.vseed, backend=backend)
    timing["verification"] = round(clock.elapsed() - t1, 3)
    return _Main(res, tuple(corrections), surrogate, ver, base_ver, timing)


def _variable_rows(model: RigModel, inputs, res: AllocationResult) -> list[tuple]:
    """Per design variable: (name, quantity, start, allocated, bounds, cost at start, cost
    allocated, inputs, cost model)."""
    rows = []
    start = np.array([i.tolerance for i in inputs])
    alloc = np.array([res.tolerances[i.name] for i in inputs])
    for name, idx in _variables(inputs):
        q = model.slots[idx[0]].quantity
        c0 = sum(inputs[i].cost(start[i]) for i in idx if inputs[i].cost is not None)
        c1 = sum(inputs[i].cost(alloc[i]) for i in idx if inputs[i].cost is not None)
        costs = [inputs[i].cost for i in idx if inputs[i].cost is not None]
        per = "" if len(costs) <= 1 else f" per member (×{len(costs)})"
        rows.append((name, q, float(start[idx[0]]), float(alloc[idx[0]]), tuple(inputs[idx[0]].bounds),
                     float(c0), float(c1), tuple(inputs[i].name for i in idx),
                     (describe_cost(costs[0], q) + per) if costs else "—"))
    return rows


def _contribution_shares(study: Study, model: RigModel, inputs, main: _Main) -> dict:
    """Per mode, each design variable's share of the gap variance at the allocation, from the
    linear pose errors of the axial gap."""
    surrogate = main.surrogate if main.surrogate is not None else linear_pose_surrogate(model, inputs)
    alloc = np.array([main.result.tolerances[i.name] for i in inputs])
    radius = float(study.scenario.circle.radius)
    return dict(zip(study.allocation.modes, _contributions(surrogate, inputs, alloc, _variables(inputs), radius),
                    strict=True))


def _tradeoff_points(backend, jobs: list, progress, n_steps: int) -> list[TradeoffPoint]:
    """The trade-off points, one job per mode and target on ``backend`` (the study, the same
    object in every job, travels once), in job order."""
    points = []
    if not jobs:
        return points
    with closing(backend.map_ordered(tradeoff_point, jobs)) as done:
        for point in done:  # in job order
            points.append(point)
            if progress is not None:
                progress("allocations", 1, n_steps)
    return points
