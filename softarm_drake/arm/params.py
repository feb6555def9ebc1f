"""Parameters of the reduced pneumatic arm model (``docs/model.md``).

Everything is SI (m, Pa, s, rad). The parameters a user edits live in the
:class:`ArmParams` dataclass (loadable from YAML through the scenario). The
calibrated constants the dynamics need (stiffnesses, masses, flow
resistances) are *derived* from them by :func:`derive_model`, so the four
published calibration targets hold by construction:

* rest (0 Pa everywhere, lab gravity): tip at (0, 0, 2 ``rest_length_m``);
* ``pea`` at ``rated_pressure_pa``: tip at (0, 0, 2 ``full_length_m``);
* at full extension one bellows at the rated pressure bends the tip to
  ``full_bend_offset_m`` off the axis (the ±202 mm X/Y envelope);
* the home of the control test, (0, 0, 0.604) m, is held by a ``pea``
  pressure above the valve dead zone (thanks to the fold preload).

Model summary (pressure-equivalent form: forces are divided by the effective
area, so every generalised force is in Pa):

Elongation ``e`` of each PEA (PEA1 and PEA2 share one pressure)::

    mu_e * e'' = p_pea + G_e - F_e(e) - c_e * e'
    F_e(e) = P_pre * tanh(e / eps) + k_e1 * e + k_e3 * e**3

(with ``elongation_spring_exponent`` n other than 1 the linear term is
``k_e1 e_full sign(e) |e / e_full|**n``, e_full the elongation at full extension)

``P_pre`` is the preload of the folded origami (the structure is vacuum-folded
and stays folded until the pressure beats the elastic energy stored in the
folds), ``k_e3`` makes the spring stiffen. ``G_e = w_e * g`` is the weight
hanging on the PEA.

Optionally the PEA's pressure acts only past an onset ``p_on``
(``elongation_onset_pa``, 0 by default): ``p_pea`` above is then
``max(p_pea - p_on, 0)``, the actuation ``a_e``. The two onsets differ in
what gravity does. The fold preload is a force the pressure must beat,
so gravity helps it: the vented arm hangs on the fold (it does not sag),
and the onset moves down by the weight. An actuation onset is a pressure
below which the PEA does not act at all (an arm whose pressure sets its
rest elongation, as a Cosserat-rod arm actuated by intrinsic strain is):
the vented arm sags under its weight on its spring, and the onset stays at
``p_on`` whatever the weight. The fit can hold both (``docs/model_fit.md``).

Bending vector ``beta = (beta_x, beta_y)``, angle ``theta = |beta|``::

    mu_b * beta'' = a - F_b(beta) - G_b(beta, l) - c_b * beta'
    F_b(beta) = (k_b1 + k_b3 * theta**2) * beta
    G_b = w_b * g * (l / l_full) * sin(theta) * beta / theta
    a_x = p_b2 - p_b4,   a_y = p_b1 - p_b3

Optional pressure stiffening (``elongation_pressure_stiffening`` sigma_e,
``bending_pressure_stiffening`` sigma_b, 0 by default): pressurised walls
stiffen, so the elastic terms become ``s_e (p_pea - F_e(e))`` and
``s_b (a - F_b(beta))`` with ``s_e = 1 + sigma_e p_pea / p_rated`` and
``s_b = 1 + sigma_b (p_b1 + ... + p_b4) / p_rated`` (chamber pressures,
negative ones counting as 0). The pressures still set the pose the
unloaded arm takes; gravity (and inertia) act against a stiffer arm, so a
pressurised arm sags less. At rest the demand is the closed form of
:func:`softarm_drake.arm.elastic.stiffened_demand`.

``G_b`` is the restoring moment of the weight below the PBA: a physical
bending/elongation coupling (a longer arm needs more pressure for the same
angle), on top of the geometric coupling of eq. 6. Optionally the bending
inertia and damping grow with the length, ``mu_b(l) = mu_b (l / l_mid)**n``
and ``c_b(l) = c_b (l / l_mid)**n`` (``bending_inertia_length_exponent``;
0, the paper's lumped model, by default); the static map is unchanged.

Chambers (polytropic, flow-limited; gas-structure coupling through ``V(q)``)::

    p_i' = n (p_atm + p_i) / V_i(q) * ((P_valve_i - p_i) / R_i - V_i'(q, q'))

The large, deformation-dependent PEA volume (about 0.9 L at rest, 1.5 L at
full extension) makes the ``pea`` channel slow, and its structural compliance
``dV/dp`` (extension under pressure) dominates the gas compressibility by an
order of magnitude: that is the lag that produces the z overshoot the paper
reports. We chose this model over a plain volume-dependent first-order lag
because it needs no extra assumption to produce both effects: one flow
resistance per channel, with physical volumes.

How much of the structure's volume change the gas sees is a property of the
arm, not of the equation (``pea_volume_coupling``, ``bellows_volume_coupling``,
``c``): ``V_i = V_i,rest + c (V_i(q) - V_i,rest)``, ``V_i' = c V_i'(q, q')``.
1 is the arm above (the default); 0 a rigid chamber, whose pressure is a
first-order lag of its valve (time constant ``R V_rest / (n (p_atm + p))``,
the gas time constant at 0 Pa) whatever the arm does: a chamber stiffer than
the structure it drives, or a line whose volume dwarfs the chamber's.
A line may also exhaust more slowly than it fills (``pea_gas_exhaust_ratio``,
``bellows_gas_exhaust_ratio``, ``x``): while the chamber empties
(``P_valve_i < p_i``) its resistance is ``x R_i``. The flow stays
continuous (it is 0 where the two meet); 1, the default, is the one
resistance both ways.

Optional rate-independent hysteresis (Bouc-Wen, n = 1) adds
``F_h = hysteresis_pressure * z`` with ``z' = q' - (|q'| z + q' |z|) / (2 z_max)``,
``z`` in [-1, 1] after normalisation. Off by default (the calibration targets
are stated for the hysteresis-free loading curve).
"""

