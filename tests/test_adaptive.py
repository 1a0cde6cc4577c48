"""The adaptive number of rotors (JCGM 101:2008 7.9, methods §6.6): J, M, δ, the stopping rules,
bit-identity with a fixed run of h·M rotors, the cap, the configuration and the command line."""

import json
import math
from fractions import Fraction

import numpy as np
import pytest
import tomli_w
from scipy import stats

from tolerance.analysis.accuracy import run_study
from tolerance.analysis.adaptive import (
    AdaptivePlan,
    Stabilisation,
    block_size,
    coverage_trials,
    numerical_tolerance,
    run_adaptive,
)
from tolerance.cli import main
from tolerance.errors import StudyFileError
from tolerance.report.accuracy import build_context
from tolerance.results.distributions import distributions_bytes
from tolerance.results.run_folder import load_run
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.random import RNG_BLOCK
from tolerance.study.schema import read_toml
from tolerance.study.study_file import load_study

from .conftest import RIG_FILE, STUDY_FILE

TWO_MODES = '["none","II-2"]'


# --------------------------------------------------------------------------- J, M and δ


@pytest.mark.parametrize(("p", "j"), [(0.95, 2000), (0.99, 10_000), (0.9973, 37_038), (0.999, 100_000), (0.5, 200)])
def test_j_is_the_smallest_integer_at_least_100_over_1_minus_p(p, j):
    assert coverage_trials(p) == j
    q = Fraction(str(p))  # the clause's inequality, checked on exact decimals
    assert j * (1 - q) >= 100 > (j - 1) * (1 - q)


@pytest.mark.parametrize(("p", "requested", "m"), [
    (0.95, None, 3 * RNG_BLOCK),     # max(2000, 10^4) = 10^4 → 12,288
    (0.99, None, 3 * RNG_BLOCK),     # max(10^4, 10^4)
    (0.9973, None, 10 * RNG_BLOCK),  # 37,038 → 40,960
    (0.999, None, 25 * RNG_BLOCK),   # 100,000 → 102,400
    (0.95, 5000, 2 * RNG_BLOCK),
    (0.95, RNG_BLOCK, RNG_BLOCK),
])
def test_m_is_max_of_j_and_10000_rounded_up_to_whole_random_blocks(p, requested, m):
    got = block_size(p, requested)
    want = max(coverage_trials(p), 10**4) if requested is None else requested
    assert got == m and got % RNG_BLOCK == 0 and got - RNG_BLOCK < want <= got


@pytest.mark.parametrize(("u", "n_dig", "delta"), [
    (0.0252, 2, 0.0005), (0.028, 2, 0.0005), (0.0044, 2, 0.00005), (0.0999, 2, 0.005), (1.0, 2, 0.05),
    (35.0, 1, 5.0), (123.4, 3, 0.5), (0.0, 2, 0.0),
])
def test_numerical_tolerance_from_significant_digits(u, n_dig, delta):
    assert numerical_tolerance(u, n_dig) == delta


def test_numerical_tolerance_is_half_a_unit_of_the_last_digit():
    """u rounded to n_dig digits is c·2δ with c of exactly n_dig digits, within δ of u (7.9.2)."""
    rng = np.random.default_rng(5)
    for u in 10.0 ** rng.uniform(-8, 6, 300):
        for n_dig in (1, 2, 3):
            d = numerical_tolerance(u, n_dig)
            c = round(Fraction(u) / (2 * Fraction(d)))
            assert 10 ** (n_dig - 1) <= c <= 10**n_dig
            assert abs(Fraction(u) - c * 2 * Fraction(d)) <= Fraction(d)


# --------------------------------------------------------------------------- the running check


def _plan(m=RNG_BLOCK, n_dig=2, blocks=50, half_width=None, threshold=0.0):
    return AdaptivePlan(significant_digits=n_dig, coverage=0.95, trials_j=2000, block_rotors=m, max_blocks=blocks,
                        max_samples=blocks * m, qualified_half_width=half_width, upper_limit="percentile",
                        threshold=threshold)


