"""The top-level arm Diagram: station + controller + target + loggers.

::

    softarm (Diagram)
    ├── station     the simulated station or the rig (same exported ports)
    ├── controller  PidIlcController or ArmAxisController (same ports)
    ├── target      TargetSource, or any system with a ``target`` output
    ├── safety      (optional) between controller and station: the tracking geofence
    └── *_log       command, measured tip, status and target loggers

The controller connects to the station *by port name*
(:func:`connect_controller`), so the same wiring serves the simulated
station and the rig (``docs/architecture.md``).
"""

from __future__ import annotations

import dataclasses as dc

from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from softarm_drake.config.scenario import Scenario
from softarm_drake.controllers.protocol import Controller
from softarm_drake.controllers.settings import axis_config
from softarm_drake.controllers.target import TargetSource
from softarm_drake.signals import MEASUREMENT_PORTS
from softarm_drake.stations.interface import Station, subsystems, trial_indexed
from softarm_drake.valves.proportional import pressure_resolution

#: the top-level loggers: name -> (system, output port)
LOGGERS = {
    "measured_tip_log": ("station", "tip_measurement"),
    "tip_timestamp_log": ("station", "tip_timestamp"),
    "tip_valid_log": ("station", "tip_valid"),
    "command_log": ("controller", "pressure_command"),
    "status_log": ("controller", "status"),
    "target_log": ("target", "target"),
}


@dc.dataclass
class ArmDiagram:
    """Handles into the built Diagram.

    A trial is a Simulator run: ``Initialize(); AdvanceTo(T)`` on a new
    Context runs trial 1 (the arm homes in its initialization events, the
    controller clears its trial and keeps its learning memory, all in the
    Context). :meth:`set_trial` makes the next ``Initialize`` start another."""

    diagram: object
    station: Station
    controller: Controller
    target: object
    loggers: dict
    safety: object = None
    """The safety system between controller and station (None: none), e.g.
    the tracking :class:`~softarm_drake.tracking.geofence.Geofence`: it has
    ``diagram``, ``tripped(root)``, ``reason(root)`` and ``termination(root)``."""

    @property
    def station_system(self):
        """The station Diagram as a subsystem of :attr:`diagram`."""
        return self.station.diagram

    def set_trial(self, root_context, trial: int) -> None:
        """Before ``Initialize()``: trial ``trial`` (1, 2, ...) is next. The
        station checks that it can run (a rig with its link down and a log
        without that trial raise), every
        :class:`~softarm_drake.stations.interface.TrialIndex` in the Diagram
        is set to it (the rig link, a log's player and logged commands), and
        every ``VectorLogSink`` is cleared, all in ``root_context``."""
        self.station.set_trial(root_context, trial)
        for system in trial_indexed(self.diagram):
            system.trial_index.set(system.GetMyMutableContextFromRoot(root_context), trial)
        for logger in log_sinks(self.diagram):
            logger.FindMutableLog(root_context).Clear()


def log_sinks(system) -> list:
    """Every ``VectorLogSink`` inside ``system``."""
    return [s for s in subsystems(system) if isinstance(s, VectorLogSink)]


def make_controller(scenario: Scenario, station: Station):
    """The controller ``scenario.control_law`` names (PID + ILC by
    default), output resolution from the valves. Every kind has the same
    ports (``docs/control.md``)."""
    params = scenario.controller
    if params.output_resolution_pa < 0:
        params = dc.replace(params, output_resolution_pa=pressure_resolution(scenario.valves))
    common = dict(
        params=params,
        trial_duration_s=scenario.task.trial_duration_s,
        arm_model=station.model,
        valve_params=scenario.valves,
        time_step=scenario.simulation.time_step_s,
        start_m=scenario.task.start_m,
    )
    if scenario.controller_kind != "pid_ilc":
        from softarm_drake.controllers.axis_controllers import ArmAxisController

        return ArmAxisController(
            kind=scenario.controller_kind, config=axis_config(scenario.control_law), **common
        )
    from softarm_drake.controllers.pid_ilc import PidIlcController

    return PidIlcController(**common)


def connect_controller(builder, station, controller, safety=None):
    """Wire a controller to a station through their named ports, through
    ``safety`` (a system with ``pressure_command`` in and out and the
    measurement ports as inputs) when one is given; returns the command
    port that reaches the station."""
    for name in MEASUREMENT_PORTS:
        for system in (controller, safety) if safety is not None else (controller,):
            builder.Connect(station.GetOutputPort(name), system.GetInputPort(name))
    command = controller.GetOutputPort("pressure_command")
    if safety is not None:
        builder.Connect(command, safety.GetInputPort("pressure_command"))
        command = safety.GetOutputPort("pressure_command")
    builder.Connect(command, station.GetInputPort("pressure_command"))
    return command


