"""Shared helpers for the strict TOML schemas of rig and study files.

Schemas are pydantic models that forbid unknown keys and coerce nothing
(``strict=True``: a string is never read as a number). Every number is finite and in
a documented range (:func:`bounded`, :func:`check_keyed`), so that the rule lives in
the schema. Validation errors are turned into one
:class:`~tolerance.errors.StudyFileError` that names the file, the field path, the
rule and the offending value, on one line.
"""

from __future__ import annotations

import math
import os
import re
import stat
import sys
import tomllib
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, WrapValidator
from pydantic_core import PydanticCustomError

from ..errors import StudyFileError
from ..limits import TOML_BYTES
from ..quantities import UNITS

#: Tags of discriminated unions; pydantic puts them in error locations, we drop them.
TAGS: set[str] = set()

# --------------------------------------------------------------------------- ranges
#
# The physical ranges shared by rig and study files (docs/rig-files.md, docs/study-files.md).

#: |length| of a geometric dimension (D-H d and a, joint values and limits, CMM coordinates), mm: 100 m.
MAX_LENGTH_MM = 1e5
#: |angle| of a geometric angle (D-H θ, α, β, joint values and limits, phase), degree.
MAX_ANGLE_DEG = 360.0
#: |stand-off| of a docking step (a study's standoff_mm, a measurement file's standoff column), mm.
MAX_STANDOFF_MM = 1000.0
#: |static error|, |drive precision|, |tolerance| of a length, mm.
MAX_ERROR_MM = 10.0
#: |static error|, |drive precision|, |tolerance| of an angle, degree.
MAX_ERROR_DEG = 1.0

#: Geometric values by kind, in internal units (mm, rad): (lower, upper).
GEOMETRY = {"length": (-MAX_LENGTH_MM, MAX_LENGTH_MM),
            "angle": (-math.radians(MAX_ANGLE_DEG), math.radians(MAX_ANGLE_DEG))}
#: Small errors by kind, in internal units.
ERROR = {"length": (-MAX_ERROR_MM, MAX_ERROR_MM),
         "angle": (-math.radians(MAX_ERROR_DEG), math.radians(MAX_ERROR_DEG))}

#: pydantic's type errors, in the words of a TOML file (no Python class names).
_TYPE_TEXT = {
    "model_type": "must be a table",
    "dict_type": "must be a table",
    "list_type": "must be an array",
    "float_type": "must be a number",
    "int_type": "must be a whole number (an integer)",
    "string_type": "must be a string",
    "bool_type": "must be true or false",
}
_RANGE_TYPES = {"finite_number", "greater_than", "greater_than_equal", "less_than", "less_than_equal"}


class Strict(BaseModel):
    """Base model: unknown keys are errors, no type coercion, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def fmt_number(x) -> str:
    """A bound as the reader would type it: ``10000``, ``0.5``, ``1e10``, ``0.0174533``."""
    x = float(x) if not isinstance(x, int) else x
    if isinstance(x, int):
        return str(x) if abs(x) < 10**7 else f"{x:_}"
    if x.is_integer() and abs(x) < 1e7:
        return str(int(x))
    if abs(x) >= 1e7 and float(f"1e{round(math.log10(abs(x)))}") == abs(x):
        return ("-" if x < 0 else "") + f"1e{round(math.log10(abs(x)))}"
    return f"{x:.6g}"


def range_text(*, ge=None, gt=None, le=None, lt=None, unit: str | None = None) -> str:
    """``must be > 0 and ≤ 10000 (mm)``."""
    parts = []
    if gt is not None:
        parts.append(f"> {fmt_number(gt)}")
    if ge is not None:
        parts.append(f"≥ {fmt_number(ge)}")
    if lt is not None:
        parts.append(f"< {fmt_number(lt)}")
    if le is not None:
        parts.append(f"≤ {fmt_number(le)}")
    if len(parts) == 1:  # one-sided: the other side is not infinity (``must be finite and ≥ 0``, not "≥ 0; got inf")
        parts.insert(0, "finite")
    text = "must be " + " and ".join(parts) if parts else "must be a finite number"
    return text + (f" ({unit})" if unit else "")


def bounded(*, ge=None, gt=None, le=None, lt=None, unit: str | None = None, integer: bool = False,
            text: str | None = None):
    """A strict, finite number (or whole number) in a range, as a pydantic type.

    The range is in the schema (``Field`` bounds, ``allow_inf_nan=False``, so it shows in
    the JSON schema too); a value outside it, NaN or ±inf, is one ``range`` error whose
    message states the whole range: ``must be > 0 and ≤ 10000 (mm)``.
    """
    rule = text or range_text(ge=ge, gt=gt, le=le, lt=lt, unit=unit)
    bounds = {k: v for k, v in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)) if v is not None}

    def check(value, handler):
        try:
            return handler(value)
        except ValidationError as exc:
            huge = isinstance(value, int) and not isinstance(value, bool)  # an integer too large for a float
            if exc.errors()[0]["type"] in _RANGE_TYPES or huge:
                raise PydanticCustomError("range", "{rule}", {"rule": rule}) from None
            raise

    if integer:
        return Annotated[int, Field(**bounds, description=rule), WrapValidator(check)]
    return Annotated[float, Field(**bounds, allow_inf_nan=False, description=rule), WrapValidator(check)]


def text(limit, **field):
    """A string of at most ``limit.longest`` characters (a :class:`~tolerance.limits.Text`), as a pydantic
    type; ``field`` are further :class:`~pydantic.Field` constraints (``min_length``, ``pattern``). A longer
    one is one error that states its length and the limit: ``must be at most 200 characters (…); got 100,000``."""

    def check(value, handler):
        problem = limit.problem(value) if isinstance(value, str) else None
        if problem is not None:  # before the pattern: its length is what is wrong
            raise ValueError(problem)
        return handler(value)

    return Annotated[str, Field(**field), WrapValidator(check)]


def in_range(value, lo: float, hi: float) -> bool:
    """``lo ≤ value ≤ hi`` for a finite number (NaN and ±inf are not)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return (isinstance(value, int) or math.isfinite(value)) and lo <= value <= hi


