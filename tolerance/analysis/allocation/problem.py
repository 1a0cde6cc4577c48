"""The validated allocation problem: inputs mapped onto design variables.

A design variable is one free tolerance: an input that is neither fixed nor grouped,
or a whole group (its members share the value). Fixed inputs keep their tolerance.
:func:`build_problem` checks the inputs as a set (duplicate names, group consistency,
costs present and decreasing on the bounds) and makes the arrays the solvers use.

Bounds. The allocated tolerance lies in the input's ``bounds``; a lower bound of 0 is
exclusive and stands for ``LOWER_FLOOR`` × the start tolerance. Where an upper bound is
infinite, searches that need a finite box (the Monte Carlo optimiser, the check that
a callable cost decreases) stop at ``SEARCH_CEILING`` × the start tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import AllocationError
from .costs import Cost
from .inputs import Input

__all__ = ["Problem", "build_problem", "LOWER_FLOOR", "SEARCH_CEILING"]

LOWER_FLOOR = 1e-6  #: a lower bound of 0 means this fraction of the start tolerance
SEARCH_CEILING = 1e3  #: finite search box above the start tolerance when the upper bound is infinite
COST_GRID = 64  #: points of the numerical "cost decreases" check of a callable cost


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Problem:
    """Inputs (D) and design variables (V) as arrays; see the module docstring."""

    inputs: tuple[Input, ...]
    names: tuple[str, ...]
    nominal: np.ndarray  #: (D,)
    start: np.ndarray  #: (D,) start tolerances
    kappa: np.ndarray  #: (D,) σ = tolerance/κ
    uniform: np.ndarray  #: (D,) bool
    var_of: np.ndarray  #: (D,) design-variable index of each input, −1 if fixed
    var_names: tuple[str, ...]  #: (V,) input or group name
    var_members: tuple[tuple[int, ...], ...]  #: (V,) input indices
    var_costs: tuple[tuple[Cost, ...], ...]  #: (V,) costs summed into the variable's cost
    fixed_costs: tuple[Cost, ...]  #: costs of fixed inputs (constants)
    var_start: np.ndarray  #: (V,)
    lower: np.ndarray  #: (V,) effective lower bounds (> 0)
    upper: np.ndarray  #: (V,) upper bounds (may be inf)
    search_upper: np.ndarray  #: (V,) finite upper ends for searches

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def n_vars(self) -> int:
        return len(self.var_names)

    @property
    def fixed_mask(self) -> np.ndarray:
        return self.var_of < 0

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise AllocationError(f"unknown input name {name!r}; inputs are {', '.join(self.names)}") from None

    def tolerances(self, x) -> np.ndarray:
        """The (D,) input tolerances for design values ``x`` (V,)."""
        x = np.asarray(x, dtype=float)
        t = self.start.copy()
        free = self.var_of >= 0
        t[free] = x[self.var_of[free]]
        return t

    def tolerances_from_mapping(self, mapping) -> np.ndarray:
        """(D,) tolerances: the start tolerances overridden by ``{input or group name: tolerance}``."""
        t = self.start.copy()
        try:
            items = dict(mapping).items()
        except (TypeError, ValueError):
            raise AllocationError(f"tolerances must be a mapping name -> tolerance; got {mapping!r}") from None
        for name, value in items:
            if name not in self.names and name in self.var_names:
                idx = list(self.var_members[self.var_names.index(name)])  # a group: every member
            else:
                idx = [self.index(name)]
            try:
                v = float(value)
            except (TypeError, ValueError):
                v = math.nan
            if not (v > 0 and math.isfinite(v)):
                raise AllocationError(f"input {name!r}: tolerance must be finite and > 0; got {value!r}")
            t[idx] = v
        return t

    def sigma(self, t) -> np.ndarray:
        return np.asarray(t, dtype=float) / self.kappa

    def var_cost(self, x) -> np.ndarray:
        """(V,) cost of each design variable."""
        return np.array([sum(float(c.value(xv)) for c in cs) for cs, xv in zip(self.var_costs, x, strict=True)])

    def cost(self, x) -> float:
        """Total cost: design variables plus the (constant) costs of fixed inputs."""
        fixed = sum(float(c.value(self.start[i])) for i, c in zip(self.fixed_indices, self.fixed_costs, strict=True))
        return float(self.var_cost(x).sum()) + fixed

    def cost_gradient(self, x) -> np.ndarray:
        return np.array([sum(float(c.derivative(xv)) for c in cs) for cs, xv in zip(self.var_costs, x, strict=True)])

    @property
    def fixed_indices(self) -> tuple[int, ...]:
        """Indices of the fixed inputs that carry a cost (the order of ``fixed_costs``)."""
        return tuple(i for i, inp in enumerate(self.inputs) if self.var_of[i] < 0 and inp.cost is not None)

    def input_costs(self, t) -> list[float | None]:
        """Cost of each input at (D,) tolerances (None where it has no cost)."""
        return [None if inp.cost is None else float(inp.cost.value(t[i])) for i, inp in enumerate(self.inputs)]

    @property
    def single_member(self) -> bool:
        """Every design variable is one input with one cost (no groups)."""
        return all(len(m) == 1 for m in self.var_members)


def _check_decreasing(where: str, cost: Cost, lo: float, hi: float) -> None:
    grid = np.geomspace(lo, hi, COST_GRID)
    try:
        c = np.asarray(cost.value(grid), dtype=float)
    except Exception as e:  # the user's function
        raise AllocationError(f"{where}: the cost function fails on its bounds: {type(e).__name__}: {e}") from None
    if c.shape != grid.shape or not np.all(np.isfinite(c)):
        bad = grid[~np.isfinite(c)][0] if c.shape == grid.shape else lo
        raise AllocationError(f"{where}: the cost is not finite on its bounds (at t = {bad:g})")
    rise = np.nonzero(np.diff(c) > 1e-12 * np.maximum(np.abs(c[:-1]), 1.0))[0]
    if rise.size or not c[-1] < c[0]:
        j = int(rise[0]) if rise.size else 0
        raise AllocationError(
            f"{where}: the cost is not decreasing on the bounds [{lo:g}, {hi:g}]: "
            f"cost({grid[j]:g}) = {c[j]:g}, cost({grid[j + 1]:g}) = {c[j + 1]:g}")


def _checked_inputs(inputs, fixed) -> tuple[tuple, tuple, list]:
    """``(inputs, names, is_fixed)`` of a set of inputs: Input objects, unique names, ``fixed``
    names among them, no fixed input in a group and no group named as an input."""
    if isinstance(inputs, Input):
        inputs = [inputs]
    try:
        inputs = tuple(inputs)
    except TypeError:
        raise AllocationError(f"inputs must be a sequence of Input; got {inputs!r}") from None
    if not inputs:
        raise AllocationError("no inputs given")
    for inp in inputs:
        if not isinstance(inp, Input):
            raise AllocationError(f"inputs must be Input objects; got {inp!r}")
    names = tuple(i.name for i in inputs)
    seen = set()
    for n in names:
        if n in seen:
            raise AllocationError(f"duplicate input name {n!r}")
        seen.add(n)
    if isinstance(fixed, str):
        fixed = (fixed,)
    extra_fixed = set()
    for n in fixed:
        if n not in seen:
            raise AllocationError(f"fixed: unknown input name {n!r}; inputs are {', '.join(names)}")
        extra_fixed.add(n)
    is_fixed = [inp.fixed or inp.name in extra_fixed for inp in inputs]
    for inp, f in zip(inputs, is_fixed, strict=True):
        if f and inp.group is not None:
            raise AllocationError(f"input {inp.name!r}: a fixed input cannot be in a group (group {inp.group!r})")
        if inp.group is not None and inp.group in seen:
            raise AllocationError(f"group name {inp.group!r} is also an input name")
    return inputs, names, is_fixed


def build_problem(inputs, fixed=(), *, allocation: bool = True) -> Problem:
    """Check ``inputs`` as a set and build the :class:`Problem`.

    ``fixed``: further input names to treat as fixed (they must exist).
    ``allocation=False`` (evaluating given tolerances only): design variables need no cost
    and every input may be fixed.
    """
    inputs, names, is_fixed = _checked_inputs(inputs, fixed)

    var_of = np.full(len(inputs), -1, dtype=int)
    var_names, members = [], []
    group_var: dict[str, int] = {}
    for i, (inp, f) in enumerate(zip(inputs, is_fixed, strict=True)):
        if f:
            continue
        if inp.group is None:
            var_of[i] = len(var_names)
            var_names.append(inp.name)
            members.append([i])
        elif inp.group in group_var:
            var_of[i] = group_var[inp.group]
            members[var_of[i]].append(i)
        else:
            var_of[i] = group_var[inp.group] = len(var_names)
            var_names.append(inp.group)
            members.append([i])
    if not var_names and allocation:
        raise AllocationError("every input is fixed: there is nothing to allocate")

    var_start, lower, upper, ceiling, var_costs = [], [], [], [], []
    for v, mem in enumerate(members):
        first = inputs[mem[0]]
        where = f"input {first.name!r}" if first.group is None else f"group {var_names[v]!r}"
        for i in mem[1:]:
            if inputs[i].tolerance != first.tolerance:
                raise AllocationError(
                    f"{where}: members disagree on the start tolerance ({first.name}: {first.tolerance:g}, "
                    f"{inputs[i].name}: {inputs[i].tolerance:g}); a group shares one tolerance")
        t0 = first.tolerance
        lo = max(inputs[i].bounds[0] for i in mem)
        hi = min(inputs[i].bounds[1] for i in mem)
        if not lo <= t0 <= hi or lo >= hi:
            raise AllocationError(f"{where}: the members' bounds ({lo:g}, {hi:g}) exclude the start tolerance {t0:g}")
        lo_eff = lo if lo > 0 else LOWER_FLOOR * t0
        costs = tuple(inputs[i].cost for i in mem if inputs[i].cost is not None)
        if not costs and allocation:
            raise AllocationError(f"{where}: a design variable needs a cost (cost=...)")
        top = hi if math.isfinite(hi) else SEARCH_CEILING * t0
        for i in mem:
            c = inputs[i].cost
            if c is None:
                continue
            wh = f"input {inputs[i].name!r}"
            if c.kind == "callable":
                _check_decreasing(wh, c, lo_eff, top)
            elif c.kind == "reciprocal_power" and not (c.B > 0 and c.k > 0):
                raise AllocationError(f"{wh}: the cost is not decreasing (B and k must be > 0)")
        var_start.append(t0)
        lower.append(lo_eff)
        upper.append(hi)
        ceiling.append(top)
        var_costs.append(costs)

    fixed_costs = tuple(inputs[i].cost for i in range(len(inputs)) if var_of[i] < 0 and inputs[i].cost is not None)
    var_of.setflags(write=False)
    uniform = np.array([i.distribution == "uniform" for i in inputs])
    uniform.setflags(write=False)
    return Problem(
        inputs=inputs, names=names,
        nominal=_frozen([i.nominal for i in inputs]),
        start=_frozen([i.tolerance for i in inputs]),
        kappa=_frozen([i.sigma_factor for i in inputs]),
        uniform=uniform, var_of=var_of,
        var_names=tuple(var_names), var_members=tuple(tuple(m) for m in members),
        var_costs=tuple(var_costs), fixed_costs=fixed_costs,
        var_start=_frozen(var_start), lower=_frozen(lower), upper=_frozen(upper), search_upper=_frozen(ceiling),
    )
