"""Drawing values: the allocated tolerances rounded to values a drawing can carry (docs/allocation.md).

A :class:`Drawing` says which values a tolerance may take, in a unit of its own (µm, arcsec …):

* ``Drawing.steps(s, unit=…)``: the multiples of a rounding step s (``k·s``, k ≥ 1);
* ``Drawing.preferred("R20", unit=…)``: the ISO 3 preferred numbers of a series, R5, R10, R20 or
  R40 (the rounded values of ISO 3 / ISO 497: R10 is 1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8
  and their decades).

``unit`` is the size of one drawing unit in the model's units (a tolerance t is the drawing value
t/unit). :func:`round_to_drawing` rounds a solution x of the optimiser onto those values while
keeping the requirement's constraint g(x) ≥ 0 (the optimiser's own: the CRN constraint at its
internal target, or the linear one):

1. every design variable goes to the largest drawing value ≤ x_v within its bounds (the smallest
   within them if none is below x_v); tightening never loses the rate of a monotone model;
2. if that point still fails the constraint (a model that is not monotone), the variables step one
   drawing value down, the step that gains the most constraint per cost first, until it holds;
3. then, greedily, one variable at a time moves one drawing value up, the move that saves the most
   cost per unit of constraint it uses first, while the constraint holds and the bounds allow.

The rounded set is the allocation's result; it is verified like any other, and its rounding is
recorded (:class:`DrawingRecord`: the values before rounding, the cost before and after, the moves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import AllocationArgumentError, AllocationError
from .values import real_number

__all__ = ["Drawing", "DrawingRecord", "round_to_drawing", "drawings_for", "SERIES", "MAX_MOVES"]

#: ISO 3 preferred numbers (the rounded values of ISO 3 / ISO 497) in one decade.
SERIES = {
    "R5": (1.00, 1.60, 2.50, 4.00, 6.30),
    "R10": (1.00, 1.25, 1.60, 2.00, 2.50, 3.15, 4.00, 5.00, 6.30, 8.00),
    "R20": (1.00, 1.12, 1.25, 1.40, 1.60, 1.80, 2.00, 2.24, 2.50, 2.80, 3.15, 3.55, 4.00, 4.50, 5.00, 5.60, 6.30,
            7.10, 8.00, 9.00),
    "R40": (1.00, 1.06, 1.12, 1.18, 1.25, 1.32, 1.40, 1.50, 1.60, 1.70, 1.80, 1.90, 2.00, 2.12, 2.24, 2.36, 2.50,
            2.65, 2.80, 3.00, 3.15, 3.35, 3.55, 3.75, 4.00, 4.25, 4.50, 4.75, 5.00, 5.30, 5.60, 6.00, 6.30, 6.70,
            7.10, 7.50, 8.00, 8.50, 9.00, 9.50),
}
#: Greedy moves (down and up) at most per design variable.
MAX_MOVES = 8
_SLACK = 1e-9  #: relative slack when comparing a value with a drawing value or a bound


@dataclass(frozen=True)
class Drawing:
    """The values a tolerance may take on a drawing (module docstring)."""

    step: float | None = None  #: rounding step, in drawing units
    series: str | None = None  #: "R5", "R10", "R20" or "R40"
    unit: float = 1.0  #: one drawing unit in the model's units
    label: str = ""  #: the drawing unit's name, for messages ("µm")

    def __post_init__(self):
        if (self.step is None) == (self.series is None):
            raise AllocationError("a Drawing needs a step or a series (Drawing.steps or Drawing.preferred), not both")
        if self.series is not None and self.series not in SERIES:
            raise AllocationArgumentError("series", self.series, f"must be one of {', '.join(SERIES)} (ISO 3)")
        if self.step is not None:
            step = real_number("step", self.step)
            if not (step > 0 and math.isfinite(step)):
                raise AllocationArgumentError("step", self.step, "must be a finite number > 0")
            object.__setattr__(self, "step", step)
        unit = real_number("unit", self.unit)
        if not (unit > 0 and math.isfinite(unit)):
            raise AllocationArgumentError("unit", self.unit, "must be a finite number > 0")
        object.__setattr__(self, "unit", unit)

    @classmethod
    def steps(cls, step: float, unit: float = 1.0, label: str = "") -> Drawing:
        return cls(step=step, unit=unit, label=label)

    @classmethod
    def preferred(cls, series: str, unit: float = 1.0, label: str = "") -> Drawing:
        return cls(series=series, unit=unit, label=label)

    def describe(self) -> str:
        unit = f" {self.label}" if self.label else ""
        if self.series is not None:
            return f"ISO 3 preferred numbers {self.series}{(' in' + unit) if unit else ''}"
        return f"multiples of {self.step:g}{unit}"

    def floor(self, t: float) -> float | None:
        """The largest drawing value ≤ t (model units), or None."""
        v = t / self.unit * (1 + _SLACK)
        if self.step is not None:
            k = math.floor(v / self.step)
            return k * self.step * self.unit if k >= 1 else None
        e = math.floor(math.log10(v))
        for exp in (e + 1, e, e - 1):  # the decade of v, guarded against log10's rounding
            below = [m * 10.0**exp for m in SERIES[self.series] if m * 10.0**exp <= v]
            if below:
                return float(f"{max(below):.12g}") * self.unit
        return None

    def up(self, t: float) -> float:
        """The smallest drawing value > t (model units)."""
        v = t / self.unit * (1 + _SLACK)
        if self.step is not None:
            return (math.floor(v / self.step) + 1) * self.step * self.unit
        e = math.floor(math.log10(v))
        for exp in (e - 1, e, e + 1):
            above = [m * 10.0**exp for m in (*SERIES[self.series], 10.0) if m * 10.0**exp > v]
            if above:
                return float(f"{min(above):.12g}") * self.unit
        raise AssertionError("unreachable")

    def down(self, t: float) -> float | None:
        """The largest drawing value < t (model units), or None."""
        return self.floor(t * (1 - 4 * _SLACK) / (1 + _SLACK) ** 2)

    def to_dict(self) -> dict:
        return {"step": self.step, "series": self.series, "unit": self.unit, "label": self.label}


@dataclass(frozen=True)
class DrawingRecord:
    """How a solution was rounded: the design variables, their values before, the cost before and after,
    the moves and the rule(s)."""

    names: tuple[str, ...]
    rule: str
    before: tuple[float, ...]
    cost_before: float
    cost: float
    moves_up: int
    moves_down: int
    rounded: bool  #: False: some variable has no drawing value within its bounds (left unrounded)
    note: str = ""

    def to_dict(self) -> dict:
        return {"names": list(self.names), "rule": self.rule, "before": list(self.before), "cost_before": self.cost_before, "cost": self.cost,
                "moves_up": self.moves_up, "moves_down": self.moves_down, "rounded": self.rounded, "note": self.note}


def drawings_for(problem, drawing) -> list[Drawing | None]:
    """Per design variable its :class:`Drawing`: ``drawing`` for all, or a mapping {variable name: Drawing}
    (a group by its group name; a variable not named is not rounded)."""
    if drawing is None:
        return [None] * problem.n_vars
    if isinstance(drawing, Drawing):
        return [drawing] * problem.n_vars
    try:
        items = dict(drawing)
    except (TypeError, ValueError):
        raise AllocationArgumentError("drawing", drawing, "must be a Drawing or a mapping name -> Drawing") from None
    for name, d in items.items():
        if name not in problem.var_names:
            raise AllocationError(f"drawing: {name!r} is not a design variable; they are {', '.join(problem.var_names)}")
        if not isinstance(d, Drawing):
            raise AllocationArgumentError(f"drawing[{name!r}]", d, "must be a Drawing")
    return [items.get(n) for n in problem.var_names]


def _within(problem, v: int, d: Drawing, x: float) -> float | None:
    """The largest drawing value ≤ x within variable v's bounds, else the smallest within them, else None."""
    lo, hi = float(problem.lower[v]), float(problem.upper[v])
    f = d.floor(min(x, hi))
    if f is not None and f >= lo * (1 - _SLACK):
        return f
    u = d.up(lo * (1 - 2 * _SLACK))
    return u if u <= hi * (1 + _SLACK) else None


