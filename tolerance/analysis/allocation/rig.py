"""The docking rig as an allocation model: D-H tolerances, drive grades and identification accuracy.

One row of the model's input is one simulated docking (methods §10.2):

* the rig it docks on has static D-H errors drawn from their tolerances (24 inputs,
  deviations from the nominal geometry);
* its drives scatter with their precisions (one input per drive source: the motion
  error of the source; the elevator pair's two sources share one design variable);
* the compensator knows the static errors up to the identification error (24 inputs,
  one design variable for the lengths and one for the angles), when the study makes
  identification part of the allocation; otherwise it knows them exactly. A model whose
  modes are all ``none`` does not use the identification: its inputs are then fixed and
  cost nothing (a mode is charged only for what it uses);
* the fixed part's pose scatters as in the study (six fixed inputs).

The output is max(Δ) of the docking in each requested compensation mode (one column per
mode), by the compiled engine where it applies.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ...errors import AllocationError, StudyFileError
from ...limits import MODES
from ...model.compensation import parse_mode
from ...model.kinematics import PARAMETERS
from ...quantities import FIXED_PART_AXES, UNITS, parameter_kind, unit_kind
from ...simulation.design_rows import DesignColumns, DesignDocking, dock_design_rows
from ...study.spec import AllocationVariable, Study
from ..sensitivity.inputs import parse_parameter
from .costs import Cost
from .drawing import Drawing
from .inputs import Input, Requirement

__all__ = ["RigModel", "LinearPoseSurrogate", "linear_pose_surrogate", "rig_model", "rig_inputs", "rig_requirement", "SELECTORS", "display_unit",
           "rig_drawing", "UNIT_LABELS"]

#: Selectors of ``[[allocation.variables]]`` entries besides single names.
SELECTORS = ("static", "static.length", "static.angle", "drives", "identification", "identification.length",
             "identification.angle")
#: Unit a tolerance of each kind is shown in (reports, tables).
DISPLAY_UNITS = {"length": "um", "angle": "arcsec"}
#: How a unit of a drawing value is printed.
UNIT_LABELS = {"um": "µm", "mm": "mm", "arcsec": "″", "deg": "°", "urad": "µrad", "rad": "rad"}
#: Default lower bound (in the display unit) of a tolerance no entry bounds.
_FLOOR = 1e-3
_ROWS = 16384


def display_unit(kind: str) -> tuple[str, float]:
    """``(unit, factor to internal)`` in which tolerances of ``kind`` are shown."""
    unit = DISPLAY_UNITS[kind]
    return unit, UNITS[unit][1]


@dataclass(frozen=True)
class _Slot:
    """Where a rig input goes: ``kind`` static / drive / identification / fixed_part and its index."""

    kind: str
    index: int
    quantity: str  #: "length" or "angle"
    label: str  #: the mechanism's name, e.g. "Z.dalpha", "elevators", "fixed_part.x"


@dataclass(frozen=True, eq=False)
class RigModel:
    """``model(X) -> (N, m)`` max(Δ) (mm) per docking and mode; X columns follow :attr:`slots`."""

    study: Study
    modes: tuple
    slots: tuple[_Slot, ...]
    engine: str = "auto"
    threads: int | None = None

    def __call__(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        out = np.empty((X.shape[0], len(self.modes)))
        for lo in range(0, X.shape[0], _ROWS):
            out[lo:lo + _ROWS] = self._dock(X[lo:lo + _ROWS])
        return out

    def docking(self) -> DesignDocking:
        """The docking model of the rows, with where each column of ``X`` goes (:attr:`slots`)."""
        def cols(kind):
            return tuple((j, s.index) for j, s in enumerate(self.slots) if s.kind == kind)

        columns = DesignColumns(static=cols("static"), known="inputs", base="nominal",
                                identification=cols("identification"), sources=cols("drive"),
                                fixed_part=cols("fixed_part"))
        st = self.study
        return DesignDocking(st.rig, st.scenario, self.modes, st.compensation, st.options, columns)

    def _dock(self, X: np.ndarray, *, pose: bool = False) -> np.ndarray:
        """max(Δ) ``(n, m)``; with ``pose`` the gap-relevant pose errors ``(n, m, 3)``
        (``[dz, tilt_x, tilt_y]``, NumPy engine)."""
        if pose:
            res = dock_design_rows(self.docking(), X, engine="numpy", pose=True)
            return np.stack([res[m.name][3] for m in self.modes], axis=1)
        res = dock_design_rows(self.docking(), X, engine=self.engine, threads=self.threads)
        return np.column_stack([res[m.name][0] for m in self.modes])

    def pose_errors(self, X) -> np.ndarray:
        """``[dz (mm), tilt_x, tilt_y (rad)]`` of each docking and mode, ``(N, m, 3)``."""
        return self._dock(np.asarray(X, dtype=float), pose=True)

    def for_workers(self) -> RigModel:
        """The model that worker processes evaluate (:func:`~tolerance.analysis.allocation.verify.verify`):
        the same on the single-threaded kernel, one per process (and safe in a process forked from one
        that has run the threaded kernel)."""
        return dataclasses.replace(self, threads=1)


@dataclass(frozen=True, eq=False)
class LinearPoseSurrogate:
    """The rig model with its pose errors linearised: ``max_j |c_j · (p0 + A·x)|`` (methods §10.3).

    The three pose-error components that reach the axial gap (dz and the two tilts)
    are linear in the errors to first order, compensation included; the surrogate takes
    their derivatives ``A`` ``(m, 3, D)`` at the nominal (central differences of the
    docking model with steps ±σ of each input) and keeps the exact gap geometry: the
    maximum over the measuring points of ``|dz + R·(tilt_x·sin φ_j − tilt_y·cos φ_j)|``.
    It is what the optimiser evaluates; every verification uses the docking model itself.
    """

    p0: np.ndarray  #: (m, 3) pose errors at the nominal
    A: np.ndarray  #: (m, 3, D)
    radius: float
    angles: np.ndarray

    def __call__(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        out = np.empty((X.shape[0], self.A.shape[0]))
        s, c = self.radius * np.sin(self.angles), self.radius * np.cos(self.angles)
        for lo in range(0, X.shape[0], _ROWS):
            P = np.einsum("nd,mkd->nmk", X[lo:lo + _ROWS], self.A)
            P += self.p0
            gap = out[lo:lo + _ROWS]  # max_j |dz + R·(tilt_x·sin φ_j − tilt_y·cos φ_j)|, point by point (small arrays)
            np.abs(P[..., 0] + P[..., 1] * s[0] - P[..., 2] * c[0], out=gap)
            g = np.empty_like(gap)
            for j in range(1, s.size):
                np.multiply(P[..., 1], s[j], out=g)
                g += P[..., 0]
                g -= P[..., 2] * c[j]
                np.maximum(gap, np.abs(g, out=g), out=gap)
        return out


def linear_pose_surrogate(model: RigModel, inputs) -> LinearPoseSurrogate:
    """The :class:`LinearPoseSurrogate` of ``model`` (axial gap only)."""
    if model.study.options.gap != "axial":
        raise StudyFileError(model.study.path or "<study>", "model.gap",
                             'the allocation surrogate needs the axial gap; got "distance"')
    D = len(inputs)
    h = np.array([i.tolerance / (i.k if i.distribution == "normal" else math.sqrt(3.0)) for i in inputs])
    X = np.zeros((2 * D + 1, D))
    X[np.arange(D), np.arange(D)] = h
    X[D + np.arange(D), np.arange(D)] = -h
    P = model.pose_errors(X)  # (2D+1, m, 3)
    A = np.ascontiguousarray(((P[:D] - P[D:2 * D]) / (2.0 * h[:, None, None])).transpose(1, 2, 0))  # C order: a fast einsum
    circle = model.study.scenario.circle
    return LinearPoseSurrogate(P[2 * D], A, float(circle.radius), circle.angles)


def _entry_matches(var: AllocationVariable, slot: _Slot, names: set[str]) -> bool:
    """A selector applies to the inputs of its kind whose quantity is its unit's
    (``drives`` in µm: the linear drives); a name applies to that input."""
    sel = var.select
    if sel in SELECTORS:
        head, _, q = sel.partition(".")
        kind = {"static": "static", "drives": "drive", "identification": "identification"}[head]
        return slot.kind == kind and slot.quantity == (q or unit_kind(var.unit))
    return sel in names


def _cost(var: AllocationVariable, factor: float) -> Cost | None:
    """The entry's cost model with t in internal units (t_unit = t / factor)."""
    if var.cost is None:
        return None
    if var.cost in ("reciprocal", "reciprocal_power"):
        k = 1.0 if var.cost == "reciprocal" else var.k
        return Cost.reciprocal_power(var.B * factor**k, k, A=var.A)
    return Cost.exponential(var.A, var.B / factor)


