"""The baseline: the cheapest uniform scaling s·t0 of the start tolerances.

Every design tolerance is multiplied by one factor s (fixed inputs keep theirs); s is
the largest value that meets the requirement by the same method's constraint:

* worst case / RSS: in closed form, s = min_j (R_j / Σ_v α_jv·t0_v^q)^(1/q);
* Monte Carlo: a 1-D root on log s of the CRN constraint at the same internal target.

s is limited to the range where every scaled tolerance is within its bounds (an
infinite upper bound is capped as in the optimiser); where even the smallest s fails,
the baseline is infeasible (``feasible=False``). The allocation's saving is measured
against this baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .inputs import check_requirement
from .linear import linear_constraint
from .model import linearise
from .montecarlo import CRN, DEFAULT_SAMPLES, crn_target, feasible_scale
from .nonconforming import resolve_nan_policy
from .problem import build_problem
from .sampling import resolve_seed
from .verify import DEFAULT_VERIFY_SAMPLES

__all__ = ["Baseline", "linear_baseline", "crn_baseline", "uniform_scaling"]


@dataclass(frozen=True)
class Baseline:
    """The uniform scaling: ``scale``, the resulting tolerances (name → value) and cost."""

    scale: float
    names: tuple[str, ...]
    values: tuple[float, ...]
    cost: float
    feasible: bool = True

    @property
    def tolerances(self) -> dict[str, float]:
        return dict(zip(self.names, self.values, strict=True))

    def to_dict(self) -> dict:
        return {"scale": self.scale, "tolerances": self.tolerances, "cost": self.cost, "feasible": self.feasible}


def _range(problem) -> tuple[float, float]:
    x0 = np.asarray(problem.var_start)
    return float(np.max(problem.lower / x0)), float(np.min(problem.search_upper / x0))


def _make(problem, s: float, feasible: bool) -> Baseline:
    x = s * np.asarray(problem.var_start)
    t = problem.tolerances(x)
    return Baseline(scale=float(s), names=problem.names, values=tuple(float(v) for v in t),
                    cost=problem.cost(x), feasible=feasible)


def linear_baseline(problem, lc) -> Baseline:
    """Uniform scaling by a linear constraint (:class:`~.linear.LinearConstraint`)."""
    s_min, s_max = _range(problem)
    tot = lc.alpha @ np.asarray(problem.var_start) ** lc.q
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(tot > 0, lc.budget / tot, np.inf)
    r = float(np.min(ratio))
    s = r ** (1.0 / lc.q) if r > 0 else 0.0
    if s < s_min:
        return _make(problem, s_min, False)
    return _make(problem, min(s, s_max), True)


def crn_baseline(crn, target: float) -> Baseline:
    """Uniform scaling on the CRN at the internal ``target`` (:class:`~.montecarlo.CRN`)."""
    problem = crn.problem
    s_min, s_max = _range(problem)
    x0 = np.asarray(problem.var_start)

    def g(logs):
        return float(np.min(crn.constraint(problem.tolerances(math.exp(logs) * x0), target)))

    # walk from s = 1 by factors of 2 to a bracket (never evaluating far from the start)
    u = min(max(0.0, math.log(s_min)), math.log(s_max))
    lo_end, hi_end = math.log(s_min), math.log(s_max)
    step = math.log(2.0)
    if g(u) >= 0:
        while True:
            if u >= hi_end:
                return _make(problem, s_max, True)
            nxt = min(u + step, hi_end)
            if g(nxt) < 0:
                a, b = u, nxt
                break
            u = nxt
    else:
        while True:
            if u <= lo_end:
                return _make(problem, s_min, False)
            nxt = max(u - step, lo_end)
            if g(nxt) >= 0:
                a, b = nxt, u
                break
            u = nxt
    return _make(problem, math.exp(feasible_scale(g, a, b)), True)


def uniform_scaling(model, inputs, requirement, method: str = "rss", *, samples: int | None = None, seed=None,
                    verify_samples: int | None = None, margin="auto", fixed=(), nan_policy: str | None = None) -> Baseline:
    """The baseline alone (see the module docstring); arguments as for :func:`allocate` (``nan_policy`` as
    its ``settings.nan_policy``).

    For ``monte_carlo`` the std margin uses the kurtosis at the start tolerances
    (:func:`allocate` uses the RSS answer), so the two may differ slightly for std_max.
    """
    req = check_requirement(requirement, method)
    problem = build_problem(inputs, fixed)
    lin = linearise(model, problem)
    if method in ("rss", "worst_case"):
        return linear_baseline(problem, linear_constraint(problem, lin, req, method))
    crn = CRN(model, problem, req, lin.y0, samples=samples or DEFAULT_SAMPLES, seed=resolve_seed(seed),
              nan_policy=resolve_nan_policy(nan_policy, req))
    target, _ = crn_target(crn, problem.tolerances(problem.var_start), margin, verify_samples or DEFAULT_VERIFY_SAMPLES)
    return crn_baseline(crn, target)
