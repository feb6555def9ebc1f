"""Vectorised simulation of many arms at once (``docs/knowledge.md``).

Same dynamics (:func:`softarm_drake.arm.dynamics.step`), same valve, camera
and controller functions as the Drake systems, on the same
:mod:`~softarm_drake.timeline`; only the bookkeeping differs
(numpy arrays with a leading batch dimension instead of Drake contexts).
A test runs one task through both and checks that the tip trajectories agree.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from softarm_drake.analysis.metrics import trial_metrics
from softarm_drake.arm import dynamics
from softarm_drake.arm.params import ArmModel
from softarm_drake.controllers import lifted_model
from softarm_drake.controllers import output_stage as stage
from softarm_drake.controllers import pid_ilc_law as law
from softarm_drake.controllers.settings import PidIlcParams
from softarm_drake.sensors.camera_model import Kinematic, as_kinematic, capture
from softarm_drake.timeline import Timeline
from softarm_drake.valves.proportional import ValveParams, bank, valve_step


@dc.dataclass
class StationModel:
    """Everything a batch run needs (physical models + controller config)."""

    arm: ArmModel
    valves: ValveParams
    camera: Kinematic
    """The camera's timing, dropouts and noise (a rendered camera's stand-in: :func:`as_kinematic`)."""
    controller: PidIlcParams
    timeline: Timeline
    seed: int = 0
    tolerance_m: float = 0.002

    def __post_init__(self):
        self.camera = as_kinematic(self.camera)  # the batch simulator renders nothing


@dc.dataclass
class TrialLog:
    """Full log of one trial (B arms, n samples at the log period)."""

    t: np.ndarray
    tip: np.ndarray
    measured: np.ndarray
    command: np.ndarray
    pressure: np.ndarray


@dc.dataclass
class BatchResult:
    """Per-trial metrics (lists over trials of (B, 3) arrays) and kept logs."""

    metrics: list[dict]
    max_command_pa: list[np.ndarray]
    max_pressure_pa: list[np.ndarray]
    min_pressure_pa: list[np.ndarray]
    vented: list[np.ndarray]
    reason: list[np.ndarray]
    logs: dict[int, TrialLog]
    memory: np.ndarray
    outputs: list[np.ndarray]  # per trial (B, N, 3) axis outputs
    convergence_norm: np.ndarray | None


def learning_design(sm: StationModel, start, target, n_steps: int, exact_norm: bool = True):
    """The norm-optimal design of the tasks (None for other laws)."""
    if sm.controller.ilc.law != "norm_optimal":
        return None
    return lifted_model.design(
        sm.arm, sm.valves, sm.controller, sm.timeline.h, start, target, n_steps, exact_norm
    )


def run_batch(
    sm: StationModel,
    start,
    target,
    trials: int,
    duration_s: float,
    memory=None,
    learned=None,
    keep_trials=(),
    frame_index0: int = 0,
    design=None,
    on_trial=None,
    metrics: bool = True,
) -> BatchResult:
    """Run ``trials`` repeated trials from ``start`` to ``target`` (B, 3).

    Between trials every arm is re-homed (static equilibrium at ``start``)
    and the learning memory carries over. ``keep_trials`` lists 1-based trial
    numbers whose full logs are returned. ``metrics=False`` skips the tip
    logs and per-trial metrics (knowledge-database builds only need the
    controller's outputs).
    """
    start = np.atleast_2d(np.asarray(start, dtype=float))
    target = np.atleast_2d(np.asarray(target, dtype=float))
    batch = target.shape[0]
    start = np.broadcast_to(start, target.shape)
    c = sm.controller
    tl = sm.timeline
    h = tl.h
    n_ticks = int(round(duration_s / h))
    n_steps = stage.steps_per_trial(c, duration_s)
    if memory is None:
        memory = np.zeros((batch, n_steps, 3))
    memory = np.array(memory, dtype=float)
    learned = np.zeros(batch) if learned is None else np.array(learned, dtype=float)
    if c.ilc.law == "norm_optimal" and design is None:
        design = learning_design(sm, start, target, n_steps)
    norm = None if design is None else design.contraction
    x_home, p_home = dynamics.state_holding_tip(sm.arm, start)
    valves = bank(sm.valves)  # resolved per channel once
    frame = frame_index0
    res = BatchResult([], [], [], [], [], [], {}, memory, [], norm)
    for trial in range(1, trials + 1):
        x = x_home.copy()
        v = p_home.copy()
        s = stage.FeedbackState.initial(batch)
        s.command = stage.initial_command(c, target, sm.arm)
        records = np.full((batch, n_steps, 6), np.nan)
        cam_new = (np.full((batch, 3), np.nan), np.zeros(batch, bool), -np.inf)
        cam_old = (np.full((batch, 3), np.nan), np.zeros(batch, bool), -np.inf)
        n_log = n_ticks // tl.log_period + 1
        log_t = np.zeros(n_log)
        log_tip = np.zeros((batch, n_log, 3))
        keep = trial in keep_trials
        if keep:
            log_meas = np.full((batch, n_log, 3), np.nan)
            log_cmd = np.zeros((batch, n_log, 5))
            log_p = np.zeros((batch, n_log, 5))
        max_cmd = np.zeros((batch, 5))
        max_p = x[:, dynamics.P].copy()
        min_p = x[:, dynamics.P].copy()
        li = 0
        for n in range(n_ticks + 1):
            t = n * h
            # Digital events at t: all read the state from before t.
            # Drake's AdvanceTo(T) publishes at T but leaves the discrete
            # updates scheduled at T undone (the next trial restarts at 0).
            do_cam = tl.is_camera_tick(n) and n < n_ticks
            do_ctrl = tl.is_control_tick(n) and n < n_ticks
            if do_ctrl:
                lat = sm.camera.latency_s
                shown = cam_new if cam_new[2] + lat <= t + 1e-9 else cam_old
                s, records = law.control_update(
                    c, s, records, memory, shown[0], shown[1], shown[2], target, t, sm.arm
                )
                if int(s.k[0]) == n_steps:
                    memory = law.learning_update(c, records, memory, design, target, learned)
                    learned = learned + 1
            if do_cam:
                meas, valid = capture(sm.camera, dynamics.tip_position(sm.arm, x), frame, sm.seed, t)
                frame += 1
                cam_old, cam_new = cam_new, (meas, valid, t)
            if metrics and tl.is_log_tick(n):
                log_t[li] = t
                log_tip[:, li] = dynamics.tip_position(sm.arm, x)
                if keep:
                    lat = sm.camera.latency_s
                    shown = cam_new if cam_new[2] + lat <= t + 1e-9 else cam_old
                    log_meas[:, li] = shown[0]
                    log_cmd[:, li] = s.command
                    log_p[:, li] = x[:, dynamics.P]
                li += 1
            if n == n_ticks:
                break
            # Physics tick at t + h/2.
            cmd = s.command
            max_cmd = np.maximum(max_cmd, cmd)
            x, v = dynamics.step(sm.arm, x, v, h), valve_step(valves, v, cmd, h)
            if metrics:
                max_p = np.maximum(max_p, x[:, dynamics.P])
                min_p = np.minimum(min_p, x[:, dynamics.P])
        met = trial_metrics(log_t[:li], log_tip[:, :li], target, sm.tolerance_m) if metrics else {}
        res.metrics.append(met)
        res.max_command_pa.append(max_cmd)
        res.max_pressure_pa.append(max_p)
        res.min_pressure_pa.append(min_p)
        res.vented.append(s.vented.copy())
        res.reason.append(s.reason.copy())
        res.outputs.append(records[:, :, 3:6].copy())
        if keep:
            res.logs[trial] = TrialLog(
                log_t[:li].copy(), log_tip[:, :li], log_meas[:, :li], log_cmd[:, :li], log_p[:, :li]
            )
        if on_trial is not None:
            on_trial(trial, met)
    res.memory = memory
    return res
