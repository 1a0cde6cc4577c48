"""Speed benchmarks of the docking engines against the per-rotor reference.

Runs the paper study (``studies/zhou2022.toml``) in one process, side by side:

(a) the per-rotor reference (``benchmarks/reference.py``), µs/rotor, mode II-1 alone
    and all five modes;
(b) the vectorised NumPy engine and the numba engine, µs/rotor on the same modes at
    ``--samples`` rotors (numba warmed up first; its compile time is reported apart):
    the serial kernel, the ``parallel=True`` kernel (rotor chunks over Python threads) on 1, 2, …
    threads, and ``monte_carlo`` with its default (all threads) and with ``threads=1``;
(c) the random-number floor (``block_normals`` + ``targets`` + ``motion_errors``);
(d) engine / reference ratios (goal ≥ 300×) and the compute time of the five-mode
    paper study through ``run_study`` (goal < 1 s at 100,000 rotors);
(e) one NC instruction through the public API (``nc_instruction``, mode II-2, the
    study's gains) against the paper controller's 769 ms (Intel Atom D525);
(f) peak memory of large runs in fresh subprocesses (``--large``), showing that the
    working memory is bounded by the chunk size, not by the number of rotors.

Run from the repository root::

    python benchmarks/bench_engine.py [--samples N] [--reference-rotors M] [--large N]
                                      [--repeats K] [--json FILE] [--profile]

``--large 0`` skips (f); ``--no-compile-probe`` skips the fresh-compile subprocess.
"""

from __future__ import annotations

import argparse
import cProfile
import datetime as dt
import io
import json
import os
import platform
import pstats
import statistics as st
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
STUDY = ROOT / "studies" / "zhou2022.toml"
sys.path.insert(0, str(HERE))
sys.path.insert(1, str(ROOT))  # tests.scalar_oracle

import reference as refmod  # noqa: E402

from tolerance.analysis.accuracy import run_study  # noqa: E402
from tolerance.analysis.provenance import package_versions  # noqa: E402
from tolerance.model.compensation import nc_instruction, parse_mode  # noqa: E402
from tolerance.simulation import backends  # noqa: E402
from tolerance.simulation.draws import motion_errors, targets  # noqa: E402
from tolerance.simulation.execution import ExecutionOptions  # noqa: E402
from tolerance.simulation.monte_carlo import monte_carlo  # noqa: E402
from tolerance.simulation.numpy_engine import simulate_dockings  # noqa: E402
from tolerance.simulation.random import N_POSE_NORMALS, RNG_BLOCK, block_normals  # noqa: E402
from tolerance.study.study_file import load_study  # noqa: E402

#: Average NC running time of mode II-2 on the paper's controller (DCCE iTD1015,
#: Intel Atom D525 1.8 GHz), methods §5.6 / §8.2 (RECOVERED).
PAPER_NC_II2_MS = 769.0
#: Bytes per rotor and mode of the per-rotor outputs: max (float64), std (float64), in_limits (bool).
OUTPUT_BYTES_PER_ROTOR_MODE = 8 + 8 + 1


# --------------------------------------------------------------------------- helpers


def timed(fn, repeats):
    """Run ``fn`` ``repeats`` times; returns (best s, median s, last result)."""
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return min(times), st.median(times), res


