"""The comparison of two run folders: B − A per mode, paired on common random numbers.

Rotor i of two runs of the same seed draws the same standard normals (methods §6.2, §6.5):
a rotor's numbers depend only on the seed, its index, the random-block size and the draw
order (the rig's drive sources). Two such runs are therefore paired rotor by rotor, and a
run of M rotors equals the first M rotors of a longer one, so runs of different sizes are
paired on their common first rotors. Runs of different seeds, or whose draw order or
random-number definition differ, are not paired; ``unpaired=True`` compares them as
independent samples (Welch and Newcombe's independent intervals).

The inputs are loaded run folders (:class:`tolerance.results.run_folder.RunFolder` or
anything with its ``path``, ``results``, ``provenance``, ``study``, ``rig_raw`` and
``per_rotor()``); nothing here reads files. What the comparison uses of each folder is
checked first (:func:`.inputs.check_run_for_diff`), so that a tampered folder is refused in
its own name rather than compared.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field

import numpy as np

from ...errors import PairingError
from ...quantities import INDEXES, index_field
from ...results.names import PROVENANCE, RIG
from ...simulation.random import BIT_GENERATOR, RNG_BLOCK, SEEDING, draw_order
from ...study.overrides import flatten
from ..provenance import Clock, package_versions
from .inputs import check_run_for_diff
from .intervals import (
    paired_mean_interval,
    paired_rate_interval,
    unpaired_rate_interval,
    welch_interval,
)

__all__ = ["DiffResult", "diff_runs", "changes", "RNG_KEYS"]

#: The provenance.rng entries that define a rotor's random numbers; equal in both runs for a pairing.
RNG_KEYS = ("bit_generator", "seeding", "block_rotors", "draw_order")


@dataclass(frozen=True, eq=False)
class DiffResult:
    """The comparison B − A of two runs; ``content`` is the ``diff.json`` content."""

    content: dict
    provenance: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {**self.content, "provenance": self.provenance}

    @property
    def paired(self) -> bool:
        return self.content["paired"]

    def summary(self):
        """The console text (:class:`~tolerance.summaries.Summary`)."""
        from ...summaries.diff import diff_summary

        return diff_summary(self.to_dict())


def _plain(value):
    """A TOML value as JSON can hold it (dates and times as their TOML text)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, (_dt.date, _dt.time)):
        return value.isoformat()
    return value


def changes(doc_a: dict, doc_b: dict, prefix: str = "") -> list[dict]:
    """``[{"key", "a", "b"}]``: every dotted key (``--set`` syntax) whose value differs between two
    TOML documents, A's keys in order then B's new ones; ``None`` for a key a document lacks."""
    fa, fb = flatten(doc_a or {}, prefix), flatten(doc_b or {}, prefix)
    keys = list(fa) + [k for k in fb if k not in fa]
    return [{"key": k, "a": _plain(fa.get(k)), "b": _plain(fb.get(k))} for k in keys
            if k not in fa or k not in fb or fa[k] != fb[k] or isinstance(fa[k], bool) != isinstance(fb[k], bool)]


def _who(run) -> dict:
    r, p = run.results, run.provenance
    return {"path": str(run.path), "study": r["study"]["name"], "title": r["study"].get("title", ""),
            "samples": int(r["samples"]), "seed": r["seed"], "threshold_mm": r["threshold_mm"],
            "confidence": r.get("confidence"), "engine": p.get("engine"), "set": list(p.get("set") or []),
            "study_file": p.get("study_file"), "study_sha256": p.get("study_sha256"),
            "rig_file": p.get("rig_file"), "rig_sha256": p.get("rig_sha256")}


