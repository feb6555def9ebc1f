"""The rig path (``docs/rig.md``): port parity, the two-process loopback
run against the pure simulation, the watchdog, out-of-range data on both
sides, and the serial protocol and bridge against a pseudo-terminal MCU."""

import json
import os
import random
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from softarm_drake.config.scenario import load_scenario
from softarm_drake.rig import messages as m
from softarm_drake.rig import serial_protocol as sp

from .conftest import DIAGRAMS, REPO, run_module

SUMMARY_KEYS = (
    "rmse_m",
    "reach_time_s",
    "settle_time_s",
    "final_error_m",
    "max_pressure_pa",
    "max_command_pa",
)


_PORTS = iter(range(0, 1000))


def _free_url() -> str:
    """A multicast URL on a port no other test uses (ttl 0: this host only):
    each pytest-xdist worker takes its own block of ports, each call the
    next one, so two tests never share a channel."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    port = 21000 + 1000 * index + next(_PORTS)
    return f"udpm://239.255.76.67:{port}?ttl=0"


def _multicast_works() -> bool:
    """Two DrakeLcm instances on one UDP multicast URL: does a message get
    through? (A machine without a multicast route cannot run the
    two-process tests; they are skipped with that reason.)"""
    from pydrake.lcm import DrakeLcm

    url = _free_url()
    try:
        a, b = DrakeLcm(url), DrakeLcm(url)
    except RuntimeError:
        return False
    got = []
    b.Subscribe("PROBE", got.append)
    for _ in range(20):
        a.Publish("PROBE", b"x")
        b.HandleSubscriptions(50)
        if got:
            return True
    return False


needs_multicast = pytest.mark.skipif(
    not _multicast_works(), reason="UDP multicast on loopback is unavailable (no multicast route)"
)


def _lenient(tmp_path, name: str, link_timeout_s: float = 10.0):
    """A copy of ``diagrams/<name>`` with a long watchdog timeout, for tests
    about something else than the watchdog (a loaded CI machine can stall a
    process for a second)."""
    import yaml

    data = yaml.safe_load((DIAGRAMS / name).read_text())
    data.setdefault("rig", {})["link_timeout_s"] = link_timeout_s
    path = tmp_path / f"lenient_{name}"
    path.write_text(yaml.safe_dump(data))
    return path


def _simulate_rig(url, out, *extra, timeout=300, scenario=DIAGRAMS / "rig.yaml"):
    return run_module(
        "softarm_drake.simulate",
        *("--scenario", scenario, "--lcm-url", url, "--out", out, "--quiet", *extra),
        timeout=timeout,
    )


def _spawn(module: str, *args, log=None) -> subprocess.Popen:
    """``python -m module args`` in the background; stdout and stderr to the
    file ``log`` (a pipe nobody reads could fill and block the process)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", module, *map(str, args)]
    if log is None:
        return subprocess.Popen(
            cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
    f = open(log, "w")  # the child keeps it open; closed when the test process ends
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT, text=True)


def _emulator(url, *extra, scenario=DIAGRAMS / "rig_emulator.yaml"):
    import tempfile

    log = tempfile.NamedTemporaryFile(prefix="rig_emulator_", suffix=".log", delete=False).name
    proc = _spawn("softarm_drake.rig_emulator", "--scenario", scenario, "--lcm-url", url, *extra, log=log)
    proc.log_path = log
    return proc


# --- parity -------------------------------------------------------------------------


def test_hardware_station_has_the_simulated_stations_ports():
    from pydrake.lcm import DrakeLcm

    from softarm_drake.signals import STATION_INPUTS, STATION_OUTPUTS
    from softarm_drake.stations.hardware import MakeHardwareStation
    from softarm_drake.stations.sim import MakeSimStation

    scenario = load_scenario(DIAGRAMS / "rig.yaml")
    sim = MakeSimStation(scenario).diagram
    hw = MakeHardwareStation(scenario, lcm=DrakeLcm("memq://")).diagram

    def ports(d):
        ins = {d.get_input_port(i).get_name(): d.get_input_port(i).size() for i in range(d.num_input_ports())}
        outs = {
            d.get_output_port(i).get_name(): d.get_output_port(i).size() for i in range(d.num_output_ports())
        }
        return ins, outs

    assert ports(sim) == ports(hw) == (STATION_INPUTS, STATION_OUTPUTS)
    names = {hw.GetSystems()[i].get_name() for i in range(len(hw.GetSystems()))}
    assert {"lcm_interface", "tip_subscriber", "status_subscriber", "command_publisher"} <= names


