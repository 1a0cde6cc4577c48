"""The docking kernel's branch-free helpers: 4×4 products, inverse, the coefficients of
``H(e)``, vee, the closed-form IK from a clamped ``sin α``, the chain and its tails, the adjoint
transport of link errors, the gaps of one measuring point (methods §2-§4).

Each follows NumPy's order of operations, and its use of fused multiply-adds in small matrix
products (``fm``, probed once per process: :mod:`.fma_probe`), so that the kernel agrees with
the NumPy engine far inside 1e-12 mm. A transform is a 12-tuple (rows 0..2 of the 4×4 matrix),
a twist or a link error a 6-tuple, of floats or of :data:`.lanes.lanes`: tuples stay in
registers, where scratch arrays that numba cannot prove free of aliasing were stored and
reloaded at every step. Every helper is inlined by LLVM (``forceinline``) and takes row tuples
rather than a literal index (numba would compile one specialisation per literal).
"""

from __future__ import annotations

import math

from numba import njit

from .lanes import fma, like

__all__ = ["madd", "IDENT", "ZERO6", "link", "mul", "mul_row", "inverse", "exp_terms", "vee", "rh_dot",
           "ik_sin_alpha", "ik_from", "axial_gap", "distance_gap", "link_table", "rows", "joint_link", "tails",
           "ad_inv", "add6", "end_frame_error", "pose_with_error", "actual_errors"]

#: Inlined by LLVM, never cached on their own: only the kernel's entry points are (:mod:`.jit`).
_J = dict(cache=False, fastmath=False, forceinline=True)


# --------------------------------------------------------------------------- FMA


@njit(cache=False, fastmath=False, inline="always")
def madd(fm, a, b, c):
    """``a·b + c``: fused if ``fm`` (NumPy's BLAS does), else two roundings."""
    if fm:
        return fma(a, b, c)
    return a * b + c


# --------------------------------------------------------------------------- transforms and twists

#: The identity transform.
IDENT = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(**_J)
def link(ct, st, d, a, ca, sa, cb, sb):
    """Five-parameter link transform Rz(θ)Tz(d)Tx(a)Rx(α)Ry(β), from the cosines and
    sines of θ, α and β."""
    return (ct * cb - st * sa * sb, -st * ca, ct * sb + st * sa * cb, a * ct,
            st * cb + ct * sa * sb, ct * ca, st * sb - ct * sa * cb, a * st,
            -ca * sb, sa, ca * cb, d)


@njit(**_J)
def mul_row(x0, x1, x2, x3, Y, fm):
    """The row ``(x0, x1, x2, x3)`` of a transform times the transform ``Y`` (4-tuple).

    The sum runs over k = 0..3 in order as NumPy's matmul does; the k = 3 term is
    ``x3·0`` (exact, dropped) or ``x3·1`` (a plain addition).
    """
    return (madd(fm, x2, Y[8], madd(fm, x1, Y[4], x0 * Y[0])),
            madd(fm, x2, Y[9], madd(fm, x1, Y[5], x0 * Y[1])),
            madd(fm, x2, Y[10], madd(fm, x1, Y[6], x0 * Y[2])),
            madd(fm, x2, Y[11], madd(fm, x1, Y[7], x0 * Y[3])) + x3)


@njit(**_J)
def mul(X, Y, fm):
    """``X @ Y`` of two transforms, each row as :func:`mul_row`."""
    r0 = mul_row(X[0], X[1], X[2], X[3], Y, fm)
    r1 = mul_row(X[4], X[5], X[6], X[7], Y, fm)
    r2 = mul_row(X[8], X[9], X[10], X[11], Y, fm)
    return (r0[0], r0[1], r0[2], r0[3], r1[0], r1[1], r1[2], r1[3], r2[0], r2[1], r2[2], r2[3])


@njit(**_J)
def inverse(T):
    """Inverse of a rigid transform (``Rᵀ``, ``−Rᵀp``)."""
    return (T[0], T[4], T[8], -(T[0] * T[3] + T[4] * T[7] + T[8] * T[11]),
            T[1], T[5], T[9], -(T[1] * T[3] + T[5] * T[7] + T[9] * T[11]),
            T[2], T[6], T[10], -(T[2] * T[3] + T[6] * T[7] + T[10] * T[11]))


