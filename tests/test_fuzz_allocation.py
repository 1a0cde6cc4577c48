"""Fuzzing of the allocation inputs: the ``[allocation]`` table and the Python allocation API.

Tables. Each example mutates the ``[allocation]`` table of a small copy of
``studies/zhou2022-allocation.toml`` (256 CRN and 2,000 verification dockings, three optimiser
iterations, no trade-off) and runs ``tolerance allocate`` in-process. Either the table is still
valid and the command writes a verified allocation with a finite cost, or it exits 1 with exactly
one ``error:`` line that names the file and the key, and leaves no output folder behind. No
traceback, ever. The mutations include what issue 20 found accepted: modes beyond K = 100,
repeated or too many targets, sizes beyond their limits, a coefficient without its cost model,
long text.

API. Each example calls :func:`tolerance.allocation.allocate` (or builds its inputs) with a mix
of valid and invalid numbers (strings, bools, complex, NaN, ±inf, huge), sizes and models (one
that returns complex numbers, strings, NaN, the wrong shape, or raises). Either it returns a
result with a finite cost, or it raises a :class:`~tolerance.errors.ToleranceError` whose message
is one line; nothing else (a TypeError, NumPy's MemoryError, a ComplexWarning's silent cast).

The examples are derandomized and few (25 tables and 100 calls; 250 tables in the slow leg);
``pytest --hypothesis-show-statistics`` shows the outcomes.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import tempfile
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tolerance.allocation import (
    AllocationResult,
    AllocationSettings,
    Cost,
    Input,
    Requirement,
    allocate,
)
from tolerance.cli import main
from tolerance.errors import AllocationError, ToleranceError
from tolerance.study.schema import field_path

from .conftest import ROOT

FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

RIG = ROOT / "data" / "rigs" / "zhou2022.toml"
BASE = tomllib.loads((ROOT / "studies" / "zhou2022-allocation.toml").read_text(encoding="utf-8")
                   .replace('rig = "../data/rigs/zhou2022.toml"', f'rig = "{RIG}"'))
BASE["allocation"].update(samples=256, verify_samples=2000, maxiter=3, target=0.9, tradeoff_targets=[0.9],
                          tradeoff_modes=[])
TABLE = BASE["allocation"]
KEYS = [k for k in TABLE if k != "variables"]
VARIABLE_KEYS = ["select", "unit", "cost", "A", "B", "k", "start", "bounds", "fixed"]

#: Values that are never valid where a number, string, list or table is expected.
NEVER_VALID = [math.nan, math.inf, -math.inf, 1e300, -1e300, 10**18, 10**400]
#: Values that may or may not be valid, depending on the key.
MAYBE = [0, -1, 1, 0.5, 2.0, 100, 999, 1000, 10**7 + 1, 10**8 + 1, "", "x", "0.9", "a\x00b", True, [],
         {}, [1.0, 2.0], [0.9, 0.9], [0.9] * 21, [0.5 + i / 100 for i in range(20)], ["II-2"], ["II-2", "II-2"],
         ["II-100"], ["II-101"], ["II-0"], ["II-1000000000"], ["none", "I"], "x" * 1001, "static", "drives",
         "identification.angle", "um", "arcsec", "reciprocal_power", "exponential", [0.0, 5.0], [5.0, 1.0]]
UNKNOWN_KEYS = ["colour", "cost_model", "x\x00y", "Samples"]


#: Table values that issue 20 found accepted and that must now be refused (at their key).
REFUSED = {"modes": [["II-101"], ["II-1000000000"], ["II-2", "II-2"]],
           "tradeoff_modes": [["II-101"], ["II-1000000000"], ["II-2", "II-2"]],
           "tradeoff_targets": [[0.9, 0.9], [0.9] * 21], "samples": [10**7 + 1], "verify_samples": [10**8 + 1],
           "cost_note": ["x" * 1001]}


def _mutation():
    """A strategy of (description, key path, new document, must it be refused?)."""

    def copy():
        return json.loads(json.dumps(BASE))  # a deep copy (no dates in this file)

    def table_key(key, value):
        new = copy()
        new["allocation"][key] = value
        return f"allocation.{key} = {value!r}"[:120], ("allocation", key), new, value in REFUSED.get(key, [])

    def variable_key(i, key, value):
        new = copy()
        var = new["allocation"]["variables"][i % len(TABLE["variables"])]
        var[key] = value
        return (f"variables[{i}].{key} = {value!r}"[:120],
                ("allocation", "variables", i % len(TABLE["variables"]), key), new, False)

    def delete_key(i, key):
        new = copy()
        var = new["allocation"]["variables"][i % len(TABLE["variables"])]
        refuse = key == "cost" and "B" in var  # a coefficient left without its cost model (defect 7)
        var.pop(key, None)
        return (f"delete variables[{i}].{key}", ("allocation", "variables", i % len(TABLE["variables"]), key), new,
                refuse)

    def entries(action, i):
        new = copy()
        vs = new["allocation"]["variables"]
        i %= len(vs)
        if action == "duplicate":
            vs.insert(i, dict(vs[i]))
        elif action == "delete":
            del vs[i]
        elif action == "empty":
            vs.clear()
        else:
            new["allocation"]["variables"] = "static"
        return f"variables: {action} [{i}]", ("allocation", "variables"), new, action in ("empty", "not a list")

    def unknown(where, key):
        new = copy()
        (new["allocation"] if where == "table" else new["allocation"]["variables"][0])[key] = 1
        return f"add {where} key {key!r}", None, new, True

    values = st.sampled_from(NEVER_VALID + MAYBE)
    index = st.integers(0, len(TABLE["variables"]) - 1)
    return st.one_of(
        st.builds(table_key, st.sampled_from(KEYS), values),
        st.builds(variable_key, index, st.sampled_from(VARIABLE_KEYS), values),
        st.builds(delete_key, index, st.sampled_from(VARIABLE_KEYS)),
        st.builds(entries, st.sampled_from(["duplicate", "delete", "empty", "not a list"]), index),
        st.builds(unknown, st.sampled_from(["table", "entry"]), st.sampled_from(UNKNOWN_KEYS)),
    )


def _cli(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([str(a) for a in argv])
    return rc, err.getvalue()


def _check_table(what: str, path, doc: dict, refuse: bool = False, event=event) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        study = tmp / "alloc.toml"
        study.write_text(tomli_w.dumps(doc), encoding="utf-8")
        out = tmp / "out"
        rc, err = _cli(["allocate", study, "-o", out, "--no-report", "--no-progress", "-q", "--workers", "1"])
        if rc == 0:
            assert not refuse, f"accepted: {what}"
            event("table: still valid, exit 0")
            a = json.loads((out / "allocation.json").read_text(encoding="utf-8"))
            assert math.isfinite(a["cost"]) and a["verification"]["samples"] == doc["allocation"]["verify_samples"]
            return
        assert rc == 1, (what, rc, err)
        assert not out.exists(), what
        assert "Traceback" not in err, err
        lines = err.rstrip("\n").split("\n")
        assert len(lines) == 1, (what, err)
        line = lines[0]
        assert line.startswith(f"error: {study}: "), (what, line)
        assert line.isprintable(), line  # NUL bytes and other control characters are escaped
        rest = line[len(f"error: {study}: "):]
        key = rest.split(": ", 1)[0]
        assert re.fullmatch(r"[A-Za-z_][^ ]*", key), f"no key path: {what}: {line}"
        event("table: exit 1, " + re.sub(r"\[\d+\]", "[i]", key))
        if path is not None:
            # a value is reported at its own key (or a key inside it, or the table holding it), at its
            # entry (a rule across the entry's keys), at the variables (an input two entries set, or a
            # start it needs), at the target it makes unreachable, or at the CRN dockings too few for the
            # target the optimiser then needs (its surrogate corrected onto the docking engine)
            want = field_path(path)
            related = {want, field_path(path[:3]), "allocation.variables", "allocation.target", "allocation.samples"}
            entry = field_path(path[:3])  # a rule across the entry's keys may name the other key it ties
            assert (key in related or want.startswith((key + ".", key + "["))
                    or key.startswith((want + ".", want + "[", entry + "."))), (what, line)


@settings(FUZZ, max_examples=25)
@given(_mutation())
def test_fuzz_allocation_tables(mutation):
    _check_table(*mutation)


@pytest.mark.slow
@settings(FUZZ, max_examples=250)
@given(_mutation())
def test_fuzz_allocation_tables_at_length(mutation):
    """More of the same (about a minute): .ci/run's slow leg."""
    _check_table(*mutation)


