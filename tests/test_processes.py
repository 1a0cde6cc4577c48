"""The processes of a command (tolerance.simulation.lifeline, docs/cluster.md#faults): worker processes end
with their parent, ``kill -9`` included; SIGTERM and SIGHUP end a command as Ctrl-C does (one line, exit
128 + the signal, nothing left beside the output folder); a ``--cluster`` address where something other
than a Dask scheduler answers, or nothing does, is one line and nothing more, also at the interpreter's
exit."""

import glob
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

psutil = pytest.importorskip("psutil")  # installed with dask.distributed

from tolerance.cli import main  # noqa: E402
from tolerance.simulation import lifeline  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "zhou2022.toml"
SENS = ROOT / "studies" / "zhou2022-sensitivity.toml"
ALLOC = ROOT / "studies" / "zhou2022-allocation.toml"
#: a run that keeps two workers busy for many seconds
LONG_RUN = ["run", str(STUDY), "--samples", "5000000", "--no-report", "--no-progress"]
#: an allocation whose verification keeps two spawned workers busy for many seconds
LONG_ALLOCATION = ["allocate", str(ALLOC), "--samples", "4000", "--verify-samples", "5000000", "--no-tradeoff",
                   "--no-report", "--no-progress"]
MESSAGE = "no results folder was written"


def _start(args, tmp_path, *, prelude: str = ""):
    """``tolerance ARGS`` in a fresh interpreter (``prelude`` run first), its output in files (a pipe
    would be held open by a lingering worker, and read would wait for it)."""
    code = f"import sys\n{prelude}\nfrom tolerance.cli import main\nsys.exit(main(sys.argv[1:]))"
    out, err = open(tmp_path / "stdout", "w+b"), open(tmp_path / "stderr", "w+b")  # noqa: SIM115
    p = subprocess.Popen([sys.executable, "-c", code, *map(str, args)], cwd=ROOT, stdout=out, stderr=err,
                         stdin=subprocess.DEVNULL)
    p.outputs = (out, err)
    return p


