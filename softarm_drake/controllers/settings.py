"""Every controller setting a scenario file holds, in one light module.

The dataclasses and their validators import nothing but the standard library,
so loading a scenario never imports python-control, OSQP or a Drake system
(the laws and LeafSystems that use these settings live beside this module).
Units: SI; per-axis lists are (x, y, z), per-channel lists (pea, b1, b2, b3, b4).
Background: ``docs/control.md``.
"""

import dataclasses as dc
import math

LAWS = ("norm_optimal", "paper", "paper_feedforward", "none")
FEEDFORWARDS = ("none", "static_map")


@dc.dataclass
class LearningSupervisorParams:
    """The learning supervisor (``docs/control.md``, *The learning
    supervisor*): between trials, a trial whose tip error rose, or a learnt
    input that chatters, rolls the memory back to the best trial's, lowers
    the learning gain and, after ``max_rollbacks``, freezes learning."""

    enabled: bool = True
    """False: every update is taken as the law computes it (the paper's
    literal laws are run that way)."""

    rise_fraction: float = 0.05
    """A trial whose measured tip RMSE on any axis exceeds the best trial's
    on that axis by more than this fraction (and by ``rise_floor_m``) rolls back."""

    rise_floor_m: float = 0.0005
    """A rise must also exceed this (the camera's noise floor), so that
    noise on an axis already near zero error never counts as divergence."""

    chatter_limit_pa: float = 1500.0
    """Bound on the learnt input's step-to-step alternation, per axis: the
    RMS of ff_k - (ff_{k-1} + ff_{k+1}) / 2 over the trial. An update above it
    is refused (rolled back)."""

    gain_factor: float = 0.5
    """The learning gain is multiplied by this at every rollback."""

    max_rollbacks: int = 2
    """After this many rollbacks, learning is frozen at the best memory."""


@dc.dataclass
class IlcParams:
    """Iterative-learning part of the controller."""

    law: str = "norm_optimal"
    """``norm_optimal`` (default, monotonic for the nominal model), ``paper``
    (eq. 1 + eq. 4 taken literally) or ``none`` (PID only)."""

    paper_set_pa: list[float] = dc.field(default_factory=lambda: [400.0, 400.0, 400.0])
    """P^set of eq. 4 per axis (x, y, z), law ``paper`` only."""

    error_scale_m: float = 0.001
    """Norm-optimal weights: a tip error of this size costs as much as a
    change of ``step_scale_pa`` in the feedforward between trials."""

    step_scale_pa: float = 800.0
    """See ``error_scale_m``; larger = faster, less robust learning."""

    learning_gain: float = 0.6
    """γ in (0, 1]: fraction of the norm-optimal step taken per trial (margin
    for model mismatch and camera noise)."""

    q_cutoff_hz: float = 0.5
    """Cut-off of the robustness (Q) filter on the learnt feedforward: after
    every update the memory is low-pass filtered, zero phase (a Butterworth
    gain of order ``q_order`` applied in the trial's cosine basis, so a
    constant passes unchanged and no edge is distorted). Above the cut-off
    the learning stops trusting the model: it then tolerates any model error
    there (``docs/control.md``, *Robustness*). 0 = no filter: convergence is
    then guaranteed for the design model only."""

    q_order: int = 2
    """Order of the Q filter's Butterworth gain."""

    supervisor: LearningSupervisorParams = dc.field(default_factory=LearningSupervisorParams)
    """Checks each trial's outcome before the memory is updated."""

    prior_scale_pa: float = 3000.0
    """σr: weight of the model prior u_ref (the static inverse-map pressures at
    the target). Directions of the feedforward the trial barely observes
    (e.g. its last second, whose effect falls after the trial ends) relax to
    u_ref instead of random-walking on camera noise; well-observed directions
    are practically unbiased."""


