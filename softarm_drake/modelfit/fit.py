"""The arm's parameters from an excitation record, by nonlinear least
squares (``docs/model_fit.md``).

``scipy.optimize.least_squares`` (trust-region reflective, soft-L1 robust
loss, bounds) on the normalised residuals between the record and the
open-loop simulation of its commands (:mod:`.openloop`, the station's valve
law and the one dynamics kernel): tip per axis (σ = ``tip_sigma_m``) and,
where the record has them, chamber pressures (σ = ``pressure_sigma_pa``).
Parameters are fitted as log-ratios to their initial values, so every
one is scale-free and stays positive. Each group's σ is then re-estimated
from its own residuals (:meth:`Problem.noise_levels`), the pressure
readings' never below their nominal σ where the model misses the tip
beyond the camera's noise (a transducer's accuracy: readings the model
follows almost exactly would otherwise outweigh the tip), and
every trial model must be one the station's RK4 step can integrate at the
record's settled holds (:meth:`Problem.integrable`: a wall, not a penalty).

Stages, so that each group of parameters is fitted to the data that determine it:

1. **statics** from the holds: the rest pose of each hold's delivered
   pressures against the tip measured once it has settled (fold preload,
   stiffness at full extension and bend, hardening, gravity load and
   moment);
2. **dynamics** on the whole estimation part with the statics fixed
   (natural frequencies, damping, gas time constants; hysteresis if asked;
   where the record has chamber readings the chambers' couplings and
   exhaust ratios, after a fit of the chambers alone to their readings
   from two starts, :func:`_fit_chambers`);
3. **everything** together from there.

Around them (:func:`fit`): first the **valves** of each channel with the
arm held (:func:`fit_valves`, two rounds with the arm), then the arm's
**structure** (with or without hysteresis, :func:`select_structure`), then a
**learnt correction** of the tip where the physics still misses
(:func:`fit_correction`), each kept only when the held-out error says so.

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

import copy
import dataclasses as dc
import time

import numpy as np
from scipy import optimize
from threadpoolctl import threadpool_limits

from softarm_drake.arm import correction, dynamics, kinematics, statics
from softarm_drake.arm.params import CHANNELS, MAX_VOLUME_COUPLING, ArmParams, derive_model
from softarm_drake.modelfit import openloop, tasks
from softarm_drake.modelfit.excitation import SETTLE_SECTION_S
from softarm_drake.valves.proportional import (
    ValveChannel,
    ValveParams,
    bank,
    channel_values,
    per_channel,
    target_pressure,
)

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
#: how much of the structure's volume change each chamber's gas sees: fitted
#: with the dynamics where the record has chamber pressure readings (which
#: see it directly: a bend that compresses the opposite bellows, a fill that
#: lags the extension), held at the initial arm's otherwise
CHAMBER_PARAMETERS = (
    "pea_volume_coupling",
    "bellows_volume_coupling",
    "pea_gas_exhaust_ratio",
    "bellows_gas_exhaust_ratio",
)
#: the optional mode scaling: bending inertia and damping that grow with the
#: length (ArmParams.bending_inertia_length_exponent)
MODE_SCALING_PARAMETERS = ("bending_inertia_length_exponent",)
#: the optional nonlinear elasticity: the PEA spring's power law and the
#: pressure stiffening of both segments (statics and dynamics alike)
ELASTICITY_PARAMETERS = (
    "elongation_spring_exponent",
    "elongation_pressure_stiffening",
    "bending_pressure_stiffening",
)
#: where they start when the initial arm has none (the linear, unstiffened values are their bounds)
ELASTICITY_START = {
    "elongation_spring_exponent": 1.2,
    "elongation_pressure_stiffening": 0.3,
    "bending_pressure_stiffening": 0.3,
}
#: parameters that may be 0 (or negative) are fitted as offsets from the
#: initial value, within these physical ranges; all others as log-ratios
ADDITIVE = {
    "bending_inertia_length_exponent": (-1.0, 6.0),
    "elongation_pressure_stiffening": (0.0, 3.0),
    "bending_pressure_stiffening": (0.0, 3.0),
    "elongation_spring_exponent": (1.0, 3.0),
    "pea_volume_coupling": (0.0, MAX_VOLUME_COUPLING),
    "bellows_volume_coupling": (0.0, MAX_VOLUME_COUPLING),
    "elongation_onset_pa": (0.0, 15e3),
}
#: where the length exponent starts: an arm of constant mass bending at constant curvature
MODE_SCALING_START = 2.0
#: an actuation onset freed on an arm without one (``--fit-also elongation_onset_pa``) starts
#: at the initial arm's fold preload, and the preload at this fraction of it: the fold preload
#: and the onset both explain where extension starts, so from the fold's start the fit keeps
#: the fold (``docs/model_fit.md``, *The longer rod's fold*)
ONSET_START_PRELOAD_FRACTION = 0.1
#: the actuation onset's parameter (fitted where the fold asks: :func:`fit_structure`)
ONSET = "elongation_onset_pa"
#: relative standard error above which a parameter counts as not determined
UNDETERMINED = 0.03
#: the search range of a parameter fitted as a log-ratio: this factor of its initial value either way
SEARCH_FACTOR = 5.0
#: a parameter that ends within this fraction of its search range's width (in the
#: fitted coordinate: log-ratio or offset) of an end of the range is reported at that end
AT_BOUND = 0.01
#: |correlation| of two parameters' estimates above which neither counts as determined
CORRELATED = 0.98
#: residuals (in σ) beyond which the soft-L1 loss grows linearly: Gaussian
#: noise is fitted as by least squares, lost-frame outliers do not dominate
ROBUST_SCALE = 3.0
#: smallest noise level, as a fraction of the nominal σ (readings without
#: noise would otherwise get unbounded weight)
NOISE_FLOOR = 0.05
#: the pressure readings' floor, a fraction of their nominal σ (``pressure_sigma_pa``), where
#: the model misses the tip beyond the noise: the sensor's accuracy, whatever their
#: repeatability (:meth:`Problem.noise_levels`, ``docs/model_fit.md``, "It works in three stages")
PRESSURE_FLOOR = 1.0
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
    #: (n,) True on the rows of a settle the fit leaves out besides the record's
    #: first :data:`SETTLE_SECTION_S` (each resumed part's own, :func:`after_settle`)
    settle: np.ndarray | None = None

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
    problem: Problem | None = dc.field(default=None, repr=False)  # the estimation problem it solved
    valves: ValveParams | None = None  # the valves the fit used (fitted ones when fit_valves ran)
    valve_report: dict | None = None  # what fit_valves found, or why it did not run
    step_check: dict | None = None  # can the station's RK4 step follow the fitted modes? (step_stability)
    holdout_breakdown: dict | None = None  # where the held-out error is (holdout_breakdown)
    settled_holds: dict | None = None  # the estimation part's settled holds (settled_hold_errors)
    at_bound: dict = dc.field(default_factory=dict)  # parameters stopped by their range (ended_at_bounds)
    structured: FitResult | None = dc.field(default=None, repr=False)  # the physical structure before refine
    workers: int = 1  # threads its candidates ran on (fit's workers)


def _value(initial: ArmParams, name: str, th: float) -> float:
    v = getattr(initial, name)
    return float(v + th) if name in ADDITIVE else float(v * np.exp(th))


def _theta(initial: ArmParams, name: str, value: float) -> float:
    """The fitted coordinate of ``value`` (the inverse of :func:`_value`)."""
    v = getattr(initial, name)
    return float(value - v) if name in ADDITIVE else float(np.log(value / v))


def _with(params: ArmParams, names, theta, initial: ArmParams) -> ArmParams:
    values = {n: _value(initial, n, th) for n, th in zip(names, theta, strict=True)}
    return dc.replace(params, **values)


def _bounds(names, initial: ArmParams):
    lo, hi = [], []
    for n in names:
        v = getattr(initial, n)
        if n in ADDITIVE:
            lo.append(ADDITIVE[n][0] - v)
            hi.append(ADDITIVE[n][1] - v)
            continue
        a, b = -np.log(SEARCH_FACTOR), np.log(SEARCH_FACTOR)
        if n in GAS_PARAMETERS:  # a chamber's gas lag may be all but gone behind a slow valve
            a = np.log(GAS_LAG_FLOOR)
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


def ended_at_bounds(names, initial: ArmParams, fitted: ArmParams) -> dict:
    """The parameters of a fit that ended at an end of their search range
    (:func:`_bounds` about ``initial``, the range every stage searched):
    name -> {"side": "lower" | "upper", "bound": the end's value, "kind"}.

    ``kind`` is ``"search range"`` for the ends of a log-ratio's range
    (:data:`SEARCH_FACTOR` either way of the initial value): there the
    range, not the record, stopped the parameter, so the record would take
    it further and either the range is too narrow for this arm (start from
    an arm closer to it) or the parameter stands in for something the model
    lacks (an arm outside its family). It is ``"physical limit"`` where
    the end is the physics' own (a rigid chamber's coupling of 0, a
    hardening fraction below 1, a length beyond the rest length): a value
    there is an answer, not a warning. Within :data:`AT_BOUND` of the
    range's width counts as at the end."""
    lo, hi = _bounds(names, initial)
    factor = np.log(SEARCH_FACTOR)
    out = {}
    for n, a, b in zip(names, lo, hi, strict=True):
        th = _theta(initial, n, getattr(fitted, n))
        tol = AT_BOUND * (b - a)
        side = "lower" if th <= a + tol else "upper" if th >= b - tol else None
        if side is None:
            continue
        end = a if side == "lower" else b
        searched = n not in ADDITIVE and np.isclose(abs(end), factor)
        out[n] = {
            "side": side,
            "bound": _value(initial, n, end),
            "kind": "search range" if searched else "physical limit",
        }
    return out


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
        skip_s: float = SETTLE_SECTION_S,
    ):
        self.rec, self.valves, self.initial = rec, valves, initial
        self.n_sub = openloop.steps_per_row(rec.dt, max_step_s)
        self.delivered = openloop.valve_outputs(valves, rec.commands, rec.dt, self.n_sub)
        self.rows = rows
        self.tip_sigma, self.p_sigma = tip_sigma_m, pressure_sigma_pa
        keep = np.zeros(len(rec.t), bool)
        keep[rows] = True
        keep &= after_settle(rec, skip_s)
        self.tip_rows = keep & np.all(np.isfinite(rec.tip), axis=1)
        self.p_rows = keep & (np.all(np.isfinite(rec.chamber), axis=1) if rec.chamber is not None else False)
        self.n_rows = int(np.flatnonzero(keep)[-1]) + 1 if keep.any() else 0
        self.h = rec.dt / self.n_sub
        # of each settled hold it simulates
        ends = np.flatnonzero(hold_ends(rec, SETTLE_S, end=self.n_rows, skip_s=skip_s))
        # one per pose: a record holds its levels again and again (the excitation's
        # estimation part: 321 hold ends, 33 distinct commands), and the same
        # pose has the same modes; the last hold of each, the most settled
        _, last = np.unique(np.round(rec.commands[ends][::-1]), axis=0, return_index=True)
        self.hold_ends = np.sort(ends[::-1][last])

    def states(self, param_sets):
        """(models, states (B, n_rows, NX)) of the parameter sets over the simulated rows."""
        models = [derive_model(p) for p in param_sets]
        return models, self._simulate(models)

    def _simulate(self, models) -> np.ndarray:
        return openloop.states(models, self.delivered, self.rec.dt, self.n_sub, self.n_rows)

    def trial_states(self, param_sets) -> list:
        """[(model, states)] of a fit's trial parameter sets, (None, None)
        for a set :func:`derive_model` rejects (two parameters inside their
        own bounds can still contradict each other: a bend offset past the
        full length): such a set is a wall, like a model that diverges
        (:meth:`wall`). The others are simulated in one batch, as
        :meth:`states` would."""
        models = [derived(p) for p in param_sets]
        good = [m for m in models if m is not None]
        xs = iter(self._simulate(good) if good else [])
        return [(m, next(xs)) if m is not None else (None, None) for m in models]

    def wall(self, *, tip_too: bool = True) -> np.ndarray:
        """The residuals of a parameter set the fit must not enter: all non-finite
        (:meth:`residuals_of` of a tip and pressures that are nowhere, with its
        ``tip_too``)."""
        return self.residuals_of(
            np.full((self.n_rows, 3), np.nan), np.full((self.n_rows, len(CHANNELS)), np.nan), tip_too=tip_too
        )

    def integrable(self, model, x) -> bool:
        """Can the station's RK4 step (``h``) hold ``model`` at the poses
        ``x`` (n_rows, NX) takes at the end of every settled hold, and at
        the fold (:func:`folded_states`: a record's holds may never rest
        there, every trial from a vented arm passes it)
        (:func:`rk4_amplification`)? Every trial model of the fit must: one
        that cannot is given non-finite residuals, which the optimiser
        treats as a wall (it shortens its step), so the fit never ends on
        modes stiffer than the step that will run them. The wall is drawn
        at a step :data:`STEP_MARGIN` longer than ``h``: a fit pressed
        against it ends with its stiffest mode just inside, and a pose the
        wall did not check (another hold of a pose it did, a held-out one:
        the exported model's :func:`step_stability`) must not be just outside."""
        poses = np.vstack([x[self.hold_ends], folded_states(model)])
        amplification, _ = rk4_amplification(model, poses, self.h * (1.0 + STEP_MARGIN))
        return bool(np.all(amplification <= 1.0 + STEP_TOLERANCE))

    def residuals_of_states(self, model, x, tip, *, tip_too: bool = True) -> np.ndarray:
        """:meth:`residuals_of` for one simulation (its states ``x`` and the
        ``tip`` they give, with its ``tip_too``); the :meth:`wall` where
        ``model`` is None (:func:`derived` rejected it) or not :meth:`integrable`."""
        if model is None or not self.integrable(model, x):
            return self.wall(tip_too=tip_too)
        return self.residuals_of(tip, x[:, dynamics.P], tip_too=tip_too)

    def noise_levels(self, residuals) -> tuple[float, float]:
        """(tip σ, pressure σ) that make each group's normalised residuals
        unit-variance (a robust scale: 1.4826 × median absolute residual),
        each at least :data:`NOISE_FLOOR` of its nominal σ, and the
        pressures' at least their nominal σ (:data:`PRESSURE_FLOOR`) when
        the model misses the tip by more than :data:`ADEQUATE_NOISE` of the
        camera's σ (root mean square: the robust scale would hide the
        transients a model cannot follow behind its well-fitted holds): a residual's scale is the
        readings' noise only where the model can follow them, and a model
        that cannot follow the tip may follow chambers that are mere lags of
        their valves while it gets the arm wrong; their weight then stops at
        their sensor's accuracy. (Where the model is right, noise-free
        readings keep the weight that pins what the tip sees poorly.)"""
        n_tip = int(self.tip_rows[: self.n_rows].sum()) * 3
        r_tip, r_p = residuals[:n_tip], residuals[n_tip:]

        def spread(r):
            return float(1.4826 * np.median(np.abs(r))) if r.size else 1.0

        tip = max(spread(r_tip), NOISE_FLOOR)
        misses = r_tip.size > 0 and float(np.sqrt(np.mean(r_tip**2))) > ADEQUATE_NOISE
        floor = PRESSURE_FLOOR if misses else NOISE_FLOOR
        return float(self.tip_sigma * tip), float(self.p_sigma * max(spread(r_p), floor))

    def residuals_of(self, tip, pressure, *, tip_too: bool = True) -> np.ndarray:
        """Stacked normalised residuals for one simulation ((rows, 3), (rows, 5));
        ``tip_too=False``: the pressure readings' alone (where the record has them)."""
        n = self.n_rows
        r = []
        if tip_too or self.rec.chamber is None:
            r.append(((tip - self.rec.tip[:n])[self.tip_rows[:n]] / self.tip_sigma).ravel())
        if self.rec.chamber is not None:
            r.append(((pressure - self.rec.chamber[:n])[self.p_rows[:n]] / self.p_sigma).ravel())
        return np.concatenate(r)


