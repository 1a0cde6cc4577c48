"""The words of a validation: per-group table, verdict sentences and the overall verdict.

Built from ``validation.json`` content, so the console and the report say the same.
"""

from __future__ import annotations

import math
import textwrap

from ..quantities import INDEX_SYMBOL, INDEXES, index_field
from .layout import Summary, Table

__all__ = ["validation_summary", "verdict_text", "overall_verdict", "interpretation", "CRITERION_NAMES",
           "VERDICT_LABELS", "streamed_note"]

#: What each criterion checks, in words.
CRITERION_NAMES = {"deviation": "deviation rate of the mean", "decline": "decline-rate deviation",
                   "qualified": "qualified rate", "equivalence": "TOST equivalence of the means",
                   "ks": "Kolmogorov–Smirnov", "anderson": "Anderson–Darling", "welch": "Welch t-test",
                   "none": "no criterion applied"}
_TEST_NAMES = {"ks": "Kolmogorov–Smirnov", "anderson": "Anderson–Darling", "welch": "Welch t"}


#: What is said of the tests of a validation.json written before they were computed from streamed statistics.
_NO_TESTS_NOTE = ("the simulation run kept no per-rotor samples, so the two-sample tests against the simulated "
                  "distribution were not computed; run the study with --keep-samples (or validate without "
                  "--simulation) to have them.")
_TEST_WORDS = {"ks": "Kolmogorov–Smirnov", "anderson": "Anderson–Darling"}


def streamed_note(val: dict) -> str | None:
    """What the tests against a simulation without per-rotor samples were computed from, and which were
    not computed and why (methods §9.4), so that none is silently missing; None when the samples were used."""
    sim = val["simulation"]
    if sim.get("has_samples") is not False:
        return None
    entries = [e[index_field(k)] for e in val["groups"].values() for k in INDEXES]
    if not any(v.get("tests_from") == "streamed statistics" for v in entries):
        return _NO_TESTS_NOTE  # a validation.json of an earlier version: no tests at all
    missing = sim.get("tests_not_computed", {})
    ks = ("" if "ks" in missing else
          "; Kolmogorov–Smirnov from its fine histograms, which bracket D and so p: where the two ends of p differ "
          "both are shown, and the verdict uses the upper one, so that a difference is claimed only if every D the "
          "histogram allows shows one")
    absent = "; ".join(f"{_TEST_WORDS[t]} was not computed: {why}" for t, why in missing.items())
    return (f"the simulation run kept no per-rotor samples. Welch and TOST were computed from its streamed mean, "
            f"SD and count (the values the samples give, to rounding){ks}. {absent[0].upper() + absent[1:]}. Run "
            "the study with --keep-samples (or validate without --simulation) to have every test.")


def _pv(t: dict) -> str:
    """``= p``, ``≤ p`` / ``≥ p`` for a p-value scipy capped, or ``in [lo, hi]`` for a bracketed one."""
    p = t["pvalue"]
    if t.get("pvalue_capped"):
        return f"{'≤' if p <= 0.001 else '≥'} {p:.3g} (capped)"
    if "pvalue_bounds" in t:
        lo, hi = t["pvalue_bounds"]
        return f"= {p:.3g}" if f"{lo:.3g}" == f"{hi:.3g}" else f"in [{lo:.3g}, {hi:.3g}] (from the histogram)"
    return f"= {p:.3g}"


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _conf(val: dict) -> str:
    return f"{100 * val['settings']['confidence']:g} %"


#: How a verdict line begins: PASS, FAIL or NOT SHOWN.
VERDICT_LABELS = {"pass": "PASS", "fail": "FAIL", "not shown": "NOT SHOWN"}

#: Why a verdict on an interval came out as it did, for a limit the value must stay below.
_BELOW = {"pass": "the whole interval is below the limit", "fail": "none of the interval is below the limit",
          "not shown": "the interval straddles the limit"}


def _needed(v: dict) -> str:
    """The sentence on the consecutive qualified dockings that would show the target rate."""
    n0, more, n = v.get("dockings_to_show"), v.get("more_to_show"), v["n"]
    if n0 is None:
        return "; a required rate of 100 % cannot be shown by any finite number of dockings"
    if v["count"] == n:
        return (f"; {n0} consecutive qualified dockings would show it "
                f"(these {n} and {more} more)" if more else "")
    return (f"; {n0} consecutive qualified dockings would show it in a fresh sample, "
            f"or {more} more qualified in a row after these {n}")


