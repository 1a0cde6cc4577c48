"""The words of a diff of two runs: what changed, and B − A per mode with its intervals.

Built from ``diff.json`` content, so the console and the report say the same.
"""

from __future__ import annotations

import tomli_w

from ..quantities import INDEX_SYMBOL, INDEXES, index_field
from .layout import Summary, Table

__all__ = ["diff_summary", "toml_text", "pairing_text", "mean_rows", "qualified_rows", "change_rows"]


def toml_text(value) -> str:
    """A value as it would be written in a TOML file (``0.73``, ``"II-2"``, ``["none", "I"]``);
    ``(absent)`` for None (TOML has no null: the key is not in the file, its default applies)."""
    if value is None:
        return "(absent)"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_text(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).strip().removeprefix("v = ")


def pairing_text(d: dict) -> str:
    c = f"{100 * d['confidence']:g} %"
    if d["paired"]:
        return (f"paired rotor by rotor on the first {d['rotors']:,} rotors of seed {d['seed']} (common random "
                f"numbers); {c} intervals: t of the per-rotor differences, Newcombe's paired score interval of the "
                "qualified rates")
    return (f"UNPAIRED (independent samples of {d['a']['samples']:,} and {d['b']['samples']:,} rotors, seeds "
            f"{d['a']['seed']} and {d['b']['seed']}); {c} intervals: Welch, Newcombe's independent score interval")


def _um(v_mm: float) -> str:
    """A difference in mm, shown in µm to the nanometre (``+0.000`` for an exact zero)."""
    v = 1000 * v_mm
    return f"{v:+.3f}" if v != 0 else "0.000"


def _ci(ci, fmt=_um) -> str:
    return f"{fmt(ci[0])} … {fmt(ci[1])}"


def _pts(v: float) -> str:
    return f"{100 * v:+.3f}" if v != 0 else "0.000"


def mean_rows(d: dict) -> list[tuple[str, ...]]:
    """mode, index, mean A, mean B (mm), B − A, its interval, the unpaired interval (µm)."""
    rows = []
    for m, e in d["modes"].items():
        for index in INDEXES:
            v = e[index_field(index)]
            rows.append((m, INDEX_SYMBOL[index], f"{v['mean_a']:.5f}", f"{v['mean_b']:.5f}", _um(v["difference"]),
                         _ci(v["ci"]), _ci(v["ci_unpaired"])))
    return rows


def qualified_rows(d: dict) -> list[tuple[str, ...]]:
    """mode, rate A %, rate B %, B − A points, its interval, unpaired interval, A only, B only."""
    rows = []
    for m, e in d["modes"].items():
        q = e["qualified"]
        rows.append((m, f"{100 * q['rate_a']:.3f}", f"{100 * q['rate_b']:.3f}", _pts(q["difference"]),
                     _ci(q["ci"], _pts), _ci(q["ci_unpaired"], _pts),
                     "—" if q["a_only"] is None else f"{q['a_only']:,}",
                     "—" if q["b_only"] is None else f"{q['b_only']:,}"))
    return rows


def change_rows(d: dict) -> list[tuple[str, str, str]]:
    return [(c["key"], toml_text(c["a"]), toml_text(c["b"])) for c in d["changes"]]


def diff_summary(d: dict) -> Summary:
    """What changed, the mean differences, the qualified-rate differences and the notes."""
    a, b = d["a"], d["b"]
    blocks = [
        f"A = {a['path']} ({a['samples']:,} rotors, seed {a['seed']})",
        f"B = {b['path']} ({b['samples']:,} rotors, seed {b['seed']})",
        pairing_text(d),
        "",
    ]
    for who, run in (("A", a), ("B", b)):
        if run["set"]:
            blocks.append(f"{who} was run with " + " ".join(f"--set {t}" for t in run["set"]))
    if d["changes"]:
        blocks += [Table(("changed (resolved study and rig)", "A", "B"), change_rows(d), title="what changed, A → B",
                         align=("<", ">", ">")), ""]
    else:
        blocks += ["no change between the resolved studies and rigs", ""]
    if d["modes"]:
        blocks += [
            Table(("mode", "index", "mean A mm", "mean B mm", "B − A µm", "CI µm", "unpaired CI µm"), mean_rows(d),
                  title="mean gap, B − A (in µm)", align=("<", "<", ">", ">", ">", ">", ">")),
            "",
            Table(("mode", "A %", "B %", "B − A pts", "CI", "unpaired CI", "A only", "B only"), qualified_rows(d),
                  title=f"qualified rate (max(Δ) ≤ {a['threshold_mm']:g} mm), B − A in percentage points; "
                        "A only / B only: the rotors qualified in one run only"),
        ]
    for key, who in (("modes_only_in_a", "A"), ("modes_only_in_b", "B")):
        if d[key]:
            blocks.append(f"modes only in {who}: {', '.join(d[key])}")
    blocks += [f"note: {n}" for n in d["notes"]]
    return Summary(f"{b['study']} against {a['study']}: B − A", blocks)
