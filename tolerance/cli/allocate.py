"""``tolerance allocate STUDY``: the least-cost tolerances of a study's ``[allocation]`` table."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from ..limits import CRN_SAMPLES, VERIFY_SAMPLES
from . import arguments, options
from .outcome import finish, render_report
from .prepare import load_study, output_dir
from .progress import Bars, wanted

__all__ = ["register", "execute"]


def _sizes():
    p = options.parent()
    p.add_argument("--samples", type=arguments.count(CRN_SAMPLES), metavar="N",
                   help="CRN dockings of the optimiser (overrides the study)")
    p.add_argument("--verify-samples", type=arguments.count(VERIFY_SAMPLES), metavar="N",
                   help="fresh dockings of the verification (overrides the study)")
    return p


def _search():
    p = options.parent()
    p.add_argument("--targets", type=arguments.rates, metavar="R,R,...",
                   help="target qualified rates of the trade-off, e.g. 0.9,0.95,0.99 (overrides the study)")
    p.add_argument("--optimiser", choices=("surrogate", "engine"), default="surrogate",
                   help="what the optimiser evaluates: the linear-pose surrogate (default) or the docking engine")
    p.add_argument("--no-tradeoff", dest="tradeoff", action="store_false", help="skip the cost/target trade-off")
    return p


def _check():
    p = options.parent()
    p.add_argument("--check", action="store_true", help="exit with status 3 if the verification does not show the target")
    return p


def register(sub) -> None:
    execution = options.execution(
        workers="processes for the trade-off points and the verification (default: the machine's cores, at "
                "most 4; numbers do not change)",
        cluster="run the trade-off points and the verification on Dask: local[:N] starts N local workers; "
                "tcp://HOST:PORT, tls://HOST:PORT or a scheduler file reaches a running cluster "
                "(docs/cluster.md; excludes --workers; numbers do not change)")
    ap = sub.add_parser(
        "allocate", help="allocate D-H tolerances, drive grades and identification accuracy at least cost",
        description="Tolerance allocation of a study's [allocation] table: the least-cost tolerances that reach the "
                    "target qualified rate, verified by a fresh Monte Carlo; the uniform-scaling baseline; cost "
                    "against target for the trade-off modes; writes allocation.json, allocation.csv and report.pdf.",
        parents=[options.output_folder("runs/<study>-allocation-<UTC time>"), _sizes(), options.seed(), _search(),
                 execution, _check(), options.study_changes(), options.memory(),
                 options.folder_outputs(quiet_help="print only the output folder and the verdict",
                                        bars="progress bars")])
    ap.add_argument("study", type=Path, help="study file with an [allocation] table (TOML)")
    ap.set_defaults(func=execute)


def execute(args) -> int:
    from ..analysis.allocation.rig import rig_drawing, rig_model
    from ..analysis.allocation.rig_study import run_allocation
    from ..results.allocation_folder import write_allocation

    study = load_study(args)
    rig_drawing(study, *rig_model(study))  # the [allocation] table (and its drawing values) checked before any work
    # with --cluster: an error unless --workers is 1, as for `tolerance run`
    execution = options.execution_options(args, workers=1 if args.cluster is not None else
                                          max(1, min(os.cpu_count() or 1, 4)))
    out = output_dir(args, f"{study.name}-allocation")
    with Bars(wanted(args), study.name) as bars:
        result = run_allocation(study, samples=args.samples, seed=args.seed, targets=args.targets,
                                verify_samples=args.verify_samples, optimiser=args.optimiser, tradeoff=args.tradeoff,
                                command=args.command_line, execution=replace(execution, progress=bars.stage_callback))
    errors: list[str] = []
    write_allocation(result, out, force=args.force)
    render_report(args, out, errors)
    return finish(args, out, result, errors, "pass" if result.passed else "not shown",
                  f" (wall time {result.timing['total']:.1f} s, seed {result.seed})")
