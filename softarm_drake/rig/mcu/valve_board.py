"""The board-specific part of the valve MCU program: edit these functions
for your board, and nothing else.

* :func:`write_valves` sets the five proportional valves (pea, b1, b2, b3, b4)
  to pressure set-points in Pa; ``[0, 0, 0, 0, 0]`` vents every channel.
* :func:`read_pressures` returns the five chamber pressure readings in Pa.
* :func:`open_port` opens the serial line of the protocol: a ``machine.UART``
  on a board, a pty or serial device on MicroPython's unix port (``--port
  PATH``), pyserial under CPython.
* :func:`ticks_ms`, :func:`ticks_us`, :func:`ticks_diff`: MicroPython's
  clock, which wraps at :data:`TICKS_PERIOD` (2**30) on every port; under
  CPython the same arithmetic on ``time.monotonic``, so the program's
  timing is written once.

As shipped, the board is *simulated* (each chamber approaches its set-point
with a 50 ms first-order lag), so the program runs and can be tested on any
machine, MicroPython or CPython. For a real board, replace the two bodies,
for example (an RP2040 driving the SMC ITV2050 regulators through a 0-10 V
amplifier on PWM, pressure sensors on the ADC; see docs/rig.md, "Valve MCU")::

    from machine import ADC, PWM, Pin
    _PWM = [PWM(Pin(p), freq=20000) for p in (2, 3, 4, 5, 6)]
    _ADC = [ADC(p) for p in (26, 27, 28)]            # plus an external ADC for the rest

    def write_valves(pressures_pa):
        for pwm, p in zip(_PWM, pressures_pa):
            volts = 10.0 * max(0.0, p - 5e3) / (900e3 - 5e3)   # regulator: 0-10 V for 5-900 kPa
            pwm.duty_u16(int(65535 * min(volts, 10.0) / 10.0))

    def read_pressures():
        return [SENSOR_PA_PER_COUNT * (a.read_u16() - SENSOR_OFFSET) for a in _ADC] + [...]
"""

import sys
import time

from frames import TICKS_PERIOD  # MicroPython's ticks wrap there on every port

TIME_CONSTANT_S = 0.05
UART_ID = 0
BAUD = 115200
_HALF = TICKS_PERIOD // 2

if hasattr(time, "ticks_ms"):  # MicroPython
    ticks_ms = time.ticks_ms
    ticks_us = time.ticks_us
    ticks_diff = time.ticks_diff
else:  # CPython: the same wrap, so the program is tested as it runs on a board

    def ticks_ms():
        return int(time.monotonic() * 1000) & (TICKS_PERIOD - 1)

    def ticks_us():
        return int(time.monotonic() * 1e6) & (TICKS_PERIOD - 1)

    def ticks_diff(new, old):
        return ((new - old + _HALF) & (TICKS_PERIOD - 1)) - _HALF


_setpoints = [0.0] * 5
_pressures = [0.0] * 5
_last = None


def write_valves(pressures_pa):
    """Set the five valve set-points (Pa); all zeros vents."""
    _advance()
    for i in range(5):
        _setpoints[i] = float(pressures_pa[i])


def read_pressures():
    """The five chamber pressure readings (Pa)."""
    _advance()
    return list(_pressures)


def _advance():
    """The simulated chambers: first-order toward the set-points."""
    global _last
    now = ticks_ms()
    if _last is not None:
        dt = ticks_diff(now, _last) / 1000.0
        if dt > 0:
            a = min(1.0, dt / TIME_CONSTANT_S)
            for i in range(5):
                _pressures[i] += a * (_setpoints[i] - _pressures[i])
    _last = now


class UartPort:
    """A board: the protocol on a hardware UART."""

    def __init__(self, uart_id, baud):
        from machine import UART

        self.uart = UART(uart_id, baudrate=baud)

    def read_available(self):
        n = self.uart.any()
        return self.uart.read(n) if n else b""

    def write(self, data):
        self.uart.write(data)


class PtyPort:
    """MicroPython's unix port: the protocol on a pty or serial device,
    raw, read without blocking (``select.poll``, one byte at a time into a
    preallocated buffer: no allocation per byte)."""

    def __init__(self, path):
        import select
        import termios

        self.file = open(path, "r+b")
        termios.setraw(self.file.fileno())
        self.poll = select.poll()
        self.poll.register(self.file, select.POLLIN)
        self.byte = bytearray(1)
        self.buf = bytearray(256)

    def read_available(self):
        n = 0
        while n < len(self.buf) and self.poll.poll(0):
            if not self.file.readinto(self.byte):
                break
            self.buf[n] = self.byte[0]
            n += 1
        return memoryview(self.buf)[:n]

    def write(self, data):
        self.file.write(data)  # unbuffered (a tty has no fsync to flush)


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
    """The protocol's serial line: ``--port PATH`` (a pty or a serial device;
    on a board, no argument: the UART)."""
    if sys.implementation.name == "micropython":
        if "--port" in argv:
            return PtyPort(argv[argv.index("--port") + 1])
        return UartPort(UART_ID, BAUD)
    import argparse

    p = argparse.ArgumentParser(description="The reference valve-MCU program (the MCU side of the protocol).")
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=BAUD)
    args = p.parse_args(argv)
    return PyserialPort(args.port, args.baud)
