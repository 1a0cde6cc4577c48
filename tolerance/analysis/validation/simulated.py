"""The simulated side of a validation: a run's results and (optionally) its per-rotor samples."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import DataFileError
from ...results.distributions import counts_quantiles
from ...results.validation_folder import QUANTILE_POINTS

__all__ = ["Simulation"]


@dataclass(frozen=True, eq=False)
class Simulation:
    """``results`` is ``results.json`` content; ``samples`` ``{mode: {"max_gap": (M,),
    "std_gap": (M,)}}`` or None; ``source`` the results folder, or ``"run"`` when
    simulated for the validation (then ``run`` is the StudyResult); ``study`` the
    resolved study the folder's run used (to check it is the same model); ``counts`` the streamed
    fine histograms ``{mode: {index: SeriesCounts}}`` of a folder without samples, or None (then
    ``counts_problem`` says why, for a folder without samples)."""

    results: dict
    samples: dict | None
    source: str
    run: object | None = None
    study: object | None = None
    counts: dict | None = None
    counts_problem: str | None = None

    @classmethod
    def from_folder(cls, folder) -> Simulation:
        """From a loaded run folder (:class:`tolerance.results.run_folder.RunFolder`). Without samples, its
        ``distributions.json.gz`` is read; a missing or unreadable one leaves ``counts`` None and says why."""
        samples = folder.per_rotor()
        counts = problem = None
        if samples is None:
            if folder.distributions_file is None:
                problem = "the folder has no distributions.json.gz (it was written before the file existed)"
            else:
                try:
                    counts = folder.distributions
                except DataFileError as exc:
                    problem = f"its distribution data cannot be used ({exc})"
        return cls(folder.results, samples, str(folder.path), None, folder.study, counts, problem)

    @classmethod
    def from_result(cls, result) -> Simulation:
        """From a :class:`~tolerance.analysis.accuracy.StudyResult` simulated now."""
        samples = {m: {i: v[i] for i in ("max_gap", "std_gap")} for m, v in result.per_rotor.items()}
        return cls(result.to_dict(), samples, "run", result, result.study)

    def max_gap_quantiles(self, groups) -> dict[str, list[float]] | None:
        """``{group: quantiles}`` of the simulated max(Δ) of each group the simulation has, at the
        probabilities (i + ½)/:data:`QUANTILE_POINTS`: numpy's linear quantiles of the samples, else
        read from the streamed histograms; None with neither."""
        prob = (np.arange(QUANTILE_POINTS) + 0.5) / QUANTILE_POINTS
        if self.samples is not None:
            got = {g: np.quantile(np.asarray(self.samples[g]["max_gap"]), prob) for g in groups if g in self.samples}
        elif self.counts is not None:
            got = {g: counts_quantiles(self.counts[g]["max_gap"], prob) for g in groups if g in self.counts}
        else:
            return None
        return {g: [float(v) for v in q] for g, q in got.items()}
