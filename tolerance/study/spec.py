"""A validated, resolved study: frozen objects in internal units (mm, rad).

:mod:`tolerance.study.study_file` reads a study file into these; nothing here reads
files. The ``[sensitivity]`` and ``[validation]`` tables become the frozen
:class:`SensitivitySpec` and :class:`ValidationSpec`.
"""

from __future__ import annotations

import copy
import operator
import secrets
from dataclasses import dataclass, field, replace

from ..errors import ArgumentError
from ..limits import RUN_SAMPLES
from ..model.compensation import Compensation, Mode
from ..model.rig import Rig
from ..model.scenario import ModelOptions, Scenario
from ..quantities import check_seed

#: Most rotors of a run (:data:`tolerance.limits.RUN_SAMPLES`; whether they fit in memory is checked when the run starts).
MAX_SAMPLES = RUN_SAMPLES.hi
#: ``samples = "auto"``: the number of rotors is chosen by the adaptive procedure (methods §6.6).
AUTO = "auto"

__all__ = ["Study", "AdaptiveSpec", "AUTO", "SensitivitySpec", "SensitivityInputSpec", "ValidationSpec", "AllocationSpec", "AllocationVariable",
           "AllocationDrawing"]


@dataclass(frozen=True)
class AdaptiveSpec:
    """The ``[adaptive]`` table: the rule of a run with ``samples = "auto"`` (methods §6.6)."""

    significant_digits: int = 2  #: n_dig of JCGM 101 7.9.2
    qualified_half_width: float | None = None  #: most half-width of each mode's qualified-rate interval; None: no rule
    max_samples: int = 1_000_000  #: hard cap on the rotors of the run
    block_rotors: int | None = None  #: rotors per adaptive block; None: max(J, 10^4) (JCGM 101 7.9.4 b)


@dataclass(frozen=True)
class SensitivityInputSpec:
    """One input of the ``[sensitivity]`` table as given: a parameter and its tolerance ±t."""

    parameter: str
    tolerance: float  #: in ``unit``, as given
    unit: str  #: the unit suffix it was given in (mm, um, rad, urad, deg, arcsec)
    distribution: str | None = None  #: None: the table's default
    k: float | None = None  #: None: the table's default


@dataclass(frozen=True)
class SensitivitySpec:
    """The ``[sensitivity]`` table (docs/sensitivity.md)."""

    inputs: tuple[SensitivityInputSpec, ...]
    method: str = "sobol"
    modes: tuple[str, ...] = ("none",)
    outputs: tuple[str, ...] = ("max_gap", "std_gap", "pass", "axial", "tilt_x", "tilt_y")
    samples: int = 1024  #: Sobol base samples N
    second_order: bool = True
    bootstrap: int = 100
    confidence: float = 0.95
    fixed_part: str = "nominal"
    known_static: str = "inputs"
    distribution: str = "normal"
    k: float = 3.0
    morris_trajectories: int = 100
    morris_levels: int = 4
    seed: int | None = None


@dataclass(frozen=True)
class ValidationSpec:
    """The ``[validation]`` acceptance criteria (docs/validation.md)."""

    reference_group: str = "none"
    criteria: tuple[str, ...] = ("deviation", "decline", "qualified")
    indexes: tuple[str, ...] = ("max_gap", "std_gap")
    deviation_max: float = 0.20
    decline_deviation_max_pts: float = 5.0
    qualified_rate_min: float = 0.95
    qualified_pooled: bool = False  #: one qualified-rate verdict over all compensated groups
    equivalence_margin: float = 0.20
    alpha: float = 0.05
    confidence: float = 0.95


@dataclass(frozen=True)
class AllocationVariable:
    """One ``[[allocation.variables]]`` entry: which design inputs it sets, and how.

    ``select`` is a selector (``static``, ``static.length``, ``static.angle``,
    ``drives``, ``identification``, ``identification.length``,
    ``identification.angle``) or a name (``Y.da``, ``link4.da``, a drive ``alpha`` or
    ``elevators``). Values are in ``unit`` (``um``, ``mm``, ``arcsec``, ``deg``, ``urad``,
    ``rad``): ``start`` (default: the rig's value), ``bounds``, and the cost
    ``A + B/t^k`` (``reciprocal_power``, ``reciprocal``: k = 1) or ``A·e^(−B·t)``
    (``exponential``) with t in ``unit``.
    """

    select: str
    unit: str
    cost: str | None = None
    A: float = 0.0
    B: float | None = None
    k: float = 1.0
    start: float | None = None
    bounds: tuple[float, float] | None = None
    fixed: bool | None = None


