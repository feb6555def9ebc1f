"""Drake semantics of the run: a trial is a Simulator run, and all run data
lives in the Context (``docs/architecture.md``, *The trial runner*).

- ``Simulator(diagram).Initialize(); AdvanceTo(T)`` on a built Diagram runs
  trial 1 exactly as the trial runner does;
- the side-effect-free queries (output and update evaluations) change
  nothing, however often they are called;
- two Simulators on two Contexts of one Diagram do not disturb each other.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from softarm_drake.config.scenario import layer_scenario, load_scenario
from softarm_drake.simulation.diagram import build_diagram
from softarm_drake.simulation.trials import read_log, run_trials
from tests.conftest import DIAGRAMS

SHORT = "task: {trials: 2, trial_duration_s: 6.0}\n"


def _logs(ad, root) -> dict:
    return {name: read_log(logger, root)[1] for name, logger in ad.loggers.items()}


def test_a_plain_simulator_run_is_trial_one_of_the_control_test():
    """All that hardware_sim's run() does: the arm homes in its
    initialization events, nothing is called outside the Simulator."""
    scenario = load_scenario(DIAGRAMS / "paper_control_test.yaml")
    ad = build_diagram(scenario)
    sim = Simulator(ad.diagram)
    sim.Initialize()
    sim.AdvanceTo(scenario.task.trial_duration_s)
    plain = _logs(ad, sim.get_context())
    one = layer_scenario(scenario, "task: {trials: 1}")
    ad2 = build_diagram(one)
    sim2 = Simulator(ad2.diagram)
    run_trials(ad2, one, simulator=sim2)
    runner = _logs(ad2, sim2.get_context())
    for name in plain:
        np.testing.assert_array_equal(plain[name], runner[name], err_msg=name)
    # and the arm did start from home: the measured tip near the start, not at the rest pose
    first_valid = plain["measured_tip_log"][np.isfinite(plain["measured_tip_log"][:, 2])][0]
    np.testing.assert_allclose(first_valid, scenario.task.start_m, atol=2e-3)


def test_set_trial_then_initialize_keeps_the_learning_memory_and_rehomes():
    scenario = layer_scenario(load_scenario(DIAGRAMS / "paper_control_test.yaml"), SHORT)
    ad = build_diagram(scenario)
    sim = Simulator(ad.diagram)
    ctx = sim.get_mutable_context()
    ctrl_ctx = ad.controller.GetMyContextFromRoot(ctx)
    sim.Initialize()
    sim.AdvanceTo(scenario.task.trial_duration_s)
    memory = ad.controller.memory(ctrl_ctx).copy()
    assert np.any(memory != 0)  # trial 1 learnt
    ctx.SetTime(0.0)
    ad.set_trial(ctx, 2)
    assert all(len(read_log(lg, ctx)[0]) == 0 for lg in ad.loggers.values())
    sim.Initialize()
    np.testing.assert_array_equal(ad.controller.memory(ctrl_ctx), memory)
    arm = ad.station.arm
    tip = arm.GetOutputPort("tip_position").Eval(arm.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(tip, scenario.task.start_m, atol=1e-6)


def test_two_simulators_on_two_contexts_of_one_diagram_do_not_disturb_each_other():
    scenario = layer_scenario(load_scenario(DIAGRAMS / "paper_control_test.yaml"), SHORT)
    ad = build_diagram(scenario)
    a, b = Simulator(ad.diagram), Simulator(ad.diagram)
    a.Initialize()
    a.AdvanceTo(3.0)
    seen = _logs(ad, a.get_context())
    memory_a = ad.controller.memory(ad.controller.GetMyContextFromRoot(a.get_context())).copy()
    b.Initialize()
    b.AdvanceTo(6.0)
    for name, values in _logs(ad, a.get_context()).items():
        np.testing.assert_array_equal(values, seen[name], err_msg=name)
    np.testing.assert_array_equal(
        ad.controller.memory(ad.controller.GetMyContextFromRoot(a.get_context())), memory_a
    )
    a.AdvanceTo(6.0)  # A goes on as if B had never run
    for name, values in _logs(ad, a.get_context()).items():
        np.testing.assert_array_equal(values, _logs(ad, b.get_context())[name], err_msg=name)


def test_repeated_update_queries_change_nothing():
    """EvalUniquePeriodicDiscreteUpdate is a query: called three times on an
    unchanged Context it gives the same update and leaves the Context as it
    was (the camera's frames, the controller's memory and records)."""
    scenario = load_scenario(DIAGRAMS / "paper_control_test.yaml")
    ad = build_diagram(scenario)
    sim = Simulator(ad.diagram)
    sim.Initialize()
    sim.AdvanceTo(2.0)
    ctx = sim.get_context()
    before = ctx.Clone()
    for system in (ad.station.camera, ad.controller):
        sub = system.GetMyContextFromRoot(ctx)
        first = system.EvalUniquePeriodicDiscreteUpdate(sub).get_value().copy()
        for _ in range(2):
            np.testing.assert_array_equal(system.EvalUniquePeriodicDiscreteUpdate(sub).get_value(), first)
    now, then = ctx.get_discrete_state(), before.get_discrete_state()
    for group in range(now.num_groups()):
        np.testing.assert_array_equal(now.get_vector(group).value(), then.get_vector(group).value())


@pytest.mark.slow
def test_the_tracker_keeps_what_it_did_in_the_context():
    """The rendered camera's per-frame records are Context state: a
    detection query repeated on an unchanged Context adds none, a second
    Simulator on another Context does not touch the first's, and a new
    trial's initialization clears them."""
    scenario = layer_scenario(
        load_scenario(DIAGRAMS / "paper_control_test_rendered.yaml"), "task: {trial_duration_s: 2.0}"
    )
    ad = build_diagram(scenario)
    tracker = ad.station.camera
    a, b = Simulator(ad.diagram), Simulator(ad.diagram)
    a.Initialize()
    a.AdvanceTo(1.0)
    ta = tracker.GetMyContextFromRoot(a.get_context())
    records = tracker.tracker_log(ta).records
    assert len(records) == 5 and all(r.valid for r in records)  # 5 Hz from t = 0
    for _ in range(3):
        tracker.detect(ta, tracker.frame_count(ta), a.get_context().get_time())
    assert tracker.tracker_log(ta).records == records
    b.Initialize()
    b.AdvanceTo(0.5)
    assert len(tracker.tracker_log(tracker.GetMyContextFromRoot(b.get_context())).records) == 3
    assert tracker.tracker_log(ta).records == records
    a.get_mutable_context().SetTime(0.0)
    ad.set_trial(a.get_mutable_context(), 2)
    a.Initialize()
    assert tracker.tracker_log(ta).records == ()
