"""``tolerance sensitivity STUDY``: Sobol or Morris indices of a study's ``[sensitivity]`` table."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from . import arguments, options
from .outcome import path, render_report, report_failed
from .prepare import compile_note, load_study, output_dir
from .progress import Bars, wanted

__all__ = ["register", "execute"]


def _design():
    p = options.parent()
    p.add_argument("--method", choices=("sobol", "morris"), help="method (default: the study's)")
    return p


def _sizes():
    p = options.parent()
    p.add_argument("--samples", type=arguments.positive_int, metavar="N",
                   help="Sobol base samples (a power of two) or Morris trajectories (overrides the study)")
    return p


def _printing():
    p = options.parent()
    p.add_argument("--top", type=arguments.positive_int, default=8, metavar="K",
                   help="contributors printed per output (default 8)")
    return p


def register(sub) -> None:
    execution = options.execution(
        workers="processes that dock the design's rows and run the SALib analyses (default: the machine's "
                "cores, at most one per analysis; 1 with --cluster; numbers do not change)",
        threads="numba threads when one process docks the rows (--workers 1; default: all cores; numbers "
                "do not change)",
        engine="engine that docks the design's rows (default auto: the compiled one where it applies)",
        cluster="run the rows and the analyses on Dask: local[:N] starts N local workers; tcp://HOST:PORT, "
                "tls://HOST:PORT or a scheduler file reaches a running cluster (docs/cluster.md; numbers "
                "do not change)")
    sp = sub.add_parser(
        "sensitivity", help="Sobol or Morris sensitivity of the gaps to the D-H parameter errors",
        description="Global sensitivity analysis (SALib) of a study's [sensitivity] table: indices, intervals, "
                    "convergence, linear contributions; writes sensitivity.json, a ranked CSV and report.pdf.",
        parents=[_design(), options.output_folder("runs/<study>-<method>-<UTC time>"), _sizes(), options.seed(),
                 execution, _printing(), options.study_changes(), options.memory(),
                 options.folder_outputs(quiet_help="print only the output folder", bars="progress bars")])
    sp.add_argument("study", type=Path, help="study file with a [sensitivity] table (TOML)")
    sp.set_defaults(func=execute)


def execute(args) -> int:
    from ..analysis.sensitivity.design import setup
    from ..analysis.sensitivity.run import run_sensitivity
    from ..results.sensitivity_folder import write_sensitivity
    from ..study.overrides import refuse_drawn_overrides

    su = setup(load_study(args), method=args.method, samples=args.samples, seed=args.seed)  # validate first
    refuse_drawn_overrides(args.set, {i.alias for i in su.inputs} | {i.name for i in su.inputs})
    # with --cluster, --workers other than 1 is refused (one line) before any work
    machine = 1 if args.cluster is not None else max(1, min(os.cpu_count() or 1, len(su.modes) * len(su.outputs)))
    execution = options.execution_options(args, workers=machine)
    out = output_dir(args, f"{su.study.name}-{su.method}")
    compile_note(args, args.engine, su.study.options, su.study.rig)
    with Bars(wanted(args), su.study.name) as bars:
        result = run_sensitivity(su, command=args.command_line,
                                 execution=replace(execution, progress=bars.stage_callback))
    errors: list[str] = []
    write_sensitivity(result, out, force=args.force)
    render_report(args, out, errors)
    print(path(out) if args.quiet else result.summary(top=args.top))
    if not args.quiet:
        print(f"\nresults written to {path(out)}/ (wall time {result.timing['total']:.1f} s, seed {result.setup.seed})")
    return report_failed(args, out, errors) if errors else 0
