"""Calling the user's model: shape and finiteness checks, and the linearisation.

A model is a callable ``model(X)``: ``X`` is an (N, D) float array of input values
(nominal + deviation) in the order of the inputs, and the result is (N,) or (N, m)
(m output columns; the requirement holds for each). Internally outputs are always
(N, m). A NaN or inf output is an error, or, with ``nan_policy="nonconforming"``
(:mod:`.nonconforming`), a failed assembly; at the nominal it is always an error.
Optionally ``model.gradient(x0)`` gives the sensitivities at the nominal,
(D,) or (m, D); otherwise they are central finite differences with the step
``FD_STEP`` × each input's start tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import AllocationError, ToleranceError

__all__ = ["raised", "call_model", "evaluate", "check_output", "Linearisation", "linearise", "FD_STEP"]

FD_STEP = 1e-3  #: finite-difference step, relative to each input's start tolerance


def raised(exc: BaseException, limit: int = 300) -> str:
    """An exception of the user's code (a model, its gradient, a cost function) for a one-line message:
    ``ZeroDivisionError: division by zero``, whitespace collapsed, cut after ``limit`` characters."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text[:limit] + ("…" if len(text) > limit else "")


def call_model(model, X: np.ndarray):
    """``model(X)``; an exception the model raises is an AllocationError that names it, as one a cost
    function raises is (:mod:`.problem`). The package's own errors and MemoryError pass unchanged."""
    try:
        return model(X)
    except (ToleranceError, MemoryError):
        raise
    except Exception as exc:  # the user's function
        raise AllocationError(f"the model fails on {X.shape[0]:,} rows: {raised(exc)}") from exc


def evaluate(model, X: np.ndarray, names, *, columns: int | None = None, nan_policy: str = "raise") -> np.ndarray:
    """``model(X)`` as an (N, m) float array; AllocationError on a wrong shape, or on NaN/inf unless
    ``nan_policy`` is ``"nonconforming"`` (:mod:`.nonconforming`)."""
    return check_output(call_model(model, X), X, names, columns=columns, nan_policy=nan_policy)


def _real_array(Y, what: str) -> np.ndarray:
    """``Y`` as a float array; AllocationError if it is not numbers, or complex numbers (which a cast
    to float would silently cut to their real part)."""
    try:
        raw = np.asarray(Y)
    except (TypeError, ValueError):
        raise AllocationError(f"{what} returned {type(Y).__name__}, not an array of numbers") from None
    if np.iscomplexobj(raw):
        raise AllocationError(f"{what} returned complex numbers (dtype {raw.dtype}); return real values "
                              "(e.g. np.real(y) where the imaginary part is round-off)")
    if raw.dtype.kind not in "biuf":
        raise AllocationError(f"{what} returned {type(Y).__name__} of dtype {raw.dtype}, not an array of numbers")
    return raw.astype(float, copy=False)


def check_output(Y, X: np.ndarray, names, *, columns: int | None = None, nan_policy: str = "raise") -> np.ndarray:
    """A model's output for rows ``X`` as an (N, m) float array (see :func:`evaluate`)."""
    n = X.shape[0]
    Y = _real_array(Y, "the model")
    if Y.ndim == 1 and Y.shape[0] == n:
        Y = Y[:, None]
    elif not (Y.ndim == 2 and Y.shape[0] == n and Y.shape[1] >= 1):
        raise AllocationError(f"the model returned shape {Y.shape} for {n} rows; expected ({n},) or ({n}, m)")
    if columns is not None and Y.shape[1] != columns:
        raise AllocationError(f"the model returned {Y.shape[1]} output columns; earlier {columns}")
    if nan_policy == "nonconforming":
        return Y
    bad = ~np.isfinite(Y)
    if bad.any():
        rows = np.nonzero(bad.any(axis=1))[0]
        r = int(rows[0])
        at = ", ".join(f"{nm}={v:.6g}" for nm, v in zip(names, X[r], strict=True))
        raise AllocationError(f"the model returned NaN/inf for {rows.size} of {n} rows (first: {at})")
    return Y


@dataclass(frozen=True)
class Linearisation:
    """The model at the nominal: outputs ``y0`` (m,) and sensitivities ``A`` (m, D)."""

    y0: np.ndarray
    A: np.ndarray
    single: bool  #: the model returns (N,) (one output)
    source: str  #: "gradient" (model.gradient) or "finite differences"

    @property
    def outputs(self) -> int:
        return self.y0.shape[0]


def linearise(model, problem) -> Linearisation:
    """Evaluate the model at the nominal and its sensitivities (see the module docstring)."""
    D = problem.dim
    x0 = np.asarray(problem.nominal, dtype=float)
    grad = getattr(model, "gradient", None)
    if callable(grad):
        X = x0[None, :].copy()
    else:
        h = FD_STEP * np.asarray(problem.start)
        X = np.vstack([x0, x0 + np.diag(h), x0 - np.diag(h)])
    raw = call_model(model, X)
    single = np.ndim(raw) == 1
    Y = check_output(raw, X, problem.names, nan_policy="nonconforming")  # shape and type; finiteness below
    if not np.all(np.isfinite(Y)):
        r = int(np.nonzero(~np.all(np.isfinite(Y), axis=1))[0][0])
        where = "the nominal" if r == 0 else f"a finite-difference step about the nominal (row {r})"
        raise AllocationError(f"the model returned NaN/inf at {where}: an allocation needs a model defined at its "
                              "nominal and close to it, whatever nan_policy")
    y0 = Y[0]
    m = Y.shape[1]
    if callable(grad):
        try:
            G = grad(x0.copy())
        except (ToleranceError, MemoryError):
            raise
        except Exception as exc:  # the user's function, as the model's
            raise AllocationError(f"model.gradient fails at the nominal: {raised(exc)}") from exc
        G = _real_array(G, "model.gradient")
        if G.shape == (D,) and m == 1:
            G = G[None, :]
        if G.shape != (m, D):
            want = f"({D},)" if m == 1 else f"({m}, {D})"
            raise AllocationError(f"model.gradient returned shape {G.shape}; expected {want}")
        if not np.all(np.isfinite(G)):
            raise AllocationError("model.gradient returned NaN/inf")
        source = "gradient"
    else:
        G = ((Y[1:D + 1] - Y[D + 1:]) / (2 * h[:, None])).T
        source = "finite differences"
    y0 = np.array(y0)
    y0.setflags(write=False)
    G = np.array(G)
    G.setflags(write=False)
    return Linearisation(y0=y0, A=G, single=bool(single), source=source)
