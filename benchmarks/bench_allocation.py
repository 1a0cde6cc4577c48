"""Timing split of a rig tolerance allocation (surrogate, optimiser, verification, trade-off),
and the surrogate optimiser against the engine optimiser side by side (ratios, not limits);
with ``--backends``, an allocation with its trade-off on each backend, side by side.

    python benchmarks/bench_allocation.py                 # the shipped study at its settings (~3 min)
    python benchmarks/bench_allocation.py --json bench-allocation.json
    python benchmarks/bench_allocation.py --backends --json measured-allocation-backend.json   # ~6 min

Runs ``tolerance.analysis.allocation.rig_study.run_allocation`` on
``studies/zhou2022-allocation.toml``: once as shipped (surrogate optimiser, trade-off), then
the main allocation alone with ``optimiser="surrogate"`` and with ``optimiser="engine"`` (the
docking model in every optimiser evaluation), same seed and draws. Prints the timing split,
the costs and verified rates, and the engine/surrogate time ratio.

``--backends`` instead times whole ``python -m tolerance allocate … --no-report`` processes
(imports, pool or cluster start, allocation, folder), as a user waits for them:

* ``one process`` — ``--workers 1``: the threaded kernel in this process (the baseline);
* ``workers W``   — ``--workers W``: W spawned worker processes run the trade-off points and
  the verification's blocks (the CLI's default on a machine of W ≤ 4 cores);
* ``dask local:W`` — ``--cluster local:W``: the same jobs as tasks of a local Dask cluster.

The configurations run in turns (one process, workers, dask, one process, …) so that a busy
machine slows each alike; the best of ``--repeats`` is compared, and the load average is
recorded before and after every run. Every run's ``allocation.json`` is checked to hold the
same numbers (all but the timing and the provenance), so a ratio compares equal work.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tolerance.analysis.allocation.rig_study import run_allocation  # noqa: E402
from tolerance.analysis.provenance import package_versions  # noqa: E402
from tolerance.study.study_file import load_study  # noqa: E402


def _row(res) -> dict:
    v = res.verification
    return {"cost": res.cost, "iterations": res.result.iterations, "evaluations": res.result.evaluations,
            "qualified_rate": v.rate, "qualified_rate_ci": list(v.rate_ci), "passed": v.passed,
            "timing_s": dict(res.timing)}


def _allocate_once(study: str, args: list[str], out: Path) -> dict:
    """One ``tolerance allocate`` process: its whole time, its timing split, a digest of its numbers."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    cmd = [sys.executable, "-m", "tolerance", "allocate", study, "-o", str(out), "--no-report", "--no-progress", "-q",
           "--force", *args]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()}")
    a = json.loads((out / "allocation.json").read_text(encoding="utf-8"))
    numbers = {k: v for k, v in a.items() if k not in ("timing_s", "provenance", "schema_version")}
    return {"wall_s": wall, "timing_s": a["timing_s"], "backend": a["provenance"].get("backend"),
            "job_threads": a["provenance"].get("job_threads"), "tradeoff_points": len(a["tradeoff"]),
            "cost": a["cost"], "qualified_rate": a["verification"]["qualified_rate"],
            "numbers_sha256": hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest(),
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in os.getloadavg()]}


