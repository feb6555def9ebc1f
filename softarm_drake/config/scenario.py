"""Typed scenario files (``diagrams/*.yaml``), in the style of Drake's
``examples/hardware_sim``: a dataclass per section, every field documented,
loaded with :func:`pydrake.common.yaml.yaml_load_typed`.

Unknown keys are refused with their full dotted path and the closest known
key (``yaml_load_typed`` alone names neither); values are then range-checked
(:func:`validate_scenario`). All coordinates are in frame A, SI units.
"""

import dataclasses as dc
import math
from pathlib import Path

from softarm_drake.arm.params import ArmParams, validate_arm_params
from softarm_drake.config.yaml_check import load_typed, read_yaml_mapping
from softarm_drake.controllers.axis_controllers import KINDS, AxisControllersConfig, validate_axis_controllers
from softarm_drake.controllers.pid_ilc_law import PidIlcParams, validate_pid_ilc_params
from softarm_drake.errors import InputError
from softarm_drake.rig.config import RigConfig, validate_rig, validate_rig_timing
from softarm_drake.sensors.camera_model import CameraParams, validate_camera_params
from softarm_drake.valves.proportional import ValveParams, validate_valve_params


@dc.dataclass
class TaskConfig:
    """The repeated reaching task of the control test [XU22 §3.3]."""

    start_m: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.604])
    """Home: every trial starts at rest here (the arm is re-homed between trials)."""

    target_m: list[float] = dc.field(default_factory=lambda: [0.100, 0.110, 0.670])
    """Target tip position."""

    trials: int = 30
    """Number of repeated trials; the learning memory carries over."""

    trial_duration_s: float = 30.0
    """Length of each trial."""

    tolerance_m: float = 0.002
    """|error| band per axis for the reach and settle times."""


@dc.dataclass
class SimulationConfig:
    """How the Diagram is simulated."""

    time_step_s: float = 0.025
    """Plant and valve step (fixed-step RK4, like MultibodyPlant's time_step);
    camera and control periods and offsets must be multiples of it. 0 runs
    them as continuous systems with Drake's error-controlled integrator."""

    integrator: str = "runge_kutta3"
    """Drake integrator for ``time_step_s: 0`` (any IntegratorConfig name)."""

    accuracy: float = 1e-6
    """Integrator accuracy for ``time_step_s: 0``."""

    log_period_s: float = 0.05
    """Sampling period of the logged trajectories."""

    seed: int = 0
    """Seed of the camera noise and dropouts."""

    realtime_rate: float = 0.0
    """Target real-time rate (0 = as fast as possible; 1 to watch live)."""


@dc.dataclass
class VisualizationConfig:
    """Meshcat options (used with ``--meshcat`` / ``--record``)."""

    publish_period_s: float = 0.05
    """Meshcat publish period."""

    record_trials: list[int] = dc.field(default_factory=lambda: [1, -1])
    """Trials kept in a ``--record`` HTML (1-based; -1 = the last)."""

    trail: bool = True
    """Draw the executed tip trail."""


@dc.dataclass
class TrackingConfig:
    """Obstacle-avoiding trajectory tracking (SPEC §8.5): plan, then drive the
    planned path through the arm Diagram one waypoint at a time."""

    scene: str = "planning/paper_scene.yaml"
    """Scene file (relative to the repository root or to this scenario file)."""

    planner: str = "astar"
    """Planner name (as ``python -m softarm_drake.plan --planner``)."""

    spacing_m: float = 0.01
    """A* grid spacing."""

    connectivity: int = 26
    """A* grid connectivity (6, 18, 26)."""

    smooth: bool = True
    """Track the smoothed path (else the raw grid path)."""

    planner_time_limit_s: float = 1.0
    """OMPL planning time."""

    planner_seed: int = 0
    """OMPL seed."""

    waypoint_spacing_m: float = 0.005
    """The planned path is resampled to waypoints at most this far apart."""

    reach_tolerance_m: float = 0.003
    """A waypoint counts as reached when the measured tip is this close."""

    goal_tolerance_m: float = 0.002
    """The goal counts as held within this distance."""

    hold_time_s: float = 2.0
    """The run ends once the goal has been held this long."""

    repulsion: bool = True
    """Push the target out of alert regions the measured tip enters."""

    repulsion_gain: float = 2.0
    """Target offset per metre of intrusion."""

    repulsion_band_m: float = 0.0
    """Repulsion starts this far outside the alert region (0: only inside)."""

    max_duration_s: float = 180.0
    """Give up after this long."""


