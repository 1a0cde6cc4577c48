"""The Monte Carlo method: optimisation on common random numbers (CRN).

The standard variates are drawn once (``sampling.crn_draws``: seeded, (samples, D));
for tolerances t the inputs are X = nominal + t·W (``sampling.unit_deviations``), the
model is evaluated and the requirement imposed on that one sample:

* rate: the Harrell–Davis ``target``-quantile of the normalised exceedance d
  (``criteria.exceedance``) must be ≤ 0, i.e. a fraction ≥ target of the CRN rows inside;
* std_max: the sample standard deviation (ddof = 1) must be ≤ target.

Because the draws are common, the constraint is a deterministic, continuous function of
the tolerances, even for non-smooth models (a max of chains). SciPy SLSQP minimises the
cost over log-tolerances (bounds: each variable's bounds, an infinite upper bound capped
at ``problem.SEARCH_CEILING`` × its start), from the RSS answer, with the analytic cost
gradient and central finite differences (step ``FD_LOG_STEP`` in log-tolerance) of the
constraint on the CRN (2·V model calls per gradient).

When it stops (:mod:`.convergence`). Every iterate is scaled onto the constraint when it lies
outside it (its free design tolerances, those below their upper bounds, by one factor, so that a
variable at its upper bound stays on it): a feasible point, and the run's result is the cheapest
of them. A run converges at SLSQP's own tolerance; when the iterates stall (cost within 1e-9
relative and log-tolerances within 1e-6 over 3 iterations); or when it has settled: the cheapest
feasible point has not improved by more than ``SETTLE_COST`` (relative) for ``SETTLE_ITERATIONS``
iterations and the last iterate lies within ``SETTLE_BAND`` of the constraint (SLSQP dithers about
the piecewise-smooth CRN constraint, whose finite-difference gradient is noisy, and its own test,
which wants the constraint met to its tolerance, may never pass). A run that reaches ``maxiter``
without converging is restarted from the cheapest feasible point so far, up to ``restarts``
times; the record says whether it converged in the end.

The target is stricter than the requirement by a margin (``criteria`` module
docstring), so that the verification at ``verify_samples`` can confirm the rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import AllocationArgumentError, AllocationError, InfeasibleRequirementError
from ...limits import CRN_SAMPLES
from ...simulation.memory import check_memory, design_bytes
from .convergence import SETTLE_BAND, SETTLE_COST, SETTLE_ITERATIONS, Convergence
from .criteria import (
    crn_rate_target,
    crn_std_target,
    exceedance,
    exceedance_scale,
    inside_fraction,
    smooth_quantile,
)
from .inputs import Requirement
from .model import evaluate, linearise
from .nonconforming import resolve_nan_policy
from .problem import build_problem
from .sampling import crn_draws, resolve_seed, unit_deviations

__all__ = ["CRN", "crn_target", "MonteCarloSolution", "optimise_crn", "feasible_scale", "crn_rate", "crn_std",
           "DEFAULT_SAMPLES", "FD_LOG_STEP", "CHUNK"]

DEFAULT_SAMPLES = 50_000  #: CRN rows of the optimiser
FD_LOG_STEP = 1e-4  #: central-difference step of the CRN constraint, in log-tolerance
CHUNK = 65_536  #: rows per model call
SLSQP_FTOL = 1e-9  #: SLSQP's stopping tolerance on the cost relative to the start cost
STALL_ITERATIONS, STALL_COST, STALL_STEP = 3, 1e-9, 1e-6  #: stop when the iterates stall (relative cost, log step)


class CRN:
    """The common random numbers of one allocation and the requirement on them."""

    def __init__(self, model, problem, requirement, y0, *, samples: int, seed: int, chunk: int = CHUNK, draws=None,
                 nan_policy: str = "raise"):
        if draws is not None:
            draws = np.array(draws, dtype=float)
            if draws.ndim != 2 or draws.shape[1] != problem.dim or not CRN_SAMPLES.holds(draws.shape[0]):
                raise AllocationError(f"draws must be an (N, {problem.dim}) array of standard normals with N "
                                      f"{CRN_SAMPLES.rule.removeprefix('must be ')}; got shape {draws.shape}")
            samples = draws.shape[0]
        samples = CRN_SAMPLES.check("samples", samples, AllocationArgumentError)
        if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
            raise AllocationError(f"chunk must be a positive integer; got {chunk!r}")
        if draws is None:  # the draws and their unit deviations, before NumPy is asked for them
            check_memory(design_bytes(samples, problem.dim, 2), limit=None,
                         what=f"the optimiser's {samples:,} CRN rows of {problem.dim} inputs",
                         options="use fewer samples")
        self.model, self.problem, self.requirement = model, problem, requirement
        self.nan_policy = nan_policy  #: "raise" or "nonconforming" (:mod:`.nonconforming`)
        self.samples, self.seed, self.chunk = int(samples), int(seed), int(chunk)
        z = crn_draws(self.seed, self.samples, problem.dim) if draws is None else draws
        self.W = unit_deviations(problem, z)
        self.columns = np.asarray(y0).shape[0]
        self.scale = exceedance_scale(requirement, y0) if requirement.kind != "std" else None
        self.evaluations = 0
        self._last = (None, None)
        self._rows = None

    def outputs(self, t) -> np.ndarray:
        """(N, m) model outputs on the CRN for (D,) tolerances ``t`` (the last call is cached)."""
        t = np.asarray(t, dtype=float)
        key = t.tobytes()
        if self._last[0] == key:
            return self._last[1]
        parts = []
        if self._rows is None:  # one buffer for the inputs of every call: a fresh 2 MB array a call costs more
            self._rows = np.empty((min(self.chunk, self.samples), self.problem.dim))
        for a in range(0, self.samples, self.chunk):
            W = self.W[a:a + self.chunk]
            X = self._rows[:W.shape[0]]
            np.multiply(W, t, out=X)
            X += np.asarray(self.problem.nominal)  # = sampling.input_values, bit for bit
            self.evaluations += 1
            try:
                Y = evaluate(self.model, X, self.problem.names, columns=self.columns, nan_policy=self.nan_policy)
            except AllocationError as e:
                at = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.problem.names, t, strict=True))
                raise AllocationError(f"{e} on the CRN draws at tolerances {at}; bounds that keep the model "
                                      f"defined avoid this") from None
            parts.append(Y.copy() if np.may_share_memory(Y, self._rows) else Y)  # a model may return a view of X
        Y = parts[0] if len(parts) == 1 else np.vstack(parts)
        self._last = (key, Y)
        return Y

    def measure(self, t) -> np.ndarray:
        """(m,) fraction inside the limits (rate/limits requirement) or std (std_max)."""
        Y = self.outputs(t)
        return Y.std(axis=0, ddof=1) if self.requirement.kind == "std" else inside_fraction(Y, self.requirement)

    def exceedances(self, t) -> np.ndarray:
        """(N, m) normalised exceedances d of the CRN rows (rate requirement; a nonconforming row ranks
        above every finite one, :func:`~.criteria.exceedance`)."""
        return exceedance(self.outputs(t), self.requirement, self.scale)

    def constraint(self, t, target: float) -> np.ndarray:
        """(m,) constraint values, ≥ 0 where the CRN sample meets ``target``."""
        if self.requirement.kind == "std":
            return 1.0 - self.outputs(t).std(axis=0, ddof=1) / target
        return -smooth_quantile(self.exceedances(t), target)

    def nonconforming(self, t) -> np.ndarray:
        """(m,) CRN rows whose output is NaN or inf (nonconforming assemblies)."""
        return (~np.isfinite(self.outputs(t))).sum(axis=0)

    def kurtosis(self, t) -> float:
        """Largest output kurtosis m4/m2² on the CRN (for the std margin)."""
        Y = self.outputs(t)
        c = Y - Y.mean(axis=0)
        m2 = (c**2).mean(axis=0)
        m4 = (c**4).mean(axis=0)
        return float(np.max(np.where(m2 > 0, m4 / np.where(m2 > 0, m2, 1.0) ** 2, 3.0)))


def crn_target(crn: CRN, t_start, margin, verify_samples: int) -> tuple[float, str]:
    """The internal target (rate or std) and how it was set."""
    req = crn.requirement
    if margin == "auto":
        if req.kind == "std":
            kurt = crn.kurtosis(t_start)
            return (crn_std_target(req.std_max, crn.samples, verify_samples, req.confidence, kurt),
                    f"auto: delta-method bounds at {crn.samples:,} CRN and {verify_samples:,} verification rows, "
                    f"kurtosis {kurt:.3g}")
        return (crn_rate_target(req.rate, crn.samples, verify_samples, req.confidence),
                f"auto: Wilson bounds at {crn.samples:,} CRN and {verify_samples:,} verification rows")
    try:
        m = float(margin)
    except (TypeError, ValueError):
        raise AllocationError(f"margin must be 'auto' or a number >= 0; got {margin!r}") from None
    if not (m >= 0 and math.isfinite(m)):
        raise AllocationError(f"margin must be 'auto' or a number >= 0; got {margin!r}")
    if req.kind == "std":
        if m >= 1:
            raise AllocationError(f"margin for std_max must be < 1 (target std_max·(1 − margin)); got {m:g}")
        return req.std_max * (1 - m), f"explicit: std_max·(1 − {m:g})"
    if req.rate + m >= 1:
        raise AllocationError(f"rate + margin must be < 1; got {req.rate:g} + {m:g}")
    return req.rate + m, f"explicit: rate + {m:g}"


def feasible_scale(g, a: float, b: float, tol: float = 1e-12) -> float:
    """The largest u in [a, b] with g(u) ≥ 0, given g(a) ≥ 0 > g(b) and g decreasing (root, then feasible side)."""
    from scipy.optimize import brentq

    u = brentq(g, a, b, xtol=tol)
    step = tol
    while g(u) < 0:
        u -= step
        step *= 2
        if u <= a:
            return a
    return u


@dataclass(frozen=True)
class MonteCarloSolution:
    x: np.ndarray  #: (V,) design values
    iterations: int
    evaluations: int
    target: float
    measure: np.ndarray  #: (m,) CRN rate or std at x
    convergence: Convergence
    note: str = ""


def _infeasible(crn: CRN, problem, target: float) -> None:
    t_lo = problem.tolerances(problem.lower)
    g = crn.constraint(t_lo, target)
    if np.all(g >= 0):
        return
    req = crn.requirement
    meas = crn.measure(t_lo)
    j = int(np.argmin(g))
    col = f" (output {j})" if meas.size > 1 else ""
    if req.kind == "std":
        msg = (f"requirement cannot be met (monte_carlo): with every design tolerance at its lower bound the std{col} "
               f"on {crn.samples:,} CRN rows is {meas[j]:.6g}, the target is {target:.6g} (std_max {req.std_max:g})")
        raise InfeasibleRequirementError(msg, measure="std", best=float(meas[j]), limit=req.std_max)
    extra = "" if meas[j] < req.rate else " (it meets the rate but not the margin the verification needs: use more samples or margin=0)"
    msg = (f"requirement cannot be met (monte_carlo): with every design tolerance at its lower bound the rate{col} "
           f"on {crn.samples:,} CRN rows is {meas[j]:.6g}, the target is {target:.6g} ({req.describe()}){extra}")
    raise InfeasibleRequirementError(msg, measure="rate", best=float(meas[j]), limit=req.rate)


@dataclass(frozen=True)
class _Run:
    """One SLSQP run: its cheapest feasible point (an iterate scaled onto the constraint, log-tolerances),
    how far that iterate lay outside and the log-factor u it was scaled by, its cost, the iterations,
    SciPy's status and message, and the convergence rule that stopped it ("" if none did)."""

    y: np.ndarray
    violation: float
    step: float
    cost: float
    iterations: int
    status: int | None
    message: str
    criterion: str