@njit(**_J)
def exp_terms(e0, e1, e2, w0, w1, w2, s1, s2, fm):
    """``H(e)`` from its coefficients ``s1 = sin θ/θ``, ``s2 = (1 − cos θ)/θ²``."""
    # K = skew(w) in the layout of kinematics.delta (zero diagonal)
    k01, k02, k10, k12, k20, k21 = -w2, w1, w2, -w0, -w1, w0
    # K @ K, the k-ordered chain without its zero terms
    kk00 = madd(fm, k02, k20, k01 * k10)
    kk01 = k02 * k21
    kk02 = k01 * k12
    kk10 = k12 * k20
    kk11 = madd(fm, k12, k21, k10 * k01)
    kk12 = k10 * k02
    kk20 = k21 * k10
    kk21 = k20 * k01
    kk22 = madd(fm, k21, k12, k20 * k02)
    return (1.0 + s2 * kk00, s1 * k01 + s2 * kk01, s1 * k02 + s2 * kk02, e0,
            s1 * k10 + s2 * kk10, 1.0 + s2 * kk11, s1 * k12 + s2 * kk12, e1,
            s1 * k20 + s2 * kk20, s1 * k21 + s2 * kk21, 1.0 + s2 * kk22, e2)


@njit(**_J)
def vee(E):
    """The twist ``(E[0:3, 3], ½(E21 − E12), ½(E02 − E20), ½(E10 − E01))``."""
    return (E[3], E[7], E[11], 0.5 * (E[9] - E[6]), 0.5 * (E[2] - E[8]), 0.5 * (E[4] - E[1]))


@njit(**_J)
def rh_dot(t0, t1, t2, h0, h1, h2, fm):
    """``(R · R_homeᵀ)[i, j]`` from row ``i`` of ``R`` and row ``j`` of ``R_home``."""
    return madd(fm, t2, h2, madd(fm, t1, h1, t0 * h0))


@njit(**_J)
def ik_sin_alpha(T, Rh, fm):
    """``sin α`` of the closed-form IK (methods §2.3) of the pose ``T``, before its clamp to [−1, 1]."""
    return -rh_dot(T[4], T[5], T[6], Rh[2, 0], Rh[2, 1], Rh[2, 2], fm)