@dataclass(frozen=True)
class AllocationDrawing:
    """The ``[allocation.drawing]`` table: round the allocated tolerances to drawing values, ISO 3
    preferred numbers of ``series`` or multiples of a step per unit (``steps``: (unit, step) pairs,
    at most one unit per kind, length or angle)."""

    series: str | None = None
    steps: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class AllocationSpec:
    """The ``[allocation]`` table (docs/allocation.md)."""

    variables: tuple[AllocationVariable, ...]
    method: str = "monte_carlo"
    modes: tuple[str, ...] = ("II-2",)
    target: float = 0.99
    confidence: float = 0.95
    samples: int = 4096
    verify_samples: int = 200_000
    distribution: str = "normal"
    k: float = 3.0
    tradeoff_targets: tuple[float, ...] = (0.90, 0.95, 0.99, 0.995)
    tradeoff_modes: tuple[str, ...] = ("none", "I", "II-2")
    maxiter: int = 40
    restarts: int = 2
    seed: int | None = None
    cost_note: str = ""
    cost_unit: str = "cost units"
    drawing: AllocationDrawing | None = None


@dataclass(frozen=True, eq=False)
class Study:
    """A validated, resolved study: everything a run needs, in internal units."""

    name: str
    title: str
    description: str
    rig: Rig  #: the rig with the study's static-error scale applied
    scenario: Scenario
    modes: tuple[Mode, ...]
    compensation: Compensation
    options: ModelOptions
    samples: int | str  #: rotors, or ``"auto"`` (:data:`AUTO`): chosen by the [adaptive] rule
    seed: int | None
    threshold: float  #: mm
    confidence: float
    upper_limit: str  #: "percentile" or "normal" (methods §7)
    samples_format: str
    chunk_size: int
    static_scale: float
    qualified_rate_target: float = 0.95  #: fraction, for the report's conclusion
    histogram_bins: int = 70
    sensitivity: SensitivitySpec | None = None  #: the [sensitivity] table, if the study has one
    validation: ValidationSpec = field(default_factory=lambda: ValidationSpec())  #: the [validation] table
    allocation: AllocationSpec | None = None  #: the [allocation] table, if the study has one
    adaptive: AdaptiveSpec = field(default_factory=lambda: AdaptiveSpec())  #: the [adaptive] table
    path: str | None = None
    sha256: str | None = None
    raw: dict = field(default_factory=dict, repr=False)  #: the file's contents (with the --set overrides applied)
    #: the ``--set KEY=VALUE`` overrides applied to the study and rig files, as given
    overrides: tuple[str, ...] = ()
    #: how messages name those overrides: ``--set KEY=VALUE`` from the command line,
    #: ``overrides item "KEY=VALUE"`` from Python (:func:`tolerance.study.overrides.label_of`)
    override_labels: tuple[str, ...] = ()
    #: the rig file's contents as changed by ``--set rig.…`` overrides; None if the rig is the file as it is
    rig_raw: dict | None = field(default=None, repr=False)

    @property
    def auto(self) -> bool:
        """The number of rotors is chosen by the adaptive procedure (``samples = "auto"``)."""
        return self.samples == AUTO

    def with_overrides(self, *, samples: int | str | None = None, seed: int | None = None) -> Study:
        """A copy with ``samples`` (a number, or ``"auto"``) and/or ``seed`` replaced (command-line overrides)."""
        if samples is not None and samples != AUTO and not RUN_SAMPLES.holds(samples):
            raise ArgumentError("samples", samples, f'{RUN_SAMPLES.rule}, or "{AUTO}"')
        if seed is not None:
            try:
                check_seed(seed)
            except ValueError as exc:
                raise ArgumentError("seed", seed, str(exc)) from None
        return replace(
            self,
            samples=self.samples if samples is None else samples if samples == AUTO else operator.index(samples),
            seed=self.seed if seed is None else int(seed),
        )

    def resolved_seed(self) -> tuple[Study, str]:
        """Fill in a seed if none was given; returns (study, where the seed came from)."""
        if self.seed is not None:
            return self, "study"
        return replace(self, seed=secrets.randbits(63)), "drawn"

    def resolved_dict(self, rig_path: str | None = None) -> dict:
        """The study file's contents with the values this run used filled in."""
        data = copy.deepcopy(self.raw)
        data["study"]["samples"] = self.samples
        if self.seed is not None:
            data["study"]["seed"] = self.seed
        if rig_path is not None:
            data["study"]["rig"] = rig_path
        return data