class _Search:
    """The CRN problem in log-tolerances as SLSQP sees it: the box, the scaled cost, the constraint."""

    def __init__(self, crn: CRN, target: float, c0: float):
        self.crn, self.target, self.c0 = crn, target, c0
        self.problem = crn.problem
        self.lo = np.log(np.asarray(self.problem.lower, dtype=float))
        self.hi = np.log(np.asarray(self.problem.search_upper, dtype=float))
        self._memo: dict[bytes, np.ndarray] = {}  # the constraint at SLSQP's iterates (not at the FD points)

    def cost(self, y) -> float:
        return self.problem.cost(np.exp(y))

    def g(self, y) -> np.ndarray:
        return self.crn.constraint(self.problem.tolerances(np.exp(y)), self.target)

    def g_at(self, y) -> np.ndarray:
        """The constraint at an iterate, remembered for the callback."""
        key = np.asarray(y, dtype=float).tobytes()
        if key not in self._memo:
            if len(self._memo) > 8:
                self._memo.clear()
            self._memo[key] = self.g(y)
        return self._memo[key]

    def g_jac(self, y) -> np.ndarray:
        J = np.empty((self.crn.columns, y.size))
        for v in range(y.size):
            up, down = y.copy(), y.copy()
            up[v] += FD_LOG_STEP
            down[v] -= FD_LOG_STEP
            J[:, v] = (self.g(up) - self.g(down)) / (2 * FD_LOG_STEP)
        return J

    def feasible(self, y) -> tuple[np.ndarray, float, float, float]:
        """``y`` scaled onto the constraint (:meth:`onto_constraint`): (y, violation of y, u, cost)."""
        y = np.clip(np.asarray(y, dtype=float), self.lo, self.hi)
        violation = max(0.0, -float(np.min(self.g_at(y))))
        z, u = self.onto_constraint(y) if violation > 0 else (y, 0.0)
        return z, violation, u, self.cost(z)

    def run(self, y0: np.ndarray, maxiter: int) -> _Run:
        """One SLSQP run from ``y0`` with the stall and settle rules (module docstring)."""
        from scipy.optimize import minimize

        ends: list[tuple[np.ndarray, float, float, float]] = []  # per iterate: feasible(y)
        raw: list[tuple[float, np.ndarray]] = []  # per iterate: (cost, y)
        stop = {"criterion": "", "best": None, "since": 0}  # best: index of the cheapest feasible point

        def watch(y):
            raw.append((self.cost(y), np.array(y, dtype=float)))
            ends.append(self.feasible(y))
            if len(raw) > STALL_ITERATIONS:
                c_ref, y_ref = raw[-1 - STALL_ITERATIONS]
                if abs(raw[-1][0] - c_ref) <= STALL_COST * abs(c_ref) and float(np.max(np.abs(y - y_ref))) <= STALL_STEP:
                    stop["criterion"] = "stalled"
                    raise StopIteration
            best = stop["best"]
            cost = ends[-1][3]
            if best is None or cost < ends[best][3]:
                stop["since"] = 0 if best is None or cost < ends[best][3] * (1 - SETTLE_COST) else stop["since"]
                stop["best"] = len(ends) - 1
            stop["since"] += 1
            near = abs(float(np.min(self.g_at(np.clip(y, self.lo, self.hi))))) <= SETTLE_BAND
            if stop["since"] > SETTLE_ITERATIONS and near:
                stop["criterion"] = "settled"
                raise StopIteration

        ends.append(self.feasible(y0))  # the start is a candidate too
        stop["best"] = 0
        try:
            res = minimize(lambda y: self.cost(y) / self.c0, y0,
                           jac=lambda y: self.problem.cost_gradient(np.exp(y)) * np.exp(y) / self.c0,
                           constraints=[{"type": "ineq", "fun": self.g_at, "jac": self.g_jac}],
                           bounds=list(zip(self.lo, self.hi, strict=True)), method="SLSQP",
                           options={"maxiter": int(maxiter), "ftol": SLSQP_FTOL}, callback=watch)
            nit, status, message = int(res.nit), int(res.status), str(res.message)
            criterion = stop["criterion"] or ("slsqp" if res.success else "")
            if not stop["criterion"]:
                ends.append(self.feasible(res.x))
        except StopIteration:  # an older SciPy (1.13) lets the callback's StopIteration out of SLSQP
            nit, status, message, criterion = len(raw), None, "StopIteration", stop["criterion"]
        y, violation, u, cost = min(ends, key=lambda e: e[3]) if criterion != "stalled" else ends[-1]
        return _Run(y, violation, u, cost, nit, status, message, criterion)

    def onto_constraint(self, y) -> tuple[np.ndarray, float]:
        """``y`` if it meets the constraint, else its free design tolerances (those below their upper
        bounds) scaled down by one factor exp(u) onto it; all of them if that cannot meet it: (y, u).
        (Every design tolerance at its lower bound meets it: :func:`_infeasible` checked.)"""
        if np.min(self.g(y)) >= 0:
            return y, 0.0
        free = y < self.hi - 1e-12
        for movable in ((free, np.ones_like(free)) if free.any() and not free.all() else (np.ones_like(free),)):
            def moved(u, movable=movable):
                z = y.copy()
                z[movable] = np.clip(y[movable] + u, self.lo[movable], self.hi[movable])
                return z

            def worst(u, moved=moved):
                return float(np.min(self.g(moved(u))))

            a = -0.01
            while worst(a) < 0 and a > -50:
                a *= 2
            if worst(a) >= 0:
                u = feasible_scale(worst, a, 0.0)
                return moved(u), float(u)
        return np.asarray(self.lo, dtype=float).copy(), float("-inf")  # not reached: the lower bounds meet it


