"""The ``inputs`` field of ``results.json``: the inputs of a run as the engine simulated them.

A run's numbers follow from three inputs besides the chain's geometry: the static D-H errors
(the rig file's × ``static_scale``), the random motion errors (the σ of each drive source and
the joint motion errors they give, Eq. 17) and the scatter of the fixed part's pose (Eq. 16).
:func:`simulated_inputs` records them as used, in the model's units (mm and rad), so that the
report, ``tolerance diff`` and any reader of the file see the values behind the numbers without
re-reading and re-scaling the rig file (docs/results-schema.md, methods §2.5 and §4.1).

The report prints them, so a results.json from someone else must hold them in the shape it
reads: :func:`check_inputs` makes a field of another type, or a value that is not a finite
number, one line naming the field, never a traceback deep in the report. A results.json written
before the field existed has none, and its report gets them from the folder's study.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import DataFileError
from ..model.kinematics import PARAMETERS
from ..study.schema import printable

__all__ = ["simulated_inputs", "check_inputs", "PARAMETER_UNITS"]


#: The unit of each D-H parameter error, in the order of :data:`~tolerance.model.kinematics.PARAMETERS`.
PARAMETER_UNITS = ("rad", "mm", "mm", "rad", "rad")


def simulated_inputs(study) -> dict:
    """``{"static_errors", "motion_errors", "fixed_part"}`` of ``study`` (its rig already scaled),
    JSON-safe: plain floats, lists and strings."""
    rig, sc = study.rig, study.scenario
    chain, drives = rig.chain, rig.drives
    e = np.asarray(rig.static_errors, dtype=float).reshape(chain.n_links, len(PARAMETERS))
    links = [{"joint": rig.joint_names[i], "motion": PARAMETERS[int(chain.joint_slots[i])],
              "values": [float(v) for v in e[i]]} for i in range(chain.n_links)]
    G = np.asarray(drives.G, dtype=float)
    sources = []
    for k, name in enumerate(drives.sources):
        sources.append({
            "source": name,
            "drive": drives.drive_of[k] if drives.drive_of else name,
            "kind": drives.kinds[k] if drives.kinds else None,
            "precision": float(drives.precision[k]),
            "sigma": float(drives.sigma[k]),
            "gains": {rig.joint_names[j]: float(G[j, k]) for j in range(G.shape[0]) if G[j, k] != 0.0},
        })
    joints = [{"joint": n, "unit": u, "sigma": float(s)}
              for n, u, s in zip(rig.joint_names, rig.joint_units, drives.joint_sigma(), strict=True)]
    return {
        "static_errors": {"parameters": list(PARAMETERS), "units": list(PARAMETER_UNITS), "links": links},
        "motion_errors": {"precision_sigmas": float(drives.precision_sigmas), "sources": sources, "joints": joints},
        "fixed_part": {"sigma_position_mm": float(sc.sigma_position), "sigma_tilt_rad": float(sc.sigma_tilt),
                       "sigma_roll_rad": float(sc.sigma_roll), "standoff_mm": float(sc.standoff)},
    }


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
