"""Per-group comparison of measured dockings with the simulation (methods §9)."""

from __future__ import annotations

import numpy as np

from ...errors import DataFileError
from ...quantities import INDEXES, index_field
from ...statistics.indexes import decline_pct, describe
from .bounds import decline_difference_interval, deviation_interval, fieller_ratio_interval
from .criteria import NOT_SHOWN, criteria_verdicts, overall, verdict
from .observations import observations
from .simulated import Simulation
from .streamed import streamed_tests
from .tests import qualified_rate, qualified_vs_simulated, two_sample_tests

__all__ = ["compare", "not_computed", "KS_EXACT_MAX", "TESTS_FROM_SAMPLES", "TESTS_FROM_STREAMED"]

#: ``tests_from`` of an index entry: the tests used the per-rotor samples, or the streamed statistics.
TESTS_FROM_SAMPLES, TESTS_FROM_STREAMED = "samples", "streamed statistics"
#: scipy's ``ks_2samp`` takes the exact distribution of D when neither sample is larger (its ``MAX_AUTO_N``);
#: from a histogram this tool computes the asymptotic one only, so below it KS needs the samples.
KS_EXACT_MAX = 10_000


def not_computed(sim: Simulation) -> dict[str, str]:
    """The tests of methods §9.4 that cannot be computed against ``sim``, each with why (none with samples)."""
    if sim.samples is not None:
        return {}
    out = {"anderson": "it needs the pooled ranks of the per-rotor samples"}
    if sim.counts is None:
        out["ks"] = sim.counts_problem or "the run has no distribution data"
    elif sim.results["samples"] <= KS_EXACT_MAX:
        out["ks"] = (f"the run has {sim.results['samples']:,} rotors, and at {KS_EXACT_MAX:,} or fewer its p-value is "
                     "that of the exact distribution, computed from the samples only")
    return out


def _check_criteria(criteria, sim: Simulation, missing: dict[str, str]) -> None:
    """A criterion the simulation's data cannot decide is refused before anything is computed."""
    for crit in criteria:
        if crit in missing:
            raise DataFileError(f"criterion {crit!r} cannot be decided against the run at {sim.source}, which kept "
                                f"no per-rotor samples: {missing[crit]}; run the study again with --keep-samples")


def compare(measured: dict, sim: Simulation, spec, *, threshold: float, where: str = "measurements") -> dict:
    """Per-group comparison and verdicts.

    Parameters
    ----------
    measured : dict
        ``{group: (max(Δ) per docking, σ(Δ) per docking)}`` (mm).
    sim : Simulation
    spec : the study's validation settings (``Study.validation``)
    where : str
        The measurement file, named in error messages.
    """
    ref = spec.reference_group
    res_modes = sim.results["modes"]
    need_ref = "decline" in spec.criteria
    if need_ref and ref not in measured:
        raise DataFileError(f"{where}: the decline criterion needs measurements of the reference group {ref!r}; "
                            f"the file has groups {', '.join(measured)}")
    if ref not in res_modes and need_ref:
        raise DataFileError(f"the simulation has no mode {ref!r} (the reference group of the decline criterion)")
    missing = not_computed(sim)
    if "ks" not in missing and sim.counts is not None:
        absent = [g for g in measured if not set(INDEXES) <= set(sim.counts.get(g, {}))]
        if absent:
            missing["ks"] = f"its distributions.json.gz has no counts of mode {', '.join(absent)}"
    _check_criteria(spec.criteria, sim, missing)
    groups = {}
    for g, (xmax, xstd) in measured.items():
        if g not in res_modes:
            raise DataFileError(f"{where}: group {g!r} is not a mode of the simulation ({', '.join(res_modes)})")
        if len(xmax) < 2:
            raise DataFileError(f"{where}: group {g!r} has {len(xmax)} docking; the statistics need at least 2")
        q = qualified_rate(np.asarray(xmax), threshold, spec.confidence)
        entry = {"n": int(len(xmax)), "label": res_modes[g].get("label", g), "qualified": q,
                 "simulated_qualified_rate": res_modes[g]["qualified_rate"],
                 "qualified_vs_simulated": qualified_vs_simulated(q["count"], q["n"], res_modes[g]["qualified_count"],
                                                                  sim.results["samples"], spec.alpha)}
        for key in INDEXES:
            jkey = index_field(key)
            x = np.asarray(xmax if key == "max_gap" else xstd, dtype=float)
            s = describe(x, confidence=spec.confidence).to_dict()
            sm = res_modes[g][jkey]["mean"]
            e = {"measured": s,
                 "simulated": {k: res_modes[g][jkey][k] for k in ("mean", "mean_ci", "std", "p50", "upper")},
                 "deviation_rate": abs(s["mean"] - sm) / sm,
                 "deviation_interval": list(deviation_interval(s["mean_ci"], sm))}
            if ref in measured and g != ref and ref in res_modes:
                xr = np.asarray(measured[ref][0] if key == "max_gap" else measured[ref][1], dtype=float)
                de = decline_pct(float(np.mean(xr)), s["mean"])
                ds = decline_pct(res_modes[ref][jkey]["mean"], sm)
                ratio = fieller_ratio_interval(x, xr, spec.confidence)
                e.update(decline_measured_pct=de, decline_simulated_pct=ds, decline_deviation_pts=abs(de - ds),
                         decline_measured_interval=[100 * (1 - ratio[1]), 100 * (1 - ratio[0])],
                         decline_deviation_interval=list(decline_difference_interval(ratio, ds)))
            if sim.samples is not None:
                e["tests"] = two_sample_tests(x, np.asarray(sim.samples[g][key], dtype=float), spec.equivalence_margin)
                e["tests_from"] = TESTS_FROM_SAMPLES
            else:
                counts = None if "ks" in missing else sim.counts[g][key]
                e["tests"] = streamed_tests(x, res_modes[g][jkey], counts, spec.equivalence_margin)
                e["tests_from"] = TESTS_FROM_STREAMED
            entry[key + "_mm"] = e
        groups[g] = entry
    verdicts = criteria_verdicts(groups, spec, ref)
    if not verdicts:  # nothing was tested: nothing is shown
        verdicts.append(verdict("none", "—", "—", float("nan"), float("nan"), NOT_SHOWN))
    result = overall(verdicts)
    return {"groups": groups, "verdicts": verdicts, "verdict": result,
            "observations": observations(groups, result, spec.alpha), "not_computed": missing}
