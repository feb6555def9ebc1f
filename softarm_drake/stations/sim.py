"""The simulated station: valves, the reduced arm plant and the camera in
one Diagram with the ports of :mod:`.interface` (``docs/model.md``).

Inside::

    valves        ProportionalValveBank   pressure_command -> pressure, voltage
    arm           PneumaticArmPlant       valve_pressure -> tip_position, configuration,
                                                            chamber_pressure, state
    camera        KinematicCamera         tip_position -> position, valid, timestamp
                  or TipTracker           color_image_<name> -> position, valid, timestamp
    camera_<name> RgbdSensor              (camera: !Rendered)     SceneGraph -> color_image
    arm_geometry  ArmGeometry             configuration -> SceneGraph poses
    scene_graph   SceneGraph
    <signal>_log  VectorLogSink           ground truth (GROUND_TRUTH), not ports
    body_monitor  BodyClearanceMonitor    (with a scene) SceneGraph -> body_clearance,
                                          logged as ground truth (SCENE_TRUTH)
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role, SceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from softarm_drake.arm.geometry import add_arm_geometry
from softarm_drake.arm.params import derive_model
from softarm_drake.arm.plant import PneumaticArmPlant
from softarm_drake.config.scenario import CosseratPlant, Scenario, plant_arm, plant_valves
from softarm_drake.controllers import quadrant
from softarm_drake.sensors.camera import KinematicCamera
from softarm_drake.sensors.tip_tracker import TipTracker
from softarm_drake.signals import GROUND_TRUTH, SCENE_TRUTH
from softarm_drake.stations.interface import GroundTruth, Station
from softarm_drake.valves.systems import ProportionalValveBank


def truth_logger_name(signal_name: str) -> str:
    return f"{signal_name}_log"


class SimStation(Station):
    """The simulated station (built by :func:`MakeSimStation`).

    Attributes beyond :class:`~.interface.Station`: ``arm``, ``valves``,
    ``camera``, ``scene_graph``, ``geometry`` (the systems inside) and
    ``plant_model``: the reduced model the station simulates, which is the
    controller's ``model`` unless the scenario's ``plant`` section says
    otherwise (a plant variant; the Cosserat rod has its own physics)."""

    kind = "sim"

    def __init__(self, diagram, model, *, systems: dict, bias_pa: float, plant_model=None):
        super().__init__(diagram, model)
        self.plant_model = model if plant_model is None else plant_model
        self.arm = systems["arm"]
        self.valves = systems["valves"]
        self.camera = systems["camera"]
        self.scene_graph = systems["scene_graph"]
        self.geometry = systems["arm_geometry"]
        self._bias = float(bias_pa)
        self._kept: dict[int, list] = {}  # trial -> kept frame sets (the first and the latest trial)

    def home_pressures(self, start_m) -> np.ndarray:
        """The pressures (5, Pa) that hold the station's arm at rest at
        ``start_m``, in the controller's actuation mode (the antagonistic
        bias on both bellows, if any): from the plant's own model, or for an
        arm of other physics (the Cosserat rod) found on the arm itself."""
        start = np.asarray(start_m, dtype=float)
        if isinstance(self.arm, PneumaticArmPlant):
            return quadrant.holding_pressures(self.plant_model, start, self._bias)[0]
        return self.arm.holding_pressures(start, quadrant.holding_pressures(self.model, start, self._bias)[0])

    def set_home(self, root_context, start_m) -> None:
        """Home the arm at ``start_m`` from the next ``Initialize`` on, in
        ``root_context`` only: the plant's and the valves' home parameters
        (:class:`~softarm_drake.arm.plant.Homing`). The station is built
        homed at the task's start; every initialization re-homes, as if an
        operator had homed the arm and let it settle."""
        p = self.home_pressures(start_m)
        self.arm.homing.set(self.arm.GetMyMutableContextFromRoot(root_context), p)
        self.valves.homing.set(self.valves.GetMyMutableContextFromRoot(root_context), p)

    def ground_truth(self, root_context) -> GroundTruth:
        """What the truth loggers hold now."""
        signals, t = {}, np.zeros(0)
        for s in GROUND_TRUTH:
            log = self.diagram.GetSubsystemByName(truth_logger_name(s.name)).FindLog(root_context)
            t = log.sample_times().copy()
            signals[s.name] = log.data().T.copy()
        for s in SCENE_TRUTH:  # NaN where the station holds no scene
            name = truth_logger_name(s.name)
            if self.diagram.HasSubsystemNamed(name):
                values = self.diagram.GetSubsystemByName(name).FindLog(root_context).data().T.copy()
            else:
                values = np.full((len(t), s.size), np.nan)
            signals[s.name] = values
        return GroundTruth(t, signals, "simulation")

    def end_trial(self, root_context, trial: int, t_end: float, log_times) -> GroundTruth:
        return self.ground_truth(root_context)

    def truth_so_far(self, root_context, trial: int, t_now: float, log_times):
        truth = self.ground_truth(root_context)  # copies of the loggers' data
        return lambda: truth

    def camera_diagnostics(self, root_context, trial: int) -> dict | None:
        """The tracker's outcome counts and records of the trial (rendered
        camera), read from ``root_context``, and its kept frame sets for the
        first and the latest trial (:attr:`kept_frames`); None for the
        kinematic camera."""
        if not isinstance(self.camera, TipTracker):
            return None
        log = self.camera.tracker_log(self.camera.GetMyContextFromRoot(root_context))
        self._kept = {k: v for k, v in self._kept.items() if k == 1}
        self._kept[trial] = list(log.kept)
        return {"counts": log.counts(), "records": list(log.records)}

    @property
    def cameras(self) -> list | None:
        return self.camera.cameras if isinstance(self.camera, TipTracker) else None

    @property
    def kept_frames(self) -> dict[int, list]:
        """trial -> the kept frame sets (:class:`~softarm_drake.sensors.tip_tracker.KeptFrame`)."""
        return self._kept


def add_camera(builder, scenario: Scenario, scene_graph, arm):
    """The station's camera, named ``camera``: kinematic (from the true
    tip) or rendered (``RgbdSensor``s on ``scene_graph`` and a
    ``TipTracker``; ``docs/camera.md``)."""
    params, seed = scenario.camera, scenario.simulation.seed
    if params.kind == "kinematic":
        camera = builder.AddNamedSystem("camera", KinematicCamera(params=params, seed=seed))
        builder.Connect(arm.GetOutputPort("tip_position"), camera.GetInputPort("tip_position"))
        return camera
    from softarm_drake.sensors.rendering import add_cameras
    from softarm_drake.vision.setup import scenario_cameras

    cals = scenario_cameras(params)
    sensors = add_cameras(builder, scene_graph, cals)
    tracker = TipTracker(params=params, cameras=cals, ball_radius_m=scenario.arm.tip_ball_radius_m, seed=seed)
    camera = builder.AddNamedSystem("camera", tracker)
    for cal, sensor in zip(cals, sensors, strict=True):
        builder.Connect(sensor.color_image_output_port(), camera.image_input_port(cal.name))
    return camera


def MakeSimStation(
    scenario: Scenario, *, meshcat=None, scene_setup=None, export_truth: bool = False
) -> SimStation:
    """Build the simulated station.

    Args:
        scenario: the loaded scenario.
        meshcat: optional ``pydrake.geometry.Meshcat``; adds a
            MeshcatVisualizer (illustration role) on the station's SceneGraph.
        scene_setup: optional ``f(builder, scene_graph, arm_geometry)``
            registering more geometry (e.g. obstacles) and systems that use
            it before the Diagram is built; it may return a system with a
            ``body_clearance`` output (the body monitor of a scene), which
            the station logs as ground truth
            (:data:`~softarm_drake.signals.SCENE_TRUTH`).
        export_truth: also export the ground truth as ports named after
            :data:`~softarm_drake.signals.GROUND_TRUTH` (the rig emulator
            publishes them), and ``body_clearance`` when a scene is held;
            a controller's station never does, the rig has no such ports.
    """
    model = derive_model(scenario.arm)
    plant_model = derive_model(plant_arm(scenario))
    h = scenario.simulation.time_step_s
    builder = DiagramBuilder()
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    # homed at the task's start (SimStation.home_pressures says how)
    start, bias = np.asarray(scenario.task.start_m, dtype=float), scenario.controller.antagonistic_bias_pa
    if isinstance(scenario.plant, CosseratPlant):
        from softarm_drake.arm.cosserat import CosseratArmPlant

        plant = CosseratArmPlant(
            params=scenario.plant.rod,
            time_step=h,
            gravity_m_s2=scenario.arm.gravity_m_s2,
            home=(start, quadrant.holding_pressures(model, start, bias)[0]),
        )
    else:
        home = quadrant.holding_pressures(plant_model, start, bias)[0]
        plant = PneumaticArmPlant(model=plant_model, time_step=h, home_pressure=home)
    arm = builder.AddNamedSystem("arm", plant)
    valves = builder.AddNamedSystem(
        "valves",
        ProportionalValveBank(params=plant_valves(scenario), time_step=h, home_pressure=plant.homing.default),
    )
    geometry = add_arm_geometry(builder, params=scenario.arm, scene_graph=scene_graph)
    builder.Connect(valves.GetOutputPort("pressure"), arm.GetInputPort("valve_pressure"))
    builder.Connect(arm.GetOutputPort("configuration"), geometry.GetInputPort("configuration"))
    camera = add_camera(builder, scenario, scene_graph, arm)
    monitor = scene_setup(builder, scene_graph, geometry) if scene_setup is not None else None

    builder.ExportInput(valves.GetInputPort("pressure_command"), "pressure_command")
    builder.ExportOutput(camera.GetOutputPort("position"), "tip_measurement")
    builder.ExportOutput(camera.GetOutputPort("valid"), "tip_valid")
    builder.ExportOutput(camera.GetOutputPort("timestamp"), "tip_timestamp")
    builder.ExportOutput(arm.GetOutputPort("chamber_pressure"), "chamber_pressure")

    systems = {"arm": arm, "valves": valves, "camera": camera, "scene_graph": scene_graph}
    for s in GROUND_TRUTH:
        port = systems[s.system].GetOutputPort(s.port)
        if export_truth and s.name != "chamber_pressure":  # already a station output
            builder.ExportOutput(port, s.name)
        LogVectorOutput(port, builder, scenario.simulation.log_period_s).set_name(truth_logger_name(s.name))
    if monitor is not None and all(monitor.HasOutputPort(s.port) for s in SCENE_TRUTH):
        for s in SCENE_TRUTH:
            port = monitor.GetOutputPort(s.port)
            if export_truth:
                builder.ExportOutput(port, s.name)
            logger = LogVectorOutput(port, builder, scenario.simulation.log_period_s)
            logger.set_name(truth_logger_name(s.name))

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kIllustration,
                publish_period=scenario.meshcat.publish_period_s,
                prefix="station",
            ),
        )
    diagram = builder.Build()
    diagram.set_name("station")
    return SimStation(
        diagram,
        model,
        systems={**systems, "arm_geometry": geometry},
        bias_pa=scenario.controller.antagonistic_bias_pa,
        plant_model=plant_model,
    )