import dataclasses as dc
import functools
import math

import numpy as np

from softarm_drake.arm.correction import TipCorrection, validate_correction

#: The five pressure channels, in the order used by every port and array.
CHANNELS = ("pea", "b1", "b2", "b3", "b4")
N_CHANNELS = len(CHANNELS)

#: Lab gravity, along +z of frame A (z points down along the unbent arm).
STANDARD_GRAVITY = 9.81


@dc.dataclass
class ArmParams:
    """User-facing parameters of the reduced arm plant (SI units)."""

    rest_length_m: float = 0.287
    """Length of each PEA at 0 Pa in lab gravity; tip at rest is 2x this
    (0.574 m, [XU22 §2.2])."""

    full_length_m: float = 0.495
    """Length of each PEA with ``pea`` at ``rated_pressure_pa`` in lab gravity
    (tip at 0.990 m, [XU22 §2.2])."""

    full_bend_offset_m: float = 0.202
    """|x| (or |y|) of the tip at full extension with one bellows at the rated
    pressure: the ±202 mm X/Y envelope of [XU22 Fig. 4-5]."""

    rated_pressure_pa: float = 20e3
    """The FEA setting (20 kPa) the calibration refers to; it also bounds the
    positive-pressure workspace used for reachability."""

    gravity_m_s2: float = STANDARD_GRAVITY
    """Gravity along +z of frame A. 9.81 in the lab (default); 0 for the
    on-orbit configuration."""

    calibration_gravity_m_s2: float = STANDARD_GRAVITY
    """Gravity under which the calibration targets above were measured."""

    elongation_preload_pa: float = 4.5e3
    """Pressure at which the vacuum-folded origami PEA starts to unfold. Chosen
    above the valve dead zone (4 kPa) so that the home position (0.604 m,
    about 4.9 kPa) can be held by a real valve; no data constrain it more."""

    elongation_preload_softness_m: float = 0.002
    """Width of the smooth (tanh) fold stop around e = 0."""

    elongation_onset_pa: float = 0.0
    """Pressure below which the ``pea`` pressure does not act on the PEAs
    at all: their actuation is ``max(p_pea - this, 0)`` (0: the pressure
    itself, the paper's arm). Unlike the fold preload, which gravity helps
    to beat, an onset leaves the vented arm sagging on its spring and does
    not move with the weight (module docstring)."""

    elongation_hardening_fraction: float = 0.4
    """Share of the elastic pressure at full extension carried by the cubic
    (stiffening) term of the PEA spring."""

    bending_hardening_fraction: float = 0.3
    """Share of the elastic bending moment at full bend carried by the cubic
    (stiffening) term."""

    elongation_gravity_load_pa: float = 400.0
    """Weight below each PEA, as pressure-equivalent axial load at
    ``calibration_gravity_m_s2``."""

    bending_gravity_moment_pa: float = 3e3
    """Restoring gravity moment of the distal half at full length and 90 deg
    bend, pressure-equivalent, at ``calibration_gravity_m_s2``."""

    elongation_natural_frequency_rad_s: float = 7.0
    """Undamped natural frequency of the elongation mode at mid stroke."""

    elongation_damping_ratio: float = 0.35
    """Damping ratio of the elongation mode at mid stroke."""

    bending_natural_frequency_rad_s: float = 9.0
    """Undamped natural frequency of the bending modes at mid bend."""

    bending_damping_ratio: float = 0.3
    """Damping ratio of the bending modes at mid bend."""

    bending_inertia_length_exponent: float = 0.0
    """How the bending modes' inertia and damping grow with the PEA length:
    both scale as ``(l / l_mid) ** exponent`` (``l_mid``: mid stroke, where
    the two entries above hold). 0 = constant (the paper's lumped model); 2
    for an arm of constant mass bending at constant curvature, whose
    generalised inertia per radian grows with the square of its length and
    whose damping is proportional to its mass."""

    elongation_spring_exponent: float = 1.0
    """Exponent n of the PEA spring's first term past the fold,
    ``k_e1 e_full (e / e_full)^n`` (1: linear, the paper's arm). Above 1 the
    unfolding PEA is soft just past the fold and stiffens (an origami whose
    length grows like a power below 1 of the pressure); the calibration
    targets hold whatever n."""

    elongation_pressure_stiffening: float = 0.0
    """Growth of the PEAs' axial stiffness with their pressure: the
    stiffness is ``1 + this * p_pea / rated_pressure_pa`` times the
    unpressurised one (0 = none). The pressure still sets the length the PEA
    takes unloaded; a stiffened PEA stretches less under the weight below it."""

    bending_pressure_stiffening: float = 0.0
    """Growth of the PBA's bending stiffness with its bellows' pressures:
    ``1 + this * (p_b1 + ... + p_b4) / rated_pressure_pa`` times the
    unpressurised one (0 = none; pressurised walls stiffen). The bellows
    still set the bend the PBA takes unloaded; a stiffened PBA sags less
    under the distal weight, so a bend held by two bellows sags less than
    one of the same angle held by one."""

    pea_effective_area_m2: float = 1.5e-3
    """Effective piston area of one PEA (about a 44 mm hexagon)."""

    pea_dead_volume_m3: float = 5e-5
    """Volume of T-pipe and tubing on the ``pea`` channel."""

    pea_gas_time_constant_s: float = 0.15
    """Gas-only fill time constant R V / (n p_atm) of PEA1&2 at rest. The
    effective lag is ~10x longer because the structure extends under
    pressure (``docs/model.md``)."""

    bellows_effective_area_m2: float = 5e-4
    """Effective area of one PBA bellows (25 mm diameter)."""

    bellows_moment_arm_m: float = 0.03
    """Distance of each bellows from the PBA axis."""

    bellows_rest_volume_m3: float = 2.5e-5
    """Volume of one bellows and its tubing at zero bend."""

    bellows_gas_time_constant_s: float = 0.2
    """Gas-only fill time constant of one bellows at zero bend. The bellows
    lines are long and thin (routed down PEA1 to the PBA), so their
    resistance is ~48x the pea line's; the pea is still the slow channel
    because of its volume and structural compliance."""

    pea_volume_coupling: float = 1.0
    """Fraction of the PEAs' volume change with their extension that the
    ``pea`` chamber's gas sees (module docstring): 1 the volume of two
    pistons of ``pea_effective_area_m2`` (the paper's arm), 0 a rigid
    chamber of the rest volume (a first-order lag of its valve). In [0, 2]."""

    bellows_volume_coupling: float = 1.0
    """The same for each bellows' volume change with the bend (1: a bellows of
    ``bellows_effective_area_m2`` at ``bellows_moment_arm_m``; 0: rigid). In [0, 2]."""

    pea_gas_exhaust_ratio: float = 1.0
    """How much slower the ``pea`` chamber's gas exhausts than it fills: the
    flow resistance while the chamber empties (valve pressure below the
    chamber's) is this multiple of the filling one (module docstring). 1
    (the default): one resistance both ways, the paper's arm; a chamber
    that fills faster than it exhausts (a restrictive exhaust port, a check
    valve in the line) has more. In [0.1, 10]."""

    bellows_gas_exhaust_ratio: float = 1.0
    """The same for each bellows' line."""

    bellows_flow_scale: list[float] = dc.field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0])
    """Per-bellows multiplier of the flow resistance (b1..b4): models unequal
    tubing. 1 = nominal."""

    polytropic_index: float = 1.2
    """Polytropic exponent n of the chamber gas (1 isothermal, 1.4 adiabatic)."""

    atmospheric_pressure_pa: float = 101325.0
    """Ambient absolute pressure; chamber pressures are gauge."""

    hysteresis_pressure_pa: float = 0.0
    """Half-width of the Bouc-Wen hysteresis loop, pressure-equivalent, on the
    elongation mode (bending uses ``hysteresis_bending_ratio`` of it). 0 = off."""

    hysteresis_elongation_m: float = 0.005
    """Displacement over which the elongation hysteresis saturates."""

    hysteresis_bending_rad: float = 0.02
    """Angle over which the bending hysteresis saturates."""

    hysteresis_bending_ratio: float = 1.0
    """Bending hysteresis half-width as a multiple of ``hysteresis_pressure_pa``."""

    outer_width_m: float = 0.05
    """Outer width of PEA1 and PEA2 (cylinder diameter) for collision and display."""

    pba_radius_m: float = 0.025
    """Radius of the sphere that stands for the PBA in collision and display."""

    tip_ball_radius_m: float = 0.01
    """Radius of the yellow ball the camera tracks; its centre is the tip."""

    pba_length_m: float = 0.0
    """Length of the PBA. Only 0 (the paper's zero-length 2-DOF joint) is
    supported: a nonzero value is refused so kinematics stay consistent."""

    tip_correction: TipCorrection = dc.field(default_factory=TipCorrection)
    """A learnt correction of the tip where the physics above stops (fitted by
    ``fit_arm fit``; :mod:`softarm_drake.arm.correction`). Degree 0: none."""


