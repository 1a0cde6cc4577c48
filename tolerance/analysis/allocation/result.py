"""The frozen result of an allocation, its printable summary, table and JSON form."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...summaries.layout import Summary, Table
from .baseline import Baseline
from .binding import BoundReason, ConstraintState
from .convergence import Convergence
from .drawing import DrawingRecord
from .inputs import Input, Requirement
from .verify import Verification

__all__ = ["AllocationResult"]


def _plain(v):
    """A JSON-safe copy: plain floats/ints/lists, inf/NaN as None."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, int) and not hasattr(v, "dtype"):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if hasattr(v, "dtype") and str(getattr(v, "dtype", "")).startswith(("int", "uint")):
        return int(v)
    return f if math.isfinite(f) else None


def _g(v: float | None, digits: int = 6) -> str:
    return "—" if v is None else f"{v:.{digits}g}"


@dataclass(frozen=True)
class AllocationResult:
    """An allocation: the tolerances, their cost, the method's record and the verification.

    Per-input values are kept as tuples in input order; ``tolerances``,
    ``start_tolerances``, ``sensitivities`` and ``contributions`` give fresh dicts
    (name → value). A sensitivity or contribution is a float for a one-output model and
    a tuple (one per output column) otherwise. ``contributions`` are each input's share
    (a_i·σ_i)²/Σ_j (a_j·σ_j)² of the linear output variance at the allocated tolerances.
    ``convergence`` says how the optimiser stopped; ``bound_reasons`` why each design variable
    that ends at a bound is there, ``constraints`` the state of each output's constraint (both at
    the solution before rounding); ``drawing`` how the solution was rounded to drawing values
    (None: not rounded; the values are then the solution itself); ``nonconforming`` the CRN rows at
    the allocation whose output was NaN or inf (with ``nan_policy`` "nonconforming").
    """

    method: str
    solver: str
    requirement: Requirement
    inputs: tuple[Input, ...]
    roles: tuple[str, ...]  #: per input: "design", "fixed" or "group <name>"
    values: tuple[float, ...]  #: allocated tolerance per input (fixed inputs: theirs)
    input_costs: tuple[float | None, ...]  #: cost per input at the allocated tolerance
    cost: float
    start_cost: float
    iterations: int
    evaluations: int  #: model calls of the optimiser (linearisation included)
    feasible: bool
    best_reachable: float | None  #: when infeasible: the best rate/std/worst-case deviation reachable
    baseline: Baseline | None
    sensitivity_values: tuple  #: a_i per input (float, or tuple per output)
    contribution_values: tuple
    nominal_output: float | tuple
    linearisation: str  #: "gradient" or "finite differences"
    seed: int
    samples: int | None  #: CRN rows (monte_carlo)
    target: float | None  #: the CRN optimiser's internal rate/std target (monte_carlo)
    margin: str | None  #: how the target was set
    crn_measure: float | tuple | None  #: the CRN rate (or std) at the allocated tolerances
    verified: Verification | None
    notes: tuple[str, ...] = ()
    convergence: Convergence | None = None
    bound_reasons: tuple[BoundReason, ...] = ()
    constraints: tuple[ConstraintState, ...] = ()
    drawing: DrawingRecord | None = None
    nan_policy: str = "raise"
    nonconforming: int | tuple | None = None

    # ------------------------------------------------------------------ mappings

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.inputs)

    @property
    def tolerances(self) -> dict[str, float]:
        return dict(zip(self.names, self.values, strict=True))

    @property
    def start_tolerances(self) -> dict[str, float]:
        return {i.name: i.tolerance for i in self.inputs}

    @property
    def sensitivities(self) -> dict:
        return dict(zip(self.names, self.sensitivity_values, strict=True))

    @property
    def contributions(self) -> dict:
        return dict(zip(self.names, self.contribution_values, strict=True))

    @property
    def converged(self) -> bool:
        """The optimiser reached its optimum within its tolerance (:mod:`.convergence`)."""
        return self.convergence is not None and self.convergence.converged

    @property
    def at_bounds(self) -> dict[str, BoundReason]:
        """Design variable (input or group name) → why it ends at a bound."""
        return {r.name: r for r in self.bound_reasons}

    def _variable(self, i: int) -> str | None:
        """The design variable input i belongs to (None: fixed)."""
        return None if self.roles[i] == "fixed" else (self.inputs[i].group or self.inputs[i].name)

    @property
    def saving(self) -> float | None:
        """Fractional cost saving against the baseline (None without a feasible baseline)."""
        if self.baseline is None or not self.baseline.feasible or self.baseline.cost == 0:
            return None
        return (self.baseline.cost - self.cost) / self.baseline.cost

    # ------------------------------------------------------------------ views

    def to_frame(self):
        """One row per input (pandas DataFrame)."""
        import pandas as pd

        rows = []
        at = self.at_bounds
        for n, (i, r, t, c, a, s) in enumerate(zip(self.inputs, self.roles, self.values, self.input_costs,
                                                   self.sensitivity_values, self.contribution_values, strict=True)):
            why = at.get(self._variable(n))
            row = {"name": i.name, "role": r, "distribution": i.distribution, "k": i.k,
                   "nominal": i.nominal, "start_tolerance": i.tolerance, "tolerance": t,
                   "change_pct": 100 * (t - i.tolerance) / i.tolerance, "cost": c,
                   "lower_bound": i.bounds[0], "upper_bound": i.bounds[1],
                   "at_bound": None if why is None else why.bound, "bound_reason": None if why is None else why.reason}
            if isinstance(a, tuple):
                row.update({f"sensitivity[{j}]": v for j, v in enumerate(a)})
                row.update({f"contribution[{j}]": v for j, v in enumerate(s)})
            else:
                row.update(sensitivity=a, contribution=s)
            rows.append(row)
        return pd.DataFrame(rows).set_index("name")

    def summary(self) -> Summary:
        """Inputs table, costs and saving, the method's record and the verification line."""
        rows = []
        for i, r, t, c in zip(self.inputs, self.roles, self.values, self.input_costs, strict=True):
            rows.append((i.name, r, i.distribution, _g(i.nominal), _g(i.tolerance), _g(t),
                         f"{100 * (t - i.tolerance) / i.tolerance:+.1f}", _g(c)))
        table = Table(header=("input", "role", "dist.", "nominal", "start ±", "allocated ±", "change %", "cost"),
                      rows=rows, align=("<", "<", "<", ">", ">", ">", ">", ">"))
        lines = [f"requirement: {self.requirement.describe()}; method {self.method} ({self.solver}): "
                 f"iterations {self.iterations}, model calls {self.evaluations}, seed {self.seed}"]
        if self.convergence is not None:
            lines.append(self.convergence.describe())
        if self.target is not None:
            lines.append(f"CRN: {self.samples:,} rows, internal target {self.target:.6g} ({self.margin}); "
                         f"at the allocation {_fmt_measure(self.crn_measure)}")
        if self.nonconforming is not None and any(_as_tuple(self.nonconforming)):
            lines.append(f"nonconforming (NaN/inf, counted outside): {_fmt_count(self.nonconforming)} of the "
                         f"{self.samples:,} CRN rows at the allocation")
        if not self.feasible:
            lines.append(f"INFEASIBLE: the best reachable is {_g(self.best_reachable)}; "
                         "the tolerances shown are the lower bounds")
        cost = f"cost: {self.cost:.6g} (start {self.start_cost:.6g})"
        if self.baseline is not None:
            b = self.baseline
            cost += (f"; baseline (uniform scaling ×{b.scale:.4g}): {b.cost:.6g}" if b.feasible
                     else "; baseline (uniform scaling): infeasible")
            if self.saving is not None:
                cost += f"; saving {100 * self.saving:.1f}%"
        blocks = [*lines, table, cost]
        if self.drawing is not None:
            d = self.drawing
            blocks.append(f"drawing values: {d.rule}; cost {d.cost_before:.6g} before rounding, {d.cost:.6g} after "
                          f"({d.moves_up} step{'s' if d.moves_up != 1 else ''} up from the rounded-down set"
                          + (f", {d.moves_down} down" if d.moves_down else "") + ")")
        single = not isinstance(self.nominal_output, tuple)
        for r in self.bound_reasons:
            blocks.append(f"at its {r.bound} bound: {r.name}: {r.describe(None if not single else ['the requirement'])}")
        if self.verified is not None:
            blocks.append(self.verified.describe())
        blocks += [f"note: {n}" for n in self.notes]
        return Summary(title=f"Tolerance allocation ({self.method})", blocks=blocks)

    def __str__(self) -> str:
        return str(self.summary())

    def to_dict(self) -> dict:
        """JSON-safe dict (plain floats, lists; an infinite bound or value as None)."""
        d = {
            "method": self.method, "solver": self.solver, "requirement": self.requirement.to_dict(),
            "inputs": [i.to_dict() | {"role": r} for i, r in zip(self.inputs, self.roles, strict=True)],
            "tolerances": self.tolerances, "start_tolerances": self.start_tolerances,
            "input_costs": dict(zip(self.names, self.input_costs, strict=True)),
            "cost": self.cost, "start_cost": self.start_cost, "iterations": self.iterations,
            "evaluations": self.evaluations, "feasible": self.feasible, "best_reachable": self.best_reachable,
            "baseline": None if self.baseline is None else self.baseline.to_dict(), "saving": self.saving,
            "sensitivities": self.sensitivities, "contributions": self.contributions,
            "nominal_output": self.nominal_output, "linearisation": self.linearisation, "seed": self.seed,
            "samples": self.samples, "target": self.target, "margin": self.margin, "crn_measure": self.crn_measure,
            "verified": None if self.verified is None else self.verified.to_dict(), "notes": list(self.notes),
            "converged": self.converged,
            "convergence": None if self.convergence is None else self.convergence.to_dict(),
            "bound_reasons": [r.to_dict() for r in self.bound_reasons],
            "constraints": [c.to_dict() for c in self.constraints],
            "drawing": None if self.drawing is None else self.drawing.to_dict(),
            "nan_policy": self.nan_policy, "nonconforming": self.nonconforming,
        }
        return _plain(d)


def _as_tuple(v) -> tuple:
    return v if isinstance(v, tuple) else (v,)


def _fmt_count(v) -> str:
    return ", ".join(f"{c:,}" for c in _as_tuple(v))


def _fmt_measure(m) -> str:
    if m is None:
        return "—"
    if isinstance(m, tuple):
        return "(" + ", ".join(f"{v:.6g}" for v in m) + ")"
    return f"{m:.6g}"
