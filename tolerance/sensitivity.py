"""Global sensitivity of the docking gaps to the D-H parameter errors (Sobol, Morris).

A sensitivity study is a study file with a ``[sensitivity]`` table
(``docs/sensitivity.md``). Each input is one of the rig's 30 parameter errors (24
static, 6 motion) — or, optionally, one of the six fixed-part pose offsets — with a
distribution derived from its tolerance ±t. SALib makes the design on the unit
hypercube; :meth:`Input.ppf` maps each column to the input's distribution; the
design's rows are docked by the same vectorised engine as the Monte Carlo
(:func:`tolerance.simulation.simulate_dockings`, one row = one rotor); SALib
estimates the indices.

Model evaluation per row: the static errors not listed as inputs keep the rig's
values (× the study's static_scale); motion errors not listed are zero; the
fixed-part pose is nominal unless ``fixed_part = "inputs"``. With
``known_static = "inputs"`` (default) each static input *is* that static error and
the compensator knows it (the premise of the Monte Carlo: the static errors are
identified); with ``"rig"`` each static input is an unidentified deviation added to
the rig file's value, and the compensator knows only the rig file's values.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import _schema
from .compensation import parse_mode
from .errors import StudyFileError
from .kinematics import PARAMETERS
from .simulation import simulate_dockings, targets
from .study import Study, load_study

__all__ = [
    "Input",
    "OUTPUTS",
    "SensitivitySetup",
    "SensitivityResult",
    "resolve_inputs",
    "setup",
    "evaluate",
    "linear_contributions",
    "run_sensitivity",
]

#: Quantities of interest: key → (label, unit of the internal value, display unit, factor).
OUTPUTS = {
    "max_gap": ("max(Δ)", "mm", "mm", 1.0),
    "std_gap": ("σ(Δ)", "mm", "mm", 1.0),
    "pass": ("pass indicator (max(Δ) ≤ threshold)", "", "", 1.0),
    "axial": ("axial pose error dz", "mm", "µm", 1e3),
    "tilt_x": ("tilt about x", "rad", "µrad", 1e6),
    "tilt_y": ("tilt about y", "rad", "µrad", 1e6),
}
def output_label(key: str) -> str:
    """Short label of an output for tables and figure titles (``pass indicator``, ``max(Δ)`` …)."""
    return "pass indicator" if key == "pass" else OUTPUTS[key][0]


#: Outputs that are smooth in the inputs; the linear (RSS) contribution applies to them.
LINEAR_OUTPUTS = ("axial", "tilt_x", "tilt_y")
_FIXED_PART = ("x", "y", "z", "alpha", "beta", "gamma")
_ROW_CHUNK = 16384
_LINK_RE = re.compile(r"^link([1-9][0-9]*)\.d([a-z]+)$")


# --------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class Input:
    """One uncertain input: a parameter error (or fixed-part offset) and its distribution.

    ``tolerance`` is ±t in internal units (mm or rad). Distributions:
    ``uniform`` on [−t, t]; ``normal`` with σ = t/k; ``truncnorm`` with σ = t/k cut
    at ±t; ``triangular`` symmetric on [−t, t].
    """

    name: str  #: canonical: ``link3.dtheta`` or ``fixed_part.x``
    alias: str  #: the mechanism's name: ``beta`` (its motion error), ``Z.da``, ``fixed_part.x``
    kind: str  #: ``static``, ``motion`` or ``fixed_part``
    index: int  #: parameter index 0..5n−1, joint index (motion) or pose index (fixed_part)
    distribution: str
    tolerance: float
    k: float
    unit: str  #: unit the tolerance was given in (for display)

    @property
    def std(self) -> float:
        """Standard deviation of the input (internal units)."""
        t = self.tolerance
        if self.distribution == "uniform":
            return t / math.sqrt(3.0)
        if self.distribution == "triangular":
            return t / math.sqrt(6.0)
        if self.distribution == "normal":
            return t / self.k
        from scipy import stats

        return float(stats.truncnorm(-self.k, self.k, scale=t / self.k).std())

    def ppf(self, u, *, bounded: bool = False):
        """Quantile function: unit-hypercube column ``u`` → input values.

        ``bounded`` (Morris): a normal input's levels span its tolerance band
        [Φ(−k), Φ(k)] instead of the open unit interval, so the grid's 0 and 1 map to
        ∓t rather than ∓∞.
        """
        from scipy import stats

        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        t = self.tolerance
        if self.distribution == "uniform":
            return -t + 2.0 * t * u
        if self.distribution == "triangular":
            return stats.triang(c=0.5, loc=-t, scale=2.0 * t).ppf(u)
        if self.distribution == "truncnorm":
            return stats.truncnorm(-self.k, self.k, scale=t / self.k).ppf(u)
        sigma = t / self.k
        if bounded:  # symmetric in u, so both ends map to exactly ∓t even for large k
            lo = stats.norm.cdf(-self.k)
            w = np.minimum(u, 1.0 - u)
            z = stats.norm.ppf(lo + (1.0 - 2.0 * lo) * w)
            return sigma * np.where(u <= 0.5, z, -z)
        tiny = np.finfo(float).eps
        return sigma * stats.norm.ppf(np.clip(u, tiny, 1.0 - tiny))

    def describe(self) -> str:
        factor = _schema.UNITS[self.unit][1]
        t = self.tolerance / factor
        u = {"arcsec": "″", "um": "µm", "urad": "µrad", "deg": "°"}.get(self.unit, f" {self.unit}")
        sep = "" if u in ("″", "°") else ""
        shape = {"uniform": "uniform", "triangular": "triangular", "normal": f"normal, t = {self.k:g}σ",
                 "truncnorm": f"truncated normal, t = {self.k:g}σ"}[self.distribution]
        return f"±{t:.4g}{sep}{u} ({shape})"


def _parse_parameter(name: str, rig) -> tuple[str, str, str, int]:
    """Parameter name → (canonical name, alias, kind, index); ValueError if unknown."""
    n = rig.chain.n_links
    slots = rig.chain.joint_slots
    m = _LINK_RE.match(name)
    if m:
        link, param = int(m.group(1)) - 1, m.group(2)
        if not 0 <= link < n:
            raise ValueError(f"rig {rig.name!r} has links 1..{n}")
    elif "." in name and name.split(".", 1)[0] in rig.joint_names:
        joint, p = name.split(".", 1)
        link, param = rig.joint_index(joint), p[1:] if p.startswith("d") else ""
    elif name in rig.joint_names:
        link = rig.joint_index(name)
        param = PARAMETERS[slots[link]]
    else:
        raise ValueError(
            "unknown parameter; write link<i>.d<param> (i = 1.."
            f"{n}, param one of {', '.join(PARAMETERS)}), <joint>.d<param> or a joint name for its "
            f"motion error (joints: {', '.join(rig.joint_names)})"
        )
    if param not in PARAMETERS:
        raise ValueError(f"unknown parameter; the D-H parameters are d{', d'.join(PARAMETERS)}")
    slot = PARAMETERS.index(param)
    canonical = f"link{link + 1}.d{param}"
    joint = rig.joint_names[link]
    if slot == slots[link]:
        return canonical, joint, "motion", link
    return canonical, f"{joint}.d{param}", "static", link * 5 + slot


def resolve_inputs(study: Study, spec=None) -> list[Input]:
    """The inputs of the study's ``[sensitivity]`` table, validated against its rig."""
    spec = spec or study.sensitivity
    where = Path(study.path or "<study>")
    rig = study.rig
    out: list[Input] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(spec.inputs):
        fpath = f"sensitivity.inputs[{i}]"
        try:
            name, alias, kind, index = _parse_parameter(item.parameter, rig)
        except ValueError as exc:
            raise StudyFileError(where, f"{fpath}.parameter", f'{exc}; got "{item.parameter}"') from None
        if name in seen:
            raise StudyFileError(
                where, f"{fpath}.parameter",
                f'{name} is already input {seen[name]} (sensitivity.inputs[{seen[name]}]); got "{item.parameter}"',
            )
        seen[name] = i
        try:
            value, unit = item.tolerance()
        except ValueError as exc:
            raise StudyFileError(where, fpath, str(exc)) from None
        param = name.split(".d", 1)[1]
        want = "length" if param in ("d", "a") else "angle"
        try:
            tol = _schema.to_internal(value, unit, want, f"tolerance_{unit}")
        except ValueError:
            raise StudyFileError(
                where, f"{fpath}.tolerance_{unit}",
                f"{name} is a{'n' if want == 'angle' else ''} {want} error; give its tolerance in "
                f"{'mm or um' if want == 'length' else 'arcsec, deg, urad or rad'}; got {value}",
            ) from None
        out.append(Input(
            name=name, alias=alias, kind=kind, index=index,
            distribution=item.distribution or spec.distribution,
            tolerance=tol, k=item.k if item.k is not None else spec.k, unit=unit,
        ))
    if spec.fixed_part == "inputs":
        sc = study.scenario
        sig = [sc.sigma_position] * 3 + [sc.sigma_tilt] * 2 + [sc.sigma_roll]
        for j, (axis, s) in enumerate(zip(_FIXED_PART, sig, strict=True)):
            if s > 0:
                unit = "mm" if j < 3 else "deg"
                out.append(Input(f"fixed_part.{axis}", f"fixed_part.{axis}", "fixed_part", j, "normal", 3.0 * s, 3.0, unit))
    return out


