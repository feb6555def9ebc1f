"""Feeds a planned path to the controller, one waypoint at a time (``docs/tracking.md``)."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.tracking.distances import polyline_closest

# discrete state: index, hold time at the goal, target (3), goal trim (3)
_SIZE = 8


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

    ``alert_distance``: an :class:`~softarm_drake.planning.obstacle_distance.ObstacleDistance`
    of the scene (alert regions of any shape).

    Trim (``goal_trim_gain_per_s`` > 0): once the goal is the current
    target, the remaining error is integrated into the target (an outer
    integral loop, bounded by ``goal_trim_limit_m``; the timed source also
    integrates the cross-track error while it moves). Through the static-map
    feedforward it steps the valve commands across their DAC steps and the
    arm's hysteresis band within seconds, where the inner PID, tuned soft for
    a moving target, creeps for tens of seconds.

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
        alert_distance=None,
        repulsion_gain=0.0,
        repulsion_band_m=0.0,
        goal_trim_gain_per_s=0.0,
        goal_trim_limit_m=0.01,
    ):
        super().__init__()
        self._w = np.asarray(waypoints, dtype=float)
        if self._w.ndim != 2 or self._w.shape[1] != 3 or len(self._w) == 0:
            raise ValueError("waypoints must be an (N, 3) array")
        self._reach = float(reach_tolerance_m)
        self._goal_tol = float(goal_tolerance_m)
        self._hold = float(hold_time_s)
        self._period = float(period_s)
        self._alert = alert_distance  # planning.obstacle_distance.ObstacleDistance (or None)
        self._trim_gain = float(goal_trim_gain_per_s)
        self._trim_limit = float(goal_trim_limit_m)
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
        if self._gain <= 0 or self._alert is None or len(self._alert) == 0:
            return np.zeros(3)
        _, sd, normal = self._alert.distances(tip)
        push = np.maximum(self._band - sd[0], 0.0)
        return self._gain * np.einsum("k,ki->i", push, normal[0])

    def _reset(self, context, discrete_state):
        x = np.zeros(_SIZE)
        x[2:5] = self._w[0]
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)

    def _update(self, context, discrete_state):
        x = np.array(self._x(context))
        meas = self._meas.Eval(context)
        index = int(x[0])
        if self._measured(context, meas):
            last = len(self._w) - 1
            while index < last and np.linalg.norm(meas - self._w[index]) <= self._reach:
                index += 1
        self._step(context, x, index, self._w[index], meas)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)

    def _measured(self, context, meas) -> bool:
        return bool(self._valid.Eval(context)[0] > 0.5 and np.all(np.isfinite(meas)))

    def trim_error(self, context, meas, index) -> np.ndarray:
        """What the trim integrates: the error to the goal once it is the
        target (the waypoint source trims only there)."""
        last = len(self._w) - 1
        return self._w[last] - meas if index == last else np.zeros(3)

    def _step(self, context, x, index, point, meas) -> None:
        """The shared end of an update: goal hold, trim and repulsion on the
        new target ``point`` (waypoint ``index``), into ``x``."""
        held, trim = x[1], x[5:8]
        last = len(self._w) - 1
        if self._measured(context, meas):
            at_goal = index == last and np.linalg.norm(self._w[last] - meas) <= self._goal_tol
            held = held + self._period if at_goal else 0.0
            if self._trim_gain > 0:
                step = self._trim_gain * self._period * self.trim_error(context, meas, index)
                trim = np.clip(trim + step, -self._trim_limit, self._trim_limit)
            target = point + trim + self.repulsion(meas)
        else:
            target = x[2:5]  # keep the last target
        x[0], x[1], x[2:5], x[5:8] = index, held, target, trim


def speed_profile(length_m: float, speed_m_s: float, accel_m_s2: float, limits=()):
    """(s(t), duration) of the fastest speed profile over ``length_m`` that
    starts and ends at rest, never exceeds ``speed_m_s``, accelerates and
    brakes at ``accel_m_s2`` and passes each of ``limits`` ((arc length,
    speed) pairs: a corner's speed) no faster than that speed. Without
    limits it is the trapezoid: accelerate, cruise, brake (a triangle when
    the path is too short to reach the speed).

    Exact, piece by piece: the limits are first made reachable (a forward
    and a backward pass: no speed above what the acceleration allows from
    the previous point or towards the next), then each stretch between two
    of them is a trapezoid between two speeds, and s(t) is evaluated on its
    constant-acceleration pieces. Written here because it is a dozen lines
    of kinematics; tested against the closed-form trapezoid."""
    v_max, a, L = float(speed_m_s), float(accel_m_s2), float(length_m)
    if not (v_max > 0 and a > 0):
        raise ValueError("speed_m_s and accel_m_s2 must be > 0")
    pts = sorted((float(s), min(float(v), v_max)) for s, v in limits if 0 < s < L)
    s_k = np.array([0.0, *(p[0] for p in pts), L])
    v_k = np.array([0.0, *(p[1] for p in pts), 0.0])
    for i in range(1, len(s_k)):  # forward: reachable from the previous point
        v_k[i] = min(v_k[i], (v_k[i - 1] ** 2 + 2 * a * (s_k[i] - s_k[i - 1])) ** 0.5)
    for i in range(len(s_k) - 2, -1, -1):  # backward: able to brake to the next one
        v_k[i] = min(v_k[i], (v_k[i + 1] ** 2 + 2 * a * (s_k[i + 1] - s_k[i])) ** 0.5)
    pieces = []  # (t0, s0, v0, acceleration)
    t = 0.0
    for i in range(len(s_k) - 1):
        d, va, vb = s_k[i + 1] - s_k[i], v_k[i], v_k[i + 1]
        vp = min(v_max, ((2 * a * d + va**2 + vb**2) / 2) ** 0.5)  # the stretch's peak speed
        d1, d3 = (vp**2 - va**2) / (2 * a), (vp**2 - vb**2) / (2 * a)
        d2 = max(d - d1 - d3, 0.0)
        s0 = s_k[i]
        for acc, v0, dur, dist in (
            (a, va, (vp - va) / a, d1),
            (0.0, vp, d2 / vp if vp > 0 else 0.0, d2),
            (-a, vp, (vp - vb) / a, d3),
        ):
            if dur > 1e-12:
                pieces.append((t, s0, v0, acc))
                t += dur
                s0 += dist
    starts = np.array([p[0] for p in pieces])
    total = t

    def s(time: float) -> float:
        if time <= 0:
            return 0.0
        if time >= total:
            return L
        t0, s0, v0, acc = pieces[int(np.searchsorted(starts, time, side="right") - 1)]
        tau = time - t0
        return min(s0 + v0 * tau + 0.5 * acc * tau * tau, L)

    return s, total


def corner_limits(waypoints, arc, speed_m_s: float, corner_speed_m_s: float) -> list:
    """(arc length, speed) at each interior waypoint where the path turns:
    ``corner_speed_m_s`` at a right angle or sharper, blending to the full
    speed on a straight line (speed = corner + (full - corner) cos(turn))."""
    w = np.asarray(waypoints, dtype=float)
    out = []
    for i in range(1, len(w) - 1):
        u, v = w[i] - w[i - 1], w[i + 1] - w[i]
        nu, nv = np.linalg.norm(u), np.linalg.norm(v)
        if nu < 1e-12 or nv < 1e-12:
            continue
        cos_turn = float(np.clip(np.dot(u, v) / (nu * nv), -1.0, 1.0))
        limit = corner_speed_m_s + (speed_m_s - corner_speed_m_s) * max(cos_turn, 0.0)
        if limit < speed_m_s - 1e-12:
            out.append((float(arc[i]), limit))
    return out


class TimedPathSource(WaypointSource):
    """The planned path as a timed trajectory (``docs/tracking.md``): the
    target moves along the path with a trapezoidal speed profile
    (:func:`speed_profile`), ``lead_s`` ahead of the clock to make up for
    the arm's lag (the pneumatic and mechanical time constants), and waits
    at the goal; the repulsion and the goal hold are the waypoint source's.
    Same ports as :class:`WaypointSource` (``waypoint_index``: the last
    waypoint the target has passed)."""

    def __init__(self, *, waypoints, speed_m_s, accel_m_s2, lead_s=0.0, corner_speed_m_s=None, **kwargs):
        super().__init__(waypoints=waypoints, **kwargs)
        if not (np.isfinite(lead_s) and lead_s >= 0):
            raise ValueError(f"lead_s must be >= 0, got {lead_s}")
        seg = np.linalg.norm(np.diff(self._w, axis=0), axis=1)
        self._arc = np.concatenate([[0.0], np.cumsum(seg)])
        corner = speed_m_s if corner_speed_m_s is None else corner_speed_m_s
        limits = corner_limits(self._w, self._arc, speed_m_s, corner)
        self._s, self.duration_s = speed_profile(max(self._arc[-1], 1e-9), speed_m_s, accel_m_s2, limits)
        self._lead = float(lead_s)

    def point_at(self, s: float) -> tuple[np.ndarray, int]:
        """(point, index of the waypoint at or before it) at arc length ``s``."""
        i = int(np.clip(np.searchsorted(self._arc, s, side="right") - 1, 0, len(self._w) - 1))
        if i >= len(self._w) - 1:
            return self._w[-1].copy(), len(self._w) - 1
        f = (s - self._arc[i]) / max(self._arc[i + 1] - self._arc[i], 1e-12)
        return self._w[i] + f * (self._w[i + 1] - self._w[i]), i

    def trim_error(self, context, meas, index) -> np.ndarray:
        """Cross-track error while moving (the path's nearest point minus the
        tip: along-track lag is the lead's business); the goal error once
        the schedule has ended (not while the lagging tip still approaches:
        integrating that would wind up and overshoot the goal)."""
        if context.get_time() >= self.duration_s:
            return super().trim_error(context, meas, len(self._w) - 1)
        return polyline_closest(meas, self._w)[0] - meas

    def _update(self, context, discrete_state):
        x = np.array(self._x(context))
        point, index = self.point_at(self._s(context.get_time() + self._lead))
        self._step(context, x, index, point, self._meas.Eval(context))
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)
