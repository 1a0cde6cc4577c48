"""The compiled kernel's arguments, by name: what each rotor brings, what every rotor shares, the
work arrays of one thread, and the outputs; and the statuses it returns (numba-free).

The kernel takes four named tuples, ``run_range(lo, hi, rotors, shared, work, out)``
(:mod:`.stages`): numba types a named tuple field by field, so a new input is a field here, its
value in :func:`kernel_args`, and its use in the stage that needs it; no signature changes.
Arrays are C-contiguous and writable (a read-only array is another type to numba, another
compile); per-rotor arrays have a leading axis of ``N`` rows, or of one row that every rotor
shares.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ...model.compensation import Compensation, link_differentials, parse_mode
from ...model.ik_zhou2022 import R_HOME, ZHOU2022, closed_form_constants
from ...model.rig import Rig
from .fma_probe import matmul_uses_fma

__all__ = ["Rotors", "Shared", "Work", "Outputs", "KernelArgs", "kernel_args", "raise_for_status", "LANES",
           "GAP_KINDS", "OK", "DIVISION_BY_ZERO", "WORK_TOO_SMALL"]

#: Codes of the mode kinds in ``Shared.mode_kind``.
MODE_NONE, MODE_I, MODE_II = 0, 1, 2
#: Codes of the gap kinds in ``Shared.gap_kind``.
GAP_KINDS = {"axial": 0, "distance": 1}
#: Rotors per lane vector (``lanes.WIDTH``): the work arrays hold this many rotors' values.
LANES = 4
#: Values per rotor of method I's lane system in ``Work.x``: 6 rows of 7, then the solution.
SYSTEM = 6 * 7 + 6
#: The kernel's statuses: done; a zero pivot of method I or fewer than two measuring points (a
#: one-rotor computation would divide by zero); work arrays without room for four rotors.
OK, DIVISION_BY_ZERO, WORK_TOO_SMALL = 0, 1, 2
_ERRORS = {DIVISION_BY_ZERO: (ZeroDivisionError, "division by zero"),
           WORK_TOO_SMALL: (ValueError, "lane kernel: the work arrays x and g need room for four rotors")}


class Rotors(NamedTuple):
    """What each rotor brings: ``N`` rows (or one row for every rotor, where said)."""

    tT: np.ndarray  #: (N, 4, 4) target poses
    dq: np.ndarray  #: (N, 6) joint motion errors
    e_known: np.ndarray  #: (N or 1, 6, 6) link differentials the compensator knows (Eq. 12)
    e_static: np.ndarray  #: (N or 1, 6, 6) true static link differentials


class Shared(NamedTuple):
    """What every rotor shares: the chain, its inverse kinematics, the joint limits, the measuring
    points, the modes and their gains."""

    nominal: np.ndarray  #: (6, 5) nominal link parameters θ, d, a, α, β
    slots: np.ndarray  #: (6,) int64: each joint's parameter (0: θ, revolute; 1: d, prismatic)
    lc: np.ndarray  #: (6, 6) cos θ, sin θ (prismatic links), cos α, sin α, cos β, sin β
    mcols: np.ndarray  #: (1, 6, 6) each joint's motion column D_i[:, slot]
    ikc: np.ndarray  #: (9,) the closed form's constants a1 a2 a3 a4 d5 d6 o1 o2 o4
    Rh: np.ndarray  #: (3, 3) R_home
    limits: np.ndarray  #: (6, 2) joint limits
    pts: np.ndarray  #: (n, 3) measuring points
    gap_kind: int  #: GAP_KINDS
    fm: bool  #: NumPy's small matrix products fuse their multiply-adds
    mode_kind: np.ndarray  #: (modes,) int64: MODE_NONE, MODE_I, MODE_II
    mode_iter: np.ndarray  #: (modes,) int64: K of a method II mode
    kappa: float  #: method I's gain
    lam: float  #: method II's gain
    k_max: int  #: the most method II iterations of any mode
    need_eps0: bool  #: a mode compensates: ε_s at q0 is needed
    has_I: bool  #: a mode is method I


class Work(NamedTuple):
    """One thread's work arrays (never shared by two running calls)."""

    x: np.ndarray  #: (4·48,) method I's system and solution on lanes
    g: np.ndarray  #: (4·n,) the gaps of the measuring points on lanes, lane-major per point


class Outputs(NamedTuple):
    """Per mode and rotor: ``out_pose`` only with ``want_pose`` (else it has no rotors)."""

    out_max: np.ndarray  #: (modes, N) max(Δ)
    out_std: np.ndarray  #: (modes, N) σ(Δ)
    out_ok: np.ndarray  #: (modes, N) bool: the command within the joint limits
    out_pose: np.ndarray  #: (modes, N or 0, 3) E[2,3], E[2,1], −E[2,0]
    want_pose: bool


@dataclass
class KernelArgs:
    """The kernel's arguments for one docking call, but the work arrays (one set per thread, :meth:`work`)."""

    modes: list
    N: int
    rotors: Rotors
    shared: Shared
    outputs: Outputs

    def work(self) -> Work:
        """One set of work arrays (uninitialised)."""
        return Work(np.empty(LANES * SYSTEM), np.empty(LANES * self.shared.pts.shape[0]))

    def result(self, pose: bool) -> dict:
        o = self.outputs
        if pose:
            return {m.name: (o.out_max[i], o.out_std[i], o.out_ok[i], o.out_pose[i]) for i, m in enumerate(self.modes)}
        return {m.name: (o.out_max[i], o.out_std[i], o.out_ok[i]) for i, m in enumerate(self.modes)}