# --- two processes over UDP multicast -----------------------------------------------


@needs_multicast
def test_two_processes_reproduce_the_pure_simulation(tmp_path):
    """Acceptance 1: emulator + controller, lockstep, 3 trials of the paper's
    control test (30 s each): the controller's summary equals the pure
    simulation's (tolerance 1e-9 m / 1e-6 Pa; it is exact: the same discrete
    timeline, the same numbers)."""
    url = _free_url()
    emu = _emulator(
        url, "--trials", 3, "--out", tmp_path / "emu", scenario=_lenient(tmp_path, "rig_emulator.yaml")
    )
    try:
        rig = _simulate_rig(url, tmp_path / "rig", "--trials", 3, scenario=_lenient(tmp_path, "rig.yaml"))
        assert rig.returncode == 0, rig.stderr
        assert emu.wait(timeout=60) == 0, open(emu.log_path).read()
    finally:
        emu.kill()
    sim = run_module("softarm_drake.simulate", "--trials", 3, "--out", tmp_path / "sim", "--quiet")
    assert sim.returncode == 0, sim.stderr
    a = json.loads((tmp_path / "sim" / "summary.json").read_text())
    b = json.loads((tmp_path / "rig" / "summary.json").read_text())
    assert b["station"] == "rig" and b["rig"]["mode"] == "lockstep" and b["rig"]["link_fault"] is None
    for ta, tb in zip(a["trials"], b["trials"], strict=True):
        for key in SUMMARY_KEYS:
            x = np.array(ta[key], dtype=float)
            y = np.array(tb[key], dtype=float)
            assert np.array_equal(np.isnan(x), np.isnan(y)), key
            tol = 1e-6 if "pressure" in key else 1e-9
            assert np.allclose(x[~np.isnan(x)], y[~np.isnan(y)], atol=tol, rtol=0), (ta["trial"], key)
    emu_summary = json.loads((tmp_path / "emu" / "emulator.json").read_text())
    assert emu_summary["trials_served"] == 3 and emu_summary["commands_rejected"] == 0
    lat = b["rig"]["latency_ms"]
    assert lat["n"] == 3 * 150 and lat["median"] > 0  # one per control update


@needs_multicast
def test_real_time_mode_tracks_the_pure_simulation(tmp_path):
    """``rig.lockstep: false``: both processes on the wall clock (a real
    rig). Not exact (the emulator applies a command at its 10 ms poll), but
    within 2 mm RMSE of the simulation on a 4 s trial."""
    import yaml

    url = _free_url()
    emu_scn, rig_scn = (_lenient(tmp_path, n) for n in ("rig_emulator.yaml", "rig.yaml"))
    for path in (emu_scn, rig_scn):
        data = yaml.safe_load(path.read_text())
        data["rig"]["lockstep"] = False
        path.write_text(yaml.safe_dump(data))
    emu = _emulator(url, "--trials", 1, "--out", tmp_path / "emu", scenario=emu_scn)
    try:
        rig = _simulate_rig(url, tmp_path / "rig", "--trials", 1, "--duration", 4, scenario=rig_scn)
        assert rig.returncode == 0, rig.stderr
        assert emu.wait(timeout=60) == 0, open(emu.log_path).read()
    finally:
        emu.kill()
    sim = run_module(
        "softarm_drake.simulate", "--trials", 1, "--duration", 4, "--out", tmp_path / "sim", "--quiet"
    )
    assert sim.returncode == 0, sim.stderr
    a = json.loads((tmp_path / "sim" / "summary.json").read_text())["trials"][0]
    s = json.loads((tmp_path / "rig" / "summary.json").read_text())
    b = s["trials"][0]
    assert s["rig"]["mode"] == "real time" and s["rig"]["link_fault"] is None
    # paced by the wall clock: never faster than real time (slower only on a stalled machine)
    assert 0 < s["performance"]["realtime_factor"] <= 1.05
    assert s["rig"]["tip_messages_missing"] == 0
    e = json.loads((tmp_path / "emu" / "emulator.json").read_text())
    assert e["commands_rejected"] == 0 and e["commands_received"] >= 4 / 0.2
    # The emulator applies the newest command at its 10 ms poll. When every
    # command took effect within 3 polls of its lockstep slot, the run is the
    # pure simulation to within 2 mm RMSE (measured 0.1 mm); a machine that
    # stalled a process for longer changes the command timing itself, and the
    # comparison would measure the stall, not the link.
    if e["max_command_lateness_s"] <= 0.03:
        assert np.allclose(a["rmse_m"], b["rmse_m"], atol=0.002)


