"""Intervals for the difference B − A of two runs (methods §7.8).

* the mean difference of paired values (per-rotor B − A): Student's t interval of the
  differences;
* the mean difference of independent samples: Welch's interval;
* the difference of two paired proportions: Newcombe's hybrid score interval for paired
  data (Newcombe 1998, method 10), from the two Wilson intervals and the estimated
  correlation φ of the pairs;
* the difference of two independent proportions: Newcombe's hybrid score interval
  (Newcombe 1998b, method 10; statsmodels' ``confint_proportions_2indep(method="newcomb")``).

Every function returns ``(estimate, lower, upper)`` of B − A.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from ...statistics.estimators import wilson_interval

__all__ = ["paired_mean_interval", "welch_interval", "paired_rate_interval", "unpaired_rate_interval"]


def _check(confidence: float) -> float:
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    return float(confidence)


def paired_mean_interval(a, b, confidence: float = 0.95) -> tuple[float, float, float, float]:
    """Mean of the paired differences ``b − a``, their SD (n − 1) and the t interval:
    ``(mean, sd, lower, upper)``. Equal samples give a zero-width interval at 0."""
    _check(confidence)
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"need two paired 1-D samples of at least 2 values; got {d.shape}")
    mean, sd = float(d.mean()), float(d.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, d.size - 1)) * sd / math.sqrt(d.size) if sd > 0 else 0.0
    return mean, sd, mean - half, mean + half


def welch_interval(a, b, confidence: float = 0.95) -> tuple[float, float, float]:
    """``mean(b) − mean(a)`` of independent samples with Welch's interval (unequal variances,
    Welch–Satterthwaite degrees of freedom)."""
    _check(confidence)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 2 or b.size < 2:
        raise ValueError("need two samples of at least 2 values each")
    est = float(b.mean() - a.mean())
    va, vb = float(a.var(ddof=1)) / a.size, float(b.var(ddof=1)) / b.size
    se2 = va + vb
    if se2 == 0:
        return est, est, est
    df = se2**2 / ((va**2 / (a.size - 1) if va else 0.0) + (vb**2 / (b.size - 1) if vb else 0.0))
    half = float(stats.t.ppf(0.5 + confidence / 2, df)) * math.sqrt(se2)
    return est, est - half, est + half


def paired_rate_interval(both: int, a_only: int, b_only: int, neither: int,
                         confidence: float = 0.95) -> tuple[float, float, float]:
    """Difference ``p_B − p_A`` of two paired proportions with Newcombe's hybrid score interval
    (Newcombe 1998, method 10).

    ``both``: pairs with the event in A and in B; ``a_only``, ``b_only``: the discordant pairs;
    ``neither``. With p₁ = p_B, p₂ = p_A, their Wilson intervals (l₁, u₁), (l₂, u₂) and the
    table a = both, b = b_only, c = a_only, d = neither (n = a + b + c + d)::

        θ = p₁ − p₂ = (b − c)/n
        φ = (A − n/2)/√(efgh) if A > n/2;  0 if 0 ≤ A ≤ n/2;  A/√(efgh) if A < 0
            with A = ad − bc, e = a + b, f = c + d, g = a + c, h = b + d (φ = 0 if any is 0)
        L = θ − √((p₁ − l₁)² − 2φ(p₁ − l₁)(u₂ − p₂) + (u₂ − p₂)²)
        U = θ + √((p₂ − l₂)² − 2φ(p₂ − l₂)(u₁ − p₁) + (u₁ − p₁)²)
    """
    _check(confidence)
    counts = (both, a_only, b_only, neither)
    if any(int(c) != c or c < 0 for c in counts):
        raise ValueError(f"counts must be whole numbers ≥ 0; got {counts}")
    a, c, b, d = (int(x) for x in counts)
    n = a + b + c + d
    if n < 1:
        raise ValueError("need at least one pair")
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_interval(a + b, n, confidence)
    l2, u2 = wilson_interval(a + c, n, confidence)
    e, f, g, h = a + b, c + d, a + c, b + d
    phi = 0.0
    if min(e, f, g, h) > 0:
        big = a * d - b * c  # exact integer arithmetic; the product below may exceed 2**53
        root = math.sqrt(float(e) * f * g * h)
        phi = (big - n / 2) / root if big > n / 2 else (0.0 if big >= 0 else big / root)
    theta = (b - c) / n
    lower = theta - math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
    upper = theta + math.sqrt(max(0.0, (p2 - l2) ** 2 - 2 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1) ** 2))
    return theta, max(-1.0, lower), min(1.0, upper)


def unpaired_rate_interval(count_a: int, n_a: int, count_b: int, n_b: int,
                           confidence: float = 0.95) -> tuple[float, float, float]:
    """``count_b/n_b − count_a/n_a`` of independent samples with Newcombe's hybrid score
    interval for independent proportions (statsmodels, ``method="newcomb"``)."""
    from statsmodels.stats.proportion import confint_proportions_2indep

    lo, hi = confint_proportions_2indep(count_b, n_b, count_a, n_a, method="newcomb", compare="diff",
                                        alpha=1 - _check(confidence))
    return count_b / n_b - count_a / n_a, float(lo), float(hi)