def _pairing(a, b) -> None:
    """Refuse two runs whose rotor i did not draw the same random numbers (one line)."""
    if a.results["seed"] != b.results["seed"]:
        raise PairingError(
            f"{b.path}: seed {b.results['seed']} differs from the seed {a.results['seed']} of {a.path}; a paired "
            f"diff needs runs of one seed (common random numbers): re-run one with --seed {a.results['seed']}, "
            "or pass --unpaired for independent-sample (Welch) intervals")
    ra, rb = a.provenance.get("rng") or {}, b.provenance.get("rng") or {}
    for key in RNG_KEYS:
        if key not in ra or key not in rb:
            raise PairingError(f"{(a if key not in ra else b).path}: provenance.json does not record rng.{key}, so "
                               "its rotors cannot be paired; pass --unpaired")
        if ra[key] != rb[key]:
            a_odd = rb[key] == _scheme(b, key) and ra[key] != _scheme(a, key)
            odd, other = (a, b) if a_odd else (b, a)
            po, pt = odd.provenance["rng"][key], other.provenance["rng"][key]
            why = ""
            if key == "draw_order":
                why = (" (the rigs' drives differ)" if po == _scheme(odd, key) else
                       f" (its {PROVENANCE} does not match the drives of its {RIG})")
            raise PairingError(
                f"{odd.path}: its rotors draw other random numbers than those of {other.path} (rng.{key} "
                f"{_short(po)} against {_short(pt)}{why}), so they cannot be paired; pass --unpaired")


def _scheme(run, key: str):
    """What rng.``key`` of ``run`` would be, had this tolerance written it: the draw order from
    the drives of the run's own rig, the other entries this version's constants. Only names the
    folder that departs from its own records in a pairing error (an older scheme is no error)."""
    if key == "draw_order":
        sources = getattr(getattr(getattr(getattr(run, "study", None), "rig", None), "drives", None), "sources", None)
        return draw_order(sources) if sources is not None else None
    return {"bit_generator": BIT_GENERATOR, "seeding": SEEDING, "block_rotors": RNG_BLOCK}.get(key)


def _short(v) -> str:
    text = ", ".join(map(str, v)) if isinstance(v, list) else str(v)
    return text if len(text) <= 60 else text[:59] + "…"


def _rotors(run, n: int) -> None:
    """The first ``n`` rows of the samples are rotors 0 … n − 1 (a file sorted or cut otherwise is refused)."""
    s = run.samples
    if s is not None and "rotor" in s.columns:
        ids = s["rotor"].to_numpy()[:n]
        if ids.size < n or not np.array_equal(ids, np.arange(n)):
            raise PairingError(f"{run.path}: its samples are not rotors 0, 1, 2, … in order; cannot pair them")


def _index_entry(a, b, confidence: float, paired: bool) -> dict:
    ma, mb = float(np.mean(a)), float(np.mean(b))
    w_est, w_lo, w_hi = welch_interval(a, b, confidence)
    out = {"mean_a": ma, "mean_b": mb, "n_a": int(a.size), "n_b": int(b.size)}
    if paired:
        est, sd, lo, hi = paired_mean_interval(a, b, confidence)
        out.update(difference=est, sd_difference=sd, ci=[lo, hi], ci_unpaired=[w_lo, w_hi])
    else:
        out.update(difference=w_est, sd_difference=None, ci=[w_lo, w_hi], ci_unpaired=[w_lo, w_hi])
    return out


def _qualified_entry(qa, qb, confidence: float, paired: bool) -> dict:
    ka, kb = int(np.count_nonzero(qa)), int(np.count_nonzero(qb))
    u_est, u_lo, u_hi = unpaired_rate_interval(ka, qa.size, kb, qb.size, confidence)
    out = {"rate_a": ka / qa.size, "rate_b": kb / qb.size, "count_a": ka, "count_b": kb,
           "n_a": int(qa.size), "n_b": int(qb.size)}
    if paired:
        both = int(np.count_nonzero(qa & qb))
        a_only, b_only = int(np.count_nonzero(qa & ~qb)), int(np.count_nonzero(~qa & qb))
        neither = int(qa.size) - both - a_only - b_only
        est, lo, hi = paired_rate_interval(both, a_only, b_only, neither, confidence)
        out.update(difference=est, ci=[lo, hi], ci_unpaired=[u_lo, u_hi],
                   both=both, a_only=a_only, b_only=b_only, neither=neither)
    else:
        out.update(difference=u_est, ci=[u_lo, u_hi], ci_unpaired=[u_lo, u_hi],
                   both=None, a_only=None, b_only=None, neither=None)
    return out


