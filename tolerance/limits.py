"""The largest sizes a user may ask for, declared once (docs/study-files.md#limits).

Every size that sets how much work, memory or report layout a command takes has one rule
here: K of a mode ``II-K``, the rotors of a run, the CRN and verification dockings of an
allocation, the targets of a trade-off, the modes of a list, the worker processes, kernel
threads and rotors per chunk a run may ask for, the length of the free text a report prints
and the size of a TOML file. The study and rig schemas (:mod:`tolerance.study`), the command
line's argument types (:mod:`tolerance.cli.arguments`) and the Python functions
(:func:`~tolerance.model.compensation.parse_mode`, ``run_study``, ``allocate``, ``tradeoff``,
``verify``, ``run_allocation``, ``ExecutionOptions``) all check them with the rules below, so
that a value out of range reads the same whichever way it came::

    error: argument --samples: must be a whole number ≥ 100 and ≤ 10_000_000 (…); got 10000001
    error: study.toml: allocation.samples: must be a whole number ≥ 100 and ≤ 10_000_000 (…); got 10000001
    ArgumentError: samples=10000001: must be a whole number ≥ 100 and ≤ 10_000_000 (…)

Each limit says why it is where it is. The module imports nothing of the package but its
errors, so that every layer (model, study, analysis, command line) can use it.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

from .errors import ArgumentError

__all__ = ["Count", "Items", "Text", "ITERATIONS", "MODE_RULE", "RUN_SAMPLES", "CRN_SAMPLES", "VERIFY_SAMPLES",
           "TARGETS", "MODES", "WORKERS", "THREADS", "CHUNK_SIZE", "NAME", "TITLE", "DESCRIPTION", "NOTE", "PATH", "TOML_BYTES", "number", "shown"]


def number(n: int) -> str:
    """A limit as a message writes it: ``100``, ``10_000_000`` (as a study file or ``--samples`` may)."""
    return str(n) if abs(n) < 10**7 else f"{n:_}"


class _Shown:
    """A long sequence as a message shows it: its first items and how many there are."""

    def __init__(self, values: list):
        self.values = values

    def __repr__(self) -> str:
        return "[" + ", ".join(repr(v) for v in self.values[:3]) + f", … ({len(self.values):,} items)]"

    __str__ = __repr__


def _quoted(value) -> str:
    """A list item as a message quotes it: a string in double quotes (escaped, cut), a number as itself."""
    if isinstance(value, str):
        text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in value[:80])
        return f'"{text}{"…" if len(value) > 80 else ""}"'
    return repr(value)


def shown(values):
    """``values`` as an :class:`~tolerance.errors.ArgumentError` may quote them: itself if short, else
    its first items and its length (a list of 2,000 targets is not echoed in full)."""
    try:
        items = list(values)
    except TypeError:
        return values
    return values if len(items) <= 6 else _Shown(items)


@dataclass(frozen=True)
class Count:
    """A whole number ``lo`` … ``hi``; ``why`` says where the limits come from."""

    lo: int
    hi: int
    why: str

    @property
    def rule(self) -> str:
        """``must be a whole number ≥ 100 and ≤ 10_000_000 (why)``."""
        return f"must be a whole number ≥ {number(self.lo)} and ≤ {number(self.hi)} ({self.why})"

    def holds(self, value) -> bool:
        """A whole number (not a bool, float or string) within the limits."""
        if isinstance(value, bool):
            return False
        try:
            n = operator.index(value)
        except TypeError:
            return False
        return self.lo <= n <= self.hi

    def check(self, argument: str, value, error: type[ArgumentError] = ArgumentError) -> int:
        """``value`` as an int, or ``error(argument, value, rule)`` (``samples=0: must be …``)."""
        if not self.holds(value):
            raise error(argument, value, self.rule)
        return operator.index(value)


@dataclass(frozen=True)
class Items:
    """A list of at most ``longest`` distinct ``what``\\ s (``why``: where the limit comes from)."""

    longest: int
    what: str
    why: str

    @property
    def rule(self) -> str:
        return f"must be at most {self.longest} distinct {self.what}s ({self.why})"

    def problem(self, values) -> str | None:
        """What is wrong with ``values`` (too many, or one repeated), or None."""
        values = list(values)
        if len(values) > self.longest:
            return f"{self.rule}; got {len(values):,}"
        seen = []
        for v in values:
            if v in seen:
                return f"must not repeat a {self.what}; got {_quoted(v)} twice"
            seen.append(v)
        return None

    def check(self, argument: str, values, error: type[ArgumentError] = ArgumentError) -> tuple:
        """``values`` as a tuple, or ``error(argument, values, problem)``."""
        try:
            values = tuple(values)
        except TypeError:
            raise error(argument, values, f"must be a list of {self.what}s") from None
        problem = self.problem(values)
        if problem is not None:
            raise error(argument, shown(values), problem)
        return values


@dataclass(frozen=True)
class Text:
    """A free text of at most ``longest`` characters (``why``: where the text goes)."""

    longest: int
    why: str

    def problem(self, text: str) -> str | None:
        """``must be at most 200 characters (why); got 100,000``, or None."""
        if len(text) <= self.longest:
            return None
        return f"must be at most {self.longest:,} characters ({self.why}); got {len(text):,}"


# --------------------------------------------------------------------------- modes

#: K of a mode ``II-K``. The method II command converges geometrically: against II-100 it agrees to
#: 5e-13 mm from K = 5 at the principled gain λ = 1 and from K = 50 at the paper study's λ = 0.6
#: (measured on the paper rig); the paper uses K ≤ 3. Each iteration costs about one docking, and the
#: NumPy engine keeps every iteration's chain (about 900 B per rotor), so 100 bounds a mode at about
#: 100 dockings' work while leaving every useful K.
ITERATIONS = Count(1, 100, "method II iterations: the command converges to round-off well before 100")
#: The rule of a mode name (parse_mode, the study files' mode lists).
MODE_RULE = (f'must be "none", "I" or "II-K" with K = {ITERATIONS.lo} … {ITERATIONS.hi} method II iterations '
             "(the command converges to round-off well before 100)")
#: Modes of one list (compensation.modes, allocation.modes and tradeoff_modes, sensitivity.modes):
#: each mode is a column of every result and a section of the report, and a trade-off mode is one
#: allocation per target; the paper compares 5.
MODES = Items(20, "mode", "each is a column of the results and a section of the report")

# --------------------------------------------------------------------------- rotors and dockings

#: Rotors of a run (study.samples, --samples, run_study(samples=)). Statistics need two; the upper
#: limit keeps a run's block summaries and the counts of its samples file in range (whether the
#: rotors fit in memory is checked when the run starts).
RUN_SAMPLES = Count(2, 10**10, "statistics need two rotors")
#: CRN dockings (rows) of an allocation's optimiser (allocation.samples, allocate --samples,
#: allocate(samples=), run_allocation(samples=), crn_rate). The optimiser keeps its CRN rows in
#: memory (16 B per input and row: 61 inputs of the paper rig at 10⁷ rows take 10 GB) and
#: evaluates all of them at every step; fewer than 100 rows resolve no rate finer than 1 %.
CRN_SAMPLES = Count(100, 10**7, "the optimiser holds its CRN rows in memory and evaluates them at every step")
#: Fresh dockings (rows) of an allocation's verification (allocation.verify_samples,
#: --verify-samples, verify_samples=, verify(samples=)). They are streamed in blocks, so the limit
#: is time: 10⁸ rows resolve a rate to about ±2·10⁻⁵; fewer than 1,000 rows confirm no rate above
#: 0.996 at 95 % (the Wilson lower end with every row inside).
VERIFY_SAMPLES = Count(1000, 10**8, "fewer confirm no rate above 0.996; 10⁸ resolve a rate to ±2·10⁻⁵")
#: Targets of a trade-off (allocation.tradeoff_targets, --targets, run_allocation(targets=),
#: tradeoff(targets=)): each is one allocation (about 10 s on the paper rig) per trade-off mode,
#: and 20 points draw the cost curve at 0.5 % spacing from 0.90 to 0.995.
TARGETS = Items(20, "target", "each is one allocation per trade-off mode")

# --------------------------------------------------------------------------- where a run executes
#
# How a run executes (:class:`~tolerance.simulation.execution.ExecutionOptions`, --workers,
# --threads, --chunk-size): none of them changes a number; the limits keep a mistyped value from
# starting thousands of processes or threads, or one chunk from taking the machine's memory.

#: Worker processes of this machine (workers=, --workers, the N of --cluster local:N).
WORKERS = Count(1, 256, "processes")
#: Compiled-kernel threads of one process (threads=, --threads).
THREADS = Count(1, 1024, "threads")
#: Rotors per chunk (output.chunk_size, chunk_size=, --chunk-size): a chunk's arrays are in memory at once.
CHUNK_SIZE = Count(1, 10**7, "the study files' limit of output.chunk_size")

# --------------------------------------------------------------------------- free text and files
#
# Free text a report lays out (Deliver 2 of issue 20: layout time grows faster than the text),
# checked when a study or rig file is read; the report shortens anything longer that reaches it.

#: Names (study.name, rig.name, joints, drives, selectors, parameters, a reference group): they
#: label table rows, file names and folder names.
NAME = Text(100, "names label tables, files and folders")
#: Titles (study.title, rig.title): one heading line of the report.
TITLE = Text(200, "a title is one heading line of the report")
#: A study's description: one paragraph of the report.
DESCRIPTION = Text(4000, "the report lays it out as one paragraph")
#: Notes (allocation.cost_note, rig.reference): one sentence or two, printed with the summary and the report.
NOTE = Text(1000, "a note is printed with the summary and the report")
#: A path in a file (study.rig): PATH_MAX of Linux.
PATH = Text(4096, "the longest path Linux opens")
#: Bytes of a study or rig file: the shipped ones take under 10 KiB; 16 MiB keeps a mistaken file
#: (a log, a data dump) from being read whole.
TOML_BYTES = 16 * 2**20