def check_keyed(values: dict, limits: dict[str, tuple[float, float]]) -> dict:
    """Range check of a table whose keys carry their unit (``da_mm``, ``Z_mm``, ``beta_deg``).

    ``limits`` maps a kind (``"length"``, ``"angle"``) to (lower, upper) in mm or rad; each
    value is checked in the unit its key names. A key without a known unit is left to the
    loader, which reports it. A bad value is a ``range`` error that names its key.
    """
    for key, value in values.items():
        _, _, unit = key.rpartition("_")
        if unit not in UNITS or UNITS[unit][0] not in limits:
            continue
        kind, factor = UNITS[unit]
        lo, hi = (float(f"{b / factor:.12g}") for b in limits[kind])  # 3600 arcsec, not 3599.9999999999995
        if not in_range(value, lo, hi):
            raise PydanticCustomError("range", "{rule}",
                                      {"rule": range_text(ge=lo, le=hi, unit=unit), "key": key, "value": value})
    return values


def keyed(limits: dict[str, tuple[float, float]]):
    """A ``{key_<unit>: number}`` table type whose values are finite and within ``limits`` (see :func:`check_keyed`)."""

    def check(value, handler):
        if isinstance(value, dict):  # integers first: one too large for a float is out of range, not "not a number"
            check_keyed({k: v for k, v in value.items() if isinstance(v, int) and not isinstance(v, bool)}, limits)
        return check_keyed(handler(value), limits)

    return Annotated[dict[str, float], WrapValidator(check)]


# --------------------------------------------------------------------------- messages


def printable(text, limit: int = 80) -> str:
    """``text`` for a one-line message: control and other non-printable characters
    escaped (``\\x00``, ``\\n``), cut after ``limit`` characters."""
    text = str(text)
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit + 1])
    return out[:limit] + "…" if len(text) > limit or len(out) > limit else out


def _describe(value) -> str:
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, str):
        return f'"{printable(value)}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return printable(repr(value))  # numbers (nan, inf, 1e+300), arrays, dates


def field_path(loc) -> str:
    """``('links', 2, 'a_mm')`` → ``links[2].a_mm`` (non-printable characters escaped)."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + printable(part)
    return out


#: The largest whole number a study or rig file holds: study.seed, at most 2**63 − 1.
HUGE_NUMBER_TEXT = ("no value of a study or rig file has so many (the largest, study.seed, must be a whole number in "
                    "0..2**63-1)")


def huge_integer(text: str) -> tuple[int, str | None, int] | None:
    """``(line, dotted key, digits)`` of the first integer in TOML ``text`` with more digits than
    Python converts (``sys.get_int_max_str_digits()``, 4300: tomllib then fails with a ValueError
    that names neither), or None. The key is the table header above it and the key on its line."""
    limit = sys.get_int_max_str_digits()
    m = re.search(rf"[0-9][0-9_]{{{limit},}}", text) if limit else None
    if m is None or sum(c.isdigit() for c in m.group()) <= limit:
        return None
    start = text.rfind("\n", 0, m.start()) + 1
    key = re.match(r"\s*([^=\s][^=]*?)\s*=", text[start:m.start()])
    table = re.findall(r"^\s*\[+\s*([^\]]+?)\s*\]", text[:start], re.M)
    dotted = ".".join(p for p in (table[-1] if table else None, key.group(1) if key else None) if p) or None
    return text.count("\n", 0, m.start()) + 1, dotted, sum(c.isdigit() for c in m.group())


#: What a path that is not a regular file is, by its stat mode.
_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def not_regular(mode: int) -> str | None:
    """``"a FIFO"``, ``"a character device"``, … for a stat mode that is not a regular
    file or a directory; None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((what for test, what in _KINDS if test(mode)), "not a regular file")


