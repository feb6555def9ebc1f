"""The reduced arm plant: calibration targets, gas-structure coupling,
gravity, hysteresis, and one source of truth for the dynamics."""

import dataclasses as dc
from pathlib import Path

import numpy as np
import pytest

from softarm_drake.arm import dynamics, statics
from softarm_drake.arm.params import ArmParams, derive_model

MODEL = derive_model(ArmParams())
#: an arm with the optional nonlinear elasticity: a power-law PEA spring and pressure stiffening
NONLINEAR = derive_model(
    dc.replace(
        ArmParams(),
        elongation_spring_exponent=1.4,
        elongation_pressure_stiffening=0.8,
        bending_pressure_stiffening=1.5,
    )
)


def bending_pressures(seed: int, n: int, *, pea_from: float, pea_to: float = 20e3) -> np.ndarray:
    """``n`` random pressure sets (n, 5): pea in [pea_from, pea_to], b1 and b2 in [0, 20 kPa]."""
    rng = np.random.default_rng(seed)
    p = np.zeros((n, 5))
    p[:, 0] = rng.uniform(pea_from, pea_to, n)
    p[:, 1:3] = rng.uniform(0, 20e3, (n, 2))
    return p


#: an arm whose pea pressure acts only past an onset (a rest-strain PEA), stiffened as well
ONSET = derive_model(
    dc.replace(
        ArmParams(),
        elongation_onset_pa=3500.0,
        elongation_preload_pa=200.0,
        elongation_spring_exponent=1.25,
        elongation_pressure_stiffening=0.5,
    )
)


ARMS = pytest.mark.parametrize(
    "m",
    [MODEL, NONLINEAR, ONSET],
    ids=["paper arm", "stiffened, power-law spring", "actuation onset, stiffened"],
)


def settle(model, pressures, seconds=25.0, h=0.025, x0=None):
    """Simulate the plant with constant chamber-side valve pressures."""
    x = dynamics.equilibrium_state(model, np.zeros(5)) if x0 is None else x0
    u = np.asarray(pressures, dtype=float)
    for _ in range(int(seconds / h)):
        x = dynamics.step(model, x, u, h)
    return x


def test_rest_tip_is_0_574_m():
    x = settle(MODEL, np.zeros(5), x0=dynamics.equilibrium_state(MODEL, [8e3, 0, 3e3, 0, 0]))
    np.testing.assert_allclose(dynamics.tip_position(MODEL, x), [0, 0, 0.574], atol=1e-3)


def test_pea_at_20_kpa_gives_z_0_990_m():
    x = settle(MODEL, [20e3, 0, 0, 0, 0])
    tip = dynamics.tip_position(MODEL, x)
    assert abs(tip[2] - 0.990) < 2e-3 and np.hypot(tip[0], tip[1]) < 1e-9


@pytest.mark.parametrize(
    "bellows, axis, sign",
    [(1, 1, +1), (2, 0, +1), (3, 1, -1), (4, 0, -1)],
    ids=["b1:+y", "b2:+x", "b3:-y", "b4:-x"],
)
def test_one_bellows_at_20_kpa_reaches_the_202_mm_envelope(bellows, axis, sign):
    """B4 on +x, B2 on -x, B3 on +y, B1 on -y; the arm bends away from the
    inflated bellows (``docs/model.md``)."""
    p = np.zeros(5)
    p[0] = 20e3
    p[bellows] = 20e3
    tip = dynamics.tip_position(MODEL, settle(MODEL, p, seconds=30))
    assert abs(sign * tip[axis] - 0.202) < 3e-3
    assert abs(tip[1 - axis]) < 1e-9


def test_home_is_held_above_the_valve_dead_zone():
    pressures, _ = statics.pressures_for_tip(MODEL, np.array([0.0, 0.0, 0.604]))
    assert 4e3 < pressures[0] < 6e3 and np.all(pressures[1:] == 0)
    assert statics.reachability(MODEL, np.array([0.0, 0.0, 0.604])).reachable


@ARMS
def test_inverse_static_map_inverts_the_forward_map(m):
    p = bending_pressures(3, 200, pea_from=5e3)  # past the onset arm's 3.5 kPa: one pressure per pose
    tips = statics.tip_from_pressures(m, p)
    back, _ = statics.pressures_for_tip(m, tips)
    np.testing.assert_allclose(back, p, atol=1e-3)