def backends(args) -> int:
    """The allocation with its trade-off on each backend, side by side (see the module docstring)."""
    extra = []
    for flag, value in (("--samples", args.samples), ("--verify-samples", args.verify_samples),
                        ("--targets", args.targets)):
        if value is not None:
            extra += [flag, str(value)]
    w = args.workers
    configs = {"one process": ["--workers", "1"], f"workers {w}": ["--workers", str(w)],
               f"dask local:{w}": ["--cluster", f"local:{w}"]}
    runs: dict[str, list[dict]] = {name: [] for name in configs}
    with tempfile.TemporaryDirectory(prefix="bench-allocation-") as tmp:
        # numba's cache (both kernels: the threaded one here, the serial one in workers) and the file cache warm
        _allocate_once(args.study, ["--samples", "1024", "--verify-samples", "70000", "--targets", "0.95",
                                    "--workers", "2"], Path(tmp) / "warm")
        for r in range(args.repeats):
            for name, flags in configs.items():
                res = _allocate_once(args.study, extra + flags, Path(tmp) / name.replace(" ", "_").replace(":", ""))
                runs[name].append(res)
                t = res["timing_s"]
                print(f"  repeat {r + 1}: {name:<14} whole process {res['wall_s']:6.1f} s (optimiser "
                      f"{t['optimiser']:.1f}, verification {t['verification']:.1f}, trade-off {t['tradeoff']:.1f}); "
                      f"load {res['load_average_before'][0]:.2f} → {res['load_average_after'][0]:.2f}",
                      file=sys.stderr, flush=True)
    identical = len({r["numbers_sha256"] for rs in runs.values() for r in rs}) == 1
    best = {name: min(rs, key=lambda r: r["wall_s"]) for name, rs in runs.items()}
    base = best["one process"]
    print(f"\n{base['tradeoff_points']} trade-off points, {os.cpu_count()} cores, best of {args.repeats}; "
          f"allocation.json numbers identical: {'yes' if identical else 'NO'}\n")
    print("| configuration | whole process, s | ratio | verification, s | ratio | trade-off, s | ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, r in best.items():
        t, b = r["timing_s"], base["timing_s"]
        print(f"| {name} | {r['wall_s']:.1f} | {r['wall_s'] / base['wall_s']:.2f}× | {t['verification']:.1f} | "
              f"{t['verification'] / b['verification']:.2f}× | {t['tradeoff']:.1f} | "
              f"{t['tradeoff'] / b['tradeoff']:.2f}× |")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "date": dt.date.today().isoformat(), "study": args.study, "settings": extra or "as shipped",
            "machine": {"platform": platform.platform(), "cpus": os.cpu_count()}, "versions": package_versions(),
            "repeats": args.repeats, "identical": identical,
            "ratios_to_one_process": {name: {"whole_process": r["wall_s"] / base["wall_s"],
                                             "verification": r["timing_s"]["verification"]
                                             / base["timing_s"]["verification"],
                                             "tradeoff": r["timing_s"]["tradeoff"] / base["timing_s"]["tradeoff"]}
                                      for name, r in best.items()},
            "best": best, "runs": runs}, indent=2) + "\n", encoding="utf-8")
    return 0 if identical else 1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", default=str(ROOT / "studies" / "zhou2022-allocation.toml"))
    p.add_argument("--skip-engine", action="store_true", help="skip the engine-optimiser run (~2 min)")
    p.add_argument("--backends", action="store_true",
                   help="instead: whole `tolerance allocate` processes on one process, --workers W and local:W")
    p.add_argument("--workers", type=int, default=2, help="with --backends: W (default 2)")
    p.add_argument("--repeats", type=int, default=2, help="with --backends: runs per configuration (default 2)")
    p.add_argument("--samples", type=int, help="with --backends: --samples of the runs (default: the study's)")
    p.add_argument("--verify-samples", type=int, help="with --backends: --verify-samples (default: the study's)")
    p.add_argument("--targets", help="with --backends: --targets, e.g. 0.95,0.99 (default: the study's)")
    p.add_argument("--json", metavar="FILE")
    args = p.parse_args(argv)
    if args.backends:
        return backends(args)
    study = load_study(args.study)
    # warm the compiled kernel (numba's cache) so that no timing below includes a compile
    run_allocation(study, samples=1024, verify_samples=20000, tradeoff=False)

    out = {"study": args.study, "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
           "versions": package_versions()}
    t = time.perf_counter()
    full = run_allocation(study)
    out["shipped"] = {**_row(full), "wall_s": time.perf_counter() - t,
                      "tradeoff_points": len(full.tradeoff)}
    print(f"shipped study: {out['shipped']['wall_s']:.1f} s wall; split {full.timing}")

    t = time.perf_counter()
    sur = run_allocation(study, tradeoff=False)
    out["surrogate_optimiser"] = {**_row(sur), "wall_s": time.perf_counter() - t}
    print(f"main allocation, surrogate optimiser: {out['surrogate_optimiser']['wall_s']:.1f} s, cost {sur.cost:.4g}, "
          f"verified {100 * sur.verification.rate:.2f} %")
    if not args.skip_engine:
        t = time.perf_counter()
        eng = run_allocation(study, tradeoff=False, optimiser="engine")
        out["engine_optimiser"] = {**_row(eng), "wall_s": time.perf_counter() - t}
        out["ratio_engine_over_surrogate"] = out["engine_optimiser"]["wall_s"] / out["surrogate_optimiser"]["wall_s"]
        out["cost_difference_pct"] = 100 * (eng.cost / sur.cost - 1)
        print(f"main allocation, engine optimiser: {out['engine_optimiser']['wall_s']:.1f} s, cost {eng.cost:.4g}, "
              f"verified {100 * eng.verification.rate:.2f} %; time ratio engine/surrogate "
              f"{out['ratio_engine_over_surrogate']:.1f}, cost difference {out['cost_difference_pct']:+.2f} %")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