def wait_for(condition, timeout_s: float, what: str = "") -> None:
    """Poll ``condition`` until it holds; fail after a generous ``timeout_s``
    (a limit for a hung peer, never a measurement)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what or condition}"
        time.sleep(0.01)


def _listen(url, channel, kind, stop, out):
    from pydrake.lcm import DrakeLcm

    lcm = DrakeLcm(url)
    lcm.Subscribe(channel, lambda data: out.append(kind.decode(data)))
    while not stop.is_set():
        lcm.HandleSubscriptions(20)


@needs_multicast
def test_killing_the_emulator_vents_within_the_watchdog_timeout(tmp_path):
    """Acceptance 2: kill -9 mid-run: the controller vents (0 Pa on the wire
    and from the controller), says why on the status channel, exits 3."""
    url = _free_url()
    scenario = load_scenario(DIAGRAMS / "rig.yaml")
    statuses, commands, stop = [], [], threading.Event()
    threads = [
        threading.Thread(
            target=_listen, args=(url, scenario.rig.channels.controller_status, m.status_t, stop, statuses)
        ),
        threading.Thread(
            target=_listen, args=(url, scenario.rig.channels.valve_command, m.valve_command_t, stop, commands)
        ),
    ]
    for th in threads:
        th.start()
    emu = _emulator(url, "--out", tmp_path / "emu")
    ctrl = _spawn(
        "softarm_drake.simulate",
        *(
            "--scenario",
            DIAGRAMS / "rig.yaml",
            "--lcm-url",
            url,
            "--trials",
            5,
            "--out",
            tmp_path / "rig",
            "--quiet",
        ),
    )
    try:
        # let trial 1 finish and trial 2 get going (a few of its commands on the wire), then kill
        wait_for(lambda: sum(c.trial == 2 and c.mode == m.MODE_PRESSURE for c in commands) >= 3, 300)
        emu.kill()
        _, err = ctrl.communicate(timeout=300)
    finally:
        stop.set()
        for th in threads:
            th.join()
        emu.kill()
        ctrl.kill()
    assert ctrl.returncode == 3, err
    assert "lost link" in err and "vented all channels" in err
    faults = [s for s in statuses if s.state == m.STATE_FAULT]
    assert faults and "lost link: no tip measurement" in faults[0].reason
    vents = [c for c in commands if c.trial == 2 and c.mode == m.MODE_VENT]
    assert vents and all(p == 0 for c in vents for p in c.pressure_pa)
    # the watchdog vents after waiting its timeout for the awaited frame (wall clock; the reason says so)
    assert f"within {scenario.rig.link_timeout_s:g} s" in faults[0].reason
    after = [c for c in commands if c.trial == 2 and c.sequence > vents[0].sequence and c.mode <= m.MODE_VENT]
    assert all(c.mode == m.MODE_VENT for c in after)  # once vented, never pressurised again
    s = json.loads((tmp_path / "rig" / "summary.json").read_text())
    assert len(s["trials"]) == 2 and s["trials"][-1]["vented"]
    assert "lost link" in s["rig"]["link_fault"]


class FakeRig(threading.Thread):
    """Answers the controller's commands with frames at a fixed tip, and
    sends ``bad`` as frame ``bad_at`` (out-of-range data)."""

    def __init__(self, url, scenario, *, bad_at, bad):
        super().__init__(daemon=True)
        self.url, self.s, self.bad_at, self.bad = url, scenario, bad_at, bad
        self.stop = threading.Event()

    def run(self):
        from pydrake.lcm import DrakeLcm

        lcm = DrakeLcm(self.url)
        ch = self.s.rig.channels
        pending = []
        lcm.Subscribe(ch.valve_command, lambda d: pending.append(m.valve_command_t.decode(d)))
        c = self.s.controller
        while not self.stop.is_set():
            lcm.HandleSubscriptions(10)
            while pending:
                cmd = pending.pop(0)
                if cmd.mode > m.MODE_VENT:
                    continue
                k = cmd.sequence  # frame k follows command k
                t = c.offset_s + k * c.period_s
                st = m.make_status(t_s=t, trial=cmd.trial, sequence=k)
                lcm.Publish(ch.rig_status, st.encode())
                tip = m.tip_measurement_t()
                tip.utime, tip.trial, tip.sequence, tip.valid = m.to_utime(t), cmd.trial, k, True
                tip.capture_time_s = t - 0.05
                tip.position_m = list(self.bad) if k == self.bad_at else [0.0, 0.0, 0.604]
                lcm.Publish(ch.tip_measurement, tip.encode())


@needs_multicast
@pytest.mark.parametrize(
    "bad, reason",
    [
        ([0.0, 0.0, 5.0], "tip measurement out of range: z = 5.0000 m"),
        ([float("nan"), 0.0, 0.6], "tip measurement not finite"),
    ],
)
def test_out_of_range_data_vents(tmp_path, bad, reason):
    url = _free_url()
    scenario = load_scenario(DIAGRAMS / "rig.yaml")
    rig = FakeRig(url, scenario, bad_at=10, bad=bad)
    rig.start()
    try:
        p = _simulate_rig(
            url,
            tmp_path / "o",
            "--trials",
            1,
            "--duration",
            6,
            timeout=120,
            scenario=_lenient(tmp_path, "rig.yaml"),
        )
    finally:
        rig.stop.set()
        rig.join()
    assert p.returncode == 3, p.stderr
    assert reason in p.stderr


@needs_multicast
def test_the_emulator_rejects_out_of_range_commands_and_vents(tmp_path):
    """Rig side: a negative or over-limit set-point is counted, never applied."""
    from pydrake.lcm import DrakeLcm

    url = _free_url()
    scenario = load_scenario(DIAGRAMS / "rig_emulator.yaml")
    ch = scenario.rig.channels
    emu = _emulator(
        url, "--trials", 1, "--out", tmp_path / "emu", scenario=_lenient(tmp_path, "rig_emulator.yaml")
    )
    lcm = DrakeLcm(url)
    frames, statuses = [], []
    lcm.Subscribe(ch.tip_measurement, lambda d: frames.append(m.tip_measurement_t.decode(d)))
    lcm.Subscribe(ch.rig_status, lambda d: statuses.append(m.status_t.decode(d)))
    c = scenario.controller
    home = [16000.0, 0.0, 0.0, 0.0, 0.0]

    def command(k, pressures):
        msg = m.make_command(
            t_s=0.0 if k == 0 else c.offset_s + (k - 1) * c.period_s,
            trial=1,
            sequence=k,
            measurement_sequence=k - 1,
            pressures=pressures,
            trial_end_s=3.0,
        )
        lcm.Publish(ch.valve_command, msg.encode())

    def wait_frame(k, resend=None):
        deadline = time.monotonic() + 120
        while not any(f.sequence == k for f in frames) and time.monotonic() < deadline:
            if resend is not None:
                resend()  # until the emulator listens
            lcm.HandleSubscriptions(200)
        assert any(f.sequence == k for f in frames), f"no frame {k}"

    end = m.make_command(t_s=3.0, trial=1, sequence=-1, measurement_sequence=-1, pressures=[0] * 5, mode=2)
    try:
        # as the controller does: command k, then frame k, repeating the
        # command until its frame comes (UDP keeps no promise); command 2 is
        # negative (out of range). A vented emulator runs on to the trial's
        # end without waiting for commands: then ask for the final status,
        # repeating END_TRIAL until it comes.
        for k in range(3):
            pressures = [-5000.0, 0.0, 0.0, 0.0, 0.0] if k == 2 else home
            wait_frame(k, resend=lambda k=k, p=pressures: command(k, p))
        deadline = time.monotonic() + 120
        while not any(s.final for s in statuses) and time.monotonic() < deadline:
            lcm.Publish(ch.valve_command, end.encode())
            lcm.HandleSubscriptions(200)
        assert any(s.final for s in statuses), "no final status"
    finally:
        lcm.Publish(ch.valve_command, end.encode())
        emu.wait(timeout=60)
        emu.kill()
    vented = [s for s in statuses if s.state == m.STATE_VENTED]
    assert vented and "rejected a valve command: command out of range on channel(s) [0]" in vented[0].reason
    assert vented[-1].commands_rejected == 1
    # never acted on: the valves went to 0 Pa, not to -5 kPa, and stayed there
    valve = np.array([row for s in statuses for row in s.valve_pressure_pa])
    assert valve.min() >= 0.0
    assert np.allclose(np.array(vented[-1].valve_pressure_pa)[-1], 0.0, atol=1.0)


def test_rig_scenarios_are_checked(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("station: rig\ncamera:\n  latency_s: 0.08\n")
    p = run_module("softarm_drake.simulate", "--scenario", bad, "--out", tmp_path / "o")
    assert p.returncode == 2 and "camera.offset_s + camera.latency_s" in p.stderr
    p = run_module(
        "softarm_drake.simulate", "--lcm-url", "udpm://239.255.76.67:7667", "--out", tmp_path / "o"
    )
    assert p.returncode == 2 and "--lcm-url applies to scenarios with station: rig" in p.stderr
    p = run_module(
        "softarm_drake.simulate", "--scenario", DIAGRAMS / "rig.yaml", "--meshcat", "--out", tmp_path / "o"
    )
    assert p.returncode == 2 and "--meshcat" in p.stderr
    bad.write_text("station: hardware\n")
    p = run_module("softarm_drake.simulate", "--scenario", bad, "--out", tmp_path / "o")
    assert p.returncode == 2 and "station must be one of" in p.stderr
    assert not (tmp_path / "o").exists()


def test_lcm_types_are_the_generated_ones(tmp_path):
    """The checked-in Python matches lcm-gen's output for softarm_lcm.lcm."""
    import shutil

    gen = shutil.which("lcm-gen") or os.path.join(os.path.dirname(sys.executable), "lcm-gen")
    if not os.path.exists(gen):
        pytest.skip("lcm-gen not installed")
    src = REPO / "softarm_drake" / "rig" / "lcmtypes"
    subprocess.run([gen, "-p", "--ppath", str(tmp_path), str(src / "softarm_lcm.lcm")], check=True)
    for f in (tmp_path / "softarm_lcm").glob("*.py"):
        assert f.read_text() == (src / "softarm_lcm" / f.name).read_text(), f.name


