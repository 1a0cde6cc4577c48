"""The Dask backend (docs/cluster.md): bit-identical to one process whatever the workers, chunks and
finishing order; a worker lost mid-run changes nothing; an unreachable cluster is one line before any
work; an interruption cancels the tasks and leaves no folder."""

import json
import logging
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")
import dask  # noqa: E402  (installed with distributed)

from tolerance.analysis.accuracy import run_study  # noqa: E402
from tolerance.cli import main  # noqa: E402
from tolerance.errors import ClusterError  # noqa: E402
from tolerance.results.distributions import distributions_bytes  # noqa: E402
from tolerance.simulation import backends  # noqa: E402
from tolerance.simulation import monte_carlo as mc_module  # noqa: E402
from tolerance.simulation.backends import (  # noqa: E402
    DaskBackend,
    LocalBackend,
    open_backend,
    parse_cluster,
    restore_environ,
)
from tolerance.simulation.execution import ExecutionOptions  # noqa: E402
from tolerance.simulation.monte_carlo import monte_carlo, simulate_blocks, summarise_blocks  # noqa: E402
from tolerance.simulation.random import RNG_BLOCK  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "zhou2022.toml"
SAMPLES = 11 * RNG_BLOCK - 1234  # 11 random blocks, the last one partial
SEED = 20261215


def _local_client():
    """A LocalCluster of 2 worker processes and its client, and the environment to restore after them."""
    environ = dict(os.environ)  # the nannies set OMP_NUM_THREADS=1 … here; later tests' processes must not see it
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=logging.ERROR)
    c = distributed.Client(cluster, set_as_default=False)
    c.wait_for_workers(2, timeout=60)
    restore_environ(environ)
    return c, cluster, environ


@pytest.fixture(scope="module")
def client(paper_study):
    # compile (or load) the engine here first, so that the workers load it from numba's cache
    _mc(paper_study, samples=RNG_BLOCK)
    c, cluster, environ = _local_client()
    yield c
    c.close()
    cluster.close()
    restore_environ(environ)


@pytest.fixture
def own_client(client):
    """A cluster of its own for a test that kills a worker: the shared one then never waits on a
    nanny's restart (in the full suite one restart did not come back within 240 s)."""
    c, cluster, environ = _local_client()
    yield c
    c.close()
    cluster.close()
    restore_environ(environ)


def _mc(study, samples=SAMPLES, blocks=None, **execution):
    return monte_carlo(study.rig, study.scenario, study.modes, study.compensation, study.options,
                       samples=samples, seed=SEED, execution=ExecutionOptions(**execution), blocks=blocks)


@pytest.fixture(scope="module")
def reference(paper_study):
    """The one-process run."""
    return _mc(paper_study, chunk_size=RNG_BLOCK, workers=1, threads=1)


def _same(a, b):
    assert a.keys() == b.keys()
    for mode in a:
        for key in ("max_gap", "std_gap", "in_limits"):
            np.testing.assert_array_equal(a[mode][key], b[mode][key], err_msg=f"{mode} {key}")


def _run_tasks(client, prefix="simulate_blocks-"):
    return client.run_on_scheduler(
        lambda dask_scheduler, p=prefix: [str(k) for k in dask_scheduler.tasks if str(k).startswith(p)])


# --- the value of --cluster ------------------------------------------------------------------------

@pytest.mark.parametrize("text, kind", [("local", "local"), ("local:3", "local"), ("tcp://127.0.0.1:8786", "address"),
                                        ("tls://sched.example:8786", "address"), ("tcp://[::1]:8786", "address")])
def test_parse_cluster_forms(text, kind):
    assert parse_cluster(text).kind == kind
    assert parse_cluster("local:3").n_workers == 3


@pytest.mark.parametrize("text, says", [("bogus", "not a cluster"), ("local:0", "local:N"), ("local:two", "local:N"),
                                        ("http://h:1", "scheme"), ("tcp://host", "tcp://HOST:PORT"),
                                        ("tcp://h:port", "tcp://HOST:PORT"), ("missing/sched.json", "no such")])
