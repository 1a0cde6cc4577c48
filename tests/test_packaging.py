"""The floors pyproject.toml declares are the releases .ci/run tests: .ci/constraints-lowest.txt pins
each dependency at its floor, and .ci/run's second environment installs from it."""

import re
import tomllib

from .conftest import ROOT

CONSTRAINTS = ROOT / ".ci" / "constraints-lowest.txt"


def _name(req: str) -> str:
    return re.split(r"[\[<>=!~ ;]", req, maxsplit=1)[0].strip().lower().replace("_", "-")


def _floors() -> dict[str, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    reqs = [*project["dependencies"], *project["optional-dependencies"]["test"]]
    out = {}
    for req in reqs:
        m = re.search(r">=\s*([\w.]+)", req)
        assert m, f"pyproject.toml: {req!r} declares no floor (>=): the lowest tested release"
        out[_name(req)] = m.group(1)
    return out


def _pins() -> dict[str, str]:
    out = {}
    for line in CONSTRAINTS.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = line.split("==")
            out[_name(name)] = version.strip()
    return out


def test_every_floor_is_pinned_in_the_lowest_constraints():
    floors, pins = _floors(), _pins()
    # dask[distributed] also brings distributed, whose releases go with dask's
    floors["distributed"] = floors["dask"]
    for name, floor in floors.items():
        assert pins.get(name) == floor, f"{name}: pyproject.toml floor {floor}, constraints-lowest.txt {pins.get(name)}"


def test_ci_runs_the_number_tests_on_the_lowest_releases_and_the_slow_tests():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "constraints-lowest.txt" in ci
    for test in ("test_regression.py", "test_statistics.py", "test_sensitivity.py", "test_validation.py",
                 "test_report_security.py"):
        assert test in ci, test
    assert "-m slow" in ci
