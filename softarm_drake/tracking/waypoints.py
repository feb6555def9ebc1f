"""Feeds a planned path to the controller, one waypoint at a time (``docs/tracking.md``)."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.tracking.distances import box_signed_distance

# discrete state: index, hold time at the goal, target (3)
_SIZE = 5


class WaypointSource(LeafSystem):
    """The tracking supervisor: the controller's target is the current
    waypoint of the planned path; the next one is taken when the measured tip
    is within ``reach_tolerance_m`` of it. At the last waypoint (the goal) it
    counts how long the tip has stayed within ``goal_tolerance_m``.

    Repulsion (``repulsion_gain`` > 0): when the measured tip comes closer
    than ``repulsion_band_m`` to an alert region (or enters it), the target is
    pushed out along the region's outward normal by ``gain x (band - d)``
    (d: signed distance of the tip to the region): a potential-field
    repulsion that keeps the tip out of the alert region [XU22 §4.3.2]. With
    the default band of 0 it acts only once the tip has entered a region, so
    a path planned along the border is tracked unchanged.

    Runs at the controller's period and phase (the controller therefore sees
    a new target one period later).

    .. pydrake_system::

        name: WaypointSource
        input_ports:
        - tip_measurement
        - tip_valid
        output_ports:
        - target
        - waypoint_index
        - done

    - ``tip_measurement`` (3, m), ``tip_valid`` (1): the camera.
    - ``target`` (3, m): current waypoint plus the repulsion offset.
    - ``waypoint_index`` (1): index of the current waypoint.
    - ``done`` (1): 1 once the tip has held the goal for ``hold_time_s``.
    """

    def __init__(
        self,
        *,
        waypoints,
        period_s,
        offset_s,
        reach_tolerance_m=0.003,
        goal_tolerance_m=0.002,
        hold_time_s=2.0,
        alert_mins=None,
        alert_maxs=None,
        repulsion_gain=0.0,
        repulsion_band_m=0.0,
    ):
        super().__init__()
        self._w = np.asarray(waypoints, dtype=float)
        if self._w.ndim != 2 or self._w.shape[1] != 3 or len(self._w) == 0:
            raise ValueError("waypoints must be an (N, 3) array")
        self._reach = float(reach_tolerance_m)
        self._goal_tol = float(goal_tolerance_m)
        self._hold = float(hold_time_s)
        self._period = float(period_s)
        self._mins = np.zeros((0, 3)) if alert_mins is None else np.asarray(alert_mins, dtype=float)
        self._maxs = np.zeros((0, 3)) if alert_maxs is None else np.asarray(alert_maxs, dtype=float)
        self._gain = float(repulsion_gain)
        self._band = float(repulsion_band_m)
        self._meas = self.DeclareVectorInputPort("tip_measurement", 3)
        self._valid = self.DeclareVectorInputPort("tip_valid", 1)
        init = np.zeros(_SIZE)
        init[2:5] = self._w[0]
        self._xd = self.DeclareDiscreteState(init)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._reset)
        state = {self.xd_ticket()}
        self.DeclareVectorOutputPort("target", 3, lambda c, o: o.SetFromVector(self._x(c)[2:5]), state)
        self.DeclareVectorOutputPort("waypoint_index", 1, lambda c, o: o.SetAtIndex(0, self._x(c)[0]), state)
        self.DeclareVectorOutputPort("done", 1, lambda c, o: o.SetAtIndex(0, float(self.is_done(c))), state)

    def _x(self, context):
        return context.get_discrete_state(self._xd).get_value()

    def is_done(self, context) -> bool:
        return self._x(context)[1] >= self._hold - 1e-9

    def termination(self, context) -> str:
        """Why the run may end now ('' = not yet): the trial runner's monitor
        stops the simulation once the goal has been held."""
        return f"goal held for {self._hold:g} s" if self.is_done(context) else ""

    def repulsion(self, tip) -> np.ndarray:
        """Target offset (3,) for a measured tip (zero when off or far)."""
        if self._gain <= 0 or len(self._mins) == 0:
            return np.zeros(3)
        sd, normal = box_signed_distance(tip, self._mins, self._maxs)
        push = np.maximum(self._band - sd[0], 0.0)
        return self._gain * np.einsum("k,ki->i", push, normal[0])

    def _reset(self, context, discrete_state):
        x = np.zeros(_SIZE)
        x[2:5] = self._w[0]
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)

    def _update(self, context, discrete_state):
        x = np.array(self._x(context))
        meas = self._meas.Eval(context)
        index, held = int(x[0]), x[1]
        if self._valid.Eval(context)[0] > 0.5 and np.all(np.isfinite(meas)):
            last = len(self._w) - 1
            while index < last and np.linalg.norm(meas - self._w[index]) <= self._reach:
                index += 1
            at_goal = index == last and np.linalg.norm(meas - self._w[last]) <= self._goal_tol
            held = held + self._period if at_goal else 0.0
            offset = self.repulsion(meas)
        else:
            offset = x[2:5] - self._w[index]  # keep the last target
        x[0], x[1] = index, held
        x[2:5] = self._w[index] + offset
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)