def test_fuzz_allocation_baseline_is_valid():
    """The unmutated copy allocates (so that every failure above comes from its mutation)."""
    _check_table("none", None, BASE, event=lambda _: None)


@pytest.mark.parametrize("key", sorted(REFUSED))
def test_the_values_issue_20_found_accepted_are_refused(key):
    """Each table value of the defects, one by one (the fuzzer may not draw them all)."""
    for value in REFUSED[key]:
        doc = json.loads(json.dumps(BASE))
        doc["allocation"][key] = value
        _check_table(f"allocation.{key} = {value!r}"[:80], ("allocation", key), doc, True, event=lambda _: None)


# --------------------------------------------------------------------------- the Python API


def _linear(X):
    return X @ np.array([1.0, 2.0, -1.0])


def _complex(X):
    return _linear(X) + 1e-9j


def _strings(X):
    return np.array([str(v) for v in _linear(X)])


def _nan(X):
    y = _linear(X)
    y[0] = np.nan
    return y


def _shape(X):
    return _linear(X)[:-1]


def _raises(X):
    raise RuntimeError("the model's own bug")


def _list(X):
    return [float(v) for v in _linear(X)]


def _two_columns(X):
    return np.column_stack([_linear(X), X[:, 0]])


MODELS = [_complex, _strings, _nan, _shape, _raises, _list, _two_columns]
#: Each argument: its valid value first, then values that may or may not be valid.
CHOICES = {
    "nominal": [0.0, 1.0, -2.5, "1", math.nan, math.inf, 1e300, True],
    "tolerance": [0.05, 0.1, 1, 0, -0.05, "0.05", True, 0.05 + 0j, np.float64(0.05), math.nan, math.inf, 1e300,
                  None],
    "cost": [Cost.reciprocal(1.0), Cost.reciprocal_power(2.0, 2.0), Cost.exponential(10.0, 5.0), None,
             lambda t: 1 / t, lambda t: t, lambda t: 1 / 0, "1/t"],
    "bounds": [(0.001, 1.0), (0.0, math.inf), (0.0, 0.01), ("0", 1.0), (1.0, 0.5), (0.0, math.nan)],
    "requirement": [dict(lower=-1.0, upper=1.0, rate=0.9), dict(upper=0.5, rate=0.99), dict(std_max=0.1),
                    dict(lower=-1.0, upper=1.0), dict(upper=1.0, rate="0.9"), dict(std_max="0.1"),
                    dict(upper=1.0, rate=0.9 + 0j), dict(lower=1.0, upper=-1.0, rate=0.9), dict(upper=1.0, rate=1.5)],
    "method": ["rss", "worst_case", "monte_carlo"],
    "samples": [500, 100, 99, 0, -1, 10**7 + 1, 10**12, "500", 500.0, True],
    "verify_samples": [2000, 1000, 999, 10**8 + 1, 10**13, "1000", 1000.0],
    "margin": ["auto", 0.0, 0.01, "0.01", -1.0, math.nan],
    "model": [_linear, *MODELS],
}


