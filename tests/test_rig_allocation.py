"""The rig as an allocation model: the docking model, its surrogate, the [allocation] table,
`tolerance allocate` end to end (verified rate against its target, seeds, report)."""

import json
import math

import numpy as np
import pytest

from tolerance.analysis.allocation.binding import REASONS
from tolerance.analysis.allocation.rig import (
    linear_pose_surrogate,
    rig_inputs,
    rig_model,
    rig_requirement,
)
from tolerance.analysis.allocation.verify import VERIFY_CHUNK
from tolerance.cli import main
from tolerance.errors import StudyFileError
from tolerance.simulation.execution import ExecutionOptions
from tolerance.study.study_file import load_study

from .conftest import ROOT

ALLOC = ROOT / "studies" / "zhou2022-allocation.toml"


def _study(tmp_path, edit=None, **table):
    """The shipped allocation study with [allocation] keys replaced (small runs)."""
    text = ALLOC.read_text(encoding="utf-8").replace('rig = "../data/rigs/zhou2022.toml"',
                                                     f'rig = "{ROOT / "data" / "rigs" / "zhou2022.toml"}"')
    for key, value in table.items():
        lines = text.splitlines()
        i = next(n for n, line in enumerate(lines) if line.startswith(f"{key} ="))
        lines[i] = f"{key} = {value}"
        text = "\n".join(lines) + "\n"
    if edit is not None:
        text = edit(text)
    p = tmp_path / "alloc.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def study():
    return load_study(ALLOC)


def test_inputs_cover_the_rig(study):
    inputs, slots = rig_inputs(study)
    kinds = [s.kind for s in slots]
    assert kinds.count("static") == 24 and kinds.count("drive") == 6 and kinds.count("identification") == 24
    assert kinds.count("fixed_part") == 6 and all(i.fixed for i, s in zip(inputs, slots, strict=True) if s.kind == "fixed_part")
    by = {i.name: i for i in inputs}
    # start: the rig's static error magnitude (× static_scale 1.03), the drive's precision (10 µm = 3σ)
    assert by["Y.da"].tolerance == pytest.approx(0.0175 * 1.03)
    assert by["drive.Z"].tolerance == pytest.approx(0.010) and by["drive.Z"].k == 3.0
    assert by["drive.elevators.rear"].group == by["drive.elevators.front"].group == "elevators"
    # the cost is given in µm: 100/t_um = 0.1/t_mm
    assert by["Y.da"].cost(0.010) == pytest.approx(10.0)


def test_identification_of_one_kind_only(tmp_path):
    """An entry for the identification of the lengths alone: the compensator knows the angles exactly."""
    def edit(t):
        i = t.index('[[allocation.variables]]\nselect = "identification.angle"')
        return t[:i]

    inputs, slots = rig_inputs(load_study(_study(tmp_path, edit)))
    ident = [s for s in slots if s.kind == "identification"]
    static_lengths = [s for s in slots if s.kind == "static" and s.quantity == "length"]
    assert ident and len(ident) == len(static_lengths) and all(s.quantity == "length" for s in ident)


def test_the_rig_takes_the_monte_carlo_method_only(tmp_path):
    p = _study(tmp_path, lambda t: t.replace('method = "monte_carlo"', 'method = "rss"', 1))
    with pytest.raises(StudyFileError, match="allocation.method"):
        load_study(p)


def test_model_gaps_vanish_without_errors_and_engines_agree(study):
    model, inputs = rig_model(study, ["none", "II-2"])
    X0 = np.zeros((50, len(inputs)))
    assert np.abs(model(X0)).max() < 1e-12
    rng = np.random.default_rng(3)
    X = rng.standard_normal((400, len(inputs))) * np.array([i.tolerance / i.k for i in inputs])
    fast = model(X)
    slow, _ = rig_model(study, ["none", "II-2"], engine="numpy")
    np.testing.assert_allclose(fast, slow(X), rtol=0, atol=1e-12)


