"""Validation folders of ``tolerance validate``: the writer and the loader."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..study.schema import printable
from .folder import atomic_write_text, write_json
from .folder_reads import open_own, own_file
from .names import PROVENANCE, RESULTS, VALIDATION_JSON
from .output import write_folder
from .resolved import write_inputs
from .result_files import read_folder_result, read_json, write_result
from .run_folder import read_samples, write_run

__all__ = ["write_validation", "load_validation", "SIMULATION_DIR", "QUANTILE_POINTS"]

#: Subfolder of a validation folder that holds the simulation run made for it.
SIMULATION_DIR = "simulation"
#: The simulated distribution of max(Δ) a validation folder keeps per group: its quantiles at
#: (i + ½)/400, enough for the report's CDF figure without the simulation's samples.
QUANTILE_POINTS = 400


def write_validation(result, out_dir, *, force: bool = False, extra_files=None) -> Path:
    """Write a validation folder atomically: ``validation.json``, the comparison table,
    the per-docking gaps, the resolved study, and (if simulated now) the simulation run
    in ``simulation/``."""
    out = Path(out_dir)

    def fill(tmp: Path) -> None:
        write_result(tmp, VALIDATION_JSON, result.to_dict())
        write_json(tmp / PROVENANCE, result.provenance)
        sim = result.simulation
        cmd = "tolerance validate {study} --measurements " + str(Path(result.measurements.path).resolve())
        if sim.source != "run":
            cmd += f" --simulation {Path(sim.source).resolve()}"
        write_inputs(tmp, result.study, f"validation {out.name}", out, command=cmd,
                     what="the number of rotors and the seed of the simulation it compared with",
                     updates={"study.samples": sim.results["samples"], "study.seed": sim.results["seed"]})
        atomic_write_text(tmp / "validation_table.csv", result.to_frame().to_csv(index=False, float_format="%.6g"))
        atomic_write_text(tmp / "dockings.csv", result.measurements.dockings.to_csv(index=False, float_format="%.10g"))
        if sim.run is not None:
            write_run(sim.run, tmp / SIMULATION_DIR, shown_as=out / SIMULATION_DIR)
        if extra_files is not None:
            extra_files(tmp)

    return write_folder(out, fill, force=force)


def load_validation(path) -> dict:
    """Read ``validation.json`` and ``dockings.csv`` of a validation folder, with the simulated
    distribution of max(Δ) per group that the folder keeps (``simulation.max_gap_quantiles``; for
    a folder written before it kept them, from the samples of its own ``simulation/`` run).

    Only the folder's own files are read (:mod:`tolerance.results.folder_reads`): the paths that
    ``validation.json`` records (the measurements, an outside simulation) are provenance, never
    opened, so a tampered folder cannot make the report read a file elsewhere."""
    data = read_folder_result(path, VALIDATION_JSON, "tolerance validate", ("groups", "verdicts", "settings"),
                              "validation")
    folder = Path(data["_path"])
    with_dock = open_own(folder, "dockings.csv")
    if with_dock is not None:
        import pandas as pd

        with with_dock as fh:
            try:
                d = pd.read_csv(fh, dtype={"docking": str})
                data["_measured_max"] = {g: d.loc[d["group"] == g, "max_gap_mm"].to_numpy() for g in data["groups"]}
            except Exception as exc:  # a truncated or foreign file: name it, whatever the reader raised
                raise DataFileError(f"{folder / 'dockings.csv'}: cannot be read ({type(exc).__name__}: "
                                    f"{printable(exc, 200)})") from None
    kept = data["simulation"].get("max_gap_quantiles")
    if kept is not None:
        data["_sim_quantiles"] = _quantiles(folder / VALIDATION_JSON, kept, data["groups"])
    elif data["simulation"]["source"] == "run" and own_file(folder, SIMULATION_DIR, RESULTS) is not None:
        r = read_json(folder / SIMULATION_DIR / RESULTS)
        s = read_samples(folder / SIMULATION_DIR)  # only the very simulation the validation used
        if s is not None and (r.get("seed"), r.get("samples")) == (data["simulation"]["seed"],
                                                                     data["simulation"]["samples"]):
            prob = (np.arange(QUANTILE_POINTS) + 0.5) / QUANTILE_POINTS
            data["_sim_quantiles"] = {g: np.quantile(s[f"{g}.max_gap_mm"].to_numpy(), prob)
                                      for g in data["groups"] if f"{g}.max_gap_mm" in s}
    return data


def _quantiles(path: Path, kept, groups) -> dict[str, np.ndarray]:
    """``simulation.max_gap_quantiles`` of a validation.json, checked: per group a list of numbers."""
    if not isinstance(kept, dict):
        raise DataFileError(f"{path}: field simulation.max_gap_quantiles must be a table of groups")
    out = {}
    for g, q in kept.items():
        if g not in groups:
            continue
        try:
            arr = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.ndim != 1 or arr.size != QUANTILE_POINTS:
            raise DataFileError(f"{path}: field simulation.max_gap_quantiles.{printable(g, 40)} must be a list of "
                                f"{QUANTILE_POINTS} numbers")
        out[g] = arr
    return out
