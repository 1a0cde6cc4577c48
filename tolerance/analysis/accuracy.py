"""The accuracy study: one call from a study to its results, :func:`run_study` → :class:`StudyResult`."""

from __future__ import annotations

import os
import platform
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ToleranceError
from ..limits import CHUNK_SIZE
from ..quantities import INDEXES, index_field
from ..results.inputs_record import simulated_inputs
from ..simulation.engines import engine_loader, resolve_engine
from ..simulation.execution import ExecutionOptions
from ..simulation.memory import check_memory, run_bytes
from ..simulation.monte_carlo import monte_carlo, summarise_run
from ..simulation.random import BIT_GENERATOR, RNG_BLOCK, SEEDING, draw_order
from ..statistics.block_summary import merge_selected, select, summarise
from ..statistics.indexes import ModeStatistics
from ..statistics.streaming import rank_windows, summary_distributions, summary_statistics
from ..study.spec import Study
from ..study.study_file import load_study, study_from_dict
from .adaptive import AdaptiveRecord, BlockCheck, plan_for, run_adaptive
from .provenance import Clock, provenance

__all__ = ["run_study", "StudyResult"]


@dataclass(frozen=True, eq=False)
class StudyResult:
    """Result of a Monte Carlo docking study.

    Attributes
    ----------
    study : Study
        The resolved study (with the seed and number of rotors actually used).
    per_rotor : dict or None
        Per-mode per-rotor outputs: ``{mode: {"max_gap": (M,), "std_gap": (M,), "in_limits": (M,)}}``;
        None if the run kept no samples in memory (``run_study(keep_samples=False)``, or samples
        written block by block with ``on_block``).
    statistics : dict
        Per-mode :class:`~tolerance.statistics.indexes.ModeStatistics`.
    provenance : dict
        Versions, file hashes, seed and its source, rotors, engine, wall time, command.
    adaptive : AdaptiveRecord or None
        The rule, blocks and tolerances of a run with ``samples = "auto"`` (methods §6.6); None
        for a fixed number of rotors.
    distributions : dict or None
        The distribution data of the figures, from the merged block summaries
        (:func:`~tolerance.statistics.streaming.summary_distributions`): written to the run folder as
        ``distributions.json.gz``, so that a report draws its histograms and CDFs without samples.
    """

    study: Study
    per_rotor: dict | None
    statistics: dict[str, ModeStatistics]
    provenance: dict = field(default_factory=dict)
    adaptive: AdaptiveRecord | None = None
    distributions: dict | None = None

    @property
    def seed(self) -> int:
        return self.study.seed

    @property
    def n_samples(self) -> int:
        return self.study.samples

    def to_dict(self) -> dict:
        """The JSON-safe ``results.json`` content (schema: docs/results-schema.md)."""
        s = self.study
        return {
            "study": {"name": s.name, "title": s.title, "description": s.description},
            "samples": s.samples,
            "seed": s.seed,
            "threshold_mm": s.threshold,
            "confidence": s.confidence,
            "upper_limit": s.upper_limit,
            "reference_mode": "none" if "none" in self.statistics else None,
            "model": {
                "gap": s.options.gap,
                "pose_error": s.options.pose_error,
                "kappa": s.compensation.kappa,
                "lambda": s.compensation.lam,
                "exclude_beta": s.compensation.exclude_beta,
                "static_scale": s.static_scale,
                "measuring_points": s.scenario.circle.n_points,
                "radius_mm": s.scenario.circle.radius,
            },
            "inputs": simulated_inputs(s),
            "modes": {name: st.to_dict() for name, st in self.statistics.items()},
            "adaptive": None if self.adaptive is None else self.adaptive.to_dict(),
            "provenance": self.provenance,
        }

    def to_frame(self):
        """Statistics as a pandas DataFrame: one row per mode, two-level columns."""
        import pandas as pd

        rows, cols = [], None
        for _name, st in self.statistics.items():
            row = {}
            for index in INDEXES:
                for key, value in getattr(st, index).to_dict().items():
                    if key == "mean_ci":
                        row[(index_field(index), "mean_ci_low")], row[(index_field(index), "mean_ci_high")] = value
                    elif key != "n":
                        row[(index_field(index), key)] = value
            row[("qualified", "rate")] = st.qualified_rate
            row[("qualified", "ci_low")], row[("qualified", "ci_high")] = st.qualified_rate_ci
            row[("qualified", "count")] = st.qualified_count
            row[("commands", "out_of_limits")] = st.out_of_limits
            rows.append(row)
            cols = cols or list(row)
        return pd.DataFrame(rows, index=pd.Index(list(self.statistics), name="mode"),
                            columns=pd.MultiIndex.from_tuples(cols))

    def samples_frame(self):
        """Per-rotor max(Δ) and σ(Δ) of every mode as a DataFrame (one row per rotor)."""
        import pandas as pd

        if self.per_rotor is None:
            raise ToleranceError("this result kept no per-rotor samples; run the study with keep_samples=True")
        data = {"rotor": np.arange(self.study.samples)}
        for name, v in self.per_rotor.items():
            for index in INDEXES:
                data[f"{name}.{index_field(index)}"] = v[index]
        return pd.DataFrame(data)

    def summary(self):
        """The results table in the paper's form (:class:`~tolerance.summaries.Summary`)."""
        from ..summaries.accuracy import accuracy_summary

        return accuracy_summary(self.to_dict())

    def __repr__(self) -> str:
        return (f"<StudyResult {self.study.name!r}: {self.study.samples} rotors, seed {self.study.seed}, "
                f"modes {list(self.statistics)}>")


