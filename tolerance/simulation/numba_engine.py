"""Compiled (numba) docking kernel: the first-order model of :func:`simulate_dockings`.

:func:`simulate_dockings_numba` computes what
:func:`tolerance.simulation.simulate_dockings` computes for
``options.pose_error == "first_order"`` and both gap kinds, for any list of modes
(``none``, ``I``, ``II-K``), rotor by rotor inside one compiled loop with scalar
and small fixed-size arithmetic. ``pose=True`` also returns the NumPy engine's fourth
element, the pose components ``[E[2,3], E[2,1], −E[2,0]]`` (row 2 of E is formed for the
gaps in both gap branches; it is written out only when asked for).

Agreement with the NumPy engine
-------------------------------
The gaps are small differences of poses whose coordinates are ~1.5 m, so one
rounding of a coordinate is 2.3e-13 mm, and the NumPy engine's own rounding error
is a few of those. To agree far inside 1e-12 mm the kernel follows NumPy's order of
operations: matrix products as the fused multiply-add chain that NumPy's BLAS uses
for small matrices (probed once at run time: :func:`~tolerance.simulation.fma_probe.matmul_uses_fma`; plain
products and sums otherwise), NumPy's pairwise summation for the gap mean and
standard deviation, the same association in every elementwise formula. What still
differs (LAPACK's LU for method I, libm vs NumPy's SIMD ``arcsin``) moves the gaps
by ≲1e-13 mm, most rotors agree bit for bit.

Requirements (otherwise :class:`NotImplementedError`, so a caller can fall back to
the NumPy engine): the rig's closed-form inverse kinematics applies
(``rig._closed_form_ok``; this implies a 6-joint chain, so ``J_q`` is 6×6) and
``pose_error == "first_order"``.

No per-rotor heap allocation: the only work array, the gaps of the measuring points, is
allocated once per call by :func:`simulate_dockings_numba` (one per work chunk) and
passed in. Each rotor is independent, so the ``parallel=True`` variant gives
bit-identical results to the serial loop whatever the number of threads.

Speed
-----
* The kernel that runs is the lane kernel (:mod:`.numba_lanes`): four rotors at once in SIMD
  lanes, every output byte-identical to this module's scalar kernel (:func:`scalar_range`, the
  reference it is tested against; :func:`run_reference` runs it). The notes below are the
  scalar kernel's; the lane kernel shares its helpers and its structure.
* Transforms and 6-vectors are tuples (:mod:`.numba_kernels`), not 4×4 or 6-element
  scratch arrays: numba keeps them in registers or on its own stack, where stores to
  scratch arrays it could not prove free of aliasing forced a reload after every store.
  The chain is unrolled over its 6 links.
* Every helper is inlined by LLVM (``forceinline=True``, LLVM's ``alwaysinline``: cheap
  to compile, unlike numba-IR inlining), so the tuples never go through memory between
  calls and the array arguments cost no reference-counting calls; the per-rotor rows
  (``tT[r]``, ``dq[r]``, the error rows) are indexed in place rather than taken as views.
* No helper takes a literal integer (a link or row index): numba would compile a
  separate specialization for each value. Helpers take row tuples instead
  (:func:`link_table`, :func:`rows`).
* :func:`_rotor` is one loop over the commands a rotor needs (``q0``, method I, each
  method II iteration), so the compiled kernel holds one copy of IK, chain, error sum
  and execution, not one per mode kind: half the machine code, faster to compile.
* Both kernels run their rotors through :func:`_run_chunk`, one compiled function that
  takes unmanaged views of the array arguments (:func:`borrow`): no atomic reference
  counting, and inside it no reference-counting call at all (the rotor loop inlined
  straight into the ``prange`` body kept about 200 per rotor). The parallel kernel reuses
  the serial kernel's compiled chunk loop.
* Cosines and sines of the constant link angles (α, β, and θ of a prismatic link)
  are computed once per call (:func:`link_constants`); only the joint angles of
  revolute links are evaluated per rotor.
* For the axial gap only the third row of the end-face error transform is formed.

None of this changes a single bit of the results.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .numba_kernels import (
    IDENT,
    ZERO6,
    actual_errors,
    ad_inv,
    axial_gap,
    borrow,
    distance_gap,
    end_frame_error,
    exp_se3,
    ik,
    inverse,
    link_table,
    load,
    mul,
    mul_row,
    np_sum,
    pose_with_error,
    rows,
    solve,
    tails,
    vee,
)
from .numba_lanes import run_range

__all__ = ["scalar_range", "run_reference", "run_serial", "run_parallel"]


# --------------------------------------------------------------------------- rotor loop


@njit(cache=True, fastmath=False, forceinline=True)
def _execute(q, U, T, Ti, dq, e_static, ks, mcols, limits, pts, gap_kind,
             g, out_max, out_std, out_ok, want_pose, out_pose, mi, r, fm):
    """Executed pose of command ``q`` (tails ``U``, pose ``T``) with the true static
    errors ``e_static[ks]`` and the rotor's motion errors ``dq[r]`` along the joint columns ``mcols[0]``;
    gap indexes into ``out_*[mi, r]``, and with ``want_pose`` the pose components
    ``[E[2,3], E[2,1], −E[2,0]]`` into ``out_pose[mi, r]``."""
    # M = T + T·Δ(ε) (Eq. 11)
    DQ = (dq[r, 0], dq[r, 1], dq[r, 2], dq[r, 3], dq[r, 4], dq[r, 5])
    M = pose_with_error(T, end_frame_error(U, actual_errors(rows(e_static, ks), DQ, rows(mcols, 0))), fm)
    # E = tT⁻¹ · (T + ΔT)
    npts = pts.shape[0]
    # row 2 of E, which both gap kinds (and the pose) need
    E2 = mul_row(Ti[8], Ti[9], Ti[10], Ti[11], M, fm)
    e20, e21, e23 = E2[0], E2[1], E2[3]
    if gap_kind == 0:  # axial: |[0 0 1 0]·E·p_j|, needs row 2 of E only
        for j in range(npts):
            g[j] = axial_gap(e20, e21, e23, pts[j, 0], pts[j, 1])
    else:  # distance: ‖E·p_j − p_j‖
        E0 = mul_row(Ti[0], Ti[1], Ti[2], Ti[3], M, fm)
        E1 = mul_row(Ti[4], Ti[5], Ti[6], Ti[7], M, fm)
        for j in range(npts):
            g[j] = distance_gap(E0, E1, E2, pts[j, 0], pts[j, 1], pts[j, 2])
    if want_pose:
        out_pose[mi, r, 0] = e23
        out_pose[mi, r, 1] = e21
        out_pose[mi, r, 2] = -e20
    mx = g[0]
    for j in range(1, npts):
        if g[j] > mx:
            mx = g[j]
    mean = np_sum(g, npts) / npts
    for j in range(npts):
        v = g[j] - mean
        g[j] = v * v
    out_max[mi, r] = mx
    out_std[mi, r] = math.sqrt(np_sum(g, npts) / (npts - 1))
    ok = True
    for i in range(6):
        if not (q[i] >= limits[i, 0] and q[i] <= limits[i, 1]):
            ok = False
    out_ok[mi, r] = ok


@njit(cache=True, fastmath=False, forceinline=True)
def _rotor(r, tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits, pts,
           gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, has_I, fm,
           Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose):
    """All modes of rotor ``r`` (work arrays: Ab, x, g).

    One loop over the commands a rotor needs: stage 0 the uncompensated command ``q0``,
    stage 1 method I's, stage ``1 + k`` iteration ``k`` of the method II chain (Eqs. 14-15,
    one chain serving every II-K). Each stage forms its chain (tails, pose) and executes
    every mode that docks with its command; one copy of each step in the compiled code.
    """
    kk = r % e_known.shape[0]  # (·, n, 6): one row per rotor, or one for all
    ks = r % e_static.shape[0]
    tTr = load(tT, r)
    Ti = inverse(tTr)
    n_modes = mode_kind.shape[0]
    ml = -lam
    # the stage-0 chain (set at stage 0), the II chain's input pose, pose and ε_s
    U0, eps0, q0 = (IDENT, IDENT, IDENT, IDENT, IDENT, IDENT), ZERO6, ZERO6
    Tin, Tc, eps = tTr, IDENT, ZERO6
    for st in range(2 + k_max):
        if st == 1:
            if not has_I:
                continue
            # Eq. 13: J_q(q0) (columns Ad⁻¹(U_i)·D_i[:, slot]) augmented with ε_s(q0)
            MC = rows(mcols, 0)
            j0, j1, j2 = ad_inv(U0[0], MC[0]), ad_inv(U0[1], MC[1]), ad_inv(U0[2], MC[2])
            j3, j4, j5 = ad_inv(U0[3], MC[3]), ad_inv(U0[4], MC[4]), ad_inv(U0[5], MC[5])
            Ab[0, 0], Ab[1, 0], Ab[2, 0], Ab[3, 0], Ab[4, 0], Ab[5, 0] = j0
            Ab[0, 1], Ab[1, 1], Ab[2, 1], Ab[3, 1], Ab[4, 1], Ab[5, 1] = j1
            Ab[0, 2], Ab[1, 2], Ab[2, 2], Ab[3, 2], Ab[4, 2], Ab[5, 2] = j2
            Ab[0, 3], Ab[1, 3], Ab[2, 3], Ab[3, 3], Ab[4, 3], Ab[5, 3] = j3
            Ab[0, 4], Ab[1, 4], Ab[2, 4], Ab[3, 4], Ab[4, 4], Ab[5, 4] = j4
            Ab[0, 5], Ab[1, 5], Ab[2, 5], Ab[3, 5], Ab[4, 5], Ab[5, 5] = j5
            Ab[0, 6], Ab[1, 6], Ab[2, 6], Ab[3, 6], Ab[4, 6], Ab[5, 6] = eps0
            solve(Ab, x)
            q = (q0[0] - kappa * x[0], q0[1] - kappa * x[1], q0[2] - kappa * x[2],
                 q0[3] - kappa * x[3], q0[4] - kappa * x[4], q0[5] - kappa * x[5])
        else:
            if st >= 2:
                # r = vee(tT⁻¹ · T · H(ε)), predicted residual w.r.t. the target
                rv = vee(mul(mul(Ti, Tc, fm), exp_se3(eps[0], eps[1], eps[2], eps[3], eps[4], eps[5], fm), fm))
                # T_in ← T_in · H(−λ·r)
                Tin = mul(Tin, exp_se3(ml * rv[0], ml * rv[1], ml * rv[2], ml * rv[3], ml * rv[4], ml * rv[5],
                                       fm), fm)
            q = ik(Tin, ikc, Rh, fm)
        U, T = tails(q, link_table(nominal, slots, lc), fm)
        if st != 1:
            Tc = T
            if (st == 0 and need_eps0) or (st >= 2 and st - 1 < k_max):
                eps = end_frame_error(U, rows(e_known, kk))  # ε_s at this command (Eq. 12 at q0)
            if st == 0:
                U0, eps0, q0 = U, eps, q
        for mi in range(n_modes):
            kind = mode_kind[mi]
            if (kind == 0 and st == 0) or (kind == 1 and st == 1) or (kind == 2 and mode_iter[mi] == st - 1):
                _execute(q, U, T, Ti, dq, e_static, ks, mcols, limits, pts, gap_kind,
                         g, out_max, out_std, out_ok, want_pose, out_pose, mi, r, fm)


@njit(cache=True, fastmath=False, forceinline=True)
def scalar_range(lo, hi, c, tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits,
               pts, gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, fm,
               Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose):
    """Rotors ``lo .. hi-1`` one at a time with work set ``c`` (one set per concurrently running
    loop): the scalar kernel, the reference of the lane kernel :func:`.numba_lanes.run_range`."""
    Abc, xc, gc = Ab[c], x[c], g[c]
    has_I = False
    for mi in range(mode_kind.shape[0]):
        if mode_kind[mi] == 1:
            has_I = True
    for r in range(lo, hi):
        _rotor(r, tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits, pts,
               gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, has_I, fm,
               Abc, xc, gc, out_max, out_std, out_ok, want_pose, out_pose)


@njit(cache=True, fastmath=False)
def _run_chunk(lo, hi, c, tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits,
               pts, gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, fm,
               Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose):
    """The lane kernel :func:`.numba_lanes.run_range` on unmanaged views of the arrays, compiled
    once as a function of its own that both kernels call: its inlined body has no
    reference-counting call left (inlined into the ``prange`` body, it kept ~200 of them per
    rotor)."""
    run_range(lo, hi, c, borrow(tT), borrow(dq), borrow(nominal), borrow(slots),
               borrow(lc), borrow(mcols), borrow(e_known), borrow(e_static), borrow(ikc),
               borrow(Rh), borrow(limits), borrow(pts), gap_kind, borrow(mode_kind),
               borrow(mode_iter), kappa, lam, k_max, need_eps0, fm,
               borrow(Ab), borrow(x), borrow(g), borrow(out_max), borrow(out_std),
               borrow(out_ok), want_pose, borrow(out_pose))


@njit(cache=True, fastmath=False, nogil=True)
def run_serial(tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits, pts,
                gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, fm,
                Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose, chunk):
    """Every rotor in order, with work set 0 (``chunk`` is not used: one loop)."""
    zero = np.int64(0)  # as the parallel kernel's (lo, hi, c): not a literal, one compile of _run_chunk
    _run_chunk(zero, tT.shape[0], zero, tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh,
               limits, pts, gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, fm,
               Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose)


@njit(cache=True, fastmath=False, parallel=True, nogil=True)
def run_parallel(tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits, pts,
                  gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, fm,
                  Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose, chunk):
    """Chunks of ``chunk`` rotors spread over numba's threads, chunk ``c`` with work set
    ``c``."""
    N = tT.shape[0]
    for c in prange(Ab.shape[0]):
        lo = np.int64(c) * chunk
        _run_chunk(lo, min(N, lo + chunk), np.int64(c), tT, dq, nominal, slots, lc, mcols, e_known,
                   e_static, ikc, Rh, limits, pts, gap_kind, mode_kind, mode_iter, kappa, lam,
                   k_max, need_eps0, fm, Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose)



@njit(cache=True, fastmath=False, nogil=True)
def run_reference(tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits, pts,
                  gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, fm,
                  Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose, chunk):
    """:func:`run_serial` on the scalar kernel (:func:`scalar_range`): the reference against
    which the lane kernel's outputs are compared as bytes (tests, benchmarks)."""
    zero = np.int64(0)
    scalar_range(zero, tT.shape[0], zero, borrow(tT), borrow(dq), borrow(nominal), borrow(slots),
                 borrow(lc), borrow(mcols), borrow(e_known), borrow(e_static), borrow(ikc),
                 borrow(Rh), borrow(limits), borrow(pts), gap_kind, borrow(mode_kind),
                 borrow(mode_iter), kappa, lam, k_max, need_eps0, fm,
                 borrow(Ab), borrow(x), borrow(g), borrow(out_max), borrow(out_std),
                 borrow(out_ok), want_pose, borrow(out_pose))
