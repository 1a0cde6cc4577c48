"""The test oracle of the compiled kernel: one rotor at a time in scalar code, with the kernel's
arguments (tolerance.simulation.kernel.args) and its branch-free helpers (kernel.primitives).

The lane kernel (kernel.stages) must write its outputs byte for byte: each of its lanes performs
this code's operations in this code's order. Here a branch on a rotor's values is a branch,
method I's system is solved by scalar Gaussian elimination with partial pivoting, the gap
statistics sum in NumPy's pairwise order, and a zero pivot or fewer than two measuring points
raise ZeroDivisionError (numba's division), where the lane kernel returns its status.
"""

import math

import numpy as np
from numba import njit

from tolerance.simulation.kernel import sources
from tolerance.simulation.kernel.jit import borrow
from tolerance.simulation.kernel.primitives import (
    IDENT,
    ZERO6,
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

__all__ = ["run_oracle"]

_J = dict(cache=False, fastmath=False, forceinline=True)


@njit(**_J)
def _load(T, r):
    """The (4, 4) array ``T[r]`` as a transform, indexed in place."""
    return (T[r, 0, 0], T[r, 0, 1], T[r, 0, 2], T[r, 0, 3], T[r, 1, 0], T[r, 1, 1], T[r, 1, 2], T[r, 1, 3],
            T[r, 2, 0], T[r, 2, 1], T[r, 2, 2], T[r, 2, 3])


@njit(**_J)
def _exp_se3(e0, e1, e2, w0, w1, w2, fm):
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-16:
        s1 = 1.0 - th2 / 6.0
        s2 = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s1 = math.sin(th) / th
        s2 = (1.0 - math.cos(th)) / (th * th)
    return exp_terms(e0, e1, e2, w0, w1, w2, s1, s2, fm)


@njit(**_J)
def _ik(T, S):
    s = ik_sin_alpha(T, S.Rh, S.fm)
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    return ik_from(T, s, S.ikc, S.Rh, S.fm)


@njit(**_J)
def _solve(Ab, x):
    """Solve the 6×6 system held augmented in ``Ab`` (6, 7), partial pivoting, in place, into ``x``."""
    m = Ab.shape[0]
    for c in range(m):
        p = c
        big = abs(Ab[c, c])
        for r in range(c + 1, m):
            v = abs(Ab[r, c])
            if v > big:
                big = v
                p = r
        if p != c:
            for k in range(c, m + 1):
                t = Ab[c, k]
                Ab[c, k] = Ab[p, k]
                Ab[p, k] = t
        piv = Ab[c, c]
        for r in range(c + 1, m):
            f = Ab[r, c] / piv
            if f != 0.0:
                for k in range(c + 1, m + 1):
                    Ab[r, k] -= f * Ab[c, k]
    for c in range(m - 1, -1, -1):
        s = Ab[c, m]
        for k in range(c + 1, m):
            s -= Ab[c, k] * x[k]
        x[c] = s / Ab[c, c]


@njit(**_J)
def _np_sum(g, n):
    """``Σ g[:n]`` in the order of NumPy's pairwise summation (n ≤ 128 exactly)."""
    if n < 8:
        s = 0.0
        for j in range(n):
            s += g[j]
        return s
    r0, r1, r2, r3, r4, r5, r6, r7 = g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7]
    i = 8
    while i < n - (n % 8):
        r0 += g[i]
        r1 += g[i + 1]
        r2 += g[i + 2]
        r3 += g[i + 3]
        r4 += g[i + 4]
        r5 += g[i + 5]
        r6 += g[i + 6]
        r7 += g[i + 7]
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s += g[i]
        i += 1
    return s


@njit(**_J)
def _execute(q, U, T, Ti, r, R, S, g, out, mi):
    fm = S.fm
    DQ = (R.dq[r, 0], R.dq[r, 1], R.dq[r, 2], R.dq[r, 3], R.dq[r, 4], R.dq[r, 5])
    ES = rows(R.e_static, r % R.e_static.shape[0])
    M = pose_with_error(T, end_frame_error(U, actual_errors(ES, DQ, rows(S.mcols, 0))), fm)
    pts = S.pts
    npts = pts.shape[0]
    E2 = mul_row(Ti[8], Ti[9], Ti[10], Ti[11], M, fm)
    e20, e21, e23 = E2[0], E2[1], E2[3]
    if S.gap_kind == 0:
        for j in range(npts):
            g[j] = axial_gap(e20, e21, e23, pts[j, 0], pts[j, 1])
    else:
        E0 = mul_row(Ti[0], Ti[1], Ti[2], Ti[3], M, fm)
        E1 = mul_row(Ti[4], Ti[5], Ti[6], Ti[7], M, fm)
        for j in range(npts):
            g[j] = distance_gap(E0, E1, E2, pts[j, 0], pts[j, 1], pts[j, 2])
    if out.want_pose:
        out.out_pose[mi, r, 0] = e23
        out.out_pose[mi, r, 1] = e21
        out.out_pose[mi, r, 2] = -e20
    mx = g[0]
    for j in range(1, npts):
        if g[j] > mx:
            mx = g[j]
    mean = _np_sum(g, npts) / npts
    for j in range(npts):
        v = g[j] - mean
        g[j] = v * v
    out.out_max[mi, r] = mx
    out.out_std[mi, r] = math.sqrt(_np_sum(g, npts) / (npts - 1))
    ok = True
    for i in range(6):
        if not (q[i] >= S.limits[i, 0] and q[i] <= S.limits[i, 1]):
            ok = False
    out.out_ok[mi, r] = ok


