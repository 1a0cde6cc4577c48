"""The options several commands share, as argparse parent parsers (``parents=[…]``).

A command's parser is made of parents in the order its ``--help`` lists them: its own (in its
module) and these shared ones: the output folder (``-o``), the seed, the execution options
(``--workers``, ``--chunk-size``, ``--threads``, ``--engine``, ``--cluster``, which map onto
:class:`~tolerance.simulation.execution.ExecutionOptions` by :func:`execution_options`), the
study changes (``--set``), the memory limit (``--max-memory``) and the options of a command that
writes a folder (``--force``, ``--no-report``, ``--progress``, ``-q``). Where a command says
something of its own about a shared option, the parent takes that help text.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..limits import CHUNK_SIZE, THREADS, WORKERS
from . import arguments

__all__ = ["parent", "output_folder", "seed", "execution", "study_changes", "memory", "folder_outputs",
           "execution_options", "SEED_HELP"]

#: The help of --seed where it overrides the study's seed.
SEED_HELP = "random seed (overrides the study)"


def parent() -> argparse.ArgumentParser:
    """An empty parent parser (no -h of its own)."""
    return argparse.ArgumentParser(add_help=False)


def output_folder(default: str, what: str = "output folder") -> argparse.ArgumentParser:
    """``-o DIR``: the folder a command writes (``default``: its name when not given)."""
    p = parent()
    p.add_argument("-o", "--output", type=Path, metavar="DIR", help=f"{what} (default {default})")
    return p


def seed(help: str = SEED_HELP) -> argparse.ArgumentParser:
    p = parent()
    p.add_argument("--seed", type=arguments.seed, metavar="S", help=help)
    return p


def execution(*, workers: str | None = None, workers_default: int | None = None, chunk_size: str | None = None,
              threads: str | None = None, engine: str | None = None, cluster: str | None = None
              ) -> argparse.ArgumentParser:
    """The execution options a command has, each given by its help text (None: not an option of
    the command), in this order: ``--workers``, ``--chunk-size``, ``--threads``, ``--engine``,
    ``--cluster``."""
    p = parent()
    if workers is not None:
        p.add_argument("--workers", type=arguments.bounded(WORKERS), default=workers_default, metavar="W", help=workers)
    if chunk_size is not None:
        p.add_argument("--chunk-size", type=arguments.bounded(CHUNK_SIZE), metavar="R", help=chunk_size)
    if threads is not None:
        p.add_argument("--threads", type=arguments.bounded(THREADS), metavar="T", help=threads)
    if engine is not None:
        p.add_argument("--engine", choices=("auto", "numpy", "numba"), default="auto", help=engine)
    if cluster is not None:
        p.add_argument("--cluster", type=arguments.cluster, metavar="C", help=cluster)
    return p


def study_changes() -> argparse.ArgumentParser:
    """``--set KEY=VALUE``, repeatable (docs/study-files.md#set)."""
    p = parent()
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=arguments.key_value,
                   help="change a study value (compensation.kappa=0.8) or, after rig., a value of its rig "
                        "(rig.links.Z.static_errors.da_mm=0.02; in a sensitivity study, not one of its inputs); "
                        "repeatable; the value is TOML (docs/study-files.md#set)")
    return p


def memory() -> argparse.ArgumentParser:
    p = parent()
    p.add_argument("--max-memory", type=arguments.size, metavar="SIZE",
                   help="refuse a run that would need more memory, e.g. 8G (default: 80 %% of the available memory)")
    return p


def folder_outputs(*, quiet_help: str, bars: str = "the progress bar") -> argparse.ArgumentParser:
    """--force, --no-report, --progress/--no-progress and -q, as every command that computes a folder has them."""
    p = parent()
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.add_argument("--no-report", dest="report", action="store_false", help="do not write report.pdf")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None, help=f"always show {bars}")
    g.add_argument("--no-progress", dest="progress", action="store_false", help=f"never show {bars}")
    p.add_argument("-q", "--quiet", action="store_true", help=quiet_help)
    return p


def execution_options(args, *, workers: int | None = None):
    """The :class:`~tolerance.simulation.execution.ExecutionOptions` of a command's options (those
    it has; ``workers``: the command's choice when --workers is not given), checked now, before
    any work (an :class:`~tolerance.errors.ArgumentError` names the option)."""
    from ..simulation.execution import ExecutionOptions

    given = getattr(args, "workers", None)
    return ExecutionOptions(
        engine=getattr(args, "engine", "auto"), threads=getattr(args, "threads", None),
        workers=given if given is not None else (workers or 1), chunk_size=getattr(args, "chunk_size", None),
        cluster=getattr(args, "cluster", None), max_memory=getattr(args, "max_memory", None))
