"""Measures of a requirement: on output samples, in normal theory, and the margin.

On samples Y (N, m), per column:

* ``inside_fraction``: the fraction of rows in [lower, upper] (a NaN or inf row is outside);
* ``exceedance``: the normalised exceedance d = max((Y − U)/w, (L − Y)/w) (d ≤ 0 inside),
  w = U − L (two-sided) or |limit − y0| (one-sided; y0 the nominal output); a NaN or inf row
  (a nonconforming assembly, :mod:`.nonconforming`) gets d = max(1, the column's largest finite d),
  so it ranks above every finite row and the quantile stays finite;
* ``smooth_quantile``: the Harrell–Davis quantile of d (a Beta-weighted mean of the
  order statistics, smooth in the tolerances; the CRN optimiser's rate constraint is
  "the q-quantile of d ≤ 0").

Normal theory (the RSS method): ``sigma_limit`` is the largest σ of a normal output
centred at the nominal output y0 that keeps the rate, ``normal_rate`` its inverse;
``worst_case_budget`` is the distance from y0 to the nearer limit.

Margin (the CRN target). With a Wilson interval at the requirement's confidence,
``required_rate(r, n)`` (:func:`tolerance.statistics.estimators.required_rate`) is the smallest
observed rate at n samples whose interval's lower end reaches r. The CRN optimiser's target is
``required_rate(required_rate(rate, n_verify), n_crn)``: the CRN rate whose Wilson lower
bound at the CRN size reaches the rate the verification must observe to pass. For
``std_max`` the same two-step rule uses the delta-method interval of a standard
deviation, s·(1 ± z·√((κ − 1)/(4n))), κ the output kurtosis.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ...errors import AllocationError
from ...statistics.estimators import required_rate

__all__ = ["inside_fraction", "exceedance_scale", "exceedance", "hd_weights", "smooth_quantile",
           "sigma_limit", "normal_rate", "worst_case_budget", "crn_rate_target", "std_relative_se",
           "crn_std_target"]


def inside_fraction(Y: np.ndarray, req) -> np.ndarray:
    """(m,) fraction of rows of Y (N, m) inside the limits (NaN and inf rows are outside)."""
    ok = np.isfinite(Y)
    if req.lower is not None:
        ok &= Y >= req.lower
    if req.upper is not None:
        ok &= Y <= req.upper
    return ok.mean(axis=0)


def exceedance_scale(req, y0: np.ndarray) -> np.ndarray:
    """(m,) the scale w of the normalised exceedance."""
    y0 = np.asarray(y0, dtype=float)
    if req.two_sided:
        return np.full(y0.shape, req.upper - req.lower)
    limit = req.upper if req.upper is not None else req.lower
    w = np.abs(limit - y0)
    return np.where(w > 0, w, max(abs(limit), 1.0))


def exceedance(Y: np.ndarray, req, w: np.ndarray) -> np.ndarray:
    """(N, m) normalised exceedance d (≤ 0 inside the limits)."""
    parts = []
    if req.upper is not None:
        parts.append((Y - req.upper) / w)
    if req.lower is not None:
        parts.append((req.lower - Y) / w)
    d = parts[0] if len(parts) == 1 else np.maximum(parts[0], parts[1])
    bad = ~np.isfinite(Y)
    if bad.any():  # nonconforming rows: above every finite row, at a finite value
        d = np.array(d, dtype=float)
        finite = np.where(bad, -np.inf, d)
        d[bad] = np.broadcast_to(np.maximum(1.0, finite.max(axis=0)), d.shape)[bad]
    return d


@functools.lru_cache(maxsize=16)
def hd_weights(n: int, q: float) -> tuple[int, np.ndarray]:
    """Harrell–Davis weights of the q-quantile of n values: (first index, weights)."""
    from scipy.special import betainc

    a, b = q * (n + 1), (1 - q) * (n + 1)
    cdf = betainc(a, b, np.arange(n + 1) / n)
    w = np.diff(cdf)
    nz = np.nonzero(w > 1e-14)[0]
    j0, j1 = int(nz[0]), int(nz[-1]) + 1
    w = w[j0:j1] / w[j0:j1].sum()
    w.setflags(write=False)
    return j0, w


def smooth_quantile(d: np.ndarray, q: float) -> np.ndarray:
    """(m,) Harrell–Davis q-quantile of each column of d (N, m)."""
    j0, w = hd_weights(d.shape[0], float(q))
    s = np.sort(d, axis=0)
    return w @ s[j0:j0 + w.size]


def normal_rate(sigma, req, y0) -> np.ndarray:
    """Rate inside the limits of a normal output N(y0, σ²)."""
    from scipy.special import ndtr

    sigma = np.asarray(sigma, dtype=float)
    hi = ndtr((req.upper - y0) / sigma) if req.upper is not None else 1.0
    lo = ndtr((req.lower - y0) / sigma) if req.lower is not None else 0.0
    return hi - lo


def sigma_limit(req, y0: np.ndarray) -> np.ndarray:
    """(m,) the largest σ of a normal output centred at y0 that meets the rate.

    One-sided: σ = (U − y0)/z_rate; two-sided: the root of Φ((U−y0)/σ) − Φ((L−y0)/σ) = rate
    (σ = half-width/z_((1+rate)/2) when y0 is centred). AllocationError when y0 is outside.
    """
    from scipy.optimize import brentq
    from scipy.stats import norm

    out = []
    for y in np.atleast_1d(np.asarray(y0, dtype=float)):
        du = math.inf if req.upper is None else req.upper - y
        dl = math.inf if req.lower is None else y - req.lower
        if min(du, dl) <= 0:
            raise AllocationError(f"the nominal output {y:.6g} is not inside the limits "
                                  f"({req.describe()}); the RSS σ limit does not exist")
        if math.isinf(du) or math.isinf(dl):
            out.append(min(du, dl) / float(norm.ppf(req.rate)))
            continue
        f = lambda s, y=y: float(normal_rate(s, req, y)) - req.rate  # noqa: E731
        s_hi = min(du, dl) / float(norm.ppf(0.5 + req.rate / 2))  # centred answer with the nearer limit
        s_top = max(du, dl) / float(norm.ppf(req.rate))  # one-sided answer at the farther limit
        out.append(brentq(f, s_hi * (1 - 1e-12), s_top * (1 + 1e-12), xtol=1e-15 * s_top, rtol=1e-15)
                   if f(s_hi) > 0 else s_hi)
    return np.array(out)


def worst_case_budget(req, y0: np.ndarray) -> np.ndarray:
    """(m,) distance from y0 to the nearer limit (the worst-case half-width available)."""
    y0 = np.atleast_1d(np.asarray(y0, dtype=float))
    du = np.full(y0.shape, np.inf) if req.upper is None else req.upper - y0
    dl = np.full(y0.shape, np.inf) if req.lower is None else y0 - req.lower
    return np.minimum(du, dl)


def crn_rate_target(rate: float, n_crn: int, n_verify: int, confidence: float) -> float:
    """The CRN optimiser's internal rate target (see the module docstring)."""
    return required_rate(required_rate(rate, n_verify, confidence), n_crn, confidence)


def std_relative_se(kurtosis: float, n: int) -> float:
    """Relative standard error of a sample standard deviation, √((κ − 1)/(4n))."""
    return math.sqrt(max(kurtosis - 1.0, 0.0) / (4 * n))


def crn_std_target(std_max: float, n_crn: int, n_verify: int, confidence: float, kurtosis: float) -> float:
    """The CRN optimiser's internal std target (see the module docstring)."""
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2))
    return std_max / ((1 + z * std_relative_se(kurtosis, n_verify)) * (1 + z * std_relative_se(kurtosis, n_crn)))
