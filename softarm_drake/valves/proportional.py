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

Per channel: the bank's values hold for all five channels, and
``ValveParams.channels`` overrides the dead zone, the two time constants and
the DAC resolution of any of them (e.g. the values ``fit_arm fit`` finds for
each regulator). Every function resolves them once into a
:class:`ValveBank` of per-channel arrays and broadcasts over the last axis.

NaN, infinite or negative commands vent the channel (0 Pa). The output is
never NaN or negative.
"""

import dataclasses as dc
import math

import numpy as np

from softarm_drake.arm.params import CHANNELS


@dc.dataclass
class ValveChannel:
    """One channel's values where they differ from the bank's (None: the bank's)."""

    dead_zone_pa: float | None = None
    time_constant_s: float | None = None
    exhaust_time_constant_s: float | None = None
    dac_bits: int | None = None


@dc.dataclass
class ValveParams:
    """Parameters of the five proportional valves: the bank's values, and
    ``channels`` for any that differ."""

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

    channels: dict[str, ValveChannel] = dc.field(default_factory=dict)
    """Per-channel values that differ from the bank's, by channel name
    (``pea``, ``b1`` … ``b4``), e.g. ``channels: {b2: {dead_zone_pa: 3200.0}}``."""


@dc.dataclass(frozen=True)
class ValveBank:
    """The valve law's values resolved per channel: (5,) arrays, or a
    scalar where every channel has the same value."""

    voltage_min_v: float
    voltage_max_v: float
    pressure_min_pa: float
    pressure_max_pa: float
    dead_zone_pa: np.ndarray
    fill_s: np.ndarray
    exhaust_s: np.ndarray  # the fill's where the channel's exhaust is 0 (symmetric)
    dac_bits: np.ndarray
    symmetric: bool  # every channel exhausts as it fills


def per_channel(b: ValveBank, name: str) -> np.ndarray:
    """A resolved field of ``b`` (``dead_zone_pa``, ``fill_s``, ``exhaust_s``,
    ``dac_bits``) as one value per channel (5,), scalar or not."""
    return np.broadcast_to(np.asarray(getattr(b, name), dtype=float), (len(CHANNELS),))


def channel_values(v: ValveParams, name: str) -> np.ndarray:
    """The field ``name`` of each channel (5,): its override, else the bank's."""
    base = getattr(v, name)
    out = []
    for ch in CHANNELS:
        own = v.channels.get(ch)
        value = getattr(own, name) if own is not None else None
        out.append(base if value is None else value)
    return np.array(out, dtype=float)


def bank(v) -> ValveBank:
    """``v`` resolved per channel (a :class:`ValveBank` is returned as it is)."""
    if isinstance(v, ValveBank):
        return v
    fill = channel_values(v, "time_constant_s")
    exhaust = channel_values(v, "exhaust_time_constant_s")
    exhaust = np.where(exhaust > 0, exhaust, fill)

    def uniform(a):  # one value for every channel: a scalar, so a scalar command keeps its shape
        return a[0] if np.all(a == a[0]) else a

    return ValveBank(
        voltage_min_v=float(v.voltage_min_v),
        voltage_max_v=float(v.voltage_max_v),
        pressure_min_pa=float(v.pressure_min_pa),
        pressure_max_pa=float(v.pressure_max_pa),
        dead_zone_pa=uniform(channel_values(v, "dead_zone_pa")),
        fill_s=uniform(fill),
        exhaust_s=uniform(exhaust),
        dac_bits=uniform(channel_values(v, "dac_bits")),
        symmetric=bool(np.all(exhaust == fill)),
    )


def validate_valve_params(v: ValveParams) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    for f in dc.fields(v):
        if f.name == "channels":
            continue
        val = getattr(v, f.name)
        if not math.isfinite(float(val)):
            raise ValueError(f"valves.{f.name} must be finite, got {val!r}")
    if v.voltage_max_v <= v.voltage_min_v:
        raise ValueError("valves.voltage_max_v must exceed valves.voltage_min_v")
    if v.pressure_max_pa <= v.pressure_min_pa or v.pressure_min_pa < 0:
        raise ValueError("valves: need 0 <= pressure_min_pa < pressure_max_pa")
    unknown = sorted(set(v.channels) - set(CHANNELS))
    if unknown:
        raise ValueError(f"valves.channels: unknown channel {unknown[0]!r} (channels: {', '.join(CHANNELS)})")
    for where, ch in [("valves", v)] + [(f"valves.channels.{k}", c) for k, c in v.channels.items()]:
        for name in ("dead_zone_pa", "time_constant_s", "exhaust_time_constant_s", "dac_bits"):
            val = getattr(ch, name)
            if val is not None and not math.isfinite(float(val)):
                raise ValueError(f"{where}.{name} must be finite, got {val!r}")
        if ch.dead_zone_pa is not None and not 0 <= ch.dead_zone_pa < v.pressure_max_pa:
            raise ValueError(f"{where}.dead_zone_pa must be in [0, pressure_max_pa)")
        if ch.time_constant_s is not None and ch.time_constant_s <= 0:
            raise ValueError(f"{where}.time_constant_s must be > 0")
        if ch.exhaust_time_constant_s is not None and ch.exhaust_time_constant_s < 0:
            raise ValueError(f"{where}.exhaust_time_constant_s must be >= 0 (0 = time_constant_s)")
        bits = ch.dac_bits
        if bits is not None and (not 0 <= bits <= 24 or int(bits) != bits):
            raise ValueError(f"{where}.dac_bits must be an integer in [0, 24]")


def pressure_resolutions(v) -> np.ndarray:
    """Pressure step of one DAC count per channel (5,) (0 where not quantised)."""
    b = bank(v)
    span = b.pressure_max_pa - b.pressure_min_pa
    bits = per_channel(b, "dac_bits")
    with np.errstate(divide="ignore"):
        return np.where(bits > 0, span / (2.0**bits - 1), 0.0)


def pressure_resolution(v) -> float:
    """The coarsest channel's pressure step of one DAC count (0 if none is quantised)."""
    return float(np.max(pressure_resolutions(v)))


def _clean(command) -> np.ndarray:
    c = np.asarray(command, dtype=float)
    return np.where(np.isfinite(c) & (c > 0), c, 0.0)


def pressure_to_voltage(v, command_pa) -> np.ndarray:
    """Eq. 2 inverted and clamped, then DAC-quantised: the volts sent."""
    b = bank(v)
    span_u = b.voltage_max_v - b.voltage_min_v
    span_p = b.pressure_max_pa - b.pressure_min_pa
    u = b.voltage_min_v + _clean(command_pa) / span_p * span_u
    u = np.clip(u, b.voltage_min_v, b.voltage_max_v)
    levels = np.where(b.dac_bits > 0, 2.0**b.dac_bits - 1, 1.0)
    quantised = b.voltage_min_v + np.round((u - b.voltage_min_v) / span_u * levels) / levels * span_u
    return np.where(b.dac_bits > 0, quantised, u)


def voltage_to_pressure(v, voltage) -> np.ndarray:
    """Eq. 2 with the dead zone and the [0, P_max] clamp: regulated pressure."""
    b = bank(v)
    span_u = b.voltage_max_v - b.voltage_min_v
    span_p = b.pressure_max_pa - b.pressure_min_pa
    u = np.asarray(voltage, dtype=float)
    u = np.where(np.isfinite(u), u, b.voltage_min_v)
    p = (u - b.voltage_min_v) / span_u * span_p
    p = np.where(p < b.dead_zone_pa, 0.0, p)
    return np.clip(p, 0.0, b.pressure_max_pa)


def target_pressure(v, command_pa) -> np.ndarray:
    """The pressure the valve regulates to for a set-point (steady state)."""
    b = bank(v)
    return voltage_to_pressure(b, pressure_to_voltage(b, command_pa))


def exhaust_time_constant(v) -> np.ndarray:
    """Each channel's time constant of a falling delivered pressure (5,)."""
    return bank(v).exhaust_s


def valve_step(v, delivered, command_pa, h: float) -> np.ndarray:
    """Exact zero-order-hold update of the first-order response over ``h``
    (each channel's filling or exhausting time constant, by the sign of the change)."""
    b = bank(v)
    d = np.asarray(delivered, dtype=float)
    target = target_pressure(b, command_pa)
    a_fill = 1.0 - np.exp(-h / b.fill_s)
    if b.symmetric:
        return d + a_fill * (target - d)
    a_exhaust = 1.0 - np.exp(-h / b.exhaust_s)
    return d + np.where(target >= d, a_fill, a_exhaust) * (target - d)


def valve_derivative(v, delivered, command_pa) -> np.ndarray:
    """Continuous-time form of the response."""
    b = bank(v)
    d = np.asarray(delivered, dtype=float)
    target = target_pressure(b, command_pa)
    return (target - d) / np.where(target >= d, b.fill_s, b.exhaust_s)
