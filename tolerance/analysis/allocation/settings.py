"""How an allocation searches and verifies: :class:`AllocationSettings` (docs/allocation.md).

The knobs of :func:`~.allocate.allocate` past its problem (model, inputs, requirement, method)
and its sizes (samples, seed, verification): the optimiser's start, margin, iterations and
restarts, the baseline, what to do when the requirement cannot be met, inputs held fixed by name,
what a NaN or inf output means, the drawing values to round to, the verification's seed and the
rows per model call. One frozen object, checked when it is made,
with an error naming the field as the caller wrote it (``margin='0.01': must be "auto" or a
number ≥ 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import AllocationArgumentError, AllocationError
from .drawing import Drawing
from .montecarlo import CHUNK
from .nonconforming import NAN_POLICIES
from .values import not_a_number

__all__ = ["AllocationSettings", "ON_INFEASIBLE", "STARTS"]

#: What an infeasible requirement gives: an InfeasibleRequirementError, or a result with feasible=False.
ON_INFEASIBLE = ("raise", "return")
#: Where the Monte Carlo optimiser starts: the RSS answer, the inputs' tolerances, the upper bounds.
STARTS = ("rss", "given", "upper")


@dataclass(frozen=True)
class AllocationSettings:
    """The settings of an allocation besides its problem and sizes.

    Attributes
    ----------
    fixed : sequence of str
        Input names held at their tolerances (they scatter, but are not design variables).
    margin : ``"auto"`` or float
        How much stricter than the requirement the Monte Carlo optimiser aims (``"auto"``:
        Wilson score bounds at the requirement's confidence).
    maxiter : int
        Most optimiser iterations of one run.
    restarts : int
        Runs of the Monte Carlo optimiser after the first, each of at most ``maxiter`` iterations
        from the cheapest feasible point so far, while it has not converged
        (:mod:`~.convergence`); a result that has not converged after them says so.
    start : ``"rss"``, ``"given"``, ``"upper"`` or a mapping {design variable: tolerance}
        Where the Monte Carlo optimiser starts: the RSS answer, the inputs' tolerances, the
        upper bounds (capped as the search is; for models whose linearisation at the nominal
        says nothing, such as a gap with a kink at zero error), or given values (a warm start,
        e.g. a neighbouring allocation's; clipped to the bounds, a variable not named at its
        start tolerance).
    baseline : bool
        Also compute the cheapest uniform scaling of the start tolerances.
    on_infeasible : ``"raise"``, ``"return"`` or None
        ``"raise"`` an :class:`~tolerance.errors.InfeasibleRequirementError`, or ``"return"`` a
        result with ``feasible=False`` (tolerances at their lower bounds); None: ``"raise"`` in
        :func:`~.allocate.allocate`, ``"return"`` in :func:`~.allocate.tradeoff`.
    nan_policy : ``"nonconforming"``, ``"raise"`` or None
        What a NaN or inf model output is (:mod:`~.nonconforming`): a failed assembly outside the
        limits, counted and part of the rate, or an error. None: ``"nonconforming"`` for a
        requirement with limits, ``"raise"`` for ``std_max``.
    drawing : :class:`~.drawing.Drawing`, a mapping {design variable: Drawing}, or None
        Round the allocated tolerances to drawing values (:mod:`~.drawing`); the rounded set,
        verified, is the result. None: no rounding.
    verify_seed : int, optional
        Seed of the verification's fresh rows (default: derived from the allocation's seed).
    chunk : int
        Rows per model call, of the CRN rows and of the verification's blocks (whose random
        numbers are drawn per block: part of what a seed means).
    """

    fixed: tuple = ()
    margin: object = "auto"
    maxiter: int = 200
    start: str = "rss"
    baseline: bool = True
    on_infeasible: str | None = None
    verify_seed: int | None = None
    chunk: int = CHUNK
    restarts: int = 2
    nan_policy: str | None = None
    drawing: object = None

    def __post_init__(self):
        if not isinstance(self.start, str) and self.start is not None:
            try:
                object.__setattr__(self, "start", tuple((str(k), float(v)) for k, v in dict(self.start).items()))
            except (TypeError, ValueError):
                pass  # refused below
        if not isinstance(self.start, tuple) and self.start not in STARTS:
            raise AllocationError(f'start must be "rss" (the RSS answer), "given" (the inputs\' tolerances), "upper" '
                                  f"(the upper bounds) or a mapping name -> tolerance; got {self.start!r}")
        if self.on_infeasible is not None and self.on_infeasible not in ON_INFEASIBLE:
            raise AllocationError(f"on_infeasible must be one of {', '.join(ON_INFEASIBLE)}; got {self.on_infeasible!r}")
        m = self.maxiter
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise AllocationError(f"maxiter must be an integer >= 1; got {m!r}")
        r = self.restarts
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise AllocationArgumentError("restarts", r, "must be a whole number ≥ 0")
        if self.nan_policy is not None and self.nan_policy not in NAN_POLICIES:
            raise AllocationArgumentError("nan_policy", self.nan_policy,
                                          'must be "nonconforming" (a NaN or inf output is an assembly outside the '
                                          'limits), "raise" or None')
        if self.drawing is not None and not isinstance(self.drawing, Drawing):
            try:
                object.__setattr__(self, "drawing", tuple(dict(self.drawing).items()))  # frozen: pairs
            except (TypeError, ValueError):
                raise AllocationArgumentError("drawing", self.drawing,
                                              "must be a Drawing or a mapping name -> Drawing") from None
        if self.margin != "auto" and not_a_number(self.margin) is not None:
            raise AllocationArgumentError("margin", self.margin, 'must be "auto" or a number ≥ 0')
        try:
            fixed = (self.fixed,) if isinstance(self.fixed, str) else tuple(self.fixed)
        except TypeError:
            raise AllocationArgumentError("fixed", self.fixed, "must be a list of input names") from None
        object.__setattr__(self, "fixed", fixed)

    @classmethod
    def of(cls, settings: AllocationSettings | None) -> AllocationSettings:
        """``settings``, or the defaults for None."""
        if settings is None:
            return cls()
        if not isinstance(settings, cls):
            raise AllocationArgumentError("settings", settings, "must be an AllocationSettings")
        return settings
