"""A finished run as time-stamped signals, for the tools a lab opens it in
(``docs/rig.md``: "ROS 2 bags", "Rerun"): the MCAP writer (:mod:`softarm_drake.replaying.bag`)
and the Rerun view (:mod:`.rerun_view`) read the same signals,
so a bag and a ``.rrd`` of one run agree sample for sample.

Where they come from:

- with the run's LCM log (a run over the rig interface, or ``replay``), the
  measured tip, the commands, the chamber and valve readings, the emulator's
  truth and the status events come **from the messages themselves**, one
  sample per message (telemetry: per sample it carries), at their own stamps;
- without one (the simulated station), from the run's logs: the frames the
  controller was shown (at their capture times), and the other signals on the
  log grid (``simulation.log_period_s``);
- the target, the vent and the trial's outcome come from the run either way.

**Time.** Each trial has its own clock (0 at its start). The *run clock*
lays the trials end to end: trial k's time t is ``start_s(k) + t``, with
``start_s`` the sum of the earlier trials' lengths. As a wall-clock time it
starts at the run's start (the LCM log header's ``started_wall_utime``,
otherwise when the run began), so a lockstep run reads as if it had run in
real time.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from softarm_drake.rig import messages as m
from softarm_drake.simulation.reports import vent_reason

#: the rate the arm's body is drawn at (MCAP markers, Rerun)
ARM_RATE_HZ = 10.0

#: (level, text) of an event: levels as Rerun's and diagnostic_msgs' (INFO, WARN, ERROR)
INFO, WARN, ERROR = "INFO", "WARN", "ERROR"
STATE_NAMES = {m.STATE_OK: "OK", m.STATE_VENTED: "VENTED", m.STATE_FAULT: "FAULT"}
MODE_NAMES = {
    m.MODE_PRESSURE: "PRESSURE",
    m.MODE_VENT: "VENT",
    m.MODE_END_TRIAL: "END_TRIAL",
    m.MODE_SHUTDOWN: "SHUTDOWN",
}


@dc.dataclass
class Series:
    """Samples of one signal in one trial: times (n,) on the trial clock, values (n, k)."""

    t: np.ndarray
    values: np.ndarray

    @staticmethod
    def empty(width: int) -> Series:
        return Series(np.zeros(0), np.zeros((0, width)))

    @staticmethod
    def of(t, values, width: int) -> Series:
        t = np.asarray(t, dtype=float).reshape(-1)
        v = np.asarray(values, dtype=float).reshape(len(t), width)
        return Series(t, v)

    def finite(self) -> Series:
        keep = np.all(np.isfinite(self.values), axis=1)
        return Series(self.t[keep], self.values[keep])


@dc.dataclass
class Event:
    t: float  # trial clock (s)
    level: str
    text: str


@dc.dataclass
class TrialSignals:
    """One trial's signals (SI units, frame A)."""

    trial: int
    start_s: float  # on the run clock
    duration_s: float
    tip: Series  # measured tip at capture times (NaN rows: a lost frame)
    tip_valid: np.ndarray  # (n,) bool
    measured: Series  # the measured tip the controller held, on the log grid (trajectory.csv's)
    target: Series
    command: Series  # set-points in effect from t (Pa): pea, b1..b4
    chamber: Series
    valve: Series
    true_tip: Series
    configuration: Series  # PEA length l, bend beta_x, beta_y
    body_clearance: Series
    events: list[Event]
    source: str  # "lcm" (the messages) or "run" (the run's logs)


@dc.dataclass
class RunSignals:
    t0_ns: int  # the run clock's zero as a wall-clock time (ns since the epoch)
    trials: list[TrialSignals]

    def start_s(self, trial: int) -> float:
        """Run-clock start of a trial (after the last one for a trial the run did not have)."""
        for tr in self.trials:
            if tr.trial == trial:
                return tr.start_s
        if not self.trials or trial < self.trials[0].trial:
            return 0.0
        last = self.trials[-1]
        return last.start_s + last.duration_s

    def end_s(self, trial: int) -> float:
        """Run-clock end of a trial."""
        for tr in self.trials:
            if tr.trial == trial:
                return tr.start_s + tr.duration_s
        return self.start_s(trial)

    def ns(self, trial: int, t_s: float) -> int:
        """Wall-clock ns of trial time ``t_s`` of ``trial`` on the run clock
        (``t_s`` = inf: the trial's end)."""
        run_s = self.end_s(trial) if math.isinf(t_s) else self.start_s(trial) + float(t_s)
        return int(self.t0_ns + round(run_s * 1e9))


