"""Fuzzing of the run folders a diff reads: a tampered folder is refused in its own name.

Each example copies one of two run folders of one seed (A, and B with another gain), mutates
one field of its ``results.json`` or ``provenance.json`` (NaN, ±inf, huge, negative, strings,
nested structures, a deleted or renamed key, an integer of 5,000 digits) and runs
``tolerance diff A B`` in-process. Either the field is not one the diff uses and the diff is
the same as the untampered one, or the command exits 1 with exactly one ``error:`` line that
names the tampered folder (never the other one, never an unexpected error) and writes no output
folder. No traceback, ever.

The examples are derandomized (the same ones on every run).
``pytest --hypothesis-show-statistics`` shows the outcomes.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tolerance.cli import main

from .conftest import STUDY_FILE
from .key_paths import key_paths

FUZZ = settings(max_examples=80, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
RUN = ["--samples", "400", "--seed", "7", "--no-progress", "--no-report", "-q"]
#: Stands for an integer of 5,000 digits, which json.dumps cannot write (Python's 4300-digit limit).
HUGE = "HUGE-INTEGER"


def _nested(depth: int):
    v: object = 1
    for i in range(depth):
        v = [v] if i % 2 else {"k": v}
    return v


#: What a field becomes: values never valid for a number, string, list or table, and some that may be.
VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 10**30, -5, 0, 1, 0.5, -0.0, 2000, 400, 7, 8, 0.08, 0.95,
          HUGE, "", "0.08", "400", "x\x1b]0;pwned\x07", "\x9b2J", "y" * 5000, None, True, False, [], {}, [1, 2],
          {"a": 1}, _nested(3), _nested(60), ["none", "I"]]


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz_diff")
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "a"), *RUN]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(tmp / "b"), "--set", "compensation.kappa=0.9", *RUN]) == 0
    assert main(["diff", str(tmp / "a"), str(tmp / "b"), "-o", str(tmp / "d"), "-q"]) == 0
    docs = {(side, name): json.loads((tmp / side / name).read_text())
            for side in ("a", "b") for name in ("results.json", "provenance.json")}
    return tmp, docs, _essence(json.loads((tmp / "d" / "diff.json").read_text()))


def _essence(d: dict) -> dict:
    """What a diff computes (not where its folders are or when it ran)."""
    keep = ("paired", "rotors", "seed", "confidence", "modes", "modes_only_in_a", "modes_only_in_b", "changes", "notes")
    return {k: d[k] for k in keep}


@st.composite
def _mutation(draw, docs):
    side = draw(st.sampled_from(["a", "b"]))
    name = draw(st.sampled_from(["results.json"] * 3 + ["provenance.json"]))
    paths = sorted(key_paths(docs[side, name], items=3), key=repr)
    # the fields a diff reads come up often; any other field now and then
    used = [p for p in paths if p[0] in ("samples", "seed", "threshold_mm", "confidence", "study", "modes",
                                         "schema_version", "rng", "set", "engine") and len(p) <= 3]
    path = draw(st.sampled_from(used) if draw(st.integers(0, 3)) else st.sampled_from(paths))
    how = draw(st.sampled_from(["value"] * 6 + ["delete", "rename", "factor"]))
    value = draw(st.sampled_from(VALUES)) if how == "value" else draw(
        st.sampled_from([-1.0, 0.0, 0.999999, 1.000001, 2.0, 1e6])) if how == "factor" else None
    return side, name, path, how, value


def _apply(doc: dict, path: tuple, how: str, value):
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    last = path[-1]
    if how == "delete":
        del parent[last]
    elif how == "rename" and isinstance(parent, dict):
        parent[f"{last}_um"] = parent.pop(last)
    elif how == "factor":
        old = parent[last]
        if not isinstance(old, int | float) or isinstance(old, bool):
            return False
        parent[last] = type(old)(old * value) if isinstance(old, float) else round(old * value)
    elif how == "value":
        parent[last] = value
    else:
        return False
    return True


def _cli(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


@FUZZ
@given(data=st.data())
def test_fuzz_diff_inputs(pair, data):
    tmp, docs, baseline = pair
    side, name, path, how, value = data.draw(_mutation(docs))
    doc = json.loads(json.dumps(docs[side, name]))
    if not _apply(doc, path, how, value):
        event("mutation does not apply")
        return
    text = json.dumps(doc).replace(f'"{HUGE}"', "9" * 5000)
    with tempfile.TemporaryDirectory() as work:
        work = Path(work)
        bad = work / "tampered"
        shutil.copytree(tmp / side, bad)
        (bad / name).write_text(text)
        other = tmp / ("b" if side == "a" else "a")
        a, b = (bad, other) if side == "a" else (other, bad)
        out = work / "out"
        rc, err = _cli(["diff", str(a), str(b), "-o", str(out), "-q"])
        what = f"{side} {name} {'.'.join(map(str, path))} {how} {value!r:.60}"
        assert "Traceback" not in err, (what, err)
        if rc == 0:
            event(f"{name}: not used by the diff, exit 0")
            assert _essence(json.loads((out / "diff.json").read_text())) == baseline, what
            return
        assert rc == 1, (what, rc, err)
        event(f"{name}: exit 1")
        lines = err.rstrip("\n").split("\n")
        assert len(lines) == 1 and lines[0].startswith(f"error: {bad}"), (what, err)
        assert str(other) not in err and "unexpected" not in err, (what, err)  # never the other folder
        assert "\x1b" not in err and "\x9b" not in err, (what, err)
        assert not out.exists(), what


def test_fuzz_baseline_is_a_diff(pair):
    """The unmutated folders diff cleanly (so that each refusal above is the mutation's)."""
    tmp, _, baseline = pair
    assert baseline["paired"] and baseline["rotors"] == 400
    assert [c["key"] for c in baseline["changes"]] == ["compensation.kappa"]
