"""A docking rig: its D-H chain, static errors, drives and inverse kinematics.

A rig is data (``data/rigs/*.toml``), read by :func:`load_rig` into a frozen
:class:`Rig`. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag

from . import _schema
from ._schema import Strict
from .errors import StudyFileError
from .kinematics import PARAMETERS, Chain, inverse_transform, vee

__all__ = ["Rig", "load_rig", "DriveModel"]


# --------------------------------------------------------------------------- schema


_Pair = Annotated[list[float], Field(min_length=2, max_length=2)]


class _LinkSpec(Strict):
    joint: str = Field(min_length=1)
    type: Literal["revolute", "prismatic"]
    theta_deg: float
    d_mm: float
    a_mm: float
    alpha_deg: float
    beta_deg: float = 0.0
    limits_mm: _Pair | None = None
    limits_deg: _Pair | None = None
    static_errors: dict[str, float] = {}


def _static_key(key: str, joint_type: str) -> tuple[int, str, str]:
    """Parse ``d<param>_<unit>``; returns (parameter slot, unit, kind)."""
    name, unit = _schema.split_unit(key)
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
    kind = "length" if param in ("d", "a") else "angle"
    _schema.to_internal(0.0, unit, kind, key)
    return slot, unit, kind


class _Precision(Strict):
    precision_mm: float | None = Field(default=None, ge=0)
    precision_um: float | None = Field(default=None, ge=0)
    precision_deg: float | None = Field(default=None, ge=0)
    precision_arcsec: float | None = Field(default=None, ge=0)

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
        kind, factor = _schema.UNITS[unit]
        return value * factor, kind


class _DirectDrive(_Precision):
    name: str = Field(min_length=1)
    kind: Literal["direct"] = "direct"
    joint: str


class _ElevatorPair(_Precision):
    name: str = Field(min_length=1)
    kind: Literal["elevator_pair"]
    translation_joint: str
    pitch_joint: str
    spacing_mm: float = Field(gt=0)


_Drive = Annotated[
    Annotated[_DirectDrive, Tag("direct")] | Annotated[_ElevatorPair, Tag("elevator_pair")],
    Discriminator(lambda v: v.get("kind", "direct") if isinstance(v, dict) else v.kind),
]
_schema.TAGS.update({"direct", "elevator_pair"})


class _DriveModelSpec(Strict):
    precision_sigmas: float = Field(default=3.0, gt=0)


class _RigMeta(Strict):
    name: str = Field(min_length=1)
    title: str = ""
    reference: str = ""


class _RigFile(Strict):
    rig: _RigMeta
    links: list[_LinkSpec] = Field(min_length=1)
    drive_model: _DriveModelSpec = _DriveModelSpec()
    drives: list[_Drive] = []


# --------------------------------------------------------------------------- model


@dataclass(frozen=True, eq=False)
class DriveModel:
    """Linear map from independent drive errors to joint motion errors (Eq. 17).

    ``Δq = G · (σ ⊙ z)``, with ``z`` standard normals, one per drive source, in the
    order of :attr:`sources`.
    """

    sources: tuple[str, ...]  #: one name per random draw, e.g. ``elevators.rear``
    precision: np.ndarray  #: ± precision per source (mm or rad)
    precision_sigmas: float  #: precision = precision_sigmas · σ
    G: np.ndarray  #: ``(n_joints, n_sources)``

    @property
    def sigma(self) -> np.ndarray:
        return self.precision / self.precision_sigmas

    def joint_sigma(self) -> np.ndarray:
        """Standard deviation of each joint's motion error."""
        return np.sqrt((self.G**2) @ (self.sigma**2))


