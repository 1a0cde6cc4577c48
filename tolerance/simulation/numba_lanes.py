"""The docking kernel on SIMD lanes: four rotors at once, every bit the scalar kernel's
(methods §6.5, "Four rotors in SIMD lanes").

:func:`run_range` takes the arguments of the scalar kernel :func:`.numba_engine.scalar_range` and
writes the same outputs, byte for byte. It runs the rotors ``lo .. hi-1`` four at a time: each value of
the scalar kernel becomes a :data:`~.lanes.lanes` vector holding it for four rotors, and each
operation one vector instruction that performs, in every lane, the scalar operation in the
scalar order (:mod:`.lanes`). The helpers of :mod:`.numba_kernels` that have no
data-dependent branch run on lanes unchanged (numba compiles them once per type); values
the same for every rotor (the link constants, the measuring points, ``R_home``) stay
scalars and are broadcast where they meet lanes. What differs from the scalar kernel:

* **Branches that depend on a rotor's values are selects** (:func:`~.lanes.where_gt` …): the
  IK clamp of ``sin α``, the small-angle branch of ``H(e)`` (both paths are computed, each
  lane takes its own; the discarded path may divide by zero, unchecked), the running maximum
  of the gaps. A branch on a per-link constant (a revolute or prismatic link) stays a branch:
  the chain (:func:`~.numba_kernels.tails`) is the scalar kernel's own.
* **Method I's Gaussian elimination** (:func:`_solve_lanes`): each lane's pivot choice, row
  swaps and zero-multiplier skips are selects; a zero pivot in any lane raises, as the
  scalar solver's division does.
* **Per lane, in scalar code:** the libm calls (``cos``, ``sin``, ``asin``, ``atan2``), the
  joint-limit test and the writes of the outputs.
* **The last group** of a range with fewer than four rotors is padded with copies of its
  last rotor; the padded lanes are computed and never written.

Work arrays: ``x`` holds ``4·48`` values (method I's system and solution on lanes) and ``g``
``4·n`` (lane-major per point); the scalar kernel uses the first ``6`` and ``n`` of the same
arrays (and ``Ab``, which the lane kernel leaves alone).

Numba's cache of the kernel is dropped when this file or any other of its sources changes
(:mod:`.kernel_cache`).
"""

from __future__ import annotations

import math

from numba import njit

from .lanes import (
    WIDTH,
    any_zero,
    lane,
    load_row,
    splat,
    vload,
    vstore,
    where_eq,
    where_gt,
    where_lt,
    where_ne,
)
from .numba_kernels import (
    actual_errors,
    ad_inv,
    axial_gap,
    distance_gap,
    end_frame_error,
    exp_terms,
    ik_from,
    ik_sin_alpha,
    inverse,
    link_table,
    mul,
    mul_row,
    pose_with_error,
    rows,
    tails,
    vee,
)

__all__ = ["run_range"]

_J = dict(cache=True, fastmath=False, forceinline=True)


# --------------------------------------------------------------------------- loads


@njit(**_J)
def _load(A, rr):
    """Rows 0..2 of the 4×4 matrices ``A[rr[l]]`` as a transform of lanes."""
    return (load_row(A, rr, 0), load_row(A, rr, 1), load_row(A, rr, 2), load_row(A, rr, 3),
            load_row(A, rr, 4), load_row(A, rr, 5), load_row(A, rr, 6), load_row(A, rr, 7),
            load_row(A, rr, 8), load_row(A, rr, 9), load_row(A, rr, 10), load_row(A, rr, 11))


@njit(**_J)
def _row6(A, rr, o):
    return (load_row(A, rr, o), load_row(A, rr, o + 1), load_row(A, rr, o + 2),
            load_row(A, rr, o + 3), load_row(A, rr, o + 4), load_row(A, rr, o + 5))


@njit(**_J)
def _rows(A, rr):
    """``A[rr[l]]`` (A: (·, 6, 6)) as 6 rows of 6 lanes."""
    return (_row6(A, rr, 0), _row6(A, rr, 6), _row6(A, rr, 12), _row6(A, rr, 18), _row6(A, rr, 24),
            _row6(A, rr, 30))


