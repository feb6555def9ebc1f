"""Typed scenario files (``diagrams/*.yaml``), in the style of Drake's
``examples/hardware_sim``: a dataclass per section, every field documented,
loaded with :func:`pydrake.common.yaml.yaml_load_typed`. Where Drake has its
own config struct the section is that struct (``simulator_config``:
``SimulatorConfig``; ``rig.lcm``: ``DrakeLcmParams``).

Unknown keys are refused with their full dotted path and the closest known
key (``yaml_load_typed`` alone names neither); values are then range-checked
(:func:`validate_scenario`). All coordinates are in frame A, SI units.

Loading a scenario imports only configuration: the controller, rig, arm,
valve and camera settings modules and Drake's config structs, never a Drake
system of this package, OSQP or python-control (a test checks it).
"""

import dataclasses as dc
import math
from pathlib import Path

from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from softarm_drake.arm.cosserat_params import CosseratArmParams, validate_cosserat
from softarm_drake.arm.params import ArmParams, validate_arm_params
from softarm_drake.config.yaml_check import include_arm, load_typed, override_mapping
from softarm_drake.controllers.settings import (
    ControlLaw,
    PidIlc,
    PidIlcParams,
    law_kind,
    validate_control_law,
    validate_pid_ilc_params,
)
from softarm_drake.errors import InputError, require_positive
from softarm_drake.io.yamlfile import load_yaml_text, read_yaml_mapping
from softarm_drake.rig.config import RigConfig, validate_rig, validate_rig_timing
from softarm_drake.sensors.camera_model import Kinematic, Rendered, validate_camera_params
from softarm_drake.valves.proportional import ValveParams, validate_valve_params
from softarm_drake.vision.setup import resolve_calibration_dir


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
    them as continuous systems with the integrator of ``simulator_config``."""

    log_period_s: float = 0.05
    """Sampling period of the logged trajectories."""

    seed: int = 0
    """Seed of the camera noise and dropouts."""


@dc.dataclass
class MeshcatOptions:
    """Meshcat options (used with ``--meshcat`` / ``--record``)."""

    publish_period_s: float = 0.05
    """Meshcat publish period."""

    record_trials: list[int] = dc.field(default_factory=lambda: [1, -1])
    """Trials kept in a ``--record`` HTML (1-based; -1 = the last)."""

    trail: bool = True
    """Draw the executed tip trail."""


@dc.dataclass
class Timed:
    """``tracking.timing: !Timed {...}``: the target moves along the path
    with a speed profile (accelerate, cruise, brake), ``lead_s`` ahead of
    the clock (docs/tracking.md)."""

    speed_m_s: float = 0.012
    """Cruise speed of the target along the path."""

    accel_m_s2: float = 0.0025
    """Acceleration and braking of the target."""

    lead_s: float = 1.0
    """The target runs this far ahead of the clock (the arm's lag)."""

    corner_speed_m_s: float = 0.004
    """The target's speed where the path turns by a right angle or more
    (blending to ``speed_m_s`` on straight stretches): a lagging arm
    overshoots a corner taken at full speed (docs/tracking.md)."""


@dc.dataclass
class Waypoints:
    """``tracking.timing: !Waypoints {}``: one waypoint at a time, the next
    once the measured tip is within ``tracking.reach_tolerance_m`` of the
    current one (the paper's way; docs/tracking.md)."""


def timing_name(t: Timed | Waypoints) -> str:
    """``timed`` or ``waypoints``: how summaries name the timing."""
    return "timed" if isinstance(t, Timed) else "waypoints"


@dc.dataclass
class GeofenceConfig:
    """``tracking.geofence``: the controller side's guard against obstacles
    (``docs/tracking.md``, *Geofence*). From each fresh valid frame it
    predicts the arm's body with the controller's arm model (the body is
    fixed by the tip: the kinematics) and vents when that body comes closer
    than ``body_margin_m`` to an obstacle (the planned ones, and the ones
    the bench declares where they differ), or the measured tip leaves the
    planned path by more than ``max_deviation_m``. Only the measurement and
    the model: no ground truth."""

    enabled: bool = True
    """False: no geofence (the run is not guarded)."""

    body_margin_m: float = 0.001
    """Vent when the predicted body is this close to a planned obstacle (m).
    The plan keeps the body ``alert_margin`` minus half the arm's width
    (5 mm on the built-in scenes) from them; tracking passes there at 5-7 mm."""

    declared_margin_m: float = 0.008
    """The same for an obstacle the bench declares where the plan has it
    elsewhere (m): the plan promises nothing about it, and a vented arm
    still moves 4-5 mm before it stops (docs/tracking.md)."""

    lookahead_s: float = 0.4
    """The body's approach over the last frame, extrapolated this far ahead,
    counts too: a body closing in fast vents earlier (two frames at 5 Hz:
    the frame that shows it and the vent's own period)."""

    max_deviation_m: float = 0.012
    """Vent when the measured tip is this far from the planned path (m)."""

    hold_after_trip_s: float = 2.0
    """After a trip the valves stay vented and the trial runs on this long
    (the arm relaxes; the ground truth of an emulator shows where it went),
    then ends."""


@dc.dataclass
class TrackingConfig:
    """Obstacle-avoiding trajectory tracking (``docs/tracking.md``): plan, then
    drive the planned path through the arm Diagram one waypoint at a time."""

    scene: str = "paper_scene"
    """Scene: a file (relative to this scenario file, then the working
    directory) or the name of a built-in scene (``planning/*.yaml``)."""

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

    timing: Timed | Waypoints = dc.field(default_factory=Timed)
    """How the path is fed to the controller, a tagged variant: ``!Timed
    {...}`` (the default: the target moves along the path with a speed
    profile) or ``!Waypoints {}`` (the paper's way: the next waypoint once
    the tip is within ``reach_tolerance_m`` of the current one)."""

    goal_trim_gain_per_s: float = 1.0
    """At the goal, the remaining error is integrated into the target at this
    rate (an outer integral loop; 0: off)."""

    goal_trim_limit_m: float = 0.01
    """Bound of the goal trim per axis."""

    geofence: GeofenceConfig = dc.field(default_factory=GeofenceConfig)
    """The controller side's guard against obstacles (see :class:`GeofenceConfig`)."""


@dc.dataclass
class ModelPlant:
    """The design model's family with other parameters (a plant variant:
    other valve lags, an asymmetric exhaust, another dead zone, other
    stiffness). The first kind of ``plant``: an untagged ``plant:`` is this."""

    arm: ArmParams | None = None
    """The plant's arm parameters (default: the scenario's ``arm``)."""

    valves: ValveParams | None = None
    """The plant's valves (default: the scenario's ``valves``)."""


@dc.dataclass
class CosseratPlant:
    """A Cosserat rod simulated by PyElastica with its own chambers
    (:mod:`softarm_drake.arm.cosserat`), behind the ``valves`` below: an
    arm whose physics was written elsewhere."""

    rod: CosseratArmParams = dc.field(default_factory=CosseratArmParams)
    """The rod and its chambers."""

    valves: ValveParams | None = None
    """The plant's valves (default: the scenario's ``valves``)."""


def plant_arm(s: "Scenario") -> ArmParams:
    """The arm parameters the station simulates (a :class:`ModelPlant`, or none)."""
    return s.plant.arm if isinstance(s.plant, ModelPlant) and s.plant.arm is not None else s.arm


def plant_valves(s: "Scenario") -> ValveParams:
    """The valves the station simulates."""
    return s.plant.valves if s.plant is not None and s.plant.valves is not None else s.valves


@dc.dataclass
class Scenario:
    """Everything that defines one run of the arm Diagram."""

    name: str = "paper_control_test"
    """Short name, echoed in summaries."""

    description: str = ""
    """Free text."""

    arm: ArmParams = dc.field(default_factory=ArmParams)
    """The reduced pneumatic arm plant (``docs/model.md``)."""

    arm_file: str = ""
    """A YAML file whose ``arm:`` section replaces this one (e.g. the
    ``arm_fitted.yaml`` that ``python -m softarm_drake.fit_arm fit``
    writes), relative to this scenario file, then the working directory.
    Give ``arm`` or ``arm_file``, not both. Once loaded, the scenario holds
    the file's values in ``arm`` and ``arm_file`` names the file it read."""

    valves: ValveParams = dc.field(default_factory=ValveParams)
    """The proportional valves (``docs/model.md``)."""

    camera: Kinematic | Rendered = dc.field(default_factory=Kinematic)
    """The camera, a tagged variant: ``!Kinematic {...}`` (the default; an
    untagged ``camera:`` is this: the true tip plus noise, ``docs/model.md``)
    or ``!Rendered {...}`` (rendered and tracked, ``docs/camera.md``)."""

    controller: PidIlcParams = dc.field(default_factory=PidIlcParams)
    """The controller (``docs/control.md``): its period, phase, pressure
    limits, measurement timeout, DAC resolution, feedforward and antagonistic
    bias apply to every ``control_law``; its gains and learning law are the
    PID + ILC's."""

    control_law: ControlLaw = dc.field(default_factory=PidIlc)
    """The feedback law, a typed variant chosen by its YAML tag: ``!PidIlc {}``
    (the paper's PID + ILC, default), ``!Pid {kp, ki, kd, n_filter}``
    (filtered-derivative PID per axis), ``!Fopid {axes, oustaloup}``
    (fractional PID per axis) or ``!Mpc {prediction_horizon, ...}`` (MIMO
    MPC on the linearised station), see
    :mod:`softarm_drake.controllers.axis_controllers`."""

    task: TaskConfig = dc.field(default_factory=TaskConfig)
    """Start, target and repetitions."""

    simulation: SimulationConfig = dc.field(default_factory=SimulationConfig)
    """Time step, logging, seed."""

    simulator_config: SimulatorConfig = dc.field(
        default_factory=lambda: SimulatorConfig(integration_scheme="runge_kutta3", accuracy=1e-6)
    )
    """Drake's simulator settings, applied with ``ApplySimulatorConfig`` to
    every run: ``integration_scheme`` and ``accuracy`` (they matter for
    ``simulation.time_step_s: 0``; the discrete plant steps itself),
    ``target_realtime_rate`` (0 = as fast as possible, 1 to watch live)."""

    meshcat: MeshcatOptions = dc.field(default_factory=MeshcatOptions)
    """Meshcat (with ``--meshcat`` / ``--record``). Named for what it sets:
    this is not Drake's ``VisualizationConfig``."""

    knowledge_file: str = ""
    """Experiential knowledge database (``python -m softarm_drake.knowledge
    build``): if given, trial 1 starts with the learnt feedforward of the
    knowledge point nearest the target. A relative path is taken from the
    working directory, then from this scenario file's directory."""

    tracking: TrackingConfig | None = None
    """If given, the run tracks a planned obstacle-avoiding path (task.start_m
    and task.target_m are then the scene's start and goal) instead of the
    repeated reaching trials."""

    station: str = "sim"
    """``sim``: the simulated station (valves, plant, camera in this
    process). ``rig``: the hardware interface over LCM (a rig, or
    ``python -m softarm_drake.rig_emulator``), with the same ports."""

    rig: RigConfig = dc.field(default_factory=RigConfig)
    """LCM, channels, lockstep or real time, watchdog (``station: rig``
    and the rig emulator)."""

    plant: ModelPlant | CosseratPlant | None = None
    """The arm in front of the controller, when it is not the controller's
    own model: what the simulated station (and so the rig emulator)
    simulates, while the controller keeps designing on ``arm`` and
    ``valves`` (``docs/control.md``, *Arms the controller was not designed
    on*). A typed variant: ``plant: {arm: ..., valves: ...}`` (untagged, a
    :class:`ModelPlant`) or ``plant: !CosseratPlant {rod: ..., valves: ...}``.
    Absent: the station simulates the controller's model."""

    @property
    def controller_kind(self) -> str:
        """The control law's short name: ``pid_ilc``, ``pid``, ``fopid`` or ``mpc``."""
        return law_kind(self.control_law)


#: keys that moved, and where to (named in the error for an old file)
MOVED_KEYS = {
    "simulation.integrator": "simulator_config.integration_scheme",
    "simulation.accuracy": "simulator_config.accuracy",
    "simulation.realtime_rate": "simulator_config.target_realtime_rate",
    "rig.lcm_url": "rig.lcm.lcm_url",
    "visualization": "meshcat",  # it set Meshcat only; Drake's VisualizationConfig is another thing
    "plant.kind": "plant, a tagged variant (plant: !CosseratPlant {...}; untagged: the model's family)",
    "plant.cosserat": "plant: !CosseratPlant {rod: {...}}",
    "controller_kind": "control_law, a tagged variant (e.g. control_law: !Mpc {})",
    "axis_controllers": "control_law, a tagged variant (e.g. control_law: !Pid {kp: [...]})",
    "camera.kind": "camera, a tagged variant (camera: !Rendered {...}; untagged: kinematic)",
    "camera.rendered": "camera: !Rendered {calibration_dir: ..., image_noise_std: ..., keep_images: ...}",
    "tracking.speed_m_s": "tracking.timing: !Timed {speed_m_s: ...}",
    "tracking.accel_m_s2": "tracking.timing: !Timed {accel_m_s2: ...}",
    "tracking.lead_s": "tracking.timing: !Timed {lead_s: ...}",
}


STATIONS = ("sim", "rig")


def load_scenario(path: str | Path, text: str = "") -> Scenario:
    """Load and validate a scenario file; raises :class:`InputError`.

    ``text`` (the commands' ``--scenario-text``): YAML layered over the
    file before validation, as hardware_sim layers its overrides: e.g.
    ``"{task: {trials: 3}, controller: {ilc: {q_cutoff_hz: 0.3}}}"``. Its
    keys are checked like the file's; a relative ``arm_file`` in it is taken
    from the working directory.

    ``base: NAME|FILE`` in a scenario file: the file is layered over that
    scenario (a built-in name, or a file relative to this one), loaded the
    same way, so a variant says only what differs (e.g. ``rig_tracking`` is
    ``paper_obstacle_tracking`` on the rig)."""
    return _load(Path(path), text, ())


def _load(path: Path, text: str, chain: tuple) -> Scenario:
    raw = read_yaml_mapping(path, "scenario")
    if {"pwm", "identification"} & set(raw):  # the finger rig's sections: another kind of file
        raise InputError(
            f"{path}: this is a finger-actuator scenario (it has pwm / identification sections), for "
            "python -m softarm_drake.sysid --generate and compare_controllers; the arm commands take an "
            "arm scenario (e.g. paper_control_test)"
        )
    base_name = raw.pop("base", None)
    raw, file_text = include_arm(path, raw, "scenario")
    if base_name is not None:
        from softarm_drake.io.yamlfile import dump_yaml
        from softarm_drake.resources import resolve

        if not isinstance(base_name, str) or not base_name:
            raise InputError(
                f"{path}: base must name a scenario (a built-in name or a file), got {base_name!r}"
            )
        base_path = resolve("scenario", base_name, relative_to=[path.parent]).resolve()
        if base_path in chain or base_path == path.resolve():
            raise InputError(f"{path}: base {base_name!r} layers the scenario over itself (a cycle)")
        base = _load(base_path, "", (*chain, path.resolve()))
        scenario = load_typed(
            path, Scenario, raw, moved=MOVED_KEYS, text=file_text or dump_yaml(raw), defaults=base
        )
    else:
        scenario = load_typed(path, Scenario, raw, moved=MOVED_KEYS, text=file_text)
    if text:
        scenario = _layer(scenario, text, "--scenario-text")
    try:
        validate_scenario(scenario)
    except ValueError as exc:
        raise InputError(f"{path}{' with --scenario-text' if text else ''}: {exc}") from exc
    camera = resolve_calibration_dir(scenario.camera, relative_to=[path.parent])
    return dc.replace(scenario, camera=camera)


def layer_scenario(base: Scenario, text: str, origin: str = "--scenario-text") -> Scenario:
    """``text`` (YAML) layered over a loaded scenario and validated (e.g.
    over the scenario a run log recorded); raises :class:`InputError`."""
    scenario = _layer(base, text, origin)
    try:
        validate_scenario(scenario)
    except ValueError as exc:
        raise InputError(f"{origin}: {exc}") from exc
    return scenario


def _layer(base: Scenario, text: str, origin: str) -> Scenario:
    """``text`` (YAML) layered over ``base``, keys checked."""
    raw = override_mapping(text, origin)
    if raw is None:
        return base
    raw, arm_text = include_arm(Path.cwd() / "scenario-text.yaml", raw, "scenario")
    return load_typed(Path(origin), Scenario, raw, moved=MOVED_KEYS, text=arm_text or text, defaults=base)


def scenario_from_text(text: str, origin: str) -> Scenario:
    """A scenario from YAML text (e.g. the one a run log records), checked
    as a file is; ``origin`` names it in errors."""
    import yaml

    try:
        raw = load_yaml_text(text)  # typed variants (e.g. control_law: !Mpc) keep their tags
    except yaml.YAMLError as exc:
        raise InputError(f"{origin}: not valid YAML: {exc}") from exc
    if not isinstance(raw, dict):
        raise InputError(f"{origin}: the scenario must be a mapping")
    scenario = load_typed(Path(origin), Scenario, raw, moved=MOVED_KEYS, text=text)
    try:
        validate_scenario(scenario)
    except ValueError as exc:
        raise InputError(f"{origin}: {exc}") from exc
    return dc.replace(scenario, camera=resolve_calibration_dir(scenario.camera))


def _finite_vector(value, n: int, name: str) -> None:
    if len(value) != n or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value):
        raise ValueError(f"{name} must be {n} finite numbers, got {value!r}")