@dc.dataclass
class PidIlcParams:
    """PID + ILC controller parameters (per axis lists are x, y, z)."""

    period_s: float = 0.2
    """Control period Ts (5 Hz, [XU22 §3.2])."""

    offset_s: float = 0.05
    """Phase of the control update within the period: runs when the camera
    frame of the period has arrived (its latency)."""

    kp: list[float] = dc.field(default_factory=lambda: [4500.0, 4500.0, 1500.0])
    """K_P per axis, Pa per metre of error per step (acts as an integral gain
    on P_out, see module docstring)."""

    ki: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """K_I per axis, Pa per (m s) per step."""

    kd: list[float] = dc.field(default_factory=lambda: [600.0, 600.0, 250.0])
    """K_D per axis, Pa s per metre per step (acts as a proportional gain)."""

    pressure_limit_pa: list[float] = dc.field(default_factory=lambda: [25e3] * 5)
    """Safety clamp per channel (pea, b1, b2, b3, b4), far below the valve's
    900 kPa."""

    measurement_timeout_s: float = 1.0
    """A measurement older than this vents all channels (``docs/architecture.md``)."""

    output_resolution_pa: float = -1.0
    """Pressure step of the valve DAC. The output is rounded to it with
    first-order error diffusion (sigma-delta), so the *mean* delivered
    pressure equals the computed one while the chamber lag filters the
    one-count toggling. With a 12-bit DAC over 0-0.9 MPa one count is 0.22 kPa,
    about 8 mm of z at the control-test target: without noise shaping z
    limit-cycles over several mm. -1 = take it from the valve model
    (station factory); 0 = no rounding."""

    feedforward: str = "none"
    """``none`` (the paper) or ``static_map``: add the inverse static map of
    the current target (model-based pressures that hold it at rest), so a new
    target is answered at once and the PID only removes the residual; used
    for waypoint tracking."""

    antagonistic_bias_pa: float = 0.0
    """0 = the paper's quadrant rule (one bellows per axis, the other vented).
    > 0: both bellows of an axis carry this bias and the signed bending
    demand is added to one of them (co-contraction). With the 4 kPa valve dead
    zone a single bellows cannot hold small bends (|x| or |y| below ~40 mm);
    a bias above the dead zone can. Net bending then reaches
    pressure_limit - bias."""

    ilc: IlcParams = dc.field(default_factory=IlcParams)
    """Learning law and its parameters."""


def validate_pid_ilc_params(c: PidIlcParams) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    for name in ("period_s", "offset_s", "measurement_timeout_s"):
        v = getattr(c, name)
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"controller.{name} must be finite and >= 0, got {v!r}")
    if c.period_s <= 0:
        raise ValueError("controller.period_s must be > 0")
    if c.offset_s >= c.period_s:
        raise ValueError("controller.offset_s must be smaller than controller.period_s")
    for name in ("kp", "ki", "kd"):
        v = getattr(c, name)
        if len(v) != 3 or not all(math.isfinite(g) and g >= 0 for g in v):
            raise ValueError(f"controller.{name} must be 3 finite gains >= 0 (x, y, z)")
    lim = c.pressure_limit_pa
    if len(lim) != 5 or not all(math.isfinite(p) and p > 0 for p in lim):
        raise ValueError("controller.pressure_limit_pa must be 5 finite pressures > 0")
    if not math.isfinite(c.output_resolution_pa) or (
        c.output_resolution_pa < 0 and c.output_resolution_pa != -1
    ):
        raise ValueError("controller.output_resolution_pa must be >= 0 or -1 (from the valves)")
    if c.feedforward not in FEEDFORWARDS:
        raise ValueError(f"controller.feedforward must be one of {FEEDFORWARDS}, got {c.feedforward!r}")
    bias = c.antagonistic_bias_pa
    if not (math.isfinite(bias) and 0 <= bias < min(c.pressure_limit_pa[1:])):
        raise ValueError("controller.antagonistic_bias_pa must be in [0, the bellows' pressure limit)")
    if c.ilc.law not in LAWS:
        raise ValueError(f"controller.ilc.law must be one of {LAWS}, got {c.ilc.law!r}")
    if len(c.ilc.paper_set_pa) != 3 or min(c.ilc.paper_set_pa) < 0:
        raise ValueError("controller.ilc.paper_set_pa must be 3 pressures >= 0")
    for name in ("error_scale_m", "step_scale_pa", "prior_scale_pa"):
        v = getattr(c.ilc, name)
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f"controller.ilc.{name} must be > 0")
    if not 0 < c.ilc.learning_gain <= 1:
        raise ValueError("controller.ilc.learning_gain must be in (0, 1]")
    nyquist = 0.5 / c.period_s
    if not (math.isfinite(c.ilc.q_cutoff_hz) and 0 <= c.ilc.q_cutoff_hz):
        raise ValueError("controller.ilc.q_cutoff_hz must be >= 0 (0 = no Q filter)")
    if c.ilc.q_cutoff_hz > nyquist:
        raise ValueError(f"controller.ilc.q_cutoff_hz must not exceed the control Nyquist {nyquist:g} Hz")
    if int(c.ilc.q_order) != c.ilc.q_order or not 1 <= c.ilc.q_order <= 8:
        raise ValueError("controller.ilc.q_order must be an integer in [1, 8]")
    sup = c.ilc.supervisor
    for name in ("rise_fraction", "rise_floor_m", "chatter_limit_pa"):
        v = getattr(sup, name)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"controller.ilc.supervisor.{name} must be > 0")
    if not 0 < sup.gain_factor < 1:
        raise ValueError("controller.ilc.supervisor.gain_factor must be in (0, 1)")
    if int(sup.max_rollbacks) != sup.max_rollbacks or sup.max_rollbacks < 0:
        raise ValueError("controller.ilc.supervisor.max_rollbacks must be an integer >= 0")


