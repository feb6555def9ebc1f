"""The reference valve-MCU program: the MCU's side of the serial protocol
(``frames.py``), for a lab to flash as it is and adapt in ``valve_board.py`` only."""

# What it does, forever:
#
# * parses frames from the host (CRC-checked; corrupt frames are counted and
#   dropped, and the console says so at most once a second) and acts on
#   SET_PRESSURES (a set-point per channel in whole pascals, clamped to
#   [0, MAX_PRESSURE_PA]; a NaN vents), VENT (every channel to 0 Pa),
#   HEARTBEAT and HELLO (answered with MCU_HELLO: protocol version, watchdog,
#   payload sizes; also sent at boot);
# * **watchdog**: no valid frame for 500 ms vents every channel on its own and
#   reports the MCU as vented, until the next SET_PRESSURES;
# * reports PRESSURES (its clock in us and the five readings) every 10 ms
#   (100 Hz) and MCU_STATUS (state, bad frames seen) every 100 ms and at once
#   when it vents;
# * allocates nothing per frame (integer payloads, preallocated buffers:
#   ``frames.py``), runs the collector at a time of its choosing (once a
#   second, MicroPython) and prints a one-line report every minute (frames,
#   bad frames, free heap, longest collection);
# * vents before it stops, whatever stops it (Ctrl-C, SIGTERM under CPython,
#   an error).
#
# It runs unchanged on a MicroPython board (the protocol on ``machine.UART``),
# on MicroPython's unix port and under CPython (the protocol on a pty or a
# serial device), which is how the tests run it, under both interpreters::
#
#     python softarm_drake/rig/mcu/main.py --port /dev/ttyUSB0 [--baud 115200]
#     micropython softarm_drake/rig/mcu/main.py --port /dev/pts/7
#
# Flashing a MicroPython board (docs/rig.md, "Valve MCU")::
#
#     mpremote cp softarm_drake/rig/mcu/frames.py softarm_drake/rig/mcu/valve_board.py :
#     mpremote cp softarm_drake/rig/mcu/main.py :main.py
#     mpremote reset

import gc
import sys
import time

import frames
import valve_board

WATCHDOG_MS = 500
PRESSURES_PERIOD_MS = 10
STATUS_PERIOD_MS = 100
COLLECT_PERIOD_MS = 1000
REPORT_PERIOD_MS = 60000
BAD_FRAME_LOG_MS = 1000  # at most one console line a second about bad frames
MAX_PRESSURE_PA = 100000  # the MCU's own ceiling (whole Pa), above any controller limit
MICROPYTHON = sys.implementation.name == "micropython"

ticks_ms = valve_board.ticks_ms
ticks_us = valve_board.ticks_us
elapsed_ms = valve_board.ticks_diff


def log(text):
    """A line for the operator: the board's console (its REPL, not the
    protocol's UART) on MicroPython, stderr under CPython."""
    if MICROPYTHON:
        print("mcu: " + text)
    else:
        print("mcu: " + text, file=sys.stderr)


def heap_free():
    """Free heap bytes (MicroPython), or -1 where the interpreter does not say."""
    return gc.mem_free() if hasattr(gc, "mem_free") else -1