def _finish(p, timeout=120.0) -> tuple[int, str]:
    """The exit status and stderr of a process of :func:`_start`, less its ``note:`` lines (a compile of
    the kernel, on a machine without its cache)."""
    try:
        rc = p.wait(timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        raise
    out, err = p.outputs
    out.close()
    err.seek(0)
    text = err.read().decode("utf-8", "replace")
    err.close()
    return rc, "".join(line for line in text.splitlines(keepends=True) if not line.startswith("note: "))


#: the child processes that a test saw; killed after it, also when it failed (code without the fix leaves them)
_SEEN: list = []


@pytest.fixture(autouse=True)
def _reap():
    yield
    _gone_within(_SEEN, 0.0)
    _SEEN.clear()


def _workers(p, n: int, *, spawned: bool = False, within: float = 240.0) -> list:
    """The child processes of ``p`` once ``n`` of them run jobs (``spawned``: counted among those started
    by ``multiprocessing``'s spawn, not its resource tracker), and a moment more."""
    proc = psutil.Process(p.pid)
    deadline = time.monotonic() + within
    while time.monotonic() < deadline and p.poll() is None:
        try:
            kids = proc.children(recursive=True)
            count = [k for k in kids if not spawned or "spawn_main" in " ".join(k.cmdline())]
        except psutil.Error:
            count = []
        if len(count) >= n:
            time.sleep(0.5)
            kids = proc.children(recursive=True)
            _SEEN.extend(kids)
            return kids
        time.sleep(0.05)
    if p.poll() is None:
        p.kill()
    pytest.fail(f"the command did not start {n} workers (exit status {p.wait()})")


def _alive(procs) -> list:
    out = []
    for k in procs:
        try:
            if k.is_running() and k.status() != psutil.STATUS_ZOMBIE:
                out.append(k)
        except psutil.NoSuchProcess:
            pass
    return out


def _gone_within(procs, seconds: float) -> list:
    """The processes of ``procs`` still alive after up to ``seconds``; the ones left are killed."""
    deadline = time.monotonic() + seconds
    while _alive(procs) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = _alive(procs)
    for k in left:  # not to linger after a failed test
        try:
            k.kill()
        except psutil.Error:
            pass
    return left


def _partial(out: Path) -> bool:
    return bool(glob.glob(str(out.parent / f".{out.name}.partial-*")))


# --- workers end with their parent -------------------------------------------------------------------


@pytest.mark.slow  # processes of its own
def test_kill_9_of_a_run_ends_its_forked_workers(tmp_path):
    p = _start([*LONG_RUN, "--workers", "2", "-o", tmp_path / "runs" / "out"], tmp_path)
    kids = _workers(p, 2)
    os.kill(p.pid, signal.SIGKILL)
    assert _finish(p)[0] == -signal.SIGKILL
    assert _gone_within(kids, 10.0) == []


@pytest.mark.slow  # processes of its own
def test_kill_9_of_allocate_ends_its_spawned_workers_and_the_resource_tracker(tmp_path):
    p = _start([*LONG_ALLOCATION, "--workers", "2", "-o", tmp_path / "runs" / "out"], tmp_path)
    kids = _workers(p, 2, spawned=True)
    assert any("resource_tracker" in " ".join(k.cmdline()) for k in kids)
    os.kill(p.pid, signal.SIGKILL)
    assert _finish(p)[0] == -signal.SIGKILL
    assert _gone_within(kids, 15.0) == []  # the tracker too: its pipe closes with the last worker


@pytest.mark.slow  # processes of its own
def test_a_spawned_pool_of_a_killed_parent_ends(tmp_path):
    """The pool of :class:`LocalBackend` with ``mp_context="spawn"``, outside the command line."""
    code = ("from tolerance.simulation.backends import LocalBackend; import time; "
            "b = LocalBackend(2, mp_context='spawn'); list(b.map_ordered(time.sleep, [(60,), (60,), (60,)]))")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids = _workers(p, 2, spawned=True, within=60)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(30)
    assert _gone_within(kids, 10.0) == []


@pytest.mark.slow  # processes of its own (a local Dask cluster)
def test_kill_9_of_a_run_on_a_local_cluster_ends_its_dask_workers(tmp_path):
    p = _start([*LONG_RUN, "--cluster", "local:2", "-o", tmp_path / "runs" / "out"], tmp_path)
    kids = _workers(p, 2, spawned=True)
    os.kill(p.pid, signal.SIGKILL)
    assert _finish(p)[0] == -signal.SIGKILL
    assert _gone_within(kids, 15.0) == []


def test_a_worker_whose_parent_is_already_gone_ends_at_once(monkeypatch):
    """The race of a parent that dies before its worker's initializer runs."""
    ended = []
    monkeypatch.setattr(os, "_exit", lambda code: ended.append(code))
    monkeypatch.setattr(threading.Thread, "start", lambda self: ended.append("watching"))
    before = {s: signal.getsignal(s) for s in lifeline.SIGNALS}
    try:
        lifeline.watch_parent(os.getppid() + 1)
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    assert ended[0] == 1


def test_a_forked_worker_does_not_keep_the_parents_handler_but_keeps_an_ignored_signal(monkeypatch):
    """A forked worker inherits the command's SIGTERM handler (it would raise in the worker's job when the
    pool terminates it); a signal the parent ignores (nohup) stays ignored."""
    monkeypatch.setattr(threading.Thread, "start", lambda self: None)
    before = {s: signal.getsignal(s) for s in lifeline.SIGNALS}
    try:
        signal.signal(signal.SIGTERM, lambda *a: None)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        lifeline.watch_parent(os.getppid())
        after = {s: signal.getsignal(s) for s in lifeline.SIGNALS}
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    assert after == {signal.SIGTERM: signal.SIG_DFL, signal.SIGHUP: signal.SIG_IGN}


def test_a_deferred_signal_comes_at_the_end_and_a_second_at_once():
    before = signal.getsignal(signal.SIGINT)
    steps = []
    with pytest.raises(KeyboardInterrupt):
        with lifeline.signals_deferred():
            signal.raise_signal(signal.SIGINT)
            steps.append("held")  # not interrupted here
    assert steps == ["held"] and signal.getsignal(signal.SIGINT) is before
    with pytest.raises(KeyboardInterrupt):
        with lifeline.signals_deferred():
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGINT)
            steps.append("not reached")
    assert steps == ["held"] and signal.getsignal(signal.SIGINT) is before


# --- SIGTERM and SIGHUP as Ctrl-C ----------------------------------------------------------------------


