"""One allocation of the rig: the CRN optimiser on the linear-pose surrogate, checked on the docking model
(methods §10.3), or on the docking model itself (``optimiser = "engine"``).

:func:`optimise_rig` is what the main allocation and every trade-off point run: the generic
:func:`~.allocate.allocate` on the surrogate (with its restarts until it converges, its rounding to
drawing values and its bound analysis), then the docking model on the same CRN draws; when the
docking model falls short of what the surrogate promised, the surrogate's target is raised by the
shortfall and the allocation repeated from where the last one ended, at most :data:`CORRECTIONS`
times.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from .allocate import allocate
from .montecarlo import crn_rate
from .result import AllocationResult
from .rig import linear_pose_surrogate
from .settings import AllocationSettings

__all__ = ["RigSearch", "optimise_rig", "optimum", "CORRECTIONS"]

#: Surrogate corrections at most (each repeats the surrogate allocation at a stricter target).
CORRECTIONS = 3


@dataclass(frozen=True)
class RigSearch:
    """How one rig allocation searches: the optimiser (``"surrogate"`` or ``"engine"``), the method,
    the CRN dockings and seed, the verification size the margin is set for, SLSQP's iterations per
    run and restarts, where it starts (``"upper"`` or a warm start {design variable: tolerance}),
    the drawing values (:func:`~.rig.rig_drawing`) and whether to compute the baseline."""

    optimiser: str
    method: str
    samples: int
    seed: int
    verify_samples: int
    maxiter: int
    restarts: int
    start: object = "upper"
    drawing: dict | None = None
    baseline: bool = False

    def settings(self) -> AllocationSettings:
        return AllocationSettings(maxiter=self.maxiter, restarts=self.restarts, start=self.start,
                                  baseline=self.baseline, on_infeasible="return", drawing=self.drawing)


def optimum(result: AllocationResult) -> tuple:
    """The optimiser's solution before rounding, {design variable: tolerance} as pairs (the generic engine's
    names): a warm start for another allocation."""
    if result.drawing is not None:
        return tuple(zip(result.drawing.names, result.drawing.before, strict=True))
    names = {}
    for inp, role, value in zip(result.inputs, result.roles, result.values, strict=True):
        if role != "fixed":
            names.setdefault(inp.group or inp.name, value)
    return tuple(names.items())


def optimise_rig(model, inputs, requirement, search: RigSearch) -> tuple[AllocationResult, tuple, object, float]:
    """``(result, corrections, surrogate, seconds to build it)``: the allocation on the surrogate (with its
    corrections) or on the engine (no surrogate: ``()``, None, 0)."""
    settings = search.settings()
    sizes = {"samples": search.samples, "seed": search.seed, "verify": False, "verify_samples": search.verify_samples}
    if search.optimiser == "engine":
        return allocate(model, inputs, requirement, search.method, settings=settings, **sizes), (), None, 0.0
    t0 = time.perf_counter()
    surrogate = linear_pose_surrogate(model, inputs)
    build = time.perf_counter() - t0
    corrections = []
    req, res, used = requirement, None, requirement  # used: the target that produced res
    for _ in range(CORRECTIONS + 1):
        r = allocate(surrogate, inputs, req, search.method, settings=settings, **sizes)
        if res is not None and not r.feasible:
            break  # a raised target out of reach: keep the last feasible allocation
        res, used = r, req
        if not r.feasible or search.method != "monte_carlo":
            break
        s_rate = float(np.min(crn_rate(surrogate, inputs, req, r.tolerances, samples=search.samples,
                                       seed=search.seed)))
        e_rate = float(np.min(crn_rate(model, inputs, req, r.tolerances, samples=search.samples, seed=search.seed)))
        corrections.append((req.rate, s_rate, e_rate))
        if e_rate >= s_rate - 0.5 / search.samples:  # the engine meets what the surrogate promised (to one row)
            break
        new = min(1.0 - 0.5 / search.samples, req.rate + (s_rate - e_rate))
        if new <= req.rate:
            break
        req = req.with_target(new)
        settings = dataclasses.replace(settings, start=optimum(r))  # the next pass starts where this one ended
    if used is not requirement:
        res = dataclasses.replace(res, requirement=requirement,
                                  notes=res.notes + (f"surrogate target raised to {used.rate:.6g} so that the docking "
                                                     "model meets the requirement on the CRN draws",))
    return res, tuple(corrections), surrogate, build
