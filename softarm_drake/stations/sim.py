"""The simulated station: valves, the reduced arm plant and the camera in
one Diagram with the ports of :mod:`.interface` (``docs/model.md``).

Inside::

    valves        ProportionalValveBank   pressure_command -> pressure, voltage
    arm           PneumaticArmPlant       valve_pressure -> tip_position, configuration,
                                                            chamber_pressure, state
    camera        KinematicCamera         tip_position -> position, valid, timestamp
                  or TipTracker           color_image_<name> -> position, valid, timestamp
    camera_<name> RgbdSensor              (camera.kind: rendered) SceneGraph -> color_image
    arm_geometry  ArmGeometry             configuration -> SceneGraph poses
    scene_graph   SceneGraph
    <signal>_log  VectorLogSink           ground truth (GROUND_TRUTH), not ports
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role, SceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from softarm_drake.arm import dynamics
from softarm_drake.arm.geometry import add_arm_geometry
from softarm_drake.arm.params import derive_model
from softarm_drake.arm.plant import PneumaticArmPlant
from softarm_drake.config.scenario import Scenario, plant_arm, plant_valves
from softarm_drake.controllers import quadrant
from softarm_drake.sensors.camera import KinematicCamera
from softarm_drake.sensors.tip_tracker import TipTracker
from softarm_drake.signals import GROUND_TRUTH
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

    def __init__(self, diagram, model, *, systems: dict, start_m, bias_pa: float, plant_model=None):
        super().__init__(diagram, model)
        self.plant_model = model if plant_model is None else plant_model
        self.arm = systems["arm"]
        self.valves = systems["valves"]
        self.camera = systems["camera"]
        self.scene_graph = systems["scene_graph"]
        self.geometry = systems["arm_geometry"]
        self._start = np.asarray(start_m, dtype=float)
        self._bias = float(bias_pa)
        self._kept: dict[int, list] = {}  # trial -> kept frame sets (the first and the latest trial)

    def rehome(self, root_context, start_m=None) -> None:
        """The arm at rest at ``start_m`` (default: the task's start), the
        valves delivering the pressures that hold it in the controller's
        actuation mode (the antagonistic bias on both bellows, if any), as if
        an operator had homed the arm and let it settle."""
        start = self._start if start_m is None else np.asarray(start_m, dtype=float)
        arm_ctx = self.arm.GetMyMutableContextFromRoot(root_context)
        if isinstance(self.arm, PneumaticArmPlant):
            pressures = quadrant.holding_pressures(self.plant_model, start, self._bias)[0]
            self.arm.set_state(arm_ctx, dynamics.equilibrium_state(self.plant_model, pressures))
        else:  # an arm of other physics homes itself (e.g. the Cosserat rod)
            pressures = self.arm.holding_pressures(
                start, quadrant.holding_pressures(self.model, start, self._bias)[0]
            )
            self.arm.set_rest(arm_ctx, pressures)
        self.valves.set_pressure(self.valves.GetMyMutableContextFromRoot(root_context), pressures)

    def start_trial(self, root_context, trial: int) -> None:
        self.rehome(root_context)
        for s in GROUND_TRUTH:
            self.diagram.GetSubsystemByName(truth_logger_name(s.name)).FindMutableLog(root_context).Clear()

    def ground_truth(self, root_context) -> GroundTruth:
        """What the truth loggers hold now."""
        signals, t = {}, np.zeros(0)
        for s in GROUND_TRUTH:
            log = self.diagram.GetSubsystemByName(truth_logger_name(s.name)).FindLog(root_context)
            t = log.sample_times().copy()
            signals[s.name] = log.data().T.copy()
        return GroundTruth(t, signals, "simulation")

    def end_trial(self, root_context, trial: int, t_end: float, log_times) -> GroundTruth:
        return self.ground_truth(root_context)

    def camera_diagnostics(self, trial: int) -> dict | None:
        """The tracker's outcome counts and records of the trial (rendered
        camera), and its kept frame sets for the first and the latest trial
        (:attr:`kept_frames`); None for the kinematic camera."""
        if not isinstance(self.camera, TipTracker):
            return None
        self._kept = {k: v for k, v in self._kept.items() if k == 1}
        self._kept[trial] = list(self.camera.kept)
        return {"counts": self.camera.cause_counts(), "records": list(self.camera.records)}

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
            it before the Diagram is built.
        export_truth: also export the ground truth as ports named after
            :data:`~.interface.GROUND_TRUTH` (the rig emulator publishes them);
            a controller's station never does, the rig has no such ports.
    """
    model = derive_model(scenario.arm)
    plant_model = derive_model(plant_arm(scenario))
    h = scenario.simulation.time_step_s
    builder = DiagramBuilder()
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    valves = builder.AddNamedSystem(
        "valves", ProportionalValveBank(params=plant_valves(scenario), time_step=h)
    )
    if scenario.plant is not None and scenario.plant.kind == "cosserat":
        from softarm_drake.arm.cosserat import CosseratArmPlant

        plant = CosseratArmPlant(
            params=scenario.plant.cosserat, time_step=h, gravity_m_s2=scenario.arm.gravity_m_s2
        )
    else:
        plant = PneumaticArmPlant(model=plant_model, time_step=h)
    arm = builder.AddNamedSystem("arm", plant)
    geometry = add_arm_geometry(builder, params=scenario.arm, scene_graph=scene_graph)
    builder.Connect(valves.GetOutputPort("pressure"), arm.GetInputPort("valve_pressure"))
    builder.Connect(arm.GetOutputPort("configuration"), geometry.GetInputPort("configuration"))
    camera = add_camera(builder, scenario, scene_graph, arm)
    if scene_setup is not None:
        scene_setup(builder, scene_graph, geometry)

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

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kIllustration,
                publish_period=scenario.visualization.publish_period_s,
                prefix="station",
            ),
        )
    diagram = builder.Build()
    diagram.set_name("station")
    return SimStation(
        diagram,
        model,
        systems={**systems, "arm_geometry": geometry},
        start_m=scenario.task.start_m,
        bias_pa=scenario.controller.antagonistic_bias_pa,
        plant_model=plant_model,
    )
