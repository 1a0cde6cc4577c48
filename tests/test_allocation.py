"""Tolerance allocation engine (tolerance.allocation): known answers, Monte Carlo checks with
tolerances derived from the standard error (written out at each assertion), bad input.

Every stochastic test uses SEED (chosen before the tests were written, not tuned).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import minimize
from scipy.stats import norm
from statsmodels.stats.proportion import proportion_confint

from tolerance.allocation import (
    AllocationError,
    AllocationResult,
    AllocationSettings,
    Cost,
    InfeasibleRequirementError,
    Input,
    Requirement,
    allocate,
    crn_rate,
    crn_std,
    tradeoff,
    uniform_scaling,
    verify,
)
from tolerance.analysis.allocation.criteria import crn_rate_target
from tolerance.analysis.allocation.linear import linear_constraint, solve_linear
from tolerance.analysis.allocation.model import linearise
from tolerance.analysis.allocation.problem import build_problem
from tolerance.analysis.allocation.sampling import block_normals, crn_draws, verification_seed
from tolerance.errors import ToleranceError
from tolerance.simulation.execution import ExecutionOptions
from tolerance.statistics.estimators import required_rate
from tolerance.summaries import Summary, Table

SEED = 12345
FAST = {"verify_samples": 200_000}

# ----------------------------------------------------------------------------- linear stack
# Y = Σ a_i x_i; input 2 is uniform (σ = t/√3), the others normal with k = 3.
A = np.array([1.0, -2.0, 0.5, 3.0])
NOM = np.array([10.0, 5.0, 2.0, 1.0])  # y0 = 10 − 10 + 1 + 3 = 4
KAPPA = np.array([3.0, 3.0, math.sqrt(3.0), 3.0])
B = np.array([1.0, 2.0, 0.5, 1.5])
DIST = ["normal", "normal", "uniform", "normal"]
NAMES = ["x0", "x1", "x2", "x3"]


def stack(X):
    return X @ A


def stack_inputs(costs, bounds=None, t0=0.05):
    bounds = bounds or [(0.0, math.inf)] * 4
    t0 = np.broadcast_to(t0, (4,))
    return [Input(n, NOM[i], t0[i], distribution=DIST[i], cost=costs[i], bounds=bounds[i])
            for i, n in enumerate(NAMES)]


def reference(cost, dcost, cons, t0, bounds=None):
    """Independent SciPy SLSQP on log-tolerances: min Σ cost(t) s.t. every cons g(t) ≥ 0.

    Starts from t0 scaled uniformly onto the constraints (clipped to the bounds); the
    objective is divided by its start value.
    """
    t0 = np.asarray(t0, dtype=float)
    lo = np.array([b[0] for b in bounds]) if bounds else np.zeros(t0.size)
    hi = np.array([b[1] for b in bounds]) if bounds else np.full(t0.size, np.inf)
    for _ in range(200):  # shrink the start until it is feasible
        if all(g(t0) >= 0 for g, _ in cons):
            break
        t0 = np.clip(0.9 * t0, np.maximum(lo, 1e-12), hi)
    c0 = cost(t0)
    bnds = [(math.log(a) if a > 0 else None, math.log(b) if math.isfinite(b) else None) for a, b in zip(lo, hi, strict=True)]
    y = np.log(t0)
    for _ in range(5):  # SLSQP may stop on "positive directional derivative" near the optimum: restart from there
        res = minimize(lambda y: cost(np.exp(y)) / c0, y, jac=lambda y: dcost(np.exp(y)) * np.exp(y) / c0,
                       constraints=[{"type": "ineq", "fun": lambda y, g=g: g(np.exp(y)),
                                     "jac": lambda y, dg=dg: dg(np.exp(y)) * np.exp(y)} for g, dg in cons],
                       bounds=bnds, method="SLSQP", options={"ftol": 1e-15, "maxiter": 2000})
        y = res.x
        if res.success:
            break
    assert res.success or (res.status == 8 and all(g(np.exp(y)) >= -1e-12 for g, _ in cons)), res.message
    return np.exp(y)


def recip_power(k):
    return (lambda t: np.sum(B / t**k)), (lambda t: -k * B / t ** (k + 1))


def wc_cons(W):
    return [(lambda t: W - np.abs(A) @ t, lambda t: -np.abs(A))]


def rss_cons(s):
    return [(lambda t: s**2 - np.sum((A * t / KAPPA) ** 2), lambda t: -2 * (A / KAPPA) ** 2 * t)]


def tol(res):
    return np.array([res.tolerances[n] for n in NAMES])


# ----------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("k", [1.0, 2.0])
def test_worst_case_closed_form_matches_formula_and_slsqp(k):
    inputs = stack_inputs([Cost.reciprocal_power(b, k) for b in B])
    res = allocate(stack, inputs, Requirement(lower=3.7, upper=4.3), "worst_case", verify=False, seed=SEED)
    assert res.solver == "closed form" and res.feasible
    t = tol(res)
    # T_i ∝ (B_i/|a_i|)^(1/(k+1)), scaled onto Σ|a_i| T_i = W = 0.3
    shape = (B / np.abs(A)) ** (1 / (k + 1))
    expected = 0.3 / (np.abs(A) @ shape) * shape
    np.testing.assert_allclose(t, expected, rtol=1e-9)  # sensitivities by central differences: rounding ~1e-11
    ref = reference(*recip_power(k), wc_cons(0.3), np.full(4, 0.05))
    np.testing.assert_allclose(t, ref, rtol=1e-6)
    assert res.cost == pytest.approx(np.sum(B / t**k), rel=1e-12)


@pytest.mark.parametrize("k", [1.0, 2.0])
def test_rss_closed_form_matches_formula_and_slsqp(k):
    inputs = stack_inputs([Cost.reciprocal_power(b, k) for b in B])
    res = allocate(stack, inputs, Requirement(std_max=0.05), "rss", verify=False, seed=SEED)
    assert res.solver == "closed form"
    t = tol(res)
    # σ_i = t_i/κ_i folded in: T_i ∝ (B_i κ_i²/a_i²)^(1/(k+2)), scaled onto sqrt(Σ (a_i T_i/κ_i)²) = 0.05
    shape = (B * KAPPA**2 / A**2) ** (1 / (k + 2))
    expected = 0.05 / math.sqrt(np.sum((A * shape / KAPPA) ** 2)) * shape
    np.testing.assert_allclose(t, expected, rtol=1e-9)  # sensitivities by central differences: rounding ~1e-11
    np.testing.assert_allclose(t, reference(*recip_power(k), rss_cons(0.05), np.full(4, 0.05)), rtol=1e-6)
    assert sum(res.contributions.values()) == pytest.approx(1.0)


def test_rss_rate_requirement_uses_the_normal_sigma_limit():
    inputs = stack_inputs([Cost.reciprocal(b) for b in B])

    def sigma_y(res):
        return math.sqrt(np.sum((A * tol(res) / KAPPA) ** 2))

    # centred two-sided: σ = 0.3/z_0.995
    r = allocate(stack, inputs, Requirement(lower=3.7, upper=4.3, rate=0.99), "rss", verify=False, seed=SEED)
    assert sigma_y(r) == pytest.approx(0.3 / norm.ppf(0.995), rel=1e-12)
    # one-sided: σ = (U − y0)/z_0.99
    r = allocate(stack, inputs, Requirement(upper=4.3, rate=0.99), "rss", verify=False, seed=SEED)
    assert sigma_y(r) == pytest.approx(0.3 / norm.ppf(0.99), rel=1e-12)
    # off-centre two-sided: the normal rate at σ is exactly 0.99
    r = allocate(stack, inputs, Requirement(lower=3.8, upper=4.5, rate=0.99), "rss", verify=False, seed=SEED)
    s = sigma_y(r)
    assert norm.cdf(0.5 / s) - norm.cdf(-0.2 / s) == pytest.approx(0.99, abs=1e-12)


def test_exponential_costs_match_slsqp():
    Ae, Be = np.array([5.0, 8.0, 3.0, 6.0]), np.array([20.0, 15.0, 30.0, 10.0])
    inputs = stack_inputs([Cost.exponential(a, b) for a, b in zip(Ae, Be, strict=True)])
    cost = lambda t: np.sum(Ae * np.exp(-Be * t))  # noqa: E731
    dcost = lambda t: -Ae * Be * np.exp(-Be * t)  # noqa: E731
    wc = allocate(stack, inputs, Requirement(lower=3.7, upper=4.3), "worst_case", verify=False, seed=SEED)
    assert wc.solver == "multiplier root"
    # KKT: t_i = ln(A_i B_i/(λ|a_i|))/B_i; check against SLSQP
    np.testing.assert_allclose(tol(wc), reference(cost, dcost, wc_cons(0.3), np.full(4, 0.05)), rtol=1e-6)
    rss = allocate(stack, inputs, Requirement(std_max=0.05), "rss", verify=False, seed=SEED)
    assert rss.solver == "multiplier root"
    np.testing.assert_allclose(tol(rss), reference(cost, dcost, rss_cons(0.05), np.full(4, 0.05)), rtol=1e-6)


def _capped_and_floored(t_free):
    """Bounds capping x2 below and flooring x1 above their unconstrained optimum (both become active)."""
    bounds = [(0.0, math.inf), (1.3 * t_free[1], math.inf), (0.0, 0.7 * t_free[2]), (0.0, math.inf)]
    start = [t_free[0], 1.43 * t_free[1], 0.35 * t_free[2], t_free[3]]
    return bounds, start


def test_active_bounds_match_bounded_slsqp():
    costs = [Cost.reciprocal_power(b, 2.0) for b in B]
    for method, req, cons in (("worst_case", Requirement(lower=3.7, upper=4.3), wc_cons(0.3)),
                              ("rss", Requirement(std_max=0.05), rss_cons(0.05))):
        bounds, start = _capped_and_floored(tol(allocate(stack, stack_inputs(costs), req, method, verify=False)))
        res = allocate(stack, stack_inputs(costs, bounds, start), req, method, verify=False)
        assert res.solver == "closed form"
        t = tol(res)
        assert t[2] == pytest.approx(bounds[2][1], rel=1e-12) and t[1] == pytest.approx(bounds[1][0], rel=1e-12)
        assert res.iterations == 3  # two variables clipped, the rest re-solved
        np.testing.assert_allclose(t, reference(*recip_power(2.0), cons, start, bounds), rtol=1e-6)
        assert cons[0][0](t) == pytest.approx(0.0, abs=1e-10)  # the constraint is active (FD rounding ~1e-12)
        # mixed exponents: the multiplier root with the same bounds
        ks = np.array([1.0, 2.0, 3.0, 1.5])
        mixed = stack_inputs([Cost.reciprocal_power(b, k) for b, k in zip(B, ks, strict=True)], bounds, start)
        rm = allocate(stack, mixed, req, method, verify=False)
        assert rm.solver == "multiplier root"
        ref = reference(lambda t, ks=ks: np.sum(B / t**ks), lambda t, ks=ks: -ks * B / t ** (ks + 1), cons, start,
                        bounds)
        np.testing.assert_allclose(tol(rm), ref, rtol=1e-6)


def test_solver_paths_agree_and_a_callable_cost_uses_slsqp():
    costs = [Cost.reciprocal_power(b, 2.0) for b in B]
    problem = build_problem(stack_inputs(costs))
    lc = linear_constraint(problem, linearise(stack, problem), Requirement(std_max=0.05), "rss")
    xs = {s: solve_linear(problem, lc, solver=s).x for s in ("closed form", "multiplier root", "slsqp")}
    np.testing.assert_allclose(xs["multiplier root"], xs["closed form"], rtol=1e-10)
    np.testing.assert_allclose(xs["slsqp"], xs["closed form"], rtol=1e-6)
    # a plain callable cost (derivative by finite differences) goes to SLSQP and finds the same answer
    callables = [(lambda t, b=b: b / t**2) for b in B]
    res = allocate(stack, stack_inputs(callables), Requirement(std_max=0.05), "rss", verify=False)
    assert res.solver == "slsqp"
    np.testing.assert_allclose(tol(res), xs["closed form"], rtol=1e-5)


def test_sobol_identity_at_the_rss_optimum():
    """At the RSS optimum with costs A_i + B_i/t^k_i: S_i = (a_iσ_i)²/Σ ∝ k_i (C_i − A_i)."""
    ks, As = np.array([1.0, 2.0, 3.0, 1.5]), np.array([0.5, 0.0, 1.0, 0.2])
    inputs = stack_inputs([Cost.reciprocal_power(b, k, a) for b, k, a in zip(B, ks, As, strict=True)])
    res = allocate(stack, inputs, Requirement(std_max=0.05), "rss", verify=False, seed=SEED)
    assert res.solver == "multiplier root"
    share = ks * (np.array([res.to_frame().loc[n, "cost"] for n in NAMES]) - As)
    share /= share.sum()
    S_lin = np.array([res.contributions[n] for n in NAMES])
    np.testing.assert_allclose(S_lin, share, rtol=1e-8)
    # first-order Sobol indices by Monte Carlo (Saltelli 2010 pick-freeze) at the allocated tolerances
    n = 200_000
    rng = np.random.default_rng(SEED)
    sig = tol(res) / KAPPA

    def draw():
        z = rng.standard_normal((n, 4))
        z[:, 2] = rng.uniform(-math.sqrt(3), math.sqrt(3), n)  # unit-variance uniform
        return NOM + z * sig

    Xa, Xb = draw(), draw()
    ya, yb = stack(Xa), stack(Xb)
    var = np.var(np.concatenate([ya, yb]))
    for i in range(4):
        Xab = Xa.copy()
        Xab[:, i] = Xb[:, i]
        terms = yb * (stack(Xab) - ya)
        S, se = terms.mean() / var, terms.std() / math.sqrt(n) / var
        assert abs(S - share[i]) <= 4 * se + 1e-3 * share[i], (i, S, share[i], se)  # 4 SE (+ Var's own error)


# ----------------------------------------------------------------------------- nonlinear models

# One-way clutch (Fortini's classic, in mm): contact angle Y = acos((x1 + x2)/(x3 − x2)), hub x1 = 27.645,
# roller x2 = 11.43, cage x3 = 50.8 → Y0 = 7.018°; spec 6°..8° ("7° ± 1°") at rate 0.99. Start tolerances
# 0.05 mm, costs 1/t, bounds (0.001, 0.2) mm (keep the acos defined).
CLUTCH_NOM = np.array([27.645, 11.43, 50.8])


def clutch(X):
    # a ratio above 1 (no wedge: the clutch does not lock) gives 0°, outside the spec, instead of NaN
    return np.degrees(np.arccos(np.minimum((X[:, 0] + X[:, 1]) / (X[:, 2] - X[:, 1]), 1.0)))


def clutch_exact_rate(t):
    """Exact P(6° ≤ Y ≤ 8°) for normal inputs (σ = t/3): Y ≤ θ ⟺ x1 + (1 + cos θ)x2 − cos θ·x3 ≥ 0 is linear."""
    s, p = np.asarray(t) / 3, 1.0
    for theta, above in ((8.0, True), (6.0, False)):
        c = math.cos(math.radians(theta))
        w = np.array([1.0, 1.0 + c, -c])
        m, sd = w @ CLUTCH_NOM, math.sqrt(np.sum((w * s) ** 2))
        p -= norm.cdf(-m / sd) if above else norm.sf(-m / sd)  # P(Y > 8°) and P(Y < 6°), disjoint
    return p


CLUTCH_INPUTS = [Input(n, v, 0.05, cost=Cost.reciprocal(1.0), bounds=(0.001, 0.2))
                 for n, v in zip(("hub", "roller", "cage"), CLUTCH_NOM, strict=True)]
CLUTCH_REQ = Requirement(lower=6.0, upper=8.0, rate=0.99)


def test_clutch_monte_carlo_holds_its_rate_and_rss_does_not():
    """The one test at the default 10^6 verification rows."""
    rss = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "rss", seed=SEED)
    mc = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED)
    n = rss.verified.samples
    assert n == 1_000_000 and mc.verified.samples == n
    p_rss, p_mc = clutch_exact_rate(rss.values), clutch_exact_rate(mc.values)
    # RSS (normal theory on the linearisation) is optimistic for this model: its exact rate is below 0.99 ...
    assert p_rss < 0.99
    # ... and the verification sees it: rate within 4 SE of the exact value, upper CI end below 0.99
    se = math.sqrt(p_rss * (1 - p_rss) / n)
    assert abs(rss.verified.rate - p_rss) <= 4 * se
    assert rss.verified.rate_ci[1] < 0.99 and not rss.verified.passed
    # the CRN optimum meets its internal target up to the CRN's sampling error: 4 SE at the CRN size
    se_crn = math.sqrt(mc.target * (1 - mc.target) / mc.samples)
    assert abs(p_mc - mc.target) <= 4 * se_crn
    assert abs(mc.crn_measure - mc.target) <= se_crn  # HD-quantile constraint: within the kernel width (≈ 1 SE)
    assert abs(mc.verified.rate - p_mc) <= 4 * math.sqrt(p_mc * (1 - p_mc) / n)
    assert mc.verified.passed and p_mc >= 0.99
    assert mc.cost > rss.cost
    # the exact optimum for the rate the MC allocation really has cannot be dearer than the MC allocation
    res = minimize(lambda y: np.sum(1 / np.exp(y)), np.log(mc.values), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda y: 1e3 * (clutch_exact_rate(np.exp(y)) - p_mc)}],
                   options={"ftol": 1e-14, "maxiter": 500})
    assert res.fun <= mc.cost * (1 + 1e-9)
    assert mc.cost <= res.fun * 1.01  # and the CRN answer is near it (second-order gap, measured ~1e-4)


def chains(X):
    """A non-smooth model: the max of two chains sharing x_a (both chains equal at the nominal)."""
    return np.maximum(X[:, 0] + X[:, 1], X[:, 0] + X[:, 2])


def chains_exact_rate(t, U):
    s = np.asarray(t) / 3
    f = lambda z: norm.pdf(z) * norm.cdf((U - s[0] * z) / s[1]) * norm.cdf((U - s[0] * z) / s[2])  # noqa: E731
    return quad(f, -12, 12, epsabs=1e-13, epsrel=1e-12)[0]


def test_max_of_two_chains_monte_carlo_meets_the_rate():
    inputs = [Input("a", 0.0, 0.1, cost=Cost.reciprocal(2.0)), Input("b", 0.0, 0.1, cost=Cost.reciprocal(1.0)),
              Input("c", 0.0, 0.1, cost=Cost.reciprocal(1.0))]
    req = Requirement(upper=0.3, rate=0.99)  # "max gap ≤ 0.3 at rate 0.99", one-sided
    rss = allocate(chains, inputs, req, "rss", seed=SEED, **FAST)
    mc = allocate(chains, inputs, req, "monte_carlo", seed=SEED, **FAST)
    assert rss.sensitivities == pytest.approx({"a": 1.0, "b": 0.5, "c": 0.5})  # central differences at the kink
    p_rss, p_mc = chains_exact_rate(rss.values, 0.3), chains_exact_rate(mc.values, 0.3)
    n = rss.verified.samples
    assert p_rss < 0.96  # badly optimistic: the linearisation does not see the max
    assert abs(rss.verified.rate - p_rss) <= 4 * math.sqrt(p_rss * (1 - p_rss) / n) and not rss.verified.passed
    se_crn = math.sqrt(mc.target * (1 - mc.target) / mc.samples)
    assert abs(p_mc - mc.target) <= 4 * se_crn
    assert abs(mc.verified.rate - p_mc) <= 4 * math.sqrt(p_mc * (1 - p_mc) / n)
    assert mc.verified.passed and rss.verified.rate_ci[1] < 0.99
    assert mc.cost > rss.cost


# ----------------------------------------------------------------------------- multi-output, groups, fixed


def two_outputs(X):
    """Two linear outputs, both 4 at the nominal."""
    return np.column_stack([X @ A, X @ np.array([0.0, 1.0, 2.0, -1.0]) - 4.0])


def test_multi_output_requirement_holds_for_every_column():
    a2 = np.array([0.0, 1.0, 2.0, -1.0])
    inputs = stack_inputs([Cost.reciprocal(b) for b in B])
    cost, dcost = (lambda t: np.sum(B / t)), (lambda t: -B / t**2)
    rss = allocate(two_outputs, inputs, Requirement(std_max=0.05), "rss", verify=False)
    assert rss.solver == "slsqp" and isinstance(rss.sensitivities["x1"], tuple)
    cons = [(lambda t, a=a: 0.05**2 - np.sum((a * t / KAPPA) ** 2), lambda t, a=a: -2 * (a / KAPPA) ** 2 * t)
            for a in (A, a2)]
    np.testing.assert_allclose(tol(rss), reference(cost, dcost, cons, np.full(4, 0.05)), rtol=1e-5)
    stds = [math.sqrt(np.sum((a * tol(rss) / KAPPA) ** 2)) for a in (A, a2)]
    assert max(stds) == pytest.approx(0.05, rel=1e-9)
    # worst case on both columns: y0 = (4, 4); limits 3.7..4.3 → Σ|a_j| t ≤ 0.3 for j = 1, 2
    wc = allocate(two_outputs, inputs, Requirement(lower=3.7, upper=4.3), "worst_case", verify=False)
    cons = [(lambda t, a=a: 0.3 - np.abs(a) @ t, lambda t, a=a: -np.abs(a)) for a in (A, a2)]
    np.testing.assert_allclose(tol(wc), reference(cost, dcost, cons, np.full(4, 0.05)), rtol=1e-5)
    # Monte Carlo with std_max: both columns' verified std meet it (delta-method upper bounds)
    mc = allocate(two_outputs, inputs, Requirement(std_max=0.05), "monte_carlo", seed=SEED, **FAST)
    assert len(mc.verified.outputs) == 2 and mc.verified.passed
    assert all(o.std_ci[1] <= 0.05 for o in mc.verified.outputs)


def test_groups_share_one_tolerance():
    # x0..x2 share one tolerance (group "g"); x3 is free. Equivalent 2-variable problem: |a_g| = Σ|a_i|, B_g = ΣB_i
    grouped = [dataclasses.replace(i, group="g" if i.name != "x3" else None)
               for i in stack_inputs([Cost.reciprocal_power(b, 2.0) for b in B])]
    wc = allocate(stack, grouped, Requirement(lower=3.7, upper=4.3), "worst_case", verify=False)
    assert wc.solver == "slsqp"  # groups: the KKT conditions are solved numerically
    t = tol(wc)
    assert t[0] == t[1] == t[2]
    a_eq, b_eq = np.array([np.abs(A[:3]).sum(), abs(A[3])]), np.array([B[:3].sum(), B[3]])
    shape = (b_eq / a_eq) ** (1 / 3)
    np.testing.assert_allclose([t[0], t[3]], 0.3 / (a_eq @ shape) * shape, rtol=1e-6)
    # RSS: α_g = Σ (a_i/κ_i)²
    rss = allocate(stack, grouped, Requirement(std_max=0.05), "rss", verify=False)
    t = tol(rss)
    al = np.array([np.sum((A[:3] / KAPPA[:3]) ** 2), (A[3] / KAPPA[3]) ** 2])
    shape = (b_eq / al) ** (1 / 4)
    np.testing.assert_allclose([t[0], t[3]], 0.05 / math.sqrt(al @ shape**2) * shape, rtol=1e-6)
    # the group's cost given on its first member only is the same problem
    first_only = [dataclasses.replace(i, cost=Cost.reciprocal_power(B[:3].sum(), 2.0)) if i.name == "x0" else
                  dataclasses.replace(i, cost=None) if i.group else i for i in grouped]
    rss1 = allocate(stack, first_only, Requirement(std_max=0.05), "rss", verify=False)
    np.testing.assert_allclose(tol(rss1), t, rtol=1e-6)
    assert rss1.cost == pytest.approx(rss.cost, rel=1e-9)
    # Monte Carlo keeps the members equal too
    mc = allocate(stack, grouped, Requirement(std_max=0.05), "monte_carlo", seed=SEED, samples=20_000, **FAST)
    tm = tol(mc)
    assert tm[0] == tm[1] == tm[2] and mc.roles[:3] == ("group g",) * 3


def test_fixed_inputs_keep_their_tolerance_and_reduce_the_budget():
    costs = [Cost.reciprocal_power(b, 2.0) for b in B]
    inputs = stack_inputs(costs)
    inputs[3] = dataclasses.replace(inputs[3], fixed=True, tolerance=0.03)  # a fixture scatter
    res = allocate(stack, inputs, Requirement(std_max=0.05), "rss", verify=False)
    t = tol(res)
    assert t[3] == 0.03 and res.roles[3] == "fixed"
    # closed form for the other three on the remaining variance 0.05² − (3·0.03/3)²
    rest = 0.05**2 - (A[3] * 0.03 / KAPPA[3]) ** 2
    shape = (B[:3] * KAPPA[:3] ** 2 / A[:3] ** 2) ** (1 / 4)
    np.testing.assert_allclose(t[:3], math.sqrt(rest / np.sum((A[:3] * shape / KAPPA[:3]) ** 2)) * shape, rtol=1e-9)  # sensitivities by central differences: rounding ~1e-11
    # fixed= by name gives the same
    by_name = allocate(stack, [dataclasses.replace(inputs[3], fixed=False) if i.name == "x3" else i for i in inputs],
                       Requirement(std_max=0.05), "rss", verify=False, settings=AllocationSettings(fixed=["x3"]))
    assert by_name.tolerances == res.tolerances


def test_infeasible_requirement_is_reported_with_the_best_reachable_value():
    inputs = stack_inputs([Cost.reciprocal(b) for b in B])
    # the fixed input alone gives σ = 3·0.09/3 = 0.09 > 0.05
    fixed = [dataclasses.replace(i, fixed=True, tolerance=0.09) if i.name == "x3" else i for i in inputs]
    with pytest.raises(InfeasibleRequirementError, match=r"fixed inputs alone.*std is 0\.09") as e:
        allocate(stack, fixed, Requirement(std_max=0.05), "rss", verify=False)
    assert e.value.best == pytest.approx(0.09) and e.value.limit == pytest.approx(0.05)
    assert isinstance(e.value, AllocationError) and isinstance(e.value, ValueError)
    # every design variable at a lower bound of 0.1 still fails (worst case: Σ|a|·0.1 = 0.65 > 0.3)
    floor = [dataclasses.replace(i, bounds=(0.1, 1.0), tolerance=0.2) for i in inputs]
    with pytest.raises(InfeasibleRequirementError, match=r"lower bound.*worst-case deviation is 0\.65"):
        allocate(stack, floor, Requirement(lower=3.7, upper=4.3), "worst_case", verify=False)
    res = allocate(stack, floor, Requirement(lower=3.7, upper=4.3), "worst_case", verify=False, settings=AllocationSettings(on_infeasible="return"))
    assert not res.feasible and res.best_reachable == pytest.approx(0.65)
    assert tol(res) == pytest.approx([0.1] * 4) and "INFEASIBLE" in str(res.summary())
    # Monte Carlo: at the lower bounds the CRN rate of P(3.9 ≤ Y ≤ 4.1) is far below 0.99
    with pytest.raises(InfeasibleRequirementError, match=r"monte_carlo.*rate") as e:
        allocate(stack, floor, Requirement(lower=3.9, upper=4.1, rate=0.99), "monte_carlo", seed=SEED,
                 samples=5_000, verify=False)
    assert e.value.best < 0.99


# ----------------------------------------------------------------------------- seeds, CRN, baseline, trade-off


def test_seed_reproducibility_and_a_fresh_verification_seed():
    kw = dict(samples=10_000, verify_samples=50_000)
    r1 = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED, **kw)
    r2 = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED, **kw)
    r3 = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED + 1, **kw)
    assert r1.tolerances == r2.tolerances and r1.cost == r2.cost and r1.verified == r2.verified
    assert r1.tolerances != r3.tolerances
    assert r1.seed == SEED and r1.verified.seed == verification_seed(SEED) != SEED
    # the verification's draws are not the optimiser's
    z_crn = crn_draws(SEED, 1000, 3)
    z_ver = block_normals(r1.verified.seed, 0, 1000, 3)
    assert not np.allclose(z_crn, z_ver)
    assert abs(np.corrcoef(z_crn.ravel(), z_ver.ravel())[0, 1]) < 4 / math.sqrt(3000)  # 4 SE of a null correlation
    # even the same integer gives different streams (spawn keys)
    assert not np.allclose(crn_draws(7, 100, 3), block_normals(7, 0, 100, 3))
    # verify(): the same seed gives the same numbers, another seed other numbers
    v1 = verify(clutch, CLUTCH_INPUTS, CLUTCH_REQ, r1.tolerances, samples=65_536, seed=3)
    assert verify(clutch, CLUTCH_INPUTS, CLUTCH_REQ, r1.tolerances, samples=65_536, seed=3) == v1
    assert verify(clutch, CLUTCH_INPUTS, CLUTCH_REQ, r1.tolerances, samples=65_536, seed=4).rate != v1.rate


def test_crn_rate_reproduces_the_optimiser_draws():
    res = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED, samples=20_000, verify=False)
    assert crn_rate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, res.tolerances, samples=20_000, seed=SEED) == res.crn_measure
    # at the start tolerances the CRN rate is a plain binomial estimate of the exact rate: within 4 SE
    p = clutch_exact_rate([0.05] * 3)
    r = crn_rate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, samples=20_000, seed=SEED)
    assert abs(r - p) <= 4 * math.sqrt(p * (1 - p) / 20_000)
    s = crn_std(stack, stack_inputs([None] * 4), samples=20_000, seed=SEED)
    exact = math.sqrt(np.sum((A * 0.05 / KAPPA) ** 2))
    assert abs(s - exact) <= 4 * exact / math.sqrt(2 * 20_000)  # SE of a std ≈ σ/√(2N) (near-normal output)


def test_baseline_is_the_uniform_scaling_with_its_cost():
    inputs = stack_inputs([Cost.reciprocal(b) for b in B])
    req = Requirement(lower=3.7, upper=4.3)
    res = allocate(stack, inputs, req, "worst_case", verify=False)
    s = 0.3 / (np.abs(A) @ np.full(4, 0.05))  # closed form: s·Σ|a_i| t0_i = W
    assert res.baseline.scale == pytest.approx(s, rel=1e-9)  # central-difference sensitivities
    assert res.baseline.cost == pytest.approx(np.sum(B / (s * 0.05)), rel=1e-9)
    assert res.cost <= res.baseline.cost and res.saving > 0
    assert uniform_scaling(stack, inputs, req, "worst_case") == res.baseline
    # Monte Carlo baseline: the CRN rate at s·t0 sits on the internal target (from the feasible side)
    mc = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED, samples=20_000, verify=False)
    b = mc.baseline
    assert b.feasible and mc.cost <= b.cost * (1 + 1e-9)
    r_b = crn_rate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, b.tolerances, samples=20_000, seed=SEED)
    # the constraint is the Harrell–Davis quantile, whose Beta weights spread over ±√(q(1−q)/N) in rate: the CRN
    # fraction inside sits within that width of the target
    assert abs(r_b - mc.target) <= math.sqrt(mc.target * (1 - mc.target) / 20_000)


def test_tradeoff_costs_increase_with_the_target():
    results = tradeoff(clutch, CLUTCH_INPUTS, CLUTCH_REQ, targets=[0.9, 0.95, 0.99], samples=20_000, verify=False,
                       seed=SEED)
    assert [r.requirement.rate for r in results] == [0.9, 0.95, 0.99]
    costs = [r.cost for r in results]
    assert costs == sorted(costs) and all(r.feasible for r in results)
    assert len({r.seed for r in results}) == 1
    # std targets with the linear method; the last one is below what the lower bounds (0.01) reach
    floor = [dataclasses.replace(i, bounds=(0.01, 1.0)) for i in stack_inputs([Cost.reciprocal(b) for b in B])]
    res = tradeoff(stack, floor, Requirement(std_max=0.1), targets=[0.2, 0.05, 0.001], method="rss", verify=False)
    assert [r.feasible for r in res] == [True, True, False]
    assert res[0].cost < res[1].cost
    assert res[2].best_reachable == pytest.approx(math.sqrt(np.sum((A * 0.01 / KAPPA) ** 2)))


# ----------------------------------------------------------------------------- where the verification runs


def test_verification_on_worker_processes_is_bit_identical():
    """The verification's blocks as jobs of two worker processes (each regenerates its draws from the
    verification seed and the block index): the numbers of one process, bit for bit; the trade-off
    opens its workers once for all its targets."""
    from tolerance.analysis.allocation.verify import VERIFY_CHUNK

    kw = dict(samples=10_000, verify_samples=2 * VERIFY_CHUNK + 1000, seed=SEED)  # three blocks, the last one short
    one = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", **kw)
    two = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", **kw, execution=ExecutionOptions(workers=2))
    assert two.values == one.values and two.verified == one.verified and two.verified.samples == kw["verify_samples"]
    a = tradeoff(stack, stack_inputs([Cost.reciprocal(b) for b in B]), Requirement(std_max=0.1), targets=[0.2, 0.1],
                 method="rss", verify_samples=kw["verify_samples"], seed=SEED)
    b = tradeoff(stack, stack_inputs([Cost.reciprocal(b) for b in B]), Requirement(std_max=0.1), targets=[0.2, 0.1],
                 method="rss", verify_samples=kw["verify_samples"], seed=SEED, execution=ExecutionOptions(workers=2))
    assert [r.verified for r in a] == [r.verified for r in b]


def test_where_it_runs_is_checked_before_any_work(monkeypatch):
    """An unreachable cluster, a model that cannot travel to worker processes and a backend given twice
    are one-line errors before the model is called."""
    from tolerance.errors import ClusterError
    from tolerance.simulation import backends

    calls = []

    def counted(X):
        calls.append(len(X))
        return clutch(X)

    monkeypatch.setattr(backends, "CONNECT_TIMEOUT", 1.0)
    with pytest.raises(ClusterError, match="no Dask scheduler answered") as e:
        allocate(counted, CLUTCH_INPUTS, CLUTCH_REQ, "rss", execution=ExecutionOptions(cluster="tcp://127.0.0.1:1"))
    assert "\n" not in str(e.value)
    with pytest.raises(AllocationError, match="cannot be sent to the 2 workers") as e:
        allocate(lambda X: clutch(X), CLUTCH_INPUTS, CLUTCH_REQ, "rss", execution=ExecutionOptions(workers=2))
    assert "\n" not in str(e.value)
    with backends.LocalBackend(2) as b, pytest.raises(ClusterError, match="not both"):
        allocate(counted, CLUTCH_INPUTS, CLUTCH_REQ, "rss", execution=ExecutionOptions(backend=b, workers=2))
    assert calls == []
    allocate(lambda X: clutch(X), CLUTCH_INPUTS, CLUTCH_REQ, "rss", verify=False, execution=ExecutionOptions(workers=2))  # nothing travels


def test_a_dask_backend_takes_what_cloudpickle_takes():
    """Dask pickles with cloudpickle: a lambda travels to its workers; a lock does not."""
    import threading

    from tolerance.analysis.allocation.verify import check_sendable
    from tolerance.simulation.backends import DaskBackend, LocalBackend

    class TwoWorkers:  # what DaskBackend asks of its client here
        def scheduler_info(self):
            return {"workers": {"a": {}, "b": {}}}

    dask = DaskBackend(TwoWorkers())
    check_sendable(lambda X: X, dask)
    lock = threading.Lock()
    with pytest.raises(AllocationError, match="cannot be sent"):
        check_sendable(lambda X, lock=lock: X, dask)
    with pytest.raises(AllocationError, match="cannot be sent"):
        check_sendable(lambda X: X, LocalBackend(2))
    check_sendable(lambda X: X, LocalBackend(1))  # one process: nothing travels


def test_result_is_frozen_and_serialises():
    res = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED, samples=10_000, verify_samples=20_000)
    assert isinstance(res, AllocationResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.cost = 0.0
    d = res.tolerances
    d["hub"] = 1.0
    assert res.tolerances["hub"] != 1.0  # a fresh dict each time
    text = json.dumps(res.to_dict())
    back = json.loads(text)
    assert back["tolerances"] == pytest.approx(res.tolerances) and back["verified"]["seed"] == res.verified.seed

    def walk(v):
        assert type(v) in (dict, list, str, int, float, bool, type(None)), type(v)
        for x in (v.values() if isinstance(v, dict) else v if isinstance(v, list) else ()):
            walk(x)

    walk(res.to_dict())
    df = res.to_frame()
    assert list(df.index) == ["hub", "roller", "cage"]
    assert df.loc["hub", "tolerance"] == res.tolerances["hub"]
    s = res.summary()
    assert isinstance(s, Summary) and isinstance(s.tables[0], Table)
    text = str(s)
    assert "allocated" in text and "baseline" in text and "verification" in text and "saving" in text


def test_model_gradient_attribute_is_used():
    calls = []

    def model(X):
        return X @ A

    def gradient(x0):
        calls.append(x0)
        return A.copy()

    model.gradient = gradient
    res = allocate(model, stack_inputs([Cost.reciprocal(b) for b in B]), Requirement(std_max=0.05), "rss",
                   verify=False)
    assert len(calls) == 1 and res.linearisation == "gradient"
    assert res.sensitivities == dict(zip(NAMES, A.tolist(), strict=True))
    fd = allocate(stack, stack_inputs([Cost.reciprocal(b) for b in B]), Requirement(std_max=0.05), "rss",
                  verify=False)
    assert fd.linearisation == "finite differences"
    np.testing.assert_allclose(list(fd.sensitivities.values()), A, rtol=1e-9)


def test_verification_of_a_linear_std_allocation():
    """RSS with std_max on a linear model: the verified std is the allocated one within its SE."""
    res = allocate(stack, stack_inputs([Cost.reciprocal(b) for b in B]), Requirement(std_max=0.05), "rss",
                   seed=SEED, **FAST)
    n = res.verified.samples
    # the output mixes normal and uniform inputs: SE of s ≈ σ·√((κ−1)/(4n)) with κ close to 3; 4 SE with κ ≤ 3
    assert abs(res.verified.std - 0.05) <= 4 * 0.05 * math.sqrt(2 / (4 * n))
    assert abs(res.verified.mean - 4.0) <= 4 * 0.05 / math.sqrt(n)
    # a set exactly on the limit is not confirmed (upper CI end above std_max) — documented behaviour
    assert res.verified.std_ci[0] < 0.05 < res.verified.std_ci[1] and not res.verified.passed


def test_worst_case_verification_with_bounded_inputs_has_no_row_outside():
    """Uniform inputs are bounded: a worst-case allocation of a linear model keeps every row inside."""
    inputs = [dataclasses.replace(i, distribution="uniform") for i in stack_inputs([Cost.reciprocal(b) for b in B])]
    res = allocate(stack, inputs, Requirement(lower=3.7, upper=4.3), "worst_case", seed=SEED, **FAST)
    assert res.verified.outputs[0].outside == 0 and res.verified.passed
    # narrower limits: rows fall outside, and one row outside fails a requirement without a rate
    allocated = [dataclasses.replace(i, tolerance=t) for i, t in zip(inputs, res.values, strict=True)]
    v = verify(stack, allocated, Requirement(lower=3.95, upper=4.05), samples=200_000, seed=SEED)
    assert v.outputs[0].outside > 0 and not v.passed
    sd = math.sqrt(np.sum((A * np.array(res.values) / math.sqrt(3)) ** 2))  # all uniform: σ = t/√3
    assert abs(v.std - sd) <= 4 * sd / math.sqrt(2 * 200_000)  # SE of a std: σ·√((κ−1)/(4n)), κ ≤ 3 here


def test_crn_rate_on_given_draws_and_group_names():
    z = np.random.default_rng(SEED).standard_normal((5_000, 3))
    r = crn_rate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, draws=z)
    X = CLUTCH_NOM + 0.05 * z / 3
    y = clutch(X)
    assert r == np.mean((y >= 6) & (y <= 8))
    grouped = [dataclasses.replace(i, group="g" if i.name != "x3" else None) for i in _ok_inputs()]
    s1 = crn_std(stack, grouped, {"g": 0.02}, samples=5_000, seed=SEED)
    s2 = crn_std(stack, grouped, {"x0": 0.02, "x1": 0.02, "x2": 0.02}, samples=5_000, seed=SEED)
    assert s1 == s2


def test_the_margin():
    # auto: the CRN rate whose Wilson lower bound (CRN size) reaches the verification's pass threshold
    r_v = required_rate(0.99, 1_000_000, 0.95)
    lo, _ = proportion_confint(round(r_v * 1_000_000), 1_000_000, alpha=0.05, method="wilson")
    assert lo >= 0.99 - 1e-6 and r_v > 0.99
    target = crn_rate_target(0.99, 50_000, 1_000_000, 0.95)
    lo, _ = proportion_confint(target * 50_000, 50_000, alpha=0.05, method="wilson")
    assert lo == pytest.approx(r_v, abs=1e-9)
    # explicit margin
    res = allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", seed=SEED, samples=20_000,
                   verify=False, settings=AllocationSettings(margin=0.002))
    assert res.target == pytest.approx(0.992) and res.margin.startswith("explicit")
    with pytest.raises(AllocationError, match="margin"):
        allocate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, "monte_carlo", samples=20_000, verify=False, settings=AllocationSettings(margin=-1))


# ----------------------------------------------------------------------------- bad input


def _ok_inputs():
    return stack_inputs([Cost.reciprocal(b) for b in B])


BAD = [
    ("non-positive tolerance", lambda: Input("a", 0.0, 0.0, cost=Cost.reciprocal(1)), r"input 'a': tolerance must be"),
    ("negative tolerance", lambda: Input("a", 0.0, -0.1), r"input 'a': tolerance must be"),
    ("NaN tolerance", lambda: Input("a", 0.0, float("nan")), r"input 'a': tolerance=nan: must be a number, not NaN"),
    ("bounds exclude the start", lambda: Input("a", 0.0, 0.1, bounds=(0.2, 1.0)), r"input 'a'.*exclude the start"),
    ("bounds reversed", lambda: Input("a", 0.0, 0.1, bounds=(1.0, 0.5)), r"input 'a': bounds must satisfy"),
    ("bad distribution", lambda: Input("a", 0.0, 0.1, distribution="beta"), r"input 'a': distribution"),
    ("bad cost parameter", lambda: Cost.reciprocal(-1.0), r"cost parameter B"),
    ("cost not decreasing", lambda: allocate(stack, [dataclasses.replace(i, cost=lambda t: t) if i.name == "x1" else i
                                                      for i in _ok_inputs()], Requirement(std_max=0.05)),
     r"input 'x1': the cost is not decreasing"),
    ("cost not a cost", lambda: Input("a", 0.0, 0.1, cost=3.0), r"input 'a': a cost must be"),
    ("duplicate names", lambda: allocate(stack, _ok_inputs()[:3] + [dataclasses.replace(_ok_inputs()[3], name="x0")],
                                         Requirement(std_max=0.05)), r"duplicate input name 'x0'"),
    ("unknown fixed name", lambda: allocate(stack, _ok_inputs(), Requirement(std_max=0.05), settings=AllocationSettings(fixed=["nope"])),
     r"unknown input name 'nope'"),
    ("unknown tolerance name", lambda: crn_rate(clutch, CLUTCH_INPUTS, CLUTCH_REQ, {"hubb": 0.1}),
     r"unknown input name 'hubb'"),
    ("design input without cost", lambda: allocate(stack, stack_inputs([None] * 4), Requirement(std_max=0.05)),
     r"input 'x0': a design variable needs a cost"),
    ("group members disagree", lambda: allocate(stack, [dataclasses.replace(i, group="g", tolerance=0.01 * (j + 1))
                                                        for j, i in enumerate(_ok_inputs())], Requirement(std_max=0.05)),
     r"group 'g': members disagree on the start tolerance"),
    ("wrong output rows", lambda: allocate(lambda X: X[:-1, 0], _ok_inputs(), Requirement(std_max=0.05)),
     r"model returned shape \(8,\) for 9 rows"),
    ("wrong output rank", lambda: allocate(lambda X: np.zeros((len(X), 2, 2)), _ok_inputs(), Requirement(std_max=0.05)),
     r"model returned shape \(9, 2, 2\)"),
    ("NaN output near the nominal", lambda: allocate(lambda X: np.where(X[:, 0] > 10, np.nan, 1.0), _ok_inputs(),
                                                     Requirement(std_max=0.05)),
     r"model returned NaN/inf at a finite-difference step about the nominal \(row 1\): an allocation needs a model "
     r"defined at its nominal"),
    ("NaN output on the CRN rows, std_max", lambda: allocate(lambda X: np.where(X[:, 0] > 10.5, np.nan, X[:, 0]),
                                                             _ok_inputs(), Requirement(std_max=0.5), "monte_carlo",
                                                             samples=1000, verify=False),
     r"model returned NaN/inf for \d+ of 1000 rows .* on the CRN draws"),
    ("nan_policy nonconforming with std_max", lambda: allocate(lambda X: X[:, 0], _ok_inputs(), Requirement(std_max=0.5),
                                                               settings=AllocationSettings(nan_policy="nonconforming")),
     r"nan_policy='nonconforming': needs a requirement with limits"),
    ("bad nan_policy", lambda: AllocationSettings(nan_policy="omit"), r"nan_policy='omit': must be \"nonconforming\""),
    ("model not callable", lambda: allocate(3, _ok_inputs(), Requirement(std_max=0.05)), r"model must be callable"),
    ("bad gradient shape", lambda: allocate(type("M", (), {"__call__": lambda s, X: X @ A,
                                                           "gradient": lambda s, x: np.ones(3)})(),
                                            _ok_inputs(), Requirement(std_max=0.05)),
     r"model.gradient returned shape \(3,\); expected \(4,\)"),
    ("rate too strict for the samples",
     lambda: allocate(clutch, CLUTCH_INPUTS, Requirement(lower=6, upper=8, rate=0.999999), "monte_carlo",
                      samples=20_000, verify=False), r"cannot confirm a rate of 0.999999"),
    ("unknown method", lambda: allocate(stack, _ok_inputs(), Requirement(std_max=0.05), "taguchi"),
     r"unknown method 'taguchi'"),
    ("worst case with std", lambda: allocate(stack, _ok_inputs(), Requirement(std_max=0.05), "worst_case"),
     r"worst_case needs limits"),
    ("rss with limits only", lambda: allocate(stack, _ok_inputs(), Requirement(lower=3, upper=5), "rss"),
     r"rss needs std_max or a rate"),
    ("requirement limits reversed", lambda: Requirement(lower=5, upper=3, rate=0.9), r"lower must be < upper"),
    ("requirement rate", lambda: Requirement(lower=3, upper=5, rate=1.2), r"rate must be in \(0, 1\)"),
    ("requirement mixed", lambda: Requirement(std_max=0.1, upper=3), r"either std_max or limits"),
    ("not a requirement", lambda: allocate(stack, _ok_inputs(), {"std_max": 0.1}), r"requirement must be a Requirement"),
    ("bad verify_samples", lambda: allocate(stack, _ok_inputs(), Requirement(std_max=0.05), verify_samples=0),
     r"verify_samples=0: must be a whole number ≥ 1000 and ≤ 100_000_000"),
    ("negative seed", lambda: allocate(stack, _ok_inputs(), Requirement(std_max=0.05), seed=-1), r"seed must be"),
    ("zero sensitivity, no upper bound", lambda: allocate(lambda X: X[:, 0] + X[:, 1], _ok_inputs(),
                                                          Requirement(std_max=0.05)),
     r"'x2': the output does not depend on it"),
]


@pytest.mark.parametrize("make, pattern", [(m, p) for _, m, p in BAD], ids=[b[0] for b in BAD])
def test_bad_input_gives_a_one_line_error(make, pattern):
    with pytest.raises(AllocationError, match=pattern) as e:
        make()
    assert isinstance(e.value, ToleranceError) and isinstance(e.value, ValueError)
    assert "\n" not in str(e.value)