def _candidates(rig, spec) -> list[tuple[_Slot, float | None, set[str], float, str]]:
    """Every rig input an ``[allocation]`` table may tolerance, in column order: ``(slot, start
    tolerance (internal units) or None, the names that select it, k, its name)``: the static
    errors, the drive sources, and the identification errors of the kinds an entry selects."""
    chain = rig.chain
    cands = []
    for idx in chain.static_indices:
        link, slot_ = divmod(int(idx), 5)
        canonical = f"link{link + 1}.d{PARAMETERS[slot_]}"
        _, alias, _, _ = parse_parameter(canonical, rig)
        q = parameter_kind(PARAMETERS[slot_])
        start = abs(float(rig.static_errors[idx])) or None
        cands.append((_Slot("static", int(idx), q, alias), start, {canonical, alias}, spec.k, alias))
    for j, src in enumerate(rig.drives.sources):
        drive = rig.drives.drive_of[j] if rig.drives.drive_of else src
        q = rig.drives.kinds[j] if rig.drives.kinds else "length"
        cands.append((_Slot("drive", j, q, drive), float(rig.drives.precision[j]) or None, {src, drive},
                      rig.drives.precision_sigmas, f"drive.{src}"))
    ident_kinds = {v.select.partition(".")[2] or unit_kind(v.unit) for v in spec.variables
                   if v.select.startswith("identification")}
    if ident_kinds:
        for idx in chain.static_indices:
            link, slot_ = divmod(int(idx), 5)
            canonical = f"link{link + 1}.d{PARAMETERS[slot_]}"
            _, alias, _, _ = parse_parameter(canonical, rig)
            q = parameter_kind(PARAMETERS[slot_])
            if q not in ident_kinds:
                continue  # the compensator knows these errors exactly
            cands.append((_Slot("identification", int(idx), q, f"identification.{q}"), None,
                          {f"identification.{q}"}, 3.0, f"identification.{alias}"))
    return cands


