"""Validation against a run without per-rotor samples: Welch and TOST from the streamed moments, KS
bracketed by the fine histogram (methods §9.4), checked against scipy and statsmodels on the samples."""

import json

import numpy as np
import pytest
from scipy import stats

from tolerance.analysis.validation.streamed import (
    ks_bounds,
    ks_from_counts,
    tost_from_moments,
    welch_from_moments,
)
from tolerance.analysis.validation.tests import two_sample_tests
from tolerance.cli import main
from tolerance.results.distributions import SeriesCounts
from tolerance.statistics.block_summary import MANTISSA_BITS, bin_of

from .conftest import ROOT, STUDY_FILE

BENCH = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"


def _counts(y) -> SeriesCounts:
    """The fine histogram of ``y`` as a run folder holds it."""
    bins, counts = np.unique(bin_of(y), return_counts=True)
    y = np.asarray(y)
    return SeriesCounts(len(y), float(y.min()), float(y.max()), float("nan"), (0, 0.0, 0.0), bins.astype(np.int64),
                        counts.astype(np.int64), MANTISSA_BITS)


def _samples(seed, n=40, m=30_000, shift=0.0, coarse=False):
    rng = np.random.default_rng(seed)
    y = rng.lognormal(-3.6, 0.5, m)
    if coarse:  # many ties: values on a grid of 2 µm, so that whole bins hold one repeated value
        y = np.round(y, 3)
    x = rng.lognormal(-3.6 + shift, 0.5, n)
    return x, y


@pytest.mark.parametrize("seed,shift,coarse", [(1, 0.0, False), (2, 0.3, False), (3, -0.2, True), (4, 3.0, False),
                                               (5, 0.0, True)])
def test_ks_bracket_holds_scipy_statistic_and_p_value(seed, shift, coarse):
    x, y = _samples(seed, shift=shift, coarse=coarse)
    if seed == 5:  # measured values exactly on simulated ones and beyond both ends
        x = np.concatenate([x[:30], y[:5], [y.min() / 2, y.max() * 2]])
    if shift == 3.0:  # every measured value above every simulated one
        x = x + y.max()
    c = _counts(y)
    lo, hi = ks_bounds(x, c)
    ref = stats.ks_2samp(x, y, method="asymp")
    assert lo <= ref.statistic <= hi
    # the bracket is no wider than the largest bin's share of the rotors
    assert hi - lo <= c.counts.max() / c.n + 1e-15
    t = ks_from_counts(x, c)
    p_lo, p_hi = t["pvalue_bounds"]
    assert p_lo <= ref.pvalue <= p_hi and t["pvalue"] == p_hi
    if shift == 3.0:  # D = 1 exactly
        assert lo == hi == 1.0


def test_ks_bracket_is_exact_when_every_bin_holds_one_value():
    """One simulated value per bin, every measured value inside a bin: D is known to 1/M."""
    rng = np.random.default_rng(7)
    y = np.unique(rng.uniform(1.0, 2.0, 2000))
    y = y[np.concatenate([[True], np.diff(bin_of(y)) > 0])]  # one value per bin
    x = rng.uniform(1.2, 1.8, 25)
    lo, hi = ks_bounds(x, _counts(y))
    d = stats.ks_2samp(x, y).statistic
    assert lo <= d <= hi and hi - lo <= 1 / len(y) + 1e-15


@pytest.mark.parametrize("seed,shift", [(11, 0.0), (12, 0.15), (13, -0.3)])
def test_welch_and_tost_from_moments_equal_the_tests_on_the_samples(seed, shift):
    x, y = _samples(seed, shift=shift)
    on_samples = two_sample_tests(x, y, 0.2)  # scipy ttest_ind, statsmodels ttost_ind
    mean, sd, n = float(np.mean(y)), float(np.std(y, ddof=1)), len(y)
    w = welch_from_moments(x, mean, sd, n)
    e = tost_from_moments(x, mean, sd, n, 0.2)
    for key in ("statistic", "pvalue", "df"):
        assert w[key] == pytest.approx(on_samples["welch"][key], rel=1e-11)
    for key in ("pvalue", "t_lower", "t_upper", "df", "pvalue_beyond", "low_mm", "high_mm"):
        assert e[key] == pytest.approx(on_samples["equivalence"][key], rel=1e-11)
    assert e["margin"] == 0.2


def _validate(tmp_path, sim, name, *extra):
    out = tmp_path / name
    code = main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(sim), "-o", str(out),
                 "--no-report", *extra])
    return code, out


def _criteria(tmp_path, criteria: str):
    """The study with its criteria replaced (and its rig path made absolute)."""
    text = STUDY_FILE.read_text()
    text = text.replace('rig = "../data/rigs/zhou2022.toml"', f'rig = "{ROOT / "data" / "rigs" / "zhou2022.toml"}"')
    text = text.replace('criteria = ["deviation", "decline", "qualified"]', f"criteria = {criteria}")
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


