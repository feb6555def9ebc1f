"""The board-specific part of the valve MCU program: edit these functions
for your board, and nothing else."""

# * :func:`write_valves` sets the five proportional valves (pea, b1, b2, b3, b4)
#   to pressure set-points, whole pascals as ints; ``[0, 0, 0, 0, 0]`` vents
#   every channel.
# * :func:`read_pressures` fills a list of five ints with the chamber pressure
#   readings in whole pascals.
# * :func:`open_port` opens the serial line of the protocol: a ``machine.UART``
#   on a board, a pty or serial device on MicroPython's unix port (``--port
#   PATH``), pyserial under CPython. A port has ``readinto(buf)`` (the bytes
#   waiting, at most ``len(buf)``, without blocking; returns how many) and
#   ``write(buf)``.
# * :func:`ticks_ms`, :func:`ticks_us`, :func:`ticks_diff`: MicroPython's
#   clock, which wraps at :data:`TICKS_PERIOD` (2**30) on every port; under
#   CPython the same arithmetic on ``time.monotonic``, so the program's
#   timing is written once.
#
# Integers, not floats: a float is a heap object on most MicroPython ports, and
# the main loop allocates nothing (docs/rig.md), so keep these functions to
# integer arithmetic (ADC counts and duty cycles are integers anyway).
#
# As shipped, the board is *simulated* (each chamber approaches its set-point
# with a 50 ms first-order lag), so the program runs and can be tested on any
# machine, MicroPython or CPython. For a real board, replace the two bodies,
# for example (an RP2040 driving the SMC ITV2050 regulators through a 0-10 V
# amplifier on PWM, pressure sensors on the ADC; see docs/rig.md, "Valve MCU")::
#
#     from machine import ADC, PWM, Pin
#     _PWM = [PWM(Pin(p), freq=20000) for p in (2, 3, 4, 5, 6)]
#     _ADC = [ADC(p) for p in (26, 27, 28)]            # plus an external ADC for the rest
#
#     def write_valves(pressures_pa):
#         # regulator: 0-10 V for 5-900 kPa; duty 0..65535 for 0..10 V
#         for k in range(5):
#             p = pressures_pa[k] - 5000
#             _PWM[k].duty_u16(0 if p <= 0 else min(65535, p * 65535 // 895000))
#
#     def read_pressures(out):
#         for k in range(3):
#             out[k] = (_ADC[k].read_u16() - SENSOR_OFFSET) * SENSOR_PA_PER_COUNT
#         ...                                          # the other two from the external ADC

import sys
import time

from frames import TICKS_PERIOD  # MicroPython's ticks wrap there on every port

TIME_CONSTANT_MS = 50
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


_setpoints = [0] * 5
_pressures = [0] * 5
_last = [ticks_ms()]


def write_valves(pressures_pa):
    """Set the five valve set-points (whole Pa); all zeros vents."""
    _advance()
    for i in range(5):
        _setpoints[i] = pressures_pa[i]


def read_pressures(out):
    """Fill ``out`` with the five chamber pressure readings (whole Pa)."""
    _advance()
    for i in range(5):
        out[i] = _pressures[i]


def _advance():
    """The simulated chambers: first-order toward the set-points, in
    integer pascals (exact at rest: a chamber reaches its set-point)."""
    now = ticks_ms()
    dt = ticks_diff(now, _last[0])
    if dt <= 0:
        return
    _last[0] = now
    for i in range(5):
        if dt >= TIME_CONSTANT_MS:
            _pressures[i] = _setpoints[i]
        else:
            _pressures[i] += (_setpoints[i] - _pressures[i]) * dt // TIME_CONSTANT_MS


class UartPort:
    """A board: the protocol on a hardware UART."""

    def __init__(self, uart_id, baud):
        from machine import UART

        self.uart = UART(uart_id, baudrate=baud)

    def readinto(self, buf):
        n = self.uart.any()
        if not n:
            return 0
        return self.uart.readinto(buf, min(n, len(buf))) or 0

    def write(self, buf):
        self.uart.write(buf)


class PtyPort:
    """MicroPython's unix port: the protocol on a pty or serial device,
    raw, read without blocking (``select.poll``, one byte at a time, as a
    stream's ``readinto`` waits for the whole buffer)."""

    def __init__(self, path):
        import select
        import termios

        self.file = open(path, "r+b")
        termios.setraw(self.file.fileno())
        self.poll = select.poll()
        self.poll.register(self.file, select.POLLIN)
        self.byte = bytearray(1)

    def readinto(self, buf):
        n = 0
        while n < len(buf) and self._waiting():
            if not self.file.readinto(self.byte):
                break
            buf[n] = self.byte[0]
            n += 1
        return n

    def _waiting(self):
        for _ in self.poll.ipoll(0):  # ipoll: MicroPython's allocation-free poll
            return True
        return False

    def write(self, buf):
        self.file.write(buf)  # unbuffered (a tty has no fsync to flush)


class PyserialPort:
    """CPython: the protocol on a serial device through pyserial."""

    def __init__(self, device, baud):
        import serial

        self.serial = serial.Serial(device, baud, timeout=0)

    def readinto(self, buf):
        return self.serial.readinto(buf) or 0

    def write(self, buf):
        self.serial.write(buf)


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
