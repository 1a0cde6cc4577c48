"""Sensitivity display (issue 11, item 4): the noise floor, 3 significant figures, clipped
indices, the almost-constant rule, and figures whose labels neither overlap nor leave the figure."""

import math
from dataclasses import replace

import numpy as np
import pytest

# setup not imported as `setup`: pytest 8.0 would call a module-level setup() as the module's xunit setup
from tolerance.analysis.sensitivity.design import draw_rows, sample
from tolerance.analysis.sensitivity.design import setup as sensitivity_setup
from tolerance.analysis.sensitivity.inputs import UncertainInput
from tolerance.analysis.sensitivity.reliability import MIN_MINORITY_ROWS, NOISE_RTOL
from tolerance.analysis.sensitivity.run import run_sensitivity
from tolerance.report import sensitivity_figures as F
from tolerance.report.sensitivity import sensitivity_context, sensitivity_figures
from tolerance.summaries.sensitivity_numbers import index_cell, sig3

from .conftest import ROOT
from .label_checks import label_problems, text_boxes

SENS = ROOT / "studies" / "zhou2022-sensitivity.toml"


@pytest.fixture(scope="module")
def base():
    return sensitivity_setup(SENS, samples=64)


def _toy(base, method, d, samples, outputs=("pass",)):
    inputs = tuple(UncertainInput(f"x{j + 1}.da", f"x{j + 1}", "custom", j, "uniform", 1.0, 3.0, "mm") for j in range(d))
    return replace(base, method=method, inputs=inputs, modes=(base.modes[0],), outputs=outputs,
                   design_size=samples, second_order=False)


def test_three_significant_figures_and_the_noise_floor():
    assert sig3(84.36) == "84.4" and sig3(0.5) == "0.500" and sig3(1234.0) == "1230" and sig3(0.0312) == "0.0312"
    assert sig3(1.484e-10) == "1.48e-10" and sig3(2.5e7) == "2.50e7" and sig3(1.1e-7) == "1.10e-7"
    assert sig3(3.1e-11, floor=84.36 * NOISE_RTOL) == "0"  # the 84.36 ± 3.1e-11
    assert sig3(1.484e-10, floor=1e-8) == "0" and sig3(-1e-12, floor=1e-9) == "0"
    for v in (-0.0, 0.0, -1e-300):
        assert sig3(v, floor=1e-20) == "0" and sig3(-0.0) == "0"
    assert sig3(-0.0004) == "-0.000400" and sig3(None) == "—"
    assert sig3(999.6) == "1000"


def test_indices_outside_zero_one_are_clipped_with_a_mark():
    assert index_cell(-0.24, 0.235, NOISE_RTOL) == ("0", "‡")  # the interval stays below 0
    assert index_cell(-0.1, 0.2, NOISE_RTOL) == ("0", "†")
    assert index_cell(1.252, 1.605, NOISE_RTOL) == ("1", "†")
    assert index_cell(1.3, 0.1, NOISE_RTOL) == ("1", "‡")
    assert index_cell(-1e-12, 1e-12, NOISE_RTOL) == ("0", "")  # below the floor: 0, no mark
    assert index_cell(0.5664, 0.1, NOISE_RTOL) == ("0.566", "")


def test_sobol_rows_a_and_b_are_the_counted_rows(base):
    su = _toy(base, "sobol", 3, 64)
    rows = draw_rows(su)
    U, _ = sample(su)
    assert rows.size == 128
    # A and B rows are the base samples: the other rows copy one column of B into A
    A, B = U[rows[0::2]], U[rows[1::2]]
    np.testing.assert_array_equal(U[1, 1:], A[0, 1:])
    assert U[1, 0] == B[0, 0]


def _fail_top(u_col, n_fail_strata, n):
    """A pass indicator that fails on the top ``n_fail_strata`` of the ``n`` strata of input 1:
    a scrambled Sobol sample of n (a power of two) points has exactly one point per stratum
    [j/n, (j+1)/n) of each coordinate, so exactly n_fail_strata of A's rows and of B's rows fail."""
    return (u_col <= 1.0 - n_fail_strata / n).astype(float)


@pytest.mark.parametrize("strata, reliable", [(2, False), (16, True)])
def test_a_pass_indicator_with_a_known_count_of_failures(base, strata, reliable):
    n = 64
    su = _toy(base, "sobol", 3, n)
    # x = −1 + 2u (uniform on ±1): fails when u > 1 − strata/n
    res = run_sensitivity(su, model=lambda X: {"none": {"pass": _fail_top((X[:, 0] + 1.0) / 2.0, strata, n)}})
    e = res.to_dict()["modes"]["none"]["pass"]
    r = e["reliability"]
    assert r["binary"] and r["minority_value"] == 0.0
    assert r["minority_rows"] == 2 * strata and r["counted_rows"] == 2 * n and r["design_rows"] == n * 5
    assert r["reliable"] is reliable and (r["reason"] is None) is reliable
    assert (2 * strata < MIN_MINORITY_ROWS) is not reliable
    text = str(res.summary())
    if not reliable:
        assert f"only {2 * strata} of the {2 * n} rows A and B" in text and "fail" in text
        assert "pass indicator (max(Δ) ≤ threshold): top contributors" not in text
        ctx = sensitivity_context(res.to_dict(), [])
        assert ctx["index_tables"] == [] and len(ctx["unreliable"]) == 1 and "unreliable" in ctx["findings"][-1]
        assert sensitivity_figures(res.to_dict()) == []
    else:  # the pass indicator depends on x1 only: ST1 = S1_1 = 1, the others 0
        rank = {x["input"]: x for x in e["ranking"]}
        assert abs(rank["x1.da"]["ST"] - 1.0) <= max(2 * rank["x1.da"]["ST_conf"], 0.05)
        assert rank["x2.da"]["ST"] == 0.0 and rank["x3.da"]["ST"] == 0.0
        ctx = sensitivity_context(res.to_dict(), [])
        cells = [c for row in ctx["index_tables"][0]["rows"] for c in row[4:6]]
        for c in cells:  # every index printed within [0, 1]
            assert 0.0 <= float(c.split(" ± ")[0].rstrip("†‡")) <= 1.0, c


