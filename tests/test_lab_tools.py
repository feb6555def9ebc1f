"""The lab's own tools: a run as a ROS 2 bag (MCAP, read back with ``mcap``
and decoded with ``mcap-ros2-support``) and as a Rerun recording (read back
with Rerun's own ``RrdReader``), each checked value for value against the
run's ``trajectory.csv``; the served web viewer seen connecting from
headless Chromium. The rig run's bag (every LCM message) is in
``test_replay.py``, which shares its recorded run."""

import csv
import json
import shutil
import subprocess
import time

import numpy as np
import pytest

from .conftest import needs_rendering, run_module, short_tmpdir_env
from .test_rig import needs_multicast, run_lockstep_pair


def _trajectory(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    out = {}
    for r in rows:
        out.setdefault(int(r["trial"]), []).append(r)
    return out


def _col(rows, names):
    return np.array([[float(r[n]) for n in names] for r in rows])


def _bag(path, topics=None):
    """{topic: [(log_time, publish_time, decoded message)]} with the ROS 2 decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert summary.schemas[ch.schema_id].encoding == "ros2msg"
        for _, channel, message, ros in reader.iter_decoded_messages(topics=topics, log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, ros))
    return out


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_ros2_definitions_round_trip_through_cdr(tmp_path):
    """Every message type the bag uses encodes from its definition and
    decodes back to the same values (the schema text is what a reader gets)."""
    from mcap_ros2.writer import Writer

    from softarm_drake.arm.params import ArmParams
    from softarm_drake.io import ros2_msgs
    from softarm_drake.replaying.bag import _joints, _point, arm_markers

    path = tmp_path / "t.mcap"
    samples = {
        "geometry_msgs/PointStamped": _point(1_500_000_000, [0.1, -0.2, 0.7]),
        "sensor_msgs/JointState": _joints(7, ["pea", "b1"], effort=[1.5, 2.5]),
        "visualization_msgs/MarkerArray": {"markers": arm_markers(9, [0.3, 0.1, -0.2], ArmParams())},
        "diagnostic_msgs/DiagnosticArray": {
            "header": ros2_msgs.header(3, "A"),
            "status": [
                {
                    "level": 2,
                    "name": "rig",
                    "message": "FAULT",
                    "hardware_id": "x",
                    "values": [{"key": "k", "value": "v"}],
                }
            ],
        },
        "rcl_interfaces/Log": {
            "stamp": ros2_msgs.stamp(5),
            "level": 40,
            "name": "n",
            "msg": "vent",
            "file": "",
            "function": "",
            "line": 0,
        },
        "std_msgs/Float64": {"data": -0.004},
    }
    with open(path, "wb") as f:
        w = Writer(f)
        for k, (kind, msg) in enumerate(samples.items()):
            name, text = ros2_msgs.schema(kind)
            assert name == kind.replace("/", "/msg/")
            w.write_message(f"/t{k}", w.register_msgdef(name, text), msg, log_time=k, publish_time=k)
        w.finish()
    got = _bag(path)
    p = got["/t0"][0][2]
    assert (p.point.x, p.point.y, p.point.z, p.header.frame_id) == (0.1, -0.2, 0.7, "A")
    assert _ns(p.header.stamp) == 1_500_000_000
    j = got["/t1"][0][2]
    assert list(j.name) == ["pea", "b1"] and list(j.effort) == [1.5, 2.5] and list(j.position) == []
    markers = got["/t2"][0][2].markers
    assert [mk.type for mk in markers] == [3, 3, 2, 2]  # two cylinders, the PBA and the tip ball
    assert markers[0].scale.z == pytest.approx(0.3)  # PEA1 as long as the configuration says
    assert got["/t3"][0][2].status[0].values[0].value == "v"
    assert got["/t4"][0][2].msg == "vent" and got["/t5"][0][2].data == -0.004


@pytest.fixture(scope="module")
def control_run(tmp_path_factory):
    """Two short control-test trials with both tools on."""
    tmp = tmp_path_factory.mktemp("lab")
    proc = run_module(
        "softarm_drake.simulate",
        "--trials", "2", "--duration", "8", "--out", tmp / "o", "--quiet",
        "--mcap", tmp / "run.mcap", "--rerun-view", "save",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return tmp


def test_the_rerun_recording_holds_the_run_as_trajectory_csv_does(control_run):
    from softarm_drake.viz.rerun_view import read_rrd

    summary = json.loads((control_run / "o" / "summary.json").read_text())
    assert summary["rerun_view"]["file"] == "run.rrd" and summary["rerun_view"]["served"] is None
    rrd = read_rrd(control_run / "o" / "run.rrd")
    for entity in (
        "/world/arm", "/world/tip/measured", "/world/tip/true", "/world/target", "/plots/tip/measured",
        "/plots/tip/target", "/plots/tip/true", "/plots/tip/error", "/plots/pressure/command",
        "/plots/pressure/chamber", "/plots/controller/vented", "/events",
    ):  # fmt: skip
        assert entity in rrd, entity
    traj = _trajectory(control_run / "o" / "trajectory.csv")
    for trial, rows in traj.items():
        t_ns = np.array([round(float(r["t_s"]) * 1e9) for r in rows])
        for entity, cols in (
            ("/plots/tip/target", [f"target_{a}_m" for a in "xyz"]),
            ("/plots/tip/true", [f"true_{a}_m" for a in "xyz"]),
            ("/plots/pressure/command", [f"command_{c}_pa" for c in ("pea", "b1", "b2", "b3", "b4")]),
            ("/plots/pressure/chamber", [f"chamber_{c}_pa" for c in ("pea", "b1", "b2", "b3", "b4")]),
            ("/plots/tip/measured", [f"measured_{a}_m" for a in "xyz"]),
        ):
            e = rrd[entity]
            mine = e["trial"] == trial
            values = np.array([v for v, k in zip(e["Scalars:scalars"], mine, strict=True) if k], float)
            times = e["trial_time"][mine]
            want = _col(rows, cols)
            keep = np.all(np.isfinite(want), axis=1)
            # every finite row of the CSV is in the recording at its time, equal to the CSV's 6 digits
            assert list(times) == list(t_ns[keep]), entity
            assert np.allclose(values, want[keep], rtol=5e-6, atol=1e-12), entity
        # run_time lays the trials end to end
        e = rrd["/plots/tip/target"]
        mine = e["trial"] == trial
        assert np.all(e["run_time"][mine] - e["trial_time"][mine] == round((trial - 1) * 8e9))
    texts = [t for batch in rrd["/events"]["TextLog:text"] for t in batch]
    assert any("trial 2 ended at 8.00 s" in t for t in texts)
    assert rrd["/plots/tip/measured"]["static"]["SeriesLines:names"] == ["x", "y", "z"]


def test_the_bag_of_a_simulated_run_holds_its_signals(control_run):
    traj = _trajectory(control_run / "o" / "trajectory.csv")
    summary = json.loads((control_run / "o" / "summary.json").read_text())
    bag = _bag(control_run / "run.mcap")
    assert {t: v["messages"] for t, v in summary["mcap"]["topics"].items()} == {
        t: len(v) for t, v in bag.items()
    }
    t0 = summary["mcap"]["run_start_ns"]
    rows = traj[1]
    target = [(m[0], m[2]) for m in bag["/softarm/target"]][: len(rows)]
    for (log_time, msg), r in zip(target, rows, strict=True):
        assert log_time == _ns(msg.header.stamp) == t0 + round(float(r["t_s"]) * 1e9)
        assert msg.header.frame_id == "A"
        assert [msg.point.x, msg.point.y, msg.point.z] == pytest.approx(
            [float(r[f"target_{a}_m"]) for a in "xyz"], rel=5e-6
        )
    cmd = bag["/softarm/pressure/command"][: len(rows)]
    for (_, _, msg), r in zip(cmd, rows, strict=True):
        assert list(msg.name) == ["pea", "b1", "b2", "b3", "b4"]
        assert list(msg.effort) == pytest.approx(
            [float(r[f"command_{c}_pa"]) for c in ("pea", "b1", "b2", "b3", "b4")], rel=5e-6, abs=1e-9
        )
    # trial 2 starts where trial 1 ended, on the run clock
    second = bag["/softarm/target"][len(traj[1]) :]
    assert len(second) == len(traj[2]) and second[0][0] == t0 + 8_000_000_000  # trial 1 ended at 8 s
    assert {m[2].msg for m in bag["/rosout"]} >= {"trial 1 ended at 8.00 s", "trial 2 ended at 8.00 s"}
    assert len(bag["/softarm/arm"]) >= 2 * 8 * 10  # the body at 10 Hz
    assert "paper_control_test" in bag["/softarm/scenario"][0][2].data


@pytest.mark.slow
@needs_rendering
def test_a_rendered_tracking_run_in_both_tools(tmp_path):
    """Obstacles, the plan, the cameras (frames and poses) and the detected
    ball, in the bag and in the recording."""
    from softarm_drake.viz.rerun_view import read_rrd

    proc = run_module(
        "softarm_drake.simulate", "--scenario", "paper_obstacle_tracking_rendered", "--duration", "2",
        "--out", tmp_path / "o", "--quiet", "--mcap", tmp_path / "t.mcap", "--mcap-images",
        "--rerun-view", "save",
    )  # fmt: skip
    assert proc.returncode in (0, 3), proc.stderr
    bag = _bag(tmp_path / "t.mcap")
    assert len(bag["/softarm/obstacles"][0][2].markers) >= 1
    assert len(bag["/softarm/planned_path"][0][2].markers[0].points) >= 2
    frames = bag["/tf_static"][0][2].transforms
    assert {f.child_frame_id for f in frames} == {"cam_x_optical", "cam_y_optical", "cam_z_optical"}
    img = bag["/softarm/camera/cam_x/image"][0][2]
    assert img.encoding == "rgb8" and len(img.data) == img.height * img.step and img.step == 3 * img.width
    assert len(bag["/softarm/camera/cam_x/image"]) == len(bag["/softarm/tip/measured"])
    assert all(np.isfinite(m[2].data) for m in bag["/softarm/body_clearance"])
    rrd = read_rrd(tmp_path / "o" / "run.rrd")
    assert "/world/obstacles/0" in rrd and "/world/path/planned" in rrd
    assert "Pinhole:image_from_camera" in rrd["/world/cameras/cam_x"]["static"]
    assert len(rrd["/world/cameras/cam_x/image"]["trial_time"]) == len(bag["/softarm/camera/cam_x/image"])
    # the run's values: the truth and the target as trajectory.csv has them
    rows = _trajectory(tmp_path / "o" / "trajectory.csv")[1]
    for entity, prefix in (("/plots/tip/true", "true"), ("/plots/tip/target", "target")):
        values = np.array(rrd[entity]["Scalars:scalars"], float)
        assert list(rrd[entity]["trial_time"]) == [round(float(r["t_s"]) * 1e9) for r in rows]
        assert np.allclose(values, _col(rows, [f"{prefix}_{a}_m" for a in "xyz"]), rtol=5e-6), entity
    clearance = np.array(rrd["/plots/body_clearance"]["Scalars:scalars"], float)[:, 0]
    assert np.allclose(clearance, [m[2].data for m in bag["/softarm/body_clearance"]], rtol=0, atol=0)
    found = [
        p
        for c in ("cam_x", "cam_y", "cam_z")
        for p in rrd[f"/world/cameras/{c}/image/detection"]["Points2D:positions"]
        if p
    ]
    assert found, "the ball is drawn where the tracker found it (in the views it used)"


@pytest.mark.parametrize(
    "args, said",
    [
        (["--mcap-images"], "--mcap-images applies with --mcap FILE"),
        (["--mcap", "run.bag"], "--mcap: the file must end in .mcap"),
        (["--rerun-port", "9000"], "--rerun-port applies with --rerun-view"),
        (["--rerun-view", "--rerun-web-port", "0"], "--rerun-web-port must be a port number"),
        (
            ["--mcap", "x.mcap", "--mcap-images"],
            "--mcap-images needs the simulated station with camera: !Rendered",
        ),
    ],
)
def test_lab_tool_options_are_checked(tmp_path, args, said):
    proc = run_module("softarm_drake.simulate", "--trials", "1", "--out", tmp_path / "o", *args, cwd=tmp_path)
    assert proc.returncode == 2 and said in proc.stderr, proc.stderr
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob("*.mcap"))


def _cdp(ws_url, calls, *, listen_s, want):
    """Drive Chromium over its DevTools protocol (tornado's websocket client):
    send ``calls`` [(method, params)], then collect events for up to
    ``listen_s`` seconds or until ``want(event)``; returns (results, events)."""
    import asyncio

    from tornado.websocket import websocket_connect

    async def go():
        ws = await websocket_connect(ws_url, max_message_size=64 << 20)
        results, events = {}, []
        for i, (method, params) in enumerate(calls):
            ws.write_message(json.dumps({"id": i + 1, "method": method, "params": params}))
        deadline = time.monotonic() + listen_s
        while time.monotonic() < deadline:
            try:
                raw = await asyncio.wait_for(ws.read_message(), timeout=max(0.1, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if raw is None:
                break
            msg = json.loads(raw)
            if "id" in msg:
                results[msg["id"]] = msg.get("result", msg.get("error"))
            else:
                events.append(msg)
                if want(msg):
                    break
        ws.close()
        return results, events

    return asyncio.run(go())


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("chromium") is None, reason="Chromium not installed (apt-get install chromium)"
)
def test_the_served_web_viewer_connects_from_headless_chromium(tmp_path):
    """A short run served as ``--rerun-view`` serves it: the web viewer's page
    loads in headless Chromium and asks the run's gRPC server (127.0.0.1) for
    the recording."""
    import urllib.request

    from softarm_drake.viz import run_signals as rs
    from softarm_drake.viz.rerun_view import RerunSession, free_port

    session = RerunSession(tmp_path / "r.rrd", serve=True, name="browser test")
    tr = rs.TrialSignals(
        trial=1, start_s=0.0, duration_s=1.0,
        tip=rs.Series.of([0.5], [[0.0, 0.1, 0.7]], 3), tip_valid=np.array([True]),
        measured=rs.Series.of([0.0, 0.5], [[0.0, 0.1, 0.7]] * 2, 3),
        target=rs.Series.of([0.0, 0.5], [[0.1, 0.1, 0.7]] * 2, 3), command=rs.Series.empty(5),
        chamber=rs.Series.empty(5), valve=rs.Series.empty(5), true_tip=rs.Series.empty(3),
        configuration=rs.Series.empty(3), body_clearance=rs.Series.empty(1), events=[], source="run",
    )  # fmt: skip
    from softarm_drake.arm.params import ArmParams

    session.run_signals(rs.RunSignals(0, [tr]), ArmParams())
    session.rec.flush()
    grpc_port = session.url.split(":")[-1].split("/")[0]
    port = free_port()
    with short_tmpdir_env() as chromium_env:
        chrome = subprocess.Popen(
            [
                "chromium", "--headless", "--no-sandbox", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--enable-unsafe-swiftshader", "--use-angle=swiftshader", f"--remote-debugging-port={port}",
                f"--user-data-dir={tmp_path / 'profile'}", "about:blank",
            ],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env=chromium_env,  # its singleton socket in a directory removed afterwards, not in /tmp
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 60
            pages = None
            while time.monotonic() < deadline and pages is None:
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                        pages = [p for p in json.loads(r.read()) if p.get("type") == "page"]
                except OSError:
                    time.sleep(0.3)
            assert pages, "Chromium's DevTools endpoint did not come up"
            ws = pages[0]["webSocketDebuggerUrl"]
            webgl = "!!document.createElement('canvas').getContext('webgl2')"
            results, _ = _cdp(
                ws,
                [("Runtime.evaluate", {"expression": webgl, "returnByValue": True})],
                listen_s=10,
                want=lambda e: False,
            )
            if not results.get(1, {}).get("result", {}).get("value"):
                pytest.skip("headless Chromium cannot start WebGL 2 here (the viewer needs it)")
            _, events = _cdp(
                ws,
                [("Network.enable", {}), ("Page.navigate", {"url": session.viewer_url})],
                listen_s=120,
                want=lambda e: (
                    e.get("method") == "Network.requestWillBeSent"
                    and f"127.0.0.1:{grpc_port}" in e["params"]["request"]["url"]
                ),
            )
            urls = [
                e["params"]["request"]["url"]
                for e in events
                if e.get("method") == "Network.requestWillBeSent"
            ]
            assert any(u.startswith(session.viewer_url.split("?")[0]) for u in urls), urls[:5]
            assert any(f"127.0.0.1:{grpc_port}" in u for u in urls), urls[:20]
        finally:
            chrome.kill()
            chrome.wait(timeout=30)
            session.close(tmp_path / "run.rrd")


@pytest.mark.slow
@needs_multicast
def test_the_emulators_view_shows_what_it_simulated(tmp_path):
    """``rig_emulator --rerun-view save``: its own view (the true tip it
    simulated, the commands it applied) equals what it sent and received
    over LCM, trial by trial."""
    from softarm_drake.rig import messages as m
    from softarm_drake.rig.runlog import read_log
    from softarm_drake.viz.rerun_view import read_rrd

    run_lockstep_pair(tmp_path, trials=2, emu_args=("--rerun-view", "save"), wait_s=120)
    rrd = read_rrd(tmp_path / "emu" / "run.rrd")
    truths = {}
    commands = {}
    for e in read_log(tmp_path / "emu" / "run.lcmlog").events:
        if e.channel == "SOFTARM_EMULATOR_TRUTH":
            msg = m.emulator_truth_t.decode(e.data)
            for i in range(msg.n):
                truths[(msg.trial, round(msg.t_s[i] * 1e9))] = list(msg.true_tip_m[i])
        elif e.channel == "SOFTARM_VALVE_COMMAND":
            msg = m.valve_command_t.decode(e.data)
            if msg.mode == m.MODE_PRESSURE:
                commands[(msg.trial, msg.utime * 1000)] = list(msg.pressure_pa)
    e = rrd["/plots/tip/true"]
    keys = list(zip(e["trial"], e["trial_time"], strict=True))
    assert {k for k, _ in keys} == {1, 2}
    matched = [(truths[k], v) for k, v in zip(keys, e["Scalars:scalars"], strict=True) if k in truths]
    assert len(matched) >= 0.9 * len(truths)
    assert all(np.allclose(a, b, rtol=0, atol=1e-12) for a, b in matched)
    # the commands it applied: on the log grid, each the latest one received by then
    c = rrd["/plots/pressure/command"]
    for trial in (1, 2):
        mine = c["trial"] == trial
        for t_ns, v in zip(
            c["trial_time"][mine], (c["Scalars:scalars"][i] for i in np.flatnonzero(mine)), strict=True
        ):
            if (trial, t_ns) in commands and t_ns > 0:
                prev = max(k for k in commands if k[0] == trial and k[1] < t_ns)
                assert v in (commands[(trial, t_ns)], commands[prev])
    assert any("trial 2 ended" in t for batch in rrd["/events"]["TextLog:text"] for t in batch)
