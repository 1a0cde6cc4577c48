"""tolerance: statistical tolerance analysis of multi-DOF docking equipment.

Kinematic error model (five-parameter D-H chains), docking-gap model, NC-command
compensation, Monte Carlo docking simulation and its statistics. Conventions:
``docs/conventions.md``.

>>> import tolerance
>>> result = tolerance.run_study("studies/zhou2022.toml", samples=20_000)  # doctest: +SKIP
>>> result.to_frame()                                                       # doctest: +SKIP
"""

__version__ = "0.1.0"

from .errors import DataFileError, OutputExistsError, StudyFileError, ToleranceError  # noqa: E402
from .rig import Rig, load_rig  # noqa: E402
from .study import Study, load_study  # noqa: E402

_LAZY = {"StudyResult": "run", "run_study": "run"}  # scipy.stats loads only when needed


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "__version__",
    "ToleranceError",
    "StudyFileError",
    "DataFileError",
    "OutputExistsError",
    "Rig",
    "load_rig",
    "Study",
    "load_study",
    "StudyResult",
    "run_study",
]
