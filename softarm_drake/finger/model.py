"""The [MEE25] finger-like bending actuator, reduced (``docs/identification.md``), and its
inflate/exhaust solenoid valve pair (``docs/model.md``).

One chamber pressure p drives the tip deformation d::

    d_s(p)  = D (1 - exp(-p / p0))                     static map (FEA)
    d̈       = ω² (d_s(p) - d) - 2 ζ ω ḋ                 second-order body
    ṗ       = s_in (p_supply - p) / τ_in - s_ex p / τ_ex  chamber lag

D and p0 put the static map through the FEA's two anchors, 101 mm at
10 kPa and 185.9 mm at 28 kPa (Ecoflex 00-30, Yeoh C10 0.7 MPa, C20
0.11 MPa): p0 = 17.70 kPa, D = 234.0 mm; the map stiffens as the FEA's
does (10.1 mm/kPa below 10 kPa, 4.7 above). s_in, s_ex in {0, 1} are the
valves' states; each open valve is a linear (laminar) orifice with the
fill / exhaust time constant it gives the chamber. ω, ζ and the time
constants are typical of a cast Ecoflex finger (first bending mode ~2.4 Hz;
a chamber of a few mL behind 1–2 mm solenoid orifices fills in tens of ms);
they are parameters, not measurements.

The valve pair is driven the way an Arduino rig drives it: every PWM
period the MCU compares the pressure set-point with its pressure sensor and
opens the inflate valve (error > 0) or the exhaust valve (error < 0) for
a duty |k (p_set - p)| of the period, at the tick resolution of its timer,
with a small dead band so that it does not chatter at the set-point.
"""

import dataclasses as dc
import math

import numpy as np
from numba import njit

#: FEA anchors of the static map (Pa, m) [MEE25]
FEA_POINTS = ((10e3, 0.101), (28e3, 0.1859))


def _fit_static_map():
    """(D, p0) of d_s through the two FEA points (closed-form root in p0)."""
    from scipy.optimize import brentq

    (p1, d1), (p2, d2) = FEA_POINTS

    def ratio(p0):
        return (1 - math.exp(-p2 / p0)) / (1 - math.exp(-p1 / p0)) - d2 / d1

    p0 = brentq(ratio, 1e3, 1e6)
    return d1 / (1 - math.exp(-p1 / p0)), p0


@dc.dataclass
class FingerParams:
    """The reduced actuator (see the module docstring). SI units."""

    natural_frequency_rad_s: float = 15.0
    """ω of the bending mode."""

    damping_ratio: float = 0.35
    """ζ of the bending mode."""

    supply_pressure_pa: float = 40e3
    """Regulated supply behind the inflate valve."""

    fill_time_constant_s: float = 0.06
    """τ_in: chamber time constant with the inflate valve open."""

    exhaust_time_constant_s: float = 0.08
    """τ_ex: chamber time constant with the exhaust valve open."""

    max_pressure_pa: float = 30e3
    """Rated pressure (the FEA does not converge above 28 kPa); set-points are
    clamped to [0, this]."""


@dc.dataclass
class PwmLoopParams:
    """The MCU's pressure loop driving the solenoid pair."""

    pwm_period_s: float = 0.02
    """PWM period (50 Hz)."""

    tick_s: float = 0.001
    """Timer resolution of the valve switching (1 ms)."""

    full_duty_error_pa: float = 8e3
    """Pressure error that opens a valve for the whole period (duty = 1)."""

    dead_band_pa: float = 200.0
    """Errors smaller than this leave both valves shut."""

    sensor_noise_pa: float = 30.0
    """Standard deviation of the MCU's pressure sensor."""


@dc.dataclass
class FingerSensorParams:
    """Tip-deformation sensor (e.g. a laser or the camera of the rig)."""

    noise_m: float = 0.0003
    """Standard deviation of the deformation measurement."""


def validate_finger(p: FingerParams, loop: PwmLoopParams, sensor: FingerSensorParams) -> None:
    positive = {
        "plant.natural_frequency_rad_s": p.natural_frequency_rad_s,
        "plant.damping_ratio": p.damping_ratio,
        "plant.supply_pressure_pa": p.supply_pressure_pa,
        "plant.fill_time_constant_s": p.fill_time_constant_s,
        "plant.exhaust_time_constant_s": p.exhaust_time_constant_s,
        "plant.max_pressure_pa": p.max_pressure_pa,
        "pwm.pwm_period_s": loop.pwm_period_s,
        "pwm.tick_s": loop.tick_s,
        "pwm.full_duty_error_pa": loop.full_duty_error_pa,
    }
    for name, v in positive.items():
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v}")
    for name, v in (
        ("pwm.dead_band_pa", loop.dead_band_pa),
        ("pwm.sensor_noise_pa", loop.sensor_noise_pa),
        ("sensor.noise_m", sensor.noise_m),
    ):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {v}")
    if p.max_pressure_pa > p.supply_pressure_pa:
        raise ValueError("plant.max_pressure_pa cannot exceed plant.supply_pressure_pa")
    ratio = loop.pwm_period_s / loop.tick_s
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 2:
        raise ValueError("pwm.pwm_period_s must be an integer multiple (>= 2) of pwm.tick_s")