def test_surrogate_reproduces_the_docking_model(study):
    """The linear-pose surrogate's gaps within 5 µm of the model's at 1.5× the start tolerances, and
    its qualified rates within 4 binomial standard errors. The pose errors are linear to first order;
    what the surrogate drops are products of the fixed part's scatter (3σ: 3 mm, 0.3°) with the
    errors, a few µm at most at these tolerances, against the 80 µm threshold."""
    model, inputs = rig_model(study, ["none", "I", "II-2"])
    surrogate = linear_pose_surrogate(model, inputs)
    rng = np.random.default_rng(4)
    n = 8000
    X = rng.standard_normal((n, len(inputs))) * np.array([1.5 * i.tolerance / i.k for i in inputs])
    y, ys = model(X), surrogate(X)
    assert np.abs(y - ys).max() < 5e-3
    r, rs = (y <= 0.08).mean(axis=0), (ys <= 0.08).mean(axis=0)
    se = np.sqrt(np.maximum(r * (1 - r), 1e-4) / n)
    assert np.all(np.abs(r - rs) <= 4 * se), (r, rs)


def test_the_rig_model_verifies_in_forked_worker_processes(study):
    """The generic verify() of the rig model on worker processes of the default start method (fork,
    from this process, which has run the threaded kernel): they evaluate model.for_workers(), the
    single-threaded kernel, and give this process's numbers bit for bit."""
    from tolerance.analysis.allocation.verify import verify
    from tolerance.simulation.backends import LocalBackend

    model, inputs = rig_model(study, ["II-2"])
    assert model.for_workers().threads == 1 and model.threads is None
    req = rig_requirement(study)
    here = verify(model, inputs, req, samples=VERIFY_CHUNK + 4464, seed=3)  # the threaded kernel, in this process
    with LocalBackend(2) as b:
        there = verify(model, inputs, req, samples=VERIFY_CHUNK + 4464, seed=3, backend=b)
    assert there == here


@pytest.mark.parametrize("edit, field, words", [
    (lambda t: t.replace('select = "alpha"', 'select = "alfa"'), "allocation.variables[3].select", ["unknown", "alfa"]),
    (lambda t: t.replace('select = "static.angle"     # Δθ, Δα, Δβ of every link\nunit = "arcsec"',
                         'select = "static.angle"\nunit = "um"'), "allocation.variables[1].unit", ["angle", "um"]),
    (lambda t: t.replace("start = 2.0\ncost", "cost", 1), "allocation.variables", ["start"]),
    (lambda t: t.replace("B = 100.0                   # 10 cost units at ±10 µm", "", 1),
     "allocation.variables[0]", ["needs its coefficient B"]),
    (lambda t: t.replace("bounds = [1.0, 200.0]", "bounds = [200.0, 1.0]", 1), "allocation.variables[0]",
     ["lower < upper"]),
    (lambda t: t.replace("target = 0.99 ", "target = 1.5 ", 1), "allocation.target", ["must be > 0 and < 1", "got 1.5"]),
    (lambda t: t.replace("bounds = [1.0, 50.0]", "bounds = [20.0, 50.0]", 1), "allocation.variables[2]",
     ["drive.Z", "exclude the start"]),
])
def test_bad_allocation_tables_name_the_field(tmp_path, edit, field, words):
    p = _study(tmp_path, edit)
    with pytest.raises(StudyFileError) as e:
        rig_inputs(load_study(p))
    msg = str(e.value)
    assert field in msg and all(w in msg for w in words), msg
    assert main(["allocate", str(p), "-o", str(tmp_path / "out"), "--no-progress"]) == 1
    assert not (tmp_path / "out").exists()


