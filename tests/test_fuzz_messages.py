"""No message can crash a process (``docs/rig.md``, *Damaged messages*).

Every field of every LCM message type is mutated many times (NaN, ±inf,
huge, negative, wrong sizes, truncated or corrupted bytes) and fed to every
process that receives that type: the controller's rig link, the emulator,
the serial bridge, the camera node and replay's log reader. Nothing may
raise, and a damaged message of the running trial must end as a latched
fault (controller side) or a rejected command (rig side), never be used."""

import dataclasses as dc
import random

import numpy as np
import pytest

from softarm_drake.config.scenario import Scenario
from softarm_drake.emulator.server import RigEmulatorIo
from softarm_drake.rig import messages as m
from softarm_drake.rig import serial_frames as fr
from softarm_drake.rig.bridge import SerialBridge
from softarm_drake.rig.camera_node import CameraNode
from softarm_drake.rig.config import RigChannels
from softarm_drake.stations.rig import RigLink

SCENARIO = Scenario(station="rig")
BAD_FLOATS = [float("nan"), float("inf"), float("-inf"), 1e300, -1e300, -1.0, -1e-3]
BAD_INTS = [-1, -(2**31), 2**31 - 1, -(2**62), 2**62]
ROUNDS = 6  # random damages of the bytes per message


class _Bus:
    """Stands for an LcmBus: the receivers only subscribe and publish."""

    def __init__(self):
        self.sent = []

    def subscribe(self, channel, handler):
        pass

    def subscribe_all(self, handler):
        pass

    def publish(self, channel, data):
        self.sent.append((channel, data))

    def poll(self, timeout_ms=0):
        pass


class _Port:
    in_waiting = 0

    def __init__(self):
        self.written = b""

    def write(self, data):
        self.written += data

    def read(self, n):
        return b""


def good_tip(trial=1, seq=3):
    msg = m.tip_measurement_t()
    msg.utime, msg.wall_utime, msg.trial, msg.sequence = 650_000, 1, trial, seq
    msg.valid, msg.capture_time_s, msg.position_m = True, 0.6, [0.05, 0.05, 0.65]
    return msg


def good_status(trial=1, seq=3):
    return m.make_status(
        t_s=0.65,
        trial=trial,
        sequence=seq,
        samples={
            "t_s": [0.6, 0.65],
            "chamber_pressure": np.full((2, 5), 5e3),
            "valve_pressure": np.full((2, 5), 5e3),
        },
    )


def good_truth(trial=1, seq=3):
    return m.make_truth(
        t_s=0.65,
        trial=trial,
        sequence=seq,
        samples={"t_s": [0.6, 0.65], "true_tip": np.full((2, 3), 0.3), "configuration": np.full((2, 3), 0.1)},
    )


def good_command(trial=1, seq=4, mode=m.MODE_PRESSURE):
    return m.make_command(
        t_s=0.65,
        trial=trial,
        sequence=seq,
        measurement_sequence=3,
        pressures=[5e3] * 5,
        mode=mode,
        trial_end_s=30.0,
    )


def mutations(msg):
    """(label, bytes) of ``msg`` with one field damaged, then its bytes damaged."""
    rng = random.Random(0)
    for name in msg.__slots__:
        value = getattr(msg, name)
        if isinstance(value, bool):
            candidates = [not value]
        elif isinstance(value, int):
            candidates = BAD_INTS
        elif isinstance(value, float):
            candidates = BAD_FLOATS
        elif isinstance(value, str):
            candidates = ["x" * 5000, "\u00e9\u0000"]
        elif isinstance(value, (list, tuple)):
            flat = np.asarray(value, dtype=float)
            candidates = []
            for bad in BAD_FLOATS:
                arr = flat.copy()
                if arr.size:
                    arr.flat[rng.randrange(arr.size)] = bad
                candidates.append(arr.tolist())
            candidates.append(flat.tolist()[:-1])  # one row or value short
        else:
            continue
        for bad in candidates:
            mutated = type(msg).decode(msg.encode())
            setattr(mutated, name, bad)
            try:
                data = mutated.encode()
            except Exception:  # noqa: BLE001 - the value cannot go on the wire: nothing to receive
                continue
            yield f"{name}={bad!r:.40}", data
    data = msg.encode()
    for k in range(ROUNDS):
        cut = rng.randrange(1, len(data))
        yield f"truncated at {cut}", data[:cut]
        flipped = bytearray(data)
        flipped[rng.randrange(8, len(data))] ^= 0xFF
        yield f"byte flipped ({k})", bytes(flipped)
    yield "wrong fingerprint", b"\x00" * 8 + data[8:]
    yield "empty", b""


