"""The value types of the command line's options: each turns one word into a value or refuses it
in the words the study files and the Python API use (``must be a whole number ≥ 2 and ≤ …``).

argparse calls them; a refusal (:class:`argparse.ArgumentTypeError`) becomes its usage error,
``tolerance run: error: argument --samples: …``, with exit status 2. The limits are those of
:mod:`tolerance.limits`, where they are defined.
"""

from __future__ import annotations

import argparse

from ..errors import ArgumentError
from ..limits import RUN_SAMPLES, TARGETS, Count
from ..quantities import check_seed

__all__ = ["shown", "whole", "positive_int", "bounded", "count", "samples", "samples_or_auto", "AUTO", "seed",
           "size", "cluster", "rates", "fraction", "key_value"]

#: ``--samples auto``: the adaptive procedure chooses the number of rotors (methods §6.6).
AUTO = "auto"


def shown(text) -> str:
    """An argument as echoed in a message: quoted with escapes, cut after 40 characters."""
    text = str(text)
    return repr(text[:40]) + ("…" if len(text) > 40 else "")


def whole(text: str) -> int:
    try:
        return int(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number; got {shown(text)}") from None


def positive_int(text: str) -> int:
    value = whole(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number ≥ 1; got {shown(value)[1:-1]}")
    return value


def bounded(limit: Count):
    """A whole number 1 … ``limit.hi`` (``limit.why`` says why the bound)."""
    def parse(text: str) -> int:
        value = positive_int(text)
        if value > limit.hi:
            raise argparse.ArgumentTypeError(f"must be a whole number ≥ 1 and ≤ {limit.hi:_} ({limit.why}); got {value}")
        return value

    return parse


def count(limit: Count):
    """A whole number within ``limit`` (:mod:`tolerance.limits`), refused in the words the study file
    and the Python API use for it: ``must be a whole number ≥ 100 and ≤ 10_000_000 (…); got 10000001``."""
    def parse(text: str) -> int:
        try:
            value = whole(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"{limit.rule}; got {shown(text)}") from None
        if not limit.holds(value):
            raise argparse.ArgumentTypeError(f"{limit.rule}; got {shown(value)[1:-1]}")
        return value

    return parse


def samples(text: str) -> int:
    """Rotors of a run (the study files' limit of study.samples, docs/study-files.md#ranges)."""
    value = whole(text)
    if not RUN_SAMPLES.holds(value):
        raise argparse.ArgumentTypeError(f"{RUN_SAMPLES.rule}; got {shown(value)[1:-1]}")
    return value


def samples_or_auto(text: str) -> int | str:
    if text.strip().lower() == AUTO:
        return AUTO
    try:
        return samples(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"must be a whole number ≥ 2 and ≤ {RUN_SAMPLES.hi:_}, or auto (the study's [adaptive] rule, "
            f"docs/study-files.md#adaptive); got {shown(text)}") from None


def seed(text: str) -> int:
    try:
        return check_seed(int(text.replace("_", "")))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number in 0..2**63-1; got {shown(text)}") from None


def size(text: str) -> int:
    from ..simulation.memory import parse_size

    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def cluster(text: str):
    from ..simulation.backends import parse_cluster

    try:
        return parse_cluster(text)
    except ArgumentError as exc:
        raise argparse.ArgumentTypeError(f"{shown(exc.value)}: {exc.reason}") from None


def rates(text: str) -> tuple[float, ...]:
    """Target rates of a trade-off: in (0, 1), distinct, at most :data:`~tolerance.limits.TARGETS`."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be rates in (0, 1) separated by commas; got {shown(text)}") from None
    if not values or not all(0 < v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"must be rates in (0, 1) separated by commas; got {shown(text)}")
    problem = TARGETS.problem(values)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return values


def fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1); got {shown(text)}") from None
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1); got {shown(text)[1:-1]}")
    return value


def key_value(text: str) -> str:
    """One ``--set`` argument: ``KEY=VALUE`` as one word (``--set compensation.kappa 0.9`` would
    leave ``0.9`` to argparse as an unrecognised argument, with no hint)."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(
            f"write KEY=VALUE as one argument, without spaces around '=' "
            f"(e.g. --set compensation.kappa=0.9); got {shown(text)}")
    return text
