"""Issue 22 (items 3 and 4) on the generic engine: an allocation says how its optimiser stopped and
refines until it converges, says why each variable that ends at a bound is there, rounds to drawing
values and verifies the rounded set, and counts a NaN or inf output as a failed assembly
(``nan_policy``) — with which the one-way clutch runs on bounds up to 1.0."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tolerance.allocation import (
    AllocationError,
    AllocationSettings,
    Convergence,
    Cost,
    Drawing,
    Input,
    Requirement,
    allocate,
    crn_rate,
    verify,
)
from tolerance.analysis.allocation.binding import crn_gradient
from tolerance.analysis.allocation.drawing import SERIES
from tolerance.analysis.allocation.model import linearise
from tolerance.analysis.allocation.montecarlo import CRN
from tolerance.analysis.allocation.problem import build_problem
from tolerance.analysis.allocation.sampling import block_normals, crn_draws
from tolerance.errors import ArgumentError

SEED = 12345
CLUTCH_NOM = (27.645, 11.43, 50.8)
CLUTCH_REQ = Requirement(lower=6.0, upper=8.0, rate=0.99)


def raw_clutch(X):
    """The one-way clutch as the benchmark states it: acos((x1 + x2)/(x3 − x2)) in degrees, NaN once the
    ratio passes 1 (the rollers do not wedge: an assembly that does not work)."""
    with np.errstate(invalid="ignore"):
        return np.degrees(np.arccos((X[:, 0] + X[:, 1]) / (X[:, 2] - X[:, 1])))


def guarded_clutch(X):
    """The same with a ratio above 1 mapped to 0° (outside the spec), as docs/allocation.md writes it."""
    return np.degrees(np.arccos(np.minimum((X[:, 0] + X[:, 1]) / (X[:, 2] - X[:, 1]), 1.0)))


def clutch_inputs(upper):
    return [Input(n, v, 0.05, cost=Cost.reciprocal(1.0), bounds=(0.001, upper))
            for n, v in zip(("hub", "roller", "cage"), CLUTCH_NOM, strict=True)]


# ----------------------------------------------------------------------------- failed assemblies


def test_the_clutch_runs_on_bounds_up_to_one_with_failed_assemblies_nonconforming():
    """From the loosest tolerances (every bound 1.0 mm: 36 % of the CRN assemblies cannot be built) the
    default policy allocates, converges and verifies; it finds the optimum of the guarded model; "raise"
    stops on the first NaN, as before."""
    wide = clutch_inputs(1.0)
    upper = AllocationSettings(start="upper")
    with pytest.raises(AllocationError, match=r"model returned NaN/inf for \d+ of 20000 rows .* on the CRN draws"):
        allocate(raw_clutch, wide, CLUTCH_REQ, "monte_carlo", samples=20_000, seed=SEED, verify=False,
                 settings=AllocationSettings(start="upper", nan_policy="raise"))
    res = allocate(raw_clutch, wide, CLUTCH_REQ, "monte_carlo", samples=20_000, seed=SEED, verify_samples=200_000,
                   settings=upper)
    assert res.nan_policy == "nonconforming" and res.converged and res.verified.passed
    assert res.to_dict()["nan_policy"] == "nonconforming"
    guarded = allocate(guarded_clutch, wide, CLUTCH_REQ, "monte_carlo", samples=20_000, seed=SEED,
                       verify_samples=200_000, settings=upper)
    assert res.cost == pytest.approx(guarded.cost, rel=2e-3)
    assert max(res.values) < 0.1  # far inside the bounds: no assembly at the optimum fails to build
    # the loosest tolerances themselves: every failed assembly counted outside, as part of the rate
    v = verify(raw_clutch, wide, CLUTCH_REQ, {"hub": 1.0, "roller": 1.0, "cage": 1.0}, samples=20_000, seed=3)
    assert v.outputs[0].nonconforming > 0.3 * 20_000 and v.outputs[0].outside >= v.outputs[0].nonconforming
    assert "NaN/inf (nonconforming)" in v.describe()


def _two_input_model(X):
    """y = x0, except NaN where x1 ≥ 1 and −inf where x1 < −2 (x1 is a standard normal in the tests)."""
    y = X[:, 0].copy()
    y[X[:, 1] >= 1.0] = np.nan
    y[X[:, 1] < -2.0] = -np.inf
    return y


TWO = [Input("a", 0.0, 0.3, cost=Cost.reciprocal(1.0)), Input("b", 0.0, 3.0, cost=Cost.reciprocal(1.0))]
ONE_SIDED = Requirement(upper=10.0, rate=0.5)  # every finite row is inside: the rate is the nonconforming count's


def test_nonconforming_rows_are_counted_outside_exactly():
    """NaN and −inf rows are outside (−inf ≤ upper would otherwise count as inside), in the verification
    and on the CRN rows, exactly as many as the draws make; the moments are the finite rows'."""
    n = 70_000  # two verification blocks
    v = verify(_two_input_model, TWO, ONE_SIDED, samples=n, seed=7)
    z1 = np.concatenate([block_normals(7, 0, 65_536, 2)[:, 1], block_normals(7, 1, n - 65_536, 2)[:, 1]])
    bad = int(np.sum((z1 >= 1.0) | (z1 < -2.0)))
    out = v.outputs[0]
    assert out.nonconforming == bad and out.outside == bad and v.rate == pytest.approx(1 - bad / n, abs=0)
    assert math.isfinite(out.mean) and out.std == pytest.approx(0.1, rel=0.02)  # x0: σ = 0.3/3, finite rows
    z = crn_draws(SEED, 5000, 2)
    rate = crn_rate(_two_input_model, TWO, ONE_SIDED, samples=5000, seed=SEED)
    assert rate == pytest.approx(1 - np.mean((z[:, 1] >= 1.0) | (z[:, 1] < -2.0)), abs=0)
    with pytest.raises(AllocationError, match=r"model returned NaN/inf"):
        verify(_two_input_model, TWO, ONE_SIDED, samples=5000, seed=7, nan_policy="raise")


