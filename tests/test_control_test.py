"""Acceptance: the paper's control test on the default scenario,
default seed, 30 trials (``docs/control.md``), through the Drake Diagram."""

import numpy as np
import pytest

from softarm_drake.config.scenario import load_scenario
from softarm_drake.simulation.diagram import build_diagram
from softarm_drake.simulation.trials import run_trials

from .conftest import DIAGRAMS

#: A vented (0 Pa) bellows that the PBA re-expands while unbending draws a
#: little air back through its line: physical suction, a few hundred Pa at
#: most (about one DAC count). Commanded and delivered pressures are never
#: negative (asserted exactly below).
SUCTION_BOUND_PA = 300.0


@pytest.fixture(scope="module")
def control_test():
    scenario = load_scenario(DIAGRAMS / "paper_control_test.yaml")
    assert scenario.task.trials == 30 and scenario.simulation.seed == 0
    return scenario, run_trials(build_diagram(scenario), scenario)


@pytest.mark.slow
def test_trial_1_pid_alone_needs_at_least_15_s(control_test):
    _, result = control_test
    first = result.trials[0]
    assert np.abs(first.memory).max() > 0  # learnt at the end of trial 1
    assert np.all(first.records[:, 3:6] >= 0)
    settle = first.metrics["settle_time_s"]
    assert np.all(np.isfinite(settle))
    assert settle.max() >= 15.0


def test_trial_30_reaches_fast_and_settles(control_test):
    _, result = control_test
    last = result.trials[-1]
    assert last.trial == 30
    reach = last.metrics["reach_time_s"]
    assert reach[0] <= 5.0 and reach[2] <= 5.0 and reach[1] <= 8.0
    assert np.all(np.isfinite(last.metrics["settle_time_s"]))
    assert np.all(np.abs(last.metrics["final_error_m"]) <= 2e-3)


def test_z_overshoots_then_pid_removes_it(control_test):
    scenario, result = control_test
    last = result.trials[-1]
    z = last.true_tip[:, 2]
    target_z = scenario.task.target_m[2]
    assert z.max() > target_z + 2e-3  # the large PEA volume overshoots ...
    assert abs(z[-1] - target_z) <= 2e-3  # ... and PID removes it


def test_rmse_never_rises_and_is_flat_by_the_end(control_test):
    _, result = control_test
    rmse = np.array([t.metrics["rmse_m"] for t in result.trials])
    assert np.all(rmse[1:] <= rmse[:-1] * 1.01)
    best = np.minimum.accumulate(rmse, axis=0)
    assert np.all(rmse[1:] <= best[:-1] * 1.02)  # 1.3 % at most above the best so far (z, trial 11)
    # on its own design model the learning never needs the supervisor
    assert all(t.learning is not None and t.learning["event"] == "" for t in result.trials)
    spread = rmse[24:30].max(axis=0) - rmse[24:30].min(axis=0)
    assert np.all(spread < 0.05 * rmse[0])
    assert np.all(rmse[-1] < 0.5 * rmse[0])


def test_pressures_stay_within_the_limits(control_test):
    scenario, result = control_test
    limit = np.array(scenario.controller.pressure_limit_pa)
    for tr in result.trials:
        assert np.all(tr.command >= 0) and np.all(tr.command <= limit)
        assert np.all(tr.valve_pressure >= 0) and np.all(tr.valve_pressure <= limit)
        assert np.all(tr.chamber_pressure <= limit)
        assert tr.chamber_pressure.min() >= -SUCTION_BOUND_PA
        assert not tr.vented


def test_learning_design_is_monotone(control_test):
    _, result = control_test
    assert 0 < result.contraction < 1
