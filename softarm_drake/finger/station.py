"""The finger-actuator station (valve pair + plant + sensors) and the two
Diagrams built on it: the identification experiment and a closed loop.

Exported ports of the station, as the arm's station does:

- input ``pressure_setpoint`` (1, Pa): to the MCU's PWM loop;
- outputs ``deformation_measurement`` (1, m, with sensor noise),
  ``deformation`` (1, m, true), ``chamber_pressure`` (1, Pa, true),
  ``valve_state`` (2).
"""

import dataclasses as dc

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource, VectorLogSink

from softarm_drake.controllers.mpc import log_solve_times, logged_solve_times
from softarm_drake.finger.scenario import FingerScenario
from softarm_drake.finger.systems import FingerActuatorPlant, NoisySensor, SolenoidValvePair


def add_finger_station(
    builder: DiagramBuilder, *, scenario: FingerScenario, seed: int = 0, duration_s: float = 600.0
):
    """Add the station's systems to ``builder``; returns a dict of the
    systems and the (system, port) pairs of the exported ports."""
    tick = scenario.pwm.tick_s
    valves = builder.AddNamedSystem(
        "solenoid_valves",
        SolenoidValvePair(loop=scenario.pwm, max_pressure_pa=scenario.plant.max_pressure_pa),
    )
    plant = builder.AddNamedSystem("finger", FingerActuatorPlant(params=scenario.plant, time_step=tick))
    p_sensor = builder.AddNamedSystem(
        "pressure_sensor",
        NoisySensor(
            sigma=scenario.pwm.sensor_noise_pa, period_s=tick, seed=seed + 1000, duration_s=duration_s
        ),
    )
    d_sensor = builder.AddNamedSystem(
        "deformation_sensor",
        NoisySensor(sigma=scenario.sensor.noise_m, period_s=tick, seed=seed, duration_s=duration_s),
    )
    builder.Connect(valves.GetOutputPort("valve_state"), plant.GetInputPort("valve_state"))
    builder.Connect(plant.GetOutputPort("chamber_pressure"), p_sensor.get_input_port())
    builder.Connect(p_sensor.get_output_port(), valves.GetInputPort("pressure_sensor"))
    builder.Connect(plant.GetOutputPort("deformation"), d_sensor.get_input_port())
    return {
        "valves": valves,
        "plant": plant,
        "pressure_setpoint": valves.GetInputPort("pressure_setpoint"),
        "deformation_measurement": d_sensor.get_output_port(),
        "deformation": plant.GetOutputPort("deformation"),
        "chamber_pressure": plant.GetOutputPort("chamber_pressure"),
        "valve_state": valves.GetOutputPort("valve_state"),
    }


def setpoint_sequence(scenario: FingerScenario) -> tuple[np.ndarray, np.ndarray]:
    """(breakpoints (n+1,), levels (n,)): the identification experiment's
    random multilevel set-point (``docs/identification.md``), reproducible from its seed."""
    e = scenario.identification
    rng = np.random.default_rng(e.seed)
    times, levels = [0.0], []
    while times[-1] < e.duration_s:
        levels.append(rng.uniform(e.min_pressure_pa, e.max_pressure_pa))
        times.append(times[-1] + rng.uniform(e.min_hold_s, e.max_hold_s))
    times[-1] = max(times[-1], e.duration_s)
    return np.array(times), np.array(levels)


@dc.dataclass
class IdentificationData:
    t: np.ndarray  # s
    u: np.ndarray  # pressure set-point, Pa
    y: np.ndarray  # measured deformation, m
    y_true: np.ndarray
    pressure: np.ndarray


def generate_identification_data(scenario: FingerScenario) -> IdentificationData:
    """Run the identification experiment through the finger Diagram."""
    from pydrake.trajectories import PiecewisePolynomial

    e = scenario.identification
    builder = DiagramBuilder()
    st = add_finger_station(builder, scenario=scenario, seed=e.seed, duration_s=e.duration_s + 1.0)
    times, levels = setpoint_sequence(scenario)
    traj = PiecewisePolynomial.ZeroOrderHold(times, np.r_[levels, levels[-1]].reshape(1, -1))
    src = builder.AddNamedSystem("setpoint_sequence", TrajectorySource(traj))
    builder.Connect(src.get_output_port(), st["pressure_setpoint"])
    logs = {}
    for name, port in (
        ("u", src.get_output_port()),
        ("y", st["deformation_measurement"]),
        ("y_true", st["deformation"]),
        ("pressure", st["chamber_pressure"]),
    ):
        sink = builder.AddNamedSystem(f"log_{name}", VectorLogSink(1, e.sample_period_s))
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    sim.AdvanceTo(e.duration_s)
    ctx = sim.get_context()
    out = {}
    for name, sink in logs.items():
        log = sink.GetLog(sink.GetMyContextFromRoot(ctx))
        out[name] = log.data()[0].copy()
        t = log.sample_times().copy()
    n = int(round(e.duration_s / e.sample_period_s))
    return IdentificationData(t=t[:n], **{k: v[:n] for k, v in out.items()})


@dc.dataclass
class ClosedLoopRun:
    t: np.ndarray
    reference: np.ndarray
    y: np.ndarray  # true deformation (m)
    y_measured: np.ndarray
    u: np.ndarray  # controller command: pressure set-point (Pa)
    pressure: np.ndarray  # chamber pressure (Pa)
    wall_time_s: float
    solve_times_s: list = dc.field(default_factory=list)  # an MPC's QP solves (s), logged


def run_closed_loop(
    scenario: FingerScenario, controller, reference_m: float, *, seed: int = 0
) -> ClosedLoopRun:
    """A step of the deformation reference at t = 0 from rest, with
    ``controller`` (a LeafSystem with ports reference, measurement, command)
    driving the station's pressure set-point."""
    import time

    c = scenario.control
    builder = DiagramBuilder()
    st = add_finger_station(builder, scenario=scenario, seed=seed, duration_s=c.duration_s + 1.0)
    ctrl = builder.AddNamedSystem("controller", controller)
    ref = builder.AddNamedSystem("reference", ConstantVectorSource([reference_m]))
    builder.Connect(ref.get_output_port(), ctrl.GetInputPort("reference"))
    builder.Connect(st["deformation_measurement"], ctrl.GetInputPort("measurement"))
    builder.Connect(ctrl.GetOutputPort("command"), st["pressure_setpoint"])
    period = c.sample_time_s
    logs = {}
    for name, port in (
        ("y", st["deformation"]),
        ("y_measured", st["deformation_measurement"]),
        ("u", ctrl.GetOutputPort("command")),
        ("pressure", st["chamber_pressure"]),
    ):
        sink = builder.AddNamedSystem(f"log_{name}", VectorLogSink(1, period))
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink
    solve_log = log_solve_times(builder, ctrl)
    diagram = builder.Build()
    sim = Simulator(diagram)
    t0 = time.perf_counter()
    sim.Initialize()
    sim.AdvanceTo(c.duration_s)
    wall = time.perf_counter() - t0
    ctx = sim.get_context()
    out = {}
    for name, sink in logs.items():
        log = sink.GetLog(sink.GetMyContextFromRoot(ctx))
        out[name] = log.data()[0].copy()
        t = log.sample_times().copy()
    return ClosedLoopRun(
        t=t,
        reference=np.full_like(t, reference_m),
        wall_time_s=wall,
        solve_times_s=logged_solve_times(solve_log, ctx),
        **out,
    )