def optimise_crn(crn: CRN, target: float, x_start, *, maxiter: int = 200, restarts: int = 0) -> MonteCarloSolution:
    """Minimise the cost subject to the CRN constraint (see the module docstring): SLSQP from ``x_start``,
    then, while it has not converged, up to ``restarts`` more runs of at most ``maxiter`` iterations each
    from the cheapest feasible point so far."""
    problem = crn.problem
    _infeasible(crn, problem, target)
    lo = np.log(np.asarray(problem.lower, dtype=float))
    hi = np.log(np.asarray(problem.search_upper, dtype=float))
    y = np.clip(np.log(np.asarray(x_start, dtype=float)), lo, hi)
    search = _Search(crn, target, problem.cost(np.exp(y)))
    best = None
    iterations = runs = 0
    for _ in range(int(restarts) + 1):
        run = search.run(y, maxiter)
        runs += 1
        iterations += run.iterations
        if best is None or run.cost < best.cost:
            best = run
        if run.criterion:
            break
        y = best.y
    conv = Convergence(converged=bool(run.criterion), criterion=run.criterion, status=run.status, message=run.message,
                       iterations=iterations, restarts=runs - 1, violation=best.violation, feasibility_step=best.step)
    x = np.exp(best.y)
    return MonteCarloSolution(x=x, iterations=iterations, evaluations=crn.evaluations, target=float(target),
                              measure=crn.measure(problem.tolerances(x)), convergence=conv)


