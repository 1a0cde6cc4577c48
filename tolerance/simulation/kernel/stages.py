"""The docking kernel's stages, four rotors at a time on SIMD lanes (methods §6.5, "Four rotors in
SIMD lanes"): the uncompensated command, method I, the method II iterations, and the execution
of a command (gaps, their max and σ, the joint-limit test).

:func:`run_range` docks the rotors ``lo .. hi-1`` of its arguments (:mod:`.args`) in groups of
four: each value becomes a :data:`~.lanes.lanes` vector holding it for four rotors, each
operation one vector instruction that performs, in every lane, the scalar operation in the
scalar order (:mod:`.lanes`), so that each lane holds the bits of a one-rotor computation (the
scalar oracle of the tests). The helpers of :mod:`.primitives` serve lanes unchanged; values
every rotor shares stay scalars, broadcast where they meet lanes. Where lanes could differ:

* a branch on a rotor's values is a select (:func:`~.lanes.where_gt` …): the IK clamp of
  ``sin α``, the small-angle branch of ``H(e)`` (both paths computed, each lane taking its own;
  the discarded path may divide by zero, unchecked), the running maximum of the gaps; a branch
  on a per-link constant (revolute or prismatic) stays a branch;
* method I's Gaussian elimination (:func:`_solve`) chooses each lane's pivot rows, swaps and
  zero-multiplier skips by selects;
* the libm calls, the joint-limit test and the writes of the outputs run per lane in scalar code;
* the last group of a range of fewer than four rotors is padded with copies of its last rotor,
  whose lanes are computed and never written.

The kernel raises nothing: it returns a status (:data:`.args.OK`, or the error that
:func:`.args.raise_for_status` raises), so that both loaders (:mod:`.jit`, :mod:`.aot`) report the
same errors.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

from .args import DIVISION_BY_ZERO, MODE_I, MODE_II, MODE_NONE, OK, SYSTEM, WORK_TOO_SMALL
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
from .primitives import (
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

__all__ = ["run_range", "per_rotor", "Group"]

_J = dict(cache=False, fastmath=False, forceinline=True)


class Group(NamedTuple):
    """What the stages of one group of four rotors share, loaded once per group."""

    r: int  #: the first rotor
    nl: int  #: rotors in the group (the other lanes copy the last)
    rr: tuple  #: the rows of the four lanes
    Ti: tuple  #: tT⁻¹
    DQ: tuple  #: joint motion errors (6 lanes)
    ES: tuple  #: true static link errors (6 rows of 6 lanes)
    MC: tuple  #: the joints' motion columns (6 rows of 6)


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
def per_rotor(rr, A):
    """The rows of the lanes in ``A``, whose leading axis has a row per rotor or one for all."""
    k = A.shape[0]
    return (rr[0] % k, rr[1] % k, rr[2] % k, rr[3] % k)


# --------------------------------------------------------------------------- helpers with branches


@njit(**_J)
def _ik(T, S):
    """The closed-form IK of ``T`` (methods §2.3), its clamp of ``sin α`` to [−1, 1] as selects
    (NaN stays NaN)."""
    s = ik_sin_alpha(T, S.Rh, S.fm)
    return ik_from(T, where_gt(s, 1.0, 1.0, where_lt(s, -1.0, -1.0, s)), S.ikc, S.Rh, S.fm)


@njit(**_J)
def _exp_se3(e0, e1, e2, w0, w1, w2, fm):
    """``H(e)`` (Rodrigues, as :func:`tolerance.model.kinematics.exp_se3`): both of its branches,
    each lane taking its own."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    th = math.sqrt(th2)
    s1 = where_lt(th2, 1e-16, 1.0 - th2 / 6.0, math.sin(th) / th)
    s2 = where_lt(th2, 1e-16, 0.5 - th2 / 24.0, (1.0 - math.cos(th)) / (th * th))
    return exp_terms(e0, e1, e2, w0, w1, w2, s1, s2, fm)


@njit(**_J)
def _sum(g, n):
    """``Σ`` of the lanes ``g[0..n-1]`` in the order of NumPy's pairwise summation (n ≤ 128 exactly)."""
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


# --------------------------------------------------------------------------- execution of a command