def test_validating_a_run_without_samples_computes_the_tests_from_its_streamed_statistics(tmp_path, capsys):
    from tolerance.report.validation import validation_context

    kept, none = tmp_path / "kept", tmp_path / "none"
    for folder, flag in ((kept, "--keep-samples"), (none, "--no-keep-samples")):
        assert main(["run", str(STUDY_FILE), "--samples", "12000", flag, "-o", str(folder), "--no-report", "-q"]) == 0
    capsys.readouterr()
    code, out = _validate(tmp_path, none, "v-none")
    assert code == 0
    printed = " ".join(capsys.readouterr().out.split())
    code, out2 = _validate(tmp_path, kept, "v-kept", "-q")
    assert code == 0
    a = json.loads((out / "validation.json").read_text())
    b = json.loads((out2 / "validation.json").read_text())
    assert a["simulation"]["has_samples"] is False
    for g in a["groups"]:
        for key in ("max_gap_mm", "std_gap_mm"):
            ta, tb = a["groups"][g][key]["tests"], b["groups"][g][key]["tests"]
            assert a["groups"][g][key]["tests_from"] == "streamed statistics"
            assert b["groups"][g][key]["tests_from"] == "samples"
            assert set(ta) == {"ks", "welch", "equivalence"}  # Anderson–Darling needs the samples
            lo, hi = ta["ks"]["statistic_bounds"]
            assert lo <= tb["ks"]["statistic"] <= hi
            assert ta["ks"]["pvalue_bounds"][0] <= tb["ks"]["pvalue"] <= ta["ks"]["pvalue_bounds"][1]
            for t, fields in (("welch", ("statistic", "pvalue", "df")), ("equivalence", ("pvalue", "pvalue_beyond"))):
                for f in fields:
                    assert ta[t][f] == pytest.approx(tb[t][f], rel=1e-9)
    assert a["observations"]["tests"]["differ"]  # the bench data differ from the simulation in some groups
    assert "kept no per-rotor samples" in printed and "Anderson–Darling was not computed" in printed
    ctx = validation_context(a, [])
    table = next(t for t in ctx["tables"] if t["caption"].startswith("p-values"))
    assert "Anderson–Darling was not computed" in table["note"]
    assert all(row[2] == "—" and row[6] == "—" for row in table["rows"])  # AD columns
    assert "kept no per-rotor samples" not in " ".join(t["note"] for t in validation_context(b, [])["tables"])


def test_criteria_against_a_run_without_samples(tmp_path, capsys):
    """ks, welch and equivalence can be decided without samples; anderson cannot, nor ks without usable
    distribution data or for a run of 10,000 rotors or fewer (where scipy's KS p-value is the exact one):
    a one-line error naming the criterion, the folder and why, before anything is computed."""
    none = tmp_path / "none"
    assert main(["run", str(STUDY_FILE), "--samples", "12000", "--no-keep-samples", "-o", str(none), "--no-report",
                 "-q"]) == 0
    capsys.readouterr()
    study = _criteria(tmp_path, '["deviation", "ks", "welch", "equivalence"]')
    out = tmp_path / "v"
    assert main(["validate", str(study), "--measurements", str(BENCH), "--simulation", str(none), "-o", str(out),
                 "--no-report", "-q"]) == 0
    v = json.loads((out / "validation.json").read_text())
    assert {d["criterion"] for d in v["verdicts"]} == {"deviation", "ks", "welch", "equivalence"}
    assert set(v["simulation"]["tests_not_computed"]) == {"anderson"}
    ks = [d for d in v["verdicts"] if d["criterion"] == "ks"]
    for d in ks:  # a KS verdict compares the upper end of the p bracket with α
        t = v["groups"][d["group"]][d["index"] + "_mm"]["tests"]["ks"]
        assert d["value"] == t["pvalue"] == t["pvalue_bounds"][1] and d["pvalue_bounds"] == t["pvalue_bounds"]
        assert d["verdict"] == ("fail" if t["pvalue_bounds"][1] < 0.05 else "not shown")
    capsys.readouterr()

    def refused(study, sim, name):
        assert main(["validate", str(study), "--measurements", str(BENCH), "--simulation", str(sim), "-o",
                     str(tmp_path / name), "--no-report", "-q"]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(sim) in err[0] and "--keep-samples" in err[0]
        assert not (tmp_path / name).exists()
        return err[0]

    err = refused(_criteria(tmp_path, '["deviation", "anderson"]'), none, "v2")
    assert "criterion 'anderson' cannot be decided" in err and "pooled ranks" in err
    small = tmp_path / "small"
    assert main(["run", str(STUDY_FILE), "--samples", "3000", "--no-keep-samples", "-o", str(small), "--no-report",
                 "-q"]) == 0
    capsys.readouterr()
    ks_study = _criteria(tmp_path, '["deviation", "ks"]')
    assert "3,000 rotors, and at 10,000 or fewer" in refused(ks_study, small, "v3")
    # a run folder without distributions.json.gz (written before the file existed): no KS either
    (none / "distributions.json.gz").unlink()
    assert "no distributions.json.gz" in refused(ks_study, none, "v4")
    out = tmp_path / "v5"
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(none), "-o", str(out),
                 "--no-report"]) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "Kolmogorov–Smirnov was not computed: the folder has no distributions.json.gz" in printed
    assert "Anderson–Darling was not computed" in printed
    v = json.loads((out / "validation.json").read_text())
    assert all(set(e["max_gap_mm"]["tests"]) == {"welch", "equivalence"} for e in v["groups"].values())
    # an unreadable one does not stop a validation that needs no KS, and a ks criterion names the problem
    (none / "distributions.json.gz").write_bytes(b"not gzip")
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(none), "-o",
                 str(tmp_path / "v6"), "--no-report", "-q"]) == 0
    capsys.readouterr()
    assert "distribution data cannot be used" in refused(ks_study, none, "v7")


