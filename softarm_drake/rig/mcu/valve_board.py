"""The board-specific part of the valve MCU program: edit these two functions
for your board, and nothing else.

* :func:`write_valves` sets the five proportional valves (pea, b1, b2, b3, b4)
  to pressure set-points in Pa; ``[0, 0, 0, 0, 0]`` vents every channel.
* :func:`read_pressures` returns the five chamber pressure readings in Pa.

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

import time

TIME_CONSTANT_S = 0.05

_setpoints = [0.0] * 5
_pressures = [0.0] * 5
_last = None


def _now_ms():
    ticks = getattr(time, "ticks_ms", None)  # MicroPython
    return ticks() if ticks is not None else int(time.monotonic() * 1000)


def _elapsed_s(now, then):
    diff = getattr(time, "ticks_diff", None)  # MicroPython's ticks wrap around
    return (diff(now, then) if diff is not None else now - then) / 1000.0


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
    now = _now_ms()
    if _last is not None:
        dt = _elapsed_s(now, _last)
        if dt > 0:
            a = min(1.0, dt / TIME_CONSTANT_S)
            for i in range(5):
                _pressures[i] += a * (_setpoints[i] - _pressures[i])
    _last = now
