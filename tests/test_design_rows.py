"""The one adapter from design rows to the docking engines (tolerance.simulation.design_rows), which
sensitivity (evaluate.dock_rows) and allocation (RigModel) both use: each kind of column lands where
its docstring says, on either engine."""

import numpy as np
import pytest

from tolerance.analysis.allocation.rig import rig_model
from tolerance.model.compensation import parse_mode
from tolerance.simulation.design_rows import DesignColumns, DesignDocking, dock_design_rows
from tolerance.simulation.draws import targets
from tolerance.simulation.numpy_engine import simulate_dockings
from tolerance.study.study_file import load_study

from .conftest import ROOT

MODES = tuple(parse_mode(m) for m in ("none", "II-2"))


def _docking(study, columns):
    return DesignDocking(study.rig, study.scenario, MODES, study.compensation, study.options, columns)


def _same(a, b):
    for m in MODES:
        for x, y in zip(a[m.name], b[m.name], strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_each_kind_of_column_lands_where_the_engine_expects_it(paper_study, engine):
    """Static (added to the rig's or replacing it), joint motion, drive source and fixed-part
    columns, against the engine called by hand with the arrays the docstring describes."""
    st, rig = paper_study, paper_study.rig
    rng = np.random.default_rng(3)
    n, idx, joint = 40, int(rig.chain.static_indices[4]), 2
    x = np.column_stack([rng.normal(0, 1e-3, n), rng.normal(0, 1e-3, n), rng.normal(0, 1e-2, n)])
    sigma = np.array(st.scenario.pose_sigma)
    z = np.zeros((n, 6))
    z[:, 1] = x[:, 2] / sigma[1]
    dq = np.zeros((n, rig.chain.n_links))
    dq[:, joint] = x[:, 1]
    for known in ("rig", "inputs"):
        cols = DesignColumns(static=((0, idx),), known=known, joints=((1, joint),), fixed_part=((2, 1),))
        got = dock_design_rows(_docking(st, cols), x, engine=engine, threads=1)
        static = np.broadcast_to(rig.static_errors, (n, rig.chain.n_params)).copy()
        if known == "rig":
            static[:, idx] += x[:, 0]
            kw = {"known": None}
        else:
            static[:, idx] = x[:, 0]
            kw = {"known": st.compensation.known_static(rig, static)}
        want = simulate_dockings(rig, st.scenario, MODES, st.compensation, st.options, targets(rig, st.scenario, z),
                                 dq, static=static, **kw)
        if engine == "numpy":
            _same(got, want)
        else:  # the engines agree as the Monte Carlo's do (methods §6.5)
            for m in MODES:
                np.testing.assert_allclose(got[m.name][0], want[m.name][0], rtol=0, atol=1e-12)


def test_drive_columns_go_through_G_and_identification_onto_what_is_known(paper_study):
    st, rig = paper_study, paper_study.rig
    rng = np.random.default_rng(4)
    n, idx = 30, int(rig.chain.static_indices[0])
    x = rng.normal(0, 1e-3, (n, 3))
    cols = DesignColumns(static=((0, idx),), base="nominal", identification=((1, idx),), sources=((2, 0),))
    got = dock_design_rows(_docking(st, cols), x, engine="numpy")
    static = np.zeros((n, rig.chain.n_params))
    static[:, idx] = x[:, 0]
    dev = np.zeros_like(static)
    dev[:, idx] = x[:, 1]
    s = np.zeros((n, len(rig.drives.sources)))
    s[:, 0] = x[:, 2]
    tT = np.repeat(targets(rig, st.scenario, np.zeros((1, 6))), n, axis=0)
    want = simulate_dockings(rig, st.scenario, MODES, st.compensation, st.options, tT, s @ rig.drives.G.T,
                             static=static, known=st.compensation.known_static(rig, static + dev))
    _same(got, want)


def test_rows_at_the_nominal_pose_are_rows_of_zero_normals(paper_study):
    """Without fixed-part columns the adapter docks n copies of one target: the same bits as a
    fixed-part column of zeros."""
    x = np.zeros((25, 1))
    a = dock_design_rows(_docking(paper_study, DesignColumns()), x, engine="numpy", pose=True)
    b = dock_design_rows(_docking(paper_study, DesignColumns(fixed_part=((0, 3),))), x, engine="numpy", pose=True)
    _same(a, b)


def test_identification_needs_the_rows_known():
    with pytest.raises(ValueError, match="identification"):
        DesignColumns(known="rig", identification=())
    with pytest.raises(ValueError, match="known"):
        DesignColumns(known="all")


def test_the_allocation_model_docks_through_the_adapter():
    """RigModel's columns (static about the nominal geometry, identification, drives, fixed part)
    are the adapter's: the model equals dock_design_rows on its own docking()."""
    study = load_study(ROOT / "studies" / "zhou2022-allocation.toml")
    model, inputs = rig_model(study, ["II-2"], engine="numpy")
    rng = np.random.default_rng(5)
    X = np.column_stack([rng.normal(0, i.tolerance / 3, 20) for i in inputs])
    kinds = {s.kind for s in model.slots}
    assert kinds == {"static", "drive", "identification", "fixed_part"}
    res = dock_design_rows(model.docking(), X, engine="numpy")
    np.testing.assert_array_equal(model(X)[:, 0], res["II-2"][0])
