"""The controller side's geofence for tracking (``docs/tracking.md``,
*Geofence*): without ground truth, the controller still knows the measured
tip and its model of the arm, and that is enough to stop before a collision.

The arm's body is fixed by its tip (the kinematics, ``docs/model.md``), so
from each fresh valid frame the geofence poses the controller's model of the
body in its own SceneGraph, against the obstacles it guards (the planned
ones, and those the bench declares where they differ), and asks Drake for
the least signed distance. It vents, for the rest of the trial, when

- the predicted body is closer than ``body_margin_m`` to an obstacle, or
  would be within ``lookahead_s`` at the speed it closed in over the last
  frame;
- the measured tip is farther than ``max_deviation_m`` from the planned
  path (the corridor).

It sits between the controller and the station, so it works the same on
every station (the simulation, the rig over LCM, a replayed log) and the
controller Diagram is unchanged. Inside (a Diagram named ``geofence``)::

    predicted_arm  PredictedConfiguration  tip_measurement, tip_valid -> configuration
    arm_geometry   ArmGeometry             configuration -> SceneGraph poses (the model's body)
    scene_graph    SceneGraph              the guarded obstacles
    guard          GeofenceGuard           pressure_command, tip_*, query -> pressure_command, geofence
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    CollisionFilterDeclaration,
    GeometryInstance,
    GeometrySet,
    ProximityProperties,
    QueryObject,
    SceneGraph,
)
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from softarm_drake.arm import kinematics
from softarm_drake.arm.geometry import add_arm_geometry
from softarm_drake.tracking.distances import polyline_distance, resample

#: trip codes (the ``geofence`` output and the summary)
CLEAR, BODY_NEAR, BODY_CLOSING, OFF_CORRIDOR = 0, 1, 2, 3

#: the ``geofence`` output: [tripped, trip time, code, predicted body clearance,
#: measured deviation from the path, index of the nearest obstacle]
GEOFENCE_SIZE = 6

# discrete state layout: these, then each guarded obstacle's clearance at the last checked frame
_TRIPPED, _TRIP_T, _CODE, _CLEAR, _DEV, _NEAREST, _STAMP, _VALUE, _MARGIN = range(9)
_FIXED = 9

#: a declared obstacle gets the larger margin this far (along the path) before the plan's
#: body stops keeping its usual clearance from it: the arm is warned while it approaches
BLOCKED_AHEAD_M = 0.02


class PredictedConfiguration(LeafSystem):
    """The configuration the arm model gives the measured tip.

    .. pydrake_system::

        name: PredictedConfiguration
        input_ports:
        - tip_measurement
        - tip_valid
        output_ports:
        - configuration

    - ``configuration`` (3): (l, beta_x, beta_y) of the measured tip
      (inverse kinematics); the straight arm at rest length when the frame
      is invalid or has no solution (the guard ignores such frames; the
      pose only has to be finite).
    """

    def __init__(self, *, rest_length_m: float):
        super().__init__()
        self._rest = float(rest_length_m)
        self._tip = self.DeclareVectorInputPort("tip_measurement", 3)
        self._valid = self.DeclareVectorInputPort("tip_valid", 1)
        self.DeclareVectorOutputPort("configuration", 3, self._calc)

    def _calc(self, context, output):
        tip = np.asarray(self._tip.Eval(context), dtype=float)
        valid = self._valid.Eval(context)[0] > 0.5
        config = np.array([self._rest, 0.0, 0.0])
        if valid and np.all(np.isfinite(tip)) and tip[2] > 0:
            l, beta = kinematics.config_from_tip(tip)
            if math.isfinite(float(l)) and np.all(np.isfinite(beta)) and l < 10 * self._rest:
                config = np.array([float(l), *np.asarray(beta, dtype=float)])
        output.SetFromVector(config)


class GeofenceGuard(LeafSystem):
    """Passes the controller's command through until the geofence trips,
    then 0 Pa on every channel for the rest of the trial.

    .. pydrake_system::

        name: GeofenceGuard
        input_ports:
        - pressure_command
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - query
        output_ports:
        - pressure_command
        - geofence

    - ``pressure_command`` (5, Pa) in: the controller's; out: the same, or
      0 Pa once tripped (direct feedthrough, like a relay in the valve
      supply; the stations have none, so no loop forms).
    - ``query``: the geofence SceneGraph's QueryObject (the model's body
      posed at the measured tip, the guarded obstacles).
    - ``geofence`` (6): [tripped, trip time (s, NaN), code, predicted body
      clearance (m, at the last fresh frame), measured deviation from the
      path (m), nearest obstacle index (-1: none)].

    The check runs at the controller's updates, on the frame the controller
    uses (a frame whose capture time is not newer than the last is not
    checked twice); all of it is discrete state, reset every trial.
    """

    def __init__(self, *, cfg, path, obstacle_names, margins, arm_ids, obstacle_ids, period_s, offset_s):
        super().__init__()
        self._cfg = cfg
        self._path = np.asarray(path, dtype=float)
        self.obstacle_names = list(obstacle_names)
        #: (samples, obstacles): each obstacle's margin by where along the path the tip is
        #: (the nearest of :attr:`samples`); set by :func:`MakeGeofence`
        self.samples = self._path.copy()
        self.margins = np.tile(np.asarray(margins, dtype=float), (len(self.samples), 1))
        self._arm = set(arm_ids)
        self._obstacle_index = {gid: i for i, gid in enumerate(obstacle_ids)}
        self._cmd = self.DeclareVectorInputPort("pressure_command", 5)
        self._tip = self.DeclareVectorInputPort("tip_measurement", 3)
        self._valid = self.DeclareVectorInputPort("tip_valid", 1)
        self._stamp = self.DeclareVectorInputPort("tip_timestamp", 1)
        self._query = self.DeclareAbstractInputPort("query", AbstractValue.Make(QueryObject()))
        self._state = self.DeclareDiscreteState(self._initial())
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._reset)
        self.DeclareVectorOutputPort("pressure_command", 5, self._calc_command)
        self.DeclareVectorOutputPort(
            "geofence", GEOFENCE_SIZE, self._calc_geofence, {self.discrete_state_ticket(self._state)}
        )

    def _initial(self) -> np.ndarray:
        x = np.full(_FIXED + self.margins.shape[1], np.nan)
        x[[_TRIPPED, _CODE]] = 0.0
        x[_STAMP] = -np.inf
        x[_NEAREST] = -1
        return x

    def _reset(self, context, state):
        state.get_mutable_vector(self._state).SetFromVector(self._initial())

    def clearances(self, context) -> np.ndarray:
        """The least signed distance of the model's body to each guarded
        obstacle (inf beyond 1 m)."""
        out = np.full(self.margins.shape[1], np.inf)
        for pair in self._query.Eval(context).ComputeSignedDistancePairwiseClosestPoints(max_distance=1.0):
            a, b = pair.id_A, pair.id_B
            obstacle = b if a in self._arm else a if b in self._arm else None
            if obstacle in self._obstacle_index:
                i = self._obstacle_index[obstacle]
                out[i] = min(out[i], pair.distance)
        return out

    def _update(self, context, state):
        x = np.array(context.get_discrete_state(self._state).value())
        if x[_TRIPPED] > 0:
            return
        stamp = float(self._stamp.Eval(context)[0])
        tip = np.asarray(self._tip.Eval(context), dtype=float)
        if not (stamp > x[_STAMP] and self._valid.Eval(context)[0] > 0.5 and np.all(np.isfinite(tip))):
            return  # no fresh valid frame: nothing new to check (the controller's watchdog acts)
        cfg = self._cfg
        d = self.clearances(context)
        deviation = float(polyline_distance(tip[None], self._path)[0])
        prev = x[_FIXED:]
        dt = stamp - x[_STAMP]
        with np.errstate(invalid="ignore"):  # inf - inf: an obstacle beyond reach both times
            closing = np.where(np.isfinite(prev) & np.isfinite(d), np.maximum(0.0, (prev - d) / dt), 0.0)
        margins = self.margins[int(np.argmin(np.linalg.norm(self.samples - tip, axis=1)))]
        nearest = int(np.argmin(d - margins)) if len(d) else -1
        x[_FIXED:] = d
        x[_CLEAR] = float(d.min()) if len(d) else math.inf
        x[_DEV], x[_STAMP], x[_NEAREST] = deviation, stamp, nearest
        code, value = CLEAR, math.nan
        near = d < margins
        closing_in = d - closing * cfg.lookahead_s < margins
        if near.any():
            nearest = int(np.argmin(np.where(near, d - margins, np.inf)))
            code, value = BODY_NEAR, d[nearest]
        elif closing_in.any():
            nearest = int(np.argmin(np.where(closing_in, d - closing * cfg.lookahead_s - margins, np.inf)))
            code, value = BODY_CLOSING, closing[nearest]
        elif deviation > cfg.max_deviation_m:
            code, value = OFF_CORRIDOR, deviation
        if code in (BODY_NEAR, BODY_CLOSING):
            x[_NEAREST], x[_CLEAR], x[_MARGIN] = nearest, d[nearest], margins[nearest]
        if code != CLEAR:
            x[_TRIPPED], x[_TRIP_T], x[_CODE], x[_VALUE] = 1.0, context.get_time(), code, value
        state.get_mutable_vector(self._state).SetFromVector(x)

    def _calc_command(self, context, output):
        tripped = context.get_discrete_state(self._state).value()[_TRIPPED] > 0
        output.SetFromVector(np.zeros(5) if tripped else self._cmd.Eval(context))

    def _calc_geofence(self, context, output):
        x = context.get_discrete_state(self._state).value()
        output.SetFromVector([x[_TRIPPED], x[_TRIP_T], x[_CODE], x[_CLEAR], x[_DEV], x[_NEAREST]])

    # --- what the runner and the reports read --------------------------------------
    def tripped(self, context) -> bool:
        return context.get_discrete_state(self._state).value()[_TRIPPED] > 0

    def reason(self, context) -> str:
        """Why it tripped ('' = it did not), with the figures."""
        x = context.get_discrete_state(self._state).value()
        if x[_TRIPPED] <= 0:
            return ""
        cfg = self._cfg
        k = int(x[_NEAREST])
        name = self.obstacle_names[k] if k >= 0 else "?"
        margin = x[_MARGIN] * 1e3
        at = f"at t = {x[_TRIP_T]:.2f} s"
        if int(x[_CODE]) == BODY_NEAR:
            return (
                f"geofence: the body predicted from the measured tip is {x[_CLEAR] * 1e3:.1f} mm from "
                f"obstacle {name!r} (margin {margin:g} mm) {at}"
            )
        if int(x[_CODE]) == BODY_CLOSING:
            return (
                f"geofence: the body predicted from the measured tip closes in on obstacle {name!r} at "
                f"{x[_VALUE] * 1e3:.1f} mm/s, {x[_CLEAR] * 1e3:.1f} mm away (margin "
                f"{margin:g} mm within {cfg.lookahead_s:g} s) {at}"
            )
        return (
            f"geofence: the measured tip is {x[_DEV] * 1e3:.1f} mm from the planned path "
            f"(corridor {cfg.max_deviation_m * 1e3:g} mm) {at}"
        )

    def termination(self, context) -> str:
        """The trial ends ``hold_after_trip_s`` after a trip ('' = not yet)."""
        x = context.get_discrete_state(self._state).value()
        if x[_TRIPPED] > 0 and context.get_time() >= x[_TRIP_T] + self._cfg.hold_after_trip_s - 1e-9:
            return self.reason(context)
        return ""


class Geofence:
    """Handles into the geofence Diagram (built by :func:`MakeGeofence`):
    ``diagram`` (exported ports as :class:`GeofenceGuard`'s, the query
    internal) and ``guard``; ``obstacles`` names what it guards."""

    def __init__(self, diagram, guard, obstacles: list[str]):
        self.diagram = diagram
        self.guard = guard
        self.obstacles = obstacles

    def _ctx(self, root_context):
        return self.guard.GetMyContextFromRoot(root_context)

    def tripped(self, root_context) -> bool:
        return self.guard.tripped(self._ctx(root_context))

    def reason(self, root_context) -> str:
        return self.guard.reason(self._ctx(root_context))

    def termination(self, root_context) -> str:
        return self.guard.termination(self._ctx(root_context))


def MakeGeofence(*, cfg, scenes, path, arm_params, period_s: float, offset_s: float) -> Geofence:
    """The geofence Diagram for a tracking run.

    Args:
        cfg: the scenario's ``tracking.geofence``.
        scenes: (label, scene, declared) triples whose obstacles it guards:
            the planned scene (``declared`` False), and the bench's when it
            declares displaced obstacles (True). An obstacle of the same name
            and place is guarded once, as the first scene has it. With more
            than one scene, obstacles are named ``name (label)``.
        path: the planned path (the corridor's centre line), (N, 3) m.
        arm_params: the controller's arm model (the predicted body).
        period_s, offset_s: the controller's update timing.

    Margins: ``cfg.body_margin_m`` for a planned obstacle. A declared one
    gets it too where the planned path keeps the body its usual clearance
    from it (the scene's ``alert_margin`` less half the arm's width: there
    the bench's obstacle is no nearer than a planned one would be), and
    ``cfg.declared_margin_m`` where it does not, from
    :data:`BLOCKED_AHEAD_M` before: that part of the plan runs into it.
    """
    builder = DiagramBuilder()
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    geometry = add_arm_geometry(builder, params=arm_params, scene_graph=scene_graph)
    predicted = builder.AddNamedSystem(
        "predicted_arm", PredictedConfiguration(rest_length_m=arm_params.rest_length_m)
    )
    builder.Connect(predicted.GetOutputPort("configuration"), geometry.GetInputPort("configuration"))
    source = scene_graph.RegisterSource("guarded_obstacles")
    obstacle_ids, names, usual, seen = [], [], [], set()
    for which, scene, declared in scenes:
        for k, part in enumerate(scene.parts()):
            key = (part.obstacle, str(part.shape), str(part.X_AG.GetAsMatrix34().round(12).tolist()))
            if key in seen:
                continue
            seen.add(key)
            # the clearance the plan keeps from it if it does not block the path (None: planned)
            usual.append(scene.alert_margin - arm_params.outer_width_m / 2 if declared else None)
            label = f"{part.obstacle} ({which})" if len(scenes) > 1 else part.obstacle
            gid = scene_graph.RegisterAnchoredGeometry(
                source, GeometryInstance(part.X_AG, part.shape, f"guarded_{len(obstacle_ids)}_{k}")
            )
            scene_graph.AssignRole(source, gid, ProximityProperties())
            obstacle_ids.append(gid)
            names.append(label)
    arm_ids = list(geometry.geometry_ids.values())
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(GeometrySet(arm_ids))
    )
    guard = builder.AddNamedSystem(
        "guard",
        GeofenceGuard(
            cfg=cfg,
            path=path,
            obstacle_names=names,
            margins=[cfg.body_margin_m] * len(names),
            arm_ids=arm_ids,
            obstacle_ids=obstacle_ids,
            period_s=period_s,
            offset_s=offset_s,
        ),
    )
    builder.Connect(scene_graph.get_query_output_port(), guard.GetInputPort("query"))
    builder.ExportInput(guard.GetInputPort("pressure_command"), "pressure_command")
    builder.ExportInput(guard.GetInputPort("tip_timestamp"), "tip_timestamp")
    for name in ("tip_measurement", "tip_valid"):
        builder.ExportInput(guard.GetInputPort(name), name)
        builder.ConnectInput(name, predicted.GetInputPort(name))
    builder.ExportOutput(guard.GetOutputPort("pressure_command"), "pressure_command")
    builder.ExportOutput(guard.GetOutputPort("geofence"), "geofence")
    diagram = builder.Build()
    diagram.set_name("geofence")
    if any(u is not None for u in usual):
        _declared_margins(diagram, guard, cfg, path, usual)
    return Geofence(diagram, guard, sorted(set(names)))


def _declared_margins(diagram, guard, cfg, path, usual) -> None:
    """Set the guard's margins along the path (:func:`MakeGeofence`): the
    model's body posed at path samples 5 mm apart, against each declared
    obstacle, in a Context of its own."""
    samples = resample(np.asarray(path, dtype=float), 0.005)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(samples, axis=0), axis=1))])
    ctx = diagram.CreateDefaultContext()
    diagram.GetInputPort("tip_valid").FixValue(ctx, [1.0])
    tip = diagram.GetInputPort("tip_measurement")
    guard_ctx = guard.GetMyContextFromRoot(ctx)
    clear = []
    for p in samples:
        tip.FixValue(ctx, p)
        clear.append(guard.clearances(guard_ctx))
    clear = np.array(clear)
    margins = np.full(clear.shape, cfg.body_margin_m)
    for k, keep in enumerate(usual):
        if keep is None:
            continue
        blocked = clear[:, k] < keep - 5e-4
        for j in range(len(samples)):
            ahead = (arc >= arc[j] - 1e-9) & (arc <= arc[j] + BLOCKED_AHEAD_M)
            if np.any(blocked & ahead):
                margins[j, k] = cfg.declared_margin_m
    guard.samples, guard.margins = samples, margins
