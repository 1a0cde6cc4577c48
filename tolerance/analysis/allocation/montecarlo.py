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
constraint on the CRN (2·V model calls per gradient). SLSQP stops at its own tolerance
or when the iterates stall (cost within 1e-9 relative and log-tolerances within 1e-6 over
3 iterations; SLSQP can dither on the piecewise-smooth CRN constraint). If it ends
slightly infeasible, the design tolerances are scaled down uniformly onto the constraint
(recorded in the note).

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
from .problem import build_problem
from .sampling import crn_draws, input_values, resolve_seed, unit_deviations

__all__ = ["CRN", "crn_target", "MonteCarloSolution", "optimise_crn", "feasible_scale", "crn_rate", "crn_std",
           "DEFAULT_SAMPLES", "FD_LOG_STEP", "CHUNK"]

DEFAULT_SAMPLES = 50_000  #: CRN rows of the optimiser
FD_LOG_STEP = 1e-4  #: central-difference step of the CRN constraint, in log-tolerance
CHUNK = 65_536  #: rows per model call
SLSQP_FTOL = 1e-9  #: SLSQP's stopping tolerance on the cost relative to the start cost
STALL_ITERATIONS, STALL_COST, STALL_STEP = 3, 1e-9, 1e-6  #: stop when the iterates stall (relative cost, log step)


class CRN:
    """The common random numbers of one allocation and the requirement on them."""

    def __init__(self, model, problem, requirement, y0, *, samples: int, seed: int, chunk: int = CHUNK, draws=None):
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
        self.samples, self.seed, self.chunk = int(samples), int(seed), int(chunk)
        z = crn_draws(self.seed, self.samples, problem.dim) if draws is None else draws
        self.W = unit_deviations(problem, z)
        self.columns = np.asarray(y0).shape[0]
        self.scale = exceedance_scale(requirement, y0) if requirement.kind != "std" else None
        self.evaluations = 0
        self._last = (None, None)

    def outputs(self, t) -> np.ndarray:
        """(N, m) model outputs on the CRN for (D,) tolerances ``t`` (the last call is cached)."""
        t = np.asarray(t, dtype=float)
        key = t.tobytes()
        if self._last[0] == key:
            return self._last[1]
        parts = []
        for a in range(0, self.samples, self.chunk):
            X = input_values(self.problem, t, self.W[a:a + self.chunk])
            self.evaluations += 1
            try:
                parts.append(evaluate(self.model, X, self.problem.names, columns=self.columns))
            except AllocationError as e:
                at = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.problem.names, t, strict=True))
                raise AllocationError(f"{e} on the CRN draws at tolerances {at}; bounds that keep the model "
                                      f"defined avoid this") from None
        Y = parts[0] if len(parts) == 1 else np.vstack(parts)
        self._last = (key, Y)
        return Y

    def measure(self, t) -> np.ndarray:
        """(m,) fraction inside the limits (rate/limits requirement) or std (std_max)."""
        Y = self.outputs(t)
        return Y.std(axis=0, ddof=1) if self.requirement.kind == "std" else inside_fraction(Y, self.requirement)

    def constraint(self, t, target: float) -> np.ndarray:
        """(m,) constraint values, ≥ 0 where the CRN sample meets ``target``."""
        Y = self.outputs(t)
        if self.requirement.kind == "std":
            return 1.0 - Y.std(axis=0, ddof=1) / target
        return -smooth_quantile(exceedance(Y, self.requirement, self.scale), target)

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


