"""Jobs overlapped on threads of one process (``map_ordered(..., overlap=k)``, backends.overlap):
results in job order, at most k at once, nothing left running after an early close or an error,
and a run that overlaps its chunks gives the numbers of one that does not."""

import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from tolerance.simulation import cancel
from tolerance.simulation import monte_carlo as mc_module
from tolerance.simulation.backends import OVERLAP, LocalBackend, overlap
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.monte_carlo import monte_carlo, summarise_run
from tolerance.simulation.random import RNG_BLOCK
from tolerance.statistics.streaming import rank_windows, summary_statistics


class Spy:
    """A job function that records how many of its calls run at once and which have started."""

    def __init__(self, slow=(), fail=None):
        self.lock = threading.Lock()
        self.active = self.peak = 0
        self.started, self.finished = [], []
        self.slow, self.fail = set(slow), fail

    def __call__(self, i):
        with self.lock:
            self.active += 1
            self.peak = max(self.peak, self.active)
            self.started.append(i)
        try:
            time.sleep(0.6 if i in self.slow else 0.1)
            if i == self.fail:
                raise ZeroDivisionError(f"job {i}")
            return i, threading.current_thread().name
        finally:
            with self.lock:
                self.active -= 1
                self.finished.append(i)


def test_overlap_policy():
    assert overlap(1) == 1 and overlap(2) == OVERLAP == overlap(8) and OVERLAP >= 2


@pytest.mark.parametrize("depth", [2, 3])
def test_overlapped_jobs_come_back_in_job_order(depth):
    spy = Spy(slow={1})  # job 1 finishes after job 2: the order is the jobs', not the finishing order
    got = list(LocalBackend(1).map_ordered(spy, [(i,) for i in range(8)], overlap=depth))
    assert [g[0] for g in got] == list(range(8))
    assert spy.finished.index(2) < spy.finished.index(1), "job 1 finished first; the test shows nothing"
    assert spy.peak == depth  # at most `depth` started and not yet taken
    # the first alone, in the calling thread (its first-use imports and loads); the others on the threads
    assert got[0][1] == threading.current_thread().name
    assert all(name.startswith("tolerance-job") for _, name in got[1:])


def test_without_overlap_jobs_run_here_one_at_a_time():
    spy = Spy()
    got = list(LocalBackend(1).map_ordered(spy, [(i,) for i in range(4)]))
    assert [g[0] for g in got] == [0, 1, 2, 3] and spy.peak == 1
    assert {name for _, name in got} == {threading.current_thread().name}


def test_closing_early_drops_the_jobs_not_started_and_waits_for_the_running_ones():
    spy = Spy()
    gen = LocalBackend(1).map_ordered(spy, [(i,) for i in range(20)], overlap=2)
    assert [next(gen)[0], next(gen)[0]] == [0, 1]
    gen.close()
    assert spy.active == 0, "a job still ran after the close returned"
    assert len(spy.started) <= 4 and sorted(spy.finished) == sorted(spy.started)


def test_an_early_close_tells_the_running_jobs_to_stop():
    """A job on the threads sees its job list's stop flag set when the caller gives up (the
    compiled kernel then stops within a chunk), so the close does not wait for it to finish."""
    seen, started = [], threading.Event()

    def job(i):
        flag = cancel.current()
        if i == 0:
            assert flag is None  # the calling thread: an interrupt reaches it directly
        elif i == 2:
            started.set()
            seen.append(flag.wait(timeout=60))  # a long job that looks at its flag
        return i

    gen = LocalBackend(1).map_ordered(job, [(i,) for i in range(5)], overlap=2)
    assert [next(gen), next(gen)] == [0, 1]
    assert started.wait(timeout=30)  # job 2 runs and waits
    t0 = time.perf_counter()
    gen.close()
    assert seen == [True] and time.perf_counter() - t0 < 30


def test_jobs_on_the_threads_run_in_the_callers_context():
    """NumPy's errstate (a context variable) holds for every job, not only the first."""
    def job(i):
        return np.geterr()["divide"]

    with np.errstate(divide="raise"):
        got = list(LocalBackend(1).map_ordered(job, [(i,) for i in range(4)], overlap=2))
    assert got == ["raise"] * 4