# --- serial protocol and bridge -------------------------------------------------------


def test_crc_and_round_trip():
    assert sp.crc16_ccitt(b"123456789") == 0x29B1
    frame = sp.encode(sp.SET_PRESSURES, 7, [1.0, 2.0, 3.0, 4.0, 5.0])
    parser = sp.FrameParser()
    (got,) = parser.feed(frame)
    assert got.type == sp.SET_PRESSURES and got.sequence == 7 and got.values == (1.0, 2.0, 3.0, 4.0, 5.0)


def test_parser_drops_every_corruption_and_keeps_the_good_frames():
    rng = random.Random(0)
    good = [sp.encode(sp.PRESSURES, k, [k * 1000, 1.0 * k, 2.0, 3.0, 4.0, 5.0]) for k in range(200)]
    stream, expected, corrupt = b"", [], 0
    for k, frame in enumerate(good):
        kind = rng.random()
        if kind < 0.15:  # one flipped bit anywhere after the sync
            b = bytearray(frame)
            i = rng.randrange(2, len(b))
            b[i] ^= 1 << rng.randrange(8)
            stream += bytes(b)
            corrupt += 1
        elif kind < 0.2:  # truncated frame followed by the next one
            stream += frame[: rng.randrange(3, len(frame) - 1)]
            corrupt += 1
        else:
            stream += frame
            expected.append(k)
        if rng.random() < 0.1:
            stream += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 6)))  # line noise
    parser = sp.FrameParser()
    got = []
    for i in range(0, len(stream), 7):  # arbitrary chunking
        got += parser.feed(stream[i : i + 7])
    assert [f.sequence for f in got] == expected  # never a corrupt frame accepted
    assert parser.stats.dropped + parser.stats.garbage_bytes > 0
    assert parser.stats.dropped <= corrupt  # a truncated frame may also just read as garbage