@ARMS
def test_the_compiled_forward_static_map_solves_both_equations_like_brentq(m):
    """The forward map's compiled bisection against scipy's brentq on the
    same two equations, for a batch of any shape and for one pressure set;
    with pressure stiffening and a power-law PEA spring the equations are
    written here from the model's docstring: F_e(e) = p + G_e / s_e and
    (F_b + G_b / s_b)(theta) = |a|, s from the chamber pressures."""
    from scipy.optimize import brentq

    from softarm_drake.arm.elastic import bending_load_coefficient

    rng = np.random.default_rng(11)
    p = np.zeros((2, 15, 5))
    p[..., 0] = rng.uniform(0, 25e3, (2, 15))
    p[..., 1] = rng.uniform(0, 25e3, (2, 15))
    p[..., 4] = rng.uniform(0, 25e3, (2, 15))
    e, beta = statics.equilibrium_from_pressures(m, p)
    assert e.shape == (2, 15) and beta.shape == (2, 15, 2)

    n, e_full = m.params.elongation_spring_exponent, m.params.full_length_m - m.l_fold

    def stretch(x, target):
        spring = m.k_e1 * e_full * np.sign(x) * abs(x / e_full) ** n
        return m.p_pre * np.tanh(x / m.eps) + spring + m.k_e3 * x**3 - target

    def bend(t, l, gb, target):
        return bending_load_coefficient(t * t, l, m.k_b1, m.k_b3, gb) * t - target

    rated = m.params.rated_pressure_pa
    for idx in np.ndindex(2, 15):
        a = statics.actuation_from_pressures(p[idx], m.onset_e)
        assert a[0] == max(p[idx][0] - m.params.elongation_onset_pa, 0.0)  # the docstring's law
        s_e = 1 + m.params.elongation_pressure_stiffening * p[idx][0] / rated
        s_b = 1 + m.params.bending_pressure_stiffening * p[idx][1:].sum() / rated
        e_ref = brentq(stretch, -0.2, 1.0, args=(a[0] + m.w_e * m.g / s_e,))
        mag = np.hypot(a[1], a[2])
        th_ref = brentq(bend, 0.0, np.pi, args=(m.l_fold + e_ref, m.gb_per_length / s_b, mag))
        assert e[idx] == pytest.approx(e_ref, abs=1e-9)
        np.testing.assert_allclose(beta[idx], th_ref * a[1:] / mag, atol=1e-9)
    one_e, one_beta = statics.equilibrium_from_pressures(m, p[1, 3])
    assert np.shape(one_e) == () and one_e == e[1, 3] and np.array_equal(one_beta, beta[1, 3])


def test_workspace_is_a_curved_shell_not_the_box():
    reach = lambda *tip: bool(statics.reachability(MODEL, np.array(tip)).reachable)  # noqa: E731
    assert reach(0, 0, 0.574) and reach(0, 0, 0.99) and reach(0.2, 0, 0.945)
    assert not reach(0.2, 0.2, 0.99)  # box corner: too far
    assert not reach(0, 0, 0.55)  # above rest: needs vacuum
    assert not reach(0.0, 0.0, 1.0)  # beyond full extension
    assert not reach(0.1, 0.1, float("nan"))


def test_pressure_response_is_volume_dependent():
    """dp/dt for the same pressure difference scales with p_abs / V: the pea
    chamber fills slower when the PEAs are long (large volume)."""
    short = dynamics.equilibrium_state(MODEL, [5e3, 0, 0, 0, 0])
    long = dynamics.equilibrium_state(MODEL, [18e3, 0, 0, 0, 0])
    dp = 1e3
    rate_short = dynamics.derivatives(MODEL, short, short[dynamics.P] + dp)[6]
    rate_long = dynamics.derivatives(MODEL, long, long[dynamics.P] + dp)[6]
    vol = lambda x: MODEL.v_pea_dead + 2 * MODEL.area_pea * (MODEL.l_fold + x[0])  # noqa: E731
    assert rate_short / rate_long == pytest.approx(
        vol(long) / vol(short) * (MODEL.p_atm + short[6]) / (MODEL.p_atm + long[6]), rel=1e-9
    )
    assert rate_long < 0.8 * rate_short


