"""The kernel's source files and their digest, the key of its compiled forms (numba-free).

Numba keys its on-disk cache of a function on that function's own file only; the kernel's entry
points (:mod:`.jit`) inline the code of every file in :data:`COMPILED`, so they carry
:func:`digest` in their closure, which numba's cache key includes: an edit of any of these files
compiles the kernel afresh, and nothing is deleted. The ahead-of-time object (:mod:`.aot`) is
keyed on the same digest.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["COMPILED", "HERE", "digest", "ready_marker"]

#: What numba compiles into the kernel, beside this module (the structures define its types).
COMPILED = ("args.py", "lanes.py", "primitives.py", "stages.py", "jit.py")
HERE = Path(__file__).resolve().parent


def digest(names=COMPILED, here: Path = HERE) -> str:
    """The sha256 of the files ``names`` in ``here``, each with its name."""
    h = hashlib.sha256()
    for name in names:
        h.update(name.encode() + b"\0" + (Path(here) / name).read_bytes())
    return h.hexdigest()


def ready_marker(key: str | None = None) -> str:
    """The name of the file that a JIT docking on sources of digest ``key`` (default: these)
    leaves in numba's cache folder (:func:`.jit.mark_compiled`)."""
    return f"tolerance-kernel-{(key or digest())[:20]}.ready"
