"""``python -m softarm_drake.fit_arm`` (``docs/model_fit.md``): the
experiment through the simulated station and over LCM against a rig emulator
running another arm, the fit back to that arm, the fitted arm used
downstream, and the bad-input contract."""

import dataclasses as dc
import json

import numpy as np
import pytest
import yaml

from softarm_drake.arm.params import ArmParams
from softarm_drake.config.scenario import load_scenario
from softarm_drake.planning.scene import load_scene

from .conftest import DIAGRAMS, run_module
from .test_rig import LENIENT, _emulator, _free_url, needs_multicast

#: an arm the default model does not describe: 5 % less stroke at the rated
#: pressure, a 6 kPa fold preload, a 1.4x faster elongation mode, a 1.7x
#: slower pea line and more bending damping
REAL_ARM = {
    "full_length_m": 0.47,
    "elongation_preload_pa": 6000.0,
    "elongation_natural_frequency_rad_s": 10.0,
    "pea_gas_time_constant_s": 0.25,
    "bending_damping_ratio": 0.4,
}


def _check_report_lists_every_change(out, s):
    """Every arm parameter the fit changed is in fit.json's table, every
    warning about a parameter names one of them, and one stopped by its
    search range is flagged and warned about."""
    initial = dc.asdict(load_scenario(s["initial_from"]).arm)
    fitted = yaml.safe_load((out / "arm_fitted.yaml").read_text())["arm"]
    changed = {
        k for k, v in fitted.items()
        if k != "tip_correction" and not np.allclose(np.asarray(v, float), np.asarray(initial[k], float))
    }  # fmt: skip
    assert changed <= set(s["parameters"]), changed - set(s["parameters"])
    for w in s["warnings"]:
        assert w.split(" ")[0] in s["parameters"], w
    for name, p in s["parameters"].items():
        end = p["at_bound"] or {}
        assert end.get("side") in (None, "lower", "upper") and end.get("kind") in (
            None,
            "search range",
            "physical limit",
        )
        warned = any(
            w.startswith(f"{name} ended at the {end.get('side')} end of its search range")
            for w in s["warnings"]
        )
        assert warned == (end.get("kind") == "search range"), name


def _check_fit(out, truth: dict):
    s = json.loads((out / "fit.json").read_text())
    _check_report_lists_every_change(out, s)
    before, after = s["tip_rmse_holdout_m"]["before"], s["tip_rmse_holdout_m"]["after"]
    assert max(before) > 0.01, before  # the default model is centimetres off
    assert max(after) <= 1e-3, after  # the fitted one is at the camera's noise
    real = ArmParams(**truth)
    for name, p in s["parameters"].items():
        if p["determined"]:
            assert p["fitted"] == pytest.approx(getattr(real, name), rel=0.05), name
        else:
            assert p["warning"] and any(name in w for w in s["warnings"])
    assert (out / "fit_tip.png").stat().st_size > 10_000
    return s


@pytest.mark.slow
def test_experiment_and_fit_recover_another_arm(tmp_path):
    real = tmp_path / "real_arm.yaml"
    real.write_text(yaml.safe_dump({"name": "real_arm", "arm": REAL_ARM}))
    exc = tmp_path / "exc"
    p = run_module("softarm_drake.fit_arm", "experiment", "--scenario", real, "--out", exc, "--quiet")
    assert p.returncode == 0, p.stderr
    e = json.loads((exc / "experiment.json").read_text())
    assert 180 <= e["duration_s"] <= 480 and e["tip_frames"] > 1000 and e["chamber_pressures"]
    fit = tmp_path / "fit"
    p = run_module(
        "softarm_drake.fit_arm",
        *("fit", "--data", exc / "excitation.csv", "--scenario", real, "--initial", "paper_control_test"),
        *("--out", fit, "--quiet"),
    )
    assert p.returncode == 0, p.stderr
    _check_fit(fit, REAL_ARM)
    # the camera's noise, measured from the record's settled holds, is the emulated camera's
    s = json.loads((fit / "fit.json").read_text())
    assert s["noise"]["tip_measured_m"] == pytest.approx(0.5e-3, rel=0.2)
    assert s["verdict"]["limit_m"] == pytest.approx(2 * s["tip_sigma_m"]) and s["tip_sigma_m"] == 0.5e-3
    assert not any("tip noise, measured" in w for w in s["warnings"])
    # an arm of the model's family: every settled hold of the estimation part within the noise
    h = s["settled_holds"]
    assert h["holds"] >= 30 and len(h["worst"]) == 3 and max(h["rmse_m"]) < 1e-3
    assert h["worst"][0]["error_norm_m"] < 3e-3 and "settled holds of the estimation part" in p.stdout
    # the fitted arm downstream: a scenario and a scene include it by reference
    (tmp_path / "fitted.yaml").write_text(f"name: fitted\narm_file: {fit / 'arm_fitted.yaml'}\n")
    s = load_scenario(tmp_path / "fitted.yaml")
    assert s.arm.full_length_m == pytest.approx(0.47, rel=0.01)
    scene = yaml.safe_load((DIAGRAMS.parent / "planning" / "paper_scene.yaml").read_text())
    scene.pop("arm", None)
    scene["arm_file"] = str(fit / "arm_fitted.yaml")
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump(scene))
    assert load_scene(tmp_path / "scene.yaml").arm.full_length_m == pytest.approx(0.47, rel=0.01)
    p = run_module(
        "softarm_drake.simulate",
        *(
            "--scenario",
            tmp_path / "fitted.yaml",
            "--trials",
            "1",
            "--duration",
            "5",
            "--out",
            tmp_path / "sim",
        ),
        "--quiet",
    )
    assert p.returncode == 0, p.stderr


