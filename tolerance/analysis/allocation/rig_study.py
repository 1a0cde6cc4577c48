"""Tolerance allocation of a study's rig: :func:`run_allocation` → :class:`RigAllocation` (methods §10.2–§10.4).

The optimiser works on the rig's linear-pose surrogate (:class:`LinearPoseSurrogate`,
common random numbers); the docking model itself, on the compiled engine, checks the
allocation on the same draws (a shortfall of the surrogate raises the surrogate's
target and the allocation is repeated: :mod:`.rig_optimise`), verifies it on fresh dockings, and
verifies the baseline and every point of the trade-off (:mod:`.rig_tradeoff`). With
``optimiser = "engine"`` the optimiser evaluates the docking model directly (slower, no surrogate).

The result can be signed only if the optimiser converged (:mod:`.convergence`; it restarts from its
best point while it has not), its tolerances are drawing values when the study asks
(``[allocation.drawing]``, :mod:`.drawing`; the rounded set is what is verified), and every design
variable that ends at a bound says why (:mod:`.binding`, :mod:`.rig_variables`). The verdict is PASS
only when the verification shows the target *and* the optimiser converged.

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
from dataclasses import dataclass, field

import numpy as np

from ...errors import (
    AllocationError,
    ArgumentError,
    InfeasibleRequirementError,
    StudyFileError,
    UnconfirmableRateError,
)
from ...limits import CRN_SAMPLES, TARGETS, VERIFY_SAMPLES, shown
from ...simulation.engines import resolve_engine, resolve_threads
from ...simulation.execution import ExecutionOptions
from ...simulation.memory import check_memory, design_bytes
from ...study.spec import Study
from ...study.study_file import load_study
from ..provenance import Clock, choose_seed, provenance
from .blas import blas_threads
from .criteria import crn_rate_target
from .result import AllocationResult
from .rig import (
    RigModel,
    display_unit,
    linear_pose_surrogate,
    rig_drawing,
    rig_model,
    rig_requirement,
)
from .rig_optimise import RigSearch, optimise_rig, optimum
from .rig_tradeoff import (
    TradeoffJob,
    TradeoffPoint,
    headline_point,
    marginal_costs,
    pareto,
    run_tradeoff,
)
from .rig_variables import (
    VariableRow,
    design_variables,
    display_value,
    requirement_names,
    unconstrained_warning,
    variable_rows,
)
from .sampling import verification_seed
from .values import not_a_number
from .verify import VERIFY_CHUNK, Verification, verify

__all__ = ["run_allocation", "RigAllocation", "TradeoffPoint", "verdict"]


def verdict(verification: Verification, result: AllocationResult) -> tuple[bool, str]:
    """(passed, why): PASS needs the verification to show the target, the optimiser to have converged
    and the tolerances to be the drawing values asked for."""
    if not result.converged:
        c = result.convergence
        return False, (f"the optimiser did not converge ({c.describe() if c is not None else 'no record'}), so the "
                       "tolerances are not shown to be least-cost")
    if result.drawing is not None and not result.drawing.rounded:
        return False, f"the tolerances are not all drawing values ({result.drawing.note})"
    if not verification.passed:
        return False, "the fresh Monte Carlo does not show the target"
    return True, "the verification shows the target and the optimiser converged"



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
    variables: tuple[VariableRow, ...]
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
        return {v.name: v.allocated for v in self.variables}

    @property
    def passed(self) -> bool:
        """PASS: the verification shows the target and the optimiser converged (:func:`verdict`)."""
        return verdict(self.verification, self.result)[0]

    def to_dict(self) -> dict:
        """The JSON-safe ``allocation.json`` content (schema: docs/results-schema.md)."""
        st = self.study
        spec = st.allocation
        v = self.verification
        base = self.result.baseline
        bv = self.baseline_verification
        quantity = {row.name: row.quantity for row in self.variables}
        passed, why = verdict(v, self.result)

        def tol(value, q):
            return {"value": display_value(value, q), "unit": display_unit(q)[0]}

        flags = pareto(list(self.tradeoff))
        d = {
            "kind": "allocation",
            "study": {"name": st.name, "title": st.title, "description": st.description},
            "method": self.result.method,
            "optimiser": self.optimiser,
            "modes": list(self.modes),
            "target": self.target,
            "threshold_mm": st.threshold,
            "confidence": spec.confidence,
            "seed": self.seed,
            "verdict": {"passed": passed, "reason": why},
            "cost": self.result.cost,
            "start_cost": self.result.start_cost,
            "cost_note": spec.cost_note,
            "cost_unit": spec.cost_unit,
            "cost_model": _cost_model(self.variables),
            "feasible": self.result.feasible,
            "convergence": {**self.result.convergence.to_dict(), "text": self.result.convergence.describe(),
                            "short": self.result.convergence.short()},
            "drawing": _drawing(spec, self.result),
            "warnings": [w for w in (unconstrained_warning(list(self.variables)),) if w],
            "tolerances": {row.name: tol(row.allocated, row.quantity) for row in self.variables},
            "variables": [row.to_dict() for row in self.variables],
            "constraints": _constraints(self.modes, self.result),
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
            "tradeoff": [{**p.to_dict(), "pareto": f,
                          "tolerances": {n: tol(val, quantity[n]) for n, val in p.tolerances.items() if n in quantity}}
                         for p, f in zip(self.tradeoff, flags, strict=True)],
            "marginal_costs": marginal_costs(list(self.tradeoff)),
            "settings": dataclasses.asdict(spec),
            "timing_s": self.timing,
            "provenance": self.provenance,
        }
        return d

    def to_frame(self):
        """One row per design variable: start and allocated tolerance (µm or ″), change, cost."""
        import pandas as pd

        keep = ("name", "quantity", "unit", "cost_model", "start", "allocated", "bounds", "cost_start", "cost",
                "change_pct", "unrounded", "direction", "at_bound", "bound_reason")
        return pd.DataFrame([{k: row[k] for k in keep} for row in self.to_dict()["variables"]])

    def summary(self):
        """Allocated against start tolerances, cost, baseline, verification and trade-off (:class:`~tolerance.summaries.Summary`)."""
        from ...summaries.allocation import allocation_summary

        return allocation_summary(self.to_dict())


def _cost_model(rows) -> str:
    """The cost model in words: its law and the variables' coefficients are in the table."""
    kinds = {r.cost_model.split(" (t in")[0].split(" per member")[0] for r in rows}
    recip = all("/t" in k and "exp" not in k and "^" not in k for k in kinds)
    law = "reciprocal, C = A + B/t per tolerance" if recip else "per tolerance, as the table gives"
    return f"{law} (t in µm or ″); the total is the sum over the design variables"


