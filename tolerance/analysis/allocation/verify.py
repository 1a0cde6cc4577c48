"""Independent Monte Carlo verification of a set of tolerances.

Fresh draws (``sampling.block_normals``: the verification seed, blocks of ``chunk`` rows,
so memory stays bounded and a run of N rows is the first N rows of any larger run),
the model evaluated block by block, and per output column:

* the mean and the standard deviation (ddof = 1) with a delta-method interval
  s·(1 ± z·√((κ − 1)/(4N))) (κ the sample kurtosis; distribution-free, asymptotic);
* for a requirement with limits: the fraction inside and its two-sided **Wilson**
  interval at the requirement's confidence (statsmodels ``proportion_confint``).

With ``nan_policy="nonconforming"`` (:mod:`.nonconforming`) a NaN or inf output is a row outside the
limits, counted (``nonconforming``) and part of the rate; the mean and standard deviation are those
of the finite rows. With ``"raise"`` it is an error.

Verdict (``passed``, every column): rate requirement — the Wilson lower end ≥ rate;
std_max — the upper end of the std interval ≤ std_max; limits without a rate (worst
case) — no row outside the limits. A tolerance set exactly on the limit therefore does
not pass: the verification confirms a requirement, it does not only estimate it.

Where the blocks run. In this process, one after the other; or, given a ``backend``
(:mod:`tolerance.simulation.backends`) of more than one worker, each block is a job
:func:`verify_block` there. A job regenerates its block's normals from the verification
seed and the block index (no random numbers travel), evaluates the model and returns the
block's outputs; this process takes them back in block order and adds them up exactly as
it adds up its own blocks, so the result is bit-identical whatever the backend.
"""

from __future__ import annotations

import math
import pickle
from contextlib import closing
from dataclasses import dataclass

import numpy as np

from ...errors import AllocationArgumentError, AllocationError
from ...limits import VERIFY_SAMPLES
from ...simulation.backends import DaskBackend
from ...statistics.estimators import wilson_interval
from .model import call_model, check_output
from .nonconforming import resolve_nan_policy
from .problem import build_problem
from .sampling import block_normals, input_values, resolve_seed, unit_deviations

__all__ = ["OutputCheck", "Verification", "BlockDraws", "verify", "verify_tolerances", "verify_block",
           "worker_model", "check_sendable", "DEFAULT_VERIFY_SAMPLES", "VERIFY_CHUNK"]

DEFAULT_VERIFY_SAMPLES = 1_000_000
VERIFY_CHUNK = 65_536


@dataclass(frozen=True)
class OutputCheck:
    """The verification of one output column."""

    mean: float
    std: float
    std_ci: tuple[float, float]
    rate: float | None  #: fraction inside the limits (None for a std requirement)
    rate_ci: tuple[float, float] | None
    outside: int | None  #: rows outside the limits (the nonconforming ones included)
    passed: bool
    nonconforming: int = 0  #: rows whose output was NaN or inf (nan_policy "nonconforming")

    def to_dict(self) -> dict:
        return {"mean": self.mean, "std": self.std, "std_ci": list(self.std_ci), "rate": self.rate,
                "rate_ci": None if self.rate_ci is None else list(self.rate_ci), "outside": self.outside,
                "nonconforming": self.nonconforming, "passed": self.passed}


@dataclass(frozen=True)
class Verification:
    """The verification of a set of tolerances; the scalar fields are the worst output's."""

    samples: int
    seed: int
    confidence: float
    requirement: object
    outputs: tuple[OutputCheck, ...]
    worst: int  #: index of the output the scalar fields describe

    @property
    def passed(self) -> bool:
        return all(o.passed for o in self.outputs)

    @property
    def mean(self) -> float:
        return self.outputs[self.worst].mean

    @property
    def std(self) -> float:
        return self.outputs[self.worst].std

    @property
    def std_ci(self) -> tuple[float, float]:
        return self.outputs[self.worst].std_ci

    @property
    def rate(self) -> float | None:
        return self.outputs[self.worst].rate

    @property
    def rate_ci(self) -> tuple[float, float] | None:
        return self.outputs[self.worst].rate_ci

    def describe(self) -> str:
        """One line: samples, seed, the worst output's numbers and the verdict."""
        req = self.requirement
        pct = f"{100 * self.confidence:g}%"
        col = f" (worst of {len(self.outputs)} outputs: {self.worst})" if len(self.outputs) > 1 else ""
        head = f"verification: {self.samples:,} fresh rows, seed {self.seed}{col}: "
        verdict = "passed" if self.passed else "NOT passed"
        if req.kind == "std":
            lo, hi = self.std_ci
            return (head + f"std {self.std:.6g} ({pct} CI {lo:.6g}–{hi:.6g}) vs std_max {req.std_max:g}: {verdict}")
        lo, hi = self.rate_ci
        o = self.outputs[self.worst].outside
        bad = self.outputs[self.worst].nonconforming
        of = f", {bad:,} of them NaN/inf (nonconforming)" if bad else ""
        need = f"rate {req.rate:g}" if req.kind == "rate" else "every row inside"
        return head + (f"rate {self.rate:.6f} (Wilson {pct} CI {lo:.6f}–{hi:.6f}; {o:,} outside{of}) vs {need}: {verdict}")

    def to_dict(self) -> dict:
        return {"samples": self.samples, "seed": self.seed, "confidence": self.confidence, "passed": self.passed,
                "worst_output": self.worst, "mean": self.mean, "std": self.std, "std_ci": list(self.std_ci),
                "rate": self.rate, "rate_ci": None if self.rate_ci is None else list(self.rate_ci),
                "outputs": [o.to_dict() for o in self.outputs]}


