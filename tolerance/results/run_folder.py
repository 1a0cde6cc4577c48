"""Run folders of ``tolerance run``: the writer and the loader.

A run folder holds ``results.json``, ``provenance.json``, the distribution data of the
figures (``distributions.json.gz``), the per-rotor samples (Parquet or CSV, if kept), the
resolved ``study.toml`` and a copy of its ``rig.toml`` (docs/results-schema.md). The loader reads
them as the folder's own files (:mod:`tolerance.results.folder_reads`), and the study must name
its rig as that copy: a tampered ``study.rig`` never makes it read a rig file elsewhere.
"""

from __future__ import annotations

import reprlib
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from ..errors import DataFileError, ToleranceError
from ..quantities import INDEXES, index_field
from ..study.schema import printable
from ..study.study_file import load_study
from .distributions import SeriesCounts, read_distributions, write_distributions
from .folder import write_json
from .folder_reads import open_own, own_file, read_own
from .inputs_record import check_inputs
from .names import DISTRIBUTIONS, PROVENANCE, RESULTS, RIG, SAMPLES_CSV, SAMPLES_PARQUET, STUDY
from .output import write_folder
from .resolved import write_inputs
from .result_files import read_json, read_result, write_result
from .samples_writer import SamplesWriter

__all__ = ["write_run", "RunFolder", "load_run", "read_samples", "samples_file", "samples_columns", "samples_rows",
           "write_samples", "check_modes_field"]


def write_run(result, out_dir, *, force: bool = False, extra_files=None, shown_as=None, into=None) -> Path:
    """Write a run folder: results, distribution data, per-rotor samples, resolved study, rig, provenance.

    The provenance written (``provenance.json`` and ``results.json``'s) is the result's with
    ``files``: the SHA-256 and size of each file written from the run's data apart from the
    samples (``distributions.json.gz``), which the result in memory does not have.

    Parameters
    ----------
    result : StudyResult
    out_dir : path
    force : bool
        Replace an existing run folder.
    extra_files : callable, optional
        ``extra_files(tmp_dir)`` writes more files (e.g. the report) into the
        folder before it is moved into place.
    shown_as : path, optional
        The folder's final path, if ``out_dir`` is inside a folder still being
        assembled (named in the resolved study's re-run line).
    into : path, optional
        The folder being assembled for ``out_dir`` (:func:`~tolerance.results.output.assemble_folder`),
        into which the run already wrote its samples file block by block
        (:class:`~tolerance.results.samples_writer.SamplesWriter`): the other files are added there,
        and the caller's ``assemble_folder`` moves it into place.
    """
    out = Path(out_dir)
    final = Path(shown_as) if shown_as is not None else out

    def fill(tmp: Path) -> None:
        study = result.study
        files = {}
        if getattr(result, "distributions", None) is not None:
            files[DISTRIBUTIONS] = write_distributions(tmp, result.distributions, study.samples)
        prov = {**result.provenance, "files": files}
        write_result(tmp, RESULTS, {**result.to_dict(), "provenance": prov})
        write_json(tmp / PROVENANCE, prov)
        chosen = getattr(result, "adaptive", None) is not None  # samples = "auto": the rotors it chose, as a number
        write_inputs(tmp, study, f"run {final.name}", final, **({"what": "the seed and the number of rotors the "
                     "adaptive procedure chose (results.json adaptive)"} if chosen else {}))
        fmt = study.samples_format
        if fmt != "none" and result.per_rotor is None:
            if samples_file(tmp) is None:
                raise ToleranceError(f"{final}: the study asks for a samples file (output.samples_format = "
                                     f"\"{fmt}\"), but the run kept no samples; run it with keep_samples=True")
        elif fmt != "none":
            write_samples(result, tmp, fmt)
        if extra_files is not None:
            extra_files(tmp)

    if into is not None:
        fill(Path(into))
        return out
    return write_folder(out, fill, force=force)


