"""Why a design variable ends at a bound, and which constraints bind: :func:`bound_analysis`.

At the optimiser's solution (before any rounding to drawing values) the first-order optimality
(KKT) conditions of  min C(t)  s.t.  g_j(t) ≥ 0  read, in log-tolerances y = ln t,

    ∂C/∂y_v = Σ_j λ_j ∂g_j/∂y_v   (free v),      λ_j ≥ 0,  λ_j = 0 where g_j > 0,

with ∂C/∂y_v < 0 (a looser tolerance is cheaper) and ∂g_j/∂y_v ≤ 0. The multipliers λ_j are fitted by
non-negative least squares over the free variables and the constraints that are active (g_j ≤
``ACTIVE``). For a variable at a bound, ρ_v = Σ_j λ_j ∂g_j/∂y_v / (∂C/∂y_v) compares what the
requirements charge for loosening it with what loosening saves: ρ < 1 at an upper bound (the bound
holds it), ρ > 1 at a lower bound (the requirements would tighten it further).

A constraint *sees* a variable when its derivative stands out of the noise: |∂g_j/∂y_v| > ``Z_NOISE``
× its standard error and > ``RELATIVE_FLOOR`` × the largest |∂g_j/∂y|. Each variable at a bound gets
one of these reasons:

* ``"unconstrained"``: at its upper bound, and no active requirement sees it: no requirement
  constrains this input; its bound alone sets it (a warning of the report);
* ``"bound"``: at its upper bound, seen by an active requirement, but a looser tolerance would still
  pay (ρ < 1);
* ``"requirement"``: at its lower bound, seen by an active requirement that would tighten it further;
* ``"unexplained"``: at its lower bound although no active requirement sees it.

Derivatives. Linear methods: exact, from α of Eq. (65) (no noise). Monte Carlo: central differences
of the CRN constraint (step ``FD_LOG_STEP``), as the optimiser takes them; the standard error of a
rate constraint's derivative treats the Harrell–Davis quantile's derivative as the ω-weighted mean of
the rows' own exceedance derivatives (ordered at the solution): se² = Σω_k(δ_k − δ̄)² · Σω_k²; that of
a std constraint, the spread of the rows' terms of ∂s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .criteria import hd_weights, smooth_quantile
from .montecarlo import FD_LOG_STEP

__all__ = ["BoundReason", "ConstraintState", "bound_analysis", "crn_gradient", "linear_gradient", "at_bounds",
           "ACTIVE", "Z_NOISE", "RELATIVE_FLOOR", "BOUND_TOLERANCE", "REASONS"]

ACTIVE = 1e-3  #: a constraint with g_j ≤ this is active (normalised exceedance, or 1 − s/s*)
Z_NOISE = 3.0  #: a derivative within this many standard errors of 0 is noise
RELATIVE_FLOOR = 1e-9  #: ... and one below this fraction of the largest is round-off
BOUND_TOLERANCE = 1e-3  #: a variable within this (in log-tolerance, 0.1 %) of a bound is at it
REASONS = ("unconstrained", "bound", "requirement", "unexplained")


@dataclass(frozen=True)
class BoundReason:
    """Why one design variable ends at a bound (module docstring)."""

    name: str
    bound: str  #: "lower" or "upper"
    reason: str  #: one of REASONS
    outputs: tuple[int, ...]  #: the active constraints (output columns) that see it
    effect: tuple[float, ...]  #: ∂g_j/∂ln t per output column
    noise: tuple[float, ...]  #: its standard error
    price: float | None  #: ρ (None without a multiplier)

    def describe(self, outputs: list[str] | None = None) -> str:
        """One sentence; ``outputs`` names the output columns (default "output j", or "the requirement")."""
        def name(j):
            if outputs is not None:
                return outputs[j]
            return "the requirement" if len(self.effect) == 1 else f"the requirement on output {j}"

        seen = " and ".join(name(j) for j in self.outputs)
        rho = "" if self.price is None else f"{100 * self.price:.2g} %"
        if self.reason == "unconstrained":
            j = int(np.argmax(np.abs(self.effect))) if self.effect else 0
            if not self.effect or (self.effect[j] == 0 and self.noise[j] == 0):
                eff = "exactly zero"
            else:
                eff = (f"zero within the noise (∂g/∂ln t = {self.effect[j]:.2g} ± {self.noise[j]:.2g}, within "
                       f"{Z_NOISE:g} standard errors of 0)")
            return f"no requirement constrains this input: its effect on the requirement is {eff}; its upper bound sets it"
        if self.reason == "bound":
            return (f"held by its upper bound: {seen} sees it, but a looser tolerance would still pay"
                    + (f" (loosening it costs the requirement {rho} of what it saves)" if rho else ""))
        if self.reason == "requirement":
            return (f"{seen} binds it at its lower bound: a tighter tolerance would still pay"
                    + (f" (tightening it is worth {rho} of what it costs)" if rho else ""))
        return "at its lower bound although no requirement sees it within the noise (check convergence)"

    def to_dict(self, outputs: list[str] | None = None) -> dict:
        return {"name": self.name, "bound": self.bound, "reason": self.reason, "outputs": list(self.outputs),
                "effect": list(self.effect), "noise": list(self.noise), "price": self.price,
                "text": self.describe(outputs)}


@dataclass(frozen=True)
class ConstraintState:
    """One constraint (output column) at the solution: its value g_j, active or not, its multiplier
    λ_j (cost units per unit of g_j: the optimiser's marginal cost of the constraint)."""

    output: int
    value: float
    active: bool
    multiplier: float

    def to_dict(self) -> dict:
        return {"output": self.output, "value": self.value, "active": self.active, "multiplier": self.multiplier}


def at_bounds(x, lower, upper) -> np.ndarray:
    """Per design variable: "lower", "upper" or "" (within ``BOUND_TOLERANCE`` in log-tolerance)."""
    y = np.log(np.asarray(x, dtype=float))
    lo, hi = np.log(np.asarray(lower, dtype=float)), np.log(np.asarray(upper, dtype=float))
    out = np.full(y.shape, "", dtype=object)
    out[y <= lo + BOUND_TOLERANCE] = "lower"
    out[y >= hi - BOUND_TOLERANCE] = "upper"
    return out


def linear_gradient(lc, x) -> tuple[np.ndarray, np.ndarray]:
    """∂g_j/∂ln x_v (m, V) of the linear constraint g_j = 1 − (Σ α x^q + fixed)/limit, and a zero noise."""
    x = np.asarray(x, dtype=float)
    G = -(lc.alpha * lc.q * x[None, :] ** lc.q) / lc.limit[:, None]
    return G, np.zeros_like(G)


def crn_gradient(crn, target: float, x) -> tuple[np.ndarray, np.ndarray]:
    """∂g_j/∂ln x_v (m, V) of the CRN constraint at design values ``x``, and its standard error."""
    problem = crn.problem
    y = np.log(np.asarray(x, dtype=float))
    t = lambda z: problem.tolerances(np.exp(z))  # noqa: E731
    std = crn.requirement.kind == "std"
    base = crn.outputs(t(y)).copy() if std else crn.exceedances(t(y)).copy()
    n, m = base.shape
    G = np.empty((m, y.size))
    se = np.empty((m, y.size))
    if std:
        centred = base - base.mean(axis=0)
        s = base.std(axis=0, ddof=1)
    else:
        j0, w = hd_weights(n, float(target))
        order = np.argsort(base, axis=0, kind="stable")[j0:j0 + w.size]  # the rows the quantile weighs
    for v in range(y.size):
        up, down = y.copy(), y.copy()
        up[v] += FD_LOG_STEP
        down[v] -= FD_LOG_STEP
        if std:
            y_up, y_down = crn.outputs(t(up)).copy(), crn.outputs(t(down))
            G[:, v] = -(y_up.std(axis=0, ddof=1) - y_down.std(axis=0, ddof=1)) / (2 * FD_LOG_STEP * target)
            terms = centred * (y_up - y_down) / (2 * FD_LOG_STEP) / np.where(s > 0, s, 1.0)
            se[:, v] = terms.std(axis=0, ddof=1) * np.sqrt(n) / (n - 1) / target
            continue
        d_up, d_down = crn.exceedances(t(up)).copy(), crn.exceedances(t(down))
        G[:, v] = -(smooth_quantile(d_up, target) - smooth_quantile(d_down, target)) / (2 * FD_LOG_STEP)
        delta = (d_up - d_down) / (2 * FD_LOG_STEP)
        for j in range(m):
            dk = delta[order[:, j], j]
            mean = float(w @ dk)
            se[j, v] = float(np.sqrt(max(w @ (dk - mean) ** 2, 0.0) * (w @ w)))
    return G, se


def _multipliers(grad_cost: np.ndarray, G: np.ndarray, free: np.ndarray, active: np.ndarray) -> np.ndarray:
    """λ (m,) ≥ 0 fitting ∂C/∂y = Σ_j λ_j ∂g_j/∂y over the free variables, on the active constraints."""
    from scipy.optimize import nnls

    lam = np.zeros(G.shape[0])
    if not free.any() or not active.any():
        return lam
    A = G[np.ix_(active, free)].T
    if not np.any(A):
        return lam
    lam[active] = nnls(A, grad_cost[free])[0]
    return lam


def bound_analysis(problem, x, G: np.ndarray, se: np.ndarray, g: np.ndarray, upper=None):
    """(reasons, constraints): a :class:`BoundReason` per design variable at a bound (in variable
    order) and a :class:`ConstraintState` per output column, at design values ``x`` with constraint
    derivatives ``G`` ± ``se`` (m, V) and values ``g`` (m,). ``upper``: the search's upper ends
    (default the problem's ``search_upper``)."""
    x = np.asarray(x, dtype=float)
    grad_cost = problem.cost_gradient(x) * x  # ∂C/∂ln t, < 0
    where = at_bounds(x, problem.lower, problem.search_upper if upper is None else upper)
    free = where == ""
    active = np.asarray(g, dtype=float) <= ACTIVE
    scale = np.max(np.abs(G), axis=1, keepdims=True)
    seen = (np.abs(G) > Z_NOISE * se) & (np.abs(G) > RELATIVE_FLOOR * np.where(scale > 0, scale, 1.0))
    seen &= active[:, None]
    lam = _multipliers(grad_cost, G, free, active)
    reasons = []
    for v in np.nonzero(~free)[0]:
        cols = tuple(int(j) for j in np.nonzero(seen[:, v])[0])
        price = float(lam @ G[:, v] / grad_cost[v]) if lam.any() and grad_cost[v] != 0 else None
        if where[v] == "upper":
            kind = "bound" if cols else "unconstrained"
        else:
            kind = "requirement" if cols else "unexplained"
        reasons.append(BoundReason(name=problem.var_names[v], bound=str(where[v]), reason=kind, outputs=cols,
                                   effect=tuple(float(e) for e in G[:, v]), noise=tuple(float(e) for e in se[:, v]),
                                   price=price))
    states = tuple(ConstraintState(output=j, value=float(g[j]), active=bool(active[j]), multiplier=float(lam[j]))
                   for j in range(G.shape[0]))
    return tuple(reasons), states
