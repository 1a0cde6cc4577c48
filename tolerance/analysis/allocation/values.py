"""What the allocation API takes as a number: a real one, never a string, a bool or a complex number.

``float("0.05")`` and ``float(True)`` succeed, and NumPy casts a complex array to its real part
with only a warning; each would let a mistake through as a different problem. Every number given
to :class:`~.inputs.Input`, :class:`~.inputs.Requirement`, :class:`~.costs.Cost` and
:func:`~.allocate.allocate` is checked here instead, and refused as an
:class:`~tolerance.errors.AllocationArgumentError` that names the argument:
``input 'hub': tolerance='0.05': must be a number, not a string``.
"""

from __future__ import annotations

import math

import numpy as np

from ...errors import AllocationArgumentError

__all__ = ["not_a_number", "real_number"]


def not_a_number(value) -> str | None:
    """Why ``value`` is not a real number (``must be a number, not a string``), or None."""
    if isinstance(value, str | bytes):
        return "must be a number, not a string"
    if isinstance(value, bool | np.bool_):
        return "must be a number, not True or False"
    if isinstance(value, complex | np.complexfloating) or (isinstance(value, np.ndarray) and np.iscomplexobj(value)):
        return "must be a real number, not a complex one"
    try:
        float(value)
    except (TypeError, ValueError):
        return "must be a number"
    return None


def real_number(argument: str, value, *, where: str | None = None, nan: bool = False) -> float:
    """``value`` as a float; an :class:`~tolerance.errors.AllocationArgumentError` naming ``argument``
    (of ``where``) if it is not a real number, or is NaN (unless ``nan``)."""
    problem = not_a_number(value)
    if problem is None and not nan and math.isnan(float(value)):
        problem = "must be a number, not NaN"
    if problem is not None:
        raise AllocationArgumentError(argument, value, problem, where=where)
    return float(value)