def chunk_ranges(samples, chunk_size):
    """Block ranges ``[first, last)`` of the chunks ``monte_carlo`` uses."""
    per = max(1, -(-int(chunk_size) // RNG_BLOCK))
    n_blocks = -(-samples // RNG_BLOCK)
    return [(b, min(b + per, n_blocks)) for b in range(0, n_blocks, per)]


def chunk_inputs(study, samples, chunk_size):
    """Random inputs of every chunk, drawn exactly as ``monte_carlo`` draws them."""
    rig, sc = study.rig, study.scenario
    n_cols = N_POSE_NORMALS + len(rig.drives.sources)
    out = []
    for first, last in chunk_ranges(samples, chunk_size):
        z = np.concatenate(
            [block_normals(study.seed, b, min(RNG_BLOCK, samples - b * RNG_BLOCK), n_cols)
             for b in range(first, last)]
        )
        out.append((targets(rig, sc, z[:, :N_POSE_NORMALS]), motion_errors(rig, z[:, N_POSE_NORMALS:])))
    return out


def cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def us(seconds, n):
    return 1e6 * seconds / n


#: Phases of run_study for the profile breakdown: label -> (file suffix, function name).
_PHASES = {
    "run_study (whole call, under the profiler)": ("tolerance/run.py", "run_study"),
    "numba kernel (run_chunks)": ("tolerance/simulation/kernel/chunks.py", "run_chunks"),
    "numba wrapper setup (simulate_dockings_numba − kernel)": ("tolerance/simulation/kernel/engine.py",
                                                               "simulate_dockings_numba"),
    "random normals (block_normals)": ("tolerance/simulation.py", ("block_normals", "_fill_normals")),
    "target poses (targets)": ("tolerance/simulation.py", "targets"),
    "motion errors (motion_errors)": ("tolerance/simulation.py", "motion_errors"),
    "statistics (mode_statistics)": ("tolerance/statistics.py", "mode_statistics"),
    "provenance versions (package_versions)": ("tolerance/run.py", "package_versions"),
}


def _lane_kernel(a):
    """The lane kernel (numba's JIT) on every rotor of ``a`` in one call."""
    from tolerance.simulation.kernel.jit import run_range

    run_range(0, a.N, a.rotors, a.shared, a.work(), a.outputs)


def numba_engine_reference_warmup(study):
    """Compile (or load) the scalar oracle (``tests/scalar_oracle.py``) before it is timed."""
    from tests.scalar_oracle import run_oracle
    from tolerance.simulation.kernel import kernel_args
    from tolerance.simulation.kernel.jit import link_constants

    tT, dq = refmod.reference_inputs(study.rig, study.scenario, study.seed, 8)
    run_oracle(kernel_args(study.rig, study.scenario, study.modes, study.compensation, study.options, tT, dq,
                           link_constants=link_constants))


def lanes_vs_scalar(study, inputs, repeats):
    """The serial lane kernel against the scalar oracle (``tests/scalar_oracle.py``) on the same
    arguments (five modes, every chunk), alternating ``repeats`` rounds: µs per rotor, the paired
    ratio, and whether their outputs are the same bytes."""
    from tests.scalar_oracle import run_oracle
    from tolerance.simulation.kernel import kernel_args
    from tolerance.simulation.kernel.jit import link_constants

    rig, sc = study.rig, study.scenario
    args = [kernel_args(rig, sc, study.modes, study.compensation, study.options, a, b,
                        link_constants=link_constants) for a, b in inputs]
    N = sum(a.N for a in args)

    def once(fn):
        t0 = time.perf_counter()
        for a in args:
            fn(a)
        dt_ = time.perf_counter() - t0
        return dt_, [{k: getattr(a.outputs, k).copy() for k in ("out_max", "out_std", "out_ok")} for a in args]

    scalar, lanes, ratio = [], [], []
    for _ in range(repeats):
        ts, ref = once(run_oracle)
        tl, got = once(_lane_kernel)
        scalar.append(ts)
        lanes.append(tl)
        ratio.append(ts / tl)
    same = all(x[k].tobytes() == y[k].tobytes() for x, y in zip(ref, got, strict=True) for k in x)
    return {"scalar_us": {"best": us(min(scalar), N), "median": us(st.median(scalar), N)},
            "lanes_us": {"best": us(min(lanes), N), "median": us(st.median(lanes), N)},
            "paired_ratio": {"median": st.median(ratio), "best_over_best": min(scalar) / min(lanes)},
            "identical_bytes": same}


def profile_breakdown(pr):
    """Cumulative seconds of the main phases of a profiled run_study call."""
    stats = pstats.Stats(pr).stats
    out = {}
    for label, (suffix, func) in _PHASES.items():
        funcs = (func,) if isinstance(func, str) else func
        out[label] = sum(v[3] for k, v in stats.items() if k[0].endswith(suffix) and k[2] in funcs)
    wrapper = "numba wrapper setup (simulate_dockings_numba − kernel)"
    out[wrapper] -= out["numba kernel (run_chunks)"]
    total = out["run_study (whole call, under the profiler)"]
    out["everything else"] = total - sum(v for k, v in out.items() if k != "run_study (whole call, under the profiler)")
    return out


# --------------------------------------------------------------------------- child processes

_COMPILE_CHILD = r"""
import json, time
t0 = time.perf_counter()
import numpy as np
from tolerance.study.study_file import load_study
from tolerance.simulation.random import block_normals
from tolerance.simulation.draws import targets, motion_errors
t_import0 = time.perf_counter()
from tolerance.simulation.kernel import simulate_dockings_numba
t_import = time.perf_counter() - t_import0
s = load_study({study!r})
z = block_normals(s.seed, 0, 64, 12)
tT, dq = targets(s.rig, s.scenario, z[:, :6]), motion_errors(s.rig, z[:, 6:])
t1 = time.perf_counter()
simulate_dockings_numba(s.rig, s.scenario, s.modes, s.compensation, s.options, tT, dq)
t_first = time.perf_counter() - t1
t2 = time.perf_counter()
simulate_dockings_numba(s.rig, s.scenario, s.modes, s.compensation, s.options, tT, dq)
t_second = time.perf_counter() - t2
t3 = time.perf_counter()
simulate_dockings_numba(s.rig, s.scenario, s.modes, s.compensation, s.options, tT, dq, parallel=True)
t_par = time.perf_counter() - t3
print(json.dumps(dict(import_s=t_import, first_call_s=t_first, second_call_s=t_second,
                      parallel_first_call_s=t_par)))
"""


def compile_probe(study_path):
    """Fresh process, empty numba cache: true JIT compile time of the kernel, then its first
    ``parallel=True`` call (the same kernel on Python threads: nothing more to compile)."""
    with tempfile.TemporaryDirectory(prefix="tolerance-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        proc = subprocess.run(
            [sys.executable, "-c", _COMPILE_CHILD.format(study=str(study_path))],
            env=env, capture_output=True, text=True, cwd=ROOT, check=True,
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _proc_status_mb():
    """Current (VmRSS) and peak (VmHWM) resident set size of this process, MiB (Linux)."""
    text = Path("/proc/self/status").read_text()
    vals = {}
    for line in text.splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            vals[key] = int(rest.split()[0]) / 1024
    return vals["VmRSS"], vals["VmHWM"]


def _reset_peak_rss():
    """Reset the kernel's peak-RSS mark (VmHWM) to the current RSS (Linux ≥ 4.0)."""
    Path("/proc/self/clear_refs").write_text("5")


def memory_child(study_path, samples, chunk_size, engine):
    """Body of a ``--_memory-child`` process: one large monte_carlo + statistics.

    Peak RSS of each phase is read from ``/proc/self/status`` (VmHWM) after resetting
    the mark at the start of the phase, so the imports and the numba warm-up (whose
    high-water mark is a few hundred MiB) do not mask it; ``ru_maxrss`` is reported too.
    tracemalloc gives the peak of the memory allocated through Python / NumPy.
    """
    import resource
    import tracemalloc

    from tolerance.statistics.indexes import mode_statistics

    study = load_study(study_path)
    args = (study.rig, study.scenario, study.modes, study.compensation, study.options)
    warm = monte_carlo(*args, samples=2 * RNG_BLOCK, seed=study.seed, execution=ExecutionOptions(chunk_size=chunk_size, engine=engine))
    mode_statistics(warm, threshold=study.threshold, reference="none")  # warm-up: imports, numba cache
    rss_before, hwm_startup = _proc_status_mb()
    _reset_peak_rss()
    tracemalloc.start()
    t0 = time.perf_counter()
    out = monte_carlo(*args, samples=samples, seed=study.seed, execution=ExecutionOptions(chunk_size=chunk_size, engine=engine))
    t_sim = time.perf_counter() - t0
    _, traced_sim = tracemalloc.get_traced_memory()
    rss_sim, hwm_sim = _proc_status_mb()
    out_bytes = sum(a.nbytes for v in out.values() for a in v.values())
    _reset_peak_rss()
    tracemalloc.reset_peak()
    t1 = time.perf_counter()
    stats = mode_statistics(out, threshold=study.threshold, confidence=study.confidence,
                            upper=study.upper, reference="none")
    t_stats = time.perf_counter() - t1
    _, traced_stats = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    _, hwm_stats = _proc_status_mb()
    print(json.dumps(dict(
        samples=samples, chunk_size=chunk_size, engine=engine,
        simulation_s=t_sim, statistics_s=t_stats,
        rss_startup_peak_mb=hwm_startup, rss_before_mb=rss_before,
        rss_peak_simulation_mb=hwm_sim, rss_after_simulation_mb=rss_sim, rss_peak_statistics_mb=hwm_stats,
        ru_maxrss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        traced_peak_simulation_mb=traced_sim / 2**20, traced_peak_statistics_mb=traced_stats / 2**20,
        outputs_mb=out_bytes / 2**20,
        qualified_none=stats["none"].qualified_rate,
    )))


def memory_run(study_path, samples, chunk_size, engine="numba"):
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--_memory-child", str(samples),
         "--chunk-size", str(chunk_size), "--engine-child", engine, "--study", str(study_path)],
        capture_output=True, text=True, cwd=ROOT,
    )
    if proc.returncode:
        raise RuntimeError(f"memory child failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- benchmark


def run(args):
    study = load_study(args.study)
    rig, sc, comp, opt = study.rig, study.scenario, study.compensation, study.options
    N, M, K = args.samples, args.reference_rotors, args.repeats
    chunk = args.chunk_size or study.chunk_size
    mode_sets = {"II-1": (parse_mode("II-1"),), "five": tuple(study.modes)}
    five_names = "+".join(m.name for m in study.modes)
    R = {
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "cpu": cpu_model(), "cpu_count": os.cpu_count(),
                    "loadavg_start": os.getloadavg()},
        "versions": package_versions(),
        "study": str(args.study), "samples": N, "reference_rotors": M, "repeats": K,
        "chunk_size": chunk, "modes_five": five_names,
    }
    print(f"tolerance speed benchmarks — {R['date']}")
    print(f"machine: {R['machine']['cpu']}, {R['machine']['cpu_count']} cores, {R['machine']['platform']}")
    v = R["versions"]
    R["numba_threads"] = numba.get_num_threads()
    R["numba_threading_layer"] = None
    print(f"python {v['python']}, numpy {v['numpy']}, numba {v['numba']}; study {study.name}, "
          f"seed {study.seed}, chunk {chunk} rotors; timings: best of {K} (median in JSON)")
    print(f"numba threads: {R['numba_threads']} (NUMBA_NUM_THREADS {numba.config.NUMBA_NUM_THREADS})\n")

    # -- numba warm-up (compile / cache load), excluded from timings -------------------
    from tolerance.simulation.kernel import simulate_dockings_numba

    tT_w, dq_w = refmod.reference_inputs(rig, sc, study.seed, 64)
    t0 = time.perf_counter()
    simulate_dockings_numba(rig, sc, study.modes, comp, opt, tT_w, dq_w)
    R["numba_first_call_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    simulate_dockings_numba(rig, sc, study.modes, comp, opt, tT_w, dq_w, parallel=True)
    R["numba_parallel_first_call_s"] = time.perf_counter() - t0
    R["numba_threading_layer"] = "python threads (tolerance.simulation.kernel.chunks)"
    if args.compile_probe:
        R["numba_fresh_compile"] = compile_probe(args.study)

    # -- agreement ---------------------------------------------------------------------
    agree = refmod.compare_with_engines(study, M)
    R["agreement_mm"] = {k: d for k, (d, _) in agree.items()}
    print(f"agreement, reference vs engines on the first {M} rotors ({five_names}):")
    for k, (d, flags) in agree.items():
        print(f"  {k:22s} max |difference| of max(Δ), σ(Δ) = {d:.2e} mm  (limit flags equal: {flags})")
    worst = max(R["agreement_mm"].values())
    print(f"  -> {'OK' if worst <= 1e-9 else 'FAIL'}: ≤ 1e-9 mm required\n")

    # -- (a) reference ---------------------------------------------------------------
    tT_ref, dq_ref = refmod.reference_inputs(rig, sc, study.seed, M)
    model = refmod.ReferenceModel(rig, sc, comp, opt)
    R["reference_us"] = {"hand": {}, "package": {}}
    for key, modes in mode_sets.items():
        best, med, _ = timed(lambda m=modes: refmod.reference_dockings(
            rig, sc, m, comp, opt, tT_ref, dq_ref, model=model), K)
        R["reference_us"]["hand"][key] = {"best": us(best, M), "median": us(med, M)}
        best, med, _ = timed(lambda m=modes: refmod.package_dockings(
            rig, sc, m, comp, opt, tT_ref, dq_ref), K)
        R["reference_us"]["package"][key] = {"best": us(best, M), "median": us(med, M)}

    # -- (c) random-number floor -----------------------------------------------------
    best, med, inputs = timed(lambda: chunk_inputs(study, N, chunk), K)
    R["rng_floor_us"] = {"best": us(best, N), "median": us(med, N)}

    # -- (b) engines -----------------------------------------------------------------
    engines = {"numpy": simulate_dockings, "numba": simulate_dockings_numba}
    R["kernel_us"], R["monte_carlo_us"] = {}, {}
    mc_out = {}
    for name, fn in engines.items():
        R["kernel_us"][name], R["monte_carlo_us"][name] = {}, {}
        for key, modes in mode_sets.items():
            best, med, _ = timed(lambda f=fn, m=modes: [f(rig, sc, m, comp, opt, a, b) for a, b in inputs], K)
            R["kernel_us"][name][key] = {"best": us(best, N), "median": us(med, N)}
            best, med, res = timed(lambda e=name, m=modes: monte_carlo(
                rig, sc, m, comp, opt, samples=N, seed=study.seed, execution=ExecutionOptions(chunk_size=chunk, engine=e)), K)
            R["monte_carlo_us"][name][key] = {"best": us(best, N), "median": us(med, N)}
            if key == "five":
                mc_out[name] = res
    # the parallel=True kernel on 1, 2, … threads (numba.set_num_threads, which it reads), and
    # monte_carlo restricted to one thread
    R["kernel_us"]["numba_parallel"] = {}
    R["kernel_us"]["numba_parallel_threads"] = {}
    n_max = R["numba_threads"]
    prev = numba.get_num_threads()
    try:
        for nt in range(1, n_max + 1):
            numba.set_num_threads(nt)
            R["kernel_us"]["numba_parallel_threads"][str(nt)] = row = {}
            for key, modes in mode_sets.items():
                best, med, _ = timed(lambda m=modes: [simulate_dockings_numba(
                    rig, sc, m, comp, opt, a, b, parallel=True) for a, b in inputs], K)
                row[key] = {"best": us(best, N), "median": us(med, N)}
    finally:
        numba.set_num_threads(prev)
    R["kernel_us"]["numba_parallel"] = R["kernel_us"]["numba_parallel_threads"][str(n_max)]
    numba_engine_reference_warmup(study)
    R["lanes_vs_scalar"] = lanes_vs_scalar(study, inputs, K)
    R["monte_carlo_us"]["numba_threads1"] = {}
    for key, modes in mode_sets.items():
        best, med, _ = timed(lambda m=modes: monte_carlo(
            rig, sc, m, comp, opt, samples=N, seed=study.seed, execution=ExecutionOptions(chunk_size=chunk, engine="numba", threads=1)), K)
        R["monte_carlo_us"]["numba_threads1"][key] = {"best": us(best, N), "median": us(med, N)}
    R["numpy_vs_numba_mm"] = max(
        float(np.max(np.abs(mc_out["numpy"][m][k] - mc_out["numba"][m][k])))
        for m in mc_out["numpy"] for k in ("max_gap", "std_gap"))
    inputs = mc_out = None  # free the chunk inputs before the later stages

    # -- (d) the paper study through run_study ---------------------------------------
    run_study(study, samples=2 * RNG_BLOCK, execution=ExecutionOptions(engine="numba"))  # first-call imports (statsmodels)
    R["run_study_s"] = {}
    for label, kw, reps in (("numba", dict(engine="numba"), K),
                            ("numba, threads=1", dict(engine="numba", threads=1), K),
                            ("numpy", dict(engine="numpy"), 1),
                            ("numba, workers=2", dict(engine="numba", workers=2), 1)):
        walls, sims = [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            res = run_study(study, samples=N, execution=ExecutionOptions(**kw))
            walls.append(time.perf_counter() - t0)
            sims.append(res.provenance["simulation_time_s"])
        R["run_study_s"][label] = {"best": min(walls), "median": st.median(walls),
                                   "simulation_time_s": min(sims),
                                   "threads": res.provenance.get("threads")}
    # overlapped chunks (backends.overlap) on and off, alternating in this process
    default_overlap, walls = backends.OVERLAP, {"overlapped": [], "one at a time": []}
    try:
        for _ in range(max(K, 7)):
            for label in walls:
                backends.OVERLAP = default_overlap if label == "overlapped" else 1
                t0 = time.perf_counter()
                run_study(study, samples=N, execution=ExecutionOptions(engine="numba"))
                walls[label].append(time.perf_counter() - t0)
    finally:
        backends.OVERLAP = default_overlap
    R["run_study_overlap_s"] = {label: {"best": min(w), "median": st.median(w)} for label, w in walls.items()}
    R["run_study_overlap_s"]["paired_median_ratio"] = st.median(
        a / b for a, b in zip(walls["one at a time"], walls["overlapped"], strict=True))
    R["run_study_overlap_s"]["overlap"] = default_overlap
    if args.profile:
        pr = cProfile.Profile()
        pr.enable()
        run_study(study, samples=N, execution=ExecutionOptions(engine="numba"))
        pr.disable()
        buf = io.StringIO()
        pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(args.profile_top)
        R["profile_run_study_numba"] = buf.getvalue()
        R["profile_breakdown_s"] = profile_breakdown(pr)

    # -- (e) one NC instruction ------------------------------------------------------
    target = tT_ref[0]
    R["nc_instruction_us"] = {}
    for mode in ("II-2", "II-3", "none"):
        for _ in range(50):
            nc_instruction(rig, target, mode, comp)
        times = []
        for _ in range(args.nc_repeats):
            t0 = time.perf_counter()
            nc_instruction(rig, target, mode, comp)
            times.append(time.perf_counter() - t0)
        R["nc_instruction_us"][mode] = {"median": 1e6 * st.median(times), "min": 1e6 * min(times)}

    # -- (f) memory of large runs ----------------------------------------------------
    R["memory"] = []
    sys.stdout.flush()
    if args.large:
        small = max(2 * RNG_BLOCK, args.large // 10)
        for n, c in ((small, chunk), (args.large, chunk), (small, 4 * chunk)):
            print(f"  [memory] {n:,} rotors, chunk {c} ...", file=sys.stderr, flush=True)
            R["memory"].append(memory_run(args.study, n, c))

    R["machine"]["loadavg_end"] = os.getloadavg()  # 1/5/15-min load: > 1 at the start hints at a busy machine
    report(R, study)
    if args.json:
        Path(args.json).write_text(json.dumps(R, indent=2) + "\n")
        print(f"\nwrote {args.json}")
    return R


def report(R, study):
    N, M = R["samples"], R["reference_rotors"]
    ref, ker, mc = R["reference_us"], R["kernel_us"], R["monte_carlo_us"]
    rows = [
        (f"reference A: hand-written, per rotor ({M} rotors)", ref["hand"]["II-1"]["best"],
         ref["hand"]["five"]["best"]),
        (f"reference B: package functions, per rotor ({M} rotors)", ref["package"]["II-1"]["best"],
         ref["package"]["five"]["best"]),
        (f"numpy engine, kernel only ({N:,} rotors)", ker["numpy"]["II-1"]["best"], ker["numpy"]["five"]["best"]),
        ("numpy engine, monte_carlo (RNG + kernel)", mc["numpy"]["II-1"]["best"], mc["numpy"]["five"]["best"]),
        (f"numba serial kernel only ({N:,} rotors)", ker["numba"]["II-1"]["best"], ker["numba"]["five"]["best"]),
        *((f"numba parallel=True kernel, {nt} thread{'s' if nt != '1' else ''}", r["II-1"]["best"], r["five"]["best"])
          for nt, r in ker["numba_parallel_threads"].items()),
        (f"numba engine, monte_carlo (RNG + kernel, {R['numba_threads']} threads)", mc["numba"]["II-1"]["best"],
         mc["numba"]["five"]["best"]),
        ("numba engine, monte_carlo, threads=1", mc["numba_threads1"]["II-1"]["best"],
         mc["numba_threads1"]["five"]["best"]),
        ("random-number floor (block_normals+targets+motion_errors)", R["rng_floor_us"]["best"],
         R["rng_floor_us"]["best"]),
    ]
    w = max(len(r[0]) for r in rows)
    print("\n(a)-(c) time per rotor, µs (best of repeats)")
    print(f"  {'':{w}s}  {'II-1 alone':>11s}  {'five modes':>11s}")
    for label, a, b in rows:
        print(f"  {label:{w}s}  {a:11.2f}  {b:11.2f}")
    lv = R["lanes_vs_scalar"]
    floor = R["rng_floor_us"]["best"]
    print(f"\n(b') serial kernels, five modes, alternating: scalar oracle {lv['scalar_us']['best']:.2f} µs "
          f"(median {lv['scalar_us']['median']:.2f}), lanes {lv['lanes_us']['best']:.2f} µs "
          f"(median {lv['lanes_us']['median']:.2f}); paired ratio {lv['paired_ratio']['median']:.2f}×; "
          f"outputs identical as bytes: {'yes' if lv['identical_bytes'] else 'NO'}")
    print(f"     per core against the random-number floor ({floor:.2f} µs): scalar "
          f"{lv['scalar_us']['best'] / floor:.1f}×, lanes {lv['lanes_us']['best'] / floor:.1f}×")

    print("\n(d) speed-up over the per-rotor references (goal ≥ 300×)")
    print(f"  {'':{w}s}  {'vs A: II-1':>11s}  {'vs A: five':>11s}  {'vs B: II-1':>11s}  {'vs B: five':>11s}")
    R["speedup"] = {}
    for label, key, src in (("numpy engine, kernel only", "numpy_kernel", ker["numpy"]),
                            ("numpy engine, monte_carlo", "numpy_monte_carlo", mc["numpy"]),
                            ("numba serial kernel only", "numba_kernel", ker["numba"]),
                            ("numba parallel=True kernel", "numba_parallel_kernel", ker["numba_parallel"]),
                            ("numba engine, monte_carlo", "numba_monte_carlo", mc["numba"]),
                            ("numba engine, monte_carlo, threads=1", "numba_monte_carlo_threads1",
                             mc["numba_threads1"])):
        r = {f"{base}_{m}": ref[base][m]["best"] / src[m]["best"] for base in ("hand", "package") for m in ("II-1", "five")}
        R["speedup"][key] = r
        print(f"  {label:{w}s}  {r['hand_II-1']:10.0f}×  {r['hand_five']:10.0f}×  "
              f"{r['package_II-1']:10.0f}×  {r['package_five']:10.0f}×")
    print(f"\n    paper study, five modes, {N:,} rotors, run_study (goal < 1 s at 100,000):")
    for label, r in R["run_study_s"].items():
        print(f"    {label:18s} {r['best']:7.3f} s total (best; median {r['median']:.3f} s), "
              f"of which simulation {r['simulation_time_s']:.3f} s (best)")
    ov = R["run_study_overlap_s"]
    print(f"    numba, {ov['overlap']} chunks overlapped against one at a time (alternating): "
          f"{ov['overlapped']['best']:.3f} / {ov['one at a time']['best']:.3f} s best, "
          f"{ov['overlapped']['median']:.3f} / {ov['one at a time']['median']:.3f} s median, "
          f"paired median ratio {ov['paired_median_ratio']:.2f}×")
    print(f"    numpy vs numba engine at {N:,} rotors: max |difference| {R['numpy_vs_numba_mm']:.1e} mm")
    print(f"    numba warm-up in this process (excluded above): serial {R['numba_first_call_s']:.2f} s, "
          f"parallel {R['numba_parallel_first_call_s']:.2f} s (cache load if the on-disk cache is warm)")
    fc = R.get("numba_fresh_compile")
    if fc:
        print(f"    numba fresh compile (empty cache, new process): import {fc['import_s']:.2f} s, "
              f"first call {fc['first_call_s']:.2f} s, second call {1e3 * fc['second_call_s']:.2f} ms, "
              f"first parallel=True call {fc.get('parallel_first_call_s', float('nan')):.2f} s")

    nc = R["nc_instruction_us"]
    print("\n(e) one NC instruction, nc_instruction(rig, target, mode, study gains), one pose")
    for mode, r in nc.items():
        print(f"    {mode:5s} median {r['median']:8.1f} µs  (min {r['min']:.1f} µs)")
    print(f"    paper controller, II-2 on an Intel Atom D525: {PAPER_NC_II2_MS:.0f} ms "
          f"-> {1e3 * PAPER_NC_II2_MS / nc['II-2']['median']:,.0f}× faster here "
          f"(different CPU; not a like-for-like comparison)")
    print(f"    II-2 vs II-3: {100 * (1 - nc['II-2']['median'] / nc['II-3']['median']):.1f} % less time "
          f"(paper: 35.5 %)")

    if R["memory"]:
        n_modes = len(study.modes)
        print("\n(f) peak memory of large runs (fresh subprocess each, numba engine, five modes; MiB)")
        print(f"    {'rotors':>11s} {'chunk':>6s} {'sim s':>7s} {'RSS before':>10s} {'RSS peak':>9s} "
              f"{'outputs':>8s} {'working':>8s} {'traced wk':>9s} {'stats s':>7s} {'stats +':>8s}")
        for r in R["memory"]:
            working = r["rss_peak_simulation_mb"] - r["rss_before_mb"] - r["outputs_mb"]
            print(f"    {r['samples']:11,d} {r['chunk_size']:6d} {r['simulation_s']:7.1f} "
                  f"{r['rss_before_mb']:10.0f} {r['rss_peak_simulation_mb']:9.0f} "
                  f"{r['outputs_mb']:8.0f} {working:8.0f} "
                  f"{r['traced_peak_simulation_mb'] - r['outputs_mb']:9.1f} "
                  f"{r['statistics_s']:7.1f} {r['rss_peak_statistics_mb'] - r['rss_after_simulation_mb']:8.0f}")
        print(f"    RSS before = after imports and warm-up; RSS peak = peak during monte_carlo (VmHWM, reset "
              f"before the run);\n    outputs = {OUTPUT_BYTES_PER_ROTOR_MODE} B × {n_modes} modes per rotor "
              f"(max, std float64; in_limits bool), unavoidable;\n    working = RSS peak − RSS before − outputs; "
              f"traced wk = tracemalloc peak − outputs (NumPy/Python allocations only);\n"
              f"    stats + = extra peak RSS of mode_statistics over the finished outputs (grows with N)")
    if "profile_run_study_numba" in R:
        print(f"\ncProfile of run_study (numba, {N:,} rotors): where the time goes (cumulative s)")
        for k, v in R["profile_breakdown_s"].items():
            print(f"    {k:56s} {v:7.3f}")
        print("\n  top entries by own time:")
        print(R["profile_run_study_numba"])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--study", default=str(STUDY), help="study file (default: the paper study)")
    p.add_argument("--samples", type=int, default=100_000, help="rotors for the engine timings (default 100,000)")
    p.add_argument("--reference-rotors", type=int, default=300, help="rotors for the reference (default 300)")
    p.add_argument("--large", type=int, default=10_000_000,
                   help="rotors of the large memory run (default 10,000,000; 0 = skip); also runs large/10")
    p.add_argument("--repeats", type=int, default=3, help="repeats per timing, best reported (default 3)")
    p.add_argument("--chunk-size", type=int, default=None, help="rotors per chunk (default: the study's)")
    p.add_argument("--nc-repeats", type=int, default=2000, help="repeats of the single NC instruction")
    p.add_argument("--no-compile-probe", dest="compile_probe", action="store_false",
                   help="skip the fresh-process numba compile measurement")
    p.add_argument("--profile", action="store_true", help="cProfile run_study (numba) and print the top entries")
    p.add_argument("--profile-top", type=int, default=15)
    p.add_argument("--json", metavar="FILE", help="also write every number to FILE")
    p.add_argument("--_memory-child", dest="memory_child", type=int, help=argparse.SUPPRESS)
    p.add_argument("--engine-child", default="numba", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.memory_child:
        memory_child(args.study, args.memory_child, args.chunk_size or load_study(args.study).chunk_size,
                     args.engine_child)
        return 0
    if args.samples < 2 * RNG_BLOCK or args.reference_rotors < 2:
        p.error(f"--samples must be ≥ {2 * RNG_BLOCK} and --reference-rotors ≥ 2")
    run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
