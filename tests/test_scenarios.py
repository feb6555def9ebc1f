"""Every scenario file (``diagrams/*.yaml``): a smoke run each, as Drake's
``hardware_sim`` has one per scenario, and a test of the behaviour the file
exists to show (here, or in the test module named in BEHAVIOUR)."""

import dataclasses as dc
import importlib
import json

import numpy as np
import pytest
from scipy.optimize import brentq

from softarm_drake import simulate
from softarm_drake.arm import dynamics
from softarm_drake.arm.params import ArmParams, derive_model
from softarm_drake.config.scenario import Timed, Waypoints, load_scenario
from softarm_drake.errors import InputError

from .conftest import DIAGRAMS

FILES = sorted(p.name for p in DIAGRAMS.glob("*.yaml"))

#: scenario file -> the test that checks what it is for
BEHAVIOUR = {
    "paper_control_test.yaml": "test_control_test.test_trial_30_reaches_fast_and_settles",
    "paper_control_test_db.yaml": "test_knowledge.test_seeded_trial_1_is_as_fast_as_learnt",
    "paper_control_test_paper_law.yaml": (
        "test_scenarios.test_paper_law_saturates_its_memory_and_stops_learning"
    ),
    "paper_control_test_paper_feedforward.yaml": "test_scenarios.test_paper_feedforward_learns_then_grows",
    "pid_only.yaml": "test_scenarios.test_pid_only_repeats_trial_1",
    "on_orbit.yaml": "test_scenarios.test_on_orbit_rest_pose_lacks_exactly_the_gravity_sag",
    "hysteresis.yaml": ("test_scenarios.test_hysteresis_scenario_has_a_loop_in_the_pressure_position_plane"),
    "continuous_plant.yaml": "test_scenarios.test_continuous_plant_scenario_equals_the_discrete_one",
    "camera_dropout.yaml": "test_cli.test_camera_dropout_vents_and_the_summary_says_so",
    "arm_pid.yaml": "test_compare_controllers.test_arm_controller_runs_the_control_test",
    "arm_fopid.yaml": "test_compare_controllers.test_arm_controller_runs_the_control_test",
    "arm_mpc.yaml": "test_compare_controllers.test_arm_controller_runs_the_control_test",
    "paper_obstacle_tracking.yaml": (
        "test_tracking.test_tracking_reaches_the_goal_close_to_the_plan_without_contact"
    ),
    "paper_obstacle_tracking_no_repulsion.yaml": "test_tracking.test_tracking_without_repulsion_completes",
    "paper_obstacle_tracking_paper_pid.yaml": (
        "test_scenarios.test_the_papers_pid_cannot_hold_the_corner_near_the_axes"
    ),
    "paper_obstacle_tracking_paper_pid_no_repulsion.yaml": (
        "test_scenarios.test_the_papers_pid_cannot_hold_the_corner_near_the_axes"
    ),
    "rig.yaml": "test_rig.test_two_processes_reproduce_the_pure_simulation",
    "rig_emulator.yaml": "test_rig.test_two_processes_reproduce_the_pure_simulation",
    "rig_tracking.yaml": "test_rig_tracking.test_tracking_over_lcm_equals_the_pure_simulation",
    "rig_tracking_rendered.yaml": (
        "test_rig_tracking.test_the_rendered_trio_over_lcm_sees_the_obstacle_hide_the_ball"
    ),
    "rig_emulator_rendered.yaml": "test_camera_serve.test_the_rig_loop_closes_through_the_vision",
    "paper_obstacle_tracking_rendered.yaml": (
        "test_rendered_camera.test_tracking_through_three_cameras_around_the_obstacle"
    ),
    "paper_control_test_rendered.yaml": (
        "test_rendered_camera.test_rendered_control_test_meets_the_acceptance_of_the_kinematic_camera"
    ),
    "cosserat_arm.yaml": "test_robust_learning.test_learning_is_safe_on_a_cosserat_rod_arm",
    "rig_emulator_cosserat.yaml": "test_robust_learning.test_learning_is_safe_on_a_cosserat_rod_arm",
    "finger_actuator.yaml": "test_compare_controllers.test_compare_finger_full_table_with_constraints_kept",
}