def test_extension_sucks_pressure_gas_structure_coupling():
    x = dynamics.equilibrium_state(MODEL, [8e3, 0, 0, 0, 0])
    x[3] = 0.05  # extending at 5 cm/s with the valve holding
    assert dynamics.derivatives(MODEL, x, x[dynamics.P])[6] < 0


def test_a_rigid_chamber_is_a_first_order_lag_of_its_valve_whatever_the_arm_does():
    """Volume coupling 0: each chamber's pressure rate is n (p_atm + p) / V_rest
    (u - p) / R, the same at any extension, bend and rate; 0.5: half the
    suction of an extending PEA and of a bending bellows; 1 (the default) is
    the arm's own volume change."""
    rigid = derive_model(dc.replace(ArmParams(), pea_volume_coupling=0.0, bellows_volume_coupling=0.0))
    half = derive_model(dc.replace(ArmParams(), pea_volume_coupling=0.5, bellows_volume_coupling=0.5))
    rest = (rigid.v_pea_rest, *[rigid.v_b0] * 4)
    u = np.array([12e3, 9e3, 3e3, 0.0, 1e3])
    for p in ([5e3, 0, 0, 0, 0], [18e3, 15e3, 0, 0, 8e3]):
        x = dynamics.equilibrium_state(rigid, p)
        x[3:6] = [0.05, 0.4, -0.3]  # extending and bending
        rate = dynamics.derivatives(rigid, x, u)[dynamics.P]
        pr = x[dynamics.P]
        want = rigid.n_poly * (rigid.p_atm + pr) / np.array(rest) * (u - pr) / rigid.resistance
        np.testing.assert_allclose(rate, want, rtol=1e-12)
    x = dynamics.equilibrium_state(MODEL, [8e3, 6e3, 0, 0, 0])
    x[3:6] = [0.05, 0.4, 0.0]  # the valves hold: only the motion moves the pressures
    hold = x[dynamics.P]
    full = dynamics.derivatives(MODEL, x, hold)[dynamics.P]
    halved = dynamics.derivatives(half, x, hold)[dynamics.P]
    # extension sucks, bending toward +x opens b2 and squeezes b4, b1 and b3 see nothing
    assert full[0] < 0 and full[2] < 0 and full[4] > 0 and full[1] == full[3] == 0
    # half the volume rate into a volume of rest + half the change
    v_pea = MODEL.v_pea_dead + 2 * MODEL.area_pea * (MODEL.l_fold + x[0])
    v_b = MODEL.v_b0 + np.array([1, -1]) * MODEL.bellows_area_arm * x[1]
    v_rest = np.array([MODEL.v_pea_rest, MODEL.v_b0, MODEL.v_b0])
    v = np.r_[v_pea, v_b]
    np.testing.assert_allclose(
        halved[[0, 2, 4]], 0.5 * full[[0, 2, 4]] * v / (v_rest + 0.5 * (v - v_rest)), rtol=1e-12
    )
    assert ArmParams().pea_volume_coupling == ArmParams().bellows_volume_coupling == 1.0
    with pytest.raises(ValueError, match="bellows_volume_coupling"):
        derive_model(dc.replace(ArmParams(), bellows_volume_coupling=-0.1))


def test_a_line_that_exhausts_slowly_has_its_resistance_times_the_ratio_only_while_emptying():
    """Exhaust ratio x: a chamber whose valve pressure is below its own flows
    through x R (a rigid chamber: a lag x times longer while it exhausts), one
    filling through R as before; the flow is continuous where the two meet,
    and 1 (the default) is the one resistance both ways."""
    base = dict(pea_volume_coupling=0.0, bellows_volume_coupling=0.0)
    one = derive_model(dc.replace(ArmParams(), **base))
    slow = derive_model(
        dc.replace(ArmParams(), **base, pea_gas_exhaust_ratio=2.0, bellows_gas_exhaust_ratio=3.0)
    )
    ratio = np.array([2.0, 3.0, 3.0, 3.0, 3.0])
    x = dynamics.equilibrium_state(one, [10e3, 8e3, 0, 0, 6e3])
    pr = x[dynamics.P]
    for u, filling in ((pr + 2e3, True), (pr - 2e3, False)):
        r1 = dynamics.derivatives(one, x, u)[dynamics.P]
        rx = dynamics.derivatives(slow, x, u)[dynamics.P]
        np.testing.assert_allclose(rx, r1 if filling else r1 / ratio, rtol=1e-12)
    # continuous: 1 Pa either side of the chamber's own pressure gives rates 1 Pa apart in size
    up = dynamics.derivatives(slow, x, pr + 1.0)[dynamics.P]
    down = dynamics.derivatives(slow, x, pr - 1.0)[dynamics.P]
    np.testing.assert_allclose(-down * ratio, up, rtol=1e-3)
    assert ArmParams().pea_gas_exhaust_ratio == ArmParams().bellows_gas_exhaust_ratio == 1.0
    with pytest.raises(ValueError, match="pea_gas_exhaust_ratio"):
        derive_model(dc.replace(ArmParams(), pea_gas_exhaust_ratio=0.05))


