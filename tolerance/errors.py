"""Exception family of ``tolerance``.

Every error a user can cause (a bad study file, a bad data file, a bad argument)
is a :class:`ToleranceError`; the command line prints its message on one line and
exits with status 1. The file-specific classes also inherit :class:`ValueError`.
"""

from __future__ import annotations

import math

__all__ = ["ToleranceError", "ArgumentError", "StudyFileError", "DataFileError", "OutputExistsError", "OutputError", "ReportError",
           "AllocationError", "InfeasibleRequirementError", "UnconfirmableRateError", "InverseKinematicsError", "PairingError",
           "ClusterError", "ClusterArgumentError", "AllocationArgumentError", "value_text"]


class ToleranceError(Exception):
    """Base class of the errors ``tolerance`` reports to its users."""


class ArgumentError(ToleranceError, ValueError):
    """A bad argument of a Python function, named as a Python caller wrote it:
    ``samples=1: must be ≥ 2 …``. ``argument`` is the keyword, ``value`` what was given and
    ``reason`` the rule; the command line names its own option instead (``--samples 1: …``)."""

    def __init__(self, argument: str, value, reason: str):
        self.argument = argument
        self.value = value
        self.reason = reason
        super().__init__(f"{argument}={value_text(value, repr)}: {reason}")

    def as_option(self, option: str) -> str:
        """The message as the command line says it, after its ``option`` (``--samples 1: …``)."""
        return f"{option} {value_text(self.value)}: {self.reason}"


def value_text(value, show=str) -> str:
    """``show(value)`` for a message; an integer too long for Python to write out (more than
    ``sys.get_int_max_str_digits()`` digits, e.g. a seed of 5,000 digits) as its number of digits."""
    try:
        return show(value)
    except ValueError:
        if isinstance(value, int):
            digits = math.floor(math.log10(abs(value))) + 1  # the float log may round up at 10**k − 1
            digits -= abs(value) < 10 ** (digits - 1)
            return f"(a whole number of {digits:,} digits)"
        return f"(a {type(value).__name__} too long to show)"


class StudyFileError(ToleranceError, ValueError):
    """A study or rig file is missing, unreadable or invalid.

    The message names the file, the field path, the rule and the value.
    """

    def __init__(self, path, field: str | None, message: str):
        self.path = str(path)
        self.field = field
        self.reason = message
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {message}")


class InverseKinematicsError(ToleranceError):
    """The Newton inverse kinematics of a rig did not converge for some target poses
    (neither reached nor at a least-squares stationary point; methods §2.4)."""


class DataFileError(ToleranceError, ValueError):
    """A measured-data file is missing, unreadable or invalid."""


class OutputExistsError(ToleranceError, FileExistsError):
    """An output folder exists already and ``force`` was not given."""


class OutputError(ToleranceError, OSError):
    """An output folder cannot be written: not writable, disk full, a broken path."""


class ReportError(ToleranceError):
    """A report could not be built: a missing value, file or template."""


class AllocationError(ToleranceError, ValueError):
    """A bad tolerance-allocation problem: an input, cost, requirement or model that
    cannot be used (:mod:`tolerance.allocation`). The message is one line and names
    the input or argument."""


class UnconfirmableRateError(AllocationError):
    """A rate that the given number of samples cannot confirm, even with every sample inside
    (:func:`tolerance.statistics.estimators.required_rate`): more samples are needed."""


class InfeasibleRequirementError(AllocationError):
    """No tolerances within the bounds meet the requirement.

    ``best`` is the best value reachable (the rate inside the limits, the output
    standard deviation, or the worst-case deviation, as ``measure`` says) with every
    design tolerance at its lower bound; ``limit`` is the value the requirement asks.
    """

    def __init__(self, message: str, *, measure: str, best: float, limit: float):
        self.measure = measure
        self.best = float(best)
        self.limit = float(limit)
        super().__init__(message)


class PairingError(ToleranceError, ValueError):
    """Two results cannot be compared as asked: a paired diff of runs whose rotors did not
    draw the same random numbers (other seeds, rig drives or random-number definition), or a
    run without per-rotor samples (``tolerance diff``)."""


class ClusterError(ToleranceError, ValueError):
    """A ``--cluster`` value that is not one of the allowed forms, a Dask cluster that cannot
    be started or reached (reported before any work), or one lost during a run
    (:mod:`tolerance.simulation.backends`, docs/cluster.md)."""


class ClusterArgumentError(ClusterError, ArgumentError):
    """A ``cluster=`` (``--cluster``), ``workers=`` or ``threads=`` value that a Dask cluster
    cannot take: both a :class:`ClusterError` and an :class:`ArgumentError`."""


class AllocationArgumentError(AllocationError, ArgumentError):
    """A bad argument of the allocation API (``allocate(samples=10**12)``, ``Input(tolerance="0.05")``):
    both an :class:`AllocationError` and an :class:`ArgumentError`. ``where`` (optional) names what the
    argument belongs to: ``input 'hub': tolerance='0.05': must be a number, not a string``."""

    def __init__(self, argument: str, value, reason: str, where: str | None = None):
        ArgumentError.__init__(self, argument, value, reason)
        self.where = where
        if where:
            self.args = (f"{where}: {self.args[0]}",)

    def __reduce__(self):  # a worker process sends it back pickled: rebuild it from its parts
        return type(self), (self.argument, self.value, self.reason, self.where)
