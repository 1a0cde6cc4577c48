"""The command line's parser: ``tolerance [--version] [--debug] COMMAND …``, one subcommand per
module of this package, registered in the order ``tolerance --help`` lists them."""

from __future__ import annotations

import argparse

from .. import __version__
from . import allocate, diff, report, run, sensitivity, validate

__all__ = ["build_parser", "COMMANDS"]

#: The command modules, in the order of ``tolerance --help``; each has ``register(sub)`` and ``execute(args)``.
COMMANDS = (run, sensitivity, validate, allocate, diff, report)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tolerance",
        description="Statistical tolerance analysis of multi-DOF docking equipment.",
    )
    p.add_argument("--version", action="version", version=f"tolerance {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for command in COMMANDS:
        command.register(sub)
    return p
