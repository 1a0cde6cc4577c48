"""Model stage of a Sobol sensitivity run, NumPy engine vs compiled engine side by side.

    python benchmarks/bench_sensitivity.py [--samples 1024 8192] [--repeats 3] [--workers 1]
                                           [--cluster C] [--full] [--json FILE]

Runs studies/zhou2022-sensitivity.toml (30 inputs, modes none and II-2, six outputs,
second-order indices: 62·N rows). For each N it makes the design once (SALib, timed as
"sampling") and docks all of its rows with
:func:`tolerance.analysis.sensitivity.evaluate.evaluate`, as ``run_sensitivity`` does:

* ``numpy``  — the NumPy engine in this process;
* ``numba``  — the compiled engine in this process on all of numba's threads (the default
  of ``tolerance sensitivity --workers 1``);
* ``numba T=1`` — the compiled engine's serial kernel (one thread);
* with ``--workers W`` (W > 1) both engines again on W local worker processes, and with
  ``--cluster C`` (e.g. ``local:2``) the compiled engine on that Dask cluster.

Each is the best of ``--repeats`` calls (the median is in the JSON); µs/row is wall time /
rows (a row is docked in both modes). ``ratio`` is NumPy's best time / the compiled
engine's. ``agreement`` is the largest difference between the engines over every row,
mode and output, and how many values differ at all. ``--full`` also runs the whole
``run_sensitivity`` once per engine and prints its timing split (the SALib analysis
dominates: minutes at N = 8192). The load average at the start and the end is printed
and saved: the development machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from tolerance.analysis.sensitivity.design import sample, setup
from tolerance.analysis.sensitivity.evaluate import evaluate
from tolerance.analysis.sensitivity.run import run_sensitivity
from tolerance.simulation.backends import LocalBackend, open_backend
from tolerance.simulation.execution import ExecutionOptions

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "zhou2022-sensitivity.toml"


def _timed(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, min(times), statistics.median(times)


def _agreement(a: dict, b: dict, outputs) -> dict:
    worst, differ, values = 0.0, 0, 0
    for m in a:
        for o in outputs:
            d = np.abs(a[m][o] - b[m][o])
            worst = max(worst, float(d.max()))
            differ += int(np.count_nonzero(d))
            values += d.size
    return {"max_abs_diff": worst, "values_differing": differ, "values": values,
            "outside_limits_equal": all(a[m]["_outside_limits"] == b[m]["_outside_limits"] for m in a)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[1024, 8192])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=1, help="also time both engines on W local worker processes")
    ap.add_argument("--cluster", help="also time the compiled engine on this Dask cluster (e.g. local:2)")
    ap.add_argument("--full", action="store_true", help="also run the whole run_sensitivity once per engine")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import numba

    load_start = os.getloadavg()
    print(f"load average at start: {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f}; "
          f"{os.cpu_count()} cores; numba threads {numba.get_num_threads()}")
    # compile (or load) both kernels before timing anything
    warm = setup(STUDY, samples=16)
    _, Xw = sample(warm)
    for threads in (1, None):
        evaluate(warm, Xw, engine="numba", threads=threads)
    evaluate(warm, Xw, engine="numpy")

    results = []
    print(f"\n{'N':>6} {'rows':>9} {'variant':>16} {'best s':>8} {'median s':>9} {'µs/row':>8} {'ratio':>6}")
    for n in args.samples:
        su = setup(STUDY, samples=n)
        t = time.perf_counter()
        _, X = sample(su)
        t_sample = time.perf_counter() - t
        rows = X.shape[0]
        variants = [("numpy", dict(engine="numpy")), ("numba", dict(engine="numba")),
                    ("numba T=1", dict(engine="numba", threads=1))]
        if args.workers > 1:
            variants += [(f"numpy W={args.workers}", dict(engine="numpy", backend=LocalBackend(args.workers))),
                         (f"numba W={args.workers}", dict(engine="numba", backend=LocalBackend(args.workers)))]
        entry = {"N": n, "rows": rows, "modes": len(su.modes), "outputs": len(su.outputs),
                 "sampling_s": round(t_sample, 4), "model": {}}
        outs = {}
        for name, kw in variants:
            outs[name], best, med = _timed(lambda kw=kw, su=su, X=X: evaluate(su, X, **kw), args.repeats)
            entry["model"][name] = {"best_s": round(best, 4), "median_s": round(med, 4),
                                    "us_per_row": round(1e6 * best / rows, 3)}
        if args.cluster:
            with open_backend(cluster=args.cluster) as backend:
                name = f"numba {args.cluster}"
                outs[name], best, med = _timed(lambda su=su, X=X, backend=backend: evaluate(su, X, engine="numba", backend=backend), args.repeats)
                entry["model"][name] = {"best_s": round(best, 4), "median_s": round(med, 4),
                                        "us_per_row": round(1e6 * best / rows, 3), "backend": backend.describe()}
        ref = entry["model"]["numpy"]["best_s"]
        for name, m in entry["model"].items():
            m["ratio_numpy_over_this"] = round(ref / m["best_s"], 2)
            print(f"{n:>6} {rows:>9,} {name:>16} {m['best_s']:>8.3f} {m['median_s']:>9.3f} {m['us_per_row']:>8.2f} "
                  f"{m['ratio_numpy_over_this']:>6.2f}")
        entry["agreement_numba_vs_numpy"] = _agreement(outs["numpy"], outs["numba"], su.outputs)
        for name in outs:
            if name not in ("numpy", "numba"):
                same = _agreement(outs["numba" if "numba" in name else "numpy"], outs[name], su.outputs)
                entry["model"][name]["bit_identical_to_one_process"] = same["values_differing"] == 0
        a = entry["agreement_numba_vs_numpy"]
        print(f"{'':>6} sampling {t_sample:.2f} s; numba vs numpy: max |Δ| {a['max_abs_diff']:.3g}, "
              f"{a['values_differing']} of {a['values']:,} values differ")
        if args.full:
            entry["full"] = {}
            for engine in ("numpy", "numba"):
                t = time.perf_counter()
                res = run_sensitivity(su, execution=ExecutionOptions(workers=args.workers, engine=engine))
                entry["full"][engine] = {**res.timing, "wall_s": round(time.perf_counter() - t, 3)}
                tm = res.timing
                print(f"{'':>6} full run, {engine}: sampling {tm['sampling']:.2f} s, model {tm['model']:.2f} s, "
                      f"analysis {tm['analysis']:.2f} s, total {tm['total']:.2f} s")
        del outs
        results.append(entry)
    load_end = os.getloadavg()
    print(f"\nload average at end: {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f}")
    if args.json:
        doc = {
            "what": "model stage of tolerance sensitivity (evaluate) on studies/zhou2022-sensitivity.toml, "
                    "NumPy engine vs compiled engine; best of the repeats, wall time",
            "command": "python benchmarks/bench_sensitivity.py " + " ".join(
                f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
                for k, v in vars(args).items() if k != "json" and v not in (None, False)),
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "machine": {"cores": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                        "platform": platform.platform(), "python": platform.python_version(),
                        "numpy": np.__version__, "numba": numba.__version__},
            "load_average_start": [round(x, 2) for x in load_start],
            "load_average_end": [round(x, 2) for x in load_end],
            "repeats": args.repeats,
            "results": results,
        }
        args.json.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
