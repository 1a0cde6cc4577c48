"""Output folders: exclusive claims (concurrent runs), --force only on results folders, stale
leftovers of killed runs, unwritable locations and full disks, and one error line for anything."""

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tolerance.cli import main
from tolerance.results.output import MARKER

from .conftest import ROOT, STUDY_FILE

RUN = ["run", str(STUDY_FILE), "--samples", "2000", "--no-report", "--no-progress", "-q"]


def _cli(*args):
    return subprocess.Popen([sys.executable, "-m", "tolerance", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def test_two_runs_into_one_folder_exactly_one_wins(tmp_path):
    out = tmp_path / "same"
    procs = [_cli(*RUN[:3], "20000", *RUN[4:], "-o", str(out)) for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    codes = sorted(r[0] for r in results)
    assert codes == [0, 1], results
    loser = next(err for code, err in results if code == 1)
    line = _one_error_line(loser)
    assert "another tolerance run" in line or "holds an earlier run" in line
    assert (out / "results.json").is_file() and (out / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same"]  # no claim, no partial folder left


def test_force_replaces_only_a_results_folder(tmp_path, capsys):
    doc = tmp_path / "mine"
    doc.mkdir()
    (doc / "thesis.docx").write_text("precious")
    assert main([*RUN, "-o", str(doc), "--force"]) == 1
    assert "did not write" in _one_error_line(capsys.readouterr().err)
    assert (doc / "thesis.docx").read_text() == "precious" and len(list(doc.iterdir())) == 1
    run = tmp_path / "run"
    assert main([*RUN, "-o", str(run)]) == 0
    first = json.loads((run / "results.json").read_text())["provenance"]["started_utc"]
    assert main([*RUN, "-o", str(run)]) == 1  # no --force: refused
    assert "holds an earlier run" in _one_error_line(capsys.readouterr().err)
    assert main([*RUN, "--seed", "5", "-o", str(run), "--force"]) == 0
    assert json.loads((run / "results.json").read_text())["seed"] == 5 and first
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([*RUN, "-o", str(empty)]) == 0


def test_working_directory_is_never_an_output(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("x")
    for target in (".", str(tmp_path.parent)):
        assert main([*RUN, "-o", target, "--force"]) == 1
        assert "working directory" in _one_error_line(capsys.readouterr().err)
    assert (tmp_path / "keep.txt").is_file()


def test_killed_run_leaves_nothing_that_blocks_the_next(tmp_path):
    """kill -9 during the write phase: the next run takes over the stale claim and removes the
    partial folder."""
    out = tmp_path / "r"
    code = ("import sys, time; from tolerance.results.output import write_folder; "
            "write_folder(sys.argv[1], lambda tmp: (open(tmp / 'half.json', 'w').write('{'), time.sleep(60)))")
    p = subprocess.Popen([sys.executable, "-c", code, str(out)], cwd=ROOT)
    claim = tmp_path / ".r.claim"
    for _ in range(200):
        if claim.exists() and any(q.name.startswith(".r.partial") for q in tmp_path.iterdir()):
            break
        time.sleep(0.05)
    else:
        p.kill()
        pytest.fail("the writer did not start")
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert claim.exists() and not out.exists()
    assert main([*RUN, "-o", str(out)]) == 0
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r"]


def test_a_live_claim_refuses_a_second_writer_and_a_dead_one_does_not(tmp_path, capsys):
    import fcntl

    out = tmp_path / "busy"
    claim = tmp_path / ".busy.claim"
    claim.write_text(json.dumps({"host": "h", "pid": 12345, "claimed_utc": "now"}))
    fd = os.open(claim, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a live holder
    try:
        assert main([*RUN, "-o", str(out)]) == 1
    finally:
        os.close(fd)  # the holder goes away: its lock with it
    line = _one_error_line(capsys.readouterr().err)
    assert "another tolerance run (pid 12345" in line and not out.exists()
    claim.write_text("")  # a claim file left empty by a crash while it was written
    assert main([*RUN, "-o", str(out)]) == 0 and not claim.exists()


def test_a_run_into_a_name_never_touches_the_partial_folder_of_a_longer_name(tmp_path):
    """`-o zhou` must not clean up what a live run into `zhou.v2` is writing."""
    live = tmp_path / f".zhou.v2.partial-{os.getpid()}-abc"
    live.mkdir()
    (live / "results.json").write_text("{}")
    dead = tmp_path / ".zhou.partial-999999999-x"  # a killed run into zhou itself
    dead.mkdir()
    assert main([*RUN, "-o", str(tmp_path / "zhou")]) == 0
    assert (live / "results.json").is_file() and not dead.exists()


def test_symlinks_and_folders_inside_results_folders_are_refused(tmp_path, capsys):
    run = tmp_path / "run"
    assert main([*RUN, "-o", str(run)]) == 0
    assert main([*RUN, "-o", str(run / "sub")]) == 1
    assert "inside the results folder" in _one_error_line(capsys.readouterr().err)
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    assert main([*RUN, "-o", str(tmp_path / "link")]) == 1
    assert "symbolic link" in _one_error_line(capsys.readouterr().err)
    assert list((tmp_path / "real").iterdir()) == []


def test_interrupt_while_rendering_the_report_keeps_the_results(tmp_path, monkeypatch, capsys):
    import tolerance.report.render as render

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "write_report", interrupted)
    out = tmp_path / "r"
    assert main(["run", str(STUDY_FILE), "--samples", "2000", "--no-progress", "-q", "-o", str(out)]) == 130
    assert "report not written (interrupted" in capsys.readouterr().err
    assert (out / "results.json").is_file() and (out / MARKER).is_file()


def test_sigterm_while_rendering_the_report_keeps_the_results(tmp_path, monkeypatch, capsys):
    import tolerance.report.render as render
    from tolerance.simulation.lifeline import Terminated

    def terminated(*a, **k):
        raise Terminated(signal.SIGTERM)

    monkeypatch.setattr(render, "write_report", terminated)
    out = tmp_path / "r"
    assert main(["run", str(STUDY_FILE), "--samples", "2000", "--no-progress", "-q", "-o", str(out)]) == 143
    assert "report not written (terminated while rendering it)" in capsys.readouterr().err
    assert (out / "results.json").is_file() and (out / MARKER).is_file()


@pytest.mark.parametrize("command", [
    ["run", str(STUDY_FILE), "--samples", "2000"],
    ["sensitivity", str(ROOT / "studies" / "zhou2022-sensitivity.toml"), "--method", "morris", "--samples", "4"],
])
def test_the_results_are_in_place_before_the_report_starts(tmp_path, monkeypatch, capsys, command):
    """The report renders into the finished folder: a report that fails (or hangs, and is
    interrupted) costs the report, never the results; one line says how to render it again."""
    import tolerance.report.render as render

    seen = {}

    def failing(folder, *a, **k):
        folder = Path(folder)
        seen["folder"] = folder
        seen["files"] = sorted(p.name for p in folder.iterdir())
        seen["beside"] = sorted(p.name for p in folder.parent.iterdir())
        raise RuntimeError("layout exploded")

    monkeypatch.setattr(render, "write_report", failing)
    out = tmp_path / "r"
    assert main([*command, "--no-progress", "-q", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "report not written (RuntimeError: layout exploded)" in err
    assert f"re-render with: tolerance report {out}" in err
    assert seen["folder"] == out and "provenance.json" in seen["files"]
    # no partial folder, only the claim the command holds until it ends: the results were renamed into place
    assert seen["beside"] == [".r.claim", "r"]
    assert sorted(p.name for p in out.iterdir()) == seen["files"] and [p.name for p in tmp_path.iterdir()] == ["r"]


@pytest.mark.parametrize("target", ["/proc/x", "/proc/x/y", "FILE/sub"])
def test_unwritable_locations_fail_before_any_work(tmp_path, capsys, target):
    (tmp_path / "FILE").write_text("a file")
    target = target.replace("FILE", str(tmp_path / "FILE"))
    t0 = time.perf_counter()
    assert main(["run", str(STUDY_FILE), "--samples", "5000000", "--no-progress", "-o", target]) == 1
    assert time.perf_counter() - t0 < 5  # refused before the 5M-rotor simulation
    assert target in _one_error_line(capsys.readouterr().err)


def test_disk_full_while_writing_is_one_line_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    import pyarrow.parquet as pq

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq.ParquetWriter, "write_table", full)  # the samples file, the one writer of it
    out = tmp_path / "r"
    assert main([*RUN, "-o", str(out)]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line and "nothing was written" in line
    assert list(tmp_path.iterdir()) == []


def test_an_unexpected_exception_is_one_line_and_a_traceback_only_with_debug(tmp_path, monkeypatch, capsys):
    import tolerance.analysis.accuracy as accuracy

    def broken(*a, **k):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(accuracy, "run_study", broken)
    assert main([*RUN, "-o", str(tmp_path / "r")]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert "RuntimeError: boom second line" in line and "--debug" in line
    with pytest.raises(RuntimeError):
        main(["--debug", *RUN, "-o", str(tmp_path / "r2")])
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_corrupt_samples_file_is_one_line_for_report_and_validate(tmp_path, capsys):
    run = tmp_path / "run"
    assert main([*RUN, "-o", str(run)]) == 0
    (run / "samples.parquet").write_bytes(b"PAR1 this is not a parquet file")
    capsys.readouterr()
    assert main(["report", str(run)]) == 1
    assert "samples cannot be read" in _one_error_line(capsys.readouterr().err)
    bench = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"
    assert main(["validate", str(STUDY_FILE), "--measurements", str(bench), "--simulation", str(run),
                 "-o", str(tmp_path / "v"), "--no-progress"]) == 1
    assert "samples cannot be read" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "v").exists()


@pytest.mark.parametrize("option, value", [("--workers", "100000"), ("--threads", "1000000"),
                                           ("--chunk-size", "100000000000")])
def test_process_options_are_bounded(tmp_path, capsys, option, value):
    with pytest.raises(SystemExit) as e:
        main(["run", str(STUDY_FILE), option, value, "-o", str(tmp_path / "o")])
    assert e.value.code == 2 and "≤" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_report_flags_are_checked_and_a_combined_report_keeps_the_plain_one(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["run", str(STUDY_FILE), "--samples", "2000", "-q", "--no-progress", "-o", str(run)]) == 0
    plain = (run / "report.pdf").read_bytes()
    sens = tmp_path / "sens"
    assert main(["sensitivity", str(ROOT / "studies" / "zhou2022-sensitivity.toml"), "--method", "morris",
                 "--samples", "4", "--no-report", "-q", "--no-progress", "-o", str(sens)]) == 0
    capsys.readouterr()
    assert main(["report", str(sens), "--validation", str(run)]) == 1  # a sensitivity folder takes no sections
    assert "is a sensitivity folder" in _one_error_line(capsys.readouterr().err)
    assert main(["report", str(run), "--sensitivity", str(tmp_path / "nope")]) == 1
    assert f"{tmp_path / 'nope'}: no such folder" in _one_error_line(capsys.readouterr().err)
    assert main(["report", str(run), "--sensitivity", str(sens)]) == 0
    assert (run / "report-combined.pdf").is_file() and (run / "report.pdf").read_bytes() == plain


def test_first_run_says_it_compiles(tmp_path, monkeypatch, capsys):
    import tolerance.simulation.engines as engines

    monkeypatch.setattr(engines, "compile_pending", lambda: True)
    assert main(["run", str(STUDY_FILE), "--samples", "500", "--no-report", "--no-progress", "-o",
                 str(tmp_path / "o")]) == 0
    assert "compiling the docking engine once" in capsys.readouterr().err
    monkeypatch.setattr(engines, "compile_pending", lambda: False)
    assert main(["run", str(STUDY_FILE), "--samples", "500", "--no-report", "--no-progress", "-o",
                 str(tmp_path / "p")]) == 0
    assert "compiling" not in capsys.readouterr().err


def _fake_folder(path, result_file: str):
    """A results folder of some kind, as far as the output code can tell: marker, provenance, result file."""
    path.mkdir()
    for name in (MARKER, "provenance.json", result_file):
        (path / name).write_text("{}")
    return sorted(p.name for p in path.iterdir())


MEASURED = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"
#: Each command that writes a folder, up to -o (all are refused before they compute anything).
COMMANDS = {
    "run": ["run", str(STUDY_FILE), "--samples", "2000", "--no-report", "--no-progress", "-q"],
    "sensitivity": ["sensitivity", str(ROOT / "studies" / "zhou2022-sensitivity.toml"), "--method", "morris",
                    "--samples", "4", "--no-report", "--no-progress", "-q"],
    "validation": ["validate", str(STUDY_FILE), "--measurements", str(MEASURED), "--samples", "2000", "--no-report",
                   "--no-progress", "-q"],
    "allocation": ["allocate", str(ROOT / "studies" / "zhou2022-allocation.toml"), "--no-report", "--no-progress", "-q"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_force_replaces_only_a_folder_of_the_same_kind(tmp_path, capsys, command):
    """Issue 20, defect 10: `diff -o SENSITIVITY_FOLDER --force` replaced a sensitivity folder by a diff."""
    other = "diff.json" if command != "run" else "sensitivity.json"
    there = "diff" if command != "run" else "sensitivity"
    folder = tmp_path / "f"
    before = _fake_folder(folder, other)
    for force in (["--force"], []):
        assert main([*COMMANDS[command], "-o", str(folder), *force]) == 1
        line = _one_error_line(capsys.readouterr().err)
        assert line == (f"error: {folder}: is a {there} folder (it holds {other}); a {command} folder would replace it, "
                        "and --force replaces only a folder of the same kind; choose another -o")
        assert sorted(p.name for p in folder.iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # no claim, no partial folder left


def test_force_on_a_folder_of_unknown_kind_is_refused_unless_it_holds_only_the_marker(tmp_path, capsys):
    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / MARKER).write_text("{}")
    (odd / "notes.txt").write_text("mine")
    assert main([*RUN, "-o", str(odd), "--force"]) == 1
    assert "holds no result file" in _one_error_line(capsys.readouterr().err)
    assert (odd / "notes.txt").read_text() == "mine"
    (odd / "notes.txt").unlink()
    assert main([*RUN, "-o", str(odd), "--force"]) == 0 and (odd / "results.json").is_file()


def test_the_python_writers_keep_folder_kinds_too(tmp_path):
    """Without the command line's claim: the kind of what was written is checked before the swap."""
    from tolerance.errors import OutputExistsError
    from tolerance.results.output import folder_kind, write_folder

    sens = tmp_path / "sens"
    before = _fake_folder(sens, "sensitivity.json")
    with pytest.raises(OutputExistsError, match="is a sensitivity folder .* a run folder would replace it"):
        write_folder(sens, lambda tmp: (tmp / "results.json").write_text("{}"), force=True)
    assert sorted(p.name for p in sens.iterdir()) == before and folder_kind(sens) == "sensitivity"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sens"]
    write_folder(sens, lambda tmp: (tmp / "sensitivity.json").write_text("[]"), force=True)
    assert (sens / "sensitivity.json").read_text() == "[]" and not (sens / "provenance.json").exists()


@pytest.mark.parametrize("command", ["run", "diff"])
def test_a_name_too_long_for_the_file_system_is_one_line(tmp_path, capsys, command):
    """Issue 20, defect 9: a 300-character -o gave 'OSError: [Errno 36] File name too long'."""
    if command == "diff":
        assert main([*RUN, "-o", str(tmp_path / "r")]) == 0
        argv = ["diff", str(tmp_path / "r"), str(tmp_path / "r"), "-q"]
    else:
        argv = RUN
    capsys.readouterr()
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")  # 255 on most file systems
    long = tmp_path / ("x" * 300)
    assert main([*argv, "-o", str(long)]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert line == (f"error: {long}: the folder name is 300 bytes long; an output folder's name may have at most "
                    f"{name_max - 26} bytes here (the file system allows {name_max}, less 26 for the hidden folder it "
                    "is assembled in); choose a shorter -o")
    assert main([*argv, "-o", str(long / "sub")]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert line.endswith("cannot be used as an output folder (File name too long; choose a shorter -o)")
    assert sorted(p.name for p in tmp_path.iterdir()) == (["r"] if command == "diff" else [])
    longest = tmp_path / ("y" * (name_max - 26))
    assert main([*argv, "-o", str(longest)]) == 0 and longest.is_dir()