def _experiment_over_lcm(url, emu, out, *extra):
    """``fit_arm experiment`` over LCM into ``out`` against the rig
    emulator ``emu`` (one trial): both exit 0; the emulator is killed
    whatever happens."""
    try:
        p = run_module(
            "softarm_drake.fit_arm",
            *("experiment", "--scenario", DIAGRAMS / "rig.yaml", "--scenario-text", LENIENT),
            *("--lcm-url", url, "--out", out, "--quiet", *extra),
            timeout=900,
        )
        assert p.returncode == 0, p.stderr
        assert emu.wait(timeout=60) == 0, open(emu.log_path).read()
    finally:
        emu.kill()


@pytest.mark.slow
@needs_multicast
def test_experiment_over_lcm_against_an_emulated_real_arm(tmp_path):
    """The rig emulator runs an arm the controller's scenario does not
    know; the experiment over LCM records it and the fit finds it."""
    url = _free_url()
    # JSON is YAML: the emulated real arm layered over the emulator's scenario
    real = json.dumps({"rig": {"link_timeout_s": 10.0}, "arm": REAL_ARM})
    exc = tmp_path / "exc"
    _experiment_over_lcm(url, _emulator(url, "--trials", 1, "--out", tmp_path / "emu", text=real), exc)
    assert (exc / "run.lcmlog").stat().st_size > 0
    fit = tmp_path / "fit"
    p = run_module(
        "softarm_drake.fit_arm",
        *(
            "fit",
            "--data",
            exc / "excitation.csv",
            "--scenario",
            DIAGRAMS / "rig.yaml",
            "--out",
            fit,
            "--quiet",
        ),
    )
    assert p.returncode == 0, p.stderr
    _check_fit(fit, REAL_ARM)


@pytest.fixture(scope="module")
def good_csv(tmp_path_factory):
    out = tmp_path_factory.mktemp("exc") / "exc"
    p = run_module("softarm_drake.fit_arm", "experiment", "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    return (out / "excitation.csv").read_text().splitlines()


def _edit(lines, column, fn):
    header = lines[0].split(",")
    j = header.index(column)
    out = [lines[0]]
    for i, line in enumerate(lines[1:]):
        cells = line.split(",")
        cells[j] = fn(i, cells[j])
        out.append(",".join(cells))
    return out


@pytest.mark.parametrize(
    "case, message",
    [
        ("no tip column", "missing column(s) tip_z_m"),
        ("no command column", "missing column(s) cmd_b2_pa"),
        ("non-uniform", "uniformly spaced"),
        ("too short", "too short"),
        ("all tip lost", "every tip sample is lost"),
        ("NaN command", "cmd_b1_pa has a missing or NaN command in data row 11"),
        ("over the limit", "cmd_pea_pa exceeds the pressure limit 25000 Pa"),
        ("negative", "cmd_b4_pa is negative"),
        ("settle not a flag", "settle must be 0 or 1; it is 0.5 in data row 4"),
    ],
)
@pytest.mark.slow
def test_bad_records_exit_2_and_write_nothing(tmp_path, good_csv, case, message):
    lines = list(good_csv)
    if case == "no tip column":
        lines = [",".join(c for k, c in enumerate(line.split(",")) if k != 8) for line in lines]
    elif case == "no command column":
        lines = [",".join(c for k, c in enumerate(line.split(",")) if k != 3) for line in lines]
    elif case == "non-uniform":
        lines = _edit(lines, "t_s", lambda i, v: f"{float(v) + (0.02 if i > 500 else 0):.6f}")
    elif case == "too short":
        lines = lines[:400]
    elif case == "all tip lost":
        for col in ("tip_x_m", "tip_y_m", "tip_z_m"):
            lines = _edit(lines, col, lambda i, v: "")
    elif case == "NaN command":
        lines = _edit(lines, "cmd_b1_pa", lambda i, v: "nan" if i == 10 else v)
    elif case == "over the limit":
        lines = _edit(lines, "cmd_pea_pa", lambda i, v: "30000" if i == 100 else v)
    elif case == "negative":
        lines = _edit(lines, "cmd_b4_pa", lambda i, v: "-5" if i == 7 else v)
    elif case == "settle not a flag":
        lines = _edit(lines, "settle", lambda i, v: "0.5" if i == 3 else v)
    data = tmp_path / "bad.csv"
    data.write_text("\n".join(lines) + "\n")
    out = tmp_path / "fit"
    p = run_module("softarm_drake.fit_arm", "fit", "--data", data, "--out", out, "--quiet")
    assert p.returncode == 2, p.stderr
    assert message in p.stderr, p.stderr
    assert not out.exists()


@pytest.mark.slow
def test_a_fit_that_does_not_converge_exits_1_and_writes_nothing(tmp_path, good_csv):
    data = tmp_path / "exc.csv"
    data.write_text("\n".join(good_csv) + "\n")
    out = tmp_path / "fit"
    p = run_module(
        "softarm_drake.fit_arm", "fit", "--data", data, "--max-evaluations", "2", "--out", out, "--quiet"
    )
    assert p.returncode == 1, p.stderr
    assert "did not converge" in p.stderr
    assert not out.exists()


@pytest.mark.slow
def test_a_starting_arm_the_step_cannot_integrate_is_slowed_or_exits_1_and_writes_nothing(tmp_path, good_csv):
    """An initial arm with a bending mode RK4's 25 ms step amplifies at the
    record's holds. With that frequency held (``--hold``) the fit cannot
    start (every trial model must run at the station's step): it says why
    and what to change, and writes nothing. Free, the dynamics start from
    that arm slowed until the step holds it; the record's arm bends at
    9 rad/s, below the range searched about the initial 110 rad/s (a fifth
    of it at least), so the frequency ends at that range's lower end and
    the report says so."""
    data = tmp_path / "exc.csv"
    data.write_text("\n".join(good_csv) + "\n")
    initial = tmp_path / "stiff.yaml"
    initial.write_text("base: paper_control_test\narm: {bending_natural_frequency_rad_s: 110.0}\n")
    out = tmp_path / "fit"
    args = ("softarm_drake.fit_arm", "fit", "--data", data, "--initial", initial, "--out", out, "--quiet")
    p = run_module(*args, "--hold", "bending_natural_frequency_rad_s")
    assert p.returncode == 1, p.stderr
    assert "the fit cannot start" in p.stderr and "simulation.time_step_s" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert not out.exists()
    only = (
        "--no-hysteresis",
        "--no-mode-scaling",
        "--no-nonlinear-elasticity",
        "--no-correction",
        "--no-fit-valves",
    )
    p = run_module(*args, *only)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "fit.json").read_text())
    end = s["parameters"]["bending_natural_frequency_rad_s"]["at_bound"]
    assert end == {"side": "lower", "bound": pytest.approx(22.0), "kind": "search range"}, end
    assert "bending_natural_frequency_rad_s ended at the lower end of its search range (22)" in p.stderr
    _check_report_lists_every_change(out, s)


