"""Streaming statistics (methods §7.8): per-block summaries, their merge, the exact percentiles of the
second pass, against independent references (numpy percentiles, mean and std, scipy skew/kurtosis and
quantile_test on the same arrays), and invariance under chunking, merge order and workers."""

import json
import random

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from tolerance.analysis.accuracy import run_study
from tolerance.cli import main
from tolerance.results.run_folder import load_run
from tolerance.results.samples_writer import SamplesWriter
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.monte_carlo import monte_carlo, summarise_run
from tolerance.simulation.random import RNG_BLOCK
from tolerance.statistics.block_summary import (
    bin_of,
    log_moments,
    merge,
    merge_selected,
    select,
    summarise,
)
from tolerance.statistics.indexes import mode_statistics
from tolerance.statistics.streaming import (
    interpolate,
    percentile_ranks,
    rank_windows,
    summary_statistics,
)

from .conftest import STUDY_FILE

MOMENTS = ("mean", "mean_ci", "std", "skewness", "excess_kurtosis", "decline_mean_pct", "ppu_normal")


def _fake_run(n, seed=0, ties=False):
    """Per-rotor results of two modes, lognormal like the gaps (with many equal values if ``ties``)."""
    rng = np.random.default_rng(seed)
    res = {}
    for name, scale in (("none", 0.08), ("II-2", 0.026)):
        mx = scale * rng.lognormal(0.0, 0.3, n)
        sd = 0.3 * scale * rng.lognormal(0.0, 0.25, n)
        if ties:
            mx, sd = np.round(mx, 3), np.round(sd, 4)
        res[name] = (mx, sd, rng.random(n) > 0.01)
    return res


def _chunks(res, n, per_blocks):
    for lo in range(0, n, per_blocks * RNG_BLOCK):
        hi = min(n, lo + per_blocks * RNG_BLOCK)
        yield lo, {k: tuple(a[lo:hi] for a in v) for k, v in res.items()}


def _stream_stats(res, n, per_blocks, threshold, confidence=0.95, upper_limit="percentile", shuffle=None):
    parts = [summarise(lo, r, threshold) for lo, r in _chunks(res, n, per_blocks)]
    if shuffle is not None:
        random.Random(shuffle).shuffle(parts)
    summary = merge(iter(parts))
    windows = rank_windows(summary, confidence, upper_limit)
    selected = merge_selected(select(r, windows) for _, r in _chunks(res, n, per_blocks))
    return summary, summary_statistics(summary, windows, selected, confidence=confidence, upper_limit=upper_limit)


def _compare(new, old, rtol=1e-12, moments=MOMENTS):
    """Moment-derived values within rtol relative, everything else exactly."""
    for mode in old:
        a, b = new[mode].to_dict(), old[mode].to_dict()

        def walk(x, y, path, moment):
            if isinstance(y, dict):
                for k in y:
                    walk(x[k], y[k], f"{path}.{k}", moment or k in moments)
            elif isinstance(y, list):
                for i, (u, v) in enumerate(zip(x, y, strict=True)):
                    walk(u, v, f"{path}[{i}]", moment)
            elif moment and isinstance(y, float):
                assert x == pytest.approx(y, rel=rtol, abs=0), path
            else:
                assert x == y, f"{path}: {x!r} != {y!r}"

        walk(a, b, mode, False)


@pytest.mark.parametrize("n", [2, 3, 7, 100, 4097, 10_001])
def test_percentile_ranks_reproduce_numpy(n):
    x = np.sort(np.random.default_rng(n).lognormal(size=n))
    for level in (2.5, 50.0, 97.5, 99.865, 95.0, 99.5, 100 * (0.5 + 0.9 / 2)):
        prev, nxt, gamma = percentile_ranks(n, level)
        assert interpolate(x[prev], x[nxt], gamma) == np.percentile(x, level), level


def test_bins_are_monotone_over_every_float():
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(size=2000) * 10.0 ** rng.integers(-300, 300, 2000), [0.0, -0.0, 5e-324,
                        -5e-324, np.inf, -np.inf, 1.0, np.nextafter(1.0, 2.0)]])
    b = bin_of(np.sort(x))
    assert np.all(np.diff(b) >= 0)
    # a bin spans 2^-12 relative: 1 and 1 + 2^-12 are neighbours, 1 and 1 + 2^-52 share a bin
    assert bin_of(np.array([1.0 + 2.0**-12]))[0] - bin_of(np.array([1.0]))[0] == 1
    assert bin_of(np.array([np.nextafter(1.0, 2.0)]))[0] == bin_of(np.array([1.0]))[0]


