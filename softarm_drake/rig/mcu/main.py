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

It runs unchanged on MicroPython (the protocol on ``machine.UART``) and
under CPython with pyserial, which is how the tests run it::

    python softarm_drake/rig/mcu/main.py --port /dev/ttyUSB0 [--baud 115200]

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
UART_ID = 0
BAUD = 115200


def ticks_ms():
    t = getattr(time, "ticks_ms", None)  # MicroPython
    return t() if t is not None else int(time.monotonic() * 1000)


def ticks_us():
    t = getattr(time, "ticks_us", None)
    return t() if t is not None else int(time.monotonic() * 1e6)


def elapsed_ms(now, then):
    diff = getattr(time, "ticks_diff", None)  # MicroPython's ticks wrap around
    return diff(now, then) if diff is not None else now - then


def log(text):
    """A line for the operator (stderr under CPython; nothing on the board,
    where the serial line may be the protocol's)."""
    if sys.implementation.name != "micropython":
        print("mcu: " + text, file=sys.stderr)


class Mcu:
    """The program's state; :meth:`step` is one pass of the main loop."""

    def __init__(self, port):
        self.port = port
        self.parser = frames.FrameParser()
        self.sequence = 0
        self.state = frames.MCU_VENTED  # vented until told otherwise
        self.setpoints = [0.0] * 5
        now = ticks_ms()
        self.last_valid = now
        self.last_pressures = now
        self.last_status = now
        valve_board.write_valves(self.setpoints)

    def send(self, frame_type, values=()):
        self.port.write(frames.encode(frame_type, self.sequence, values))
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
            self.vent(f"watchdog: no valid frame for {quiet} ms")
        if elapsed_ms(now, self.last_pressures) >= PRESSURES_PERIOD_MS:
            self.send(frames.PRESSURES, [ticks_us() & 0xFFFFFFFF] + valve_board.read_pressures())
            self.last_pressures = now
        if elapsed_ms(now, self.last_status) >= STATUS_PERIOD_MS:
            self.send(frames.MCU_STATUS, [self.state, min(self.parser.stats.dropped, 0xFFFF)])
            self.last_status = now


class UartPort:
    """MicroPython: the protocol on a hardware UART."""

    def __init__(self, uart_id, baud):
        from machine import UART

        self.uart = UART(uart_id, baudrate=baud)

    def read_available(self):
        n = self.uart.any()
        return self.uart.read(n) if n else b""

    def write(self, data):
        self.uart.write(data)


class PyserialPort:
    """CPython: the protocol on a serial device through pyserial."""

    def __init__(self, device, baud):
        import serial

        self.serial = serial.Serial(device, baud, timeout=0)

    def read_available(self):
        return self.serial.read(self.serial.in_waiting or 1)

    def write(self, data):
        self.serial.write(data)


def open_port(argv):
    if sys.implementation.name == "micropython":
        return UartPort(UART_ID, BAUD)
    import argparse

    p = argparse.ArgumentParser(description="The reference valve-MCU program (the MCU side of the protocol).")
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=BAUD)
    args = p.parse_args(argv)
    return PyserialPort(args.port, args.baud)


def _stop_on_sigterm():
    """CPython: SIGTERM stops the loop like Ctrl-C (so the ``finally`` vents).
    A board has no signals."""
    try:
        import signal
    except ImportError:
        return

    def stop(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, stop)


def main(argv=None):
    port = open_port(sys.argv[1:] if argv is None else argv)
    _stop_on_sigterm()
    mcu = Mcu(port)
    log(f"running: watchdog {WATCHDOG_MS} ms, PRESSURES every {PRESSURES_PERIOD_MS} ms")
    why = "stopped"
    try:
        while True:
            mcu.step()
            time.sleep(0.001)
    except KeyboardInterrupt as exc:
        why = "stopped (" + (str(exc) or "interrupted") + ")"
    except Exception as exc:  # noqa: BLE001 - whatever it is, vent first
        why = f"stopped by an error: {exc!r}"
        raise
    finally:
        mcu.vent(why)


if __name__ == "__main__":
    main()
