"""Repeated trials of the control test on the Drake Diagram.

Each trial: time back to 0, the station re-homed (plant at the static
equilibrium of the start pose, valves delivering the pressures that hold it,
as if an operator had homed the arm and let it settle), then
``Simulator.Initialize()``, whose initialisation events clear the camera's
frames and the controller's per-trial state but not its learning memory
(Drake state, carried in the same Context), then ``AdvanceTo(duration)``.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from softarm_drake.arm import dynamics
from softarm_drake.config.scenario import Scenario
from softarm_drake.simulation.diagram import ArmDiagram
from softarm_drake.simulation.metrics import trial_metrics
from softarm_drake.stations.station import clear_station_logs, station_logs


@dc.dataclass
class TrialResult:
    """One trial: metrics and the logs (SI units)."""

    trial: int
    t: np.ndarray
    true_tip: np.ndarray  # (n, 3)
    measured_tip: np.ndarray  # (n, 3)
    command: np.ndarray  # (n, 5)
    chamber_pressure: np.ndarray  # (n, 5)
    valve_pressure: np.ndarray  # (n, 5)
    configuration: np.ndarray  # (n, 3)
    metrics: dict
    vented: bool
    vent_reason: int
    memory: np.ndarray  # (N, 3) learning memory after the trial
    records: np.ndarray  # (N, 6) controller's per-step errors and outputs


@dc.dataclass
class ControlTestResult:
    trials: list[TrialResult]
    wall_time_s: float
    simulated_time_s: float
    contraction: float | None


def make_simulator(ad: ArmDiagram, scenario: Scenario) -> Simulator:
    simulator = Simulator(ad.diagram)
    sim = scenario.simulation
    if sim.time_step_s == 0:
        ApplySimulatorConfig(
            SimulatorConfig(integration_scheme=sim.integrator, accuracy=sim.accuracy),
            simulator,
        )
    simulator.set_target_realtime_rate(sim.realtime_rate)
    return simulator


def _log(logger, root):
    log = logger.FindLog(root)
    return log.sample_times().copy(), log.data().T.copy()


def rehome(ad: ArmDiagram, context, start) -> None:
    """Put the station at rest at ``start``, the valves holding it with the
    pressures of the controller's actuation mode (the antagonistic bias on
    both bellows, if any)."""
    from softarm_drake.controllers import quadrant

    start = np.atleast_2d(np.asarray(start, dtype=float))
    bias = ad.controller.params.antagonistic_bias_pa
    axis = quadrant.static_axis_outputs(ad.parts.model, start, bias)
    pressures = quadrant.channels_from_axes(axis, start, bias)[0]
    x = dynamics.equilibrium_state(ad.parts.model, pressures)
    ad.parts.arm.set_state(ad.parts.arm.GetMyMutableContextFromRoot(context), x)
    ad.parts.valves.set_pressure(ad.parts.valves.GetMyMutableContextFromRoot(context), pressures)


def run_control_test(
    ad: ArmDiagram,
    scenario: Scenario,
    *,
    simulator: Simulator | None = None,
    on_trial=None,
    before_trial=None,
) -> ControlTestResult:
    """Run ``scenario.task.trials`` repeated trials; returns every trial's logs."""
    task = scenario.task
    simulator = simulator or make_simulator(ad, scenario)
    context = simulator.get_mutable_context()
    ctrl_ctx = ad.controller.GetMyContextFromRoot(context)
    results = []
    wall0 = time.perf_counter()
    for trial in range(1, task.trials + 1):
        context.SetTime(0.0)
        rehome(ad, context, task.start_m)
        clear_station_logs(ad.station, context)
        for logger in ad.loggers.values():
            logger.FindMutableLog(context).Clear()
        if before_trial is not None:
            before_trial(trial, context)
        simulator.Initialize()
        simulator.AdvanceTo(task.trial_duration_s)
        truth = station_logs(ad.station, context)
        t, tip = truth["true_tip_log"]
        _, meas = _log(ad.loggers["measured_tip_log"], context)
        _, cmd = _log(ad.loggers["command_log"], context)
        _, status = _log(ad.loggers["status_log"], context)
        met = {
            k: v[0]
            for k, v in trial_metrics(t, tip[None], np.array([task.target_m]), task.tolerance_m).items()
        }
        fb = ad.controller.feedback_state(ctrl_ctx)
        res = TrialResult(
            trial=trial,
            t=t,
            true_tip=tip,
            measured_tip=meas,
            command=cmd,
            chamber_pressure=truth["chamber_pressure_log"][1],
            valve_pressure=truth["valve_pressure_log"][1],
            configuration=truth["configuration_log"][1],
            metrics=met,
            vented=bool(fb.vented[0] > 0),
            vent_reason=int(fb.reason[0]),
            memory=ad.controller.memory(ctrl_ctx),
            records=ad.controller.records(ctrl_ctx),
        )
        results.append(res)
        if on_trial is not None:
            on_trial(res)
    wall = time.perf_counter() - wall0
    contraction = None
    if scenario.controller_kind == "pid_ilc" and scenario.controller.ilc.law == "norm_optimal":
        contraction = float(ad.controller.design_for(task.target_m).contraction[0])
    return ControlTestResult(results, wall, task.trials * task.trial_duration_s, contraction)