@pytest.mark.parametrize("ties", [False, True])
@pytest.mark.parametrize("upper_limit", ["percentile", "normal"])
def test_streaming_statistics_agree_with_numpy_and_scipy(ties, upper_limit):
    n = 3 * RNG_BLOCK + 517
    res = _fake_run(n, ties=ties)
    threshold = 0.03
    summary, new = _stream_stats(res, n, 1, threshold, upper_limit=upper_limit)
    per_rotor = {k: {"max_gap": v[0], "std_gap": v[1], "in_limits": v[2]} for k, v in res.items()}
    old = mode_statistics(per_rotor, threshold=threshold, upper_limit=upper_limit, reference="none")
    # U = mean + z·SD is a moment too with upper_limit = "normal"
    _compare(new, old, moments=MOMENTS + (("upper", "decline_upper_pct") if upper_limit == "normal" else ()))
    # and directly against numpy and scipy on the same array
    x = res["II-2"][0]
    s = new["II-2"].max_gap
    assert s.skewness == pytest.approx(stats.skew(x), rel=1e-12)
    assert s.excess_kurtosis == pytest.approx(stats.kurtosis(x), rel=1e-12)
    assert s.std == pytest.approx(x.std(ddof=1), rel=1e-12) and s.mean == pytest.approx(x.mean(), rel=1e-14)
    assert (s.min, s.max) == (x.min(), x.max())
    assert [s.p2_5, s.p50, s.p97_5] == list(np.percentile(x, [2.5, 50, 97.5]))
    assert new["II-2"].capability.p99_865 == np.percentile(x, 99.865)
    if upper_limit == "percentile":
        ci = stats.quantile_test(x, q=float(np.quantile(x, 0.975)), p=0.975).confidence_interval(0.95)
        assert s.upper_ci == (ci.low, ci.high)
    assert new["II-2"].qualified_count == int(np.count_nonzero(x <= threshold))
    assert new["II-2"].out_of_limits == int(n - res["II-2"][2].sum())


def test_small_samples_leave_the_interval_ends_open():
    n = 12  # U's interval reaches beyond the sample: scipy gives nan, the statistics None (no bound)
    res = _fake_run(n, seed=5)
    _, new = _stream_stats(res, n, 1, 0.03)
    old = mode_statistics({k: {"max_gap": v[0], "std_gap": v[1], "in_limits": v[2]} for k, v in res.items()},
                          threshold=0.03)
    _compare(new, old)
    assert new["none"].max_gap.upper_ci[1] is None and old["none"].max_gap.upper_ci[1] is None


def test_chunking_and_merge_order_change_no_bit():
    n = 5 * RNG_BLOCK + 3
    res = _fake_run(n, seed=2)
    ref_summary, ref = _stream_stats(res, n, 1, 0.03)
    for per, shuffle in ((2, None), (3, 1), (6, 2), (1, 3)):
        summary, got = _stream_stats(res, n, per, 0.03, shuffle=shuffle)
        assert {k: v.to_dict() for k, v in got.items()} == {k: v.to_dict() for k, v in ref.items()}
        for name, m in summary.modes.items():  # the log moments of the lognormal fit too
            for index in ("max_gap", "std_gap"):
                a, b = getattr(m, index), getattr(ref_summary.modes[name], index)
                np.testing.assert_array_equal(a.log_rows, b.log_rows)
                assert log_moments(a.log_rows) == log_moments(b.log_rows)


def test_log_moments_are_those_of_the_positive_values():
    n = 3 * RNG_BLOCK + 11
    res = _fake_run(n, seed=6)
    mx = res["none"][0].copy()
    mx[:RNG_BLOCK] = 0.0  # a block without a positive value, and a few more zeros
    mx[2 * RNG_BLOCK : 2 * RNG_BLOCK + 40] = 0.0
    res["none"] = (mx, *res["none"][1:])
    summary = merge(summarise(lo, r, 0.03) for lo, r in _chunks(res, n, 1))
    count, mu, sigma = log_moments(summary.modes["none"].max_gap.log_rows)
    logs = np.log(mx[mx > 0])
    assert count == logs.size
    assert mu == pytest.approx(logs.mean(), rel=1e-14) and sigma == pytest.approx(logs.std(), rel=1e-12)
    shape, _, scale = stats.lognorm.fit(mx[mx > 0], floc=0)
    assert sigma == pytest.approx(shape, rel=1e-12) and np.exp(mu) == pytest.approx(scale, rel=1e-12)
    zeros = merge([summarise(0, {"none": (np.zeros(50), np.zeros(50), np.ones(50, bool))}, 0.03)])
    assert log_moments(zeros.modes["none"].max_gap.log_rows)[0] == 0


