"""The result of a validation: frozen, with summary(), to_frame() and to_dict()."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ...quantities import INDEXES, index_field
from ...study.measurements import Measurements
from ...study.spec import Study
from .simulated import Simulation

__all__ = ["ValidationResult"]


@dataclass(frozen=True, eq=False)
class ValidationResult:
    """Measured groups compared with the simulation, and the verdicts of the criteria.

    ``comparison`` is ``{"groups": {group: entry}, "verdicts": [verdict], "verdict": str,
    "observations": dict}`` (docs/validation.md); ``verdict`` is ``"pass"``, ``"fail"`` or
    ``"not shown"``.
    """

    study: Study
    measurements: Measurements
    simulation: Simulation
    comparison: dict
    provenance: dict = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        """The overall verdict: ``"pass"``, ``"fail"`` or ``"not shown"``."""
        return self.comparison["verdict"]

    @property
    def passed(self) -> bool:
        """Whether the overall verdict is a pass (neither failed nor not shown)."""
        return self.verdict == "pass"

    def to_dict(self) -> dict:
        """The JSON-safe ``validation.json`` content (schema: docs/results-schema.md)."""
        from pathlib import Path

        s, m, sim = self.study, self.measurements, self.simulation
        return {
            "kind": "validation",
            "study": {"name": s.name, "title": s.title, "description": s.description},
            "threshold_mm": s.threshold,
            "settings": asdict(s.validation),
            "measurements": {
                "file": m.path, "sha256": m.sha256, "comments": list(m.comments), "points_per_docking": m.n_points,
                "dockings": int(len(m.dockings)), "groups": {g: int((m.dockings["group"] == g).sum()) for g in m.groups},
            },
            "simulation": {"source": sim.source, "samples": sim.results["samples"], "seed": sim.results["seed"],
                           "source_resolved": None if sim.source == "run" else str(Path(sim.source).resolve()),
                           "has_samples": sim.samples is not None,
                           "tests_not_computed": self.comparison.get("not_computed", {}),
                           "study_sha256": sim.results.get("provenance", {}).get("study_sha256"),
                           "max_gap_quantiles": sim.max_gap_quantiles(self.comparison["groups"])},
            "groups": self.comparison["groups"],
            "verdicts": self.comparison["verdicts"],
            "verdict": self.verdict,
            "observations": self.comparison["observations"],
            "provenance": self.provenance,
        }

    def to_frame(self):
        """One row per group and index (pandas)."""
        import pandas as pd

        rows = []
        for g, e in self.comparison["groups"].items():
            for key in INDEXES:
                v = e[index_field(key)]
                row = {"group": g, "index": key, "n": e["n"], "measured_mean_mm": v["measured"]["mean"],
                       "measured_ci_low_mm": v["measured"]["mean_ci"][0], "measured_ci_high_mm": v["measured"]["mean_ci"][1],
                       "measured_sd_mm": v["measured"]["std"], "simulated_mean_mm": v["simulated"]["mean"],
                       "deviation_pct": 100 * v["deviation_rate"],
                       "decline_measured_pct": v.get("decline_measured_pct"),
                       "decline_simulated_pct": v.get("decline_simulated_pct"),
                       "decline_deviation_pts": v.get("decline_deviation_pts")}
                if key == "max_gap":
                    q = e["qualified"]
                    row.update(qualified_rate=q["rate"], qualified_ci_low=q["ci"][0], qualified_ci_high=q["ci"][1],
                               qualified_lower_bound=q["bounds"][0], qualified_upper_bound=q["bounds"][1],
                               simulated_qualified_rate=e["simulated_qualified_rate"],
                               qualified_vs_simulated_p=e["qualified_vs_simulated"]["pvalue"])
                row["tests_from"] = v.get("tests_from")
                for t, r in v.get("tests", {}).items():
                    row[f"{t}_p"] = r["pvalue"]
                    if "pvalue_bounds" in r:  # bracketed by the streamed histogram: pvalue is the upper end
                        row[f"{t}_p_low"] = r["pvalue_bounds"][0]
                rows.append(row)
        return pd.DataFrame(rows)

    def summary(self):
        """Per-group table and the verdicts (:class:`~tolerance.summaries.Summary`)."""
        from ...summaries.validation import validation_summary

        return validation_summary(self.to_dict())
