"""The docking engines behind one capability check: NumPy everywhere, numba where it applies."""

from __future__ import annotations

from contextlib import contextmanager

from ..errors import ArgumentError, ToleranceError
from ..model.ik_zhou2022 import ZHOU2022
from ..model.rig import Rig
from ..model.scenario import ModelOptions
from .numpy_engine import simulate_dockings

__all__ = ["ENGINES", "numba_supports", "select_engine", "resolve_engine", "resolve_threads", "numba_threads",
           "compile_pending", "engine_loader"]

ENGINES = ("auto", "numpy", "numba")


def numba_supports(rig: Rig | None, options: ModelOptions) -> str | None:
    """Why the numba engine cannot run this model (None if it can)."""
    if options.pose_error != "first_order":
        return f"it implements pose_error = \"first_order\" only (got \"{options.pose_error}\")"
    if rig is not None and not (rig.closed_form == ZHOU2022):
        return f"rig {rig.name!r} has no closed-form inverse kinematics"
    return None


def select_engine(options: ModelOptions, engine: str, rig: Rig | None = None):
    """The docking function of the requested engine (``auto`` prefers numba)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}; got {engine!r}")
    if engine == "numpy":
        return simulate_dockings, "numpy"
    why = numba_supports(rig, options)
    if why is not None:
        if engine == "numba":
            raise ArgumentError("engine", "numba", f"cannot run this study: {why}; use numpy or auto")
        return simulate_dockings, "numpy"
    from .kernel import simulate_dockings_numba

    if not _numba_available():
        if engine == "numba":
            raise ToleranceError("engine numba requested but numba is not installed") from None
        return simulate_dockings, "numpy"
    return simulate_dockings_numba, "numba"


def _numba_available() -> bool:
    """numba can run the compiled engine: its ahead-of-time kernel loads (no numba import), or
    numba is importable."""
    import importlib.util
    import sys

    from .kernel import aot

    if "numba" in sys.modules or aot.load() is not None:
        return True
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


@contextmanager
def numba_threads(n: int):
    """The compiled kernel's thread count of the calling thread set to ``n``, restored afterwards
    (:func:`~.kernel.chunks.requested_threads`, which both loaders read; numba's own count is not
    touched)."""
    from .kernel.chunks import requested_threads, set_requested_threads

    before = requested_threads()
    set_requested_threads(n)
    try:
        yield
    finally:
        set_requested_threads(before)


def resolve_threads(engine: str, workers: int = 1, threads: int | None = None) -> int:
    """Compiled-kernel threads per process that :func:`~tolerance.simulation.monte_carlo.monte_carlo` uses.

    ``engine`` is the engine that runs (``"numpy"`` or ``"numba"``, as from
    :func:`resolve_engine`). The NumPy engine and worker processes (``workers > 1``,
    one single-threaded kernel per process, so that processes × threads never exceed
    the cores asked for) use 1; otherwise ``threads``, default numba's current thread
    count (all cores unless ``NUMBA_NUM_THREADS`` or ``numba.set_num_threads`` say
    otherwise), at most ``NUMBA_NUM_THREADS``. Never changes the numbers.
    """
    if threads is not None and int(threads) < 1:
        raise ValueError(f"threads must be ≥ 1; got {threads}")
    if engine != "numba" or workers > 1:
        return 1
    import sys

    from .kernel.chunks import current_threads, default_threads

    numba = sys.modules.get("numba")  # not imported: its defaults, without importing it
    if threads is None:
        return current_threads()
    cap = int(numba.config.NUMBA_NUM_THREADS) if numba is not None else default_threads()
    return max(1, min(int(threads), cap))



def resolve_engine(options: ModelOptions, engine: str = "auto", rig: Rig | None = None) -> str:
    """Name of the engine that ``engine`` selects for these options (and rig)."""
    return select_engine(options, engine, rig)[1]


def compile_pending(here=None) -> bool:
    """True if the compiled engine has no cache yet, so that its first use compiles it (about
    20–40 s): no ahead-of-time kernel loads, and numba's cache folder of the kernel (``here``, by
    default the one numba uses) holds no marker of a docking on the current sources
    (:func:`~.kernel.sources.ready_marker`, left by :func:`~.kernel.jit.mark_compiled`)."""
    import os
    from pathlib import Path

    from .kernel import sources

    if os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("NUMBA_DISABLE_JIT"):
        return False  # a cache elsewhere, or no compiling at all: nothing to say
    if here is None:
        from .kernel import aot

        if aot.load() is not None:
            return False  # the ahead-of-time kernel runs: nothing is compiled
        from .kernel.jit import cache_folder

        here = cache_folder()
        if here is None:
            return False
    return not (Path(here) / sources.ready_marker()).is_file()


def engine_loader(engine: str | None) -> str | None:
    """How the compiled engine's kernel was loaded, for the provenance: ``"aot"`` (the
    ahead-of-time object, :mod:`.kernel.aot`) or ``"jit"`` (numba's dispatcher); the loader of
    this process's last compiled docking, else the one it would use (worker processes load
    from the same cache); None for another engine."""
    if engine != "numba":
        return None
    from .kernel import aot, last_loader

    return last_loader() or ("aot" if aot.load() is not None else "jit")
