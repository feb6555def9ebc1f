"""The camera node (``camera serve``, ``docs/camera.md``): video files of a
rendered trial served over LCM as a real rig's camera node serves its
cameras; following the controller's trials; bad sources; and the whole rig
loop closed through the vision (the emulator with the rendered camera)."""

import csv
import json
import threading
import time

import cv2
import numpy as np
import pytest

from softarm_drake import camera, simulate
from softarm_drake.config.scenario import load_scenario
from softarm_drake.resources import builtin_camera_dir
from softarm_drake.rig import messages as m
from softarm_drake.rig.transport import LcmBus
from softarm_drake.vision.video import SUFFIX

from .conftest import DIAGRAMS, needs_rendering, run_module
from .test_rig import _free_url, _simulate_rig, _spawn, run_lockstep_pair, wait_for

pytestmark = needs_rendering  # every test here renders with Drake's VTK engine

RENDERED = DIAGRAMS / "paper_control_test_rendered.yaml"


@pytest.fixture(scope="module")
def rendered_trial(tmp_path_factory):
    """One rendered 6 s trial with its camera videos and true tip."""
    out = tmp_path_factory.mktemp("rendered") / "run"
    code = simulate.main(
        [
            "--scenario",
            str(RENDERED),
            "--trials",
            "1",
            "--duration",
            "6",
            "--camera-video",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    truth = {}
    with (out / "trajectory.csv").open() as f:
        for row in csv.DictReader(f):
            truth[round(float(row["t_s"]), 4)] = [float(row[f"true_{a}_m"]) for a in "xyz"]
    videos = [out / "camera_video" / f"{c}_trial01{SUFFIX}" for c in ("cam_x", "cam_y")]
    return videos, truth


class Listener:
    """Every tip message on ``url``, collected by a thread."""

    def __init__(self, url):
        self.bus = LcmBus(url)
        self.messages = []
        self.bus.subscribe(
            "SOFTARM_TIP_MEASUREMENT", lambda d: self.messages.append(m.tip_measurement_t.decode(d))
        )
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            self.bus.poll(20)

    def close(self):
        self.stop.set()
        self.thread.join(timeout=10)


class BridgeStandIn(Listener):
    """What the serial bridge adds on a real rig, as far as this test needs:
    the final rig status of each trial, sent when END_TRIAL comes."""

    def __init__(self, url):
        super().__init__(url)
        self.bus.subscribe("SOFTARM_VALVE_COMMAND", self._command)

    def _command(self, data):
        msg = m.valve_command_t.decode(data)
        if msg.mode == m.MODE_END_TRIAL:
            status = m.make_status(t_s=msg.utime * 1e-6, trial=msg.trial, sequence=10_000, final=True)
            self.bus.publish("SOFTARM_RIG_STATUS", status.encode())


@pytest.mark.slow
def test_serving_video_files_of_a_rendered_trial(tmp_path, rendered_trial):
    videos, truth = rendered_trial
    url = _free_url()
    listener = Listener(url)
    try:
        args = ["serve", "--calibration", builtin_camera_dir(), "--video", videos[0], "--video", videos[1]]
        launched = time.time()  # before the node's clock starts: frame k is read k/fps after that, or later
        proc = run_module(
            "softarm_drake.camera",
            *args,
            "--trial",
            1,
            "--lcm-url",
            url,
            "--out",
            tmp_path / "o",
            "--quiet",
            "--rerun-view",
            "save",
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr
        wait_for(lambda: len(listener.messages) >= 30, 30, "the served frames")
    finally:
        listener.close()
    msgs = sorted(listener.messages, key=lambda x: x.sequence)
    assert [x.sequence for x in msgs] == list(range(30))
    rig = load_scenario(DIAGRAMS / "rig.yaml").rig
    for k, msg in enumerate(msgs):
        assert msg.trial == 1 and msg.valid
        assert msg.capture_time_s == pytest.approx(0.2 * k, abs=1e-9)  # the files' frame rate
        assert m.check_measurement(msg, rig, 1) == ""  # the controller side accepts it
        true = np.array(truth[round(0.2 * k, 4)])
        assert np.linalg.norm(np.array(msg.position_m) - true) < 1e-3
    # paced at the files' rate: a lower bound on the last frame's send time from the launch, which
    # holds however slow the machine is (a span between two sends would include their processing)
    assert msgs[-1].wall_utime * 1e-6 - launched >= 29 * 0.2
    s = json.loads((tmp_path / "o" / "serve.json").read_text())
    assert s["frames_published"] == 30 and s["frames_valid"] == 30 and s["fps"] == pytest.approx(5.0)
    assert s["stopped"] == "end of the video" and (tmp_path / "o" / "serve.png").is_file()
    # --rerun-view: each frame set in Rerun, the ball drawn where it was found, the tip it gave
    from softarm_drake.viz.rerun_view import read_rrd

    assert s["rerun_view"]["file"] == "run.rrd"
    rrd = read_rrd(tmp_path / "o" / "run.rrd")
    for cam in ("cam_x", "cam_y"):
        assert len(rrd[f"/world/cameras/{cam}/image"]["trial_time"]) == 30
        assert all(len(p) == 1 for p in rrd[f"/world/cameras/{cam}/image/detection"]["Points2D:positions"])
    tips = rrd["/plots/tip/measured"]
    assert list(tips["trial_time"]) == [round(x.capture_time_s * 1e9) for x in msgs]
    assert np.allclose(np.array(tips["Scalars:scalars"], float), [x.position_m for x in msgs], rtol=0, atol=0)


def test_the_node_follows_the_controllers_trials_and_stops_on_shutdown(tmp_path, rendered_trial):
    videos, _ = rendered_trial
    url = _free_url()
    listener = Listener(url)
    log = tmp_path / "serve.log"
    node = _spawn(
        "softarm_drake.camera",
        *("serve", "--calibration", builtin_camera_dir(), "--video", videos[0], "--video", videos[1]),
        *("--lcm-url", url, "--out", tmp_path / "o", "--quiet"),
        log=log,
    )
    try:
        start = m.make_command(t_s=0.0, trial=4, sequence=0, measurement_sequence=-1, pressures=[0.0] * 5)

        def started():
            listener.bus.publish("SOFTARM_VALVE_COMMAND", start.encode())  # as the controller repeats it
            return bool(listener.messages)

        wait_for(started, 60, "the first frame of trial 4")
        first = listener.messages[0]
        assert first.trial == 4 and first.sequence == 0 and first.capture_time_s >= 0  # the trial's clock
        stop = m.make_command(
            t_s=0.0, trial=0, sequence=-1, measurement_sequence=-1, pressures=[0.0] * 5, mode=m.MODE_SHUTDOWN
        )

        def stopped():
            listener.bus.publish("SOFTARM_VALVE_COMMAND", stop.encode())
            return node.poll() is not None

        wait_for(stopped, 60, "the node to stop")
        assert node.returncode == 0, log.read_text()
    finally:
        node.kill()
        listener.close()
    s = json.loads((tmp_path / "o" / "serve.json").read_text())
    assert s["stopped"] == "SHUTDOWN from the controller" and s["trials"] == [4]
    assert s["frames_waiting_for_a_trial"] >= 0 and s["frames_published"] >= 1


def test_bad_sources_exit_2_naming_them(tmp_path, rendered_trial, capsys):
    videos, _ = rendered_trial
    cal = ["serve", "--calibration", builtin_camera_dir(), "--out", tmp_path / "o", "--quiet"]
    assert camera.main([*cal, "--video", tmp_path / "missing.mkv", "--video", videos[1]]) == 2
    assert "cannot open video" in capsys.readouterr().err
    assert camera.main([*cal, "--video", videos[0]]) == 2  # one source for two cameras
    assert "1 source(s) for 2 camera(s)" in capsys.readouterr().err
    assert camera.main([*cal, "--device", "97", "--device", "98"]) == 2
    assert "cannot open camera device 97" in capsys.readouterr().err
    small = tmp_path / f"small{SUFFIX}"
    w = cv2.VideoWriter(str(small), cv2.VideoWriter_fourcc(*"FFV1"), 5.0, (320, 240))
    for _ in range(3):
        w.write(np.zeros((240, 320, 3), np.uint8))
    w.release()
    assert camera.main([*cal, "--video", small, "--video", small, "--trial", "1"]) == 2
    assert "image is 320x240 but its calibration is 640x480" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_the_rig_loop_closes_through_the_vision(tmp_path):
    """The emulator with camera: !Rendered (its tip measurements come from
    rendered pairs and the TipTracker) and the controller over LCM, lockstep:
    3 trials of the control test reach the paper target."""
    run_lockstep_pair(tmp_path, trials=3, emu_scenario=DIAGRAMS / "rig_emulator_rendered.yaml", wait_s=120)
    s = json.loads((tmp_path / "rig" / "summary.json").read_text())
    assert s["rig"]["link_fault"] is None and s["ground_truth"] == "emulator"
    for t in s["trials"]:
        assert all(abs(e) <= 2e-3 for e in t["final_error_m"]), t["trial"]
        assert all(r is not None for r in t["reach_time_s"])
    assert max(s["camera"]["tip_error_max_m"].values()) <= 2e-3
    emu_summary = json.loads((tmp_path / "emu" / "emulator.json").read_text())
    assert emu_summary["camera"]["kind"] == "rendered"
    assert emu_summary["camera"]["tracker_frames"]["valid"] == 3 * 150


def test_an_interrupted_node_still_says_what_it_did(tmp_path, rendered_trial):
    import signal

    videos, _ = rendered_trial
    log = tmp_path / "serve.log"
    node = _spawn(
        "softarm_drake.camera",
        *("serve", "--calibration", builtin_camera_dir(), "--video", videos[0], "--video", videos[1]),
        *("--lcm-url", _free_url(), "--out", tmp_path / "o", "--quiet"),
        log=log,
    )
    try:
        wait_for(lambda: "serving 2 camera(s)" in log.read_text(), 60, "the node to start")
        node.send_signal(signal.SIGINT)
        assert node.wait(timeout=60) == 130, log.read_text()
    finally:
        node.kill()
    s = json.loads((tmp_path / "o" / "serve.json").read_text())
    assert s["stopped"] == "interrupted (Ctrl-C)" and s["frames_published"] == 0  # no trial had started


@pytest.mark.slow
def test_the_controller_over_lcm_runs_on_the_nodes_frames(tmp_path, rendered_trial):
    """The node following a real-time controller (``station: rig``,
    ``lockstep: false``) with the rendered trial's videos: the controller's
    link takes every frame, 30 in the 6 s trial, and reports no fault."""
    import yaml

    videos, _ = rendered_trial
    url = _free_url()
    scenario = tmp_path / "rig_rt.yaml"
    scenario.write_text(
        yaml.safe_dump(
            {
                "name": "rig_real_time",
                "station": "rig",
                "task": {"trials": 1, "trial_duration_s": 6.0},
                "rig": {"lockstep": False, "link_timeout_s": 10.0, "startup_timeout_s": 60.0},
            }
        )
    )
    log = tmp_path / "serve.log"
    node = _spawn(
        "softarm_drake.camera",
        *("serve", "--calibration", builtin_camera_dir(), "--video", videos[0], "--video", videos[1]),
        *("--lcm-url", url, "--out", tmp_path / "o", "--quiet"),
        log=log,
    )
    bridge = BridgeStandIn(url)  # the valve side of the rig answers the trial's end
    try:
        wait_for(lambda: "serving 2 camera(s)" in log.read_text(), 60, "the node to start")
        rig = _simulate_rig(url, tmp_path / "rig", scenario=scenario)
        assert rig.returncode == 0, rig.stderr + log.read_text()
    finally:
        node.kill()
        bridge.close()
    s = json.loads((tmp_path / "rig" / "summary.json").read_text())
    assert s["rig"]["link_fault"] is None and s["rig"]["mode"] == "real time"
    assert s["rig"]["tip_messages_received"] >= 30 and s["rig"]["tip_messages_missing"] == 0
    assert s["camera"]["frames_shown"] >= 29 and s["camera"]["frames_invalid"] == 0