def test_every_scenario_file_has_a_behaviour_test():
    assert sorted(BEHAVIOUR) == FILES, "add the new scenario file to BEHAVIOUR with the test of what it shows"
    for name in set(BEHAVIOUR.values()):
        module, test = name.split(".")
        assert hasattr(importlib.import_module(f"tests.{module}"), test), name


def run_simulate(tmp_path, *args) -> tuple[int, dict]:
    out = tmp_path / "out"
    code = simulate.main([*map(str, args), "--out", str(out), "--quiet"])
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return code, summary


@pytest.mark.parametrize("name", FILES)
@pytest.mark.slow
def test_every_scenario_file_runs(tmp_path, name):
    """Loads, validates and builds; the simulated ones run a short trial
    through the command (the rig ones need a peer: their Diagram is built
    against an in-memory LCM; the finger one is the identification rig's)."""
    path = DIAGRAMS / name
    if name == "paper_control_test_db.yaml":  # needs a database: a synthetic one
        from .test_knowledge import paper_grid_store

        extra = ["--knowledge", paper_grid_store(tmp_path / "k.kdb")]
    else:
        extra = []
    if name.startswith("finger_"):
        from softarm_drake.finger.scenario import load_finger_scenario
        from softarm_drake.finger.station import generate_identification_data

        s = load_finger_scenario(path)
        s = dc.replace(s, identification=dc.replace(s.identification, duration_s=2.0))
        data = generate_identification_data(s)
        assert len(data.t) > 100 and np.all(np.isfinite(data.y))
        return
    scenario = load_scenario(path)
    if scenario.station == "rig" or name.startswith("rig"):
        from pydrake.lcm import DrakeLcm

        from softarm_drake.simulation.diagram import build_diagram

        ad = build_diagram(dc.replace(scenario, station="rig"), lcm=DrakeLcm("memq://"))
        assert ad.station.kind == "rig"
        return
    if scenario.camera.kind == "rendered":
        from softarm_drake.sensors.rendering import rendering_problem

        if rendering_problem():
            pytest.skip(f"no headless rendering: {rendering_problem()}")
    extra += ["--duration", 2] if scenario.tracking is not None else ["--trials", 1, "--duration", 2]
    code, summary = run_simulate(tmp_path, "--scenario", path, *extra)
    assert code == 0, code  # camera_dropout vents at 9 s, after these 2 s
    assert summary["scenario"] == scenario.name
    assert summary["task"] == ("tracking" if scenario.tracking is not None else "control_test")
    assert summary["performance"]["simulated_time_s"] == pytest.approx(2.0, abs=0.05)


# --- what each file is for ---------------------------------------------------------


def control_test(tmp_path, name, trials, duration=20.0):
    code, summary = run_simulate(
        tmp_path, "--scenario", DIAGRAMS / name, "--trials", trials, "--duration", duration
    )
    assert code == 0
    return np.array([t["rmse_m"] for t in summary["trials"]]), summary


def test_pid_only_repeats_trial_1(tmp_path):
    """No learning: every trial starts from the same home with an empty
    memory, so trials differ only by camera noise (fresh frames each trial)."""
    rmse, summary = control_test(tmp_path, "pid_only.yaml", 3)
    assert summary["ilc_law"] == "none"
    np.testing.assert_allclose(rmse[1:], np.broadcast_to(rmse[0], rmse[1:].shape), rtol=0.02)


def test_paper_law_saturates_its_memory_and_stops_learning(tmp_path):
    """[XU22 eq. 1, 4] taken literally: after trial 1 the clamped memory is a
    constant ramp of P_set per step, so trial 2 rises faster than trial 1
    and later trials repeat trial 2 (learning stops)."""
    rmse, summary = control_test(tmp_path, "paper_control_test_paper_law.yaml", 4)
    assert summary["ilc_law"] == "paper"
    assert np.all(rmse[1] < rmse[0])
    np.testing.assert_allclose(rmse[3], rmse[2], rtol=0.02)
    np.testing.assert_allclose(rmse[2], rmse[1], rtol=0.02)


