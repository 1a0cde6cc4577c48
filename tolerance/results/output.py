"""Output folders: claimed exclusively, assembled aside, renamed into place in one step.

* **Claim.** Before a command computes anything it claims its output folder ``DIR``: an
  exclusive ``flock`` on ``.DIR.claim`` beside it, held until the command ends (the file
  records host, pid and time for the message). Of two runs into one folder exactly one
  gets the claim; the other fails at once with one line. The kernel drops the lock of a
  process that dies, so a claim file left behind blocks nothing. Taking the claim also
  proves the location is writable, before any work is done.
* **Assemble and rename.** The results are written into a hidden sibling
  ``.DIR.partial-PID-XXXX`` and renamed to ``DIR`` in one step, so a reader never sees
  half a folder. Whoever holds the claim removes the partial folders that dead runs
  left behind.
* **Marker.** Every results folder holds ``.tolerance-results``. ``--force`` replaces
  only a folder that holds it (or an empty one), never a folder with anything else in
  it, never the working directory or one of its parents.
* **Kind.** A results folder's kind (run, sensitivity, validation, allocation, diff) is
  the result file it holds (:data:`KINDS`). ``--force`` replaces only a folder of the
  kind being written: a diff never takes the place of a sensitivity folder.
* **Names.** A folder name that the hidden siblings (``.NAME.partial-PID-XXXXXXXX``)
  would make too long for the file system is refused before any work, as is a path
  the system cannot look up; one line each.
* **Failures.** A write failure (disk full, permissions) is one
  :class:`~tolerance.errors.OutputError` line and leaves nothing half-written; an
  earlier folder is untouched.
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import os
import shutil
import socket
import tempfile
from contextlib import contextmanager
from pathlib import Path

from ..errors import OutputError, OutputExistsError, ToleranceError
from .folder import UMASK
from .names import (
    ALLOCATION_JSON,
    DIFF_JSON,
    PROVENANCE,
    RESULTS,
    SENSITIVITY_JSON,
    VALIDATION_JSON,
)

__all__ = ["MARKER", "KINDS", "check_output_dir", "claim_output", "write_folder", "assemble_folder",
           "is_results_folder", "folder_kind"]

#: The file that marks a folder as written by tolerance.
MARKER = ".tolerance-results"
#: The kind of a results folder, by the result file it holds (the command that writes it).
KINDS = {RESULTS: "run", SENSITIVITY_JSON: "sensitivity", VALIDATION_JSON: "validation",
         ALLOCATION_JSON: "allocation", DIFF_JSON: "diff"}
_RESULT_FILES = tuple(KINDS)
#: Bytes the longest hidden sibling adds to a folder's name: ``.`` + ``.partial-`` + a pid of
#: up to 7 digits + ``-`` + mkdtemp's 8 characters (``NAME-<UTC time>-XXXXXXXX``, a folder kept
#: beside one that appeared meanwhile, adds as many).
_SIBLING_EXTRA = 1 + len(".partial-") + 7 + 1 + 8
#: Claims held by this process: resolved folder → claim file.
_HELD: dict[Path, int] = {}


def is_results_folder(path: Path) -> bool:
    """True if ``path`` holds tolerance's marker, or (written before the marker existed)
    a provenance file and a result file of tolerance."""
    path = Path(path)
    if (path / MARKER).is_file():
        return True
    return (path / PROVENANCE).is_file() and any((path / f).is_file() for f in _RESULT_FILES)


def folder_kind(path) -> str | None:
    """``"run"``, ``"sensitivity"``, ``"validation"``, ``"allocation"`` or ``"diff"``: the kind of
    results folder ``path`` is, by the result file it holds (:data:`KINDS`); None without one."""
    path = Path(path)
    return next((kind for name, kind in KINDS.items() if (path / name).is_file()), None)


def _describe_os_error(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _check_name(path: Path) -> None:
    """Refuse a folder name that, with the suffix of its hidden siblings, the file system cannot hold."""
    size = len(os.fsencode(path.name))
    probe = next((p for p in (path.parent, *path.parent.parents) if p.is_dir()), Path("."))
    try:
        name_max = os.pathconf(probe, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    if size + _SIBLING_EXTRA > name_max:
        raise OutputError(f"{path}: the folder name is {size} bytes long; an output folder's name may have at most "
                          f"{name_max - _SIBLING_EXTRA} bytes here (the file system allows {name_max}, less "
                          f"{_SIBLING_EXTRA} for the hidden folder it is assembled in); choose a shorter -o")


def _check_kind(path: Path, kind: str | None) -> None:
    """Refuse to replace results folder ``path`` by one of another ``kind`` (None: not known, no check)."""
    if kind is None:
        return
    there = folder_kind(path)
    if there == kind:
        return
    if there is None:
        if all(e.name == MARKER for e in path.iterdir()):
            return  # the marker alone: nothing to lose
        raise OutputExistsError(f"{path}: is a results folder of tolerance that holds no result file "
                                f"({', '.join(KINDS)}), so what it holds is unknown; --force replaces only a folder "
                                f"of the same kind, not with a {kind} folder; choose another -o")
    held = next(name for name, k in KINDS.items() if k == there)
    raise OutputExistsError(f"{path}: is a {there} folder (it holds {held}); a {kind} folder would replace it, and "
                            "--force replaces only a folder of the same kind; choose another -o")


def check_output_dir(path, *, force: bool = False, kind: str | None = None) -> Path:
    """Refuse an output location that cannot take a new results folder; returns the path.

    ``kind`` (a value of :data:`KINDS`) is the kind of folder to be written: with ``force``,
    an existing results folder of another kind is refused (a sensitivity folder is never
    replaced by a diff)."""
    path = Path(path)
    try:
        return _check_output_dir(path, force, kind)
    except OSError as exc:
        if isinstance(exc, ToleranceError):
            raise
        hint = "; choose a shorter -o" if exc.errno == errno.ENAMETOOLONG else ""
        raise OutputError(f"{path}: cannot be used as an output folder ({_describe_os_error(exc)}{hint})") from None


def _check_output_dir(path: Path, force: bool, kind: str | None) -> Path:
    _check_name(path)
    resolved = path.resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise OutputExistsError(f"{path}: is the working directory or one of its parents; choose a new folder with -o")
    if path.is_symlink():
        raise OutputExistsError(f"{path}: is a symbolic link; give the folder it points to ({resolved}) as -o")
    for parent in resolved.parents:
        if ".partial-" in parent.name:  # a folder this process is assembling (e.g. validation's simulation/)
            break
        if is_results_folder(parent):
            raise OutputExistsError(f"{path}: lies inside the results folder {parent}; --force on it would delete "
                                    "this one; choose a folder outside it")
    if path.exists() and not path.is_dir():
        raise OutputExistsError(f"{path}: exists and is not a folder; choose another -o")
    if path.is_dir():
        try:
            entries = [e for e in path.iterdir()]
        except OSError as exc:
            raise OutputError(f"{path}: cannot be read ({_describe_os_error(exc)})") from None
        ours = bool(entries) and is_results_folder(path)
        if ours:
            _check_kind(path, kind)  # with or without --force: another kind is never replaced
        if entries and not force:
            what = "holds an earlier run" if ours else "is not empty"
            raise OutputExistsError(
                f"{path}: output folder exists and {what}; choose another -o"
                + (" or pass --force to replace it" if ours else "")
            )
        if entries and not ours:
            raise OutputExistsError(
                f"{path}: holds files that tolerance did not write (no {MARKER} marker); --force replaces only "
                "tolerance results folders; choose another -o"
            )
    return path


def _process_start(pid: int):
    """Start time of a process in clock ticks since boot (Linux), recorded in the claim."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[19])
    except (OSError, IndexError, ValueError):
        return None