class PtyMcu(threading.Thread):
    """The MCU on the master side of a pseudo-terminal: applies valid
    SET_PRESSURES / VENT frames, answers with PRESSURES frames (first-order
    chamber response), and injects corrupt frames of its own."""

    def __init__(self, fd, corrupt_every=4):
        super().__init__(daemon=True)
        self.fd, self.corrupt_every = fd, corrupt_every
        self.parser = sp.FrameParser()
        self.setpoints = [0.0] * 5
        self.applied = []
        self.pressure = np.zeros(5)
        self.sent_corrupt = 0
        self.stop = threading.Event()

    def run(self):
        os.set_blocking(self.fd, False)
        k, last = 0, time.monotonic()
        while not self.stop.is_set():
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                data = b""
            for f in self.parser.feed(data):
                if f.type == sp.SET_PRESSURES:
                    self.setpoints = list(f.values)
                    self.applied.append(tuple(f.values))
                elif f.type == sp.VENT:
                    self.setpoints = [0.0] * 5
                    self.applied.append("vent")
            now = time.monotonic()
            if now - last >= 0.01:
                self.pressure += (np.array(self.setpoints) - self.pressure) * 0.2
                frame = sp.encode(sp.PRESSURES, k, [int(now * 1e6) & 0xFFFFFFFF, *self.pressure])
                if k % self.corrupt_every == 3:
                    b = bytearray(frame)
                    b[8] ^= 0x40  # a payload bit: the CRC catches it
                    frame = bytes(b)
                    self.sent_corrupt += 1
                os.write(self.fd, frame)
                k, last = k + 1, now
            time.sleep(0.001)