@pytest.mark.parametrize(
    "args, message",
    [
        (["fit", "--data", "/nonexistent.csv"], "data file not found"),
        (["fit", "--data", "x.csv", "--holdout", "0.9"], "--holdout"),
        (["fit", "--data", "x.csv", "--workers", "0"], "--workers must be >= 1, got 0"),
        (
            ["fit", "--data", "x.csv", "--fit-also", "colour"],
            "--fit-also: 'colour' is not a scalar arm parameter",
        ),
        (
            ["fit", "--data", "x.csv", "--hold", "rest_length_m"],
            "--hold: 'rest_length_m' is not fitted anyway",
        ),
        (
            ["fit", "--data", "x.csv", "--hysteresis", "--no-hysteresis"],
            "argument --no-hysteresis: not allowed with argument --hysteresis",
        ),
        (
            ["fit", "--data", "x.csv", "--mode-scaling", "--no-mode-scaling"],
            "argument --no-mode-scaling: not allowed with argument --mode-scaling",
        ),
        (
            ["fit", "--data", "x.csv", "--fit-also", "bending_inertia_length_exponent"],
            "part of the mode scaling: use --mode-scaling",
        ),
        (
            ["fit", "--data", "x.csv", "--fit-also", "bending_pressure_stiffening"],
            "part of the nonlinear elasticity: use --nonlinear-elasticity",
        ),
        (
            ["fit", "--data", "x.csv", "--actuation-onset", "--hold", "elongation_onset_pa"],
            "--actuation-onset fits elongation_onset_pa, which --hold keeps",
        ),
        (
            ["fit", "--data", "x.csv", "--actuation-onset", "--no-actuation-onset"],
            "argument --no-actuation-onset: not allowed with argument --actuation-onset",
        ),
        (
            ["fit", "--data", "x.csv", "--actuation-onset-auto", "--actuation-onset"],
            "argument --actuation-onset: not allowed with argument --actuation-onset-auto",
        ),
        (["fit", "--data", "x.csv", "--tip-sigma", "0"], "--tip-sigma must be a noise level in m"),
        (["fit", "--data", "x.csv", "--tip-sigma", "nan"], "--tip-sigma must be a noise level in m"),
        (["experiment", "--lcm-url", "udpm://239.255.76.67:7667?ttl=0"], "--lcm-url applies to"),
        (["experiment", "--scenario", "no_such_scenario"], "no_such_scenario"),
        (["experiment", "--checkpoint-every", "-1"], "--checkpoint-every must be a period in s >= 0"),
        (["experiment", "--checkpoint-every", "nan"], "--checkpoint-every must be a period in s >= 0"),
    ],
)
@pytest.mark.slow
def test_bad_arguments_exit_2(tmp_path, args, message):
    p = run_module("softarm_drake.fit_arm", *args, "--out", tmp_path / "out", "--quiet")
    assert p.returncode == 2, p.stderr
    assert message in p.stderr
    assert not (tmp_path / "out").exists()


