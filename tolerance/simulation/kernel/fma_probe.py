"""Whether NumPy's small-matrix product uses fused multiply-adds on this machine (pure NumPy).

The compiled kernel follows NumPy's order of operations, fused or not, so that its results agree
with the NumPy engine's (:mod:`.engine`); the answer is passed to it as ``Shared.fm``.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

__all__ = ["matmul_uses_fma"]

_FMA_PROBE: bool | None = None


def matmul_uses_fma() -> bool:
    """Whether NumPy's small-matrix ``@`` is the FMA chain ``fma(x3,y3, fma(x2,y2,
    fma(x1,y1, x0·y0)))`` on this machine (OpenBLAS picks its kernel by CPU)."""
    global _FMA_PROBE
    if _FMA_PROBE is None:
        rng = np.random.default_rng(20220601)
        # 4 products, 64 three-term chains: fused and plain sums differ on a good share of them
        A = rng.standard_normal((4, 4, 4)) * [1.0, 1.0, 1.0, 1000.0]
        B = rng.standard_normal((4, 4, 4)) * [1.0, 1.0, 1.0, 1000.0]
        C = A @ B
        fused = plain = 0
        for n in range(A.shape[0]):
            for i in range(4):
                for j in range(4):
                    a, b = A[n, i], B[n, :, j]
                    acc = a[0] * b[0]
                    accp = acc
                    for k in range(1, 4):
                        acc = float(Fraction(a[k]) * Fraction(b[k]) + Fraction(acc))
                        accp = a[k] * b[k] + accp
                    fused += acc == C[n, i, j]
                    plain += accp == C[n, i, j]
        _FMA_PROBE = bool(fused > plain)
    return _FMA_PROBE