def _statistics(summary, select, study: Study) -> tuple[dict[str, ModeStatistics], int, dict]:
    """The per-mode statistics of a run from its merged ``summary`` and ``select(windows)``, the
    values in the bins of the needed ranks (the second pass, methods §7.8); with the number of
    values it kept and the distribution data of the figures. A fixed and an adaptive run both go
    through here, so that they agree bit for bit."""
    windows = rank_windows(summary, study.confidence, study.upper_limit)
    selected = select(windows)
    stats = summary_statistics(summary, windows, selected, confidence=study.confidence,
                               upper_limit=study.upper_limit, reference="none",
                               labels={m.name: m.label for m in study.modes})
    kept = int(sum(v.size for per in selected.values() for v in per.values()))
    return stats, kept, summary_distributions(summary, windows, selected)


def run_study(
    study,
    *,
    samples: int | str | None = None,
    seed: int | None = None,
    execution: ExecutionOptions | None = None,
    command: list[str] | None = None,
    keep_samples: bool | None = None,
    on_block: Callable[[BlockCheck], None] | None = None,
    on_chunk: Callable[[int, dict], None] | None = None,
    reread: Callable[[], Callable | None] | None = None,
    second_progress: Callable[[int], None] | None = None,
) -> StudyResult:
    """Run the Monte Carlo docking study and compute its statistics.

    Parameters
    ----------
    study : Study, path or dict
        A study object, the path of a study file, or study contents as a dict
        (relative rig paths then resolve against the working directory).
    samples, seed : int, optional
        Override the study's number of rotors and seed. A study without a seed
        gets a fresh one, recorded in the result. ``samples="auto"`` (or
        ``samples = "auto"`` in the study) chooses the number of rotors by the
        adaptive procedure of JCGM 101:2008 7.9 and the study's [adaptive] table
        (methods §6.6): the result equals a fixed run of as many rotors.
    execution : ExecutionOptions, optional
        How the run executes (:class:`~tolerance.simulation.execution.ExecutionOptions`), never
        what it computes: the engine (``auto`` uses the compiled kernel where it applies), its
        threads in one process, the worker processes or a Dask cluster (``cluster``, ``client``;
        docs/cluster.md), the rotors per chunk (default: the study's ``output.chunk_size``), the
        memory limit (default: 80 % of the memory available; a run that would need more is
        refused before it allocates anything, an adaptive run at its cap, adaptive.max_samples)
        and ``progress(n)``, called with the number of rotors of each finished chunk.
    command : list of str, optional
        The command line that asked for the run, recorded in the provenance.
    keep_samples : bool, optional
        Keep the per-rotor samples (default: unless the study's ``output.samples_format`` is
        ``"none"``). They are kept in memory as :attr:`StudyResult.per_rotor`, or, with
        ``on_chunk``, handed to it chunk by chunk and not kept.
    on_block : callable, optional
        ``on_block(check)`` after each adaptive block (:class:`~tolerance.analysis.adaptive.BlockCheck`).
    on_chunk : callable, optional
        ``on_chunk(lo, {mode: (max_gap, std_gap, in_limits)})`` receives the per-rotor results of
        each chunk in rotor order when samples are kept (the samples file written block by block).
    reread : callable, optional
        With ``on_chunk``: ``reread()``, called after the first pass, returns a source of the
        rows ``on_chunk`` received, exactly (``SamplesWriter.read_back``), or None; the second
        pass of the percentiles then reads them instead of simulating the blocks again.
    second_progress : callable, optional
        ``second_progress(rotors)`` as the second pass reads back or simulates again a chunk
        (not called when it reads the arrays in memory).

    The statistics are computed from per-block summaries and a second pass (methods §7.8), the
    same way whether or not samples are kept; without kept samples memory does not grow with
    the number of rotors.
    """
    execution = ExecutionOptions.of(execution)
    study, seed_source = _resolved(study, samples, seed)
    plan = plan_for(study) if study.auto else None
    chunk = execution.chunk_rotors(study.chunk_size)
    used_engine = resolve_engine(study.options, execution.engine, study.rig)
    keep = study.samples_format != "none" if keep_samples is None else bool(keep_samples)
    in_memory = plan is not None or (keep and on_chunk is None)  # an adaptive run holds its rotors
    _check_memory(study, plan, chunk, execution, in_memory, used_engine)
    clock = Clock()
    with execution.opened() as backend:  # reached before any work
        used_threads = backend.kernel_threads(used_engine, execution.threads)
        backend_info = backend.describe()
        here = execution.on(backend, chunk_size=chunk, threads=used_threads)
        if plan is None:
            run = _FixedRun(study, here, keep, in_memory, on_chunk, reread, second_progress)
        else:
            run = _AdaptiveRun(study, plan, here, keep, on_chunk, on_block)
        run.simulate(clock)
    prov = provenance(
        run.study, clock, command=command,
        platform=platform.platform(),
        rig_file=os.path.normpath(study.rig.source) if study.rig.source else None,
        rig_sha256=study.rig.sha256,
        seed=study.seed,
        seed_source=seed_source,
        samples=run.study.samples,
        rng={"bit_generator": BIT_GENERATOR, "seeding": SEEDING, "block_rotors": RNG_BLOCK,
             "draw_order": draw_order(study.rig.drives.sources)},
        engine=used_engine,
        engine_loader=engine_loader(used_engine),
        chunk_size=run.chunk,
        workers=backend_info["workers"],
        threads=used_threads,
        backend=backend_info,
        **({} if run.lookahead is None else {"adaptive_lookahead": run.lookahead}),
        simulation_time_s=round(run.t_sim, 4),
        second_pass=run.second,
    )
    return StudyResult(study=run.study, per_rotor=run.per_rotor, statistics=run.stats, provenance=prov,
                       adaptive=run.record, distributions=run.distributions)