def _drawing(spec, result: AllocationResult) -> dict | None:
    """The rounding to drawing values of the result (None: the study asks for none)."""
    if spec.drawing is None or result.drawing is None:
        return None
    d = result.drawing
    rule = (f"ISO 3 preferred numbers {spec.drawing.series} (in µm and ″)" if spec.drawing.series else
            "multiples of " + ", ".join(f"{v:g} {u}" for u, v in spec.drawing.steps))
    return {"rule": rule, "cost_before": d.cost_before, "cost": d.cost, "moves_up": d.moves_up,
            "moves_down": d.moves_down, "rounded": d.rounded, "note": d.note}


def _constraints(modes, result: AllocationResult) -> list[dict]:
    """Per mode: the CRN constraint at the optimiser's solution, active or not, and its multiplier."""
    names = requirement_names(modes)
    measure = result.crn_measure if isinstance(result.crn_measure, tuple) else (result.crn_measure,)
    return [{"mode": m, "requirement": names[c.output], "value": c.value, "active": c.active,
             "multiplier": c.multiplier, "crn_rate": measure[c.output] if c.output < len(measure) else None}
            for m, c in zip(modes, result.constraints, strict=False)]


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
    drawing = rig_drawing(study, model, inputs)
    if optimiser == "surrogate" and study.options.gap != "axial":
        raise StudyFileError(study.path or "<study>", "model.gap",
                             'the allocation surrogate needs the axial gap; got "distance" (use --optimiser engine)')
    spec = study.allocation
    clock = Clock()
    seed, seed_source = choose_seed(seed, spec.seed, "allocation", study.seed)
    samples, verify_samples, targets = _sizes(spec, samples, verify_samples, targets)
    _check_memory(spec, len(inputs), samples, verify_samples, execution)
    requirement = rig_requirement(study)
    sizes = _Sizes(samples, verify_samples, verify_samples, verification_seed(seed))
    _check_shown(study, sizes, targets if tradeoff else ())
    used_engine = resolve_engine(study.options, execution.engine, study.rig)
    threads = resolve_threads(used_engine)  # this process: the threaded kernel
    search = RigSearch(optimiser=optimiser, method=spec.method, samples=samples, seed=int(seed),
                       verify_samples=verify_samples, maxiter=spec.maxiter, restarts=spec.restarts, start="upper",
                       drawing=drawing, baseline=True)
    pairs = [(mode, float(t)) for mode in spec.tradeoff_modes for t in targets] if tradeoff else []
    head = pairs.index((spec.modes[0], float(spec.target))) if len(spec.modes) == 1 and \
        (spec.modes[0], float(spec.target)) in pairs else None
    n_steps = 1 + len(pairs) - (head is not None)
    progress = execution.progress
    # spawn: this process runs the threaded (OpenMP) kernel before the jobs, and a fork after that is not safe
    with execution.opened(mp_context="spawn") as backend:
        job_threads = backend.kernel_threads(used_engine)  # a job's: 1 in a worker, else this process's
        backend_info = backend.describe()
        main = _allocation(study, model, inputs, requirement, sizes, search, backend, clock)
        if progress is not None:
            progress("allocations", 1, n_steps)
        rows = variable_rows(model, inputs, main.result)
        contrib = _contribution_shares(study, model, inputs, main) if study.options.gap == "axial" else {}
        t2 = clock.elapsed()
        import scipy.optimize  # noqa: F401 - SciPy's OpenBLAS is loaded (it is, after the optimiser)

        blas = blas_threads()  # the trade-off's jobs optimise on as many OpenBLAS threads as this process
        warm = optimum(main.result)
        names = tuple(r.name for r in rows)
        jobs = [TradeoffJob(mode, t, dataclasses.replace(search, start=warm, drawing=None, baseline=False),
                            sizes.vseed, execution.engine, job_threads, blas, names)
                for k, (mode, t) in enumerate(pairs) if k != head]
        headline = None if head is None else (head, headline_point(spec.modes[0], spec.target, main.result,
                                                                   main.verification, {r.name: r.allocated
                                                                                       for r in rows}))
        points = run_tradeoff(backend, study, jobs, progress, n_steps, headline)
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
        baseline_verification=main.baseline_verification, tradeoff=tuple(points), variables=tuple(rows),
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