CHECKS = {
    "tip": lambda msg: m.check_measurement(msg, SCENARIO.rig, 1),
    "status": lambda msg: m.check_status(msg, SCENARIO.rig, 1),
    "truth": m.check_truth,
}


def _link():
    return RigLink(scenario=SCENARIO, bus=_Bus())


@pytest.mark.parametrize(
    "kind,make,handler",
    [
        ("tip", good_tip, "_on_tip"),
        ("status", good_status, "_on_status"),
        ("truth", good_truth, "_on_truth"),
    ],
)
def test_the_controller_link_survives_every_damaged_message(kind, make, handler):
    for label, data in mutations(make()):
        link = _link()
        getattr(link, handler)(data)  # must not raise
        msg = m.decode(type(make()), data)
        fault = link.take_pending_fault(1)
        if msg is None or msg.trial != 1:
            continue
        bad = CHECKS[kind](msg)
        if kind == "truth":
            assert not bad or 1 not in link._truth, label  # dropped, never used as truth
        elif bad:
            assert fault, f"{kind} {label}: damaged but no fault latched"
            store = link._frames if kind == "tip" else link._telemetry
            assert 1 not in store, f"{kind} {label}: a damaged message was kept"
        if kind == "status" and msg.state != m.STATE_OK and not bad:
            assert fault.startswith("rig "), label  # the rig vented or faulted: reported


def test_a_nan_chamber_reading_is_a_fault_naming_it():
    msg = good_status()
    msg.chamber_pressure_pa[1][2] = float("nan")
    link = _link()
    link._on_status(msg.encode())
    assert link.take_pending_fault(1) == (
        "chamber pressure reading out of range: [5000, 5000, nan, 5000, 5000] Pa (limit 60000 Pa)"
    )


def test_the_emulator_survives_every_damaged_command():
    for mode in (m.MODE_PRESSURE, m.MODE_VENT, m.MODE_END_TRIAL, m.MODE_SHUTDOWN):
        for label, data in mutations(good_command(mode=mode)):
            io = RigEmulatorIo(scenario=SCENARIO, bus=_Bus())
            io._on_command(data)  # must not raise
            msg = m.decode(m.valve_command_t, data)
            if msg is None or m.check_command(msg, SCENARIO.controller.pressure_limit_pa):
                assert io.rejected >= 1 or io.shutdown, f"mode {mode} {label}: not rejected"
                assert not io.end_requests, f"mode {mode} {label}: a damaged END_TRIAL was acted on"
                for cmd in io.commands.values():
                    assert io._accepted(cmd) == (0.0,) * 5, label  # never applied


def test_the_serial_bridge_survives_every_damaged_command():
    for mode in (m.MODE_PRESSURE, m.MODE_VENT, m.MODE_END_TRIAL, m.MODE_SHUTDOWN):
        for label, data in mutations(good_command(mode=mode)):
            port = _Port()
            bridge = SerialBridge(
                port, _Bus(), channels=RigChannels(), pressure_limits_pa=SCENARIO.controller.pressure_limit_pa
            )
            bridge._on_command(good_command(seq=0).encode())  # the trial runs
            before = bridge.counters.commands_rejected
            bridge._on_command(data)  # must not raise
            msg = m.decode(m.valve_command_t, data)
            if msg is None or (
                msg.mode == m.MODE_PRESSURE and m.check_command(msg, SCENARIO.controller.pressure_limit_pa)
            ):
                if msg is None or msg.trial == 1 and msg.sequence > 0:
                    assert bridge.counters.commands_rejected > before or bridge.latched, label


def test_the_camera_node_survives_every_damaged_command():
    for mode in (m.MODE_PRESSURE, m.MODE_SHUTDOWN):
        for label, data in mutations(good_command(seq=0, mode=mode)):
            node = CameraNode(cameras=[], tracker=None, ball_radius_m=0.01, rig=SCENARIO.rig, bus=_Bus())
            node._on_command(data)  # must not raise
            msg = m.decode(m.valve_command_t, data)
            if msg is None or m.check_command(msg, [float("inf")] * 5):
                assert node.trial == 0 and not node.shutdown, label  # nothing started or stopped


def test_replay_reads_a_log_with_damaged_messages_without_raising():
    from softarm_drake.stations import log_record as record

    names = dc.asdict(SCENARIO.rig.channels)

    class _Event:
        def __init__(self, channel, data):
            self.channel, self.data = channel, data

    class _Contents:
        def __init__(self, events):
            self.events = events

    makers = {
        "valve_command": good_command,
        "tip_measurement": good_tip,
        "rig_status": good_status,
        "emulator_truth": good_truth,
        "controller_status": good_status,
    }
    events = []
    for key, make in makers.items():
        events += [_Event(names[key], data) for _, data in mutations(make())]
    trials, runs, undecodable = record._split(_Contents(events), SCENARIO, "")
    assert undecodable  # counted, so replay can refuse the log (exit 2) with where


