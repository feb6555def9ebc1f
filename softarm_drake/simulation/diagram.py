"""The top-level arm Diagram: station + controller + target + loggers.

The controller connects to the station *by port name*
(:func:`connect_controller`), so the same wiring serves the simulated
station and the rig.
"""

from __future__ import annotations

import dataclasses as dc

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from softarm_drake.config.scenario import Scenario
from softarm_drake.controllers.pid_ilc import PidIlcController
from softarm_drake.controllers.target import TargetSource
from softarm_drake.stations.station import MakeSimStation, StationParts
from softarm_drake.valves.proportional import pressure_resolution

#: controller input <- station output
MEASUREMENT_PORTS = ("tip_measurement", "tip_valid", "tip_timestamp")


@dc.dataclass
class ArmDiagram:
    """Handles into the built Diagram."""

    diagram: object
    station: object
    parts: StationParts
    controller: PidIlcController
    target: object
    loggers: dict


def make_controller(scenario: Scenario, parts: StationParts):
    """The controller ``scenario.controller_kind`` names (PID + ILC by
    default), output resolution from the valves. Every kind has the same
    ports."""
    params = scenario.controller
    if params.output_resolution_pa < 0:
        params = dc.replace(params, output_resolution_pa=pressure_resolution(scenario.valves))
    if scenario.controller_kind != "pid_ilc":
        from softarm_drake.controllers.axis_controllers import ArmAxisController

        return ArmAxisController(
            kind=scenario.controller_kind,
            params=params,
            config=scenario.axis_controllers,
            trial_duration_s=scenario.task.trial_duration_s,
            arm_model=parts.model,
            valve_params=scenario.valves,
            time_step=scenario.simulation.time_step_s,
            start_m=scenario.task.start_m,
        )
    return PidIlcController(
        params=params,
        trial_duration_s=scenario.task.trial_duration_s,
        arm_model=parts.model,
        valve_params=scenario.valves,
        time_step=scenario.simulation.time_step_s,
        start_m=scenario.task.start_m,
    )


def connect_controller(builder, station, controller) -> None:
    """Wire a controller to a station through their named ports."""
    for name in MEASUREMENT_PORTS:
        builder.Connect(station.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(controller.GetOutputPort("pressure_command"), station.GetInputPort("pressure_command"))


def make_station(scenario: Scenario, *, meshcat=None, scene_setup=None, lcm=None):
    """``scenario.station``: the simulated station or the hardware interface
    (same ports, :mod:`softarm_drake.stations.hardware`)."""
    if scenario.station == "rig":
        from softarm_drake.stations.hardware import MakeHardwareStation

        if meshcat is not None or scene_setup is not None:
            raise ValueError("Meshcat and scene geometry need the simulated station (station: sim)")
        return MakeHardwareStation(scenario, lcm=lcm)
    return MakeSimStation(scenario, meshcat=meshcat, scene_setup=scene_setup)


def build_diagram(
    scenario: Scenario, *, meshcat=None, scene_setup=None, target_source=None, lcm=None
) -> ArmDiagram:
    """Build the Diagram for ``scenario``.

    ``target_source`` (default: a fixed :class:`TargetSource` at the task's
    target) is any system with a ``target`` output; if it has
    ``tip_measurement`` / ``tip_valid`` inputs (e.g. the tracking
    :class:`~softarm_drake.tracking.waypoints.WaypointSource`) they are fed
    from the station by name. ``scene_setup`` is passed to the station;
    ``lcm`` (a ``DrakeLcm``) to the hardware station."""
    builder = DiagramBuilder()
    station_diagram, parts = make_station(scenario, meshcat=meshcat, scene_setup=scene_setup, lcm=lcm)
    station = builder.AddNamedSystem("station", station_diagram)
    controller = builder.AddNamedSystem("controller", make_controller(scenario, parts))
    target = builder.AddNamedSystem("target", target_source or TargetSource(target_m=scenario.task.target_m))
    connect_controller(builder, station, controller)
    builder.Connect(target.GetOutputPort("target"), controller.GetInputPort("target"))
    for name in ("tip_measurement", "tip_valid"):
        if target.HasInputPort(name):
            builder.Connect(station.GetOutputPort(name), target.GetInputPort(name))
    period = scenario.simulation.log_period_s
    loggers = {}
    for name, port in (
        ("measured_tip_log", station.GetOutputPort("tip_measurement")),
        ("command_log", controller.GetOutputPort("pressure_command")),
        ("status_log", controller.GetOutputPort("status")),
        ("target_log", target.GetOutputPort("target")),
    ):
        logger = LogVectorOutput(port, builder, period)
        logger.set_name(name)
        loggers[name] = logger
    diagram = builder.Build()
    diagram.set_name("softarm")
    return ArmDiagram(diagram, station, parts, controller, target, loggers)
