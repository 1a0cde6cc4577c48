"""Statistics of the simulated docking indexes (spec §7 outputs, §8.1).

Conventions, stated once:

* standard deviation with the n−1 divisor;
* skewness and **excess** kurtosis (normal = 0) are scipy's default moment
  estimators (``bias=True``), as MATLAB's ``skewness``/``kurtosis − 3``;
* percentiles are numpy's linear interpolation;
* the mean's interval is Student's t; the qualified rate's is Wilson's score
  interval (statsmodels);
* the "upper limit of the 95 % interval" is the 97.5th percentile by default
  (``upper="percentile"``) or ``mean + z·SD`` (``upper="normal"``, z = 1.96 for
  95 %);
* decline rate against the reference mode: ``100·(v_ref − v)/v_ref`` in percent;
  ``None`` for the reference mode itself.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

__all__ = ["Summary", "ModeStatistics", "describe", "decline_pct", "mode_statistics", "upper_label", "UPPER_KINDS"]

UPPER_KINDS = ("percentile", "normal")


@dataclass(frozen=True)
class Summary:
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
    upper_95: float
    decline_mean_pct: float | None = None
    decline_upper_pct: float | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mean_ci"] = list(self.mean_ci)
        return d


@dataclass(frozen=True)
class ModeStatistics:
    """Statistics of one compensation mode."""

    mode: str
    label: str
    max_gap_mm: Summary
    std_gap_mm: Summary
    qualified_rate: float  #: fraction of rotors with max(Δ) ≤ threshold
    qualified_rate_ci: tuple[float, float]
    qualified_count: int
    out_of_limits: int  #: rotors whose NC command left the joint limits

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            "max_gap_mm": self.max_gap_mm.to_dict(),
            "std_gap_mm": self.std_gap_mm.to_dict(),
            "qualified_rate": self.qualified_rate,
            "qualified_rate_ci": list(self.qualified_rate_ci),
            "qualified_count": self.qualified_count,
            "out_of_limits": self.out_of_limits,
        }


def describe(x, *, confidence: float = 0.95, upper: str = "percentile") -> Summary:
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
    if upper not in UPPER_KINDS:
        raise ValueError(f"upper must be one of {UPPER_KINDS}; got {upper!r}")
    tq = float(stats.t.ppf(0.5 + confidence / 2, n - 1))
    # every percentile from one partial sort (the upper one is 97.5 at 95 %)
    q = [2.5, 50.0, 97.5]
    if upper == "percentile":
        q_up = 100 * (0.5 + confidence / 2)
        if q_up not in q:
            q.append(q_up)
    p = np.percentile(x, q)
    if upper == "percentile":
        up = float(p[q.index(q_up)])
    else:
        up = mean + float(stats.norm.ppf(0.5 + confidence / 2)) * sd
    return Summary(
        n=n,
        mean=mean,
        mean_ci=(mean - tq * sem, mean + tq * sem),
        std=sd,
        skewness=float(stats.skew(x)),
        excess_kurtosis=float(stats.kurtosis(x, fisher=True)),
        min=float(x.min()),
        p2_5=float(p[0]),
        p50=float(p[1]),
        p97_5=float(p[2]),
        max=float(x.max()),
        upper_95=up,
    )


def upper_label(upper: str, confidence: float) -> str:
    """What the "upper limit of the interval" (U95) is, in words: e.g. "97.5th percentile"."""
    q = 0.5 + confidence / 2
    if upper == "percentile":
        return f"{100 * q:g}th percentile"
    return f"mean + {float(stats.norm.ppf(q)):.2f}·SD"


def decline_pct(reference: float, value: float) -> float:
    """Decline rate ``100·(reference − value)/reference`` in percent."""
    return 100.0 * (reference - value) / reference


def _with_declines(s: Summary, ref: Summary | None) -> Summary:
    if ref is None:
        return s
    return Summary(
        **{
            **asdict(s),
            "mean_ci": s.mean_ci,
            "decline_mean_pct": decline_pct(ref.mean, s.mean),
            "decline_upper_pct": decline_pct(ref.upper_95, s.upper_95),
        }
    )


def mode_statistics(
    samples: dict,
    *,
    threshold: float,
    confidence: float = 0.95,
    upper: str = "percentile",
    reference: str | None = "none",
    labels: dict[str, str] | None = None,
) -> dict[str, ModeStatistics]:
    """Statistics of every mode; declines against ``reference`` if it is present.

    ``samples`` maps mode name to ``{"max": (M,), "std": (M,), "in_limits": (M,)}``.
    """
    from statsmodels.stats.proportion import proportion_confint

    labels = labels or {}
    base = {k: (describe(v["max"], confidence=confidence, upper=upper),
                describe(v["std"], confidence=confidence, upper=upper)) for k, v in samples.items()}
    ref = base.get(reference) if reference is not None else None
    out = {}
    for name, v in samples.items():
        mx, sd = base[name]
        if ref is not None and name != reference:
            mx, sd = _with_declines(mx, ref[0]), _with_declines(sd, ref[1])
        n = len(v["max"])
        count = int(np.count_nonzero(np.asarray(v["max"]) <= threshold))
        lo, hi = proportion_confint(count, n, alpha=1 - confidence, method="wilson")
        in_limits = v.get("in_limits")
        out[name] = ModeStatistics(
            mode=name,
            label=labels.get(name, name),
            max_gap_mm=mx,
            std_gap_mm=sd,
            qualified_rate=count / n,
            qualified_rate_ci=(float(lo), float(hi)),
            qualified_count=count,
            out_of_limits=0 if in_limits is None else int(n - np.count_nonzero(in_limits)),
        )
    return out