def derived(params: ArmParams):
    """:func:`derive_model` of ``params``, or None where it rejects them."""
    try:
        return derive_model(params)
    except ValueError:
        return None


#: the statics stage's residual (in σ) for a parameter set :func:`derive_model`
#: rejects: finite, so that scipy's own finite differences stay finite, and far
#: above any real miss, so that a step there is refused
STATICS_WALL = 1e6


def after_settle(rec: Record, skip_s: float = SETTLE_SECTION_S) -> np.ndarray:
    """Rows from ``skip_s`` after the record's first: past the excitation's
    start-up section, where the arm comes from wherever it was and its
    ``pea`` chamber is then vented. Neither its residuals nor its holds are
    fitted: its first hold is not settled in the sense of the others (on
    the default arm the tip was still 6 mm from its rest after 5.8 s), and
    it is followed by a vent. Nor are the rows of the record's ``settle``
    (an experiment resumed after an interruption: each later part starts
    with a settle of its own, from wherever the arm was left)."""
    keep = rec.t >= rec.t[0] + skip_s
    return keep if rec.settle is None else keep & ~rec.settle


def settled_rows(rec: Record, settle_s: float = SETTLE_S, skip_s: float = SETTLE_SECTION_S) -> np.ndarray:
    """Rows past the start-up section (:func:`after_settle`) whose command
    has been constant for ``settle_s`` and whose tip was seen."""
    changed = np.r_[True, np.any(np.diff(rec.commands, axis=0) != 0, axis=1)]
    last = np.maximum.accumulate(np.where(changed, np.arange(len(rec.t)), 0))
    age = rec.t - rec.t[last]
    return (age >= settle_s) & np.all(np.isfinite(rec.tip), axis=1) & after_settle(rec, skip_s)


#: the fewest frame triples in settled holds that measure the camera's noise
MIN_NOISE_FRAMES = 30


def record_tip_noise(rec: Record, settle_s: float = SETTLE_S) -> float | None:
    """The tip's noise σ (m) measured from the record alone, no model: the
    scatter of the second difference of consecutive frames of one settled
    hold (rows of :func:`settled_rows`, the same command, spanning less than
    ``settle_s``), per axis ``1.4826 median |x[k+1] - 2 x[k] + x[k-1]| / √6``
    (a robust scale of three noisy frames' second difference, whose variance
    is 6 σ²; a creep left in a hold, locally a straight line, cancels: first
    differences read 0.58 mm on a 0.5 mm camera watching an arm whose slow
    pea line still creeps 3 s into a hold, second differences 0.50 mm), the
    root mean square over the axes. None where the record has fewer than
    :data:`MIN_NOISE_FRAMES` such triples.

    Why not only the fit's own residual scale (``noise["tip_m"]``): that is
    the noise *plus* the model's error, and a model millimetres off inflates
    it to its own error (the Cosserat rod: 5 mm against a 0.5 mm camera),
    so a rule that asks a richer structure to gain a share of "the noise"
    would ask it to gain a share of the error it is mending. Both figures
    are upper bounds of the camera's noise (this one adds any motion left in
    a hold that is not a straight line); :func:`selection_sigma` takes the
    smaller."""
    rows = np.flatnonzero(settled_rows(rec, settle_s))
    i, j, k = rows[:-2], rows[1:-1], rows[2:]
    same = np.all(rec.commands[i] == rec.commands[k], axis=1) & (rec.t[k] - rec.t[i] < settle_s)
    if int(same.sum()) < MIN_NOISE_FRAMES:
        return None
    d2 = rec.tip[k[same]] - 2.0 * rec.tip[j[same]] + rec.tip[i[same]]
    per_axis = 1.4826 * np.median(np.abs(d2), axis=0) / np.sqrt(6.0)
    return float(np.sqrt(np.mean(per_axis**2)))


def _fit_statics(rec, valves, initial, names, rows, tip_sigma):
    """Stage 1: rest poses of the settled holds."""
    sel = settled_rows(rec)
    sel[rows.stop :] = False
    p_rest = target_pressure(valves, rec.commands[sel])
    measured = rec.tip[sel]

    def fun(theta):
        m = derived(_with(initial, names, theta, initial))
        if m is None:  # a wall (derived): refused as a step
            return np.full(measured.size, STATICS_WALL)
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


def onset_start(initial: ArmParams) -> ArmParams:
    """Where a fit that frees the actuation onset of an arm without one
    starts: the onset at the arm's fold preload, the preload at
    :data:`ONSET_START_PRELOAD_FRACTION` of it (its search range is then
    around that). Measured on a Cosserat rod actuated through rest strain
    (``docs/model_fit.md``): from the fold's own start the onset ended at
    370 Pa with the preload at 3 kPa, and the model's PID trial missed the
    rod by 4.4 mm in z; from this one 3.9 mm."""
    return dc.replace(
        initial,
        elongation_onset_pa=initial.elongation_preload_pa,
        elongation_preload_pa=ONSET_START_PRELOAD_FRACTION * initial.elongation_preload_pa,
    )


class NonFiniteStart(ValueError):
    """The model at a fit's starting point does not simulate to finite values."""


#: a simulated stage stops when a step lowers its cost by less than this fraction
#: (scipy's default is 1e-8): on a record's ~30,000 residuals in units of their
#: σ, a cost of ~10⁴ changing by 10⁻² is a hundredth of the Δχ² = 1 that moves a
#: parameter by one standard error, and the last iterations of a fit on a flat
#: minimum (the Cosserat rod's correction refits) cost up to 20 s each
COST_TOLERANCE = 1e-6
#: where a start on the wall of diverging models steps back to, as fractions of
#: the way from a known-good point (:func:`solve`'s ``fallback``)
BACK_OFF = (0.999, 0.99, 0.9, 0.5, 0.0)


def solve(residual_sets, theta0, lo, hi, max_nfev: int, fallback=None):
    """``least_squares`` with the fit's robust loss on ``theta`` within
    [lo, hi]; ``residual_sets(list of theta)`` gives each one's residual
    vector, so a forward-difference Jacobian (step 1e-4) is one batch of
    simulations (one compiled parallel loop).

    A stage that ended on the wall of models the step cannot integrate
    (:meth:`Problem.integrable`) hands the next one a start a rounding away
    from it: with ``fallback`` (a point known to simulate, the previous
    stage's start) a start that does not simulate steps back towards it
    (:data:`BACK_OFF`, all tried in one batch) before the fit gives up."""

    def jac(theta):
        tasks.check_cancelled()  # a candidate no longer needed stops here (tasks.Task.cancel)
        # forward steps, but backward where a forward one would leave the bounds (a
        # parameter at its upper bound: the arm may reject the value past it)
        h = np.where(theta + 1e-4 <= hi, 1e-4, -1e-4)
        r = residual_sets([theta] + [theta + h[i] * e for i, e in enumerate(np.eye(len(theta)))])
        cols = [(r[i + 1] - r[0]) / h[i] for i in range(len(theta))]
        bad = [i for i, c in enumerate(cols) if not np.all(np.isfinite(c))]
        if bad:  # a step whose model diverges (a mode the integrator cannot follow): the other side
            back = residual_sets([theta - h[i] * np.eye(len(theta))[i] for i in bad])
            for i, rb in zip(bad, back, strict=True):
                c = (r[0] - rb) / h[i]
                cols[i] = c if np.all(np.isfinite(c)) else np.zeros_like(r[0])  # neither: not moved now
        return np.column_stack(cols)

    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    if not np.all(np.isfinite(residual_sets([theta0])[0])) and fallback is not None:
        back = np.clip(np.asarray(fallback, dtype=float), lo + 1e-9, hi - 1e-9)
        tries = [back + f * (theta0 - back) for f in BACK_OFF]
        finite = [bool(np.all(np.isfinite(r))) for r in residual_sets(tries)]
        theta0 = tries[finite.index(True)] if any(finite) else theta0
    if not np.all(np.isfinite(residual_sets([theta0])[0])):
        raise NonFiniteStart(
            "the model at the fit's starting point does not simulate to finite values, or has modes "
            "stiffer than its step can integrate"
        )

    def fun(theta):
        tasks.check_cancelled()
        return residual_sets([theta])[0]

    return optimize.least_squares(
        fun,
        theta0,
        jac=jac,
        bounds=(lo, hi),
        loss="soft_l1",
        f_scale=ROBUST_SCALE,
        x_scale=1.0,
        ftol=COST_TOLERANCE,
        max_nfev=max_nfev,
    )


def _fit_dynamic(problem: Problem, base: ArmParams, names, theta0, max_nfev, fallback=None):
    initial = problem.initial

    def residual_sets(thetas):
        trials = problem.trial_states([_with(base, names, th, initial) for th in thetas])
        return [
            problem.wall() if m is None else problem.residuals_of_states(m, x, dynamics.tip_position(m, x))
            for m, x in trials
        ]

    lo, hi = _bounds(names, initial)
    return solve(residual_sets, theta0, lo, hi, max_nfev, fallback)


#: the modes' natural frequencies, which :func:`integrable_start` slows
MODE_FREQUENCIES = ("elongation_natural_frequency_rad_s", "bending_natural_frequency_rad_s")
#: how :func:`integrable_start` slows a start: this factor per try, at most this many tries
SLOWER_START, START_TRIES = 0.85, 8


def integrable_start(problem: Problem, arm: ArmParams, free) -> tuple[ArmParams, float]:
    """``arm``, or the first of it with its free mode frequencies (those of
    :data:`MODE_FREQUENCIES` in ``free``) slowed by :data:`SLOWER_START`
    per try whose residuals are finite (:meth:`Problem.residuals_of_states`:
    the wall of a rejected, diverging or not :meth:`Problem.integrable`
    model, as every stage's start is judged by :func:`solve`); and the
    factor applied (1: none).

    The statics stage fits the loads and springs from the settled holds
    alone, with the initial arm's modes: a preload or a gravity load moved
    there changes the stiffness at the fold under a natural frequency that
    did not move, and the mode can end beyond what the step holds (the
    Cosserat rod refitted from its own fitted arm: every start of the
    chambers' stage was a wall and the fit could not start). The dynamics
    stages fit those frequencies anyway; they only need a start they can
    run. Where no try runs, ``arm`` comes back unchanged and the stage
    after says it cannot start, as before."""
    names = [n for n in MODE_FREQUENCIES if n in free]
    for k in range(START_TRIES + 1 if names else 1):
        f = SLOWER_START**k
        trial = dc.replace(arm, **{n: getattr(arm, n) * f for n in names})
        ((m, x),) = problem.trial_states([trial])
        tip = None if m is None else dynamics.tip_position(m, x)
        if np.all(np.isfinite(problem.residuals_of_states(m, x, tip))):
            return trial, f
    return arm, 1.0


