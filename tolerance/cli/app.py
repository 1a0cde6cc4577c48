"""The entry point :func:`main`: parse, run the command, and turn what goes wrong into one line
and an exit status (Ctrl-C, SIGTERM and SIGHUP clean up as Ctrl-C does)."""

from __future__ import annotations

import os
import sys

from ..errors import ArgumentError, ToleranceError
from .parser import build_parser

__all__ = ["main", "one_line", "OPTIONS"]

#: The command-line option of each keyword argument that an :class:`ArgumentError` can name.
OPTIONS = {"samples": "--samples", "seed": "--seed", "cluster": "--cluster", "workers": "--workers",
           "threads": "--threads", "engine": "--engine", "chunk_size": "--chunk-size", "max_memory": "--max-memory"}


def main(argv=None) -> int:
    """Entry point; returns the exit status."""
    from contextlib import ExitStack

    from ..simulation.lifeline import Terminated, signals_as_interrupt

    args = build_parser().parse_args(argv)
    args.command_line = ["tolerance", *(sys.argv[1:] if argv is None else argv)]
    try:
        with signals_as_interrupt(), ExitStack() as stack:  # SIGTERM, SIGHUP: the clean-up of Ctrl-C
            args.exit_stack = stack
            return args.func(args)
    except Terminated as exc:
        _quiet_teardown()
        print(f"{exc.word}; no results folder was written", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        _quiet_teardown()
        print("interrupted; no results folder was written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`): the results are written
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115
        except OSError:
            pass
        return 0
    except Exception as exc:  # every error is one line; the traceback only with --debug
        if args.debug:
            raise
        print(f"error: {one_line(_set_named(args, exc))}", file=sys.stderr)
        return 1


def _quiet_teardown() -> None:
    """After an interrupt has been cleaned up and said in one line, the objects it cut short (an
    LLVM module of a compile that was stopped half-way, say) may fail in their finalizers as the
    interpreter exits; Python reports that as "Exception ignored in …" with a traceback. Nothing
    in it is the user's to act on, so from here on such reports are dropped."""
    sys.unraisablehook = lambda unraisable: None


def _set_named(args, exc: BaseException) -> BaseException:
    """An error of the study file that a check after loading (e.g. of the [sensitivity] table)
    found in a value given with --set names that --set option, as the schema's errors do."""
    from ..errors import StudyFileError

    if not (isinstance(exc, StudyFileError) and getattr(args, "set", None) and exc.path == str(args.study)):
        return exc
    from ..study.overrides import SET_OPTION, attribute, parse_overrides

    try:
        fields = {o.label: o.field for o in parse_overrides(args.set, option=SET_OPTION) if o.file == "study"}
    except StudyFileError:
        return exc
    return attribute(exc, fields, note=False)


def one_line(exc: BaseException) -> str:
    """An exception as one line: the tool's own messages as they are (a bad argument named by its
    option), anything else with its type, a hint to --debug, and no raw control characters."""
    if isinstance(exc, ArgumentError) and exc.argument in OPTIONS:
        text = exc.as_option(OPTIONS[exc.argument])
    elif isinstance(exc, ToleranceError):
        text = str(exc)
    elif isinstance(exc, MemoryError):
        text = ("out of memory; use fewer rotors (--samples), a smaller --chunk-size or fewer --workers "
                "(run with --debug for the traceback)")
    else:
        text = f"{type(exc).__name__}: {exc} (unexpected; run with --debug for the traceback)"
    text = " ".join(text.split("\n"))
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
