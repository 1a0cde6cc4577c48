"""The distribution data of a run (distributions.json.gz): computed from the merged block summaries, bit-identical
whatever the chunking and the workers, listed with its hash in the provenance, and the figures a report draws
from it when the run kept no samples, against the same figures from the samples."""

import gzip
import hashlib
import json
import re

import numpy as np
import pytest
from scipy import stats

from tolerance.analysis.accuracy import run_study
from tolerance.cli import main
from tolerance.errors import DataFileError
from tolerance.report.accuracy import make_figures
from tolerance.report.figure_cache import FigureCache
from tolerance.report.figures import histogram_edges
from tolerance.report.render import write_report
from tolerance.results.distributions import (
    bin_lower_edges,
    counts_below,
    counts_quantiles,
    distributions_bytes,
)
from tolerance.results.run_folder import load_run, write_run
from tolerance.simulation.execution import ExecutionOptions
from tolerance.statistics.block_summary import MANTISSA_BITS, bin_of

from .conftest import STUDY_FILE

N = 9000  # three random blocks, the last one partly filled


@pytest.fixture(scope="module")
def kept(paper_study, tmp_path_factory):
    """A run that kept its samples, written to a folder (with its distribution data)."""
    res = run_study(paper_study, samples=N, seed=4, keep_samples=True)
    out = tmp_path_factory.mktemp("dist") / "kept"
    write_run(res, out)
    return res, load_run(out)


def test_counts_are_the_samples_binned_on_the_fine_grid(kept):
    res, run = kept
    for mode, v in res.per_rotor.items():
        for index in ("max_gap", "std_gap"):
            x, d = v[index], run.distributions[mode][index]
            bins, counts = np.unique(bin_of(x), return_counts=True)
            np.testing.assert_array_equal(d.bins, bins)
            np.testing.assert_array_equal(d.counts, counts)
            assert (d.n, d.min, d.max) == (x.size, x.min(), x.max())
            assert d.top == np.percentile(x, 99.9)  # exact, as every percentile of a run
            shape, _, scale = stats.lognorm.fit(x, floc=0)  # the lognormal fit of the log moments
            assert d.lognormal[0] == x.size
            assert d.lognormal[2] == pytest.approx(shape, rel=1e-12)
            assert np.exp(d.lognormal[1]) == pytest.approx(scale, rel=1e-12)
            lower, upper = d.edges()  # a bin holds its values in [lower, upper)
            np.testing.assert_array_equal(bin_of(lower), d.bins)
            np.testing.assert_array_equal(bin_of(np.nextafter(upper, -np.inf)), d.bins)
            np.testing.assert_array_equal(bin_of(upper), d.bins + 1)


def test_persisted_counts_are_bit_identical_for_any_chunk_size_and_workers(paper_study):
    files = set()
    for extra in ({"chunk_size": 4096}, {"chunk_size": 16384}, {"chunk_size": 4096, "workers": 2}):
        res = run_study(paper_study, samples=N, seed=4, keep_samples=False, execution=ExecutionOptions(**extra))
        files.add(distributions_bytes(res.distributions, res.study.samples))
    assert len(files) == 1


def test_the_file_is_listed_in_the_provenance_with_its_hash(kept):
    _, run = kept
    raw = run.distributions_file.read_bytes()
    entry = run.provenance["files"]["distributions.json.gz"]
    assert entry == {"sha256": hashlib.sha256(raw).hexdigest(), "bytes": len(raw)}
    assert run.results["provenance"]["files"] == run.provenance["files"]
    doc = json.loads(gzip.decompress(raw))
    assert list(doc)[0] == "schema_version" and doc["kind"] == "distributions"
    assert doc["grid"] == {"mantissa_bits": MANTISSA_BITS} and doc["samples"] == N
    assert raw[4:8] == b"\0\0\0\0"  # gzip without a time stamp: the same run writes the same bytes


def _straddled(d, e):
    """Count of the occupied fine bin that holds edge ``e`` inside it (0 if ``e`` is on a grid edge or in no bin)."""
    b = bin_of(np.array([e]))[0]
    at = np.searchsorted(d.bins, b)
    inside = at < d.bins.size and d.bins[at] == b and bin_lower_edges(b, d.mantissa_bits) != e
    return int(d.counts[at]) if inside else 0