def test_merge_refuses_gaps_overlaps_and_mixed_runs():
    res = _fake_run(3 * RNG_BLOCK, seed=3)
    a, b, c = (summarise(lo, r, 0.03) for lo, r in _chunks(res, 3 * RNG_BLOCK, 1))
    with pytest.raises(ValueError, match="tile"):
        merge([a, c])
    with pytest.raises(ValueError, match="tile"):
        merge([a, b, b, c])
    with pytest.raises(ValueError, match="thresholds"):
        merge([a, summarise(RNG_BLOCK, {k: tuple(x[RNG_BLOCK:2 * RNG_BLOCK] for x in v) for k, v in res.items()},
                            0.04)])
    with pytest.raises(ValueError, match="block"):
        summarise(5, {k: tuple(x[5:10] for x in v) for k, v in res.items()}, 0.03)


def test_second_pass_regenerated_equals_kept_arrays_and_chunk_size(paper_study):
    """The second pass that simulates the blocks again gives the statistics of the one that reads the kept
    arrays; and neither depends on the chunk size; the kept arrays are monte_carlo's."""
    st = paper_study
    args = (st.rig, st.scenario, st.modes, st.compensation, st.options)
    common = {"samples": 9000, "seed": 4, "threshold": st.threshold}
    out = []
    for keep, chunk in ((True, 4096), (False, 4096), (False, 16384)):
        run = summarise_run(*args, **common, keep=keep, execution=ExecutionOptions(chunk_size=chunk))
        assert run.regenerates is not keep
        w = rank_windows(run.summary, st.confidence, st.upper_limit)
        out.append({k: v.to_dict() for k, v in summary_statistics(run.summary, w, run.select(w)).items()})
        if keep:
            ref = monte_carlo(*args, samples=9000, seed=4)
            for m in ref:
                for key in ref[m]:
                    np.testing.assert_array_equal(run.per_rotor[m][key], ref[m][key])
    assert out[0] == out[1] == out[2]


def test_second_pass_reads_the_samples_file_instead_of_simulating_again(tmp_path, paper_study, monkeypatch):
    """A run too big to hold its outputs in memory, writing samples.parquet: the second pass reads the file
    back (exactly the computed bits) and gives the statistics of a run that simulates the blocks again."""
    import tolerance.simulation.monte_carlo as mc

    monkeypatch.setattr(mc, "CACHE_BYTES", 1000)  # nothing is held in memory
    calls = []
    real = mc.select_blocks
    monkeypatch.setattr(mc, "select_blocks", lambda *a: calls.append(a[1:3]) or real(*a))
    seen = []
    regen = run_study(paper_study, samples=9000, seed=6, keep_samples=False, second_progress=seen.append)
    assert regen.provenance["second_pass"]["read_from"] == "simulation" and calls
    assert sum(seen) == 9000  # the second pass shows its progress
    calls.clear()
    w = SamplesWriter(tmp_path, "parquet", [m.name for m in paper_study.modes])
    seen.clear()
    res = run_study(paper_study, samples=9000, seed=6, keep_samples=True, on_chunk=w, reread=w.read_back,
                    second_progress=seen.append, execution=ExecutionOptions(chunk_size=RNG_BLOCK))
    assert seen == [RNG_BLOCK, RNG_BLOCK, 9000 - 2 * RNG_BLOCK]
    w.close()
    second = res.provenance["second_pass"]
    assert second["read_from"] == "samples file" and not second["regenerated"] and calls == []
    assert json.dumps(res.to_dict()["modes"]) == json.dumps(regen.to_dict()["modes"])
    assert second["kept_values"] == regen.provenance["second_pass"]["kept_values"]
    ref = monte_carlo(paper_study.rig, paper_study.scenario, paper_study.modes, paper_study.compensation,
                      paper_study.options, samples=9000, seed=6)
    back = list(w.read_back()())
    assert len(back) == 3  # one piece per chunk, as the run wrote them
    for m in ref:
        np.testing.assert_array_equal(np.concatenate([b[m][0] for b in back]), ref[m]["max_gap"])
        np.testing.assert_array_equal(np.concatenate([b[m][1] for b in back]), ref[m]["std_gap"])
    c = SamplesWriter(tmp_path, "csv", ["none"])
    c(0, {"none": (ref["none"]["max_gap"][:5], ref["none"]["std_gap"][:5], None)})
    c(5, {"none": (list(ref["none"]["max_gap"][5:7]), ref["none"]["std_gap"][5:7].astype(np.float32), None)})
    assert c.rows == 7  # values that need converting are taken, as before
    assert c.read_back() is None  # its 9 digits are not the computed bits: the blocks are simulated again
    c.close()