@njit(**_J)
def _mod4(rr, k):
    return (rr[0] % k, rr[1] % k, rr[2] % k, rr[3] % k)


# --------------------------------------------------------------------------- helpers with branches


@njit(**_J)
def _ik(T, ikc, Rh, fm):
    """:func:`~.numba_kernels.ik` on lanes, its clamp of ``s`` to [−1, 1] as selects (NaN stays NaN)."""
    s = ik_sin_alpha(T, Rh, fm)
    return ik_from(T, where_gt(s, 1.0, 1.0, where_lt(s, -1.0, -1.0, s)), ikc, Rh, fm)


@njit(**_J)
def _exp_se3(e0, e1, e2, w0, w1, w2, fm):
    """:func:`~.numba_kernels.exp_se3` on lanes: both of its branches, each lane taking its own."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    th = math.sqrt(th2)
    s1 = where_lt(th2, 1e-16, 1.0 - th2 / 6.0, math.sin(th) / th)
    s2 = where_lt(th2, 1e-16, 0.5 - th2 / 24.0, (1.0 - math.cos(th)) / (th * th))
    return exp_terms(e0, e1, e2, w0, w1, w2, s1, s2, fm)


@njit(**_J)
def _sum(g, n):
    """:func:`~.numba_kernels.np_sum` of the lanes ``g[0..n-1]`` (NumPy's pairwise order)."""
    if n < 8:
        s = splat(0.0)
        for j in range(n):
            s = s + vload(g, j)
        return s
    r0, r1, r2, r3 = vload(g, 0), vload(g, 1), vload(g, 2), vload(g, 3)
    r4, r5, r6, r7 = vload(g, 4), vload(g, 5), vload(g, 6), vload(g, 7)
    i = 8
    while i < n - (n % 8):
        r0 = r0 + vload(g, i)
        r1 = r1 + vload(g, i + 1)
        r2 = r2 + vload(g, i + 2)
        r3 = r3 + vload(g, i + 3)
        r4 = r4 + vload(g, i + 4)
        r5 = r5 + vload(g, i + 5)
        r6 = r6 + vload(g, i + 6)
        r7 = r7 + vload(g, i + 7)
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s = s + vload(g, i)
        i += 1
    return s


# --------------------------------------------------------------------------- one group of rotors


@njit(**_J)
def _execute(q, U, T, Ti, DQ, ES, MC, limits, pts, gap_kind, g, out_max, out_std, out_ok,
             want_pose, out_pose, mi, r, nl, fm):
    """:func:`.numba_engine._execute` for the lanes' rotors ``r .. r+nl-1``."""
    npts = pts.shape[0]
    if npts < 2:  # the scalar kernel's σ (n − 1) or mean (n) divides by zero
        raise ZeroDivisionError("division by zero")
    M = pose_with_error(T, end_frame_error(U, actual_errors(ES, DQ, MC)), fm)
    E2 = mul_row(Ti[8], Ti[9], Ti[10], Ti[11], M, fm)
    e20, e21, e23 = E2[0], E2[1], E2[3]
    if gap_kind == 0:
        for j in range(npts):
            vstore(g, j, axial_gap(e20, e21, e23, pts[j, 0], pts[j, 1]))
    else:
        E0 = mul_row(Ti[0], Ti[1], Ti[2], Ti[3], M, fm)
        E1 = mul_row(Ti[4], Ti[5], Ti[6], Ti[7], M, fm)
        for j in range(npts):
            vstore(g, j, distance_gap(E0, E1, E2, pts[j, 0], pts[j, 1], pts[j, 2]))
    if want_pose:
        me20 = -e20
        for k in range(nl):
            out_pose[mi, r + k, 0] = lane(e23, k)
            out_pose[mi, r + k, 1] = lane(e21, k)
            out_pose[mi, r + k, 2] = lane(me20, k)
    mx = vload(g, 0)
    for j in range(1, npts):
        gj = vload(g, j)
        mx = where_gt(gj, mx, gj, mx)  # the scalar `if g[j] > mx: mx = g[j]`
    mean = _sum(g, npts) / float(npts)
    for j in range(npts):
        v = vload(g, j) - mean
        vstore(g, j, v * v)
    sd = math.sqrt(_sum(g, npts) / float(npts - 1))
    for k in range(nl):
        out_max[mi, r + k] = lane(mx, k)
        out_std[mi, r + k] = lane(sd, k)
        ok = True
        for i in range(6):
            qi = lane(q[i], k)
            if not (qi >= limits[i, 0] and qi <= limits[i, 1]):
                ok = False
        out_ok[mi, r + k] = ok


@njit(**_J)
def _col6(W, c, v):
    """Column ``c`` of the lane system in ``W`` (rows of 7 lane vectors) set to the 6-vector ``v``."""
    vstore(W, c, splat(v[0]))
    vstore(W, 7 + c, splat(v[1]))
    vstore(W, 14 + c, splat(v[2]))
    vstore(W, 21 + c, splat(v[3]))
    vstore(W, 28 + c, splat(v[4]))
    vstore(W, 35 + c, splat(v[5]))


@njit(**_J)
def _solve_lanes(J, eps0, W):
    """Method I's system ``[J | ε_s]`` (Eq. 13) solved in every lane as :func:`~.numba_kernels.solve`
    solves it: Gaussian elimination with partial pivoting, each lane choosing its own pivot rows
    (the first largest ``|a|``, strictly greater), its swaps and its zero-multiplier skips as
    selects, every arithmetic step in the scalar order. ``W`` holds the system as 6 rows of 7 lane
    vectors (``vload(W, 7r + k)``) and the solution after them (``vload(W, 42 + k)``). A zero pivot
    in some lane raises ZeroDivisionError, as the scalar solver's division by it does."""
    _col6(W, 0, J[0])
    _col6(W, 1, J[1])
    _col6(W, 2, J[2])
    _col6(W, 3, J[3])
    _col6(W, 4, J[4])
    _col6(W, 5, J[5])
    _col6(W, 6, eps0)
    m = 6
    for c in range(m):
        p = splat(float(c))
        big = abs(vload(W, 7 * c + c))
        for r in range(c + 1, m):
            v = abs(vload(W, 7 * r + c))
            p = where_gt(v, big, splat(float(r)), p)
            big = where_gt(v, big, v, big)
        for r in range(c + 1, m):  # the lanes whose pivot row is r swap rows c and r
            for k in range(c, m + 1):
                a, b = vload(W, 7 * c + k), vload(W, 7 * r + k)
                vstore(W, 7 * c + k, where_eq(p, float(r), b, a))
                vstore(W, 7 * r + k, where_eq(p, float(r), a, b))
        piv = vload(W, 7 * c + c)
        if any_zero(piv):  # the scalar solver divides by it (below, or in the back substitution)
            raise ZeroDivisionError("division by zero")
        for r in range(c + 1, m):
            f = vload(W, 7 * r + c) / piv
            for k in range(c + 1, m + 1):
                a = vload(W, 7 * r + k)
                vstore(W, 7 * r + k, where_ne(f, 0.0, a - f * vload(W, 7 * c + k), a))
    for c in range(m - 1, -1, -1):
        s = vload(W, 7 * c + m)
        for k in range(c + 1, m):
            s = s - vload(W, 7 * c + k) * vload(W, 42 + k)
        vstore(W, 42 + c, s / vload(W, 7 * c + c))
    return (vload(W, 42), vload(W, 43), vload(W, 44), vload(W, 45), vload(W, 46), vload(W, 47))


@njit(**_J)
def _group(r, nl, tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits, pts,
           gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, has_I, fm,
           Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose):
    """:func:`.numba_engine._rotor` for the rotors ``r .. r+nl-1`` (``nl`` ≤ 4; the rest of the
    lanes copy rotor ``r+nl-1``)."""
    last = r + nl - 1
    rr = (r, min(r + 1, last), min(r + 2, last), min(r + 3, last))
    Ek = _rows(e_known, _mod4(rr, e_known.shape[0]))
    ES = _rows(e_static, _mod4(rr, e_static.shape[0]))
    DQ = _row6(dq, rr, 0)
    MC = rows(mcols, 0)
    tTr = _load(tT, rr)
    Ti = inverse(tTr)
    links = link_table(nominal, slots, lc)
    n_modes = mode_kind.shape[0]
    ml = -lam
    # stage 0, the uncompensated command q0, and ε_s at q0 (Eq. 12), which only compensation uses
    q0 = _ik(tTr, ikc, Rh, fm)
    U0, T0 = tails(q0, links, fm)
    if need_eps0:
        eps0 = end_frame_error(U0, Ek)
    else:
        zero = splat(0.0)
        eps0 = (zero, zero, zero, zero, zero, zero)
    # as the scalar kernel, one loop over the commands (stage 1 method I's, stage 1 + k method II's
    # iteration k) with one copy of the execution
    Tin, Tc, eps = tTr, T0, eps0
    for st in range(2 + k_max):
        if st == 0:
            q, U, T = q0, U0, T0
        else:
            if st == 1:
                if not has_I:
                    continue
                # Eq. 13: J_q(q0) augmented with ε_s(q0)
                J = (ad_inv(U0[0], MC[0]), ad_inv(U0[1], MC[1]), ad_inv(U0[2], MC[2]),
                     ad_inv(U0[3], MC[3]), ad_inv(U0[4], MC[4]), ad_inv(U0[5], MC[5]))
                xs = _solve_lanes(J, eps0, x)
                q = (q0[0] - kappa * xs[0], q0[1] - kappa * xs[1], q0[2] - kappa * xs[2],
                     q0[3] - kappa * xs[3], q0[4] - kappa * xs[4], q0[5] - kappa * xs[5])
            else:  # Eqs. 14-15: T_in ← T_in · H(−λ·vee(tT⁻¹ · T · H(ε))), one chain for every II-K
                rv = vee(mul(mul(Ti, Tc, fm), _exp_se3(eps[0], eps[1], eps[2], eps[3], eps[4], eps[5], fm), fm))
                Tin = mul(Tin, _exp_se3(ml * rv[0], ml * rv[1], ml * rv[2], ml * rv[3], ml * rv[4], ml * rv[5],
                                        fm), fm)
                q = _ik(Tin, ikc, Rh, fm)
            U, T = tails(q, links, fm)
            if st >= 2:
                Tc = T
                if st - 1 < k_max:
                    eps = end_frame_error(U, Ek)
        for mi in range(n_modes):
            kind = mode_kind[mi]
            if (kind == 0 and st == 0) or (kind == 1 and st == 1) or (kind == 2 and mode_iter[mi] == st - 1):
                _execute(q, U, T, Ti, DQ, ES, MC, limits, pts, gap_kind, g, out_max, out_std, out_ok,
                         want_pose, out_pose, mi, r, nl, fm)


@njit(**_J)
def run_range(lo, hi, c, tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh, limits,
              pts, gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, fm,
              Ab, x, g, out_max, out_std, out_ok, want_pose, out_pose):
    """Rotors ``lo .. hi-1`` with work set ``c``, four at a time (as :func:`.numba_engine.scalar_range`)."""
    if x.shape[1] < WIDTH * 48 or g.shape[1] < WIDTH * pts.shape[0]:
        raise ValueError("lane kernel: the work arrays x and g need room for four rotors")
    Abc, xc, gc = Ab[c], x[c], g[c]
    has_I = False
    for mi in range(mode_kind.shape[0]):
        if mode_kind[mi] == 1:
            has_I = True
    for r in range(lo, hi, WIDTH):
        _group(r, min(WIDTH, hi - r), tT, dq, nominal, slots, lc, mcols, e_known, e_static, ikc, Rh,
               limits, pts, gap_kind, mode_kind, mode_iter, kappa, lam, k_max, need_eps0, has_I, fm,
               Abc, xc, gc, out_max, out_std, out_ok, want_pose, out_pose)