def diff_runs(a, b, *, confidence: float | None = None, unpaired: bool = False,
              command: list[str] | None = None) -> DiffResult:
    """Compare run B with run A, mode by mode: mean max(Δ) and σ(Δ), qualified rate (B − A).

    Parameters
    ----------
    a, b : RunFolder
        Loaded run folders of ``tolerance run`` (with their per-rotor samples).
    confidence : float, optional
        Level of the intervals (default: run A's study confidence).
    unpaired : bool
        Compare the runs as independent samples (any seeds and sizes): Welch's interval of
        the mean difference and Newcombe's interval for independent proportions.
    command : list of str, optional
        The command line, recorded in the provenance.
    """
    clock = Clock()
    for run in (a, b):
        check_run_for_diff(run)
    for run in (a, b):
        if run.per_rotor() is None:
            raise PairingError(f"{run.path}: holds no per-rotor samples (its study has output.samples_format = "
                               "\"none\"); a diff needs them: re-run it with --set output.samples_format=\"parquet\"")
    if not unpaired:
        _pairing(a, b)
    conf = float(confidence if confidence is not None else a.results.get("confidence") or 0.95)
    if not 0 < conf < 1:
        raise PairingError(f"confidence must be in (0, 1); got {conf}")
    na, nb = int(a.results["samples"]), int(b.results["samples"])
    n = min(na, nb)
    if not unpaired:
        _rotors(a, n)
        _rotors(b, n)
    pa, pb = a.per_rotor(), b.per_rotor()
    modes = [m for m in a.results["modes"] if m in b.results["modes"]]
    ta, tb = float(a.results["threshold_mm"]), float(b.results["threshold_mm"])
    out_modes = {}
    for m in modes:
        entry = {}
        for index in INDEXES:
            xa, xb = np.asarray(pa[m][index], dtype=float), np.asarray(pb[m][index], dtype=float)
            if not unpaired:
                xa, xb = xa[:n], xb[:n]
            entry[index_field(index)] = _index_entry(xa, xb, conf, not unpaired)
        ga, gb = np.asarray(pa[m]["max_gap"], dtype=float), np.asarray(pb[m]["max_gap"], dtype=float)
        if not unpaired:
            ga, gb = ga[:n], gb[:n]
        entry["qualified"] = _qualified_entry(ga <= ta, gb <= tb, conf, not unpaired)
        out_modes[m] = entry
    notes = []
    if not unpaired and na != nb:
        notes.append(f"the runs have {na:,} and {nb:,} rotors; they are paired on the first {n:,} (a run of M rotors "
                     "is the first M rotors of a longer run of its seed)")
    if ta != tb:
        notes.append(f"the thresholds differ (A {ta:g} mm, B {tb:g} mm); each run's qualified rate uses its own")
    ea, eb = a.provenance.get("engine"), b.provenance.get("engine")
    if ea != eb:
        notes.append(f"the engines differ (A {ea}, B {eb}); they agree within 1e-12 mm per rotor (methods §6.5)")
    if not modes:
        notes.append("the runs have no mode in common")
    content = {
        "kind": "diff",
        "a": _who(a),
        "b": _who(b),
        "paired": not unpaired,
        "rotors": n if not unpaired else None,
        "seed": a.results["seed"] if not unpaired else None,
        "confidence": conf,
        "modes": out_modes,
        "modes_only_in_a": [m for m in a.results["modes"] if m not in b.results["modes"]],
        "modes_only_in_b": [m for m in b.results["modes"] if m not in a.results["modes"]],
        "changes": changes(a.study.raw, b.study.raw) + changes(a.rig_raw, b.rig_raw, "rig."),
        "notes": notes,
    }
    prov = {
        "versions": package_versions(),
        "run_a": str(a.path),
        "run_b": str(b.path),
        "started_utc": clock.started_utc,
        "wall_time_s": round(clock.elapsed(), 4),
        "command": list(command) if command else None,
    }
    return DiffResult(content=content, provenance=prov)
