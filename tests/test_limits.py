"""Every size has one limit (tolerance/limits.py), and the same message whichever way it came.

Issue 20, defects 5, 7 and 10: K of II-K, the rotors of a run, the CRN and verification dockings
of an allocation and the trade-off targets are checked by the study file, the command line and
the Python API with one rule; duplicates are refused everywhere; free text has a length limit,
checked when the file is read; an allocation coefficient without its cost model, a number given
as a string, a complex model output and an exception of the model are errors; an infinite bound,
a FIFO or a device as study.rig, and a too large adaptive.block_rotors read as what they are.
Each case first reproduces what the defect did (it ran, or it said something else).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import threading
from pathlib import Path

import numpy as np
import pytest

from tolerance import limits
from tolerance.allocation import (
    AllocationSettings,
    Cost,
    Input,
    Requirement,
    allocate,
    tradeoff,
    verify,
)
from tolerance.analysis.adaptive import plan_for
from tolerance.analysis.allocation.rig import rig_inputs, rig_model
from tolerance.analysis.allocation.rig_study import run_allocation
from tolerance.cli import main
from tolerance.errors import AllocationArgumentError, AllocationError, ArgumentError, StudyFileError
from tolerance.model.compensation import nc_instruction, parse_mode
from tolerance.study.study_file import load_study

from .conftest import ROOT, STUDY_FILE

ALLOC = ROOT / "studies" / "zhou2022-allocation.toml"
RIG = ROOT / "data" / "rigs" / "zhou2022.toml"


def _cli(argv) -> tuple[int, str]:
    """Exit status and stderr of the command line run in this process (a usage error included)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse: a bad option value
            rc = exc.code
    return rc, err.getvalue()


def _one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.rstrip("\n").split("\n")
    assert len(lines) == 1, err
    return lines[0]


def _usage_error(err: str) -> str:
    """The error line of an argparse usage error (after its usage lines)."""
    assert "Traceback" not in err, err
    line = err.rstrip("\n").split("\n")[-1]
    assert line.startswith("tolerance ") and ": error: argument " in line, err
    return line