def _per_rotor(e_links, N: int) -> np.ndarray:
    """Link differentials as ``(1, n, 6)`` (shared by every rotor) or ``(N, n, 6)``."""
    e = np.asarray(e_links, dtype=np.float64)
    if e.ndim == 2:
        e = e[None]
    if e.shape[0] not in (1, N):
        raise ValueError(f"per-rotor static/known errors need {N} rows; got {e.shape[0]}")
    return np.ascontiguousarray(e)


def _check(rig: Rig, modes, options) -> list:
    """The modes, parsed, for a model the kernel can dock (else NotImplementedError or ValueError)."""
    if options.pose_error != "first_order":
        raise NotImplementedError(
            f"the numba engine implements pose_error='first_order' only; got {options.pose_error!r}"
        )
    if options.gap not in GAP_KINDS:
        raise ValueError(f"gap kind must be one of {tuple(GAP_KINDS)}; got {options.gap!r}")
    if rig.closed_form != ZHOU2022:
        raise NotImplementedError(
            "the numba engine needs the Zhou 2022 closed-form inverse kinematics (rig.closed_form)"
        )
    if rig.chain.n_links != 6:  # implied by the closed form; the kernel's chain is unrolled over 6 links
        raise NotImplementedError(f"the numba engine needs a 6-link chain; got {rig.chain.n_links} links")
    modes = [parse_mode(m) if isinstance(m, str) else m for m in modes]
    for m in modes:  # parse_mode's rule, for a Mode built directly: the kernel has no II-0 stage
        if m.method == "II" and m.iterations < 1:
            raise ValueError(f"method II needs K ≥ 1 iterations; got {m.iterations} ({m.name!r})")
    return modes


def _rotors(rig: Rig, scenario, comp: Compensation, tT, dq, static, known) -> Rotors:
    """The per-rotor inputs, from the draws and the rig, scenario and compensator they are drawn for."""
    n = rig.chain.n_links
    tT = np.require(tT, dtype=np.float64, requirements=("C", "W"))
    dq = np.require(dq, dtype=np.float64, requirements=("C", "W"))
    if tT.ndim != 3 or tT.shape[1:] != (4, 4):
        raise ValueError(f"tT must have shape (N, 4, 4); got {tT.shape}")
    N = tT.shape[0]
    if dq.shape != (N, n):
        raise ValueError(f"dq must have shape ({N}, {n}); got {dq.shape}")
    return Rotors(tT=tT, dq=dq,
                  e_known=_per_rotor(link_differentials(rig, comp.known_static(rig) if known is None else known), N),
                  e_static=_per_rotor(link_differentials(rig, rig.static_errors if static is None else static), N))


def _shared(rig: Rig, scenario, modes, comp: Compensation, options, link_constants) -> Shared:
    chain = rig.chain
    n = chain.n_links
    nominal = np.ascontiguousarray(chain.nominal, dtype=np.float64)
    slots = np.ascontiguousarray(chain.joint_slots, dtype=np.int64)
    lc = np.empty((n, 6))
    link_constants(nominal, slots, lc)
    k = closed_form_constants(chain)
    kinds = [{"none": MODE_NONE, "I": MODE_I, "II": MODE_II}[m.method] for m in modes]
    return Shared(
        nominal=nominal, slots=slots, lc=lc,
        mcols=np.ascontiguousarray(chain.D[np.arange(n), :, chain.joint_slots])[None],
        ikc=np.array([k[key] for key in ("a1", "a2", "a3", "a4", "d5", "d6", "o1", "o2", "o4")], dtype=np.float64),
        Rh=np.ascontiguousarray(R_HOME, dtype=np.float64),
        limits=np.ascontiguousarray(rig.limits, dtype=np.float64),
        pts=np.ascontiguousarray(scenario.circle.points(), dtype=np.float64),
        gap_kind=GAP_KINDS[options.gap], fm=bool(matmul_uses_fma()),
        mode_kind=np.array(kinds, dtype=np.int64),
        mode_iter=np.array([m.iterations if m.method == "II" else 0 for m in modes], dtype=np.int64),
        kappa=float(comp.kappa), lam=float(comp.lam),
        k_max=int(max((m.iterations for m in modes if m.method == "II"), default=0)),
        need_eps0=any(m.method != "none" for m in modes), has_I=MODE_I in kinds,
    )


def kernel_args(rig: Rig, scenario, modes, comp: Compensation, options, tT, dq, *, static=None, known=None,
                pose: bool = False, link_constants=None) -> KernelArgs:
    """The kernel's arguments for these inputs (checked as :func:`.engine.simulate_dockings_numba`
    documents). ``link_constants(nominal, slots, lc)`` fills the per-link constants (the compiled
    kernel's, so that they are its bits)."""
    modes = _check(rig, modes, options)
    rotors = _rotors(rig, scenario, comp, tT, dq, static, known)
    N, n_modes = rotors.tT.shape[0], len(modes)
    outputs = Outputs(out_max=np.empty((n_modes, N)), out_std=np.empty((n_modes, N)),
                      out_ok=np.empty((n_modes, N), dtype=np.bool_),
                      out_pose=np.empty((n_modes, N if pose else 0, 3)), want_pose=bool(pose))
    return KernelArgs(modes, N, rotors, _shared(rig, scenario, modes, comp, options, link_constants), outputs)


def raise_for_status(status: int) -> None:
    """Raise what the kernel's ``status`` stands for (nothing for :data:`OK`)."""
    if status != OK:
        cls, msg = _ERRORS.get(status, (RuntimeError, f"the compiled docking kernel failed (status {status})"))
        raise cls(msg)