def test_nan_policy_is_checked():
    with pytest.raises(ArgumentError, match=r"nan_policy='omit': must be \"nonconforming\""):
        AllocationSettings(nan_policy="omit")
    with pytest.raises(ArgumentError, match=r"needs a requirement with limits"):
        verify(lambda X: X[:, 0], TWO, Requirement(std_max=1.0), samples=1000, seed=1, nan_policy="nonconforming")
    with pytest.raises(AllocationError, match=r"NaN/inf at the nominal: an allocation needs a model defined"):
        allocate(lambda X: np.full(len(X), np.nan), TWO, ONE_SIDED, "monte_carlo", samples=1000, verify=False)


# ----------------------------------------------------------------------------- convergence


def test_the_optimiser_says_how_it_stopped_and_restarts_until_it_converges():
    inputs = clutch_inputs(0.2)
    short = allocate(guarded_clutch, inputs, CLUTCH_REQ, "monte_carlo", samples=20_000, seed=SEED, verify=False,
                     settings=AllocationSettings(maxiter=2, restarts=0))
    c = short.convergence
    assert isinstance(c, Convergence) and not short.converged and c.criterion == "" and c.iterations == 2
    assert c.status == 9 and "Iteration limit" in c.message and c.restarts == 0
    assert "NOT converged after 2 iterations" in str(short.summary())
    assert short.to_dict()["convergence"]["converged"] is False
    refined = allocate(guarded_clutch, inputs, CLUTCH_REQ, "monte_carlo", samples=20_000, seed=SEED, verify=False,
                       settings=AllocationSettings(maxiter=2, restarts=30))
    c = refined.convergence
    assert refined.converged and c.restarts >= 1 and c.iterations <= 2 * (c.restarts + 1)
    full = allocate(guarded_clutch, inputs, CLUTCH_REQ, "monte_carlo", samples=20_000, seed=SEED, verify=False)
    assert full.converged and refined.cost == pytest.approx(full.cost, rel=1e-3)
    # the result meets the CRN constraint at its internal target (the free tolerances were scaled onto it)
    problem = build_problem(inputs)
    crn = CRN(guarded_clutch, problem, CLUTCH_REQ, linearise(guarded_clutch, problem).y0, samples=20_000, seed=SEED)
    for r in (short, refined, full):
        assert float(crn.constraint(np.array(r.values), r.target)[0]) >= 0
    rss = allocate(guarded_clutch, inputs, CLUTCH_REQ, "rss", verify=False)
    assert rss.converged and rss.convergence.criterion == "closed form"


# ----------------------------------------------------------------------------- inputs at a bound

A5 = np.array([1.0, 1.0, 0.0, 0.35, 2.0])


def _five(X):
    return X @ A5


FIVE = [Input("x0", 0.0, 0.5, cost=Cost.reciprocal(1.0), bounds=(0.001, 5.0)),
        Input("x1", 0.0, 0.5, cost=Cost.reciprocal(1.0), bounds=(0.001, 5.0)),
        Input("x2", 0.0, 0.1, cost=Cost.reciprocal(1.0), bounds=(0.001, 0.5)),  # no effect: relaxes to its bound
        Input("x3", 0.0, 0.5, cost=Cost.reciprocal(1.0), bounds=(0.001, 1.0)),  # small effect: held by its bound
        Input("x4", 0.0, 0.5, cost=Cost.reciprocal(0.1), bounds=(0.3, 1.0))]   # cheap to tighten: lower bound
FIVE_REQ = Requirement(lower=-1.0, upper=1.0, rate=0.99)


@pytest.mark.parametrize("method", ["rss", "monte_carlo"])
def test_every_variable_at_a_bound_says_why(method):
    res = allocate(_five, FIVE, FIVE_REQ, method, samples=20_000, seed=3, verify=False)
    why = res.at_bounds
    assert set(why) == {"x2", "x3", "x4"}
    assert (why["x2"].bound, why["x2"].reason) == ("upper", "unconstrained") and why["x2"].effect == (0.0,)
    assert "no requirement constrains this input" in why["x2"].describe()
    assert (why["x3"].bound, why["x3"].reason, why["x3"].outputs) == ("upper", "bound", (0,))
    assert 0 < why["x3"].price < 1  # loosening it costs the requirement less than it saves
    assert (why["x4"].bound, why["x4"].reason) == ("lower", "requirement") and why["x4"].price > 1
    state = res.constraints[0]
    assert state.active and state.multiplier > 0
    frame = res.to_frame()
    assert frame.loc["x2", "bound_reason"] == "unconstrained" and frame.loc["x0", "at_bound"] in (None, np.nan)
    assert "at its upper bound: x2: no requirement constrains this input" in str(res.summary())


