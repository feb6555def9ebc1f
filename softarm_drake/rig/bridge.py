"""LCM <-> the valve MCU over serial (``docs/rig.md``, "Serial bridge"):
the one program here that drives real valves, so every rule below fails safe.
Frames: :mod:`softarm_drake.rig.serial_frames`.

The MCU first: the bridge asks the MCU for its MCU_HELLO (HELLO every
``hello_period_s``) and forwards no set-point until the MCU's protocol
version and payload sizes equal its own. A different MCU, or one that sends
frames but no MCU_HELLO within ``hello_timeout_s`` (a program of protocol
version 1, which has no HELLO), is refused: a fault naming the difference,
VENT, and :attr:`SerialBridge.stop_reason` set. :meth:`SerialBridge.connect`
waits for that verdict before the command pumps LCM; a later MCU_HELLO (the
MCU rebooted) is checked again.

Forwarding:

* a ``valve_command_t`` PRESSURE command becomes SET_PRESSURES when it passes
  :func:`~softarm_drake.rig.messages.check_command`, belongs to the active
  trial and is newer than the last one forwarded (a duplicate or an older
  command is never acted on twice); a VENT command becomes VENT;
* an undecodable or out-of-range command is counted and answered with VENT,
  and no further command of that trial is forwarded;
* PRESSURES frames from the MCU become ``status_t`` on the rig status
  channel, one telemetry sample each (the MCU's clock); a corrupt frame is
  counted and dropped.

Fail-safe rules:

* **command watchdog**: no valid command from the controller for
  ``command_timeout_s`` during a trial: VENT to the MCU, the heartbeat stops
  (so the MCU's own 500 ms watchdog fires too), the reason goes out on the
  rig status channel. Commands resume only with a new trial's first command
  (sequence 0);
* a **heartbeat** every ``heartbeat_s`` only while the controller is alive;
* **END_TRIAL**: VENT. Between trials no controller watches the arm, so
  holding pressures would be the unsafe choice; the next trial's first
  command (the rig's re-homing) pressurises again;
* **SHUTDOWN**: VENT, then :attr:`SerialBridge.stop_reason` is set and the
  command exits 0;
* **MCU silent** for ``mcu_timeout_s``: a fault, VENT, reported, and the
  trial is latched (the heartbeat stops). When the MCU is heard again the
  link fault clears, but the MCU must pass its MCU_HELLO again (it may have
  rebooted) and commands resume only with a new trial's first command; every
  loss is counted (``link_losses``) and the command exits 3 when there was any;
* :meth:`SerialBridge.close` sends VENT before anything else; the command
  calls it from a ``finally`` on every exit (SHUTDOWN, Ctrl-C, SIGTERM, an
  exception). Only SIGKILL skips it, and then the MCU's watchdog vents.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np

from softarm_drake.rig import messages as m
from softarm_drake.rig import serial_frames as fr

LOST_LINK = "lost MCU link"


@dc.dataclass
class BridgeCounters:
    commands_received: int = 0
    commands_rejected: int = 0  # undecodable or out of range: answered with VENT
    commands_ignored: int = 0  # of another trial, or while latched (vented until a new trial)
    commands_duplicate: int = 0  # not newer than the last forwarded
    frames_sent: int = 0
    vents_sent: int = 0
    heartbeats_sent: int = 0
    mcu_frames: int = 0
    statuses_published: int = 0
    hellos_sent: int = 0
    commands_before_hello: int = 0  # valid, but the MCU was not yet accepted: not forwarded
    link_losses: int = 0  # the MCU silent for mcu_timeout_s (each a fault and a VENT)


class SerialBridge:
    """One serial port (anything with ``write``, ``read``, ``in_waiting``),
    one :class:`~softarm_drake.rig.transport.LcmBus`. Call :meth:`poll` in a
    loop and :meth:`close` when done (module docstring)."""

    def __init__(
        self,
        serial_port,
        bus,
        *,
        channels,
        pressure_limits_pa,
        heartbeat_s: float = 0.1,
        mcu_timeout_s: float = 0.5,
        command_timeout_s: float = 0.5,
        hello_period_s: float = 0.1,
        hello_timeout_s: float = 2.0,
        clock=time.monotonic,
    ):
        self.port = serial_port
        self.bus = bus
        self.channels = channels
        self.limits = list(pressure_limits_pa)
        self.heartbeat_s = heartbeat_s
        self.mcu_timeout_s = mcu_timeout_s
        self.command_timeout_s = command_timeout_s
        self.hello_period_s = hello_period_s
        self.hello_timeout_s = hello_timeout_s
        self.clock = clock
        self.parser = fr.FrameParser()
        self.mcu_clock = fr.McuClock()  # the MCU's clock wraps at 2**30 us: unwrapped here
        self.counters = BridgeCounters()
        self._seq = 0
        self._status_seq = 0
        self.trial = 0  # the trial whose commands are forwarded (0: none yet)
        self._last_forwarded = -1  # its last command's sequence
        self.latched = "between trials"  # why commands are not forwarded ('' = they are)
        self.fault = ""  # the MCU link's fault
        self.stop_reason = ""  # set by SHUTDOWN: the command should stop
        self.mcu_state = fr.MCU_VENTED
        self.mcu_hello: tuple | None = None  # the accepted MCU's MCU_HELLO values
        self._last_command = None  # clock time of the last valid command of the trial
        now = clock()
        self._started = now
        self._last_hello = None
        self._last_heartbeat = now
        self._last_mcu = now
        self.readings: list[tuple] = []  # (mcu time s, 5 pressures) accepted
        self.vent_log: list[tuple] = []  # (clock time, reason) of every VENT sent
        self.last_command_time = None  # clock time of the last valid command (any trial)
        bus.subscribe(channels.valve_command, self._on_command)

    # --- to the MCU ----------------------------------------------------------------
    def _send(self, frame_type, values=()) -> None:
        self.port.write(fr.encode(frame_type, self._seq, values))
        self._seq = (self._seq + 1) & 0xFFFF
        self.counters.frames_sent += 1

    def vent(self, reason: str) -> None:
        """VENT to the MCU now (every channel to 0 Pa)."""
        self._send(fr.VENT)
        self.counters.vents_sent += 1
        self.vent_log.append((self.clock(), reason))

    def _latch(self, reason: str) -> None:
        """Vent and forward nothing more until a new trial's first command."""
        self.vent(reason)
        self.latched = reason

    # --- from the controller ----------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        msg = m.decode(m.valve_command_t, data)
        if msg is None:
            self.counters.commands_rejected += 1
            self._latch("an undecodable valve command")
            return
        self.counters.commands_received += 1
        if msg.mode == m.MODE_SHUTDOWN:
            self._latch("SHUTDOWN from the controller")
            self.stop_reason = "SHUTDOWN from the controller"
            return
        if msg.mode == m.MODE_END_TRIAL:
            if msg.trial == self.trial and not self.latched:
                self._latch(f"trial {msg.trial} ended")
            return
        # a new trial's first command (a repeat of the active trial's is a duplicate)
        if msg.sequence == 0 and (msg.trial != self.trial or self.latched):
            self.trial, self._last_forwarded, self.latched = msg.trial, -1, ""
        if self.latched or msg.trial != self.trial:
            self.counters.commands_ignored += 1
            return
        if msg.sequence <= self._last_forwarded:
            self.counters.commands_duplicate += 1
            return
        self._last_forwarded = msg.sequence
        self._last_command = self.last_command_time = self.clock()
        why = m.check_command(msg, self.limits)
        if why:
            self.counters.commands_rejected += 1
            self._latch(f"rejected a valve command: {why}")
        elif msg.mode == m.MODE_VENT or self.fault:
            self.vent("VENT from the controller" if msg.mode == m.MODE_VENT else self.fault)
        elif self.mcu_hello is None:
            self.counters.commands_before_hello += 1
        else:
            self._send(fr.SET_PRESSURES, [float(p) for p in msg.pressure_pa])

    # --- the MCU's MCU_HELLO ---------------------------------------------------------
    def _refuse(self, why: str) -> None:
        self.fault = f"refused the MCU: {why}"
        self.vent(self.fault)
        self.stop_reason = self.fault
        self._publish(float("nan"), [float("nan")] * 5)

    def _on_hello(self, values) -> None:
        why = fr.check_hello(values)
        if not why and self.heartbeat_s >= values[1] / 1000.0:
            why = (
                f"its watchdog ({values[1]} ms) is not longer than the bridge's heartbeat "
                f"period ({self.heartbeat_s:g} s): it would vent between heartbeats"
            )
        if why:
            self.mcu_hello = None
            self._refuse(why)
        else:
            self.mcu_hello = tuple(values)

    def _ask_hello(self, now: float) -> None:
        """HELLO until the MCU answers; refused when it does not in time."""
        if self.mcu_hello is not None or self.fault:
            return
        if now - self._started > self.hello_timeout_s:
            heard = self.counters.mcu_frames > 0
            self._refuse(
                f"no MCU_HELLO within {self.hello_timeout_s:g} s"
                + (
                    f" although it sends frames: it runs an older protocol than version "
                    f"{fr.PROTOCOL_VERSION} (flash the MCU program of this release)"
                    if heard
                    else ": the MCU is not running or not on this port"
                )
            )
            return
        if self._last_hello is None or now - self._last_hello >= self.hello_period_s:
            self._send(fr.HELLO)
            self.counters.hellos_sent += 1
            self._last_hello = now

    def connect(self, poll=None) -> bool:
        """Wait for the MCU's verdict (serial only, LCM is not pumped, so the
        controller's first commands wait in the socket): true once it is
        accepted, false when it is refused (:attr:`fault` says why).
        ``poll`` (default: sleep 2 ms) runs between reads."""
        while self.mcu_hello is None and not self.fault:
            self._serial(self.clock())
            if poll is None:
                time.sleep(0.002)
            else:
                poll()
        return self.mcu_hello is not None

    # --- the loop ------------------------------------------------------------------
    def poll(self, timeout_ms: int = 5) -> None:
        """Pump LCM, read the serial port, publish, keep the watchdogs."""
        self.bus.poll(timeout_ms)
        now = self.clock()
        self._serial(now)
        silent = self._last_command is not None and now - self._last_command > self.command_timeout_s
        if not self.latched and silent:
            self._latch(f"controller silent for more than {self.command_timeout_s:g} s: vented")
            self._publish(float("nan"), [float("nan")] * 5)
        alive = not self.latched and self._last_command is not None
        if alive and now - self._last_heartbeat >= self.heartbeat_s:
            self._send(fr.HEARTBEAT, [int(now * 1000) & 0xFFFFFFFF])
            self.counters.heartbeats_sent += 1
            self._last_heartbeat = now
        if not self.fault and now - self._last_mcu > self.mcu_timeout_s:
            self.fault = f"{LOST_LINK}: no valid frame for {self.mcu_timeout_s:g} s"
            self.counters.link_losses += 1
            self._latch(self.fault)
            self._publish(float("nan"), [float("nan")] * 5)

    def _serial(self, now: float) -> None:
        """Read the MCU's frames; ask for its MCU_HELLO until it is accepted.
        Telemetry is published from an accepted MCU only."""
        data = self.port.read(self.port.in_waiting or 1)
        for frame in self.parser.feed(data):
            self._last_mcu = now
            if self.fault.startswith(LOST_LINK):  # heard again: the MCU must say who it is again
                self.fault, self.mcu_hello = "", None
                self._started, self._last_hello = now, None
            self.counters.mcu_frames += 1
            if frame.type == fr.MCU_HELLO:
                self._on_hello(frame.values)
            elif self.mcu_hello is None:
                continue
            elif frame.type == fr.PRESSURES:
                t_us, *pressures = frame.values
                self._publish(self.mcu_clock.seconds(t_us), pressures)
            elif frame.type == fr.MCU_STATUS:
                self.mcu_state = frame.values[0]
        self._ask_hello(now)

    def state(self) -> tuple[int, str]:
        """(status_t state, reason) as the rig reports them."""
        if self.fault:
            return m.STATE_FAULT, self.fault
        if self.latched and self.latched.startswith(("controller silent", "rejected", "an undecodable")):
            return m.STATE_FAULT, self.latched
        if self.latched or self.mcu_state != fr.MCU_OK:
            return m.STATE_VENTED, self.latched or "the MCU is vented"
        return m.STATE_OK, ""

    def _publish(self, t_s: float, pressures, final: bool = False) -> None:
        p = np.asarray(pressures, dtype=float).reshape(1, 5)
        samples = {"t_s": [t_s], "chamber_pressure": p} if np.all(np.isfinite(p)) else {}
        if samples:
            self.readings.append((t_s, *p[0]))
        state, reason = self.state()
        msg = m.make_status(
            t_s=t_s if np.isfinite(t_s) else 0.0,
            trial=self.trial,
            sequence=self._status_seq,
            state=state,
            reason=reason,
            final=final,
            samples=samples,
            received=self.counters.commands_received,
            rejected=self.counters.commands_rejected,
        )
        self._status_seq += 1
        self.bus.publish(self.channels.rig_status, msg.encode())
        self.counters.statuses_published += 1

    def close(self, reason: str) -> None:
        """VENT first, whatever else fails, then say why on the status channel."""
        try:
            self.vent(f"bridge stopping: {reason}")
            if hasattr(self.port, "flush"):
                self.port.flush()
        finally:
            self.latched = self.latched or f"bridge stopping: {reason}"
            try:
                self._publish(float("nan"), [float("nan")] * 5, final=True)
            except Exception:  # noqa: BLE001 - the VENT went out; a lost status is only a lost message
                pass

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
            "mcu_hello": None
            if self.mcu_hello is None
            else {
                "protocol_version": self.mcu_hello[0],
                "watchdog_ms": self.mcu_hello[1],
                "payload_sizes": {
                    fr.NAMES[t]: size
                    for t, size in zip(self.mcu_hello[2::2], self.mcu_hello[3::2], strict=True)
                },
            },
            "vents": [{"reason": why} for _, why in self.vent_log],
        }
