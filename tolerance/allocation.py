"""Tolerance allocation (public façade of :mod:`tolerance.analysis.allocation`; see docs/allocation.md)."""

from .analysis.allocation import (
    AllocationError,
    AllocationResult,
    AllocationSettings,
    Baseline,
    Cost,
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
    "Cost", "Input", "Requirement", "allocate", "tradeoff", "uniform_scaling", "verify", "crn_rate", "crn_std",
    "AllocationResult", "AllocationSettings", "Baseline", "Verification", "OutputCheck", "AllocationError", "InfeasibleRequirementError",
]
