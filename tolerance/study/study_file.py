"""Study files: strict TOML schema → a validated, resolved :class:`~tolerance.study.spec.Study`.

The format is documented in ``docs/study-files.md``. Every error names the file,
the field and the value (:class:`~tolerance.errors.StudyFileError`). The pydantic
models stay in this module; what leaves it are the frozen objects of
:mod:`tolerance.study.spec`.
"""

from __future__ import annotations

import copy
import hashlib
import math
import stat
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, ValidationError, WrapValidator, field_validator, model_validator
from pydantic_core import PydanticCustomError

from .. import limits
from ..errors import ArgumentError, StudyFileError
from ..model.compensation import Compensation, parse_mode
from ..model.docking import MeasuringCircle
from ..model.scenario import ModelOptions, Scenario
from ..quantities import MAX_SEED, UNITS, joint_kind
from ..simulation.random import RNG_BLOCK
from . import schema
from .overrides import apply_overrides, attribute, parse_overrides
from .rig_file import load_rig_document
from .schema import Strict
from .spec import (
    AUTO,
    MAX_SAMPLES,
    AdaptiveSpec,
    AllocationDrawing,
    AllocationSpec,
    AllocationVariable,
    SensitivityInputSpec,
    SensitivitySpec,
    Study,
    ValidationSpec,
)

__all__ = ["load_study", "study_from_dict"]


# --------------------------------------------------------------------------- schema
#
# The ranges of a study file (docs/study-files.md#ranges); every number is finite.

_b = schema.bounded
_SEED = _b(ge=0, le=MAX_SEED, integer=True, text="must be a whole number in 0..2**63-1")
_FRACTION = _b(gt=0, lt=1)
_RATE = _b(gt=0, le=1)
_K = _b(gt=0, le=10)
_SAMPLES_RULE = f'must be a whole number (an integer) ≥ 2 and ≤ {schema.fmt_number(MAX_SAMPLES)}, or "{AUTO}"'


def _samples_or_auto(value, handler):
    """``"auto"`` (the adaptive procedure, [adaptive]) or a whole number of rotors; anything else is
    one range error that names both."""
    if value == AUTO:
        return value
    try:
        return handler(value)
    except ValidationError as exc:
        if exc.errors()[0]["type"] == "range":  # a whole number out of range: its range, and "auto"
            raise
        raise PydanticCustomError("range", "{rule}", {"rule": _SAMPLES_RULE}) from None


_SAMPLES = Annotated[_b(ge=2, le=MAX_SAMPLES, integer=True,
                        text=f'must be ≥ 2 and ≤ {schema.fmt_number(MAX_SAMPLES)}, or "{AUTO}"'),
                     WrapValidator(_samples_or_auto)]