# --------------------------------------------------------------------------- setup


@dataclass(frozen=True)
class SensitivitySetup:
    """Everything a sensitivity run needs, resolved and validated."""

    study: Study
    method: str
    modes: tuple
    outputs: tuple[str, ...]
    inputs: tuple[Input, ...]
    samples: int  #: Sobol: base samples N (power of two); Morris: trajectories r
    second_order: bool
    bootstrap: int
    confidence: float
    fixed_part: str
    known_static: str
    levels: int
    seed: int
    seed_source: str

    @property
    def problem(self) -> dict:
        """SALib's problem on the unit hypercube (inputs mapped by :meth:`Input.ppf`)."""
        return {
            "num_vars": len(self.inputs),
            "names": [i.name for i in self.inputs],
            "bounds": [[0.0, 1.0]] * len(self.inputs),
        }

    @property
    def rows(self) -> int:
        d = len(self.inputs)
        if self.method == "sobol":
            return self.samples * (2 * d + 2 if self.second_order else d + 2)
        return self.samples * (d + 1)


def setup(study, *, method: str | None = None, samples: int | None = None, seed: int | None = None) -> SensitivitySetup:
    """Validate a study's ``[sensitivity]`` table (with command-line overrides)."""
    import secrets

    if isinstance(study, (str, Path)):
        study = load_study(study)
    where = Path(study.path or "<study>")
    spec = study.sensitivity
    if spec is None:
        raise StudyFileError(where, "sensitivity", "the study has no [sensitivity] table; see docs/sensitivity.md")
    method = method or spec.method
    if method not in ("sobol", "morris"):
        raise StudyFileError(where, "sensitivity.method", f'must be "sobol" or "morris"; got "{method}"')
    key = "samples" if method == "sobol" else "morris_trajectories"
    n = int(samples if samples is not None else (spec.samples if method == "sobol" else spec.morris_trajectories))
    src = "--samples" if samples is not None else f"sensitivity.{key}"
    if method == "sobol" and (n < 2 or n & (n - 1)):
        raise StudyFileError(
            where, src, f"Sobol sampling needs a power of two (e.g. {2 ** max(1, round(math.log2(max(n, 2))))}); got {n}"
        )
    if method == "sobol" and n < 16:
        raise StudyFileError(where, src, f"must be at least 16 base samples for Sobol indices; got {n}")
    if method == "morris" and n < 2:
        raise StudyFileError(where, src, f"Morris needs at least 2 trajectories; got {n}")
    if method == "morris" and spec.morris_levels % 2:
        raise StudyFileError(where, "sensitivity.morris_levels", f"must be even (Morris grid); got {spec.morris_levels}")
    inputs = resolve_inputs(study, spec)
    if len(inputs) < 2:
        raise StudyFileError(where, "sensitivity.inputs", f"needs at least 2 inputs; got {len(inputs)}")
    if seed is not None:
        seed_source = "override"
    elif spec.seed is not None:
        seed, seed_source = spec.seed, "sensitivity.seed"
    elif study.seed is not None:
        seed, seed_source = study.seed, "study.seed"
    else:
        seed, seed_source = secrets.randbits(63), "drawn"
    return SensitivitySetup(
        study=study, method=method, modes=tuple(parse_mode(m) for m in spec.modes), outputs=tuple(spec.outputs),
        inputs=tuple(inputs), samples=n, second_order=spec.second_order, bootstrap=spec.bootstrap,
        confidence=spec.confidence, fixed_part=spec.fixed_part, known_static=spec.known_static,
        levels=spec.morris_levels, seed=int(seed), seed_source=seed_source,
    )