def _resolved(study, samples, seed) -> tuple[Study, str]:
    """The study of a run (loaded from a path or a dict) with its overrides and seed, and where
    the seed came from."""
    if isinstance(study, (str, Path)):
        study = load_study(study)
    elif isinstance(study, dict):
        study = study_from_dict(study)
    study = study.with_overrides(samples=samples, seed=seed)
    study, seed_source = study.resolved_seed()
    return study, "override" if seed is not None else seed_source


def _check_memory(study: Study, plan, chunk: int, execution: ExecutionOptions, in_memory: bool,
                  engine: str) -> None:
    """Refuse a run that would need more memory than ``execution.max_memory`` before any work."""
    most = study.samples if plan is None else plan.cap_rotors
    points = study.scenario.circle.n_points
    check_memory(
        run_bytes(most, len(study.modes), points, chunk, execution.chunks_here(), keep_samples=in_memory,
                  engine=engine),
        what=("" if plan is None else "up to ") + f"{most:,} rotors in {len(study.modes)} modes with "
             f"{points:,} measuring points", limit=execution.max_memory,
        options=("use fewer rotors (--samples), fewer measuring points, a smaller --chunk-size or fewer --workers, "
                 "or keep no samples in memory (--no-keep-samples)" if plan is None else
                 "use a smaller adaptive.max_samples or fewer measuring points (an adaptive run holds its rotors "
                 "in memory, with or without a samples file)"))


