"""One ExecutionOptions for every entry point (issue 21, item 2): checked once when it is made, its
errors naming the field as a Python caller wrote it and the option as the command line does; the
entry points take it and keep their parameter lists short; monte_carlo and summarise_run are one
chunk driver (the same per-rotor numbers, the same progress)."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import tolerance
from tolerance.allocation import AllocationSettings, Cost, Input, Requirement, allocate, tradeoff
from tolerance.analysis.accuracy import run_study
from tolerance.analysis.allocation.rig_study import run_allocation
from tolerance.analysis.sensitivity.run import run_sensitivity
from tolerance.analysis.validation.run import run_validation
from tolerance.cli.app import one_line
from tolerance.errors import AllocationError, ArgumentError, ClusterArgumentError, ClusterError
from tolerance.limits import CHUNK_SIZE, THREADS, WORKERS
from tolerance.simulation.backends import LocalBackend
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.monte_carlo import monte_carlo, summarise_run
from tolerance.simulation.random import RNG_BLOCK

from .conftest import ROOT, STUDY_FILE


@pytest.mark.parametrize("field, value, says", [
    ("workers", 0, "must be a whole number ≥ 1 and ≤ 256 (processes)"),
    ("workers", WORKERS.hi + 1, "≤ 256"),
    ("workers", 2.0, "must be a whole number"),
    ("threads", 0, "≤ 1024 (threads)"),
    ("chunk_size", CHUNK_SIZE.hi + 1, "(the study files' limit of output.chunk_size)"),
    ("engine", "gpu", "must be one of auto, numpy, numba"),
    ("max_memory", "lots", "must be a size such as 8G"),
    ("max_memory", -1, "must be a number of bytes ≥ 0"),
    ("progress", 3, "must be a function or None"),
    ("cluster", "bogus", "not a cluster"),
])
def test_a_bad_field_is_named_as_the_caller_wrote_it(field, value, says):
    with pytest.raises(ArgumentError) as e:
        ExecutionOptions(**{field: value})
    assert (e.value.argument, e.value.value) == (field, value) and says in str(e.value)
    assert str(e.value).startswith(f"{field}={value!r}: ")


def test_the_command_line_names_the_same_errors_by_its_options():
    """The CLI's one_line turns each field's error into its option's (--chunk-size and --max-memory too)."""
    for field, value, option in (("workers", 0, "--workers"), ("chunk_size", 0, "--chunk-size"),
                                 ("threads", 0, "--threads"), ("max_memory", -1, "--max-memory")):
        with pytest.raises(ArgumentError) as e:
            ExecutionOptions(**{field: value})
        assert one_line(e.value).startswith(f"{option} {value}: "), one_line(e.value)


def test_the_limits_are_those_of_tolerance_limits():
    assert ExecutionOptions(workers=WORKERS.hi, threads=THREADS.hi, chunk_size=CHUNK_SIZE.hi).workers == WORKERS.hi
    from tolerance.simulation.backends import MAX_LOCAL_WORKERS

    assert MAX_LOCAL_WORKERS == WORKERS.hi


def test_where_it_runs_is_one_of_workers_cluster_client_or_backend():
    with pytest.raises(ClusterArgumentError, match=r"^workers=2: cannot be combined with a cluster"):
        ExecutionOptions(workers=2, cluster="local:2")
    with pytest.raises(ClusterError, match="give either cluster= or client=, not both"):
        ExecutionOptions(cluster="local", client=object())
    with LocalBackend(2) as b:
        with pytest.raises(ClusterError, match="give either backend= or workers="):
            ExecutionOptions(backend=b, workers=2)
        assert ExecutionOptions(backend=b).chunks_here() == 2
    with pytest.raises(ArgumentError, match=r"^backend="):
        ExecutionOptions(backend="local")
    spec = ExecutionOptions(cluster="local:3").cluster  # parsed once, when the options are made
    assert (spec.kind, spec.n_workers) == ("local", 3) and ExecutionOptions(cluster="local:3").chunks_here() == 3


def test_a_size_may_be_written_as_the_command_line_writes_it():
    assert ExecutionOptions(max_memory="8G").max_memory == 8 * 2**30
    assert ExecutionOptions(max_memory=10**9).max_memory == 10**9


def test_a_dask_run_has_at_least_its_minimum_chunk():
    from tolerance.simulation.backends import DASK_MIN_CHUNK

    assert ExecutionOptions().chunk_rotors(4096) == 4096
    assert ExecutionOptions(cluster="local:2").chunk_rotors(4096) == DASK_MIN_CHUNK
    assert ExecutionOptions(cluster="local:2", chunk_size=4096).chunk_rotors(8192) == 4096