# --------------------------------------------------------------------------- model


def evaluate(su: SensitivitySetup, X, *, progress=None) -> dict:
    """Dock every row of the design ``X`` ``(N, D)`` (input values, internal units).

    Returns ``{mode: {output: (N,)}}``; rows are processed in chunks of
    :data:`_ROW_CHUNK` (memory bound), each exactly as the Monte Carlo docks a rotor.
    """
    study = su.study
    rig, chain = study.rig, study.rig.chain
    X = np.asarray(X, dtype=float)
    N = X.shape[0]
    out = {m.name: {o: np.empty(N) for o in su.outputs} for m in su.modes}
    outside = {m.name: 0 for m in su.modes}
    static_cols = [(j, i.index) for j, i in enumerate(su.inputs) if i.kind == "static"]
    motion_cols = [(j, i.index) for j, i in enumerate(su.inputs) if i.kind == "motion"]
    pose_cols = [(j, i.index) for j, i in enumerate(su.inputs) if i.kind == "fixed_part"]
    sc = study.scenario
    pose_sigma = np.array([sc.sigma_position] * 3 + [sc.sigma_tilt] * 2 + [sc.sigma_roll])
    comp = study.compensation
    for lo in range(0, N, _ROW_CHUNK):
        x = X[lo : lo + _ROW_CHUNK]
        n = x.shape[0]
        static = np.broadcast_to(rig.static_errors, (n, chain.n_params)).copy()
        for j, idx in static_cols:
            if su.known_static == "inputs":
                static[:, idx] = x[:, j]  # the input is the (identified) static error
            else:
                static[:, idx] += x[:, j]  # the input is an unidentified deviation from the rig's value
        dq = np.zeros((n, chain.n_links))
        for j, idx in motion_cols:
            dq[:, idx] = x[:, j]
        z_pose = np.zeros((n, 6))
        for j, idx in pose_cols:
            z_pose[:, idx] = x[:, j] / pose_sigma[idx]
        tT = targets(rig, sc, z_pose)
        known = comp.known_static(rig, static) if su.known_static == "inputs" else None
        res = simulate_dockings(rig, sc, su.modes, comp, study.options, tT, dq, static=static, known=known, pose=True)
        for m in su.modes:
            mx, sd, ok, pose = res[m.name]
            outside[m.name] += int(n - np.count_nonzero(ok))
            values = {"max_gap": mx, "std_gap": sd, "pass": (mx <= study.threshold).astype(float),
                      "axial": pose[:, 0], "tilt_x": pose[:, 1], "tilt_y": pose[:, 2]}
            for o in su.outputs:
                out[m.name][o][lo : lo + n] = values[o]
        if progress is not None:
            progress(n)
    for m in su.modes:
        out[m.name]["_outside_limits"] = outside[m.name]
    return out


