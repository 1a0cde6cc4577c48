"""Inputs of a sensitivity study: D-H parameter errors (or fixed-part offsets) and their distributions (methods §8.1)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import StudyFileError
from ...model.kinematics import PARAMETERS
from ...quantities import FIXED_PART_AXES, UNITS, parameter_kind
from ...study.schema import to_internal
from ...study.spec import Study

__all__ = ["UncertainInput", "parse_parameter", "resolve_inputs", "is_length"]

_LINK_RE = re.compile(r"^link([1-9][0-9]*)\.d([a-z]+)$")


@dataclass(frozen=True)
class UncertainInput:
    """One uncertain input of a sensitivity study: a parameter error (or fixed-part offset), where it
    goes in the rig and its distribution (an allocation's inputs, with costs and bounds, are
    :class:`tolerance.allocation.Input`).

    ``tolerance`` is ±t in internal units (mm or rad). Distributions:
    ``uniform`` on [−t, t]; ``normal`` with σ = t/k; ``truncnorm`` with σ = t/k cut
    at ±t; ``triangular`` symmetric on [−t, t].
    """

    name: str  #: canonical: ``link3.dtheta`` or ``fixed_part.x``
    alias: str  #: the mechanism's name: ``beta`` (its motion error), ``Z.da``, ``fixed_part.x``
    kind: str  #: ``static``, ``motion`` or ``fixed_part``
    index: int  #: parameter index 0..5n−1, joint index (motion) or pose index (fixed_part)
    distribution: str
    tolerance: float
    k: float
    unit: str  #: unit the tolerance was given in (for display)

    @property
    def std(self) -> float:
        """Standard deviation of the input (internal units)."""
        t = self.tolerance
        if self.distribution == "uniform":
            return t / math.sqrt(3.0)
        if self.distribution == "triangular":
            return t / math.sqrt(6.0)
        if self.distribution == "normal":
            return t / self.k
        from scipy import stats

        return float(stats.truncnorm(-self.k, self.k, scale=t / self.k).std())

    def ppf(self, u, *, bounded: bool = False):
        """Quantile function: unit-hypercube column ``u`` → input values.

        ``bounded`` (Morris): a normal input's levels span its tolerance band
        [Φ(−k), Φ(k)] instead of the open unit interval, so the grid's 0 and 1 map to
        ∓t rather than ∓∞.
        """
        from scipy import stats

        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        t = self.tolerance
        if self.distribution == "uniform":
            return -t + 2.0 * t * u
        if self.distribution == "triangular":
            return stats.triang(c=0.5, loc=-t, scale=2.0 * t).ppf(u)
        if self.distribution == "truncnorm":
            return stats.truncnorm(-self.k, self.k, scale=t / self.k).ppf(u)
        sigma = t / self.k
        if bounded:  # symmetric in u, so both ends map to exactly ∓t even for large k
            lo = stats.norm.cdf(-self.k)
            w = np.minimum(u, 1.0 - u)
            z = stats.norm.ppf(lo + (1.0 - 2.0 * lo) * w)
            return sigma * np.where(u <= 0.5, z, -z)
        tiny = np.finfo(float).eps
        return sigma * stats.norm.ppf(np.clip(u, tiny, 1.0 - tiny))

    def describe(self) -> str:
        factor = UNITS[self.unit][1]
        t = self.tolerance / factor
        u = {"arcsec": "″", "um": "µm", "urad": "µrad", "deg": "°"}.get(self.unit, f" {self.unit}")
        sep = "" if u in ("″", "°") else ""
        shape = {"uniform": "uniform", "triangular": "triangular", "normal": f"normal, t = {self.k:g}σ",
                 "truncnorm": f"truncated normal, t = {self.k:g}σ"}[self.distribution]
        return f"±{t:.4g}{sep}{u} ({shape})"


def parse_parameter(name: str, rig) -> tuple[str, str, str, int]:
    """Parameter name → (canonical name, alias, kind, index); ValueError if unknown."""
    n = rig.chain.n_links
    slots = rig.chain.joint_slots
    m = _LINK_RE.match(name)
    if m:
        link, param = int(m.group(1)) - 1, m.group(2)
        if not 0 <= link < n:
            raise ValueError(f"rig {rig.name!r} has links 1..{n}")
    elif "." in name and name.split(".", 1)[0] in rig.joint_names:
        joint, p = name.split(".", 1)
        link, param = rig.joint_index(joint), p[1:] if p.startswith("d") else ""
    elif name in rig.joint_names:
        link = rig.joint_index(name)
        param = PARAMETERS[slots[link]]
    else:
        raise ValueError(
            "unknown parameter; write link<i>.d<param> (i = 1.."
            f"{n}, param one of {', '.join(PARAMETERS)}), <joint>.d<param> or a joint name for its "
            f"motion error (joints: {', '.join(rig.joint_names)})"
        )
    if param not in PARAMETERS:
        raise ValueError(f"unknown parameter; the D-H parameters are d{', d'.join(PARAMETERS)}")
    slot = PARAMETERS.index(param)
    canonical = f"link{link + 1}.d{param}"
    joint = rig.joint_names[link]
    if slot == slots[link]:
        return canonical, joint, "motion", link
    return canonical, f"{joint}.d{param}", "static", link * 5 + slot


def resolve_inputs(study: Study, spec=None) -> list[UncertainInput]:
    """The inputs of the study's ``[sensitivity]`` table, validated against its rig."""
    spec = spec or study.sensitivity
    where = Path(study.path or "<study>")
    rig = study.rig
    out: list[UncertainInput] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(spec.inputs):
        fpath = f"sensitivity.inputs[{i}]"
        try:
            name, alias, kind, index = parse_parameter(item.parameter, rig)
        except ValueError as exc:
            raise StudyFileError(where, f"{fpath}.parameter", f'{exc}; got "{item.parameter}"') from None
        if name in seen:
            raise StudyFileError(
                where, f"{fpath}.parameter",
                f'{name} is already input {seen[name]} (sensitivity.inputs[{seen[name]}]); got "{item.parameter}"',
            )
        seen[name] = i
        value, unit = item.tolerance, item.unit
        param = name.split(".d", 1)[1]
        want = parameter_kind(param)
        try:
            tol = to_internal(value, unit, want, f"tolerance_{unit}")
        except ValueError:
            raise StudyFileError(
                where, f"{fpath}.tolerance_{unit}",
                f"{name} is a{'n' if want == 'angle' else ''} {want} error; give its tolerance in "
                f"{'mm or um' if want == 'length' else 'arcsec, deg, urad or rad'}; got {value}",
            ) from None
        out.append(UncertainInput(
            name=name, alias=alias, kind=kind, index=index,
            distribution=item.distribution or spec.distribution,
            tolerance=tol, k=item.k if item.k is not None else spec.k, unit=unit,
        ))
    if spec.fixed_part == "inputs":
        for j, (axis, s) in enumerate(zip(FIXED_PART_AXES, study.scenario.pose_sigma, strict=True)):
            if s > 0:
                unit = "mm" if j < 3 else "deg"
                out.append(UncertainInput(f"fixed_part.{axis}", f"fixed_part.{axis}", "fixed_part", j, "normal",
                                          3.0 * s, 3.0, unit))
    return out


def is_length(i: UncertainInput) -> bool:
    """True if the input is a length (mm), False if an angle (rad)."""
    if i.kind == "fixed_part":
        return i.index < 3
    return parameter_kind(i.name.split(".d", 1)[1]) == "length"
