"""Tolerance allocation on any vectorised model: least-cost tolerances that meet a requirement.

>>> from tolerance.allocation import Cost, Input, Requirement, allocate
>>> res = allocate(model, inputs, Requirement(lower=6, upper=8, rate=0.99), method="monte_carlo")  # doctest: +SKIP

Modules (imports point down this list):

* ``costs``: :class:`Cost` (reciprocal, reciprocal power, exponential, callable);
* ``inputs``: :class:`Input`, :class:`Requirement` and their checks;
* ``problem``: the validated problem (design variables, groups, fixed inputs, bounds);
* ``nonconforming``: what a NaN or inf output is (``nan_policy``);
* ``model``: calling the model (shape/NaN checks) and its linearisation;
* ``sampling``: seeds and the CRN / verification draws;
* ``criteria``: measures of a requirement (rates, smooth quantile, normal theory, margin);
* ``convergence``: :class:`Convergence`, how an optimiser stopped;
* ``linear``: worst case and RSS (closed forms, multiplier root, SLSQP on the linear problem);
* ``montecarlo``: the CRN optimiser (restarts until it converges), :func:`crn_rate`, :func:`crn_std`;
* ``binding``: why a variable ends at a bound, which constraints bind (KKT multipliers);
* ``drawing``: :class:`Drawing`, rounding to drawing values (steps, ISO 3 preferred numbers);
* ``verify``: independent Monte Carlo verification (:func:`verify`);
* ``baseline``: the uniform-scaling baseline (:func:`uniform_scaling`);
* ``result``: the frozen :class:`AllocationResult`;
* ``settings``: :class:`AllocationSettings`, the optimiser's and verification's settings;
* ``allocate``: :func:`allocate`, :func:`tradeoff`.

See ``docs/allocation.md``.
"""

from ...errors import AllocationError, InfeasibleRequirementError
from .allocate import allocate, tradeoff
from .baseline import Baseline, uniform_scaling
from .convergence import Convergence
from .costs import Cost
from .drawing import Drawing
from .inputs import Input, Requirement
from .montecarlo import crn_rate, crn_std
from .result import AllocationResult
from .settings import AllocationSettings
from .verify import OutputCheck, Verification, verify

__all__ = [
    "Cost", "Input", "Requirement", "Drawing", "allocate", "tradeoff", "uniform_scaling", "verify", "crn_rate", "crn_std",
    "AllocationResult", "AllocationSettings", "Baseline", "Convergence", "Verification", "OutputCheck", "AllocationError",
    "InfeasibleRequirementError",
]
