"""What a command does before its work: read the study with its ``--set`` changes, claim the
output folder, count the rotors its progress bar goes to, and say when the engine compiles."""

from __future__ import annotations

import datetime as _dt
import sys
from pathlib import Path

from ..errors import ToleranceError

__all__ = ["load_study", "rotor_total", "output_dir", "default_output", "compile_note", "FOLDER_KIND"]

#: The kind of results folder each command writes (tolerance.results.output.KINDS).
FOLDER_KIND = {"run": "run", "sensitivity": "sensitivity", "validate": "validation", "allocate": "allocation",
               "diff": "diff"}


def load_study(args):
    """The study file of a command, with its --set overrides applied and validated."""
    from ..study.overrides import SET_OPTION, parse_overrides
    from ..study.study_file import load_study as load

    return load(args.study, overrides=parse_overrides(args.set, option=SET_OPTION))


def rotor_total(study, samples) -> int:
    """Rotors the progress bar counts to: the run's, or an adaptive run's cap (whose rule is
    checked here, before the output folder is claimed)."""
    study = study.with_overrides(samples=samples)
    if not study.auto:
        return study.samples
    from ..analysis.adaptive import plan_for

    return plan_for(study).cap_rotors


def default_output(name: str) -> Path:
    """``runs/<name>-<UTC time>``: where a command writes without -o."""
    return Path("runs") / f"{name}-{_dt.datetime.now(_dt.UTC).strftime('%Y%m%dT%H%M%SZ')}"


def output_dir(args, name: str):
    """The output folder (default runs/<name>-<UTC time>), claimed for this command before any
    work is done: refused at once if it holds an earlier result (without --force), a result of
    another kind (even with --force), anything else, is being written by another run, or is not
    writable."""
    from ..results.output import claim_output

    out = args.output if args.output is not None else default_output(name)
    kind = FOLDER_KIND[args.command]
    return args.exit_stack.enter_context(claim_output(out, force=args.force, kind=kind))


def compile_note(args, engine: str, options, rig) -> None:
    """Say so, once, when this run will compile the engine (instead of a bar that sits at 0 %)."""
    from ..simulation.engines import compile_pending, resolve_engine
    from ..simulation.kernel import aot

    aot.ANNOUNCE = not args.quiet  # a note when a run on numba's JIT saves the kernel at its end
    try:
        if not args.quiet and resolve_engine(options, engine, rig) == "numba" and compile_pending():
            print("note: compiling the docking engine once (about 20–40 s); later runs load it from the cache",
                  file=sys.stderr, flush=True)
    except ToleranceError:
        pass  # the run itself reports what is wrong with the engine