def round_to_drawing(problem, x, g, drawings) -> tuple[np.ndarray, DrawingRecord]:
    """Round design values ``x`` (V,) onto ``drawings`` (per variable, None: not rounded) keeping
    ``g(x) ≥ 0`` (the constraint, (m,)); see the module docstring."""
    x = np.asarray(x, dtype=float)
    r = x.copy()
    missing = []
    head = (tuple(problem.var_names), "; ".join(dict.fromkeys(d.describe() for d in drawings if d is not None)),
            tuple(float(v) for v in x))
    for v, d in enumerate(drawings):
        if d is None:
            continue
        w = _within(problem, v, d, x[v])
        if w is None:
            missing.append(problem.var_names[v])
        else:
            r[v] = w
    cost = problem.var_cost
    slack = float(np.min(g(r)))
    downs = ups = 0
    while slack < 0 and downs < MAX_MOVES * len(x):  # a model that is not monotone: tighten until it holds
        best = None
        for v, d in enumerate(drawings):
            t = None if d is None else d.down(r[v])
            if t is None or t < problem.lower[v] * (1 - _SLACK):
                continue
            trial = r.copy()
            trial[v] = t
            s = float(np.min(g(trial)))
            gain = (s - slack) / max(cost(trial)[v] - cost(r)[v], 1e-300)
            if best is None or gain > best[0]:
                best = (gain, trial, s)
        if best is None:
            break
        _, r, slack = best
        downs += 1
    if slack < 0:
        return x, DrawingRecord(*head, problem.cost(x), problem.cost(x), 0, 0, False,
                                "no set of drawing values within the bounds meets the requirement: not rounded")
    while ups < MAX_MOVES * len(x):
        best = None
        for v, d in enumerate(drawings):
            if d is None:
                continue
            t = d.up(r[v])
            if t > problem.upper[v] * (1 + _SLACK):
                continue
            trial = r.copy()
            trial[v] = t
            s = float(np.min(g(trial)))
            if s < 0:
                continue
            ratio = (cost(r)[v] - cost(trial)[v]) / max(slack - s, 1e-300)
            if best is None or ratio > best[0]:
                best = (ratio, trial, s)
        if best is None:
            break
        _, r, slack = best
        ups += 1
    note = "" if not missing else f"no drawing value within the bounds of {', '.join(missing)}: left unrounded"
    return r, DrawingRecord(*head, problem.cost(x), problem.cost(r), ups, downs, not missing, note)
