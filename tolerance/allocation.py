"""Tolerance allocation (public façade of :mod:`tolerance.analysis.allocation`; see docs/allocation.md)."""

from .analysis.allocation import (
    AllocationError,
    AllocationResult,
    AllocationSettings,
    Baseline,
    Convergence,
    Cost,
    Drawing,
    InfeasibleRequirementError,
    Input,
    OutputCheck,
    Requirement,
    Verification,
    allocate,
    crn_rate,
    crn_std,
    tradeoff,
    uniform_scaling,
    verify,
)

__all__ = [
    "Cost", "Input", "Requirement", "Drawing", "allocate", "tradeoff", "uniform_scaling", "verify", "crn_rate", "crn_std",
    "AllocationResult", "AllocationSettings", "Baseline", "Convergence", "Verification", "OutputCheck", "AllocationError",
    "InfeasibleRequirementError",
]