@dataclass(frozen=True, eq=False)
class BlockDraws:
    """What a verification block needs besides the model: the inputs' nominals, κ and
    distributions (as a built problem has them), the tolerances and the verification seed.
    Small and picklable (no cost functions), so that it can travel to worker processes."""

    names: tuple[str, ...]
    nominal: np.ndarray
    kappa: np.ndarray
    uniform: np.ndarray
    t: np.ndarray
    seed: int

    @property
    def dim(self) -> int:
        return len(self.names)


def verify_block(model, draws: BlockDraws, block: int, rows: int, columns: int | None = None,
                 nan_policy: str = "raise") -> np.ndarray:
    """The model's (rows, m) outputs on block ``block`` of the verification draws (top level, so
    that a worker process can run it; the same numbers in any process)."""
    X = input_values(draws, draws.t, unit_deviations(draws, block_normals(draws.seed, block, rows, draws.dim)))
    return check_output(call_model(model, X), X, draws.names, columns=columns, nan_policy=nan_policy)


def worker_model(model):
    """What worker processes evaluate for ``model``: ``model.for_workers()`` if it has it, else ``model``."""
    fn = getattr(model, "for_workers", None)
    return fn() if callable(fn) else model


def check_sendable(model, backend) -> None:
    """An :class:`~tolerance.errors.AllocationError` (one line, before any work) if the jobs of
    ``backend`` could not take ``model`` to its workers: worker processes need it picklable (a
    top-level function or an instance of an importable class); Dask pickles with cloudpickle,
    which also takes lambdas and closures."""
    if backend is None or backend.workers <= 1:
        return
    try:
        pickle.dumps(model)
        return
    except Exception as exc:  # noqa: BLE001 - any pickling failure is the same answer
        why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    if isinstance(backend, DaskBackend):
        try:
            import cloudpickle

            cloudpickle.dumps(model)
            return
        except Exception as exc:  # noqa: BLE001
            why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    raise AllocationError(f"the model cannot be sent to the {backend.workers} workers of the verification ({why}); "
                          "make it a top-level function or an instance of an importable class, or use one worker")


