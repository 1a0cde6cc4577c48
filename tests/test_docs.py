"""Documentation that cannot drift: every console sample of README.md and docs/ is the tool's output
at the same command, seed and size (tests/doc_samples.py says how samples are marked and run), and
every timing the README states is the latest figure of its benchmark, with the machine named."""

import json
import re

import pytest

from . import doc_samples
from .doc_samples import FILES, ROOT

#: Samples whose commands take long: the shipped allocation (about a minute), a cluster's 5 s timeout.
#: They run in .ci/run's slow leg (python -m pytest -m slow).
SLOW = {"allocation.md", "cluster.md"}


def _ids(paths):
    return [p.relative_to(ROOT).as_posix() for p in paths]


def test_every_fenced_block_says_what_it_is():
    """A block without an info string could be tool output that no test runs: each must be marked
    (console and output are run; text, sh, toml, json, python … are not)."""
    bare = [b.where for p in FILES for b in doc_samples.blocks(p) if not b.info]
    assert not bare, f"fenced blocks without an info string (console, output, text, sh …): {bare}"


def test_samples_are_found_and_parsed():
    """The harness sees the README's run and its table (a parser that found nothing would pass the
    sample tests vacuously)."""
    readme = [c for b in doc_samples.blocks(ROOT / "README.md") if b.info == "console" for c in doc_samples.commands(b)]
    assert readme and readme[0].text.startswith("tolerance run studies/zhou2022.toml")
    assert any("qualified % (CI)" in line for line in readme[0].expected)
    assert sum(b.info == "console" for p in FILES for b in doc_samples.blocks(p)) >= 10


def test_ellipsis_and_wall_time_are_the_only_freedoms():
    assert doc_samples.matches(["a", "...", "d"], ["a", "b", "c", "d"])
    assert doc_samples.matches(["a", "...", "d"], ["a", "d"])
    assert not doc_samples.matches(["a", "...", "d"], ["a", "b"])
    assert not doc_samples.matches(["a", "b"], ["a", "c"])
    assert doc_samples.matches(["done (wall time 2.04 s, seed 1)"], ["done (wall time 0.50 s, seed 1)"])
    assert not doc_samples.matches(["done (wall time 2.04 s, seed 1)"], ["done (wall time 0.50 s, seed 2)"])


def _with_samples(paths):
    return [p for p in paths if any(b.info in ("console", "output") for b in doc_samples.blocks(p))]


@pytest.mark.parametrize("path", [pytest.param(p, marks=[pytest.mark.slow] if p.name in SLOW else [])
                                  for p in _with_samples(FILES)], ids=_ids(_with_samples(FILES)))
def test_console_samples_are_the_tools_output(path):
    problems = doc_samples.check_file(path)
    assert not problems, "\n\n".join(problems) + "\n\n(python -m tests.doc_samples --update rewrites them)"


# --------------------------------------------------------------------------- stated timings

#: "0.18 s (benchmarks/measured-startup-2026-12-15e.json: variants.…)" — a timing and where it is from.
_TIMING = re.compile(r"(\d+(?:\.\d+)?) s \[`?(benchmarks/(measured-[\w-]+?)(-\d{4}-\d{2}-\d{2}\w*)?\.json)`?"
                     r" ([\w.\[\]-]+)\]")


def _value(doc, path):
    for part in re.findall(r"[^.\[\]]+", path):
        doc = doc[int(part)] if isinstance(doc, list) else doc[part]
    return doc


def test_stated_timings_are_the_latest_benchmark_figures():
    """Each timing of the README (and of docs/) is written `N s [benchmarks/FILE.json KEY]`: the figure
    at KEY of FILE, rounded as written, FILE the latest of its kind in benchmarks/, and the README
    names the machine."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert _TIMING.findall(text), "the README states no timing with its benchmark"
    found = [t for p in FILES for t in _TIMING.findall(p.read_text(encoding="utf-8"))]
    for shown, file, kind, _date, key in found:
        data = json.loads((ROOT / file).read_text(encoding="utf-8"))
        value = float(_value(data, key))
        digits = len(shown.split(".")[1]) if "." in shown else 0
        assert f"{value:.{digits}f}" == shown, f"{file} {key} is {value}, the README says {shown} s"
        same_kind = sorted((ROOT / "benchmarks").glob(f"{kind}-20*.json"))
        assert same_kind and same_kind[-1].name == file.split("/")[-1], (
            f"{file} is not the latest {kind} benchmark ({same_kind[-1].name if same_kind else 'none'})")
    assert re.search(r"2-core", text), "the README names the machine of its timings"
