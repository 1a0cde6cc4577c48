"""The adaptive number of rotors: JCGM 101:2008 7.9 for a docking study (methods §6.6).

A run with ``samples = "auto"`` simulates adaptive blocks of M rotors (M = max(J, 10^4),
J the smallest integer ≥ 100/(1 − p), 7.9.4 b), rounded up to whole random blocks) and
after each block h ≥ 2 asks, for every mode and both indexes max(Δ) and σ(Δ), whether
twice the standard deviation of the average of the block values (7.9.4 g–h) of

* the mean y, the standard deviation u(y) and
* both ends y_low, y_high of the coverage interval the study reports,

is at most the numerical tolerance δ of u(y) (7.9.2: u(y) = c × 10^l with c an
n_dig-digit integer, δ = ½ × 10^l), u(y) formed from all h·M rotors (7.9.4 i–k). An
optional second rule asks that the Wilson interval of each mode's qualified rate over
all h·M rotors be no wider than ±``qualified_half_width``. The run stops when every
rule holds (7.9.4 l), or at the cap ``max_samples``, which is recorded as such.

Block h holds rotors (h − 1)·M … h·M − 1, so the h blocks are exactly the first h·M
rotors of the seed and the final statistics equal those of a fixed run of h·M rotors.
This module knows nothing of the rig: it is given a function that simulates a range of
random blocks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from ..errors import StudyFileError
from ..quantities import INDEXES, index_field
from ..simulation.random import RNG_BLOCK
from ..statistics.estimators import normal_quantile, wilson_interval
from ..study.overrides import attribute_to_overrides
from ..study.spec import Study

__all__ = ["coverage_trials", "block_size", "numerical_tolerance", "interval_ends",
           "AdaptivePlan", "plan_for", "BlockCheck", "AdaptiveRecord", "Stabilisation", "run_adaptive",
           "QUANTITIES", "MIN_BLOCK_TRIALS", "NUMERICAL", "QUALIFIED", "CAP"]

#: The least M of JCGM 101 7.9.4 b): M = max(J, 10^4).
MIN_BLOCK_TRIALS = 10**4
#: The quantities of each index whose stability is checked (JCGM 101 7.9.3): y, u(y), y_low, y_high.
QUANTITIES = ("mean", "std", "low", "high")
#: Names of the stopping rules, as results.json records them.
NUMERICAL, QUALIFIED, CAP = "numerical_tolerance", "qualified_half_width", "max_samples"


def coverage_trials(p: float) -> int:
    """J, the smallest integer ≥ 100/(1 − p) (JCGM 101 7.9.4 b), for the coverage probability ``p``.

    ``p`` is taken as the decimal it is written as, so that 0.95 gives 2000 (in binary floating
    point 100/(1 − 0.95) is 2000.0000000000018).
    """
    q = Fraction(str(float(p)))
    if not 0 < q < 1:
        raise ValueError(f"the coverage probability must be in (0, 1); got {p}")
    return math.ceil(100 / (1 - q))


def block_size(p: float, requested: int | None = None) -> int:
    """M, the rotors of one adaptive block: ``requested``, else max(J, 10^4) (JCGM 101 7.9.4 b),
    rounded up to whole random blocks of :data:`~tolerance.simulation.random.RNG_BLOCK` rotors."""
    m = max(coverage_trials(p), MIN_BLOCK_TRIALS) if requested is None else int(requested)
    return -(-m // RNG_BLOCK) * RNG_BLOCK


def numerical_tolerance(u: float, n_dig: int) -> float:
    """δ of a value ``u`` with ``n_dig`` significant decimal digits (JCGM 101 7.9.2): write
    u = c × 10^l with c an ``n_dig``-digit integer (u rounded to ``n_dig`` digits), δ = ½ × 10^l.

    ``numerical_tolerance(0.0252, 2)`` is 0.0005 (c = 25, l = −3); a value of 0 has δ = 0.
    """
    if n_dig < 1:
        raise ValueError(f"n_dig must be ≥ 1; got {n_dig}")
    u = abs(float(u))
    if not math.isfinite(u):
        raise ValueError(f"the value must be finite; got {u}")
    if u == 0:
        return 0.0
    exp = math.floor(math.log10(u)) - n_dig + 1
    while round(Fraction(u) / Fraction(10) ** exp) >= 10**n_dig:  # 0.0999 to 2 digits is 10 × 10^-2
        exp += 1
    while round(Fraction(u) / Fraction(10) ** exp) < 10 ** (n_dig - 1):  # log10 rounded up across a power of 10
        exp -= 1
    return float(Fraction(1, 2) * Fraction(10) ** exp)


def interval_ends(x: np.ndarray, p: float, upper_limit: str) -> tuple[float, float]:
    """The ends of the coverage interval whose upper end is the study's U (methods §7.4):
    the (50 ∓ 50·p)th percentiles (``"percentile"``, 2.5 and 97.5 at 95 %), or mean ∓ z·SD
    (``"normal"``, z the (0.5 + p/2) normal quantile)."""
    if upper_limit == "percentile":
        lo, hi = np.percentile(x, [100 * (0.5 - p / 2), 100 * (0.5 + p / 2)])
        return float(lo), float(hi)
    z = normal_quantile(0.5 + p / 2)
    m, s = float(np.mean(x)), float(np.std(x, ddof=1))
    return m - z * s, m + z * s


@dataclass(frozen=True)
class AdaptivePlan:
    """The resolved rule of an adaptive run."""

    significant_digits: int  #: n_dig (JCGM 101 7.9.2)
    coverage: float  #: p, the study's confidence
    trials_j: int  #: J = ⌈100/(1 − p)⌉
    block_rotors: int  #: M, a whole number of random blocks
    max_blocks: int  #: most adaptive blocks: ⌊max_samples / M⌋ (≥ 2)
    max_samples: int  #: the cap as given
    qualified_half_width: float | None  #: most half-width of each mode's qualified-rate interval; None: no rule
    upper_limit: str  #: how the study defines U ("percentile" or "normal")
    threshold: float  #: mm, qualified when max(Δ) ≤ threshold
    requested_block_rotors: int | None = None  #: adaptive.block_rotors as given

    @property
    def blocks_per_step(self) -> int:
        """Random blocks per adaptive block."""
        return self.block_rotors // RNG_BLOCK

    @property
    def cap_rotors(self) -> int:
        """Rotors of the longest run: ``max_blocks`` × M."""
        return self.max_blocks * self.block_rotors

    def rule_dict(self) -> dict:
        ends = ([round(100 * (0.5 - self.coverage / 2), 10), round(100 * (0.5 + self.coverage / 2), 10)]
                if self.upper_limit == "percentile" else None)
        return {
            "procedure": "JCGM 101:2008 7.9",
            "significant_digits": self.significant_digits,
            "coverage_probability": self.coverage,
            "J": self.trials_j,
            "block_rotors": self.block_rotors,
            "block_rotors_requested": self.requested_block_rotors,
            "interval": self.upper_limit,
            "interval_percentiles": ends,
            "qualified_half_width": self.qualified_half_width,
            "max_samples": self.max_samples,
            "max_blocks": self.max_blocks,
        }


def plan_for(study: Study) -> AdaptivePlan:
    """The adaptive rule of ``study`` (its [adaptive] table and confidence); a block size below J
    or a cap below two blocks is a one-line StudyFileError naming the field."""
    spec = study.adaptive
    where = study.path or "<study>"
    j = coverage_trials(study.confidence)
    if spec.block_rotors is not None and spec.block_rotors < j:
        raise StudyFileError(where, "adaptive.block_rotors",
                             f"must be ≥ J = {j:,} (JCGM 101 7.9.4 b: the smallest integer ≥ 100/(1 − p) at "
                             f"study.confidence p = {study.confidence:g}); got {spec.block_rotors}")
    m = block_size(study.confidence, spec.block_rotors)
    max_blocks = spec.max_samples // m
    if max_blocks < 2:
        raise attribute_to_overrides(_two_blocks_error(study, m, j), study.overrides, study.override_labels)
    return AdaptivePlan(
        significant_digits=spec.significant_digits, coverage=study.confidence, trials_j=j, block_rotors=m,
        max_blocks=max_blocks, max_samples=spec.max_samples, qualified_half_width=spec.qualified_half_width,
        upper_limit=study.upper_limit, threshold=study.threshold, requested_block_rotors=spec.block_rotors,
    )


def _two_blocks_error(study: Study, m: int, j: int) -> StudyFileError:
    """The cap ``adaptive.max_samples`` holds fewer than two blocks of M = ``m`` rotors: the error of
    adaptive.block_rotors if it was given and a smaller block fits (it is the size that is too large),
    else of adaptive.max_samples."""
    spec, where = study.adaptive, study.path or "<study>"
    top = (spec.max_samples // 2) // RNG_BLOCK * RNG_BLOCK  # the largest block_rotors whose M fits twice
    if spec.block_rotors is not None and top >= j:
        return StudyFileError(where, "adaptive.block_rotors",
                              f"must be ≤ {top:,} so that adaptive.max_samples = {spec.max_samples:,} holds two "
                              f"blocks (a block is whole random blocks of {RNG_BLOCK:,} rotors; the procedure "
                              f"compares at least two, JCGM 101 7.9.4 f); got {spec.block_rotors}")
    return StudyFileError(where, "adaptive.max_samples",
                          f"must be ≥ 2 adaptive blocks of M = {m:,} rotors ({2 * m:,}; the procedure compares "
                          f"at least two blocks, JCGM 101 7.9.4 f); got {spec.max_samples}")


@dataclass(frozen=True)
class BlockCheck:
    """The state after adaptive block ``block``: what the progress display shows."""

    block: int  #: h
    samples: int  #: h·M rotors so far
    worst_ratio: float | None  #: largest 2·s/δ over modes, indexes and quantities (None before block 2)
    worst: tuple | None  #: (mode, index, quantity) of ``worst_ratio``
    qualified_half_width: float  #: largest half-width of the qualified-rate intervals
    numerical_met: bool
    qualified_met: bool

    @property
    def stable(self) -> bool:
        return self.block >= 2 and self.numerical_met and self.qualified_met


def _ratio(two_s: float, delta: float) -> float:
    if delta > 0:
        return two_s / delta
    return 0.0 if two_s == 0 else math.inf


@dataclass
class Stabilisation:
    """The running check of JCGM 101 7.9.4 over the adaptive blocks of one run."""

    plan: AdaptivePlan
    modes: Sequence[str]
    values: dict = field(default_factory=dict)  #: (mode, index) → list of (y, u, y_low, y_high) per block
    counts: dict = field(default_factory=dict)  #: mode → qualified rotors over all blocks
    history: list = field(default_factory=list)  #: BlockCheck per block

    def __post_init__(self):
        self.modes = tuple(self.modes)
        for m in self.modes:
            self.counts[m] = 0
            for i in INDEXES:
                self.values[(m, i)] = []

    @property
    def blocks(self) -> int:
        return len(self.history)

    @property
    def samples(self) -> int:
        return self.blocks * self.plan.block_rotors

    def add(self, block: dict) -> BlockCheck:
        """Take one adaptive block's per-rotor outputs ``{mode: {"max_gap": (M,), "std_gap": (M,), …}}``."""
        p = self.plan
        for m in self.modes:
            for i in INDEXES:
                x = np.asarray(block[m][i], dtype=float)
                if x.size != p.block_rotors:
                    raise ValueError(f"an adaptive block holds {p.block_rotors} rotors; got {x.size}")
                self.values[(m, i)].append((float(x.mean()), float(x.std(ddof=1)), *interval_ends(x, p.coverage,
                                                                                                   p.upper_limit)))
            self.counts[m] += int(np.count_nonzero(np.asarray(block[m]["max_gap"]) <= p.threshold))
        check = self._check()
        self.history.append(check)
        return check

    def pooled_std(self, mode: str, index: str) -> float:
        """u(y) of all h·M rotors so far (JCGM 101 7.9.4 i), from the blocks' means and SDs:
        (Σ (M − 1)·s_r² + M·Σ (ȳ_r − ȳ)²) / (h·M − 1), the n − 1 SD of the pooled rotors."""
        v = np.asarray(self.values[(mode, index)])
        m, h = self.plan.block_rotors, len(v)
        means, sds = v[:, 0], v[:, 1]
        ss = (m - 1) * np.sum(sds**2) + m * np.sum((means - means.mean()) ** 2)
        return float(math.sqrt(ss / (h * m - 1)))

    def two_s(self, mode: str, index: str) -> dict | None:
        """2·s of each quantity: s² = Σ (q_r − q̄)² / (h(h − 1)), the variance of the average of the
        h block values (JCGM 101 7.9.4 g–h); None before two blocks."""
        v = np.asarray(self.values[(mode, index)])
        h = len(v)
        if h < 2:
            return None
        s = np.sqrt(np.sum((v - v.mean(axis=0)) ** 2, axis=0) / (h * (h - 1)))
        return {q: float(2 * s[k]) for k, q in enumerate(QUANTITIES)}

    def delta(self, mode: str, index: str) -> float:
        return numerical_tolerance(self.pooled_std(mode, index), self.plan.significant_digits)

    def half_width(self, mode: str) -> float:
        """Half the width of the Wilson interval of the mode's qualified rate over the blocks so far
        (the qualified rate's interval, methods §7.3)."""
        n = len(self.values[(mode, INDEXES[0])]) * self.plan.block_rotors
        lo, hi = wilson_interval(self.counts[mode], n, self.plan.coverage)
        return float(hi - lo) / 2

    def _check(self) -> BlockCheck:
        h = len(self.values[(self.modes[0], INDEXES[0])])
        worst, where, met = None, None, h >= 2
        if h >= 2:
            worst = -1.0
            for m in self.modes:
                for i in INDEXES:
                    d, ts = self.delta(m, i), self.two_s(m, i)
                    for q in QUANTITIES:
                        met = met and ts[q] <= d  # JCGM 101 7.9.4 k): go on while any 2·s exceeds δ
                        r = _ratio(ts[q], d)
                        if r > worst:
                            worst, where = r, (m, i, q)
        hw = max(self.half_width(m) for m in self.modes)
        target = self.plan.qualified_half_width
        return BlockCheck(block=h, samples=h * self.plan.block_rotors, worst_ratio=worst, worst=where,
                          qualified_half_width=hw, numerical_met=met,
                          qualified_met=target is None or hw <= target)

    def record(self) -> AdaptiveRecord:
        """What results.json records of the run (:class:`AdaptiveRecord`)."""
        last = self.history[-1]
        capped = not last.stable
        limiting = None
        if not capped:  # the rule met last: the one unmet latest before the final block
            unmet = {NUMERICAL: max((c.block for c in self.history if not c.numerical_met), default=0),
                     QUALIFIED: max((c.block for c in self.history if not c.qualified_met), default=0)}
            if self.plan.qualified_half_width is None:
                del unmet[QUALIFIED]
            latest = max(unmet.values())
            limiting = [r for r, b in unmet.items() if b == latest]
        modes = {}
        target = self.plan.qualified_half_width
        for m in self.modes:
            entry = {}
            for i in INDEXES:
                d, ts = self.delta(m, i), self.two_s(m, i)
                entry[index_field(i)] = {"u": self.pooled_std(m, i), "delta": d, "two_s": ts,
                                         "met": ts is not None and all(t <= d for t in ts.values())}
            hw = self.half_width(m)
            entry["qualified_rate"] = {"half_width": hw, "target": target, "met": target is None or hw <= target}
            modes[m] = entry
        return AdaptiveRecord(
            rule=self.plan.rule_dict(), blocks=self.blocks, block_rotors=self.plan.block_rotors,
            samples=self.samples, capped=capped, limiting=limiting,
            worst={"mode": last.worst[0], "index": index_field(last.worst[1]), "quantity": last.worst[2],
                   "ratio": last.worst_ratio} if last.worst else None,
            modes=modes,
            history=[{"block": c.block, "samples": c.samples, "worst_ratio": c.worst_ratio,
                      "qualified_half_width": c.qualified_half_width} for c in self.history],
        )


