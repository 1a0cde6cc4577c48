"""Experiment-vs-simulation validation (paper Section 5 / spec §9).

Measured dockings (:mod:`tolerance.measurements`, Eq. 18 → Eq. 4) are compared per
group (compensation mode) with a Monte Carlo run of the same study:

* measured mean of max(Δ) and σ(Δ) with its Student-t interval; deviation rate
  ``|mean_exp − mean_sim| / mean_sim``;
* decline rate of each group against the reference group (``none``), measured and
  simulated, and their difference in percentage points;
* qualified rate (max(Δ) ≤ threshold) with an exact Clopper–Pearson interval;
* two-sample Kolmogorov–Smirnov and k-sample Anderson–Darling tests against the
  simulated distribution (scipy), Welch's t-test, and a TOST equivalence test of the
  means at ±margin·mean_sim (statsmodels).

The acceptance criteria and their limits come from the study's ``[validation]``
table; each gives a pass/fail verdict with its numbers.
"""

from __future__ import annotations

import datetime as _dt
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DataFileError, StudyFileError, ToleranceError
from .io import VALIDATION_JSON
from .measurements import Measurements, load_measurements
from .statistics import decline_pct, describe
from .study import Study, load_study

__all__ = ["Simulation", "load_simulation", "simulate", "compare", "ValidationResult", "run_validation",
           "write_validation", "VALIDATION_JSON"]

_INDEX = {"max_gap": ("max_gap_mm", "max", "max(Δ)"), "std_gap": ("std_gap_mm", "std", "σ(Δ)")}
_NEEDS_SAMPLES = ("ks", "anderson", "welch", "equivalence")


@dataclass
class Simulation:
    """The simulated side: results.json content and (optionally) per-rotor samples."""

    results: dict
    samples: dict | None  #: {mode: {"max": (M,), "std": (M,)}} or None
    source: str  #: results folder, or "run" (simulated on the fly)
    run: object | None = None  #: the StudyResult when simulated on the fly


def load_simulation(run_dir) -> Simulation:
    """A Monte Carlo results folder written by ``tolerance run``."""
    from .report import load_run

    run = load_run(run_dir)
    samples = None
    if run.samples is not None:
        samples = {m: {"max": run.samples[f"{m}.max_gap_mm"].to_numpy(), "std": run.samples[f"{m}.std_gap_mm"].to_numpy()}
                   for m in run.results["modes"]}
    return Simulation(run.results, samples, str(Path(run_dir)))


def simulate(study: Study, *, samples: int | None = None, seed: int | None = None, progress: bool = False) -> Simulation:
    """Run the study's Monte Carlo now."""
    from .run import run_study

    res = run_study(study, samples=samples, seed=seed, progress=progress)
    return Simulation(res.to_dict(), {m: {"max": v["max"], "std": v["std"]} for m, v in res.samples.items()}, "run", res)


# --------------------------------------------------------------------------- statistics


def _tests(x: np.ndarray, y: np.ndarray, margin: float) -> dict:
    """Distribution and mean tests of measured ``x`` against simulated ``y``."""
    from scipy import stats
    from statsmodels.stats.weightstats import ttost_ind

    ks = stats.ks_2samp(x, y)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:  # SciPy ≥ 1.17 names the (default) midrank statistic with `variant`
            ad = stats.anderson_ksamp([x, y], variant="midrank")
        except TypeError:
            ad = stats.anderson_ksamp([x, y])
    capped = any("p-value" in str(w.message) for w in caught)
    welch = stats.ttest_ind(x, y, equal_var=False)
    m = float(np.mean(y))
    p, lower, upper = ttost_ind(x, y, -margin * m, margin * m, usevar="unequal")
    return {
        "ks": {"statistic": float(ks.statistic), "pvalue": float(ks.pvalue)},
        "anderson": {"statistic": float(ad.statistic), "pvalue": float(ad.pvalue),
                     "pvalue_capped": bool(capped), "note": "scipy caps this p-value to [0.001, 0.25]" if capped else ""},
        "welch": {"statistic": float(welch.statistic), "pvalue": float(welch.pvalue), "df": float(welch.df)},
        "equivalence": {"pvalue": float(p), "margin": margin, "low_mm": -margin * m, "high_mm": margin * m,
                        "t_lower": float(lower[0]), "t_upper": float(upper[0])},
    }


