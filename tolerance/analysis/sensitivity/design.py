"""A sensitivity run's setup and its design: SALib's sample on the unit hypercube, mapped to the inputs (methods §8.3)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import StudyFileError
from ...model.compensation import parse_mode
from ...study.spec import Study
from ...study.study_file import load_study
from ..provenance import choose_seed
from .inputs import UncertainInput, resolve_inputs

__all__ = ["SensitivitySetup", "setup", "salib_seed", "first_order_rows", "draw_rows", "sample"]


@dataclass(frozen=True)
class SensitivitySetup:
    """Everything a sensitivity run needs, resolved and validated."""

    study: Study
    method: str
    modes: tuple
    outputs: tuple[str, ...]
    inputs: tuple[UncertainInput, ...]
    design_size: int  #: Sobol: base samples N (a power of two); Morris: trajectories r
    second_order: bool
    bootstrap: int
    confidence: float
    fixed_part: str
    known_static: str
    levels: int
    seed: int
    seed_source: str

    @property
    def problem(self) -> dict:
        """SALib's problem on the unit hypercube (inputs mapped by :meth:`UncertainInput.ppf`)."""
        return {
            "num_vars": len(self.inputs),
            "names": [i.name for i in self.inputs],
            "bounds": [[0.0, 1.0]] * len(self.inputs),
        }

    @property
    def rows(self) -> int:
        d = len(self.inputs)
        if self.method == "sobol":
            return self.design_size * (2 * d + 2 if self.second_order else d + 2)
        return self.design_size * (d + 1)


def setup(study, *, method: str | None = None, samples: int | None = None, seed: int | None = None) -> SensitivitySetup:
    """Validate a study's ``[sensitivity]`` table (with command-line overrides)."""

    if isinstance(study, (str, Path)):
        study = load_study(study)
    where = Path(study.path or "<study>")
    spec = study.sensitivity
    if spec is None:
        raise StudyFileError(where, "sensitivity", "the study has no [sensitivity] table; see docs/sensitivity.md")
    method = method or spec.method
    if method not in ("sobol", "morris"):
        raise StudyFileError(where, "sensitivity.method", f'must be "sobol" or "morris"; got "{method}"')
    key = "samples" if method == "sobol" else "morris_trajectories"
    n = int(samples if samples is not None else (spec.samples if method == "sobol" else spec.morris_trajectories))
    src = "--samples" if samples is not None else f"sensitivity.{key}"
    if method == "sobol" and (n < 2 or n & (n - 1)):
        raise StudyFileError(
            where, src, f"Sobol sampling needs a power of two (e.g. {2 ** max(1, round(math.log2(max(n, 2))))}); got {n}"
        )
    if method == "sobol" and n < 16:
        raise StudyFileError(where, src, f"must be at least 16 base samples for Sobol indices; got {n}")
    if method == "morris" and n < 2:
        raise StudyFileError(where, src, f"Morris needs at least 2 trajectories; got {n}")
    if method == "morris" and spec.morris_levels % 2:
        raise StudyFileError(where, "sensitivity.morris_levels", f"must be even (Morris grid); got {spec.morris_levels}")
    inputs = resolve_inputs(study, spec)
    if len(inputs) < 2:
        raise StudyFileError(where, "sensitivity.inputs", f"needs at least 2 inputs; got {len(inputs)}")
    seed, seed_source = choose_seed(seed, spec.seed, "sensitivity", study.seed)
    return SensitivitySetup(
        study=study, method=method, modes=tuple(parse_mode(m) for m in spec.modes), outputs=tuple(spec.outputs),
        inputs=tuple(inputs), design_size=n, second_order=spec.second_order, bootstrap=spec.bootstrap,
        confidence=spec.confidence, fixed_part=spec.fixed_part, known_static=spec.known_static,
        levels=spec.morris_levels, seed=int(seed), seed_source=seed_source,
    )


def salib_seed(seed: int) -> int:
    """The seed handed to SALib: derived from the study seed and never 0 (SALib 1.6's
    Sobol analysis treats a seed of 0 as "no seed" and bootstraps unseeded)."""
    return int(np.random.SeedSequence(int(seed)).generate_state(1, np.uint32)[0]) | 1


def first_order_rows(n_base: int, d: int) -> np.ndarray:
    """Rows of a second-order Saltelli design that form the first-order design of its
    first ``n_base`` base samples (per base sample: A, AB_1..AB_D, B; BA dropped)."""
    step = 2 * d + 2
    per = np.r_[0 : d + 1, step - 1]
    return (np.arange(n_base)[:, None] * step + per).ravel()


def draw_rows(su: SensitivitySetup) -> np.ndarray:
    """Rows of the design that are draws of the inputs: for Sobol the rows A and B of each
    base sample (2N rows, the sample of the variance every index divides by), for Morris
    every row (each is a point of the grid). The almost-constant rule counts these (§8.6)."""
    if su.method != "sobol":
        return np.arange(su.rows)
    d = len(su.inputs)
    step = 2 * d + 2 if su.second_order else d + 2
    start = np.arange(su.design_size) * step
    return np.sort(np.r_[start, start + step - 1])


def sample(su: SensitivitySetup):
    """The design: ``(U, X)``, SALib's rows on the unit hypercube and the input values
    (internal units) they map to through each input's quantile function."""
    problem = su.problem
    if su.method == "sobol":
        from SALib.sample import sobol as sobol_sample

        U = sobol_sample.sample(problem, su.design_size, calc_second_order=su.second_order, scramble=True,
                                seed=salib_seed(su.seed))
    else:
        from SALib.sample import morris as morris_sample

        U = morris_sample.sample(problem, su.design_size, num_levels=su.levels, seed=salib_seed(su.seed))
    X = np.column_stack([inp.ppf(U[:, j], bounded=su.method == "morris") for j, inp in enumerate(su.inputs)])
    return U, X
