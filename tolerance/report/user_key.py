"""The user's own secret, which signs what this user's tolerance wrote into a results folder.

A results folder may come from someone else (a colleague's ``cp -r``, a download): whatever
it holds is data, and a figure cache in it could be forged, hash and all. The report's
figure cache (:mod:`tolerance.report.figure_cache`) therefore trusts only manifest entries
signed with this key (HMAC-SHA256): 32 random bytes (:func:`secrets.token_bytes`) made once
per user, in ``$TOLERANCE_FIGURE_KEY`` if set, else ``$XDG_CACHE_HOME/tolerance/figure-cache.key``
(``~/.cache/tolerance/figure-cache.key``), mode 0600. A key file that is not a regular file
of this user, readable by no one else, is not used: the cache then redraws every figure
(slower, never wrong).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import tempfile
from pathlib import Path

__all__ = ["key_path", "user_key", "sign", "KEY_ENV"]

#: The variable that names the key file (tests point it at a temporary folder).
KEY_ENV = "TOLERANCE_FIGURE_KEY"
_SIZE = 32


def key_path() -> Path:
    """Where the key is kept (docs/reports.md, "Speed")."""
    env = os.environ.get(KEY_ENV)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "tolerance" / "figure-cache.key"


def _read(path: Path) -> bytes | None:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        mine = not hasattr(os, "getuid") or st.st_uid == os.getuid()
        if not stat.S_ISREG(st.st_mode) or not mine or st.st_mode & 0o077 or st.st_size != _SIZE:
            return None
        data = os.read(fd, _SIZE + 1)
    except OSError:
        return None
    finally:
        os.close(fd)
    return data if len(data) == _SIZE else None


def _create(path: Path) -> None:
    """Write a new key: a 0600 temporary file linked into place, so that two processes that
    start at once both end with the one key that won (``os.link`` does not replace)."""
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".figure-cache.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(secrets.token_bytes(_SIZE))
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
    finally:
        Path(tmp).unlink(missing_ok=True)


def user_key(create: bool = True) -> bytes | None:
    """The user's key, made on first use if ``create``; None if it cannot be read or made
    (a read-only home, a key file of the wrong kind): nothing is then trusted."""
    path = key_path()
    key = _read(path)
    if key is None and create and not os.path.lexists(path):
        try:
            _create(path)
        except OSError:
            return None
        key = _read(path)
    return key


def sign(key: bytes, *parts: str) -> str:
    """HMAC-SHA256 (hex) of ``parts`` under ``key``; the parts are joined unambiguously."""
    msg = "\0".join(f"{len(p)}:{p}" for p in parts).encode("utf-8")
    return hmac.new(key, msg, hashlib.sha256).hexdigest()
