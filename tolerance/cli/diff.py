"""``tolerance diff RUN_A RUN_B``: two run folders compared rotor by rotor (B − A)."""

from __future__ import annotations

from pathlib import Path

from ..errors import ToleranceError
from . import arguments, options
from .outcome import path, render_report, report_failed
from .prepare import default_output, output_dir

__all__ = ["register", "execute"]


def _comparison():
    p = options.parent()
    p.add_argument("--confidence", type=arguments.fraction, metavar="C",
                   help="level of the intervals (default: run A's study's)")
    p.add_argument("--unpaired", action="store_true",
                   help="compare as independent samples (any seeds and sizes): Welch and Newcombe's independent intervals")
    p.add_argument("--pdf", dest="report", action="store_true", help="also write report.pdf")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the output folder")
    return p


def register(sub) -> None:
    dp = sub.add_parser(
        "diff", help="compare two run folders (B − A), paired on common random numbers",
        description="Compare two results folders of 'tolerance run' of one seed, rotor by rotor: per mode the mean "
                    "max(Δ) and σ(Δ) difference B − A with a paired t interval, the qualified-rate difference with "
                    "Newcombe's paired score interval and the discordant rotors, and what changed between the "
                    "resolved studies and rigs; writes diff.json (and report.pdf with --pdf).",
        parents=[options.output_folder("runs/<A>-vs-<B>-<UTC time>"), _comparison()])
    dp.add_argument("run_a", type=Path, metavar="RUN_A", help="results folder of 'tolerance run' (the baseline A)")
    dp.add_argument("run_b", type=Path, metavar="RUN_B", help="results folder of 'tolerance run' (the what-if B)")
    dp.set_defaults(func=execute)


def execute(args) -> int:
    from ..analysis.diff.compare import diff_runs
    from ..results.diff_folder import write_diff
    from ..results.run_folder import load_run

    a, b = load_run(args.run_a), load_run(args.run_b)  # two run folders first: that error is the one to see
    if args.output is not None:
        target = args.output.resolve()
        for run in (args.run_a, args.run_b):
            if target == run.resolve() or run.resolve() in target.parents:
                raise ToleranceError(f"{args.output}: is or lies inside the run folder {run} this diff reads; "
                                     "choose another -o")
    result = diff_runs(a, b, confidence=args.confidence, unpaired=args.unpaired, command=args.command_line)
    if args.output is None:
        names = [run.resolve().name[:96] for run in (args.run_a, args.run_b)]  # a name the file system can hold
        args.output = default_output(f"{names[0]}-vs-{names[1]}")
    out = output_dir(args, "diff")
    errors: list[str] = []
    write_diff(result, out, force=args.force)
    render_report(args, out, errors)
    print(path(out) if args.quiet else result.summary())
    if not args.quiet:
        print(f"\nresults written to {path(out)}/")
    return report_failed(args, out, errors) if errors else 0