class _FixedRun:
    """A run of a fixed number of rotors: the streamed first pass and the second pass of the
    percentiles (methods §7.8); :meth:`simulate` sets the results."""

    lookahead = None
    record = None

    def __init__(self, study: Study, execution: ExecutionOptions, keep: bool, in_memory: bool, on_chunk, reread,
                 second_progress):
        self.study, self.execution, self.chunk = study, execution, execution.chunk_size
        self.keep, self.in_memory = keep, in_memory
        self.on_chunk, self.reread, self.second_progress = on_chunk, reread, second_progress

    def simulate(self, clock: Clock) -> None:
        study, keep = self.study, self.keep
        t_start = clock.elapsed()
        run = summarise_run(
            study.rig, study.scenario, study.modes, study.compensation, study.options,
            samples=study.samples, seed=study.seed, threshold=study.threshold, execution=self.execution,
            on_block=self.on_chunk if keep else None, keep=True if self.in_memory else None,
            reread=self.reread if keep and self.on_chunk is not None else None,
        )
        self.t_sim = clock.elapsed() - t_start
        self.stats, kept_values, self.distributions = _statistics(
            run.summary, lambda w: run.select(w, progress=self.second_progress), study)
        self.per_rotor = run.per_rotor if self.in_memory else None
        self.second = {"regenerated": run.regenerates, "read_from": run.second_pass_source,
                       "time_s": round(clock.elapsed() - t_start - self.t_sim, 4), "kept_values": kept_values}


class _AdaptiveRun:
    """A run with ``samples = "auto"`` (methods §6.6): adaptive blocks until the rule holds, the
    rotors in memory; :meth:`simulate` sets the results."""

    def __init__(self, study: Study, plan, execution: ExecutionOptions, keep: bool, on_chunk, on_block):
        self.study, self.plan, self.execution = study, plan, execution
        self.keep, self.on_chunk, self.on_block = keep, on_chunk, on_block
        # a pool or a cluster simulates as many adaptive blocks at once as it has workers, one job
        # each; the rule is checked block by block, in order, so the numbers do not depend on it
        self.ahead = execution.backend.workers  # ≥ 1
        self.chunk = min(plan.block_rotors, CHUNK_SIZE.hi) if self.ahead > 1 else execution.chunk_size

    def _blocks(self, first: int, last: int) -> dict:
        """Random blocks [first, last) of the longest run."""
        s = self.study
        return monte_carlo(s.rig, s.scenario, s.modes, s.compensation, s.options, samples=self.plan.cap_rotors,
                           seed=s.seed, execution=replace(self.execution, chunk_size=self.chunk), blocks=(first, last))

    def simulate(self, clock: Clock) -> None:
        t_start = clock.elapsed()
        per_rotor, self.record, simulated = run_adaptive(self._blocks, self.plan, [m.name for m in self.study.modes],
                                                         on_block=self.on_block, ahead=self.ahead)
        study = self.study = self.study.with_overrides(samples=self.record.samples)
        self.t_sim = clock.elapsed() - t_start
        res = {m: (v["max_gap"], v["std_gap"], v["in_limits"]) for m, v in per_rotor.items()}
        self.stats, kept_values, self.distributions = _statistics(
            summarise(0, res, float(study.threshold)),
            lambda windows: merge_selected([select({m: (mx, sd) for m, (mx, sd, _) in res.items()}, windows)]),
            study)
        self.second = {"regenerated": False, "read_from": "memory",
                       "time_s": round(clock.elapsed() - t_start - self.t_sim, 4),
                       "kept_values": kept_values}  # the rotors are in memory: the second pass reads them
        self.lookahead = {"ahead": self.ahead, "blocks_simulated": simulated}  # surplus blocks: simulated, not used
        if self.keep and self.on_chunk is not None:  # the samples file of an adaptive run, in one piece
            self.on_chunk(0, res)
        # handed to on_chunk: not kept (written once, not twice)
        self.per_rotor = None if not self.keep or self.on_chunk is not None else per_rotor
