"""Whole-process time of an adaptive run (``--samples auto``) in one process, on two worker
processes and on a two-worker local Dask cluster, side by side.

    python benchmarks/bench_adaptive.py [--repeats 3] [--json FILE]

A pool or a cluster simulates as many adaptive blocks at once as it has workers and checks
the JCGM 101 rule block by block, in order (methods §6.6), so every variant must give the
same results.json ``modes`` and ``adaptive`` record; the script checks that, and prints the
medians of interleaved runs of ``tolerance run studies/zhou2022.toml --samples auto
--no-report`` and their ratios to the one-process run. Times include starting the workers
(and the cluster). The machine's load average is recorded: it is shared.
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
VARIANTS = {"one process": [], "--workers 2": ["--workers", "2"], "--cluster local:2": ["--cluster", "local:2"]}


def run(extra: list[str], out: Path) -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "tolerance.cli", "run", str(STUDY), "--samples", "auto", "--no-report", "-q",
           "-o", str(out), *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    res = json.loads((out / "results.json").read_text())
    prov = json.loads((out / "provenance.json").read_text())
    return wall, {"modes": res["modes"], "adaptive": res["adaptive"], "lookahead": prov.get("adaptive_lookahead")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    times = {k: [] for k in VARIANTS}
    seen = {}
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for name, extra in VARIANTS.items():
                wall, res = run(extra, Path(tmp) / f"{r}-{len(times[name])}-{name.replace(' ', '_')}")
                times[name].append(wall)
                seen[name] = res
    ref = seen["one process"]
    for name, res in seen.items():
        if res["modes"] != ref["modes"] or res["adaptive"] != ref["adaptive"]:
            raise SystemExit(f"{name}: results differ from the one-process run")
    base = statistics.median(times["one process"])
    rows = []
    print(f"adaptive run of the paper study: {ref['adaptive']['blocks']} blocks, {ref['adaptive']['samples']:,} rotors")
    print(f"{'variant':20s} {'median s':>9s} {'ratio':>6s}  blocks simulated")
    for name, ts in times.items():
        med = statistics.median(ts)
        look = seen[name]["lookahead"]
        print(f"{name:20s} {med:9.2f} {med / base:6.2f}  {look['blocks_simulated']} (ahead {look['ahead']})")
        rows.append({"variant": name, "times_s": [round(t, 3) for t in ts], "median_s": round(med, 3),
                     "ratio_to_one_process": round(med / base, 3), **look})
    load1 = os.getloadavg()
    print(f"identical results in every variant; load average {load0[0]:.2f} → {load1[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"study": "studies/zhou2022.toml", "samples": "auto",
                                         "blocks": ref["adaptive"]["blocks"], "rotors": ref["adaptive"]["samples"],
                                         "identical": True, "load_average": [round(load0[0], 2), round(load1[0], 2)],
                                         "cpu_count": os.cpu_count(), "variants": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