def _crn_measure(model, inputs, requirement, tolerances, samples, seed, fixed, draws, nan_policy):
    problem = build_problem(inputs, fixed, allocation=False)
    t = problem.tolerances_from_mapping(tolerances or {})
    lin = linearise(model, problem)
    crn = CRN(model, problem, requirement, lin.y0, samples=samples, seed=resolve_seed(seed), draws=draws,
              nan_policy=resolve_nan_policy(nan_policy, requirement))
    m = crn.measure(t)
    return float(m[0]) if lin.single else tuple(float(v) for v in m)


def crn_rate(model, inputs, requirement, tolerances=None, *, samples: int = DEFAULT_SAMPLES, seed: int = 0,
             fixed=(), draws=None, nan_policy: str | None = None):
    """Fraction of the CRN rows inside the requirement's limits for the given tolerances.

    ``tolerances``: {input or group name: tolerance} overriding the inputs' tolerances
    (default: the inputs' own). The draws are those :func:`allocate` uses with the same
    ``samples`` and ``seed`` (``sampling.crn_draws``), or ``draws``: your own (N, D)
    standard normals. A float for a one-output model, else a tuple per output column.
    ``nan_policy`` as for :func:`allocate` (:mod:`.nonconforming`; default: a NaN or inf
    output is a row outside the limits).
    """
    if not isinstance(requirement, Requirement) or requirement.kind == "std":
        raise AllocationError("crn_rate needs a Requirement with limits; use crn_std for std_max")
    return _crn_measure(model, inputs, requirement, tolerances, samples, seed, fixed, draws, nan_policy)


def crn_std(model, inputs, tolerances=None, *, samples: int = DEFAULT_SAMPLES, seed: int = 0, fixed=(), draws=None):
    """Output standard deviation (ddof = 1) on the CRN rows for the given tolerances (see :func:`crn_rate`;
    a NaN or inf output is an error)."""
    return _crn_measure(model, inputs, Requirement(std_max=1.0), tolerances, samples, seed, fixed, draws, "raise")
