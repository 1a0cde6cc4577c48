"""Run a sensitivity study: design → model → SALib analyses → :class:`SensitivityResult` (methods §8).

A sensitivity study is a study file with a ``[sensitivity]`` table
(``docs/sensitivity.md``). Each input is one of the rig's 30 parameter errors (24
static, 6 motion) — or, optionally, one of the six fixed-part pose offsets — with a
distribution derived from its tolerance ±t. SALib makes the design on the unit
hypercube; :meth:`UncertainInput.ppf` maps each column to the input's distribution; the
design's rows are docked by the same engine as the Monte Carlo (one row = one rotor;
the compiled kernel where it applies) on the same backend (this process, worker
processes or a Dask cluster, :mod:`tolerance.simulation.backends`); SALib estimates the
indices, one analysis per mode and output, as jobs of that backend too.

Model evaluation per row: the static errors not listed as inputs keep the rig's
values (× the study's static_scale); motion errors not listed are zero; the
fixed-part pose is nominal unless ``fixed_part = "inputs"``. With
``known_static = "inputs"`` (default) each static input *is* that static error and
the compensator knows it (the premise of the Monte Carlo: the static errors are
identified); with ``"rig"`` each static input is an unidentified deviation added to
the rig file's value, and the compensator knows only the rig file's values.
"""

from __future__ import annotations

import os
from contextlib import closing

import numpy as np

from ...simulation.engines import engine_loader, resolve_engine
from ...simulation.execution import ExecutionOptions
from ...simulation.memory import check_memory, design_bytes
from ..provenance import Clock, provenance
from .design import SensitivitySetup, draw_rows, salib_seed, sample, setup
from .evaluate import evaluate, linear_contributions
from .morris import analyse_morris, morris_entry
from .reliability import reliability
from .result import SensitivityResult
from .sobol import analyse_sobol, sobol_entry

__all__ = ["run_sensitivity", "analyse"]


def analyse(method: str, *args):
    """One SALib analysis (one mode and output) as a job of a backend: :func:`analyse_sobol` or
    :func:`analyse_morris` of ``args``. Top level, so that a worker process or a Dask worker runs it;
    its arguments are separate so that those shared by every job (SALib's problem, Morris's
    design) are sent to a Dask cluster once."""
    return (analyse_sobol if method == "sobol" else analyse_morris)(args)


def run_sensitivity(
    study, *, method: str | None = None, samples: int | None = None, seed: int | None = None, model=None,
    command: list[str] | None = None, execution: ExecutionOptions | None = None,
) -> SensitivityResult:
    """Run a Sobol or Morris sensitivity study; returns a :class:`SensitivityResult`.

    ``study`` is a study (path or object) with a ``[sensitivity]`` table, or a
    :class:`SensitivitySetup` from :func:`setup` (then the overrides are ignored).
    ``model(X) -> {mode: {output: (N,)}}`` replaces the docking model (for checks
    against functions with known indices, e.g. Ishigami); the default is
    :func:`evaluate`.

    ``execution`` (:class:`~tolerance.simulation.execution.ExecutionOptions`) says where and
    how the work runs, as for :func:`~tolerance.analysis.accuracy.run_study`: ``workers``
    local processes (default: this process), or a Dask cluster (``cluster`` or ``client``);
    both the design's rows and the SALib analyses run there. ``engine`` (``auto``, ``numpy``,
    ``numba``) docks the rows; ``threads`` are the compiled kernel's threads in a single local
    process (worker processes and Dask tasks run one); ``max_memory`` bounds the design;
    ``progress(stage, advance, total)`` is called as design rows are docked (stage ``"model"``,
    after each job) and as outputs are analysed (stage ``"analysis"``). None of these change the
    numbers, but the engine, whose gaps differ from the NumPy engine's by ≲1e-13 mm (methods §6.5).
    """
    execution = ExecutionOptions.of(execution)
    execution.refuse_unused(("chunk_size",), "a sensitivity study (each job docks a part of the design)")
    su = study if isinstance(study, SensitivitySetup) else setup(study, method=method, samples=samples, seed=seed)
    used_engine = resolve_engine(su.study.options, execution.engine, su.study.rig) if model is None else None
    check_memory(design_bytes(su.rows, len(su.inputs), len(su.modes) * len(su.outputs)),
                 what=f"a {su.method} design of {su.rows:,} rows", limit=execution.max_memory,
                 options="use a smaller design (--samples) or fewer modes and outputs")
    clock = Clock()
    with execution.opened() as backend:  # reached before any work
        used_threads = backend.kernel_threads(used_engine or "numpy", execution.threads)
        backend_info = backend.describe()
        t_open = clock.elapsed()
        indices, lin, Y, timing = _run(su, backend, model, execution.engine, used_threads, execution.progress,
                                       clock, t_open)
    timing["total"] = round(clock.elapsed(), 4)
    prov = provenance(
        su.study, clock, command=command, versions=("SALib",),
        rig_file=os.path.normpath(su.study.rig.source) if su.study.rig.source else None,
        rig_sha256=su.study.rig.sha256,
        seed=su.seed,
        seed_source=su.seed_source,
        salib_seed=salib_seed(su.seed),
        sampler=("SALib.sample.sobol.sample(scramble=True)" if su.method == "sobol"
                 else f"SALib.sample.morris.sample(num_levels={su.levels})"),
        analyzer=f"SALib.analyze.{su.method}.analyze(num_resamples={su.bootstrap}, conf_level={su.confidence})",
        engine=used_engine,  # None: the rows went to a model function, not to an engine
        engine_loader=engine_loader(used_engine),
        workers=execution.workers,
        threads=used_threads,
        backend=backend_info,
    )
    outside = {m.name: int(Y[m.name].get("_outside_limits", 0)) for m in su.modes}
    return SensitivityResult(su, indices, lin, timing, prov, outside)