@njit(**_J)
def _gaps(M, G, R, S, W):
    """The gaps of the measuring points into ``W.g`` for the executed pose ``M``; returns
    ``(E[2,0], E[2,1], E[2,3])`` of ``E = tT⁻¹·M`` (row 2, which both gap kinds need)."""
    fm, Ti, pts, g = S.fm, G.Ti, S.pts, W.g
    E2 = mul_row(Ti[8], Ti[9], Ti[10], Ti[11], M, fm)
    e20, e21, e23 = E2[0], E2[1], E2[3]
    if S.gap_kind == 0:  # axial: |[0 0 1 0]·E·p_j|
        for j in range(pts.shape[0]):
            vstore(g, j, axial_gap(e20, e21, e23, pts[j, 0], pts[j, 1]))
    else:  # distance: ‖E·p_j − p_j‖
        E0 = mul_row(Ti[0], Ti[1], Ti[2], Ti[3], M, fm)
        E1 = mul_row(Ti[4], Ti[5], Ti[6], Ti[7], M, fm)
        for j in range(pts.shape[0]):
            vstore(g, j, distance_gap(E0, E1, E2, pts[j, 0], pts[j, 1], pts[j, 2]))
    return e20, e21, e23


@njit(**_J)
def _execute(q, U, T, G, R, S, W, out, mi):
    """The command ``q`` (tails ``U``, pose ``T``) executed with the rotors' static and motion errors:
    its gaps' max and σ, its joint-limit test and, with ``want_pose``, ``[E[2,3], E[2,1], −E[2,0]]``
    into the outputs of mode ``mi``."""
    M = pose_with_error(T, end_frame_error(U, actual_errors(G.ES, G.DQ, G.MC)), S.fm)  # Eq. 11
    e20, e21, e23 = _gaps(M, G, R, S, W)
    r, nl, g, npts = G.r, G.nl, W.g, S.pts.shape[0]
    if out.want_pose:
        me20 = -e20
        for k in range(nl):
            out.out_pose[mi, r + k, 0] = lane(e23, k)
            out.out_pose[mi, r + k, 1] = lane(e21, k)
            out.out_pose[mi, r + k, 2] = lane(me20, k)
    mx = vload(g, 0)
    for j in range(1, npts):
        gj = vload(g, j)
        mx = where_gt(gj, mx, gj, mx)  # `if g[j] > mx: mx = g[j]`
    mean = _sum(g, npts) / float(npts)
    for j in range(npts):
        v = vload(g, j) - mean
        vstore(g, j, v * v)
    sd = math.sqrt(_sum(g, npts) / float(npts - 1))
    for k in range(nl):
        out.out_max[mi, r + k] = lane(mx, k)
        out.out_std[mi, r + k] = lane(sd, k)
        ok = True
        for i in range(6):
            qi = lane(q[i], k)
            if not (qi >= S.limits[i, 0] and qi <= S.limits[i, 1]):
                ok = False
        out.out_ok[mi, r + k] = ok


# --------------------------------------------------------------------------- compensation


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
def _solve(J, eps0, W):
    """The system ``[J | ε_s]`` (Eq. 13) solved in every lane by Gaussian elimination with partial
    pivoting: each lane chooses its own pivot rows (the first largest ``|a|``, strictly greater),
    its swaps and its zero-multiplier skips as selects, every arithmetic step in the scalar order.
    ``W`` holds the system as 6 rows of 7 lane vectors (``vload(W, 7r + k)``) and the solution
    after them (``vload(W, 42 + k)``). Returns ``(solution, ok)``; not ok: a zero pivot in a lane."""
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
        if any_zero(piv):  # a one-rotor solver divides by it (below, or in the back substitution)
            return (piv, piv, piv, piv, piv, piv), False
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
    return (vload(W, 42), vload(W, 43), vload(W, 44), vload(W, 45), vload(W, 46), vload(W, 47)), True


@njit(**_J)
def _method_I(q0, U0, eps0, G, S, W):
    """Method I's command ``q0 − κ·J_q(q0)⁻¹·ε_s(q0)`` (Eq. 13; ``J_q``'s columns ``Ad⁻¹(U_i)·m_i``)
    and whether its system was solved."""
    MC = G.MC
    J = (ad_inv(U0[0], MC[0]), ad_inv(U0[1], MC[1]), ad_inv(U0[2], MC[2]),
         ad_inv(U0[3], MC[3]), ad_inv(U0[4], MC[4]), ad_inv(U0[5], MC[5]))
    xs, ok = _solve(J, eps0, W.x)
    kappa = S.kappa
    return (q0[0] - kappa * xs[0], q0[1] - kappa * xs[1], q0[2] - kappa * xs[2],
            q0[3] - kappa * xs[3], q0[4] - kappa * xs[4], q0[5] - kappa * xs[5]), ok