def test_pea_is_slower_than_the_bellows():
    """63 % rise time of z after a pea step vs of x after a bellows step: the
    PEA's volume and structural compliance make it the slow channel, although
    its line resistance is ~48x lower than a bellows line's."""
    x0 = dynamics.equilibrium_state(MODEL, [6e3, 0, 6e3, 0, 0])

    def rise(channel, coord):
        p = np.array([6e3, 0, 6e3, 0, 0])
        p[channel] += 4e3
        target = dynamics.tip_position(MODEL, dynamics.equilibrium_state(MODEL, p))[coord]
        start = dynamics.tip_position(MODEL, x0)[coord]
        x, t = x0.copy(), 0.0
        while (dynamics.tip_position(MODEL, x)[coord] - start) / (target - start) < 0.632:
            x = dynamics.step(MODEL, x, p, 0.005)
            t += 0.005
        return t

    assert rise(0, 2) > 1.3 * rise(2, 0)
    assert rise(0, 2) > 1.0


def test_zero_gravity_bends_more_and_rests_shorter():
    orbit = derive_model(ArmParams(gravity_m_s2=0.0))
    p = np.array([10e3, 0, 10e3, 0, 0])
    lab_tip = statics.tip_from_pressures(MODEL, p)
    orbit_tip = statics.tip_from_pressures(orbit, p)
    assert orbit_tip[0] > lab_tip[0] + 1e-3  # no restoring gravity moment
    assert statics.tip_from_pressures(orbit, np.zeros(5))[2] <= 0.574


def test_hysteresis_makes_a_loop_and_is_off_by_default():
    def at_10_kpa_from(model, via):
        x = dynamics.equilibrium_state(model, [10e3, 0, 0, 0, 0])
        for p in (via, 10e3):
            x = settle(model, [p, 0, 0, 0, 0], seconds=15, x0=x)
        return x[0]

    def cycle(model):
        return at_10_kpa_from(model, 6e3), at_10_kpa_from(model, 14e3)

    hyst = derive_model(ArmParams(hysteresis_pressure_pa=600.0))
    from_below, from_above = cycle(hyst)
    assert from_above - from_below > 5e-3  # 2 x 600 Pa / ~60 kPa/m ~ 2 cm
    b, a = cycle(MODEL)
    assert abs(a - b) < 1e-6


def test_batch_and_single_arm_use_the_same_function():
    rng = np.random.default_rng(0)
    for hyst in (0.0, 300.0):
        m = derive_model(ArmParams(hysteresis_pressure_pa=hyst))
        x = dynamics.equilibrium_state(m, rng.uniform(0, 20e3, (6, 5))) + rng.normal(0, 1e-3, (6, 14))
        u = rng.uniform(0, 20e3, (6, 5))
        batch = dynamics.step(m, x, u, 0.025)
        single = np.array([dynamics.step(m, x[i], u[i], 0.025) for i in range(6)])
        np.testing.assert_allclose(batch, single, rtol=0, atol=1e-12)


def test_rk4_step_converges_to_the_continuous_solution():
    def run(h):
        x = dynamics.equilibrium_state(MODEL, [5e3, 0, 0, 0, 0])
        for i in range(int(4.0 / h)):
            u = [12e3, 15e3, 14e3, 0, 0] if i * h < 2 else [6e3, 5e3, 2e3, 0, 0]
            x = dynamics.step(MODEL, x, np.array(u, dtype=float), h)
        return dynamics.tip_position(MODEL, x)

    ref = run(0.001)
    assert np.abs(run(0.025) - ref).max() < 5e-5  # 0.05 mm at the default step


