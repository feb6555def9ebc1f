"""The finger actuator rig, the controller comparisons (paper, finger,
identified, arm) and the arm's alternative controllers under faults
(``docs/identification.md``)."""

import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from softarm_drake.finger import model as fm
from softarm_drake.finger.scenario import load_finger_scenario
from softarm_drake.finger.station import add_finger_station

from .conftest import DIAGRAMS, run_module

METRICS = ("ISE", "IAE", "ITAE", "RMSE", "rise_time_s", "settling_time_s", "overshoot_percent")


# --- the finger rig's physics ----------------------------------------------------


def test_static_map_goes_through_the_fea_points():
    for p, d in fm.FEA_POINTS:
        assert fm.static_deformation(p) == pytest.approx(d, abs=1e-6)
    assert fm.static_deformation(-5e3) == 0.0
    p = np.linspace(1e3, 29e3, 20)
    assert fm.pressure_for_deformation(fm.static_deformation(p)) == pytest.approx(p, rel=1e-9)


def _hold(setpoint_pa, duration_s=3.0):
    scenario = load_finger_scenario(DIAGRAMS / "finger_actuator.yaml")
    builder = DiagramBuilder()
    st = add_finger_station(builder, scenario=scenario, duration_s=duration_s + 1)
    src = builder.AddNamedSystem("setpoint", ConstantVectorSource([setpoint_pa]))
    builder.Connect(src.get_output_port(), st["pressure_setpoint"])
    logs = {}
    for name in ("deformation", "chamber_pressure", "valve_state"):
        port = st[name]
        logs[name] = builder.AddNamedSystem(f"log_{name}", VectorLogSink(port.size(), 0.01))
        builder.Connect(port, logs[name].get_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(duration_s)
    ctx = sim.get_context()
    return {k: v.FindLog(ctx).data() for k, v in logs.items()}, scenario


def test_pwm_loop_holds_the_set_point_and_the_finger_reaches_its_static_shape():
    logs, scenario = _hold(10e3)
    p = logs["chamber_pressure"][0]
    d = logs["deformation"][0]
    tail = slice(-100, None)  # the last second
    # within the PWM loop's dead band plus its ripple
    assert np.mean(p[tail]) == pytest.approx(10e3, abs=scenario.pwm.dead_band_pa + 300)
    assert np.mean(d[tail]) == pytest.approx(fm.static_deformation(np.mean(p[tail])), rel=0.02)
    valves = logs["valve_state"]
    assert set(np.unique(valves)) <= {0.0, 1.0}
    assert not np.any(valves[0] * valves[1])  # never inflate and exhaust at once
    assert np.all(p >= 0) and np.all(p <= scenario.plant.supply_pressure_pa)


def test_nan_set_point_exhausts_the_chamber():
    logs, _ = _hold(float("nan"), duration_s=1.0)
    assert np.all(logs["valve_state"][0] == 0)  # the inflate valve never opens
    assert np.all(logs["chamber_pressure"][0] <= 1.0)


# --- comparisons -------------------------------------------------------------------


def _table(out):
    s = json.loads((out / "compare.json").read_text())
    return s, {r["name"]: r for r in s["controllers"]}


@pytest.mark.slow
def test_compare_paper_prints_both_tables_and_says_why_they_differ(tmp_path):
    out = tmp_path / "paper"
    p = run_module("softarm_drake.compare_controllers", "--plant", "paper", "--out", out, timeout=300)
    assert p.returncode == 0, p.stderr
    s, rows = _table(out)
    assert s["plant"] == "paper" and set(rows) == {"pid", "fopid", "mpc"}
    for r in rows.values():
        assert all(r[k] is not None for k in METRICS), r  # a full table
        assert r["ITAE"] >= 0
    # G's imaginary-axis zeros attract two closed-loop poles: marginal, said so
    assert {rows[n]["closed_loop_stability"] for n in ("pid", "fopid")} == {"marginal"}
    assert any("marginally stable" in d for d in s["differences"])
    md = (out / "compare.md").read_text()
    assert "The paper's tables" in md and "Where and why ours differ" in md
    assert "71.59" in md  # the paper's MPC overshoot, printed beside ours
    assert len(s["differences"]) >= 3 and "ITAE is negative" in s["differences"][0]
    # the MPC, 1 ms with warm-started OSQP: solve times are reported (their
    # speed is a benchmark's figure, benchmarks/bench_control.py, not a test's)
    assert rows["mpc"]["mpc_solve_time_median_s"] > 0
    assert rows["mpc"]["mpc_solve_time_p99_s"] >= rows["mpc"]["mpc_solve_time_median_s"]
    for png in s["plots"]:
        assert (out / png).stat().st_size > 10_000


#: a shorter identification experiment (time), layered over the finger scenario
SHORT_FINGER = "{identification: {duration_s: 60.0}}"


@pytest.mark.slow
def test_compare_finger_full_table_with_constraints_kept(tmp_path):
    out = tmp_path / "finger"
    p = run_module(
        "softarm_drake.compare_controllers",
        "--plant",
        "finger",
        "--scenario-text",
        SHORT_FINGER,
        "--out",
        out,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    s, rows = _table(out)
    assert set(rows) == {"pid", "fopid", "mpc"}
    scenario = load_finger_scenario(DIAGRAMS / "finger_actuator.yaml", SHORT_FINGER)
    for name, r in rows.items():
        assert all(r[k] is not None for k in METRICS), (name, r)  # each one settles
        assert r["settling_time_s"] < scenario.control.duration_s
        # the command stays within the actuator's range (anti-windup, MPC's u bounds)
        assert 0.0 <= r["min_command_pa"] and r["max_command_pa"] <= scenario.plant.max_pressure_pa + 1e-6
    for name in ("pid", "fopid"):
        assert rows[name]["loop_margins"]["closed_loop_stable"]  # on the design model
        assert rows[name]["tuning_time_s"] > 0
    assert s["design_model"]["fit_percent"] > 80
    assert rows["mpc"]["mpc_solve_time_median_s"] > 0


@pytest.mark.slow
def test_compare_identified_model(tmp_path):
    """A hand-written sysid.json (first order, 10 ms) is the plant."""
    a, b, dt = 0.95, 0.05 * 1e-5, 0.01  # DC gain 1e-5 m/Pa
    tau = -dt / np.log(a)
    model = {
        "method": "oe",
        "fit_percent": 95.0,
        "discrete": {"num": [b], "den": [1.0, -a], "dt": dt},
        "continuous": {"num": [1e-5 / tau], "den": [1.0, 1.0 / tau], "delay_s": 0.0},
    }
    path = tmp_path / "sysid.json"
    path.write_text(json.dumps({"methods": [model], "best": "oe"}))
    out = tmp_path / "identified"
    p = run_module(
        "softarm_drake.compare_controllers",
        "--plant",
        "identified",
        "--model",
        path,
        "--duration",
        "3",
        "--out",
        out,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    s, rows = _table(out)
    assert s["reference_m"] == pytest.approx(1e-5 * 10e3)
    for name, r in rows.items():
        assert all(r[k] is not None for k in METRICS), (name, r)
        assert r["settling_time_s"] < 3.0


@pytest.mark.parametrize(
    "args, message",
    [
        (["--plant", "identified", "--model", "/nonexistent/sysid.json"], "identified model not found"),
        (["--plant", "finger", "--reference", "90000"], "--reference must be a pressure"),
        (["--plant", "paper", "--reference", "nan"], "--reference must be a finite"),
        (["--plant", "paper", "--duration", "-1"], "--duration must be > 0"),
    ],
)
@pytest.mark.slow
def test_compare_bad_input_exits_2(tmp_path, args, message):
    out = tmp_path / "out"
    p = run_module("softarm_drake.compare_controllers", *args, "--out", out, timeout=300)
    assert p.returncode == 2, p.stderr
    assert message in p.stderr
    assert not out.exists()


def test_unstable_identified_model_is_refused(tmp_path):
    path = tmp_path / "sysid.json"
    m = {
        "method": "arx",
        "fit_percent": 50.0,
        "discrete": {"num": [0.1], "den": [1.0, -1.2], "dt": 0.01},
        "continuous": {"num": [1.0], "den": [1.0, -18.0]},
    }
    path.write_text(json.dumps({"methods": [m], "best": "arx"}))
    p = run_module(
        "softarm_drake.compare_controllers", "--plant", "identified", "--model", path, "--out", tmp_path / "o"
    )
    assert p.returncode == 2 and "unstable" in p.stderr


# --- the arm with FOPID and MPC ----------------------------------------------------


@pytest.mark.parametrize("kind", ["fopid", "mpc"])
@pytest.mark.slow
def test_arm_controller_runs_the_control_test(tmp_path, kind):
    out = tmp_path / kind
    p = run_module(
        "softarm_drake.simulate",
        "--scenario",
        DIAGRAMS / f"arm_{kind}.yaml",
        "--trials",
        "1",
        "--out",
        out,
        "--quiet",
    )
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["controller_kind"] == kind
    trial = s["trials"][0]
    # the tuned loop reaches the paper's target on every axis, faster than PID+ILC's trial 1
    assert all(t is not None and t < 8.0 for t in trial["reach_time_s"]), trial
    assert all(abs(e) <= 0.002 for e in trial["final_error_m"])
    assert max(trial["max_pressure_pa"]) <= s["pressure_limit_pa"] + 1e-6
    assert not trial["vented"]


@pytest.mark.parametrize("kind", ["fopid", "mpc"])
def test_arm_controller_vents_on_camera_dropout(tmp_path, kind):
    """``docs/architecture.md`` holds whatever the controller: the dropout scenario's fault
    with the FOPID or MPC law."""
    # the controller scenario with the dropout scenario layered over it (its camera, controller, task)
    dropout = (DIAGRAMS / "camera_dropout.yaml").read_text()
    out = tmp_path / "fault"
    p = run_module(
        "softarm_drake.simulate",
        "--scenario",
        f"arm_{kind}",
        "--scenario-text",
        dropout,
        "--out",
        out,
        "--quiet",
    )
    assert p.returncode == 3, p.stderr
    s = json.loads((out / "summary.json").read_text())
    trial = s["trials"][0]
    assert trial["vented"] and "no valid tip measurement" in trial["vent_reason"]


def test_identified_design_skips_hammerstein_and_failed_models(tmp_path):
    """compare_controllers designs on linear models: ``best_linear``, never a
    Hammerstein model (its B/F has unit gain behind a map) or a failed one."""
    from softarm_drake.comparison.designs import load_sysid
    from softarm_drake.errors import InputError

    def entry(method, **extra):
        return {
            "method": method,
            "fit_percent": 90.0,
            "discrete": {"num": [0.05], "den": [1.0, -0.95], "dt": 0.01},
            "continuous": {"num": [5.1], "den": [1.0, 5.1], "delay_s": 0.0},
            **extra,
        }

    data = {
        "methods": [
            entry("oe", status="ok"),
            entry("bj", status="failed", failure_reason="degenerate F"),
            entry("hammerstein", status="ok", input_nonlinearity={"kind": "piecewise_linear"}),
        ],
        "best": "hammerstein",
        "best_linear": "oe",
    }
    path = tmp_path / "sysid.json"
    path.write_text(json.dumps(data))
    assert load_sysid(path).method == "oe"
    with pytest.raises(InputError, match="input nonlinearity"):
        load_sysid(path, "hammerstein")
    with pytest.raises(InputError, match="failed"):
        load_sysid(path, "bj")