def test_a_camera_noisier_or_quieter_than_assumed_is_warned_about():
    """The record's own tip noise (its settled holds' frame-to-frame scatter)
    against the camera σ the fit assumed: within 1.5 times either way nothing
    is said; beyond, the warning gives both figures, the verdict's limit it
    moves and the option that sets it; a record too short to measure it says
    nothing."""
    from softarm_drake.fit_arm import camera_noise_warnings

    assert camera_noise_warnings(0.52e-3, 0.5e-3) == []
    assert camera_noise_warnings(None, 0.5e-3) == []
    (noisy,) = camera_noise_warnings(1.2e-3, 0.5e-3)
    assert "1.20 mm" in noisy and "2.4 times" in noisy and "1.00 mm" in noisy and "--tip-sigma" in noisy
    (quiet,) = camera_noise_warnings(0.2e-3, 0.5e-3)
    assert "0.4 times" in quiet
    assert camera_noise_warnings(1.2e-3, 1.0e-3) == []  # told the camera's σ, nothing to say


def test_tip_rows_sit_at_the_frames_capture_times(good_csv):
    """Rows with a tip are the camera's capture times (every 0.2 s here)."""
    header = good_csv[0].split(",")
    t = np.array([float(line.split(",")[0]) for line in good_csv[1:]])
    has_tip = np.array([line.split(",")[header.index("tip_x_m")] != "" for line in good_csv[1:]])
    np.testing.assert_allclose(np.round(t[has_tip] / 0.2, 6) % 1, 0, atol=1e-6)


@pytest.mark.slow
def test_a_fitted_arm_file_reaches_every_model_user(tmp_path):
    """knowledge build records the fitted arm's hash (a database of the
    default model does not match it); the MPC and the lifted ILC model of
    the control test design on the fitted arm."""
    (tmp_path / "arm_fitted.yaml").write_text(yaml.safe_dump({"arm": REAL_ARM}))
    fitted = tmp_path / "fitted.yaml"
    fitted.write_text("name: fitted\narm_file: arm_fitted.yaml\n")
    box = ["0.09", "0.10", "0.66", "0.11", "0.12", "0.68"]
    kdb = {}
    for label, scenario in (("fitted", fitted), ("default", "paper_control_test")):
        kdb[label] = tmp_path / f"{label}.kdb"
        p = run_module(
            "softarm_drake.knowledge",
            *(
                "build",
                "--scenario",
                scenario,
                "--bounds",
                *box,
                "--trials",
                "3",
                "--out",
                kdb[label],
                "--quiet",
            ),
        )
        assert p.returncode == 0, p.stderr
    hashes = {}
    for label, path in kdb.items():
        p = run_module("softarm_drake.knowledge", "info", path, "--json")
        assert p.returncode == 0, p.stderr
        hashes[label] = json.loads(p.stdout)["params_hash"]
    assert hashes["fitted"] != hashes["default"]
    out = tmp_path / "sim"
    p = run_module(
        "softarm_drake.simulate",
        *("--scenario", fitted, "--trials", "1", "--duration", "4", "--knowledge", kdb["fitted"]),
        *("--out", out, "--quiet"),
    )
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "summary.json").read_text())["knowledge"]["params_hash_match"] is True
    p = run_module(
        "softarm_drake.simulate",
        *("--scenario", fitted, "--trials", "1", "--duration", "4", "--knowledge", kdb["default"]),
        *("--out", tmp_path / "sim_default", "--quiet"),
    )
    assert p.returncode == 0, p.stderr
    summary = json.loads((tmp_path / "sim_default" / "summary.json").read_text())
    assert summary["knowledge"]["params_hash_match"] is False  # the default model's database says so
    mpc = tmp_path / "fitted_mpc.yaml"
    mpc.write_text("name: fitted_mpc\narm_file: arm_fitted.yaml\ncontrol_law: !Mpc {}\n")
    p = run_module(
        "softarm_drake.simulate",
        "--scenario",
        mpc,
        "--trials",
        "1",
        "--duration",
        "4",
        "--out",
        tmp_path / "mpc",
        "--quiet",
    )
    assert p.returncode == 0, p.stderr


def test_the_old_verb_names_the_new_command():
    """The arm model is fitted (fit_arm), cameras are calibrated (camera
    calibrate): the old ``calibrate`` exits 2 and names both."""
    p = run_module("softarm_drake.calibrate", "fit", "--data", "x.csv")
    assert p.returncode == 2
    assert "python -m softarm_drake.fit_arm fit --data x.csv" in p.stderr
    assert "softarm_drake.camera calibrate" in p.stderr


