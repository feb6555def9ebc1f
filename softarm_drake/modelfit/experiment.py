"""The excitation experiment through a station (``docs/model_fit.md``):
the designed commands (:mod:`.excitation`) played as the controller, on the
simulated station or on the rig over LCM (same ports, same trial runner),
recorded as an excitation record.

The commands change at the controller's update times (``controller.period_s``
and ``offset_s``: what the rig's command channel carries). The record is on
the log grid (``simulation.log_period_s``): each row holds the command in
effect from that time, the tip of the camera frame *captured* at that time
(NaN on rows without a fresh frame, or for a lost one) and the station's
chamber-pressure readings at their sample times (NaN where none arrived).

An interrupted experiment (Ctrl-C, SIGTERM, a lost rig link or a safety
trip: the station vents on each) keeps what it recorded up to the last step
or hold that started :data:`RESUME_MARGIN_S` before its last frame
(:func:`resume_from`, :func:`cut`); the rest runs later as a part of its own
(:func:`~softarm_drake.modelfit.excitation.resumed`: a settle, then the
design from there) and the parts are joined into one record
(:func:`join`), each part's settle marked for the fit to leave out. A run
killed without a word (``kill -9``, a crash) leaves its last checkpoint,
the same kind of part taken from the logs as the run goes
(:func:`record_so_far`).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.systems.framework import LeafSystem

from softarm_drake.controllers.open_loop import OpenLoopController
from softarm_drake.modelfit import excitation
from softarm_drake.modelfit.excitation import SETTLE_SECTION_S
from softarm_drake.modelfit.fit import Record, after_settle
from softarm_drake.simulation.task import Task
from softarm_drake.simulation.trials import read_log


class ScheduleController(OpenLoopController, LeafSystem):
    """A command schedule with the controllers' ports.

    .. pydrake_system::

        name: ScheduleController
        input_ports:
        - tip_measurement
        - tip_valid
        - tip_timestamp
        - target
        output_ports:
        - pressure_command
        - status

    ``pressure_command`` is row 0 of ``commands`` from the trial's start and
    row k + 1 from the controller's update k on (period ``period_s``, first
    update at ``offset_s``), the last row once the schedule is done.
    ``status`` is [0, 0]: a schedule never vents (the station's own
    watchdogs still do). The inputs are there for the wiring only.
    """

    def __init__(self, *, commands, period_s: float, offset_s: float):
        super().__init__()
        commands = np.asarray(commands, dtype=float)
        if commands.ndim != 2 or commands.shape[1] != 5 or not np.all(np.isfinite(commands)):
            raise ValueError("commands must be finite pressures of shape (n, 5)")
        self._commands = commands
        self._period, self._offset = float(period_s), float(offset_s)
        for name, size in (("tip_measurement", 3), ("tip_valid", 1), ("tip_timestamp", 1), ("target", 3)):
            self.DeclareVectorInputPort(name, size)
        self._cmd = self.DeclareDiscreteState(commands[0])
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, self._offset, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclareVectorOutputPort(
            "pressure_command", 5, self._calc_command, {self.discrete_state_ticket(self._cmd)}
        )
        self.DeclareVectorOutputPort("status", 2, lambda context, output: output.SetFromVector([0.0, 0.0]))

    def _start(self, context, state) -> None:
        state.get_mutable_vector(int(self._cmd)).SetFromVector(self._commands[0])

    def _update(self, context, state) -> None:
        k = int(round((context.get_time() - self._offset) / self._period))
        row = min(k + 1, len(self._commands) - 1)
        state.get_mutable_vector(int(self._cmd)).SetFromVector(self._commands[row])

    def _calc_command(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._cmd).get_value())


class ExperimentTask(Task):
    """One trial of the excitation (collects the camera's capture times and
    validity)."""

    name = "excitation experiment"

    def collect(self, ad, root_context) -> dict:
        out = {}
        for key in ("tip_timestamp_log", "tip_valid_log"):
            t, values = read_log(ad.loggers[key], root_context)
            out[key] = values
            out["t"] = t
        return out

    def progress_note(self, ad, trial: int, root_context) -> str:
        return "excitation"


def experiment_scenario(scenario, design: excitation.Design):
    """The scenario with one trial as long as the design."""
    task = dc.replace(scenario.task, trials=1, trial_duration_s=design.duration_s)
    return dc.replace(scenario, task=task)


def make_design(scenario, *, seed: int = 0) -> excitation.Design:
    """The excitation at the controller's update period, inside its pressure limits."""
    c = scenario.controller
    return excitation.design(c.pressure_limit_pa, dt=c.period_s, seed=seed)


def record_from_run(result, design: excitation.Design, scenario) -> Record:
    """The excitation record on the log grid (module docstring)."""
    extra = result.extra
    return _record(
        result.t,
        result.measured_tip,
        extra["tip_timestamp_log"],
        extra["tip_valid_log"],
        result.chamber_pressure,
        design,
        scenario,
    )


