"""The entry points: :func:`allocate` and the trade-off curve :func:`tradeoff`.

An allocation is: solve (the linear methods, or the CRN optimiser with its restarts,
:mod:`.convergence`), round the solution to drawing values if asked (:mod:`.drawing`), say why each
variable that ends at a bound is there and which constraints bind (:mod:`.binding`, at the solution
before rounding), then compute the baseline and verify the result on fresh rows (:mod:`.verify`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...errors import AllocationArgumentError, AllocationError, InfeasibleRequirementError
from ...limits import CRN_SAMPLES, TARGETS, VERIFY_SAMPLES
from ...simulation.execution import ExecutionOptions
from .baseline import crn_baseline, linear_baseline
from .binding import bound_analysis, crn_gradient, linear_gradient
from .convergence import EXACT, Convergence
from .drawing import drawings_for, round_to_drawing
from .inputs import check_requirement
from .linear import linear_constraint, solve_linear
from .model import linearise
from .montecarlo import CRN, DEFAULT_SAMPLES, crn_target, optimise_crn
from .nonconforming import resolve_nan_policy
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
    rest: the optimiser's ``start``, ``margin``, ``maxiter`` and ``restarts``, the ``baseline``
    (the cheapest uniform scaling, computed by default), ``on_infeasible`` (``"raise"`` an
    :class:`~tolerance.errors.InfeasibleRequirementError` by default, or ``"return"`` a
    result with ``feasible=False``), input names held ``fixed``, ``nan_policy`` (a NaN or inf
    output is a nonconforming assembly, by default for a requirement with limits, or an error),
    the ``drawing`` values to round to and the rows per model call.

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
    job = _Job(method=method, samples=samples, seed=resolve_seed(seed), verify=verify, verify_samples=verify_samples,
               vseed=0, nan_policy=resolve_nan_policy(settings.nan_policy, req),
               drawings=tuple(drawings_for(problem, settings.drawing)))
    job = replace(job, vseed=verification_seed(job.seed) if settings.verify_seed is None
                  else resolve_seed(settings.verify_seed))
    with execution.opened() as backend:  # reached before any work
        check_sendable(worker_model(model), backend if verify else None)
        return _allocate(model, problem, req, job, settings, backend)


@dataclass(frozen=True)
class _Job:
    """What one allocation is asked besides its model, problem and settings (checked)."""

    method: str
    samples: int
    seed: int
    verify: bool
    verify_samples: int
    vseed: int
    nan_policy: str
    drawings: tuple


@dataclass
class _Solved:
    """A solution and what it was found with: the constraint g(x) (m,) and its derivatives."""

    x: np.ndarray
    solver: str
    convergence: Convergence
    notes: list
    g: object = None  #: x -> (m,) constraint values (≥ 0: met)
    gradient: object = None  #: x -> (G, se) of g in log-tolerance
    crn: CRN | None = None
    lc: object = None
    target: float | None = None
    how: str | None = None


def _start(problem, lin, req, start: str, notes: list) -> np.ndarray:
    """Where the Monte Carlo optimiser starts."""
    if isinstance(start, tuple):  # a warm start: {design variable: tolerance}
        x = np.asarray(problem.var_start, dtype=float).copy()
        for name, value in start:
            if name not in problem.var_names:
                raise AllocationError(f"start: {name!r} is not a design variable; they are {', '.join(problem.var_names)}")
            v = problem.var_names.index(name)
            if not (value > 0 and np.isfinite(value)):
                raise AllocationError(f"start: {name!r}: a tolerance must be finite and > 0; got {value!r}")
            x[v] = min(max(value, problem.lower[v]), problem.search_upper[v])
        notes.append("started from given tolerances")
        return x
    if start == "given":
        notes.append("started from the start tolerances")
        return np.asarray(problem.var_start, dtype=float)
    if start == "upper":
        notes.append("started from the upper bounds (the loosest tolerances allowed)")
        return np.asarray(problem.search_upper, dtype=float)
    try:
        return solve_linear(problem, linear_constraint(problem, lin, req, "rss")).x
    except AllocationError as e:
        notes.append(f"started from the start tolerances (the RSS answer does not exist: {e})")
        return np.asarray(problem.var_start, dtype=float)


def _solve(model, problem, lin, req, job: _Job, settings: AllocationSettings) -> _Solved:
    """The method's solution (InfeasibleRequirementError when the bounds cannot meet it)."""
    notes: list[str] = []
    if job.method in ("rss", "worst_case"):
        lc = linear_constraint(problem, lin, req, job.method)
        sol = solve_linear(problem, lc)
        if sol.note:
            notes.append(sol.note)
        conv = (Convergence.exact(sol.solver, sol.iterations) if sol.solver in EXACT else
                Convergence(converged=not sol.note, criterion="" if sol.note else "slsqp", status=None,
                            message=sol.note.removeprefix("SLSQP: "), iterations=sol.iterations))
        return _Solved(sol.x, sol.solver, conv, notes, g=lambda x: 1.0 - lc.total(x) / lc.limit,
                       gradient=lambda x: linear_gradient(lc, x), lc=lc)
    crn = CRN(model, problem, req, lin.y0, samples=job.samples, seed=job.seed, chunk=settings.chunk,
              nan_policy=job.nan_policy)
    x_start = _start(problem, lin, req, settings.start, notes)
    target, how = crn_target(crn, problem.tolerances(x_start), settings.margin, job.verify_samples)
    sol = optimise_crn(crn, target, x_start, maxiter=settings.maxiter, restarts=settings.restarts)
    return _Solved(sol.x, "crn slsqp", sol.convergence, notes,
                   g=lambda x: crn.constraint(problem.tolerances(x), target),
                   gradient=lambda x: crn_gradient(crn, target, x), crn=crn, target=target, how=how)