class _FeedPort(_Port):
    """A serial port that delivers ``data`` once."""

    def __init__(self, data: bytes):
        super().__init__()
        self.data = data

    @property
    def in_waiting(self):
        return len(self.data)

    def read(self, n):
        out, self.data = self.data[:n], self.data[n:]
        return out


def mcu_frames():
    """(label, bytes) from the MCU side: valid frames with damaged values, and damaged bytes."""
    rng = random.Random(1)
    yield "good", fr.encode(fr.PRESSURES, 1, [1000, 5e3, 0.0, 0.0, 0.0, 0.0])
    for bad in BAD_FLOATS + [3.4e38]:
        for ch in range(5):
            values = [5e3] * 5
            values[ch] = bad
            try:
                frame = fr.encode(fr.PRESSURES, 2, [2000, *values])
            except OverflowError:
                continue  # not a float32: an MCU cannot send it
            yield f"pressure[{ch}]={bad}", frame
    for t_us in (0, 2**32 - 1):
        yield f"t_us={t_us}", fr.encode(fr.PRESSURES, 3, [t_us, 5e3, 0, 0, 0, 0])
    for state, code in ((255, 65535), (7, 0)):
        yield f"status {state}", fr.encode(fr.MCU_STATUS, 4, [state, code])
    good = fr.encode(fr.PRESSURES, 5, [3000, 5e3, 0, 0, 0, 0])
    for k in range(ROUNDS):
        flipped = bytearray(good)
        flipped[rng.randrange(len(good))] ^= 0xFF
        yield f"flipped ({k})", bytes(flipped)
        yield f"garbage ({k})", bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
    yield "truncated", good[:-3]
    for version in (0, 1, 3, 65535):
        yield f"hello version {version}", fr.encode(fr.MCU_HELLO, 6, fr.hello_values(500, version=version))
    for watchdog_ms in (0, 100, 65535):
        yield f"hello watchdog {watchdog_ms}", fr.encode(fr.MCU_HELLO, 7, fr.hello_values(watchdog_ms))
    hello = fr.encode(fr.MCU_HELLO, 8, fr.hello_values(500))
    for k in range(len(hello) - 4):  # every byte of the payload and header damaged (the CRC repaired)
        damaged = bytearray(hello)
        damaged[2 + k] ^= 0x5A
        damaged[-2:] = fr.crc16_ccitt(damaged, 0xFFFF, 2, len(damaged) - 2).to_bytes(2, "little")
        yield f"hello byte {2 + k}", bytes(damaged)


def test_the_serial_bridge_survives_every_damaged_mcu_frame():
    """What the MCU sends: a frame that passes its CRC but carries NaN, inf or
    huge readings, odd states, damaged bytes. The bridge never raises; what it
    publishes is either no reading or one the controller's check refuses."""
    for label, data in mcu_frames():
        bus = _Bus()
        hello = fr.encode(fr.MCU_HELLO, 0, fr.hello_values(500))  # an MCU of this protocol first
        bridge = SerialBridge(
            _FeedPort(hello + data),
            bus,
            channels=RigChannels(),
            pressure_limits_pa=SCENARIO.controller.pressure_limit_pa,
        )
        bridge._on_command(good_command(seq=0).encode())
        bridge.poll(0)  # must not raise
        assert bridge.mcu_hello is not None or label.startswith("hello"), label
        if label.startswith("hello") and bridge.mcu_hello is None:  # a damaged MCU_HELLO: refused, said why
            assert bridge.fault.startswith("refused the MCU") and bridge.stop_reason, label
        for channel, raw in bus.sent:
            if channel != RigChannels().rig_status:
                continue
            status = m.decode(m.status_t, raw)
            assert status is not None, label
            why = m.check_status(status, SCENARIO.rig, status.trial)  # must not raise either
            readings = np.asarray(status.chamber_pressure_pa, dtype=float)
            if readings.size and (not np.all(np.isfinite(readings)) or readings.max() > 6e4):
                assert why, f"{label}: an impossible reading would pass the controller's check"


def test_a_final_status_carries_its_reason_and_note_apart():
    text = m.outcome_reason(
        "lost link: no tip measurement 12 of trial 3 within 1 s", "learning frozen at trial 3"
    )
    assert m.split_outcome(text) == (
        "lost link: no tip measurement 12 of trial 3 within 1 s",
        "learning frozen at trial 3",
    )
    assert m.split_outcome(m.outcome_reason("", "")) == ("", "")
    assert m.split_outcome("camera lost; then more") == ("camera lost; then more", "")