def optimise_crn(crn: CRN, target: float, x_start, *, maxiter: int = 200) -> MonteCarloSolution:
    """Minimise the cost subject to the CRN constraint (see the module docstring)."""
    from scipy.optimize import minimize

    problem = crn.problem
    _infeasible(crn, problem, target)
    lo = np.log(np.asarray(problem.lower, dtype=float))
    hi = np.log(np.asarray(problem.search_upper, dtype=float))
    y0 = np.clip(np.log(np.asarray(x_start, dtype=float)), lo, hi)
    c0 = problem.cost(np.exp(y0))

    def g(y):
        return crn.constraint(problem.tolerances(np.exp(y)), target)

    def g_jac(y):
        J = np.empty((crn.columns, y.size))
        for v in range(y.size):
            up, down = y.copy(), y.copy()
            up[v] += FD_LOG_STEP
            down[v] -= FD_LOG_STEP
            J[:, v] = (g(up) - g(down)) / (2 * FD_LOG_STEP)
        return J

    history: list[tuple[float, np.ndarray]] = []

    def stall(y):
        # SLSQP can dither at ~1e-9 around the piecewise-smooth CRN constraint; stop when the iterates stall
        history.append((problem.cost(np.exp(y)), y.copy()))
        if len(history) > STALL_ITERATIONS:
            c_ref, y_ref = history[-1 - STALL_ITERATIONS]
            if (abs(history[-1][0] - c_ref) <= STALL_COST * abs(c_ref)
                    and float(np.max(np.abs(y - y_ref))) <= STALL_STEP):
                raise StopIteration

    try:
        res = minimize(lambda y: problem.cost(np.exp(y)) / c0, y0,
                       jac=lambda y: problem.cost_gradient(np.exp(y)) * np.exp(y) / c0,
                       constraints=[{"type": "ineq", "fun": g, "jac": g_jac}], bounds=list(zip(lo, hi, strict=True)),
                       method="SLSQP", options={"maxiter": int(maxiter), "ftol": SLSQP_FTOL}, callback=stall)
        y, nit, success, message = np.clip(res.x, lo, hi), int(res.nit), bool(res.success), str(res.message)
    except StopIteration:  # an older SciPy (1.13) lets the callback's StopIteration out of SLSQP: the stalled iterate
        y, nit, success, message = np.clip(history[-1][1], lo, hi), len(history), False, "StopIteration"
    stalled = "StopIteration" in message
    notes = [] if success else [
        f"SLSQP stopped after {nit} iterations: the cost and tolerances changed by less than "
        f"{STALL_COST:g} and {STALL_STEP:g} (log) over {STALL_ITERATIONS} iterations" if stalled
        else f"SLSQP: {message}"]
    if np.min(g(y)) < 0:
        # restore feasibility: scale every design tolerance down (clipped at the lower bounds)
        def worst(u):
            return float(np.min(g(np.clip(y + u, lo, hi))))

        a = -0.01
        while worst(a) < 0 and a > -50:
            a *= 2
        u = feasible_scale(worst, a, 0.0)
        notes.append(f"SLSQP ended {-np.min(g(y)):.2g} outside the CRN constraint; tolerances scaled by exp({u:.3g})")
        y = np.clip(y + u, lo, hi)
    x = np.exp(y)
    return MonteCarloSolution(x=x, iterations=nit, evaluations=crn.evaluations, target=float(target),
                              measure=crn.measure(problem.tolerances(x)), note="; ".join(notes))


def _crn_measure(model, inputs, requirement, tolerances, samples, seed, fixed, draws):
    problem = build_problem(inputs, fixed, allocation=False)
    t = problem.tolerances_from_mapping(tolerances or {})
    lin = linearise(model, problem)
    crn = CRN(model, problem, requirement, lin.y0, samples=samples, seed=resolve_seed(seed), draws=draws)
    m = crn.measure(t)
    return float(m[0]) if lin.single else tuple(float(v) for v in m)


def crn_rate(model, inputs, requirement, tolerances=None, *, samples: int = DEFAULT_SAMPLES, seed: int = 0,
             fixed=(), draws=None):
    """Fraction of the CRN rows inside the requirement's limits for the given tolerances.

    ``tolerances``: {input or group name: tolerance} overriding the inputs' tolerances
    (default: the inputs' own). The draws are those :func:`allocate` uses with the same
    ``samples`` and ``seed`` (``sampling.crn_draws``), or ``draws``: your own (N, D)
    standard normals. A float for a one-output model, else a tuple per output column.
    """
    if not isinstance(requirement, Requirement) or requirement.kind == "std":
        raise AllocationError("crn_rate needs a Requirement with limits; use crn_std for std_max")
    return _crn_measure(model, inputs, requirement, tolerances, samples, seed, fixed, draws)


def crn_std(model, inputs, tolerances=None, *, samples: int = DEFAULT_SAMPLES, seed: int = 0, fixed=(), draws=None):
    """Output standard deviation (ddof = 1) on the CRN rows for the given tolerances (see :func:`crn_rate`)."""
    return _crn_measure(model, inputs, Requirement(std_max=1.0), tolerances, samples, seed, fixed, draws)
