"""Whole-process time of ``tolerance run --no-report`` beside the floors under it, side by side.

    python benchmarks/bench_startup.py [--repeats 7] [--samples 100000] [--json FILE]

Each variant is a fresh Python process, run in turns (so that the machine's load falls on all
of them alike); the table gives the median and the best of the repeats:

* ``python``: the interpreter alone (``python -c pass``);
* ``numpy``: ``import numpy``;
* ``study + numba kernel``: reading the study and rig files, importing numba and loading the
  docking kernel from numba's cache (one rotor docked, ``TOLERANCE_AOT=0``);
* ``study + AOT kernel``: the same with the ahead-of-time kernel object (no numba import;
  ``tolerance.simulation.kernel.aot``): the fixed cost of any run on the compiled engine;
* ``run 2 rotors``: ``tolerance run studies/zhou2022.toml --samples 2 --no-report`` (the
  fewest it takes): every fixed cost of a run (imports, study and rig files, kernel,
  statistics, the folder);
* ``run N rotors``: the same at ``--samples`` rotors (default 10⁵, the issue's case);
* ``run N rotors, numba JIT``: the same with ``TOLERANCE_AOT=0`` (numba's JIT loader);
* ``run N rotors, no overlap``: the same as ``run N rotors`` with the run's chunks one at a time
  (``backends.OVERLAP = 1``), as before one process overlapped them.

The runs use the kernel cache as it is (``$TOLERANCE_KERNEL_CACHE`` or ``~/.cache/tolerance/kernels``);
the warm-up turn saves the ahead-of-time kernel there if it is missing.

The difference between the last two is the work that grows with the rotors.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "zhou2022.toml"
KERNEL = """
import sys
STUDY = sys.argv[1]
from tolerance.study.study_file import load_study
from tolerance.simulation.kernel import simulate_dockings_numba
from tolerance.simulation.draws import targets, motion_errors
from tolerance.simulation.random import block_normals
st = load_study(STUDY)
z = block_normals(1, 0, 1, 6 + len(st.rig.drives.sources))
simulate_dockings_numba(st.rig, st.scenario, st.modes, st.compensation, st.options,
                        targets(st.rig, st.scenario, z[:, :6]), motion_errors(st.rig, z[:, 6:]), parallel=True)
"""


#: ``tolerance run`` with the chunks of the run one at a time (``backends.OVERLAP = 1``), as before the overlap
ONE_AT_A_TIME = """
import sys
from tolerance.simulation import backends
backends.OVERLAP = 1
from tolerance.cli import main
sys.exit(main(sys.argv[1:]))
"""


def variants(samples: int, out: Path) -> dict[str, list[str]]:
    run = [sys.executable, "-m", "tolerance.cli", "run", str(STUDY), "--no-report", "-q", "--force", "-o", str(out)]
    return {
        "python": [sys.executable, "-c", "pass"],
        "numpy": [sys.executable, "-c", "import numpy"],
        "study + numba kernel": ["TOLERANCE_AOT=0", sys.executable, "-c", KERNEL, str(STUDY)],
        "study + AOT kernel": [sys.executable, "-c", KERNEL, str(STUDY)],
        "run 2 rotors": [*run, "--samples", "2"],
        f"run {samples:,} rotors": [*run, "--samples", str(samples)],
        f"run {samples:,} rotors, numba JIT": ["TOLERANCE_AOT=0", *run, "--samples", str(samples)],
        f"run {samples:,} rotors, no overlap": [sys.executable, "-c", ONE_AT_A_TIME, *run[3:], "--samples", str(samples)],
    }


def _run(cmd: list[str]) -> None:
    """``cmd``, with leading ``NAME=value`` items as its environment."""
    env = dict(os.environ)
    while "=" in cmd[0] and not cmd[0].startswith("/"):
        k, v = cmd[0].split("=", 1)
        env[k] = v
        cmd = cmd[1:]
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL, env=env)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        cmds = variants(args.samples, Path(tmp) / "run")
        times = {k: [] for k in cmds}
        for cmd in cmds.values():  # warm: numba's cache, the kernel cache, the page cache
            _run(cmd)
        for cmd in cmds.values():
            _run(cmd)
        for _ in range(args.repeats):
            for name, cmd in cmds.items():
                t0 = time.perf_counter()
                _run(cmd)
                times[name].append(time.perf_counter() - t0)
    load1 = os.getloadavg()
    print(f"{'variant':30s} {'median s':>9s} {'best s':>7s}")
    rows = []
    for name, ts in times.items():
        print(f"{name:30s} {statistics.median(ts):9.3f} {min(ts):7.3f}")
        rows.append({"variant": name, "median_s": round(statistics.median(ts), 4), "best_s": round(min(ts), 4),
                     "times_s": [round(t, 4) for t in ts]})
    print(f"load average {load0[0]:.2f} → {load1[0]:.2f}, {os.cpu_count()} cores")
    if args.json:
        args.json.write_text(json.dumps({"samples": args.samples, "repeats": args.repeats, "cpu_count": os.cpu_count(),
                                         "load_average": [round(load0[0], 2), round(load1[0], 2)],
                                         "variants": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