def test_invalid_parameters_are_refused_by_name():
    with pytest.raises(ValueError, match="arm.full_length_m"):
        derive_model(dc.replace(ArmParams(), full_length_m=0.2))
    with pytest.raises(ValueError, match="arm.pba_length_m"):
        derive_model(dc.replace(ArmParams(), pba_length_m=0.05))
    with pytest.raises(ValueError, match="arm.rest_length_m"):
        derive_model(dc.replace(ArmParams(), rest_length_m=float("nan")))


def test_the_cosserat_rod_homes_at_the_start_whatever_the_design_models_guess():
    """The rod's homing finds the ``pea`` pressure that holds its settled tip
    at the start's height from the controller's model's holding pressures.
    A model fitted to the rod may guess below the rod's preload, where the
    rod's height does not change with the pressure and a secant stalls: it
    homed at rest, 30 mm below the start, until the bracketed fallback. A
    start below the rod's rest homes at 0, one beyond its reach at the
    rated pressure."""
    pytest.importorskip("elastica")
    from softarm_drake.arm.cosserat import HOMING_TOLERANCE_M, CosseratArmPlant
    from softarm_drake.config.scenario import load_scenario

    sc = load_scenario(Path(__file__).parents[1] / "diagrams" / "cosserat_arm.yaml")
    rod = CosseratArmPlant(params=sc.plant.rod, time_step=sc.simulation.time_step_s, gravity_m_s2=9.81)
    start = np.array([0.0, 0.0, 0.604])
    rest_z = rod.static_tip(np.zeros(5))[2]
    assert rest_z < start[2] - 0.02  # the start needs the pea above its preload
    for guess in (3176.0, 4800.0):  # below the preload (the stalled secant), close to the root
        p = rod.holding_pressures(start, np.array([guess, 0, 0, 0, 0]))
        assert sc.plant.rod.preload_pa < p[0] < sc.plant.rod.rated_pressure_pa
        assert abs(rod.static_tip(p)[2] - start[2]) < 2 * HOMING_TOLERANCE_M, guess
    assert rod.holding_pressures(np.array([0, 0, rest_z - 0.05]), np.array([3000.0, 0, 0, 0, 0]))[0] == 0.0
    far = rod.holding_pressures(np.array([0, 0, 2.0]), np.array([3000.0, 0, 0, 0, 0]))[0]
    assert far == sc.plant.rod.rated_pressure_pa


def test_a_pressure_stiffened_arm_rests_where_its_statics_say_and_sags_less():
    """With pressure stiffening and a power-law PEA spring the static maps
    and the dynamics still agree (the equilibrium of any pressures is a rest
    point of the dynamics; the inverse map: the test above, on both arms),
    the calibration targets still hold, and a bend held by two bellows sags less
    under gravity than one the same size held by one: the stiffening makes
    the bend depend on its direction, as a real pressurised bellows does."""
    m = NONLINEAR
    p = bending_pressures(5, 300, pea_from=0.0, pea_to=25e3)
    x = dynamics.equilibrium_state(m, p)
    rates = dynamics.derivatives(m, x, p)
    assert np.max(np.abs(rates[:, 3:6])) < 1e-6  # no generalised force left at rest
    assert statics.tip_from_pressures(m, [0, 0, 0, 0, 0])[2] == pytest.approx(0.574, abs=1e-9)
    assert statics.tip_from_pressures(m, [20e3, 0, 0, 0, 0])[2] == pytest.approx(0.990, abs=1e-9)
    assert statics.tip_from_pressures(m, [20e3, 0, 20e3, 0, 0])[0] == pytest.approx(0.202, abs=1e-9)
    # the same bending demand |a| = 14 kPa, by one bellows and by two at 45 degrees
    one = statics.equilibrium_from_pressures(m, [15e3, 0, 14e3, 0, 0])[1]
    two = statics.equilibrium_from_pressures(m, [15e3, 14e3 / np.sqrt(2), 14e3 / np.sqrt(2), 0, 0])[1]
    assert np.hypot(*two) > np.hypot(*one) + 1e-3  # the stiffer PBA sags less
    plain = derive_model(ArmParams())
    a = statics.equilibrium_from_pressures(plain, [15e3, 0, 14e3, 0, 0])[1]
    b = statics.equilibrium_from_pressures(plain, [15e3, 14e3 / np.sqrt(2), 14e3 / np.sqrt(2), 0, 0])[1]
    assert np.hypot(*a) == pytest.approx(np.hypot(*b), abs=1e-12)  # without it: isotropic