def _run(su: SensitivitySetup, backend, model, engine: str, threads: int, progress, clock: Clock, t_open: float):
    """Design, model and analyses on ``backend``: ``(indices, linear, Y, timing)``."""
    problem = su.problem
    U, X = sample(su)
    t_sample = clock.elapsed() - t_open

    n_rows = X.shape[0]
    model_progress = (lambda n: progress("model", n, n_rows)) if progress is not None else None
    if model is None:
        Y = evaluate(su, X, engine=engine, threads=threads, backend=backend, progress=model_progress)
    else:
        Y = model(X)
    lin = linear_contributions(su, engine=engine) if su.method == "sobol" and model is None else {}
    t_model = clock.elapsed() - t_open - t_sample

    jobs, keys = [], []
    indices: dict = {m.name: dict.fromkeys(su.outputs) for m in su.modes}  # keeps the study's order
    for m in su.modes:
        for o in su.outputs:
            y = Y[m.name][o]
            if np.ptp(y) == 0:
                indices[m.name][o] = {"constant": True, "mean": float(y[0]), "variance": 0.0}
                continue
            keys.append((m.name, o))
            if su.method == "sobol":
                jobs.append(("sobol", problem, y, su.second_order, su.bootstrap, su.confidence, salib_seed(su.seed),
                             su.design_size))
            else:
                jobs.append(("morris", problem, U, y, su.bootstrap, su.confidence, su.levels, salib_seed(su.seed)))
    counted = draw_rows(su)
    with closing(backend.map_ordered(analyse, jobs)) as results:  # in job order, on every backend
        for (mode, o), r in zip(keys, results, strict=True):
            y = Y[mode][o]
            if su.method == "sobol":
                si, conv, notes = r
                indices[mode][o] = {**sobol_entry(su, mode, o, y, si, conv, lin.get(mode, {}).get(o)),
                                    "salib_warnings": notes}
            else:
                indices[mode][o] = morris_entry(su, y, r)
            indices[mode][o]["reliability"] = reliability(y, counted)
            if progress is not None:
                progress("analysis", 1, len(jobs))
    t_analysis = clock.elapsed() - t_open - t_sample - t_model
    timing = {"sampling": round(t_sample, 4), "model": round(t_model, 4), "analysis": round(t_analysis, 4),
              "total": None, "analyses": len(jobs), "outputs": len(su.modes) * len(su.outputs)}
    return indices, lin, Y, timing
