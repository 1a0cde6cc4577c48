"""Numba's on-disk cache of the docking kernels, kept in step with every one of their sources.

Numba keys the cache of a jitted function on the contents of the function's own source file.
The docking kernel (``numba_engine.run_serial`` …) inlines helpers from three other files
(:data:`SOURCES`), so a change to one of those alone (an upgrade that changed only
``numba_lanes.py``, say) would leave the cached kernel valid in numba's eyes and its old code
running. :func:`drop_stale` closes that gap: the cache folder holds the sha256 of all four
sources (:data:`STAMP`); when it differs, the kernels' cache files are removed before any of
them is loaded, and numba compiles afresh. It needs no numba (the caller passes the folder).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

__all__ = ["SOURCES", "STAMP", "sources_digest", "drop_stale"]

#: The kernel's source files, beside this module: what numba compiles into one kernel.
SOURCES = ("numba_engine.py", "numba_lanes.py", "numba_kernels.py", "lanes.py")
#: The file in numba's cache folder that holds :func:`sources_digest` of the cached kernels.
STAMP = "tolerance-kernel-sources.sha256"
_HERE = Path(__file__).resolve().parent


def sources_digest(here: Path = _HERE, names=SOURCES) -> str:
    """The sha256 of the files ``names`` in ``here``, each with its name."""
    h = hashlib.sha256()
    for name in names:
        h.update(name.encode() + b"\0" + (here / name).read_bytes())
    return h.hexdigest()


def drop_stale(cache_dir, here: Path = _HERE) -> bool:
    """Remove the kernels' numba cache files (``<module>.*.nbi``/``.nbc`` of :data:`SOURCES`) from
    ``cache_dir`` unless its :data:`STAMP` is the sources' digest, then write the stamp; True if
    files were removed. A folder that cannot be read or written is left alone (numba does not
    write to it either)."""
    cache_dir = Path(cache_dir)
    digest = sources_digest(here)
    stamp = cache_dir / STAMP
    try:
        if stamp.read_text().strip() == digest:
            return False
    except OSError:
        pass
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)  # numba makes it on its first save otherwise
    except OSError:
        return False
    removed = False
    for name in SOURCES:
        for f in cache_dir.glob(f"{name[:-3]}.*.nb[ic]"):
            try:
                f.unlink()
                removed = True
            except OSError:
                pass
    try:
        fd, tmp = tempfile.mkstemp(prefix=".stamp-", dir=cache_dir)
        with os.fdopen(fd, "w") as fh:
            fh.write(digest + "\n")
        os.replace(tmp, stamp)
    except OSError:
        pass
    return removed