def _normal_blocks(seed=1, m=RNG_BLOCK):
    """simulate(first, last) of a synthetic model: max(Δ) ~ N(0, 1), σ(Δ) ~ N(5, 2), one seed per random block."""
    def simulate(first, last):
        x = np.concatenate([np.random.default_rng([seed, b]).standard_normal((RNG_BLOCK, 2))
                            for b in range(first, last)])
        return {"a": {"max_gap": x[:, 0], "std_gap": 5 + 2 * x[:, 1], "in_limits": np.ones(len(x), bool)}}
    return simulate


def test_block_statistics_against_direct_computation():
    plan = _plan(threshold=0.5)
    sim = _normal_blocks()
    state = Stabilisation(plan, ["a"])
    blocks = [sim(b, b + 1)["a"] for b in range(5)]
    for b in blocks:
        state.add({"a": b})
    for index in ("max_gap", "std_gap"):
        x = np.stack([b[index] for b in blocks])
        per_block = np.column_stack([x.mean(1), x.std(1, ddof=1), np.percentile(x, 2.5, axis=1),
                                     np.percentile(x, 97.5, axis=1)])
        two_s = 2 * per_block.std(0, ddof=1) / math.sqrt(5)  # the SD of the average of h values
        got = state.two_s("a", index)
        np.testing.assert_allclose([got[q] for q in ("mean", "std", "low", "high")], two_s, rtol=1e-10)
        assert state.pooled_std("a", index) == pytest.approx(x.ravel().std(ddof=1), rel=1e-12)
    # Wilson's score interval in closed form
    n, k = 5 * RNG_BLOCK, int(sum(np.count_nonzero(b["max_gap"] <= 0.5) for b in blocks))
    z, ph = stats.norm.ppf(0.975), k / n
    hw = z / (1 + z * z / n) * math.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n))
    assert state.half_width("a") == pytest.approx(hw, rel=1e-12)


def test_synthetic_run_stops_at_the_first_block_where_every_2s_is_within_delta():
    plan = _plan(n_dig=2)
    per_rotor, rec, simulated = run_adaptive(_normal_blocks(), plan, ["a"])
    assert simulated == rec.blocks
    assert not rec.capped and rec.stopped_by == "tolerances" and rec.limiting == ["numerical_tolerance"]
    assert rec.samples == rec.blocks * plan.block_rotors == len(per_rotor["a"]["max_gap"])
    # independently: the first h ≥ 2 at which 2·s ≤ δ for all eight quantities
    sim = _normal_blocks()
    rows = {i: [] for i in ("max_gap", "std_gap")}
    data = {i: [] for i in rows}
    for h in range(1, plan.max_blocks + 1):
        b = sim(h - 1, h)["a"]
        ok = h >= 2
        for i in rows:
            x = b[i]
            data[i].append(x)
            rows[i].append([x.mean(), x.std(ddof=1), *np.percentile(x, [2.5, 97.5])])
            if h >= 2:
                v = np.array(rows[i])
                delta = numerical_tolerance(np.concatenate(data[i]).std(ddof=1), 2)
                ok = ok and bool(np.all(2 * v.std(0, ddof=1) / math.sqrt(h) <= delta))
        if ok:
            break
    assert rec.blocks == h > 2
    np.testing.assert_array_equal(per_rotor["a"]["max_gap"], np.concatenate(data["max_gap"]))


def test_cap_stops_a_synthetic_run_and_says_so():
    plan = _plan(n_dig=3, blocks=3)
    seen = []
    _, rec, _ = run_adaptive(_normal_blocks(), plan, ["a"], on_block=seen.append)
    assert rec.capped and rec.stopped_by == "max_samples" and rec.limiting is None
    assert rec.blocks == 3 and [c.block for c in seen] == [1, 2, 3] and seen[0].worst_ratio is None
    assert rec.worst["ratio"] > 1 and not all(rec.modes["a"][k]["met"] for k in ("max_gap_mm", "std_gap_mm"))
    assert rec.to_dict()["capped"] is True


