"""Dock rotors whose errors are given, one design row each, as the Monte Carlo docks a drawn rotor.

The Monte Carlo draws each rotor's errors (:mod:`.draws`). A sensitivity design (methods §8.2)
and the allocation's docking model (§10.2) give them instead, as the columns of a matrix
``X`` ``(n, D)``. :class:`DesignColumns` says where each column goes (a static D-H error, the
compensator's identification error, a joint's or a drive source's motion error, a fixed-part
pose offset) and :func:`dock_design_rows` turns the rows into the engines' inputs and docks
them with the engine the Monte Carlo uses (:func:`~.engines.select_engine`). A row's numbers
depend on that row alone, not on the other rows, the engine's threads or the job it is in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.compensation import Compensation
from ..model.rig import Rig
from ..model.scenario import ModelOptions, Scenario
from .draws import targets
from .engines import numba_threads, select_engine

__all__ = ["DesignColumns", "DesignDocking", "dock_design_rows"]

Pairs = tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class DesignColumns:
    """Where the columns of a design go: ``(column, index)`` pairs per kind of error.

    * ``static``: static-error index 0..5n−1. With ``known="inputs"`` the column *is* that static
      error and the compensator knows it; with ``known="rig"`` it is an unidentified deviation
      added to the rig's value, and the compensator knows only the rig's values.
    * ``base``: the static errors a row starts from: ``"rig"`` (the rig file's) or ``"nominal"``
      (none, the nominal geometry).
    * ``identification`` (``known="inputs"`` only): static-error index of the compensator's
      error in knowing that static error; None: identification is not modelled (it knows the
      static errors exactly), a tuple (even empty): it knows the static errors plus these columns.
    * ``joints``: joint index of a joint motion error; ``sources``: drive source of a drive's
      motion error, mapped to the joints by the rig's ``G`` (Δq = G·s).
    * ``fixed_part``: axis 0..5 (:data:`~tolerance.quantities.FIXED_PART_AXES`) of a fixed-part
      pose offset (mm or rad).
    """

    static: Pairs = ()
    known: str = "inputs"
    base: str = "rig"
    identification: Pairs | None = None
    joints: Pairs = ()
    sources: Pairs = ()
    fixed_part: Pairs = ()

    def __post_init__(self):
        if self.known not in ("inputs", "rig"):
            raise ValueError(f'known must be "inputs" or "rig"; got {self.known!r}')
        if self.base not in ("rig", "nominal"):
            raise ValueError(f'base must be "rig" or "nominal"; got {self.base!r}')
        if self.identification is not None and self.known != "inputs":
            raise ValueError('identification errors need known="inputs" (the compensator knows the rows\' errors)')


@dataclass(frozen=True, eq=False)
class DesignDocking:
    """The docking model a design's rows go through: rig, task, modes, compensation, options and
    the :class:`DesignColumns` of the design (small and picklable: one object for every job)."""

    rig: Rig
    scenario: Scenario
    modes: tuple
    comp: Compensation
    options: ModelOptions
    columns: DesignColumns


def _static(d: DesignDocking, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """``(static, known)`` of the rows: the true static errors ``(n, 5n)`` and what the
    compensator knows (None: the rig's, the engines' default)."""
    rig, cols = d.rig, d.columns
    n, p = x.shape[0], rig.chain.n_params
    static = np.broadcast_to(rig.static_errors, (n, p)).copy() if cols.base == "rig" else np.zeros((n, p))
    for j, idx in cols.static:
        if cols.known == "inputs":
            static[:, idx] = x[:, j]  # the input is the (identified) static error
        else:
            static[:, idx] += x[:, j]  # the input is an unidentified deviation from the rig's value
    if cols.known == "rig":
        return static, None
    if cols.identification is None:
        return static, d.comp.known_static(rig, static)
    dev = np.zeros((n, p))
    for j, idx in cols.identification:
        dev[:, idx] = x[:, j]
    return static, d.comp.known_static(rig, static + dev)


def _motion(d: DesignDocking, x: np.ndarray) -> np.ndarray:
    """Joint motion errors ``(n, joints)`` of the rows."""
    rig, cols = d.rig, d.columns
    n = x.shape[0]
    if cols.sources:
        s = np.zeros((n, len(rig.drives.sources)))
        for j, k in cols.sources:
            s[:, k] = x[:, j]
        dq = s @ rig.drives.G.T
    else:
        dq = np.zeros((n, rig.chain.n_links))
    for j, idx in cols.joints:
        dq[:, idx] = x[:, j]
    return dq


def _targets(d: DesignDocking, x: np.ndarray) -> np.ndarray:
    """Target poses ``(n, 4, 4)`` of the rows, their fixed-part offsets as pose normals."""
    n = x.shape[0]
    if not d.columns.fixed_part:  # the nominal pose: one target, the same bits as n rows of zero normals
        return np.repeat(targets(d.rig, d.scenario, np.zeros((1, 6))), n, axis=0)  # owned and writable
    sigma = np.array(d.scenario.pose_sigma)
    z_pose = np.zeros((n, 6))
    for j, idx in d.columns.fixed_part:
        z_pose[:, idx] = x[:, j] / sigma[idx]
    return targets(d.rig, d.scenario, z_pose)


def dock_design_rows(d: DesignDocking, x, *, engine: str = "auto", threads: int | None = None,
                     pose: bool = False) -> dict:
    """Dock the rows ``x`` ``(n, D)``: the engine's ``{mode: (max(Δ), σ(Δ), in_limits[, pose])}``.

    ``engine`` as for the Monte Carlo (``auto``, ``numpy``, ``numba``); ``threads`` of the compiled
    kernel: 1 its serial loop, None its parallel loop on the current thread count, k > 1 on k
    threads (never changes the numbers); ``pose`` adds the pose-error components ``(n, 3)``.
    """
    x = np.asarray(x, dtype=float)
    static, known = _static(d, x)
    dq = _motion(d, x)
    tT = _targets(d, x)
    fn, used = select_engine(d.options, engine, d.rig)
    args = (d.rig, d.scenario, d.modes, d.comp, d.options, tT, dq)
    kw = {"static": static, "known": known, "pose": pose}
    if used != "numba" or threads == 1:
        return fn(*args, **kw)
    if threads is None:
        return fn(*args, parallel=True, **kw)
    with numba_threads(threads):
        return fn(*args, parallel=True, **kw)
