"""The command line: outputs, bad input (exit 2, nothing written), faults."""

import csv
import json
import shutil
import subprocess

import numpy as np
import pytest

from .conftest import DIAGRAMS, run_module, short_tmpdir_env


def test_package_lists_its_commands():
    proc = run_module("softarm_drake")
    assert proc.returncode == 0
    from softarm_drake.__main__ import COMMANDS

    for name, _ in COMMANDS:
        assert f"  {name} " in proc.stdout
        assert run_module(f"softarm_drake.{name}", "--help").returncode == 0, name


def _subcommands(parser):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def test_every_sub_command_answers_help_and_a_missing_argument(capsys):
    """``--help`` of every command and sub-command exits 0; a sub-command
    called without its required arguments exits 2 with argparse's one-line
    error, never a traceback (argparse's own formatting included: a tuple
    metavar on a positional crashed it on Python < 3.12)."""
    import importlib

    from softarm_drake.__main__ import COMMANDS

    for name, _ in COMMANDS:
        module = importlib.import_module(f"softarm_drake.{name}")
        parser = module.build_parser()
        for sub, sub_parser in [(None, parser), *_subcommands(parser).items()]:
            argv = [] if sub is None else [sub]
            with pytest.raises(SystemExit) as exit_info:
                parser.parse_args([*argv, "--help"])
            assert exit_info.value.code == 0, (name, sub)
            assert "usage:" in capsys.readouterr().out
            required = [
                a for a in sub_parser._actions if a.required or (not a.option_strings and a.nargs not in "?*")
            ]
            if sub is None or not required:
                continue
            with pytest.raises(SystemExit) as exit_info:
                parser.parse_args(argv)
            assert exit_info.value.code == 2, (name, sub)
            err = capsys.readouterr().err.strip().splitlines()
            assert err[-1].startswith(f"{sub_parser.prog}: error: "), (name, sub, err)


def test_every_command_that_takes_a_scenario_takes_scenario_text():
    import importlib

    from softarm_drake.__main__ import COMMANDS

    for name, _ in COMMANDS:
        parser = importlib.import_module(f"softarm_drake.{name}").build_parser()
        for sub_parser in [parser, *_subcommands(parser).values()]:
            flags = {f for a in sub_parser._actions for f in a.option_strings}
            if "--scenario" in flags:
                assert "--scenario-text" in flags, (name, sub_parser.prog)


def test_scenario_text_is_layered_over_the_file_and_checked(tmp_path, capsys):
    """hardware_sim's layering: the text's keys override the file's, nested
    sections merge key by key; the run writes the scenario it ran, which
    reproduces it; a bad key exits 2 naming it and writes nothing."""
    from softarm_drake import simulate

    text = "{task: {trials: 2, trial_duration_s: 3.0}, controller: {ilc: {q_cutoff_hz: 0.3}}}"
    out = tmp_path / "a"
    assert simulate.main(["--scenario-text", text, "--out", out, "--quiet"]) == 0
    a = json.loads((out / "summary.json").read_text())
    assert len(a["trials"]) == 2 and a["trial_duration_s"] == 3.0
    assert a["target_m"] == [0.100, 0.110, 0.670]  # the file's, untouched
    ran = (out / a["scenario_yaml"]).read_text()
    assert "q_cutoff_hz: 0.3" in ran
    again = tmp_path / "b"
    assert simulate.main(["--scenario", out / "scenario.yaml", "--out", again, "--quiet"]) == 0
    b = json.loads((again / "summary.json").read_text())
    assert [t["rmse_m"] for t in b["trials"]] == [t["rmse_m"] for t in a["trials"]]
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert simulate.main(["--scenario-text", "{task: {trails: 3}}", "--out", bad, "--quiet"]) == 2
    assert "unknown scenario key 'task.trails'; did you mean 'trials'?" in capsys.readouterr().err
    assert not bad.exists()


