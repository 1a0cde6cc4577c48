"""``tolerance validate STUDY --measurements FILE``: measured dockings against the study's simulation."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import ToleranceError
from . import arguments, options
from .outcome import finish, render_report
from .prepare import compile_note, load_study, output_dir, rotor_total
from .progress import Bars, wanted

__all__ = ["register", "execute"]


def _sources():
    p = options.parent()
    p.add_argument("--measurements", type=Path, required=True, metavar="FILE", help="measured points (CSV or Parquet)")
    p.add_argument("--simulation", type=Path, metavar="RUN_DIR",
                   help="results folder of 'tolerance run' of the same study (default: simulate now)")
    return p


def _sizes():
    p = options.parent()
    p.add_argument("--samples", type=arguments.samples, metavar="N",
                   help="rotors of a simulation run now (overrides the study)")
    return p


def _check():
    p = options.parent()
    p.add_argument("--check", action="store_true",
                   help="exit with status 3 unless the verdict is a pass (a criterion fails or is not shown)")
    return p


def register(sub) -> None:
    vp = sub.add_parser(
        "validate", help="validate a simulation against CMM measurements of real dockings",
        description="Compare measured dockings (CMM points, Eq. 18) per group with the study's simulation: "
                    "deviation and decline rates, qualified rates, KS/AD/Welch/TOST tests; per criterion pass, fail "
                    "or not shown (the data show neither).",
        parents=[_sources(), options.output_folder("runs/<study>-validation-<UTC time>"), _sizes(),
                 options.seed("seed of a simulation run now (overrides the study)"), _check(),
                 options.study_changes(), options.memory(),
                 options.folder_outputs(quiet_help="print only the output folder and the verdict")])
    vp.add_argument("study", type=Path, help="study file (TOML) with the [validation] criteria")
    vp.set_defaults(func=execute)


def _refuse_output_in_simulation(args) -> None:
    """-o must not be, hold or lie inside the simulation folder the validation reads."""
    if args.simulation is not None and args.output is not None:
        sim, target = args.simulation.resolve(), args.output.resolve()
        if target == sim or sim in target.parents or target in sim.parents:
            raise ToleranceError(f"{args.output}: is, holds or lies inside the simulation folder {args.simulation} "
                                 "this validation reads; choose another -o")


def execute(args) -> int:
    from ..analysis.validation.run import run_validation
    from ..analysis.validation.simulated import Simulation
    from ..results.run_folder import load_run
    from ..results.validation_folder import write_validation
    from ..study.measurements import check_path

    study = load_study(args)
    check_path(args.measurements)
    _refuse_output_in_simulation(args)
    total = rotor_total(study, args.samples) if args.simulation is None else None
    execution = options.execution_options(args)
    out = output_dir(args, f"{study.name}-validation")
    simulation = Simulation.from_folder(load_run(args.simulation)) if args.simulation is not None else None
    if simulation is None:
        compile_note(args, "auto", study.options, study.rig)
    with Bars(wanted(args), study.name, total=total) as bars:
        result = run_validation(study, args.measurements, simulation=simulation, samples=args.samples,
                                seed=args.seed, command=args.command_line,
                                execution=replace(execution, progress=bars.rotor_callback))
    errors: list[str] = []
    write_validation(result, out, force=args.force)
    render_report(args, out, errors)
    return finish(args, out, result, errors, result.verdict)  # pass, fail or not shown; --check: 3 unless pass