def linear_contributions(su: SensitivitySetup) -> dict:
    """First-order (RSS) variance shares: ``share_i = (g_i σ_i)² / Σ_j (g_j σ_j)²``.

    ``g_i`` is the derivative of the output with respect to input ``i`` at the
    nominal point (all inputs zero), by central differences of the same model with
    step ±σ_i (exact for a linear output, a secant over ±1σ otherwise). Only for the
    smooth outputs :data:`LINEAR_OUTPUTS`; max(Δ), σ(Δ) and the pass indicator are
    not linear in the errors (they have a kink at zero error).
    Returns ``{mode: {output: {"gradient": (D,), "sigma": (D,), "share": (D,), "rss": float}}}``.
    """
    outs = [o for o in su.outputs if o in LINEAR_OUTPUTS]
    if not outs:
        return {}
    d = len(su.inputs)
    sig = np.array([i.std for i in su.inputs])
    X = np.zeros((2 * d, d))
    X[np.arange(d), np.arange(d)] = sig
    X[d + np.arange(d), np.arange(d)] = -sig
    sub = replace(su, outputs=tuple(outs))
    Y = evaluate(sub, X)
    res = {}
    for m in su.modes:
        res[m.name] = {}
        for o in outs:
            y = Y[m.name][o]
            g = (y[:d] - y[d:]) / (2.0 * sig)
            c = (g * sig) ** 2
            total = c.sum()
            res[m.name][o] = {
                "gradient": g, "sigma": sig, "share": c / total if total > 0 else np.full(d, np.nan),
                "rss": float(np.sqrt(total)),
            }
    return res


# --------------------------------------------------------------------------- analysis


def salib_seed(seed: int) -> int:
    """The seed handed to SALib: derived from the study seed and never 0 (SALib 1.6's
    Sobol analysis treats a seed of 0 as "no seed" and bootstraps unseeded)."""
    return int(np.random.SeedSequence(int(seed)).generate_state(1, np.uint32)[0]) | 1


