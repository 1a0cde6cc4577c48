"""The entry points: :func:`allocate` and the trade-off curve :func:`tradeoff`."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ...errors import AllocationArgumentError, AllocationError, InfeasibleRequirementError
from ...limits import CRN_SAMPLES, TARGETS, VERIFY_SAMPLES
from ...simulation.execution import ExecutionOptions
from .baseline import crn_baseline, linear_baseline
from .inputs import check_requirement
from .linear import linear_constraint, solve_linear
from .model import linearise
from .montecarlo import CRN, DEFAULT_SAMPLES, crn_target, optimise_crn
from .problem import build_problem
from .result import AllocationResult
from .sampling import resolve_seed, verification_seed
from .settings import AllocationSettings
from .values import real_number
from .verify import DEFAULT_VERIFY_SAMPLES, check_sendable, verify_tolerances, worker_model

__all__ = ["allocate", "tradeoff"]


def _per_input(A: np.ndarray, single: bool) -> tuple:
    if single:
        return tuple(float(v) for v in A[0])
    return tuple(tuple(float(v) for v in A[:, i]) for i in range(A.shape[1]))


def _contributions(A: np.ndarray, sigma: np.ndarray, single: bool) -> tuple:
    var = (A * sigma) ** 2
    tot = var.sum(axis=1, keepdims=True)
    share = np.divide(var, tot, out=np.zeros_like(var), where=tot > 0)
    return _per_input(share, single)


def allocate(model, inputs, requirement, method: str = "rss", *, samples: int = DEFAULT_SAMPLES, seed=None,
             verify: bool = True, verify_samples: int = DEFAULT_VERIFY_SAMPLES,
             settings: AllocationSettings | None = None,
             execution: ExecutionOptions | None = None) -> AllocationResult:
    """Allocate the design tolerances of ``inputs`` at least cost so that ``model`` meets ``requirement``.

    ``method``: ``"rss"`` or ``"worst_case"`` (the model linearised at the nominals) or
    ``"monte_carlo"`` (optimisation on ``samples`` common random numbers, from the RSS
    answer, at an internal target stricter than the requirement by ``settings.margin``).
    ``seed`` (None: a fresh one, recorded) makes the CRN draws; the verification
    (``verify``; ``verify_samples`` fresh rows) uses ``settings.verify_seed``, by default
    derived from ``seed``. ``settings`` (:class:`~.settings.AllocationSettings`) holds the
    rest: the optimiser's ``start``, ``margin`` and ``maxiter``, the ``baseline`` (the
    cheapest uniform scaling, computed by default), ``on_infeasible`` (``"raise"`` an
    :class:`~tolerance.errors.InfeasibleRequirementError` by default, or ``"return"`` a
    result with ``feasible=False``), input names held ``fixed`` and the rows per model call.

    Where the verification's model evaluations run (docs/cluster.md): ``execution``
    (:class:`~tolerance.simulation.execution.ExecutionOptions`): ``workers`` local processes,
    a Dask cluster (``cluster`` or ``client``), or an open ``backend`` (left open); its other
    fields do not apply (an :class:`~tolerance.errors.ArgumentError` if given). It is
    opened before any work (an unreachable cluster is a :class:`~tolerance.errors.ClusterError`);
    the model must then be picklable (Dask: by cloudpickle); a model with a ``for_workers()``
    method has the workers evaluate what it returns (the rig model: its single-threaded
    kernel). The optimiser's CRN evaluations stay in this process. None of these changes a number.
    """
    execution = ExecutionOptions.of(execution)
    execution.refuse_unused(("engine", "threads", "chunk_size", "max_memory", "progress"),
                            "allocate (the model is a function; settings.chunk sets its rows per call)")
    settings = AllocationSettings.of(settings)
    req = check_requirement(requirement, method)
    if not callable(model):
        raise AllocationError(f"model must be callable (model(X) -> outputs); got {model!r}")
    samples = CRN_SAMPLES.check("samples", samples, AllocationArgumentError)
    verify_samples = VERIFY_SAMPLES.check("verify_samples", verify_samples, AllocationArgumentError)
    problem = build_problem(inputs, settings.fixed)
    seed = resolve_seed(seed)
    vseed = verification_seed(seed) if settings.verify_seed is None else resolve_seed(settings.verify_seed)
    with execution.opened() as backend:  # reached before any work
        check_sendable(worker_model(model), backend if verify else None)
        return _allocate(model, problem, req, method, samples, seed, verify, verify_samples, vseed, settings, backend)


def _allocate(model, problem, req, method, samples, seed, verify, verify_samples, vseed, settings: AllocationSettings,
              backend) -> AllocationResult:
    """:func:`allocate` of a built problem, its verification on ``backend``."""
    chunk, start, margin = settings.chunk, settings.start, settings.margin
    lin = linearise(model, problem)
    notes: list[str] = []
    feasible, best, base = True, None, None
    target = how = crn_measure = used_samples = None
    evaluations = 1
    try:
        if method in ("rss", "worst_case"):
            lc = None
            lc = linear_constraint(problem, lin, req, method)
            sol = solve_linear(problem, lc)
            x, solver, iterations = sol.x, sol.solver, sol.iterations
            if sol.note:
                notes.append(sol.note)
        else:
            crn = CRN(model, problem, req, lin.y0, samples=samples, seed=seed, chunk=chunk)
            used_samples = crn.samples
            if start == "given":
                x_start = np.asarray(problem.var_start, dtype=float)
                notes.append("started from the start tolerances")
            elif start == "upper":
                x_start = np.asarray(problem.search_upper, dtype=float)
                notes.append("started from the upper bounds (the loosest tolerances allowed)")
            else:
                try:
                    x_start = solve_linear(problem, linear_constraint(problem, lin, req, "rss")).x
                except AllocationError as e:
                    x_start = np.asarray(problem.var_start, dtype=float)
                    notes.append(f"started from the start tolerances (the RSS answer does not exist: {e})")
            target, how = crn_target(crn, problem.tolerances(x_start), margin, verify_samples)
            sol = optimise_crn(crn, target, x_start, maxiter=settings.maxiter)
            x, solver, iterations = sol.x, "crn slsqp", sol.iterations
            evaluations += sol.evaluations
            m = sol.measure
            crn_measure = float(m[0]) if lin.single else tuple(float(v) for v in m)
            if sol.note:
                notes.append(sol.note)
    except InfeasibleRequirementError as e:
        if settings.on_infeasible in (None, "raise"):
            raise
        x, solver, iterations = np.asarray(problem.lower, dtype=float), "none", 0
        feasible, best = False, e.best
        notes.append(str(e))
    if settings.baseline:
        if method == "monte_carlo" and target is not None:
            base = crn_baseline(crn, target)
        elif method != "monte_carlo" and lc is not None:
            base = linear_baseline(problem, lc)
    t = problem.tolerances(x)
    verified = None
    if verify:
        verified = verify_tolerances(model, problem, req, t, samples=verify_samples, seed=vseed, chunk=chunk,
                                     backend=backend)
    roles = tuple("fixed" if problem.var_of[i] < 0 else (f"group {inp.group}" if inp.group else "design")
                  for i, inp in enumerate(problem.inputs))
    y0 = float(lin.y0[0]) if lin.single else tuple(float(v) for v in lin.y0)
    return AllocationResult(
        method=method, solver=solver, requirement=req, inputs=problem.inputs, roles=roles,
        values=tuple(float(v) for v in t), input_costs=tuple(problem.input_costs(t)),
        cost=problem.cost(x), start_cost=problem.cost(problem.var_start), iterations=int(iterations),
        evaluations=int(evaluations), feasible=feasible, best_reachable=best, baseline=base,
        sensitivity_values=_per_input(np.asarray(lin.A), lin.single),
        contribution_values=_contributions(np.asarray(lin.A), problem.sigma(t), lin.single),
        nominal_output=y0, linearisation=lin.source, seed=seed, samples=used_samples, target=target, margin=how,
        crn_measure=crn_measure, verified=verified, notes=tuple(notes),
    )


def tradeoff(model, inputs, requirement, targets=(0.9, 0.95, 0.99), method: str = "monte_carlo", **options):
    """One allocation per target (a rate, or std_max for a std requirement), same seed and draws.

    Returns a list of :class:`AllocationResult` in the order of ``targets``; an
    infeasible target gives a result with ``feasible=False`` (unless ``settings`` says
    ``on_infeasible="raise"``). ``options`` are those of :func:`allocate`; its
    ``execution`` (workers, cluster, client) is opened once for all the targets.
    """
    settings = AllocationSettings.of(options.get("settings"))
    if settings.on_infeasible is None:
        options["settings"] = replace(settings, on_infeasible="return")
    options["seed"] = resolve_seed(options.get("seed"))
    execution = ExecutionOptions.of(options.get("execution"))
    check_requirement(requirement, method)
    if isinstance(targets, (int, float, str, bytes)):
        targets = [targets]  # one target (a string is then refused as not a number)
    targets = TARGETS.check("targets", targets, AllocationArgumentError)
    for t in targets:
        real_number("targets", t)
    with execution.opened() as backend:
        options["execution"] = execution.on(backend)
        return [allocate(model, inputs, requirement.with_target(float(t)), method, **options) for t in targets]
