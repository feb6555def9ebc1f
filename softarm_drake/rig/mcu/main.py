"""The reference valve-MCU program: the MCU's side of the serial protocol
(``frames.py``), for a lab to flash as it is and adapt in ``valve_board.py`` only.

What it does, forever:

* parses frames from the host (CRC-checked; corrupt frames are counted and
  dropped) and acts on SET_PRESSURES (a set-point per channel, clamped to
  [0, MAX_PRESSURE_PA]), VENT (every channel to 0 Pa) and HEARTBEAT;
* **watchdog**: no valid frame for 500 ms vents every channel on its own and
  reports the MCU as vented, until the next SET_PRESSURES;
* reports PRESSURES (its clock in us and the five readings) every 10 ms
  (100 Hz) and MCU_STATUS (state, bad frames seen) every 100 ms;
* vents before it stops, whatever stops it (Ctrl-C, SIGTERM under CPython,
  an error).

It runs unchanged on a MicroPython board (the protocol on ``machine.UART``),
on MicroPython's unix port and under CPython (the protocol on a pty or a
serial device), which is how the tests run it, under both interpreters::

    python softarm_drake/rig/mcu/main.py --port /dev/ttyUSB0 [--baud 115200]
    micropython softarm_drake/rig/mcu/main.py --port /dev/pts/7

Flashing a MicroPython board (docs/rig.md, "Valve MCU")::

    mpremote cp softarm_drake/rig/mcu/frames.py softarm_drake/rig/mcu/valve_board.py :
    mpremote cp softarm_drake/rig/mcu/main.py :main.py
    mpremote reset
"""

import sys
import time

import frames
import valve_board

WATCHDOG_MS = 500
PRESSURES_PERIOD_MS = 10
STATUS_PERIOD_MS = 100
MAX_PRESSURE_PA = 100e3  # the MCU's own ceiling, above any controller limit

ticks_ms = valve_board.ticks_ms
ticks_us = valve_board.ticks_us
elapsed_ms = valve_board.ticks_diff


def log(text):
    """A line for the operator: the board's console (its REPL, not the
    protocol's UART) on MicroPython, stderr under CPython."""
    if sys.implementation.name == "micropython":
        print("mcu: " + text)
    else:
        print("mcu: " + text, file=sys.stderr)


class Mcu:
    """The program's state; :meth:`step` is one pass of the main loop."""

    def __init__(self, port):
        self.port = port
        self.parser = frames.FrameParser()
        # one buffer per frame type sent: no allocation per frame
        self.out = {t: bytearray(frames.frame_size(t)) for t in (frames.PRESSURES, frames.MCU_STATUS)}
        self.sequence = 0
        self.state = frames.MCU_VENTED  # vented until told otherwise
        self.setpoints = [0.0] * 5
        now = ticks_ms()
        self.last_valid = now
        self.last_pressures = now
        self.last_status = now
        valve_board.write_valves(self.setpoints)

    def send(self, frame_type, values=()):
        buf = self.out[frame_type]
        frames.encode_into(buf, frame_type, self.sequence, values)
        self.port.write(buf)
        self.sequence = (self.sequence + 1) & 0xFFFF

    def vent(self, why):
        self.setpoints = [0.0] * 5
        valve_board.write_valves(self.setpoints)
        if self.state != frames.MCU_VENTED:
            log("VENT: " + why)
        self.state = frames.MCU_VENTED

    def handle(self, frame, now):
        self.last_valid = now
        if frame.type == frames.SET_PRESSURES:
            p = [min(max(float(v), 0.0), MAX_PRESSURE_PA) for v in frame.values]
            if any(v != v for v in frame.values):  # NaN: never apply
                self.vent("NaN set-point")
                return
            self.setpoints = p
            valve_board.write_valves(p)
            self.state = frames.MCU_OK
        elif frame.type == frames.VENT:
            self.vent("VENT from the host")

    def step(self):
        data = self.port.read_available()
        now = ticks_ms()
        for frame in self.parser.feed(data):
            self.handle(frame, now)
        quiet = elapsed_ms(now, self.last_valid)
        if quiet > WATCHDOG_MS and self.state != frames.MCU_VENTED:
            self.vent("watchdog: no valid frame for " + str(quiet) + " ms")
        if elapsed_ms(now, self.last_pressures) >= PRESSURES_PERIOD_MS:
            # the MCU's clock as it is: it wraps at 2**30 us (frames.py), the host unwraps it
            self.send(frames.PRESSURES, [ticks_us()] + valve_board.read_pressures())
            self.last_pressures = now
        if elapsed_ms(now, self.last_status) >= STATUS_PERIOD_MS:
            self.send(frames.MCU_STATUS, [self.state, min(self.parser.stats.dropped, 0xFFFF)])
            self.last_status = now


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
    log("running: watchdog " + str(WATCHDOG_MS) + " ms, PRESSURES every " + str(PRESSURES_PERIOD_MS) + " ms")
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
        mcu.vent(why)


if __name__ == "__main__":
    main()
