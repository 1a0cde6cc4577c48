"""A cache of a report's figures, so that re-rendering a report redraws nothing that has not changed.

Drawing the figures of a large run (and importing matplotlib, pandas and the samples
to do so) is most of a report's rendering time. Each figure's SVG is therefore kept
in the report's ``figures/`` folder together with a manifest, ``figures/.cache.json``,
that records per figure the SHA-256 of everything it was drawn from (the inputs the
caller names, the source of the figure code and the matplotlib version) and of the
SVG text itself, signed with the user's key. A figure is reused only when both digests
and the signature match: changed inputs, changed code, an edited SVG file or a folder
from someone else all mean a fresh drawing (docs/reports.md, "Speed").
"""

from __future__ import annotations

import hashlib
import hmac
import json
from importlib import metadata
from pathlib import Path

from .folder_files import SAFE_NAME, read_regular
from .svg_safety import svg_problems
from .user_key import sign, user_key

__all__ = ["FigureCache", "MANIFEST", "file_stamp"]

#: The manifest's name inside the figures folder.
MANIFEST = ".cache.json"
#: The largest manifest and figure read back (a report's are some kB and some 100 kB).
_MANIFEST_BYTES = 1 << 20
_SVG_BYTES = 64 << 20
#: Modules whose source decides what a figure looks like.
_CODE = ("figures.py", "plotting.py", "accuracy.py", "figure_cache.py")


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_stamp(path: Path | None) -> list | None:
    """Size and modification time (ns) of a file, or None for no file: what says that a
    samples file is no longer the one a figure was drawn from, without reading its gigabytes
    (the run that wrote it is already named by ``results.json`` in the inputs)."""
    if path is None:
        return None
    st = Path(path).stat()
    return [st.st_size, st.st_mtime_ns]


def _code_digest() -> str:
    here = Path(__file__).parent
    h = hashlib.sha256()
    for name in _CODE:
        h.update((here / name).read_bytes())
    try:
        h.update(metadata.version("matplotlib").encode())
    except metadata.PackageNotFoundError:  # pragma: no cover - matplotlib is a dependency
        pass
    return h.hexdigest()


class FigureCache:
    """Figures of one figures folder: ``svg(name, inputs, draw)`` returns the cached SVG
    text when ``inputs`` (a JSON-able value) and the code are unchanged, else
    ``draw()``'s. :attr:`manifest` is the text to write as ``figures/.cache.json``.

    Only what this user's tolerance wrote is trusted: a manifest entry counts when its
    HMAC under the user's key (:mod:`tolerance.report.user_key`) is right, the SVG file is
    a regular file (no link) whose SHA-256 is the entry's, and the SVG refers to nothing
    outside itself (:func:`~tolerance.report.svg_safety.svg_problems`). A folder from
    another user, or a forged entry, therefore redraws its figures; a manifest that is not
    JSON, nested too deeply or of another shape is ignored and written anew."""

    def __init__(self, folder: Path | None, key: bytes | None = None):
        self.folder = Path(folder) if folder is not None else None
        self.entries: dict = {}
        self.hits: list[str] = []
        self._code = _code_digest()
        self._key = key if key is not None else (user_key() if self.folder is not None else None)
        self._old = self._read_manifest()

    def _read_manifest(self) -> dict:
        if self.folder is None or self._key is None:
            return {}
        raw = read_regular(self.folder / MANIFEST, _MANIFEST_BYTES)
        if raw is None:
            return {}
        try:
            old = json.loads(raw.decode("utf-8"))
        except (ValueError, RecursionError):  # not JSON, not UTF-8 or nested beyond the parser: no cache
            return {}
        return old if isinstance(old, dict) else {}

    def _sign(self, name: str, inputs: str, svg: str) -> str | None:
        return sign(self._key, name, inputs, svg) if self._key is not None else None

    def _cached(self, name: str, key: str) -> str | None:
        """The SVG text of a trusted, unchanged entry ``name``, or None."""
        old = self._old.get(name)
        if not isinstance(old, dict) or old.get("inputs") != key or not isinstance(old.get("svg"), str):
            return None
        mac = old.get("mac")
        if not isinstance(mac, str) or not hmac.compare_digest(mac, self._sign(name, key, old["svg"]) or ""):
            return None
        raw = read_regular(self.folder / name, _SVG_BYTES)
        if raw is None or _sha(raw) != old["svg"]:
            return None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            return None
        return None if svg_problems(text, most=1) else text

    def svg(self, name: str, inputs, draw) -> str:
        if not SAFE_NAME.fullmatch(name):
            raise ValueError(f"figure file name {name!r} is not a safe name")
        key = _sha(json.dumps([self._code, name, inputs], sort_keys=True, default=str).encode())
        text = self._cached(name, key) if self.folder is not None and self._key is not None else None
        if text is not None:
            self.hits.append(name)
        else:
            text = draw()
        digest = _sha(text.encode())
        self.entries[name] = {"inputs": key, "svg": digest, "mac": self._sign(name, key, digest)}
        return text

    @property
    def manifest(self) -> str:
        return json.dumps(self.entries, indent=1, sort_keys=True) + "\n"
