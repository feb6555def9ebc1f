"""Closed loops for controller comparisons: a controller LeafSystem (ports
``reference``, ``measurement``, ``command``) against a linear plant in a
Drake Diagram, and the controller systems built from settings."""

import dataclasses as dc
import time

import control as ct
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LinearSystem, VectorLogSink

from softarm_drake.controllers import fractional as fr
from softarm_drake.controllers.lti import LtiController, discretize
from softarm_drake.controllers.mpc import MpcController, log_solve_times, logged_solve_times, strictly_proper
from softarm_drake.controllers.settings import FopidGains, MpcParams, OustaloupParams


@dc.dataclass
class LoopRun:
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    wall_time_s: float
    solve_times_s: list = dc.field(default_factory=list)


def run_linear_plant(
    plant: ct.StateSpace, controller, reference: float, duration_s: float, log_period_s: float
):
    """Step ``reference`` at t = 0 into ``controller`` driving the linear
    ``plant`` (continuous, or discrete at its own ``dt``), from rest."""
    plant = ct.ss(plant)
    builder = DiagramBuilder()
    period = float(plant.dt) if plant.isdtime(strict=True) else 0.0
    sys = builder.AddNamedSystem(
        "plant",
        LinearSystem(
            np.asarray(plant.A), np.asarray(plant.B), np.asarray(plant.C), np.asarray(plant.D), period
        ),
    )
    ctrl = builder.AddNamedSystem("controller", controller)
    ref = builder.AddNamedSystem("reference", ConstantVectorSource([reference]))
    builder.Connect(ref.get_output_port(), ctrl.GetInputPort("reference"))
    builder.Connect(sys.get_output_port(), ctrl.GetInputPort("measurement"))
    builder.Connect(ctrl.GetOutputPort("command"), sys.get_input_port())
    logs = {}
    for name, port in (("y", sys.get_output_port()), ("u", ctrl.GetOutputPort("command"))):
        sink = builder.AddNamedSystem(f"log_{name}", VectorLogSink(1, log_period_s))
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink
    solve_log = log_solve_times(builder, ctrl)
    diagram = builder.Build()
    sim = Simulator(diagram)
    if period == 0.0:
        sim.get_mutable_integrator().set_target_accuracy(1e-8)
    t0 = time.perf_counter()
    sim.Initialize()
    sim.AdvanceTo(duration_s)
    wall = time.perf_counter() - t0
    ctx = sim.get_context()
    out = {}
    for name, sink in logs.items():
        log = sink.GetLog(sink.GetMyContextFromRoot(ctx))
        out[name] = log.data()[0].copy()
        t = log.sample_times().copy()
    return LoopRun(t=t, wall_time_s=wall, solve_times_s=logged_solve_times(solve_log, ctx), **out)


def pid_system(gains: dict, n_filter: float, dt: float, u_min: float, u_max: float) -> LtiController:
    c = fr.pid_tf(gains["kp"], gains["ki"], gains["kd"], n_filter)
    return LtiController(law=discretize(ct.ss(c), dt), u_min=u_min, u_max=u_max)


def fopid_system(gains: dict, band: OustaloupParams, dt: float, u_min: float, u_max: float) -> LtiController:
    g = FopidGains(gains["kp"], gains["ki"], gains["kd"], gains["lam"], gains["mu"])
    return LtiController(law=discretize(fr.fopid_ss(g, band), dt), u_min=u_min, u_max=u_max)


def mpc_system(model_d: ct.StateSpace, params: MpcParams) -> MpcController:
    """MPC on a discrete model (made strictly proper if it has feedthrough)."""
    model_d = ct.ss(model_d)
    a, b, c = strictly_proper(model_d.A, model_d.B, model_d.C, model_d.D)
    return MpcController(a=a, b=b, c=c, dt=float(model_d.dt), params=params)
