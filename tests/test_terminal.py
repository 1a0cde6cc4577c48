"""Control characters from files and command lines reach the terminal escaped, never raw.

A title, a study or mode name, a cost note or an -o path that holds ESC ] 0 ; … BEL (set the
window title), CSI 2 J (clear the screen), a C1 control or a bidi override is printed as its
Python escape (``\\x1b``, ``\\x9b``, ``\\u202e``), in the summaries, the "results written to"
lines and the error lines alike.
"""

from __future__ import annotations

import json
import re

import pytest

from tolerance.cli import main
from tolerance.summaries import Summary, Table
from tolerance.summaries.allocation import allocation_summary
from tolerance.terminal import escape_controls

from .conftest import STUDY_FILE

TITLE = "\x1b]0;pwned\x07\x1b[2J"  # sets the window title, then clears the screen
#: Every raw control a terminal acts on (C0 but newline and tab, DEL, C1, bidi formatting).
RAW = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069\u2028\u2029]")
RUN = ["--samples", "300", "--seed", "7", "--no-progress", "--no-report"]


def test_escape_controls_escapes_c0_c1_del_and_bidi_but_keeps_layout():
    text = "a\x1b[31mb\x07c\x9b2Jd\x7fe\x00f\rg\u202eh\u2028i\n\tj"
    assert escape_controls(text) == "a\\x1b[31mb\\x07c\\x9b2Jd\\x7fe\\x00f\\rg\\u202eh\\u2028i\n\tj"
    assert escape_controls("a\nb\tc", keep="") == "a\\nb\\tc"
    plain = "max(Δ) ≤ 0.08 mm — µm, ″, 日本, é, \u00a0"
    assert escape_controls(plain) == plain and escape_controls(7) == "7"
    assert not RAW.search(escape_controls("".join(map(chr, range(0x2100))), keep=""))


def test_summaries_escape_their_strings_and_keep_tables_aligned():
    table = Table(("name", "value"), [("x\x1b[2J\ny", "1"), ("plain", "22")], title="t\x9b")
    s = str(Summary("title \x1b]0;t\x07", ["para\x1b[H\nnext", table]))
    assert not RAW.search(s)
    assert "title \\x1b]0;t\\x07" in s and "para\\x1b[H\nnext" in s and "t\\x9b" in s
    rows = s.splitlines()[-2:]
    assert rows[0] == "x\\x1b[2J\\ny      1" and rows[1] == "plain           22"  # one line per row, aligned


def test_cost_note_is_escaped():
    a = {"modes": ["II-2"], "variables": [], "verification": {"samples": 10, "seed": 1, "qualified_rate": 0.99,
                                                                 "qualified_rate_ci": [0.9, 1.0], "passed": True},
         "baseline": None, "threshold_mm": 0.08, "target": 0.97, "confidence": 0.95, "method": "SLSQP",
         "optimiser": "surrogate", "seed": 1, "cost": 1.0, "start_cost": 2.0, "tradeoff": [],
         "cost_note": f"costs of {TITLE} shop", "study": {"title": f"T{TITLE}"}}
    text = str(allocation_summary(a))
    assert not RAW.search(text) and "note: costs of \\x1b]0;pwned\\x07\\x1b[2J shop" in text


def test_title_and_output_path_are_escaped_in_the_run_summary(tmp_path, capsys):
    out = tmp_path / "out\x1b[31m\u202e"
    title = json.dumps(TITLE)  # a TOML basic string: \u001b …
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--set", f"study.title={title}", *RUN]) == 0
    std = capsys.readouterr()
    assert not RAW.search(std.out) and not RAW.search(std.err)
    assert "\\x1b]0;pwned\\x07\\x1b[2J" in std.out
    assert f"results written to {tmp_path}/out\\x1b[31m\\u202e/" in std.out
    assert (out / "results.json").is_file()  # the folder itself has the name asked for
    assert main(["run", str(STUDY_FILE), "-o", str(tmp_path / "q\x07"), *RUN, "-q"]) == 0
    assert capsys.readouterr().out == f"{tmp_path}/q\\x07\n"


@pytest.fixture
def two_runs(tmp_path):
    a, b = tmp_path / "a\x1b]0;A\x07", tmp_path / "b\x9b2J"
    assert main(["run", str(STUDY_FILE), "-o", str(a), *RUN, "-q"]) == 0
    assert main(["run", str(STUDY_FILE), "-o", str(b), *RUN, "-q", "--set", "compensation.kappa=0.9"]) == 0
    return a, b


def test_diff_prints_folder_names_and_its_output_escaped(two_runs, tmp_path, capsys):
    a, b = two_runs
    capsys.readouterr()
    assert main(["diff", str(a), str(b), "-o", str(tmp_path / "d\x1b[2J")]) == 0
    std = capsys.readouterr()
    assert not RAW.search(std.out) and not RAW.search(std.err)
    assert f"A = {tmp_path}/a\\x1b]0;A\\x07 (300 rotors" in std.out and f"B = {tmp_path}/b\\x9b2J" in std.out
    assert f"results written to {tmp_path}/d\\x1b[2J/" in std.out


def test_error_lines_are_escaped(two_runs, tmp_path, capsys):
    a, b = two_runs
    (tmp_path / "file").write_text("x")
    capsys.readouterr()
    assert main(["diff", str(a), str(b), "-o", str(tmp_path / "file" / "\x1b[2Jsub")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and not RAW.search(err) and "\\x1b[2Jsub" in err
    doc = json.loads((a / "results.json").read_text())
    doc["study"]["name"] = "evil\x1b]0;pwned\x07"  # a tampered name is refused, in escapes
    (a / "results.json").write_text(json.dumps(doc))
    assert main(["diff", str(a), str(b), "-o", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and not RAW.search(err) and "evil\\x1b]0;pwned\\x07" in err
