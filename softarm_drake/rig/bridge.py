"""LCM <-> the valve MCU over serial (pyserial), protocol in
:mod:`softarm_drake.rig.serial_protocol`.

* ``valve_command_t`` on the command channel -> SET_PRESSURES (or VENT)
  frames; commands that fail :func:`~softarm_drake.rig.messages.check_command`
  are counted and replaced by VENT, never forwarded.
* PRESSURES frames from the MCU -> ``status_t`` on the rig status channel
  (one telemetry sample per frame, the MCU clock as its time); a corrupt
  frame is counted and dropped.
* A HEARTBEAT every ``heartbeat_s`` keeps the MCU's own watchdog quiet;
  no valid MCU frame for ``mcu_timeout_s`` makes the bridge vent and report
  the fault on the status channel.
"""

import dataclasses as dc
import time

import numpy as np

from softarm_drake.rig import messages as m
from softarm_drake.rig import serial_protocol as sp


@dc.dataclass
class BridgeCounters:
    commands_received: int = 0
    commands_rejected: int = 0
    frames_sent: int = 0
    mcu_frames: int = 0
    statuses_published: int = 0


class SerialBridge:
    """One serial port, one LCM instance. Call :meth:`poll` in a loop."""

    def __init__(
        self,
        serial_port,
        lcm,
        *,
        channels,
        pressure_limits_pa,
        heartbeat_s: float = 0.1,
        mcu_timeout_s: float = 0.5,
    ):
        self.port = serial_port
        self.lcm = lcm
        self.channels = channels
        self.limits = list(pressure_limits_pa)
        self.heartbeat_s = heartbeat_s
        self.mcu_timeout_s = mcu_timeout_s
        self.parser = sp.FrameParser()
        self.counters = BridgeCounters()
        self._seq = 0
        self._status_seq = 0
        self._trial = 0
        self._last_heartbeat = 0.0
        self._last_mcu = time.monotonic()
        self.fault = ""
        self.readings: list[tuple] = []  # (mcu time s, 5 pressures) accepted, for the summary
        lcm.Subscribe(channels.valve_command, self._on_command)

    def _send(self, frame_type, values=()) -> None:
        self.port.write(sp.encode(frame_type, self._seq, values))
        self._seq = (self._seq + 1) & 0xFFFF
        self.counters.frames_sent += 1

    def _on_command(self, data: bytes) -> None:
        try:
            msg = m.valve_command_t.decode(data)
        except ValueError:
            self.counters.commands_rejected += 1
            self._send(sp.VENT)
            return
        self.counters.commands_received += 1
        if msg.mode in (m.MODE_END_TRIAL, m.MODE_SHUTDOWN):
            return
        self._trial = msg.trial
        why = m.check_command(msg, self.limits)
        if why:
            self.counters.commands_rejected += 1
            self._send(sp.VENT)
        elif msg.mode == m.MODE_VENT or self.fault:
            self._send(sp.VENT)
        else:
            self._send(sp.SET_PRESSURES, [float(p) for p in msg.pressure_pa])

    def poll(self, timeout_ms: int = 10) -> None:
        """Pump LCM, read the serial port, publish, keep the heartbeat."""
        self.lcm.HandleSubscriptions(timeout_ms)
        data = self.port.read(self.port.in_waiting or 1)
        now = time.monotonic()
        for frame in self.parser.feed(data):
            self._last_mcu = now
            self.counters.mcu_frames += 1
            if frame.type == sp.PRESSURES:
                t_us, *pressures = frame.values
                self._publish(t_us * 1e-6, pressures)
        if now - self._last_heartbeat >= self.heartbeat_s:
            self._send(sp.HEARTBEAT, [int(now * 1000) & 0xFFFFFFFF])
            self._last_heartbeat = now
        if not self.fault and now - self._last_mcu > self.mcu_timeout_s:
            self.fault = f"lost MCU link: no valid frame for {self.mcu_timeout_s:g} s"
            self._send(sp.VENT)
            self._publish(float("nan"), [float("nan")] * 5)

    def _publish(self, t_s: float, pressures) -> None:
        p = np.asarray(pressures, dtype=float).reshape(1, 5)
        samples = {"t_s": [t_s], "chamber_pressure": p} if np.all(np.isfinite(p)) else {}
        if samples:
            self.readings.append((t_s, *p[0]))
        msg = m.make_status(
            t_s=t_s if np.isfinite(t_s) else 0.0,
            trial=self._trial,
            sequence=self._status_seq,
            state=m.STATE_FAULT if self.fault else m.STATE_OK,
            reason=self.fault,
            samples=samples,
            received=self.counters.commands_received,
            rejected=self.counters.commands_rejected,
        )
        self._status_seq += 1
        self.lcm.Publish(self.channels.rig_status, msg.encode())
        self.counters.statuses_published += 1

    def summary(self) -> dict:
        st = self.parser.stats
        return {
            **dc.asdict(self.counters),
            "corrupt_frames_dropped": st.dropped,
            "bad_crc": st.bad_crc,
            "bad_length": st.bad_length,
            "unknown_type": st.unknown_type,
            "garbage_bytes": st.garbage_bytes,
            "fault": self.fault or None,
        }