@pytest.mark.slow
def test_an_arm_outside_the_models_family_is_called_inadequate(tmp_path):
    """The Cosserat rod (PyElastica; not the reduced model's family): the
    experiment and the fit run through, the mode scaling, the nonlinear
    elasticity and the learnt correction are tried, the correction kept (it lowers the physics'
    held-out error by more than the rule's 10 %), and the report
    still says the model is inadequate, with its figure, instead of passing
    a centimetre-off fit as good; no candidate is within the camera's noise.

    With the scenario's valves (``--no-fit-valves``): the fit of the valves
    would run the whole structure search twice (about a minute more here)
    and is tested on its own arm (``test_modelfit``'s valve tests); the rod's
    fitted valves are reported in docs/model_fit.md."""
    exc = tmp_path / "exc"
    p = run_module(
        "softarm_drake.fit_arm", "experiment", "--scenario", "cosserat_arm", "--out", exc, "--quiet"
    )
    assert p.returncode == 0, p.stderr
    fit = tmp_path / "fit"
    p = run_module(
        "softarm_drake.fit_arm", "fit", "--data", exc / "excitation.csv", "--scenario", "paper_control_test",
        "--no-fit-valves", "--out", fit,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    s = json.loads((fit / "fit.json").read_text())
    worst = max(s["tip_rmse_holdout_m"]["after"])
    assert s["verdict"]["verdict"] == f"inadequate: {worst * 1e3:.1f} mm" and worst > 5e-3
    assert all(max(c["holdout_rmse_m"]) > 2e-3 for c in s["structure"]["candidates"])
    assert f"model: inadequate: {worst * 1e3:.1f} mm" in p.stdout
    assert s["structure"]["correction"]["kept"], s["structure"]["correction"]
    assert worst < (1 - 0.10) * s["verdict"]["physical_worst_axis_rmse_m"]
    # the mode scaling is tried too (the rod's modes do slow down with length) and reported
    assert any("mode scaling" in c["parts"] for c in s["structure"]["candidates"])
    assert s["step_check"]["stable"] and s["step_check"]["states_checked"] > 0  # the station's step holds it
    # where the rest is: the report splits it by the model's tip speed, and the rod's fast
    # swings are missed far more than the ends of its holds
    b = s["holdout_breakdown"]
    assert sum(band["share_of_mean_square"] for band in b["by_model_tip_speed"]) == pytest.approx(1.0)
    assert max(b["by_model_tip_speed"][-1]["rmse_m"]) > 2 * max(b["hold_ends"]["rmse_m"])
    assert "ends of holds" in p.stdout
    for c in s["structure"]["candidates"]:  # every candidate names all its parts
        named = [x for x in c["structure"].split(" + ") if x not in ("no hysteresis", "without hysteresis")]
        assert c["parts"] == named, c
    assert s["structure"]["mode_scaling"]["why"] and "mode scaling:" in p.stdout
    # and the nonlinear elasticity (the rod's PEA unfolds as a power of the pressure, its segments
    # stiffen), with the correction too, each judged by the rule and reported
    assert {"nonlinear elasticity", "learnt correction"} <= set(s["structure"]["candidates"][-1]["parts"])
    assert s["structure"]["nonlinear_elasticity"]["why"] and "nonlinear elasticity:" in p.stdout
    arm = yaml.safe_load((fit / "arm_fitted.yaml").read_text())["arm"]
    assert arm["tip_correction"]["radial_degree"] > 0  # exported with the fitted arm
    # the report lists every parameter of the kept model, also those its correction's refit freed
    _check_report_lists_every_change(fit, s)


def _progress(log) -> list[int]:
    """Every percentage the experiment's tqdm bar in ``log`` has shown, in order."""
    import re

    text = log.read_text(errors="replace") if log.exists() else ""
    return [int(m) for m in re.findall(r"excitation experiment:\s+(\d+)%", text)]


def _progress_at_least(log, percent: int) -> bool:
    """Whether the tqdm bar in ``log`` has reached ``percent`` %."""
    done = _progress(log)
    return bool(done) and max(done) >= percent


def _stop_at(log, proc, percent: int, stop, *others, also=None) -> int:
    """Wait until the experiment ``proc`` (its output in ``log``) has
    reached ``percent`` % of its progress bar and ``also()`` holds, if
    given (or it ended), then ``stop()``; returns its exit code. ``proc``
    and ``others`` are killed whatever happens."""
    import time

    def ready():
        return _progress_at_least(log, percent) and (also is None or also())

    try:
        deadline = time.monotonic() + 600
        while not ready() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        stop()
        return proc.wait(timeout=300)
    finally:
        for p in (proc, *others):
            p.kill()


def _paced_experiment(out, log):
    """``fit_arm experiment`` into ``out`` on the simulated station, paced at
    20x real time (a signal lands mid-run on any machine), output in ``log``."""
    import subprocess
    import sys

    paced = "{simulator_config: {target_realtime_rate: 20.0}}"
    cmd = [
        sys.executable,
        "-m",
        "softarm_drake.fit_arm",
        "experiment",
        "--out",
        str(out),
        "--scenario-text",
        paced,
    ]
    with log.open("w") as f:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)