@pytest.mark.parametrize("ahead", [2, 3, 5])
def test_blocks_asked_for_ahead_change_nothing_but_the_surplus(ahead):
    """Asking for several adaptive blocks at once (one per worker) stops at the same block with the
    same record and rotors; at most ahead − 1 surplus blocks are simulated and dropped."""
    plan = _plan(n_dig=2)
    one, rec1, _ = run_adaptive(_normal_blocks(), plan, ["a"])
    calls = []
    sim = _normal_blocks()

    def counted(first, last):
        calls.append((first, last))
        return sim(first, last)

    seen = []
    many, rec, simulated = run_adaptive(counted, plan, ["a"], ahead=ahead, on_block=seen.append)
    assert rec.to_dict() == rec1.to_dict()
    for k in one["a"]:
        np.testing.assert_array_equal(many["a"][k], one["a"][k])
    assert [c.block for c in seen] == list(range(1, rec.blocks + 1))
    assert rec.blocks <= simulated < rec.blocks + ahead and simulated == -(-rec.blocks // ahead) * ahead
    step = plan.blocks_per_step
    assert calls == [(i * step, (i + ahead) * step) for i in range(0, simulated, ahead)]


# --------------------------------------------------------------------------- the docking study


def _study(tmp_path, samples="auto", **adaptive):
    """The paper study with two modes, its rig by absolute path, samples and [adaptive] as given."""
    raw = read_toml(STUDY_FILE)
    raw["study"]["rig"] = str(RIG_FILE)
    raw["study"]["samples"] = samples
    raw["compensation"]["modes"] = ["none", "II-2"]
    raw["output"]["samples_format"] = "none"
    if adaptive:
        raw["adaptive"] = adaptive
    path = tmp_path / "study.toml"
    path.write_text(tomli_w.dumps(raw), encoding="utf-8")
    return path


def test_adaptive_result_is_bit_identical_to_a_fixed_run_of_h_m_rotors(tmp_path):
    study = load_study(_study(tmp_path, significant_digits=1))
    auto = run_study(study, keep_samples=True, execution=ExecutionOptions(chunk_size=5000))
    rec = auto.adaptive
    assert not rec.capped and rec.blocks >= 2 and rec.block_rotors == 3 * RNG_BLOCK
    assert auto.n_samples == rec.samples == rec.blocks * rec.block_rotors
    fixed = run_study(study, samples=rec.samples, keep_samples=True)
    assert fixed.adaptive is None and fixed.to_dict()["adaptive"] is None
    for mode, v in fixed.per_rotor.items():
        for key, x in v.items():
            np.testing.assert_array_equal(auto.per_rotor[mode][key], x)
    a, f = auto.to_dict(), fixed.to_dict()
    assert json.dumps(a["modes"]) == json.dumps(f["modes"]) and a["samples"] == f["samples"]
    # the same second pass over the same rotors: the same values kept, a few of the 2·modes·n there are
    kept = auto.provenance["second_pass"]["kept_values"]
    assert kept == fixed.provenance["second_pass"]["kept_values"] and 0 < kept < 0.05 * 4 * rec.samples
    # and so is the distribution data of its figures (distributions.json.gz)
    assert distributions_bytes(auto.distributions, rec.samples) == distributions_bytes(fixed.distributions, rec.samples)
    # the recorded tolerances are those of the final statistics: δ from u(y) of all h·M rotors
    for mode, st in auto.statistics.items():
        assert rec.modes[mode]["max_gap_mm"]["u"] == pytest.approx(st.max_gap.std, rel=1e-12)
        assert rec.modes[mode]["max_gap_mm"]["delta"] == numerical_tolerance(st.max_gap.std, 1)


@pytest.mark.slow  # processes of their own (two workers): .ci/run runs it
def test_adaptive_run_on_two_workers_is_bit_identical_and_records_the_lookahead(tmp_path):
    """Two worker processes simulate two adaptive blocks at a time: the same rotors, statistics and
    record as one process; the surplus block is recorded, not used."""
    study = load_study(_study(tmp_path, significant_digits=1))
    one = run_study(study, keep_samples=True)
    two = run_study(study, keep_samples=True, execution=ExecutionOptions(workers=2))
    assert one.to_dict()["adaptive"] == two.to_dict()["adaptive"]
    assert json.dumps(one.to_dict()["modes"]) == json.dumps(two.to_dict()["modes"])
    for mode, v in one.per_rotor.items():
        for key, x in v.items():
            np.testing.assert_array_equal(two.per_rotor[mode][key], x)
    assert one.provenance["adaptive_lookahead"] == {"ahead": 1, "blocks_simulated": one.adaptive.blocks}
    look = two.provenance["adaptive_lookahead"]
    assert look["ahead"] == 2 and look["blocks_simulated"] == -(-one.adaptive.blocks // 2) * 2
    assert two.provenance["chunk_size"] == one.adaptive.block_rotors


def test_qualified_half_width_rule_keeps_the_run_going(tmp_path):
    target = 0.005
    study = load_study(_study(tmp_path, significant_digits=1, qualified_half_width=target))
    res = run_study(study, keep_samples=True)
    rec, m = res.adaptive, res.adaptive.block_rotors
    assert rec.limiting == ["qualified_half_width"] and not rec.capped
    z = stats.norm.ppf(0.5 + study.confidence / 2)

    def wilson(n):  # closed form, over the first n rotors of mode none (qualified rate ≈ 0.56: the widest)
        k = int(np.count_nonzero(res.per_rotor["none"]["max_gap"][:n] <= study.threshold))
        p = k / n
        return z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))

    assert wilson(rec.samples) <= target < wilson(rec.samples - m)
    assert rec.modes["none"]["qualified_rate"]["half_width"] == pytest.approx(wilson(rec.samples), rel=1e-9)
    lo, hi = res.statistics["none"].qualified_rate_ci
    assert (hi - lo) / 2 <= target