@dataclass(frozen=True)
class AdaptiveRecord:
    """The rule, the blocks used and the tolerances achieved (results.json ``adaptive``)."""

    rule: dict
    blocks: int  #: h
    block_rotors: int  #: M
    samples: int  #: h·M
    capped: bool  #: the cap stopped the run before the tolerances were met
    limiting: list | None  #: the rule(s) met last (None when capped)
    worst: dict | None  #: the quantity with the largest 2·s/δ at the end
    modes: dict  #: per mode: per index u, δ, 2·s per quantity, met; the qualified rate's half-width
    history: list  #: per block: rotors, largest 2·s/δ, largest qualified half-width

    @property
    def stopped_by(self) -> str:
        return CAP if self.capped else "tolerances"

    def to_dict(self) -> dict:
        return {
            "rule": self.rule,
            "blocks": self.blocks,
            "block_rotors": self.block_rotors,
            "samples": self.samples,
            "stopped_by": self.stopped_by,
            "capped": self.capped,
            "limiting_rule": self.limiting,
            "worst": self.worst,
            "modes": self.modes,
            "history": self.history,
        }


def run_adaptive(simulate: Callable[[int, int], dict], plan: AdaptivePlan, modes: Sequence[str], *,
                 on_block: Callable[[BlockCheck], None] | None = None,
                 ahead: int = 1) -> tuple[dict, AdaptiveRecord, int]:
    """Simulate adaptive blocks until the rule holds or the cap is reached.

    ``simulate(first, last)`` returns the per-rotor outputs of random blocks ``[first, last)``
    (``{mode: {"max_gap", "std_gap", "in_limits"}}``). ``ahead`` adaptive blocks are asked
    for at once (so that the workers of a pool or cluster simulate them side by side); the
    rule is still checked block by block, in order, and the blocks after the one that meets
    it are dropped, so the result does not depend on ``ahead``. Returns the outputs of all
    h·M rotors, in rotor order, the :class:`AdaptiveRecord` and the number of adaptive blocks
    simulated (≥ h; the surplus is at most ``ahead − 1``). ``on_block(check)`` follows each block.
    """
    if int(ahead) < 1:
        raise ValueError(f"ahead must be ≥ 1; got {ahead}")
    state = Stabilisation(plan, modes)
    parts = []
    step, M = plan.blocks_per_step, plan.block_rotors
    simulated = 0
    stable = False
    while not stable and simulated < plan.max_blocks:
        n = min(int(ahead), plan.max_blocks - simulated)
        batch = simulate(simulated * step, (simulated + n) * step)
        for j in range(n):
            block = {m: {k: v[j * M:(j + 1) * M] for k, v in batch[m].items()} for m in batch}
            parts.append(block)
            check = state.add(block)
            if on_block is not None:
                on_block(check)
            if check.stable:
                stable = True
                break
        simulated += n
    per_rotor = {m: {k: np.concatenate([b[m][k] for b in parts]) for k in parts[0][m]} for m in state.modes}
    return per_rotor, state.record(), simulated