@dc.dataclass(frozen=True)
class ArmModel:
    """Derived constants used by the dynamics (see :func:`derive_model`)."""

    params: ArmParams
    g: float
    l_fold: float  # PEA length at e = 0 (fold stop)
    l_full: float
    p_pre: float
    eps: float
    k_e1: float
    k_e3: float
    k_b1: float
    k_b3: float
    w_e: float  # Pa per (m/s^2)
    w_b: float  # Pa per (m/s^2)
    mu_e: float
    c_e: float
    mu_b: float
    c_b: float
    l_mid: float  # PEA length at mid stroke: mu_b and c_b hold there
    inertia_exponent: float  # mu_b and c_b scale as (l / l_mid) ** inertia_exponent
    n_poly: float
    p_atm: float
    area_pea: float
    v_pea_dead: float
    area_b: float
    arm_b: float
    v_b0: float
    resistance: np.ndarray  # (5,) Pa s / m^3
    hyst_e: float
    hyst_b: float
    hyst_zmax: np.ndarray  # (3,)
    g_load_e: float  # w_e * g, Pa
    gb_per_length: float  # w_b * g / l_full, Pa per m
    bellows_area_arm: float  # A_b * r_b, m^3 per rad
    hysteretic: bool
    stiffening_e: float = 0.0  # PEA stiffness grows by this per Pa of p_pea (1/Pa)
    stiffening_b: float = 0.0  # PBA stiffness grows by this per Pa of the bellows' total (1/Pa)
    n_e: float = 1.0  # the PEA spring's exponent (elongation_spring_exponent)
    coupling_pea: float = 1.0  # pea_volume_coupling
    coupling_b: float = 1.0  # bellows_volume_coupling
    v_pea_rest: float = 0.0  # the pea chamber's volume at the rest length (m^3)
    exhaust_ratio_pea: float = 1.0  # pea_gas_exhaust_ratio
    exhaust_ratio_b: float = 1.0  # bellows_gas_exhaust_ratio
    onset_e: float = 0.0  # elongation_onset_pa: the PEA's actuation is max(p_pea - this, 0)

    @property
    def e_full(self) -> float:
        """Elongation at full extension (m), the spring exponent's reference."""
        return self.l_full - self.l_fold

    @functools.cached_property
    def kernel_params(self) -> np.ndarray:
        """The constants packed for the compiled dynamics kernel
        (layout in :mod:`softarm_drake.arm.dynamics`)."""
        head = [
            self.l_fold,
            self.p_pre,
            self.eps,
            self.k_e1,
            self.k_e3,
            self.k_b1,
            self.k_b3,
            self.gb_per_length,
            self.g_load_e,
            self.c_e,
            self.c_b,
            self.mu_e,
            self.mu_b,
            1.0 if self.hysteretic else 0.0,
            self.hyst_e,
            self.hyst_b,
            *self.hyst_zmax,
            self.bellows_area_arm,
            self.v_b0,
            self.v_pea_dead,
            self.area_pea,
            self.n_poly,
            self.p_atm,
        ]
        tail = [
            self.l_mid,
            self.inertia_exponent,
            self.stiffening_e,
            self.stiffening_b,
            self.n_e,
            self.e_full,
            self.coupling_pea,
            self.coupling_b,
            self.v_pea_rest,
            self.exhaust_ratio_pea,
            self.exhaust_ratio_b,
            self.onset_e,
        ]
        return np.array(head + list(self.resistance) + tail, dtype=float)