@dc.dataclass
class OustaloupParams:
    """Band and order of Oustaloup's approximation (FOMCON's defaults)."""

    omega_low_rad_s: float = 1e-3
    """ω_b, lower edge of the fitting band."""

    omega_high_rad_s: float = 1e3
    """ω_h, upper edge of the fitting band."""

    order: int = 5
    """N: the filter has 2N + 1 zeros and poles."""


#: FOMCON's default band and order (1e-3..1e3 rad/s, N = 5)
DEFAULT_BAND = OustaloupParams()


def validate_oustaloup(p: OustaloupParams) -> None:
    if not (math.isfinite(p.omega_low_rad_s) and math.isfinite(p.omega_high_rad_s)):
        raise ValueError("Oustaloup band edges must be finite")
    if not 0 < p.omega_low_rad_s < p.omega_high_rad_s:
        raise ValueError(
            f"Oustaloup band must satisfy 0 < omega_low < omega_high, got "
            f"[{p.omega_low_rad_s}, {p.omega_high_rad_s}] rad/s"
        )
    if int(p.order) != p.order or p.order < 1:
        raise ValueError(f"Oustaloup order must be an integer >= 1, got {p.order}")


@dc.dataclass
class FopidGains:
    """K_p + K_i / s^λ + K_d s^μ (the paper's FOPID: 50, 100, 0.5, 0.8, 0.5)."""

    kp: float = 50.0
    ki: float = 100.0
    kd: float = 0.5
    lam: float = 0.8
    """λ, order of the integral, in (0, 2)."""
    mu: float = 0.5
    """μ, order of the derivative, in [0, 1)."""


def validate_fopid(g: FopidGains) -> None:
    for name in ("kp", "ki", "kd"):
        v = getattr(g, name)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"FOPID gain {name} must be finite and >= 0, got {v}")
    if not 0 < g.lam < 2:
        raise ValueError(f"FOPID lambda must be in (0, 2), got {g.lam}")
    if not 0 <= g.mu < 1:
        raise ValueError(f"FOPID mu must be in [0, 1), got {g.mu}")


@dc.dataclass
class MpcParams:
    """Horizons, weights and limits (defaults: the paper's p = 10, m = 2)."""

    prediction_horizon: int = 10
    """p: predicted output steps."""

    control_horizon: int = 2
    """m: free moves; the input is held after them."""

    output_weight: float = 1.0
    """Q (per output, scalar here): weight of (y - r)²."""

    move_weight: float = 1.0
    """R: weight of Δu² (the paper's cost has Q = R = 1 in its units)."""

    u_min: float = -math.inf
    u_max: float = math.inf
    du_max: float = math.inf
    """Largest |Δu| per update."""


