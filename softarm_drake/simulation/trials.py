"""The trial runner every run of the arm Diagram goes through: the control
test's repeated trials, a tracking run (one trial that ends when the goal is
held), a run against the rig.

A trial is a Simulator run. Each one: time back to 0,
:meth:`~softarm_drake.simulation.diagram.ArmDiagram.set_trial` (the trial
index into the Context, the loggers cleared), then ``Simulator.Initialize()``,
whose initialization events do the rest: the simulated arm and valves home
(the static equilibrium of the start pose, the valves holding it), the rig
link sends the trial's first command (the rig homes), the camera clears its
frames and the controller its per-trial state but not its learning memory
(Drake state, carried in the same Context); then ``AdvanceTo(duration)``.
So the runner is a thin loop, and a plain ``Initialize(); AdvanceTo(T)`` on
a new Context runs trial 1 exactly as the runner does (tested). A target
source with a ``termination(context) -> str`` method (the tracking
``WaypointSource``) ends the trial early through the simulator's monitor,
and so does a station fault found mid-trial (a lost rig link: the station
has vented; the rest of the trial would only run out the clock).

The simulator is configured from the scenario's ``simulator_config`` (Drake's
own ``SimulatorConfig``, applied with ``ApplySimulatorConfig``); the station
may insist on a real-time rate (a real rig runs on the wall clock).
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus

from softarm_drake.analysis.metrics import trial_metrics
from softarm_drake.config.scenario import Scenario
from softarm_drake.simulation.diagram import ArmDiagram
from softarm_drake.simulation.reports import vent_reason


@dc.dataclass
class TrialResult:
    """One trial: metrics and the logs (SI units, on the log grid ``t``)."""

    trial: int
    t: np.ndarray
    true_tip: np.ndarray  # (n, 3); NaN without ground truth
    measured_tip: np.ndarray  # (n, 3)
    command: np.ndarray  # (n, 5)
    target: np.ndarray  # (n, 3)
    chamber_pressure: np.ndarray  # (n, 5)
    valve_pressure: np.ndarray  # (n, 5)
    configuration: np.ndarray  # (n, 3)
    metrics: dict
    vented: bool
    vent_reason: int
    memory: np.ndarray  # (N, 3) learning memory after the trial
    records: np.ndarray  # (N, 6) controller's per-step errors and outputs
    duration_s: float  # simulated time the trial ran
    terminated: str = ""  # why the target source ended the trial early ('' = it ran its length)
    stopped: str = ""  # why the run was asked to stop in this trial ('' = it was not): the run's last trial
    link_fault: str = ""  # the station's fault ('' = none), e.g. a lost rig link
    truth_source: str = "simulation"  # where the ground truth came from
    extra: dict = dc.field(default_factory=dict)  # what the run's ``collect`` returned
    frames: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 5)))
    """(m, 5) the camera frames the controller was shown, once each: capture
    time, x, y, z (NaN when lost), valid."""
    camera: dict | None = None  # the station's camera diagnostics of the trial (None: it has none)
    learning: dict | None = None  # the learning supervisor after the trial (None: no learning)
    link: dict | None = None  # the station's link figures of the trial (rig: command latency; None: sim)
    body_clearance: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    """(n,) the true body-obstacle clearance (m) where the station holds a
    scene (the simulation's, an emulator's), NaN elsewhere."""
    safety_trip: str = ""  # why the safety system (the tracking geofence) vented ('' = it did not)
    geofence: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 6)))
    """(n, 6) the geofence's output on the log grid (empty without one)."""

    @property
    def ends_run(self) -> bool:
        """Does the run end with this trial (the station is gone or unsafe, or the run was asked to stop)?"""
        return bool(self.link_fault or self.stopped)


@dc.dataclass
class RunResult:
    trials: list[TrialResult]
    wall_time_s: float
    simulated_time_s: float
    contraction: float | None