class _StudyMeta(Strict):
    name: schema.text(limits.NAME, min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    title: schema.text(limits.TITLE) = ""
    description: schema.text(limits.DESCRIPTION) = ""
    rig: schema.text(limits.PATH, min_length=1)
    samples: _SAMPLES = 100_000
    seed: _SEED | None = None
    threshold_mm: _b(gt=0, le=1000, unit="mm") = 0.08
    confidence: _FRACTION = 0.95
    upper_limit: Literal["percentile", "normal"] = "percentile"


class _Adaptive(Strict):
    """The rule of a run with ``samples = "auto"`` (methods §6.6, JCGM 101:2008 7.9)."""

    significant_digits: _b(ge=1, le=6, integer=True) = 2
    qualified_half_width: _b(gt=0, lt=0.5) | None = None
    max_samples: _b(ge=2, le=MAX_SAMPLES, integer=True) = AdaptiveSpec.max_samples
    block_rotors: _b(ge=2, le=MAX_SAMPLES // 2, integer=True) | None = None


class _Scatter(Strict):
    sigma_position_mm: _b(ge=0, le=1000, unit="mm")
    sigma_tilt_deg: _b(ge=0, le=45, unit="deg")
    sigma_roll_deg: _b(ge=0, le=180, unit="deg")


class _Circle(Strict):
    radius_mm: _b(gt=0, le=10_000, unit="mm")
    points: _b(ge=2, le=10_000, integer=True)
    phase_deg: _b(ge=-schema.MAX_ANGLE_DEG, le=schema.MAX_ANGLE_DEG, unit="deg") = 0.0


class _Scenario(Strict):
    #: lengths |q| ≤ 100 m, angles |q| ≤ 360°, in the unit of each key (and within the rig's limits)
    nominal_joints: schema.keyed(schema.GEOMETRY)
    standoff_mm: _b(ge=-schema.MAX_STANDOFF_MM, le=schema.MAX_STANDOFF_MM, unit="mm") = 0.0
    fixed_part_scatter: _Scatter
    measuring_circle: _Circle


class _Model(Strict):
    gap: Literal["axial", "distance"] = "axial"
    pose_error: Literal["first_order", "exact"] = "first_order"


class _Errors(Strict):
    static_scale: _b(ge=0, le=100) = 1.0


def _check_modes(v: list[str]) -> list[str]:
    """Every name parses as a mode ("none", "I", "II-K" with K within its limit); none repeats, and
    the list is not longer than :data:`~tolerance.limits.MODES`."""
    for name in v:
        try:
            parse_mode(name)
        except ArgumentError as exc:
            raise ValueError(f'{exc.reason}; got "{schema.printable(name)}"') from None
    problem = limits.MODES.problem(v)
    if problem is not None:
        raise ValueError(problem)
    return v


class _Compensation(Strict):
    modes: list[str] = Field(default=["none", "I", "II-1", "II-2", "II-3"], min_length=1)
    kappa: _b(gt=0, le=2) = 1.0
    lambda_: _b(gt=0, le=2) = Field(default=1.0, alias="lambda")
    exclude_beta: bool = False

    _modes = field_validator("modes")(classmethod(lambda cls, v: _check_modes(v)))


class _Output(Strict):
    samples_format: Literal["parquet", "csv", "none"] = "parquet"
    chunk_size: _b(ge=limits.CHUNK_SIZE.lo, le=limits.CHUNK_SIZE.hi, integer=True) = 4 * RNG_BLOCK


class _Report(Strict):
    qualified_rate_target: _RATE = 0.95
    histogram_bins: _b(ge=5, le=500, integer=True) = 70


_DISTRIBUTIONS = Literal["uniform", "normal", "truncnorm", "triangular"]
_OUTPUTS = Literal["max_gap", "std_gap", "pass", "axial", "tilt_x", "tilt_y"]


class _SensInput(Strict):
    """One uncertain input of a sensitivity study: a D-H parameter error and its tolerance ±t."""

    parameter: schema.text(limits.NAME, min_length=1)
    distribution: _DISTRIBUTIONS | None = None
    k: _K | None = None
    #: ±t ≤ 10 mm or ≤ 1°, as for a rig's static errors
    tolerance_mm: _b(gt=0, le=schema.MAX_ERROR_MM, unit="mm") | None = None
    tolerance_um: _b(gt=0, le=1e3 * schema.MAX_ERROR_MM, unit="um") | None = None
    tolerance_rad: _b(gt=0, le=math.radians(schema.MAX_ERROR_DEG), unit="rad") | None = None
    tolerance_urad: _b(gt=0, le=1e6 * math.radians(schema.MAX_ERROR_DEG), unit="urad") | None = None
    tolerance_deg: _b(gt=0, le=schema.MAX_ERROR_DEG, unit="deg") | None = None
    tolerance_arcsec: _b(gt=0, le=3600 * schema.MAX_ERROR_DEG, unit="arcsec") | None = None

    def tolerance(self) -> tuple[float, str]:
        given = [(k.removeprefix("tolerance_"), v) for k, v in self if k.startswith("tolerance_") and v is not None]
        if len(given) != 1:
            raise ValueError(
                "give exactly one tolerance_<unit> (mm, um, rad, urad, deg or arcsec)"
                + (f"; got {', '.join('tolerance_' + u for u, _ in given)}" if given else "")
            )
        unit, value = given[0]
        return value, unit


class _Sensitivity(Strict):
    method: Literal["sobol", "morris"] = "sobol"
    modes: list[str] = Field(default=["none"], min_length=1)
    outputs: list[_OUTPUTS] = Field(default=["max_gap", "std_gap", "pass", "axial", "tilt_x", "tilt_y"], min_length=1)
    samples: _b(ge=2, le=10**7, integer=True) = 1024
    second_order: bool = True
    bootstrap: _b(ge=10, le=100_000, integer=True) = 100
    confidence: _FRACTION = 0.95
    fixed_part: Literal["nominal", "inputs"] = "nominal"
    known_static: Literal["inputs", "rig"] = "inputs"
    distribution: _DISTRIBUTIONS = "normal"
    k: _K = 3.0
    morris_trajectories: _b(ge=2, le=10**6, integer=True) = 100
    morris_levels: _b(ge=2, le=1000, integer=True) = 4
    seed: _SEED | None = None
    inputs: list[_SensInput] = Field(min_length=1)

    _modes = field_validator("modes")(classmethod(lambda cls, v: _check_modes(v)))


_CRITERIA = Literal["deviation", "decline", "qualified", "equivalence", "ks", "anderson", "welch"]


class _Validation(Strict):
    """Acceptance criteria of an experiment-vs-simulation validation (docs/validation.md)."""

    reference_group: schema.text(limits.NAME) = "none"
    criteria: list[_CRITERIA] = Field(default=["deviation", "decline", "qualified"], min_length=1)
    indexes: list[Literal["max_gap", "std_gap"]] = Field(default=["max_gap", "std_gap"], min_length=1)
    deviation_max: _b(gt=0, le=10) = 0.20
    decline_deviation_max_pts: _b(gt=0, le=100) = 5.0
    qualified_rate_min: _RATE = 0.95
    qualified_pooled: bool = False  #: one qualified-rate verdict over all compensated groups
    equivalence_margin: _FRACTION = 0.20
    alpha: _b(gt=0, lt=0.5) = 0.05
    confidence: _FRACTION = 0.95

    @field_validator("criteria", "indexes")
    @classmethod
    def _unique(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("must not repeat an entry")
        return v


def _count(limit: limits.Count):
    """A whole number within ``limit`` (:mod:`tolerance.limits`), stated in its words."""
    return _b(ge=limit.lo, le=limit.hi, integer=True, text=limit.rule)


#: Each cost model's formula (t in the entry's unit) and the coefficients it uses.
_COST_FORMS = {"reciprocal": "A + B/t", "reciprocal_power": "A + B/t^k", "exponential": "A·e^(−B·t)"}
_COEFFICIENTS = {"reciprocal": ("A", "B"), "reciprocal_power": ("A", "B", "k"), "exponential": ("A", "B")}


def _uses(cost: str | None, key: str) -> bool:
    """Whether the cost model ``cost`` (None: none) has the coefficient ``key``."""
    return key in _COEFFICIENTS.get(cost, ())


#: Coefficients A and B of an allocation cost (cost units; any finite scale up to this).
MAX_COST = 1e15
_ALLOC_UNITS = Literal["um", "mm", "arcsec", "deg", "urad", "rad"]


class _AllocVariable(Strict):
    select: schema.text(limits.NAME, min_length=1)
    unit: _ALLOC_UNITS
    cost: Literal["reciprocal_power", "reciprocal", "exponential"] | None = None
    A: _b(ge=0, le=MAX_COST) = 0.0
    B: _b(gt=0, le=MAX_COST) | None = None
    k: _K = 1.0
    #: start > 0 and bounds ≥ 0, each ≤ 10 mm or ≤ 1° in ``unit`` (checked by _cost_complete)
    start: _b(gt=0) | None = None
    bounds: Annotated[list[_b(ge=0)], Field(min_length=2, max_length=2)] | None = None
    fixed: bool | None = None

    @model_validator(mode="after")
    def _cost_complete(self):
        kind, factor = UNITS[self.unit]
        top = float(f"{schema.ERROR[kind][1] / factor:.12g}")
        for key, values, low in (("start", [self.start], "gt"), ("bounds", self.bounds or [], "ge")):
            if any(v is not None and v > top for v in values):
                raise PydanticCustomError("range", "{rule}", {
                    "rule": ("each " if key == "bounds" else "") + schema.range_text(**{low: 0}, le=top, unit=self.unit),
                    "key": key, "value": self.bounds if key == "bounds" else self.start})
        if self.cost is not None and self.B is None:
            raise ValueError(f"cost {self.cost!r} needs its coefficient B")
        unused = [k for k in ("A", "B", "k") if k in self.model_fields_set and not _uses(self.cost, k)]
        if unused:  # a coefficient that would be ignored: the inputs would be fixed, or costed otherwise
            keys = " and ".join(unused)
            what = f"coefficient{'s' if len(unused) > 1 else ''} {keys}"
            if self.cost is None:
                raise ValueError(f'{what} given without cost; give cost = "reciprocal", "reciprocal_power" or '
                                 f'"exponential" for {keys} to apply (an input no entry gives a cost is fixed at '
                                 f"its start), or remove {keys}")
            raise ValueError(f'{what} not used by cost "{self.cost}" ({_COST_FORMS[self.cost]}); remove {keys}'
                             + (' or use cost = "reciprocal_power"' if unused == ["k"] else ""))
        if self.cost == "exponential" and not self.A > 0:
            raise ValueError("an exponential cost A·e^(−B·t) needs A > 0")
        if self.bounds is not None and not self.bounds[0] < self.bounds[1]:
            raise ValueError(f"bounds must be [lower, upper] with lower < upper; got {self.bounds}")
        return self


#: ISO 3 series of preferred numbers a drawing may round to (tolerance.analysis.allocation.drawing.SERIES).
_SERIES = Literal["R5", "R10", "R20", "R40"]


class _AllocDrawing(Strict):
    series: _SERIES | None = None
    steps: dict[_ALLOC_UNITS, _b(gt=0, le=MAX_COST)] | None = None

    @model_validator(mode="after")
    def _one_rule(self):
        if (self.series is None) == (self.steps is None):
            raise ValueError('give either series = "R5", "R10", "R20" or "R40" (ISO 3 preferred numbers) or steps = '
                             '{ um = …, arcsec = … } (a rounding step per unit), not both and not neither')
        kinds = [UNITS[u][0] for u in self.steps or {}]
        twice = sorted({k for k in kinds if kinds.count(k) > 1})
        if twice:
            raise ValueError(f"steps gives more than one unit for the {' and '.join(twice)}s; give one step per kind")
        return self


class _Allocation(Strict):
    method: Literal["monte_carlo"] = "monte_carlo"  # max(Δ) has a kink at zero error: no linear method for the rig
    modes: list[str] = Field(default=["II-2"], min_length=1)
    target: _FRACTION = 0.99
    confidence: _FRACTION = 0.95
    samples: _count(limits.CRN_SAMPLES) = 4096
    verify_samples: _count(limits.VERIFY_SAMPLES) = 200_000
    distribution: Literal["normal", "uniform"] = "normal"
    k: _K = 3.0
    tradeoff_targets: list[_FRACTION] = [0.90, 0.95, 0.99, 0.995]
    tradeoff_modes: list[str] = ["none", "I", "II-2"]
    maxiter: _b(ge=1, le=10_000, integer=True) = 40
    restarts: _b(ge=0, le=100, integer=True) = 2
    seed: _SEED | None = None
    cost_note: schema.text(limits.NOTE) = ""
    cost_unit: schema.text(limits.NAME, min_length=1) = "cost units"
    drawing: _AllocDrawing | None = None
    variables: list[_AllocVariable] = Field(min_length=1)

    _modes = field_validator("modes")(classmethod(lambda cls, v: _check_modes(v)))

    @field_validator("tradeoff_modes")
    @classmethod
    def _tradeoff_modes(cls, v):
        return _check_modes(v) if v else v

    @field_validator("tradeoff_targets")
    @classmethod
    def _tradeoff_targets(cls, v):
        problem = limits.TARGETS.problem(v)
        if problem is not None:
            raise ValueError(problem)
        return v


class _StudyFile(Strict):
    study: _StudyMeta
    scenario: _Scenario
    model: _Model = _Model()
    errors: _Errors = _Errors()
    compensation: _Compensation = _Compensation()
    output: _Output = _Output()
    report: _Report = _Report()
    sensitivity: _Sensitivity | None = None
    validation: _Validation = _Validation()
    allocation: _Allocation | None = None
    adaptive: _Adaptive = _Adaptive()


def load_study(path, overrides=()) -> Study:
    """Read and validate a study file.

    ``overrides`` is a list of ``KEY=VALUE`` strings, as ``--set`` takes them
    (:mod:`tolerance.study.overrides`): each is applied to the study file's document (or, as
    ``rig.KEY=VALUE``, to its rig file's) before validation, and an error on an overridden
    value names that item (``overrides item "KEY=VALUE"``; the command line passes
    :class:`~tolerance.study.overrides.Override` objects that name their ``--set`` option).
    """
    path = Path(path)
    raw = schema.read_toml(path)
    parsed = parse_overrides(overrides)
    mine = [o for o in parsed if o.file == "study"]
    rig_overrides = tuple(o for o in parsed if o.file == "rig")
    data, fields = apply_overrides(raw, mine) if mine else (raw, {})
    try:
        study = study_from_dict(data, base_dir=path.parent, path=path, rig_overrides=rig_overrides)
    except StudyFileError as exc:
        if exc.path != str(path):
            raise
        raise attribute(_hint(exc), fields, others=[o.label for o in rig_overrides]) from None
    return replace(study, sha256=hashlib.sha256(schema.read_regular(path)).hexdigest(),
                   overrides=tuple(o.text for o in parsed), override_labels=tuple(o.label for o in parsed))


def _hint(exc: StudyFileError) -> StudyFileError:
    """An unknown top-level key that is a key of one of the tables: say which (``samples`` →
    ``study.samples``), for a ``--set`` key given without its table."""
    if exc.field and "." not in exc.field and "[" not in exc.field and exc.reason.startswith("unknown key"):
        tables = [name for name, f in _StudyFile.model_fields.items()
                  if any(exc.field in getattr(t, "model_fields", {}) for t in (f.annotation, *getattr(
                      f.annotation, "__args__", ())))]
        if tables:
            alts = [f"{t}.{exc.field}" for t in tables]
            alts = ", ".join(alts[:-1]) + " or " + alts[-1] if len(alts) > 1 else alts[0]
            return StudyFileError(exc.path, exc.field, exc.reason.replace(
                "(check its spelling;", f"(did you mean {alts}?;", 1))
    return exc


def study_from_dict(data: dict, *, base_dir=".", path=None, rig_overrides=()) -> Study:
    """Validate study contents given as a dict (as read from TOML); ``rig_overrides``
    (:class:`~tolerance.study.overrides.Override` of the rig file) change its rig."""
    where = Path(path) if path is not None else Path("<study>")
    if schema.kind_of_file(data) == "rig":
        raise StudyFileError(where, None, "is a rig file (it has [[links]] and no [study] table), not a study file; "
                                          "a study names its rig in study.rig (docs/study-files.md)")
    spec: _StudyFile = schema.validate(_StudyFile, data, where)
    rig_path = Path(spec.study.rig)
    if not rig_path.is_absolute():
        rig_path = Path(base_dir) / rig_path
    given = f'"{schema.printable(spec.study.rig)}"'
    _check_rig_path(where, rig_path, given)
    rig, rig_raw = load_rig_document(rig_path, rig_overrides)

    # nominal joints: one <joint>_<unit> key per rig joint (values finite and in range: the schema)
    q = np.zeros(rig.chain.n_links)
    key_of: dict[int, str] = {}
    joints = ", ".join(schema.printable(n) for n in rig.joint_names)
    for key, value in spec.scenario.nominal_joints.items():
        fpath = f"scenario.nominal_joints.{schema.printable(key)}"
        try:
            joint, unit = schema.split_unit(key)
        except ValueError as exc:
            raise StudyFileError(where, fpath, str(exc)) from None
        if joint not in rig.joint_names:
            raise StudyFileError(where, fpath, f"rig {rig.name!r} has no joint {joint!r} (joints: {joints})")
        j = rig.joint_index(joint)
        if j in key_of:
            raise StudyFileError(where, fpath, f"joint {joint!r} is given twice; give each joint once")
        kind = joint_kind(rig.joint_units[j])
        try:
            q[j] = schema.to_internal(value, unit, kind, key)
        except ValueError as exc:
            raise StudyFileError(where, fpath, f"{exc}; got {value}") from None
        key_of[j] = key
    missing = [rig.joint_names[j] for j in range(rig.chain.n_links) if j not in key_of]
    if missing:
        raise StudyFileError(where, "scenario.nominal_joints", f"missing joint(s) {', '.join(map(repr, missing))}")
    for j, key in key_of.items():
        lo, hi = rig.limits[j]
        if not lo <= q[j] <= hi:
            _, unit = schema.split_unit(key)
            factor = UNITS[unit][1]
            raise StudyFileError(
                where, f"scenario.nominal_joints.{schema.printable(key)}",
                f"outside the rig's joint limits: must be ≥ {schema.fmt_number(float(f'{lo / factor:.12g}'))} and "
                f"≤ {schema.fmt_number(float(f'{hi / factor:.12g}'))} ({unit}); got {spec.scenario.nominal_joints[key]}",
            )

    # the inverse kinematics needs a rig that is not singular where it docks (rank min(6, joints))
    full = min(6, rig.chain.n_links)
    rank = int(np.linalg.matrix_rank(rig.chain.joint_jacobian(q)))
    if rank < full:
        raise StudyFileError(
            where, "scenario.nominal_joints",
            f"rig {rig.name!r} ({schema.printable(rig_path, 200)}) is singular at the nominal configuration: its joint "
            f"Jacobian has rank {rank} of {full}, so the poses around it cannot be commanded; "
            "check the rig's D-H values",
        )

    sc, circ = spec.scenario.fixed_part_scatter, spec.scenario.measuring_circle
    scenario = Scenario(
        nominal_q=q,
        sigma_position=sc.sigma_position_mm,
        sigma_tilt=math.radians(sc.sigma_tilt_deg),
        sigma_roll=math.radians(sc.sigma_roll_deg),
        circle=MeasuringCircle(circ.radius_mm, circ.points, math.radians(circ.phase_deg)),
        standoff=spec.scenario.standoff_mm,
    )
    comp = spec.compensation
    return Study(
        name=spec.study.name,
        title=spec.study.title or spec.study.name,
        description=spec.study.description,
        rig=rig.scaled(spec.errors.static_scale),
        scenario=scenario,
        modes=tuple(parse_mode(m) for m in comp.modes),
        compensation=Compensation(kappa=comp.kappa, lam=comp.lambda_, exclude_beta=comp.exclude_beta),
        options=ModelOptions(gap=spec.model.gap, pose_error=spec.model.pose_error),
        samples=spec.study.samples,
        seed=spec.study.seed,
        threshold=spec.study.threshold_mm,
        confidence=spec.study.confidence,
        upper_limit=spec.study.upper_limit,
        samples_format=spec.output.samples_format,
        chunk_size=spec.output.chunk_size,
        static_scale=spec.errors.static_scale,
        qualified_rate_target=spec.report.qualified_rate_target,
        histogram_bins=spec.report.histogram_bins,
        sensitivity=_sensitivity_spec(spec.sensitivity, where),
        validation=ValidationSpec(**_plain(spec.validation)),
        allocation=_allocation_spec(spec.allocation),
        adaptive=AdaptiveSpec(**_plain(spec.adaptive)),
        path=str(path) if path is not None else None,
        raw=copy.deepcopy(data),
        rig_raw=rig_raw,
    )


def _check_rig_path(where: Path, rig_path: Path, given: str) -> None:
    """``study.rig`` names a regular file: a StudyFileError saying what it is otherwise (missing, a
    directory, a FIFO or a device, which are never opened: reading one could block or not end)."""
    shown = schema.printable(rig_path, 200)
    try:
        mode = rig_path.stat().st_mode
    except FileNotFoundError:
        raise StudyFileError(where, "study.rig", f"rig file not found ({shown}); got {given}") from None
    except OSError as exc:
        raise StudyFileError(where, "study.rig", f"cannot be read ({shown}: {schema.printable(exc, 200)}); "
                                                 f"got {given}") from None
    if stat.S_ISDIR(mode):
        raise StudyFileError(where, "study.rig", f"is a directory ({shown}), not a rig file; got {given}")
    kind = schema.not_regular(mode)
    if kind is not None:
        raise StudyFileError(where, "study.rig", f"is {kind} ({shown}), not a regular file; give the path of a "
                                                 f"rig file (TOML); got {given}")


def _plain(model) -> dict:
    """A pydantic table as a dict of plain values (lists become tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in model.model_dump().items()}


def _sensitivity_spec(table, where) -> SensitivitySpec | None:
    """The frozen [sensitivity] table; each input must give exactly one tolerance_<unit>."""
    if table is None:
        return None
    inputs = []
    for i, item in enumerate(table.inputs):
        try:
            value, unit = item.tolerance()
        except ValueError as exc:
            raise StudyFileError(where, f"sensitivity.inputs[{i}]", str(exc)) from None
        inputs.append(SensitivityInputSpec(item.parameter, value, unit, item.distribution, item.k))
    fields = {k: v for k, v in _plain(table).items() if k != "inputs"}
    return SensitivitySpec(inputs=tuple(inputs), **fields)


def _allocation_spec(table) -> AllocationSpec | None:
    """The frozen [allocation] table."""
    if table is None:
        return None
    variables = tuple(AllocationVariable(**{k: tuple(v) if isinstance(v, list) else v for k, v in var.model_dump().items()})
                      for var in table.variables)
    fields = {k: v for k, v in _plain(table).items() if k not in ("variables", "drawing")}
    drawing = None
    if table.drawing is not None:
        drawing = AllocationDrawing(series=table.drawing.series,
                                    steps=tuple((table.drawing.steps or {}).items()))
    return AllocationSpec(variables=variables, drawing=drawing, **fields)
