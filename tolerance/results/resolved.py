"""The inputs of a results folder: a copy of the rig file and the resolved study."""

from __future__ import annotations

from pathlib import Path

import tomli_w

from ..study.schema import printable
from ..terminal import escape_controls
from .folder import atomic_write_bytes, atomic_write_text
from .names import RIG, STUDY

__all__ = ["write_inputs"]


def write_inputs(tmp: Path, study, name: str, out: Path, *, command: str = "tolerance run {study}",
                 what: str = "the seed and number of rotors this run used", updates: dict | None = None) -> None:
    """The rig file copy and the resolved study (rig = "rig.toml") of a results folder.

    ``updates`` maps ``"table.key"`` to a value this run used (an override), written
    into the resolved study; ``command`` is how to re-run it (``{study}`` is replaced).
    A rig changed by ``--set rig.…`` is written as changed (else the rig file is copied
    byte for byte); the resolved study holds the ``--set`` values and says so.
    """
    rig_src = Path(study.rig.source)
    sets = " ".join(f"--set {printable(t, 200)}" for t in study.overrides)  # one comment line
    if study.rig_raw is not None:
        rig_sets = " ".join(f"--set {printable(t, 200)}" for t in study.overrides if t.strip().startswith("rig."))
        atomic_write_text(tmp / RIG, f"# Rig file {rig_src} as changed by {rig_sets}\n" + tomli_w.dumps(study.rig_raw))
    elif rig_src.is_file():
        atomic_write_bytes(tmp / RIG, rig_src.read_bytes())
    resolved = study.resolved_dict(rig_path=RIG)
    for dotted, value in (updates or {}).items():
        table, key = dotted.rsplit(".", 1)
        node = resolved
        for part in table.split("."):
            node = node.setdefault(part, {})
        node[key] = value
    rerun = command.format(study=out / STUDY)
    header = (  # a comment holds no control character (TOML): a folder name with one is written escaped
        f"# Resolved study of {escape_controls(name, keep='')}: the file as given, with {what}.\n"
        + (f"# Its values include {sets}" + (f" (the rig's in {RIG})" if study.rig_raw is not None else "")
           + ".\n" if sets else "") +
        f"# Re-run with: {escape_controls(rerun, keep='')}\n"
    )
    atomic_write_text(tmp / STUDY, header + tomli_w.dumps(resolved))