def _fit_chambers(problem: Problem, base: ArmParams, names, max_nfev):
    """The chambers' parameters ``names`` (gas lags, volume couplings,
    exhaust ratios) from the pressure readings alone, the arm's statics
    fitted and its modes as ``base``'s (they move the chambers only through
    the volume couplings), from two starts: ``base``'s couplings and rigid
    chambers (couplings 0). A chamber slowed by the volume its structure
    opens and one that is a slow lag of its line fill alike at first; fitted
    from the wrong one, a rigid chamber ends as a fast gas lag with a large
    coupling, chattering at every step of a staircase command where its
    readings are smooth (``docs/model_fit.md``, "It works in three stages").
    Returns (the lower-cost least-squares result, which start it came from)."""
    initial = problem.initial

    def residual_sets(thetas):
        out = []
        for m, x in problem.trial_states([_with(base, names, th, initial) for th in thetas]):
            out.append(problem.residuals_of_states(m, x, None, tip_too=False))
        return out

    lo, hi = _bounds(names, initial)
    own = np.array([_theta(initial, k, getattr(base, k)) for k in names])
    rigid = np.array(
        [
            _theta(initial, k, 0.0) if k.endswith("volume_coupling") else t
            for k, t in zip(names, own, strict=True)
        ]
    )
    best = None
    starts = (("the arm's couplings", own), ("rigid chambers", rigid))
    runs = [
        tasks.spawn(f"chambers from {label}", solve, residual_sets, start, lo, hi, max_nfev, own)
        for label, start in starts
    ]
    for (label, _), run in zip(starts, runs, strict=True):
        try:
            r = run.result()
        except NonFiniteStart:
            continue
        if best is None or r.cost < best[0].cost:
            best = (r, label)
    if best is None:
        raise NonFiniteStart("no start of the chambers' fit simulates at the station's step")
    return best


def holdout_rmse(measured_tip, simulated_tip, split: int, keep=None) -> list:
    """Tip RMSE per axis on rows from ``split`` on (where a frame was seen,
    and ``keep``, if given: :func:`after_settle`)."""
    seen = np.all(np.isfinite(measured_tip), axis=1)
    seen[:split] = False
    if keep is not None:
        seen &= keep
    err = simulated_tip[seen] - measured_tip[seen]
    return [float(x) for x in np.sqrt(np.mean(err**2, axis=0))]


#: the tip speeds (m/s, of the fitted model) that bound the held-out breakdown's bands
#: (:func:`holdout_breakdown`): about at rest, a controller's moves, fast swings
BREAKDOWN_SPEEDS_M_S = (0.05, 0.3)


def hold_ends(
    rec: Record, min_hold_s: float = 1.0, *, end: int | None = None, skip_s: float = SETTLE_SECTION_S
) -> np.ndarray:
    """The last row with a frame of each hold whose frame is at least
    ``min_hold_s`` after the command last changed: where the arm has had
    longest to settle. Rows from ``end`` on are not looked at (a hold they
    cut ends before them), nor those of the first ``skip_s``
    (:func:`after_settle`)."""
    n = len(rec.t) if end is None else min(int(end), len(rec.t))
    changed = np.r_[True, np.any(np.diff(rec.commands[:n], axis=0) != 0, axis=1)]
    starts = np.flatnonzero(changed)
    ends = np.r_[starts[1:], n]
    seen = np.all(np.isfinite(rec.tip[:n]), axis=1)
    out = np.zeros(len(rec.t), bool)
    for a, b in zip(starts, ends, strict=True):
        rows = np.flatnonzero(seen[a:b])
        if len(rows) and rec.t[a + rows[-1]] - rec.t[a] >= min_hold_s:
            out[a + rows[-1]] = True
    return out & after_settle(rec, skip_s)


def holdout_breakdown(rec: Record, simulated_tip, split: int) -> dict:
    """Where the held-out tip error is: the held-out RMSE per axis at the
    end of each hold (:func:`hold_ends`), and by the tip speed of the model
    (``simulated_tip`` (n, 3) over the record) in the bands of
    :data:`BREAKDOWN_SPEEDS_M_S`, each with its rows and its share of the
    held-out mean square error. A model can be right at rest and miss the
    fastest swings' timing, or the other way round; one figure does not
    say which (``docs/model_fit.md``, "A verdict on the model")."""
    seen = np.all(np.isfinite(rec.tip), axis=1) & after_settle(rec)
    seen[:split] = False
    err2 = (simulated_tip - rec.tip) ** 2
    total = float(np.sum(err2[seen])) or 1.0
    speed = np.linalg.norm(np.gradient(simulated_tip, rec.t, axis=0), axis=1)
    edges = (0.0, *BREAKDOWN_SPEEDS_M_S, np.inf)

    def part(rows) -> dict:
        rows = rows & seen
        n = int(rows.sum())
        rmse = [float(x) for x in np.sqrt(np.mean(err2[rows], axis=0))] if n else None
        return {"rows": n, "rmse_m": rmse, "share_of_mean_square": float(np.sum(err2[rows]) / total)}

    bands = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        rows = (speed >= lo) & (speed < hi)
        bands.append({"speed_m_s": [lo, hi if np.isfinite(hi) else None], **part(rows)})
    return {"hold_ends": part(hold_ends(rec)), "by_model_tip_speed": bands}


#: how many of the estimation part's worst settled holds the report names
WORST_HOLDS = 3


def settled_hold_errors(rec: Record, simulated_tip, split: int, count: int = WORST_HOLDS) -> dict:
    """How the model's rest poses miss the estimation part's settled holds:
    the error at the end of each hold that lasted at least :data:`SETTLE_S`
    (:func:`hold_ends`, rows before ``split``), as the RMSE per axis, the
    median error's norm, and the ``count`` worst holds with their time,
    command and error. The held-out figures say how much a model misses; a
    hold the model misses by several times the others says *where* its static
    map fails (a rod longer than the scenario's arm is missed most at its
    fold, the vented hold and the one just past the preload: docs/model_fit.md,
    "Two more rods"), a region the held-out part may never visit."""
    ends = np.flatnonzero(hold_ends(rec, SETTLE_S, end=split))
    err = np.asarray(simulated_tip)[ends] - rec.tip[ends]
    ok = np.all(np.isfinite(err), axis=1)
    ends, err = ends[ok], err[ok]
    if not len(ends):
        return {"holds": 0, "rmse_m": None, "median_error_m": None, "worst": []}
    norm = np.linalg.norm(err, axis=1)
    worst = [
        {
            "t_s": float(rec.t[ends[i]]),
            "command_pa": [float(x) for x in rec.commands[ends[i]]],
            "error_m": [float(x) for x in err[i]],
            "error_norm_m": float(norm[i]),
        }
        for i in np.argsort(-norm, kind="stable")[:count]
    ]
    return {
        "holds": int(len(ends)),
        "rmse_m": [float(x) for x in np.sqrt(np.mean(err**2, axis=0))],
        "median_error_m": float(np.median(norm)),
        "worst": worst,
    }


#: a settled hold missed by more than this many times the median hold's error ...
HOLD_OUTLIER_FACTOR = 4.0
#: ... and by more than this many camera σ is a pose the model's static map does not follow
HOLD_OUTLIER_SIGMA = 10.0


def far_holds(holds: dict | None, tip_sigma_m: float) -> list[dict]:
    """The worst settled holds (:func:`settled_hold_errors`) the model misses
    by more than :data:`HOLD_OUTLIER_FACTOR` times the median hold and by more
    than :data:`HOLD_OUTLIER_SIGMA` camera σ: one region of the static map
    fails while the rest holds, which the held-out figures may never show."""
    if not holds or not holds["holds"]:
        return []
    limit = max(HOLD_OUTLIER_FACTOR * holds["median_error_m"], HOLD_OUTLIER_SIGMA * tip_sigma_m)
    return [w for w in holds["worst"] if w["error_norm_m"] > limit]


def at_the_fold(far: list[dict]) -> bool:
    """Are these holds (:func:`far_holds`) all the extension's alone, every bellows
    vented? Then it is where the PEAs start to extend that the model fails."""
    return bool(far) and all(not any(w["command_pa"][1:]) for w in far)


def fit_one(
    rec: Record,
    valves: ValveParams,
    initial: ArmParams,
    *,
    max_step_s: float = 0.025,
    hysteresis: bool = False,
    mode_scaling: bool = False,
    elasticity: bool = False,
    holdout: float = 0.3,
    tip_sigma_m: float = TIP_SIGMA_M,
    pressure_sigma_pa: float = 200.0,
    max_nfev: int = 200,
    progress=None,
    also: tuple = (),
    hold: tuple = (),
    statics_seen=None,
) -> FitResult:
    """Fit ``initial`` to ``rec`` in the three stages of the module docstring,
    in one structure (``hysteresis``: also fit the loop's width;
    ``mode_scaling``: also the bending modes' length exponent; ``elasticity``:
    also the nonlinear elasticity, from the statics on); ``progress(text)``,
    if given, hears of each stage as it starts; ``statics_seen(scale)``, if
    given, hears the robust scale (1.4826 × median |residual|, m) of the
    statics stage's tip residuals per axis over the settled holds once that
    stage ends (a few holds a model misses by millimetres, a slow chamber
    still settling, do not move it)."""
    t0 = time.perf_counter()
    say = progress or (lambda text: None)
    split = int(round(len(rec.t) * (1 - holdout)))
    est = slice(0, split)
    stages = []
    check_names(also, hold)
    rich = [n for n in ELASTICITY_PARAMETERS if n not in hold] if elasticity else []
    dynamic = (*DYNAMIC_PARAMETERS, *CHAMBER_PARAMETERS)
    s_names = [n for n in (*STATIC_PARAMETERS, *also, *rich) if n not in hold and n not in dynamic]
    if elasticity:  # from inside its bounds: the linear, unstiffened arm is their edge
        initial = dc.replace(
            initial, **{n: v for n, v in ELASTICITY_START.items() if getattr(initial, n) == ADDITIVE[n][0]}
        )
    if {ONSET, "elongation_preload_pa"} <= set(s_names) and initial.elongation_onset_pa == 0:
        initial = onset_start(initial)  # (a preload held at the lab's value stays, the onset from 0)
    say("stage 1/3: statics from the settled holds")
    r1, n_holds = _fit_statics(rec, valves, initial, s_names, est, tip_sigma_m)
    stages.append(_stage("statics (settled holds)", s_names, r1, n_holds))
    if statics_seen is not None:
        statics_seen(1.4826 * np.median(np.abs(r1.fun.reshape(-1, 3)), axis=0) * tip_sigma_m)
    statics_fitted = _with(initial, s_names, r1.x, initial)
    d_names = [n for n in DYNAMIC_PARAMETERS if n not in hold]
    if rec.chamber is not None:
        d_names += [n for n in CHAMBER_PARAMETERS if n not in hold]
    d_names += [n for n in also if n in dynamic and n not in d_names]
    d_names += list(HYSTERESIS_PARAMETERS) if hysteresis else []
    d_names += [n for n in MODE_SCALING_PARAMETERS if n not in hold] if mode_scaling else []
    if hysteresis and initial.hysteresis_pressure_pa <= 0:
        initial = dc.replace(initial, hysteresis_pressure_pa=200.0)
        statics_fitted = dc.replace(statics_fitted, hysteresis_pressure_pa=200.0)
    if mode_scaling and initial.bending_inertia_length_exponent == 0:
        initial = dc.replace(initial, bending_inertia_length_exponent=MODE_SCALING_START)
        statics_fitted = dc.replace(statics_fitted, bending_inertia_length_exponent=MODE_SCALING_START)
    problem = Problem(
        rec,
        valves,
        initial,
        max_step_s=max_step_s,
        tip_sigma_m=tip_sigma_m,
        pressure_sigma_pa=pressure_sigma_pa,
        rows=est,
    )
    statics_fitted, slowed = integrable_start(problem, statics_fitted, d_names)
    if slowed != 1.0:
        say(f"  the statics' arm is too stiff for the station's step: modes start {slowed:.2f} times slower")
    c_names = [n for n in (*GAS_PARAMETERS, *CHAMBER_PARAMETERS) if n in d_names]
    if rec.chamber is not None and c_names:
        say("stage 2/3: the chambers from their readings, then dynamics on the estimation part")
        rc, start = _fit_chambers(problem, statics_fitted, c_names, max_nfev)
        stages.append(
            _stage(f"chambers (pressure readings, from {start})", c_names, rc, int(problem.p_rows.sum()))
        )
        statics_fitted = _with(statics_fitted, c_names, rc.x, initial)
    else:
        say("stage 2/3: dynamics on the estimation part")
    theta_d = np.array([_theta(initial, k, getattr(statics_fitted, k)) for k in d_names])
    r2 = _fit_dynamic(problem, statics_fitted, d_names, theta_d, max_nfev)
    stages.append(_stage("dynamics (estimation part)", d_names, r2, int(problem.tip_rows.sum())))
    names = s_names + d_names
    theta_all = np.r_[r1.x, r2.x]
    say("stage 3/3: all parameters, then again with the record's own noise levels")
    stage2_start = np.r_[r1.x, theta_d]  # it simulated: stage 2 started there
    r3 = _fit_dynamic(problem, initial, names, theta_all, max_nfev, stage2_start)
    # the record's own noise levels (tip, pressures), then refit with them:
    # the two kinds of residual weigh by what they really scatter
    tip_sigma, p_sigma = problem.noise_levels(r3.fun)
    problem.tip_sigma, problem.p_sigma = tip_sigma, p_sigma
    r3 = _fit_dynamic(problem, initial, names, r3.x, max_nfev, stage2_start)
    stages.append(_stage("all parameters", names, r3, int(problem.tip_rows.sum())))
    fitted = _with(initial, names, r3.x, initial)
    se, undetermined = _uncertainty(names, fitted, r3)
    # both models over the whole record, once: the held-out figures and the plots
    tips, pressures = openloop.simulate(
        [derive_model(initial), derive_model(fitted)], problem.delivered, rec.dt, problem.n_sub, len(rec.t)
    )
    return FitResult(
        problem=problem,
        valves=valves,
        simulated_tip=tips,
        simulated_pressure=pressures,
        initial=initial,
        fitted=fitted,
        names=names,
        standard_error=se,
        undetermined=undetermined,
        rmse_before_m=holdout_rmse(rec.tip, tips[0], split, after_settle(rec)),
        rmse_after_m=holdout_rmse(rec.tip, tips[1], split, after_settle(rec)),
        stages=stages,
        wall_time_s=time.perf_counter() - t0,
        converged=bool(r3.status > 0),
        split_index=split,
        split_time_s=float(rec.t[split]),
        noise={
            "tip_m": tip_sigma,
            "tip_measured_m": record_tip_noise(rec),
            "pressure_pa": p_sigma if rec.chamber is not None else None,
        },
    )


