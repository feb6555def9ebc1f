"""The Diagram: named systems and ports, the station interface, one source of
truth (Drake == batch), and learning memory as Drake state."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import LeafSystem

from softarm_drake.arm.params import derive_model
from softarm_drake.config.scenario import Scenario
from softarm_drake.signals import STATION_INPUTS, STATION_OUTPUTS
from softarm_drake.simulation.batch import StationModel, run_batch
from softarm_drake.simulation.diagram import build_diagram
from softarm_drake.simulation.trials import run_trials
from softarm_drake.timeline import make_timeline
from softarm_drake.valves.proportional import pressure_resolution


def short_scenario(trials=3, duration=12.0, accuracy=None, **sim):
    s = Scenario()
    config = s.simulator_config
    if accuracy is not None:
        config = SimulatorConfig(integration_scheme=config.integration_scheme, accuracy=accuracy)
    return dc.replace(
        s,
        task=dc.replace(s.task, trials=trials, trial_duration_s=duration),
        simulation=dc.replace(s.simulation, **sim),
        simulator_config=config,
    )


def test_every_system_and_port_is_named():
    ad = build_diagram(Scenario())
    names = {s.get_name() for s in ad.diagram.GetSystems()}
    assert {"station", "controller", "target"} <= names
    station_names = {s.get_name() for s in ad.station.diagram.GetSystems()}
    assert {"arm", "valves", "camera", "scene_graph", "arm_geometry"} <= station_names
    for system in list(ad.diagram.GetSystems()) + list(ad.station.diagram.GetSystems()):
        assert system.get_name() and not system.get_name().startswith("drake/")
        for i in range(system.num_input_ports()):
            assert not system.get_input_port(i).get_name().startswith("u")
        for i in range(system.num_output_ports()):
            assert not system.get_output_port(i).get_name().startswith("y")


def test_station_exports_exactly_the_interface():
    ad = build_diagram(Scenario())
    st = ad.station.diagram
    inputs = {
        st.get_input_port(i).get_name(): st.get_input_port(i).size() for i in range(st.num_input_ports())
    }
    outputs = {
        st.get_output_port(i).get_name(): st.get_output_port(i).size() for i in range(st.num_output_ports())
    }
    assert inputs == STATION_INPUTS
    assert outputs == STATION_OUTPUTS


def test_drake_diagram_and_batch_simulator_agree():
    """``docs/knowledge.md``: same task through both; tolerance stated as 0.5 mm, achieved
    to rounding because both run the same functions on the same timeline."""
    sc = short_scenario(trials=3, duration=12.0)
    result = run_trials(build_diagram(sc), sc)
    c = dc.replace(sc.controller, output_resolution_pa=pressure_resolution(sc.valves))
    tl = make_timeline(0.025, sc.camera, c.period_s, c.offset_s, sc.simulation.log_period_s)
    sm = StationModel(derive_model(sc.arm), sc.valves, sc.camera, c, tl, seed=sc.simulation.seed)
    batch = run_batch(sm, sc.task.start_m, sc.task.target_m, 3, 12.0, keep_trials=(1, 2, 3))
    for k in (1, 2, 3):
        diff = np.abs(batch.logs[k].tip[0] - result.trials[k - 1].true_tip)
        assert diff.max() < 0.5e-3
        assert diff.max() < 1e-9  # in practice identical
    np.testing.assert_allclose(batch.memory[0], result.trials[-1].memory, atol=1e-6)


def test_learning_memory_is_drake_state_and_survives_trials():
    sc = short_scenario(trials=2, duration=8.0)
    ad = build_diagram(sc)
    sim = Simulator(ad.diagram)
    result = run_trials(ad, sc, simulator=sim)
    ctx = ad.controller.GetMyContextFromRoot(sim.get_context())
    assert ad.controller.learned_trials(ctx) == 2
    assert np.abs(ad.controller.memory(ctx)).max() > 1e3
    fresh = ad.diagram.CreateDefaultContext()
    fresh_ctrl = ad.controller.GetMyContextFromRoot(fresh)
    assert ad.controller.learned_trials(fresh_ctrl) == 0
    assert np.all(ad.controller.memory(fresh_ctrl) == 0)
    # trial 1 ran with an empty memory: its outputs are exactly those of PID alone
    pid = dc.replace(sc, controller=dc.replace(sc.controller, ilc=dc.replace(sc.controller.ilc, law="none")))
    alone = run_trials(build_diagram(pid), dc.replace(pid, task=dc.replace(pid.task, trials=1)))
    np.testing.assert_array_equal(result.trials[0].records, alone.trials[0].records)
    assert not np.array_equal(
        result.trials[1].records[:, 3:], alone.trials[0].records[:, 3:]
    )  # trial 2 learnt


@pytest.mark.slow
def test_continuous_plant_agrees_with_the_discrete_one():
    """Open loop (a command profile into the station): the fixed-step RK4
    plant equals the error-controlled continuous one delayed by half a tick
    (the valves sample the command at the half-ticks), to 0.1 mm."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from softarm_drake.stations.sim import MakeSimStation

    times = [0.0, 2.0, 2.0 + 1e-9, 6.0]
    hold = [[9e3, 14e3, 12e3, 0, 0], [6e3, 5e3, 2e3, 0, 0]]
    cmd = np.array([hold[0], hold[0], hold[1], hold[1]])
    logs = []
    for h, log_period in ((0.025, 0.05), (0.0, 0.005)):
        sc = short_scenario(time_step_s=h, accuracy=1e-7, log_period_s=log_period)
        builder = DiagramBuilder()
        st = MakeSimStation(sc)
        station = builder.AddSystem(st.diagram)
        src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, cmd.T)))
        builder.Connect(src.get_output_port(), station.GetInputPort("pressure_command"))
        sim = Simulator(builder.Build())
        ApplySimulatorConfig(sc.simulator_config, sim)
        sim.AdvanceTo(6.0)
        truth = st.ground_truth(sim.get_context())
        logs.append((truth.t, truth["true_tip"]))
    (t_d, x_d), (t_c, x_c) = logs
    shifted = np.stack([np.interp(t_d - 0.0125, t_c, x_c[:, i]) for i in range(3)], axis=1)
    assert np.abs(x_d - shifted).max() < 0.1e-3
    assert np.abs(x_d[-1] - x_c[-1]).max() < 0.1e-3