def _qualified_text(v: dict, val: dict, head: str) -> str:
    lo, hi = v["interval"]
    need = f"{100 * v['limit']:g} % required"
    compared = {"pass": f"lower {_pct(lo)} ≥ {need}, upper {_pct(hi)}",
                "fail": f"lower {_pct(lo)}, upper {_pct(hi)} < {need}",
                "not shown": f"lower {_pct(lo)} < {need}, upper {_pct(hi)} ≥ it"}[v["verdict"]]
    text = (f"{head}: {v['count']}/{v['n']} = {_pct(v['count'] / v['n'])}; one-sided {_conf(val)} "
            f"Clopper–Pearson bounds: {compared}")
    return text + (_needed(v) if v["verdict"] == "not shown" else "")


def verdict_text(v: dict, val: dict) -> str:
    """One sentence with the numbers of verdict ``v`` of validation result ``val``."""
    s = val["settings"]
    thr = val["threshold_mm"]
    crit = v["criterion"]
    res = v["verdict"]
    if crit == "none":
        return "no criterion could be applied to these groups (e.g. only the reference group was measured)"
    if crit == "qualified":
        if "pooled" in v:
            return _qualified_text(v, val, f"qualified (max(Δ) ≤ {thr:g} mm), pooled over {', '.join(v['pooled'])}")
        return _qualified_text(v, val, f"qualified (max(Δ) ≤ {thr:g} mm)")
    e = val["groups"][v["group"]][index_field(v["index"])]
    sym = INDEX_SYMBOL[v["index"]]
    if crit == "deviation":
        lo, hi = v["interval"]
        return (f"mean {sym}: measured {e['measured']['mean']:.4f} mm vs simulated {e['simulated']['mean']:.4f} mm, "
                f"deviation {_pct(v['value'])} ({_conf(val)} interval {100 * lo:.1f}–{100 * hi:.1f} %, from the "
                f"measured mean's t-interval); must be < {100 * s['deviation_max']:g} %: {_BELOW[res]}")
    if crit == "decline":
        lo, hi = v["interval"]
        dl, dh = e["decline_measured_interval"]
        hi_text = f"{hi:.1f}" if math.isfinite(hi) else "∞"
        return (f"decline of mean {sym} vs {s['reference_group']}: measured {e['decline_measured_pct']:.1f} % "
                f"({_conf(val)} Fieller interval {_fmt_pts(dl)}–{_fmt_pts(dh)} %), simulated "
                f"{e['decline_simulated_pct']:.1f} %, difference {v['value']:.1f} points ({lo:.1f}–{hi_text}); "
                f"must be < {s['decline_deviation_max_pts']:g} points: {_BELOW[res]}")
    t = e["tests"][crit]
    a = s["alpha"]
    if crit == "equivalence":
        head = f"TOST of mean {sym} within ±{100 * t['margin']:g} % of the simulated mean: p = {t['pvalue']:.3g}"
        if res == "pass":
            return f"{head} < {a:g}: the means are shown equivalent"
        if res == "fail":
            return f"{head}; a difference beyond the margin is shown (one-sided p = {t['pvalue_beyond']:.3g} < {a:g})"
        return (f"{head} ≥ {a:g}: equivalence is not shown, nor a difference beyond the margin "
                f"(one-sided p = {t['pvalue_beyond']:.3g})")
    head = f"{_TEST_NAMES[crit]} test of {sym} against the simulation: p {_pv(t)}"
    if res == "fail":
        return f"{head}: a difference is shown at α = {a:g}"
    if "pvalue_bounds" in t and t["pvalue_bounds"][0] < a:
        return f"{head}: the histogram cannot decide at α = {a:g} (the bracket straddles it); keep the samples to"\
               " decide"
    return f"{head}: no difference found at α = {a:g}, which does not show agreement"


def _fmt_pts(x: float) -> str:
    return f"{x:.1f}" if math.isfinite(x) else ("−∞" if x < 0 else "∞")


def overall_verdict(val: dict) -> str:
    """``pass``, ``fail`` or ``not shown``, with the counts behind it."""
    n = len(val["verdicts"])
    count = {k: sum(v["verdict"] == k for v in val["verdicts"]) for k in VERDICT_LABELS}
    res = val["verdict"]
    if res == "pass":
        return f"pass (all {n} criteria pass)"
    parts = [f"{count[k]} {k}" for k in ("fail", "not shown", "pass") if count[k]]
    return f"{res} ({', '.join(parts)}; {n} criteria)"


