"""The ``inputs`` field of ``results.json``, checked when a run folder is loaded.

``tolerance run`` records the inputs as simulated (the static D-H errors, the drive sources and
joint motion errors, the fixed part's scatter; docs/results-schema.md). The report prints them,
so a results.json from someone else must hold them in the shape it reads: a field of another
type, a value that is not a finite number, is one line naming the field, never a traceback deep
in the report. A results.json written before the field existed has none, and its report falls
back on the folder's study.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import DataFileError
from ..model.kinematics import PARAMETERS
from ..study.schema import printable

__all__ = ["check_inputs"]


class _Record(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False, strict=True)


class _Link(_Record):
    joint: str
    motion: Literal[PARAMETERS]  # type: ignore[valid-type]
    values: list[float] = Field(min_length=len(PARAMETERS), max_length=len(PARAMETERS))


class _Static(_Record):
    links: list[_Link]


class _Source(_Record):
    source: str
    drive: str
    kind: Literal["length", "angle"] | None
    precision: float
    sigma: float
    gains: dict[str, float]


class _Joint(_Record):
    joint: str
    unit: Literal["mm", "rad"]
    sigma: float


class _Motion(_Record):
    precision_sigmas: float
    sources: list[_Source]
    joints: list[_Joint]


class _Fixed(_Record):
    sigma_position_mm: float
    sigma_tilt_rad: float
    sigma_roll_rad: float
    standoff_mm: float


class _Inputs(_Record):
    static_errors: _Static
    motion_errors: _Motion
    fixed_part: _Fixed


def check_inputs(path, results: dict) -> None:
    """``inputs`` of a ``results.json`` (at ``path``) is absent or of the shape the report reads; else
    a one-line :class:`DataFileError` naming the first field that is not."""
    if "inputs" not in results:
        return
    try:
        _Inputs.model_validate(results["inputs"])
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in ("inputs", *err["loc"]))
        got = printable(repr(err.get("input")), 60)
        raise DataFileError(f"{path}: field {printable(where, 120)}: {err['msg']} (got {got}); not the inputs "
                            "'tolerance run' records") from None