#: the PEA spring's exponents an arm may have (1: linear)
MIN_SPRING_EXPONENT, MAX_SPRING_EXPONENT = 1.0, 3.0
#: the largest pressure stiffening (relative growth per rated pressure) an arm may have
MAX_STIFFENING = 5.0
#: the largest chamber volume coupling an arm may have (1: the structure's own volume change)
MAX_VOLUME_COUPLING = 2.0
#: the range of a line's exhaust-to-fill resistance ratio
MIN_EXHAUST_RATIO, MAX_EXHAUST_RATIO = 0.1, 10.0


def _elastic_e(e, p_pre, eps, k1, k3, n, e_ref):
    # the compiled law itself, imported here: loading a scenario must not import numba
    from softarm_drake.arm.elastic import elongation_load

    return float(elongation_load(e, p_pre, eps, k1, k3, n, e_ref))


def validate_arm_params(p: ArmParams) -> None:
    """Raise ``ValueError`` naming the first parameter that is out of range."""
    for f in dc.fields(p):
        v = getattr(p, f.name)
        if isinstance(v, TipCorrection):
            validate_correction(v)
            continue
        vals = v if isinstance(v, list) else [v]
        for x in vals:
            if not math.isfinite(float(x)):
                raise ValueError(f"arm.{f.name} must be finite, got {v!r}")
    positive = [
        "rest_length_m",
        "full_length_m",
        "full_bend_offset_m",
        "rated_pressure_pa",
        "elongation_preload_softness_m",
        "elongation_natural_frequency_rad_s",
        "elongation_damping_ratio",
        "bending_natural_frequency_rad_s",
        "bending_damping_ratio",
        "pea_effective_area_m2",
        "pea_gas_time_constant_s",
        "bellows_effective_area_m2",
        "bellows_moment_arm_m",
        "bellows_rest_volume_m3",
        "bellows_gas_time_constant_s",
        "polytropic_index",
        "atmospheric_pressure_pa",
        "hysteresis_elongation_m",
        "hysteresis_bending_rad",
        "outer_width_m",
        "pba_radius_m",
        "tip_ball_radius_m",
        "calibration_gravity_m_s2",
    ]
    for names, lo, hi in (
        (("elongation_spring_exponent",), MIN_SPRING_EXPONENT, MAX_SPRING_EXPONENT),
        (("elongation_pressure_stiffening", "bending_pressure_stiffening"), 0.0, MAX_STIFFENING),
        (("pea_volume_coupling", "bellows_volume_coupling"), 0.0, MAX_VOLUME_COUPLING),
        (("pea_gas_exhaust_ratio", "bellows_gas_exhaust_ratio"), MIN_EXHAUST_RATIO, MAX_EXHAUST_RATIO),
        (("bending_inertia_length_exponent",), -4.0, 6.0),
    ):
        for name in names:
            v = getattr(p, name)
            if not lo <= v <= hi:
                raise ValueError(f"arm.{name} must be in [{lo:g}, {hi:g}], got {v!r}")
    for name in positive:
        if getattr(p, name) <= 0:
            raise ValueError(f"arm.{name} must be > 0, got {getattr(p, name)!r}")
    nonneg = [
        "gravity_m_s2",
        "elongation_onset_pa",
        "elongation_preload_pa",
        "elongation_gravity_load_pa",
        "bending_gravity_moment_pa",
        "pea_dead_volume_m3",
        "hysteresis_pressure_pa",
        "hysteresis_bending_ratio",
    ]
    for name in nonneg:
        if getattr(p, name) < 0:
            raise ValueError(f"arm.{name} must be >= 0, got {getattr(p, name)!r}")
    for name in ("elongation_hardening_fraction", "bending_hardening_fraction"):
        if not 0 <= getattr(p, name) < 1:
            raise ValueError(f"arm.{name} must be in [0, 1), got {getattr(p, name)!r}")
    if p.elongation_onset_pa >= p.rated_pressure_pa:
        raise ValueError(
            f"arm.elongation_onset_pa ({p.elongation_onset_pa}) must be below arm.rated_pressure_pa "
            f"({p.rated_pressure_pa}): the calibration extends the arm fully at the rated pressure"
        )
    if p.full_length_m <= p.rest_length_m:
        raise ValueError(
            f"arm.full_length_m ({p.full_length_m}) must exceed arm.rest_length_m ({p.rest_length_m})"
        )
    if p.full_bend_offset_m >= p.full_length_m:
        raise ValueError("arm.full_bend_offset_m must be smaller than arm.full_length_m")
    if len(p.bellows_flow_scale) != 4 or min(p.bellows_flow_scale) <= 0:
        raise ValueError("arm.bellows_flow_scale must be 4 positive numbers (b1..b4)")
    if p.pba_length_m != 0.0:
        raise ValueError(
            "arm.pba_length_m: only 0 (zero-length PBA joint, as in the paper) is "
            "supported; a PBA of finite length would change eq. 6 everywhere"
        )