def _uncertainty(names, fitted: ArmParams, r) -> tuple[dict, dict]:
    """(standard errors, undetermined parameters) from a least-squares result
    whose residuals are in units of their own scatter (module docstring)."""
    # standard errors (log-ratio -> physical: dv = v dθ); the residuals are
    # now in units of their own scatter
    jac = r.jac
    dof = max(1, jac.shape[0] - jac.shape[1])
    s2 = float(np.sum(r.fun**2)) / dof
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    se_theta = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se = {
        n: float(s if n in ADDITIVE else getattr(fitted, n) * s) for n, s in zip(names, se_theta, strict=True)
    }
    undetermined = {
        n: f"relative standard error {s:.2f}"
        for n, s in zip(names, se_theta, strict=True)
        if not s <= UNDETERMINED and n not in ADDITIVE
    }
    for n in names:  # an offset is determined when its standard error is small against its range
        if n in ADDITIVE and not se[n] <= UNDETERMINED * (ADDITIVE[n][1] - ADDITIVE[n][0]):
            undetermined[n] = f"standard error {se[n]:.3g}"
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_theta, se_theta)
    for i, j in zip(*np.triu_indices(len(names), 1), strict=True):
        if abs(corr[i, j]) > CORRELATED:  # the data see mostly a combination of the two
            for a, b in ((i, j), (j, i)):
                if se_theta[a] > UNDETERMINED / 3:
                    undetermined.setdefault(names[a], f"correlated with {names[b]} ({corr[i, j]:+.3f})")
    return se, undetermined


# --- the valves -------------------------------------------------------------------------------

#: dead zones (Pa) a channel's profile is searched over
DEAD_ZONE_GRID_PA = np.arange(0.0, 8001.0, 100.0)
#: DAC resolutions (bits; 0 = none) a channel is tried with
DAC_BITS = (0, 8, 10, 12, 14, 16)
#: a discrete valve value replaces the scenario's only when the likelihood-ratio
#: statistic 2 Δcost exceeds this (χ² with one degree of freedom at 1 %)
LIKELIHOOD_RATIO_1PCT = 6.63
#: the valves' lags are fitted within this factor of the scenario's
VALVE_LAG_RANGE = (0.05, 10.0)


def _same_valves(a: ValveParams, b: ValveParams) -> bool:
    """Do ``a`` and ``b`` give every channel the same valve law?"""
    x, y = bank(a), bank(b)
    return all(
        np.allclose(per_channel(x, f), per_channel(y, f))
        for f in ("dead_zone_pa", "fill_s", "exhaust_s", "dac_bits")
    ) and (x.voltage_min_v, x.voltage_max_v, x.pressure_min_pa, x.pressure_max_pa) == (
        y.voltage_min_v,
        y.voltage_max_v,
        y.pressure_min_pa,
        y.pressure_max_pa,
    )


def _flat_bottom(costs, best: int, tol: float) -> tuple[int, int]:
    """The contiguous run of grid points around ``best`` whose cost is within
    ``tol`` of its: a dead zone's cost is flat between the commands the
    record visits, and the middle of that run is the estimate."""
    lo = hi = best
    while lo > 0 and costs[lo - 1] <= costs[best] + tol:
        lo -= 1
    while hi < len(costs) - 1 and costs[hi + 1] <= costs[best] + tol:
        hi += 1
    return lo, hi


def _robust_cost(r) -> float:
    """The soft-L1 cost ``least_squares`` minimises (knee at :data:`ROBUST_SCALE`)."""
    z = (np.asarray(r) / ROBUST_SCALE) ** 2
    return float(0.5 * ROBUST_SCALE**2 * np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)))


def _with_channel(valves: ValveParams, channel: str, **values) -> ValveParams:
    own = valves.channels.get(channel, ValveChannel())
    return dc.replace(valves, channels={**valves.channels, channel: dc.replace(own, **values)})


def _valve_residuals(problem: Problem, pairs) -> list:
    """The record's residuals for each (arm model, valves) pair: the chamber
    pressure readings' where the record has them (they see the valves
    directly; the tip would let the valves make up for what the arm's model
    lacks), else the tip's; non-finite (a wall) for a pair whose arm
    :func:`derive_model` rejected (None) or whose modes the station's step
    cannot hold (:meth:`Problem.integrable`: the valve stage frees the
    chambers' gas lags, whose shortest is the stiffest mode)."""
    rec = problem.rec
    good = [(m, v) for m, v in pairs if m is not None]
    states = iter([])
    if good:
        delivered = np.stack(
            [openloop.valve_outputs(v, rec.commands, rec.dt, problem.n_sub) for _, v in good]
        )
        states = iter(openloop.states([m for m, _ in good], delivered, rec.dt, problem.n_sub, problem.n_rows))
    pressures_only = rec.chamber is not None  # then the tip is not needed: not computed
    results = []
    for m, _ in pairs:
        s = None if m is None else next(states)
        tip = None if pressures_only or m is None else dynamics.tip_position(m, s)
        results.append(problem.residuals_of_states(m, s, tip, tip_too=False))
    return results


#: the chamber lags a valve's lag acts in series with: fitted beside the valves' (never kept),
#: with the volume couplings that lengthen them where the arm's fit fitted those
GAS_PARAMETERS = ("pea_gas_time_constant_s", "bellows_gas_time_constant_s")
#: the gas lags' lower bound, as a fraction of the initial arm's (the other parameters' is 0.2):
#: where a chamber is little more than its valve's lag, the valve takes the lag (it alone
#: fills and exhausts at different rates) and the chamber's gas lag all but vanishes; the
#: step's wall (:meth:`Problem.integrable`) still keeps it within what the station can run
GAS_LAG_FLOOR = 0.05
#: at most this many rounds of the valves' profiles and lags in turn (:func:`fit_valves`)
VALVE_ROUNDS = 3
#: χ² with ten degrees of freedom at 1 %: the fitted lags replace the scenario's only beyond this
LIKELIHOOD_RATIO_10DOF_1PCT = 23.21