@dc.dataclass
class Scenario:
    """Everything that defines one run of the arm Diagram."""

    name: str = "paper_control_test"
    """Short name, echoed in summaries."""

    description: str = ""
    """Free text."""

    arm: ArmParams = dc.field(default_factory=ArmParams)
    """The reduced pneumatic arm plant (SPEC §3)."""

    valves: ValveParams = dc.field(default_factory=ValveParams)
    """The proportional valves (SPEC §4)."""

    camera: CameraParams = dc.field(default_factory=CameraParams)
    """The kinematic camera (SPEC §5)."""

    controller: PidIlcParams = dc.field(default_factory=PidIlcParams)
    """The PID + ILC controller (SPEC §6). Its period, phase, pressure
    limits, measurement timeout, DAC resolution, feedforward and antagonistic
    bias apply to every ``controller_kind``."""

    controller_kind: str = "pid_ilc"
    """``pid_ilc`` (the paper's, default), ``pid`` (filtered-derivative PID
    per axis), ``fopid`` (fractional PID per axis) or ``mpc`` (MIMO MPC on
    the linearised station), see :mod:`softarm_drake.controllers.axis_controllers`."""

    axis_controllers: AxisControllersConfig = dc.field(default_factory=AxisControllersConfig)
    """Gains and settings of the ``pid``, ``fopid`` and ``mpc`` kinds."""

    task: TaskConfig = dc.field(default_factory=TaskConfig)
    """Start, target and repetitions."""

    simulation: SimulationConfig = dc.field(default_factory=SimulationConfig)
    """Time step, logging, seed."""

    visualization: VisualizationConfig = dc.field(default_factory=VisualizationConfig)
    """Meshcat."""

    knowledge_file: str = ""
    """Experiential knowledge database (``python -m softarm_drake.knowledge
    build``): if given, trial 1 starts with the learnt feedforward of the
    knowledge point nearest the target. Relative paths: from the working
    directory, else the repository root."""

    tracking: TrackingConfig | None = None
    """If given, the run tracks a planned obstacle-avoiding path (task.start_m
    and task.target_m are then the scene's start and goal) instead of the
    repeated reaching trials."""

    station: str = "sim"
    """``sim``: the simulated station (valves, plant, camera in this
    process). ``rig``: the hardware interface over LCM (a rig, or
    ``python -m softarm_drake.rig_emulator``), with the same ports."""

    rig: RigConfig = dc.field(default_factory=RigConfig)
    """LCM URL, channels, lockstep or real time, watchdog (``station: rig``
    and the rig emulator)."""


STATIONS = ("sim", "rig")


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file; raises :class:`InputError`."""
    path = Path(path)
    raw = read_yaml_mapping(path, "scenario")
    scenario = load_typed(path, Scenario, raw)
    try:
        validate_scenario(scenario)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from exc
    return scenario


def _finite_vector(value, n: int, name: str) -> None:
    if len(value) != n or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value):
        raise ValueError(f"{name} must be {n} finite numbers, got {value!r}")


def validate_scenario(s: Scenario) -> None:
    """Range-check every section; raises ``ValueError`` naming the field."""
    validate_arm_params(s.arm)
    validate_valve_params(s.valves)
    validate_camera_params(s.camera)
    validate_pid_ilc_params(s.controller)
    if s.controller_kind not in KINDS:
        raise ValueError(f"controller_kind must be one of {KINDS}, got {s.controller_kind!r}")
    validate_axis_controllers(s.axis_controllers)
    t = s.task
    _finite_vector(t.start_m, 3, "task.start_m")
    _finite_vector(t.target_m, 3, "task.target_m")
    if t.trials < 1:
        raise ValueError(f"task.trials must be >= 1, got {t.trials}")
    if not (math.isfinite(t.trial_duration_s) and t.trial_duration_s > s.controller.offset_s):
        raise ValueError("task.trial_duration_s must exceed controller.offset_s")
    if not (math.isfinite(t.tolerance_m) and t.tolerance_m > 0):
        raise ValueError("task.tolerance_m must be > 0")
    sim = s.simulation
    if not (math.isfinite(sim.time_step_s) and sim.time_step_s >= 0):
        raise ValueError("simulation.time_step_s must be >= 0")
    if not (math.isfinite(sim.log_period_s) and sim.log_period_s > 0):
        raise ValueError("simulation.log_period_s must be > 0")
    if not (math.isfinite(sim.realtime_rate) and sim.realtime_rate >= 0):
        raise ValueError("simulation.realtime_rate must be >= 0")
    if not (math.isfinite(s.visualization.publish_period_s) and s.visualization.publish_period_s > 0):
        raise ValueError("visualization.publish_period_s must be > 0")
    if s.tracking is not None:
        tr = s.tracking
        for name in (
            "spacing_m",
            "planner_time_limit_s",
            "waypoint_spacing_m",
            "reach_tolerance_m",
            "goal_tolerance_m",
            "max_duration_s",
        ):
            v = getattr(tr, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"tracking.{name} must be > 0, got {v!r}")
        for name in ("hold_time_s", "repulsion_gain", "repulsion_band_m"):
            v = getattr(tr, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"tracking.{name} must be >= 0, got {v!r}")
        if tr.connectivity not in (6, 18, 26):
            raise ValueError("tracking.connectivity must be 6, 18 or 26")
    if s.station not in STATIONS:
        raise ValueError(f"station must be one of {STATIONS}, got {s.station!r}")
    validate_rig(s.rig)
    if s.station == "rig":
        validate_rig_timing(s)
        if s.tracking is not None:
            raise ValueError("tracking runs on the simulated station only (station: sim)")
        if s.simulation.time_step_s == 0:
            raise ValueError("station 'rig' needs the discrete plant timeline (simulation.time_step_s > 0)")
    if s.controller.measurement_timeout_s < s.camera.period_s:
        raise ValueError(
            f"controller.measurement_timeout_s must be at least one camera period ({s.camera.period_s} s)"
        )
