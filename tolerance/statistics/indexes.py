"""Statistics of the simulated docking indexes (methods §7).

Conventions, stated once:

* standard deviation with the n−1 divisor;
* skewness and **excess** kurtosis (normal = 0) are scipy's default moment
  estimators (``bias=True``), as MATLAB's ``skewness``/``kurtosis − 3``;
* percentiles are numpy's linear interpolation;
* the mean's interval is Student's t; the qualified rate's is Wilson's score
  interval (statsmodels);
* the upper limit U of the interval at the confidence level (U95 at 95 %) is the
  (50 + 50·confidence)th percentile by default (``upper_limit="percentile"``, the
  97.5th at 95 %) or ``mean + z·SD`` (``upper_limit="normal"``, z = 1.96 at 95 %);
* decline rate against the reference mode: ``100·(v_ref − v)/v_ref`` in percent;
  ``None`` for the reference mode itself.

:func:`describe` and :func:`mode_statistics` compute these from arrays in memory (the measured
dockings of a validation, or any sample). A run computes them from its per-block summaries
(:mod:`tolerance.statistics.streaming`, methods §7.8): the same objects, percentiles, counts, min
and max identical, moments within 1e-12 relative (tested against these functions).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..quantities import INDEXES, UPPER_KINDS, index_field
from .capability import Capability, capability, quantile_interval
from .estimators import moment_shape, normal_quantile, t_quantile, wilson_interval

__all__ = ["IndexStatistics", "ModeStatistics", "describe", "decline_pct", "mode_statistics", "with_declines"]



@dataclass(frozen=True)
class IndexStatistics:
    """Distribution summary of one index (max(Δ) or σ(Δ)) in one mode; mm."""

    n: int
    mean: float
    mean_ci: tuple[float, float]
    std: float
    skewness: float
    excess_kurtosis: float
    min: float
    p2_5: float
    p50: float
    p97_5: float
    max: float
    upper: float  #: upper limit U of the interval at the confidence level (U95 at 95 %)
    upper_ci: tuple[float, float] | None = None  #: distribution-free interval of U (percentile method only)
    decline_mean_pct: float | None = None
    decline_upper_pct: float | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mean_ci"] = list(self.mean_ci)
        d["upper_ci"] = None if self.upper_ci is None else list(self.upper_ci)
        return d


@dataclass(frozen=True)
class ModeStatistics:
    """Statistics of one compensation mode."""

    mode: str
    label: str
    max_gap: IndexStatistics  #: of max(Δ) over the rotors (mm)
    std_gap: IndexStatistics  #: of σ(Δ) over the rotors (mm)
    qualified_rate: float  #: fraction of rotors with max(Δ) ≤ threshold
    qualified_rate_ci: tuple[float, float]
    qualified_count: int
    out_of_limits: int  #: rotors whose NC command left the joint limits
    capability: Capability | None = None  #: of max(Δ) against the threshold (methods §7.6)

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            **{index_field(i): getattr(self, i).to_dict() for i in INDEXES},
            "qualified_rate": self.qualified_rate,
            "qualified_rate_ci": list(self.qualified_rate_ci),
            "qualified_count": self.qualified_count,
            "out_of_limits": self.out_of_limits,
            "capability": None if self.capability is None else self.capability.to_dict(),
        }


def describe(x, *, confidence: float = 0.95, upper_limit: str = "percentile") -> IndexStatistics:
    """Summary statistics of a 1-D sample (see the module docstring)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 2:
        raise ValueError(f"need a 1-D sample of at least 2 values; got shape {x.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    n = x.size
    mean = float(x.mean())
    sd = float(x.std(ddof=1))
    sem = sd / np.sqrt(n)
    if upper_limit not in UPPER_KINDS:
        raise ValueError(f"upper_limit must be one of {UPPER_KINDS}; got {upper_limit!r}")
    tq = t_quantile(0.5 + confidence / 2, n - 1)
    # every percentile from one partial sort (the upper one is 97.5 at 95 %)
    q = [2.5, 50.0, 97.5]
    if upper_limit == "percentile":
        q_up = 100 * (0.5 + confidence / 2)
        if q_up not in q:
            q.append(q_up)
    p = np.percentile(x, q)
    upper_ci = None
    if upper_limit == "percentile":
        up = float(p[q.index(q_up)])
        upper_ci = quantile_interval(x, q_up / 100.0, confidence)
    else:
        up = mean + normal_quantile(0.5 + confidence / 2) * sd
    skewness, excess_kurtosis = moment_shape(x)
    return IndexStatistics(
        n=n,
        mean=mean,
        mean_ci=(mean - tq * sem, mean + tq * sem),
        std=sd,
        skewness=skewness,
        excess_kurtosis=excess_kurtosis,
        min=float(x.min()),
        p2_5=float(p[0]),
        p50=float(p[1]),
        p97_5=float(p[2]),
        max=float(x.max()),
        upper=up,
        upper_ci=upper_ci,
    )


def decline_pct(reference: float, value: float) -> float:
    """Decline rate ``100·(reference − value)/reference`` in percent."""
    return 100.0 * (reference - value) / reference


def with_declines(s: IndexStatistics, ref: IndexStatistics | None) -> IndexStatistics:
    """``s`` with its decline rates against the reference mode's ``ref`` (none without ``ref``)."""
    if ref is None:
        return s
    return IndexStatistics(
        **{
            **asdict(s),
            "mean_ci": s.mean_ci,
            "decline_mean_pct": decline_pct(ref.mean, s.mean),
            "decline_upper_pct": decline_pct(ref.upper, s.upper),
        }
    )


def mode_statistics(
    samples: dict,
    *,
    threshold: float,
    confidence: float = 0.95,
    upper_limit: str = "percentile",
    reference: str | None = "none",
    labels: dict[str, str] | None = None,
) -> dict[str, ModeStatistics]:
    """Statistics of every mode; declines against ``reference`` if it is present.

    ``samples`` maps mode name to ``{"max_gap": (M,), "std_gap": (M,), "in_limits": (M,)}``.
    """
    labels = labels or {}
    base = {k: (describe(v["max_gap"], confidence=confidence, upper_limit=upper_limit),
                describe(v["std_gap"], confidence=confidence, upper_limit=upper_limit)) for k, v in samples.items()}
    ref = base.get(reference) if reference is not None else None
    out = {}
    for name, v in samples.items():
        mx, sd = base[name]
        if ref is not None and name != reference:
            mx, sd = with_declines(mx, ref[0]), with_declines(sd, ref[1])
        n = len(v["max_gap"])
        count = int(np.count_nonzero(np.asarray(v["max_gap"]) <= threshold))
        lo, hi = wilson_interval(count, n, confidence)
        in_limits = v.get("in_limits")
        out[name] = ModeStatistics(
            mode=name,
            label=labels.get(name, name),
            max_gap=mx,
            std_gap=sd,
            qualified_rate=count / n,
            qualified_rate_ci=(float(lo), float(hi)),
            qualified_count=count,
            out_of_limits=0 if in_limits is None else int(n - np.count_nonzero(in_limits)),
            capability=capability(v["max_gap"], threshold, mean=mx.mean, sd=mx.std, qualified=count,
                                  rate_ci=(float(lo), float(hi))),
        )
    return out