def test_paper_feedforward_learns_then_grows(tmp_path):
    """Our reading of the paper's prose (a P-type ILC on the feedback
    output): the RMSE falls first, then grows trial over trial, as the paper
    warns ("increase indefinitely")."""
    rmse, summary = control_test(tmp_path, "paper_control_test_paper_feedforward.yaml", 8, duration=30.0)
    assert summary["ilc_law"] == "paper_feedforward"
    z = rmse[:, 2]
    assert z[1] < z[0]  # learns first
    assert z[-1] > 1.2 * z[1:].min()  # then the error grows again


def rest_tip_z(arm: ArmParams) -> float:
    """z of the tip at rest (0 Pa everywhere), through the dynamics."""
    m = derive_model(arm)
    x = dynamics.equilibrium_state(m, [8e3, 0, 3e3, 0, 0])  # start away from rest
    for _ in range(int(40 / 0.025)):
        x = dynamics.step(m, x, np.zeros(5), 0.025)
    return float(dynamics.tip_position(m, x)[2])


def test_on_orbit_rest_pose_lacks_exactly_the_gravity_sag():
    """Without gravity the rest pose is shorter by the gravity sag: each PEA
    stretches by e where its elastic load F_e(e) balances the weight it
    carries (w_e g), solved here independently (scipy brentq on the elastic
    law of docs/model.md); the tip drops by 2 e in the lab."""
    orbit = load_scenario(DIAGRAMS / "on_orbit.yaml").arm
    assert orbit.gravity_m_s2 == 0.0
    lab = dc.replace(orbit, gravity_m_s2=9.81)
    m = derive_model(lab)

    def load(e):
        return m.p_pre * np.tanh(e / m.eps) + e * (m.k_e1 + m.k_e3 * e * e) - m.w_e * 9.81

    sag = brentq(load, 0.0, 0.2, xtol=1e-12)
    z_lab, z_orbit = rest_tip_z(lab), rest_tip_z(orbit)
    assert z_lab == pytest.approx(0.574, abs=1e-3)  # the lab calibration
    assert z_lab - z_orbit == pytest.approx(2 * sag, abs=2e-6)
    assert sag > 5e-5  # a real sag (the fold preload carries most of the weight), not rounding


def pressure_sweep(arm: ArmParams, lo=5e3, hi=15e3, step=500.0, hold_s=8.0, h=0.02):
    """pea pressure stepped lo -> hi -> lo, held ``hold_s`` at each level
    (quasi-static: Bouc-Wen hysteresis is rate-independent, the hold lets the
    gas and the structure settle): (chamber pressure, tip z) at each level."""
    m = derive_model(arm)
    up = np.arange(lo, hi + 1, step)
    levels = np.r_[up, up[::-1][1:]]
    x = dynamics.equilibrium_state(m, [lo, 0, 0, 0, 0])
    p, z = [], []
    for u in levels:
        for _ in range(int(hold_s / h)):
            x = dynamics.step(m, x, np.array([u, 0, 0, 0, 0]), h)
        p.append(x[dynamics.P][0])
        z.append(dynamics.tip_position(m, x)[2])
    return np.array(p), np.array(z)


def loop_area(p, z) -> float:
    """Area enclosed by the closed (p, z) curve (shoelace), Pa m."""
    return 0.5 * abs(np.dot(p, np.roll(z, -1)) - np.dot(z, np.roll(p, -1)))


def test_hysteresis_scenario_has_a_loop_in_the_pressure_position_plane():
    """The file's arm (Bouc-Wen on every mode) traces a loop when the pea
    pressure goes up and down slowly: at the middle pressure the tip is
    lower on the way down than on the way up, by about twice the loop's
    pressure-equivalent over the stiffness; the default arm traces a line."""
    arm = load_scenario(DIAGRAMS / "hysteresis.yaml").arm
    assert arm.hysteresis_pressure_pa > 0
    p, z = pressure_sweep(arm)
    half = len(p) // 2
    mid = 10e3
    z_up = np.interp(mid, p[:half], z[:half])
    z_down = np.interp(mid, p[half:][::-1], z[half:][::-1])
    assert z_down - z_up > 5e-3
    assert loop_area(p, z) > 0.5 * (z_down - z_up) * (p.max() - p.min())  # a loop, not a spike
    p0, z0 = pressure_sweep(ArmParams())
    assert loop_area(p0, z0) < 1e-3 * loop_area(p, z)  # the default arm retraces its path