def _copy(tmp_path, source, edit=None, name="study.toml"):
    """A copy of a shipped study whose rig path is absolute, edited by ``edit(text)``."""
    text = source.read_text(encoding="utf-8").replace('rig = "../data/rigs/zhou2022.toml"', f'rig = "{RIG}"')
    p = tmp_path / name
    p.write_text(edit(text) if edit else text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def alloc_study():
    return load_study(ALLOC)


def _stack(X):
    return X.sum(axis=1)


INPUTS = [Input(f"x{i}", 1.0, 0.05, cost=Cost.reciprocal(1.0), bounds=(0.001, 0.2)) for i in range(3)]
REQ = Requirement(lower=2.8, upper=3.2, rate=0.99)


# --------------------------------------------------------------------------- the limits themselves


def test_the_limits_are_declared_once_with_their_reasons():
    """The CLI, the schema and the API use these objects; each states its reason."""
    assert (limits.ITERATIONS.lo, limits.ITERATIONS.hi) == (1, 100)
    assert (limits.CRN_SAMPLES.lo, limits.CRN_SAMPLES.hi) == (100, 10**7)
    assert (limits.VERIFY_SAMPLES.lo, limits.VERIFY_SAMPLES.hi) == (1000, 10**8)
    assert limits.TARGETS.longest == 20 and limits.MODES.longest == 20
    assert (limits.TITLE.longest, limits.DESCRIPTION.longest) == (200, 4000)
    for count in (limits.ITERATIONS, limits.RUN_SAMPLES, limits.CRN_SAMPLES, limits.VERIFY_SAMPLES):
        assert "(" in count.rule and count.why in count.rule
    # a count is a whole number: no bool, float or string
    assert limits.CRN_SAMPLES.holds(100) and limits.CRN_SAMPLES.holds(np.int64(10**7))
    for bad in (99, 10**7 + 1, True, 1000.0, "1000", None):
        assert not limits.CRN_SAMPLES.holds(bad), bad


def test_method_ii_has_converged_well_before_the_limit(paper_study):
    """The reason of K ≤ 100: at the paper study's λ = 0.6 (and at λ = 1) the command of II-50 equals
    that of II-100 to round-off, so no K above the limit can change a result."""
    from tolerance.model.compensation import Compensation
    from tolerance.simulation.draws import targets

    z = np.random.default_rng(1).standard_normal((64, 6))
    tT = targets(paper_study.rig, paper_study.scenario, z)
    for lam in (1.0, 0.6):
        comp = Compensation(kappa=1.0, lam=lam)
        q50, q100 = (nc_instruction(paper_study.rig, tT, f"II-{k}", comp) for k in (50, 100))
        assert np.abs(q50 - q100).max() < 1e-9, lam


# --------------------------------------------------------------------------- K of II-K


@pytest.mark.parametrize("mode", ["II-101", "II-100000", "II-1000000000", "II-" + "9" * 5000])
def test_a_mode_beyond_k_max_reads_the_same_from_file_cli_and_python(tmp_path, mode):
    """Before: II-1000000000 ran (tolerance run) and II-100000 (allocate) with no estimate; a K of
    5,000 digits was an unexpected ValueError of int(). Now one rule, wherever the name came from."""
    rule = limits.MODE_RULE
    with pytest.raises(ArgumentError) as e:
        parse_mode(mode)
    assert e.value.reason == rule and e.value.argument == "mode"
    # the study file, through --set, in every list of modes
    for cmd, study, key in (("run", STUDY_FILE, "compensation.modes"), ("allocate", ALLOC, "allocation.modes"),
                            ("allocate", ALLOC, "allocation.tradeoff_modes")):
        rc, err = _cli([cmd, study, "-o", tmp_path / "out", "--no-progress", "--set", f'{key}=["{mode}"]'])
        line = _one_line(err)
        assert rc == 1 and f": {key}: {rule}; got \"{mode[:40]}" in line, line
        assert not (tmp_path / "out").exists()
    # a file read directly
    p = _copy(tmp_path, STUDY_FILE, lambda t: t.replace('modes = ["none", "I", "II-1", "II-2", "II-3"]',
                                                          f'modes = ["none", "{mode}"]'))
    with pytest.raises(StudyFileError) as e:
        load_study(p)
    assert str(e.value).startswith(f"{p}: compensation.modes: {rule}; got ")


def test_the_largest_k_runs(alloc_study):
    assert parse_mode("II-100").iterations == 100
    model, _ = rig_model(alloc_study, ["II-100"])
    assert model.modes[0].iterations == 100


def test_the_python_api_refuses_a_mode_beyond_k_max(alloc_study, paper_study):
    with pytest.raises(ArgumentError, match=r"^mode='II-101': must be \"none\""):
        rig_model(alloc_study, ["II-101"])
    with pytest.raises(ArgumentError, match=r"^mode='II-101': "):
        nc_instruction(paper_study.rig, np.eye(4), "II-101")


# --------------------------------------------------------------------------- samples


def test_crn_samples_read_the_same_from_cli_file_and_python(tmp_path, alloc_study):
    """Before: allocate --samples 10000001 bypassed the file's cap of 10⁷, and allocate(samples=10**12)
    raised numpy's MemoryError after trying to allocate 22 TiB."""
    rule = limits.CRN_SAMPLES.rule
    rc, err = _cli(["allocate", ALLOC, "--samples", "10000001", "-o", tmp_path / "o"])
    assert rc == 2 and _usage_error(err).endswith(f"argument --samples: {rule}; got 10000001"), err
    rc, err = _cli(["allocate", ALLOC, "--set", "allocation.samples=10000001", "-o", tmp_path / "o"])
    assert rc == 1 and _one_line(err).endswith(f": allocation.samples: {rule}; got 10000001"), err
    with pytest.raises(AllocationArgumentError) as e:
        allocate(_stack, INPUTS, REQ, "monte_carlo", samples=10**12)
    assert str(e.value) == f"samples=1000000000000: {rule}" and isinstance(e.value, ArgumentError)
    with pytest.raises(ArgumentError) as e:
        run_allocation(alloc_study, samples=10**7 + 1)
    assert str(e.value) == f"samples=10000001: {rule}"
    # the lower limit is one too: the file and the API agree on 100
    assert load_study(ALLOC, overrides=["allocation.samples=100"]).allocation.samples == 100
    for bad in (99, "4096", 4096.0, True):
        with pytest.raises(ArgumentError, match=r"^samples="):
            run_allocation(alloc_study, samples=bad)
    assert not (tmp_path / "o").exists()


def test_verify_samples_read_the_same_from_cli_file_and_python(tmp_path, alloc_study):
    """Before: --verify-samples 100000001 bypassed the file's cap of 10⁸ and verify_samples=10**13 ran."""
    rule = limits.VERIFY_SAMPLES.rule
    rc, err = _cli(["allocate", ALLOC, "--verify-samples", "100000001", "-o", tmp_path / "o"])
    assert rc == 2 and _usage_error(err).endswith(f"argument --verify-samples: {rule}; got 100000001"), err
    rc, err = _cli(["allocate", ALLOC, "--set", "allocation.verify_samples=100000001", "-o", tmp_path / "o"])
    assert rc == 1 and _one_line(err).endswith(f": allocation.verify_samples: {rule}; got 100000001"), err
    with pytest.raises(AllocationArgumentError) as e:
        allocate(_stack, INPUTS, REQ, "rss", verify_samples=10**13)
    assert str(e.value) == f"verify_samples=10000000000000: {rule}"
    with pytest.raises(AllocationArgumentError, match=r"^samples=10000000000000: "):
        verify(_stack, INPUTS, REQ, samples=10**13)
    with pytest.raises(ArgumentError) as e:
        run_allocation(alloc_study, verify_samples=10**8 + 1)
    assert str(e.value) == f"verify_samples=100000001: {rule}"
    assert not (tmp_path / "o").exists()


def test_run_samples_read_the_same_from_cli_file_and_python(tmp_path, paper_study):
    from tolerance.analysis.accuracy import run_study

    rule = limits.RUN_SAMPLES.rule
    rc, err = _cli(["run", STUDY_FILE, "--samples", str(10**10 + 1), "-o", tmp_path / "o"])
    assert rc == 2 and "argument --samples: must be a whole number ≥ 2 and ≤ 10_000_000_000" in _usage_error(err)
    with pytest.raises(ArgumentError) as e:
        run_study(paper_study, samples=10**10 + 1)
    assert e.value.reason.startswith(rule)
    with pytest.raises(StudyFileError, match=r"study\.samples: must be ≥ 2 and ≤ 10_000_000_000"):
        load_study(STUDY_FILE, overrides=[f"study.samples={10**10 + 1}"])


# --------------------------------------------------------------------------- targets and duplicates


def test_too_many_targets_read_the_same_from_cli_file_and_python(tmp_path, alloc_study):
    """Before: --targets with 0.9 repeated 2,000 times ran until killed."""
    rule = limits.TARGETS.rule
    many = ",".join(f"{0.5 + i / 10000:.4f}" for i in range(2000))
    rc, err = _cli(["allocate", ALLOC, "--targets", many, "-o", tmp_path / "o"])
    assert rc == 2 and _usage_error(err).endswith(f"argument --targets: {rule}; got 2,000"), err
    rc, err = _cli(["allocate", ALLOC, "--targets", ",".join(["0.9"] * 2000), "-o", tmp_path / "o"])
    assert rc == 2 and "got 2,000" in _usage_error(err)
    listed = "[" + ", ".join(f"0.{50 + i}" for i in range(21)) + "]"
    rc, err = _cli(["allocate", ALLOC, "--set", f"allocation.tradeoff_targets={listed}", "-o", tmp_path / "o"])
    assert rc == 1 and _one_line(err).endswith(f": allocation.tradeoff_targets: {rule}; got 21"), err
    with pytest.raises(AllocationArgumentError) as e:
        tradeoff(_stack, INPUTS, REQ, targets=[0.9] * 2000, method="rss")
    assert str(e.value) == f"targets=[0.9, 0.9, 0.9, … (2,000 items)]: {rule}; got 2,000"
    with pytest.raises(ArgumentError, match=rf"^targets=.*: {re.escape(rule)}; got 21$"):
        run_allocation(alloc_study, targets=[0.5 + i / 100 for i in range(21)])
    assert not (tmp_path / "o").exists()


def test_duplicates_are_refused_consistently(tmp_path, alloc_study):
    """Before: duplicate tradeoff_targets were computed twice while duplicate modes were refused."""
    rc, err = _cli(["allocate", ALLOC, "--targets", "0.9,0.95,0.9", "-o", tmp_path / "o"])
    assert rc == 2 and _usage_error(err).endswith("argument --targets: must not repeat a target; got 0.9 twice"), err
    rc, err = _cli(["allocate", ALLOC, "--set", "allocation.tradeoff_targets=[0.9, 0.9]", "-o", tmp_path / "o"])
    assert rc == 1 and _one_line(err).endswith("allocation.tradeoff_targets: must not repeat a target; got 0.9 twice")
    with pytest.raises(AllocationArgumentError, match=r"must not repeat a target; got 0\.9 twice$"):
        tradeoff(_stack, INPUTS, REQ, targets=[0.9, 0.9], method="rss")
    with pytest.raises(ArgumentError, match=r"must not repeat a target; got 0\.9 twice$"):
        run_allocation(alloc_study, targets=(0.9, 0.9))
    for key in ("compensation.modes", "allocation.modes", "allocation.tradeoff_modes"):
        with pytest.raises(StudyFileError, match=rf"{key}: must not repeat a mode; got \"II-2\" twice$"):
            load_study(ALLOC, overrides=[f'{key}=["II-2", "II-2"]'])
    with pytest.raises(ArgumentError, match=r'must not repeat a mode; got "II-2" twice$'):
        rig_model(alloc_study, ["II-2", "II-2"])
    names = ", ".join(f'"II-{k}"' for k in range(1, 22))
    with pytest.raises(StudyFileError, match=r"compensation\.modes: must be at most 20 distinct modes .*; got 21$"):
        load_study(ALLOC, overrides=[f"compensation.modes=[{names}]"])
    assert not (tmp_path / "o").exists()


def test_the_targets_argument_takes_rates_only(alloc_study):
    for bad in ([1.5], ["0.9"], [float("nan")]):
        with pytest.raises(ArgumentError, match=r"^targets=.*: must be rates in \(0, 1\)"):
            run_allocation(alloc_study, targets=bad)
    with pytest.raises(AllocationArgumentError, match=r"^targets='0\.9': must be a number, not a string"):
        tradeoff(_stack, INPUTS, REQ, targets="0.9", method="rss")


# --------------------------------------------------------------------------- text lengths


@pytest.mark.parametrize("field, table, limit", [
    ("title", "study", limits.TITLE), ("description", "study", limits.DESCRIPTION),
    ("name", "study", limits.NAME), ("cost_note", "allocation", limits.NOTE),
])
def test_long_text_in_a_study_file_is_one_line_naming_file_field_length_and_limit(tmp_path, field, table, limit):
    """Before: a 100,000-character title was accepted, and the report's layout took minutes."""
    def edit(text, n):
        value = ("x" * n).join(['"', '"'])
        lines = text.splitlines()
        start = lines.index(f"[{table}]")
        i = next(j for j in range(start, len(lines)) if lines[j].startswith(f"{field} ="))
        lines[i] = f"{field} = {value}"
        return "\n".join(lines) + "\n"

    fits = _copy(tmp_path, ALLOC, lambda t: edit(t, limit.longest), name="fits.toml")
    assert len(getattr(load_study(fits) if table == "study" else load_study(fits).allocation,
                       field)) == limit.longest
    long = _copy(tmp_path, ALLOC, lambda t: edit(t, 100_000))
    rc, err = _cli(["run", long, "-o", tmp_path / "o", "--samples", "100", "--no-report"])
    line = _one_line(err)
    assert rc == 1 and line == (f"error: {long}: {table}.{field}: must be at most {limit.longest:,} characters "
                                f"({limit.why}); got 100,000"), line
    assert not (tmp_path / "o").exists()


def test_long_text_from_set_names_the_set(tmp_path):
    rc, err = _cli(["run", STUDY_FILE, "-o", tmp_path / "o", "--set", "study.title=" + "t" * 5000])
    line = _one_line(err)
    assert rc == 1 and line.startswith("error: --set study.title=ttt") and len(line) < 400, line
    assert line.endswith(": study.title: must be at most 200 characters (a title is one heading line of the "
                         "report); got 5,000")


def test_long_text_in_a_rig_file(tmp_path):
    text = RIG.read_text(encoding="utf-8")
    lines = text.splitlines()
    i = next(j for j, line in enumerate(lines) if line.startswith("title ="))
    lines[i] = 'title = "' + "r" * 201 + '"'
    rig = tmp_path / "rig.toml"
    rig.write_text("\n".join(lines) + "\n", encoding="utf-8")
    study = tmp_path / "study.toml"
    study.write_text(STUDY_FILE.read_text(encoding="utf-8").replace("../data/rigs/zhou2022.toml", str(rig)))
    with pytest.raises(StudyFileError) as e:
        load_study(study)
    assert str(e.value) == f"{rig}: rig.title: must be at most 200 characters ({limits.TITLE.why}); got 201"


def test_a_huge_study_file_is_refused_before_it_is_read(tmp_path):
    p = tmp_path / "big.toml"
    with p.open("w", encoding="utf-8") as fh:
        fh.write(STUDY_FILE.read_text(encoding="utf-8"))
        fh.write(("#" + "x" * 1023 + "\n") * (limits.TOML_BYTES // 1024 + 1))
    with pytest.raises(StudyFileError, match=r"is [0-9,]+ bytes; a study or rig file must be at most 16,777,216"):
        load_study(p)


# --------------------------------------------------------------------------- silent acceptance (defect 7)


def test_a_coefficient_without_its_cost_is_an_error_naming_the_entry(tmp_path, alloc_study):
    """Before: removing cost = "reciprocal" from the static.length entry (B = 100 kept) fixed the 9
    static-length inputs at their start with no note, and the cost fell from 253 to 236.5."""
    p = _copy(tmp_path, ALLOC, lambda t: t.replace('select = "static.length"    # Δd, Δa of every link\n'
                                                   'unit = "um"\ncost = "reciprocal"\n',
                                                   'select = "static.length"\nunit = "um"\n', 1))
    with pytest.raises(StudyFileError) as e:
        load_study(p)
    assert str(e.value).startswith(f"{p}: allocation.variables[0]: coefficient B given without cost; give cost = ")
    rc, err = _cli(["allocate", p, "-o", tmp_path / "o", "--no-progress"])
    assert rc == 1 and "allocation.variables[0]: coefficient B given without cost" in _one_line(err)
    assert not (tmp_path / "o").exists()
    # k with a cost that has no k, and A without a cost, are the same mistake
    with pytest.raises(StudyFileError, match=r"allocation\.variables\[0\]: coefficient k not used by cost "
                                             r"\"reciprocal\" \(A \+ B/t\)"):
        load_study(ALLOC, overrides=["allocation.variables[0].k=2.0"])
    with pytest.raises(StudyFileError, match=r"allocation\.variables\[5\]: coefficient A given without cost"):
        load_study(ALLOC, overrides=['allocation.variables[5]={select="Y.da", unit="um", A=1.0}'])
    # an entry without a cost and without coefficients still fixes its inputs, as documented
    fixed = load_study(ALLOC, overrides=['allocation.variables[0]={select="static.length", unit="um"}'])
    inputs, slots = rig_inputs(fixed)
    assert all(i.fixed for i, s in zip(inputs, slots, strict=True) if s.kind == "static" and s.quantity == "length")


@pytest.mark.parametrize("make, pattern", [
    (lambda: Input("a", 0.0, "0.05"), r"^input 'a': tolerance='0\.05': must be a number, not a string$"),
    (lambda: Input("a", "0", 0.05), r"^input 'a': nominal='0': must be a number, not a string$"),
    (lambda: Input("a", 0.0, True), r"^input 'a': tolerance=True: must be a number, not True or False$"),
    (lambda: Input("a", 0.0, 0.05 + 0j), r"^input 'a': tolerance=\(0\.05\+0j\): must be a real number"),
    (lambda: Input("a", 0.0, 0.05, bounds=("0", 1)), r"^input 'a': bounds\[0\]='0': must be a number, not a string$"),
    (lambda: Requirement(upper=1.0, rate="0.99"), r"^requirement: rate='0\.99': must be a number, not a string$"),
    (lambda: Requirement(std_max="0.1"), r"^requirement: std_max='0\.1': must be a number"),
    (lambda: Cost.reciprocal("1"), r"^cost: B='1': must be a number, not a string$"),
    (lambda: allocate(_stack, INPUTS, REQ, "monte_carlo", settings=AllocationSettings(margin="0.01")), r"^margin='0\.01': must be \"auto\""),
    (lambda: allocate(_stack, INPUTS, REQ, "monte_carlo", samples=4096.0), r"^samples=4096\.0: must be a whole"),
])
def test_the_allocation_api_refuses_numbers_that_are_not_numbers(make, pattern):
    """Before: tolerance="0.05" and rate="0.99" were read as numbers."""
    with pytest.raises(AllocationArgumentError, match=pattern) as e:
        make()
    assert isinstance(e.value, AllocationError) and isinstance(e.value, ArgumentError)


def test_the_allocation_api_refuses_complex_model_outputs():
    """Before: a complex output was cast to its real part (with only NumPy's ComplexWarning)."""
    with pytest.raises(AllocationError, match=r"^the model returned complex numbers \(dtype complex128\)"):
        allocate(lambda X: X.sum(axis=1) + 1e-3j, INPUTS, REQ, "rss")
    grad = type("M", (), {"__call__": lambda s, X: X.sum(axis=1), "gradient": lambda s, x: np.ones(3) + 0j})()
    with pytest.raises(AllocationError, match=r"^model\.gradient returned complex numbers"):
        allocate(grad, INPUTS, REQ, "rss")
    with pytest.raises(AllocationError, match=r"^the model returned ndarray of dtype <U"):
        allocate(lambda X: np.full(len(X), "1.0"), INPUTS, REQ, "rss")


class _Gradient:
    def __call__(self, X):
        return X.sum(axis=1)

    def gradient(self, x):
        return {}["missing"]


def _fails(X):
    raise ZeroDivisionError("division by zero")


def test_exceptions_of_the_model_are_wrapped_as_a_costs_are():
    """Before: the model's and model.gradient's exceptions passed through unwrapped, while a cost
    function's became an AllocationError; now all three are, naming what raised and keeping the cause."""
    with pytest.raises(AllocationError, match=r"^the model fails on 7 rows: ZeroDivisionError: division by zero$") as e:
        allocate(_fails, INPUTS, REQ, "rss")
    assert isinstance(e.value.__cause__, ZeroDivisionError)
    with pytest.raises(AllocationError, match=r"^model\.gradient fails at the nominal: KeyError: 'missing'$"):
        allocate(_Gradient(), INPUTS, REQ, "rss")
    with pytest.raises(AllocationError, match=r"the cost function fails on its bounds: ZeroDivisionError"):
        allocate(_stack, [Input("a", 1.0, 0.05, cost=lambda t: 1 / 0, bounds=(0.01, 0.1))], REQ, "rss")
    # in the verification (its own model calls) and in the Monte Carlo optimiser too
    calls = []

    def late(X):
        calls.append(len(X))
        if len(calls) > 1:
            raise ValueError("late\nfailure")
        return X.sum(axis=1)

    with pytest.raises(AllocationError, match=r"^the model fails on .* rows: ValueError: late failure$"):
        allocate(late, INPUTS, REQ, "rss", verify_samples=1000)


def test_the_packages_own_errors_from_a_model_pass_unchanged():
    def refuses(X):
        raise StudyFileError("s.toml", "x", "bad")

    with pytest.raises(StudyFileError, match=r"^s\.toml: x: bad$"):
        allocate(refuses, INPUTS, REQ, "rss")


# --------------------------------------------------------------------------- wording (defect 10)


def test_an_infinite_bound_says_it_must_be_finite(tmp_path):
    """Before: "must be ≥ 0; got inf"."""
    rc, err = _cli(["allocate", ALLOC, "-o", tmp_path / "o", "--set", "allocation.variables[0].bounds=[1.0, inf]"])
    assert rc == 1 and _one_line(err).endswith(
        "allocation.variables[0].bounds[1]: must be finite and ≥ 0; got inf"), err
    with pytest.raises(StudyFileError, match=r"allocation\.variables\[0\]\.start: must be finite and > 0; got inf"):
        load_study(ALLOC, overrides=["allocation.variables[0].start=inf"])


def _no_block(fn, timeout=60):
    """``fn()`` in a thread that must finish (a read of a FIFO would wait for a writer forever)."""
    box = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            box["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), "blocked"
    if "error" in box:
        raise box["error"]
    return box["value"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_or_a_device_as_study_rig_is_not_a_regular_file_and_never_read(tmp_path):
    """Before: "rig file not found" for a FIFO or /dev/zero; a FIFO given as the study itself blocked."""
    import shutil
    import tempfile

    short = Path(tempfile.mkdtemp(prefix="t", dir="/tmp"))  # a path short enough to be printed whole
    try:
        _fifo_and_device_checks(short, tmp_path)
    finally:
        shutil.rmtree(short)
    # a missing rig is still "not found", a directory still a directory
    with pytest.raises(StudyFileError, match=r"study\.rig: rig file not found"):
        load_study(STUDY_FILE, overrides=[f'study.rig="{tmp_path / "none.toml"}"'])
    with pytest.raises(StudyFileError, match=r"study\.rig: is a directory"):
        load_study(STUDY_FILE, overrides=[f'study.rig="{tmp_path}"'])


def _fifo_and_device_checks(short, tmp_path):
    fifo = short / "rig.fifo"
    os.mkfifo(fifo)
    for path, kind in ((fifo, "a FIFO"), ("/dev/zero", "a character device")):
        rc, err = _no_block(lambda p=path: _cli(["run", STUDY_FILE, "-o", tmp_path / "o", "--set",
                                                 f'study.rig="{p}"']))
        line = _one_line(err)
        head, got = line.split('; got "', 1)
        assert rc == 1 and head == (f'error: --set study.rig="{path}": study.rig: is {kind} ({path}), not a regular '
                                    'file; give the path of a rig file (TOML)'), err
        # the value as given, clipped with "…" when long (a deep temporary folder, as pytest-xdist's)
        assert got == f'{path}"', got
        rc, err = _no_block(lambda p=path: _cli(["run", p, "-o", tmp_path / "o"]))
        assert rc == 1 and _one_line(err) == f"error: {path}: is {kind}, not a regular file; give the path of a TOML file"
    assert not (tmp_path / "o").exists()


def test_a_block_too_large_for_the_cap_names_block_rotors_and_its_set(tmp_path):
    """Before: --set adaptive.block_rotors=5000000000 blamed adaptive.max_samples, a key not in the file,
    and not the --set that caused it."""
    rc, err = _cli(["run", STUDY_FILE, "-o", tmp_path / "o", "--samples", "auto", "--no-progress",
                    "--set", "adaptive.block_rotors=5000000000"])
    line = _one_line(err)
    assert rc == 1 and line.startswith("error: --set adaptive.block_rotors=5000000000: adaptive.block_rotors: "
                                       "must be ≤ 499,712 so that adaptive.max_samples = 1,000,000 holds two "
                                       "blocks"), line
    assert line.endswith("got 5000000000") and not (tmp_path / "o").exists()
    # from Python, the overrides item; without a block size given, the cap is still the key to blame
    study = load_study(STUDY_FILE, overrides=["adaptive.block_rotors=5000000000"])
    with pytest.raises(StudyFileError, match=r'^overrides item "adaptive\.block_rotors=5000000000": '
                                             r"adaptive\.block_rotors: must be ≤ 499,712"):
        plan_for(study.with_overrides(samples="auto"))
    with pytest.raises(StudyFileError, match=r"adaptive\.max_samples: must be ≥ 2 adaptive blocks"):
        plan_for(load_study(STUDY_FILE, overrides=["adaptive.max_samples=20000"]).with_overrides(samples="auto"))
