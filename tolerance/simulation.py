"""Monte Carlo docking simulation (spec §7, Eqs. 16-17), vectorised over rotors.

Randomness is organised in fixed-size **random blocks** of :data:`RNG_BLOCK`
rotors. Block ``b`` draws its numbers from ``SeedSequence(seed, spawn_key=(b,))``,
always in the same order (per rotor: the six fixed-part pose normals x, y, z, α_F,
β_F, γ_F, then one normal per drive source of the rig, e.g. Z, rear elevator, front
elevator, Y, α, γ). A rotor's numbers therefore depend only on the seed and its
index, never on how many rotors are processed at once or by how many workers or
threads: results are bit-identical whatever the chunk size, and the first ``M``
rotors of a larger run equal a run of ``M`` rotors. Every mode sees the same random
numbers (common random numbers, spec §7 step 2).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from .compensation import Compensation, Mode, end_frame_error, link_differentials, nc_commands
from .docking import MeasuringCircle, gap_indexes, gaps
from .errors import ToleranceError
from .kinematics import delta, inverse_transform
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
    "resolve_engine",
    "resolve_threads",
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
    return _fill_normals(seed, block, np.empty((n_rotors, n_columns)))


def _fill_normals(seed: int, block: int, out: np.ndarray) -> np.ndarray:
    """:func:`block_normals` of block ``block`` written into ``out`` (C-contiguous
    ``(n_rotors, n_columns)``), the same numbers in the same order."""
    ss = np.random.SeedSequence(seed, spawn_key=(block,))
    return np.random.Generator(np.random.PCG64(ss)).standard_normal(out.shape, out=out)


def targets(rig: Rig, scenario: Scenario, z_pose) -> np.ndarray:
    """Target poses ``tT = T_F · Trans(z, −s)`` from pose normals ``(N, 6)`` (Eq. 16).

    ``T_F`` has the rotation ``Rx(α_F)·Ry(β_F)·Rz(γ_F)·R_nom`` and the position
    ``p_nom + σ_p·(x_F, y_F, z_F)``. The rotation is written out in closed form and
    multiplied by ``R_nom`` entry by entry, one contiguous array of N values per
    matrix entry (no stack of 3×3 matrix products).
    """
    z_pose = np.asarray(z_pose, dtype=float)
    T_nom = rig.forward(scenario.nominal_q)
    Rn = T_nom[:3, :3]
    n = z_pose.shape[0]
    zt = z_pose.T
    a = scenario.sigma_tilt * zt[3]
    b = scenario.sigma_tilt * zt[4]
    g = scenario.sigma_roll * zt[5]
    ca, sa = np.cos(a), np.sin(a)
    cb, sb = np.cos(b), np.sin(b)
    cg, sg = np.cos(g), np.sin(g)
    sasb, casb = sa * sb, ca * sb
    R = (  # Rx(α)·Ry(β)·Rz(γ), row by row
        (cb * cg, -(cb * sg), sb),
        (sasb * cg + ca * sg, ca * cg - sasb * sg, -(sa * cb)),
        (sa * sg - casb * cg, casb * sg + sa * cg, ca * cb),
    )
    Tt = np.zeros((4, 4, n))  # entry-major: Tt[i, j] is T[:, i, j]
    for i in range(3):
        for j in range(3):
            terms = [R[i][k] * Rn[k, j] for k in range(3) if Rn[k, j] != 0.0]
            if terms:
                entry = Tt[i, j]
                np.copyto(entry, terms[0])
                for t in terms[1:]:
                    entry += t
        np.multiply(zt[i], scenario.sigma_position, out=Tt[i, 3])
        Tt[i, 3] += T_nom[i, 3]
    Tt[3, 3] = 1.0
    if scenario.standoff:
        Tt[:3, 3] -= scenario.standoff * Tt[:3, 2]
    return np.ascontiguousarray(Tt.transpose(2, 0, 1))


def motion_errors(rig: Rig, z_drives) -> np.ndarray:
    """Joint motion errors ``Δq = G·(σ ⊙ z)`` from drive normals (Eq. 17), ``(N, n)``.

    Summed term by term over the non-zero entries of ``G`` (mostly one per joint),
    without a BLAS call.
    """
    zs = np.asarray(z_drives, dtype=float) * rig.drives.sigma
    G = rig.drives.G
    out = np.zeros(zs.shape[:-1] + (G.shape[0],))
    for j in range(G.shape[0]):
        col = out[..., j]
        for k in np.flatnonzero(G[j]):
            col += zs[..., k] if G[j, k] == 1.0 else zs[..., k] * G[j, k]
    return out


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
    """Simulate random blocks ``[first, last)``; top level so worker processes can run it.

    ``threads > 1`` runs the numba engine's ``parallel=True`` kernel on that many
    numba threads (bit-identical to the serial kernel).
    """
    rig, scenario, modes, comp, options, seed, samples, first, last, engine, threads = args
    fn, name = _engine(options, engine, rig)
    n_cols = N_POSE_NORMALS + len(rig.drives.sources)
    lo, hi = first * RNG_BLOCK, min(samples, last * RNG_BLOCK)
    z = np.empty((hi - lo, n_cols))
    for b in range(first, last):
        _fill_normals(seed, b, z[b * RNG_BLOCK - lo : min(hi, (b + 1) * RNG_BLOCK) - lo])
    tT = targets(rig, scenario, z[:, :N_POSE_NORMALS])
    dq = motion_errors(rig, z[:, N_POSE_NORMALS:])
    if name == "numba" and threads > 1:
        with _numba_threads(threads):
            return lo, fn(rig, scenario, modes, comp, options, tT, dq, parallel=True)
    return lo, fn(rig, scenario, modes, comp, options, tT, dq)


@contextmanager
def _numba_threads(n: int):
    """numba's thread count of the calling thread set to ``n``, restored afterwards."""
    import numba

    prev = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(prev)