def validate_mpc(p: MpcParams) -> None:
    if int(p.prediction_horizon) != p.prediction_horizon or p.prediction_horizon < 1:
        raise ValueError(f"MPC prediction_horizon must be an integer >= 1, got {p.prediction_horizon}")
    if int(p.control_horizon) != p.control_horizon or not 1 <= p.control_horizon <= p.prediction_horizon:
        raise ValueError("MPC control_horizon must be an integer in [1, prediction_horizon]")
    for name in ("output_weight", "move_weight"):
        v = getattr(p, name)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"MPC {name} must be finite and > 0, got {v}")
    if not p.u_min < p.u_max:
        raise ValueError(f"MPC needs u_min < u_max, got [{p.u_min}, {p.u_max}]")
    if not p.du_max > 0:
        raise ValueError(f"MPC du_max must be > 0, got {p.du_max}")


@dc.dataclass
class AxisPidGains:
    """K_p + K_i / s + K_d N s / (s + N) per axis (x, y, z), on ε in metres."""

    kp: list[float] = dc.field(default_factory=lambda: [3000.0, 3000.0, 1250.0])
    """Pa per m."""
    ki: list[float] = dc.field(default_factory=lambda: [22500.0, 22500.0, 7500.0])
    """Pa per (m s)."""
    kd: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Pa s per m."""
    n_filter: float = 5.0
    """Derivative filter N (rad/s; the 5 Hz loop's Nyquist is 15.7 rad/s)."""


def _default_fopid():
    return [FopidAxis(), FopidAxis(), FopidAxis(kp=1250.0, ki=7500.0)]


@dc.dataclass
class FopidAxis:
    """K_p + K_i / s^λ + K_d s^μ for one axis (ε in metres)."""

    kp: float = 3000.0
    ki: float = 22500.0
    kd: float = 0.0
    lam: float = 1.0
    mu: float = 0.5


@dc.dataclass
class AxisControllersConfig:
    """Settings of the ``pid``, ``fopid`` and ``mpc`` arm controllers."""

    pid: AxisPidGains = dc.field(default_factory=AxisPidGains)
    """Gains of ``pid``."""

    fopid: list[FopidAxis] = dc.field(default_factory=_default_fopid)
    """Gains of ``fopid``, one entry per axis (x, y, z)."""

    oustaloup: OustaloupParams = dc.field(default_factory=lambda: OustaloupParams(1e-3, 10.0, 5))
    """Band and order of ``fopid``'s Oustaloup filters (the band ends below
    the 5 Hz loop's Nyquist frequency, 15.7 rad/s)."""

    mpc: MpcParams = dc.field(
        default_factory=lambda: MpcParams(
            prediction_horizon=10, control_horizon=2, output_weight=1.0, move_weight=1e-11, du_max=5000.0
        )
    )
    """``mpc`` horizons and weights (y in m, u in Pa: 1 mm of error weighs
    as much as a 0.3 kPa move) and the largest move per period; its input
    limits are the axis ranges of the actuation mode (u_min/u_max are
    ignored)."""


def validate_axis_controllers(cfg: AxisControllersConfig, where: str = "axis_controllers") -> None:
    g = cfg.pid
    for name in ("kp", "ki", "kd"):
        v = getattr(g, name)
        if len(v) != 3 or not all(math.isfinite(x) and x >= 0 for x in v):
            raise ValueError(f"{where}.pid.{name} must be 3 finite gains >= 0")
    if not (math.isfinite(g.n_filter) and g.n_filter > 0):
        raise ValueError(f"{where}.pid.n_filter must be > 0")
    if len(cfg.fopid) != 3:
        raise ValueError(f"{where}.fopid must list 3 axes (x, y, z)")
    for i, f in enumerate(cfg.fopid):
        try:
            validate_fopid(FopidGains(f.kp, f.ki, f.kd, f.lam, f.mu))
        except ValueError as exc:
            raise ValueError(f"{where}.fopid[{i}]: {exc}") from None
    validate_oustaloup(cfg.oustaloup)
    validate_mpc(dc.replace(cfg.mpc, u_min=-math.inf, u_max=math.inf))


# --- the control law of a scenario: a typed variant chosen by its YAML tag -------------
#
#   control_law: !PidIlc {}                      the paper's PID + ILC (default)
#   control_law: !Pid {kp: [...], ki: [...]}     per-axis PID, no learning
#   control_law: !Fopid {axes: [...]}            per-axis fractional PID
#   control_law: !Mpc {prediction_horizon: 10}   MIMO MPC on the linearised station
#
# Every law shares the output stage of the scenario's ``controller`` section
# (period, phase, pressure limits, timeout, DAC resolution, feedforward, bias).


@dc.dataclass
class PidIlc:
    """The paper's PID + iterative learning controller [XU22] (the default).
    Its gains and learning law are the ``controller`` section's ``kp``,
    ``ki``, ``kd`` and ``ilc``."""


@dc.dataclass
class Pid(AxisPidGains):
    """A filtered-derivative PID per axis (x, y, z) on the measured tip
    error, no learning [MEE25]."""


@dc.dataclass
class Fopid:
    """A fractional-order PID per axis [MEE25], no learning."""

    axes: list[FopidAxis] = dc.field(default_factory=_default_fopid)
    """Gains, one entry per axis (x, y, z)."""

    oustaloup: OustaloupParams = dc.field(default_factory=lambda: OustaloupParams(1e-3, 10.0, 5))
    """Band and order of the Oustaloup filters (the band ends below the 5 Hz
    loop's Nyquist frequency, 15.7 rad/s)."""


@dc.dataclass
class Mpc(MpcParams):
    """MIMO MPC on the station linearised at the target [MEE25], no
    learning. Defaults for the arm: y in m, u in Pa, so 1 mm of error weighs
    as much as a 0.3 kPa move; at most 5 kPa of move per period; the input
    limits are the axis ranges of the actuation mode (``u_min`` / ``u_max``
    are ignored)."""

    move_weight: float = 1e-11
    """R: weight of Δu² (Pa²)."""

    du_max: float = 5000.0
    """Largest |Δu| per update (Pa)."""


ControlLaw = PidIlc | Pid | Fopid | Mpc

#: each law's short name (summaries, logs, --help)
LAW_KINDS = {PidIlc: "pid_ilc", Pid: "pid", Fopid: "fopid", Mpc: "mpc"}


def law_kind(law) -> str:
    """``pid_ilc``, ``pid``, ``fopid`` or ``mpc``."""
    return LAW_KINDS[type(law)]


def law_of_kind(kind: str):
    """The default law of a short name (e.g. ``mpc`` -> ``Mpc()``)."""
    for cls, name in LAW_KINDS.items():
        if name == kind:
            return cls()
    raise ValueError(f"unknown control law {kind!r}; one of {', '.join(LAW_KINDS.values())}")


def axis_config(law) -> AxisControllersConfig:
    """The per-axis controllers' settings of ``law`` (defaults elsewhere)."""
    cfg = AxisControllersConfig()
    if isinstance(law, Pid):
        return dc.replace(cfg, pid=AxisPidGains(**dc.asdict(law)))
    if isinstance(law, Fopid):
        return dc.replace(cfg, fopid=list(law.axes), oustaloup=law.oustaloup)
    if isinstance(law, Mpc):
        return dc.replace(cfg, mpc=MpcParams(**dc.asdict(law)))
    return cfg


def validate_control_law(law) -> None:
    if type(law) not in LAW_KINDS:
        raise ValueError(f"control_law must be one of !{', !'.join(c.__name__ for c in LAW_KINDS)}")
    tag = f"control_law (!{type(law).__name__})"
    validate_axis_controllers(axis_config(law), tag)
