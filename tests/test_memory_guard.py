"""The memory guard: a run is refused before it allocates what the machine cannot hold, and
its estimate bounds what a run really allocates (tracemalloc) without being far above it."""

import time
import tracemalloc

import pytest

from tolerance.analysis.accuracy import run_study
from tolerance.cli import main
from tolerance.errors import ToleranceError
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.memory import parse_size, run_bytes

from .conftest import STUDY_FILE


def test_samples_beyond_the_schema_are_a_usage_error(tmp_path, capsys):
    for samples in ("1000000000000", "100000000000000000000"):
        with pytest.raises(SystemExit) as e:
            main(["run", str(STUDY_FILE), "--samples", samples, "-o", str(tmp_path / "o")])
        assert e.value.code == 2 and "≤ 10_000_000_000" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("samples", ["5000000000", "10000000000"])
def test_impossible_runs_are_refused_at_once(tmp_path, capsys, samples):
    t0 = time.perf_counter()
    assert main(["run", str(STUDY_FILE), "--samples", samples, "--no-progress", "-o", str(tmp_path / "o")]) == 1
    assert time.perf_counter() - t0 < 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "would need about" in err[0] and "--samples" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_max_memory_option(tmp_path, capsys):
    assert main(["run", str(STUDY_FILE), "--samples", "100000", "--max-memory", "10M", "--no-progress",
                 "-o", str(tmp_path / "o")]) == 1
    assert "(--max-memory)" in capsys.readouterr().err
    assert main(["run", str(STUDY_FILE), "--samples", "2000", "--max-memory", "1G", "--no-report", "-q",
                 "-o", str(tmp_path / "ok")]) == 0
    with pytest.raises(SystemExit):
        main(["run", str(STUDY_FILE), "--max-memory", "lots"])


def test_parse_size():
    assert parse_size("8G") == 8 * 2**30 and parse_size("512MiB") == 512 * 2**20 and parse_size("1000") == 1000
    for bad in ("-1G", "0", "abc", "nanG"):
        with pytest.raises(ValueError):
            parse_size(bad)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_estimate_bounds_the_real_peak(paper_study, engine):
    run_study(paper_study, samples=500, seed=1, execution=ExecutionOptions(engine=engine))  # compile / warm caches first
    n = 40_000
    tracemalloc.start()
    try:
        res = run_study(paper_study, samples=n, seed=1, execution=ExecutionOptions(engine=engine))
        res.samples_frame()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    est = run_bytes(n, len(paper_study.modes), paper_study.scenario.circle.n_points, paper_study.chunk_size,
                    engine=engine)
    assert peak <= est <= 5 * peak, (peak, est)


def test_guard_is_a_tolerance_error(paper_study):
    with pytest.raises(ToleranceError, match="would need about"):
        run_study(paper_study, samples=10**7, seed=1, execution=ExecutionOptions(max_memory=2**20))
