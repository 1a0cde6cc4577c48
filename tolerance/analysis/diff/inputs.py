"""What a diff reads from a run folder, checked before it is used (:func:`check_run_for_diff`).

Run folders come from others; their JSON is data, edited or damaged after the run as often as
not. A diff uses from ``results.json`` the number of rotors, the seed, the threshold, the
confidence, the study's name and title and the mode names; from ``provenance.json`` the
random-number scheme, the engine and the ``--set`` options. Each is checked for its type and
range, then against the other records of the same folder that hold it: the resolved
``study.toml`` the run wrote, and the rows of its samples file (read from the Parquet footer,
not the file). A value that fails is one :class:`~tolerance.errors.DataFileError` line naming
the file, the field, the value and what is allowed; the folder checked is the one named, so a
tampered folder is never reported as the other one.
"""

from __future__ import annotations

import math
import reprlib

from ...errors import DataFileError
from ...quantities import INDEXES, MAX_SEED, index_field
from ...results.names import PROVENANCE, RESULTS, STUDY
from ...results.run_folder import samples_rows
from ...study.schema import printable
from ...study.spec import MAX_SAMPLES

__all__ = ["check_run_for_diff", "MAX_THRESHOLD_MM"]

#: The study files' limit of study.threshold_mm (docs/study-files.md#ranges).
MAX_THRESHOLD_MM = 1000
_CHANGED = "the folder was changed after its run"
_SHOW = reprlib.Repr()
_SHOW.maxstring, _SHOW.maxother, _SHOW.maxlevel = 40, 40, 2


def _shown(value) -> str:
    """A value of a JSON file as a message shows it: short, escaped, JSON's words for JSON's values."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return {math.inf: "Infinity", -math.inf: "-Infinity"}.get(value, "NaN")
    return printable(_SHOW.repr(value), 60)


def _whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _results_fields(run) -> None:
    """Types and ranges of the results.json fields a diff uses."""
    r, file = run.results, run.path / RESULTS

    def bad(field: str, rule: str):
        return DataFileError(f"{file}: {field} {rule}; got {_shown(_get(r, field))}")

    if not (_whole(r["samples"]) and 2 <= r["samples"] <= MAX_SAMPLES):
        raise bad("samples", f"must be a whole number ≥ 2 and ≤ {MAX_SAMPLES:_} (the rotors of the run)")
    if not (_whole(r["seed"]) and 0 <= r["seed"] <= MAX_SEED):
        raise bad("seed", "must be a whole number in 0..2**63-1")
    if not (_number(r["threshold_mm"]) and 0 < r["threshold_mm"] <= MAX_THRESHOLD_MM):
        raise bad("threshold_mm", f"must be a number > 0 and ≤ {MAX_THRESHOLD_MM} (mm)")
    conf = r.get("confidence")
    if "confidence" in r and not (_number(conf) and 0 < conf < 1):
        raise bad("confidence", "must be a number in (0, 1)")
    study = r.get("study")
    if not isinstance(study, dict):
        raise bad("study", "must be a table with the study's name and title")
    for key in ("name", "title"):
        if not isinstance(study.get(key, ""), str) or key == "name" and not study.get("name"):
            raise bad(f"study.{key}", "must be a string" + (" (not empty)" if key == "name" else ""))
    for mode, entry in r["modes"].items():
        for index in INDEXES:
            if not isinstance(entry.get(index_field(index)), dict):
                keys = ", ".join(printable(k, 30) for k in list(entry)[:8])
                raise DataFileError(f"{file}: modes.{printable(mode, 40)} has no {index_field(index)} table (its keys: "
                                    f"{keys}); its fields no longer match the rest of the file")


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


def _against_study(run) -> None:
    """The results.json fields against the resolved study.toml the same run wrote."""
    r, study = run.results, run.study
    pairs = [("samples", "samples", "study.samples"), ("seed", "seed", "study.seed"),
             ("threshold_mm", "threshold", "study.threshold_mm"), ("confidence", "confidence", "study.confidence"),
             ("study.name", "name", "study.name"), ("study.title", "title", "study.title")]
    for field, attr, key in pairs:
        ours, theirs = _get(r, field), getattr(study, attr, None)
        if ours is None or theirs is None or ours == theirs:
            continue
        raise DataFileError(f"{run.path / RESULTS}: {field} is {_shown(ours)}, but the run's resolved {STUDY} has "
                            f"{key} = {_shown(theirs)}; {_CHANGED}")
    names = [getattr(m, "name", m) for m in getattr(study, "modes", ())]
    if names and list(r["modes"]) != names:
        raise DataFileError(f"{run.path / RESULTS}: its modes ({printable(', '.join(r['modes']), 80)}) no longer "
                            f"match compensation.modes of the run's resolved {STUDY} ({', '.join(names)}); {_CHANGED}")


def _against_samples(run) -> None:
    """``samples`` of results.json against the rows of the samples file (its footer, not its data)."""
    path = getattr(run, "samples_file", None)
    if path is None:
        return
    rows, claimed = samples_rows(path), run.results["samples"]
    if rows != claimed:
        raise DataFileError(f"{run.path / RESULTS}: samples is {claimed:,}, but {path.name} holds {rows:,} rotors "
                            f"(rows); {_CHANGED}")


#: The types of the provenance.json entries a diff uses: key → (test, what is allowed).
_PROVENANCE = {
    "engine": (lambda v: v is None or isinstance(v, str), "must be a string"),
    "set": (lambda v: v is None or isinstance(v, list) and all(isinstance(t, str) for t in v),
            "must be a list of the --set options, as strings"),
    **{key: (lambda v: v is None or isinstance(v, str), "must be a string")
       for key in ("study_file", "study_sha256", "rig_file", "rig_sha256")},
}
_RNG = {
    "bit_generator": (lambda v: isinstance(v, str), "must be a string"),
    "seeding": (lambda v: isinstance(v, str), "must be a string"),
    "block_rotors": (lambda v: _whole(v) and 1 <= v <= MAX_SAMPLES, "must be a whole number ≥ 1"),
    "draw_order": (lambda v: isinstance(v, list) and all(isinstance(t, str) for t in v),
                   "must be a list of the rig's drive sources, as strings"),
}


def _provenance_fields(run) -> None:
    """Types of the provenance.json entries a diff compares or records (absent ones are the pairing's to refuse)."""
    p, file = run.provenance, run.path / PROVENANCE
    rng = p.get("rng")
    if rng is not None and not isinstance(rng, dict):
        raise DataFileError(f"{file}: rng must be a table (the random-number scheme); got {_shown(rng)}")
    checks = [(key, p, test, rule) for key, (test, rule) in _PROVENANCE.items()]
    checks += [(f"rng.{key}", rng or {}, test, rule) for key, (test, rule) in _RNG.items()]
    for field, table, test, rule in checks:
        key = field.rpartition(".")[2]
        if key in table and not test(table[key]):
            raise DataFileError(f"{file}: {field} {rule}; got {_shown(table[key])}")


def check_run_for_diff(run) -> None:
    """Refuse a run folder whose records a diff would use are not what its run wrote (one line
    naming the folder's file and field): ``results.json``'s types and ranges, then its agreement
    with the samples file and the resolved ``study.toml``, then ``provenance.json``'s types."""
    _results_fields(run)
    _against_samples(run)
    _against_study(run)
    _provenance_fields(run)