@njit(**_J)
def _rotor(r, R, S, Ab, x, g, out):
    """All modes of rotor ``r``: stage 0 ``q0``, stage 1 method I, stage ``1 + k`` method II's iteration k."""
    fm = S.fm
    Ek = rows(R.e_known, r % R.e_known.shape[0])
    tTr = _load(R.tT, r)
    Ti = inverse(tTr)
    links = link_table(S.nominal, S.slots, S.lc)
    ml = -S.lam
    U0, eps0, q0 = (IDENT, IDENT, IDENT, IDENT, IDENT, IDENT), ZERO6, ZERO6
    Tin, Tc, eps = tTr, IDENT, ZERO6
    for st in range(2 + S.k_max):
        if st == 1:
            if not S.has_I:
                continue
            MC = rows(S.mcols, 0)
            j0, j1, j2 = ad_inv(U0[0], MC[0]), ad_inv(U0[1], MC[1]), ad_inv(U0[2], MC[2])
            j3, j4, j5 = ad_inv(U0[3], MC[3]), ad_inv(U0[4], MC[4]), ad_inv(U0[5], MC[5])
            Ab[0, 0], Ab[1, 0], Ab[2, 0], Ab[3, 0], Ab[4, 0], Ab[5, 0] = j0
            Ab[0, 1], Ab[1, 1], Ab[2, 1], Ab[3, 1], Ab[4, 1], Ab[5, 1] = j1
            Ab[0, 2], Ab[1, 2], Ab[2, 2], Ab[3, 2], Ab[4, 2], Ab[5, 2] = j2
            Ab[0, 3], Ab[1, 3], Ab[2, 3], Ab[3, 3], Ab[4, 3], Ab[5, 3] = j3
            Ab[0, 4], Ab[1, 4], Ab[2, 4], Ab[3, 4], Ab[4, 4], Ab[5, 4] = j4
            Ab[0, 5], Ab[1, 5], Ab[2, 5], Ab[3, 5], Ab[4, 5], Ab[5, 5] = j5
            Ab[0, 6], Ab[1, 6], Ab[2, 6], Ab[3, 6], Ab[4, 6], Ab[5, 6] = eps0
            _solve(Ab, x)
            k = S.kappa
            q = (q0[0] - k * x[0], q0[1] - k * x[1], q0[2] - k * x[2],
                 q0[3] - k * x[3], q0[4] - k * x[4], q0[5] - k * x[5])
        else:
            if st >= 2:
                rv = vee(mul(mul(Ti, Tc, fm), _exp_se3(eps[0], eps[1], eps[2], eps[3], eps[4], eps[5], fm), fm))
                Tin = mul(Tin, _exp_se3(ml * rv[0], ml * rv[1], ml * rv[2], ml * rv[3], ml * rv[4], ml * rv[5],
                                        fm), fm)
            q = _ik(Tin, S)
        U, T = tails(q, links, fm)
        if st != 1:
            Tc = T
            if (st == 0 and S.need_eps0) or (st >= 2 and st - 1 < S.k_max):
                eps = end_frame_error(U, Ek)
            if st == 0:
                U0, eps0, q0 = U, eps, q
        for mi in range(S.mode_kind.shape[0]):
            kind = S.mode_kind[mi]
            if (kind == 0 and st == 0) or (kind == 1 and st == 1) or (kind == 2 and S.mode_iter[mi] == st - 1):
                _execute(q, U, T, Ti, r, R, S, g, out, mi)


def _entry(key):
    def oracle(R, S, out):
        key  # noqa: B018 - numba's cache key: the kernel's sources
        Ab, x, g = np.empty((6, 7)), np.empty(6), np.empty(S.pts.shape[0])
        R, S, out = borrow(R), borrow(S), borrow(out)
        for r in range(R.tT.shape[0]):
            _rotor(r, R, S, Ab, x, g, out)

    return njit(cache=True, fastmath=False, nogil=True)(oracle)


_oracle = _entry(sources.digest())


def run_oracle(a) -> None:
    """Every rotor of ``a`` (a kernel.args.KernelArgs) into ``a.outputs``, one at a time."""
    _oracle(a.rotors, a.shared, a.outputs)
