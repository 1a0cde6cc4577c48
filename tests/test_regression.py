"""Not one number moves: results against the numbers main wrote before the package layout
change (tests/data/main-*.json, commit a66907d), compared exactly (JSON floats round-trip).
Fields added since (capability, the interval of U) are not in the references and are not compared.

When the statistics of a run moved to per-block summaries (issue 12, methods §7.8), the moments
moved in their last bits: the pre-streaming references are kept in tests/data/pre-stream/, and
:func:`test_streaming_statistics_agree_with_the_pre_streaming_references` shows that only the
moment-derived values differ from them, by ≤ 1e-12 relative; tests/data/main-*.json were then
regenerated from them (tests/data/update_references.py) and are compared exactly."""

import json

import numpy as np
import pytest

from tolerance.analysis.accuracy import run_study
from tolerance.analysis.sensitivity.run import run_sensitivity
from tolerance.analysis.validation.run import run_validation
from tolerance.results.folder import json_safe
from tolerance.simulation.draws import motion_errors, targets
from tolerance.simulation.execution import ExecutionOptions
from tolerance.simulation.numpy_engine import simulate_dockings
from tolerance.simulation.random import block_normals

from .conftest import ROOT, STUDY_FILE

DATA = ROOT / "tests" / "data"
SENS = ROOT / "studies" / "zhou2022-sensitivity.toml"
BENCH = ROOT / "data" / "measurements" / "zhou2022-bench-synthetic.csv"


def _ref(name):
    return json.loads((DATA / name).read_text(encoding="utf-8"))


