"""Station factories: the arm as the controller sees it (SPEC §10).

As in the ``manipulation`` repository's ``MakeHardwareStation``, a station is
a Diagram with a fixed set of exported ports. The controller diagram connects
to them by name, so it is the same whether the station is simulated (this
module) or the rig (:mod:`softarm_drake.stations.hardware`, issue 7).

Exported ports (:data:`STATION_INPUTS`, :data:`STATION_OUTPUTS`):

- input ``pressure_command`` (5, Pa): set-points for pea, b1, b2, b3, b4;
- output ``tip_measurement`` (3, m), ``tip_valid`` (1), ``tip_timestamp``
  (1, s): the camera;
- output ``chamber_pressure`` (5, Pa): pressure readings.

The simulated station also holds ground-truth loggers (true tip,
configuration, chamber and valve pressures) inside it, reachable with
:func:`station_logs`; they are not ports, so both stations keep the same
interface.
"""

from __future__ import annotations

import dataclasses as dc

from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role, SceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from softarm_drake.arm.geometry import add_arm_geometry
from softarm_drake.arm.params import ArmModel, derive_model
from softarm_drake.arm.plant import PneumaticArmPlant
from softarm_drake.config.scenario import Scenario
from softarm_drake.sensors.camera import KinematicCamera
from softarm_drake.valves.systems import ProportionalValveBank

STATION_INPUTS = {"pressure_command": 5}
STATION_OUTPUTS = {"tip_measurement": 3, "tip_valid": 1, "tip_timestamp": 1, "chamber_pressure": 5}

#: ground-truth loggers inside the simulated station: name -> (system, port)
_TRUTH = {
    "true_tip_log": ("arm", "tip_position"),
    "configuration_log": ("arm", "configuration"),
    "chamber_pressure_log": ("arm", "chamber_pressure"),
    "valve_pressure_log": ("valves", "pressure"),
}


@dc.dataclass
class StationParts:
    """Handles into a built simulated station."""

    model: ArmModel
    arm: PneumaticArmPlant
    valves: ProportionalValveBank
    camera: KinematicCamera
    scene_graph: SceneGraph


#: extra outputs of ``MakeSimStation(..., export_truth=True)`` (the rig
#: emulator publishes them as telemetry): name -> (system, port)
TRUTH_PORTS = {
    "true_tip": ("arm", "tip_position"),
    "configuration": ("arm", "configuration"),
    "valve_pressure": ("valves", "pressure"),
}


def MakeSimStation(scenario: Scenario, *, meshcat=None, scene_setup=None, export_truth: bool = False):
    """Build the simulated station Diagram (named ``station``).

    Args:
        scenario: the loaded scenario.
        meshcat: optional ``pydrake.geometry.Meshcat``; adds a
            MeshcatVisualizer (illustration role) on the station's SceneGraph.
        scene_setup: optional ``f(builder, scene_graph, arm_geometry)``
            registering more geometry (e.g. obstacles) and systems that use it
            before the diagram is built.
        export_truth: also export the ground truth (:data:`TRUTH_PORTS`);
            the controller's station never does (the rig has no such ports).

    Returns:
        (diagram, StationParts)
    """
    model = derive_model(scenario.arm)
    h = scenario.simulation.time_step_s
    builder = DiagramBuilder()
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    valves = builder.AddNamedSystem("valves", ProportionalValveBank(params=scenario.valves, time_step=h))
    arm = builder.AddNamedSystem("arm", PneumaticArmPlant(model=model, time_step=h))
    camera = builder.AddNamedSystem(
        "camera", KinematicCamera(params=scenario.camera, seed=scenario.simulation.seed)
    )
    geometry = add_arm_geometry(builder, params=scenario.arm, scene_graph=scene_graph)
    builder.Connect(valves.GetOutputPort("pressure"), arm.GetInputPort("valve_pressure"))
    builder.Connect(arm.GetOutputPort("configuration"), geometry.GetInputPort("configuration"))
    builder.Connect(arm.GetOutputPort("tip_position"), camera.GetInputPort("tip_position"))
    if scene_setup is not None:
        scene_setup(builder, scene_graph, geometry)

    builder.ExportInput(valves.GetInputPort("pressure_command"), "pressure_command")
    builder.ExportOutput(camera.GetOutputPort("position"), "tip_measurement")
    builder.ExportOutput(camera.GetOutputPort("valid"), "tip_valid")
    builder.ExportOutput(camera.GetOutputPort("timestamp"), "tip_timestamp")
    builder.ExportOutput(arm.GetOutputPort("chamber_pressure"), "chamber_pressure")

    systems = {"arm": arm, "valves": valves}
    if export_truth:
        for name, (sys_name, port) in TRUTH_PORTS.items():
            builder.ExportOutput(systems[sys_name].GetOutputPort(port), name)
    for name, (sys_name, port) in _TRUTH.items():
        logger = LogVectorOutput(
            systems[sys_name].GetOutputPort(port), builder, scenario.simulation.log_period_s
        )
        logger.set_name(name)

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
    return diagram, StationParts(model, arm, valves, camera, scene_graph)


def station_logs(station, root_context) -> dict:
    """The ground-truth logs of a simulated station: name -> (t, data (n, k))."""
    out = {}
    for name in _TRUTH:
        logger = station.GetSubsystemByName(name)
        log = logger.FindLog(root_context)
        out[name] = (log.sample_times().copy(), log.data().T.copy())
    return out


def clear_station_logs(station, root_context) -> None:
    """Empty the ground-truth logs (between trials)."""
    for name in _TRUTH:
        logger = station.GetSubsystemByName(name)
        logger.FindMutableLog(root_context).Clear()
