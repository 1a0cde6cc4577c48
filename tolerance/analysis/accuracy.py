"""The accuracy study: one call from a study to its results, :func:`run_study` → :class:`StudyResult`."""

from __future__ import annotations

import os
import platform
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ToleranceError
from ..quantities import INDEXES, index_field
from ..results.inputs_record import simulated_inputs
from ..simulation.backends import DASK_MIN_CHUNK, chunks_here, open_backend
from ..simulation.engines import engine_loader, resolve_engine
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
    chunk_size: int | None = None,
    workers: int = 1,
    engine: str = "auto",
    threads: int | None = None,
    progress: Callable[[int], None] | None = None,
    command: list[str] | None = None,
    max_memory: int | None = None,
    on_block: Callable[[BlockCheck], None] | None = None,
    cluster=None,
    client=None,
    keep_samples: bool | None = None,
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
    chunk_size : int, optional
        Rotors per chunk (memory bound); never changes the numbers.
    workers : int
        Worker processes; never changes the numbers.
    engine : ``"auto"``, ``"numpy"`` or ``"numba"``
        ``auto`` uses the compiled kernel where it applies.
    threads : int, optional
        Threads of the compiled kernel in a single process (default: all of
        numba's; worker processes run one thread each); never changes the numbers.
    progress : callable, optional
        ``progress(n)`` is called with the number of rotors of each finished chunk.
    command : list of str, optional
        The command line that asked for the run, recorded in the provenance.
    max_memory : int, optional
        Bytes the run may use (default: 80 % of the memory available); a run that
        would need more is refused before it allocates anything (an adaptive run is
        checked at its cap, adaptive.max_samples).
    on_block : callable, optional
        ``on_block(check)`` after each adaptive block (:class:`~tolerance.analysis.adaptive.BlockCheck`).
    cluster : str or dask cluster, optional
        Run the chunks as tasks of a Dask cluster (docs/cluster.md): ``"local"`` or
        ``"local:N"`` starts a local cluster of N worker processes for this run;
        ``"tcp://HOST:PORT"``, ``"tls://HOST:PORT"`` or the path of a scheduler file
        reaches a running one, as does a cluster object (e.g. ``LocalCluster``). A bad
        value or an unreachable cluster is a :class:`~tolerance.errors.ClusterError`
        before any work. Never changes the numbers.
    client : distributed.Client, optional
        Run the chunks on this client's cluster (left open). Never changes the numbers.
    keep_samples : bool, optional
        Keep the per-rotor samples (default: unless the study's ``output.samples_format`` is
        ``"none"``). They are kept in memory as :attr:`StudyResult.per_rotor`, or, with
        ``on_chunk``, handed to it chunk by chunk and not kept.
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
    if isinstance(study, (str, Path)):
        study = load_study(study)
    elif isinstance(study, dict):
        study = study_from_dict(study)
    study = study.with_overrides(samples=samples, seed=seed)
    study, seed_source = study.resolved_seed()
    if seed is not None:
        seed_source = "override"
    plan = plan_for(study) if study.auto else None
    dask = cluster is not None or client is not None
    chunk = int(chunk_size or (max(study.chunk_size, DASK_MIN_CHUNK) if dask else study.chunk_size))
    used_engine = resolve_engine(study.options, engine, study.rig)
    keep = study.samples_format != "none" if keep_samples is None else bool(keep_samples)
    most = study.samples if plan is None else plan.cap_rotors
    in_memory = plan is not None or (keep and on_chunk is None)  # an adaptive run holds its rotors
    check_memory(
        run_bytes(most, len(study.modes), study.scenario.circle.n_points, chunk,
                  chunks_here(workers=workers, cluster=cluster, client=client),
                  keep_samples=in_memory, engine=used_engine),
        what=("" if plan is None else "up to ") + f"{most:,} rotors in {len(study.modes)} modes with "
             f"{study.scenario.circle.n_points:,} measuring points", limit=max_memory,
        options=("use fewer rotors (--samples), fewer measuring points, a smaller --chunk-size or fewer --workers, "
                 "or keep no samples in memory (--no-keep-samples)" if plan is None else
                 "use a smaller adaptive.max_samples or fewer measuring points (an adaptive run holds its rotors "
                 "in memory, with or without a samples file)"))

    clock = Clock()
    record = None
    lookahead = None
    with open_backend(workers=workers, cluster=cluster, client=client) as backend:  # reached before any work
        used_threads = backend.kernel_threads(used_engine, threads)
        backend_info = backend.describe()
        t_start = clock.elapsed()
        if plan is None:
            run = summarise_run(
                study.rig, study.scenario, study.modes, study.compensation, study.options,
                samples=study.samples, seed=study.seed, threshold=study.threshold, chunk_size=chunk,
                workers=workers, engine=engine, threads=used_threads, progress=progress,
                on_block=on_chunk if keep else None, keep=True if in_memory else None, backend=backend,
                reread=reread if keep and on_chunk is not None else None,
            )
            t_sim = clock.elapsed() - t_start
            stats, kept_values, distributions = _statistics(
                run.summary, lambda w: run.select(w, progress=second_progress), study)
            per_rotor = run.per_rotor if in_memory else None
            second = {"regenerated": run.regenerates, "read_from": run.second_pass_source,
                      "time_s": round(clock.elapsed() - t_start - t_sim, 4), "kept_values": kept_values}
        else:
            # a pool or a cluster simulates as many adaptive blocks at once as it has workers, one job
            # each; the rule is checked block by block, in order, so the numbers do not depend on it
            ahead = backend.workers  # ≥ 1
            if ahead > 1:
                chunk = plan.block_rotors

            def simulate(first: int, last: int) -> dict:  # random blocks [first, last) of the longest run
                return monte_carlo(
                    study.rig, study.scenario, study.modes, study.compensation, study.options,
                    samples=plan.cap_rotors, seed=study.seed, chunk_size=chunk, workers=workers,
                    engine=engine, threads=used_threads, progress=progress, backend=backend, blocks=(first, last),
                )

            per_rotor, record, simulated = run_adaptive(simulate, plan, [m.name for m in study.modes],
                                                        on_block=on_block, ahead=ahead)
            study = study.with_overrides(samples=record.samples)
            t_sim = clock.elapsed() - t_start
            res = {m: (v["max_gap"], v["std_gap"], v["in_limits"]) for m, v in per_rotor.items()}
            stats, kept_values, distributions = _statistics(
                summarise(0, res, float(study.threshold)),
                lambda windows: merge_selected([select({m: (mx, sd) for m, (mx, sd, _) in res.items()}, windows)]),
                study)
            second = {"regenerated": False, "read_from": "memory", "time_s": round(clock.elapsed() - t_start - t_sim, 4),
                      "kept_values": kept_values}  # the rotors are in memory: the second pass reads them
            lookahead = {"ahead": ahead, "blocks_simulated": simulated}  # surplus blocks: simulated, not used
            if keep and on_chunk is not None:  # the samples file of an adaptive run, in one piece
                on_chunk(0, res)
            if not keep or on_chunk is not None:  # handed to on_chunk: not kept (written once, not twice)
                per_rotor = None
    prov = provenance(
        study, clock, command=command,
        platform=platform.platform(),
        rig_file=os.path.normpath(study.rig.source) if study.rig.source else None,
        rig_sha256=study.rig.sha256,
        seed=study.seed,
        seed_source=seed_source,
        samples=study.samples,
        rng={"bit_generator": BIT_GENERATOR, "seeding": SEEDING, "block_rotors": RNG_BLOCK,
             "draw_order": draw_order(study.rig.drives.sources)},
        engine=used_engine,
        engine_loader=engine_loader(used_engine),
        chunk_size=chunk,
        workers=backend_info["workers"],
        threads=used_threads,
        backend=backend_info,
        **({} if lookahead is None else {"adaptive_lookahead": lookahead}),
        simulation_time_s=round(t_sim, 4),
        second_pass=second,
    )
    return StudyResult(study=study, per_rotor=per_rotor, statistics=stats, provenance=prov, adaptive=record,
                       distributions=distributions)
