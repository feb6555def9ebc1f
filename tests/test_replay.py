"""Every run over LCM recorded, and replayed from the record alone: the
emulator and the controller over UDP multicast (3 lockstep trials) each write
``run.lcmlog``; ``replay`` rebuilds the controller's summary and trajectory
from it, ``--rerun`` recomputes the commands (identical for the same
controller, different for a changed gain), ``--csv`` exports each channel,
and damaged or foreign logs get clear messages."""

import csv
import json

import lcm
import numpy as np
import pytest

from softarm_drake.rig import messages as m
from softarm_drake.rig.runlog import HEADER_CHANNEL

from .conftest import DIAGRAMS, run_module
from .test_rig import SUMMARY_KEYS, needs_multicast, run_lockstep_pair

pytestmark = needs_multicast


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One 3-trial lockstep run, both processes logging into their --out."""
    tmp = tmp_path_factory.mktemp("recorded")
    run_lockstep_pair(tmp, trials=3)
    return tmp


def _events(path):
    log = lcm.EventLog(str(path), "r")
    events = []
    while (e := log.read_next_event()) is not None:
        events.append(e)
    log.close()
    return events


def _summary(path):
    return json.loads(path.read_text())


def _assert_same_trials(a, b):
    assert len(a["trials"]) == len(b["trials"])
    for ta, tb in zip(a["trials"], b["trials"], strict=True):
        for key in (*SUMMARY_KEYS, "measured_rmse_m", "min_chamber_pressure_pa"):
            x, y = np.array(ta[key], dtype=float), np.array(tb[key], dtype=float)
            assert np.allclose(x, y, atol=1e-9, rtol=0, equal_nan=True), (ta["trial"], key)
        assert ta["vented"] == tb["vented"] and ta["vent_reason"] == tb["vent_reason"]


@pytest.mark.slow
def test_both_processes_log_every_channel_in_the_standard_format(recorded):
    """``lcm.EventLog`` reads both logs; the first event is the header (the
    scenario and the version), and each log holds every channel of the run."""
    from softarm_drake import __version__

    for process, sub in (("simulate", "rig"), ("rig_emulator", "emu")):
        events = _events(recorded / sub / "run.lcmlog")
        assert events[0].channel == HEADER_CHANNEL
        header = json.loads(events[0].data)
        assert header["process"] == process and header["package_version"] == __version__
        assert "controller:" in header["scenario_yaml"]
        channels = {e.channel for e in events}
        assert {
            "SOFTARM_VALVE_COMMAND",
            "SOFTARM_TIP_MEASUREMENT",
            "SOFTARM_RIG_STATUS",
            "SOFTARM_EMULATOR_TRUTH",
            "SOFTARM_CONTROLLER_STATUS",
        } <= channels
        tips = [m.tip_measurement_t.decode(e.data) for e in events if e.channel == "SOFTARM_TIP_MEASUREMENT"]
        assert {t.trial for t in tips} == {1, 2, 3} and len({(t.trial, t.sequence) for t in tips}) == 3 * 150
    s = _summary(recorded / "rig" / "summary.json")
    assert s["lcm_log"]["file"] == "run.lcmlog" and s["lcm_log"]["events"] == len(
        _events(recorded / "rig" / "run.lcmlog")
    )
    assert _summary(recorded / "emu" / "emulator.json")["lcm_log"]["file"] == "run.lcmlog"


@pytest.mark.slow
def test_replay_reproduces_the_live_summary(recorded, tmp_path):
    p = run_module(
        "softarm_drake.replay", recorded / "rig" / "run.lcmlog", "--out", tmp_path / "r", "--quiet"
    )
    assert p.returncode == 0, p.stderr
    live, replayed = _summary(recorded / "rig" / "summary.json"), _summary(tmp_path / "r" / "summary.json")
    _assert_same_trials(live, replayed)
    for key in (
        "rmse_per_trial_m",
        "target_m",
        "controller_kind",
        "ground_truth",
        "station",
        "trajectory_trials",
        "camera",  # measured minus true tip of every frame, from the logged frames and truth
    ):
        assert replayed[key] == live[key], key
    for key in (
        "tip_messages_received",
        "tip_messages_missing",
        "tip_messages_duplicate",
        "link_fault",
        "mode",
    ):
        assert replayed["rig"][key] == live["rig"][key], key
    assert replayed["rig"]["latency_ms"]["n"] == live["rig"]["latency_ms"]["n"]
    assert (tmp_path / "r" / "trajectory.csv").read_text() == (
        recorded / "rig" / "trajectory.csv"
    ).read_text()
    for plot in live["plots"]:
        assert (tmp_path / "r" / plot).stat().st_size > 10_000
    assert replayed["replay"]["mode"] == "replay" and replayed["replay"]["damage"] is None


def test_rerun_of_the_same_controller_is_identical(recorded, tmp_path):
    p = run_module(
        "softarm_drake.replay", recorded / "rig" / "run.lcmlog", "--rerun", "--out", tmp_path / "r", "--quiet"
    )
    assert p.returncode == 0, p.stdout + p.stderr
    r = _summary(tmp_path / "r" / "summary.json")["rerun"]
    assert r["identical"] and r["commands_compared"] == 3 * 151 and r["max_abs_diff_pa"] == 0.0
    assert not r["not_recomputed"]
    assert "identical" in p.stdout


def test_rerun_with_a_changed_gain_reports_the_difference(recorded, tmp_path):
    p = run_module(
        "softarm_drake.replay",
        *(
            recorded / "rig" / "run.lcmlog",
            "--rerun",
            "--scenario-text",  # over the logged scenario: x gain up 11 %
            "{controller: {kp: [5000.0, 4500.0, 1500.0]}}",
            "--out",
            tmp_path / "r",
            "--quiet",
        ),
    )
    assert p.returncode == 1, p.stderr  # like diff(1): they differ
    assert "differs from the log's scenario in: controller.kp" in p.stderr
    r = _summary(tmp_path / "r" / "summary.json")["rerun"]
    assert not r["identical"] and r["max_abs_diff_pa"] > 100.0
    assert r["commands_differing"] > 100
    # the first command (before any measurement) is the same; the change shows from the first feedback on
    assert all(
        c["first_differing"] is None or c["first_differing"]["sequence"] >= 1
        for c in r["per_channel"].values()
    )
    assert (tmp_path / "r" / "rerun_commands.png").stat().st_size > 10_000


def test_rerun_refuses_a_scenario_with_another_timeline(recorded, tmp_path):
    p = run_module(
        "softarm_drake.replay",
        *(recorded / "rig" / "run.lcmlog", "--rerun", "--scenario", DIAGRAMS / "rig.yaml"),
        *("--scenario-text", "{controller: {period_s: 0.1}}", "--out", tmp_path / "r"),
    )
    assert p.returncode == 2 and "controller.period_s" in p.stderr
    assert not (tmp_path / "r").exists()


def test_csv_exports_every_channel(recorded, tmp_path):
    p = run_module(
        "softarm_drake.replay", recorded / "rig" / "run.lcmlog", "--csv", "--out", tmp_path / "r", "--quiet"
    )
    assert p.returncode == 0, p.stderr
    exported = _summary(tmp_path / "r" / "summary.json")["csv"]["channels"]
    assert set(exported) == {
        "SOFTARM_VALVE_COMMAND",
        "SOFTARM_TIP_MEASUREMENT",
        "SOFTARM_RIG_STATUS",
        "SOFTARM_EMULATOR_TRUTH",
        "SOFTARM_CONTROLLER_STATUS",
    }
    with (tmp_path / "r" / "csv" / "SOFTARM_TIP_MEASUREMENT.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == exported["SOFTARM_TIP_MEASUREMENT"]["rows"] >= 450
    assert {"log_utime", "trial", "sequence", "position_m_0", "position_m_2", "capture_time_s"} <= set(
        rows[0]
    )
    with (tmp_path / "r" / "csv" / "SOFTARM_RIG_STATUS.csv").open() as f:
        status = list(csv.DictReader(f))
    assert "chamber_pressure_pa_4" in status[0] and len(status) > 3 * 150  # one row per telemetry sample


def test_the_emulator_log_replays_too(recorded, tmp_path):
    """The emulator heard everything the controller did: its log replays to
    the same trial figures (with a warning that its scenario is the emulator's)."""
    p = run_module(
        "softarm_drake.replay", recorded / "emu" / "run.lcmlog", "--out", tmp_path / "r", "--quiet"
    )
    assert p.returncode == 0, p.stderr
    assert "written by rig_emulator" in p.stderr
    _assert_same_trials(
        _summary(recorded / "rig" / "summary.json"), _summary(tmp_path / "r" / "summary.json")
    )


def _rewrite(src, dst, keep=lambda e: True, header=None):
    out = lcm.EventLog(str(dst), "w", overwrite=True)
    for e in _events(src):
        if e.channel == HEADER_CHANNEL and header is not None:
            out.write_event(e.timestamp, e.channel, json.dumps(header(json.loads(e.data))).encode())
        elif keep(e):
            out.write_event(e.timestamp, e.channel, e.data)
    out.close()


def _mid_event_offset(path, fraction: float) -> int:
    """A byte offset in the middle of the event that spans ``fraction`` of
    the log (a cut at a plain fraction of the size may land on an event's
    boundary: the log's length depends on how the live run was timed)."""
    log = lcm.EventLog(str(path), "r")
    target = int(log.size() * fraction)
    start = log.tell()
    while log.read_next_event() is not None:
        end = log.tell()
        if end > target:
            log.close()
            return (start + end) // 2
        start = end
    raise AssertionError(f"{path} ends before {fraction} of its size")


def test_a_truncated_log_is_replayed_up_to_the_damage(recorded, tmp_path):
    log = recorded / "rig" / "run.lcmlog"
    data = log.read_bytes()
    cut = tmp_path / "cut.lcmlog"
    cut.write_bytes(data[: _mid_event_offset(log, 0.8)])  # mid-trial 3, mid-event
    p = run_module("softarm_drake.replay", cut, "--out", tmp_path / "r", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "truncated or damaged at byte" in p.stderr and "trial 3 is incomplete" in p.stderr
    s = _summary(tmp_path / "r" / "summary.json")
    assert s["replay"]["damage"].startswith("truncated or damaged at byte")
    live = _summary(recorded / "rig" / "summary.json")
    _assert_same_trials({"trials": live["trials"][:2]}, s)


def test_unusable_logs_exit_2_naming_what_is_wrong(recorded, tmp_path):
    src = recorded / "rig" / "run.lcmlog"
    cases = {}
    cases["not a log"] = (tmp_path / "noise.lcmlog", "no usable LCM event")
    cases["not a log"][0].write_bytes(np.random.default_rng(0).bytes(5000))
    cases["empty"] = (tmp_path / "empty.lcmlog", "empty file")
    cases["empty"][0].write_bytes(b"")
    cases["first trial cut"] = (tmp_path / "short.lcmlog", "no complete trial")
    cases["first trial cut"][0].write_bytes(src.read_bytes()[:20_000])
    no_tips = tmp_path / "no_tips.lcmlog"
    _rewrite(src, no_tips, keep=lambda e: e.channel != "SOFTARM_TIP_MEASUREMENT")
    cases["no tips"] = (no_tips, "no tip measurements (channel SOFTARM_TIP_MEASUREMENT)")
    no_header = tmp_path / "no_header.lcmlog"
    _rewrite(src, no_header, keep=lambda e: e.channel != HEADER_CHANNEL)
    cases["no header"] = (no_header, "no softarm_drake run-log header")
    cases["missing"] = (tmp_path / "nowhere.lcmlog", "LCM log not found")
    for name, (path, message) in cases.items():
        p = run_module("softarm_drake.replay", path, "--out", tmp_path / name)
        assert p.returncode == 2, (name, p.stderr)
        assert message in p.stderr, (name, p.stderr)
        assert not (tmp_path / name).exists(), name


def test_a_log_from_another_version_warns(recorded, tmp_path):
    old = tmp_path / "old.lcmlog"
    _rewrite(recorded / "rig" / "run.lcmlog", old, header=lambda h: {**h, "package_version": "0.0.1"})
    p = run_module("softarm_drake.replay", old, "--out", tmp_path / "r", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "written by softarm_drake 0.0.1" in p.stderr


def test_replay_options_are_checked(recorded, tmp_path):
    p = run_module(
        "softarm_drake.replay", recorded / "rig" / "run.lcmlog", "--scenario", "rig", "--out", tmp_path / "r"
    )
    assert p.returncode == 2 and "--scenario and --scenario-text apply with --rerun" in p.stderr
    p = run_module(
        "softarm_drake.replay",
        recorded / "rig" / "run.lcmlog",
        "--rerun",
        "--tolerance",
        "-1",
        "--out",
        tmp_path / "r",
    )
    assert p.returncode == 2 and "--tolerance" in p.stderr
    assert not (tmp_path / "r").exists()


def test_a_corrupt_message_is_left_out_and_located(recorded, tmp_path):
    """LCM logs carry no checksum: a message whose bytes no longer decode is
    left out, and the warning says which event it was."""
    bad = tmp_path / "corrupt.lcmlog"
    events = _events(recorded / "rig" / "run.lcmlog")
    out = lcm.EventLog(str(bad), "w", overwrite=True)
    for i, e in enumerate(events):
        data = bytearray(e.data)
        if i == 900:
            data[2] ^= 0xFF  # inside the type fingerprint
        out.write_event(e.timestamp, e.channel, bytes(data))
    out.close()
    p = run_module("softarm_drake.replay", bad, "--out", tmp_path / "r", "--quiet")
    assert p.returncode == 0, p.stderr
    assert (
        f"1 message(s) on the rig's channels do not decode (corrupt), the first at event 900 of {len(events)}"
        in p.stderr
    )


@pytest.mark.slow
def test_replay_writes_every_lcm_message_into_a_ros2_bag(recorded, tmp_path):
    """``replay --mcap`` of the 3-trial lockstep run: each message of the
    controller's log is on its mirror topic once, with its fields, its
    receive time and its stamp on the run clock; the commands, frames,
    telemetry and truth are on the typed topics with their values."""
    from softarm_drake.rig.runlog import read_log
    from softarm_drake.viz import run_signals as rs

    from .test_lab_tools import _bag, _ns

    log = recorded / "rig" / "run.lcmlog"
    proc = run_module(
        "softarm_drake.replay", log, "--out", tmp_path / "r", "--mcap", tmp_path / "run.mcap", "--quiet"
    )
    assert proc.returncode == 0, proc.stderr
    bag = _bag(tmp_path / "run.mcap")
    contents = read_log(log)
    summary = _summary(tmp_path / "r" / "summary.json")
    t0 = contents.header["started_wall_utime"] * 1000
    assert summary["mcap"]["run_start_ns"] == t0
    scenario_record = load_record_scenario(log)
    start = {k: (k - 1) * scenario_record.task.trial_duration_s for k in (1, 2, 3)}  # each ran its length
    mirror = {"command": "/softarm/rig/valve_command", "tip": "/softarm/rig/tip_measurement",
              "status": "/softarm/rig/status", "controller": "/softarm/controller/status",
              "truth": "/softarm/rig/emulator_truth"}  # fmt: skip
    seen = {topic: 0 for topic in mirror.values()}
    typed = {"/softarm/pressure/command": 0, "/softarm/tip/measured": 0, "/softarm/pressure/chamber": 0,
             "/softarm/tip/true": 0, "/softarm/configuration": 0}  # fmt: skip
    last = None
    for _, event, role, msg in rs.lcm_messages(contents, scenario_record):
        topic = mirror[role]
        log_time, publish_time, ros = bag[topic][seen[topic]]
        seen[topic] += 1
        fields = {kv.key: kv.value for kv in ros.status[0].values}
        for name, dims in zip(msg.__slots__, msg.__dimensions__, strict=True):
            if dims is None:
                v = getattr(msg, name)
                assert fields[name] == (repr(float(v)) if isinstance(v, float) else str(v)), (topic, name)
        assert fields["log_receive_utime"] == str(event.utime) and publish_time == event.utime * 1000
        if msg.trial >= 1:
            last = msg.trial
            want = t0 + round((start[msg.trial] + msg.utime * 1e-6) * 1e9)
            assert log_time == _ns(ros.header.stamp) == want, (topic, msg.trial, msg.sequence)
        if msg.trial < 1:  # on no trial's clock (the final VENT, SHUTDOWN): the mirror topic only
            continue
        if role == "command" and msg.mode in (m.MODE_PRESSURE, m.MODE_VENT):
            _, _, js = bag["/softarm/pressure/command"][typed["/softarm/pressure/command"]]
            typed["/softarm/pressure/command"] += 1
            assert list(js.effort) == list(msg.pressure_pa)
            assert _ns(js.header.stamp) == t0 + round((start[msg.trial] + msg.utime * 1e-6) * 1e9)
        elif role == "tip":
            _, _, p = bag["/softarm/tip/measured"][typed["/softarm/tip/measured"]]
            typed["/softarm/tip/measured"] += 1
            assert _ns(p.header.stamp) == t0 + round((start[msg.trial] + msg.capture_time_s) * 1e9)
            if msg.valid:
                assert [p.point.x, p.point.y, p.point.z] == list(msg.position_m)
        elif role == "status":
            for i in range(msg.n):
                _, _, js = bag["/softarm/pressure/chamber"][typed["/softarm/pressure/chamber"]]
                typed["/softarm/pressure/chamber"] += 1
                assert list(js.effort) == list(msg.chamber_pressure_pa[i])
                assert _ns(js.header.stamp) == t0 + round((start[msg.trial] + msg.t_s[i]) * 1e9)
        elif role == "truth":
            for i in range(msg.n):
                _, _, p = bag["/softarm/tip/true"][typed["/softarm/tip/true"]]
                _, _, q = bag["/softarm/configuration"][typed["/softarm/configuration"]]
                typed["/softarm/tip/true"] += 1
                typed["/softarm/configuration"] += 1
                assert [p.point.x, p.point.y, p.point.z] == list(msg.true_tip_m[i])
                assert list(q.position) == list(msg.configuration[i])
    assert last == 3
    for topic, n in seen.items():  # one for one: nothing more on the mirror topics
        assert n == len(bag[topic]) and n > 0, topic
    for topic, n in typed.items():
        assert n == len(bag[topic]) and n > 0, topic
    assert json.loads(bag["/softarm/log_header"][0][2].data)["process"] == "simulate"


def load_record_scenario(log):
    from softarm_drake.stations.log_record import load_record

    return load_record(log).scenario


@pytest.mark.slow
def test_replay_rerun_view_saves_the_logged_run(recorded, tmp_path):
    """``replay --rerun-view save``: the logged run in Rerun: the target and
    the truth on the replayed trajectory's grid, each command as the rig got it."""
    from softarm_drake.rig.runlog import read_log
    from softarm_drake.viz import run_signals as rs
    from softarm_drake.viz.rerun_view import read_rrd

    log = recorded / "rig" / "run.lcmlog"
    proc = run_module("softarm_drake.replay", log, "--out", tmp_path / "r", "--rerun-view", "save", "--quiet")
    assert proc.returncode == 0, proc.stderr
    rrd = read_rrd(tmp_path / "r" / "run.rrd")
    assert sorted(set(rrd["/plots/tip/target"]["trial"])) == [1, 2, 3]
    with open(tmp_path / "r" / "trajectory.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["trial"] == "1"]
    for entity, prefix in (("/plots/tip/target", "target"), ("/plots/tip/true", "true")):
        e = rrd[entity]
        mine = e["trial"] == 1
        values = np.array([v for v, k in zip(e["Scalars:scalars"], mine, strict=True) if k], float)
        want = np.array([[float(r[f"{prefix}_{a}_m"]) for a in "xyz"] for r in rows])
        assert list(e["trial_time"][mine]) == [round(float(r["t_s"]) * 1e9) for r in rows]
        assert np.allclose(values, want, rtol=5e-6), entity
    sent = [
        msg
        for _, _, role, msg in rs.lcm_messages(read_log(log), load_record_scenario(log))
        if role == "command" and msg.trial == 1 and msg.mode in (m.MODE_PRESSURE, m.MODE_VENT)
    ]
    e = rrd["/plots/pressure/command"]
    mine = e["trial"] == 1
    assert list(e["trial_time"][mine]) == [msg.utime * 1000 for msg in sent]
    got = [v for v, k in zip(e["Scalars:scalars"], mine, strict=True) if k]
    assert got == [list(msg.pressure_pa) for msg in sent]
    assert "/world/arm" in rrd and "/events" in rrd
