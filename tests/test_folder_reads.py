"""A results folder's own files are read as data: inside it, never through a link, bounded (issue 20).

What is left of the issue's outside reads: a validation folder's recorded simulation path, a file of
a run folder that is a symbolic link (or a study that names a rig elsewhere), and a
``distributions.json.gz`` that inflates without end. Each is tried through the command line with a
spy that records every file opened; the loaders' helpers are checked against the standard library.
"""

import gzip
import json
import os
import shutil
import zlib

import numpy as np
import pandas as pd
import pytest

from tolerance.cli import main
from tolerance.errors import DataFileError
from tolerance.results.folder_reads import inflate, own_file, read_own
from tolerance.results.validation_folder import QUANTILE_POINTS, load_validation

from .conftest import ROOT, STUDY_FILE
from .test_report_security import Spy

BENCH = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"
PROB = (np.arange(QUANTILE_POINTS) + 0.5) / QUANTILE_POINTS


@pytest.fixture(scope="module")
def run_dir(small_run_dir):
    return small_run_dir


@pytest.fixture(scope="module")
def validation_dir(tmp_path_factory, run_dir):
    """A validation against the outside simulation ``run_dir``, without its report."""
    out = tmp_path_factory.mktemp("reads") / "val"
    assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation", str(run_dir), "-o",
                 str(out), "--no-report", "--no-progress", "-q"]) == 0
    return out


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: ") and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("name", ["results.json", "provenance.json", "study.toml", "rig.toml", "samples.parquet",
                                  "distributions.json.gz"])
def test_a_run_file_that_is_a_link_is_refused_and_its_target_not_read(run_dir, tmp_path, monkeypatch, capsys, name):
    outside = tmp_path / "outside"
    outside.mkdir()
    d = tmp_path / "copy"
    shutil.copytree(run_dir, d)
    shutil.move(d / name, outside / name)
    os.symlink(outside / name, d / name)
    with monkeypatch.context() as m:
        spy = Spy(m)
        assert main(["report", str(d)]) == 1
    assert spy.opened_under(outside) == []
    err = _one_line_error(capsys)
    assert f"{d / name}: is a symbolic link" in err


def test_a_link_to_a_subfolder_is_refused(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "results.json").write_text("{}")
    os.symlink(tmp_path / "real", tmp_path / "simulation")
    with pytest.raises(DataFileError, match="simulation: is a symbolic link"):
        own_file(tmp_path, "simulation", "results.json")
    assert own_file(tmp_path, "real", "results.json") == tmp_path / "real" / "results.json"
    assert own_file(tmp_path, "real", "absent.json") is None


def test_a_fifo_as_a_samples_file_is_one_line_and_never_opened(run_dir, tmp_path, capsys):
    d = tmp_path / "copy"
    shutil.copytree(run_dir, d)
    (d / "samples.parquet").unlink()
    os.mkfifo(d / "samples.parquet")  # a blocking open or read would hang the test
    assert main(["report", str(d)]) == 1
    assert "samples.parquet: is not a regular file" in _one_line_error(capsys)


def test_a_study_naming_a_rig_elsewhere_is_refused_before_it_is_read(run_dir, tmp_path, monkeypatch, capsys):
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copy(run_dir / "rig.toml", outside / "rig.toml")
    d = tmp_path / "copy"
    shutil.copytree(run_dir, d)
    text = (d / "study.toml").read_text()
    assert 'rig = "rig.toml"' in text
    (d / "study.toml").write_text(text.replace('rig = "rig.toml"', f'rig = "{outside / "rig.toml"}"'))
    with monkeypatch.context() as m:
        spy = Spy(m)
        assert main(["report", str(d)]) == 1
    assert spy.opened_under(outside) == []
    assert 'field study.rig is' in _one_line_error(capsys)


def test_inflate_is_gzip_decompress_within_its_limit():
    rng = np.random.default_rng(4)
    data = rng.integers(0, 40, 300_000).astype(np.uint8).tobytes()
    one = gzip.compress(data, mtime=0)
    assert inflate(one, "x") == gzip.decompress(one) == data
    two = one + gzip.compress(b"tail", mtime=0)  # two members, as gzip.decompress reads them
    assert inflate(two, "x") == gzip.decompress(two)
    assert inflate(one, "x", max_bytes=len(data)) == data
    with pytest.raises(DataFileError, match="inflates to more than"):
        inflate(one, "x", max_bytes=len(data) - 1)
    with pytest.raises(EOFError):
        inflate(one[:-20], "x")
    with pytest.raises(zlib.error):
        inflate(b"not gzip at all", "x")


