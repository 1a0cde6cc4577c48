"""The console summary of a sensitivity result: the top contributors per mode and output."""

from __future__ import annotations

from ..quantities import OUTPUTS
from .layout import Summary, Table
from .sensitivity_numbers import clip_note, index_cell, reliability_text, reliable, sig3

__all__ = ["sensitivity_summary"]


def sensitivity_summary(sens: dict, top: int = 8) -> Summary:
    """From ``sensitivity.json`` content. Numbers by :mod:`.sensitivity_numbers`: 3 significant
    figures, 0 below the noise floor, Sobol indices clipped to [0, 1] with a mark; an
    unreliable output is a line with its counts instead of a table."""
    method = sens["method"]
    t = sens["timing_s"]
    blocks = [
        f"{method} sensitivity, {len(sens['inputs'])} inputs, {sens['samples']} "
        f"{'base samples' if method == 'sobol' else 'trajectories'} ({sens['rows']:,} model rows), seed {sens['seed']}",
        f"time: sampling {t['sampling']:.2f} s, model {t['model']:.2f} s, analysis {t['analysis']:.2f} s",
    ]
    marks = []
    for mode, per in sens["modes"].items():
        for out, r in per.items():
            label = OUTPUTS[out][0]
            blocks.append("")
            if r.get("constant"):
                blocks.append(f"[{mode}] {label}: constant over the design ({sig3(r['mean'])}); no indices")
                continue
            if not reliable(r):
                blocks.append(f"[{mode}] {label}: {reliability_text(r, out, method)}")
                continue
            floor = r["noise_floor"]
            if method == "sobol":
                rows = []
                for e in r["ranking"][:top]:
                    st, st_m = index_cell(e["ST"], e["ST_conf"], floor)
                    s1, s1_m = index_cell(e["S1"], e["S1_conf"], floor)
                    marks += [st_m, s1_m]
                    rows.append((e["input"], e["alias"], st + st_m, sig3(e["ST_conf"], floor), s1 + s1_m,
                                 sig3(e["S1_conf"], floor),
                                 "" if e.get("linear_share") is None else sig3(e["linear_share"], floor)))
                table = Table(("input", "alias", "ST", "± ci", "S1", "± ci", "linear"), rows,
                              title=f"[{mode}] {label}: top contributors",
                              align=("<", "<", ">", ">", ">", ">", ">"))
            else:
                _, _, unit, f = OUTPUTS[out]
                fl = f * floor
                rows = [(e["input"], e["alias"], sig3(f * e["mu_star"], fl), sig3(f * e["mu_star_conf"], fl),
                         sig3(f * e["sigma"], fl)) for e in r["ranking"][:top]]
                table = Table(("input", "alias", "mu*", "± ci", "sigma"), rows,
                              title=f"[{mode}] {label}: top contributors ({unit or 'output units'} per unit of the "
                                    "unit-scaled level)",
                              align=("<", "<", ">", ">", ">"))
            blocks.append(table)
    note = clip_note(m for m in marks if m)
    if note:
        blocks += ["", note]
    return Summary(f"{sens['study']['title']} — {method} sensitivity", blocks)