def validate_scenario(s: Scenario) -> None:
    """Range-check every section; raises ``ValueError`` naming the field."""
    validate_arm_params(s.arm)
    validate_valve_params(s.valves)
    validate_camera_params(s.camera)
    validate_pid_ilc_params(s.controller)
    validate_control_law(s.control_law)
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
    sc = s.simulator_config
    if not (math.isfinite(sc.target_realtime_rate) and sc.target_realtime_rate >= 0):
        raise ValueError("simulator_config.target_realtime_rate must be >= 0")
    if not (math.isfinite(sc.accuracy) and sc.accuracy > 0):
        raise ValueError("simulator_config.accuracy must be > 0")
    if not (math.isfinite(sc.max_step_size) and sc.max_step_size > 0):
        raise ValueError("simulator_config.max_step_size must be > 0")
    if sc.integration_scheme not in GetIntegrationSchemes():
        raise ValueError(
            f"simulator_config.integration_scheme {sc.integration_scheme!r} is not one of Drake's: "
            + ", ".join(GetIntegrationSchemes())
        )
    if not (math.isfinite(s.meshcat.publish_period_s) and s.meshcat.publish_period_s > 0):
        raise ValueError("meshcat.publish_period_s must be > 0")
    if s.tracking is not None:
        tr = s.tracking
        positive = (
            "spacing_m",
            "planner_time_limit_s",
            "waypoint_spacing_m",
            "reach_tolerance_m",
            "goal_tolerance_m",
            "max_duration_s",
            "goal_trim_limit_m",
        )
        if not tr.scene:
            raise ValueError(
                "tracking.scene is empty: a tracking run plans on a scene (a file or a built-in name)"
            )
        require_positive(tr, positive, "tracking")
        if isinstance(tr.timing, Timed):
            require_positive(tr.timing, ("speed_m_s", "accel_m_s2", "corner_speed_m_s"), "tracking.timing")
            require_positive(tr.timing, ("lead_s",), "tracking.timing", allow_zero=True)
        non_negative = ("hold_time_s", "repulsion_gain", "repulsion_band_m", "goal_trim_gain_per_s")
        require_positive(tr, non_negative, "tracking", allow_zero=True)
        if tr.connectivity not in (6, 18, 26):
            raise ValueError("tracking.connectivity must be 6, 18 or 26")
        require_positive(
            tr.geofence, ("body_margin_m", "declared_margin_m", "max_deviation_m"), "tracking.geofence"
        )
        require_positive(
            tr.geofence, ("lookahead_s", "hold_after_trip_s"), "tracking.geofence", allow_zero=True
        )
    if s.station not in STATIONS:
        raise ValueError(f"station must be one of {STATIONS}, got {s.station!r}")
    validate_rig(s.rig)
    if s.station == "rig":
        validate_rig_timing(s)
        if s.simulation.time_step_s == 0:
            raise ValueError("station 'rig' needs the discrete plant timeline (simulation.time_step_s > 0)")
    if s.plant is not None:
        if isinstance(s.plant, ModelPlant) and s.plant.arm is not None:
            validate_arm_params(s.plant.arm)
        if s.plant.valves is not None:
            validate_valve_params(s.plant.valves)
        if isinstance(s.plant, CosseratPlant):
            validate_cosserat(s.plant.rod)
            if s.simulation.time_step_s <= 0:
                raise ValueError("plant !CosseratPlant needs a discrete station (simulation.time_step_s > 0)")
    if s.controller.measurement_timeout_s < s.camera.period_s:
        raise ValueError(
            f"controller.measurement_timeout_s must be at least one camera period ({s.camera.period_s} s)"
        )
