"""Monte Carlo docking simulation (spec §7, Eqs. 16-17), vectorised over rotors.

Randomness is organised in fixed-size **random blocks** of :data:`RNG_BLOCK`
rotors. Block ``b`` draws its numbers from ``SeedSequence(seed, spawn_key=(b,))``,
always in the same order (per rotor: the six fixed-part pose normals x, y, z, α_F,
β_F, γ_F, then one normal per drive source of the rig, e.g. Z, rear elevator, front
elevator, Y, α, γ). A rotor's numbers therefore depend only on the seed and its
index, never on how many rotors are processed at once or by how many workers:
results are bit-identical whatever the chunk size, and the first ``M`` rotors of a
larger run equal a run of ``M`` rotors. Every mode sees the same random numbers
(common random numbers, spec §7 step 2).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .compensation import Compensation, Mode, end_frame_error, link_differentials, nc_commands
from .docking import MeasuringCircle, gap_indexes, gaps
from .errors import ToleranceError
from .kinematics import delta, inverse_transform, rot_x, rot_y, rot_z
from .rig import Rig

__all__ = [
    "RNG_BLOCK",
    "Scenario",
    "ModelOptions",
    "block_normals",
    "targets",
    "motion_errors",
    "simulate_dockings",
    "monte_carlo",
]

#: Rotors per random block. Part of the definition of a seed's random numbers:
#: changing it changes every result, so it is a constant, recorded in provenance.
RNG_BLOCK = 4096
N_POSE_NORMALS = 6


@dataclass(frozen=True)
class Scenario:
    """Docking task: nominal configuration, fixed-part scatter, measuring circle."""

    nominal_q: np.ndarray  #: nominal docking configuration ``(n,)`` (mm / rad)
    sigma_position: float  #: σ of x_F, y_F, z_F (mm), Eq. 16a
    sigma_tilt: float  #: σ of α_F, β_F (rad), Eq. 16b
    sigma_roll: float  #: σ of γ_F (rad), Eq. 16b
    circle: MeasuringCircle
    standoff: float = 0.0  #: pre-docking stand-off s along z (mm); cancels in the gaps


@dataclass(frozen=True)
class ModelOptions:
    """Modelling choices (spec §3.2, §5.3)."""

    gap: str = "axial"  #: "axial" or "distance"
    pose_error: str = "first_order"  #: "first_order" (Eq. 11) or "exact" (perturbed chain)


def block_normals(seed: int, block: int, n_rotors: int, n_columns: int) -> np.ndarray:
    """Standard normals of random block ``block``: ``(n_rotors, n_columns)``.

    ``n_rotors ≤ RNG_BLOCK``; a shorter block is a prefix of the full one.
    """
    ss = np.random.SeedSequence(seed, spawn_key=(block,))
    return np.random.Generator(np.random.PCG64(ss)).standard_normal((n_rotors, n_columns))


def targets(rig: Rig, scenario: Scenario, z_pose) -> np.ndarray:
    """Target poses ``tT = T_F · Trans(z, −s)`` from pose normals ``(N, 6)`` (Eq. 16)."""
    z_pose = np.asarray(z_pose, dtype=float)
    T_nom = rig.forward(scenario.nominal_q)
    n = z_pose.shape[0]
    T = np.zeros((n, 4, 4))
    R = (
        rot_x(scenario.sigma_tilt * z_pose[:, 3])
        @ rot_y(scenario.sigma_tilt * z_pose[:, 4])
        @ rot_z(scenario.sigma_roll * z_pose[:, 5])
    )
    T[:, :3, :3] = R @ T_nom[:3, :3]
    T[:, :3, 3] = T_nom[:3, 3] + scenario.sigma_position * z_pose[:, :3]
    T[:, 3, 3] = 1.0
    if scenario.standoff:
        T[:, :3, 3] -= scenario.standoff * T[:, :3, 2]
    return T


def motion_errors(rig: Rig, z_drives) -> np.ndarray:
    """Joint motion errors ``Δq = G·(σ ⊙ z)`` from drive normals (Eq. 17), ``(N, n)``."""
    return (np.asarray(z_drives, dtype=float) * rig.drives.sigma) @ rig.drives.G.T


def simulate_dockings(
    rig: Rig,
    scenario: Scenario,
    modes: Sequence[Mode],
    comp: Compensation,
    options: ModelOptions,
    tT,
    dq,
    *,
    static=None,
    known=None,
    pose: bool = False,
):
    """Dock ``N`` rotors in every mode; returns per-mode ``(max(Δ), σ(Δ), in_limits)``.

    Parameters
    ----------
    tT : ndarray ``(N, 4, 4)``
        Target poses.
    dq : ndarray ``(N, n)``
        Random joint motion errors, the same for every mode.
    static : ndarray ``(N, 5n)``, optional
        True static errors per rotor (default: the rig's, for every rotor).
    known : ndarray ``(5n,)`` or ``(N, 5n)``, optional
        Static errors the compensator knows (default: ``comp.known_static(rig)``).
    pose : bool
        Also return, per mode, the pose-error components that reach the axial gap:
        a fourth element ``(N, 3)`` = ``[dz (mm), tilt about x, tilt about y (rad)]``
        of ``E = tT⁻¹·T_actual``, i.e. ``E[2,3]``, ``E[2,1]``, ``−E[2,0]``.
    """
    chain = rig.chain
    tT = np.asarray(tT, dtype=float)
    dq = np.asarray(dq, dtype=float)
    tT_inv = inverse_transform(tT)
    commands, evaluated = nc_commands(rig, tT, modes, comp, known=known)
    static = rig.static_errors if static is None else np.asarray(static, dtype=float)
    e_static = link_differentials(rig, static)  # (n, 6) or (N, n, 6): true static errors
    e_motion_cols = chain.D[np.arange(chain.n_links), :, chain.joint_slots]  # (n, 6)
    e_links = e_static + dq[..., :, None] * e_motion_cols  # (N, n, 6)
    if options.pose_error == "exact":
        dp = np.broadcast_to(static, dq.shape[:-1] + (chain.n_params,)).copy()
        dp[..., chain.joint_indices] += dq
    out = {}
    for m in modes:
        q = commands[m.name]
        if options.pose_error == "exact":
            E = tT_inv @ chain.forward(q, dp)
        else:
            U, T = evaluated.get(m.name) or chain.tails(q)
            eps = end_frame_error(U, e_links)
            E = tT_inv @ (T + T @ delta(eps))  # Eq. 11: T + ΔT, ΔT = T·Δ(ε)
        mx, sd = gap_indexes(gaps(E, scenario.circle, options.gap))
        out[m.name] = (mx, sd, rig.within_limits(q))
        if pose:
            out[m.name] += (np.stack([E[..., 2, 3], E[..., 2, 1], -E[..., 2, 0]], axis=-1),)
    return out


def _numba_supports(rig: Rig | None, options: ModelOptions) -> str | None:
    """Why the numba engine cannot run this model (None if it can)."""
    if options.pose_error != "first_order":
        return f"it implements pose_error = \"first_order\" only (got \"{options.pose_error}\")"
    if rig is not None and not (rig.chain.n_links == 6 and rig._closed_form_ok):
        return f"rig {rig.name!r} has no closed-form inverse kinematics"
    return None


def _engine(options: ModelOptions, engine: str, rig: Rig | None = None):
    """The docking function of the requested engine (``auto`` prefers numba)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}; got {engine!r}")
    if engine == "numpy":
        return simulate_dockings, "numpy"
    why = _numba_supports(rig, options)
    if why is not None:
        if engine == "numba":
            raise ToleranceError(f"engine numba cannot run this study: {why}; use --engine numpy or auto")
        return simulate_dockings, "numpy"
    try:
        from ._numba_engine import simulate_dockings_numba
    except ImportError:
        if engine == "numba":
            raise ToleranceError("engine numba requested but numba is not installed") from None
        return simulate_dockings, "numpy"
    return simulate_dockings_numba, "numba"