def _qualified(x: np.ndarray, threshold: float, confidence: float) -> dict:
    from statsmodels.stats.proportion import proportion_confint

    n = len(x)
    k = int(np.count_nonzero(x <= threshold))
    lo, hi = proportion_confint(k, n, alpha=1 - confidence, method="beta")  # Clopper–Pearson
    return {"count": k, "n": n, "rate": k / n, "ci": [float(lo), float(hi)], "method": "Clopper-Pearson"}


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
    for crit in spec.criteria:
        if crit in _NEEDS_SAMPLES and sim.samples is None:
            raise DataFileError(f"criterion {crit!r} needs the simulation's per-rotor samples, and the run at "
                                f"{sim.source} saved none (output.samples_format = \"none\")")
    groups = {}
    for g, (xmax, xstd) in measured.items():
        if g not in res_modes:
            raise DataFileError(f"{where}: group {g!r} is not a mode of the simulation ({', '.join(res_modes)})")
        if len(xmax) < 2:
            raise DataFileError(f"{where}: group {g!r} has {len(xmax)} docking; the statistics need at least 2")
        entry = {"n": int(len(xmax)), "label": res_modes[g].get("label", g),
                 "qualified": _qualified(np.asarray(xmax), threshold, spec.confidence),
                 "simulated_qualified_rate": res_modes[g]["qualified_rate"]}
        for key in ("max_gap", "std_gap"):
            jkey, skey, _ = _INDEX[key]
            x = np.asarray(xmax if key == "max_gap" else xstd, dtype=float)
            s = describe(x, confidence=spec.confidence).to_dict()
            sm = res_modes[g][jkey]["mean"]
            e = {"measured": s,
                 "simulated": {k: res_modes[g][jkey][k] for k in ("mean", "mean_ci", "std", "p50", "upper_95")},
                 "deviation_rate": abs(s["mean"] - sm) / sm}
            if ref in measured and g != ref and ref in res_modes:
                xr = np.asarray(measured[ref][0] if key == "max_gap" else measured[ref][1], dtype=float)
                de = decline_pct(float(np.mean(xr)), s["mean"])
                ds = decline_pct(res_modes[ref][jkey]["mean"], sm)
                e.update(decline_measured_pct=de, decline_simulated_pct=ds, decline_deviation_pts=abs(de - ds))
            if sim.samples is not None:
                e["tests"] = _tests(x, np.asarray(sim.samples[g][skey], dtype=float), spec.equivalence_margin)
            entry[key + "_mm"] = e
        groups[g] = entry
    verdicts = _verdicts(groups, spec, ref, threshold)
    if not verdicts:  # nothing was tested: that is no pass
        verdicts.append(_v("none", "—", "—", float("nan"), float("nan"), False,
                           "no criterion could be applied to these groups (e.g. only the reference group was measured)"))
    return {"groups": groups, "verdicts": verdicts, "passed": all(v["passed"] for v in verdicts)}