def make_station(scenario: Scenario, *, meshcat=None, scene_setup=None, lcm=None) -> Station:
    """``scenario.station``: the simulated station or the hardware interface
    (same ports, :mod:`softarm_drake.stations`)."""
    if scenario.station == "rig":
        from softarm_drake.stations.rig import MakeRigStation

        if meshcat is not None or scene_setup is not None:
            raise ValueError("Meshcat and scene geometry need the simulated station (station: sim)")
        return MakeRigStation(scenario, lcm=lcm)
    from softarm_drake.stations.sim import MakeSimStation

    return MakeSimStation(scenario, meshcat=meshcat, scene_setup=scene_setup)


class PeriodicCallback(LeafSystem):
    """Calls ``callback()`` every ``period_s`` of simulated time, from a
    periodic publish event (no ports, no state): an observer of the whole
    Diagram, such as a live view reading its logs, at a fixed rate rather
    than on every step.

    .. pydrake_system::

        name: PeriodicCallback
    """

    def __init__(self, period_s: float, callback):
        super().__init__()
        self._callback = callback
        self.DeclarePeriodicPublishEvent(period_s, 0.0, self._publish)

    def _publish(self, context) -> None:
        self._callback()


def build_diagram(
    scenario: Scenario,
    *,
    meshcat=None,
    scene_setup=None,
    target_source=None,
    lcm=None,
    station: Station | None = None,
    controller=None,
    safety=None,
    observer=None,
) -> ArmDiagram:
    """Build the Diagram for ``scenario``.

    Args:
        scenario: the loaded scenario.
        meshcat: optional Meshcat for the simulated station's SceneGraph.
        scene_setup: passed to the simulated station (extra geometry).
        target_source: any system with a ``target`` output (default: a fixed
            :class:`TargetSource` at ``scenario.task.target_m``); if it has
            ``tip_measurement`` / ``tip_valid`` inputs (e.g. the tracking
            ``WaypointSource``) they are fed from the station by name.
        lcm: a ``DrakeLcm`` for the hardware station.
        station: a built station instead of the one ``scenario.station``
            names (e.g. a run log played back, :mod:`softarm_drake.replaying`).
        controller: a controller system instead of the one
            ``scenario.control_law`` names (it needs the same ports).
        safety: a system between the controller's ``pressure_command`` and
            the station's (its ``diagram`` has ``pressure_command`` in and
            out and the station's measurement ports as inputs), e.g. the
            tracking geofence. ``command_log`` logs what reaches the station.
        observer: ``(period_s, callback)``: ``callback()`` every ``period_s``
            of simulated time (a :class:`PeriodicCallback` named ``observer``),
            e.g. a live view.
    """
    builder = DiagramBuilder()
    if station is None:
        station = make_station(scenario, meshcat=meshcat, scene_setup=scene_setup, lcm=lcm)
    if controller is None:
        controller = make_controller(scenario, station)
    systems = {
        "station": builder.AddNamedSystem("station", station.diagram),
        "controller": builder.AddNamedSystem("controller", controller),
        "target": builder.AddNamedSystem(
            "target", target_source or TargetSource(target_m=scenario.task.target_m)
        ),
    }
    if safety is not None:
        systems["safety"] = builder.AddNamedSystem("safety", safety.diagram)
    command = connect_controller(builder, systems["station"], systems["controller"], systems.get("safety"))
    builder.Connect(systems["target"].GetOutputPort("target"), systems["controller"].GetInputPort("target"))
    for name in ("tip_measurement", "tip_valid"):
        if systems["target"].HasInputPort(name):
            builder.Connect(systems["station"].GetOutputPort(name), systems["target"].GetInputPort(name))
    loggers = {}
    for name, (system, port) in LOGGERS.items():
        source = command if name == "command_log" else systems[system].GetOutputPort(port)
        logger = LogVectorOutput(source, builder, scenario.simulation.log_period_s)
        logger.set_name(name)
        loggers[name] = logger
    if safety is not None:
        logger = LogVectorOutput(
            systems["safety"].GetOutputPort("geofence"), builder, scenario.simulation.log_period_s
        )
        logger.set_name("geofence_log")
        loggers["geofence_log"] = logger
    if observer is not None:
        builder.AddNamedSystem("observer", PeriodicCallback(*observer))
    diagram = builder.Build()
    diagram.set_name("softarm")
    return ArmDiagram(diagram, station, systems["controller"], systems["target"], loggers, safety)