def fit_valves(first: FitResult, valves: ValveParams, *, max_nfev: int = 100) -> tuple[ValveParams, dict]:
    """Each channel's dead zone, DAC resolution and filling / exhausting lags
    from the record, with the arm of ``first`` (a fit with ``valves``) held
    but for its chambers' gas lags, volume couplings and exhaust ratios (where
    ``first`` fitted them), which act in series with the valves' and are fitted
    beside them so that neither takes the other's part
    (``docs/model_fit.md``, "The valves"):

    * the lags as log-ratios to the scenario's (within
      :data:`VALVE_LAG_RANGE`) by least squares; they replace the
      scenario's only when the likelihood ratio against the gas lags alone
      beats :data:`LIKELIHOOD_RATIO_10DOF_1PCT`;
    * the dead zone by a profile: the record's cost for every dead zone of
      :data:`DEAD_ZONE_GRID_PA`, that channel's only (its effect is a step
      in the delivered pressure, invisible to a finite-difference slope);
      its interval is where 2 Δcost < 1 (about one standard error), the
      estimate the middle of the least-cost run, and the scenario's value
      stays unless the likelihood ratio says otherwise at 1 %;
    * the DAC resolution among :data:`DAC_BITS` and the scenario's by the
      same rule (:data:`LIKELIHOOD_RATIO_1PCT`);
    * then the lags again, with the dead zones and resolutions found, and
      the profiles again behind those lags, until the profiles choose what
      the lags were last fitted beside (at most :data:`VALVE_ROUNDS`
      profiles; the report says how many, and whether they settled). Where
      the first profiles keep the scenario's values, beside which the lags
      were first fitted, that is one profile and one lag fit.

    Returns (the fitted valves, the report)."""
    problem = first.problem
    arm0 = first.fitted
    b0 = bank(valves)
    lag0 = np.r_[per_channel(b0, "fill_s"), per_channel(b0, "exhaust_s")].astype(float)
    gas = (*GAS_PARAMETERS, *(n for n in CHAMBER_PARAMETERS if n in first.names))
    n_gas = len(gas)

    def pair(v, theta):
        """(the arm with theta's gas lags, ``v`` with theta's valve lags; none: the scenario's)."""
        arm = _with(arm0, gas, theta[:n_gas], arm0)
        if len(theta) > n_gas:
            lags = lag0 * np.exp(theta[n_gas:])
            for k, ch in enumerate(CHANNELS):
                v = _with_channel(
                    v, ch, time_constant_s=float(lags[k]), exhaust_time_constant_s=float(lags[5 + k])
                )
        return derived(arm), v  # None: an arm past its own limits, a wall

    gas_lo, gas_hi = _bounds(gas, arm0)

    def fit_lags(v, theta0):
        lo = np.r_[gas_lo, np.full(len(theta0) - n_gas, np.log(VALVE_LAG_RANGE[0]))]
        hi = np.r_[gas_hi, np.full(len(theta0) - n_gas, np.log(VALVE_LAG_RANGE[1]))]
        return solve(
            lambda thetas: _valve_residuals(problem, [pair(v, th) for th in thetas]), theta0, lo, hi, max_nfev
        )

    def lags_test(v, start):
        """(theta, least-squares result, likelihood ratio, accepted) of the lags against the gas alone."""
        null = fit_lags(v, start[:n_gas])
        # from the gas lags found, with the valve lags of ``start`` or the scenario's, whichever
        # costs less there: the scenario's is the null's own point, so the full fit never starts
        # above it (valve lags fitted beside other gas lags can, and stuck there, the lags of
        # a rod's valves were refused with a likelihood ratio of -14558)
        starts = [np.r_[null.x, start[n_gas:]], np.r_[null.x, np.zeros(10)]]
        costs = np.array([_robust_cost(r) for r in _valve_residuals(problem, [pair(v, th) for th in starts])])
        full = fit_lags(v, starts[int(np.argmin(np.where(np.isfinite(costs), costs, np.inf)))])
        ratio = 2.0 * (null.cost - full.cost)
        accepted = ratio > LIKELIHOOD_RATIO_10DOF_1PCT
        return (full.x if accepted else np.r_[null.x, np.zeros(10)]), full, float(ratio), bool(accepted)

    current = dc.replace(valves, channels=dict(valves.channels))
    base_cost = _robust_cost(_valve_residuals(problem, [pair(current, np.zeros(n_gas))])[0])
    theta, res, ratio, accepted = lags_test(current, np.zeros(n_gas + 10))
    model, current = pair(current, theta)

    def cost_of(sets):  # a set whose arm diverges costs infinitely much
        costs = np.array([_robust_cost(r) for r in _valve_residuals(problem, [(model, v) for v in sets])])
        return np.where(np.isfinite(costs), costs, np.inf)

    def dead_zone(v, k, ch):
        """(v with channel k's dead zone from its profile, its report)."""
        dz0 = float(channel_values(valves, "dead_zone_pa")[k])
        grid = np.union1d(DEAD_ZONE_GRID_PA, [dz0])
        costs = cost_of([_with_channel(v, ch, dead_zone_pa=float(d)) for d in grid])
        best = int(np.argmin(costs))
        if not np.isfinite(costs[best]):  # the arm diverges whatever the dead zone: the scenario's
            return v, {"initial": dz0, "fitted": dz0, "interval": [dz0, dz0], "determined": False}
        inside = grid[2 * (costs - costs[best]) < 1.0]
        lo, hi = _flat_bottom(costs, best, 1e-3)
        # the data must say so (likelihood ratio at 1 %) before the scenario's dead zone goes
        moved = 2 * (costs[grid == dz0][0] - costs[best]) > LIKELIHOOD_RATIO_1PCT
        dz = float(np.round(0.5 * (grid[lo] + grid[hi]))) if moved else dz0
        return _with_channel(v, ch, dead_zone_pa=dz), {
            "initial": dz0,
            "fitted": dz,
            "interval": [float(inside.min()), float(inside.max())],
            "determined": bool(inside.max() - inside.min() <= 1000.0),
        }

    def discrete(v):
        """(v with every channel's dead zone and DAC resolution from its profile, the report)."""
        report = {}
        for k, ch in enumerate(CHANNELS):
            v, dz_report = dead_zone(v, k, ch)
            bits0 = int(channel_values(valves, "dac_bits")[k])
            tried = sorted({*DAC_BITS, bits0})
            costs_b = dict(
                zip(tried, cost_of([_with_channel(v, ch, dac_bits=b) for b in tried]), strict=True)
            )
            best_bits = min(costs_b, key=costs_b.get)
            chosen = best_bits if 2 * (costs_b[bits0] - costs_b[best_bits]) > LIKELIHOOD_RATIO_1PCT else bits0
            v = _with_channel(v, ch, dac_bits=chosen)
            if chosen != bits0:  # a coarser DAC moves the levels the dead zone sits between: again
                v, dz_report = dead_zone(v, k, ch)
            runner_up = min(c for b, c in costs_b.items() if b != chosen)
            report[ch] = {
                "dead_zone_pa": dz_report,
                "dac_bits": {
                    "initial": bits0,
                    "fitted": chosen,
                    "likelihood_ratio_vs_initial": float(2 * (costs_b[bits0] - costs_b[chosen])),
                    "determined": bool(2 * (runner_up - costs_b[chosen]) > LIKELIHOOD_RATIO_1PCT),
                },
            }
        return v, report

    def found(v):  # what the profiles choose
        return tuple(channel_values(v, "dead_zone_pa")) + tuple(channel_values(v, "dac_bits"))

    # the profiles and the lags in turn: a lag fitted beside a wrong dead zone stands in
    # for it (a 0.5 kPa pea dead zone profiled behind lags fitted beside the scenario's
    # 4 kPa came out 0.75 kPa, its interval 0.7-0.8 kPa), so the dead zones are profiled again
    # behind the lags refitted with them, until the profiles choose what the lags were last
    # fitted beside: first the scenario's values (where the profiles keep them, as on an arm
    # behind its datasheet's valves, one profile and one lag fit are all it takes)
    rounds, settled, chosen_before = 0, False, found(current)
    while rounds < VALVE_ROUNDS:
        current, report = discrete(current)
        rounds += 1
        if found(current) == chosen_before:  # the lags were last fitted with these very values
            settled = True
            break
        chosen_before = found(current)
        # the lags again, from the scenario's, with the dead zones and resolutions found
        _, restart = pair(current, np.r_[theta[:n_gas], np.zeros(10)])
        theta, res, ratio, accepted = lags_test(restart, theta)
        model, current = pair(restart, theta)
    dof = max(1, res.jac.shape[0] - res.jac.shape[1])
    cov = float(np.sum(res.fun**2)) / dof * np.linalg.pinv(res.jac.T @ res.jac)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))[n_gas:]
    lags = lag0 * np.exp(theta[n_gas:])
    for k, ch in enumerate(CHANNELS):
        for j, name in ((k, "time_constant_s"), (5 + k, "exhaust_time_constant_s")):
            report[ch][name] = {
                "initial": float(lag0[j]),
                "fitted": float(lags[j]),
                "standard_error": float(lags[j] * se[j]),
                "determined": bool(accepted and se[j] <= UNDETERMINED),
                # the chamber's own gas lag acts in series: the record sees their combination best
                "in_series_with": "pea_gas_time_constant_s" if ch == "pea" else "bellows_gas_time_constant_s",
            }
    return current, {
        "channels": report,
        "lags": {
            "likelihood_ratio": ratio,
            "threshold": LIKELIHOOD_RATIO_10DOF_1PCT,
            "kept": "fitted" if accepted else "the scenario's (the record does not tell them from its own)",
        },
        "rounds": rounds,
        # False: the last round's lags moved what the profiles would choose again
        "profiles_settled": settled,
        "cost_before": base_cost,
        "cost_after": float(_robust_cost(_valve_residuals(problem, [pair(current, theta[:n_gas])])[0])),
    }


def check_names(also, hold) -> None:
    """``also`` (e.g. measured geometry a lab wants fitted after all) and
    ``hold`` (parameters to keep at their initial values) must name positive
    scalar arm parameters; raises :class:`InputError`."""
    from softarm_drake.errors import InputError

    fields = {f.name: f for f in dc.fields(ArmParams)}
    fittable = set(STATIC_PARAMETERS) | set(DYNAMIC_PARAMETERS) | set(MODE_SCALING_PARAMETERS)
    fittable |= set(ELASTICITY_PARAMETERS) | set(CHAMBER_PARAMETERS) | {ONSET}
    for flag, names in (("--fit-also", also), ("--hold", hold)):
        for n in names:
            if n not in fields or fields[n].type not in (float, "float"):
                raise InputError(f"{flag}: {n!r} is not a scalar arm parameter")
            if flag == "--fit-also" and n in MODE_SCALING_PARAMETERS:
                raise InputError(f"--fit-also: {n!r} is part of the mode scaling: use --mode-scaling")
            if flag == "--fit-also" and n in ELASTICITY_PARAMETERS:
                raise InputError(
                    f"--fit-also: {n!r} is part of the nonlinear elasticity: use --nonlinear-elasticity"
                )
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


def estimation_rmse(r: FitResult) -> float:
    """The tip RMSE (m, :func:`holdout_norm` over the axes) of ``r``'s model
    on the rows its estimation part fits: one measure for fits whose costs
    are in units of different noise levels (each fit estimates its own)."""
    seen = r.problem.tip_rows
    err = r.simulated_tip[1][seen] - r.problem.rec.tip[seen]
    return holdout_norm(np.sqrt(np.mean(err**2, axis=0)))


def holdout_norm(rmse) -> float:
    """One figure of a per-axis held-out RMSE: the root of the mean square over the axes."""
    return float(np.sqrt(np.mean(np.square(rmse))))


def selection_sigma(r: FitResult) -> float:
    """The record's tip noise σ (m) the structure rule weighs a gain against:
    the smaller of the fit's residual scale (``noise["tip_m"]``) and the
    noise measured from the record's settled holds
    (``noise["tip_measured_m"]``, :func:`record_tip_noise`), both upper
    bounds of the camera's noise."""
    measured = r.noise.get("tip_measured_m")
    return min(r.noise["tip_m"], measured) if measured is not None else r.noise["tip_m"]


def select_structure(simple: FitResult, richer: FitResult, part: str) -> tuple[FitResult, dict]:
    """Keep ``richer`` (``simple`` with ``part`` fitted too) only if it earns
    it on the held-out part: its RMSE (:func:`holdout_norm`) lower by more than
    :data:`KEEP_FRACTION` *and* by more than :data:`KEEP_NOISE` of the
    record's tip noise; returns (the kept fit, the report)."""
    a, b = holdout_norm(simple.rmse_after_m), holdout_norm(richer.rmse_after_m)
    sigma = selection_sigma(simple)
    gain = a - b
    keep = richer.converged and b <= (1 - KEEP_FRACTION) * a and gain > KEEP_NOISE * sigma
    why = (
        f"{part} lowers the held-out RMSE {a * 1e3:.2f} -> {b * 1e3:.2f} mm "
        f"({100 * gain / a:.0f} %, {gain / sigma:.1f} σ of the record's tip noise)"
    )
    if not richer.converged:
        why = (
            f"{part} is not eligible: its fit did not converge ({richer.stages[-1]['message']}; "
            f"held-out RMSE {a * 1e3:.2f} -> {b * 1e3:.2f} mm; --max-evaluations raises the budget)"
        )
    elif not keep:
        need = f"> {100 * KEEP_FRACTION:.0f} % and > {KEEP_NOISE:g} σ = {KEEP_NOISE * sigma * 1e3:.2f} mm"
        why = (
            f"{part} does not earn its place: held-out RMSE {a * 1e3:.2f} -> {b * 1e3:.2f} mm (needs {need})"
        )
    kept = richer if keep else simple
    return kept, {"kept": part if keep else "without " + part, "why": why}


def at_noise_floor(r: FitResult, tip_sigma_m: float) -> bool:
    """Is ``r``'s held-out RMSE (:func:`holdout_norm`) already at the
    record's tip noise σ (:func:`selection_sigma`)? The held-out error of
    any model is at least the noise, so a richer structure could then not
    lower it by :data:`KEEP_FRACTION` (``σ / (1 - KEEP_FRACTION)`` or less):
    it is not fitted at all. Only for a model the verdict would call within
    the noise (every axis within :data:`ADEQUATE_NOISE` camera σ,
    ``tip_sigma_m``): where the record gives no measured noise, σ is the
    robust scale of the fit's own residuals, and a model that misses every
    hold by millimetres (a hysteretic arm fitted without its loop) inflates
    it to its own error."""
    within = within_adequate_noise(r.rmse_after_m, tip_sigma_m)
    return within and holdout_norm(r.rmse_after_m) <= selection_sigma(r) / (1 - KEEP_FRACTION)


#: states along the record at which the fitted model's step stability is checked
STEP_CHECK_STATES = 200


#: the PEA pressures of :func:`folded_states`, as fractions of the arm's fold preload
FOLD_PROBES = np.linspace(0.0, 1.5, 7)


def folded_states(model) -> np.ndarray:
    """The arm at rest with its PEAs at and around the fold (pea from 0 to
    1.5 times the preload, the bellows vented): where the fold stop makes
    the elongation stiffest, which a vented or homing arm passes whether or
    not a record's holds rest there (a fitted model that is stable at every
    hold of its record can still chatter at the fold at the station's step).
    With an actuation onset the fold is that far past the onset."""
    p = np.zeros((len(FOLD_PROBES), len(CHANNELS)))
    p[:, 0] = model.onset_e + FOLD_PROBES * model.params.elongation_preload_pa
    return dynamics.equilibrium_state(model, p)


def step_stability(model, states: np.ndarray, h: float, also: np.ndarray | None = None) -> dict:
    """Can the station's RK4 step ``h`` hold the model's poses? At up to
    :data:`STEP_CHECK_STATES` of ``states`` (the record's settled holds,
    from rest to full extension: at rest the hysteresis adds no stiffness,
    while in fast motion its state relaxes briefly at rates no step need
    follow), the largest modulus of RK4's amplification factor
    R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 over the eigenvalues h λ of the
    linearised dynamics (finite differences of :func:`dynamics.derivatives`,
    the valve outputs held at the chamber pressures): above 1 the integrator
    is unstable there, and a fit with stiffer modes than the step is
    reported rather than silently exported. ``also``: poses checked besides
    (all of them: :func:`folded_states`)."""
    x = np.asarray(states, dtype=float)
    if not np.all(np.isfinite(x)):
        return {"step_s": float(h), "states_checked": 0, "stable": False, "why": "the model diverges"}
    x = x[np.linspace(0, len(x) - 1, min(len(x), STEP_CHECK_STATES)).astype(int)]
    if also is not None:
        x = np.vstack([x, also])
    amplification, lam = rk4_amplification(model, x, h)
    worst = int(np.argmax(amplification))
    k = int(np.argmax(_rk4_modulus(h * lam[worst])))
    return {
        "step_s": float(h),
        "states_checked": len(x),
        "max_rk4_amplification": float(amplification[worst]),
        "stiffest_eigenvalue_per_s": [float(lam[worst, k].real), float(lam[worst, k].imag)],
        "stable": bool(amplification[worst] <= 1.0 + STEP_TOLERANCE),
    }


#: RK4's amplification may exceed 1 by this much (rounding) and still count as stable
STEP_TOLERANCE = 1e-9
#: the fit's wall (:meth:`Problem.integrable`) checks its poses at a step this much longer
#: than the station's: a rod fit that ended on a wall drawn at the step itself was amplified
#: 1.0014-fold per step at a pose the wall had not checked
STEP_MARGIN = 0.05


