"""The docking task and the modelling choices (methods §4, §3.4).

A :class:`Scenario` is the docking task: the nominal configuration, the scatter of
the fixed part's pose and the measuring circle. :class:`ModelOptions` are the
modelling choices: the gap definition and the pose-error model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .docking import MeasuringCircle

__all__ = ["Scenario", "ModelOptions"]


@dataclass(frozen=True)
class Scenario:
    """Docking task: nominal configuration, fixed-part scatter, measuring circle."""

    nominal_q: np.ndarray  #: nominal docking configuration ``(n,)`` (mm / rad)
    sigma_position: float  #: σ of x_F, y_F, z_F (mm), Eq. 16a
    sigma_tilt: float  #: σ of α_F, β_F (rad), Eq. 16b
    sigma_roll: float  #: σ of γ_F (rad), Eq. 16b
    circle: MeasuringCircle
    standoff: float = 0.0  #: pre-docking stand-off s along z (mm); cancels in the gaps

    @property
    def pose_sigma(self) -> tuple[float, float, float, float, float, float]:
        """σ of the six fixed-part pose offsets x_F, y_F, z_F, α_F, β_F, γ_F (mm, rad), in the
        order of :data:`~tolerance.quantities.FIXED_PART_AXES` and of a rotor's pose normals."""
        p, t = self.sigma_position, self.sigma_tilt
        return (p, p, p, t, t, self.sigma_roll)


@dataclass(frozen=True)
class ModelOptions:
    """Modelling choices (methods §4.3, §5.3)."""

    gap: str = "axial"  #: "axial" or "distance"
    pose_error: str = "first_order"  #: "first_order" (Eq. 11) or "exact" (perturbed chain)