def test_continuous_plant_scenario_equals_the_discrete_one():
    """The file's continuous plant (Drake's error-controlled integrator, its
    accuracy) against the same station discrete: open loop, one command
    profile, equal within 0.1 mm once shifted by the half tick the discrete
    valves sample the command at (docs/model.md, "Timeline")."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from softarm_drake.stations.sim import MakeSimStation

    continuous = load_scenario(DIAGRAMS / "continuous_plant.yaml")
    assert continuous.simulation.time_step_s == 0
    discrete = dc.replace(continuous, simulation=dc.replace(continuous.simulation, time_step_s=0.025))
    times = [0.0, 2.0, 2.0 + 1e-9, 6.0]
    hold = [[9e3, 14e3, 12e3, 0, 0], [6e3, 5e3, 2e3, 0, 0]]
    cmd = np.array([hold[0], hold[0], hold[1], hold[1]])
    logs = []
    # the continuous run logged at every half tick: the shifted samples are exact, not interpolated
    for sc, log_period in ((discrete, 0.025), (continuous, 0.0125)):
        sc = dc.replace(sc, simulation=dc.replace(sc.simulation, log_period_s=log_period))
        builder = DiagramBuilder()
        station = MakeSimStation(sc)
        builder.AddSystem(station.diagram)
        src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, cmd.T)))
        builder.Connect(src.get_output_port(), station.diagram.GetInputPort("pressure_command"))
        sim = Simulator(builder.Build())
        ApplySimulatorConfig(sc.simulator_config, sim)
        sim.AdvanceTo(6.0)
        truth = station.ground_truth(sim.get_context())
        logs.append((truth.t, truth["true_tip"]))
    (t_d, x_d), (t_c, x_c) = logs
    shifted = np.stack([np.interp(t_d - 0.0125, t_c, x_c[:, i]) for i in range(3)], axis=1)
    moved = np.abs(x_d - x_d[0]).max()
    assert moved > 0.05  # the profile really moves the arm
    assert np.abs(x_d - shifted)[1:].max() < 0.1e-3


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["paper_obstacle_tracking_paper_pid.yaml", "paper_obstacle_tracking_paper_pid_no_repulsion.yaml"]
)
def test_the_papers_pid_cannot_hold_the_corner_near_the_axes(tmp_path, name):
    """The paper's PID alone (quadrant rule, no bias, no feedforward): with
    the valves' 4 kPa dead zone one bellows cannot hold a bend of less than
    ~40 mm, and the paper's path turns its corner 5-10 mm from the axes: it
    never reaches the goal within the time limit (docs/tracking.md)."""
    code, s = run_simulate(tmp_path, "--scenario", DIAGRAMS / name)
    assert code == 0
    assert s["antagonistic_bias_pa"] == 0 and s["feedforward"] == "none"
    assert not s["reached_goal"] and not s["goal_held"]
    assert s["duration_s"] == pytest.approx(180.0, abs=0.1)
    assert s["final_error_m"] > 0.02


def test_arm_file_replaces_the_arm_section(tmp_path):
    """``arm_file: arm_fitted.yaml`` (what ``fit_arm fit`` writes) is read
    relative to the scenario file; its values become the scenario's arm."""
    (tmp_path / "arm_fitted.yaml").write_text(
        "arm:\n  elongation_preload_pa: 6000.0\n  full_length_m: 0.47\n"
    )
    scen = tmp_path / "fitted.yaml"
    scen.write_text("name: fitted\narm_file: arm_fitted.yaml\ntask: {trials: 1}\n")
    s = load_scenario(scen)
    assert s.arm.elongation_preload_pa == 6000.0 and s.arm.full_length_m == 0.47
    assert s.arm.rest_length_m == ArmParams().rest_length_m  # the rest stays default
    assert s.arm_file.endswith("arm_fitted.yaml")