def verify_tolerances(model, problem, requirement, t, *, samples: int, seed: int,
                      chunk: int = VERIFY_CHUNK, backend=None, argument: str | None = None,
                      nan_policy: str = "raise") -> Verification:
    """Verify (D,) tolerances ``t`` of a built problem (see the module docstring); ``argument`` is how a
    bad ``samples`` is named (default ``verify_samples``, as :func:`~.allocate.allocate` takes it);
    ``nan_policy`` is resolved already (:func:`~.nonconforming.resolve_nan_policy`).

    ``backend`` of more than one worker: the blocks run there as jobs, which evaluate
    :func:`worker_model` of ``model`` (the rig model: on its single-threaded kernel).
    """
    from scipy.stats import norm

    samples = VERIFY_SAMPLES.check("verify_samples" if argument is None else argument, samples,
                                   AllocationArgumentError)
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise AllocationError(f"chunk must be a positive integer; got {chunk!r}")
    t = np.asarray(t, dtype=float)
    req = requirement
    draws = BlockDraws(tuple(problem.names), problem.nominal, problem.kappa, problem.uniform, t, int(seed))
    blocks = [(b, min(chunk, samples - a)) for b, a in enumerate(range(0, samples, chunk))]
    shift = None
    n = 0
    s1 = s2 = s3 = s4 = inside = finite = None

    def outputs():  # (rows, m) per block, in block order
        if backend is not None and backend.workers > 1 and len(blocks) > 1:
            jobs = [(worker_model(model), draws, b, rows, None, nan_policy) for b, rows in blocks]
            with closing(backend.map_ordered(verify_block, jobs)) as done:
                for Y in done:
                    if shift is not None and Y.shape[1] != shift.size:
                        raise AllocationError(f"the model returned {Y.shape[1]} output columns; earlier {shift.size}")
                    yield Y
        else:
            for b, rows in blocks:
                yield verify_block(model, draws, b, rows, None if shift is None else shift.size, nan_policy)

    with closing(outputs()) as results:
        for Y in results:
            rows = Y.shape[0]
            good = np.isfinite(Y)
            if shift is None:
                s1 = s2 = s3 = s4 = np.zeros(Y.shape[1])
                inside = np.zeros(Y.shape[1], dtype=np.int64)
                finite = np.zeros(Y.shape[1], dtype=np.int64)
            if shift is None or not np.all(np.isfinite(shift)):  # about a nearby finite value: accurate moments
                first = np.where(good.any(axis=0), Y[np.argmax(good, axis=0), np.arange(Y.shape[1])], np.nan)
                shift = first if shift is None else np.where(np.isfinite(shift), shift, first)
            c = np.where(good, Y - np.where(np.isfinite(shift), shift, 0.0), 0.0)
            c2 = c * c
            s1, s2, s3, s4 = s1 + c.sum(0), s2 + c2.sum(0), s3 + (c2 * c).sum(0), s4 + (c2 * c2).sum(0)
            finite += good.sum(0)
            if req.kind != "std":
                ok = good.copy()
                if req.lower is not None:
                    ok &= Y >= req.lower
                if req.upper is not None:
                    ok &= Y <= req.upper
                inside += ok.sum(0)
            n += rows
    z = float(norm.ppf(0.5 + req.confidence / 2))
    nf = np.maximum(finite, 2)  # the moments of the finite rows (all of them unless nonconforming)
    mu = s1 / nf
    m2 = s2 / nf - mu**2
    m4 = s4 / nf - 4 * mu * s3 / nf + 6 * mu**2 * s2 / nf - 3 * mu**4
    var = np.maximum(m2, 0.0) * nf / (nf - 1)
    outs = []
    for j in range(mu.size):
        sd = math.sqrt(var[j]) if finite[j] > 1 else math.nan
        kurt = m4[j] / m2[j] ** 2 if m2[j] > 0 else 3.0
        half = z * math.sqrt(max(kurt - 1, 0.0) / (4 * nf[j]))
        std_ci = (sd * (1 - half), sd * (1 + half))
        if req.kind == "std":
            outs.append(OutputCheck(mean=float(shift[j] + mu[j]), std=sd, std_ci=std_ci, rate=None, rate_ci=None,
                                    outside=None, passed=bool(std_ci[1] <= req.std_max)))
            continue
        k = int(inside[j])
        ci = wilson_interval(k, n, req.confidence)
        passed = ci[0] >= req.rate if req.kind == "rate" else k == n
        mean = float(shift[j] + mu[j]) if finite[j] else math.nan
        outs.append(OutputCheck(mean=mean, std=sd, std_ci=std_ci, rate=k / n, rate_ci=ci, outside=n - k,
                                passed=bool(passed), nonconforming=int(n - finite[j])))
    if req.kind == "std":
        worst = int(np.argmax([o.std_ci[1] for o in outs]))
    else:
        worst = int(np.argmin([o.rate_ci[0] for o in outs]))
    return Verification(samples=n, seed=int(seed), confidence=req.confidence, requirement=req, outputs=tuple(outs),
                        worst=worst)


def verify(model, inputs, requirement, tolerances=None, *, samples: int = DEFAULT_VERIFY_SAMPLES, seed=None,
           chunk: int = VERIFY_CHUNK, fixed=(), backend=None, nan_policy: str | None = None) -> Verification:
    """Verify the inputs' tolerances, overridden by ``tolerances`` ({name: tolerance}).

    ``seed`` is the verification seed itself (``None``: a fresh one, recorded in the result).
    ``backend`` (an open :mod:`~tolerance.simulation.backends` backend) of more than one
    worker runs the blocks there, on :func:`worker_model` of ``model``; the numbers do not change.
    ``nan_policy`` as for :func:`~.allocate.allocate` (:mod:`.nonconforming`).
    """
    policy = resolve_nan_policy(nan_policy, requirement)
    problem = build_problem(inputs, fixed, allocation=False)
    t = problem.tolerances_from_mapping(tolerances or {})
    check_sendable(worker_model(model), backend)
    return verify_tolerances(model, problem, requirement, t, samples=samples, seed=resolve_seed(seed), chunk=chunk,
                             backend=backend, argument="samples", nan_policy=policy)