@st.composite
def _api_call(draw):
    """(description, a function that makes the call): every argument valid but up to three, each of
    which takes one of its other values."""
    broken = draw(st.lists(st.sampled_from(sorted(CHOICES)), max_size=3, unique=True))
    value = {k: (draw(st.sampled_from(v[1:])) if k in broken else v[0]) for k, v in CHOICES.items()}
    first = {"name": "x0", **{k: value[k] for k in ("nominal", "tolerance", "cost", "bounds")}}
    inputs = [first, *({"name": f"x{i}", "nominal": 0.0, "tolerance": 0.05, "cost": Cost.reciprocal(1.0),
                        "bounds": (0.001, 1.0)} for i in (1, 2))]
    kw = {k: value[k] for k in ("samples", "verify_samples", "margin")}
    model, method, req = value["model"], value["method"], value["requirement"]

    def call():
        sizes = {k: v for k, v in kw.items() if k != "margin"}
        return allocate(model, [Input(**spec) for spec in inputs], Requirement(**req), method, seed=1, **sizes,
                        settings=AllocationSettings(margin=kw["margin"]))

    what = f"{model.__name__} {method} {req} {first} {kw}"
    return what[:300], call


@settings(FUZZ, max_examples=100)
@given(_api_call())
def test_fuzz_the_python_allocation_api(case):
    what, call = case
    with warnings.catch_warnings():
        warnings.simplefilter("error", np.exceptions.ComplexWarning)  # a complex number never silently cut
        try:
            res = call()
        except ToleranceError as exc:
            message = str(exc)
            assert message and "\n" not in message, (what, message)
            event(f"api: {type(exc).__name__}: {_category(message)}")
            return
        except Exception as exc:  # noqa: BLE001 - the contract: nothing but the tool's own errors
            pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
    assert isinstance(res, AllocationResult) and math.isfinite(res.cost), what
    event("api: allocated")


def _category(message: str) -> str:
    """A short class of an allocation error, for the statistics."""
    m = re.match(r"^(?:input '\w+': |requirement: |cost: )?(\w+)(?:\[\d\])?=", message)
    if m:
        return f"argument {m.group(1)}"
    for words in ("the model", "model.gradient", "the cost", "cannot confirm", "bounds", "requirement", "needs"):
        if words in message:
            return words
    return message.split(":")[0][:30]


@pytest.mark.parametrize("value, words", [
    ("0.05", "not a string"), (True, "not True or False"), (0.05 + 0j, "not a complex one"), (math.nan, "not NaN"),
])
def test_an_input_tolerance_that_is_not_a_number_is_named(value, words):
    """One example of each class the fuzzer meets, so that a change of wording shows here first."""
    with pytest.raises(AllocationError, match=rf"^input 'x': tolerance=.*: must be .*{words}$"):
        Input("x", 0.0, value)