def rig_inputs(study: Study, modes=None, *, where=None) -> tuple[list[Input], tuple[_Slot, ...]]:
    """The allocation inputs of a study's ``[allocation]`` table and where each goes in the rig.

    Start tolerances: a static error ±|its value in the rig file| (× static_scale), a
    drive its precision; identification inputs exist only where an entry selects them
    (with its ``start``). Entries apply in order, a later one overriding an earlier one.
    ``modes`` (default the table's): when none of them uses the identification (every mode
    ``none``), its inputs are fixed and carry no cost.
    """
    spec = study.allocation
    where = where or (study.path or "<study>")
    if spec is None:
        raise StudyFileError(where, "allocation", "the study has no [allocation] table; see docs/allocation.md")
    rig = study.rig
    cands = _candidates(rig, spec)
    known_names = set().union(*(c[2] for c in cands)) | set(SELECTORS)
    for i, var in enumerate(spec.variables):
        if var.select not in known_names:
            raise StudyFileError(where, f"allocation.variables[{i}].select",
                                 f"unknown parameter or selector; use one of {', '.join(SELECTORS)}, a parameter "
                                 f"(e.g. Y.da, link4.da) or a drive ({', '.join(dict.fromkeys(rig.drives.drive_of))}); "
                                 f'got "{var.select}"')
        head, _, q = var.select.partition(".")
        if var.select in SELECTORS and q and unit_kind(var.unit) != q:
            raise StudyFileError(where, f"allocation.variables[{i}].unit",
                                 f'{var.select} selects {q}s; give {"an" if q == "angle" else "a"} {q} unit; '
                                 f'got "{var.unit}"')
    inputs: list[Input] = []
    slots: list[_Slot] = []
    uses_identification = any(parse_mode(m).method != "none" if isinstance(m, str) else m.method != "none"
                              for m in (modes or spec.modes))
    for slot, start, names, k, name in cands:
        setting = {"start": start, "cost": None, "bounds": None, "fixed": False}
        matched = False
        last = None
        for i, var in enumerate(spec.variables):
            if not _entry_matches(var, slot, names):
                continue
            if unit_kind(var.unit) != slot.quantity:
                raise StudyFileError(where, f"allocation.variables[{i}].unit",
                                     f"{slot.label} is a{'n' if slot.quantity == 'angle' else ''} {slot.quantity}; "
                                     f'give {"an" if slot.quantity == "angle" else "a"} {slot.quantity} unit; got "{var.unit}"')
            matched = True
            last = i
            f = UNITS[var.unit][1]
            if var.start is not None:
                setting["start"] = var.start * f
            if var.cost is not None:
                setting["cost"] = _cost(var, f)
            if var.bounds is not None:
                setting["bounds"] = (var.bounds[0] * f, var.bounds[1] * f)
            if var.fixed is not None:
                setting["fixed"] = var.fixed
        if setting["start"] is None:
            if slot.kind == "identification":
                raise StudyFileError(where, "allocation.variables",
                                     f"{slot.label} has no start tolerance; give its [[allocation.variables]] entry "
                                     "a start = … (the identification accuracy to start from)")
            raise StudyFileError(where, "allocation.variables",
                                 f"{slot.label} has no start tolerance (its value in the rig file is 0); give one "
                                 f'with an entry select = "{slot.label}" and start = …')
        fixed = setting["fixed"] or not matched or setting["cost"] is None or (slot.kind == "identification"
                                                                               and not uses_identification)
        group = None
        if slot.kind == "identification":
            group = slot.label
        elif slot.kind == "drive" and sum(1 for s in cands if s[0].kind == "drive" and s[0].label == slot.label) > 1:
            group = slot.label
        bounds = setting["bounds"] or (_FLOOR * display_unit(slot.quantity)[1], math.inf)
        cost = setting["cost"]
        if group is not None and slot.kind == "identification" and any(s.label == slot.label for s in slots):
            cost = None  # one identification system per kind: its cost is counted once
        if slot.kind == "identification" and not uses_identification:
            cost = None  # the modes do not use it: not bought
        try:
            inputs.append(Input(name=name, nominal=0.0, tolerance=setting["start"],
                                distribution=spec.distribution if slot.kind == "static" else "normal",
                                k=k, cost=cost, bounds=bounds, fixed=fixed, group=None if fixed else group))
        except AllocationError as exc:
            field = "allocation.variables" if last is None else f"allocation.variables[{last}]"
            raise StudyFileError(where, field, f"{exc} (internal units: mm, rad)") from None
        slots.append(slot)
    for j, (axis, s) in enumerate(zip(FIXED_PART_AXES, study.scenario.pose_sigma, strict=True)):
        if s > 0:
            inputs.append(Input(name=f"fixed_part.{axis}", nominal=0.0, tolerance=3.0 * s, k=3.0, fixed=True))
            slots.append(_Slot("fixed_part", j, "length" if j < 3 else "angle", f"fixed_part.{axis}"))
    return inputs, tuple(slots)