def from_run_trial(tr, start_s: float) -> TrialSignals:
    """One trial's signals from its :class:`~softarm_drake.simulation.trials.TrialResult`."""
    n = min(len(tr.t), len(tr.target), len(tr.command))
    t = np.asarray(tr.t[:n], dtype=float)
    frames = np.asarray(tr.frames, dtype=float).reshape(-1, 5)

    def grid(a, width):
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            a = a.reshape(-1, 1)
        if a.shape[0] < n:
            return Series.empty(width)
        return Series.of(t, a[:n], width).finite()

    events = []
    if tr.vented:
        events.append(Event(float(tr.duration_s), ERROR, f"vented: {vent_reason(tr)}"))
    events.append(Event(float(tr.duration_s), INFO, _outcome(tr)))
    valid = frames[:, 4] > 0.5
    tip = frames[:, 1:4].copy()
    tip[~valid] = np.nan
    return TrialSignals(
        trial=tr.trial,
        start_s=start_s,
        duration_s=float(tr.duration_s),
        tip=Series.of(frames[:, 0], tip, 3),
        tip_valid=valid,
        measured=grid(tr.measured_tip, 3),
        target=grid(tr.target, 3),
        command=grid(tr.command, 5),
        chamber=grid(tr.chamber_pressure, 5),
        valve=grid(tr.valve_pressure, 5),
        true_tip=grid(tr.true_tip, 3),
        configuration=grid(tr.configuration, 3),
        body_clearance=grid(tr.body_clearance, 1) if len(tr.body_clearance) else Series.empty(1),
        events=events,
        source="run",
    )


def decimate(t, rate_hz: float = ARM_RATE_HZ, after: float = -math.inf) -> np.ndarray:
    """Indices of the samples at times ``t`` kept at most ``rate_hz``: the
    first at or after ``after``, then each at least ``1 / rate_hz`` later."""
    keep, next_t = [], after
    for i, ti in enumerate(t):
        if ti >= next_t - 1e-9:
            keep.append(i)
            next_t = ti + 1.0 / rate_hz
    return np.asarray(keep, int)


def posed_from_tip(tip: Series) -> Series:
    """The arm's configuration posed from a tip (its kinematics), where the tip is finite."""
    from softarm_drake.arm import kinematics

    good = np.all(np.isfinite(tip.values), axis=1)
    q = [[l, b[0], b[1]] for l, b in map(kinematics.config_from_tip, tip.values[good])]
    return Series.of(tip.t[good], np.asarray(q, float).reshape(-1, 3), 3)


def body_configuration(tr: TrialSignals, tip: Series) -> Series:
    """The configuration to draw the body in: the true one where the run has
    it, else posed from ``tip`` (a real rig has no truth)."""
    return tr.configuration if len(tr.configuration.t) else posed_from_tip(tip)


def _outcome(tr) -> str:
    text = f"trial {tr.trial} ended at {tr.duration_s:.2f} s"
    if tr.terminated:
        text += f" ({tr.terminated})"
    return text


def from_run(run, t0_ns: int) -> RunSignals:
    """The signals of a finished run (:class:`~softarm_drake.simulation.trials.RunResult`)."""
    out, start = [], 0.0
    for tr in run.trials:
        out.append(from_run_trial(tr, start))
        start += float(tr.duration_s)
    return RunSignals(int(t0_ns), out)


def _samples(msg, t_key, field, width):
    n = int(msg.n)
    return np.asarray(getattr(msg, t_key)[:n], float), np.asarray(getattr(msg, field)[:n], float).reshape(
        n, width
    )


def lcm_messages(contents, scenario, suffix: str = ""):
    """Every decodable message on the rig's channels, in log order:
    (event index, event, role, message)."""
    from softarm_drake.stations.log_record import ROLE_TYPES, channel_roles

    roles = channel_roles(scenario, suffix)
    for index, event in enumerate(contents.events):
        role = roles.get(event.channel)
        if role is None:
            continue
        msg = m.decode(ROLE_TYPES[role], event.data)
        if msg is not None and not m.malformed(msg):
            yield index, event, role, msg


