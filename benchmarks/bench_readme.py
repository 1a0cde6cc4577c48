"""The README's two commands, each on a fresh clone of its own and run twice from a new shell, as a
new user would; then (in the test command's clone) the slow tests and the tests that compare numbers on the lowest accepted releases, as .ci/run
does. Records exit codes, wall times, test counts and the slowest tests.

    python benchmarks/bench_readme.py --json benchmarks/measured-readme-YYYY-MM-DD.json [--lowest-full] [--note TEXT]

The clone is of this checkout's HEAD (commit what you measure). pip's download cache is the user's,
so "fresh" means a new clone and new environments, not an empty pip cache. --lowest-full also runs
the whole suite (not only the number tests) on the lowest releases.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SLOWEST = 15


def readme_commands() -> tuple[str, str]:
    """The run command and the test command, as the README's section "The two commands" gives them."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## The two commands", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)\n```", section, re.S)
    run, test = blocks[0].strip(), blocks[1].strip()
    assert "tolerance run" in run and "pytest" in test, (run, test)
    return run, test


def lowest_tests_command() -> str:
    """.ci/run's command of the tests on the lowest releases (its lines that run .venv-lowest's pytest)."""
    text = (ROOT / ".ci" / "run").read_text(encoding="utf-8").replace("\\\n", " ")
    lines = [line.strip() for line in text.splitlines() if line.strip().startswith(".venv-lowest/bin/python -m pytest")]
    assert len(lines) == 1, lines
    return " ".join(lines[0].split())


def shell(command: str, cwd: Path, env_extra: dict | None = None) -> dict:
    """``command`` in a new login-less bash, with the environment of a new shell (no virtualenv)."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "TOLERANCE_KERNEL_CACHE")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if ".venv" not in p)
    env.update(env_extra or {})
    t0 = time.perf_counter()
    done = subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    print(f"  exit {done.returncode} in {wall:.1f} s: {command[:100]}", flush=True)
    return {"command": command, "exit": done.returncode, "wall_s": round(wall, 2),
            "stdout_tail": done.stdout[-3000:], "stderr_tail": done.stderr[-2000:]}


def pytest_summary(out: str) -> dict:
    """Counts and duration of pytest's last line, and the slowest tests of --durations."""
    counts = {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|errors?|skipped|deselected)", out)}
    m = re.findall(r" in ([\d.]+)s", out)
    slow = re.findall(r"^([\d.]+)s (call|setup|teardown) +(\S+)", out, re.M)
    return {"counts": counts, "pytest_s": float(m[-1]) if m else None,
            "slowest": [{"s": float(s), "phase": ph, "test": t} for s, ph, t in slow[:SLOWEST]]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--lowest-full", action="store_true")
    ap.add_argument("--readme-only", action="store_true", help="only the README's two commands")
    ap.add_argument("--note", default="", help="what else the machine was doing, recorded with the times")
    args = ap.parse_args()
    run_cmd, test_cmd = readme_commands()
    load0 = os.getloadavg()
    out: dict = {"date": time.strftime("%Y-%m-%d"), "machine": {
        "platform": platform.platform(), "cpu_count": os.cpu_count(), "python": platform.python_version()},
        "commit": subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip(),
        "note": "a new clone and new environments for each README command; pip's download cache is the user's"}
    durations = {"PYTEST_ADDOPTS": f"--durations={SLOWEST}"}
    with tempfile.TemporaryDirectory(prefix="tolerance-fresh-") as tmp:
        # each command in a clone of its own, as a new user who runs only that one would (the test
        # command then compiles every kernel itself, as on CI)
        clone, test_clone = Path(tmp) / "tolerance", Path(tmp) / "tolerance-tests"
        for folder in (clone, test_clone):
            subprocess.run(["git", "clone", "-q", str(ROOT), str(folder)], check=True)
        print("run command, twice:")
        runs = [shell(run_cmd, clone) for _ in range(2)]
        print("test command, twice (a clone of its own):")
        tests = [shell(test_cmd, test_clone, durations) for _ in range(2)]
        clone = test_clone
        skipped = {"exit": 0, "wall_s": None, "stdout_tail": ""}  # --readme-only: .ci/run's later steps not run
        print("slow tests:")
        slow = skipped if args.readme_only else shell(". .venv/bin/activate && python -m pytest -q -m slow", clone,
                                                      durations)
        print("lowest releases:")
        lowest_install = skipped if args.readme_only else shell(
            "python3 -m venv .venv-lowest && .venv-lowest/bin/python -m pip install --quiet "
            "-c .ci/constraints-lowest.txt -e '.[test]'", clone)
        lowest = skipped if args.readme_only else shell(lowest_tests_command(), clone, durations)
        lowest_full = shell(".venv-lowest/bin/python -m pytest -q", clone, durations) if args.lowest_full else None
    out["run"] = {"first_s": runs[0]["wall_s"], "again_s": runs[1]["wall_s"], "exits": [r["exit"] for r in runs],
                  "runs": runs}
    out["test"] = {"first_s": tests[0]["wall_s"], "again_s": tests[1]["wall_s"], "exits": [t["exit"] for t in tests],
                   "pytest_s": pytest_summary(tests[0]["stdout_tail"])["pytest_s"],
                   "summary": [pytest_summary(t["stdout_tail"]) for t in tests], "runs": tests}
    if args.readme_only:
        out["not_run"] = ["slow", "lowest"]
    out["slow"] = {"exit": slow["exit"], **pytest_summary(slow["stdout_tail"]), "run": slow}
    out["lowest"] = {"install_s": lowest_install["wall_s"], "install_exit": lowest_install["exit"],
                     "exit": lowest["exit"], **pytest_summary(lowest["stdout_tail"]), "run": lowest}
    if lowest_full is not None:
        out["lowest_full"] = {"exit": lowest_full["exit"], **pytest_summary(lowest_full["stdout_tail"]),
                              "run": lowest_full}
    out["machine"]["loadavg_start"], out["machine"]["loadavg_end"] = load0, os.getloadavg()
    if args.note:
        out["note"] += "; " + args.note
    tmp_json = args.json.with_suffix(".tmp")
    tmp_json.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    tmp_json.replace(args.json)
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk not in ("runs", "run", "summary", "slowest")}
                      for k, v in out.items() if isinstance(v, dict)}, indent=1))
    return 0 if all(r["exit"] == 0 for r in (*runs, *tests, slow, lowest)) else 1


if __name__ == "__main__":
    sys.exit(main())
