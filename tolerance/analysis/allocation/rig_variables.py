"""The design variables of a rig allocation, one row each: start, allocated (and before rounding to
drawing values), bounds, costs, the inputs it sets, and why it ends at a bound (:mod:`.binding`).

A design variable is an input that is neither fixed nor grouped, or a group: the elevator pair
(``drive.elevators``) and each kind of identification (``identification.length``,
``identification.angle``). The generic engine names a group by its group name (``elevators``);
these rows by the rig's (``drive.elevators``).
"""

from __future__ import annotations

from dataclasses import dataclass

from .result import AllocationResult
from .rig import RigModel, display_unit

__all__ = ["VariableRow", "design_variables", "variable_rows", "unconstrained_warning", "direction",
           "describe_cost", "requirement_names", "display_value"]


def display_value(value: float, quantity: str) -> float:
    """A tolerance (mm or rad) in the display unit of its kind (µm, ″), to 12 significant digits, so that a
    drawing value reads as one (14, not 13.999999999999998 after the round trip through radians)."""
    return float(f"{value / display_unit(quantity)[1]:.12g}")


def design_variables(inputs) -> list[tuple[str, list[int]]]:
    """Design variables: (name, indices of the inputs they set), in input order; groups once."""
    out: dict[str, list[int]] = {}
    for i, inp in enumerate(inputs):
        if inp.fixed:
            continue
        key = inp.group or inp.name
        if inp.group and not inp.group.startswith("identification"):
            key = f"drive.{inp.group}"
        out.setdefault(key, []).append(i)
    return list(out.items())


def describe_cost(cost, quantity: str) -> str:
    """A cost model in the display unit of its tolerance: ``100/t`` (t in µm)."""
    unit, f = display_unit(quantity)
    label = {"um": "µm", "arcsec": "″"}[unit]
    if cost.kind == "reciprocal_power":
        B = cost.B / f**cost.k
        body = f"{B:.4g}/t" + ("" if cost.k == 1 else f"^{cost.k:g}")
        return (f"{cost.A:g} + " if cost.A else "") + body + f" (t in {label})"
    if cost.kind == "exponential":
        return f"{cost.A:.4g}·exp(−{cost.B * f:.4g}·t) (t in {label})"
    return "custom"


def direction(start: float, allocated: float) -> str:
    """``"tighten"``, ``"loosen"`` or ``"keep"`` (within 0.05 %)."""
    if allocated < start * (1 - 5e-4):
        return "tighten"
    return "loosen" if allocated > start * (1 + 5e-4) else "keep"


def requirement_names(modes) -> list[str]:
    """How the report names each output column's requirement."""
    return [f"the qualified rate in {getattr(m, 'name', m)}" for m in modes]


@dataclass(frozen=True)
class VariableRow:
    """One design variable of a rig allocation; tolerances in internal units (mm, rad)."""

    name: str
    quantity: str  #: "length" or "angle"
    start: float
    allocated: float  #: the result (rounded to drawing values when the study asks)
    unrounded: float  #: the optimiser's value before rounding
    bounds: tuple[float, float]
    cost_start: float
    cost: float
    inputs: tuple[str, ...]
    cost_model: str
    bound: str | None = None  #: "lower" or "upper" if the optimiser's value ends at a bound
    reason: str | None = None  #: :data:`~.binding.REASONS`
    reason_text: str | None = None
    binding: tuple[str, ...] = ()  #: the modes whose requirement sees it, when at a bound

    def to_dict(self) -> dict:
        unit, q = display_unit(self.quantity)[0], self.quantity
        return {"name": self.name, "quantity": q, "unit": unit, "cost_model": self.cost_model,
                "start": display_value(self.start, q), "allocated": display_value(self.allocated, q),
                "unrounded": display_value(self.unrounded, q), "bounds": [display_value(b, q) for b in self.bounds],
                "cost_start": self.cost_start, "cost": self.cost,
                "change_pct": 100.0 * (self.allocated / self.start - 1.0),
                "direction": direction(self.start, self.allocated), "inputs": list(self.inputs),
                "at_bound": self.bound, "bound_reason": self.reason, "bound_text": self.reason_text,
                "binding_modes": list(self.binding)}


def variable_rows(model: RigModel, inputs, res: AllocationResult) -> list[VariableRow]:
    """One :class:`VariableRow` per design variable of ``res`` (an allocation on ``inputs``)."""
    rows = []
    alloc = res.tolerances
    names = [m.name for m in model.modes]
    before = {} if res.drawing is None else dict(zip(res.drawing.names, res.drawing.before, strict=True))
    reasons = res.at_bounds
    for name, idx in design_variables(inputs):
        first = inputs[idx[0]]
        key = first.group or first.name  # the generic engine's name of the variable
        q = model.slots[idx[0]].quantity
        costs = [inputs[i].cost for i in idx if inputs[i].cost is not None]
        per = "" if len(costs) <= 1 else f" per member (×{len(costs)})"
        why = reasons.get(key)
        rows.append(VariableRow(
            name=name, quantity=q, start=float(first.tolerance), allocated=float(alloc[first.name]),
            unrounded=float(before.get(key, alloc[first.name])), bounds=tuple(first.bounds),
            cost_start=float(sum(c(first.tolerance) for c in costs)), cost=float(sum(c(alloc[first.name]) for c in costs)),
            inputs=tuple(inputs[i].name for i in idx), cost_model=(describe_cost(costs[0], q) + per) if costs else "—",
            bound=None if why is None else why.bound, reason=None if why is None else why.reason,
            reason_text=None if why is None else why.describe(requirement_names(model.modes)),
            binding=() if why is None else tuple(names[j] for j in why.outputs)))
    return rows


def unconstrained_warning(rows: list[VariableRow]) -> str | None:
    """The page-1 warning when variables relax to their upper bounds because nothing constrains them."""
    free = [r.name for r in rows if r.reason == "unconstrained"]
    if not free:
        return None
    n = len(free)
    return (f"{n} design variable{'s' if n > 1 else ''} relax{'' if n > 1 else 'es'} to {'their' if n > 1 else 'its'} "
            f"upper bound{'s' if n > 1 else ''} because no requirement of the study constrains "
            f"{'them' if n > 1 else 'it'}: {', '.join(free)}. Their tolerances are set by the bounds alone; a "
            "requirement the study does not state (e.g. an in-plane offset the axial gap cannot see) may need them "
            "tighter.")
