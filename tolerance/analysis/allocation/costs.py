"""Cost–tolerance models: the cost of making one dimension to a ± tolerance ``t``.

A :class:`Cost` knows its value ``c(t)``, its derivative ``c'(t)`` and, where one
exists, the closed-form inverse of the Lagrange (KKT) stationarity condition

    −c'(t) = v · t^p          (p = 0: worst case, p = 1: RSS)

which the linear methods use to solve an allocation without a general optimiser.

=====================================  ==================  =====================================
model                                  c(t)                stationary point t(v)
=====================================  ==================  =====================================
``Cost.reciprocal(B, A=0)``            A + B/t             (B/v)^(1/(2+p))
``Cost.reciprocal_power(B, k, A=0)``   A + B/t^k           (k·B/v)^(1/(k+1+p))
``Cost.exponential(A, B)``             A·e^(−B·t)          p=0: ln(A·B/v)/B;  p=1: W₀(A·B²/v)/B
any callable ``f(t)``                  f(t)                none (numerical methods are used)
=====================================  ==================  =====================================

A callable's derivative is a central finite difference with a relative step of 1e-6.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...errors import AllocationError
from .values import real_number

__all__ = ["Cost"]

KINDS = ("reciprocal_power", "exponential", "callable")
FD_STEP = 1e-6  #: relative step of a callable cost's central-difference derivative


def _positive(name: str, value, *, allow_zero: bool = False) -> float:
    v = real_number(name, value, where="cost", nan=True)  # NaN: refused as not finite below
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        rule = ">= 0" if allow_zero else "> 0"
        raise AllocationError(f"cost parameter {name} must be finite and {rule}; got {value!r}")
    return v


@dataclass(frozen=True)
class Cost:
    """A cost–tolerance model; build it with one of the class methods.

    ``kind`` is ``"reciprocal_power"`` (``A + B/t^k``), ``"exponential"``
    (``A·exp(−B·t)``) or ``"callable"`` (``func(t)``).
    """

    kind: str
    A: float = 0.0
    B: float = 1.0
    k: float = 1.0
    func: Callable | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise AllocationError(f"unknown cost kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if self.kind == "callable" and not callable(self.func):
            raise AllocationError(f"a callable cost needs a function t -> cost; got {self.func!r}")

    # ------------------------------------------------------------------ constructors

    @classmethod
    def reciprocal(cls, B: float, A: float = 0.0) -> Cost:
        """``A + B/t``."""
        return cls("reciprocal_power", A=_positive("A", A, allow_zero=True), B=_positive("B", B), k=1.0)

    @classmethod
    def reciprocal_power(cls, B: float, k: float, A: float = 0.0) -> Cost:
        """``A + B/t^k`` (k > 0)."""
        return cls("reciprocal_power", A=_positive("A", A, allow_zero=True), B=_positive("B", B), k=_positive("k", k))

    @classmethod
    def exponential(cls, A: float, B: float) -> Cost:
        """``A·exp(−B·t)`` (A, B > 0)."""
        return cls("exponential", A=_positive("A", A), B=_positive("B", B))

    @classmethod
    def custom(cls, func: Callable) -> Cost:
        """Any function ``t -> cost`` (decreasing on the tolerance's bounds; checked there)."""
        return cls("callable", func=func)

    @classmethod
    def coerce(cls, obj) -> Cost:
        """A :class:`Cost` as is; a plain callable as :meth:`custom`."""
        if isinstance(obj, Cost):
            return obj
        if callable(obj):
            return cls.custom(obj)
        raise AllocationError(f"a cost must be a Cost or a callable t -> cost; got {obj!r}")

    # ------------------------------------------------------------------ evaluation

    def value(self, t):
        """``c(t)`` (scalar or array)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "reciprocal_power":
            return self.A + self.B / t**self.k
        if self.kind == "exponential":
            return self.A * np.exp(-self.B * t)
        out = np.vectorize(lambda x: float(self.func(float(x))), otypes=[float])(t)
        return out if out.ndim else float(out)

    __call__ = value

    def derivative(self, t):
        """``c'(t)`` (analytic; central differences for a callable)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "reciprocal_power":
            return -self.k * self.B / t ** (self.k + 1)
        if self.kind == "exponential":
            return -self.A * self.B * np.exp(-self.B * t)
        h = FD_STEP * t
        return (self.value(t + h) - self.value(t - h)) / (2 * h)

    @property
    def has_stationary_point(self) -> bool:
        """Whether :meth:`stationary_point` has a closed form."""
        return self.kind != "callable"

    def stationary_point(self, v, p: int):
        """The ``t > 0`` where ``−c'(t) = v·t^p`` (``v > 0``; p = 0 or 1), in closed form.

        For the exponential cost with p = 0 the result is ``≤ 0`` when ``v ≥ A·B``
        (the tolerance would go to its lower bound); callers clip to the bounds.
        """
        v = np.asarray(v, dtype=float)
        if p not in (0, 1):
            raise ValueError(f"p must be 0 or 1; got {p}")
        if self.kind == "reciprocal_power":
            return (self.k * self.B / v) ** (1.0 / (self.k + 1 + p))
        if self.kind == "exponential":
            if p == 0:
                return np.log(self.A * self.B / v) / self.B
            from scipy.special import lambertw

            return np.real(lambertw(self.A * self.B**2 / v)) / self.B
        raise AllocationError("a callable cost has no closed-form stationary point")

    def describe(self) -> str:
        """The formula with its numbers, e.g. ``"2 + 0.5/t^2"``."""
        if self.kind == "reciprocal_power":
            base = f"{self.B:g}/t" if self.k == 1 else f"{self.B:g}/t^{self.k:g}"
            return f"{self.A:g} + {base}" if self.A else base
        if self.kind == "exponential":
            return f"{self.A:g}·exp(-{self.B:g}·t)"
        return getattr(self.func, "__name__", "callable")

    def to_dict(self) -> dict:
        if self.kind == "callable":
            return {"kind": "callable", "name": self.describe()}
        d = {"kind": self.kind, "A": self.A, "B": self.B}
        if self.kind == "reciprocal_power":
            d["k"] = self.k
        return d
