"""Whether an optimiser reached its optimum: the :class:`Convergence` record of an allocation.

An allocation is least-cost only if its optimiser converged, so every :class:`~.result.AllocationResult`
says how its solver stopped, in one frozen record (``allocation.json``'s ``convergence``):

* ``converged``: the solver reached its optimum within its tolerance;
* ``criterion``: which rule said so: ``"closed form"``, ``"multiplier root"`` and ``"bounds"``
  (the linear methods' exact answers), ``"slsqp"`` (SciPy's own test), ``"settled"`` (the Monte
  Carlo optimiser's cheapest feasible point improved by less than ``SETTLE_COST`` over
  ``SETTLE_ITERATIONS`` iterations, its last iterate within ``SETTLE_BAND`` of the constraint) or
  ``"stalled"`` (its iterates stopped moving); ``""`` when it did not converge;
* ``status`` and ``message``: SciPy's exit mode and text of the last run (None/"" for the closed forms);
* ``iterations`` over every run, and ``restarts``: the runs after the first, each from the best point
  so far (:attr:`~.settings.AllocationSettings.restarts`);
* ``violation``: how far the iterate the result comes from lay outside the constraint (0 inside), and
  ``feasibility_step``: the log-factor its free design tolerances were scaled by to meet it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Convergence", "SETTLE_ITERATIONS", "SETTLE_COST", "SETTLE_BAND", "EXACT"]

#: The Monte Carlo optimiser has settled when, over this many iterations, ...
SETTLE_ITERATIONS = 10
#: ... its cheapest feasible point improved by less than this fraction, and its last iterate lies ...
SETTLE_COST = 1e-4
#: ... within this of the CRN constraint (|g|: normalised exceedance quantile, or 1 − s/s*).
SETTLE_BAND = 1e-3
#: The linear methods' solvers whose answer is exact (no iterations to converge).
EXACT = ("bounds", "closed form", "multiplier root")


@dataclass(frozen=True)
class Convergence:
    """How the optimiser of an allocation stopped (see the module docstring)."""

    converged: bool
    criterion: str
    status: int | None
    message: str
    iterations: int
    restarts: int = 0
    violation: float = 0.0
    feasibility_step: float = 0.0

    @classmethod
    def exact(cls, solver: str, iterations: int) -> Convergence:
        """The record of a linear method's closed-form answer."""
        return cls(converged=True, criterion=solver, status=None, message="", iterations=int(iterations))

    def describe(self) -> str:
        """One line: converged or not, by which rule, after how many iterations."""
        runs = "" if not self.restarts else f", {self.restarts} restart{'s' if self.restarts > 1 else ''} from the best point"
        if self.criterion in EXACT:
            head = f"converged: {self.criterion} (exact)"
        elif self.converged:
            rule = {"slsqp": "SLSQP's own test", "stalled": "the iterates stalled",
                    "settled": f"the cost improved by less than {100 * SETTLE_COST:g} % over the last {SETTLE_ITERATIONS}"}
            head = f"converged after {self.iterations} iterations{runs}: {rule.get(self.criterion, self.criterion)}"
        else:
            head = f"NOT converged after {self.iterations} iterations{runs}: {self.message or 'no convergence test met'}"
        if self.violation > 0:
            head += (f"; the iterate lay {self.violation:.2g} outside the constraint, its free tolerances scaled by "
                     f"exp({self.feasibility_step:.3g}) onto it")
        return head

    def short(self) -> str:
        """A few words: ``converged after 51 iterations (1 restart)`` or ``NOT converged …``."""
        if self.criterion in EXACT:
            return f"converged ({self.criterion})"
        runs = "" if not self.restarts else f" ({self.restarts} restart{'s' if self.restarts > 1 else ''})"
        return f"{'converged' if self.converged else 'NOT converged'} after {self.iterations} iterations{runs}"

    def to_dict(self) -> dict:
        return {"converged": self.converged, "criterion": self.criterion, "status": self.status,
                "message": self.message, "iterations": self.iterations, "restarts": self.restarts,
                "violation": self.violation, "feasibility_step": self.feasibility_step}
