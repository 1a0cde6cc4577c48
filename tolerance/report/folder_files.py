"""The report's own files in a results folder: safe names, real folders, no links followed.

A results folder may have been made by someone else, so nothing in it decides where the
report reads or writes. A figure named after a mode or an input of a result file
(``sobol_<mode>.svg``) gets a file name of safe characters only (:func:`figure_file`);
``figures/`` must be a directory, not a link to one elsewhere (:func:`check_figures_dir`);
a file read back from the folder must be a regular file reached without a link
(:func:`read_regular`). The writes themselves are atomic renames, which replace a link
planted under the name instead of writing through it.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
from pathlib import Path

from ..errors import DataFileError, ReportError
from ..results.folder_reads import read_own

__all__ = ["figure_file", "check_figures_dir", "read_regular", "SAFE_NAME"]

#: The file names the report writes: letters, digits, ``_``, ``-`` and one suffix.
SAFE_NAME = re.compile(r"[A-Za-z0-9_-]{1,80}\.(svg|png)")
_UNSAFE = re.compile(r"[^A-Za-z0-9_-]")


def figure_file(prefix: str, key: str, suffix: str = ".svg") -> str:
    """The file name of figure ``prefix`` of ``key`` (a mode or other name from a result file):
    ``prefix_key.svg`` when ``key`` is made of safe characters (``sobol_II-1.svg``), else its
    characters outside ``[A-Za-z0-9_-]`` replaced by ``_``, shortened, and 8 hex digits of the
    key's SHA-256 added, so that two keys never share a file (``morris_evil_-3f2a…``)."""
    slug = _UNSAFE.sub("_", key)[:40]
    if slug != key or not key:
        slug = f"{slug}-{hashlib.sha256(key.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"
    name = f"{prefix}_{slug}{suffix}"
    assert SAFE_NAME.fullmatch(name), name
    return name


def check_figures_dir(path: Path) -> None:
    """``path`` (a report's ``figures/``) is a real directory or absent, else a one-line
    :class:`ReportError`: a link (to anywhere) or a file there is never written through."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        raise ReportError(f"{path}: is a symbolic link; the report writes its figures only into a real folder "
                          "figures/ of the results folder (remove the link and re-render)")
    if not stat.S_ISDIR(st.st_mode):
        raise ReportError(f"{path}: exists and is not a folder; the report writes its figures there "
                          "(remove or rename it and re-render)")


def read_regular(path: Path, max_bytes: int) -> bytes | None:
    """The bytes of ``path`` if it is a regular file of at most ``max_bytes`` reached without
    following a link in its last component (its folder is checked by the caller); else None
    (:func:`~tolerance.results.folder_reads.read_own`: a FIFO or device is never opened)."""
    try:
        return read_own(Path(path).parent, Path(path).name, max_bytes=max_bytes)
    except (DataFileError, ValueError):
        return None