def test_a_distributions_bomb_is_refused_after_its_limit(run_dir, tmp_path, capsys):
    d = tmp_path / "copy"
    shutil.copytree(run_dir, d)
    (d / "samples.parquet").unlink()  # the report then reads the distribution data
    comp = zlib.compressobj(9, zlib.DEFLATED, 31)
    zeros = bytes(1 << 20)
    bomb = b"".join(comp.compress(zeros) for _ in range(300)) + comp.flush()  # 300 MiB in ~300 KB
    (d / "distributions.json.gz").write_bytes(bomb)
    assert main(["report", str(d)]) == 1
    assert "distributions.json.gz: inflates to more than the 256 MiB" in _one_line_error(capsys)


def test_read_own_refuses_a_file_over_its_limit(tmp_path):
    (tmp_path / "a.json").write_bytes(b"x" * 101)
    assert read_own(tmp_path, "a.json", max_bytes=101) == b"x" * 101
    with pytest.raises(DataFileError, match="larger than"):
        read_own(tmp_path, "a.json", max_bytes=100)
    assert read_own(tmp_path, "absent.json") is None


def test_the_validation_keeps_the_simulated_quantiles_of_each_group(run_dir, validation_dir):
    """The kept quantiles are numpy's of the outside simulation's samples, computed here anew."""
    samples = pd.read_parquet(run_dir / "samples.parquet")
    val = load_validation(validation_dir)
    assert set(val["_sim_quantiles"]) == set(val["groups"])
    for g, q in val["_sim_quantiles"].items():
        np.testing.assert_array_equal(q, np.quantile(samples[f"{g}.max_gap_mm"].to_numpy(), PROB))


def test_a_validation_folder_never_reads_the_simulation_it_names(run_dir, validation_dir, tmp_path, monkeypatch):
    """A folder without kept quantiles, naming the very outside simulation it used (its seed and size
    match), is rendered without its simulated curve and without opening anything there."""
    d = tmp_path / "val"
    shutil.copytree(validation_dir, d)
    doc = json.loads((d / "validation.json").read_text())
    assert doc["simulation"]["source_resolved"] == str(run_dir.resolve())
    doc["simulation"]["max_gap_quantiles"] = None
    (d / "validation.json").write_text(json.dumps(doc))
    with monkeypatch.context() as m:
        spy = Spy(m)
        val = load_validation(d)
        assert main(["report", str(d)]) == 0
    assert "_sim_quantiles" not in val and "_measured_max" in val
    assert spy.opened_under(run_dir) == []


def test_histogram_quantiles_bracket_the_sample_quantiles(tmp_path):
    """A simulation that kept no samples gives the quantiles of its streamed histograms: each lies
    between the sorted samples of ranks ⌊(n − 1)·p⌋ and the next, widened by one fine bin (2⁻¹²
    relative), where numpy's quantile of the same run with samples lies too."""
    common = ["--samples", "3000", "--seed", "11", "--no-report", "--no-progress", "-q"]
    assert main(["run", str(STUDY_FILE), "-o", str(tmp_path / "with"), *common]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(tmp_path / "without"), "--no-keep-samples", *common]) == 0
    assert not (tmp_path / "without" / "samples.parquet").exists()
    got = {}
    for name in ("with", "without"):
        assert main(["validate", str(STUDY_FILE), "--measurements", str(BENCH), "--simulation",
                     str(tmp_path / name), "-o", str(tmp_path / f"val-{name}"), "--no-report", "--no-progress",
                     "-q"]) == 0
        got[name] = load_validation(tmp_path / f"val-{name}")["_sim_quantiles"]
    samples = pd.read_parquet(tmp_path / "with" / "samples.parquet")
    assert set(got["without"]) == set(got["with"])
    for g, q in got["without"].items():
        x = np.sort(samples[f"{g}.max_gap_mm"].to_numpy())
        k = np.floor((x.size - 1) * PROB).astype(int)
        lo, hi = x[k] * (1 - 2.0**-12), x[np.minimum(k + 1, x.size - 1)] * (1 + 2.0**-12)
        assert np.all((lo <= q) & (q <= hi)), g
        assert np.all((lo <= got["with"][g]) & (got["with"][g] <= hi)), g
