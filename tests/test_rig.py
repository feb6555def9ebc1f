"""The rig path (``docs/rig.md``): port parity, the two-process loopback
run against the pure simulation, the watchdog, out-of-range data on both
sides, and the serial protocol and bridge against a pseudo-terminal MCU."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from softarm_drake.config.scenario import load_scenario
from softarm_drake.rig import messages as m

from .conftest import DIAGRAMS, REPO, run_module

SUMMARY_KEYS = (
    "rmse_m",
    "reach_time_s",
    "settle_time_s",
    "final_error_m",
    "max_pressure_pa",
    "max_command_pa",
)


_PORTS = iter(range(0, 64))
_SLOT: list = []  # (slot, its lock file), held while this process lives


def _port_slot() -> int:
    """This process's own 64 ports: the first of 860 slots (ports 10240..65279)
    that no other process on the host holds, claimed with an exclusive lock on
    a file in the temp directory until the process ends. Concurrent test runs
    (two clones' ``make test`` at once, each with its xdist workers) share the
    host's multicast, so a per-run numbering alone would collide."""
    if not _SLOT:
        import fcntl
        import tempfile

        start = os.getpid() % 860
        for k in range(860):
            slot = (start + k) % 860
            f = open(os.path.join(tempfile.gettempdir(), f"softarm-test-lcm-slot-{slot}.lock"), "w")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            _SLOT.append((slot, f))
            break
        else:
            raise RuntimeError("no free LCM test port slot on this host")
    return _SLOT[0][0]


def _free_url() -> str:
    """A multicast URL on a port no other test uses (ttl 0: this host only):
    each test process holds its own slot of ports (:func:`_port_slot`), each
    call takes the next one, so two tests never share a channel, not even
    tests of another run on the same machine."""
    port = 10240 + 64 * _port_slot() + next(_PORTS)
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


#: layered over a rig scenario (``--scenario-text``) for tests about something else than
#: the watchdog: a loaded CI machine can stall a process for a second
LENIENT = "{rig: {link_timeout_s: 10.0}}"


def _simulate_rig(url, out, *extra, timeout=300, scenario=DIAGRAMS / "rig.yaml", text=""):
    layered = ("--scenario-text", text) if text else ()
    return run_module(
        "softarm_drake.simulate",
        *("--scenario", scenario, *layered, "--lcm-url", url, "--out", out, "--quiet", *extra),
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


def _emulator(url, *extra, scenario=DIAGRAMS / "rig_emulator.yaml", text=""):
    import tempfile

    from . import conftest

    log = tempfile.NamedTemporaryFile(
        prefix="rig_emulator_", suffix=".log", dir=conftest.LOG_DIR, delete=False
    ).name
    layered = ("--scenario-text", text) if text else ()
    proc = _spawn(
        "softarm_drake.rig_emulator", "--scenario", scenario, *layered, "--lcm-url", url, *extra, log=log
    )
    proc.log_path = log
    return proc


def run_lockstep_pair(
    tmp,
    *,
    trials: int,
    rig_url=None,
    controller_url=None,
    out="rig",
    emu_out="emu",
    emu_args=(),
    rig_args=(),
    emu_scenario=DIAGRAMS / "rig_emulator.yaml",
    emu_text=LENIENT,
    rig_text=LENIENT,
    wait_s=60,
):
    """The emulator (``--out tmp/<emu_out>``, on ``emu_scenario`` with
    ``emu_text`` and ``emu_args``) and the controller (``tmp/<out>``, with
    ``rig_text`` and ``rig_args``), lockstep, ``trials`` trials of the control
    test; both must succeed (the emulator within ``wait_s`` of the
    controller). The controller may listen on another URL than the emulator
    (a relay between them)."""
    rig_url = rig_url or _free_url()
    emu = _emulator(
        rig_url, "--trials", trials, "--out", tmp / emu_out, *emu_args, scenario=emu_scenario, text=emu_text
    )
    try:
        rig = _simulate_rig(
            controller_url or rig_url, tmp / out, "--trials", trials, *rig_args, text=rig_text
        )
        assert rig.returncode == 0, rig.stderr
        assert emu.wait(timeout=wait_s) == 0, open(emu.log_path).read()
    finally:
        emu.kill()


# --- parity -------------------------------------------------------------------------


def test_hardware_station_has_the_simulated_stations_ports():
    from pydrake.lcm import DrakeLcm

    from softarm_drake.signals import STATION_INPUTS, STATION_OUTPUTS
    from softarm_drake.stations.rig import MakeRigStation
    from softarm_drake.stations.sim import MakeSimStation

    scenario = load_scenario(DIAGRAMS / "rig.yaml")
    sim = MakeSimStation(scenario).diagram
    hw = MakeRigStation(scenario, lcm=DrakeLcm("memq://")).diagram

    def ports(d):
        ins = {d.get_input_port(i).get_name(): d.get_input_port(i).size() for i in range(d.num_input_ports())}
        outs = {
            d.get_output_port(i).get_name(): d.get_output_port(i).size() for i in range(d.num_output_ports())
        }
        return ins, outs

    assert ports(sim) == ports(hw) == (STATION_INPUTS, STATION_OUTPUTS)
    names = {hw.GetSystems()[i].get_name() for i in range(len(hw.GetSystems()))}
    assert {"rig_link", "command_publisher", "status_publisher"} <= names


# --- two processes over UDP multicast -----------------------------------------------


@needs_multicast
@pytest.mark.slow
def test_two_processes_reproduce_the_pure_simulation(tmp_path):
    """Acceptance 1: emulator + controller, lockstep, 3 trials of the paper's
    control test (30 s each): the controller's summary equals the pure
    simulation's (tolerance 1e-9 m / 1e-6 Pa; it is exact: the same discrete
    timeline, the same numbers)."""
    run_lockstep_pair(tmp_path, trials=3)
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
@pytest.mark.slow
def test_real_time_mode_tracks_the_pure_simulation(tmp_path):
    """``rig.lockstep: false``: both processes on the wall clock (a real
    rig). Not exact (the emulator applies a command at its 10 ms poll), but
    within 2 mm RMSE of the simulation on a 4 s trial."""
    url = _free_url()
    real_time = "{rig: {link_timeout_s: 10.0, lockstep: false}}"
    emu = _emulator(url, "--trials", 1, "--out", tmp_path / "emu", text=real_time)
    try:
        rig = _simulate_rig(url, tmp_path / "rig", "--trials", 1, "--duration", 4, text=real_time)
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
    late = e["max_command_lateness_s"]
    if late > 0.03:
        pytest.skip(
            f"the accuracy comparison: a command took effect {late * 1e3:.0f} ms after its slot (> 30 ms): "
            "the machine stalled a process, and the comparison would measure the stall"
        )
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
@pytest.mark.slow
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
    # the trial ended once its VENT was out, not after running out its clock on a dead link
    assert s["trials"][-1]["duration_s"] < scenario.task.trial_duration_s


class FakeRig(threading.Thread):
    """Answers the controller's commands with frames at a fixed tip, and
    sends ``bad`` as frame ``bad_at`` (out-of-range data)."""

    def __init__(self, url, scenario, *, bad_at, bad, status_hook=None):
        super().__init__(daemon=True)
        self.url, self.s, self.bad_at, self.bad = url, scenario, bad_at, bad
        self.status_hook = status_hook  # f(k, status_t): damage frame k's status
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
                if self.status_hook is not None:
                    self.status_hook(k, st)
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
@pytest.mark.slow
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
            text=LENIENT,
        )
    finally:
        rig.stop.set()
        rig.join()
    assert p.returncode == 3, p.stderr
    assert reason in p.stderr


def _nan_reading(k, st):
    st.n, st.t_s = 1, [0.0]
    st.chamber_pressure_pa = [[5e3, float("nan"), 0.0, 0.0, 0.0] if k == 10 else [5e3, 0, 0, 0, 0]]
    st.valve_pressure_pa = [[float("nan")] * 5]


def _rig_vents(k, st):
    if k >= 10:
        st.state, st.reason = m.STATE_VENTED, "lost command link: no valve command 10 within 0.3 s"


@needs_multicast
@pytest.mark.parametrize(
    "hook, reason",
    [
        (_nan_reading, "chamber pressure reading out of range: [5000, nan, 0, 0, 0] Pa"),
        (_rig_vents, "rig vented: lost command link: no valve command 10 within 0.3 s"),
    ],
)
def test_a_bad_rig_status_vents_and_the_summary_says_why(tmp_path, hook, reason):
    """A NaN chamber reading, or a vent the rig reports on its own: a latched
    fault, VENT on the wire, exit 3 and ``summary.json`` naming the reason."""
    url = _free_url()
    scenario = load_scenario(DIAGRAMS / "rig.yaml")
    rig = FakeRig(url, scenario, bad_at=10**9, bad=None, status_hook=hook)
    rig.start()
    out = tmp_path / "o"
    try:
        p = _simulate_rig(url, out, "--trials", 2, "--duration", 6, timeout=120, text=LENIENT)
    finally:
        rig.stop.set()
        rig.join()
    assert p.returncode == 3, p.stderr
    assert reason in p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert reason in summary["rig"]["link_fault"]
    assert summary["any_vented"] and summary["trials"][0]["vented"]
    assert reason in summary["trials"][0]["vent_reason"]
    assert len(summary["trials"]) == 1  # no further trial on a faulted link
    # the trial ends where the fault is found (the 10th frame), not at its 6 s
    period = scenario.controller.period_s
    assert 9 * period <= summary["trials"][0]["duration_s"] <= 13 * period
    # and its replay ends it at the same time, with the same fault
    p = run_module("softarm_drake.replay", out / "run.lcmlog", "--out", tmp_path / "r", "--quiet")
    assert p.returncode == 0 and "ended in a fault" in p.stderr, p.stderr  # replayed; the note says so
    replayed = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert replayed["trials"][0]["duration_s"] == summary["trials"][0]["duration_s"]
    assert replayed["trials"][0]["vent_reason"] == summary["trials"][0]["vent_reason"]
    assert reason in replayed["rig"]["link_fault"]


@needs_multicast
@pytest.mark.slow
def test_thirty_trials_against_a_short_rig_watchdog_never_vent(tmp_path):
    """The emulator's command watchdog at 0.3 s (lockstep: the wait for each
    command): the learning update between trials never delays a command past
    it; every trial reports its worst command latency."""
    url = _free_url()
    emu = _emulator(url, "--trials", 30, "--out", tmp_path / "emu", text="{rig: {link_timeout_s: 0.3}}")
    try:
        rig = _simulate_rig(
            url,
            tmp_path / "rig",
            "--trials",
            30,
            "--duration",
            8,
            timeout=900,
            text=LENIENT,
        )
        assert rig.returncode == 0, rig.stderr + open(emu.log_path).read()
        assert emu.wait(timeout=60) == 0, open(emu.log_path).read()
    finally:
        emu.kill()
    summary = json.loads((tmp_path / "rig" / "summary.json").read_text())
    assert len(summary["trials"]) == 30 and not summary["any_vented"]
    assert "VENTED" not in open(emu.log_path).read()
    assert all(t["link"]["max_command_latency_ms"] is not None for t in summary["trials"])


@needs_multicast
def test_the_emulator_rejects_out_of_range_commands_and_vents(tmp_path):
    """Rig side: a negative or over-limit set-point is counted, never applied."""
    from softarm_drake.rig.transport import LcmBus

    url = _free_url()
    scenario = load_scenario(DIAGRAMS / "rig_emulator.yaml")
    ch = scenario.rig.channels
    emu = _emulator(url, "--trials", 1, "--out", tmp_path / "emu", text=LENIENT)
    # deep queues: a DrakeLcm subscription keeps one message, and a vented
    # emulator that runs on can send frame k and k + 1 between two polls
    lcm = LcmBus(url)
    frames, statuses = [], []
    lcm.subscribe(ch.tip_measurement, lambda d: frames.append(m.tip_measurement_t.decode(d)))
    lcm.subscribe(ch.rig_status, lambda d: statuses.append(m.status_t.decode(d)))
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
        lcm.publish(ch.valve_command, msg.encode())

    def wait_frame(k, resend=None):
        deadline = time.monotonic() + 120
        while not any(f.sequence == k for f in frames) and time.monotonic() < deadline:
            if resend is not None:
                resend()  # until the emulator listens
            lcm.poll(200)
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
            lcm.publish(ch.valve_command, end.encode())
            lcm.poll(200)
        assert any(s.final for s in statuses), "no final status"
    finally:
        lcm.publish(ch.valve_command, end.encode())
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


@needs_multicast
@pytest.mark.parametrize(
    "sig, code, said", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")]
)
@pytest.mark.slow
def test_a_signal_vents_the_emulator_and_says_why(tmp_path, sig, code, said):
    """The emulator's rule is the bridge's: stopped by Ctrl-C or SIGTERM mid
    trial, its valves go to 0 Pa and its last status (in its own run log)
    says VENTED and why."""
    from softarm_drake.rig.runlog import read_log

    url = _free_url()
    scenario = load_scenario(DIAGRAMS / "rig.yaml")
    commands, stop = [], threading.Event()
    listener = threading.Thread(
        target=_listen, args=(url, scenario.rig.channels.valve_command, m.valve_command_t, stop, commands)
    )
    listener.start()
    emu = _emulator(
        url,
        *("--out", tmp_path / "emu", "--lcm-log", tmp_path / "elsewhere.lcmlog"),
        text=LENIENT,
    )
    ctrl = _spawn(
        "softarm_drake.simulate",
        *("--scenario", DIAGRAMS / "rig.yaml", "--scenario-text", LENIENT, "--lcm-url", url, "--trials", 3),
        *("--out", tmp_path / "rig", "--quiet", "--no-lcm-log"),
        log=tmp_path / "ctrl.log",
    )
    try:
        wait_for(lambda: sum(c.trial == 2 and c.mode == m.MODE_PRESSURE for c in commands) >= 3, 300)
        emu.send_signal(sig)
        assert emu.wait(timeout=120) == code, open(emu.log_path).read()
    finally:
        stop.set()
        listener.join()
        emu.kill()
        ctrl.kill()
        ctrl.wait()
    s = json.loads((tmp_path / "emu" / "emulator.json").read_text())
    assert s["stopped_because"].startswith(("interrupted (SIGINT)", "terminated (SIGTERM)"))
    log = read_log(tmp_path / "elsewhere.lcmlog")  # --lcm-log: there, not in --out
    assert not (tmp_path / "emu" / "run.lcmlog").exists()
    assert s["lcm_log"]["file"].endswith("elsewhere.lcmlog")
    assert not list(tmp_path.glob("*rig*lcmlog*"))  # --no-lcm-log: no log anywhere
    assert not log.damage
    ours = [m.status_t.decode(e.data) for e in log.channel(scenario.rig.channels.rig_status)]
    last = ours[-1]
    assert last.trial == 2 and last.final and last.state == m.STATE_VENTED
    assert "emulator stopped" in last.reason and said in last.reason
    assert "vented, emulator stopped" in open(emu.log_path).read()


class DuplicatingRelay(threading.Thread):
    """Between the emulator (URL ``rig_url``) and the controller
    (``controller_url``): passes every message on, and sends each tip
    measurement twice and the one before it once more after it (a
    duplicated and a stale message for every frame)."""

    def __init__(self, rig_url, controller_url, channels):
        super().__init__(daemon=True)
        import lcm

        self.rig, self.ctrl = lcm.LCM(rig_url), lcm.LCM(controller_url)
        self.extra = 0
        self._previous = None
        self._halt = threading.Event()
        up = (channels.valve_command, channels.controller_status)
        down = (channels.rig_status, channels.emulator_truth)
        for ch in down:
            self.rig.subscribe(ch, lambda c, d: self.ctrl.publish(c, d)).set_queue_capacity(100_000)
        for ch in up:
            self.ctrl.subscribe(ch, lambda c, d: self.rig.publish(c, d)).set_queue_capacity(100_000)
        self.rig.subscribe(channels.tip_measurement, self._tip).set_queue_capacity(100_000)

    def _tip(self, channel, data):
        self.ctrl.publish(channel, data)
        self.ctrl.publish(channel, data)
        if self._previous is not None:
            self.ctrl.publish(channel, self._previous)
        self.extra += 1 + (self._previous is not None)
        self._previous = data

    def run(self):
        import select

        while not self._halt.is_set():
            ready, _, _ = select.select([self.rig.fileno(), self.ctrl.fileno()], [], [], 0.01)
            for fd in ready:
                (self.rig if fd == self.rig.fileno() else self.ctrl).handle()

    def close(self):
        self._halt.set()
        self.join()


@needs_multicast
@pytest.mark.slow
def test_a_duplicated_tip_message_changes_nothing(tmp_path):
    """Every tip measurement arrives twice, and the previous one once more
    after it: the lockstep run's summary is the pure simulation's all the
    same, and the duplicates are counted, never used."""
    rig_url, ctrl_url = _free_url(), _free_url()
    channels = load_scenario(DIAGRAMS / "rig.yaml").rig.channels
    relay = DuplicatingRelay(rig_url, ctrl_url, channels)
    relay.start()
    try:
        run_lockstep_pair(tmp_path, trials=1, rig_url=rig_url, controller_url=ctrl_url)
    finally:
        relay.close()
    sim = run_module("softarm_drake.simulate", "--trials", 1, "--out", tmp_path / "sim", "--quiet")
    assert sim.returncode == 0, sim.stderr
    a = json.loads((tmp_path / "sim" / "summary.json").read_text())["trials"][0]
    s = json.loads((tmp_path / "rig" / "summary.json").read_text())
    b = s["trials"][0]
    for key in SUMMARY_KEYS:
        assert np.allclose(
            np.array(a[key], float), np.array(b[key], float), atol=1e-9, rtol=0, equal_nan=True
        ), key
    assert relay.extra > 100
    assert (
        s["rig"]["tip_messages_duplicate"] >= relay.extra * 0.9
    )  # (a few may still be in flight at the end)
    assert s["rig"]["link_fault"] is None