def _verdicts(groups: dict, spec, ref: str, threshold: float) -> list[dict]:
    out = []
    for g, e in groups.items():
        for key in spec.indexes:
            jkey, _, sym = _INDEX[key]
            v = e[jkey]
            for crit in spec.criteria:
                if crit == "deviation":
                    r = v["deviation_rate"]
                    out.append(_v(crit, g, key, r, spec.deviation_max, r < spec.deviation_max,
                                  f"mean {sym}: measured {v['measured']['mean']:.4f} mm vs simulated "
                                  f"{v['simulated']['mean']:.4f} mm, deviation {100 * r:.1f} % "
                                  f"(must be < {100 * spec.deviation_max:g} %)"))
                elif crit == "decline" and g != ref and "decline_deviation_pts" in v:
                    d = v["decline_deviation_pts"]
                    out.append(_v(crit, g, key, d, spec.decline_deviation_max_pts, d < spec.decline_deviation_max_pts,
                                  f"decline of mean {sym} vs {ref}: measured {v['decline_measured_pct']:.1f} %, "
                                  f"simulated {v['decline_simulated_pct']:.1f} %, difference {d:.1f} points "
                                  f"(must be < {spec.decline_deviation_max_pts:g})"))
                elif crit == "equivalence":
                    t = v["tests"]["equivalence"]
                    out.append(_v(crit, g, key, t["pvalue"], spec.alpha, t["pvalue"] < spec.alpha,
                                  f"TOST of mean {sym} within ±{100 * t['margin']:g} % of the simulated mean: "
                                  f"p = {t['pvalue']:.3g} (equivalent if < {spec.alpha:g})"))
                elif crit in ("ks", "anderson", "welch"):
                    t = v["tests"][crit]
                    name = {"ks": "Kolmogorov–Smirnov", "anderson": "Anderson–Darling", "welch": "Welch t"}[crit]
                    out.append(_v(crit, g, key, t["pvalue"], spec.alpha, t["pvalue"] >= spec.alpha,
                                  f"{name} test of {sym} against the simulation: p {_pv(t)} "
                                  f"(no evidence of a difference if ≥ {spec.alpha:g})"))
        if "qualified" in spec.criteria and g != ref and not spec.qualified_pooled:
            q = e["qualified"]
            out.append(_v("qualified", g, "max_gap", q["rate"], spec.qualified_rate_min, q["rate"] >= spec.qualified_rate_min,
                          f"qualified (max(Δ) ≤ {threshold:g} mm): {q['count']}/{q['n']} = {100 * q['rate']:.1f} % "
                          f"(Clopper–Pearson {100 * q['ci'][0]:.1f}–{100 * q['ci'][1]:.1f} %; "
                          f"required ≥ {100 * spec.qualified_rate_min:g} %)"))
    if "qualified" in spec.criteria and spec.qualified_pooled:
        comp = [g for g in groups if g != ref]
        if comp:
            k = sum(groups[g]["qualified"]["count"] for g in comp)
            n = sum(groups[g]["qualified"]["n"] for g in comp)
            from statsmodels.stats.proportion import proportion_confint

            lo, hi = proportion_confint(k, n, alpha=1 - spec.confidence, method="beta")
            out.append(_v("qualified", "+".join(comp), "max_gap", k / n, spec.qualified_rate_min,
                          k / n >= spec.qualified_rate_min,
                          f"qualified (max(Δ) ≤ {threshold:g} mm), pooled over {', '.join(comp)}: {k}/{n} = "
                          f"{100 * k / n:.1f} % (Clopper–Pearson {100 * lo:.1f}–{100 * hi:.1f} %; "
                          f"required ≥ {100 * spec.qualified_rate_min:g} %)"))
    return out


def _pv(t: dict) -> str:
    """``= p``, or ``≤ p`` / ``≥ p`` for a p-value scipy capped."""
    p = t["pvalue"]
    if t.get("pvalue_capped"):
        return f"{'≤' if p <= 0.001 else '≥'} {p:.3g} (capped)"
    return f"= {p:.3g}"


def _v(criterion, group, index, value, limit, passed, text) -> dict:
    return {"criterion": criterion, "group": group, "index": index, "value": float(value), "limit": float(limit),
            "passed": bool(passed), "text": text}


# --------------------------------------------------------------------------- run