def test_an_arm_file_with_fitted_valves_brings_them_to_the_station_and_the_model(tmp_path):
    """fit_arm's arm file with a valves: section: the scenario's valves are
    the fitted ones, per channel, in the simulated station's valve bank and
    in the model the controller side designs on."""
    from softarm_drake.config.scenario import plant_valves
    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.valves import proportional as pv

    (tmp_path / "arm_fitted.yaml").write_text(
        "arm: {full_length_m: 0.47}\n"
        "valves: {dead_zone_pa: 4000.0, channels: {b2: {dead_zone_pa: 2500.0, time_constant_s: 0.03, "
        "exhaust_time_constant_s: 0.09}, pea: {dac_bits: 8}}}\n"
    )
    scen = tmp_path / "fitted.yaml"
    scen.write_text("name: fitted\narm_file: arm_fitted.yaml\n")
    s = load_scenario(scen)
    assert s.valves.channels["b2"].dead_zone_pa == 2500.0 and plant_valves(s) is s.valves
    b = pv.bank(s.valves)
    np.testing.assert_array_equal(b.dead_zone_pa, [4000.0, 4000.0, 2500.0, 4000.0, 4000.0])
    np.testing.assert_array_equal(b.fill_s, [0.1, 0.1, 0.03, 0.1, 0.1])
    np.testing.assert_array_equal(b.exhaust_s, [0.1, 0.1, 0.09, 0.1, 0.1])
    out = pv.target_pressure(s.valves, np.full(5, 3000.0))
    assert out[2] > 2000.0 and np.all(out[[1, 3, 4]] == 0.0)  # only b2 delivers 3 kPa
    assert pv.pressure_resolution(s.valves) == pytest.approx(895e3 / 255)  # the coarsest channel's
    ad = build_diagram(s)
    station = next(x for x in ad.diagram.GetSystems() if x.get_name() == "station")
    bank_system = next(x for x in station.GetSystems() if x.get_name() == "valves")
    assert bank_system.params.channels["b2"].time_constant_s == 0.03


@pytest.mark.parametrize(
    "scenario, arm, message",
    [
        ("arm_file: arm.yaml\narm: {full_length_m: 0.5}\n", "arm: {}\n", "arm or arm_file, not both"),
        ("arm_file: missing.yaml\n", None, "arm_file 'missing.yaml' not found"),
        ("arm_file: arm.yaml\n", "arm: {}\ncamera: {}\n", "holds arm: \\(and valves:"),
        ("arm_file: arm.yaml\nvalves: {dead_zone_pa: 3000.0}\n", "arm: {}\nvalves: {}\n", "not both"),
        (
            "arm_file: arm.yaml\n",
            "arm: {}\nvalves: {channels: {b5: {dead_zone_pa: 1.0}}}\n",
            "unknown channel 'b5'",
        ),
        ("arm_file: arm.yaml\n", "arm: {full_lenght_m: 0.5}\n", "full_length_m"),
        ("arm_file: arm.yaml\n", "arm: {full_length_m: 0.2}\n", "full_length_m"),
    ],
)
def test_bad_arm_files_are_refused(tmp_path, scenario, arm, message):
    from softarm_drake.errors import InputError

    if arm is not None:
        (tmp_path / "arm.yaml").write_text(arm)
    scen = tmp_path / "s.yaml"
    scen.write_text(scenario)
    with pytest.raises(InputError, match=message):
        load_scenario(scen)


