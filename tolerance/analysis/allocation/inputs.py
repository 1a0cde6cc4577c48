"""What an allocation is given: the model inputs (:class:`Input`) and the requirement
on the output (:class:`Requirement`). Each checks its own fields on construction and
raises a one-line :class:`~tolerance.errors.AllocationError` naming the input."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import AllocationError
from .costs import Cost
from .values import real_number

__all__ = ["Input", "Requirement", "check_requirement", "DISTRIBUTIONS", "METHODS"]

DISTRIBUTIONS = ("normal", "uniform")
METHODS = ("rss", "worst_case", "monte_carlo")


@dataclass(frozen=True)
class Input:
    """One model input (one column of the model's ``X``).

    ``tolerance`` is the ± half-width and the optimiser's starting value. A normal input
    has σ = tolerance/k; a uniform input is uniform on nominal ± tolerance (σ =
    tolerance/√3; ``k`` is then unused). ``bounds`` limit the allocated tolerance
    (a lower bound of 0 is exclusive). ``fixed=True``: the input scatters with its
    tolerance but is not a design variable. Inputs with the same ``group`` share one
    design variable (one tolerance); the group's cost is the sum of its members'
    costs, and members may leave ``cost=None`` (e.g. give the cost on one member only).
    """

    name: str
    nominal: float
    tolerance: float
    distribution: str = "normal"
    k: float = 3.0
    cost: Cost | None = None
    bounds: tuple[float, float] = (0.0, math.inf)
    fixed: bool = False
    group: str | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise AllocationError(f"an input name must be a non-empty string; got {self.name!r}")
        where = f"input {self.name!r}"
        set_ = lambda f, v: object.__setattr__(self, f, v)  # noqa: E731
        nominal = real_number("nominal", self.nominal, where=where)
        if not math.isfinite(nominal):
            raise AllocationError(f"{where}: nominal must be finite; got {self.nominal!r}")
        set_("nominal", nominal)
        t = real_number("tolerance", self.tolerance, where=where)
        if not (t > 0 and math.isfinite(t)):
            raise AllocationError(f"{where}: tolerance must be finite and > 0; got {self.tolerance!r}")
        set_("tolerance", t)
        if self.distribution not in DISTRIBUTIONS:
            raise AllocationError(f"{where}: distribution must be one of {', '.join(DISTRIBUTIONS)}; "
                                  f"got {self.distribution!r}")
        k = real_number("k", self.k, where=where)
        if not (k > 0 and math.isfinite(k)):
            raise AllocationError(f"{where}: k must be finite and > 0; got {self.k!r}")
        set_("k", k)
        if self.cost is not None:
            try:
                set_("cost", Cost.coerce(self.cost))
            except AllocationError as e:
                raise AllocationError(f"{where}: {e}") from None
        try:
            lo, hi = self.bounds
        except (TypeError, ValueError):
            raise AllocationError(f"{where}: bounds must be a pair (lo, hi); got {self.bounds!r}") from None
        lo = 0.0 if lo is None else real_number("bounds[0]", lo, where=where)
        hi = math.inf if hi is None else real_number("bounds[1]", hi, where=where)
        if not (0 <= lo < hi) or math.isinf(lo):
            raise AllocationError(f"{where}: bounds must satisfy 0 <= lo < hi; got ({lo:g}, {hi:g})")
        if not (lo <= t <= hi):
            raise AllocationError(f"{where}: bounds ({lo:g}, {hi:g}) exclude the start tolerance {t:g}")
        set_("bounds", (lo, hi))
        if not isinstance(self.fixed, bool):
            raise AllocationError(f"{where}: fixed must be True or False; got {self.fixed!r}")
        if self.group is not None and (not isinstance(self.group, str) or not self.group.strip()):
            raise AllocationError(f"{where}: group must be a non-empty string or None; got {self.group!r}")
        if self.fixed and self.group is not None:
            raise AllocationError(f"{where}: a fixed input cannot be in a group (group {self.group!r})")

    @property
    def sigma_factor(self) -> float:
        """κ with σ = tolerance/κ: ``k`` for normal, √3 for uniform."""
        return self.k if self.distribution == "normal" else math.sqrt(3.0)

    def to_dict(self) -> dict:
        return {"name": self.name, "nominal": self.nominal, "tolerance": self.tolerance,
                "distribution": self.distribution, "k": self.k,
                "cost": None if self.cost is None else self.cost.to_dict(),
                "bounds": [self.bounds[0], None if math.isinf(self.bounds[1]) else self.bounds[1]],
                "fixed": self.fixed, "group": self.group}


@dataclass(frozen=True)
class Requirement:
    """The requirement on the model output (on every output column).

    * ``Requirement(std_max=s)``: the output standard deviation is at most ``s``;
    * ``Requirement(lower=L, upper=U, rate=r)``: at least a fraction ``r`` of the outputs
      lie in [L, U]; either limit may be ``None`` (one-sided);
    * ``Requirement(lower=L, upper=U)`` (no rate): every output in [L, U] (worst case).

    ``confidence``: level of the two-sided Wilson interval of a verified rate; the
    verification passes when its lower end reaches ``rate``.
    """

    std_max: float | None = None
    lower: float | None = None
    upper: float | None = None
    rate: float | None = None
    confidence: float = 0.95

    def __post_init__(self):
        set_ = lambda f, v: object.__setattr__(self, f, v)  # noqa: E731
        where = "requirement"
        for f in ("std_max", "lower", "upper", "rate"):
            v = getattr(self, f)
            if v is not None:
                v = real_number(f, v, where=where)
                if math.isinf(v):
                    raise AllocationError(f"{where}: {f} must be finite (use None for no limit); got {v}")
                set_(f, v)
        c = real_number("confidence", self.confidence, where=where)
        if not 0 < c < 1:
            raise AllocationError(f"{where}: confidence must be in (0, 1); got {self.confidence!r}")
        set_("confidence", c)
        has_limits = self.lower is not None or self.upper is not None
        if self.std_max is not None:
            if has_limits or self.rate is not None:
                raise AllocationError(f"{where}: give either std_max or limits (lower/upper, rate), not both")
            if self.std_max <= 0:
                raise AllocationError(f"{where}: std_max must be > 0; got {self.std_max:g}")
            return
        if not has_limits:
            raise AllocationError(f"{where}: give std_max, or lower and/or upper (with rate for a rate requirement)")
        if self.lower is not None and self.upper is not None and not self.lower < self.upper:
            raise AllocationError(f"{where}: lower must be < upper; got lower={self.lower:g}, upper={self.upper:g}")
        if self.rate is not None and not 0 < self.rate < 1:
            raise AllocationError(f"{where}: rate must be in (0, 1); got {self.rate:g}")

    @property
    def kind(self) -> str:
        """``"std"``, ``"rate"`` or ``"limits"`` (limits without a rate)."""
        if self.std_max is not None:
            return "std"
        return "rate" if self.rate is not None else "limits"

    @property
    def two_sided(self) -> bool:
        return self.lower is not None and self.upper is not None

    def describe(self) -> str:
        if self.kind == "std":
            return f"σ(Y) ≤ {self.std_max:g}"
        if self.two_sided:
            band = f"{self.lower:g} ≤ Y ≤ {self.upper:g}"
        elif self.upper is not None:
            band = f"Y ≤ {self.upper:g}"
        else:
            band = f"Y ≥ {self.lower:g}"
        return f"P({band}) ≥ {self.rate:g}" if self.kind == "rate" else f"{band} (every output)"

    def with_target(self, target: float) -> Requirement:
        """The same requirement with another rate (rate requirement) or std_max."""
        if self.kind == "std":
            return Requirement(std_max=target, confidence=self.confidence)
        return Requirement(lower=self.lower, upper=self.upper, rate=target, confidence=self.confidence)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "std_max": self.std_max, "lower": self.lower, "upper": self.upper,
                "rate": self.rate, "confidence": self.confidence}


def check_requirement(requirement, method: str) -> Requirement:
    """``requirement`` if it is a :class:`Requirement` that ``method`` can use."""
    if method not in METHODS:
        raise AllocationError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    if not isinstance(requirement, Requirement):
        raise AllocationError(f"requirement must be a Requirement; got {requirement!r}")
    kind = requirement.kind
    if method == "worst_case" and kind == "std":
        raise AllocationError("worst_case needs limits (lower and/or upper), not std_max")
    if method in ("rss", "monte_carlo") and kind == "limits":
        raise AllocationError(f"{method} needs std_max or a rate (lower/upper with rate=...); "
                              f"limits without a rate are for worst_case")
    return requirement
