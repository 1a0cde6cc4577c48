"""The project's vocabulary: the docking indexes, units, symbols, labels, bounds and the random block.

Defined here once and used by the numerics, the files and the reports
(``docs/conventions.md``).

Naming rule. Inside the package every length is in millimetres and every angle in
radians, and Python names carry no unit (``threshold``, ``sigma_position``). Names
in files — study and rig keys, result fields, CSV columns — carry their unit as a
suffix (``threshold_mm``, ``max_gap_mm``, ``tol_arcsec``); :func:`index_field` and
:data:`UNITS` convert between the two.

The two docking indexes of one docking (methods §4.4) are ``max_gap`` (max(Δ)) and
``std_gap`` (σ(Δ)); "indexes" always means these two, "indices" the Sobol indices of
a sensitivity analysis.
"""

from __future__ import annotations

import math

from .errors import value_text

__all__ = [
    "INDEXES",
    "INDEX_SYMBOL",
    "index_field",
    "ARCSEC",
    "UNITS",
    "unit_kind",
    "parameter_kind",
    "joint_kind",
    "MAX_SEED",
    "RNG_BLOCK",
    "check_seed",
    "OUTPUTS",
    "output_label",
    "POSE_OUTPUTS",
    "FIXED_PART_AXES",
    "UPPER_KINDS",
    "upper_label",
    "HISTOGRAM_TOP",
]

#: The two docking indexes, in the order every table lists them.
INDEXES = ("max_gap", "std_gap")
#: Their symbols.
INDEX_SYMBOL = {"max_gap": "max(Δ)", "std_gap": "σ(Δ)"}


def index_field(index: str) -> str:
    """The file name of an index: ``"max_gap"`` → ``"max_gap_mm"``."""
    if index not in INDEX_SYMBOL:
        raise ValueError(f"index must be one of {', '.join(INDEXES)}; got {index!r}")
    return f"{index}_mm"


#: One arcsecond in radians.
ARCSEC = math.pi / (180.0 * 3600.0)

#: Unit suffix → (kind, factor to mm or rad).
UNITS = {
    "mm": ("length", 1.0),
    "um": ("length", 1e-3),
    "m": ("length", 1e3),
    "rad": ("angle", 1.0),
    "urad": ("angle", 1e-6),
    "deg": ("angle", math.pi / 180.0),
    "arcsec": ("angle", ARCSEC),
}


def unit_kind(unit: str) -> str:
    """``"length"`` or ``"angle"`` of a unit suffix."""
    return UNITS[unit][0]


def parameter_kind(param: str) -> str:
    """Kind of a D-H parameter (or its error): ``d`` and ``a`` are lengths, θ, α, β angles."""
    return "length" if param in ("d", "a") else "angle"


def joint_kind(joint_unit: str) -> str:
    """Kind of a joint variable from its internal unit (``"mm"`` or ``"rad"``)."""
    return "length" if joint_unit == "mm" else "angle"


#: Seeds are stored in TOML, whose integers are signed 64-bit.
MAX_SEED = 2**63 - 1
#: Rotors per random block: a seed's random numbers are drawn block by block
#: (:mod:`tolerance.simulation.random`) and a run's values are summarised block by block
#: (:mod:`tolerance.statistics.block_summary`). Part of the definition of a seed's random
#: numbers: changing it changes every result, so it is a constant, recorded in provenance.
RNG_BLOCK = 4096


def check_seed(seed: int) -> int:
    """``seed`` as an int in 0..MAX_SEED; ValueError (naming the range) otherwise."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"must be a whole number in 0..2**63-1; got {value_text(seed, repr)}")
    return int(seed)


#: Quantities of interest of a sensitivity analysis:
#: key → (label, unit of the internal value, display unit, display factor).
OUTPUTS = {
    "max_gap": ("max(Δ)", "mm", "mm", 1.0),
    "std_gap": ("σ(Δ)", "mm", "mm", 1.0),
    "pass": ("pass indicator (max(Δ) ≤ threshold)", "", "", 1.0),
    "axial": ("axial pose error dz", "mm", "µm", 1e3),
    "tilt_x": ("tilt about x", "rad", "µrad", 1e6),
    "tilt_y": ("tilt about y", "rad", "µrad", 1e6),
}

#: The outputs that are pose-error components, in the order the engines' ``pose=True`` returns
#: them (``[dz, tilt about x, tilt about y]``); the other outputs need only the gaps. They are smooth
#: in the errors, so a linear (RSS) contribution applies to them (max(Δ), σ(Δ) and the pass
#: indicator have a kink at zero error).
POSE_OUTPUTS = ("axial", "tilt_x", "tilt_y")

#: The six axes of the fixed part's pose offset, in draw order: they name the fixed-part inputs
#: (``fixed_part.x`` …) and a rotor's pose normals (``x_F`` …, :func:`~tolerance.simulation.random.draw_order`).
FIXED_PART_AXES = ("x", "y", "z", "alpha", "beta", "gamma")


#: How the upper limit U of the interval is defined (methods §7).
UPPER_KINDS = ("percentile", "normal")

#: The percentile (in %) at which a report's histograms end: their axis runs to the largest of the
#: modes' (exact, like every percentile of a run, so that a run without samples draws the same bins).
HISTOGRAM_TOP = 99.9


def upper_label(upper_limit: str, confidence: float) -> str:
    """What the "upper limit of the interval" (U95) is, in words: e.g. "97.5th percentile"."""
    q = 0.5 + confidence / 2
    if upper_limit == "percentile":
        return f"{100 * q:g}th percentile"
    from scipy import stats

    return f"mean + {float(stats.norm.ppf(q)):.2f}·SD"



def output_label(key: str) -> str:
    """Short label of an output for tables and figure titles (``pass indicator``, ``max(Δ)`` …)."""
    return "pass indicator" if key == "pass" else OUTPUTS[key][0]
