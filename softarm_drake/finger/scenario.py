"""The finger-actuator scenario (``docs/identification.md``): plant, valve loop, sensors,
identification experiment and controller settings, one YAML file
(``diagrams/finger_actuator.yaml``) loaded with ``yaml_load_typed``."""

import dataclasses as dc
import math
from pathlib import Path

from softarm_drake.controllers.settings import (
    FopidGains,
    MpcParams,
    OustaloupParams,
    validate_fopid,
    validate_mpc,
    validate_oustaloup,
)
from softarm_drake.finger.model import FingerParams, FingerSensorParams, PwmLoopParams, validate_finger


@dc.dataclass
class IdentificationExperiment:
    """The pressure sequence of the identification experiment (``docs/identification.md``)."""

    duration_s: float = 120.0
    """Length of the record (the first half estimates, the second validates)."""

    sample_period_s: float = 0.01
    """Sampling of t, u, y in the CSV (100 Hz)."""

    min_pressure_pa: float = 0.0
    max_pressure_pa: float = 30e3
    """Set-point levels are drawn uniformly in [min, max]."""

    min_hold_s: float = 0.3
    max_hold_s: float = 2.0
    """Each level is held for a time drawn uniformly in [min_hold_s, max_hold_s]."""

    seed: int = 1
    """Levels, hold times and sensor noise."""


@dc.dataclass
class PidGains:
    """K_p + K_i / s + K_d N s / (s + N) on the deformation error (Pa per m)."""

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    n: float = 100.0
    """Derivative filter N (rad/s)."""


@dc.dataclass
class FingerControl:
    """Closed-loop settings shared by the controllers."""

    sample_time_s: float = 0.001
    """Controller period (the paper's MPC: 1 ms)."""

    duration_s: float = 4.0
    """Length of each step-response run."""

    reference_pa: float = 10e3
    """Step target, given as the pressure whose static deformation it is
    (10 kPa -> 101 mm, the FEA's anchor)."""

    tuning_criterion: str = "ITAE"
    """ISE, IAE or ITAE: what PID and FOPID tuning minimises."""

    tune_gains: bool = True
    """True: tune PID and FOPID on the design model (starting from the gains
    below when they are non-zero, else from an IMC-style PI). False: use the
    gains below as they are."""

    pid: PidGains = dc.field(default_factory=PidGains)
    """PID gains (Pa per m of deformation error) or the tuning start."""

    fopid: FopidGains = dc.field(default_factory=lambda: FopidGains(kp=0.0, ki=0.0, kd=0.0, lam=0.9, mu=0.5))
    """FOPID gains or the tuning start."""

    oustaloup: OustaloupParams = dc.field(default_factory=lambda: OustaloupParams(1e-2, 1e3, 5))
    """Band and order of the FOPID's Oustaloup filters."""

    mpc: MpcParams = dc.field(
        default_factory=lambda: MpcParams(
            prediction_horizon=10,
            control_horizon=2,
            output_weight=1.0,
            move_weight=1e-11,
            u_min=0.0,
            u_max=30e3,
            du_max=1000.0,
        )
    )
    """MPC on the identified model, at the model's sample time (u: pressure
    set-point, Pa; y: m; weights per m² and Pa²: 1 mm of error weighs as
    much as a 0.3 kPa move)."""


@dc.dataclass
class FingerScenario:
    """Everything a finger identification or controller comparison uses."""

    plant: FingerParams = dc.field(default_factory=FingerParams)
    """The reduced actuator."""

    pwm: PwmLoopParams = dc.field(default_factory=PwmLoopParams)
    """The MCU's solenoid PWM loop."""

    sensor: FingerSensorParams = dc.field(default_factory=FingerSensorParams)
    """Deformation sensor."""

    identification: IdentificationExperiment = dc.field(default_factory=IdentificationExperiment)
    """The experiment that generates identification data."""

    control: FingerControl = dc.field(default_factory=FingerControl)
    """The closed-loop comparison."""


TUNING_CRITERIA = ("ISE", "IAE", "ITAE")


def validate_finger_scenario(s: FingerScenario) -> None:
    validate_finger(s.plant, s.pwm, s.sensor)
    e = s.identification
    for name in ("duration_s", "sample_period_s", "min_hold_s", "max_hold_s"):
        v = getattr(e, name)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"identification.{name} must be finite and > 0, got {v}")
    if not 0 <= e.min_pressure_pa < e.max_pressure_pa <= s.plant.max_pressure_pa:
        raise ValueError("identification pressures must satisfy 0 <= min < max <= plant.max_pressure_pa")
    if e.min_hold_s > e.max_hold_s:
        raise ValueError("identification.min_hold_s must be <= max_hold_s")
    if e.duration_s < 100 * e.sample_period_s:
        raise ValueError("identification.duration_s must hold at least 100 samples")
    c = s.control
    if not (math.isfinite(c.sample_time_s) and c.sample_time_s > 0):
        raise ValueError("control.sample_time_s must be > 0")
    if not (math.isfinite(c.duration_s) and c.duration_s > 10 * c.sample_time_s):
        raise ValueError("control.duration_s must be longer than 10 samples")
    if not (math.isfinite(c.reference_pa) and 0 < c.reference_pa <= s.plant.max_pressure_pa):
        raise ValueError(
            f"control.reference_pa must be in (0, {s.plant.max_pressure_pa}] Pa, got {c.reference_pa}"
        )
    if c.tuning_criterion not in TUNING_CRITERIA:
        raise ValueError(f"control.tuning_criterion must be one of {TUNING_CRITERIA}")
    validate_fopid(c.fopid)
    validate_oustaloup(c.oustaloup)
    validate_mpc(c.mpc)


def load_finger_scenario(path, text: str = "") -> FingerScenario:
    """Load and validate; raises :class:`~softarm_drake.errors.InputError`.
    ``text``: YAML layered over the file (``--scenario-text``)."""
    from softarm_drake.config.yaml_check import load_typed, override_mapping
    from softarm_drake.io.yamlfile import read_yaml_mapping

    path = Path(path)
    s = load_typed(path, FingerScenario, read_yaml_mapping(path, "finger scenario"), "finger scenario")
    raw = override_mapping(text, "--scenario-text", "finger scenario") if text else None
    if raw is not None:
        s = load_typed(Path("--scenario-text"), FingerScenario, raw, "finger scenario", text=text, defaults=s)
    try:
        validate_finger_scenario(s)
    except ValueError as exc:
        from softarm_drake.errors import InputError

        raise InputError(f"{path}: {exc}") from exc
    return s