def write_samples(result, folder: Path, fmt: str) -> None:
    """The per-rotor samples held in memory, written by the same writer a run uses block by
    block (one piece here), so that both give the same file."""
    writer = SamplesWriter(folder, fmt, list(result.per_rotor))
    try:
        writer(0, {m: (v["max_gap"], v["std_gap"], v["in_limits"]) for m, v in result.per_rotor.items()})
    finally:
        writer.close()


@dataclass
class RunFolder:
    """What a run saved, read back (for reports and validation).

    The per-rotor samples are read on first use (:attr:`samples`): a report whose
    figures are cached needs only ``results.json``. So is the distribution data
    (:attr:`distributions`), which a report draws its figures from when there are no samples.
    """

    path: Path
    results: dict
    provenance: dict
    study: object  #: tolerance.study.spec.Study, loaded from the resolved study.toml
    rig_raw: dict
    samples_file: Path | None = None  #: the per-rotor samples file, or None if the run saved none
    extra: dict = field(default_factory=dict)
    distributions_file: Path | None = None  #: ``distributions.json.gz``, or None (a run written before it existed)

    @property
    def has_samples(self) -> bool:
        return self.samples_file is not None

    @cached_property
    def distributions(self) -> dict[str, dict[str, SeriesCounts]] | None:
        """``{mode: {index: SeriesCounts}}`` from ``distributions.json.gz``, or None without it."""
        return read_distributions(self.distributions_file) if self.distributions_file is not None else None

    def mode_counts(self, index: str) -> dict[str, SeriesCounts] | None:
        """``{mode: SeriesCounts}`` of ``max_gap`` or ``std_gap``, or None without distribution data."""
        if self.distributions is None:
            return None
        return {m: self.distributions[m][index] for m in self.results["modes"]}

    @cached_property
    def samples(self):
        """The per-rotor samples (pandas DataFrame), or None without a samples file."""
        return read_samples(self.samples_file.parent) if self.samples_file is not None else None

    def mode_samples(self, index: str) -> dict | None:
        """``{mode: array}`` of ``max_gap`` or ``std_gap``, or None without samples."""
        if self.samples is None:
            return None
        return {m: self.samples[f"{m}.{index_field(index)}"].to_numpy() for m in self.results["modes"]}

    def per_rotor(self) -> dict | None:
        """``{mode: {"max_gap": (M,), "std_gap": (M,)}}``, or None without samples."""
        if self.samples is None:
            return None
        return {m: {i: self.samples[f"{m}.{index_field(i)}"].to_numpy() for i in INDEXES}
                for m in self.results["modes"]}


def samples_file(run_dir) -> Path | None:
    """The per-rotor samples file of a run folder (Parquet, else CSV), or None."""
    return next((p for p in (own_file(run_dir, f) for f in (SAMPLES_PARQUET, SAMPLES_CSV)) if p is not None), None)


def samples_columns(path: Path) -> list[str]:
    """Column names of a samples file, read from its schema or header only."""
    try:
        with open_own(path.parent, path.name) as fh:
            if path.suffix == ".parquet":
                import pyarrow.parquet as pq

                return list(pq.read_schema(fh).names)
            return fh.readline().decode("utf-8").strip().split(",")
    except DataFileError:
        raise
    except Exception as exc:  # a truncated or foreign file: name it, whatever the reader raised
        raise DataFileError(f"{path}: the per-rotor samples cannot be read ({type(exc).__name__}: {exc})") from None


def samples_rows(path: Path) -> int:
    """Rows of a samples file: from the Parquet footer, or by counting the CSV's lines (block by
    block, never the whole file in memory) less its header."""
    try:
        with open_own(path.parent, path.name) as fh:
            if path.suffix == ".parquet":
                import pyarrow.parquet as pq

                return int(pq.read_metadata(fh).num_rows)
            lines, last = 0, b"\n"
            while block := fh.read(1 << 20):
                lines, last = lines + block.count(b"\n"), block[-1:]
            return max(0, lines + (last != b"\n") - 1)
    except DataFileError:
        raise
    except Exception as exc:  # a truncated or foreign file: name it, whatever the reader raised
        raise DataFileError(f"{path}: the per-rotor samples cannot be read ({type(exc).__name__}: {exc})") from None


