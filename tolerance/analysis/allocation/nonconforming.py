"""What a NaN or inf model output means: ``nan_policy`` (in SciPy's style; docs/allocation.md).

A model may return NaN or inf for an assembly that cannot be built: the one-way clutch's
``acos((x1 + x2)/(x3 − x2))`` has no angle once the argument passes 1. Tolerance practice counts such
a build as a failed assembly, so the allocation does too:

* ``"nonconforming"``: the row is an assembly outside the limits. The verification counts it among
  the rows outside (and reports how many were NaN/inf), so it is part of the rate and of the Wilson
  interval; the CRN optimiser ranks it above every finite row (:func:`~.criteria.exceedance`); the
  mean and standard deviation are those of the finite rows. This is the default of a requirement
  with limits (a rate, or worst-case limits).
* ``"raise"``: an :class:`~tolerance.errors.AllocationError` naming the first such row, as for any
  bad output. The default (and the only choice) of a ``std_max`` requirement, whose standard
  deviation has no place for a failed assembly.

The model's value at the nominal (and at the linearisation's finite-difference steps) must be
finite whatever the policy: an allocation cannot start from an assembly that cannot be built.
"""

from __future__ import annotations

from ...errors import AllocationArgumentError

__all__ = ["NAN_POLICIES", "resolve_nan_policy"]

#: The values of ``nan_policy`` (None: the requirement's default).
NAN_POLICIES = ("nonconforming", "raise")


def resolve_nan_policy(policy, requirement) -> str:
    """``policy`` checked against ``requirement``; None gives the requirement's default."""
    if policy is not None and policy not in NAN_POLICIES:
        raise AllocationArgumentError("nan_policy", policy, 'must be "nonconforming" (a NaN or inf output is an '
                                      'assembly outside the limits) or "raise"')
    std = requirement.kind == "std"
    if policy is None:
        return "raise" if std else "nonconforming"
    if policy == "nonconforming" and std:
        raise AllocationArgumentError("nan_policy", policy, "needs a requirement with limits: a std_max requirement "
                                      'has no place for a failed assembly (use "raise")')
    return policy
