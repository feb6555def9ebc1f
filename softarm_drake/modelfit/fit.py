"""The arm's parameters from an excitation record, by nonlinear least
squares (``docs/model_fit.md``).

``scipy.optimize.least_squares`` (trust-region reflective, soft-L1 robust
loss, bounds) on the normalised residuals between the record and the
open-loop simulation of its commands (:mod:`.openloop`, the station's valve
law and the one dynamics kernel): tip per axis (σ = ``tip_sigma_m``) and,
where the record has them, chamber pressures (σ = ``pressure_sigma_pa``).
Parameters are fitted as log-ratios to their initial values, so every
one is scale-free and stays positive.

Stages, so that each group of parameters is fitted to the data that determine it:

1. **statics** from the holds: the rest pose of each hold's delivered
   pressures against the tip measured once it has settled (fold preload,
   stiffness at full extension and bend, hardening, gravity load and
   moment);
2. **dynamics** on the whole estimation part with the statics fixed
   (natural frequencies, damping, gas time constants; hysteresis if asked);
3. **everything** together from there.

Standard errors come from the last Jacobian, s² (JᵀJ)⁻¹ with s² the
residual variance; a parameter whose relative standard error exceeds
``UNDETERMINED`` (or that sits in a direction the data do not see) is
reported as not determined by the data, and so is each of two parameters
whose estimates are correlated beyond ``CORRELATED`` unless its own relative
standard error is below a third of that (with lab gravity
only, the fold preload and the gravity load both shift the pressure at
which the PEA unfolds; only their difference is seen). Geometry (lengths at rest, widths,
areas, volumes) is never fitted.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from scipy import optimize

from softarm_drake.arm import statics
from softarm_drake.arm.params import ArmParams, derive_model
from softarm_drake.modelfit import openloop
from softarm_drake.valves.proportional import ValveParams, target_pressure

STATIC_PARAMETERS = (
    "full_length_m",
    "full_bend_offset_m",
    "elongation_hardening_fraction",
    "bending_hardening_fraction",
    "elongation_preload_pa",
    "elongation_gravity_load_pa",
    "bending_gravity_moment_pa",
)
DYNAMIC_PARAMETERS = (
    "elongation_natural_frequency_rad_s",
    "elongation_damping_ratio",
    "bending_natural_frequency_rad_s",
    "bending_damping_ratio",
    "pea_gas_time_constant_s",
    "bellows_gas_time_constant_s",
)
HYSTERESIS_PARAMETERS = ("hysteresis_pressure_pa",)
#: relative standard error above which a parameter counts as not determined
UNDETERMINED = 0.03
#: |correlation| of two parameters' estimates above which neither counts as determined
CORRELATED = 0.98
#: residuals (in σ) beyond which the soft-L1 loss grows linearly: Gaussian
#: noise is fitted as by least squares, lost-frame outliers do not dominate
ROBUST_SCALE = 3.0
#: smallest noise level, as a fraction of the nominal σ (readings without
#: noise would otherwise get unbounded weight)
NOISE_FLOOR = 0.05
#: the camera's noise level (σ, m) the fit assumes unless told
TIP_SIGMA_M = 0.5e-3
#: a hold counts as settled this long after its command last changed
SETTLE_S = 3.0


@dc.dataclass
class Record:
    """An excitation record on a uniform grid (SI units, frame A)."""

    t: np.ndarray  # (n,)
    commands: np.ndarray  # (n, 5) Pa
    tip: np.ndarray  # (n, 3) m, NaN where no frame
    chamber: np.ndarray | None = None  # (n, 5) Pa, if measured

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))


@dc.dataclass
class FitResult:
    initial: ArmParams
    fitted: ArmParams
    names: list
    standard_error: dict  # name -> physical-unit standard error
    undetermined: dict  # name -> why the data do not determine it
    rmse_before_m: list  # held-out tip RMSE per axis, initial model
    rmse_after_m: list
    stages: list  # [{name, parameters, cost, nfev, status, message}]
    wall_time_s: float
    converged: bool
    split_index: int
    split_time_s: float
    noise: dict  # the record's scatter about the fitted model: tip_m, pressure_pa
    simulated_tip: np.ndarray  # (2, n, 3): the initial and the fitted model over the whole record
    simulated_pressure: np.ndarray  # (2, n, 5)
    structure: dict | None = None  # the structures tried and why this one was kept (select_structure)
    verdict: dict | None = None  # is the model adequate? (model_verdict)


def _with(params: ArmParams, names, theta, initial: ArmParams) -> ArmParams:
    values = {n: getattr(initial, n) * float(np.exp(th)) for n, th in zip(names, theta, strict=True)}
    return dc.replace(params, **values)


def _bounds(names, initial: ArmParams):
    lo, hi = [], []
    for n in names:
        v = getattr(initial, n)
        a, b = np.log(0.2), np.log(5.0)
        if n.endswith("hardening_fraction"):
            b = min(b, np.log(0.95 / v))
        if n == "full_bend_offset_m":
            b = min(b, np.log(0.9 * initial.full_length_m / v))
        if n == "full_length_m":  # must stay beyond the rest length
            a = max(a, np.log(1.05 * initial.rest_length_m / v))
        if n == "rest_length_m":
            b = min(b, np.log(0.95 * initial.full_length_m / v))
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


class Problem:
    """The residuals of one record for a set of free parameters."""

    def __init__(
        self,
        rec: Record,
        valves: ValveParams,
        initial: ArmParams,
        *,
        max_step_s: float,
        tip_sigma_m: float,
        pressure_sigma_pa: float,
        rows: slice,
        skip_s: float = 10.0,
    ):
        self.rec, self.valves, self.initial = rec, valves, initial
        self.n_sub = openloop.steps_per_row(rec.dt, max_step_s)
        self.delivered = openloop.valve_outputs(valves, rec.commands, rec.dt, self.n_sub)
        self.rows = rows
        self.tip_sigma, self.p_sigma = tip_sigma_m, pressure_sigma_pa
        keep = np.zeros(len(rec.t), bool)
        keep[rows] = True
        keep &= rec.t >= rec.t[0] + skip_s
        self.tip_rows = keep & np.all(np.isfinite(rec.tip), axis=1)
        self.p_rows = keep & (np.all(np.isfinite(rec.chamber), axis=1) if rec.chamber is not None else False)
        self.n_rows = int(np.flatnonzero(keep)[-1]) + 1 if keep.any() else 0

    def simulate(self, param_sets):
        models = [derive_model(p) for p in param_sets]
        return openloop.simulate(models, self.delivered, self.rec.dt, self.n_sub, self.n_rows)

    def noise_levels(self, residuals) -> tuple[float, float]:
        """(tip σ, pressure σ) that make each group's normalised residuals
        unit-variance (a robust scale: 1.4826 × median absolute residual,
        at least ``NOISE_FLOOR`` of the nominal σ)."""
        n_tip = int(self.tip_rows[: self.n_rows].sum()) * 3
        r_tip, r_p = residuals[:n_tip], residuals[n_tip:]

        def scale(r, sigma):  # floored at 5 % of the nominal σ (noise-free readings)
            return float(sigma * max(1.4826 * np.median(np.abs(r)), NOISE_FLOOR)) if r.size else sigma

        return scale(r_tip, self.tip_sigma), scale(r_p, self.p_sigma)

    def residuals_of(self, tip, pressure) -> np.ndarray:
        """Stacked normalised residuals for one simulation ((rows, 3), (rows, 5))."""
        n = self.n_rows
        r = [((tip - self.rec.tip[:n])[self.tip_rows[:n]] / self.tip_sigma).ravel()]
        if self.rec.chamber is not None:
            r.append(((pressure - self.rec.chamber[:n])[self.p_rows[:n]] / self.p_sigma).ravel())
        return np.concatenate(r)


def settled_rows(rec: Record, settle_s: float = SETTLE_S) -> np.ndarray:
    """Rows whose command has been constant for ``settle_s`` and whose tip was seen."""
    changed = np.r_[True, np.any(np.diff(rec.commands, axis=0) != 0, axis=1)]
    last = np.maximum.accumulate(np.where(changed, np.arange(len(rec.t)), 0))
    age = rec.t - rec.t[last]
    return (age >= settle_s) & np.all(np.isfinite(rec.tip), axis=1)


def _fit_statics(rec, valves, initial, names, rows, tip_sigma):
    """Stage 1: rest poses of the settled holds."""
    sel = settled_rows(rec)
    sel[rows.stop :] = False
    p_rest = target_pressure(valves, rec.commands[sel])
    measured = rec.tip[sel]

    def fun(theta):
        m = derive_model(_with(initial, names, theta, initial))
        return ((statics.tip_from_pressures(m, p_rest) - measured) / tip_sigma).ravel()

    lo, hi = _bounds(names, initial)
    return optimize.least_squares(
        fun,
        np.zeros(len(names)),
        bounds=(lo, hi),
        loss="soft_l1",
        f_scale=ROBUST_SCALE,
        x_scale=1.0,
        diff_step=1e-4,
        max_nfev=200,
    ), int(sel.sum())


def _fit_dynamic(problem: Problem, base: ArmParams, names, theta0, max_nfev):
    initial = problem.initial

    def fun(theta):
        tip, p = problem.simulate([_with(base, names, theta, initial)])
        return problem.residuals_of(tip[0], p[0])

    def jac(theta):
        h = 1e-4
        sets = [_with(base, names, theta, initial)]
        for i in range(len(names)):
            th = theta.copy()
            th[i] += h
            sets.append(_with(base, names, th, initial))
        tip, p = problem.simulate(sets)
        r0 = problem.residuals_of(tip[0], p[0])
        return np.column_stack(
            [(problem.residuals_of(tip[i + 1], p[i + 1]) - r0) / h for i in range(len(names))]
        )

    lo, hi = _bounds(names, initial)
    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    return optimize.least_squares(
        fun,
        theta0,
        jac=jac,
        bounds=(lo, hi),
        loss="soft_l1",
        f_scale=ROBUST_SCALE,
        x_scale=1.0,
        max_nfev=max_nfev,
    )


def holdout_rmse(measured_tip, simulated_tip, split: int) -> list:
    """Tip RMSE per axis on rows from ``split`` on (where a frame was seen)."""
    seen = np.all(np.isfinite(measured_tip), axis=1)
    seen[:split] = False
    err = simulated_tip[seen] - measured_tip[seen]
    return [float(x) for x in np.sqrt(np.mean(err**2, axis=0))]


def fit_one(
    rec: Record,
    valves: ValveParams,
    initial: ArmParams,
    *,
    max_step_s: float = 0.025,
    hysteresis: bool = False,
    holdout: float = 0.3,
    tip_sigma_m: float = TIP_SIGMA_M,
    pressure_sigma_pa: float = 200.0,
    max_nfev: int = 200,
    progress=None,
    also: tuple = (),
    hold: tuple = (),
) -> FitResult:
    """Fit ``initial`` to ``rec`` in the three stages of the module docstring,
    in one structure (``hysteresis``: also fit the loop's width); ``progress(text)``,
    if given, hears of each stage as it starts."""
    t0 = time.perf_counter()
    say = progress or (lambda text: None)
    split = int(round(len(rec.t) * (1 - holdout)))
    est = slice(0, split)
    stages = []
    check_names(also, hold)
    s_names = [n for n in (*STATIC_PARAMETERS, *also) if n not in hold and n not in DYNAMIC_PARAMETERS]
    say("stage 1/3: statics from the settled holds")
    r1, n_holds = _fit_statics(rec, valves, initial, s_names, est, tip_sigma_m)
    stages.append(_stage("statics (settled holds)", s_names, r1, n_holds))
    statics_fitted = _with(initial, s_names, r1.x, initial)
    d_names = [n for n in DYNAMIC_PARAMETERS if n not in hold]
    d_names += [n for n in also if n in DYNAMIC_PARAMETERS and n not in d_names]
    d_names += list(HYSTERESIS_PARAMETERS) if hysteresis else []
    if hysteresis and initial.hysteresis_pressure_pa <= 0:
        initial = dc.replace(initial, hysteresis_pressure_pa=200.0)
        statics_fitted = dc.replace(statics_fitted, hysteresis_pressure_pa=200.0)
    problem = Problem(
        rec,
        valves,
        initial,
        max_step_s=max_step_s,
        tip_sigma_m=tip_sigma_m,
        pressure_sigma_pa=pressure_sigma_pa,
        rows=est,
    )
    say("stage 2/3: dynamics on the estimation part")
    r2 = _fit_dynamic(problem, statics_fitted, d_names, np.zeros(len(d_names)), max_nfev)
    stages.append(_stage("dynamics (estimation part)", d_names, r2, int(problem.tip_rows.sum())))
    names = s_names + d_names
    theta_all = np.r_[r1.x, r2.x]
    say("stage 3/3: all parameters, then again with the record's own noise levels")
    r3 = _fit_dynamic(problem, initial, names, theta_all, max_nfev)
    # the record's own noise levels (tip, pressures), then refit with them:
    # the two kinds of residual weigh by what they really scatter
    tip_sigma, p_sigma = problem.noise_levels(r3.fun)
    problem.tip_sigma, problem.p_sigma = tip_sigma, p_sigma
    r3 = _fit_dynamic(problem, initial, names, r3.x, max_nfev)
    stages.append(_stage("all parameters", names, r3, int(problem.tip_rows.sum())))
    fitted = _with(initial, names, r3.x, initial)
    # standard errors (log-ratio -> physical: dv = v dθ); the residuals are
    # now in units of their own scatter
    jac = r3.jac
    dof = max(1, jac.shape[0] - jac.shape[1])
    s2 = float(np.sum(r3.fun**2)) / dof
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    se_theta = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se = {n: float(getattr(fitted, n) * s) for n, s in zip(names, se_theta, strict=True)}
    undetermined = {
        n: f"relative standard error {s:.2f}"
        for n, s in zip(names, se_theta, strict=True)
        if not s <= UNDETERMINED
    }
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_theta, se_theta)
    for i, j in zip(*np.triu_indices(len(names), 1), strict=True):
        if abs(corr[i, j]) > CORRELATED:  # the data see mostly a combination of the two
            for a, b in ((i, j), (j, i)):
                if se_theta[a] > UNDETERMINED / 3:
                    undetermined.setdefault(names[a], f"correlated with {names[b]} ({corr[i, j]:+.3f})")
    # both models over the whole record, once: the held-out figures and the plots
    tips, pressures = openloop.simulate(
        [derive_model(initial), derive_model(fitted)], problem.delivered, rec.dt, problem.n_sub, len(rec.t)
    )
    return FitResult(
        simulated_tip=tips,
        simulated_pressure=pressures,
        initial=initial,
        fitted=fitted,
        names=names,
        standard_error=se,
        undetermined=undetermined,
        rmse_before_m=holdout_rmse(rec.tip, tips[0], split),
        rmse_after_m=holdout_rmse(rec.tip, tips[1], split),
        stages=stages,
        wall_time_s=time.perf_counter() - t0,
        converged=bool(r3.status > 0),
        split_index=split,
        split_time_s=float(rec.t[split]),
        noise={"tip_m": tip_sigma, "pressure_pa": p_sigma if rec.chamber is not None else None},
    )


def check_names(also, hold) -> None:
    """``also`` (e.g. measured geometry a lab wants fitted after all) and
    ``hold`` (parameters to keep at their initial values) must name positive
    scalar arm parameters; raises :class:`InputError`."""
    from softarm_drake.errors import InputError

    fields = {f.name: f for f in dc.fields(ArmParams)}
    fittable = set(STATIC_PARAMETERS) | set(DYNAMIC_PARAMETERS)
    for flag, names in (("--fit-also", also), ("--hold", hold)):
        for n in names:
            if n not in fields or fields[n].type not in (float, "float"):
                raise InputError(f"{flag}: {n!r} is not a scalar arm parameter")
            if flag == "--hold" and n not in fittable:
                raise InputError(
                    f"--hold: {n!r} is not fitted anyway (fitted: {', '.join(sorted(fittable))})"
                )
            if n in (
                "gravity_m_s2",
                "calibration_gravity_m_s2",
                "rated_pressure_pa",
                "atmospheric_pressure_pa",
            ):
                raise InputError(f"{flag}: {n!r} is a definition, not a property of the arm")
    both = set(also) & set(hold)
    if both:
        raise InputError(f"--fit-also and --hold both name {', '.join(sorted(both))}")


def _stage(name, names, r, samples) -> dict:
    return {
        "stage": name,
        "parameters": list(names),
        "samples": samples,
        "cost": float(r.cost),
        "evaluations": int(r.nfev),
        "status": int(r.status),
        "message": str(r.message),
    }


#: a richer structure is kept when it lowers the held-out tip RMSE by more than this fraction ...
KEEP_FRACTION = 0.10
#: ... and by more than this many of the record's tip noise levels (σ)
KEEP_NOISE = 0.2
#: the model is "within noise" when every axis's held-out RMSE is at most this many camera σ
ADEQUATE_NOISE = 2.0


def holdout_norm(rmse) -> float:
    """One figure of a per-axis held-out RMSE: the root of the mean square over the axes."""
    return float(np.sqrt(np.mean(np.square(rmse))))


def select_structure(simple: FitResult, richer: FitResult, part: str) -> tuple[FitResult, dict]:
    """Keep ``richer`` (``simple`` with ``part`` fitted too) only if it earns
    it on the held-out part: its RMSE (:func:`holdout_norm`) lower by more than
    :data:`KEEP_FRACTION` *and* by more than :data:`KEEP_NOISE` of the
    record's tip noise; returns (the kept fit, the report)."""
    a, b = holdout_norm(simple.rmse_after_m), holdout_norm(richer.rmse_after_m)
    sigma = simple.noise["tip_m"]
    gain = a - b
    keep = richer.converged and b <= (1 - KEEP_FRACTION) * a and gain > KEEP_NOISE * sigma
    why = (
        f"{part} lowers the held-out RMSE {a * 1e3:.2f} -> {b * 1e3:.2f} mm "
        f"({100 * gain / a:.0f} %, {gain / sigma:.1f} σ of the record's tip noise)"
    )
    if not keep:
        need = f"> {100 * KEEP_FRACTION:.0f} % and > {KEEP_NOISE:g} σ = {KEEP_NOISE * sigma * 1e3:.2f} mm"
        why = (
            f"{part} does not earn its place: held-out RMSE {a * 1e3:.2f} -> {b * 1e3:.2f} mm (needs {need})"
        )
    kept = richer if keep else simple
    return kept, {"kept": part if keep else "without " + part, "why": why}


def model_verdict(result: FitResult, tip_sigma_m: float) -> dict:
    """``within noise`` when every axis's held-out RMSE is within
    :data:`ADEQUATE_NOISE` camera σ, else ``inadequate: N mm`` (the worst axis)."""
    worst = float(max(result.rmse_after_m))
    limit = ADEQUATE_NOISE * tip_sigma_m
    text = "within noise" if worst <= limit else f"inadequate: {worst * 1e3:.1f} mm"
    return {"verdict": text, "worst_axis_rmse_m": worst, "limit_m": limit}


def _candidate(name: str, parts: list, r: FitResult) -> dict:
    return {
        "structure": name,
        "parts": parts,
        "holdout_rmse_m": r.rmse_after_m,
        "holdout_norm_m": holdout_norm(r.rmse_after_m),
        "converged": r.converged,
        "wall_time_s": r.wall_time_s,
    }


def fit(
    rec: Record,
    valves: ValveParams,
    initial: ArmParams,
    *,
    hysteresis: bool | None = None,
    tip_sigma_m: float = TIP_SIGMA_M,
    progress=None,
    **kw,
) -> FitResult:
    """Fit ``initial`` to ``rec``, choosing the model's structure from the data.

    The model's optional part is the Bouc-Wen hysteresis. ``hysteresis``
    True or False forces or forbids it; None (the default) fits both
    structures and keeps the hysteresis only if it lowers the held-out error
    beyond the noise (:func:`select_structure`). The result's ``structure``
    lists each candidate's held-out error and why the kept one was kept;
    ``verdict`` says whether the kept model is within the camera's noise.
    Other keywords as :func:`fit_one`."""
    say = progress or (lambda text: None)
    kw.update(tip_sigma_m=tip_sigma_m, progress=progress)
    t0 = time.perf_counter()
    base = dc.replace(initial, hysteresis_pressure_pa=0.0)
    if hysteresis is not None:
        say(f"structure: {'with' if hysteresis else 'without'} hysteresis (as asked)")
        r = fit_one(rec, valves, initial if hysteresis else base, hysteresis=hysteresis, **kw)
        name = "hysteresis" if hysteresis else "no hysteresis"
        r.structure = {
            "candidates": [_candidate(name, ["hysteresis"] if hysteresis else [], r)],
            "kept": name,
            "why": "forced by --hysteresis" if hysteresis else "forbidden by --no-hysteresis",
            "criterion": None,
        }
    else:
        say("structure 1/2: without hysteresis")
        simple = fit_one(rec, valves, base, hysteresis=False, **kw)
        say("structure 2/2: with a fitted hysteresis")
        richer = fit_one(rec, valves, initial, hysteresis=True, **kw)
        r, choice = select_structure(simple, richer, "hysteresis")
        r.structure = {
            "candidates": [
                _candidate("no hysteresis", [], simple),
                _candidate("hysteresis", ["hysteresis"], richer),
            ],
            **choice,
            "criterion": (
                "a part is kept when it lowers the held-out tip RMSE (root mean square over the axes) by "
                f"more than {100 * KEEP_FRACTION:.0f} % and by more than {KEEP_NOISE:g} of the record's "
                "tip noise σ"
            ),
        }
    r.wall_time_s = time.perf_counter() - t0
    r.verdict = model_verdict(r, tip_sigma_m)
    return r