class Mcu:
    """The program's state. :meth:`step` is one pass of the main loop;
    :meth:`receive`, :meth:`report_pressures` and :meth:`report_status` are
    its parts (also driven one by one to measure their allocation)."""

    def __init__(self, port):
        self.port = port
        self.parser = frames.FrameParser()
        self.rx = bytearray(64)
        # one buffer per frame type sent: no allocation per frame
        self.out = {}
        for t in (frames.PRESSURES, frames.MCU_STATUS, frames.MCU_HELLO):
            self.out[t] = bytearray(frames.frame_size(t))
        self.sequence = 0
        self.state = frames.MCU_VENTED  # vented until told otherwise
        self.setpoints = [0] * 5
        self.incoming = [0] * 5
        self.readings = [0] * 5
        self.frames = 0
        self.bad_logged = 0
        self.gc_max_us = 0
        now = ticks_ms()
        self.last_valid = now
        self.last_pressures = now
        self.last_status = now
        self.last_collect = now
        self.last_report = now
        self.last_bad_log = now
        valve_board.write_valves(self.setpoints)

    # --- to the host ---------------------------------------------------------------
    def _sent(self, frame_type):
        self.port.write(self.out[frame_type])
        self.sequence = (self.sequence + 1) & 0xFFFF

    def report_pressures(self):
        """PRESSURES: the MCU's clock as it is (it wraps at 2**30 us, the host
        unwraps it) and the five readings."""
        buf = self.out[frames.PRESSURES]
        frames.begin(buf, frames.PRESSURES, self.sequence)
        frames.put_u32(buf, frames.PAYLOAD_AT, ticks_us())
        valve_board.read_pressures(self.readings)
        for k in range(5):
            frames.put_f32_int(buf, frames.PAYLOAD_AT + 4 + 4 * k, self.readings[k])
        frames.seal(buf, frames.PRESSURES)
        self._sent(frames.PRESSURES)

    def report_status(self):
        buf = self.out[frames.MCU_STATUS]
        frames.begin(buf, frames.MCU_STATUS, self.sequence)
        frames.put_u8(buf, frames.PAYLOAD_AT, self.state)
        dropped = self.parser.stats.dropped
        frames.put_u16(buf, frames.PAYLOAD_AT + 1, dropped if dropped < 0xFFFF else 0xFFFF)
        frames.seal(buf, frames.MCU_STATUS)
        self._sent(frames.MCU_STATUS)

    def hello(self):
        """MCU_HELLO: what the host checks before it sends a set-point."""
        frames.put_hello(self.out[frames.MCU_HELLO], self.sequence, WATCHDOG_MS)
        self._sent(frames.MCU_HELLO)

    # --- the valves ------------------------------------------------------------------
    def vent(self, why):
        for k in range(5):
            self.setpoints[k] = 0
        valve_board.write_valves(self.setpoints)
        if self.state != frames.MCU_VENTED:
            self.state = frames.MCU_VENTED
            log("VENT: " + why)
            self.report_status()  # the host learns at once, not at the next period

    def _set_pressures(self):
        parser = self.parser
        for k in range(5):
            v = frames.get_pa(parser.buf, parser.offset + 4 * k, MAX_PRESSURE_PA)
            if v == frames.NAN_PA:  # never apply
                self.vent("NaN set-point")
                return
            self.incoming[k] = v
        for k in range(5):
            self.setpoints[k] = self.incoming[k]
        valve_board.write_valves(self.setpoints)
        self.state = frames.MCU_OK

    # --- the loop ---------------------------------------------------------------------
    def receive(self, now):
        """Read what the host sent and act on every valid frame in it."""
        n = self.port.readinto(self.rx)
        taken = 0
        parser = self.parser
        while True:
            taken += parser.push(self.rx, taken, n)
            while parser.next():
                self.frames += 1
                self.last_valid = now
                t = parser.type
                if t == frames.SET_PRESSURES:
                    self._set_pressures()
                elif t == frames.VENT:
                    self.vent("VENT from the host")
                elif t == frames.HELLO:
                    self.hello()
            if taken >= n:
                return

    def step(self):
        now = ticks_ms()
        self.receive(now)
        quiet = elapsed_ms(now, self.last_valid)
        if quiet > WATCHDOG_MS and self.state != frames.MCU_VENTED:
            self.vent("watchdog: no valid frame for " + str(quiet) + " ms")
        if elapsed_ms(now, self.last_pressures) >= PRESSURES_PERIOD_MS:
            self.report_pressures()
            self.last_pressures = now
        if elapsed_ms(now, self.last_status) >= STATUS_PERIOD_MS:
            self.report_status()
            self.last_status = now
        self.housekeeping(now)

    def housekeeping(self, now):
        """Bad frames on the console (at most once a second), the collector
        once a second (MicroPython: at a time of the program's choosing, with
        its duration kept), a report every minute."""
        stats = self.parser.stats
        if stats.dropped != self.bad_logged and elapsed_ms(now, self.last_bad_log) >= BAD_FRAME_LOG_MS:
            log(
                "bad frames: "
                + str(stats.dropped - self.bad_logged)
                + " dropped ("
                + stats.last_rejection
                + " the latest), "
                + str(stats.dropped)
                + " in all"
            )
            self.bad_logged = stats.dropped
            self.last_bad_log = now
        if MICROPYTHON and elapsed_ms(now, self.last_collect) >= COLLECT_PERIOD_MS:
            t0 = ticks_us()
            gc.collect()
            took = valve_board.ticks_diff(ticks_us(), t0)
            if took > self.gc_max_us:
                self.gc_max_us = took
            self.last_collect = now
        if elapsed_ms(now, self.last_report) >= REPORT_PERIOD_MS:
            log(
                "alive: "
                + str(self.frames)
                + " frames, "
                + str(stats.dropped)
                + " bad, heap free "
                + str(heap_free())
                + " B, longest collection "
                + str(self.gc_max_us)
                + " us, "
                + ("vented" if self.state == frames.MCU_VENTED else "pressurised")
            )
            self.last_report = now


def _stop_on_sigterm():
    """CPython: SIGTERM stops the loop like Ctrl-C (so the ``finally`` vents).
    A board has no signals, nor has MicroPython's unix port (SIGTERM ends it
    without the ``finally``; the bridge's and the valves' own safe states
    cover that, docs/rig.md)."""
    try:
        import signal
    except ImportError:
        return

    def stop(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, stop)


def main(argv=None):
    port = valve_board.open_port(sys.argv[1:] if argv is None else argv)
    _stop_on_sigterm()
    mcu = Mcu(port)
    log(
        "running: protocol "
        + str(frames.PROTOCOL_VERSION)
        + ", watchdog "
        + str(WATCHDOG_MS)
        + " ms, PRESSURES every "
        + str(PRESSURES_PERIOD_MS)
        + " ms, heap free "
        + str(heap_free())
        + " B, vented"
    )
    mcu.hello()
    why = "stopped"
    try:
        while True:
            mcu.step()
            time.sleep(0.001)
    except KeyboardInterrupt as exc:
        why = "stopped (" + (str(exc) or "interrupted") + ")"
    except Exception as exc:  # noqa: BLE001 - whatever it is, vent first
        why = "stopped by an error: " + repr(exc)
        raise
    finally:
        was_vented = mcu.state == frames.MCU_VENTED
        mcu.vent(why)  # the valves first; then the line (and MCU_STATUS) saying why
        if was_vented:
            log("VENT: " + why + " (already vented)")


if __name__ == "__main__":
    main()