def test_parse_cluster_refuses_with_one_line(text, says):
    with pytest.raises(ClusterError) as e:
        parse_cluster(text)
    msg = str(e.value)
    # named as a Python caller wrote it; the command line names --cluster (test_cli_cluster_errors…)
    assert says in msg and "\n" not in msg and msg.startswith(f"cluster={text!r}: ")


def test_cli_names_the_cluster_option(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", str(STUDY), "-o", str(tmp_path / "x"), "--cluster", "bogus"])
    assert e.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith(
        "tolerance run: error: argument --cluster: 'bogus': not a cluster; use ")


def test_scheduler_file_form(tmp_path):
    f = tmp_path / "scheduler.json"
    f.write_text("{}")
    assert parse_cluster(str(f)).kind == "scheduler_file"
    with pytest.raises(ClusterError, match="no address"):
        open_backend(cluster=str(f))


def test_dask_stays_unimported():
    """``import tolerance`` and the modules of a plain run do not import dask."""
    code = ("import sys, tolerance, tolerance.cli, tolerance.analysis.accuracy, tolerance.simulation.backends; "
            "print([m for m in ('dask', 'distributed') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout
    assert out.strip() == "[]"


# --- bit-identical ---------------------------------------------------------------------------------

@pytest.mark.parametrize("chunk", [RNG_BLOCK, 3 * RNG_BLOCK, 16 * RNG_BLOCK])
def test_bit_identical_to_one_process(client, paper_study, reference, chunk):
    with DaskBackend(client) as b:
        _same(reference, _mc(paper_study, chunk_size=chunk, backend=b))


def test_blocks_slice_on_dask(client, paper_study, reference):
    with DaskBackend(client) as b:
        part = _mc(paper_study, chunk_size=2 * RNG_BLOCK, backend=b, blocks=(3, 11))
    lo = 3 * RNG_BLOCK
    for mode in reference:
        np.testing.assert_array_equal(part[mode]["max_gap"], reference[mode]["max_gap"][lo:])


def slow_early_blocks(task, first, last):
    """simulate_blocks, with the first blocks the slowest, so that they finish last."""
    time.sleep(max(0.0, 0.6 - 0.15 * first))
    return simulate_blocks(task, first, last)


def test_out_of_order_completion_gives_the_same_numbers(client, paper_study, reference, monkeypatch):
    monkeypatch.setattr(mc_module, "simulate_blocks", slow_early_blocks)
    seen = []
    with distributed.get_task_stream(client=client) as ts, DaskBackend(client) as b:
        out = _mc(paper_study, chunk_size=RNG_BLOCK, backend=b, progress=seen.append)
    _same(reference, out)
    stops = {}
    for t in ts.data:
        key = str(t["key"])
        if key.startswith("slow_early_blocks-"):
            stops[int(key.rsplit("-", 1)[1])] = max(s["stop"] for s in t["startstops"] if s["action"] == "compute")
    order = sorted(stops, key=stops.get)
    assert order != sorted(order), "the tasks finished in block order; the test shows nothing"
    assert sum(seen) == SAMPLES and seen[-1] == SAMPLES - 10 * RNG_BLOCK  # progress in block order


def first_slow(i, n, x):
    time.sleep(1.0 if i == 0 else 0.02)  # the other worker runs the next ones meanwhile
    return i, time.time(), x


def test_map_ordered_yields_in_job_order(client):
    """Any top-level function and jobs: results in job order although the first job finishes after others;
    a large argument shared by every job is sent once."""
    shared = np.arange(100_000.0)
    jobs = [(i, 6, shared) for i in range(6)]
    with DaskBackend(client) as b:
        got = list(b.map_ordered(first_slow, jobs))
    assert [g[0] for g in got] == list(range(6))
    assert got[0][1] > min(g[1] for g in got[1:])  # job 0 finished after another job: out of order
    assert all(np.array_equal(g[2], shared) for g in got)
    assert list(LocalBackend(1).map_ordered(first_slow, jobs[:2]))[1][0] == 1


def test_an_equal_shared_argument_is_sent_once_per_backend(client, monkeypatch):
    """A run that maps many times (an adaptive run's rounds, the second pass) sends an equal task once,
    even as a new object; a different one is sent again. It is sent as a task, not scattered, so that
    the scheduler can make it again if the workers holding it are lost."""
    from tolerance.simulation.backends import same_object

    sent = []
    with DaskBackend(client) as b:
        real = b.client.submit

        def submit(fn, *args, **kw):
            if fn is same_object:
                sent.append(args[0])
            return real(fn, *args, **kw)

        monkeypatch.setattr(b.client, "submit", submit)
        monkeypatch.setattr(b.client, "scatter", lambda *a, **k: pytest.fail("a shared argument was scattered"))
        for shared in (np.arange(1000.0), np.arange(1000.0), np.arange(1001.0)):
            got = list(b.map_ordered(first_slow, [(i, 3, shared) for i in range(1, 4)]))
            assert all(np.array_equal(g[2], shared) for g in got)
        # what the scheduler holds for them: tasks it can run again, not data only a worker has
        held = client.run_on_scheduler(_held_tasks)
    assert [len(x) for x in sent] == [1000, 1001]
    assert len(held) == 2 and all(held.values()), held


def _held_tasks(dask_scheduler):
    """Each shared-argument task the scheduler knows → whether it has a task spec to run again."""
    return {str(k): ts.run_spec is not None for k, ts in dask_scheduler.tasks.items() if str(k).startswith("shared-")}


def pid_of(i):
    return os.getpid()


@pytest.mark.parametrize("context", [None, pytest.param("spawn", marks=pytest.mark.slow)])  # spawn: slow, in .ci/run
def test_local_backend_keeps_its_pool_while_open(context):
    """Inside `with`, the job lists of a run share one pool of the start method asked for (the
    allocation asks for spawn); outside, each list has its own, as before."""
    jobs = [(i,) for i in range(4)]
    with LocalBackend(2, mp_context=context) as b:
        first, second = set(b.map_ordered(pid_of, jobs)), set(b.map_ordered(pid_of, jobs))
        assert os.getpid() not in first | second and len(first | second) <= 2  # the same two processes
        assert [r[0] for r in b.map_ordered(first_slow, [(i, 4, None) for i in range(4)])] == [0, 1, 2, 3]  # in order
    assert set(b.map_ordered(pid_of, jobs)).isdisjoint(first | second)  # closed with the block: a new pool
    b = LocalBackend(2)
    assert set(b.map_ordered(pid_of, jobs)).isdisjoint(b.map_ordered(pid_of, jobs))


def test_blas_threads_are_set_and_put_back():
    import threading

    import scipy.optimize  # noqa: F401 - loads SciPy's OpenBLAS

    from tolerance.analysis.allocation.blas import blas_threads, blas_threads_set

    n = blas_threads()
    if n is None:
        pytest.skip("no OpenBLAS found in this process")
    other = 1 if n != 1 else 2
    entered, leave = threading.Event(), threading.Event()

    def hold():
        with blas_threads_set(other):
            entered.set()
            leave.wait(10)

    t = threading.Thread(target=hold)
    t.start()
    entered.wait(10)
    with blas_threads_set(other):
        assert blas_threads() == other
    assert blas_threads() == other  # the other thread's block still runs
    leave.set()
    t.join()
    assert blas_threads() == n
    with blas_threads_set(None):
        assert blas_threads() == n


def test_run_study_on_scheduler_file_and_local_n(client, tmp_path):
    """The same statistics and per-rotor numbers as the local run, on a cluster reached through a
    scheduler file and on a fresh local:1 cluster; the backend is recorded."""
    local = run_study(STUDY, samples=SAMPLES, seed=SEED, execution=ExecutionOptions(chunk_size=2 * RNG_BLOCK))
    f = tmp_path / "scheduler.json"
    f.write_text(json.dumps({"address": client.scheduler.address}))
    environ = dict(os.environ)
    for cluster in (str(f), "local:1"):
        res = run_study(STUDY, samples=SAMPLES, seed=SEED, execution=ExecutionOptions(cluster=cluster))
        assert dict(os.environ) == environ  # a started cluster's nannies leave no OMP_NUM_THREADS=1 … behind
        _same(local.per_rotor, res.per_rotor)
        assert res.to_dict()["modes"] == local.to_dict()["modes"]
        # the summaries were made on the workers: the report's distribution data is the same file
        assert distributions_bytes(res.distributions, SAMPLES) == distributions_bytes(local.distributions, SAMPLES)
        prov = res.provenance["backend"]
        assert prov["kind"] == "dask" and prov["cluster"] == cluster
        assert prov["workers"] == (2 if cluster == str(f) else 1)
        assert res.provenance["workers"] == prov["workers"]  # the cluster's workers, not --workers' 1
        assert res.provenance["chunk_size"] >= backends.DASK_MIN_CHUNK
    assert local.provenance["backend"] == {"kind": "local", "workers": 1}


def test_conflicting_options_are_one_line(client):
    # from Python, the errors name the arguments as the caller wrote them
    with pytest.raises(ClusterError, match="^workers=2: cannot be combined with a cluster"):
        run_study(STUDY, samples=RNG_BLOCK, seed=1, execution=ExecutionOptions(workers=2, cluster=client.scheduler.address))
    with pytest.raises(ClusterError, match="^threads=4: applies to one process"):
        run_study(STUDY, samples=RNG_BLOCK, seed=1, execution=ExecutionOptions(threads=4, client=client))


# --- faults ----------------------------------------------------------------------------------------

class KillOnce(distributed.WorkerPlugin):
    """Ends the worker process (as a crash would) when job ``index`` of a run of ``prefix`` starts,
    once: the marker file says it happened."""

    name = "tolerance-kill-once"

    def __init__(self, marker, prefix, index):
        self.marker, self.prefix, self.index = str(marker), prefix, index

    def transition(self, key, start, finish, **kwargs):
        k = str(key)
        if finish == "executing" and k.startswith(self.prefix) and k.endswith(f"-{self.index}") \
                and not os.path.exists(self.marker):
            Path(self.marker).write_text(str(os.getpid()))
            os._exit(1)


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_worker_lost_mid_run_changes_nothing(own_client, paper_study, reference, tmp_path):
    marker = tmp_path / "killed"
    own_client.register_plugin(KillOnce(marker, "simulate_blocks-", 4))
    with DaskBackend(own_client) as b:
        out = _mc(paper_study, chunk_size=RNG_BLOCK, backend=b)
    assert marker.exists(), "no worker was killed; the test shows nothing"
    _same(reference, out)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_cluster_is_one_line_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(backends, "CONNECT_TIMEOUT", 1.0)

    def no_work(*a, **k):
        raise AssertionError("a block was simulated")

    monkeypatch.setattr(mc_module, "simulate_blocks", no_work)
    monkeypatch.setattr(mc_module, "summarise_blocks", no_work)
    out = tmp_path / "run"
    rc = main(["run", str(STUDY), "-o", str(out), "--samples", "5000", "--no-report", "--no-progress",
               "--cluster", f"tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.count("\n") == 1 and err.startswith("error: cluster 'tcp://127.0.0.1:") and "dask scheduler" in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_a_port_that_is_not_a_scheduler_is_one_line_not_a_hang(tmp_path, monkeypatch, capsys):
    """Something listens but never speaks Dask (a web server, the dashboard port): Dask's connect
    timeout leaves out the handshake, so the deadline is ours."""
    import socket

    monkeypatch.setattr(backends, "CONNECT_TIMEOUT", 1.0)
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)  # accepts connections (in the kernel's backlog) and never answers
    port = server.getsockname()[1]
    t = time.perf_counter()
    try:
        rc = main(["run", str(STUDY), "-o", str(tmp_path / "run"), "--samples", "5000", "--no-report",
                   "--no-progress", "--cluster", f"tcp://127.0.0.1:{port}"])
    finally:
        server.close()
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and "no Dask scheduler answered" in err
    assert time.perf_counter() - t < 30
    assert list(tmp_path.iterdir()) == []


def gated_summaries(done, task, first, last, *args):
    """The first pass's job (summarise_blocks), leaving a marker file per block it finished in ``done``.
    Once block 0 is done, every other block is held until the file ``done/release`` exists (at most
    60 s; its marker is then ``held-B``), so the run cannot finish before it is interrupted however
    loaded the machine is."""
    held = first > 0 and (Path(done) / "0").exists()
    deadline = time.monotonic() + 60.0
    while held and not (Path(done) / "release").exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    out = summarise_blocks(task, first, last, *args)
    for b in range(first, last):
        (Path(done) / (f"held-{b}" if held else f"{b}")).touch()
    return out


def _ran(markers):
    """``(blocks run, blocks run after being held)`` from :func:`gated_summaries`' markers."""
    names = [p.name for p in markers.iterdir() if p.name != "release"]
    return len(names), sum(n.startswith("held-") for n in names)


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_interrupt_cancels_the_tasks(client, monkeypatch, tmp_path):
    import functools

    markers = tmp_path / "markers"
    markers.mkdir()
    monkeypatch.setattr(mc_module, "summarise_blocks", functools.partial(gated_summaries, str(markers)))
    queued = []

    def interrupt(n):
        queued.append(len(_run_tasks(client, "gated_summaries-")))
        raise KeyboardInterrupt

    try:
        with pytest.raises(KeyboardInterrupt):  # 40 tasks of one block; block 0 done, the others held
            run_study(STUDY, samples=40 * RNG_BLOCK, seed=SEED, execution=ExecutionOptions(chunk_size=RNG_BLOCK, client=client, progress=interrupt))
        assert queued and queued[0] > 2  # the interrupt came while tasks were waiting on the cluster
        deadline = time.monotonic() + 5.0
        while _run_tasks(client, "gated_summaries-") and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _run_tasks(client, "gated_summaries-") == []  # the scheduler forgot them: cancelled
    finally:
        (markers / "release").touch()  # the tasks already running on the 2 one-thread workers may finish
    time.sleep(2.0)  # time for every held task to have run had it not been cancelled
    ran, held = _ran(markers)
    # of the tasks held, only those the 2 one-thread workers were running when the cancel came
    assert (markers / "0").exists() and held <= 2 and ran < 40, f"{ran} of 40 blocks ran, {held} after being held"
    assert client.status == "running"  # a client handed in stays open


def test_ctrl_c_in_the_cli_leaves_no_folder(client, tmp_path, monkeypatch, capsys):
    import functools

    from tolerance.cli import progress

    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setattr(mc_module, "summarise_blocks", functools.partial(gated_summaries, str(marks)))

    def interrupt(self, n):
        raise KeyboardInterrupt

    monkeypatch.setattr(progress.Bars, "rotors", interrupt)
    out = tmp_path / "run"
    try:
        rc = main(["run", str(STUDY), "-o", str(out), "--samples", str(40 * RNG_BLOCK), "--chunk-size",
                   str(RNG_BLOCK), "--no-report", "--progress", "--cluster", client.scheduler.address])
    finally:
        (marks / "release").touch()
    err = capsys.readouterr().err
    assert rc == 130 and "interrupted" in err, (rc, err)
    time.sleep(2.0)
    ran, held = _ran(marks)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["marks"] and held <= 2 and 0 < ran < 40, (left, ran, held)


# --- sensitivity on the backend --------------------------------------------------------------------

SENS = ROOT / "studies" / "zhou2022-sensitivity.toml"


def _sens_setup(samples=16):
    from dataclasses import replace

    from tolerance.analysis.sensitivity.design import setup

    su = setup(SENS, samples=samples)
    keep = ("link1.dalpha", "link5.dtheta", "link4.da", "link6.dbeta")
    return replace(su, inputs=tuple(i for i in su.inputs if i.name in keep))


def test_sensitivity_on_dask_is_bit_identical(client, monkeypatch):
    """Rows in several tasks (fewer rows per task than by default, so that there are several) and the
    analyses as tasks: the rows, indices and intervals of the one-process run; progress per task."""
    from tolerance.analysis.sensitivity import evaluate as evaluate_module
    from tolerance.analysis.sensitivity.design import sample
    from tolerance.analysis.sensitivity.evaluate import evaluate
    from tolerance.analysis.sensitivity.run import run_sensitivity

    su = _sens_setup()
    local = run_sensitivity(su)
    _, X = sample(su)
    ref = evaluate(su, X)
    monkeypatch.setattr(evaluate_module, "DASK_MIN_CHUNK", 50)
    seen = []
    with DaskBackend(client) as b:
        rows = evaluate(su, X, backend=b)
    res = run_sensitivity(su, execution=ExecutionOptions(client=client, progress=lambda stage, n, total: seen.append((stage, n, total))))
    for m in ref:
        for o in su.outputs:
            np.testing.assert_array_equal(rows[m][o], ref[m][o], err_msg=f"{m} {o}")
    assert json.dumps(res.to_dict()["modes"], sort_keys=True) == json.dumps(local.to_dict()["modes"], sort_keys=True)
    model = [n for stage, n, _ in seen if stage == "model"]
    assert model == [50] * (su.rows // 50) + [su.rows % 50]
    assert sum(1 for stage, *_ in seen if stage == "analysis") == res.timing["analyses"] > 1
    prov = res.provenance
    assert prov["backend"]["kind"] == "dask" and prov["backend"]["workers"] == 2 and prov["threads"] == 1
    assert prov["engine"] == local.provenance["engine"] == "numba"
    assert not _run_tasks(client, "dock_rows-")  # nothing left on the scheduler


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_sensitivity_worker_lost_mid_run_changes_nothing(own_client, tmp_path, monkeypatch):
    """A task carries its rows in the graph, so a task of a lost worker runs again elsewhere."""
    from tolerance.analysis.sensitivity import evaluate as evaluate_module
    from tolerance.analysis.sensitivity.design import sample
    from tolerance.analysis.sensitivity.evaluate import evaluate

    su = _sens_setup()
    _, X = sample(su)
    ref = evaluate(su, X)
    monkeypatch.setattr(evaluate_module, "DASK_MIN_CHUNK", 40)  # 4 tasks
    marker = tmp_path / "killed"
    own_client.register_plugin(KillOnce(marker, "dock_rows-", 2))
    with DaskBackend(own_client) as b:
        got = evaluate(su, X, backend=b)
    assert marker.exists(), "no worker was killed; the test shows nothing"
    for m in ref:
        for o in su.outputs:
            np.testing.assert_array_equal(got[m][o], ref[m][o], err_msg=f"{m} {o}")


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_cli_sensitivity_on_a_local_cluster(client, tmp_path, capsys):
    """`tolerance sensitivity --cluster local:2` end to end: the numbers of `--workers 1`; the backend recorded."""
    a, b = tmp_path / "one", tmp_path / "dask"
    common = ["sensitivity", str(SENS), "--samples", "16", "--no-progress", "--no-report", "-q"]
    assert main([*common, "-o", str(a), "--workers", "1"]) == 0
    environ = dict(os.environ)
    assert main([*common, "-o", str(b), "--cluster", "local:2"]) == 0
    assert dict(os.environ) == environ
    assert capsys.readouterr().out.split() == [str(a), str(b)]
    one, two = (json.loads((d / "sensitivity.json").read_text()) for d in (a, b))
    assert one["modes"] == two["modes"]
    prov = json.loads((b / "provenance.json").read_text())
    assert prov["backend"]["kind"] == "dask" and prov["backend"]["cluster"] == "local:2"
    assert prov["backend"]["workers"] == 2 and prov["engine"] == "numba" and prov["workers"] == 1
    assert json.loads((a / "provenance.json").read_text())["backend"] == {"kind": "local", "workers": 1}


def test_cli_sensitivity_conflicting_options_are_one_line(client, tmp_path, capsys):
    out = tmp_path / "s"
    common = ["sensitivity", str(SENS), "--samples", "16", "--no-progress", "--no-report", "-o", str(out)]
    assert main([*common, "--workers", "2", "--cluster", "local:2"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --workers 2: cannot be combined with a cluster")
    assert main([*common, "--threads", "4", "--cluster", client.scheduler.address]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --threads 4: applies to one process")
    assert "Traceback" not in err and not out.exists()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make a test certificate")
def test_tls_cluster_needs_certificates_and_then_gives_the_local_numbers(tmp_path, paper_study):
    """A scheduler that speaks only TLS: without the client's certificates one line naming the Dask
    settings; with them (from Dask's configuration, as docs/cluster.md says) the local run's numbers."""
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out",
                    str(cert), "-days", "1", "-subj", "/CN=localhost",
                    "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"], check=True, capture_output=True)
    from distributed.security import Security

    sec = Security(tls_ca_file=str(cert), tls_client_cert=str(cert), tls_client_key=str(key),
                   tls_scheduler_cert=str(cert), tls_scheduler_key=str(key), tls_worker_cert=str(cert),
                   tls_worker_key=str(key), require_encryption=True)
    environ = dict(os.environ)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, protocol="tls://", security=sec,
                                  dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        restore_environ(environ)
        address = cluster.scheduler_address
        assert address.startswith("tls://")
        with pytest.raises(ClusterError, match=r"tls:// needs the client's certificates.*distributed\.comm\.tls"):
            run_study(STUDY, samples=2 * RNG_BLOCK, seed=SEED, execution=ExecutionOptions(cluster=address))
        with dask.config.set({"distributed.comm.tls.ca-file": str(cert), "distributed.comm.tls.client.cert": str(cert),
                              "distributed.comm.tls.client.key": str(key),
                              "distributed.comm.require-encryption": True}):
            res = run_study(STUDY, samples=2 * RNG_BLOCK, seed=SEED, execution=ExecutionOptions(cluster=address))
    restore_environ(environ)
    local = run_study(STUDY, samples=2 * RNG_BLOCK, seed=SEED)
    assert res.provenance["backend"]["scheduler"] == address
    assert json.dumps(res.to_dict()["modes"]) == json.dumps(local.to_dict()["modes"])


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_a_cluster_started_by_hand_with_the_dask_cli(tmp_path):
    """docs/cluster.md's recipe end to end: `dask scheduler --scheduler-file`, `dask worker
    --scheduler-file --nworkers 2 --nthreads 1`, then `tolerance run --cluster FILE` and `--cluster
    tcp://…`: the same results.json numbers as the one-process run."""
    dask_cli = Path(sys.executable).with_name("dask")
    if not dask_cli.exists():
        pytest.skip("no dask command beside this Python")
    sched_file = tmp_path / "scheduler.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    logs = open(tmp_path / "cluster.log", "w")
    procs = [subprocess.Popen([str(dask_cli), "scheduler", "--scheduler-file", str(sched_file), "--port", "0",
                               "--no-dashboard"], stdout=logs, stderr=logs, env=env)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sched_file.exists(), "the scheduler wrote no scheduler file"
        procs.append(subprocess.Popen([str(dask_cli), "worker", "--scheduler-file", str(sched_file), "--nworkers", "2",
                                       "--nthreads", "1", "--no-dashboard"], stdout=logs, stderr=logs, env=env))
        with distributed.Client(scheduler_file=str(sched_file), timeout=60) as c:
            c.wait_for_workers(2, timeout=90)
            address = c.scheduler.address
        common = ["--samples", str(3 * RNG_BLOCK), "--seed", str(SEED), "--no-report", "-q"]
        assert main(["run", str(STUDY), "-o", str(tmp_path / "local"), *common]) == 0
        for name, cluster in (("file", str(sched_file)), ("address", address)):
            assert main(["run", str(STUDY), "-o", str(tmp_path / name), "--cluster", cluster, *common]) == 0
            got = json.loads((tmp_path / name / "results.json").read_text())
            want = json.loads((tmp_path / "local" / "results.json").read_text())
            assert got["modes"] == want["modes"]
            backend = got["provenance"]["backend"]
            assert backend["kind"] == "dask" and backend["workers"] == 2 and backend["cluster"] == cluster
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        logs.close()