def _first_order_rows(n_base: int, d: int) -> np.ndarray:
    """Rows of a second-order Saltelli design that form the first-order design of its
    first ``n_base`` base samples (per base sample: A, AB_1..AB_D, B; BA dropped)."""
    step = 2 * d + 2
    per = np.r_[0 : d + 1, step - 1]
    return (np.arange(n_base)[:, None] * step + per).ravel()


def _index_note(value: float, conf: float) -> str:
    if not np.isfinite(value):
        return "undefined"
    if abs(value) < 1e-9 and abs(conf) < 1e-9:  # an input without effect: rounding noise around 0
        return ""
    if value < 0:
        return "negative, interval covers 0 (≈ 0)" if value + conf >= 0 else "negative, interval excludes 0 (N too small?)"
    return ""


def _sobol_one(args):
    """Analyse one output (top level, so a worker process can run it)."""
    problem, y, second_order, bootstrap, confidence, seed, n_base = args
    import warnings

    from SALib.analyze import sobol as sobol_analyze

    d = problem["num_vars"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        si = sobol_analyze.analyze(problem, y, calc_second_order=second_order, num_resamples=bootstrap,
                                   conf_level=confidence, seed=seed)
        conv = []
        for frac in (8, 4, 2, 1):
            nb = n_base // frac
            if nb < 2:
                continue
            rows = _first_order_rows(nb, d) if second_order else np.arange(nb * (d + 2))
            c = sobol_analyze.analyze(problem, y[rows], calc_second_order=False, num_resamples=bootstrap,
                                      conf_level=confidence, seed=seed)
            conv.append({"N": nb, "rows": int(rows.size), "S1": c["S1"], "S1_conf": c["S1_conf"],
                         "ST": c["ST"], "ST_conf": c["ST_conf"]})
    notes = sorted({str(w.message) for w in caught if issubclass(w.category, UserWarning)})
    return {k: np.asarray(v) for k, v in si.items()}, conv, notes


def _morris_one(args):
    problem, U, y, bootstrap, confidence, levels, seed = args
    from SALib.analyze import morris as morris_analyze
    from scipy import stats

    si = morris_analyze.analyze(problem, U, y, num_resamples=bootstrap, conf_level=confidence,
                                num_levels=levels, seed=seed)
    # elementary effects per trajectory, for intervals of μ and σ (SALib gives μ*'s only)
    d = problem["num_vars"]
    r = U.shape[0] // (d + 1)
    ee = np.empty((r, d))
    for t in range(r):
        u = U[t * (d + 1) : (t + 1) * (d + 1)]
        yy = y[t * (d + 1) : (t + 1) * (d + 1)]
        du = np.diff(u, axis=0)
        j = np.argmax(np.abs(du), axis=1)
        ee[t, j] = np.diff(yy) / du[np.arange(d), j]
    rng = np.random.default_rng(seed)
    mu_ci, sigma_ci = [], []
    for j in range(d):
        if np.ptp(ee[:, j]) == 0:
            mu_ci.append((ee[0, j], ee[0, j]))
            sigma_ci.append((0.0, 0.0))
            continue
        b = stats.bootstrap((ee[:, j],), np.mean, confidence_level=confidence, n_resamples=bootstrap,
                            method="percentile", random_state=rng)
        mu_ci.append(tuple(b.confidence_interval))
        b = stats.bootstrap((ee[:, j],), lambda x, axis=-1: np.std(x, ddof=1, axis=axis),
                            confidence_level=confidence, n_resamples=bootstrap, method="percentile", random_state=rng)
        sigma_ci.append(tuple(b.confidence_interval))
    out = {k: np.asarray(si[k]) for k in ("mu", "mu_star", "sigma", "mu_star_conf")}
    out["mu_ci"] = np.asarray(mu_ci)
    out["sigma_ci"] = np.asarray(sigma_ci)
    out["ee_check"] = np.abs(ee).mean(axis=0)  # equals mu_star: a check on the EE extraction
    return out


# --------------------------------------------------------------------------- result


@dataclass
class SensitivityResult:
    setup: SensitivitySetup
    indices: dict  #: {mode: {output: {...}}}
    linear: dict
    timing: dict
    provenance: dict = field(default_factory=dict)
    outside_limits: dict = field(default_factory=dict)  #: {mode: design rows whose NC command leaves the joint limits}

    def to_dict(self) -> dict:
        su = self.setup
        return {
            "schema_version": 1,
            "kind": "sensitivity",
            "method": su.method,
            "study": {"name": su.study.name, "title": su.study.title, "description": su.study.description},
            "samples": su.samples,
            "rows": su.rows,
            "seed": su.seed,
            "second_order": su.second_order if su.method == "sobol" else None,
            "levels": su.levels if su.method == "morris" else None,
            "bootstrap": su.bootstrap,
            "confidence": su.confidence,
            "fixed_part": su.fixed_part,
            "known_static": su.known_static,
            "threshold_mm": su.study.threshold,
            "model": {"gap": su.study.options.gap, "pose_error": su.study.options.pose_error,
                      "kappa": su.study.compensation.kappa, "lambda": su.study.compensation.lam,
                      "static_scale": su.study.static_scale},
            "inputs": [
                {"name": i.name, "alias": i.alias, "kind": i.kind, "distribution": i.distribution,
                 "tolerance": i.tolerance, "tolerance_unit": "mm" if _is_length(i) else "rad",
                 "k": i.k, "std": i.std, "given_as": i.describe()}
                for i in su.inputs
            ],
            "outputs": {o: {"label": OUTPUTS[o][0], "unit": OUTPUTS[o][1]} for o in su.outputs},
            "modes": self.indices,
            "rows_outside_joint_limits": self.outside_limits,
            "timing_s": self.timing,
            "provenance": self.provenance,
        }

    def table(self):
        """Ranked table (pandas): one row per mode, output and input, by total index
        (Sobol) or μ* (Morris), with intervals and the linear share."""
        import pandas as pd

        rows = []
        for mode, per in self.indices.items():
            for out, r in per.items():
                if r.get("constant"):
                    continue
                for rank, e in enumerate(r["ranking"], start=1):
                    row = {"mode": mode, "output": out, "rank": rank, **e}
                    rows.append(row)
        return pd.DataFrame(rows)

    def summary(self, top: int = 8) -> str:
        su = self.setup
        lines = [
            f"{su.study.title} — {su.method} sensitivity, {len(su.inputs)} inputs, "
            f"{su.samples} {'base samples' if su.method == 'sobol' else 'trajectories'} ({su.rows:,} model rows), "
            f"seed {su.seed}",
            f"time: sampling {self.timing['sampling']:.2f} s, model {self.timing['model']:.2f} s, "
            f"analysis {self.timing['analysis']:.2f} s",
        ]
        for mode, per in self.indices.items():
            for out, r in per.items():
                label = OUTPUTS[out][0]
                if r.get("constant"):
                    lines.append(f"\n[{mode}] {label}: constant over the design ({r['mean']:.6g}); no indices")
                    continue
                lines.append(f"\n[{mode}] {label}: top contributors")
                if su.method == "sobol":
                    lines.append(f"  {'input':<16} {'alias':<14} {'ST':>7} {'± ci':>6} {'S1':>7} {'± ci':>6} {'linear':>7}")
                    for e in r["ranking"][:top]:
                        lin = "" if e.get("linear_share") is None else f"{e['linear_share']:.3f}"
                        lines.append(
                            f"  {e['input']:<16} {e['alias']:<14} {e['ST']:7.3f} {e['ST_conf']:6.3f} "
                            f"{e['S1']:7.3f} {e['S1_conf']:6.3f} {lin:>7}" + (f"  ({e['S1_note']})" if e["S1_note"] else "")
                        )
                else:
                    unit = OUTPUTS[out][2]
                    f = OUTPUTS[out][3]
                    lines.append(f"  {'input':<16} {'alias':<14} {'mu*':>9} {'± ci':>8} {'sigma':>9}   ({unit or 'output units'} per unit of the unit-scaled level)")
                    for e in r["ranking"][:top]:
                        lines.append(f"  {e['input']:<16} {e['alias']:<14} {f * e['mu_star']:9.4g} "
                                     f"{f * e['mu_star_conf']:8.3g} {f * e['sigma']:9.4g}")
        return "\n".join(lines)


def _is_length(i: Input) -> bool:
    if i.kind == "fixed_part":
        return i.index < 3
    return i.name.split(".d", 1)[1] in ("d", "a")


def _f(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _sobol_entry(su, mode, out, y, si, conv, lin) -> dict:
    d = len(su.inputs)
    names = [i.name for i in su.inputs]
    ranking = []
    for j, inp in enumerate(su.inputs):
        ranking.append({
            "input": inp.name, "alias": inp.alias, "kind": inp.kind,
            "ST": _f(si["ST"][j]), "ST_conf": _f(si["ST_conf"][j]),
            "S1": _f(si["S1"][j]), "S1_conf": _f(si["S1_conf"][j]),
            "ST_note": _index_note(si["ST"][j], si["ST_conf"][j]),
            "S1_note": _index_note(si["S1"][j], si["S1_conf"][j]),
            "linear_share": None if lin is None else _f(lin["share"][j]),
            "linear_gradient": None if lin is None else _f(lin["gradient"][j]),
        })
    ranking.sort(key=lambda e: -(e["ST"] if e["ST"] is not None else -np.inf))
    entry = {
        "constant": False, "mean": float(np.mean(y)), "variance": float(np.var(y, ddof=1)),
        "sum_S1": _f(np.nansum(si["S1"])), "ranking": ranking,
        "convergence": [
            {"N": c["N"], "rows": c["rows"], "S1": [_f(v) for v in c["S1"]], "S1_conf": [_f(v) for v in c["S1_conf"]],
             "ST": [_f(v) for v in c["ST"]], "ST_conf": [_f(v) for v in c["ST_conf"]]}
            for c in conv
        ],
        "input_order": names,
    }
    if su.second_order and "S2" in si:
        pairs = []
        for a in range(d):
            for b in range(a + 1, d):
                v, c = si["S2"][a, b], si["S2_conf"][a, b]
                pairs.append({"a": names[a], "b": names[b], "S2": _f(v), "S2_conf": _f(c), "note": _index_note(v, c)})
        pairs.sort(key=lambda p: -(p["S2"] if p["S2"] is not None else -np.inf))
        entry["S2"] = pairs
    if lin is not None:
        entry["linear_rss"] = lin["rss"]
    return entry


def _morris_entry(su, y, si) -> dict:
    ranking = []
    for j, inp in enumerate(su.inputs):
        ranking.append({
            "input": inp.name, "alias": inp.alias, "kind": inp.kind,
            "mu_star": _f(si["mu_star"][j]), "mu_star_conf": _f(si["mu_star_conf"][j]),
            "mu": _f(si["mu"][j]), "mu_low": _f(si["mu_ci"][j][0]), "mu_high": _f(si["mu_ci"][j][1]),
            "sigma": _f(si["sigma"][j]), "sigma_low": _f(si["sigma_ci"][j][0]), "sigma_high": _f(si["sigma_ci"][j][1]),
        })
    ranking.sort(key=lambda e: -(e["mu_star"] if e["mu_star"] is not None else -np.inf))
    return {"constant": False, "mean": float(np.mean(y)), "variance": float(np.var(y, ddof=1)), "ranking": ranking,
            "effects_per": ("output change per unit of the input's unit-scaled level u ∈ [0, 1], which spans its "
                            "tolerance band ±t (through the quantile function for non-uniform inputs)")}


def run_sensitivity(
    study, *, method: str | None = None, samples: int | None = None, seed: int | None = None,
    workers: int = 1, progress: bool = False, model=None,
) -> SensitivityResult:
    """Run a Sobol or Morris sensitivity study; returns a :class:`SensitivityResult`.

    ``study`` is a study (path or object) with a ``[sensitivity]`` table, or a
    :class:`SensitivitySetup` from :func:`setup` (then the overrides are ignored).
    ``model(X) -> {mode: {output: (N,)}}`` replaces the docking model (for checks
    against functions with known indices, e.g. Ishigami); the default is
    :func:`evaluate`.
    """
    from .run import package_versions

    su = study if isinstance(study, SensitivitySetup) else setup(study, method=method, samples=samples, seed=seed)
    started = _dt.datetime.now(_dt.UTC)
    t0 = time.perf_counter()
    problem = su.problem
    if su.method == "sobol":
        from SALib.sample import sobol as sobol_sample

        U = sobol_sample.sample(problem, su.samples, calc_second_order=su.second_order, scramble=True,
                                seed=salib_seed(su.seed))
    else:
        from SALib.sample import morris as morris_sample

        U = morris_sample.sample(problem, su.samples, num_levels=su.levels, seed=salib_seed(su.seed))
    X = np.column_stack([inp.ppf(U[:, j], bounded=su.method == "morris") for j, inp in enumerate(su.inputs)])
    t_sample = time.perf_counter() - t0

    bar = None
    n_jobs = len(su.modes) * len(su.outputs)
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=X.shape[0], unit="row", unit_scale=True, desc=f"{su.study.name}: model", file=sys.stderr, leave=False)
    t1 = time.perf_counter()
    try:
        if model is None:
            Y = evaluate(su, X, progress=bar.update if bar is not None else None)
        else:
            Y = model(X)
    finally:
        if bar is not None:
            bar.close()
    lin = linear_contributions(su) if su.method == "sobol" and model is None else {}
    t_model = time.perf_counter() - t1

    t2 = time.perf_counter()
    jobs, keys = [], []
    indices: dict = {m.name: dict.fromkeys(su.outputs) for m in su.modes}  # keeps the study's order
    for m in su.modes:
        for o in su.outputs:
            y = Y[m.name][o]
            if np.ptp(y) == 0:
                indices[m.name][o] = {"constant": True, "mean": float(y[0]), "variance": 0.0,
                                      "note": "the output does not vary over the design; indices are undefined"}
                continue
            keys.append((m.name, o))
            if su.method == "sobol":
                jobs.append((problem, y, su.second_order, su.bootstrap, su.confidence, salib_seed(su.seed), su.samples))
            else:
                jobs.append((problem, U, y, su.bootstrap, su.confidence, su.levels, salib_seed(su.seed)))
    fn = _sobol_one if su.method == "sobol" else _morris_one
    bar = None
    if progress and jobs:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="output", desc=f"{su.study.name}: SALib analysis", file=sys.stderr, leave=False)
    try:
        if workers > 1 and len(jobs) > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=workers) as pool:
                results = []
                for r in pool.map(fn, jobs):
                    results.append(r)
                    if bar is not None:
                        bar.update()
        else:
            results = []
            for job in jobs:
                results.append(fn(job))
                if bar is not None:
                    bar.update()
    finally:
        if bar is not None:
            bar.close()
    for (mode, o), r in zip(keys, results, strict=True):
        y = Y[mode][o]
        if su.method == "sobol":
            si, conv, notes = r
            indices[mode][o] = _sobol_entry(su, mode, o, y, si, conv, lin.get(mode, {}).get(o))
            indices[mode][o]["salib_warnings"] = notes
        else:
            indices[mode][o] = _morris_entry(su, y, r)
    t_analysis = time.perf_counter() - t2
    timing = {"sampling": round(t_sample, 4), "model": round(t_model, 4), "analysis": round(t_analysis, 4),
              "total": round(time.perf_counter() - t0, 4), "analyses": len(jobs), "outputs": n_jobs}
    provenance = {
        "versions": {**package_versions(), "SALib": _salib_version()},
        "study_file": su.study.path,
        "study_sha256": su.study.sha256,
        "rig_sha256": su.study.rig.sha256,
        "seed": su.seed,
        "seed_source": su.seed_source,
        "salib_seed": salib_seed(su.seed),
        "sampler": ("SALib.sample.sobol.sample(scramble=True)" if su.method == "sobol"
                    else f"SALib.sample.morris.sample(num_levels={su.levels})"),
        "analyzer": f"SALib.analyze.{su.method}.analyze(num_resamples={su.bootstrap}, conf_level={su.confidence})",
        "engine": "numpy",
        "workers": workers,
        "started_utc": started.isoformat(timespec="seconds"),
        "wall_time_s": timing["total"],
    }
    outside = {m.name: int(Y[m.name].get("_outside_limits", 0)) for m in su.modes}
    return SensitivityResult(su, indices, lin, timing, provenance, outside)