@pytest.mark.parametrize(
    "text,kind",
    [
        ("control_law: !PidIlc {}", "pid_ilc"),
        ("control_law: !Pid {kp: [1.0, 1.0, 1.0]}", "pid"),
        ("control_law: !Fopid {}", "fopid"),
        ("control_law: !Mpc {prediction_horizon: 12}", "mpc"),
        ("control_law: {}", "pid_ilc"),  # untagged: the first kind
    ],
)
def test_the_yaml_tag_chooses_the_control_law(tmp_path, text, kind):
    from pydrake.common.yaml import yaml_dump_typed

    from softarm_drake.config.scenario import scenario_from_text

    path = tmp_path / "s.yaml"
    path.write_text(text + "\n")
    scenario = load_scenario(path)
    assert scenario.controller_kind == kind
    # the scenario a run writes (scenario.yaml) loads back to the same law
    assert scenario_from_text(yaml_dump_typed(scenario), "scenario.yaml").control_law == scenario.control_law
    # and --scenario-text switches the law of a file with a tag; untagged, it keeps the file's law
    other = load_scenario(DIAGRAMS / "arm_mpc.yaml", text)
    if "!" in text:
        assert other.control_law == scenario.control_law
    else:
        assert other.control_law == load_scenario(DIAGRAMS / "arm_mpc.yaml").control_law


def test_an_untagged_override_changes_the_variant_it_lays_over():
    """Layered text names no tag: the file's kind stays and only the keys
    given change (Drake's loader alone would read it as the first kind)."""
    base = load_scenario(DIAGRAMS / "arm_mpc.yaml")
    other = load_scenario(DIAGRAMS / "arm_mpc.yaml", "{control_law: {prediction_horizon: 12}}")
    assert other.control_law == dc.replace(base.control_law, prediction_horizon=12)
    rendered = load_scenario(DIAGRAMS / "paper_control_test_rendered.yaml", "{camera: {period_s: 0.25}}")
    assert rendered.camera.kind == "rendered" and rendered.camera.period_s == 0.25
    waypoints = "paper_obstacle_tracking_paper_pid.yaml"
    assert load_scenario(DIAGRAMS / waypoints, "{tracking: {timing: {}}}").tracking.timing == Waypoints()
    with pytest.raises(InputError, match="unknown scenario key 'tracking.timing.lead_s'"):
        load_scenario(DIAGRAMS / waypoints, "{tracking: {timing: {lead_s: 0.5}}}")  # !Waypoints has none
    timed = load_scenario(DIAGRAMS / waypoints, "{tracking: {timing: !Timed {lead_s: 0.5}}}")
    assert timed.tracking.timing == Timed(lead_s=0.5)  # a tag switches the kind


@pytest.mark.parametrize(
    "text,message",
    [
        ("control_law: !Mpcc {}", "unknown variant !Mpcc (one of !PidIlc, !Pid, !Fopid, !Mpc)"),
        ("control_law: !Pid {kpp: [1, 2, 3]}", "unknown scenario key 'control_law.kpp'; did you mean 'kp'?"),
        ("control_law: !Mpc {control_horizon: 20}", "control_horizon must be an integer in [1, prediction"),
        ("controller_kind: mpc", "'controller_kind' has moved: it is now 'control_law, a tagged variant"),
        ("axis_controllers: {pid: {}}", "'axis_controllers' has moved: it is now 'control_law"),
        ("plant: {kind: cosserat}", "'plant.kind' has moved: it is now 'plant, a tagged variant"),
        ("plant: !CosseratPlant {rod: {n_elementz: 3}}", "unknown scenario key 'plant.rod.n_elementz'"),
    ],
)
def test_a_wrong_or_old_variant_is_refused_naming_the_new_form(tmp_path, text, message):
    path = tmp_path / "s.yaml"
    path.write_text(text + "\n")
    with pytest.raises(InputError) as info:
        load_scenario(path)
    assert message in str(info.value)


def test_an_untagged_plant_is_the_model_family_and_the_rod_needs_its_tag():
    from softarm_drake.config.scenario import CosseratPlant, ModelPlant

    model = load_scenario(DIAGRAMS / "paper_control_test.yaml", "plant: {valves: {dead_zone_pa: 3000.0}}")
    assert isinstance(model.plant, ModelPlant) and model.plant.valves.dead_zone_pa == 3000.0
    rod = load_scenario(DIAGRAMS / "cosserat_arm.yaml")
    assert isinstance(rod.plant, CosseratPlant) and rod.plant.valves.dead_zone_pa == 3000.0