def test_simulate_help_has_examples():
    proc = run_module("softarm_drake.simulate", "--help")
    assert proc.returncode == 0
    assert "examples:" in proc.stdout and "--record" in proc.stdout and "--meshcat-host" in proc.stdout


def test_short_run_writes_every_output(tmp_path):
    out = tmp_path / "run"
    proc = run_module("softarm_drake.simulate", "--trials", "2", "--duration", "8", "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "scenario",
        "start_m",
        "target_m",
        "control_period_s",
        "trial_duration_s",
        "ilc_law",
        "pressure_limit_pa",
        "trials",
        "trajectory_file",
    ):
        assert key in summary
    assert summary["ilc_law"] == "norm_optimal" and len(summary["trials"]) == 2
    t1 = summary["trials"][0]
    for key in (
        "trial",
        "rmse_m",
        "reach_time_s",
        "settle_time_s",
        "final_error_m",
        "max_pressure_pa",
        "vented",
    ):
        assert key in t1
    assert len(t1["rmse_m"]) == 3 and len(t1["max_pressure_pa"]) == 5
    for name in ("trials.png", "rmse.png", "diagram.dot", summary["trajectory_file"]):
        assert (out / name).stat().st_size > 0
    if shutil.which("dot"):
        assert (out / "diagram.svg").read_text().lstrip().startswith("<?xml")
    with (out / summary["trajectory_file"]).open() as f:
        rows = list(csv.DictReader(f))
    assert {r["trial"] for r in rows} == {"1", "2"}
    assert "true_x_m" in rows[0] and "measured_x_m" in rows[0] and "chamber_b4_pa" in rows[0]
    # the summary's RMSE is that of the true tip the CSV holds (6 significant digits there)
    for k, trial in enumerate(summary["trials"], start=1):
        tip = np.array([[float(r[f"true_{a}_m"]) for a in "xyz"] for r in rows if r["trial"] == str(k)])
        rmse = np.sqrt(np.mean((tip - summary["target_m"]) ** 2, axis=0))
        np.testing.assert_allclose(trial["rmse_m"], rmse, rtol=1e-4)