def resolve_threads(engine: str, workers: int = 1, threads: int | None = None) -> int:
    """Compiled-kernel threads per process that :func:`monte_carlo` uses.

    ``engine`` is the engine that runs (``"numpy"`` or ``"numba"``, as from
    :func:`resolve_engine`). The NumPy engine and worker processes (``workers > 1``,
    one single-threaded kernel per process, so that processes × threads never exceed
    the cores asked for) use 1; otherwise ``threads``, default numba's current thread
    count (all cores unless ``NUMBA_NUM_THREADS`` or ``numba.set_num_threads`` say
    otherwise), at most ``NUMBA_NUM_THREADS``. Never changes the numbers.
    """
    if threads is not None and int(threads) < 1:
        raise ValueError(f"threads must be ≥ 1; got {threads}")
    if engine != "numba" or workers > 1:
        return 1
    import numba

    if threads is None:
        return int(numba.get_num_threads())
    return max(1, min(int(threads), int(numba.config.NUMBA_NUM_THREADS)))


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
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
):
    """Monte Carlo over ``samples`` rotors in chunks of whole random blocks.

    Memory is bounded by ``chunk_size`` (rounded up to whole random blocks) times
    the number of workers, plus the per-rotor outputs. The numbers do not depend on
    ``chunk_size``, ``workers`` or ``threads``. Returns ``{mode: {"max": (M,), "std":
    (M,), "in_limits": (M,) bool}}``.

    With the numba engine and one process the compiled kernel spreads each chunk
    over ``threads`` numba threads (default: all; see :func:`resolve_threads`);
    worker processes (``workers > 1``) each run the single-threaded kernel.
    """
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1; got {samples}")
    if workers < 1:
        raise ValueError(f"workers must be ≥ 1; got {workers}")
    _, used = _engine(options, engine, rig)  # fail early on a bad or unsupported engine
    n_threads = resolve_threads(used, workers, threads)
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
        (rig, scenario, modes, comp, options, seed, samples, b, min(b + blocks_per_chunk, n_blocks), engine,
         n_threads)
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