def test_cap_stops_the_study_with_a_flag(tmp_path):
    res = run_study(load_study(_study(tmp_path, max_samples=30_000)))
    rec = res.adaptive
    assert rec.capped and rec.blocks == 2 and res.n_samples == 2 * 3 * RNG_BLOCK
    assert res.to_dict()["adaptive"]["stopped_by"] == "max_samples"


@pytest.mark.parametrize(("adaptive", "field", "words"), [
    ({"significant_digits": 0}, "adaptive.significant_digits", "must be ≥ 1 and ≤ 6; got 0"),
    ({"significant_digits": "2"}, "adaptive.significant_digits", "must be a whole number"),
    ({"qualified_half_width": 0.5}, "adaptive.qualified_half_width", "must be > 0 and < 0.5; got 0.5"),
    ({"max_samples": 1.5e6}, "adaptive.max_samples", "must be a whole number"),
    ({"block_rotors": 0}, "adaptive.block_rotors", "must be ≥ 2"),
    ({"max_rotors": 10}, "adaptive.max_rotors", "unknown key"),
])
def test_bad_adaptive_table_is_one_line(tmp_path, adaptive, field, words):
    with pytest.raises(StudyFileError) as exc:
        load_study(_study(tmp_path, **adaptive))
    text = str(exc.value)
    assert "\n" not in text and f"study.toml: {field}: " in text and words in text


@pytest.mark.parametrize("samples", ["lots", 1, 2.5, True])
def test_bad_samples_names_auto(tmp_path, samples):
    with pytest.raises(StudyFileError, match=r'study\.samples: must be (a whole number \(an integer\) )?≥ 2 and '
                                             r'≤ 10_000_000_000, or "auto"; got'):
        load_study(_study(tmp_path, samples=samples))


