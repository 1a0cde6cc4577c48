"""tolerance: statistical tolerance analysis of multi-DOF docking equipment.

Kinematic error model (five-parameter D-H chains), docking-gap model, NC-command
compensation, Monte Carlo docking simulation and its statistics, global
sensitivity, validation against measurements, tolerance allocation. The model and
methods are described in ``docs/methods.md``; conventions in ``docs/conventions.md``.

The package is laid out along the data flow::

    study/ (files → frozen objects) → model/ (numerics) → simulation/ (Monte Carlo)
    → analysis/ (accuracy, sensitivity, validation, allocation) → results/ (run
    folders) → report/ (layout) → cli

with statistics/ (estimators, block summaries) below simulation/ and analysis/, which
both use it, and the vocabulary (quantities, limits, errors) below everything.

>>> import tolerance
>>> result = tolerance.run_study("studies/zhou2022.toml", samples=20_000)  # doctest: +SKIP
>>> result.to_frame()                                                       # doctest: +SKIP
"""

__version__ = "0.1.0"

from .errors import DataFileError, OutputExistsError, StudyFileError, ToleranceError  # noqa: E402

#: Public names loaded on first use, so that ``import tolerance`` stays fast.
_LAZY = {
    "Rig": "model.rig",
    "load_rig": "study.rig_file",
    "Study": "study.spec",
    "load_study": "study.study_file",
    "StudyResult": "analysis.accuracy",
    "run_study": "analysis.accuracy",
    "SensitivityResult": "analysis.sensitivity.result",
    "run_sensitivity": "analysis.sensitivity.run",
    "ValidationResult": "analysis.validation.result",
    "run_validation": "analysis.validation.run",
    "RigAllocation": "analysis.allocation.rig_study",
    "run_allocation": "analysis.allocation.rig_study",
    "ExecutionOptions": "simulation.execution",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_LAZY])


__all__ = [
    "__version__",
    "ToleranceError",
    "StudyFileError",
    "DataFileError",
    "OutputExistsError",
    *_LAZY,
]