def test_histogram_from_counts_equals_the_histogram_from_samples(kept):
    """At the figure's own bins the bars differ from the samples' by at most the counts of the two fine bins
    that straddle their edges (here most bars differ a little); on edges of the fine grid they are exact."""
    res, run = kept
    bins = 30
    for index in ("max_gap", "std_gap"):
        counts = run.mode_counts(index)
        _, edges = histogram_edges(run.results["threshold_mm"], [d.top for d in counts.values()], index, bins)
        _, from_samples = histogram_edges(run.results["threshold_mm"],
                                          [np.percentile(v[index], 99.9) for v in res.per_rotor.values()], index, bins)
        np.testing.assert_array_equal(edges, from_samples)  # the same bins, from the exact p99.9
        for mode, d in counts.items():
            x = res.per_rotor[mode][index]
            h_samples = np.histogram(x, edges)[0]
            h_counts = np.diff(counts_below(d, edges))
            bound = np.array([_straddled(d, e) for e in edges])
            assert np.all(np.abs(h_counts - h_samples) <= bound[:-1] + bound[1:] + 1e-9), (mode, index)
            assert h_counts.sum() == pytest.approx(np.count_nonzero(x < edges[-1]), abs=bound[-1] + 1e-9)
            # edges on the fine grid: exact
            grid = bin_lower_edges(np.linspace(d.bins[0] - 3, d.bins[-1] + 3, bins + 1).astype(np.int64), MANTISSA_BITS)
            np.testing.assert_array_equal(np.diff(counts_below(d, grid)),
                                          np.histogram(x[x < grid[-1]], grid)[0].astype(float))


def test_cdf_from_counts_lies_within_the_fine_bins_of_the_sample_quantiles(kept):
    res, run = kept
    prob = (np.arange(600) + 0.5) / 600
    for mode, v in res.per_rotor.items():
        for index in ("max_gap", "std_gap"):
            x, d = np.sort(v[index]), run.distributions[mode][index]
            q = counts_quantiles(d, prob)
            r = np.floor((x.size - 1) * prob).astype(int)
            lo = bin_lower_edges(bin_of(x[r]), MANTISSA_BITS)
            hi = bin_lower_edges(bin_of(x[np.minimum(r + 1, x.size - 1)]) + 1, MANTISSA_BITS)
            assert np.all((lo <= q) & (q <= hi)), (mode, index)
            sample_q = np.quantile(x, prob)
            assert np.all((lo <= sample_q) & (sample_q <= hi))
            same = bin_of(x[r]) == bin_of(x[np.minimum(r + 1, x.size - 1)])  # both ranks in one fine bin
            assert np.all(np.abs(q - sample_q)[same] <= (2.0**-MANTISSA_BITS * sample_q)[same])


def _figures(run_dir):
    html = write_report(run_dir, html=True, pdf=False)["html"].read_text()
    return sorted(re.findall(r'src="figures/([^"]+\.svg)"', html)), html


def test_a_run_without_samples_reports_every_figure_from_its_counts(tmp_path):
    base = ["run", str(STUDY_FILE), "--samples", "5000", "--seed", "3", "--no-report", "-q"]
    assert main([*base, "-o", str(tmp_path / "kept")]) == 0
    assert main([*base, "--no-keep-samples", "-o", str(tmp_path / "none")]) == 0
    with_samples, html_kept = _figures(tmp_path / "kept")
    without, html = _figures(tmp_path / "none")
    assert without == with_samples and {"hist_max.svg", "hist_std.svg", "ecdf.svg"} <= set(without)
    assert "drawn from the streamed counts" in html and "drawn from the streamed counts" not in html_kept
    digest = hashlib.sha256((tmp_path / "none" / "distributions.json.gz").read_bytes()).hexdigest()
    assert digest in html.replace("<wbr>", "")
    # re-rendered: the counts figures come from the cache
    cache = FigureCache(tmp_path / "none" / "figures")
    make_figures(load_run(tmp_path / "none"), cache)
    assert {"hist_max.svg", "hist_std.svg", "ecdf.svg"} <= set(cache.hits)


def test_a_folder_without_distribution_data_says_why_it_has_fewer_figures(tmp_path):
    out = tmp_path / "old"
    assert main(["run", str(STUDY_FILE), "--samples", "2000", "--seed", "3", "--no-report", "-q",
                 "--no-keep-samples", "-o", str(out)]) == 0
    (out / "distributions.json.gz").unlink()  # as a run written before the file existed
    names, html = _figures(out)
    assert names == ["decline.svg", "qualified.svg"] and "no distribution data" in html
    (out / "distributions.json.gz").write_bytes(b"not gzip")
    with pytest.raises(DataFileError, match="distribution data cannot be read"):
        _ = load_run(out).distributions