def record_so_far(ad, root_context, trial: int, design: excitation.Design, scenario):
    """A function of no arguments that gives the record of the part running
    in ``root_context`` up to now, as :func:`record_from_run` will give
    those rows (a checkpoint). The Diagram's logs are copied and the
    station's :meth:`~softarm_drake.stations.interface.Station.truth_so_far`
    taken now, inside the step; the function builds the record and may run
    on another thread."""
    log_t, _ = read_log(ad.loggers["command_log"], root_context)
    names = ("measured_tip_log", "tip_timestamp_log", "tip_valid_log")
    logs = [read_log(ad.loggers[k], root_context)[1] for k in names]
    truth_of = ad.station.truth_so_far(root_context, trial, root_context.get_time(), log_t)

    def build() -> Record:
        truth = truth_of()
        n = min(len(truth.t), *(len(v) for v in logs))
        meas, stamp, valid = (v[:n] for v in logs)
        return _record(truth.t[:n], meas, stamp, valid, truth["chamber_pressure"][:n], design, scenario)

    return build


def _record(t, measured_tip, stamp, valid, chamber, design: excitation.Design, scenario) -> Record:
    c = scenario.controller
    dt = scenario.simulation.log_period_s
    t = np.asarray(t, dtype=float)
    n = len(t)
    # the command in effect at each row: row 0 of the design before the first
    # update, row k + 1 from update k on
    k = np.floor((t - c.offset_s) / c.period_s + 1e-9).astype(int)
    rows = np.clip(np.where(t + 1e-9 >= c.offset_s, k + 1, 0), 0, len(design.commands) - 1)
    commands = design.commands[rows]
    stamp = np.asarray(stamp, dtype=float)[:n, 0]
    valid = np.asarray(valid, dtype=float)[:n, 0] > 0.5
    meas = np.asarray(measured_tip, dtype=float)[:n]
    tip = np.full((n, 3), np.nan)
    seen = set()
    for i in range(n):  # the first row that shows a frame places it at its capture time
        ts = stamp[i]
        if not np.isfinite(ts) or ts in seen or not valid[i]:
            continue
        seen.add(ts)
        row = int(round(ts / dt))
        if 0 <= row < n and abs(row * dt - ts) < 1e-6:
            tip[row] = meas[i]
    # the station's pressure readings at their own sample times (the rig's
    # telemetry carries them; the simulated station's are its chamber state)
    chamber = np.asarray(chamber, dtype=float)[:n]
    if not np.any(np.all(np.isfinite(chamber), axis=1)):
        chamber = None
    rec = Record(t=t, commands=commands, tip=tip, chamber=chamber)
    rec.settle = ~after_settle(rec)  # its start-up section, said in the record
    return rec


#: how long (s) before an interrupted part's last frame the step or hold it
#: resumes from must have started: the frames of the rows kept have arrived
#: (the camera's latency is tens of ms), and a rig whose link was lost for a
#: while before the fault was declared (its timeout) sent none after it
RESUME_MARGIN_S = 1.0


def resume_from(design: excitation.Design, rec: Record) -> float | None:
    """Where (the design's time, s) the excitation resumes after the
    interrupted part ``rec`` of ``design``: the last step or hold that
    started at least :data:`RESUME_MARGIN_S` before the part's last frame.
    None when that is within the part's own settle: nothing worth keeping."""
    seen = np.flatnonzero(np.all(np.isfinite(rec.tip), axis=1))
    if not seen.size:
        return None
    last = rec.t[seen[-1]] - rec.t[0] - RESUME_MARGIN_S
    starts = design.starts[(design.starts <= last + 1e-9) & (design.starts > SETTLE_SECTION_S + 1e-9)]
    return float(starts[-1]) if starts.size else None


def cut(rec: Record, before_s: float) -> Record:
    """The rows of ``rec`` before ``before_s`` (from its first row)."""
    keep = rec.t < rec.t[0] + before_s - 1e-9
    return Record(
        t=rec.t[keep],
        commands=rec.commands[keep],
        tip=rec.tip[keep],
        chamber=None if rec.chamber is None else rec.chamber[keep],
        settle=None if rec.settle is None else rec.settle[keep],
    )


def join(first: Record, then: Record) -> Record:
    """``then`` after ``first`` on one uniform grid (its times shifted to
    follow on), each part's settle kept (``Record.settle``). The chamber
    readings stay only where both parts have them."""
    if abs(first.dt - then.dt) > 1e-9 * first.dt:
        raise ValueError(f"the parts' rows are {first.dt:g} s and {then.dt:g} s apart")
    t = np.r_[first.t, then.t - then.t[0] + first.t[-1] + first.dt]

    both = first.chamber is not None and then.chamber is not None
    return Record(
        t=t,
        commands=np.vstack([first.commands, then.commands]),
        tip=np.vstack([first.tip, then.tip]),
        chamber=np.vstack([first.chamber, then.chamber]) if both else None,
        settle=np.r_[~after_settle(first), ~after_settle(then)],
    )