def read_samples(run_dir):
    """The per-rotor samples of a run folder (pandas DataFrame), or None if it saved none."""
    import pandas as pd

    run_dir = Path(run_dir)
    path = samples_file(run_dir)
    if path is None:
        return None
    try:
        with open_own(path.parent, path.name) as fh:
            return pd.read_parquet(fh) if path.suffix == ".parquet" else pd.read_csv(fh)
    except DataFileError:
        raise
    except Exception as exc:  # a truncated or foreign file: name it, whatever the reader raised
        raise DataFileError(f"{run_dir}: the per-rotor samples cannot be read ({type(exc).__name__}: {exc})") from None


def check_modes_field(path: Path, results: dict) -> None:
    """``modes`` of a ``results.json``: a table of one table per mode (the loader iterates its names)."""
    modes = results["modes"]
    if not isinstance(modes, dict) or not modes or not all(isinstance(v, dict) for v in modes.values()):
        got = printable(reprlib.repr(modes), 60)
        raise DataFileError(f"{path}: field 'modes' must be a table of one table per mode (as 'tolerance run' "
                            f"writes it); got {got}")


def _rig_copy(path: Path) -> dict:
    """The run's copy of its rig file as a TOML table ({} if there is none); a broken one is a DataFileError."""
    raw = read_own(path.parent, path.name)
    if raw is None:
        return {}
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{path}: not a rig file ({exc})") from None
    except RecursionError:
        raise DataFileError(f"{path}: nested too deeply to be a rig file") from None


def _check_study_copy(path: Path) -> None:
    """The run's resolved study is a file of the folder that names the folder's own rig copy."""
    raw = read_own(path.parent, path.name)
    if raw is None:
        raise DataFileError(f"{path}: not found; the report needs the run's resolved study")
    try:
        rig = tomllib.loads(raw.decode("utf-8")).get("study", {}).get("rig")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, AttributeError, RecursionError):
        return  # load_study names the problem
    if rig != RIG:
        raise DataFileError(f"{path}: field study.rig is {printable(repr(rig), 120)}; a run folder's study "
                            f"names its own copy of the rig, \"{RIG}\" (a run never reads a rig file elsewhere)")
    own_file(path.parent, RIG)  # a link planted as the copy is refused before the study loader opens it


def load_run(run_dir) -> RunFolder:
    """Read a results folder written by ``tolerance run``."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise DataFileError(f"{run_dir}: no such results folder")
    results = read_result(run_dir / RESULTS, "tolerance run", ("schema_version", "modes", "samples", "seed",
                                                              "threshold_mm"))
    check_modes_field(run_dir / RESULTS, results)
    check_inputs(run_dir / RESULTS, results)
    provenance = read_json(run_dir / PROVENANCE)
    _check_study_copy(run_dir / STUDY)
    try:
        study = load_study(run_dir / STUDY)
    except RecursionError:  # nested beyond what the TOML parser follows
        raise DataFileError(f"{run_dir / STUDY}: nested too deeply to be a study file") from None
    rig_raw = _rig_copy(run_dir / RIG)
    found = samples_file(run_dir)
    if found is not None:
        need = [f"{m}.{index_field(i)}" for m in results["modes"] for i in INDEXES]
        columns = set(samples_columns(found))
        missing = [c for c in need if c not in columns]
        if missing:
            modes = ", ".join(dict.fromkeys(printable(c.rpartition(".")[0], 40) for c in missing))
            raise DataFileError(f"{run_dir / RESULTS}: mode(s) {modes} no longer match the columns of {found.name} "
                                f"(it lacks {printable(', '.join(missing), 120)})")
    return RunFolder(run_dir, results, provenance, study, rig_raw, found,
                     distributions_file=own_file(run_dir, DISTRIBUTIONS))
