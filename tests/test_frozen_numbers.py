"""The numbers of the shipped studies, frozen before the redesign of issue 21 (one kernel, one set of
execution options, a command-line package): every one of them must stay as it is.

Frozen at commit 820acf5 with ``python -m tests.test_frozen_numbers`` (which writes
tests/data/frozen/); each test runs the same command again and compares:

- ``tolerance run studies/zhou2022.toml --samples 100000 --seed 20221206``: results.json ``modes``,
  and the SHA-256 of every column of samples.parquet (its float64 bytes);
- ``tolerance sensitivity studies/zhou2022-sensitivity.toml``, Sobol at N = 1024 and Morris;
- ``tolerance validate studies/zhou2022.toml`` with the bench data;
- ``tolerance allocate studies/zhou2022-allocation.toml``.

The project's own numbers are compared bit for bit; those a third-party library computes (SALib's
indices, scipy's p-values and quantiles, LAPACK's least squares) within the stated tolerance of
:mod:`tests.test_regression`. Times, paths and versions are left out (:data:`VOLATILE`).
"""

import gzip
import hashlib
import json
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

from tolerance.cli import main

from .test_regression import _subset

ROOT = Path(__file__).resolve().parents[1]
FROZEN = ROOT / "tests" / "data" / "frozen"
STUDIES = ROOT / "studies"
BENCH = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"

#: What differs from one run of the same command to the next: times, paths, versions, hosts.
VOLATILE = {"provenance", "timing_s", "source_resolved", "file", "source", "elapsed_s", "seconds", "time_s"}

COMMANDS = {
    "run": ["run", str(STUDIES / "zhou2022.toml"), "--samples", "100000", "--seed", "20221206"],
    "sobol": ["sensitivity", str(STUDIES / "zhou2022-sensitivity.toml"), "--method", "sobol", "--samples", "1024"],
    "morris": ["sensitivity", str(STUDIES / "zhou2022-sensitivity.toml"), "--method", "morris"],
    "validation": ["validate", str(STUDIES / "zhou2022.toml"), "--measurements", str(BENCH)],
    "allocation": ["allocate", str(STUDIES / "zhou2022-allocation.toml")],
}
#: Parts that a third-party library computes as a whole, compared within the tolerance of
#: :mod:`tests.test_regression` for its kind: the sensitivity measures of each mode (SALib's
#: estimators, and what is summed and ranked from them), and the whole allocation (the optimum that
#: scipy's SLSQP reaches, and all that follows from it). None: the whole file.
LIBRARY_PARTS = {"sobol": ("modes", "index"), "morris": ("modes", "index"), "allocation": (None, "index")}
RESULT_FILE = {"run": "results.json", "sobol": "sensitivity.json", "morris": "sensitivity.json",
               "validation": "validation.json", "allocation": "allocation.json"}


def _stable(obj):
    """``obj`` without its :data:`VOLATILE` keys, at any depth."""
    if isinstance(obj, dict):
        return {k: _stable(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_stable(v) for v in obj]
    return obj


def produce(name: str, where: Path) -> dict:
    """Run command ``name`` into ``where`` and return what is frozen of it."""
    out = where / name
    assert main([*COMMANDS[name], "-o", str(out), "--no-report", "--no-progress", "-q"]) == 0
    doc = json.loads((out / RESULT_FILE[name]).read_text(encoding="utf-8"))
    if name != "run":
        return _stable(doc)
    import pyarrow.parquet as pq

    table = pq.read_table(out / "samples.parquet")
    columns = {c: hashlib.sha256(table.column(c).to_numpy().tobytes()).hexdigest() for c in table.column_names}
    return {"modes": doc["modes"], "samples_sha256": columns}


def _frozen(name: str) -> dict:
    return json.loads(gzip.decompress((FROZEN / f"{name}.json.gz").read_bytes()).decode("utf-8"))


@pytest.mark.slow
@pytest.mark.parametrize("name", list(COMMANDS))
def test_the_shipped_studies_give_the_frozen_numbers(name, tmp_path, capsys):
    got = produce(name, tmp_path)
    capsys.readouterr()
    want = _frozen(name)
    if name == "run":
        assert got["samples_sha256"] == want["samples_sha256"]
    got = json.loads(json.dumps(got))
    part, kind = LIBRARY_PARTS.get(name, (False, None))
    if part:
        _subset(got.pop(part), want.pop(part), part, third=kind)
    _subset(got, want, third=kind if part is None else None)  # later issues may add more, never change


def test_the_frozen_files_are_there_and_hold_numbers():
    """The references exist (a missing file would skip nothing silently: the slow tests need them)."""
    for name in COMMANDS:
        doc = _frozen(name)
        assert doc, name
    run = _frozen("run")
    assert set(run["modes"]) == {"none", "I", "II-1", "II-2", "II-3"}
    assert set(run["samples_sha256"]) == {"rotor"} | {f"{m}.{i}_gap_mm" for m in run["modes"] for i in ("max", "std")}


if __name__ == "__main__":  # python -m tests.test_frozen_numbers [names…]: freeze anew
    FROZEN.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in sys.argv[1:] or COMMANDS:
            doc = produce(name, Path(tmp))
            raw = json.dumps(doc, sort_keys=True, indent=1, allow_nan=True).encode("utf-8")
            (FROZEN / f"{name}.json.gz").write_bytes(gzip.compress(raw, compresslevel=9, mtime=0))
            print(name, len(raw), "bytes")
        shutil.rmtree(tmp, ignore_errors=True)
