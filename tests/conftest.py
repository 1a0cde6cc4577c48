"""Shared fixtures: the paper rig, its nominal configuration and scenario."""

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from tolerance.study.rig_file import load_rig
from tolerance.study.study_file import load_study

# The ahead-of-time kernel (tolerance.simulation.kernel.aot): never the user's cache, and off
# unless asked for (TOLERANCE_AOT=1), so that the suite tests numba's path and saves no kernel
# at its exit; tests/test_aot_kernel.py turns it on with a kernel cache of its own.
os.environ["TOLERANCE_KERNEL_CACHE"] = tempfile.mkdtemp(prefix="tolerance-kernels-")
os.environ.setdefault("TOLERANCE_AOT", "0")
# The user's key that signs the report's figure cache (tolerance.report.user_key): never the user's own.
os.environ["TOLERANCE_FIGURE_KEY"] = os.path.join(tempfile.mkdtemp(prefix="tolerance-key-"), "figure-cache.key")

ROOT = Path(__file__).resolve().parents[1]


def pytest_report_header(config):
    """Say once whether weasyprint has HarfBuzz-subset (Debian: libharfbuzz-subset0), instead of the
    DeprecationWarning it would give in every PDF test (filtered in pyproject.toml): without it the
    PDFs render the same, with slower font subsetting. .ci/run installs it."""
    import ctypes.util

    if ctypes.util.find_library("harfbuzz-subset") is None:
        return ("note: HarfBuzz-subset is not installed (Debian/Ubuntu: libharfbuzz-subset0); the PDF tests pass "
                "without it, and weasyprint's warning about it is not shown")
    return None


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pytest-xdist): one worker per CPU this process may run on, at most 4, for each
    worker compiles the numba kernels for itself on a fresh clone (about a minute of one CPU) and
    holds memory of its own."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return max(1, min(4, cpus))


RIG_FILE = ROOT / "data" / "rigs" / "zhou2022.toml"
STUDY_FILE = ROOT / "studies" / "zhou2022.toml"
Q_NOM = np.array([500.0, 600.0, 0.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="session")
def rig():
    """The paper rig at static-error scale 1.00 (the check values of methods §3.5 use it)."""
    return load_rig(RIG_FILE)


@pytest.fixture(scope="session")
def paper_study():
    return load_study(STUDY_FILE)


@pytest.fixture(scope="session")
def scenario(paper_study):
    return paper_study.scenario


@pytest.fixture(scope="session")
def small_run_dir(tmp_path_factory):
    """A run folder of the paper study (400 rotors, seed 9, samples kept, no report): copy it
    before changing it."""
    from tolerance.cli import main

    out = tmp_path_factory.mktemp("small-run") / "run"
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "400", "--seed", "9", "--no-report",
                 "--no-progress", "-q"]) == 0
    return out