def _claim_file(out: Path) -> Path:
    return out.parent / f".{out.name}.claim"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def _clean_leftovers(out: Path) -> None:
    """The partial and old folders of runs into ``out`` (exactly ``.NAME.partial-PID-…`` and
    ``.NAME.old-PID-…``) whose process is gone. Safe: this process holds the claim of ``out``."""
    for kind in ("partial", "old"):
        prefix = f".{out.name}.{kind}-"
        try:
            names = [n for n in os.listdir(out.parent) if n.startswith(prefix)]
        except OSError:
            return
        for name in names:
            pid = name[len(prefix):].split("-", 1)[0]
            if pid.isdigit() and _pid_alive(int(pid)):
                continue
            p = out.parent / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            elif p.is_symlink():
                p.unlink(missing_ok=True)


def _acquire(out: Path) -> int:
    """Take the claim of ``out``: an exclusive ``flock`` on ``.NAME.claim``, held until released.

    The kernel drops the lock when its process dies (``kill -9`` included), so a claim whose
    file is left behind is free again at once; the JSON inside only names the holder in the
    message another run gets.
    """
    import fcntl

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create its parent folder ({_describe_os_error(exc)})") from None
    claim = _claim_file(out)
    for _ in range(5):
        try:
            fd = os.open(claim, os.O_RDWR | os.O_CREAT, 0o666 & ~UMASK)
        except OSError as exc:
            raise OutputError(f"{out}: the output location is not writable ({_describe_os_error(exc)}); "
                              "nothing was computed") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                other = json.loads(os.read(fd, 4096).decode("utf-8") or "{}")
            except (OSError, ValueError):
                other = {}
            os.close(fd)
            raise OutputExistsError(
                f"{out}: another tolerance run (pid {other.get('pid', '?')} on {other.get('host', '?')}, since "
                f"{other.get('claimed_utc', '?')}) is writing this folder; choose another -o or wait for it"
            ) from None
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"{out}: cannot lock {claim} ({_describe_os_error(exc)})") from None
        try:  # the file we locked must still be the claim (a releasing run unlinks it)
            same = os.fstat(fd).st_ino == os.stat(claim).st_ino
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        info = {"host": socket.gethostname(), "pid": os.getpid(), "process_start": _process_start(os.getpid()),
                "claimed_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode("utf-8"), 0)
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"{out}: cannot write its claim {claim} ({_describe_os_error(exc)})") from None
        _clean_leftovers(out)
        return fd
    raise OutputExistsError(f"{out}: could not claim the output folder; try again")


