"""What a command does after its work: render the report of the folder in place (a failed report
never costs the results), print the summary or, with -q, the folder, and choose the exit status."""

from __future__ import annotations

import sys

from ..errors import ToleranceError
from ..terminal import escape_controls

__all__ = ["path", "render_report", "report_failed", "finish", "INTERRUPTED"]

#: What a report that Ctrl-C stopped adds to the errors.
INTERRUPTED = "interrupted while rendering it"


def path(p) -> str:
    """A path as printed: one line, its control characters escaped (a name may hold an escape sequence)."""
    return escape_controls(p, keep="")


def render_report(args, out, errors: list[str]) -> None:
    """The report of the results folder ``out``, which is already in place (the results never wait
    on their report): a failure or an interrupt while rendering is added to ``errors``, never raised."""
    if not args.report:
        return
    from ..report.render import write_report

    try:
        write_report(out)
    except KeyboardInterrupt as exc:  # the results are saved: keep them, skip the report
        from ..simulation.lifeline import Terminated

        errors.append(f"{exc.word} while rendering it" if isinstance(exc, Terminated) else INTERRUPTED)
        args.report_status = exc.exit_status if isinstance(exc, Terminated) else 130
    except Exception as exc:  # the results must survive a failed report
        if args.debug:
            import traceback

            traceback.print_exc()
        errors.append(str(exc) if isinstance(exc, ToleranceError) else f"{type(exc).__name__}: {exc}")


def report_failed(args, out, errors) -> int:
    """One line: the report is missing, the results are kept, and how to render it again; the exit
    status is 1, or what :func:`render_report` set for a signal (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP)."""
    print(escape_controls(f"error: report not written ({errors[0]}); the results are saved in {out}/; "
                          f"re-render with: tolerance report {out}", keep=""), file=sys.stderr)
    return getattr(args, "report_status", 1)


def finish(args, out, result, errors: list[str], verdict: str, tail: str = "") -> int:
    """Print the summary (or, with -q, the folder and the verdict) and return the exit status:
    1 if the report failed, 3 with --check if the verdict is not a pass, else 0."""
    if args.quiet:
        print(path(out))
        print("VERDICT: " + verdict)
    else:
        print(result.summary())
        print(f"\nresults written to {path(out)}/{tail}")
    if errors:
        return report_failed(args, out, errors)
    return 3 if args.check and not result.passed else 0