@dataclass
class ValidationResult:
    study: Study
    measurements: Measurements
    simulation: Simulation
    comparison: dict
    provenance: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.comparison["passed"]

    def to_dict(self) -> dict:
        s, m, sim = self.study, self.measurements, self.simulation
        spec = s.validation
        return {
            "schema_version": 1,
            "kind": "validation",
            "study": {"name": s.name, "title": s.title, "description": s.description},
            "threshold_mm": s.threshold,
            "settings": spec.model_dump(),
            "measurements": {
                "file": m.path, "sha256": m.sha256, "comments": m.comments, "points_per_docking": m.n_points,
                "dockings": int(len(m.dockings)), "groups": {g: int((m.dockings["group"] == g).sum()) for g in m.groups},
            },
            "simulation": {"source": sim.source, "samples": sim.results["samples"], "seed": sim.results["seed"],
                           "source_resolved": None if sim.source == "run" else str(Path(sim.source).resolve()),
                           "has_samples": sim.samples is not None,
                           "study_sha256": sim.results.get("provenance", {}).get("study_sha256")},
            "groups": self.comparison["groups"],
            "verdicts": self.comparison["verdicts"],
            "passed": self.passed,
            "provenance": self.provenance,
        }

    def table(self):
        """One row per group and index (pandas)."""
        import pandas as pd

        rows = []
        for g, e in self.comparison["groups"].items():
            for key in ("max_gap", "std_gap"):
                v = e[key + "_mm"]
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
                               simulated_qualified_rate=e["simulated_qualified_rate"])
                for t, r in v.get("tests", {}).items():
                    row[f"{t}_p"] = r["pvalue"]
                rows.append(row)
        return pd.DataFrame(rows)

    def summary(self) -> str:
        s = self.study
        out = [f"{s.title}: validation against {self.measurements.path}",
               f"{len(self.measurements.dockings)} measured dockings in {len(self.comparison['groups'])} groups; "
               f"simulation: {self.simulation.results['samples']:,} rotors, seed {self.simulation.results['seed']} "
               f"({'run now' if self.simulation.source == 'run' else self.simulation.source})",
               "",
               f"{'group':<6} {'index':<7} {'n':>3} {'measured mean (CI) mm':>26} {'simulated':>10} {'dev.%':>6} "
               f"{'decl. exp/sim %':>16} {'qualified % (CP)':>18}"]
        for g, e in self.comparison["groups"].items():
            for key in ("max_gap", "std_gap"):
                v = e[key + "_mm"]
                m = v["measured"]
                dec = (f"{v['decline_measured_pct']:.1f}/{v['decline_simulated_pct']:.1f}"
                       if "decline_measured_pct" in v else "—")
                q = e["qualified"]
                qual = f"{100 * q['rate']:.1f} ({100 * q['ci'][0]:.1f}–{100 * q['ci'][1]:.1f})" if key == "max_gap" else ""
                out.append(f"{g:<6} {_INDEX[key][2]:<7} {e['n']:>3} "
                           f"{m['mean']:>9.4f} ({m['mean_ci'][0]:.4f}–{m['mean_ci'][1]:.4f}) "
                           f"{v['simulated']['mean']:>10.4f} {100 * v['deviation_rate']:>6.1f} {dec:>16} {qual:>18}")
        out.append("")
        for v in self.comparison["verdicts"]:
            out.append(f"{'PASS' if v['passed'] else 'FAIL'}  {v['criterion']:<11} {v['group']:<5} {v['text']}")
        n_fail = sum(not v["passed"] for v in self.comparison["verdicts"])
        out.append("")
        out.append("VERDICT: " + ("all criteria pass" if not n_fail else f"{n_fail} of {len(self.comparison['verdicts'])} criteria fail"))
        return "\n".join(out)


def run_validation(study, measurements, *, simulation=None, samples: int | None = None, seed: int | None = None,
                   progress: bool = False) -> ValidationResult:
    """Validate a study's simulation against a measurement file.

    ``simulation`` is a results folder of ``tolerance run`` of the same study; if
    omitted, the study's Monte Carlo is run now (``samples``/``seed`` override it).
    """
    from .run import package_versions

    t0 = time.perf_counter()
    started = _dt.datetime.now(_dt.UTC)
    if isinstance(study, (str, Path)):
        study = load_study(study)
    where = Path(study.path or "<study>")
    if simulation is not None:
        sim = load_simulation(simulation)
        name = sim.results["study"]["name"]
        if name != study.name:
            raise DataFileError(f"{simulation}: the simulation is of study {name!r}, not {study.name!r}")
        if samples is not None or seed is not None:
            raise ToleranceError("--samples and --seed set up a simulation run now; they cannot be combined with "
                                 "--simulation (whose rotors and seed are fixed)")
        _check_same_model(simulation, sim.results, study)
    else:
        sim = simulate(study, samples=samples, seed=seed, progress=progress)
    ref = study.validation.reference_group
    if ref not in sim.results["modes"] and "decline" in study.validation.criteria:
        raise StudyFileError(where, "validation.reference_group",
                             f"not a mode of the simulation ({', '.join(sim.results['modes'])}); got \"{ref}\"")
    meas = load_measurements(measurements, n_points=study.scenario.circle.n_points, groups=list(sim.results["modes"]))
    measured = {g: meas.group(g) for g in meas.groups}
    comparison = compare(measured, sim, study.validation, threshold=study.threshold, where=meas.path)
    provenance = {
        "versions": package_versions(),
        "study_file": study.path, "study_sha256": study.sha256,
        "measurements_file": meas.path, "measurements_sha256": meas.sha256,
        "simulation": sim.source, "simulation_seed": sim.results["seed"], "simulation_samples": sim.results["samples"],
        "started_utc": started.isoformat(timespec="seconds"),
        "wall_time_s": round(time.perf_counter() - t0, 4),
    }
    return ValidationResult(study, meas, sim, comparison, provenance)