def test_serial_bridge_against_a_pty_mcu():
    """Acceptance 3: corrupt frames are counted and dropped, never acted on;
    valid set-points reach the MCU, its readings come back on LCM; an
    out-of-range command is never forwarded (VENT instead)."""
    import serial
    from pydrake.lcm import DrakeLcm

    from softarm_drake.rig.bridge import SerialBridge

    master, slave = os.openpty()
    mcu = PtyMcu(master)
    mcu.start()
    port = serial.Serial(os.ttyname(slave), 115200, timeout=0)
    scenario = load_scenario(DIAGRAMS / "rig.yaml")
    lcm = DrakeLcm("memq://")
    statuses = []
    lcm.Subscribe(scenario.rig.channels.rig_status, lambda d: statuses.append(m.status_t.decode(d)))
    bridge = SerialBridge(
        port, lcm, channels=scenario.rig.channels, pressure_limits_pa=scenario.controller.pressure_limit_pa
    )
    target = [10000.0, 2000.0, 0.0, 3000.0, 0.0]

    def poll_until(condition, what):
        deadline = time.monotonic() + 120  # a limit for a hung peer, not a measurement
        while not condition():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            bridge.poll(5)

    def readings():
        return [row for st in statuses for row in st.chamber_pressure_pa]

    try:
        for k, pressures in enumerate([target, [-1.0, 0, 0, 0, 0], target, [1e6, 0, 0, 0, 0], target]):
            msg = m.make_command(
                t_s=0.2 * k, trial=1, sequence=k, measurement_sequence=k - 1, pressures=pressures
            )
            lcm.Publish(scenario.rig.channels.valve_command, msg.encode())
            poll_until(lambda k=k: len(mcu.applied) == k + 1, f"the MCU to act on command {k}")
        # the MCU settles on the last set-point; enough of its frames came back, corrupt ones among them
        poll_until(
            lambda: (
                len(readings()) >= 50
                and mcu.sent_corrupt >= 10
                and np.allclose(readings()[-1], target, atol=200)
            ),
            "the MCU to reach the set-points",
        )
    finally:
        mcu.stop.set()
        mcu.join()
        port.close()
        os.close(master)
    s = bridge.summary()
    assert mcu.sent_corrupt >= 10
    assert (
        s["bad_crc"] == mcu.sent_corrupt or s["bad_crc"] >= mcu.sent_corrupt - 1
    )  # the last may be in flight
    assert s["commands_rejected"] == 2
    assert mcu.applied == [tuple(target), "vent", tuple(target), "vent", tuple(target)]
    assert mcu.parser.stats.dropped == 0  # the bridge's own frames are all valid
    got = np.array(readings())
    assert np.all(np.isfinite(got)) and got.min() >= 0 and got.max() <= 10000.0 + 1e-6


def test_serial_bridge_cli_bad_port(tmp_path):
    p = run_module("softarm_drake.serial_bridge", "--port", "/dev/nonexistent_tty", "--out", tmp_path / "o")
    assert p.returncode == 2 and "cannot open serial port" in p.stderr
    assert not (tmp_path / "o").exists()