def test_a_validation_written_before_the_streamed_tests_still_says_they_are_missing(tmp_path, capsys):
    """validation.json of an earlier version (no samples, no tests at all): the console and the report say
    that the tests were not computed."""
    from tolerance.report.validation import validation_context
    from tolerance.summaries.validation import streamed_note

    none = tmp_path / "none"
    assert main(["run", str(STUDY_FILE), "--samples", "12000", "--no-keep-samples", "-o", str(none), "--no-report",
                 "-q"]) == 0
    code, out = _validate(tmp_path, none, "v", "-q")
    assert code == 0
    v = json.loads((out / "validation.json").read_text())
    for e in v["groups"].values():
        for key in ("max_gap_mm", "std_gap_mm"):
            del e[key]["tests"], e[key]["tests_from"]
    del v["simulation"]["tests_not_computed"]
    note = streamed_note(v)
    assert note and "were not computed" in note and "--keep-samples" in note
    assert note[1:] in " ".join(t["note"] for t in validation_context(v, [])["tables"])


def test_ks_bracket_uses_the_exact_left_limits_at_bin_edges():
    """A measured value on the upper edge of the only occupied bin: G just below it is 1 and F is 0, so D = 1
    exactly, which the bracket knows."""
    y = np.array([1.0, 1.0])
    upper = _counts(y).edges()[1][0]
    lo, hi = ks_bounds(np.array([upper]), _counts(y))
    assert lo == hi == 1.0 == stats.ks_2samp([upper], y).statistic


def test_the_validation_table_says_where_the_tests_came_from(tmp_path, capsys):
    import pandas as pd

    none = tmp_path / "none"
    assert main(["run", str(STUDY_FILE), "--samples", "12000", "--no-keep-samples", "-o", str(none), "--no-report",
                 "-q"]) == 0
    code, out = _validate(tmp_path, none, "v", "-q")
    assert code == 0
    table = pd.read_csv(out / "validation_table.csv")
    v = json.loads((out / "validation.json").read_text())
    assert set(table["tests_from"]) == {"streamed statistics"}
    assert "anderson_p" not in table.columns
    row = table[(table["group"] == "none") & (table["index"] == "max_gap")].iloc[0]
    ks = v["groups"]["none"]["max_gap_mm"]["tests"]["ks"]
    assert (row["ks_p_low"], row["ks_p"]) == pytest.approx(tuple(ks["pvalue_bounds"]), rel=1e-5)  # CSV precision


def test_a_ks_bracket_that_straddles_alpha_is_said_to_be_undecided():
    from tolerance.analysis.validation.criteria import difference_shown
    from tolerance.summaries.validation import verdict_text

    t = {"statistic": 0.2, "statistic_bounds": [0.2, 0.21], "pvalue": 0.06, "pvalue_bounds": [0.04, 0.06]}
    assert not difference_shown("ks", t, 0.05)  # the upper end is not below α: no difference claimed
    val = {"settings": {"alpha": 0.05, "confidence": 0.95}, "threshold_mm": 0.08,
           "groups": {"I": {"max_gap_mm": {"tests": {"ks": t}}}}}
    v = {"criterion": "ks", "group": "I", "index": "max_gap", "verdict": "not shown", "value": 0.06, "limit": 0.05}
    text = verdict_text(v, val)
    assert "in [0.04, 0.06]" in text and "cannot decide at α = 0.05" in text
    t2 = {**t, "pvalue": 0.2, "pvalue_bounds": [0.1, 0.2]}
    val["groups"]["I"]["max_gap_mm"]["tests"]["ks"] = t2
    assert "no difference found" in verdict_text({**v, "value": 0.2}, val)