def test_an_actuation_onset_leaves_the_vented_arm_sagging_and_does_not_move_with_its_weight():
    """A PEA whose pressure acts only past an onset (``elongation_onset_pa``)
    against one held folded by a preload: below the onset nothing moves
    (unless the pressure stiffens the PEA, which then sags less);
    the vented onset arm sags on its spring (it rests longer in gravity than
    without, where the folded arm hangs on its fold); the pressure at which
    each starts to extend moves with the weight only for the preload. The
    calibration targets hold, the dynamics rest where the statics say
    (across the onset too), and the inverse map gives a pressure past the
    onset for any pose past the vented one."""
    onset, fold = 4000.0, dc.replace(ArmParams(), elongation_preload_pa=4000.0)
    rod_like = dc.replace(ArmParams(), elongation_preload_pa=100.0, elongation_onset_pa=onset)
    for params in (fold, rod_like):
        m = derive_model(params)
        assert statics.tip_from_pressures(m, np.zeros(5))[2] == pytest.approx(0.574, abs=1e-9)
        assert statics.tip_from_pressures(m, [20e3, 0, 0, 0, 0])[2] == pytest.approx(0.990, abs=1e-9)
        assert statics.tip_from_pressures(m, [20e3, 0, 20e3, 0, 0])[0] == pytest.approx(0.202, abs=1e-9)

    def onset_of(params):  # the pea pressure (Pa) at which the tip has risen 5 mm
        m = derive_model(params)
        p = np.zeros((2001, 5))
        p[:, 0] = np.linspace(0.0, 10e3, 2001)
        z = statics.tip_from_pressures(m, p)[:, 2]
        return p[np.argmax(z > z[0] + 5e-3), 0]

    def sag(params):  # how much longer the vented arm rests in gravity than without
        lab = statics.tip_from_pressures(derive_model(params), np.zeros(5))[2]
        space = statics.tip_from_pressures(derive_model(dc.replace(params, gravity_m_s2=0.0)), np.zeros(5))[2]
        return lab - space

    assert sag(rod_like) > 10 * sag(fold) > 0
    heavy = {"elongation_gravity_load_pa": 1200.0}
    assert onset_of(dc.replace(fold, **heavy)) < onset_of(fold) - 500  # the weight helps beat the fold
    assert abs(onset_of(dc.replace(rod_like, **heavy)) - onset_of(rod_like)) < 30  # not the onset
    assert onset <= onset_of(rod_like) < onset + 300
    m = derive_model(rod_like)  # unstiffened: a pressure below the onset changes nothing at all
    below = statics.tip_from_pressures(m, [0.9 * onset, 0, 0, 0, 0])
    assert np.array_equal(below, statics.tip_from_pressures(m, np.zeros(5)))
    m = ONSET  # stiffened: it stiffens the PEA, which then sags less
    assert statics.tip_from_pressures(m, [0.9 * m.onset_e, 0, 0, 0, 0])[2] < 0.574 - 1e-4
    p = bending_pressures(8, 300, pea_from=0.0, pea_to=25e3)
    x = dynamics.equilibrium_state(m, p)
    assert np.max(np.abs(dynamics.derivatives(m, x, p)[:, 3:6])) < 1e-6
    x = settle(
        m, [2.0 * m.onset_e, 0, 8e3, 0, 0]
    )  # the RK4 step from the vented start comes to the same rest
    np.testing.assert_allclose(
        dynamics.tip_position(m, x), statics.tip_from_pressures(m, [2.0 * m.onset_e, 0, 8e3, 0, 0]), atol=1e-6
    )
    tips = statics.tip_from_pressures(m, p[p[:, 0] > m.onset_e + 100])
    back, _ = statics.pressures_for_tip(m, tips)
    np.testing.assert_allclose(back, p[p[:, 0] > m.onset_e + 100], atol=1e-3)
    with pytest.raises(ValueError, match="arm.elongation_onset_pa"):
        derive_model(dc.replace(ArmParams(), elongation_onset_pa=-1.0))
    with pytest.raises(ValueError, match="must be below arm.rated_pressure_pa"):
        derive_model(dc.replace(ArmParams(), elongation_onset_pa=20e3))