@dataclass(frozen=True, eq=False)
class Rig:
    """A docking rig (spec §4): chain, static errors, drives, limits."""

    name: str
    title: str
    chain: Chain
    joint_names: tuple[str, ...]
    joint_units: tuple[str, ...]  #: ``"mm"`` or ``"rad"``
    static_errors: np.ndarray  #: ``(5n,)`` systematic parameter errors, zero in joint slots
    drives: DriveModel
    limits: np.ndarray  #: ``(n, 2)`` joint limits (mm / rad); ±inf where not given
    source: str = ""
    sha256: str = ""
    reference: str = ""

    # -- kinematics ------------------------------------------------------------------

    def forward(self, q, dp=None):
        """End-face pose(s) ``T(q)`` (exact chain with optional parameter errors)."""
        return self.chain.forward(q, dp)

    def inverse(self, T, *, q0=None):
        """Joint values ``q`` with ``forward(q) = T``, shape ``(..., n)``.

        Closed-form for chains of the Zhou 2022 topology (spec §4.5, verified on the
        rig at load time); a damped Newton iteration on ``J_q`` otherwise.
        """
        if self._closed_form_ok:
            return _ik_closed_form(self.chain, T)
        return _ik_newton(self.chain, T, q0=q0)

    @property
    def _closed_form_ok(self) -> bool:
        cached = self.__dict__.get("_cf")
        if cached is None:
            cached = _closed_form_applies(self.chain)
            object.__setattr__(self, "_cf", cached)
        return cached

    def joint_index(self, name: str) -> int:
        return self.joint_names.index(name)

    def within_limits(self, q) -> np.ndarray:
        """Boolean ``(...,)``: every joint of ``q`` within its limits."""
        q = np.asarray(q)
        return np.all((q >= self.limits[:, 0]) & (q <= self.limits[:, 1]), axis=-1)

    def parameter_names(self) -> list[str]:
        """``link1.dtheta`` … ``link6.dbeta`` in parameter-vector order."""
        return [f"link{i + 1}.d{p}" for i in range(self.chain.n_links) for p in PARAMETERS]

    def scaled(self, static_scale: float) -> Rig:
        """The same rig with its static errors multiplied by ``static_scale``."""
        return Rig(
            name=self.name,
            title=self.title,
            chain=self.chain,
            joint_names=self.joint_names,
            joint_units=self.joint_units,
            static_errors=self.static_errors * static_scale,
            drives=self.drives,
            limits=self.limits,
            source=self.source,
            sha256=self.sha256,
            reference=self.reference,
        )


# --------------------------------------------------------------------------- IK


def _closed_form_constants(chain: Chain):
    nom = chain.nominal
    return dict(
        a1=nom[0, 2], a2=nom[1, 2], a3=nom[2, 2], a4=nom[3, 2], d5=nom[4, 1], d6=nom[5, 1],
        o1=nom[0, 1], o2=nom[1, 1], o4=nom[3, 1],
    )


_R_HOME = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _ik_closed_form(chain: Chain, T):
    """Spec §4.5: closed-form inverse kinematics of the Zhou 2022 chain."""
    T = np.asarray(T, dtype=float)
    k = _closed_form_constants(chain)
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    M = R @ _R_HOME.T
    alpha = np.arcsin(np.clip(-M[..., 1, 2], -1.0, 1.0))
    gamma = np.arctan2(M[..., 1, 0], M[..., 1, 1])
    beta = np.arctan2(M[..., 0, 2], M[..., 2, 2])
    cb, sb = np.cos(beta), np.sin(beta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    reach = k["a4"] + k["d6"] * ca
    h = k["a3"] + k["d5"]
    d2 = p[..., 0] - cb * h - sb * reach
    d4 = p[..., 1] - k["a1"] + k["d6"] * sa
    d1 = p[..., 2] - k["a2"] + sb * h - cb * reach
    return np.stack([d1 - k["o1"], d2 - k["o2"], beta, d4 - k["o4"], alpha, gamma], axis=-1)


def _closed_form_applies(chain: Chain) -> bool:
    """True if the closed form inverts this chain's FK on probe configurations."""
    if chain.n_links != 6 or chain.joint_types != (
        "prismatic", "prismatic", "revolute", "prismatic", "revolute", "revolute"
    ):
        return False
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (16, 6)) * np.array([100, 100, 0.05, 100, 0.05, 1.0])
    q += np.array([500.0, 600.0, 0.0, 0.0, 0.0, 0.0])
    with np.errstate(all="ignore"):
        back = _ik_closed_form(chain, chain.forward(q))
    return bool(np.all(np.abs(back - q) < 1e-9))


