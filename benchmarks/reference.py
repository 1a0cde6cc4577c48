"""Per-rotor reference implementation of the docking simulation (the speed baseline).

This is the math of :func:`tolerance.simulation.simulate_dockings` written the way a
research script would write it: one rotor at a time in a Python loop, plain NumPy on
small 4×4 / 6×6 matrices, no batch axis. It is the baseline the vectorised (NumPy)
and compiled (numba) engines are measured against in ``bench_engine.py``, and an
independent check of their numbers (run this file to see the agreement).

Per rotor (methods §4, §5, §6; first-order pose error, Eq. 11):

* target pose ``tT`` and random joint motion errors ``Δq`` come from the package's
  own random streams (``block_normals`` → ``targets`` / ``motion_errors``), so the
  inputs are identical to the engines';
* ``q0 = IK(tT)`` (closed form, methods §2.3), chain tails ``U_i = A_{i+1}···A_n`` and
  the pose ``T = A_1···A_n``;
* the compensator's predicted error ``ε_s = Σ Ad⁻¹(U_i)·D_i·Δp_s,i``;
* ``none``: ``q = q0``; method I: ``q = q0 − κ·J_q⁻¹·ε_s``; method II-K:
  ``T_in ← T_in·H(−λ·vee(tT⁻¹·T·H(ε_s)))``, ``q = IK(T_in)``, K times;
* executed pose ``T + T·Δ(ε)`` with ``ε`` from the true static errors plus ``Δq``;
  axial (or 3-D distance) gaps at the measuring points; ``max`` and the sample
  standard deviation (``ddof=1``); joint-limit check.

A second baseline, :func:`package_dockings`, calls the package's own functions with
one pose at a time (``nc_instruction`` per mode, ``chain.tails``, ``end_frame_error``,
``gaps``): what a script built on the library would do.

Within one rotor the modes share work as the engines do (``q0`` and ``ε_s(q0)`` are
computed once; ``II-3`` passes through ``II-1`` and ``II-2``), so this baseline is the
conservative one: a script that recomputed every mode from scratch would be slower.
Only study constants (``D_i``, link differentials of the static errors, IK
constants, measuring points) are precomputed once.

Run from the repository root::

    python benchmarks/reference.py [--rotors 300]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from tolerance.model.compensation import parse_mode
from tolerance.simulation.draws import motion_errors, targets
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.random import N_POSE_NORMALS, RNG_BLOCK, block_normals

__all__ = ["ReferenceModel", "reference_inputs", "reference_dockings", "package_dockings", "compare_with_engines"]

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "zhou2022.toml"

_R_HOME = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------- one pose


def link_matrix(theta, d, a, alpha, beta):
    """Five-parameter link transform Rz(θ)·Tz(d)·Tx(a)·Rx(α)·Ry(β), (4, 4)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    return np.array(
        [
            [ct * cb - st * sa * sb, -st * ca, ct * sb + st * sa * cb, a * ct],
            [st * cb + ct * sa * sb, ct * ca, st * sb - ct * sa * cb, a * st],
            [-ca * sb, sa, ca * cb, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def delta(e):
    """Paul's differential transform Δ(e), e = [dx, dy, dz, δx, δy, δz], (4, 4)."""
    out = np.zeros((4, 4))
    out[:3, :3] = skew(e[3:])
    out[:3, 3] = e[:3]
    return out


def vee(E):
    """Small-motion 6-vector of a transform close to identity."""
    return np.array(
        [E[0, 3], E[1, 3], E[2, 3],
         0.5 * (E[2, 1] - E[1, 2]), 0.5 * (E[0, 2] - E[2, 0]), 0.5 * (E[1, 0] - E[0, 1])]
    )


def exp_se3(e):
    """H(e): Rodrigues rotation of δ and translation d, (4, 4)."""
    w = e[3:]
    th2 = float(w @ w)
    if th2 < 1e-16:
        s1, s2 = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s1, s2 = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    K = skew(w)
    out = np.eye(4)
    out[:3, :3] += s1 * K + s2 * (K @ K)
    out[:3, 3] = e[:3]
    return out


def inverse_transform(T):
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def adjoint_inverse(U):
    """6×6 matrix moving a differential from frame i to the end frame: Ad⁻¹(U_i).

    ``d' = Rᵀ(d + δ × p)``, ``δ' = Rᵀδ`` with ``U_i = [R p; 0 1]`` (methods §3.3).
    """
    Rt = U[:3, :3].T
    out = np.zeros((6, 6))
    out[:3, :3] = Rt
    out[:3, 3:] = -Rt @ skew(U[:3, 3])  # Rᵀ(δ × p) = −Rᵀ·skew(p)·δ
    out[3:, 3:] = Rt
    return out


# --------------------------------------------------------------------------- model


class ReferenceModel:
    """Study constants plus the per-rotor docking of :meth:`dock`.

    Parameters mirror :func:`tolerance.simulation.simulate_dockings`:
    ``rig``, ``scenario``, ``comp`` (Compensation) and ``options`` (ModelOptions,
    first-order pose error only).
    """

    def __init__(self, rig, scenario, comp, options):
        if options.pose_error != "first_order":
            raise NotImplementedError("the reference implements the first-order model (Eq. 11) only")
        chain = rig.chain
        self.n = chain.n_links
        self.nominal = np.array(chain.nominal)
        self.revolute = [s == 0 for s in chain.joint_slots]
        D = np.array(chain.D)  # (n, 6, 5) link differential matrices
        self.mcols = [D[i][:, chain.joint_slots[i]] for i in range(self.n)]  # joint columns
        known = comp.known_static(rig).reshape(self.n, 5)
        true = np.asarray(rig.static_errors, dtype=float).reshape(self.n, 5)
        self.e_known = [D[i] @ known[i] for i in range(self.n)]
        self.e_static = [D[i] @ true[i] for i in range(self.n)]
        self.kappa, self.lam = float(comp.kappa), float(comp.lam)
        self.limits = np.asarray(rig.limits, dtype=float)
        self.points = scenario.circle.points().T  # (4, n_points)
        self.gap = options.gap
        nom = chain.nominal
        self.ik_constants = (nom[0, 2], nom[1, 2], nom[2, 2], nom[3, 2], nom[4, 1], nom[5, 1],
                             nom[0, 1], nom[1, 1], nom[3, 1])
        from tolerance.model.ik_zhou2022 import ZHOU2022

        if rig.closed_form != ZHOU2022:
            raise NotImplementedError("the reference needs the closed-form IK of the Zhou 2022 chain")

    # -- kinematics of one pose ---------------------------------------------------------

    def ik(self, T):
        """Closed-form inverse kinematics of one pose (methods §2.3), (6,)."""
        a1, a2, a3, a4, d5, d6, o1, o2, o4 = self.ik_constants
        M = T[:3, :3] @ _R_HOME.T
        alpha = math.asin(min(1.0, max(-1.0, -M[1, 2])))
        gamma = math.atan2(M[1, 0], M[1, 1])
        beta = math.atan2(M[0, 2], M[2, 2])
        cb, sb = math.cos(beta), math.sin(beta)
        ca, sa = math.cos(alpha), math.sin(alpha)
        reach = a4 + d6 * ca
        h = a3 + d5
        x, y, z = T[0, 3], T[1, 3], T[2, 3]
        return np.array([
            z - a2 + sb * h - cb * reach - o1,
            x - cb * h - sb * reach - o2,
            beta,
            y - a1 + d6 * sa - o4,
            alpha,
            gamma,
        ])

    def tails(self, q):
        """Tails ``U_i = A_{i+1}···A_n`` (list of (4, 4), ``U_n = I``) and ``T``."""
        A = []
        for i in range(self.n):
            theta, d, a, alpha, beta = self.nominal[i]
            if self.revolute[i]:
                theta += q[i]
            else:
                d += q[i]
            A.append(link_matrix(theta, d, a, alpha, beta))
        U = [None] * self.n
        U[-1] = np.eye(4)
        for i in range(self.n - 2, -1, -1):
            U[i] = A[i + 1] @ U[i + 1]
        return U, A[0] @ U[0]

    def end_frame_error(self, adj, e_links):
        """``ε = Σ_i Ad⁻¹(U_i)·e_i`` (6,)."""
        eps = np.zeros(6)
        for Ad, e in zip(adj, e_links, strict=True):
            eps += Ad @ e
        return eps

    # -- one rotor ----------------------------------------------------------------------

    def dock(self, tT, dq, modes):
        """All ``modes`` for one rotor: ``{mode name: (max(Δ), σ(Δ), in_limits)}``."""
        modes = [parse_mode(m) if isinstance(m, str) else m for m in modes]
        tT_inv = inverse_transform(tT)
        # true link differentials of this rotor: static errors + its motion errors
        e_links = [self.e_static[i] + dq[i] * self.mcols[i] for i in range(self.n)]

        q0 = self.ik(tT)
        U0, T0 = self.tails(q0)
        adj0 = [adjoint_inverse(U) for U in U0]
        need_eps0 = any(m.method != "none" for m in modes)
        eps0 = self.end_frame_error(adj0, self.e_known) if need_eps0 else None

        out = {}
        for m in modes:
            if m.method == "none":
                out[m.name] = self.execute(q0, adj0, T0, tT_inv, e_links)
            elif m.method == "I":
                Jq = np.column_stack([Ad @ c for Ad, c in zip(adj0, self.mcols, strict=True)])
                q = q0 - self.kappa * np.linalg.solve(Jq, eps0)
                U, T = self.tails(q)
                out[m.name] = self.execute(q, [adjoint_inverse(u) for u in U], T, tT_inv, e_links)
        k_max = max((m.iterations for m in modes if m.method == "II"), default=0)
        T_in, T, eps = tT, T0, eps0
        for k in range(1, k_max + 1):
            r = vee(tT_inv @ T @ exp_se3(eps))  # predicted residual w.r.t. the target
            T_in = T_in @ exp_se3(-self.lam * r)
            q = self.ik(T_in)
            U, T = self.tails(q)
            adj = [adjoint_inverse(u) for u in U]
            for m in modes:
                if m.method == "II" and m.iterations == k:
                    out[m.name] = self.execute(q, adj, T, tT_inv, e_links)
            if k < k_max:
                eps = self.end_frame_error(adj, self.e_known)
        return {m.name: out[m.name] for m in modes}

    def execute(self, q, adj, T, tT_inv, e_links):
        """Gap indexes of command ``q`` executed with the true errors (Eqs. 3, 4, 11)."""
        eps = self.end_frame_error(adj, e_links)
        E = tT_inv @ (T + T @ delta(eps))  # T + ΔT, ΔT = T·Δ(ε)
        P = E @ self.points  # (4, n_points)
        if self.gap == "axial":
            g = np.abs(P[2])
        else:
            g = np.linalg.norm(P[:3] - self.points[:3], axis=0)
        ok = bool(np.all((q >= self.limits[:, 0]) & (q <= self.limits[:, 1])))
        return float(g.max()), float(g.std(ddof=1)), ok


# --------------------------------------------------------------------------- batch helpers


def reference_inputs(rig, scenario, seed, n_rotors):
    """Target poses ``(N, 4, 4)`` and motion errors ``(N, n)`` of rotors ``0..N-1``.

    Exactly the engine's random inputs (same blocks, same draw order).
    """
    n_cols = N_POSE_NORMALS + len(rig.drives.sources)
    n_blocks = -(-n_rotors // RNG_BLOCK)
    z = np.concatenate(
        [block_normals(seed, b, min(RNG_BLOCK, n_rotors - b * RNG_BLOCK), n_cols) for b in range(n_blocks)]
    )
    return targets(rig, scenario, z[:, :N_POSE_NORMALS]), motion_errors(rig, z[:, N_POSE_NORMALS:])


def reference_dockings(rig, scenario, modes, comp, options, tT, dq, *, model=None):
    """Loop of :meth:`ReferenceModel.dock` over rotors; same return value as
    :func:`tolerance.simulation.simulate_dockings` (``{mode: (max, std, in_limits)}``)."""
    model = model or ReferenceModel(rig, scenario, comp, options)
    modes = [parse_mode(m) if isinstance(m, str) else m for m in modes]
    N = len(tT)
    mx = {m.name: np.empty(N) for m in modes}
    sd = {m.name: np.empty(N) for m in modes}
    ok = {m.name: np.empty(N, dtype=bool) for m in modes}
    for r in range(N):
        for name, (a, b, c) in model.dock(tT[r], dq[r], modes).items():
            mx[name][r], sd[name][r], ok[name][r] = a, b, c
    return {m.name: (mx[m.name], sd[m.name], ok[m.name]) for m in modes}


def package_dockings(rig, scenario, modes, comp, options, tT, dq):
    """Second baseline: the package's own functions called with one pose at a time.

    Per rotor and mode, as a script built on the library would do it:
    ``q = nc_instruction(rig, tT, mode, comp)`` (every mode from scratch, no sharing),
    ``U, T = chain.tails(q)``, ``ε = end_frame_error(U, e_links)``,
    ``E = tT⁻¹·(T + T·Δ(ε))``, ``gap_indexes(gaps(E, circle))``. Slower than
    :func:`reference_dockings`: every call pays NumPy's batch-API overhead for N = 1.
    """
    from tolerance.model.compensation import end_frame_error, link_differentials, nc_instruction
    from tolerance.model.docking import gap_indexes, gaps
    from tolerance.model.kinematics import delta
    from tolerance.model.kinematics import inverse_transform as inv

    if options.pose_error != "first_order":
        raise NotImplementedError("first-order model only")
    chain = rig.chain
    modes = [parse_mode(m) if isinstance(m, str) else m for m in modes]
    e_static = link_differentials(rig, rig.static_errors)
    mcols = chain.D[np.arange(chain.n_links), :, chain.joint_slots]
    N = len(tT)
    out = {m.name: (np.empty(N), np.empty(N), np.empty(N, dtype=bool)) for m in modes}
    for r in range(N):
        e_links = e_static + dq[r][:, None] * mcols
        tT_inv = inv(tT[r])
        for m in modes:
            q = nc_instruction(rig, tT[r], m, comp)
            U, T = chain.tails(q)
            eps = end_frame_error(U, e_links)
            mx, sd = gap_indexes(gaps(tT_inv @ (T + T @ delta(eps)), scenario.circle, options.gap))
            res = out[m.name]
            res[0][r], res[1][r], res[2][r] = mx, sd, rig.within_limits(q)
    return out


def max_abs_difference(a, b):
    """Largest |difference| of max(Δ) and σ(Δ) over modes (mm), and whether every
    joint-limit flag agrees."""
    diff, flags = 0.0, True
    for name in a:
        diff = max(diff, float(np.max(np.abs(a[name][0] - b[name][0]))),
                   float(np.max(np.abs(a[name][1] - b[name][1]))))
        flags &= bool(np.array_equal(a[name][2], b[name][2]))
    return diff, flags


def compare_with_engines(study, n_rotors=300, modes=None):
    """Reference vs the NumPy and numba engines on the study's first ``n_rotors``.

    Returns ``{engine: (max |Δ difference| mm, limit flags equal)}``; the engines are
    called both on the same inputs (``simulate_dockings``) and end to end through
    ``monte_carlo`` (random numbers drawn by the package itself); the second baseline
    :func:`package_dockings` is checked too.
    """
    from tolerance.simulation.monte_carlo import monte_carlo
    from tolerance.simulation.numpy_engine import simulate_dockings

    modes = tuple(modes or study.modes)
    rig, sc, comp, opt = study.rig, study.scenario, study.compensation, study.options
    tT, dq = reference_inputs(rig, sc, study.seed, n_rotors)
    ref = reference_dockings(rig, sc, modes, comp, opt, tT, dq)
    out = {"numpy (same inputs)": max_abs_difference(ref, simulate_dockings(rig, sc, modes, comp, opt, tT, dq))}
    out["package per rotor"] = max_abs_difference(ref, package_dockings(rig, sc, modes, comp, opt, tT, dq))
    try:
        from tolerance.simulation.kernel import simulate_dockings_numba
    except ImportError:  # pragma: no cover - numba is a dependency of the project
        simulate_dockings_numba = None
    if simulate_dockings_numba is not None:
        out["numba (same inputs)"] = max_abs_difference(
            ref, simulate_dockings_numba(rig, sc, modes, comp, opt, tT, dq))
    for engine in ("numpy", "numba"):
        mc = monte_carlo(rig, sc, modes, comp, opt, samples=n_rotors, seed=study.seed, execution=ExecutionOptions(engine=engine))
        mc = {k: (v["max_gap"], v["std_gap"], v["in_limits"]) for k, v in mc.items()}
        out[f"{engine} (monte_carlo)"] = max_abs_difference(ref, mc)
    return out


def main(argv=None):
    from tolerance.study.study_file import load_study

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--study", default=str(STUDY), help="study file (default: the paper study)")
    p.add_argument("--rotors", type=int, default=300, help="rotors to compare (default 300)")
    p.add_argument("--tolerance-mm", type=float, default=1e-9, help="allowed max |difference| (mm)")
    args = p.parse_args(argv)
    study = load_study(args.study)
    res = compare_with_engines(study, args.rotors)
    print(f"reference vs engines, {args.rotors} rotors, modes {[m.name for m in study.modes]}:")
    bad = False
    for engine, (diff, flags) in res.items():
        good = diff <= args.tolerance_mm and flags
        bad |= not good
        print(f"  {engine:22s} max |Δ difference| = {diff:.3e} mm   limit flags equal: {flags}   "
              f"{'OK' if good else 'FAIL'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