def rig_requirement(study: Study, target: float | None = None) -> Requirement:
    """max(Δ) ≤ the study's threshold in a fraction ``target`` (default the table's) of the dockings."""
    spec = study.allocation
    return Requirement(upper=study.threshold, rate=spec.target if target is None else target,
                       confidence=spec.confidence)


def rig_model(study: Study, modes=None, *, engine: str = "auto", threads: int | None = None):
    """``(model, inputs)`` of the study's ``[allocation]`` table for ``modes`` (default the table's)."""
    if study.allocation is None:
        rig_inputs(study)  # the StudyFileError of a study without the table
    modes = MODES.check("modes", modes or study.allocation.modes)
    modes = tuple(parse_mode(m) if isinstance(m, str) else m for m in modes)
    inputs, slots = rig_inputs(study, modes)
    return RigModel(study, modes, slots, engine, threads), inputs


def rig_drawing(study: Study, model: RigModel, inputs) -> dict | None:
    """The ``[allocation.drawing]`` table as :class:`~.drawing.Drawing` per design variable (input or
    group name, as :func:`~.allocate.allocate` names them), in the display unit of its kind (µm, ″)
    or the unit of its step; None without the table. A kind without a step is a StudyFileError."""
    spec = study.allocation.drawing
    if spec is None:
        return None
    steps = {UNITS[u][0]: (u, v) for u, v in spec.steps}
    out = {}
    for inp, slot in zip(inputs, model.slots, strict=True):
        if inp.fixed:
            continue
        name = inp.group or inp.name
        if spec.series is not None:
            unit = display_unit(slot.quantity)[0]
            out[name] = Drawing.preferred(spec.series, unit=UNITS[unit][1], label=UNIT_LABELS[unit])
        elif slot.quantity in steps:
            unit, step = steps[slot.quantity]
            out[name] = Drawing.steps(step, unit=UNITS[unit][1], label=UNIT_LABELS.get(unit, unit))
        else:
            raise StudyFileError(study.path or "<study>", "allocation.drawing.steps",
                                 f"gives no step for the {slot.quantity}s ({slot.label} is one); give e.g. "
                                 + ('um = 1.0' if slot.quantity == "length" else 'arcsec = 1.0'))
    return out