def _ik_newton(chain: Chain, T, *, q0=None, tol=1e-12, max_iter=50):
    """Newton iteration ``q ← q + J_q⁻¹ · vee(T(q)⁻¹ T_target)`` for any chain."""
    T = np.asarray(T, dtype=float)
    q = np.zeros(T.shape[:-2] + (chain.n_links,)) if q0 is None else np.array(
        np.broadcast_to(q0, T.shape[:-2] + (chain.n_links,)), dtype=float
    )
    for _ in range(max_iter):
        err = vee(inverse_transform(chain.forward(q)) @ T)
        if np.max(np.abs(err), initial=0.0) < tol:
            break
        q = q + np.linalg.solve(chain.joint_jacobian(q), err[..., None])[..., 0]
    return q


# --------------------------------------------------------------------------- loader


def _check_rig(spec: _RigFile, path: Path) -> None:
    """Rules that span fields; each error names its field."""
    names = [link.joint for link in spec.links]
    for i, link in enumerate(spec.links):
        where = f"links[{i}]"
        if names.index(link.joint) != i:
            raise StudyFileError(path, f"{where}.joint", f'joint names must be unique; got "{link.joint}" twice')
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
                raise StudyFileError(path, f"{where}.static_errors.{key}", f"{exc}; got {value}") from None
            if slot in seen:
                raise StudyFileError(
                    path, f"{where}.static_errors.{key}",
                    f"d{PARAMETERS[slot]} is given twice (also as {seen[slot]}); give each error once",
                )
            seen[slot] = key
    driven: dict[str, str] = {}
    drive_names = [d.name for d in spec.drives]
    for d_i, drive in enumerate(spec.drives):
        where = f"drives[{d_i}]"
        if drive_names.index(drive.name) != d_i:
            raise StudyFileError(path, f"{where}.name", f'drive names must be unique; got "{drive.name}" twice')
        try:
            drive.precision()
        except ValueError as exc:
            raise StudyFileError(path, where, str(exc)) from None
        keys = ["joint"] if isinstance(drive, _DirectDrive) else ["translation_joint", "pitch_joint"]
        for key in keys:
            target = getattr(drive, key)
            if target not in names:
                raise StudyFileError(path, f"{where}.{key}", f'no link has joint "{target}" (joints: {", ".join(names)})')
            if target in driven:
                raise StudyFileError(path, f"{where}.{key}", f'joint "{target}" is already driven by drive "{driven[target]}"')
            driven[target] = drive.name


def load_rig(path) -> Rig:
    """Read and validate a rig file (``data/rigs/*.toml``)."""
    path = Path(path)
    raw = _schema.read_toml(path)
    spec: _RigFile = _schema.validate(_RigFile, raw, path, doc="docs/rig-files.md")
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
            static[5 * i + slot] = _schema.to_internal(value, unit, kind, key)
        if link.limits_mm is not None:
            limits[i] = link.limits_mm
        if link.limits_deg is not None:
            limits[i] = np.radians(link.limits_deg)
    chain = Chain(nominal, tuple(link.type for link in spec.links))
    names = tuple(link.joint for link in spec.links)
    units = tuple("mm" if link.type == "prismatic" else "rad" for link in spec.links)

    sources, precision, columns = [], [], []
    for d_i, drive in enumerate(spec.drives):
        value, kind = drive.precision()
        where = f"drives[{d_i}]"
        if isinstance(drive, _DirectDrive):
            j = names.index(drive.joint)
            want = "length" if units[j] == "mm" else "angle"
            if kind != want:
                raise StudyFileError(path, where, f"joint {drive.joint!r} is {spec.links[j].type}; give the precision as a{'n' if want == 'angle' else ''} {want}")
            col = np.zeros(n)
            col[j] = 1.0
            sources.append(drive.name)
            precision.append(value)
            columns.append(col)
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
    G = np.stack(columns, axis=1) if columns else np.zeros((n, 0))
    drives = DriveModel(tuple(sources), np.array(precision), spec.drive_model.precision_sigmas, G)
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
        sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
        reference=spec.rig.reference,
    )
