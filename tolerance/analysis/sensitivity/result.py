"""The result of a sensitivity run: frozen, with summary(), to_frame() and to_dict()."""

from __future__ import annotations

from dataclasses import dataclass, field

from ...quantities import OUTPUTS
from .design import SensitivitySetup
from .inputs import is_length

__all__ = ["SensitivityResult"]


@dataclass(frozen=True, eq=False)
class SensitivityResult:
    """Indices per mode and output, the linear shares, the timing and the provenance.

    ``indices`` is ``{mode: {output: entry}}`` with the entries of
    docs/sensitivity.md (``ranking`` of the inputs, convergence, S2, the noise floor and the
    reliability of the output).
    """

    setup: SensitivitySetup
    indices: dict  #: {mode: {output: {...}}}
    linear: dict
    timing: dict
    provenance: dict = field(default_factory=dict)
    outside_limits: dict = field(default_factory=dict)  #: {mode: design rows whose NC command leaves the joint limits}

    def to_dict(self) -> dict:
        """The JSON-safe ``sensitivity.json`` content (schema: docs/results-schema.md)."""
        su = self.setup
        return {
            "kind": "sensitivity",
            "method": su.method,
            "study": {"name": su.study.name, "title": su.study.title, "description": su.study.description},
            "samples": su.design_size,
            "rows": su.rows,
            "seed": su.seed,
            "second_order": su.second_order if su.method == "sobol" else None,
            "levels": su.levels if su.method == "morris" else None,
            "bootstrap": su.bootstrap,
            "confidence": su.confidence,
            "fixed_part": su.fixed_part,
            "known_static": su.known_static,
            "threshold_mm": su.study.threshold,
            "model": {"gap": su.study.options.gap, "pose_error": su.study.options.pose_error,
                      "kappa": su.study.compensation.kappa, "lambda": su.study.compensation.lam,
                      "static_scale": su.study.static_scale},
            "inputs": [
                {"name": i.name, "alias": i.alias, "kind": i.kind, "distribution": i.distribution,
                 "tolerance": i.tolerance, "tolerance_unit": "mm" if is_length(i) else "rad",
                 "k": i.k, "std": i.std, "given_as": i.describe()}
                for i in su.inputs
            ],
            "outputs": {o: {"label": OUTPUTS[o][0], "unit": OUTPUTS[o][1]} for o in su.outputs},
            "modes": self.indices,
            "rows_outside_joint_limits": self.outside_limits,
            "timing_s": self.timing,
            "provenance": self.provenance,
        }

    def to_frame(self):
        """Ranked table (pandas): one row per mode, output and input, by total index
        (Sobol) or μ* (Morris), with intervals, the linear share and whether the output's
        indices are reliable (methods §8.6)."""
        import pandas as pd

        rows = []
        for mode, per in self.indices.items():
            for out, r in per.items():
                if r.get("constant"):
                    continue
                for rank, e in enumerate(r["ranking"], start=1):
                    rows.append({"mode": mode, "output": out, "rank": rank, **e,
                                 "reliable": r["reliability"]["reliable"]})
        return pd.DataFrame(rows)

    def summary(self, top: int = 8):
        """The top contributors per mode and output (:class:`~tolerance.summaries.Summary`)."""
        from ...summaries.sensitivity import sensitivity_summary

        return sensitivity_summary(self.to_dict(), top=top)