def test_an_error_is_raised_at_its_job_and_nothing_runs_on():
    spy = Spy(fail=3)
    seen = []
    with pytest.raises(ZeroDivisionError, match="job 3"):
        for i, _ in LocalBackend(1).map_ordered(spy, [(i,) for i in range(20)], overlap=2):
            seen.append(i)
    assert seen == [0, 1, 2]
    assert spy.active == 0 and len(spy.started) <= 5


def _spy_on(monkeypatch, name):
    """Record the threads that run ``monte_carlo``'s job ``name`` and how many run at once."""
    real = getattr(mc_module, name)
    spy = {"threads": set(), "active": 0, "peak": 0}
    lock = threading.Lock()

    def wrapped(*args):
        with lock:
            spy["active"] += 1
            spy["peak"] = max(spy["peak"], spy["active"])
            spy["threads"].add(threading.current_thread().name)
        try:
            time.sleep(0.2)  # long enough that the next job starts meanwhile, even on a loaded machine
            return real(*args)
        finally:
            with lock:
                spy["active"] -= 1

    monkeypatch.setattr(mc_module, name, wrapped)
    return spy


def _study_args(study):
    return (study.rig, study.scenario, study.modes, study.compensation, study.options)


def test_a_run_that_overlaps_its_chunks_gives_the_same_numbers(paper_study, monkeypatch):
    """threads=2 (each chunk on the 2-thread kernel, two chunks in flight) against threads=1 (one
    chunk at a time, single-threaded kernel): the same bits, per rotor and in the streamed summary."""
    samples = 5 * RNG_BLOCK - 77
    kw = dict(samples=samples, seed=7)
    ex = ExecutionOptions(chunk_size=RNG_BLOCK, engine="numba")
    one = monte_carlo(*_study_args(paper_study), **kw, execution=replace(ex, threads=1))
    spy = _spy_on(monkeypatch, "simulate_blocks")
    two = monte_carlo(*_study_args(paper_study), **kw, execution=replace(ex, threads=2))
    assert spy["peak"] == 2 and any(t.startswith("tolerance-job") for t in spy["threads"])
    for m in one:
        for k in one[m]:
            np.testing.assert_array_equal(one[m][k], two[m][k], err_msg=f"{m} {k}")

    monkeypatch.undo()
    stats = []
    for threads in (1, 2):
        spy = _spy_on(monkeypatch, "summarise_blocks")
        run = summarise_run(*_study_args(paper_study), threshold=0.05, keep=False, **kw,
                            execution=replace(ex, threads=threads))
        assert spy["peak"] == threads
        w = rank_windows(run.summary, 0.95, "percentile")
        spy = _spy_on(monkeypatch, "select_blocks")  # the second pass, regenerating the blocks
        stats.append({k: v.to_dict() for k, v in summary_statistics(run.summary, w, run.select(w), confidence=0.95, upper_limit="percentile").items()})
        assert spy["peak"] == threads
        monkeypatch.undo()
    assert stats[0] == stats[1]


def test_overlap_is_not_used_with_one_kernel_thread(paper_study, monkeypatch):
    """--threads 1 stays on one core: its chunks run one at a time, in the calling thread."""
    spy = _spy_on(monkeypatch, "simulate_blocks")
    monte_carlo(*_study_args(paper_study), samples=3 * RNG_BLOCK, seed=7, execution=ExecutionOptions(chunk_size=RNG_BLOCK, engine="numba", threads=1))
    assert spy["peak"] == 1 and spy["threads"] == {threading.current_thread().name}


FIRST_USE = """
import sys
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.monte_carlo import monte_carlo
from tolerance.study.study_file import load_study
st = load_study(sys.argv[1])
assert "numba" not in sys.modules
out = monte_carlo(st.rig, st.scenario, st.modes, st.compensation, st.options, samples=3 * 4096, seed=7,
                  execution=ExecutionOptions(chunk_size=4096, engine="numba", threads=2))
print(sorted(out))
"""


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_overlapped_chunks_of_a_fresh_process_on_numba_jit(tmp_path):
    """The first chunk imports numba (the JIT loader): overlapped chunks must not look it up half
    imported (they did: "partially initialized module 'numba' has no attribute 'get_num_threads'")."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    study = Path(__file__).resolve().parents[1] / "studies" / "zhou2022.toml"
    env = {**os.environ, "TOLERANCE_AOT": "0"}
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", FIRST_USE, str(study)], capture_output=True, text=True, env=env,
                           timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