def _run_chunk(args):
    """Simulate random blocks ``[first, last)``; top level so worker processes can run it."""
    rig, scenario, modes, comp, options, seed, samples, first, last, engine = args
    fn, _ = _engine(options, engine, rig)
    n_cols = N_POSE_NORMALS + len(rig.drives.sources)
    z = np.concatenate(
        [block_normals(seed, b, min(RNG_BLOCK, samples - b * RNG_BLOCK), n_cols) for b in range(first, last)]
    )
    tT = targets(rig, scenario, z[:, :N_POSE_NORMALS])
    dq = motion_errors(rig, z[:, N_POSE_NORMALS:])
    return first * RNG_BLOCK, fn(rig, scenario, modes, comp, options, tT, dq)


ENGINES = ("auto", "numpy", "numba")


def resolve_engine(options: ModelOptions, engine: str = "auto", rig: Rig | None = None) -> str:
    """Name of the engine that ``engine`` selects for these options (and rig)."""
    return _engine(options, engine, rig)[1]


def monte_carlo(
    rig: Rig,
    scenario: Scenario,
    modes: Sequence[Mode],
    comp: Compensation,
    options: ModelOptions,
    *,
    samples: int,
    seed: int,
    chunk_size: int = 4 * RNG_BLOCK,
    workers: int = 1,
    engine: str = "auto",
    progress: Callable[[int], None] | None = None,
):
    """Monte Carlo over ``samples`` rotors in chunks of whole random blocks.

    Memory is bounded by ``chunk_size`` (rounded up to whole random blocks) times
    the number of workers, plus the per-rotor outputs. The numbers do not depend on
    ``chunk_size`` or ``workers``. Returns ``{mode: {"max": (M,), "std": (M,),
    "in_limits": (M,) bool}}``.
    """
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1; got {samples}")
    if workers < 1:
        raise ValueError(f"workers must be ≥ 1; got {workers}")
    _engine(options, engine, rig)  # fail early on a bad or unsupported engine
    blocks_per_chunk = max(1, -(-int(chunk_size) // RNG_BLOCK))
    modes = tuple(modes)
    out = {
        m.name: {
            "max": np.empty(samples),
            "std": np.empty(samples),
            "in_limits": np.empty(samples, dtype=bool),
        }
        for m in modes
    }
    n_blocks = -(-samples // RNG_BLOCK)
    jobs = [
        (rig, scenario, modes, comp, options, seed, samples, b, min(b + blocks_per_chunk, n_blocks), engine)
        for b in range(0, n_blocks, blocks_per_chunk)
    ]

    def store(lo, res):
        for name, (mx, sd, ok) in res.items():
            hi = lo + len(mx)
            out[name]["max"][lo:hi] = mx
            out[name]["std"][lo:hi] = sd
            out[name]["in_limits"][lo:hi] = ok
        if progress is not None:
            progress(len(mx))

    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            store(*_run_chunk(job))
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers) as pool:
            for lo, res in pool.map(_run_chunk, jobs):
                store(lo, res)
    return out