def read_regular(path) -> bytes:
    """The bytes of a regular file of at most :data:`~tolerance.limits.TOML_BYTES`, read without ever
    blocking: it is opened non-blocking and checked before it is read (a FIFO, ``/dev/zero`` or a
    directory is an error, never a read that waits or does not end). StudyFileError if not."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise StudyFileError(path, None, "file not found") from None
    except IsADirectoryError:
        raise StudyFileError(path, None, "is a directory, not a TOML file") from None
    except OSError as exc:
        raise StudyFileError(path, None, f"cannot be read ({printable(exc, 200)})") from None
    with os.fdopen(fd, "rb") as fh:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise StudyFileError(path, None, "is a directory, not a TOML file")
        kind = not_regular(info.st_mode)
        if kind is not None:
            raise StudyFileError(path, None, f"is {kind}, not a regular file; give the path of a TOML file")
        if info.st_size > TOML_BYTES:
            raise StudyFileError(path, None, f"is {info.st_size:,} bytes; a study or rig file must be at most "
                                             f"{TOML_BYTES:,} bytes (16 MiB)")
        try:
            return fh.read(TOML_BYTES + 1)
        except OSError as exc:
            raise StudyFileError(path, None, f"cannot be read ({printable(exc, 200)})") from None


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file (:func:`read_regular`), reporting a missing file, one that is not a regular
    file or a syntax error as StudyFileError."""
    data = read_regular(path)
    try:
        text = data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")  # newlines as text mode reads them
    except UnicodeDecodeError as exc:
        raise StudyFileError(path, None, f"not UTF-8 text ({printable(exc, 200)})") from None
    try:
        return tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        huge = huge_integer(text)
        if huge is not None and not isinstance(exc, tomllib.TOMLDecodeError):
            line, key, digits = huge
            raise StudyFileError(path, key, f"line {line}: a whole number of {digits:,} digits; {HUGE_NUMBER_TEXT}") from None
        raise StudyFileError(path, None, f"invalid TOML: {printable(exc, 200)}") from None


def validate(model: type[BaseModel], data: dict, path: Path, *, prefix: tuple = (), doc: str = "docs/study-files.md") -> Any:
    """Validate ``data`` with ``model``; raise the first error as StudyFileError
    (``doc`` is the page an unknown key points the reader to)."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        ctx = err.get("ctx") or {}
        loc = tuple(prefix) + tuple(p for p in err["loc"] if not (isinstance(p, str) and p in TAGS))
        msg = err["msg"]
        kind = err["type"]
        value = err.get("input")
        if kind == "extra_forbidden":
            msg = f"unknown key (check its spelling; see {doc})"
        elif kind == "missing":
            msg = "required key is missing"
        elif kind == "union_tag_invalid":
            msg = f"unknown kind; expected one of {ctx.get('expected_tags', '?')}"
            value = ctx.get("tag", value)
        elif kind == "range":
            msg = ctx["rule"]
            if "key" in ctx:
                loc += (ctx["key"],)
                value = ctx["value"]
        elif kind in _TYPE_TEXT:
            msg = _TYPE_TEXT[kind]
        elif kind in ("too_short", "too_long") and "actual_length" in ctx:
            n = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
            msg = f"must have at {'least' if kind == 'too_short' else 'most'} {n} item{'s' if n != 1 else ''}"
        elif kind in _RANGE_TYPES:  # a bound not declared with bounded(): state it the same way
            msg = "must be a finite number" if kind == "finite_number" else range_text(
                **{{"greater_than": "gt", "greater_than_equal": "ge", "less_than": "lt",
                    "less_than_equal": "le"}[kind]: next(iter(ctx.values()))})
        else:
            msg = re.sub(r"^(Value error|Assertion failed), ", "", msg)
            msg = msg[0].lower() + msg[1:] if msg else msg
        quiet = kind == "missing" or (kind == "value_error" and (isinstance(value, dict) or "got " in msg))
        got = "" if quiet else f"; got {_describe(value)}"
        raise StudyFileError(path, field_path(loc) or None, printable(msg, 300) + got) from None


def split_unit(key: str) -> tuple[str, str]:
    """``"dtheta_arcsec"`` → ``("dtheta", "arcsec")``; ValueError if no known unit."""
    name, _, unit = key.rpartition("_")
    if not name or unit not in UNITS:
        raise ValueError(
            f"key {key!r} must end in a unit suffix, one of {', '.join('_' + u for u in UNITS)}"
        )
    return name, unit


def to_internal(value: float, unit: str, kind: str, key: str) -> float:
    """Convert a value with unit suffix to mm or rad, checking the unit's kind."""
    ukind, factor = UNITS[unit]
    if ukind != kind:
        raise ValueError(f"key {key!r} is a{'n' if kind == 'angle' else ''} {kind}; use a {kind} unit")
    return float(value) * factor


def kind_of_file(data: dict) -> str | None:
    """``"rig"`` or ``"study"`` by the tables a parsed TOML file has (None if neither),
    to tell a user who gave one where the other is expected."""
    if isinstance(data.get("links"), list) and "study" not in data:
        return "rig"
    if isinstance(data.get("study"), dict) and "links" not in data:
        return "study"
    return None
