"""SMC ITV2050-series proportional pressure regulators (``docs/model.md``, [XU22 eq. 2]).

Pure, vectorised functions (used by the LeafSystem in
:mod:`softarm_drake.valves.systems` and by the batch simulator):

1. the pressure set-point is turned into the DAC voltage by inverting eq. 2,
   ``P = (u - U_min) / (U_max - U_min) * (P_max - P_min)`` (identical to the
   paper's form for the default U_min = 0), clamped to [U_min, U_max];
2. the voltage is quantised by the DAC (12 bit: 0.22 kPa per count);
3. eq. 2 gives the regulated pressure; a command inside the dead zone
   (0-4 kPa, [XU22 §4.3.2]) gives no output; the result is clamped to
   [0, P_max];
4. the delivered pressure follows that target with a first-order lag (0.1 s).

Input choice (a documented choice; either is sound): the valve bank takes a
*pressure set-point* in Pa. The voltage the DAC would send is an output, so
rig code can publish volts without repeating eq. 2.

NaN, infinite or negative commands vent the channel (0 Pa). The output is
never NaN or negative.
"""

import dataclasses as dc
import math

import numpy as np


@dc.dataclass
class ValveParams:
    """Parameters of one proportional valve (all five are identical)."""

    voltage_min_v: float = 0.0
    """U_min of eq. 2."""

    voltage_max_v: float = 10.0
    """U_max of eq. 2 (ITV2050: 0-10 V command)."""

    pressure_min_pa: float = 5e3
    """P_min of eq. 2 (catalogue range 0.005-0.9 MPa)."""

    pressure_max_pa: float = 900e3
    """P_max of eq. 2; the output is clamped to [0, P_max]."""

    dead_zone_pa: float = 4e3
    """Commands below this give no output [XU22 §4.3.2]."""

    time_constant_s: float = 0.1
    """First-order response of the delivered pressure (filling: the
    delivered pressure rising)."""

    exhaust_time_constant_s: float = 0.0
    """First-order response while the delivered pressure falls (exhausting).
    0 = the same as ``time_constant_s`` (a symmetric valve, the default).
    Real regulators often exhaust slower than they fill; the plant variants
    the controller is tested against use it (``docs/control.md``)."""

    dac_bits: int = 12
    """Resolution of the DAC driving the valve; 0 disables quantisation."""


def validate_valve_params(v: ValveParams) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    for f in dc.fields(v):
        val = getattr(v, f.name)
        if not math.isfinite(float(val)):
            raise ValueError(f"valves.{f.name} must be finite, got {val!r}")
    if v.voltage_max_v <= v.voltage_min_v:
        raise ValueError("valves.voltage_max_v must exceed valves.voltage_min_v")
    if v.pressure_max_pa <= v.pressure_min_pa or v.pressure_min_pa < 0:
        raise ValueError("valves: need 0 <= pressure_min_pa < pressure_max_pa")
    if v.dead_zone_pa < 0 or v.dead_zone_pa >= v.pressure_max_pa:
        raise ValueError("valves.dead_zone_pa must be in [0, pressure_max_pa)")
    if v.time_constant_s <= 0:
        raise ValueError("valves.time_constant_s must be > 0")
    if v.exhaust_time_constant_s < 0:
        raise ValueError("valves.exhaust_time_constant_s must be >= 0 (0 = time_constant_s)")
    if not 0 <= v.dac_bits <= 24 or int(v.dac_bits) != v.dac_bits:
        raise ValueError("valves.dac_bits must be an integer in [0, 24]")


def pressure_resolution(v: ValveParams) -> float:
    """Pressure step of one DAC count (0 if not quantised)."""
    if v.dac_bits <= 0:
        return 0.0
    return (v.pressure_max_pa - v.pressure_min_pa) / (2**v.dac_bits - 1)


def _clean(command) -> np.ndarray:
    c = np.asarray(command, dtype=float)
    return np.where(np.isfinite(c) & (c > 0), c, 0.0)


def pressure_to_voltage(v: ValveParams, command_pa) -> np.ndarray:
    """Eq. 2 inverted and clamped, then DAC-quantised: the volts sent."""
    span_u = v.voltage_max_v - v.voltage_min_v
    span_p = v.pressure_max_pa - v.pressure_min_pa
    u = v.voltage_min_v + _clean(command_pa) / span_p * span_u
    u = np.clip(u, v.voltage_min_v, v.voltage_max_v)
    if v.dac_bits > 0:
        levels = 2**v.dac_bits - 1
        u = v.voltage_min_v + np.round((u - v.voltage_min_v) / span_u * levels) / levels * span_u
    return u


def voltage_to_pressure(v: ValveParams, voltage) -> np.ndarray:
    """Eq. 2 with the dead zone and the [0, P_max] clamp: regulated pressure."""
    span_u = v.voltage_max_v - v.voltage_min_v
    span_p = v.pressure_max_pa - v.pressure_min_pa
    u = np.asarray(voltage, dtype=float)
    u = np.where(np.isfinite(u), u, v.voltage_min_v)
    p = (u - v.voltage_min_v) / span_u * span_p
    p = np.where(p < v.dead_zone_pa, 0.0, p)
    return np.clip(p, 0.0, v.pressure_max_pa)


def target_pressure(v: ValveParams, command_pa) -> np.ndarray:
    """The pressure the valve regulates to for a set-point (steady state)."""
    return voltage_to_pressure(v, pressure_to_voltage(v, command_pa))


def exhaust_time_constant(v: ValveParams) -> float:
    """The time constant of a falling delivered pressure."""
    return v.exhaust_time_constant_s if v.exhaust_time_constant_s > 0 else v.time_constant_s


def valve_step(v: ValveParams, delivered, command_pa, h: float) -> np.ndarray:
    """Exact zero-order-hold update of the first-order response over ``h``
    (the filling or the exhausting time constant, by the sign of the change)."""
    d = np.asarray(delivered, dtype=float)
    target = target_pressure(v, command_pa)
    a_fill = 1.0 - math.exp(-h / v.time_constant_s)
    if v.exhaust_time_constant_s <= 0:
        return d + a_fill * (target - d)
    a_exhaust = 1.0 - math.exp(-h / v.exhaust_time_constant_s)
    return d + np.where(target >= d, a_fill, a_exhaust) * (target - d)


def valve_derivative(v: ValveParams, delivered, command_pa) -> np.ndarray:
    """Continuous-time form of the response."""
    d = np.asarray(delivered, dtype=float)
    target = target_pressure(v, command_pa)
    return (target - d) / np.where(target >= d, v.time_constant_s, exhaust_time_constant(v))