@pytest.mark.slow  # processes of its own
@pytest.mark.parametrize(("how", "workers"), [(signal.SIGTERM, "2"), (signal.SIGHUP, "1")])
def test_a_signal_mid_run_is_one_line_and_leaves_nothing(tmp_path, how, workers):
    out = tmp_path / "runs" / "out"
    p = _start([*LONG_RUN, "--workers", workers, "-o", out], tmp_path)
    kids = _workers(p, 2) if workers == "2" else []
    deadline = time.monotonic() + 120
    while not _partial(out) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    assert _partial(out) and p.poll() is None  # computing, its samples going into the partial folder
    os.kill(p.pid, how)
    rc, err = _finish(p)
    word = {signal.SIGTERM: "terminated", signal.SIGHUP: "hung up"}[how]
    assert (rc, err) == (128 + how, f"{word}; {MESSAGE}\n")
    assert list(out.parent.iterdir()) == []  # no claim, no partial folder
    assert _gone_within(kids, 10.0) == []


@pytest.mark.slow  # processes of its own (spawned workers)
def test_sigterm_of_allocate_is_one_line_and_leaves_nothing(tmp_path):
    out = tmp_path / "runs" / "out"
    p = _start([*LONG_ALLOCATION, "--workers", "2", "-o", out], tmp_path)
    kids = _workers(p, 2, spawned=True)
    os.kill(p.pid, signal.SIGTERM)
    assert _finish(p) == (143, f"terminated; {MESSAGE}\n")
    assert list(out.parent.iterdir()) == []
    assert _gone_within(kids, 15.0) == []


@pytest.mark.slow  # processes of its own (a local Dask cluster)
@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_a_local_cluster_starts_closes_it_quietly(tmp_path, how):
    """Dask cannot close a cluster whose workers are still starting (its exit hook prints an
    AssertionError): the signal waits for the start, then the cluster is closed as usual."""
    out = tmp_path / "runs" / "out"
    p = _start([*LONG_RUN, "--cluster", "local:2", "-o", out], tmp_path)
    kids = _workers(p, 1, spawned=True)  # while the others start
    os.kill(p.pid, how)
    rc, err = _finish(p)
    assert (rc, err) == ((143, f"terminated; {MESSAGE}\n") if how == signal.SIGTERM
                         else (130, f"interrupted; {MESSAGE}\n"))
    assert list(out.parent.iterdir()) == []
    assert _gone_within(kids, 15.0) == []


def _signal_on_first_rotors(monkeypatch, how):
    from tolerance.cli import progress

    sent = []

    def rotors(self, n):
        if not sent:
            sent.append(how)
            os.kill(os.getpid(), how)

    monkeypatch.setattr(progress.Bars, "rotors", rotors)
    return sent


def test_sigterm_in_process_cleans_up_and_puts_the_handlers_back(tmp_path, monkeypatch, capsys):
    before = {s: signal.getsignal(s) for s in lifeline.SIGNALS}
    sent = _signal_on_first_rotors(monkeypatch, signal.SIGTERM)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        rc = main(["run", str(STUDY), "-o", str(tmp_path / "runs" / "out"), "--samples", "20000", "--no-report",
                   "--progress"])
        after = signal.getsignal(signal.SIGTERM)
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    assert sent and rc == 143
    assert capsys.readouterr().err.splitlines()[-1] == f"terminated; {MESSAGE}"
    assert list((tmp_path / "runs").iterdir()) == [] and after is signal.SIG_DFL


def test_an_ignored_sighup_stays_ignored(tmp_path, monkeypatch):
    """``nohup tolerance run …``: the hang-up does not end the run."""
    before = signal.getsignal(signal.SIGHUP)
    sent = _signal_on_first_rotors(monkeypatch, signal.SIGHUP)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        rc = main(["run", str(STUDY), "-o", str(tmp_path / "out"), "--samples", "20000", "--no-report",
                   "--progress"])
        after = signal.getsignal(signal.SIGHUP)
    finally:
        signal.signal(signal.SIGHUP, before)
    assert sent and rc == 0 and (tmp_path / "out" / "results.json").is_file() and after is signal.SIG_IGN


# --- a --cluster address that is not a Dask scheduler ----------------------------------------------