def bad_scenario(tmp_path, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "args, message",
    [
        (["--target", "0.3", "0.3", "0.7"], "outside the reachable workspace"),
        (["--target", "0.0", "0.0", "0.5"], "z in [0.574, 0.990] m"),
        (["--trials", "0"], "--trials must be >= 1"),
        (["--target", "nan", "0", "0.6"], "--target must be finite"),
        (["--duration", "-3"], "--duration"),
        (["--scenario", "no/such/file.yaml"], "scenario file not found"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    proc = run_module("softarm_drake.simulate", *args, "--out", out, "--quiet")
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "controller:\n  kpp: [1, 2, 3]\n",
            "unknown scenario key 'controller.kpp'; did you mean 'kp'?",
        ),
        ("arm:\n  rest_length: 0.3\n", "unknown scenario key 'arm.rest_length'"),
        ("task:\n  target_m: [0.1, .nan, 0.7]\n", "task.target_m must be 3 finite numbers"),
        ("controller:\n  pressure_limit_pa: [25000, -1, 1, 1, 1]\n", "pressure_limit_pa"),
        ("task: [1, 2\n", "not valid YAML"),
        ("arm:\n  gravity_m_s2: heavy\n", "bad.yaml"),
    ],
)
def test_bad_scenario_files_exit_2_naming_the_key(tmp_path, text, message):
    path = bad_scenario(tmp_path, text)
    out = tmp_path / "out"
    proc = run_module("softarm_drake.simulate", "--scenario", path, "--out", out, "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert not out.exists()


@pytest.mark.slow
def test_camera_dropout_vents_and_the_summary_says_so(tmp_path):
    out = tmp_path / "fault"
    proc = run_module(
        "softarm_drake.simulate",
        "--scenario",
        DIAGRAMS / "camera_dropout.yaml",
        "--out",
        out,
        "--quiet",
    )
    assert proc.returncode == 3
    assert "vented all channels" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    trial = summary["trials"][0]
    assert summary["any_vented"] and trial["vented"]
    assert "no valid tip measurement" in trial["vent_reason"]
    with (out / "trajectory.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if float(r["t_s"]) >= 12.1]
    cmd = np.array([[float(r[f"command_{c}_pa"]) for c in ("pea", "b1", "b2", "b3", "b4")] for r in rows])
    assert np.all(cmd == 0)  # every channel vented after the 8 s + 1 s timeout


@pytest.mark.browser
@pytest.mark.skipif(
    shutil.which("chromium") is None, reason="Chromium not installed (apt-get install chromium)"
)
@pytest.mark.slow
def test_meshcat_recording_renders_in_headless_chromium(tmp_path):
    from PIL import Image

    html = tmp_path / "run.html"
    proc = run_module(
        "softarm_drake.simulate",
        "--trials",
        "2",
        "--duration",
        "6",
        "--record",
        html,
        "--out",
        tmp_path / "o",
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    assert html.stat().st_size > 10_000
    shot = tmp_path / "shot.png"
    with short_tmpdir_env() as chromium_env:
        subprocess.run(
            [
                "chromium",
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={tmp_path / 'profile'}",
                "--window-size=900,700",
                "--virtual-time-budget=8000",
                f"--screenshot={shot}",
                html.as_uri(),
            ],
            capture_output=True,
            timeout=180,
            check=True,
            env=chromium_env,  # its singleton socket in a directory removed afterwards, not in /tmp
        )
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    yellow = (r > 180) & (g > 150) & (b < 90)  # the tip ball
    green = (g > r + 40) & (g > b + 40)  # the target
    assert img.std() > 10 and yellow.sum() > 20 and green.sum() > 20


def test_meshcat_listens_on_localhost_by_default():
    from softarm_drake.viz.meshcat_viz import make_meshcat

    meshcat = make_meshcat()
    assert meshcat.web_url().startswith("http://localhost:")


@pytest.mark.parametrize(
    "scenario, args, refused",
    [
        ("paper_obstacle_tracking", ["--trials", "3"], "--trials does not apply to tracking scenarios"),
        ("paper_obstacle_tracking", ["--target", "0.1", "0.1", "0.7"], "--target does not apply to tracking"),
        ("paper_obstacle_tracking", ["--knowledge", "k.kdb"], "--knowledge does not apply to tracking"),
        (
            "paper_control_test",
            ["--scene", "paper_scene"],
            "--scene does not apply to control-test scenarios",
        ),
        ("paper_control_test", ["--planner", "bitstar"], "--planner does not apply to control-test"),
    ],
)
def test_an_option_that_does_not_apply_is_refused_never_ignored(tmp_path, scenario, args, refused):
    out = tmp_path / "o"
    proc = run_module("softarm_drake.simulate", "--scenario", scenario, *args, "--out", out, "--quiet")
    assert proc.returncode == 2 and refused in proc.stderr, proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("module", ["simulate", "rig_emulator", "knowledge build"])
def test_a_finger_scenario_is_refused_by_name_by_the_arm_commands(tmp_path, module, capsys):
    from softarm_drake import knowledge, rig_emulator, simulate

    main = {"simulate": simulate.main, "rig_emulator": rig_emulator.main, "knowledge build": knowledge.main}[
        module
    ]
    argv = ["build"] if module == "knowledge build" else []
    out = tmp_path / "o"
    code = main([*argv, "--scenario", "finger_actuator", "--out", out, "--quiet"])
    assert code == 2
    assert "this is a finger-actuator scenario" in capsys.readouterr().err
    assert not out.exists()


def test_scenario_keys_that_moved_say_where_they_went(tmp_path):
    path = bad_scenario(tmp_path, "simulation:\n  integrator: runge_kutta2\n")
    proc = run_module("softarm_drake.simulate", "--scenario", path, "--out", tmp_path / "o")
    assert proc.returncode == 2
    assert "'simulation.integrator' has moved: it is now 'simulator_config.integration_scheme'" in proc.stderr
    from softarm_drake.config.scenario import load_scenario
    from softarm_drake.errors import InputError

    with pytest.raises(InputError, match="'visualization' has moved: it is now 'meshcat'"):
        load_scenario(bad_scenario(tmp_path, "visualization:\n  trail: false\n"))
    path = bad_scenario(tmp_path, "simulator_config:\n  integration_scheme: runge_kutta9\n")
    proc = run_module("softarm_drake.simulate", "--scenario", path, "--out", tmp_path / "o")
    assert proc.returncode == 2 and "simulator_config.integration_scheme 'runge_kutta9'" in proc.stderr
    path = bad_scenario(tmp_path, "simulator_config:\n  accuracyy: 1e-3\n")
    proc = run_module("softarm_drake.simulate", "--scenario", path, "--out", tmp_path / "o")
    assert proc.returncode == 2 and "'simulator_config.accuracyy'; did you mean 'accuracy'?" in proc.stderr


@pytest.mark.slow
def test_graphviz_draws_the_diagram_that_ran_for_tracking_too(tmp_path):
    dot = tmp_path / "d.dot"
    proc = run_module(
        "softarm_drake.simulate",
        "--scenario",
        "paper_obstacle_tracking",
        "--duration",
        "1",
        "--graphviz",
        dot,
        "--out",
        tmp_path / "o",
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    for text in (dot.read_text(), (tmp_path / "o" / "diagram.dot").read_text()):
        assert "TimedPathSource" in text  # the timed path source (timing: !Timed) drives the target
        assert "body_monitor" in text  # the obstacles' monitor is in the Diagram that ran


def test_a_background_writer_writes_the_latest_and_reports_a_failure_once(capsys):
    """While one write runs, later submissions replace each other: only the
    latest runs after it; a write that raises is reported once on stderr and
    the writer goes on; ``close`` waits for the running write and then the
    waiting one, and ignores later ones. Driven by events, not times."""
    import threading
    import time

    from softarm_drake.io.outputs import BackgroundWriter

    started, release, done = threading.Event(), threading.Event(), []
    w = BackgroundWriter("the test's checkpoint")

    def first():
        started.set()
        assert release.wait(timeout=60)
        done.append(1)

    w.submit(first)
    assert started.wait(timeout=60)
    for k in (2, 3, 4):  # while the first runs: each replaces the one waiting
        w.submit(lambda k=k: done.append(k))
    ran = threading.Event()

    def fails():
        ran.set()
        raise OSError("disk full")

    w.submit(fails)
    release.set()
    assert ran.wait(timeout=60)
    again = threading.Event()
    w.submit(lambda: (done.append(5), again.set()))
    assert again.wait(timeout=60)
    assert done == [1, 5]
    blocked, release = threading.Event(), threading.Event()
    w.submit(lambda: (blocked.set(), release.wait(timeout=60), done.append(6)))
    assert blocked.wait(timeout=60)
    w.submit(lambda: done.append(7))  # waiting when close comes: written after the running one

    def release_once_closing():  # the running write ends only once close is waiting for it
        deadline = time.monotonic() + 60
        while not w._closed and time.monotonic() < deadline:
            time.sleep(0.01)
        release.set()

    threading.Thread(target=release_once_closing).start()
    assert w.close() == "OSError: disk full"
    assert done == [1, 5, 6, 7]  # close waited for the running write and the waiting one
    w.submit(lambda: done.append(8))  # after close: ignored
    assert done == [1, 5, 6, 7]
    err = capsys.readouterr().err
    assert err.count("warning: the test's checkpoint failed (OSError: disk full); the run goes on") == 1
