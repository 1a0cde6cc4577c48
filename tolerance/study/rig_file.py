"""Rig files (``data/rigs/*.toml``): strict TOML schema → a validated :class:`Rig`.

The format is documented in ``docs/rig-files.md``. Every error names the file, the
field and the value (:class:`~tolerance.errors.StudyFileError`).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag

from ..errors import StudyFileError
from ..limits import NAME, NOTE, TITLE
from ..model.kinematics import PARAMETERS, Chain
from ..model.rig import DriveModel, Rig
from ..quantities import UNITS, joint_kind, parameter_kind
from . import schema
from .overrides import RIG_PREFIX, apply_overrides, attribute
from .schema import Strict

__all__ = ["load_rig", "load_rig_document"]


# --------------------------------------------------------------------------- schema


#: The ranges of a rig file (docs/rig-files.md#ranges); every number is finite.
_LENGTH = schema.bounded(ge=-schema.MAX_LENGTH_MM, le=schema.MAX_LENGTH_MM, unit="mm")
_ANGLE = schema.bounded(ge=-schema.MAX_ANGLE_DEG, le=schema.MAX_ANGLE_DEG, unit="deg")
_PRECISION_MM = schema.bounded(ge=0, le=schema.MAX_ERROR_MM, unit="mm")
_PRECISION_UM = schema.bounded(ge=0, le=1000 * schema.MAX_ERROR_MM, unit="um")
_PRECISION_DEG = schema.bounded(ge=0, le=schema.MAX_ERROR_DEG, unit="deg")
_PRECISION_ARCSEC = schema.bounded(ge=0, le=3600 * schema.MAX_ERROR_DEG, unit="arcsec")
_SPACING = schema.bounded(gt=0, le=schema.MAX_LENGTH_MM, unit="mm")
_SIGMAS = schema.bounded(ge=1, le=10)  # ±precision spans 1 to 10 standard deviations


def _pair(item):
    return Annotated[list[item], Field(min_length=2, max_length=2)]


class _LinkSpec(Strict):
    joint: schema.text(NAME, min_length=1)
    type: Literal["revolute", "prismatic"]
    theta_deg: _ANGLE
    d_mm: _LENGTH
    a_mm: _LENGTH
    alpha_deg: _ANGLE
    beta_deg: _ANGLE = 0.0
    limits_mm: _pair(_LENGTH) | None = None
    limits_deg: _pair(_ANGLE) | None = None
    #: |Δ| ≤ 10 mm or ≤ 1°, in the unit of each key
    static_errors: schema.keyed(schema.ERROR) = {}


def _show(text, limit: int = 80) -> str:
    return schema.printable(text, limit)


def _static_key(key: str, joint_type: str) -> tuple[int, str, str]:
    """Parse ``d<param>_<unit>``; returns (parameter slot, unit, kind)."""
    name, unit = schema.split_unit(key)
    param = name[1:] if name.startswith("d") else ""
    if param not in PARAMETERS:
        raise ValueError(
            f"static error key {key!r} must be d<param>_<unit> with param one of "
            f"{', '.join(PARAMETERS)}"
        )
    slot = PARAMETERS.index(param)
    joint_slot = 0 if joint_type == "revolute" else 1
    if slot == joint_slot:
        raise ValueError(
            f"static error key {key!r} is the joint parameter of a {joint_type} link; "
            "its error is the drive's random motion error"
        )
    kind = parameter_kind(param)
    schema.to_internal(0.0, unit, kind, key)
    return slot, unit, kind


class _Precision(Strict):
    precision_mm: _PRECISION_MM | None = None
    precision_um: _PRECISION_UM | None = None
    precision_deg: _PRECISION_DEG | None = None
    precision_arcsec: _PRECISION_ARCSEC | None = None

    def precision(self) -> tuple[float, str]:
        given = [
            (k, v)
            for k, v in (
                ("mm", self.precision_mm),
                ("um", self.precision_um),
                ("deg", self.precision_deg),
                ("arcsec", self.precision_arcsec),
            )
            if v is not None
        ]
        if len(given) != 1:
            raise ValueError("give exactly one of precision_mm, precision_um, precision_deg, precision_arcsec")
        unit, value = given[0]
        kind, factor = UNITS[unit]
        return value * factor, kind


class _DirectDrive(_Precision):
    name: schema.text(NAME, min_length=1)
    kind: Literal["direct"] = "direct"
    joint: str


class _ElevatorPair(_Precision):
    name: schema.text(NAME, min_length=1)
    kind: Literal["elevator_pair"]
    translation_joint: str
    pitch_joint: str
    spacing_mm: _SPACING


_Drive = Annotated[
    Annotated[_DirectDrive, Tag("direct")] | Annotated[_ElevatorPair, Tag("elevator_pair")],
    # not a table: read as a direct drive, whose validation says it must be a table
    Discriminator(lambda v: v.get("kind", "direct") if isinstance(v, dict) else getattr(v, "kind", "direct")),
]
schema.TAGS.update({"direct", "elevator_pair"})


class _DriveModelSpec(Strict):
    precision_sigmas: _SIGMAS = 3.0


class _RigMeta(Strict):
    name: schema.text(NAME, min_length=1)
    title: schema.text(TITLE) = ""
    reference: schema.text(NOTE) = ""


class _RigFile(Strict):
    rig: _RigMeta
    links: list[_LinkSpec] = Field(min_length=1)
    drive_model: _DriveModelSpec = _DriveModelSpec()
    drives: list[_Drive] = []


# --------------------------------------------------------------------------- loader


def _check_rig(spec: _RigFile, path: Path) -> None:
    """Rules that span fields; each error names its field."""
    names = [link.joint for link in spec.links]
    for i, link in enumerate(spec.links):
        where = f"links[{i}]"
        if names.index(link.joint) != i:
            raise StudyFileError(path, f"{where}.joint", f'joint names must be unique; got "{_show(link.joint)}" twice')
        want = "limits_mm" if link.type == "prismatic" else "limits_deg"
        other = "limits_deg" if link.type == "prismatic" else "limits_mm"
        if getattr(link, other) is not None:
            raise StudyFileError(path, f"{where}.{other}", f"a {link.type} joint takes {want}, not {other}")
        lim = getattr(link, want)
        if lim is not None and not lim[0] < lim[1]:
            raise StudyFileError(path, f"{where}.{want}", f"must be [lower, upper] with lower < upper; got {lim}")
        seen: dict[int, str] = {}
        for key, value in link.static_errors.items():
            try:
                slot, _, _ = _static_key(key, link.type)
            except ValueError as exc:
                raise StudyFileError(path, f"{where}.static_errors.{_show(key)}", f"{exc}; got {value}") from None
            if slot in seen:
                raise StudyFileError(
                    path, f"{where}.static_errors.{_show(key)}",
                    f"d{PARAMETERS[slot]} is given twice (also as {seen[slot]}); give each error once",
                )
            seen[slot] = key
    driven: dict[str, str] = {}
    drive_names = [d.name for d in spec.drives]
    for d_i, drive in enumerate(spec.drives):
        where = f"drives[{d_i}]"
        if drive_names.index(drive.name) != d_i:
            raise StudyFileError(path, f"{where}.name", f'drive names must be unique; got "{_show(drive.name)}" twice')
        try:
            drive.precision()
        except ValueError as exc:
            raise StudyFileError(path, where, str(exc)) from None
        keys = ["joint"] if isinstance(drive, _DirectDrive) else ["translation_joint", "pitch_joint"]
        for key in keys:
            target = getattr(drive, key)
            if target not in names:
                raise StudyFileError(path, f"{where}.{key}",
                                     f'no link has joint "{_show(target)}" (joints: {_show(", ".join(names), 200)})')
            if target in driven:
                raise StudyFileError(path, f"{where}.{key}",
                                     f'joint "{_show(target)}" is already driven by drive "{_show(driven[target])}"')
            driven[target] = drive.name


def load_rig(path) -> Rig:
    """Read and validate a rig file (``data/rigs/*.toml``)."""
    return load_rig_document(path)[0]


def load_rig_document(path, overrides=()) -> tuple[Rig, dict | None]:
    """Read a rig file, apply ``rig.…`` overrides (:class:`~tolerance.study.overrides.Override`)
    and validate it; returns the rig and, if there were overrides, the changed document (else
    None). An error on an overridden value names that override (its label)."""
    path = Path(path)
    raw = schema.read_toml(path)
    if not overrides:
        return _rig_from_dict(raw, path), None
    changed, fields = apply_overrides(raw, overrides, prefix=f"{RIG_PREFIX}.")
    try:
        return _rig_from_dict(changed, path), changed
    except StudyFileError as exc:
        raise attribute(exc, fields, prefix=f"{RIG_PREFIX}.") from None


def _rig_from_dict(raw: dict, path: Path) -> Rig:
    if schema.kind_of_file(raw) == "study":
        raise StudyFileError(path, None, "is a study file (it has a [study] table and no [[links]]), not a rig file; "
                                         "a rig file has [rig] and [[links]] (docs/rig-files.md)")
    spec: _RigFile = schema.validate(_RigFile, raw, path, doc="docs/rig-files.md")
    _check_rig(spec, path)
    n = len(spec.links)
    nominal = np.zeros((n, 5))
    static = np.zeros(5 * n)
    limits = np.tile([-np.inf, np.inf], (n, 1))
    for i, link in enumerate(spec.links):
        nominal[i] = [
            math.radians(link.theta_deg), link.d_mm, link.a_mm,
            math.radians(link.alpha_deg), math.radians(link.beta_deg),
        ]
        for key, value in link.static_errors.items():
            slot, unit, kind = _static_key(key, link.type)
            static[5 * i + slot] = schema.to_internal(value, unit, kind, key)
        if link.limits_mm is not None:
            limits[i] = link.limits_mm
        if link.limits_deg is not None:
            limits[i] = np.radians(link.limits_deg)
    chain = Chain(nominal, tuple(link.type for link in spec.links))
    names = tuple(link.joint for link in spec.links)
    units = tuple("mm" if link.type == "prismatic" else "rad" for link in spec.links)

    sources, precision, columns, kinds, drive_of = [], [], [], [], []
    for d_i, drive in enumerate(spec.drives):
        value, kind = drive.precision()
        where = f"drives[{d_i}]"
        if isinstance(drive, _DirectDrive):
            j = names.index(drive.joint)
            want = joint_kind(units[j])
            if kind != want:
                raise StudyFileError(path, where, f"joint {drive.joint!r} is {spec.links[j].type}; give the precision as a{'n' if want == 'angle' else ''} {want}")
            col = np.zeros(n)
            col[j] = 1.0
            sources.append(drive.name)
            precision.append(value)
            columns.append(col)
            kinds.append(kind)
            drive_of.append(drive.name)
        else:
            jx, jb = names.index(drive.translation_joint), names.index(drive.pitch_joint)
            if units[jx] != "mm" or units[jb] != "rad" or kind != "length":
                raise StudyFileError(path, where, "an elevator_pair needs a prismatic translation_joint, a revolute pitch_joint and a length precision")
            rear, front = np.zeros(n), np.zeros(n)
            rear[jx], rear[jb] = 1.0, -1.0 / drive.spacing_mm
            front[jb] = 1.0 / drive.spacing_mm
            sources += [f"{drive.name}.rear", f"{drive.name}.front"]
            precision += [value, value]
            columns += [rear, front]
            kinds += ["length", "length"]
            drive_of += [drive.name, drive.name]
    G = np.stack(columns, axis=1) if columns else np.zeros((n, 0))
    drives = DriveModel(tuple(sources), np.array(precision), spec.drive_model.precision_sigmas, G, tuple(kinds),
                        tuple(drive_of))
    return Rig(
        name=spec.rig.name,
        title=spec.rig.title or spec.rig.name,
        chain=chain,
        joint_names=names,
        joint_units=units,
        static_errors=static,
        drives=drives,
        limits=limits,
        source=str(path),
        sha256=hashlib.sha256(schema.read_regular(path)).hexdigest(),
        reference=spec.rig.reference,
    )