def test_samples_written_block_by_block_are_the_rotors(tmp_path, paper_study):
    res = run_study(paper_study, samples=9000, seed=5, keep_samples=True)
    for fmt in ("parquet", "csv"):
        folder = tmp_path / fmt
        folder.mkdir()
        w = SamplesWriter(folder, fmt, [m.name for m in paper_study.modes])
        for lo in range(0, 9000, RNG_BLOCK):
            w(lo, {m: (v["max_gap"][lo:lo + RNG_BLOCK], v["std_gap"][lo:lo + RNG_BLOCK], None)
                   for m, v in res.per_rotor.items()})
        w.close()
        frame = res.samples_frame()
        if fmt == "parquet":
            pd.testing.assert_frame_equal(pd.read_parquet(w.path), frame)
        else:
            assert w.path.read_text() == frame.to_csv(index=False, float_format="%.9g")
    with pytest.raises(ValueError, match="rotor order"):
        w(0, {m: (v["max_gap"][:5], v["std_gap"][:5], None) for m, v in res.per_rotor.items()})


@pytest.mark.parametrize("group", [3000, 65_536])
def test_the_samples_file_is_the_same_bytes_whatever_the_chunks(tmp_path, paper_study, monkeypatch, group):
    """Row groups of a fixed size, not one per chunk: chunks of one block, of 5,000 rows, or all rows
    at once give the same file; read back, it hands out the pieces as they were written, even where
    one spans row groups."""
    from tolerance.results import samples_writer as sw

    monkeypatch.setattr(sw, "ROW_GROUP", group)
    res = run_study(paper_study, samples=9000, seed=5, keep_samples=True)
    names = [m.name for m in paper_study.modes]
    files = []
    for k, per in enumerate((RNG_BLOCK, 5000, 9000)):
        folder = tmp_path / str(k)
        folder.mkdir()
        w = SamplesWriter(folder, "parquet", names)
        for lo in range(0, 9000, per):
            w(lo, {m: (v["max_gap"][lo:lo + per], v["std_gap"][lo:lo + per], None) for m, v in res.per_rotor.items()})
        back = list(w.read_back()())
        assert [len(b[names[0]][0]) for b in back] == [min(per, 9000 - lo) for lo in range(0, 9000, per)]
        for m in names:
            np.testing.assert_array_equal(np.concatenate([b[m][0] for b in back]), res.per_rotor[m]["max_gap"])
            np.testing.assert_array_equal(np.concatenate([b[m][1] for b in back]), res.per_rotor[m]["std_gap"])
        files.append(w.path.read_bytes())
        import pyarrow.parquet as pq

        assert pq.ParquetFile(w.path).metadata.num_row_groups == -(-9000 // group)
    assert files[0] == files[1] == files[2]
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "0" / "samples.parquet"), res.samples_frame())
    # the rows not yet in a row group are copies: a caller that reuses its arrays changes nothing
    folder = tmp_path / "reuse"
    folder.mkdir()
    w = SamplesWriter(folder, "parquet", names)
    for lo in range(0, 9000, 1000):
        piece = {m: (v["max_gap"][lo:lo + 1000].copy(), v["std_gap"][lo:lo + 1000].copy(), None)
                 for m, v in res.per_rotor.items()}
        w(lo, piece)
        for mx, sd, _ in piece.values():
            mx[:] = -1.0
            sd[:] = -1.0
    w.close()
    assert w.path.read_bytes() == files[0]
    w.close()  # again: nothing
    with pytest.raises(ValueError, match="finished; nothing can be appended"):
        w(9000, {m: (v["max_gap"][:5], v["std_gap"][:5], None) for m, v in res.per_rotor.items()})


def test_cli_keep_samples_options(tmp_path):
    base = ["run", str(STUDY_FILE), "--samples", "5000", "--seed", "3", "--no-report", "-q"]
    assert main([*base, "-o", str(tmp_path / "kept")]) == 0
    assert main([*base, "--no-keep-samples", "-o", str(tmp_path / "none")]) == 0
    assert main([*base, "--set", "output.samples_format=none", "--keep-samples", "-o", str(tmp_path / "on")]) == 0
    assert load_run(tmp_path / "on").samples_file.name == "samples.parquet"
    kept, none = load_run(tmp_path / "kept"), load_run(tmp_path / "none")
    assert kept.has_samples and not none.has_samples
    assert kept.results["modes"] == none.results["modes"]  # samples kept or not: the same statistics
    assert 'samples_format="none"' in " ".join(none.provenance["set"])
    ref = run_study(STUDY_FILE, samples=5000, seed=3, keep_samples=True)
    for m, v in ref.per_rotor.items():
        np.testing.assert_array_equal(kept.samples[f"{m}.max_gap_mm"].to_numpy(), v["max_gap"])
    with pytest.raises(SystemExit):
        main([*base, "--keep-samples", "--no-keep-samples", "-o", str(tmp_path / "both")])