@njit(**_J)
def ik_from(T, s, ikc, Rh, fm):
    """The closed-form IK's ``q`` (6-tuple) of the pose ``T`` from its clamped ``sin α``, ``s``."""
    a1, a2, a3, a4, d5, d6, o1, o2, o4 = (
        ikc[0], ikc[1], ikc[2], ikc[3], ikc[4], ikc[5], ikc[6], ikc[7], ikc[8]
    )
    alpha = math.asin(s)
    gamma = math.atan2(rh_dot(T[4], T[5], T[6], Rh[0, 0], Rh[0, 1], Rh[0, 2], fm),
                       rh_dot(T[4], T[5], T[6], Rh[1, 0], Rh[1, 1], Rh[1, 2], fm))
    beta = math.atan2(rh_dot(T[0], T[1], T[2], Rh[2, 0], Rh[2, 1], Rh[2, 2], fm),
                      rh_dot(T[8], T[9], T[10], Rh[2, 0], Rh[2, 1], Rh[2, 2], fm))
    cb, sb = math.cos(beta), math.sin(beta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    reach = a4 + d6 * ca
    h = a3 + d5
    dd2 = T[3] - cb * h - sb * reach
    dd4 = T[7] - a1 + d6 * sa
    dd1 = T[11] - a2 + sb * h - cb * reach
    return (dd1 - o1, dd2 - o2, beta, dd4 - o4, alpha, gamma)


@njit(**_J)
def axial_gap(e20, e21, e23, px, py):
    """``|[0 0 1 0]·E·p|`` of the measuring point ``p = (px, py, 0)`` from row 2 of ``E``."""
    return abs(e20 * px + e21 * py + e23)


@njit(**_J)
def distance_gap(E0, E1, E2, px, py, pz):
    """``‖E·p − p‖`` of the measuring point ``p`` from the rows ``E0, E1, E2`` (4-tuples) of ``E``."""
    v0 = ((E0[0] * px + E0[2] * pz) + (E0[1] * py + E0[3])) - px
    v1 = ((E1[0] * px + E1[2] * pz) + (E1[1] * py + E1[3])) - py
    v2 = ((E2[0] * px + E2[2] * pz) + (E2[1] * py + E2[3])) - pz
    return math.sqrt(((0.0 + v0 * v0) + v1 * v1) + v2 * v2)


@njit(**_J)
def link_table(nominal, slots, lc):
    """Per link ``(slot, θ, d, a, cos θ, sin θ, cos α, sin α, cos β, sin β)`` of the 6-link
    chain (the cosines and sines of :func:`.jit.link_constants`).

    Helpers take such rows, not a link's index: numba compiles a jitted function once per
    literal integer argument.
    """
    return ((slots[0], nominal[0, 0], nominal[0, 1], nominal[0, 2], lc[0, 0], lc[0, 1], lc[0, 2], lc[0, 3], lc[0, 4], lc[0, 5]),
            (slots[1], nominal[1, 0], nominal[1, 1], nominal[1, 2], lc[1, 0], lc[1, 1], lc[1, 2], lc[1, 3], lc[1, 4], lc[1, 5]),
            (slots[2], nominal[2, 0], nominal[2, 1], nominal[2, 2], lc[2, 0], lc[2, 1], lc[2, 2], lc[2, 3], lc[2, 4], lc[2, 5]),
            (slots[3], nominal[3, 0], nominal[3, 1], nominal[3, 2], lc[3, 0], lc[3, 1], lc[3, 2], lc[3, 3], lc[3, 4], lc[3, 5]),
            (slots[4], nominal[4, 0], nominal[4, 1], nominal[4, 2], lc[4, 0], lc[4, 1], lc[4, 2], lc[4, 3], lc[4, 4], lc[4, 5]),
            (slots[5], nominal[5, 0], nominal[5, 1], nominal[5, 2], lc[5, 0], lc[5, 1], lc[5, 2], lc[5, 3], lc[5, 4], lc[5, 5]))


@njit(**_J)
def rows(A, k):
    """``A[k]`` (A: (·, 6, 6)) as 6 rows of 6."""
    return ((A[k, 0, 0], A[k, 0, 1], A[k, 0, 2], A[k, 0, 3], A[k, 0, 4], A[k, 0, 5]),
            (A[k, 1, 0], A[k, 1, 1], A[k, 1, 2], A[k, 1, 3], A[k, 1, 4], A[k, 1, 5]),
            (A[k, 2, 0], A[k, 2, 1], A[k, 2, 2], A[k, 2, 3], A[k, 2, 4], A[k, 2, 5]),
            (A[k, 3, 0], A[k, 3, 1], A[k, 3, 2], A[k, 3, 3], A[k, 3, 4], A[k, 3, 5]),
            (A[k, 4, 0], A[k, 4, 1], A[k, 4, 2], A[k, 4, 3], A[k, 4, 4], A[k, 4, 5]),
            (A[k, 5, 0], A[k, 5, 1], A[k, 5, 2], A[k, 5, 3], A[k, 5, 4], A[k, 5, 5]))


@njit(**_J)
def joint_link(qi, L):
    """Transform of the link with row ``L`` of :func:`link_table` at joint value ``qi``.
    Only a revolute link's θ varies with ``q``; every other cosine and sine is a per-link
    constant."""
    if L[0] == 0:
        th = L[1] + qi
        ct, st, d = math.cos(th), math.sin(th), like(L[2], qi)
    else:  # (``like``: the constants as ``qi`` holds values, a float or lanes of one)
        ct, st, d = like(L[4], qi), like(L[5], qi), L[2] + qi
    return link(ct, st, d, L[3], L[6], L[7], L[8], L[9])


@njit(**_J)
def tails(q, links, fm):
    """Tails ``U_i = A_{i+1}···A_6`` of the 6-link chain (``links``: :func:`link_table`) at
    ``q`` (6-tuple) and its pose ``T = A_1·U_1``: ``((U_1, …, U_6), T)``, ``U_6 = I``."""
    U4 = mul(joint_link(q[5], links[5]), IDENT, fm)
    U3 = mul(joint_link(q[4], links[4]), U4, fm)
    U2 = mul(joint_link(q[3], links[3]), U3, fm)
    U1 = mul(joint_link(q[2], links[2]), U2, fm)
    U0 = mul(joint_link(q[1], links[1]), U1, fm)
    T = mul(joint_link(q[0], links[0]), U0, fm)
    return (U0, U1, U2, U3, U4, IDENT), T


@njit(**_J)
def ad_inv(Ui, e):
    """``Ad⁻¹(U_i)·e`` (6-tuple): ``d' = Rᵀ(d + w × p)``, ``w' = Rᵀ w`` (methods §3.3)."""
    e0, e1, e2, w0, w1, w2 = e
    p0, p1, p2 = Ui[3], Ui[7], Ui[11]
    d0 = e0 + (w1 * p2 - w2 * p1)
    d1 = e1 + (w2 * p0 - w0 * p2)
    d2 = e2 + (w0 * p1 - w1 * p0)
    return (Ui[0] * d0 + Ui[4] * d1 + Ui[8] * d2,
            Ui[1] * d0 + Ui[5] * d1 + Ui[9] * d2,
            Ui[2] * d0 + Ui[6] * d1 + Ui[10] * d2,
            Ui[0] * w0 + Ui[4] * w1 + Ui[8] * w2,
            Ui[1] * w0 + Ui[5] * w1 + Ui[9] * w2,
            Ui[2] * w0 + Ui[6] * w1 + Ui[10] * w2)


@njit(**_J)
def add6(s, t):
    return (s[0] + t[0], s[1] + t[1], s[2] + t[2], s[3] + t[3], s[4] + t[4], s[5] + t[5])


@njit(**_J)
def end_frame_error(U, E):
    """``ε = Σ_i Ad⁻¹(U_i)·e_i`` (6-tuple) of the link errors ``E`` (6 rows ``e_i``), summed
    from zero in link order."""
    s = add6(ZERO6, ad_inv(U[0], E[0]))
    s = add6(s, ad_inv(U[1], E[1]))
    s = add6(s, ad_inv(U[2], E[2]))
    s = add6(s, ad_inv(U[3], E[3]))
    s = add6(s, ad_inv(U[4], E[4]))
    return add6(s, ad_inv(U[5], E[5]))


@njit(**_J)
def pose_with_error(T, eps, fm):
    """``M = T + T·Δ(ε)`` (Eq. 11) of the pose ``T`` and the end-frame error ``ε``; ``T·Δ`` as the
    k-ordered product without its zero terms."""
    d0, d1, d2, w0, w1, w2 = eps
    return (T[0] + madd(fm, T[2], -w1, T[1] * w2),
            T[1] + madd(fm, T[2], w0, T[0] * (-w2)),
            T[2] + madd(fm, T[1], -w0, T[0] * w1),
            T[3] + madd(fm, T[2], d2, madd(fm, T[1], d1, T[0] * d0)),
            T[4] + madd(fm, T[6], -w1, T[5] * w2),
            T[5] + madd(fm, T[6], w0, T[4] * (-w2)),
            T[6] + madd(fm, T[5], -w0, T[4] * w1),
            T[7] + madd(fm, T[6], d2, madd(fm, T[5], d1, T[4] * d0)),
            T[8] + madd(fm, T[10], -w1, T[9] * w2),
            T[9] + madd(fm, T[10], w0, T[8] * (-w2)),
            T[10] + madd(fm, T[9], -w0, T[8] * w1),
            T[11] + madd(fm, T[10], d2, madd(fm, T[9], d1, T[8] * d0)))


@njit(**_J)
def _axpy6(e, f, m):
    return (e[0] + f * m[0], e[1] + f * m[1], e[2] + f * m[2], e[3] + f * m[3], e[4] + f * m[4], e[5] + f * m[5])


@njit(**_J)
def actual_errors(E, DQ, M):
    """The actual link errors ``e_i + DQ[i]·m_i``: static errors ``E`` and the motion error
    ``DQ[i]`` of joint ``i`` (a 6-tuple) along its column ``m_i`` (rows ``M``)."""
    return (_axpy6(E[0], DQ[0], M[0]), _axpy6(E[1], DQ[1], M[1]), _axpy6(E[2], DQ[2], M[2]),
            _axpy6(E[3], DQ[3], M[3]), _axpy6(E[4], DQ[4], M[4]), _axpy6(E[5], DQ[5], M[5]))

