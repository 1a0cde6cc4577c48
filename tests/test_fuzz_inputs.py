"""Fuzzing of the input files: malformed study, rig and measurement files never crash.

Each example mutates a shipped file (``studies/zhou2022.toml``, ``data/rigs/zhou2022.toml``,
``data/measurements/zhou2022-bench-synthetic.csv``) and runs the command line in-process.
Either the file is still valid and the command succeeds with finite statistics, or it
exits 1 with exactly one ``error:`` line that names the file (and, for a schema error,
the key) and leaves no output folder behind. No traceback, ever.

The examples are derandomized (the same ones on every run) and few: about 50 per file
kind, a few seconds each kind. ``pytest --hypothesis-show-statistics`` shows the outcomes.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import tempfile
import tomllib
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tolerance.cli import main
from tolerance.study.schema import field_path

from .conftest import RIG_FILE, ROOT, STUDY_FILE
from .key_paths import key_paths

BENCH = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"
FUZZ = settings(max_examples=50, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

STUDY_TEXT = STUDY_FILE.read_text().replace('rig = "../data/rigs/zhou2022.toml"', 'rig = "rig.toml"')
RIG_TEXT = RIG_FILE.read_text()
STUDY_DATA = tomllib.loads(STUDY_TEXT)
RIG_DATA = tomllib.loads(RIG_TEXT)

#: Values that are never valid where a number, string, list or table is expected.
NEVER_VALID = [math.nan, math.inf, -math.inf, 1e300, -1e300, 10**18, -(10**18), 10**400]
#: Values that may or may not be valid, depending on the key.
MAYBE = [0, -1, 1, 0.0, -0.0, 1e-300, "", "x", "1.0", "nan", "a\x00b", "line\nbreak", True, False, [], [1.0, 2.0],
         {}, {"a": 1}]
FACTORS = [-1.0, 0.0, 0.5, 2.0, 1e3, 1e6, 1e-9]
UNKNOWN_KEYS = ["colour", "standof_mm", "x\x00y", "Samples"]
JUNK = ["=", "[", "]", '"', "'", "\x00", "[[", "]]\n", "\n[study]\n", "\n= 1\n", "{", ",", "\ufeff", "\r", "#"]


def _tables(obj, prefix=()):
    if isinstance(obj, dict):
        yield prefix
        for k, v in obj.items():
            yield from _tables(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _tables(v, (*prefix, i))


def _get(obj, path):
    for p in path:
        obj = obj[p]
    return obj


def _toml_mutation(data: dict, text: str):
    """A strategy of (description, key path or None, new file text, numeric-bad?)."""
    paths = list(key_paths(data))
    tables = list(_tables(data))

    def replace(path, value, bad):
        new = json.loads(json.dumps(data))  # a deep copy (TOML has no dates in these files)
        parent = _get(new, path[:-1])
        parent[path[-1]] = value
        return (f"replace {field_path(path)} = {value!r}", path, tomli_w.dumps(new), bad)

    def scaled(path, factor):
        old = _get(data, path)
        if isinstance(old, bool) or not isinstance(old, int | float):
            return replace(path, old, False)
        return replace(path, old * factor, False)

    def delete(path):
        new = json.loads(json.dumps(data))
        parent = _get(new, path[:-1])
        del parent[path[-1]]
        return (f"delete {field_path(path)}", path, tomli_w.dumps(new), False)

    def add(table, key):
        new = json.loads(json.dumps(data))
        _get(new, table)[key] = 1
        return (f"add {field_path((*table, key)) or key}", (*table, key), tomli_w.dumps(new), False)

    def syntax(pos, junk, cut):
        pos = pos % (len(text) + 1)
        return (f"text: insert {junk!r} at {pos}, cut {cut}", None, text[:pos] + junk + text[pos + cut:], False)

    paths_st = st.sampled_from(paths)
    return st.one_of(
        st.builds(replace, paths_st, st.sampled_from(NEVER_VALID), st.just(True)),
        st.builds(replace, paths_st, st.sampled_from(MAYBE), st.just(False)),
        st.builds(scaled, paths_st, st.sampled_from(FACTORS)),
        st.builds(delete, paths_st),
        st.builds(add, st.sampled_from(tables), st.sampled_from(UNKNOWN_KEYS)),
        st.builds(syntax, st.integers(0, len(text)), st.sampled_from(JUNK), st.integers(0, 3)),
    )


def _cli(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


def _error_line(err: str, files) -> tuple[str, str]:
    """The one error line: checks the common contract; returns the file it names and the text after it."""
    assert "Traceback" not in err, err
    lines = err.rstrip("\n").split("\n")
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("error: "), line
    named = [f for f in files if line.startswith(f"error: {f}: ")]
    assert named, f"names none of {files}: {line}"
    return named[0], line[len(f"error: {named[0]}: "):]


def _finite(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _check_run_results(out: Path):
    res = json.loads((out / "results.json").read_text())
    for mode, m in res["modes"].items():
        assert _finite(m["qualified_rate"]), (mode, m)
        for index in ("max_gap_mm", "std_gap_mm"):
            for key in ("n", "mean", "std", "min", "p50", "max", "upper"):
                assert _finite(m[index][key]), (mode, index, key, m[index][key])
            for key in ("decline_mean_pct", "decline_upper_pct"):  # null: no reference mode to decline from
                assert m[index][key] is None or _finite(m[index][key]), (mode, index, key)


FILE_LEVEL = ("invalid TOML", "is a rig file", "is a study file", "not UTF-8")


def _check_toml_case(mutated: str, kind: str, path, text: str, bad: bool, event=event):
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        study, rig = tmp / "study.toml", tmp / "rig.toml"
        study.write_text(text if kind == "study" else STUDY_TEXT, encoding="utf-8")
        rig.write_text(text if kind == "rig" else RIG_TEXT, encoding="utf-8")
        out = tmp / "out"
        rc, err = _cli(["run", str(study), "--samples", "64", "--no-report", "--no-progress", "-o", str(out)])
        if rc == 0:
            event(f"{kind}: still valid, exit 0")
            _check_run_results(out)
            return
        assert rc == 1, (mutated, rc, err)
        assert not out.exists(), mutated
        target = study if kind == "study" else rig
        named, rest = _error_line(err, [str(target), str(study)])
        if rest.startswith(FILE_LEVEL):
            event(f"{kind}: exit 1, file-level error ({rest.split(':')[0].split(' (')[0]})")
            assert path is None or rest.startswith(("is a rig file", "is a study file")), (mutated, err)
            return
        key = rest.split(": ", 1)[0]
        assert re.fullmatch(r"[A-Za-z_][^ ]*", key), f"no key path: {err}"  # every schema error names its key
        event(f"{kind}: exit 1, schema error" + (" (in the study)" if named != str(target) else ""))
        if bad and named == str(target):
            # a value that is never valid is reported at its own key (or its table, for a tag or a type)
            want = field_path(path)
            assert key == want or want.startswith(key + ".") or want.startswith(key + "[") \
                or key.startswith(want + ".") or key.startswith(want + "["), (mutated, err)


@FUZZ
@given(_toml_mutation(STUDY_DATA, STUDY_TEXT))
def test_fuzz_study_files(mutation):
    what, path, text, bad = mutation
    _check_toml_case(what, "study", path, text, bad)


@FUZZ
@given(_toml_mutation(RIG_DATA, RIG_TEXT))
def test_fuzz_rig_files(mutation):
    what, path, text, bad = mutation
    _check_toml_case(what, "rig", path, text, bad)


# --------------------------------------------------------------------------- measurements

BENCH_LINES = BENCH.read_text().splitlines(keepends=True)
HEADER_AT = next(i for i, line in enumerate(BENCH_LINES) if not line.startswith("#"))
HEADER = BENCH_LINES[HEADER_AT].rstrip("\n").split(",")
#: Only the first four dockings (48 rows) of two groups: small, and still a valid file.
KEEP = [line for line in BENCH_LINES[HEADER_AT + 1:] if line.split(",")[1] in ("none-01", "none-02", "I-01", "I-02")]
BASE_LINES = BENCH_LINES[: HEADER_AT + 1] + KEEP

CELLS = ["nan", "NaN", "inf", "-inf", "Infinity", "1e300", "-1e300", "1e400", "", " ", "abc", "\x00", "1\x002", "0",
         "-1", "1e-300", '"1,5"', '"a\nb"', "None", "0x10", "1_000", "١٢", "2.5", "13", "II-9", "none"]
NAMES = ["", "x", "standof_mm", "extra_ok", "fixed_x_um", "work_z_mm", "gr\x00oup", "GROUP", "fixed_x_mm ", "docking"]


def _measurement_mutation():
    n = len(BASE_LINES)
    first = HEADER_AT + 1

    def cell(row, col, value):
        lines = list(BASE_LINES)
        r = first + row % (n - first)
        fields = lines[r].rstrip("\n").split(",")
        fields[col % len(fields)] = value
        lines[r] = ",".join(fields) + "\n"
        return f"cell line {r + 1} column {HEADER[col % len(fields)]} = {value!r}", "".join(lines).encode()

    def header(col, name):
        lines = list(BASE_LINES)
        fields = list(HEADER)
        fields[col % len(fields)] = name
        lines[HEADER_AT] = ",".join(fields) + "\n"
        return f"header column {col % len(fields) + 1} = {name!r}", "".join(lines).encode()

    def column(col, action):
        lines = list(BASE_LINES)
        c = col % len(HEADER)
        for i in range(HEADER_AT, n):
            fields = lines[i].rstrip("\n").split(",")
            if action == "drop":
                del fields[c]
            else:
                fields.insert(c, "extra_x" if i == HEADER_AT else "1")
            lines[i] = ",".join(fields) + "\n"
        return f"{action} column {HEADER[c]}", "".join(lines).encode()

    def rows(row, action):
        lines = list(BASE_LINES)
        r = first + row % (n - first)
        if action == "delete":
            del lines[r]
        elif action == "duplicate":
            lines.insert(r, lines[r])
        elif action == "swap":
            lines[r], lines[first] = lines[first], lines[r]
        elif action == "blank":
            lines.insert(r, "\n")
        elif action == "comment":
            lines.insert(r, "# a late comment\n")
        elif action == "short":
            lines[r] = lines[r].rsplit(",", 1)[0] + "\n"
        elif action == "long":
            lines[r] = lines[r].rstrip("\n") + ",1\n"
        elif action == "only header":
            lines = lines[:first]
        return f"row {r + 1}: {action}", "".join(lines).encode()

    def raw(pos, action):
        data = "".join(BASE_LINES).encode()
        pos = pos % (len(data) + 1)
        if action == "nul":
            return f"NUL byte at {pos}", data[:pos] + b"\x00" + data[pos:]
        if action == "truncate":
            return f"truncated at {pos}", data[:pos]
        if action == "utf-16":
            return "UTF-16", "".join(BASE_LINES).encode("utf-16")
        if action == "latin-1":
            return "Latin-1 é", "".join(BASE_LINES).replace("SYNTHETIC", "SYNTHÉTIC").encode("latin-1")
        if action == "bom":
            return "UTF-8 BOM", b"\xef\xbb\xbf" + data
        if action == "crlf":
            return "CRLF", data.replace(b"\n", b"\r\n")
        return "empty file", b""

    row_st, col_st = st.sampled_from(range(n - first)), st.sampled_from(range(len(HEADER)))
    return st.one_of(
        st.builds(cell, row_st, col_st, st.sampled_from(CELLS)),
        st.builds(header, col_st, st.sampled_from(NAMES)),
        st.builds(column, col_st, st.sampled_from(["drop", "insert"])),
        st.builds(rows, row_st, st.sampled_from(["delete", "duplicate", "swap", "blank", "comment", "short", "long",
                                                 "only header"])),
        st.builds(raw, st.sampled_from(range(0, len("".join(BASE_LINES)), 97)), st.sampled_from(["nul", "truncate", "utf-16", "latin-1", "bom", "crlf",
                                                                "empty"])),
    )


def _category(message: str) -> str:
    """A short class of a measurement-file error, for the statistics."""
    rest = re.sub(r"^(lines?|rows?) [0-9, –and more]+: ", "", message)
    if rest.startswith("column ") and ("must be" in rest or "value" in rest):
        return "value (" + ("range" if "must be ≥" in rest else "non-numeric" if "non-numeric" in rest else
                            "missing" if "missing" in rest else "other") + ")"
    if "is not a mode" in rest or rest.startswith(("column group", "column docking", "column point")):
        return "group, docking or point"
    if "fields, but the header" in rest:
        return "row length"
    if "docking" in rest or "duplicate point" in rest:
        return "points of a docking"
    if any(w in rest for w in ("column", "header")):
        return "header"
    return rest.split(" (")[0][:30]


@settings(FUZZ, max_examples=60)
@given(_measurement_mutation())
def test_fuzz_measurement_files(mutation):
    what, data = mutation
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        csv = tmp / "m.csv"
        csv.write_bytes(data)
        out = tmp / "out"
        rc, err = _cli(["validate", str(STUDY_FILE), "--measurements", str(csv), "--samples", "64", "--no-report",
                        "--no-progress", "-o", str(out)])
        if rc == 0:
            event("measurements: still valid, exit 0")
            res = json.loads((out / "validation.json").read_text())
            for g, group in res["groups"].items():
                for index in ("max_gap_mm", "std_gap_mm"):
                    for key in ("mean", "std", "min", "max"):
                        assert _finite(group[index]["measured"][key]), (what, g, index, key)
            return
        assert rc == 1, (what, rc, err)
        assert not out.exists(), what
        _, rest = _error_line(err, [str(csv)])
        event(f"measurements: exit 1, {_category(rest)}")
        assert rest.isprintable(), rest  # NUL bytes and other control characters are escaped


@pytest.mark.parametrize("kind", ["study", "rig"])
def test_fuzz_baseline_is_valid(kind):
    """The unmutated copies run (so that every failure above comes from its mutation)."""
    _check_toml_case("none", kind, None, STUDY_TEXT if kind == "study" else RIG_TEXT, False, event=lambda _: None)