def _release(out: Path, fd: int) -> None:
    """Remove the claim file while still holding its lock, then drop the lock."""
    try:
        _claim_file(out).unlink(missing_ok=True)
    finally:
        os.close(fd)


@contextmanager
def claim_output(path, *, force: bool = False, kind: str | None = None):
    """Claim output folder ``path`` for the duration of a command (see the module docstring);
    ``kind`` as for :func:`check_output_dir`."""
    out = check_output_dir(path, force=force, kind=kind)
    key = out.resolve()
    if key in _HELD:
        yield out
        return
    fd = _acquire(out)
    _HELD[key] = fd
    try:
        check_output_dir(out, force=force, kind=kind)  # again, now that no other tolerance run can change it
        yield out
    finally:
        _HELD.pop(key, None)
        _release(out, fd)


def write_folder(out_dir, fill, *, force: bool = False) -> Path:
    """Assemble a results folder atomically: ``fill(tmp_dir)`` writes the files into a
    hidden temporary sibling, which is then renamed to ``out_dir`` in one step.

    The folder is claimed for the write unless the caller holds its claim already. An
    existing results folder is replaced only with ``force``; if ``fill`` fails, nothing
    is left behind and an earlier folder is untouched.
    """
    with assemble_folder(out_dir, force=force) as tmp:
        fill(tmp)
    return Path(out_dir)


@contextmanager
def assemble_folder(out_dir, *, force: bool = False):
    """:func:`write_folder` as a context: yields the hidden temporary folder, renamed to ``out_dir``
    when the block ends normally, removed (and any earlier folder untouched) when it fails. Files
    that are written while a run computes (the samples, block by block) go there."""
    with claim_output(out_dir, force=force) as out:
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-{os.getpid()}-", dir=out.parent))
        except OSError as exc:
            raise OutputError(f"{out}: cannot write the results folder ({_describe_os_error(exc)})") from None
        try:
            os.chmod(tmp, 0o777 & ~UMASK)
            (tmp / MARKER).write_text(json.dumps({"tool": "tolerance", "written_utc": _dt.datetime.now(
                _dt.UTC).isoformat(timespec="seconds")}) + "\n", encoding="utf-8")
            yield tmp
            _replace_dir(tmp, out, force)
        except ToleranceError:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise OutputError(f"{out}: could not write the results folder ({_describe_os_error(exc)}); nothing was "
                              "written and an earlier folder is untouched") from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def _replace_dir(tmp: Path, out: Path, force: bool) -> None:
    if out.is_dir() and not out.is_symlink():
        try:
            out.rmdir()  # an empty folder (as the user made it for us) is simply replaced
        except OSError:
            pass
    if out.exists():
        if not force or not is_results_folder(out):  # appeared while we computed: keep both
            keep = Path(tempfile.mkdtemp(prefix=f"{out.name}-{_dt.datetime.now(_dt.UTC).strftime('%Y%m%dT%H%M%SZ')}-",
                                         dir=out.parent))
            keep.rmdir()
            os.replace(tmp, keep)
            raise OutputExistsError(f"{out}: appeared while this run computed; its results were kept in {keep}")
        _check_kind(out, folder_kind(tmp))  # a writer that did not name its kind when it claimed the folder
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{os.getpid()}-", dir=out.parent))
        old.rmdir()
        os.replace(out, old)
        try:
            os.replace(tmp, out)
        except OSError as exc:
            os.replace(old, out)
            raise OutputError(f"{out}: could not move the new run into place ({_describe_os_error(exc)})") from None
        except BaseException:  # interrupted between the two renames: the earlier folder goes back
            if not out.exists():
                os.replace(old, out)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)