def _allocation(study: Study, model: RigModel, inputs, requirement, sizes: _Sizes, search: RigSearch, backend,
                clock: Clock) -> _Main:
    """The allocation at the table's target, on the optimiser, then verified on fresh dockings
    (with more than one worker, in blocks on ``backend``: model.for_workers(), the single-threaded
    kernel), and its baseline verified too."""
    spec = study.allocation
    t0 = clock.elapsed()
    try:
        res, corrections, surrogate, build = optimise_rig(model, inputs, requirement, search)
    except InfeasibleRequirementError:
        raise
    except UnconfirmableRateError as exc:  # the CRN target, raised to correct the surrogate, is beyond them
        raise AllocationError(f"{study.path or '<study>'}: allocation.samples: {sizes.crn:,} CRN dockings are too "
                              f"few for the optimiser's corrected target ({exc}); raise --samples") from None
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


def _contribution_shares(study: Study, model: RigModel, inputs, main: _Main) -> dict:
    """Per mode, each design variable's share of the gap variance at the allocation, from the
    linear pose errors of the axial gap."""
    surrogate = main.surrogate if main.surrogate is not None else linear_pose_surrogate(model, inputs)
    alloc = np.array([main.result.tolerances[i.name] for i in inputs])
    radius = float(study.scenario.circle.radius)
    return dict(zip(study.allocation.modes, _contributions(surrogate, inputs, alloc, design_variables(inputs), radius),
                    strict=True))