STATIC_D_M, STATIC_P0_PA = _fit_static_map()


def static_deformation(p) -> np.ndarray:
    """d_s(p) (m) for chamber pressure p (Pa); 0 for p <= 0."""
    p = np.maximum(np.asarray(p, dtype=float), 0.0)
    return STATIC_D_M * (1.0 - np.exp(-p / STATIC_P0_PA))


def pressure_for_deformation(d) -> np.ndarray:
    """Inverse static map (Pa); NaN beyond the map's asymptote."""
    d = np.asarray(d, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d < STATIC_D_M, -STATIC_P0_PA * np.log1p(-d / STATIC_D_M), np.nan)


@njit(cache=True)
def _derivatives(k, x, s_in, s_ex, out):
    pc, d, v = x[0], x[1], x[2]
    w, z = k[0], k[1]
    out[0] = s_in * (k[2] - pc) / k[3] - s_ex * pc / k[4]
    ds = k[5] * (1.0 - math.exp(-max(pc, 0.0) / k[6]))
    out[1] = v
    out[2] = w * w * (ds - d) - 2.0 * z * w * v


@njit(cache=True)
def _rk4(k, x, s_in, s_ex, h, substeps):
    x = x.copy()
    k1, k2, k3, k4, y = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    dt = h / substeps
    for _ in range(substeps):
        _derivatives(k, x, s_in, s_ex, k1)
        for i in range(3):
            y[i] = x[i] + 0.5 * dt * k1[i]
        _derivatives(k, y, s_in, s_ex, k2)
        for i in range(3):
            y[i] = x[i] + 0.5 * dt * k2[i]
        _derivatives(k, y, s_in, s_ex, k3)
        for i in range(3):
            y[i] = x[i] + dt * k3[i]
        _derivatives(k, y, s_in, s_ex, k4)
        for i in range(3):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    return x


def kernel_params(p: FingerParams) -> np.ndarray:
    """The parameters in the compiled kernel's layout."""
    return np.array(
        [
            p.natural_frequency_rad_s,
            p.damping_ratio,
            p.supply_pressure_pa,
            p.fill_time_constant_s,
            p.exhaust_time_constant_s,
            STATIC_D_M,
            STATIC_P0_PA,
        ]
    )


def derivatives(p: FingerParams, x, valves) -> np.ndarray:
    """ẋ for state x = (p, d, ḋ) and valve states (s_in, s_ex) in {0, 1}
    (the one copy of the equations: a compiled kernel)."""
    out = np.empty(3)
    _derivatives(kernel_params(p), np.asarray(x, dtype=float), float(valves[0]), float(valves[1]), out)
    return out


def step(p: FingerParams, x, valves, h: float, substeps: int = 2, k=None) -> np.ndarray:
    """RK4 over ``h`` with the valve states held (they switch on ticks).
    ``k``: :func:`kernel_params` of ``p``, precomputed by callers in a loop."""
    k = kernel_params(p) if k is None else k
    return _rk4(k, np.asarray(x, dtype=float), float(valves[0]), float(valves[1]), float(h), int(substeps))


def pwm_duty(loop: PwmLoopParams, setpoint_pa: float, measured_pa: float) -> float:
    """Signed duty in [-1, 1]: > 0 inflate, < 0 exhaust (dead band: 0)."""
    err = setpoint_pa - measured_pa
    if not math.isfinite(err) or abs(err) < loop.dead_band_pa:
        return 0.0 if math.isfinite(err) else -1.0  # NaN set-point: exhaust (safe)
    return max(-1.0, min(1.0, err / loop.full_duty_error_pa))


def valve_states(loop: PwmLoopParams, duty: float, tick_in_period: int) -> tuple[float, float]:
    """(s_in, s_ex) during tick ``tick_in_period`` of a PWM period."""
    ticks = loop.pwm_period_s / loop.tick_s
    on = int(abs(duty) * ticks + 0.5)
    open_now = tick_in_period < on
    if duty > 0:
        return (1.0 if open_now else 0.0), 0.0
    if duty < 0:
        return 0.0, (1.0 if open_now else 0.0)
    return 0.0, 0.0