def derive_model(p: ArmParams) -> ArmModel:
    """Compute the calibrated constants from ``p`` (see the module docstring)."""
    from scipy import optimize  # here: loading a scenario stays light

    validate_arm_params(p)
    g_cal = p.calibration_gravity_m_s2
    w_e = p.elongation_gravity_load_pa / g_cal
    w_b = p.bending_gravity_moment_pa / g_cal
    ge_cal = w_e * g_cal
    eps = p.elongation_preload_softness_m
    p_pre = p.elongation_preload_pa
    rated = p.rated_pressure_pa
    onset = p.elongation_onset_pa  # the rated pressure's actuation is rated - onset

    # Elongation springs: the rest length in lab gravity sits slightly off the
    # fold stop (the weight pulls against the preload); iterate to consistency.
    n_e = p.elongation_spring_exponent
    e_rest = 0.0
    for _ in range(50):
        l_fold = p.rest_length_m - e_rest
        e_full = p.full_length_m - l_fold
        # at the rated pressure the stiffened PEA carries the weight with s_e times the stiffness
        load = ge_cal / (1.0 + p.elongation_pressure_stiffening)
        elastic = rated - onset + load - p_pre * math.tanh(e_full / eps)
        k_e3 = p.elongation_hardening_fraction * elastic / e_full**3
        k_e1 = (1 - p.elongation_hardening_fraction) * elastic / e_full

        # Solve F_e(e_rest) = ge_cal (monotone) in [-5 cm, 5 cm] (an end if it has no root there)
        def excess(e, k_e1=k_e1, k_e3=k_e3, e_full=e_full):
            return _elastic_e(e, p_pre, eps, k_e1, k_e3, n_e, e_full) - ge_cal

        lo, hi = -0.05, 0.05
        if excess(hi) < 0:
            new = hi
        elif excess(lo) >= 0:
            new = lo
        else:
            new = optimize.brentq(excess, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        if abs(new - e_rest) < 1e-12:
            e_rest = new
            break
        e_rest = new
    l_fold = p.rest_length_m - e_rest
    e_full = p.full_length_m - l_fold

    # Bending springs, calibrated at full extension, one bellows at rated.
    theta_f = math.asin(p.full_bend_offset_m / p.full_length_m)
    elastic_b = rated - w_b * g_cal * math.sin(theta_f) / (1.0 + p.bending_pressure_stiffening)
    if elastic_b <= 0:
        raise ValueError("arm.bending_gravity_moment_pa is too large for the calibration")
    k_b3 = p.bending_hardening_fraction * elastic_b / theta_f**3
    k_b1 = (1 - p.bending_hardening_fraction) * elastic_b / theta_f

    # Masses and damping from the linearised stiffness at mid stroke / bend
    # (stiffened by the pressure that holds it there, so the frequencies and
    # damping ratios keep their meaning whatever the stiffening).
    e_mid = 0.5 * e_full
    a_mid = _elastic_e(e_mid, p_pre, eps, k_e1, k_e3, n_e, e_full) - ge_cal
    p_mid = a_mid + onset if a_mid > 0 else 0.0  # the pressure that holds it: stiffening's
    s_e_mid = 1.0 + p.elongation_pressure_stiffening * p_mid / rated
    slope_e = s_e_mid * (n_e * k_e1 * (e_mid / e_full) ** (n_e - 1) + 3 * k_e3 * e_mid**2)
    mu_e = slope_e / p.elongation_natural_frequency_rad_s**2
    c_e = 2 * p.elongation_damping_ratio * slope_e / p.elongation_natural_frequency_rad_s
    th_mid = 0.5 * theta_f
    s_b_mid = 1.0 + p.bending_pressure_stiffening * (k_b1 + k_b3 * th_mid**2) * th_mid / rated
    slope_b = s_b_mid * (k_b1 + 3 * k_b3 * th_mid**2)
    mu_b = slope_b / p.bending_natural_frequency_rad_s**2
    c_b = 2 * p.bending_damping_ratio * slope_b / p.bending_natural_frequency_rad_s

    # Flow resistances from the gas-only time constants at rest.
    n = p.polytropic_index
    p_atm = p.atmospheric_pressure_pa
    v_pea_rest = p.pea_dead_volume_m3 + 2 * p.pea_effective_area_m2 * p.rest_length_m
    r_pea = p.pea_gas_time_constant_s * n * p_atm / v_pea_rest
    r_b = p.bellows_gas_time_constant_s * n * p_atm / p.bellows_rest_volume_m3
    resistance = np.array([r_pea] + [r_b * s for s in p.bellows_flow_scale], dtype=float)

    return ArmModel(
        params=p,
        g=p.gravity_m_s2,
        l_fold=l_fold,
        l_full=p.full_length_m,
        p_pre=p_pre,
        eps=eps,
        k_e1=k_e1,
        k_e3=k_e3,
        k_b1=k_b1,
        k_b3=k_b3,
        w_e=w_e,
        w_b=w_b,
        mu_e=mu_e,
        c_e=c_e,
        mu_b=mu_b,
        c_b=c_b,
        l_mid=l_fold + e_mid,
        inertia_exponent=p.bending_inertia_length_exponent,
        n_poly=n,
        p_atm=p_atm,
        area_pea=p.pea_effective_area_m2,
        v_pea_dead=p.pea_dead_volume_m3,
        area_b=p.bellows_effective_area_m2,
        arm_b=p.bellows_moment_arm_m,
        v_b0=p.bellows_rest_volume_m3,
        resistance=resistance,
        hyst_e=p.hysteresis_pressure_pa,
        hyst_b=p.hysteresis_pressure_pa * p.hysteresis_bending_ratio,
        hyst_zmax=np.array([p.hysteresis_elongation_m, p.hysteresis_bending_rad, p.hysteresis_bending_rad]),
        g_load_e=w_e * p.gravity_m_s2,
        gb_per_length=w_b * p.gravity_m_s2 / p.full_length_m,
        bellows_area_arm=p.bellows_effective_area_m2 * p.bellows_moment_arm_m,
        hysteretic=p.hysteresis_pressure_pa > 0,
        stiffening_e=p.elongation_pressure_stiffening / rated,
        stiffening_b=p.bending_pressure_stiffening / rated,
        n_e=p.elongation_spring_exponent,
        coupling_pea=p.pea_volume_coupling,
        coupling_b=p.bellows_volume_coupling,
        v_pea_rest=v_pea_rest,
        exhaust_ratio_pea=p.pea_gas_exhaust_ratio,
        exhaust_ratio_b=p.bellows_gas_exhaust_ratio,
        onset_e=onset,
    )