def make_simulator(ad: ArmDiagram, scenario: Scenario) -> Simulator:
    """A Simulator configured by ``scenario.simulator_config``."""
    simulator = Simulator(ad.diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    rate = ad.station.realtime_rate(scenario.simulator_config.target_realtime_rate)
    simulator.set_target_realtime_rate(rate)
    return simulator


def read_log(logger, root):
    """(sample times (n,), values (n, size)) of a ``VectorLogSink`` in the root context."""
    log = logger.FindLog(root)
    return log.sample_times().copy(), log.data().T.copy()


def shown_frames(ad: ArmDiagram, root) -> np.ndarray:
    """Every distinct frame the logs saw (see :attr:`TrialResult.frames`)."""
    _, stamp = read_log(ad.loggers["tip_timestamp_log"], root)
    _, meas = read_log(ad.loggers["measured_tip_log"], root)
    _, valid = read_log(ad.loggers["tip_valid_log"], root)
    n = min(len(stamp), len(meas), len(valid))
    stamp, meas, valid = stamp[:n, 0], meas[:n], valid[:n, 0]
    keep = np.isfinite(stamp)
    _, first = np.unique(stamp[keep], return_index=True)
    idx = np.flatnonzero(keep)[first]
    return np.column_stack([stamp[idx], meas[idx], valid[idx]]) if len(idx) else np.zeros((0, 5))


def learning_report(controller, ctrl_ctx, scenario: Scenario) -> dict | None:
    """The learning supervisor's report after a trial (PID + ILC with a
    learning law), else None."""
    if scenario.controller_kind != "pid_ilc" or scenario.controller.ilc.law == "none":
        return None
    return controller.learning_report(ctrl_ctx)


def _same_length(*arrays):
    n = min(len(a) for a in arrays)
    return [a[:n] for a in arrays]


def run_trials(
    ad: ArmDiagram,
    scenario: Scenario,
    *,
    simulator: Simulator | None = None,
    on_trial=None,
    before_trial=None,
    collect=None,
    progress=None,
    progress_period_s: float = 1.0,
    stop=None,
    checkpoint=None,
    checkpoint_period_s: float = 15.0,
) -> RunResult:
    """Run ``scenario.task.trials`` trials of ``scenario.task.trial_duration_s``.

    Args:
        ad: the Diagram (:func:`~softarm_drake.simulation.diagram.build_diagram`).
        scenario: the scenario it was built from.
        simulator: an existing Simulator of ``ad.diagram`` (default: a new one).
        on_trial: ``f(TrialResult)`` after each trial.
        before_trial: ``f(trial, root_context)`` before each ``Initialize``
            (e.g. seed the learning memory in the Context).
        collect: ``f(root_context) -> dict`` after each trial, kept in
            ``TrialResult.extra`` (task-specific logs).
        progress: ``f(trial, t, root_context)`` at most every
            ``progress_period_s`` of simulated time.
        stop: ``f(root_context) -> str``, asked at every step: a non-empty
            reason ends the trial there, like a termination
            (``TrialResult.terminated``), and the run after it
            (:func:`softarm_drake.cli.stop_requests`: a signal that asks a
            resumable job to stop and keep what it recorded).
        checkpoint: ``f(trial, root_context)`` every ``checkpoint_period_s``
            of simulated time from that far into each trial: a long job
            saves what it has recorded so far (the station's
            :meth:`~softarm_drake.stations.interface.Station.truth_so_far`),
            so that a run killed without a word (``kill -9``, a crash, a
            power cut) leaves it behind. It runs inside the step, so it
            must be quick (the rig waits for the next command meanwhile).

    A station fault (e.g. a lost rig link) ends the trial at the step it is
    found (a station whose ``faults_mid_trial``) and the run after it.
    """
    task = scenario.task
    simulator = simulator or make_simulator(ad, scenario)
    context = simulator.get_mutable_context()
    ctrl_ctx = ad.controller.GetMyContextFromRoot(context)
    target_ctx = ad.target.GetMyContextFromRoot(context)
    faults = ad.station.faults_mid_trial
    terminates = hasattr(ad.target, "termination") or ad.safety is not None or faults
    state = {"trial": 0, "next_progress": 0.0, "next_checkpoint": 0.0, "terminated": "", "stopped": ""}

    def monitor(root):
        t = root.get_time()
        if progress is not None and t >= state["next_progress"]:
            progress(state["trial"], t, root)
            state["next_progress"] = t + progress_period_s
        if checkpoint is not None and t >= state["next_checkpoint"]:
            checkpoint(state["trial"], root)
            state["next_checkpoint"] = t + checkpoint_period_s
        if faults and (fault := ad.station.trial_fault(root)):
            # the station is gone or unsafe and has vented: the trial ends here, the
            # runner reports the fault (TrialResult.link_fault) and runs no more trials
            return EventStatus.ReachedTermination(ad.target, f"station fault: {fault}")
        if stop is not None and (why := stop(root)):
            state["terminated"] = state["stopped"] = why
            return EventStatus.ReachedTermination(ad.target, why)
        why = ad.safety.termination(root) if ad.safety is not None else ""
        if not why and hasattr(ad.target, "termination"):
            why = ad.target.termination(target_ctx)
        if why:
            state["terminated"] = why
            return EventStatus.ReachedTermination(ad.target, why)
        return EventStatus.Succeeded()

    if progress is not None or terminates or stop is not None or checkpoint is not None:
        simulator.set_monitor(monitor)
    results = []
    wall0 = time.perf_counter()
    try:
        for trial in range(1, task.trials + 1):
            state.update(trial=trial, next_progress=0.0, next_checkpoint=checkpoint_period_s, terminated="")
            context.SetTime(0.0)
            ad.set_trial(context, trial)
            if before_trial is not None:
                before_trial(trial, context)
            simulator.Initialize()
            simulator.AdvanceTo(task.trial_duration_s)
            t_end = context.get_time()
            log_t, command = read_log(ad.loggers["command_log"], context)
            truth = ad.station.end_trial(context, trial, t_end, log_t)
            _, meas = read_log(ad.loggers["measured_tip_log"], context)
            _, target = read_log(ad.loggers["target_log"], context)
            t, tip, meas, command, target = _same_length(truth.t, truth["true_tip"], meas, command, target)
            n = len(t)
            goal = np.array([task.target_m])
            met = {k: v[0] for k, v in trial_metrics(t, tip[None], goal, task.tolerance_m).items()}
            # what the camera saw: the one tracking figure a rig without ground truth has
            met["measured_rmse_m"] = trial_metrics(t, meas[None], goal, task.tolerance_m)["rmse_m"][0]
            fb = ad.controller.feedback_state(ctrl_ctx)
            link_fault = ad.station.fault(context)
            trip = ad.safety.reason(context) if ad.safety is not None else ""
            res = TrialResult(
                trial=trial,
                t=t,
                true_tip=tip,
                measured_tip=meas,
                command=command,
                target=target,
                chamber_pressure=truth["chamber_pressure"][:n],
                valve_pressure=truth["valve_pressure"][:n],
                configuration=truth["configuration"][:n],
                metrics=met,
                vented=bool(fb.vented[0] > 0) or bool(link_fault) or bool(trip),
                vent_reason=int(fb.reason[0]),
                memory=ad.controller.memory(ctrl_ctx),
                records=ad.controller.records(ctrl_ctx),
                duration_s=t_end,
                terminated=state["terminated"],
                stopped=state["stopped"],
                link_fault=link_fault,
                truth_source=truth.source,
                extra={} if collect is None else collect(context),
                frames=shown_frames(ad, context),
                camera=ad.station.camera_diagnostics(context, trial),
                learning=learning_report(ad.controller, ctrl_ctx, scenario),
                link=ad.station.trial_link(trial),
                body_clearance=truth["body_clearance"][:n, 0],
                safety_trip=trip,
                geofence=read_log(ad.loggers["geofence_log"], context)[1][:n]
                if "geofence_log" in ad.loggers
                else np.zeros((0, 6)),
            )
            results.append(res)
            note = (res.learning or {}).get("event", "")
            ad.station.trial_outcome(context, trial, t_end, res.vented, vent_reason(res) or "", note)
            if on_trial is not None:
                on_trial(res)
            if res.ends_run:
                break
        wall = time.perf_counter() - wall0  # the trials, not the station's teardown
    finally:
        ad.station.finish(context)  # every exit: the rig vents, the run ends
    contraction = None
    if scenario.controller_kind == "pid_ilc" and scenario.controller.ilc.law == "norm_optimal":
        contraction = float(ad.controller.design_for(task.target_m).contraction[0])
    return RunResult(results, wall, sum(r.duration_s for r in results), contraction)