def _experiment_against_emulator(tmp_path, out, log):
    """(url, emulator, experiment): ``fit_arm experiment`` over LCM into
    ``out`` against a rig emulator of one trial, output in ``log``."""
    from .test_rig import _spawn

    url = _free_url()
    emu = _emulator(url, "--trials", 1, "--out", tmp_path / "emu1", text=LENIENT)
    exp = _spawn(
        "softarm_drake.fit_arm",
        *("experiment", "--scenario", DIAGRAMS / "rig.yaml", "--scenario-text", LENIENT),
        *("--lcm-url", url, "--out", out),
        log=log,
    )
    return url, emu, exp


@pytest.mark.slow
def test_an_interrupted_experiment_keeps_its_record_and_resumes_where_it_stopped(tmp_path):
    """Ctrl-C during the experiment: the station vents, the run exits 130
    and keeps what it recorded in ``OUT.partial/`` (nothing in ``--out``);
    a new experiment there is refused until it is finished or deleted, and
    so is a resume with other settings; ``--resume`` plays a settle and the
    rest of the design from the step it stopped at, and writes one record
    of both parts with each part's settle marked. The run is paced at 20x
    real time, so the signal arrives mid-run on any machine (the test waits
    for the progress bar, not a time)."""
    import signal

    from softarm_drake.modelfit import excitation
    from softarm_drake.modelfit.records import read_csv

    out, log = tmp_path / "exc", tmp_path / "exp.log"
    proc = _paced_experiment(out, log)
    assert _stop_at(log, proc, 20, lambda: proc.send_signal(signal.SIGINT)) == 130, log.read_text()
    text = log.read_text()
    assert "stopped: interrupted (SIGINT); kept" in text and "--resume" in text, text
    assert 20 <= _progress(log)[-1] < 100, text  # the bar ends where the run stopped, not at 100 %
    partial = tmp_path / "exc.partial"
    assert not out.exists() and (partial / "excitation.csv").is_file()
    progress = json.loads((partial / "progress.json").read_text())
    stopped_at = progress["resume_from_s"]
    assert 0.2 * 454 - 12 <= stopped_at < 0.95 * 454, stopped_at  # its last start a second before the stop
    p = run_module("softarm_drake.fit_arm", "experiment", "--out", out, "--quiet")
    assert p.returncode == 2 and "exc.partial holds an interrupted experiment" in p.stderr, p.stderr
    p = run_module("softarm_drake.fit_arm", "experiment", "--out", out, "--seed", "1", "--resume", "--quiet")
    assert p.returncode == 2 and "other settings" in p.stderr, p.stderr
    p = run_module("softarm_drake.fit_arm", "experiment", "--out", out, "--resume", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "in 2 parts" in p.stdout and not partial.exists()
    summary = json.loads((out / "experiment.json").read_text())
    first, second = summary["parts"]
    assert first["ended"] == "interrupted (SIGINT)" and second["ended"] == "complete"
    assert first["design_to_s"] == second["design_from_s"] == stopped_at
    rec = read_csv(out / "excitation.csv")
    scenario = load_scenario(DIAGRAMS / "paper_control_test.yaml")
    c = scenario.controller
    design = excitation.design(c.pressure_limit_pa, dt=c.period_s)
    resumed = excitation.resumed(design, stopped_at, c.pressure_limit_pa)
    settle = excitation.SETTLE_SECTION_S
    assert rec.t[-1] + rec.dt == pytest.approx(design.duration_s + settle, abs=0.2)
    second = rec.t >= stopped_at - 1e-9
    assert np.array_equal(
        rec.settle, (rec.t < settle - 1e-9) | (second & (rec.t < stopped_at + settle - 1e-9))
    )

    def played(d, t):  # the command in effect at t (s from the part's start)
        k = np.floor((t - c.offset_s) / c.period_s + 1e-9).astype(int) + 1
        return d.commands[np.clip(np.where(t + 1e-9 >= c.offset_s, k, 0), 0, len(d.commands) - 1)]

    np.testing.assert_allclose(rec.commands[~second], played(design, rec.t[~second]), atol=1e-3)
    np.testing.assert_allclose(rec.commands[second], played(resumed, rec.t[second] - stopped_at), atol=1e-3)
    assert np.isfinite(rec.tip[second & ~rec.settle]).all(axis=1).sum() > 100


def _check_checkpoint(part: dict, resume_s: float, at_least_s: float, at_most_s: float = np.inf) -> None:
    """The part of an experiment that ended without a word ended at a
    checkpoint (every 15 s of the run by default) ``at_least_s`` to
    ``at_most_s`` into it, and resumes from the last step or hold that
    started a second before it (holds last up to 10 s)."""
    assert part["ended"].startswith("unfinished: last checkpoint"), part
    at = float(part["ended"].split("checkpoint ")[1].split(" s")[0])  # the checkpoint's time in the part
    assert at_least_s <= at <= at_most_s, at
    assert at - 11.5 <= resume_s <= at - 1.0, (at, resume_s)


@pytest.mark.slow
def test_an_experiment_killed_without_a_word_resumes_from_its_last_checkpoint(tmp_path):
    """``kill -9`` mid-experiment (no handler runs): the checkpoint the run
    wrote as it went (every 15 s of its time, all or nothing) is in
    ``OUT.partial/``, its part marked unfinished; ``--resume`` finishes the
    experiment from there into one record. Paced at 20x real time; the test
    waits for the progress bar, not a time."""
    import signal

    from softarm_drake.modelfit.records import read_csv

    out, log = tmp_path / "exc", tmp_path / "exp.log"
    proc = _paced_experiment(out, log)
    partial = tmp_path / "exc.partial"
    checkpointed = (partial / "progress.json").is_file  # a checkpoint is written (on its own thread)
    code = _stop_at(log, proc, 50, lambda: proc.send_signal(signal.SIGKILL), also=checkpointed)
    assert code == -signal.SIGKILL, log.read_text()
    assert not out.exists() and (partial / "excitation.csv").is_file(), log.read_text()
    progress = json.loads((partial / "progress.json").read_text())
    (part,) = progress["parts"]
    stopped_at = progress["resume_from_s"]
    _check_checkpoint(part, stopped_at, 15.0)
    kept = read_csv(partial / "excitation.csv")
    assert kept.t[-1] + kept.dt == pytest.approx(stopped_at, abs=0.06)
    assert np.isfinite(kept.tip).all(axis=1).sum() > 0.2 * len(kept.t) and kept.chamber is not None
    p = run_module("softarm_drake.fit_arm", "experiment", "--out", out, "--resume", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "in 2 parts" in p.stdout and not partial.exists()
    first, second = json.loads((out / "experiment.json").read_text())["parts"]
    assert first["ended"] == part["ended"] and second["design_from_s"] == stopped_at
    rec = read_csv(out / "excitation.csv")
    np.testing.assert_array_equal(rec.tip[: len(kept.t)], kept.tip)  # the checkpoint's rows, as they were
    assert rec.chamber is not None


@pytest.mark.slow
@pytest.mark.parametrize("every", [None, "20", "0"])
def test_an_experiment_that_crashes_says_where_its_last_checkpoint_is(tmp_path, monkeypatch, capsys, every):
    """An error mid-run (here the schedule's update raising 50 s in, as a
    driver or a bug might): the error goes out as usual, the station is
    finished, and the checkpoints the run wrote before it (every 15 s by
    default, every 20 s with ``--checkpoint-every 20``) stand in
    ``OUT.partial/``, which the command names for ``--resume``; the part
    kept is shorter than a fit needs, and ``--resume`` still finishes it.
    With ``--checkpoint-every 0`` there is no checkpoint, and nothing is
    said of one."""
    from softarm_drake import fit_arm
    from softarm_drake.modelfit import experiment as ex
    from softarm_drake.modelfit.excitation import SETTLE_SECTION_S
    from softarm_drake.modelfit.records import read_csv

    update = ex.ScheduleController._update

    def failing(self, context, state):
        if context.get_time() > 50.0:
            raise RuntimeError("the valve driver crashed")
        update(self, context, state)

    monkeypatch.setattr(ex.ScheduleController, "_update", failing)
    out = tmp_path / "exc"
    period = [] if every is None else ["--checkpoint-every", every]
    with pytest.raises(RuntimeError, match="valve driver crashed"):
        fit_arm.main(["experiment", "--out", str(out), "--quiet", *period])
    partial = tmp_path / "exc.partial"
    if every == "0":
        assert not partial.exists() and not out.exists() and list(tmp_path.iterdir()) == []
        assert "keeps" not in capsys.readouterr().err
        return
    progress = json.loads((partial / "progress.json").read_text())
    # its last checkpoint, 45 s in at the default period, 40 s at 20 s (written before the
    # error: the writer finishes what waits)
    last = 45.0 if every is None else 40.0
    _check_checkpoint(progress["parts"][0], progress["resume_from_s"], last - 1.0, last + 1.0)
    kept = read_csv(partial / "excitation.csv", min_duration_s=0.0)
    assert kept.t[-1] + kept.dt == pytest.approx(progress["resume_from_s"], abs=0.06) and not out.exists()
    err = capsys.readouterr().err
    assert f"the run failed; {partial} keeps" in err and "--resume" in err, err
    monkeypatch.undo()
    assert fit_arm.main(["experiment", "--out", str(out), "--resume", "--quiet"]) == 0
    rec = read_csv(out / "excitation.csv")
    np.testing.assert_array_equal(rec.commands[: len(kept.t)], kept.commands)
    remaining = (
        ex.make_design(load_scenario(DIAGRAMS / "paper_control_test.yaml")).duration_s
        - progress["resume_from_s"]
    )
    assert rec.t[-1] + rec.dt == pytest.approx(kept.t[-1] + kept.dt + SETTLE_SECTION_S + remaining, abs=0.2)


@pytest.mark.slow
@needs_multicast
def test_an_experiment_whose_rig_is_lost_resumes_over_lcm_on_the_rig_restarted(tmp_path):
    """The rig (its emulator) dies mid-experiment: the station vents, the
    experiment exits 3 naming the lost link and keeps what it recorded
    before it, with its run log; on the rig restarted, ``--resume``
    finishes it into one record and both parts' run logs."""
    from softarm_drake.modelfit.records import read_csv

    out, log = tmp_path / "exc", tmp_path / "exp.log"
    url, emu, exp = _experiment_against_emulator(tmp_path, out, log)
    assert _stop_at(log, exp, 20, emu.kill, emu) == 3, log.read_text()
    text = log.read_text()
    assert "FAULT: " in text and "lost link" in text and "--resume" in text, text
    partial = tmp_path / "exc.partial"
    assert not out.exists() and (partial / "run_part1.lcmlog").stat().st_size > 0
    stopped_at = json.loads((partial / "progress.json").read_text())["resume_from_s"]
    assert stopped_at >= 0.2 * 454 - 25, stopped_at  # the link timeout (10 s) is lost too, and a hold
    _experiment_over_lcm(
        url, _emulator(url, "--trials", 1, "--out", tmp_path / "emu2", text=LENIENT), out, "--resume"
    )
    summary = json.loads((out / "experiment.json").read_text())
    first, second = summary["parts"]
    assert "lost link" in first["ended"] and second["ended"] == "complete"
    assert first["lcm_log"] == "run_part1.lcmlog" and (out / "run_part1.lcmlog").stat().st_size > 0
    assert (out / "run.lcmlog").stat().st_size > 0 and not partial.exists()
    rec = read_csv(out / "excitation.csv")
    assert rec.chamber is not None and rec.settle[rec.t >= stopped_at - 1e-9][:10].all()
    assert np.isfinite(rec.tip[rec.t < stopped_at - 1e-9]).all(axis=1).sum() > 0.8 * stopped_at / 0.2


@pytest.mark.slow
@needs_multicast
def test_an_experiment_killed_over_lcm_keeps_its_checkpoint_with_the_rigs_telemetry_and_run_log(tmp_path):
    """``kill -9`` of the experiment on the controller's side of LCM: the
    checkpoint holds the rig's chamber telemetry received so far, and on
    ``--resume`` the killed part's run log (left where it was being written)
    becomes ``run_part1.lcmlog`` of the finished experiment."""
    import signal

    from softarm_drake.modelfit.records import read_csv

    out, log = tmp_path / "exc", tmp_path / "exp.log"
    url, emu, exp = _experiment_against_emulator(tmp_path, out, log)
    partial = tmp_path / "exc.partial"
    checkpointed = (partial / "progress.json").is_file
    code = _stop_at(log, exp, 30, lambda: exp.send_signal(signal.SIGKILL), emu, also=checkpointed)
    assert code == -signal.SIGKILL, log.read_text()
    progress = json.loads((partial / "progress.json").read_text())
    stopped_at = progress["resume_from_s"]
    _check_checkpoint(progress["parts"][0], stopped_at, 15.0)
    kept = read_csv(partial / "excitation.csv")
    assert kept.chamber is not None and np.isfinite(kept.chamber[~kept.settle]).all()  # the rig's telemetry
    taken = tmp_path / "part1.lcmlog"
    taken.write_bytes(b"a part's log")
    p = run_module(
        "softarm_drake.fit_arm",
        *("experiment", "--scenario", DIAGRAMS / "rig.yaml", "--scenario-text", LENIENT, "--lcm-url", url),
        *("--out", out, "--resume", "--lcm-log", taken, "--quiet"),
    )
    assert p.returncode == 2 and "exists" in p.stderr and taken.read_bytes() == b"a part's log", p.stderr
    _experiment_over_lcm(
        url, _emulator(url, "--trials", 1, "--out", tmp_path / "emu2", text=LENIENT), out, "--resume"
    )
    first, second = json.loads((out / "experiment.json").read_text())["parts"]
    assert first["lcm_log"] == "run_part1.lcmlog" and (out / "run_part1.lcmlog").stat().st_size > 0
    assert second["ended"] == "complete" and (out / "run.lcmlog").stat().st_size > 0
    assert not partial.exists() and not (tmp_path / ".exc.run.lcmlog.partial").exists()
    rec = read_csv(out / "excitation.csv")
    np.testing.assert_array_equal(rec.chamber[: len(kept.t)], kept.chamber)


@pytest.mark.slow
def test_a_fit_interrupted_while_its_candidates_run_side_by_side_stops_and_writes_nothing(tmp_path, good_csv):
    """Ctrl-C in the chambers' stage, whose two starts run side by side
    (``--workers 2``): the command stops them, exits 130 and writes nothing."""
    import signal
    import subprocess
    import sys
    import time

    data, out, log = tmp_path / "exc.csv", tmp_path / "fit", tmp_path / "fit.log"
    data.write_text("\n".join(good_csv) + "\n")
    cmd = [sys.executable, "-m", "softarm_drake.fit_arm", "fit", "--data", str(data), "--out", str(out)]
    with open(log, "w") as f:
        proc = subprocess.Popen([*cmd, "--workers", "2"], stdout=f, stderr=subprocess.STDOUT, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 600
        while "stage 2/3" not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, log.read_text()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=300) == 130, log.read_text()
    finally:
        proc.kill()
    assert "interrupted" in log.read_text()
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["exc.csv", "fit.log"]