def test_the_noise_of_a_crn_derivative_is_its_spread_over_seeds():
    """The standard error :func:`crn_gradient` gives (which decides "zero within the noise") agrees with
    the spread of the derivative over 30 independent CRN samples, within 35 %."""
    problem = build_problem(FIVE)
    y0 = linearise(_five, problem).y0
    x = np.array([0.66, 0.68, 0.5, 1.0, 0.3])
    G, se = zip(*(crn_gradient(CRN(_five, problem, FIVE_REQ, y0, samples=20_000, seed=s), 0.991, x)
                  for s in range(30)), strict=True)
    spread, mean_se = np.std(np.array(G)[:, 0], axis=0, ddof=1), np.mean(np.array(se)[:, 0], axis=0)
    seen = spread > 0
    assert np.all(np.abs(mean_se[seen] / spread[seen] - 1) < 0.35), (mean_se, spread)
    assert spread[2] == mean_se[2] == 0  # the input without effect: exactly zero, no noise


# ----------------------------------------------------------------------------- drawing values


def test_drawing_values_are_iso_3_preferred_numbers_or_steps():
    r10 = Drawing.preferred("R10")
    assert [r10.floor(v) for v in (3.2, 3.15, 0.0499, 80.0, 99.9)] == [3.15, 3.15, 0.04, 80.0, 80.0]
    assert [r10.up(v) for v in (3.15, 8.0, 9.99)] == [4.0, 10.0, 10.0]
    assert r10.down(4.0) == 3.15 and SERIES["R20"][11] == 3.55
    um = Drawing.steps(0.5, unit=1e-3, label="µm")  # model units mm, drawing values multiples of 0.5 µm
    assert um.floor(0.01234) == pytest.approx(0.012) and um.up(0.012) == pytest.approx(0.0125)
    assert um.floor(0.0004) is None
    with pytest.raises(AllocationError, match="needs a step or a series"):
        Drawing()
    with pytest.raises(ArgumentError, match=r"series='R7': must be one of R5, R10, R20, R40"):
        Drawing.preferred("R7")


@pytest.mark.parametrize("method", ["rss", "monte_carlo"])
def test_the_rounded_set_is_the_result_and_is_verified(method):
    inputs = clutch_inputs(0.2)
    draw = Drawing.steps(0.001)  # whole µm of a tolerance in mm
    res = allocate(guarded_clutch, inputs, CLUTCH_REQ, method, samples=20_000, seed=SEED, verify_samples=200_000,
                   settings=AllocationSettings(drawing=draw))
    d = res.drawing
    assert d is not None and d.rounded and d.names == ("hub", "roller", "cage")
    assert all(abs(v * 1000 - round(v * 1000)) < 1e-9 for v in res.values)  # whole µm
    assert res.values != d.before and res.cost == pytest.approx(d.cost) and d.cost_before == pytest.approx(
        allocate(guarded_clutch, inputs, CLUTCH_REQ, method, samples=20_000, seed=SEED, verify=False,
                 verify_samples=200_000).cost)
    again = verify(guarded_clutch, inputs, CLUTCH_REQ, res.tolerances, samples=200_000, seed=res.verified.seed)
    assert again.rate == res.verified.rate  # the verification is of the rounded set
    if method == "monte_carlo":  # the rounded set meets the optimiser's own CRN constraint
        problem = build_problem(inputs)
        crn = CRN(guarded_clutch, problem, CLUTCH_REQ, linearise(guarded_clutch, problem).y0, samples=20_000,
                  seed=SEED)
        assert float(crn.constraint(np.array(res.values), res.target)[0]) >= 0
        assert res.verified.passed
    assert "drawing values: multiples of 0.001" in str(res.summary())
    with pytest.raises(AllocationError, match=r"drawing: 'wheel' is not a design variable"):
        allocate(guarded_clutch, inputs, CLUTCH_REQ, method, verify=False,
                 settings=AllocationSettings(drawing={"wheel": draw}))


def test_a_warm_start_is_checked():
    inputs = clutch_inputs(0.2)
    res = allocate(guarded_clutch, inputs, CLUTCH_REQ, "monte_carlo", samples=20_000, seed=SEED, verify=False,
                   settings=AllocationSettings(start={"hub": 0.05, "roller": 0.03}))
    assert res.converged and "started from given tolerances" in res.notes
    with pytest.raises(AllocationError, match=r"start: 'wheel' is not a design variable"):
        allocate(guarded_clutch, inputs, CLUTCH_REQ, "monte_carlo", samples=1000, verify=False,
                 settings=AllocationSettings(start={"wheel": 0.05}))
