"""Versioned result files: one writer and one reader of every ``*.json`` of a results folder."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..errors import DataFileError
from .folder import write_json
from .folder_reads import read_own
from .names import SCHEMA_VERSION

__all__ = ["write_result", "read_json", "read_result", "read_folder_result", "MAX_DEPTH", "json_problem"]

#: The deepest nesting of a result file this tolerance reads (its own are at most about 8 deep).
MAX_DEPTH = 64


def write_result(folder: Path, name: str, content: dict) -> None:
    """Write result file ``name`` (e.g. ``results.json``) with its schema version first."""
    write_json(Path(folder) / name, {"schema_version": SCHEMA_VERSION[name], **content})


def read_json(path: Path, command: str = "tolerance run") -> dict:
    """A JSON file of a results folder of ``command``, read as the folder's own file
    (:func:`~tolerance.results.folder_reads.read_own`); a missing or broken file is a DataFileError."""
    path = Path(path)
    raw = read_own(path.parent, path.name)
    if raw is None:
        raise DataFileError(f"{path}: not found; is {path.parent} a results folder of '{command}'?")
    try:
        data = json.loads(raw.decode("utf-8"))
        problem = json_problem(data)
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError, an integer of more than 4300 digits
        raise DataFileError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:  # nested beyond what Python's parser follows
        problem = f"lists and objects nested more than {MAX_DEPTH} levels deep"
    if problem is not None:
        raise DataFileError(f"{path}: holds {problem}; not a results file of tolerance")
    if not isinstance(data, dict):
        raise DataFileError(f"{path}: not a results file of tolerance (a JSON object was expected)")
    return data


def json_problem(data, limit: int = MAX_DEPTH) -> str | None:
    """What makes parsed JSON ``data`` no result file of tolerance, whatever its keys: lists and
    objects nested more than ``limit`` deep, or a string that is not Unicode text (a lone
    surrogate, which JSON's ``\\ud800`` escapes can spell and no file can be written with);
    None if neither. A walk with a stack of its own: no recursion, whatever the depth."""
    stack = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, str):
            try:
                value.encode("utf-8")
            except UnicodeEncodeError:
                return f"a string that is not Unicode text ({value[:40]!r})"
        elif isinstance(value, (dict, list)):
            if depth > limit:
                return f"lists and objects nested more than {limit} levels deep"
            items = [*value.keys(), *value.values()] if isinstance(value, dict) else value
            stack.extend((v, depth + 1) for v in items)
    return None


def read_result(path: Path, command: str, required: tuple[str, ...] = (), kind: str | None = None) -> dict:
    """A result file whose schema version this tolerance reads, with its ``required`` fields."""
    path = Path(path)
    data = read_json(path, command)
    want = SCHEMA_VERSION[path.name] if path.name in SCHEMA_VERSION else None
    if kind is not None and data.get("kind") != kind:
        raise DataFileError(f"{path}: not a {kind} result of tolerance")
    got = data.get("schema_version")
    if want is not None and got != want:
        raise DataFileError(f"{path}: schema_version {got!r} is not supported (this tolerance reads {want}; "
                            f"re-run with '{command}')")
    for key in required:
        if key not in data:
            raise DataFileError(f"{path}: field {key!r} missing; not a results file of tolerance")
    return data


def read_folder_result(path, name: str, command: str, required: tuple[str, ...], kind: str) -> dict:
    """Result file ``name`` of a results folder ``path`` (or ``path`` itself, if it is the file),
    read by :func:`read_result`, with ``_path`` the folder it came from. The path the user names may
    be a link; what the folder holds is read without following one."""
    path = Path(path)
    if not path.exists():
        raise DataFileError(f"{path}: no such folder or file")
    file = path / name if path.is_dir() else Path(os.path.realpath(path))
    data = read_result(file, command, required, kind=kind)
    data["_path"] = str(file.parent)
    return data
