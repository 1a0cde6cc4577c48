"""NC-command compensation of the systematic errors (methods §5, Eqs. 12-15).

Three ways to turn a target pose ``tT`` into an NC joint command:

* ``none`` — ``q = IK(tT)``;
* method I — ``q = q0 − κ · J_q(q0)⁻¹ · J_s(q0)·Δp_s`` (Eqs. 12-13; the least-squares
  ``J_q⁺`` for a chain of other than six joints);
* method II, ``K`` iterations — displace the input pose against the predicted
  residual with the differential transformation, ``T_in ← T_in · H(−λ·r)``
  (Eqs. 14-15).

Only the static errors known to the compensator enter; the random motion errors are
unknown to it. ``κ = λ = 1`` are the principled methods; other gains are calibration
devices (methods §5.5). Batch-first: ``tT`` is ``(N, 4, 4)``, commands are ``(N, n)``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..errors import ArgumentError
from ..limits import ITERATIONS, MODE_RULE
from .ik import least_squares_solve
from .kinematics import PARAMETERS, apply_inverse_adjoint, exp_se3, inverse_transform, vee
from .rig import Rig

__all__ = ["Compensation", "Mode", "parse_mode", "nc_commands", "nc_instruction"]


@dataclass(frozen=True)
class Compensation:
    """Gains and knowledge of the compensator.

    Attributes
    ----------
    kappa : float
        Gain of method I (1 = principled).
    lam : float
        Gain of each method II iteration (1 = principled).
    exclude_beta : bool
        Compensate only Δθ, Δd, Δa, Δα, leaving the Hayati Δβ out (methods §5.5
        alternative hypothesis). The executed pose still carries all static errors.
    """

    kappa: float = 1.0
    lam: float = 1.0
    exclude_beta: bool = False

    def known_static(self, rig: Rig, static=None) -> np.ndarray:
        """The static error vector the compensator uses, ``(5n,)`` or ``(..., 5n)``.

        ``static`` are the identified static errors (default: the rig's); with
        ``exclude_beta`` their Δβ entries are left out.
        """
        known = np.array(rig.static_errors if static is None else static, dtype=float)
        if self.exclude_beta:
            known[..., PARAMETERS.index("beta")::5] = 0.0
        return known


@dataclass(frozen=True)
class Mode:
    """A compensation mode: ``none``, ``I`` or ``II-K``."""

    name: str
    method: str  #: "none", "I" or "II"
    iterations: int = 0

    @property
    def label(self) -> str:
        return {"none": "None", "I": "Method I"}.get(
            self.method, f"Method II, {self.iterations} iteration{'s' if self.iterations > 1 else ''}"
        )


_MODE_RE = re.compile(r"^(none|I|II-([1-9][0-9]*))$")


def parse_mode(name: str) -> Mode:
    """``"none"``, ``"I"``, ``"II-1"``, ``"II-2"``, … ``"II-100"`` → :class:`Mode`.

    Anything else, and K beyond :data:`~tolerance.limits.ITERATIONS`, is an
    :class:`~tolerance.errors.ArgumentError` (``mode='II-1000': must be …``; a study file
    quotes its reason after the field)."""
    m = _MODE_RE.match(name) if isinstance(name, str) else None
    # K is read only when it can be within the limit (a K of 5,000 digits is not an int to parse)
    if not m or (m.group(2) and not (len(m.group(2)) <= len(str(ITERATIONS.hi))
                                     and ITERATIONS.holds(int(m.group(2))))):
        raise ArgumentError("mode", name, MODE_RULE)
    if m.group(2):
        return Mode(name, "II", int(m.group(2)))
    return Mode(name, name)


def link_differentials(rig: Rig, dp) -> np.ndarray:
    """Per-link differentials ``e_i = D_i · Δp_i`` in link frames, ``(..., n, 6)``."""
    dp = np.asarray(dp, dtype=float)
    dpl = dp.reshape(dp.shape[:-1] + (rig.chain.n_links, 5))
    return np.einsum("ijk,...ik->...ij", rig.chain.D, dpl)


def end_frame_error(U, e_links) -> np.ndarray:
    """``ε = Σ_i Ad⁻¹(U_i)·e_i``: link differentials moved to the end frame, ``(..., 6)``."""
    return apply_inverse_adjoint(U, e_links).sum(axis=-2)


def joint_jacobian_from_tails(rig: Rig, U) -> np.ndarray:
    """``J_q`` from precomputed tails ``U``, ``(..., 6, n)``."""
    chain = rig.chain
    cols = chain.D[np.arange(chain.n_links), :, chain.joint_slots]
    return np.swapaxes(apply_inverse_adjoint(U, cols), -1, -2)


def _joint_correction(Jq, eps) -> np.ndarray:
    """``J_q⁺·ε``: the joint change whose first-order effect best matches ``ε`` (Eq. (39)).

    A square ``J_q`` (six joints) is solved exactly (``J_q⁻¹·ε``); any other, and a
    singular square one, gives the least-squares solution (methods §2.4, §5.3).
    """
    if Jq.shape[-1] == Jq.shape[-2]:
        try:
            return np.linalg.solve(Jq, eps[..., None])[..., 0]
        except np.linalg.LinAlgError:
            pass
    return least_squares_solve(Jq, eps)


def nc_commands(rig: Rig, tT, modes, comp: Compensation, *, tails=None, known=None):
    """NC commands for several modes at once, sharing the work between them.

    Method II iterations are nested (``II-3`` passes through the commands of
    ``II-1`` and ``II-2``), so all ``II-K`` come from one iteration chain.

    Parameters
    ----------
    tails : callable, optional
        ``tails(q) -> (U, T)``; lets a caller cache chain evaluations.
    known : ndarray ``(5n,)`` or ``(N, 5n)``, optional
        Static errors the compensator knows, per rotor if 2-D (default
        ``comp.known_static(rig)``, the rig's identified errors).

    Returns
    -------
    commands : dict ``mode name -> (N, n)``
    evaluated : dict ``mode name -> (U, T)`` for the commands whose chain was
        evaluated on the way (saves a second evaluation of the executed pose).
    """
    tails = tails or rig.chain.tails
    tT = np.asarray(tT, dtype=float)
    e_known = link_differentials(rig, comp.known_static(rig) if known is None else known)
    q0 = rig.inverse(tT)
    commands, evaluated = {}, {}
    need_eval0 = any(m.method != "none" for m in modes)
    if need_eval0:
        U0, T0 = tails(q0)
        eps0 = end_frame_error(U0, e_known)
    for m in modes:
        if m.method == "none":
            commands[m.name] = q0
            if need_eval0:
                evaluated[m.name] = (U0, T0)
        elif m.method == "I":
            Jq = joint_jacobian_from_tails(rig, U0)
            commands[m.name] = q0 - comp.kappa * _joint_correction(Jq, eps0)
    k_max = max((m.iterations for m in modes if m.method == "II"), default=0)
    if k_max:
        tT_inv = inverse_transform(tT)
        T_in, q, U, T, eps = tT, q0, U0, T0, eps0
        by_k = {}
        for k in range(1, k_max + 1):
            r = vee(tT_inv @ T @ exp_se3(eps))  # predicted residual w.r.t. target
            T_in = T_in @ exp_se3(-comp.lam * r)
            q = rig.inverse(T_in, q0=q)  # a Newton IK starts from the previous command
            U, T = tails(q)
            by_k[k] = (q, U, T)
            if k < k_max:
                eps = end_frame_error(U, e_known)
        for m in modes:
            if m.method == "II":
                q, U, T = by_k[m.iterations]
                commands[m.name] = q
                evaluated[m.name] = (U, T)
    return commands, evaluated


def nc_instruction(rig: Rig, target, mode: str | Mode = "II-2", comp: Compensation | None = None):
    """One NC instruction: the joint command for one target pose (or a batch).

    This is what the rig's controller computes for each docking (spec Table 3).

    Parameters
    ----------
    target : ndarray ``(4, 4)`` or ``(N, 4, 4)``
    mode : mode name or :class:`Mode`
    comp : Compensation, default principled gains

    Returns
    -------
    ndarray ``(n,)`` or ``(N, n)``
    """
    mode = parse_mode(mode) if isinstance(mode, str) else mode
    comp = comp or Compensation()
    target = np.asarray(target, dtype=float)
    commands, _ = nc_commands(rig, target, [mode], comp)
    return commands[mode.name]
