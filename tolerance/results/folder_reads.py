"""A results folder's own files, read as untrusted data: inside the folder, never through a link, bounded.

A results folder may come from someone else (a colleague's copy, an archive, a download), so
nothing in it decides what else is read. Every loader of :mod:`tolerance.results` opens a folder's
files through this module, which serves a file only if:

- it lies in the folder (or in one of its subfolders, such as a validation's ``simulation/``), and
  neither the file nor a subfolder on the way to it is a symbolic link (a link in a tampered folder
  could point anywhere; the folder the user names may itself be a link, the user's own choice);
- it is a regular file: a FIFO or a device is never opened for a read that blocks or never ends;
- what is read whole into memory is at most a stated size, and a gzip member is inflated to at most
  a stated size, so that a compression bomb is refused after reading no more than that.

A file that breaks a rule is a :class:`~tolerance.errors.DataFileError` of one line naming the file
and the rule; a missing file is None, and the loader says what it needed it for.
"""

from __future__ import annotations

import os
import stat
import zlib
from pathlib import Path
from typing import BinaryIO

from ..errors import DataFileError

__all__ = ["own_file", "read_own", "open_own", "inflate", "JSON_BYTES", "INFLATED_BYTES"]

#: The largest result file (``*.json``) read: a million-rotor run writes about 13 KB, a Sobol
#: analysis of 31 inputs and 12 outputs about 2 MB.
JSON_BYTES = 64 * 2**20
#: The largest ``distributions.json.gz`` inflates to: a 10⁸-rotor run's fine histograms take about 4 MB.
INFLATED_BYTES = 256 * 2**20


def _mode_of(path: Path) -> int | None:
    try:
        return os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise DataFileError(f"{path}: cannot be read ({exc.strerror})") from None


def own_file(folder, *parts: str) -> Path | None:
    """``folder/parts…`` if it is a regular file of the folder reached without a link, None if absent;
    a link, a FIFO, a device or a folder there is a :class:`DataFileError`."""
    path = Path(folder)
    for i, part in enumerate(parts):
        if part in ("", ".", "..") or "/" in part or "\0" in part:
            raise ValueError(f"not a file name of a results folder: {part!r}")
        path = path / part
        mode = _mode_of(path)
        if mode is None:
            return None
        if stat.S_ISLNK(mode):
            raise DataFileError(f"{path}: is a symbolic link; a results folder's files are read only as regular "
                                "files inside it, never through a link (copy the file in its place)")
        last = i == len(parts) - 1
        if not last and not stat.S_ISDIR(mode):
            return None
        if last and not stat.S_ISREG(mode):
            what = "a folder" if stat.S_ISDIR(mode) else "not a regular file (a FIFO, socket or device)"
            raise DataFileError(f"{path}: is {what}; a results folder's {part} must be a regular file")
    return path


def _open(path: Path) -> int:
    """A read-only descriptor of ``path``, opened without following a link or blocking, checked regular."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError as exc:
        raise DataFileError(f"{path}: cannot be read ({exc.strerror}); a results folder's files are read only "
                            "as regular files inside it") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise DataFileError(f"{path}: is not a regular file; a results folder's files are read only as regular "
                            "files inside it")
    os.set_blocking(fd, True)
    return fd


def read_own(folder, *parts: str, max_bytes: int = JSON_BYTES) -> bytes | None:
    """The bytes of :func:`own_file` ``(folder, *parts)``, None if absent; one of more than
    ``max_bytes`` is a :class:`DataFileError` (nothing beyond ``max_bytes + 1`` is read)."""
    path = own_file(folder, *parts)
    if path is None:
        return None
    fd = _open(path)
    with os.fdopen(fd, "rb") as fh:
        size = os.fstat(fd).st_size
        data = fh.read(max_bytes + 1) if size <= max_bytes else None
    if data is None or len(data) > max_bytes:
        raise DataFileError(f"{path}: is larger than the {max_bytes >> 20} MiB this tolerance reads of it; not a "
                            "file it wrote")
    return data


def open_own(folder, *parts: str) -> BinaryIO | None:
    """A binary file object of :func:`own_file` ``(folder, *parts)`` (for a reader that streams it,
    such as pandas'), None if absent."""
    path = own_file(folder, *parts)
    return None if path is None else os.fdopen(_open(path), "rb")


def inflate(data: bytes, path, max_bytes: int = INFLATED_BYTES) -> bytes:
    """The content of the gzip data ``data`` (of file ``path``), inflated to at most ``max_bytes``:
    more is a :class:`DataFileError`, without inflating the rest. A broken stream raises
    ``zlib.error`` or ``EOFError``, as :func:`gzip.decompress` would."""
    out, rest = [], data
    total = 0
    while rest:
        d = zlib.decompressobj(wbits=31)  # one gzip member (gzip.compress writes one)
        chunk = d.decompress(rest, max_bytes + 1 - total)
        total += len(chunk)
        out.append(chunk)
        if total > max_bytes or d.unconsumed_tail:
            raise DataFileError(f"{path}: inflates to more than the {max_bytes >> 20} MiB this tolerance reads of "
                                "it; not a file it wrote")
        if not d.eof:
            raise EOFError("Compressed file ended before the end-of-stream marker was reached")
        rest = d.unused_data
    return b"".join(out)