@njit(**_J)
def _method_II_input(Tin, Tc, eps, G, S):
    """One method II iteration's input pose (Eqs. 14-15): ``T_in · H(−λ·r)``, ``r = vee(tT⁻¹·T·H(ε))``
    the residual predicted at the last command's pose ``T`` (``Tc``) and its ``ε_s``."""
    fm, ml = S.fm, -S.lam
    rv = vee(mul(mul(G.Ti, Tc, fm), _exp_se3(eps[0], eps[1], eps[2], eps[3], eps[4], eps[5], fm), fm))
    return mul(Tin, _exp_se3(ml * rv[0], ml * rv[1], ml * rv[2], ml * rv[3], ml * rv[4], ml * rv[5], fm), fm)


# --------------------------------------------------------------------------- the stage loop


@njit(**_J)
def _group(r, nl, R, S, W, out):
    """Every mode of the rotors ``r .. r+nl-1`` (``nl`` ≤ 4; the other lanes copy rotor ``r+nl-1``).

    One loop over the commands they need: stage 0 the uncompensated ``q0``, stage 1 method I's,
    stage ``1 + k`` iteration ``k`` of the method II chain (one chain serving every II-K). Each
    stage forms its chain (tails, pose) and executes every mode that docks with its command: one
    copy of each step in the machine code."""
    last = r + nl - 1
    rr = (r, min(r + 1, last), min(r + 2, last), min(r + 3, last))
    tTr = _load(R.tT, rr)
    G = Group(r, nl, rr, inverse(tTr), _row6(R.dq, rr, 0), _rows(R.e_static, per_rotor(rr, R.e_static)),
              rows(S.mcols, 0))
    Ek = _rows(R.e_known, per_rotor(rr, R.e_known))
    links = link_table(S.nominal, S.slots, S.lc)
    fm = S.fm
    q0 = _ik(tTr, S)
    U0, T0 = tails(q0, links, fm)
    if S.need_eps0:  # ε_s at q0 (Eq. 12), which only compensation uses
        eps0 = end_frame_error(U0, Ek)
    else:
        zero = splat(0.0)
        eps0 = (zero, zero, zero, zero, zero, zero)
    Tin, Tc, eps = tTr, T0, eps0
    for st in range(2 + S.k_max):
        if st == 0:
            q, U, T = q0, U0, T0
        else:
            if st == 1:
                if not S.has_I:
                    continue
                q, solved = _method_I(q0, U0, eps0, G, S, W)
                if not solved:
                    return DIVISION_BY_ZERO
            else:
                Tin = _method_II_input(Tin, Tc, eps, G, S)
                q = _ik(Tin, S)
            U, T = tails(q, links, fm)
            if st >= 2:
                Tc = T
                if st - 1 < S.k_max:
                    eps = end_frame_error(U, Ek)
        for mi in range(S.mode_kind.shape[0]):
            kind = S.mode_kind[mi]
            if ((kind == MODE_NONE and st == 0) or (kind == MODE_I and st == 1)
                    or (kind == MODE_II and S.mode_iter[mi] == st - 1)):
                _execute(q, U, T, G, R, S, W, out, mi)
    return OK


@njit(**_J)
def run_range(lo, hi, R, S, W, out):
    """Dock the rotors ``lo .. hi-1`` four at a time with the work arrays ``W``: ``R``, ``S``, ``out``
    are :class:`.args.Rotors`, :class:`.args.Shared`, :class:`.args.Outputs`. Returns a status."""
    if W.x.shape[0] < WIDTH * SYSTEM or W.g.shape[0] < WIDTH * S.pts.shape[0]:
        return WORK_TOO_SMALL
    if lo < hi and S.pts.shape[0] < 2:  # σ divides by n − 1
        return DIVISION_BY_ZERO
    for r in range(lo, hi, WIDTH):
        status = _group(r, min(WIDTH, hi - r), R, S, W, out)
        if status != OK:
            return status
    return OK