def _renamed(obj):
    """The pre-layout key names (results.json v1 called the upper limit "upper_95")."""
    if isinstance(obj, dict):
        return {("upper_95" if k == "upper" else k): _renamed(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_renamed(v) for v in obj]
    return obj


#: Values that a third-party library computes, by key: compared within THIRD_PARTY_RTOL relative (and,
#: for the dimensionless sensitivity indices, THIRD_PARTY_ATOL absolute), not bit for bit, so that the
#: suite holds on every release the project accepts (pyproject.toml; .ci/constraints-lowest.txt).
#: Everything else is the project's own arithmetic and is compared exactly.
THIRD_PARTY = {
    # p-values and test statistics of scipy.stats (ks_2samp, anderson_ksamp, ttest_ind) and statsmodels
    # (ttost_ind: its t statistics moved by 2e-15 relative from statsmodels 0.14.2 to 0.15)
    "pvalue": "p-value", "pvalue_beyond": "p-value", "statistic": "p-value", "df": "p-value",
    "t_lower": "p-value", "t_upper": "p-value",
    # intervals built on scipy.stats quantiles (t.ppf, norm.ppf, beta.ppf); see THIRD_PARTY_RTOL
    "mean_ci": "quantile", "ci": "quantile", "deviation_interval": "quantile",
    "decline_deviation_interval": "quantile", "decline_measured_interval": "quantile", "interval": "quantile",
    # numpy.linalg least squares (LAPACK): the linear budget of a sensitivity design
    "linear_gradient": "lapack", "linear_share": "lapack",
    # SALib's estimators (Sobol, Morris) and scipy.stats.bootstrap's intervals of the Morris effects
    "S1": "index", "S1_conf": "index", "ST": "index", "ST_conf": "index", "S2": "index", "S2_conf": "index",
    "mu": "index", "mu_star": "index", "mu_star_conf": "index", "sigma": "index", "mu_low": "index",
    "mu_high": "index", "sigma_low": "index", "sigma_high": "index",
}
#: Measured moves: from the lowest accepted releases (.ci/constraints-lowest.txt) to the newest of
#: 2026-12 (numpy 2.4.6, scipy 1.17.1, statsmodels 0.15.0, SALib 1.6.0) these values moved by at most
#: 6e-14 relative (the Morris bootstrap bounds; p-values 3.6e-15). An older scipy (1.11 → 1.17) moved
#: the t quantile at 49 degrees of freedom by 1.6e-10, which the deviation interval,
#: (mean_ci − simulated) / simulated, amplifies about 40 times, to 6.7e-9. 1e-7 leaves room for a
#: move of that kind in a future release and is far below any change of the model (1e-6 and more).
THIRD_PARTY_RTOL = 1e-7
#: Sensitivity indices are fractions of a variance: values within 1e-12 of 0 are noise of the estimator.
THIRD_PARTY_ATOL = {"index": 1e-12}


def _close(got, want, kind: str) -> bool:
    import math

    if isinstance(want, float) and isinstance(got, (int, float)) and not isinstance(got, bool):
        return math.isclose(got, want, rel_tol=THIRD_PARTY_RTOL, abs_tol=THIRD_PARTY_ATOL.get(kind, 0.0))
    return got == want


def _subset(got, want, where="", third=None) -> None:
    """Every value the reference holds is in ``got``, exactly (those under a key of THIRD_PARTY within
    its tolerance); ``got`` may hold more (fields added since, such as capability, are additions, not
    changes)."""
    if isinstance(want, dict):
        assert isinstance(got, dict), where
        for k, v in want.items():
            assert k in got, f"{where}.{k} missing"
            _subset(got[k], v, f"{where}.{k}", THIRD_PARTY.get(k, third))
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _subset(g, w, f"{where}[{i}]", third)
    elif third is not None:
        assert _close(got, want, third), f"{where}: {got!r} != {want!r} (a {third} value: rtol {THIRD_PARTY_RTOL})"
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def _same(got, want):
    _subset(json.loads(json.dumps(_renamed(json_safe(got)))), want)


#: Values computed from the moments (mean, SD, skewness, kurtosis) and what follows from them: only these
#: may differ from the pre-streaming references, by ≤ MOMENT_RTOL relative.
MOMENT_KEYS = {"mean", "mean_ci", "std", "skewness", "excess_kurtosis", "decline_mean_pct", "ppu_normal",
               "deviation_rate", "deviation_interval", "decline_simulated_pct", "decline_deviation_pts",
               "decline_deviation_interval"}
MOMENT_RTOL = 1e-12
#: Validation criteria whose value is the p-value of a test (methods §9).
TEST_CRITERIA = {"ks", "anderson", "welch", "equivalence"}


def _agrees(got, want, where="", moment=False, moved=None, third=None):
    """As :func:`_subset`, but values under a key of MOMENT_KEYS agree within MOMENT_RTOL (or, from a
    third-party library as well, within the larger of the two tolerances); counts the values that moved."""
    if isinstance(want, dict):
        for k, v in want.items():
            assert k in got, f"{where}.{k} missing"
            _agrees(got[k], v, f"{where}.{k}", moment or k in MOMENT_KEYS, moved, THIRD_PARTY.get(k, third))
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _agrees(g, w, f"{where}[{i}]", moment, moved, third)
    elif third is not None:
        assert _close(got, want, third), f"{where}: {got!r} vs {want!r} (a {third} value: rtol {THIRD_PARTY_RTOL})"
        moved.append(where) if moment and got != want and moved is not None else None
    elif moment and isinstance(want, float):
        assert abs(got - want) <= MOMENT_RTOL * abs(want), f"{where}: {got!r} vs {want!r}"
        moved.append(where) if got != want and moved is not None else None
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def test_streaming_statistics_agree_with_the_pre_streaming_references():
    """Old (in-memory numpy/scipy) vs new (streaming) on the same rotors: counts, min, max and every
    percentile exactly, the moment-derived values within 1e-12 relative; the validation verdicts'
    values too (those of the deviation and decline criteria come from the simulated means)."""
    ref = json.loads((DATA / "pre-stream" / "main-zhou2022-100k.json").read_text(encoding="utf-8"))
    res = json.loads(json.dumps(_renamed(json_safe(run_study(STUDY_FILE, samples=ref["samples"],
                                                             seed=ref["seed"]).to_dict()))))
    moved = []
    _agrees(res["modes"], ref["modes"], moved=moved)
    assert moved  # the moments did move in their last bits: this test compares something
    ref = json.loads((DATA / "pre-stream" / "main-validation-5000.json").read_text(encoding="utf-8"))
    res = json.loads(json.dumps(_renamed(json_safe(run_validation(STUDY_FILE, BENCH, samples=5000,
                                                                  seed=3).to_dict()))))
    _agrees(res["groups"], ref["groups"], moved=moved)
    for g, w in zip(res["verdicts"], ref["verdicts"], strict=True):
        w = {k: v for k, v in w.items() if k not in ("text", "passed")}
        moment = w["criterion"] in ("deviation", "decline")
        _agrees({k: g[k] for k in w}, {k: v for k, v in w.items() if k != "value"})
        _agrees({"value": g["value"]}, {"value": w["value"]}, moment=moment, moved=moved,
                third="p-value" if w["criterion"] in TEST_CRITERIA else None)


def test_paper_study_modes_are_bit_identical():
    ref = _ref("main-zhou2022-100k.json")
    res = run_study(STUDY_FILE, samples=ref["samples"], seed=ref["seed"]).to_dict()
    _same(res["modes"], ref["modes"])


def _without_words(obj):
    """The reference without the sentences sensitivity.json version 1 carried (notes and the
    effects_per text; version 2 holds data only)."""
    if isinstance(obj, dict):
        return {k: _without_words(v) for k, v in obj.items() if k not in ("ST_note", "S1_note", "note", "effects_per")}
    if isinstance(obj, list):
        return [_without_words(v) for v in obj]
    return obj


@pytest.mark.parametrize("engine", ["numpy", "numba"])
@pytest.mark.parametrize("name, method", [("main-sobol-64.json", "sobol"), ("main-morris-10.json", "morris")])
def test_sensitivity_indices_are_bit_identical_but_for_the_sentences(name, method, engine):
    """The references were written when the NumPy engine docked the rows. The compiled engine (the
    default since issue 12) agrees with it within 1e-12 mm per row (methods §6.5); on these two designs
    (fixed part nominal, modes none and II-2) it docks every row bit for bit like NumPy (checked row by
    row: no value of the 3,968 Sobol rows or the 310 Morris rows differs), so the indices are compared
    exactly for both engines. A
    change that moved a row in its last bits would fail here, and is to be judged, not absorbed."""
    if engine == "numba":
        pytest.importorskip("numba")
    ref = _without_words(_ref(name))
    res = run_sensitivity(SENS, method=method, samples=ref["samples"], seed=ref["seed"], execution=ExecutionOptions(engine=engine)).to_dict()
    modes = res["modes"]
    for per in modes.values():
        for e in per.values():
            if method == "sobol" and name.endswith("64.json"):
                e.pop("S2", None)
                e.pop("convergence", None)
    _same(modes, ref["modes"])


def test_validation_is_bit_identical_but_for_the_sentences_and_the_verdict_rules():
    """The numbers of every group and verdict (value, limit) are the reference's. The sentences
    went in validation.json v2; the boolean ``passed`` in v3, replaced by the three-valued
    ``verdict`` (methods §9.5), whose rules differ by design and are tested in test_validation.py."""
    ref = _ref("main-validation-5000.json")
    res = run_validation(STUDY_FILE, BENCH, samples=5000, seed=3).to_dict()
    _same(res["groups"], ref["groups"])
    want = [{k: v for k, v in d.items() if k not in ("text", "passed")} for d in ref["verdicts"]]
    got = json.loads(json.dumps(_renamed(json_safe(res["verdicts"]))))
    for g, w in zip(got, want, strict=True):
        # the value of a test's criterion is its p-value (scipy, statsmodels)
        _subset({"value": g["value"]}, {"value": w["value"]}, third="p-value" if w["criterion"] in TEST_CRITERIA else None)
        _subset({k: g[k] for k in w if k != "value"}, {k: v for k, v in w.items() if k != "value"})


def test_numba_engine_takes_per_rotor_static_and_known_errors(paper_study):
    """Per-rotor static and identified errors (as tolerance allocation draws them) give the
    NumPy engine's numbers, serial and parallel."""
    from tolerance.simulation.kernel import simulate_dockings_numba

    st = paper_study
    rig = st.rig
    z = block_normals(7, 0, 300, 6 + len(rig.drives.sources))
    tT, dq = targets(rig, st.scenario, z[:, :6]), motion_errors(rig, z[:, 6:])
    rng = np.random.default_rng(1)
    static = rig.static_errors * (1 + 0.5 * rng.standard_normal((300, 30)))
    known = static + 1e-4 * rng.standard_normal((300, 30)) * (static != 0)
    want = simulate_dockings(rig, st.scenario, st.modes, st.compensation, st.options, tT, dq, static=static,
                             known=known)
    for parallel in (False, True):
        got = simulate_dockings_numba(rig, st.scenario, st.modes, st.compensation, st.options, tT, dq,
                                      static=static, known=known, parallel=parallel)
        for m in want:
            np.testing.assert_allclose(got[m][0], want[m][0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(got[m][1], want[m][1], rtol=0, atol=1e-12)
            np.testing.assert_array_equal(got[m][2], want[m][2])
    with pytest.raises(ValueError, match="per-rotor"):
        simulate_dockings_numba(rig, st.scenario, st.modes, st.compensation, st.options, tT, dq,
                                static=static[:10])


def test_the_comparison_is_exact_but_for_third_party_values():
    """The comparison these tests use can fail: one ulp of a project number fails, a p-value within
    THIRD_PARTY_RTOL passes and one beyond it fails."""
    import math

    want = {"mean": 0.1, "tests": {"ks": {"pvalue": 0.01}}, "ranking": [{"ST": 0.5, "S1": 1e-17}]}
    _subset(json.loads(json.dumps(want)), want)
    with pytest.raises(AssertionError, match="mean"):
        _subset({**want, "mean": math.nextafter(0.1, 1)}, want)
    near = {**want, "tests": {"ks": {"pvalue": 0.01 * (1 + THIRD_PARTY_RTOL / 2)}}}
    _subset(near, want)
    with pytest.raises(AssertionError, match="pvalue"):
        _subset({**want, "tests": {"ks": {"pvalue": 0.01 * (1 + 10 * THIRD_PARTY_RTOL)}}}, want)
    _subset({**want, "ranking": [{"ST": 0.5, "S1": -3e-17}]}, want)  # index noise within 1e-12 of 0
    with pytest.raises(AssertionError, match="ST"):
        _subset({**want, "ranking": [{"ST": 0.5 + 1e-6, "S1": 1e-17}]}, want)