def _check_same_model(run_dir, results: dict, study: Study) -> None:
    """The simulation folder must be of this study's model: same threshold, gap model,
    gains, static-error scale, measuring circle and rig file."""
    m = results.get("model", {})
    want = {
        "threshold_mm": (results.get("threshold_mm"), study.threshold),
        "model.gap": (m.get("gap"), study.options.gap),
        "model.pose_error": (m.get("pose_error"), study.options.pose_error),
        "model.kappa": (m.get("kappa"), study.compensation.kappa),
        "model.lambda": (m.get("lambda"), study.compensation.lam),
        "model.exclude_beta": (m.get("exclude_beta"), study.compensation.exclude_beta),
        "model.static_scale": (m.get("static_scale"), study.static_scale),
        "model.measuring_points": (m.get("measuring_points"), study.scenario.circle.n_points),
        "model.radius_mm": (m.get("radius_mm"), study.scenario.circle.radius),
        "provenance.rig_sha256": (results.get("provenance", {}).get("rig_sha256"), study.rig.sha256),
    }
    resolved = Path(run_dir) / "study.toml"
    if not resolved.is_file():
        raise DataFileError(f"{resolved}: not found; the simulation folder must hold the resolved study it ran")
    ran = load_study(resolved)
    a, b = ran.scenario, study.scenario
    want.update({
        "scenario.nominal_joints": (tuple(np.round(a.nominal_q, 12)), tuple(np.round(b.nominal_q, 12))),
        "scenario.standoff_mm": (a.standoff, b.standoff),
        "scenario.fixed_part_scatter": ((a.sigma_position, a.sigma_tilt, a.sigma_roll),
                                        (b.sigma_position, b.sigma_tilt, b.sigma_roll)),
        "scenario.measuring_circle.phase": (a.circle.phase, b.circle.phase),
    })
    for key, (got, expect) in want.items():
        if got != expect:
            raise DataFileError(
                f"{run_dir}: the simulation was run with {key} = {got!r}, the study {study.path} has {expect!r}; "
                "run the study again or validate without --simulation"
            )


def write_validation(result: ValidationResult, out_dir, *, force: bool = False, extra_files=None) -> Path:
    """Write a validation folder atomically: ``validation.json``, the comparison table,
    the per-docking gaps, the resolved study, and (if simulated now) the simulation run
    in ``simulation/``."""
    from .io import PROVENANCE, atomic_write_text, write_folder, write_inputs, write_json, write_run

    out = Path(out_dir)

    def fill(tmp: Path) -> None:
        write_json(tmp / VALIDATION_JSON, result.to_dict())
        write_json(tmp / PROVENANCE, result.provenance)
        sim = result.simulation
        cmd = "tolerance validate {study} --measurements " + str(Path(result.measurements.path).resolve())
        if sim.source != "run":
            cmd += f" --simulation {Path(sim.source).resolve()}"
        write_inputs(tmp, result.study, f"validation {out.name}", out, command=cmd,
                     what="the number of rotors and the seed of the simulation it compared with",
                     updates={"study.samples": sim.results["samples"], "study.seed": sim.results["seed"]})
        atomic_write_text(tmp / "validation_table.csv", result.table().to_csv(index=False, float_format="%.6g"))
        atomic_write_text(tmp / "dockings.csv", result.measurements.dockings.to_csv(index=False, float_format="%.10g"))
        if result.simulation.run is not None:
            write_run(result.simulation.run, tmp / "simulation", shown_as=out / "simulation")
        if extra_files is not None:
            extra_files(tmp)

    return write_folder(out, fill, force=force)