class _Server:
    """A loopback port where something other than a Dask scheduler listens: ``http`` answers whatever
    it gets with an HTTP error, as a web server or a proxy does; ``closes`` accepts and closes;
    ``webserver`` is Python's http.server; ``full`` accepts nothing, its queue full, so that a
    connection attempt gets no answer, as for an address no host has."""

    def __init__(self, kind: str):
        self.kind = kind
        self.extra = []
        if kind == "webserver":
            from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

            self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), SimpleHTTPRequestHandler)
            self.port = self.httpd.server_address[1]
            threading.Thread(target=self.httpd.serve_forever, daemon=True).start()
            return
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        if kind == "full":
            self.sock.listen(0)
            for _ in range(4):  # fill the accept queue: further connection attempts are not answered
                c = socket.socket()
                c.setblocking(False)
                try:
                    c.connect(("127.0.0.1", self.port))
                except BlockingIOError:
                    pass
                self.extra.append(c)
            return
        self.sock.listen(16)
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self._answer, args=(conn,), daemon=True).start()

    def _answer(self, conn):
        try:
            if self.kind == "http":
                conn.settimeout(30)
                conn.recv(65536)
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Type: text/html\r\nContent-Length: 11\r\n\r\n"
                             b"bad request")
        except OSError:
            pass
        finally:
            conn.close()

    def close(self):
        if self.kind == "webserver":
            self.httpd.shutdown()
            self.httpd.server_close()
        else:
            self.sock.close()
        for c in self.extra:
            c.close()


@pytest.fixture
def server(request):
    s = _Server(request.param)
    yield s
    s.close()


COMMANDS = {"run": ["run", str(STUDY), "--samples", "5000"], "sensitivity": ["sensitivity", str(SENS)],
            "allocate": ["allocate", str(ALLOC)]}
SAYS = {"http": "but not as a Dask scheduler", "closes": "but not as a Dask scheduler",
        "full": "no Dask scheduler answered within 1 s", "webserver": "Dask"}


@pytest.mark.slow  # processes of its own (a fresh interpreter, to see what it prints at its exit)
@pytest.mark.parametrize(("command", "server"), [(c, k) for c in COMMANDS for k in ("http", "closes")]
                         + [("run", "full"), ("run", "webserver")], indirect=["server"])
def test_a_cluster_address_that_is_not_a_scheduler_is_one_line_and_nothing_after(tmp_path, command, server):
    out = tmp_path / "runs" / "out"
    address = f"tcp://127.0.0.1:{server.port}"
    t = time.monotonic()
    p = _start([*COMMANDS[command], "-o", out, "--no-report", "--no-progress", "--cluster", address], tmp_path,
               prelude="from tolerance.simulation import backends; backends.CONNECT_TIMEOUT = 1.0")
    rc, err = _finish(p, timeout=120)
    assert rc == 1 and err.count("\n") == 1 and err.startswith(f"error: cluster '{address}': "), err
    assert SAYS[server.kind] in err and "memory" not in err
    assert time.monotonic() - t < 60
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


@pytest.mark.parametrize("server", ["http", "closes"], indirect=True)
def test_an_answer_that_is_not_dask_is_named_as_such(server):
    from tolerance.errors import ClusterError
    from tolerance.simulation.backends import open_backend

    with pytest.raises(ClusterError, match="something answered there but not as a Dask scheduler"):
        open_backend(cluster=f"tcp://127.0.0.1:{server.port}", connect_timeout=2.0)


def test_finalizers_cut_short_by_an_interrupt_print_nothing_after_its_line(tmp_path):
    """An object whose finalizer fails at exit because an interrupt cut its work short (as an LLVM
    module of a stopped compile can) adds no "Exception ignored" traceback after the one line."""
    script = tmp_path / "cut_short.py"
    script.write_text(
        "import argparse, sys\n"
        "from tolerance.cli import app\n"
        "class CutShort:\n"
        "    def __del__(self):\n"
        "        raise RuntimeError('finalizer of a half-built object')\n"
        "def command(args):\n"
        "    global held\n"
        "    held = CutShort()\n"
        "    raise KeyboardInterrupt\n"
        "parser = argparse.ArgumentParser()\n"
        "parser.set_defaults(func=command, debug=False)\n"
        "app.build_parser = lambda: parser\n"
        "sys.exit(app.main([]))\n"
    )
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    assert (p.returncode, p.stderr) == (130, "interrupted; no results folder was written\n")
