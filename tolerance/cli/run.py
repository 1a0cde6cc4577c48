"""``tolerance run STUDY``: a Monte Carlo docking-accuracy study and its results folder."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from ..terminal import escape_controls
from . import arguments, options
from .outcome import path, render_report, report_failed
from .prepare import compile_note, load_study, output_dir, rotor_total
from .progress import Bars, wanted

__all__ = ["register", "execute"]


def _sizes():
    p = options.parent()
    p.add_argument("--samples", type=arguments.samples_or_auto, metavar="N",
                   help="number of rotors, or auto: blocks until the study's [adaptive] rule holds (JCGM 101 7.9; "
                        "overrides the study)")
    return p


def _samples_file():
    p = options.parent()
    k = p.add_mutually_exclusive_group()
    k.add_argument("--keep-samples", dest="keep_samples", action="store_true", default=None,
                   help="write the per-rotor samples file, block by block (default: as the study's "
                        "output.samples_format; parquet if it is \"none\")")
    k.add_argument("--no-keep-samples", dest="keep_samples", action="store_false",
                   help="write no samples file: memory does not grow with --samples; the report draws its "
                        "histograms and distribution functions from the streamed counts")
    return p


def register(sub) -> None:
    execution = options.execution(
        workers="worker processes (numbers do not change)", workers_default=1,
        chunk_size="rotors per chunk (memory bound; numbers do not change)",
        threads="numba threads (default: all cores; numbers do not change)",
        engine="computation engine (default auto)",
        cluster="run on Dask: local[:N] starts N local workers; tcp://HOST:PORT, tls://HOST:PORT or a "
                "scheduler file reaches a running cluster (docs/cluster.md; numbers do not change)")
    r = sub.add_parser(
        "run", help="run a Monte Carlo docking study",
        description="Run a Monte Carlo docking-accuracy study and write its results folder.",
        parents=[options.output_folder("runs/<study>-<UTC time>", "results folder"), _sizes(), options.seed(),
                 execution, _samples_file(), options.study_changes(), options.memory(),
                 options.folder_outputs(quiet_help="print only the results folder")])
    r.add_argument("study", type=Path, help="study file (TOML)")
    r.set_defaults(func=execute)


def execute(args) -> int:
    from ..analysis.accuracy import run_study
    from ..results.output import assemble_folder
    from ..results.run_folder import write_run
    from ..results.samples_writer import check_disk, samples_file_bytes, samples_writer

    study = load_study(args)
    if args.keep_samples is not None and (study.samples_format == "none") == args.keep_samples:
        # recorded like --set, so that the resolved study.toml and the provenance say so
        args.set = [*args.set, f'output.samples_format="{"parquet" if args.keep_samples else "none"}"']
        study = load_study(args)
    total = rotor_total(study, args.samples)
    execution = options.execution_options(args)
    out = output_dir(args, study.name)
    compile_note(args, args.engine, study.options, study.rig)
    n = total  # an adaptive run: its cap
    check_disk(out.resolve().parent, samples_file_bytes(n, len(study.modes), study.samples_format),
               what=f"the samples file of {n:,} rotors in {len(study.modes)} modes")
    errors: list[str] = []
    with assemble_folder(out, force=args.force) as tmp:
        writer = samples_writer(tmp, study.samples_format, [m.name for m in study.modes])
        try:
            with Bars(wanted(args), study.name, total=total) as bars:
                result = run_study(
                    study, samples=args.samples, seed=args.seed, command=args.command_line,
                    execution=replace(execution, progress=bars.rotor_callback), on_block=bars.block_callback,
                    on_chunk=writer, reread=writer.read_back if writer is not None else None,
                    second_progress=bars.second_pass_callback,
                )
        finally:
            if writer is not None:
                writer.close()
        if result.adaptive is not None and result.adaptive.capped:
            from ..summaries.accuracy import adaptive_cap_warning

            print(escape_controls(adaptive_cap_warning(result.to_dict()), keep=""), file=sys.stderr)
        write_run(result, out, force=args.force, into=tmp)
    render_report(args, out, errors)  # the folder is in place: the results never wait on the report
    return _printed(args, out, result, errors)


def _printed(args, out, result, errors: list[str]) -> int:
    """The summary (or, with -q, the folder) and the exit status."""
    if errors:
        print(result.summary() if not args.quiet else path(out))
        return report_failed(args, out, errors)
    if args.quiet:
        print(path(out))
    else:
        print(result.summary())
        print(f"\nresults written to {path(out)}/ (wall time {result.provenance['wall_time_s']:.2f} s, seed {result.seed})")
    return 0
