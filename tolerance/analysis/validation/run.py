"""Experiment-vs-simulation validation (paper Section 5; methods §9): :func:`run_validation`.

Measured dockings (:mod:`tolerance.study.measurements`, Eq. 18 → the indexes) are
compared per group (compensation mode) with a Monte Carlo run of the same study:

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

from pathlib import Path

import numpy as np

from ...errors import ArgumentError, DataFileError, StudyFileError
from ...simulation.execution import ExecutionOptions
from ...study.measurements import Measurements, load_measurements
from ...study.spec import Study
from ...study.study_file import load_study
from ..accuracy import run_study
from ..provenance import Clock, provenance
from .comparison import compare
from .result import ValidationResult
from .simulated import Simulation

__all__ = ["run_validation", "check_same_model"]


def run_validation(study, measurements, *, simulation: Simulation | None = None, samples: int | None = None,
                   seed: int | None = None, command: list[str] | None = None,
                   execution: ExecutionOptions | None = None) -> ValidationResult:
    """Validate a study's simulation against measured dockings.

    ``study`` is a study (path or object); ``measurements`` a measurement file or
    loaded :class:`~tolerance.study.measurements.Measurements`. ``simulation`` is
    the simulated side of the same study — ``Simulation.from_folder(load_run(dir))``
    for a results folder of ``tolerance run``; if omitted, the study's Monte Carlo is
    run now (``samples``/``seed`` override it), as ``run_study`` runs it with ``execution``
    (:class:`~tolerance.simulation.execution.ExecutionOptions`: its ``progress(n)`` follows
    the rotors, ``max_memory`` bounds it).
    """
    execution = ExecutionOptions.of(execution)
    clock = Clock()
    if isinstance(study, (str, Path)):
        study = load_study(study)
    where = Path(study.path or "<study>")
    if simulation is not None:
        name = simulation.results["study"]["name"]
        if name != study.name:
            raise DataFileError(f"{simulation.source}: the simulation is of study {name!r}, not {study.name!r}")
        if samples is not None or seed is not None:
            name, value = ("samples", samples) if samples is not None else ("seed", seed)
            raise ArgumentError(name, value, "sets up a simulation run now; it cannot be combined with a given "
                                "simulation (whose rotors and seed are fixed)")
        check_same_model(simulation, study)
        sim = simulation
    else:
        sim = Simulation.from_result(run_study(study, samples=samples, seed=seed, execution=execution,
                                               keep_samples=True))
    ref = study.validation.reference_group
    if ref not in sim.results["modes"] and "decline" in study.validation.criteria:
        raise StudyFileError(where, "validation.reference_group",
                             f"not a mode of the simulation ({', '.join(sim.results['modes'])}); got \"{ref}\"")
    if isinstance(measurements, Measurements):
        meas = measurements
    else:
        meas = load_measurements(measurements, n_points=study.scenario.circle.n_points,
                                 groups=list(sim.results["modes"]))
    measured = {g: meas.group(g) for g in meas.groups}
    comparison = compare(measured, sim, study.validation, threshold=study.threshold, where=meas.path)
    prov = provenance(
        study, clock, command=command,
        measurements_file=meas.path, measurements_sha256=meas.sha256,
        simulation=sim.source, simulation_seed=sim.results["seed"], simulation_samples=sim.results["samples"],
    )
    return ValidationResult(study, meas, sim, comparison, prov)


def check_same_model(sim: Simulation, study: Study) -> None:
    """The simulation must be of this study's model: same threshold, gap model, gains,
    static-error scale, scenario, measuring circle and rig file."""
    run_dir, results = sim.source, sim.results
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
    ran = sim.study
    if ran is None:
        raise DataFileError(f"{run_dir}: the simulation must come with the resolved study it ran")
    a, b = ran.scenario, study.scenario
    want.update({
        "scenario.nominal_joints": (tuple(np.round(a.nominal_q, 12)), tuple(np.round(b.nominal_q, 12))),
        "scenario.standoff_mm": (a.standoff, b.standoff),
        "scenario.fixed_part_scatter": ((a.sigma_position, a.sigma_tilt, a.sigma_roll),
                                        (b.sigma_position, b.sigma_tilt, b.sigma_roll)),
        "scenario.measuring_circle.phase": (a.circle.phase, b.circle.phase),
    })
    # the keys as a study file spells them (results.json stores the gains under "model")
    study_key = {"model.kappa": "compensation.kappa", "model.lambda": "compensation.lambda",
                 "model.exclude_beta": "compensation.exclude_beta", "model.static_scale": "errors.static_scale"}
    source = f"the study {study.path}" + (f" with {', '.join(study.override_labels)}" if study.override_labels else "")
    for key, (got, expect) in want.items():
        if got != expect:
            raise DataFileError(
                f"{run_dir}: the simulation was run with {study_key.get(key, key)} = {got!r}, {source} has "
                f"{expect!r}; run the study again or validate without --simulation"
            )