def with_lcm(signals: RunSignals, contents, scenario, suffix: str = "") -> RunSignals:
    """``signals`` with what the LCM log holds taken from its messages
    (module docstring); trials the run did not have are left out."""
    by_trial = {tr.trial: tr for tr in signals.trials}
    acc: dict[int, dict[str, list]] = {k: {} for k in by_trial}

    def add(trial, key, t, v):
        if trial in acc:
            acc[trial].setdefault(key, []).append((np.atleast_1d(t), np.atleast_2d(v)))

    events: dict[int, list[Event]] = {k: [] for k in by_trial}
    last_state: dict[tuple, int] = {}
    latest = None  # the trial of the latest message on a trial clock
    for _, _, role, msg in lcm_messages(contents, scenario, suffix):
        k = int(msg.trial)
        if k >= 1:
            latest = k
        elif role == "command" and msg.mode == m.MODE_VENT and latest in events:
            # a vent on no trial's clock (the run ending): at the latest trial's end
            events[latest].append(
                Event(by_trial[latest].duration_s, WARN, "controller sent VENT after the trial")
            )
            continue
        if role == "command":
            if msg.mode in (m.MODE_PRESSURE, m.MODE_VENT):
                add(k, "command", msg.utime * 1e-6, np.asarray(msg.pressure_pa, float))
            if msg.mode == m.MODE_VENT and k in events:
                events[k].append(Event(msg.utime * 1e-6, ERROR, "controller sent VENT"))
        elif role == "tip":
            pos = np.asarray(msg.position_m, float) if msg.valid else np.full(3, np.nan)
            add(k, "tip", msg.capture_time_s, pos)
            add(k, "tip_valid", msg.capture_time_s, [[1.0 if msg.valid else 0.0]])
        elif role == "status":
            t, chamber = _samples(msg, "t_s", "chamber_pressure_pa", 5)
            _, valve = _samples(msg, "t_s", "valve_pressure_pa", 5)
            add(k, "chamber", t, chamber)
            add(k, "valve", t, valve)
        elif role == "truth":
            t, tip = _samples(msg, "t_s", "true_tip_m", 3)
            _, config = _samples(msg, "t_s", "configuration", 3)
            _, clearance = _samples(msg, "t_s", "body_clearance_m", 1)
            add(k, "true_tip", t, tip)
            add(k, "configuration", t, config)
            add(k, "body_clearance", t, clearance)
        if role in ("status", "controller") and k in events:
            key = (role, k)
            if msg.state != last_state.get(key, m.STATE_OK) or (msg.final and msg.state != m.STATE_OK):
                who = "rig" if role == "status" else "controller"
                level = {m.STATE_OK: INFO, m.STATE_VENTED: WARN}.get(msg.state, ERROR)
                text = f"{who} {STATE_NAMES.get(msg.state, msg.state)}" + (
                    f": {msg.reason}" if msg.reason else ""
                )
                events[k].append(Event(msg.utime * 1e-6, level, text))
            last_state[key] = msg.state

    def series(trial, key, width):
        parts = acc[trial].get(key)
        if not parts:
            return Series.empty(width)
        return Series.of(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), width)

    out = []
    for tr in signals.trials:
        k = tr.trial
        tip = series(k, "tip", 3)
        valid = series(k, "tip_valid", 1).values[:, 0] > 0.5
        clearance = series(k, "body_clearance", 1).finite()
        run_events = [e for e in tr.events if e.level == INFO]  # the trial's outcome
        out.append(
            dc.replace(
                tr,
                tip=tip,
                tip_valid=valid,
                command=series(k, "command", 5),
                chamber=series(k, "chamber", 5).finite(),
                valve=series(k, "valve", 5).finite(),
                true_tip=series(k, "true_tip", 3).finite(),
                configuration=series(k, "configuration", 3).finite(),
                body_clearance=clearance,
                events=sorted(events[k] + run_events, key=lambda e: e.t),
                source="lcm",
            )
        )
    return RunSignals(signals.t0_ns, out)
