"""``tolerance report RUN_DIR``: the report of a results folder, rendered again from its saved results."""

from __future__ import annotations

import sys
from pathlib import Path

from .outcome import path

__all__ = ["register", "execute"]


def register(sub) -> None:
    rp = sub.add_parser(
        "report", help="render the PDF report of a results folder",
        description="Re-render the report of a results folder of 'tolerance run', 'tolerance sensitivity', "
                    "'tolerance validate', 'tolerance allocate' or 'tolerance diff' from its saved results "
                    "(nothing is recomputed).",
    )
    rp.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                    help="results folder of 'tolerance run', 'sensitivity', 'validate', 'allocate' or 'diff'")
    rp.add_argument("--html", action="store_true", help="also write report.html (figures in figures/)")
    rp.add_argument("--no-pdf", dest="pdf", action="store_false", help="skip the PDF (with --html: HTML only)")
    rp.add_argument("--sensitivity", type=Path, metavar="SENS_DIR",
                    help="add the sensitivity section of a 'tolerance sensitivity' folder to an accuracy report")
    rp.add_argument("--validation", type=Path, metavar="VAL_DIR",
                    help="add the validation section of a 'tolerance validate' folder to an accuracy report")
    rp.set_defaults(func=execute)


def execute(args) -> int:
    from ..report.render import write_report

    if not args.pdf and not args.html:
        print("error: nothing to write: --no-pdf without --html", file=sys.stderr)
        return 2
    written = write_report(args.run_dir, html=args.html, pdf=args.pdf, sensitivity=args.sensitivity,
                           validation=args.validation)
    for kind in ("pdf", "html"):
        if kind in written:
            print(path(written[kind]))
    return 0