def test_infeasible_target_is_a_clear_error(tmp_path, capsys):
    """Drives no better than ±40 µm / ±300″ cannot give 99 % qualified dockings: one line naming
    the target and the best rate reachable, exit 1, nothing written."""
    def edit(t):
        return (t.replace("bounds = [1.0, 50.0]", "bounds = [40.0, 50.0]\nstart = 45.0")
                 .replace("bounds = [5.0, 360.0]", "bounds = [300.0, 360.0]\nstart = 330.0"))

    p = _study(tmp_path, edit, target=0.99, samples=2048, tradeoff_targets="[0.9]")
    assert main(["allocate", str(p), "-o", str(tmp_path / "o"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "allocation.target: 0.99 cannot be reached" in err and "at best" in err
    assert not (tmp_path / "o").exists()


def test_study_without_allocation_table_is_refused(tmp_path, capsys):
    assert main(["allocate", str(ROOT / "studies" / "zhou2022.toml"), "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[allocation]" in err


#: Fresh dockings of the small runs' verification: two blocks (65,536 and 4,464 rows), so that the
#: workers run it as two jobs.
SMALL_VERIFY = VERIFY_CHUNK + 4464


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("alloc")
    p = _study(tmp, samples=1024, verify_samples=SMALL_VERIFY, tradeoff_targets="[0.95, 0.99]",
               tradeoff_modes='["none", "II-2"]', maxiter=15)
    out = tmp / "run"
    assert main(["allocate", str(p), "-o", str(out), "--no-progress", "-q", "--check"]) == 0
    return p, out, json.loads((out / "allocation.json").read_text(encoding="utf-8"))


def test_allocate_writes_a_verified_allocation(small_run):
    p, out, a = small_run
    assert a["schema_version"] == 1 and a["kind"] == "allocation"
    for key in ("tolerances", "cost", "baseline", "target", "verification", "tradeoff", "settings"):
        assert key in a
    ver = a["verification"]
    assert ver["samples"] == SMALL_VERIFY and ver["seed"] != a["seed"]
    lo, hi = ver["qualified_rate_ci"]
    assert lo <= ver["qualified_rate"] <= hi
    # the verified rate against its target: the Wilson lower bound reaches 99 % (PASS means exactly that)
    assert ver["passed"] == (lo >= a["target"]) and ver["passed"]
    assert a["cost"] < a["baseline"]["cost"] < a["start_cost"] * 1.5
    assert set(a["tolerances"]) == {v["name"] for v in a["variables"]} and len(a["variables"]) == 31
    assert a["tolerances"]["Y.da"]["unit"] == "um" and a["tolerances"]["drive.alpha"]["unit"] == "arcsec"
    assert [(t["mode"], t["target"]) for t in a["tradeoff"]] == [("none", 0.95), ("none", 0.99), ("II-2", 0.95),
                                                                  ("II-2", 0.99)]
    none, _, ii2, _ = a["tradeoff"]
    assert ii2["cost"] < none["cost"]  # compensation lets the tolerances relax
    for f in ("allocation.csv", "report.pdf", "study.toml", "rig.toml", "provenance.json"):
        assert (out / f).is_file(), f


def test_verification_is_an_independent_monte_carlo(small_run):
    """Re-verify the written tolerances with the docking model on other fresh draws: the rate
    agrees with the recorded one within 4 binomial standard errors."""
    from tolerance.analysis.allocation.verify import verify

    p, out, a = small_run
    st = load_study(out / "study.toml")
    model, inputs = rig_model(st)
    tol = {}
    for v in a["variables"]:
        f = 1e-3 if v["unit"] == "um" else np.pi / 648000
        for name in v["inputs"]:
            tol[name] = v["allocated"] * f
    ver = verify(model, inputs, rig_requirement(st), tol, samples=20000, seed=12345)
    r = a["verification"]["qualified_rate"]
    se = np.sqrt(r * (1 - r) / 20000 + r * (1 - r) / SMALL_VERIFY)  # of the difference of the two rates
    assert abs(ver.rate - r) <= 4 * se


def test_same_seed_same_allocation_and_report_rerenders(small_run, tmp_path):
    import dataclasses

    import tolerance
    from tolerance.summaries import Summary

    p, out, a = small_run
    res = tolerance.run_allocation(load_study(out / "study.toml"), tradeoff=False)
    assert isinstance(res.summary(), Summary) and "verification" in str(res.summary())
    assert len(res.to_frame()) == 31
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.seed = 1
    assert res.seed == a["seed"]
    got = {k: v["value"] for k, v in res.to_dict()["tolerances"].items()}
    assert got == {k: v["value"] for k, v in a["tolerances"].items()}
    assert res.to_dict()["verification"]["qualified_rate"] == a["verification"]["qualified_rate"]
    (out / "report.pdf").unlink()
    assert main(["report", str(out)]) == 0 and (out / "report.pdf").is_file()


def _numbers(d: dict) -> dict:
    """An allocation.json's content without what depends on where it ran (times, provenance)."""
    return {k: v for k, v in json.loads(json.dumps(d)).items() if k not in ("timing_s", "provenance", "schema_version")}


@pytest.fixture(scope="module")
def one_process(small_run):
    """The small run's study again in one process (this process's threaded kernel, no worker processes)."""
    import tolerance

    p, out, a = small_run
    return tolerance.run_allocation(p, execution=ExecutionOptions(workers=1))


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_the_same_in_worker_processes(small_run, one_process):
    """The CLI computed the trade-off points and the verification's two blocks in worker processes
    (its default: the machine's cores); one process gives the same numbers, bit for bit."""
    import os

    p, out, a = small_run
    workers = max(1, min(os.cpu_count() or 1, 4))
    assert a["provenance"]["workers"] == workers and a["provenance"]["backend"] == {"kind": "local", "workers": workers}
    assert a["provenance"]["job_threads"] == (1 if workers > 1 else a["provenance"]["threads"])
    assert one_process.provenance["backend"] == {"kind": "local", "workers": 1}
    assert _numbers(one_process.to_dict()) == _numbers(a)


@pytest.mark.slow  # processes of their own (workers, a cluster or a fresh interpreter): .ci/run runs it
def test_the_same_on_a_dask_cluster(small_run, one_process, tmp_path):
    """`tolerance allocate --cluster local:2` end to end: the trade-off points and the verification's
    blocks as tasks of a local Dask cluster (whose workers run OpenBLAS on one thread, as Dask's
    nannies set it, and the kernel on one thread); the numbers of one process, bit for bit."""
    pytest.importorskip("distributed")
    p, _, _ = small_run
    out = tmp_path / "dask"
    assert main(["allocate", str(p), "-o", str(out), "--no-progress", "-q", "--no-report",
                 "--cluster", "local:2"]) == 0
    a = json.loads((out / "allocation.json").read_text(encoding="utf-8"))
    prov = a["provenance"]["backend"]
    assert prov["kind"] == "dask" and prov["cluster"] == "local:2" and prov["workers"] == 2
    assert a["provenance"]["workers"] == 1 and a["provenance"]["job_threads"] == 1
    assert a["provenance"]["blas_threads"] == one_process.provenance["blas_threads"]
    assert _numbers(one_process.to_dict()) == _numbers(a)


@pytest.mark.parametrize("cluster, workers, says", [
    ("tcp://127.0.0.1:1", None, "no Dask scheduler answered"),
    ("local:2", "2", "--workers 2: cannot be combined with a cluster"),
])
def test_cluster_errors_are_one_line_before_any_work(small_run, tmp_path, monkeypatch, capsys, cluster, workers,
                                                     says):
    from tolerance.analysis.allocation import rig_optimise
    from tolerance.simulation import backends

    def no_work(*a, **k):
        raise AssertionError("the allocation started")

    monkeypatch.setattr(backends, "CONNECT_TIMEOUT", 1.0)
    monkeypatch.setattr(rig_optimise, "allocate", no_work)
    p, _, _ = small_run
    out = tmp_path / "o"
    argv = ["allocate", str(p), "-o", str(out), "--no-progress", "--cluster", cluster]
    rc = main(argv + ([] if workers is None else ["--workers", workers]))
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and says in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []


def test_contributions_are_the_linear_gap_variance_shares(small_run):
    """The reported contributions, checked by simulation: draw the errors at the allocated
    tolerances, form the linear signed gap at every measuring point from the surrogate's pose
    derivatives, and split its variance by design variable (4 standard errors of a 20,000-row
    estimate, about 0.02 in share)."""
    p, out, a = small_run
    st = load_study(out / "study.toml")
    model, inputs = rig_model(st)
    surrogate = linear_pose_surrogate(model, inputs)
    f = {"um": 1e-3, "arcsec": np.pi / 648000}
    tol = {n: v["allocated"] * f[v["unit"]] for v in a["variables"] for n in v["inputs"]}
    sigma = np.array([tol.get(i.name, i.tolerance) / i.k for i in inputs])
    circle = st.scenario.circle
    s, c = circle.radius * np.sin(circle.angles), circle.radius * np.cos(circle.angles)
    A = surrogate.A[0]  # the mode II-2, (3, D)
    rng = np.random.default_rng(5)
    X = rng.standard_normal((20_000, len(inputs))) * sigma

    def gap_var(cols):
        P = X[:, cols] @ A[:, cols].T  # (N, 3) linear pose errors of these inputs only
        return np.var(P[:, :1] + P[:, 1:2] * s - P[:, 2:3] * c)

    total = gap_var(list(range(len(inputs))))
    shares = a["contributions"]["II-2"]
    assert sum(shares.values()) == pytest.approx(1.0, abs=1e-9)
    index = {i.name: k for k, i in enumerate(inputs)}
    for v in a["variables"]:
        want = gap_var([index[n] for n in v["inputs"]]) / total
        assert shares[v["name"]] == pytest.approx(want, abs=0.02), v["name"]


# ----------------------------------------------------------------------------- issue 22: a result to sign


def _r20(value: float) -> bool:
    from tolerance.analysis.allocation.drawing import SERIES

    e = math.floor(math.log10(value))
    return any(abs(value - m * 10.0**k) <= 1e-9 * value for k in (e - 1, e, e + 1) for m in SERIES["R20"])


def test_the_result_records_its_convergence_and_its_reasons(small_run):
    """allocation.json says how the optimiser stopped; the verdict is PASS only with convergence; every
    variable that ends at a bound says why; a variable no requirement constrains is a page-1 warning."""
    p, out, a = small_run
    c = a["convergence"]
    assert c["converged"] and c["criterion"] in ("settled", "slsqp", "stalled") and c["iterations"] >= 1
    assert {"status", "message", "restarts", "violation", "feasibility_step", "text"} <= set(c)
    assert a["verdict"] == {"passed": True, "reason": "the verification shows the target and the optimiser converged"}
    at = [v for v in a["variables"] if v["at_bound"]]
    assert at and all(v["bound_reason"] in REASONS and v["bound_text"] for v in at)
    free = [v["name"] for v in at if v["bound_reason"] == "unconstrained"]
    # the axial gap does not see these (their contribution to its variance is 0): Z.dtheta, drive.gamma …
    assert {"Z.dtheta", "Z.da", "drive.Y", "drive.gamma"} <= set(free)
    assert all(a["contributions"]["II-2"][n] < 1e-12 for n in free)
    assert len(a["warnings"]) == 1 and all(n in a["warnings"][0] for n in free)
    assert a["constraints"][0]["mode"] == "II-2" and a["constraints"][0]["active"]
    for v in a["variables"]:
        assert v["direction"] == ("tighten" if v["allocated"] < v["start"] * (1 - 5e-4) else
                                  "loosen" if v["allocated"] > v["start"] * (1 + 5e-4) else "keep")


def test_tolerances_are_drawing_values_and_the_rounded_set_is_verified(small_run):
    """The shipped study rounds to ISO 3 R20: every allocated tolerance is an R20 value in µm or ″, the
    cost is the rounded set's, and the verification recorded is that of the rounded set."""
    p, out, a = small_run
    d = a["drawing"]
    assert d["rounded"] and "R20" in d["rule"] and d["cost"] == pytest.approx(a["cost"])
    assert all(_r20(v["allocated"]) for v in a["variables"]), [v["allocated"] for v in a["variables"]]
    assert any(v["allocated"] != pytest.approx(v["unrounded"]) for v in a["variables"])
    assert a["cost"] == pytest.approx(sum(v["cost"] for v in a["variables"]))
    assert all(v["allocated"] <= v["bounds"][1] * (1 + 1e-12) for v in a["variables"])


def test_the_tradeoff_point_of_the_headline_is_the_headline(small_run):
    """Issue 22: the trade-off gave 243.7 at the headline's mode and target against the headline's 239.9
    (12 iterations, another margin). The point is the main allocation itself now; the other points converge
    too, and mode none pays nothing for the identification it does not use."""
    p, out, a = small_run
    head = [t for t in a["tradeoff"] if t["headline"]]
    assert [(t["mode"], t["target"]) for t in head] == [("II-2", 0.99)]
    assert head[0]["cost"] == a["cost"] and head[0]["qualified_rate"] == a["verification"]["qualified_rate"]
    assert all(t["converged"] and t["convergence"] for t in a["tradeoff"])
    for t in a["tradeoff"]:
        if t["mode"] == "none":
            assert set(t["not_used"]) == {"identification.length", "identification.angle"}
            assert not set(t["tolerances"]) & set(t["not_used"])
        else:
            assert t["not_used"] == []
    assert [m["mode"] for m in a["marginal_costs"]] == ["none", "II-2"]
    assert all(m["per_point"] > 0 for m in a["marginal_costs"])
    ii2 = [t for t in a["tradeoff"] if t["mode"] == "II-2"]
    assert all(t["pareto"] for t in ii2)  # II-2 is the cheapest mode at both targets


def test_mode_none_is_charged_only_for_what_it_uses(study):
    _, inputs = rig_model(study, ["none"])
    ident = [i for i in inputs if i.name.startswith("identification.")]
    assert ident and all(i.fixed and i.cost is None for i in ident)
    _, inputs = rig_model(study, ["none", "II-2"])  # II-2 uses the identification: it is designed and bought
    assert all(not i.fixed for i in inputs if i.name.startswith("identification."))


def test_a_result_that_did_not_converge_is_not_shown(tmp_path, capsys):
    """Two iterations and no restart: the verification may well show the rate, but the verdict is NOT
    SHOWN, with the reason; --check exits 3; page 1 of the report says so."""
    import pypdf

    p = _study(tmp_path, samples=1024, verify_samples=20_000, maxiter=2, restarts=0)
    out = tmp_path / "o"
    assert main(["allocate", str(p), "-o", str(out), "--no-progress", "--no-tradeoff", "--check"]) == 3
    text = capsys.readouterr().out
    a = json.loads((out / "allocation.json").read_text(encoding="utf-8"))
    assert not a["convergence"]["converged"] and a["convergence"]["status"] == 9
    assert a["verdict"]["passed"] is False and "did not converge" in a["verdict"]["reason"]
    assert "NOT SHOWN (the optimiser did not converge" in text
    page1 = pypdf.PdfReader(out / "report.pdf").pages[0].extract_text()
    assert "NOT SHOWN" in page1 and "PASS" not in page1 and "did not converge" in " ".join(page1.split())


def test_the_report_shows_the_decision_and_its_captions_match(small_run):
    """Page 1: the warning, the convergence, the cost with its model and unit, the drawing values. The
    decision page: what to buy, the bounds and why, the constraints, the marginal cost, the Pareto
    figure. Captions: the change figure is grey and hatched (no green or red), and the contributors figure
    draws the fixed part it names."""
    import pypdf

    p, out, a = small_run
    pages = [" ".join(pg.extract_text().split()) for pg in pypdf.PdfReader(out / "report.pdf").pages]
    one = pages[0]
    for words in ("Warning.", "no requirement of the study constrains", "Convergence", "converged after",
                  "Cost model", "reciprocal, C = A + B/t", "illustrative cost units", "Drawing values", "R20"):
        assert words in one, words
    rest = " ".join(pages[1:])
    for words in ("1. Decision", "What to buy", "tighten", "loosen", "Inputs at a bound", "no requirement constrains",
                  "Constraints at the optimum", "binding", "Marginal cost of the target", "per percentage point",
                  "Cost Pareto", "main allocation"):
        assert words in rest, words
    assert "green" not in rest and "red tighter" not in rest and "light hatched bars tighten" in rest
    svg = (out / "figures" / "allocation_contributors.svg").read_text(encoding="utf-8")
    assert "fixed part (not allocated)" in svg


@pytest.mark.parametrize("table, field, words", [
    ('series = "R20"\nsteps = { um = 1.0 }', "allocation.drawing", ["not both"]),
    ('series = "R7"', "allocation.drawing.series", ["R20"]),
    ("steps = { um = 1.0 }", "allocation.drawing.steps", ["no step for the angles", "arcsec = 1.0"]),
    ("steps = { um = 1.0, mm = 0.001, arcsec = 1.0 }", "allocation.drawing", ["more than one unit for the lengths"]),
])
def test_bad_drawing_tables_name_the_field(tmp_path, capsys, table, field, words):
    p = _study(tmp_path, lambda t: t.replace('series = "R20"', table, 1))
    assert main(["allocate", str(p), "-o", str(tmp_path / "o"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err and all(w in err for w in words), err
    assert not (tmp_path / "o").exists()


def test_a_folder_without_a_convergence_record_is_not_shown(small_run, tmp_path):
    """An allocation.json written before it recorded the optimiser's convergence re-renders, but cannot read
    PASS: whether that optimiser converged is not known (the shipped one of issue 22 had not)."""
    import shutil

    import pypdf

    p, out, a = small_run
    old = tmp_path / "old"
    shutil.copytree(out, old)
    doc = json.loads((old / "allocation.json").read_text(encoding="utf-8"))
    for key in ("verdict", "convergence", "drawing", "warnings", "constraints", "marginal_costs", "cost_unit"):
        doc.pop(key)
    (old / "allocation.json").write_text(json.dumps(doc), encoding="utf-8")
    (old / "report.pdf").unlink()
    assert main(["report", str(old)]) == 0
    page1 = " ".join(pypdf.PdfReader(old / "report.pdf").pages[0].extract_text().split())
    assert page1.startswith("Zhou") and "NOT SHOWN the file does not record whether the optimiser converged" in page1