def _join(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def interpretation(val: dict) -> str | None:
    """One paragraph on what the verdict alone does not say: tests against the simulated
    distribution that disagree with it, a bias of the same sign in every group, and measured
    qualified rates that differ from the simulated ones. None when there is nothing to say."""
    obs = val.get("observations")
    if not obs:
        return None
    s = val["settings"]
    out = []
    t = obs["tests"]
    if t["disagree"]:
        by_test: dict[str, list[str]] = {}
        for d in t["differ"]:
            by_test.setdefault(d["test"], [])
            if d["group"] not in by_test[d["test"]]:
                by_test[d["test"]].append(d["group"])
        by_groups: dict[tuple, list[str]] = {}
        names = {**_TEST_NAMES, "equivalence": "TOST (beyond the margin)"}
        for k, g in by_test.items():
            by_groups.setdefault(tuple(g), []).append(names[k])
        found = [f"{_join(tests)} in {_join(list(g))}" for g, tests in by_groups.items()]
        lead = "The verdict is a pass" if val["verdict"] == "pass" else "No criterion fails"
        parts = []
        if found:
            parts.append(f"the tests against the simulated distribution show differences at α = {s['alpha']:g} "
                         f"({'; '.join(found)})")
        ne = list(dict.fromkeys(d["group"] for d in t["not_equivalent"]))
        if ne:
            parts.append(f"TOST does not show the means equivalent within ±{100 * s['equivalence_margin']:g} % "
                         f"in {_join(ne)}")
        text = f"{lead}, but {', and '.join(parts)}"
        out.append(text + ".")
    biased = [k for k, b in obs["bias"].items() if b["same_sign"]]
    for sign in (1, -1):
        keys = [k for k in biased if obs["bias"][k]["sign"] == sign]
        if not keys:
            continue
        devs = []
        for k in keys:
            d = [100 * e[index_field(k)]["deviation_rate"] for e in val["groups"].values()]
            devs.append(f"{min(d):.1f}–{max(d):.1f} %")
        ex = list(dict.fromkeys(g for k in keys for g in obs["bias"][k]["interval_excludes_simulated"]))
        means = _join([INDEX_SYMBOL[k] for k in keys])
        text = (f"In all {len(val['groups'])} groups the measured mean{'s' if len(keys) > 1 else ''} of {means} "
                f"lie{'' if len(keys) > 1 else 's'} {'above' if sign > 0 else 'below'} the simulated "
                f"{'ones' if len(keys) > 1 else 'one'} (by {_join(devs)}")
        text += f"; the t-interval excludes the simulated mean in {_join(ex)})" if ex else ")"
        out.append(text + ": a systematic offset that the simulation does not model.")
    if obs["qualified_differ"]:
        parts = []
        for g in obs["qualified_differ"]:
            e = val["groups"][g]
            c = e["qualified_vs_simulated"]
            parts.append(f"{g}: {_pct(e['qualified']['rate'])} measured against "
                         f"{_pct(c['simulated_count'] / c['simulated_n'])} simulated (Fisher's exact p = {c['pvalue']:.2g})")
        out.append("The measured qualified rate differs from the simulated one in " + "; ".join(parts) + ".")
    return " ".join(out) or None


def validation_summary(val: dict) -> Summary:
    """Per-group comparison, then one line per verdict, then the overall verdict."""
    sim = val["simulation"]
    rows = []
    for g, e in val["groups"].items():
        for key in INDEXES:
            v = e[index_field(key)]
            m = v["measured"]
            dec = (f"{v['decline_measured_pct']:.1f}/{v['decline_simulated_pct']:.1f}"
                   if "decline_measured_pct" in v else "—")
            q = e["qualified"]
            qual = (f"{100 * q['rate']:.1f} ({100 * q['bounds'][0]:.1f}–{100 * q['bounds'][1]:.1f})"
                    if key == "max_gap" else "")
            rows.append((g, INDEX_SYMBOL[key], str(e["n"]),
                         f"{m['mean']:.4f} ({m['mean_ci'][0]:.4f}–{m['mean_ci'][1]:.4f})",
                         f"{v['simulated']['mean']:.4f}", f"{100 * v['deviation_rate']:.1f}", dec, qual))
    n_groups = len(val["groups"])
    blocks = [
        f"{val['measurements']['dockings']} measured dockings in {n_groups} groups; simulation: "
        f"{sim['samples']:,} rotors, seed {sim['seed']} ({'run now' if sim['source'] == 'run' else sim['source']})",
        "",
        Table(("group", "index", "n", "measured mean (CI) mm", "simulated", "dev.%", "decl. exp/sim %",
               f"qualified % (CP {_conf(val)} 1-sided)"), rows, align=("<", "<", ">", ">", ">", ">", ">", ">")),
        "",
        *(f"{VERDICT_LABELS[v['verdict']]:<9}  {v['criterion']:<11} {v['group']:<5} {verdict_text(v, val)}"
          for v in val["verdicts"]),
        "",
        *([textwrap.fill("Note: " + note, 110), ""] if (note := interpretation(val)) else []),
        *([textwrap.fill("Note: " + note, 110), ""] if (note := streamed_note(val)) else []),
        "VERDICT: " + overall_verdict(val),
    ]
    return Summary(f"{val['study']['title']}: validation against {val['measurements']['file']}", blocks)