def _salib_version():
    from importlib import metadata

    try:
        return metadata.version("SALib")
    except metadata.PackageNotFoundError:
        return None


# --------------------------------------------------------------------------- writing

def write_sensitivity(result: SensitivityResult, out_dir, *, force: bool = False, extra_files=None) -> Path:
    """Write a sensitivity folder atomically: ``sensitivity.json``, the ranked CSV
    table, the resolved study and rig copy, ``provenance.json`` (and ``extra_files``)."""
    from .io import (
        PROVENANCE,
        SENSITIVITY_JSON,
        atomic_write_text,
        write_folder,
        write_inputs,
        write_json,
    )

    out = Path(out_dir)
    su = result.setup

    def fill(tmp: Path) -> None:
        write_json(tmp / SENSITIVITY_JSON, result.to_dict())
        write_json(tmp / PROVENANCE, result.provenance)
        key = "samples" if su.method == "sobol" else "morris_trajectories"
        write_inputs(tmp, su.study, f"sensitivity run {out.name}", out, command="tolerance sensitivity {study}",
                     what="the method, design size and seed this run used",
                     updates={"sensitivity.method": su.method, f"sensitivity.{key}": su.samples,
                              "sensitivity.seed": su.seed})
        atomic_write_text(tmp / f"sensitivity_{su.method}.csv", result.table().to_csv(index=False, float_format="%.6g"))
        if extra_files is not None:
            extra_files(tmp)

    return write_folder(out, fill, force=force)
