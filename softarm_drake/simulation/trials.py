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
    link_fault: str = ""  # rig station: why the link watchdog vented ('' = never)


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
    rate = sim.realtime_rate
    if scenario.station == "rig" and not scenario.rig.lockstep:
        rate = 1.0  # a real rig runs on the wall clock
    simulator.set_target_realtime_rate(rate)
    return simulator


def _log(logger, root):
    log = logger.FindLog(root)
    return log.sample_times().copy(), log.data().T.copy()


def rehome(ad: ArmDiagram, context, start) -> None:
    """Put the simulated station at rest at ``start`` (see :func:`rehome_station`)."""
    rehome_station(ad.parts, ad.controller.params, context, start)


def rehome_station(parts, controller_params, context, start) -> None:
    """Put a simulated station at rest at ``start``, the valves holding it
    with the pressures of the controller's actuation mode (the antagonistic
    bias on both bellows, if any). ``context``: the root context holding the
    station's systems."""
    from softarm_drake.controllers import quadrant

    pressures = quadrant.holding_pressures(parts.model, start, controller_params.antagonistic_bias_pa)[0]
    x = dynamics.equilibrium_state(parts.model, pressures)
    parts.arm.set_state(parts.arm.GetMyMutableContextFromRoot(context), x)
    parts.valves.set_pressure(parts.valves.GetMyMutableContextFromRoot(context), pressures)


class SimTrials:
    """What a trial needs from the simulated station: re-home, clear and
    read its ground-truth logs."""

    def __init__(self, ad: ArmDiagram, scenario: Scenario):
        self.ad, self.scenario = ad, scenario

    def start_trial(self, context, trial: int) -> None:
        rehome(self.ad, context, self.scenario.task.start_m)
        clear_station_logs(self.ad.station, context)

    def after_initialize(self, context, trial: int) -> None:
        pass

    def end_trial(self, context, trial: int, t_end: float) -> dict:
        return station_logs(self.ad.station, context)

    def link_fault(self, context) -> str:
        return ""

    def finish(self, context) -> None:
        pass


def trial_hooks(ad: ArmDiagram, scenario: Scenario):
    if scenario.station == "rig":
        from softarm_drake.rig.client import RigTrials

        return RigTrials(ad, scenario)
    return SimTrials(ad, scenario)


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
    hooks = trial_hooks(ad, scenario)
    for trial in range(1, task.trials + 1):
        context.SetTime(0.0)
        hooks.start_trial(context, trial)
        for logger in ad.loggers.values():
            logger.FindMutableLog(context).Clear()
        if before_trial is not None:
            before_trial(trial, context)
        simulator.Initialize()
        hooks.after_initialize(context, trial)
        simulator.AdvanceTo(task.trial_duration_s)
        truth = hooks.end_trial(context, trial, task.trial_duration_s)
        t, tip = truth["true_tip_log"]
        _, meas = _log(ad.loggers["measured_tip_log"], context)
        _, cmd = _log(ad.loggers["command_log"], context)
        _, status = _log(ad.loggers["status_log"], context)
        met = {
            k: v[0]
            for k, v in trial_metrics(t, tip[None], np.array([task.target_m]), task.tolerance_m).items()
        }
        fb = ad.controller.feedback_state(ctrl_ctx)
        link_fault = hooks.link_fault(context)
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
            vented=bool(fb.vented[0] > 0) or bool(link_fault),
            vent_reason=int(fb.reason[0]),
            link_fault=link_fault,
            memory=ad.controller.memory(ctrl_ctx),
            records=ad.controller.records(ctrl_ctx),
        )
        results.append(res)
        if on_trial is not None:
            on_trial(res)
        if res.link_fault:
            break  # the rig is gone or unsafe: no further trials
    hooks.finish(context)
    wall = time.perf_counter() - wall0
    contraction = None
    if scenario.controller_kind == "pid_ilc" and scenario.controller.ilc.law == "norm_optimal":
        contraction = float(ad.controller.design_for(task.target_m).contraction[0])
    return ControlTestResult(results, wall, len(results) * task.trial_duration_s, contraction)