def test_a_linear_output_has_morris_sigma_zero_and_says_so(base):
    """σ of the elementary effects of an exactly linear output is 0 analytically; what the
    arithmetic leaves is below the noise floor and prints as 0, and the figure shows bars."""
    su = _toy(base, "morris", 4, 12, outputs=("axial",))
    coef = np.array([3.0e-3, -1.0e-3, 0.7e-3, 0.0])
    res = run_sensitivity(su, model=lambda X: {"none": {"axial": X @ coef + 0.1}})
    sens = res.to_dict()
    e = sens["modes"]["none"]["axial"]
    assert e["noise_floor"] == pytest.approx(NOISE_RTOL * 2 * 3.0e-3)
    assert all(abs(x["sigma"]) <= e["noise_floor"] for x in e["ranking"])
    text = str(res.summary())
    assert "e-1" not in text and "-0 " not in text and not any(t.strip() == "-0" for t in text.split())
    rows = sensitivity_context(sens, [])["index_tables"][0]
    assert all(row[5] == "0 [0, 0]" for row in rows["rows"]) and "σ = 0 for every input" in rows["note"]
    fig = F.morris_plot("none", sens["modes"]["none"], {}, {"axial": (1e3, "µm")})
    assert "σ = 0 for every input" in fig.axes[0].get_title()
    assert len(fig.axes[0].patches) == 4  # the μ* ranking as bars


def _check_layout(fig):
    problems = label_problems(fig)
    assert not problems, problems
    return text_boxes(fig)


@pytest.fixture(scope="module")
def paper_runs():
    """Small runs of the paper rig (30 inputs with their real names)."""
    sobol = run_sensitivity(replace(sensitivity_setup(SENS, samples=16), second_order=False,
                                    outputs=("max_gap", "std_gap", "pass", "axial", "tilt_y"))).to_dict()
    morris = run_sensitivity(sensitivity_setup(SENS, method="morris", samples=8)).to_dict()
    return sobol, morris


def test_sensitivity_figures_have_no_overlapping_or_clipped_text(paper_runs):
    from tolerance.report.sensitivity import input_labels as _labels

    sobol, morris = paper_runs
    for sens in (sobol, morris):
        labels = _labels(sens)
        for mode, per in sens["modes"].items():
            if sens["method"] == "sobol":
                figs = [F.sobol_bars(mode, per, labels), F.convergence(mode, "max_gap", per["max_gap"], labels)]
            else:
                figs = [F.morris_plot(mode, per, labels, {"axial": (1e3, "µm"), "tilt_x": (1e6, "µrad"),
                                                          "tilt_y": (1e6, "µrad")})]
            for fig in figs:
                texts = _check_layout(fig)
                assert not any("(motio" in s and not s.endswith("(motion)") for s, _ in texts)  # full labels
    # the top inputs of a μ*–σ panel are named with their full labels
    fig = F.morris_plot("none", morris["modes"]["none"], _labels(morris), {})
    names = {t.get_text() for t in fig.axes[0].texts}
    assert _labels(morris)[morris["modes"]["none"]["max_gap"]["ranking"][0]["input"]] in names


def test_crowded_labels_are_placed_apart():
    """Ten points on one spot and ten in a row: every label placed overlaps no other text."""
    from tolerance.report.plotting import figure, grid

    fig = figure(80, 60)
    ax = grid(fig)[0, 0]
    pts = [(1.0, 1.0)] * 10 + [(0.2 + 0.05 * i, 0.2) for i in range(10)]
    ax.plot(*zip(*pts, strict=True), "o")
    ax.set_xlim(0, 2)
    ax.set_ylim(0, 2)
    placed = F.place_labels(ax, pts, [f"gamma.dalpha (motion) {i}" for i in range(20)])
    assert len(placed) >= 6
    _check_layout(fig)


def test_sobol_axis_stays_within_zero_one(paper_runs):
    sobol, _ = paper_runs
    per = dict(sobol["modes"]["none"])
    x = dict(per["max_gap"])
    x["ranking"] = [dict(x["ranking"][0], ST=1.25, ST_conf=1.6, S1=-0.3, S1_conf=0.1)] + x["ranking"][1:]
    fig = F.sobol_bars("none", {"max_gap": x}, {})
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert lo == 0.0 and hi <= 1.0
    for p in ax.patches:
        assert 0.0 <= p.get_x() and p.get_x() + p.get_width() <= 1.0 + 1e-12
    assert math.isclose(max(p.get_width() for p in ax.patches), 1.0)