@pytest.mark.parametrize(("sets", "field", "words"), [
    (["adaptive.max_samples=20000"], "adaptive.max_samples", "must be ≥ 2 adaptive blocks of M = 12,288"),
    (["adaptive.block_rotors=1000"], "adaptive.block_rotors", "must be ≥ J = 2,000"),
    (["study.confidence=0.99", "adaptive.block_rotors=9000"], "adaptive.block_rotors", "must be ≥ J = 10,000"),
])
def test_rules_that_need_the_confidence_are_one_line_errors_naming_the_set_option(tmp_path, capsys, sets, field,
                                                                                   words):
    argv = ["run", str(_study(tmp_path, samples=5000)), "-o", str(tmp_path / "out"), "--samples", "auto", "-q",
            "--no-report"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"--set {sets[-1]}: {field}: {words}" in err
    assert not (tmp_path / "out").exists()


def test_cli_samples_auto_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "auto", "--set", "adaptive.significant_digits=1",
                 "--set", f"compensation.modes={TWO_MODES}", "--set", 'output.samples_format="none"',
                 "--no-report", "--progress"]) == 0
    captured = capsys.readouterr()
    assert "adaptive (JCGM 101:2008 7.9, n_dig = 1" in captured.out and "stopped when every rule held" in captured.out
    assert "warning" not in captured.err
    res = json.loads((out / "results.json").read_text(encoding="utf-8"))
    a = res["adaptive"]
    assert res["samples"] == a["samples"] == a["blocks"] * a["block_rotors"] and not a["capped"]
    assert a["rule"]["significant_digits"] == 1 and a["rule"]["J"] == 2000 and len(a["history"]) == a["blocks"]
    for m in res["modes"]:
        for key in ("max_gap_mm", "std_gap_mm"):
            e = a["modes"][m][key]
            assert e["met"] and all(t <= e["delta"] for t in e["two_s"].values())
    resolved = read_toml(out / "study.toml")
    assert resolved["study"]["samples"] == a["samples"]  # re-running it is a fixed run of the same rotors
    ctx = build_context(load_run(out))
    assert "JCGM 101:2008 7.9" in ctx["adaptive_note"] and f"{a['samples']:,} rotors" in ctx["adaptive_note"]
    assert not ctx["adaptive_capped"]
    _check_convergence_figure(out, a)


def _check_convergence_figure(out, a):
    """The report's convergence figure: drawn from results.json, its labels clear, its last point the record's."""
    from tolerance.report import figures as F
    from tolerance.report.accuracy import make_figures

    from .label_checks import label_problems

    run = load_run(out)
    figs = {name: (title, caption) for name, title, caption, _ in make_figures(run)}
    assert "adaptive.svg" in figs and "JCGM 101:2008 7.9" in figs["adaptive.svg"][1]
    fig = F.adaptive_convergence(run.results)
    assert label_problems(fig) == []
    line = fig.axes[0].get_lines()[0]
    assert list(line.get_xdata()) == [h["samples"] for h in a["history"]]
    last = line.get_ydata()[-1]
    assert (last > 1) if a["capped"] else (last <= 1)
    assert last == pytest.approx(a["worst"]["ratio"], rel=1e-15)


def test_cli_cap_is_loud(tmp_path, capsys):
    out = tmp_path / "capped"
    assert main(["run", str(_study(tmp_path, samples=1000)), "-o", str(out), "--samples", "auto",
                 "--set", "adaptive.max_samples=24576", "--no-report", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "warning: the adaptive run stopped at its cap, adaptive.max_samples = 24,576" in captured.err
    assert "STOPPED AT THE CAP" in captured.out
    res = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert res["adaptive"]["capped"] is True and res["adaptive"]["stopped_by"] == "max_samples"
    ctx = build_context(load_run(out))
    assert ctx["adaptive_capped"] and "Warning: the adaptive run stopped at its cap" in ctx["adaptive_note"]
    assert any("stopped at its cap" in line for line in ctx["conclusion"])
    _check_convergence_figure(out, res["adaptive"])


def test_samples_auto_in_the_study_file_and_a_bad_cli_value(tmp_path, capsys):
    study = load_study(_study(tmp_path, significant_digits=1))
    assert study.auto and study.samples == "auto"
    with pytest.raises(SystemExit) as info:
        main(["run", str(STUDY_FILE), "--samples", "automatic"])
    assert info.value.code == 2
    assert "argument --samples: must be a whole number ≥ 2 and ≤ 10_000_000_000, or auto" in capsys.readouterr().err


def test_an_adaptive_run_writes_its_samples_file_once(tmp_path, monkeypatch):
    """The rotors go to the block-by-block writer; the folder writer must not write them again."""
    import pandas as pd

    import tolerance.results.run_folder as run_folder

    def twice(*a, **k):
        raise AssertionError("the samples file was written a second time")

    monkeypatch.setattr(run_folder, "write_samples", twice)
    out = tmp_path / "r"
    study = _study(tmp_path, significant_digits=1)
    assert main(["run", str(study), "-o", str(out), "--keep-samples", "--no-report", "-q"]) == 0
    res = json.loads((out / "results.json").read_text())
    frame = pd.read_parquet(out / "samples.parquet")
    assert len(frame) == res["samples"] and frame["rotor"].tolist() == list(range(res["samples"]))
