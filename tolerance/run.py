"""One call from a study to its results: :func:`run_study` → :class:`StudyResult`."""

from __future__ import annotations

import datetime as _dt
import functools
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from .simulation import RNG_BLOCK, monte_carlo, resolve_engine, resolve_threads
from .statistics import ModeStatistics, mode_statistics
from .study import Study, load_study, study_from_dict

__all__ = ["run_study", "StudyResult", "SCHEMA_VERSION"]

#: Version of the ``results.json`` schema (docs/results-schema.md).
SCHEMA_VERSION = 1

_LIBRARIES = ("numpy", "scipy", "pandas", "statsmodels", "pydantic", "numba", "pyarrow", "tqdm")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def package_versions() -> dict:
    """Versions of tolerance, Python and the libraries that shape its numbers.

    Looked up once per process (reading the installed packages' metadata takes tens
    of milliseconds); every call returns a fresh copy.
    """
    return dict(_package_versions())


@functools.lru_cache(maxsize=1)
def _package_versions() -> dict:
    from . import __version__

    return {
        "tolerance": __version__,
        "python": platform.python_version(),
        **{lib: _version(lib) for lib in _LIBRARIES},
    }


@dataclass(frozen=True, eq=False)
class StudyResult:
    """Result of a Monte Carlo study run.

    Attributes
    ----------
    study : Study
        The resolved study (with the seed and number of rotors actually used).
    samples : dict
        Per-mode per-rotor outputs: ``{mode: {"max": (M,), "std": (M,), "in_limits": (M,)}}``.
    statistics : dict
        Per-mode :class:`~tolerance.statistics.ModeStatistics`.
    provenance : dict
        Versions, file hashes, seed and its source, rotors, engine, wall time.
    """

    study: Study
    samples: dict
    statistics: dict[str, ModeStatistics]
    provenance: dict = field(default_factory=dict)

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
            "schema_version": SCHEMA_VERSION,
            "study": {"name": s.name, "title": s.title, "description": s.description},
            "samples": s.samples,
            "seed": s.seed,
            "threshold_mm": s.threshold,
            "confidence": s.confidence,
            "upper_limit": s.upper,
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
            "modes": {name: st.to_dict() for name, st in self.statistics.items()},
            "provenance": self.provenance,
        }

    def to_frame(self):
        """Statistics as a pandas DataFrame: one row per mode, two-level columns."""
        import pandas as pd

        rows, cols = [], None
        for _name, st in self.statistics.items():
            row = {}
            for index in ("max_gap_mm", "std_gap_mm"):
                for key, value in getattr(st, index).to_dict().items():
                    if key == "mean_ci":
                        row[(index, "mean_ci_low")], row[(index, "mean_ci_high")] = value
                    elif key != "n":
                        row[(index, key)] = value
            row[("qualified", "rate")] = st.qualified_rate
            row[("qualified", "ci_low")], row[("qualified", "ci_high")] = st.qualified_rate_ci
            row[("qualified", "count")] = st.qualified_count
            row[("commands", "out_of_limits")] = st.out_of_limits
            rows.append(row)
            cols = cols or list(row)
        frame = pd.DataFrame(rows, index=pd.Index(list(self.statistics), name="mode"), columns=pd.MultiIndex.from_tuples(cols))
        return frame

    def samples_frame(self):
        """Per-rotor max(Δ) and σ(Δ) of every mode as a DataFrame (one row per rotor)."""
        import pandas as pd

        data = {"rotor": np.arange(self.study.samples)}
        for name, v in self.samples.items():
            data[f"{name}.max_gap_mm"] = v["max"]
            data[f"{name}.std_gap_mm"] = v["std"]
        return pd.DataFrame(data)

    def summary(self) -> str:
        """The results table in the paper's form, as plain text."""
        from .summary import results_table

        return results_table(self)

    def __repr__(self) -> str:
        return f"<StudyResult {self.study.name!r}: {self.study.samples} rotors, seed {self.study.seed}, modes {list(self.statistics)}>"


def run_study(
    study,
    *,
    samples: int | None = None,
    seed: int | None = None,
    chunk_size: int | None = None,
    workers: int = 1,
    engine: str = "auto",
    threads: int | None = None,
    progress: bool = False,
) -> StudyResult:
    """Run the Monte Carlo docking study and compute its statistics.

    Parameters
    ----------
    study : Study, path or dict
        A study object, the path of a study file, or study contents as a dict
        (relative rig paths then resolve against the working directory).
    samples, seed : int, optional
        Override the study's number of rotors and seed. A study without a seed
        gets a fresh one, recorded in the result.
    chunk_size : int, optional
        Rotors per chunk (memory bound); never changes the numbers.
    workers : int
        Worker processes; never changes the numbers.
    engine : ``"auto"``, ``"numpy"`` or ``"numba"``
        ``auto`` uses the compiled kernel where it applies.
    threads : int, optional
        Threads of the compiled kernel in a single process (default: all of
        numba's; worker processes run one thread each); never changes the numbers.
    progress : bool
        Show a progress bar (tqdm, on stderr).
    """
    if isinstance(study, (str, Path)):
        study = load_study(study)
    elif isinstance(study, dict):
        study = study_from_dict(study)
    study = study.with_overrides(samples=samples, seed=seed)
    study, seed_source = study.resolved_seed()
    if seed is not None:
        seed_source = "override"
    chunk = int(chunk_size or study.chunk_size)
    used_engine = resolve_engine(study.options, engine, study.rig)
    used_threads = resolve_threads(used_engine, workers, threads)

    started = _dt.datetime.now(_dt.UTC)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=study.samples, unit="rotor", unit_scale=True, desc=study.name, file=sys.stderr, leave=False)
    try:
        samples_out = monte_carlo(
            study.rig, study.scenario, study.modes, study.compensation, study.options,
            samples=study.samples, seed=study.seed, chunk_size=chunk, workers=workers,
            engine=engine, threads=used_threads, progress=bar.update if bar is not None else None,
        )
    finally:
        if bar is not None:
            bar.close()
    t_sim = time.perf_counter() - t0
    stats = mode_statistics(
        samples_out, threshold=study.threshold, confidence=study.confidence, upper=study.upper,
        reference="none", labels={m.name: m.label for m in study.modes},
    )
    wall = time.perf_counter() - t0
    provenance = {
        "versions": package_versions(),
        "platform": platform.platform(),
        "study_file": study.path,
        "study_sha256": study.sha256,
        "rig_file": os.path.normpath(study.rig.source) if study.rig.source else None,
        "rig_sha256": study.rig.sha256,
        "seed": study.seed,
        "seed_source": seed_source,
        "samples": study.samples,
        "rng": {
            "bit_generator": "PCG64",
            "seeding": "SeedSequence(seed, spawn_key=(block,))",
            "block_rotors": RNG_BLOCK,
            "draw_order": ["x_F", "y_F", "z_F", "alpha_F", "beta_F", "gamma_F", *study.rig.drives.sources],
        },
        "engine": used_engine,
        "chunk_size": chunk,
        "workers": workers,
        "threads": used_threads,
        "started_utc": started.isoformat(timespec="seconds"),
        "simulation_time_s": round(t_sim, 4),
        "wall_time_s": round(wall, 4),
    }
    return StudyResult(study=study, samples=samples_out, statistics=stats, provenance=provenance)