def _allocate(model, problem, req, job: _Job, settings: AllocationSettings, backend) -> AllocationResult:
    """:func:`allocate` of a built problem, its verification on ``backend``."""
    lin = linearise(model, problem)
    feasible, best, base, drawing, reasons, states = True, None, None, None, (), ()
    try:
        sol = _solve(model, problem, lin, req, job, settings)
    except InfeasibleRequirementError as e:
        if settings.on_infeasible in (None, "raise"):
            raise
        sol = _Solved(np.asarray(problem.lower, dtype=float), "none",
                      Convergence(False, "", None, "infeasible", 0), [str(e)])
        feasible, best = False, e.best
    x = sol.x
    if sol.g is not None:
        G, se = sol.gradient(x)
        reasons, states = bound_analysis(problem, x, G, se, np.asarray(sol.g(x)),
                                         upper=problem.search_upper if sol.crn is not None else problem.upper)
        if any(d is not None for d in job.drawings):
            x, drawing = round_to_drawing(problem, x, sol.g, job.drawings)
            if drawing.note:
                sol.notes.append(drawing.note)
    evaluations = 1 + (sol.crn.evaluations if sol.crn is not None else 0)  # the optimiser's, rounding included
    if settings.baseline:
        if sol.crn is not None:
            base = crn_baseline(sol.crn, sol.target)
        elif sol.lc is not None:
            base = linear_baseline(problem, sol.lc)
    t = problem.tolerances(x)
    crn_measure = nonconforming = None
    if sol.crn is not None:
        crn_measure = _per_output(sol.crn.measure(t), lin.single)
        if job.nan_policy == "nonconforming":
            nonconforming = _per_output(sol.crn.nonconforming(t), lin.single, int)
    verified = None
    if job.verify:
        verified = verify_tolerances(model, problem, req, t, samples=job.verify_samples, seed=job.vseed,
                                     chunk=settings.chunk, backend=backend, nan_policy=job.nan_policy)
    roles = tuple("fixed" if problem.var_of[i] < 0 else (f"group {inp.group}" if inp.group else "design")
                  for i, inp in enumerate(problem.inputs))
    return AllocationResult(
        method=job.method, solver=sol.solver, requirement=req, inputs=problem.inputs, roles=roles,
        values=tuple(float(v) for v in t), input_costs=tuple(problem.input_costs(t)),
        cost=problem.cost(x), start_cost=problem.cost(problem.var_start), iterations=int(sol.convergence.iterations),
        evaluations=evaluations, feasible=feasible, best_reachable=best,
        baseline=base, sensitivity_values=_per_input(np.asarray(lin.A), lin.single),
        contribution_values=_contributions(np.asarray(lin.A), problem.sigma(t), lin.single),
        nominal_output=_per_output(lin.y0, lin.single), linearisation=lin.source, seed=job.seed,
        samples=None if sol.crn is None else sol.crn.samples, target=sol.target, margin=sol.how,
        crn_measure=crn_measure, verified=verified, notes=tuple(sol.notes), convergence=sol.convergence,
        bound_reasons=reasons, constraints=states, drawing=drawing, nan_policy=job.nan_policy,
        nonconforming=nonconforming,
    )


def _per_output(values, single: bool, kind=float):
    """A float (one-output model) or a tuple per output column."""
    values = np.asarray(values)
    return kind(values[0]) if single else tuple(kind(v) for v in values)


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