def _rk4_modulus(z):
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def rk4_amplification(model, states, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(the largest modulus of RK4's amplification factor per state (n,),
    the eigenvalues λ (n, NX)) of the dynamics linearised at ``states``
    (n, NX) (finite differences of :func:`dynamics.derivatives`, the valve
    outputs held at the chamber pressures), for the step ``h``; NaN where a
    state or its linearisation is not finite."""
    x = np.asarray(states, dtype=float)
    u = x[:, dynamics.P]
    eps = np.maximum(1e-6, 1e-6 * np.abs(x))
    f0 = dynamics.derivatives(model, x, u)
    # without hysteresis its states neither move nor act: their eigenvalues are 0
    # (amplification 1), and the rest is the leading block's (half the work)
    n = dynamics.NX if model.hysteretic else dynamics.H.start
    jac = np.empty((len(x), n, n))
    for j in range(n):
        xp = x.copy()
        xp[:, j] += eps[:, j]
        jac[:, :, j] = ((dynamics.derivatives(model, xp, u) - f0) / eps[:, j : j + 1])[:, :n]
    finite = np.all(np.isfinite(jac), axis=(1, 2))
    lam = np.full((len(x), dynamics.NX), np.nan, dtype=complex)
    lam[:, n:] = 0.0
    if finite.any():
        lam[finite, :n] = np.linalg.eigvals(jac[finite])
    amplification = np.where(
        finite, np.max(_rk4_modulus(h * np.where(finite[:, None], lam, 0)), axis=1), np.nan
    )
    return amplification, lam


def within_adequate_noise(rmse_m, tip_sigma_m: float) -> bool:
    """Is every axis of a held-out RMSE within :data:`ADEQUATE_NOISE` camera σ
    (the verdict's "within noise" / "corrected" limit)?"""
    return float(max(rmse_m)) <= ADEQUATE_NOISE * tip_sigma_m


def model_verdict(result: FitResult, tip_sigma_m: float, physical: FitResult | None = None) -> dict:
    """``within noise`` when every axis's held-out RMSE of the physical model
    is within :data:`ADEQUATE_NOISE` camera σ; ``corrected`` when it is not
    but the kept model with its learnt correction is; else ``inadequate: N mm``
    (the kept model's worst axis). ``physical`` is the fit without the
    correction when ``result`` has one."""
    worst = float(max(result.rmse_after_m))
    limit = ADEQUATE_NOISE * tip_sigma_m
    has_correction = correction.active(result.fitted.tip_correction)
    if not within_adequate_noise(result.rmse_after_m, tip_sigma_m):
        text = f"inadequate: {worst * 1e3:.1f} mm"
    else:
        text = "corrected" if has_correction else "within noise"
    out = {"verdict": text, "worst_axis_rmse_m": worst, "limit_m": limit}
    if physical is not None:
        out["physical_worst_axis_rmse_m"] = float(max(physical.rmse_after_m))
    return out


#: the learnt correction's degrees tried (:mod:`softarm_drake.arm.correction`)
CORRECTION_DEGREES = (1, 2, 3, 4)
#: folds of the estimation part whose cross-validation chooses the degree ...
CV_FOLDS = 5
#: ... made of contiguous blocks this long (s), dealt to the folds in turn
CV_BLOCK_S = 4.0
#: the lowest degree whose cross-validated error is within this fraction of the least is chosen
CV_PARSIMONY = 0.10


def _physical_configuration(model, states):
    """(l, beta, eq. 6's tip) of states (n, NX): the physics alone."""
    l, beta = model.l_fold + states[:, 0], states[:, 1:3]
    return l, beta, kinematics.tip_from_config(l, beta)


def choose_correction_degrees(
    l, beta, residual, rows, block_rows: int, degrees=CORRECTION_DEGREES
) -> tuple[tuple[int, int], list]:
    """The radial and the axial part's degrees, each with the least
    cross-validated residual of its own part (radial: along the bend
    direction; axial: z): the estimation rows cut into contiguous blocks of
    ``block_rows`` rows (longer than the residual's correlation, so a fold is
    not predicted from its own neighbours) dealt to :data:`CV_FOLDS` folds in
    turn; each fold is predicted by a correction fitted on the others. The
    lowest degree within :data:`CV_PARSIMONY` of the least error is chosen
    (a higher degree that barely wins in the folds extrapolates worse to
    bends the estimation part never reached). Returns ((radial degree,
    axial degree), [{degree, cv_radial_rmse_m, cv_axial_rmse_m}])."""
    fold = (np.arange(len(rows)) // max(1, block_rows)) % CV_FOLDS
    theta = np.hypot(beta[:, 0], beta[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(theta[:, None] > 0, beta / np.where(theta > 0, theta, 1.0)[:, None], 0.0)
    table = []
    for d in (0, *degrees):
        radial, axial = [], []
        for k in range(CV_FOLDS):
            block = rows & (fold == k)
            c = correction.fit_offsets(l, beta, residual, rows & (fold != k), d, d)
            e = correction.offset(c, l[block], beta[block]) - residual[block]
            radial.append(np.einsum("ij,ij->i", e[:, :2], unit[block]))
            axial.append(e[:, 2])
        table.append(
            {
                "degree": int(d),
                "cv_radial_rmse_m": float(np.sqrt(np.mean(np.concatenate(radial) ** 2))),
                "cv_axial_rmse_m": float(np.sqrt(np.mean(np.concatenate(axial) ** 2))),
            }
        )
    best = []
    for part in ("radial", "axial"):
        least = min(row[f"cv_{part}_rmse_m"] for row in table)
        best.append(
            next(row["degree"] for row in table if row[f"cv_{part}_rmse_m"] <= (1 + CV_PARSIMONY) * least)
        )
    return (best[0], best[1]), table


def fit_correction(physical: FitResult, *, also: tuple = (), max_nfev: int = 200, progress=None) -> FitResult:
    """The physical fit plus a learnt tip correction (:mod:`softarm_drake.arm.correction`):
    its degrees by :func:`choose_correction_degrees` on the physical fit's
    residual, then the physical parameters refitted with the correction
    solved inside every residual evaluation (variable projection: for each
    parameter set the correction's coefficients are the linear
    least-squares solution on the estimation part), so the physics is not
    bent to make up for what only the correction can explain."""
    say = progress or (lambda text: None)
    t0 = time.perf_counter()
    problem, initial = physical.problem, physical.initial
    names = list(physical.names) + [k for k in also if k not in physical.names]
    rec, n = problem.rec, problem.n_rows
    rows = problem.tip_rows[:n]

    (model,), (x,) = problem.states([physical.fitted])
    l, beta, tip0 = _physical_configuration(model, x)
    degrees, table = choose_correction_degrees(
        l, beta, rec.tip[:n] - tip0, rows, int(round(CV_BLOCK_S / rec.dt))
    )
    say(
        f"learnt correction: radial degree {degrees[0]}, axial degree {degrees[1]} (cross-validated), "
        "physics refitted around it"
    )

    def residual_sets(thetas):
        out = []
        for m, st in problem.trial_states([_with(initial, names, th, initial) for th in thetas]):
            if m is None:  # a wall (Problem.trial_states)
                out.append(problem.wall())
                continue
            lm, bm, tm = _physical_configuration(m, st)
            if not np.all(np.isfinite(tm[rows])):  # a trial that diverged: a wall, nothing to correct
                out.append(problem.wall())
                continue
            c = correction.fit_offsets(lm, bm, rec.tip[:n] - tm, rows, *degrees)
            out.append(problem.residuals_of_states(m, st, tm + correction.offset(c, lm, bm)))
        return out

    lo, hi = _bounds(names, initial)

    def lowest_cost(starts):  # the best solve from these starts, on the estimation part
        best = None
        runs = []
        for i, start in enumerate(starts):
            theta0 = np.array([_theta(initial, k, getattr(start, k)) for k in names])
            # a physical fit that ended on the wall of diverging models steps back towards the initial arm
            fallback = np.zeros(len(names))
            runs.append(
                tasks.spawn(f"start {i + 1}", solve, residual_sets, theta0, lo, hi, max_nfev, fallback)
            )
        for run in runs:
            try:
                r = run.result()
            except NonFiniteStart:  # a start whose mode the integrator cannot follow
                continue
            best = r if best is None or r.cost < best.cost else best
        return best

    res = None
    if set(MODE_SCALING_PARAMETERS) & set(also):
        # a mode that scales with length is a different mode: start it from the
        # constant-curvature exponent, at the physical fit's and at the initial
        # arm's bending mode (a fit without it may have damped the mode away)
        mode = ("bending_natural_frequency_rad_s", "bending_damping_ratio")
        scaled = dc.replace(physical.fitted, bending_inertia_length_exponent=MODE_SCALING_START)
        res = lowest_cost([scaled, dc.replace(scaled, **{k: getattr(initial, k) for k in mode})])
    if res is None and set(ELASTICITY_PARAMETERS) & set(also):  # from inside its bounds, as fit_one does
        res = lowest_cost([dc.replace(physical.fitted, **ELASTICITY_START)])
    if res is None:  # no scaling, or both of its starts diverge: from the physical fit itself
        res = lowest_cost([physical.fitted])
    if res is None:
        raise NonFiniteStart("no start of the correction's refit simulates at the station's step")
    params = _with(initial, names, res.x, initial)
    (m,), (x,) = problem.states([params])
    lm, bm, tm = _physical_configuration(m, x)
    tip_correction = correction.fit_offsets(lm, bm, rec.tip[:n] - tm, rows, *degrees)
    fitted = dc.replace(params, tip_correction=tip_correction)
    tips, pressures = openloop.simulate(
        [derive_model(initial), derive_model(fitted)], problem.delivered, rec.dt, problem.n_sub, len(rec.t)
    )
    se, undetermined = _uncertainty(names, fitted, res)
    stage = _stage("all parameters, learnt correction solved inside", names, res, int(rows.sum()))
    stage["correction_degrees"] = {"radial": degrees[0], "axial": degrees[1]}
    stage["degree_cross_validation"] = table
    return dc.replace(
        physical,
        fitted=fitted,
        names=names,  # with the parts freed in the refit (``also``): every parameter it fitted
        standard_error=se,
        undetermined=undetermined,
        rmse_after_m=holdout_rmse(rec.tip, tips[1], physical.split_index, after_settle(physical.problem.rec)),
        simulated_tip=tips,
        simulated_pressure=pressures,
        stages=[*physical.stages, stage],
        wall_time_s=time.perf_counter() - t0,
        converged=bool(res.status > 0),
    )


#: the refinements of a physical structure: flag, key of the report's ``structure``
REFINEMENTS = {
    "mode scaling": ("--mode-scaling", "mode_scaling"),
    "nonlinear elasticity": ("--nonlinear-elasticity", "nonlinear_elasticity"),
    "learnt correction": ("--correction", "correction"),
}
SCALING, ELASTICITY, CORRECTION = "mode scaling", "nonlinear elasticity", "learnt correction"


def refine(physical: FitResult, options: dict, fit_richer, tip_sigma_m: float, max_nfev: int, progress=None):
    """The refinements of the kept physical structure: the mode scaling and
    the nonlinear elasticity (physical parts) and the learnt correction,
    each tried only where the model is not within the noise (or when
    forced) and kept by the held-out rule of :func:`select_structure`.

    Candidates: the physics; the physics with the mode scaling
    (``fit_richer(scaling=True, elasticity=False)``, a :func:`fit_one`); the
    nonlinear elasticity on the better of those two (with the mode scaling
    where it earned its place); the correction on each; for the
    scaling with the correction, the lower-cost of the correction on the
    scaled physics and the correction with the scaling freed in its refit
    (the scaling may pay only once the correction has the statics); where
    the elasticity was fitted without the scaling, also all three (the
    scaled, corrected fit refitted with the elasticity freed). From the
    simplest allowed candidate a richer one (one part more) is taken when it
    earns its part, the best such first, until none does. ``options``: part
    -> True (forced) / False (forbidden) / None (chosen from the data).
    Returns (the kept fit, its physics without the correction: for the
    scaling and the elasticity together, fitted only with the correction, the
    richer of the physics fitted alone inside it)."""
    say = progress or (lambda text: None)
    structure, label = physical.structure, physical.structure["kept"]
    base_parts = ["hysteresis"] if "hysteresis_pressure_pa" in physical.names else []
    cands = {frozenset(): physical}
    why = {}
    started = {}  # key -> tasks.Task: each candidate's fit, started once (speculatively or when needed)

    def task(key, fn, *args, **kw):
        if key not in started:
            started[key] = tasks.spawn(" + ".join(key) if isinstance(key, tuple) else key, fn, *args, **kw)
        return started[key]

    def within(r):
        return model_verdict(r, tip_sigma_m)["verdict"] == "within noise"

    def add(parts, r):
        names = [p for p in REFINEMENTS if p in parts]
        entry = _candidate(" + ".join([label, *names]), base_parts + names, r)
        if CORRECTION in parts:
            entry |= {k: r.stages[-1][k] for k in ("correction_degrees", "degree_cross_validation")}
        structure["candidates"].append(entry)
        cands[frozenset(parts)] = r

    def correct(r, also=()):
        return fit_correction(r, also=also, max_nfev=max_nfev, progress=progress)

    # What runs side by side (tasks.side_by_side; in turn otherwise, the same figures): the
    # mode scaling's fit and the corrections that need only the physics start at once, the
    # corrections being likely wherever the physics is not within the noise; each later fit
    # starts as soon as what it needs is known, and what turns out not to be needed (the
    # physics with a refinement within the noise, a refinement that could not be fitted) is
    # cancelled at the end.
    scaling = not (options[SCALING] is None and within(physical)) and options[SCALING] is not False
    likely = options[CORRECTION] is True or (options[CORRECTION] is None and not within(physical))
    if scaling:
        task(SCALING, fit_richer, scaling=True, elasticity=False)
    if likely and options[SCALING] is not True:
        task(CORRECTION, correct, physical)
    if likely and scaling:
        task("freed scaling", correct, physical, MODE_SCALING_PARAMETERS)

    if options[SCALING] is None and within(physical):
        why[SCALING] = "not tried: the physical model is within the noise"
    elif options[SCALING] is not False:
        say(f"structure: {label} + mode scaling")
        try:
            add({SCALING}, started[SCALING].result())
        except NonFiniteStart as exc:
            why[SCALING] = f"could not be fitted: {exc}"
    best_physics = _select(cands, {SCALING: options[SCALING]}, why)
    scaled = any(v is best_physics for k, v in cands.items() if SCALING in k)  # on the best physics
    elastic = None  # the parts of the nonlinear elasticity's candidate, if fitted
    trying_elasticity = not (options[ELASTICITY] is None and within(best_physics))
    trying_elasticity = trying_elasticity and options[ELASTICITY] is not False
    if trying_elasticity:
        task(ELASTICITY, fit_richer, scaling=scaled, elasticity=True)
    if likely and frozenset({SCALING}) in cands:
        task((SCALING, CORRECTION), correct, cands[frozenset({SCALING})])
        if tasks.running_tasks() and trying_elasticity and not scaled and options[SCALING] is not False:
            # the three together refit the scaled, corrected fit (below): side by side, it can
            # start once that fit is known, before the elasticity's own is (in turn, it waits)
            try:
                both = min(
                    (started[(SCALING, CORRECTION)].result(), started["freed scaling"].result()),
                    key=estimation_rmse,
                )
            except NonFiniteStart:  # raised again below, where the original order needs them
                pass
            else:
                task((SCALING, ELASTICITY, CORRECTION), correct, both, ELASTICITY_PARAMETERS)
    if options[ELASTICITY] is None and within(best_physics):
        why[ELASTICITY] = "not tried: the physical model is within the noise"
    elif options[ELASTICITY] is not False:
        elastic = frozenset({ELASTICITY, SCALING} if scaled else {ELASTICITY})
        say(f"structure: {label} + " + " + ".join(p for p in REFINEMENTS if p in elastic))
        try:
            add(elastic, started[ELASTICITY].result())
        except NonFiniteStart as exc:
            why[ELASTICITY], elastic = f"could not be fitted: {exc}", None
        best_physics = _select(cands, {SCALING: options[SCALING], ELASTICITY: options[ELASTICITY]}, why)
    if elastic is not None and not (options[CORRECTION] is None and within(best_physics)):
        if options[CORRECTION] is not False:
            task((ELASTICITY, CORRECTION), correct, cands[elastic])
    if options[CORRECTION] is None and within(best_physics):
        why[CORRECTION] = "not tried: the physical model is within the noise"
    elif options[CORRECTION] is not False:
        scaled_fit = cands.get(frozenset({SCALING}))
        if options[SCALING] is not True:
            add({CORRECTION}, task(CORRECTION, correct, physical).result())
        if scaled_fit is not None:
            say("structure: the learnt correction with the mode scaling")
            on_scaled = task((SCALING, CORRECTION), correct, scaled_fit).result()
            freed = task("freed scaling", correct, physical, MODE_SCALING_PARAMETERS).result()
            add({SCALING, CORRECTION}, min((on_scaled, freed), key=estimation_rmse))
        if elastic is not None:
            # as for the scaling: the lower-cost of the correction on the elastic physics and
            # the corrected fit without the elasticity refitted with it freed (the
            # elasticity may pay only once the correction has the statics)
            say("structure: the learnt correction with the nonlinear elasticity")
            tries = [task((ELASTICITY, CORRECTION), correct, cands[elastic])]
            without = cands.get((elastic - {ELASTICITY}) | {CORRECTION})
            if without is not None:
                tries.append(task("freed elasticity", correct, without, ELASTICITY_PARAMETERS))
            fits = []
            for t in tries:
                try:
                    fits.append(t.result())
                except NonFiniteStart as exc:
                    why[ELASTICITY] = f"could not be fitted with the learnt correction: {exc}"
            if fits:
                add(elastic | {CORRECTION}, min(fits, key=estimation_rmse))
            both = cands.get(frozenset({SCALING, CORRECTION}))
            if SCALING not in elastic and both is not None and options[SCALING] is not False:
                # the elasticity was tried without the scaling (which did not pay on the
                # physics alone); with the correction the scaling may pay, and the
                # elasticity beside it: freed in the scaled, corrected fit's refit
                say("structure: the learnt correction with the mode scaling and the nonlinear elasticity")
                try:
                    three = task((SCALING, ELASTICITY, CORRECTION), correct, both, ELASTICITY_PARAMETERS)
                    add({SCALING, ELASTICITY, CORRECTION}, three.result())
                except NonFiniteStart as exc:
                    why[ELASTICITY] = f"could not be fitted with the learnt correction: {exc}"
    for t in started.values():  # started and not needed after all
        t.cancel()
    kept = _select(cands, options, why)
    parts = next(k for k, v in cands.items() if v is kept)
    for part, (flag, key) in REFINEMENTS.items():
        if options[part] is not None and not why.get(part, "").startswith("could not"):
            why[part] = f"forced by {flag}" if options[part] else f"forbidden by --no-{flag[2:]}"
        structure[key] = {"kept": part in parts, "why": why.get(part, "")}
    kept.structure = structure
    physics = parts - {CORRECTION}
    if physics not in cands:  # fitted only with the correction: the richest physics fitted inside it
        physics = max((k for k in cands if CORRECTION not in k and k <= physics), key=len)
    return kept, cands[physics]


def _select(cands: dict, options: dict, why: dict) -> FitResult:
    """Climb from the simplest allowed candidate (:func:`refine`): to the
    best of the candidates one part richer that earn that part by the
    held-out rule; where none does, to the best of those two parts richer
    that earn both together (a part that pays only beside another: the
    mode scaling once the correction has the statics), and so on; ``why``
    hears, per part, the last verdict of the held-out rule on it."""

    def allowed(parts):
        return all((p in parts) == o for p, o in options.items() if o is not None)

    pool = {k: v for k, v in cands.items() if allowed(k)}
    if not pool:
        return cands[frozenset()]
    current = min(pool, key=len)
    while True:
        richer = []
        for step in range(1, max(map(len, pool)) - len(current) + 1):
            for k in pool:
                if len(k) == len(current) + step and current < k:
                    part = " + ".join(p for p in REFINEMENTS if p in k - current)
                    _, choice = select_structure(pool[current], pool[k], part)
                    for p in k - current:  # a part's verdict is the last on the smallest step naming it
                        if step == 1 or p not in why or choice["kept"] == part:
                            why[p] = choice["why"]
                    if choice["kept"] == part:
                        richer.append(k)
            if richer:
                break
        if not richer:
            return pool[current]
        current = min(richer, key=lambda k: holdout_norm(pool[k].rmse_after_m))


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
    rec: Record, valves: ValveParams, initial: ArmParams, *, workers: int | None = None, progress=None, **kw
):
    """:func:`fit_structure`, its independent candidates side by side on
    ``workers`` threads (:mod:`softarm_drake.modelfit.tasks`; default
    :func:`openloop.kernel_threads`, 1: in turn). The figures are the same
    either way; ``progress`` lines are prefixed with the candidate they
    come from.

    With one BLAS thread: the fit's linear algebra (trf's SVD of a Jacobian
    of ~30,000 residuals by ~25 parameters) is too small to gain from
    threads, and OpenBLAS's own, spinning between calls, took a core from
    the compiled kernel's: on the Cosserat rod's record the fit took 97-116 s
    with them and 59 s without, the figures the same to a billionth
    (``docs/model_fit.md``, "Candidates side by side")."""
    from softarm_drake.errors import InputError

    if workers is None:  # the default already allows for the threading layer
        workers = openloop.kernel_threads()
    elif workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    elif workers > 1 and (layer := openloop.kernel_threading_layer()) not in openloop.THREAD_SAFE_LAYERS:
        raise InputError(
            f"--workers {workers}: numba's threading layer here is {layer!r}, which cannot run two "
            f"fits at once (it needs one of {', '.join(openloop.THREAD_SAFE_LAYERS)}: install tbb); "
            "use --workers 1"
        )
    with threadpool_limits(limits=1, user_api="blas"), tasks.side_by_side(workers):
        result = fit_structure(rec, valves, initial, progress=tasks.labelled(progress), **kw)
    result.workers = workers
    return result


#: the actuation onset is kept where it takes the far holds at the fold to this fraction of their error
ONSET_HOLD_GAIN = 0.5


def fit_structure(
    rec: Record, valves: ValveParams, initial: ArmParams, *, actuation_onset: bool | None = False, **kw
) -> FitResult:
    """:func:`structure_fit` (the structure, the valves, the refinements),
    then, if asked, the PEA's actuation onset (``arm.elongation_onset_pa``).
    ``actuation_onset`` True fits it in every structure (as ``also`` naming
    it does); None fits it where the kept model misses settled holds at the
    fold far beyond the others (:func:`far_holds`, :func:`at_the_fold`), a
    region the held-out part seldom visits and a PID trial from home always
    crosses, and keeps it by :func:`onset_if_the_fold_asks`; False (the
    default) never. Not chosen from the data by default: on the longer
    Cosserat rod the onset model predicts a PID trial within 1.7 mm where the
    fit without it misses by 6.5 mm, but the learning controller designed on
    it does not learn along z (its midpoint linearisation gives the pea
    channel no learning gain there: docs/model_fit.md). ``also`` or ``hold``
    naming it decide for the user, as they do for any parameter."""
    also, hold = tuple(kw.get("also", ())), tuple(kw.get("hold", ()))
    check_onset(actuation_onset, hold)
    if actuation_onset and ONSET not in also:
        kw["also"] = (*also, ONSET)
    r = structure_fit(rec, valves, initial, **kw)
    if actuation_onset is None and ONSET not in also and ONSET not in hold:
        return onset_if_the_fold_asks(r, rec, initial, kw)
    if actuation_onset:
        why = "forced by --actuation-onset"
    elif ONSET in also or ONSET in hold:
        why = "fitted as asked (--fit-also)" if ONSET in also else "held as asked (--hold)"
    else:
        why = (
            "not tried (the default: --actuation-onset-auto tries it where the fold's settled holds ask "
            "for it, --actuation-onset always)"
        )
    r.structure["actuation_onset"] = {"kept": ONSET in r.names, "why": why}
    return r


def check_onset(actuation_onset: bool | None, hold) -> None:
    """An onset forced (``--actuation-onset``) cannot be held too; raises :class:`InputError`."""
    if actuation_onset and ONSET in hold:
        from softarm_drake.errors import InputError

        raise InputError(f"--actuation-onset fits {ONSET}, which --hold keeps: give one of them")


def onset_if_the_fold_asks(r: FitResult, rec: Record, initial: ArmParams, kw: dict) -> FitResult:
    """``r``, or the same structure with the actuation onset fitted too
    where ``r`` misses settled holds at the fold (:func:`at_the_fold`). The
    onset's fit keeps ``r``'s parts and valves, and frees the nonlinear
    elasticity beside it unless it is forbidden (on a Cosserat rod actuated
    through rest strain the onset paid only beside it: docs/model_fit.md).
    It is kept when it brings those holds' error (RMS of their norms) to
    :data:`ONSET_HOLD_GAIN` of ``r``'s or less *and* its held-out RMSE is no
    higher than ``r``'s by more than :data:`KEEP_NOISE` of the record's tip
    noise: the held-out rule cannot judge a part that acts where the
    held-out part does not go, so the holds judge it, and the held-out part
    only vetoes it. Where the held-out rule keeps it by itself
    (:func:`select_structure`), as it would any part, it is kept too."""
    say = kw.get("progress") or (lambda text: None)
    tip_sigma = kw.get("tip_sigma_m", TIP_SIGMA_M)
    far = far_holds(r.settled_holds, tip_sigma)
    if not at_the_fold(far):
        r.structure["actuation_onset"] = {
            "kept": False,
            "why": "not tried: no settled hold at the fold is missed far beyond the others",
        }
        return r
    st = r.structure
    say("structure: the actuation onset (the model misses the fold's settled holds)")
    t0 = time.perf_counter()
    elastic = kw.get("nonlinear_elasticity") is not False
    hyst = "hysteresis_pressure_pa" in r.names
    one = {k: v for k, v in kw.items() if k not in STRUCTURE_OPTIONS}
    one["also"] = (*kw.get("also", ()), ONSET)
    arm0 = initial if hyst else dc.replace(initial, hysteresis_pressure_pa=0.0)
    try:  # the kept structure alone, not its search again: the physics, then its correction
        physical = fit_one(
            rec,
            r.valves,
            arm0,
            hysteresis=hyst,
            mode_scaling=st["mode_scaling"]["kept"],
            elasticity=elastic,
            **one,
        )
        corrected = st["correction"]["kept"]
        f = (
            fit_correction(physical, max_nfev=one.get("max_nfev", 200), progress=one.get("progress"))
            if corrected
            else physical
        )
    except NonFiniteStart as exc:
        st["actuation_onset"] = {"kept": False, "why": f"could not be fitted: {exc}"}
        return r
    judge(f, physical, rec, tip_sigma)
    f.wall_time_s = time.perf_counter() - t0
    f.converged = f.converged and physical.converged
    rows = np.array([int(np.argmin(np.abs(rec.t - w["t_s"]))) for w in far])

    def hold_error(x: FitResult) -> float:
        return float(np.sqrt(np.mean(np.sum((x.simulated_tip[1][rows] - rec.tip[rows]) ** 2, axis=1))))

    a, b = hold_error(r), hold_error(f)
    ha, hb = holdout_norm(r.rmse_after_m), holdout_norm(f.rmse_after_m)
    veto = ha + KEEP_NOISE * selection_sigma(r)
    _, by_holdout = select_structure(r, f, "actuation onset")  # or the held-out rule keeps it, as any part
    earned = by_holdout["kept"] == "actuation onset"
    keep = f.converged and ((b <= ONSET_HOLD_GAIN * a and hb <= veto) or earned)
    with_e = " with the nonlinear elasticity" if elastic and not st["nonlinear_elasticity"]["kept"] else ""
    why = (
        f"actuation onset{with_e}: the fold's {len(far)} worst settled holds "
        f"{a * 1e3:.1f} -> {b * 1e3:.1f} mm "
        f"(needs <= {100 * ONSET_HOLD_GAIN:.0f} %), held-out RMSE {ha * 1e3:.2f} -> {hb * 1e3:.2f} mm "
        f"(needs <= {veto * 1e3:.2f} mm)"
    )
    if earned:
        why += f"; and by the held-out rule: {by_holdout['why']}"
    if not f.converged:
        why = f"actuation onset is not eligible: its fit did not converge ({f.stages[-1]['message']}); " + why
    base_parts = ["hysteresis"] if hyst else []
    names = [p for p, (_, key) in REFINEMENTS.items() if st[key]["kept"] or (p == ELASTICITY and elastic)]
    names.append("actuation onset")
    entry = _candidate(" + ".join([st["kept"], *names]), base_parts + names, f)
    st["candidates"].append(entry)
    st["actuation_onset"] = {"kept": bool(keep), "why": why}
    if not keep:
        return r
    if with_e:
        st["nonlinear_elasticity"] = {"kept": True, "why": "fitted beside the actuation onset"}
    f.structure = st
    f.valves, f.valve_report, f.structured = r.valves, r.valve_report, r.structured
    f.rmse_before_m = r.rmse_before_m  # "before": the initial model, as without the onset
    f.simulated_tip[0], f.simulated_pressure[0] = r.simulated_tip[0], r.simulated_pressure[0]
    f.wall_time_s = r.wall_time_s + f.wall_time_s
    return f


def judge(r: FitResult, physical: FitResult, rec: Record, tip_sigma_m: float) -> None:
    """What the report says of the kept fit ``r`` (``physical``: its physics
    without the correction, or ``r`` itself), in place: the verdict
    (:func:`model_verdict`), the step check at the record's settled holds and
    at the fold (:func:`step_stability`), where the held-out error is
    (:func:`holdout_breakdown`), the settled holds (:func:`settled_hold_errors`)
    and the parameters stopped by their ranges (:func:`ended_at_bounds`)."""
    r.verdict = model_verdict(r, tip_sigma_m, physical if r is not physical else None)
    problem = r.problem
    model = derive_model(r.fitted)
    states = openloop.states([model], problem.delivered, rec.dt, problem.n_sub, len(rec.t))[0]
    held = settled_rows(rec)  # the settled holds (rows with a frame)
    poses = states[held] if held.any() else states
    r.step_check = step_stability(model, poses, rec.dt / problem.n_sub, also=folded_states(model))
    r.holdout_breakdown = holdout_breakdown(rec, r.simulated_tip[1], r.split_index)
    r.settled_holds = settled_hold_errors(rec, r.simulated_tip[1], r.split_index)
    r.at_bound = ended_at_bounds(r.names, r.initial, r.fitted)


#: the options of :func:`structure_fit` that are not :func:`fit_one`'s
STRUCTURE_OPTIONS = (
    "hysteresis",
    "mode_scaling",
    "nonlinear_elasticity",
    "learnt_correction",
    "valves_from_data",
)


def structure_fit(
    rec: Record,
    valves: ValveParams,
    initial: ArmParams,
    *,
    hysteresis: bool | None = None,
    mode_scaling: bool | None = None,
    nonlinear_elasticity: bool | None = None,
    learnt_correction: bool | None = None,
    valves_from_data: bool | None = None,
    tip_sigma_m: float = TIP_SIGMA_M,
    progress=None,
    **kw,
) -> FitResult:
    """Fit ``initial`` to ``rec``, choosing the model's structure from the data.

    The model's optional parts are the Bouc-Wen hysteresis, the bending
    modes' length scaling and the nonlinear elasticity. ``hysteresis`` True or False forces or forbids
    the first; None (the default) fits both structures and keeps the
    hysteresis only if it lowers the held-out error beyond the noise
    (:func:`select_structure`). The result's ``structure`` lists each
    candidate's held-out error and why the kept one was kept; ``verdict``
    says whether the kept model is within the camera's noise.

    Then the refinements (:func:`refine`): the mode scaling
    (``mode_scaling``), the nonlinear elasticity (``nonlinear_elasticity``:
    the PEA spring's power law and the pressure stiffening,
    :data:`ELASTICITY_PARAMETERS`) and the learnt correction (:func:`fit_correction`,
    ``learnt_correction``), each True or False to force or forbid it, None
    to try it where the model's held-out error is above the noise
    (:func:`model_verdict`) and keep it by the same rule.

    First the valves (:func:`fit_valves`): ``valves_from_data`` True or
    False forces or forbids it; None fits them when the record has chamber
    pressure readings (which see the valves directly). They are fitted with
    the model the fit finds with ``valves`` (hysteresis and correction
    included: an arm model that misses its tip distorts the chamber
    volumes it predicts, and the valves would make up for it; the mode
    scaling and the nonlinear elasticity only where forced: they barely
    move those volumes, and would double that fit's time); if they
    differ from the scenario's, the whole fit runs again with them (a
    structure chosen with wrong valves may stand in for them: a correction
    or a hysteresis making up for a valve's lag). Other keywords as
    :func:`fit_one`."""
    say = progress or (lambda text: None)
    t0 = time.perf_counter()
    reuse = None  # a structure fitted with these valves already (the valve stage's first fit)
    if valves_from_data is False:
        valve_report = {"fitted": False, "why": "forbidden by --no-fit-valves: the scenario's valves"}
    elif valves_from_data is None and rec.chamber is None:
        valve_report = {"fitted": False, "why": "the record has no chamber pressures: the scenario's valves"}
    else:  # the whole fit with the scenario's valves, the valves with that model, the whole fit again
        say("valves: first the fit with the scenario's valves (structure and correction)")
        options = dict(hysteresis=hysteresis, learnt_correction=learnt_correction, tip_sigma_m=tip_sigma_m)
        # the physical refinements only where forced: they barely move the chamber
        # volumes the valves are fitted against, and cost half of that fit
        light = dict(mode_scaling=mode_scaling or False, nonlinear_elasticity=nonlinear_elasticity or False)
        pre = structure_fit(
            rec, valves, initial, valves_from_data=False, progress=progress, **options, **light, **kw
        )
        say("valves: each channel's lags, dead zone and DAC resolution, with that model")
        scenario_valves = valves
        valves, found = fit_valves(pre, valves)
        for k, ch in enumerate(CHANNELS):  # the report starts from the scenario's values
            for name, entry in found["channels"][ch].items():
                if name == "exhaust_time_constant_s":  # 0 in a scenario means "as the filling"
                    start = per_channel(bank(scenario_valves), "exhaust_s")[k]
                else:
                    start = channel_values(scenario_valves, name)[k]
                entry["initial"] = int(start) if name == "dac_bits" else float(start)
        valve_report = {
            "fitted": True,
            "why": "from the record's chamber pressures (the tip where there are none), with the model "
            f"first fitted with the scenario's valves ({pre.verdict['verdict']})",
            **found,
        }
        # the refinements the first fit left out, where they would have been tried
        skipped = None in (mode_scaling, nonlinear_elasticity) and pre.verdict["verdict"] != "within noise"
        same = _same_valves(valves, scenario_valves)
        if same and not skipped:  # the record keeps the scenario's valves: done
            pre.valves, pre.valve_report = scenario_valves, valve_report
            pre.wall_time_s = time.perf_counter() - t0
            return pre
        say(
            "valves: the scenario's kept; the physical refinements on the structure already fitted"
            if same
            else "valves: the whole fit again with the valves found"
        )
        valves = scenario_valves if same else valves
        reuse = pre.structured if same else None
    kw.update(tip_sigma_m=tip_sigma_m, progress=progress)
    base = dc.replace(initial, hysteresis_pressure_pa=0.0)
    if reuse is not None:  # the same valves: the structure the first fit chose, as it was before refine
        r = dc.replace(reuse, structure=copy.deepcopy(reuse.structure))
    elif hysteresis is not None:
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
        richer_task = None

        def statics_seen(scale):
            # the statics already miss most settled holds beyond the noise: the structure
            # without hysteresis will not be within it, and the one with it will be
            # needed, so it starts now, beside (tasks.side_by_side)
            nonlocal richer_task
            if tasks.running_tasks() and not within_adequate_noise(scale, tip_sigma_m):
                richer_task = tasks.spawn("hysteresis", fit_one, rec, valves, initial, hysteresis=True, **kw)

        simple = tasks.spawn(
            "no hysteresis", fit_one, rec, valves, base, hysteresis=False, statics_seen=statics_seen, **kw
        ).result()
        candidates = [_candidate("no hysteresis", [], simple)]
        if at_noise_floor(simple, tip_sigma_m):
            if richer_task is not None:
                richer_task.cancel()
            r = simple
            a, sigma = holdout_norm(simple.rmse_after_m), selection_sigma(simple)
            choice = {
                "kept": "without hysteresis",
                "why": f"hysteresis not tried: without it the held-out RMSE ({a * 1e3:.2f} mm) is at the "
                f"record's tip noise ({sigma * 1e3:.2f} mm), which no richer structure can lower by "
                f"{100 * KEEP_FRACTION:.0f} %",
            }
        else:
            say("structure 2/2: with a fitted hysteresis")
            if richer_task is None:
                richer_task = tasks.spawn("hysteresis", fit_one, rec, valves, initial, hysteresis=True, **kw)
            richer = richer_task.result()
            candidates.append(_candidate("hysteresis", ["hysteresis"], richer))
            r, choice = select_structure(simple, richer, "hysteresis")
        r.structure = {
            "candidates": candidates,
            **choice,
            "criterion": (
                "a part is kept when it lowers the held-out tip RMSE (root mean square over the axes) by "
                f"more than {100 * KEEP_FRACTION:.0f} % and by more than {KEEP_NOISE:g} of the record's "
                "tip noise σ (the smaller of the fit's residual scale and the frame-to-frame scatter of "
                "the record's settled holds)"
            ),
        }
    hyst = "hysteresis_pressure_pa" in r.names

    def fit_richer(scaling: bool, elasticity: bool):
        arm0 = initial if hyst else base
        return fit_one(rec, valves, arm0, hysteresis=hyst, mode_scaling=scaling, elasticity=elasticity, **kw)

    options = {SCALING: mode_scaling, ELASTICITY: nonlinear_elasticity, CORRECTION: learnt_correction}
    structured = dc.replace(r, structure=copy.deepcopy(r.structure))  # refine adds to the report
    r, physical = refine(r, options, fit_richer, tip_sigma_m, kw.get("max_nfev", 200), progress)
    r.structured = structured
    r.wall_time_s = time.perf_counter() - t0
    r.valve_report = valve_report
    judge(r, physical, rec, tip_sigma_m)
    if valve_report["fitted"]:  # "before" is the initial model with the scenario's valves
        r.rmse_before_m = pre.rmse_before_m
        r.simulated_tip[0], r.simulated_pressure[0] = pre.simulated_tip[0], pre.simulated_pressure[0]
    return r