@pytest.mark.parametrize("bad", [0.03, 0.07])
def test_events_must_sit_on_the_plant_grid(bad):
    sc = Scenario()
    with pytest.raises(ValueError, match="not a multiple"):
        make_timeline(0.025, sc.camera, 0.2, bad, 0.05)


class FrameTamperer(LeafSystem):
    """Between the station and the controller: just before control update k
    (at 0.05 + 0.2 k) it takes the camera's frame, and for k in ``frames``
    shows instead the previous frame again (``repeat``: the same capture
    time) or a lost frame (``lost``: no position, not valid, a new time)."""

    PORTS = (("tip_measurement", slice(0, 3)), ("tip_valid", slice(3, 4)), ("tip_timestamp", slice(4, 5)))

    def __init__(self, frames, mode):
        super().__init__()
        self._frames, self._mode = set(frames), mode
        self._inputs = [
            self.DeclareVectorInputPort(f"{name}_in", sl.stop - sl.start) for name, sl in self.PORTS
        ]
        self._shown = self.DeclareDiscreteState(np.r_[np.full(3, np.nan), 0.0, -np.inf])
        self.DeclarePeriodicDiscreteUpdateEvent(0.2, 0.025, self._take)
        for name, sl in self.PORTS:
            self.DeclareVectorOutputPort(
                name,
                sl.stop - sl.start,
                lambda c, o, sl=sl: o.SetFromVector(c.get_discrete_state(self._shown).get_value()[sl]),
            )

    def _take(self, context, state):
        shown = np.concatenate([port.Eval(context) for port in self._inputs])
        if int(round((context.get_time() - 0.025) / 0.2)) in self._frames:
            if self._mode == "repeat":
                shown = context.get_discrete_state(self._shown).get_value().copy()
            else:
                shown[:3], shown[3] = np.nan, 0.0
        state.get_mutable_vector(self._shown).SetFromVector(shown)


def _run_with(tamper_frames, mode):
    from pydrake.systems.framework import DiagramBuilder

    from softarm_drake.controllers.target import TargetSource
    from softarm_drake.simulation.diagram import make_controller
    from softarm_drake.stations.sim import MakeSimStation

    sc = short_scenario(trials=1, duration=8.0)
    builder = DiagramBuilder()
    station = MakeSimStation(sc)
    st = builder.AddSystem(station.diagram)
    ctrl = builder.AddSystem(make_controller(sc, station))
    target = builder.AddSystem(TargetSource(target_m=sc.task.target_m))
    tam = builder.AddSystem(FrameTamperer(tamper_frames, mode))
    for name, _ in FrameTamperer.PORTS:
        builder.Connect(st.GetOutputPort(name), tam.GetInputPort(f"{name}_in"))
        builder.Connect(tam.GetOutputPort(name), ctrl.GetInputPort(name))
    builder.Connect(target.get_output_port(), ctrl.GetInputPort("target"))
    builder.Connect(ctrl.GetOutputPort("pressure_command"), st.GetInputPort("pressure_command"))
    sim = Simulator(builder.Build())
    sim.Initialize()  # the station homes the arm in its initialization events
    sim.AdvanceTo(8.0)
    return ctrl.records(ctrl.GetMyContextFromRoot(sim.get_context()))


def test_a_camera_that_repeats_frames_gives_what_lost_frames_give():
    """Fresh frames only, in the Drake Diagram: a frame repeated (same
    capture time) is no frame, exactly as a lost one; without the rule the
    paper's accumulating law would take the repeated error twice."""
    frames = {5, 6, 12, 20}
    repeated, lost = _run_with(frames, "repeat"), _run_with(frames, "lost")
    np.testing.assert_array_equal(repeated, lost)
    assert np.all(np.isnan(repeated[sorted(frames), 0]))  # no error recorded for those updates
    untouched = _run_with(set(), "repeat")
    assert not np.array_equal(untouched[:, 3:], repeated[:, 3:])  # the frames mattered