def test_an_entry_point_takes_only_execution_options():
    with pytest.raises(ArgumentError, match=r"^execution=\{'workers': 2\}: must be an ExecutionOptions"):
        run_study(STUDY_FILE, samples=100, execution={"workers": 2})
    with pytest.raises(TypeError):
        run_study(STUDY_FILE, samples=100, workers=2)  # the keywords of before: not silently taken


def test_an_option_an_entry_point_does_not_use_is_refused_not_ignored():
    inputs = [Input("a", 0.0, 0.1, cost=Cost.reciprocal(1.0)), Input("b", 0.0, 0.1, cost=Cost.reciprocal(1.0))]
    req = Requirement(std_max=0.1)
    with pytest.raises(ArgumentError, match=r"^threads=2: does not apply to allocate"):
        allocate(lambda X: X.sum(axis=1), inputs, req, execution=ExecutionOptions(threads=2))
    with pytest.raises(ArgumentError, match=r"^chunk_size=4096: does not apply to a sensitivity study"):
        run_sensitivity(ROOT / "studies" / "zhou2022-sensitivity.toml", execution=ExecutionOptions(chunk_size=4096))
    with pytest.raises(ArgumentError, match=r"^threads=2: does not apply to an allocation"):
        run_allocation(ROOT / "studies" / "zhou2022-allocation.toml", execution=ExecutionOptions(threads=2))


def test_allocation_settings_are_checked_when_made():
    with pytest.raises(AllocationError, match="^start must be"):
        AllocationSettings(start="middle")
    with pytest.raises(AllocationError, match="^on_infeasible must be one of raise, return"):
        AllocationSettings(on_infeasible="ignore")
    with pytest.raises(AllocationError, match="^maxiter must be an integer >= 1"):
        AllocationSettings(maxiter=0)
    with pytest.raises(ArgumentError, match=r"^margin='0\.01': must be \"auto\""):
        AllocationSettings(margin="0.01")
    assert AllocationSettings(fixed="hub").fixed == ("hub",)


def test_tradeoff_returns_infeasible_points_unless_told_to_raise():
    inputs = [Input("a", 0.0, 0.1, cost=Cost.reciprocal(1.0), bounds=(0.05, 0.2))]
    req = Requirement(std_max=0.001)  # out of reach: the lower bound alone gives σ ≈ 0.0167
    got = tradeoff(lambda X: X[:, 0], inputs, req, targets=[0.001], method="rss", verify=False)
    assert not got[0].feasible
    with pytest.raises(AllocationError):
        tradeoff(lambda X: X[:, 0], inputs, req, targets=[0.001], method="rss", verify=False,
                 settings=AllocationSettings(on_infeasible="raise"))


@pytest.mark.parametrize("fn", [run_study, run_sensitivity, run_validation, allocate, run_allocation])
def test_each_entry_point_takes_execution_and_at_most_ten_parameters(fn):
    params = inspect.signature(fn).parameters
    assert "execution" in params and len(params) <= 10, list(params)


def test_execution_options_is_public():
    assert tolerance.ExecutionOptions is ExecutionOptions


def test_monte_carlo_and_summarise_run_are_one_driver(paper_study):
    """The per-rotor arrays of monte_carlo and of summarise_run's first pass are the same bits, and
    both report every rotor, chunk by chunk, to progress."""
    s = paper_study
    args = (s.rig, s.scenario, s.modes, s.compensation, s.options)
    n = 3 * RNG_BLOCK - 5
    seen_a, seen_b = [], []
    a = monte_carlo(*args, samples=n, seed=3, execution=ExecutionOptions(chunk_size=RNG_BLOCK, progress=seen_a.append))
    run = summarise_run(*args, samples=n, seed=3, threshold=s.threshold, keep=True,
                        execution=ExecutionOptions(chunk_size=RNG_BLOCK, progress=seen_b.append))
    assert seen_a == seen_b == [RNG_BLOCK, RNG_BLOCK, RNG_BLOCK - 5]
    for m in a:
        for k in ("max_gap", "std_gap", "in_limits"):
            np.testing.assert_array_equal(a[m][k], run.per_rotor[m][k], err_msg=f"{m} {k}")
    part = monte_carlo(*args, samples=n, seed=3, execution=ExecutionOptions(chunk_size=RNG_BLOCK), blocks=(1, 3))
    for m in a:
        np.testing.assert_array_equal(part[m]["max_gap"], a[m]["max_gap"][RNG_BLOCK:])


def test_the_default_options_are_those_of_no_options(paper_study):
    a = run_study(paper_study, samples=2000, seed=5)
    b = run_study(paper_study, samples=2000, seed=5, execution=ExecutionOptions())
    assert a.to_dict()["modes"] == b.to_dict()["modes"]
