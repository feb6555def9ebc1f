"""The learnt tip correction (``docs/model_fit.md``, "Learnt correction"):
its fit against an analytic offset, its inverse, its checks, and every user
of the model's tip map seeing it."""

import dataclasses as dc
import json

import numpy as np
import pytest

from softarm_drake.arm import correction, correction_kernel, dynamics, statics
from softarm_drake.arm.correction import TipCorrection
from softarm_drake.arm.params import ArmParams, derive_model
from softarm_drake.controllers import quadrant

from .conftest import run_module
from .corrections import cosserat_rod_correction


def _configurations(n, seed=0, theta_max=0.5):
    rng = np.random.default_rng(seed)
    l = rng.uniform(0.29, 0.5, n)
    theta = rng.uniform(0.0, theta_max, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    return l, np.stack([theta * np.cos(phi), theta * np.sin(phi)], axis=-1)


def _arc_offset(beta, arc_m):
    """Where a PBA that is a circular arc of length ``arc_m`` puts the tip,
    relative to eq. 6's zero-length joint (geometry, independent of the
    correction's basis): the arc's chord, c (1 - cos θ)/θ across and
    c sin θ/θ down."""
    theta = np.hypot(beta[:, 0], beta[:, 1])
    unit = beta / np.where(theta > 0, theta, 1.0)[:, None]
    across = arc_m * (1 - np.cos(theta)) / np.where(theta > 0, theta, 1.0)
    return np.column_stack([across[:, None] * unit, arc_m * np.sinc(theta / np.pi)])


def test_the_correction_fits_an_analytic_offset_and_predicts_bends_it_did_not_see():
    """Fitted on bends along the four bellows' axes only, it predicts the
    arc's offset for bends in every direction (its symmetry is the arm's),
    to 20 µm."""
    l, beta = _configurations(3000)
    on_axes = np.round(np.arctan2(beta[:, 1], beta[:, 0]) / (np.pi / 2)) * (np.pi / 2)
    theta = np.hypot(beta[:, 0], beta[:, 1])
    beta_axes = np.stack([theta * np.cos(on_axes), theta * np.sin(on_axes)], axis=-1)
    c = correction.fit_offsets(l, beta_axes, _arc_offset(beta_axes, 0.04), np.ones(len(l), bool), 3, 3)
    l2, beta2 = _configurations(2000, seed=1)
    err = correction.offset(c, l2, beta2) - _arc_offset(beta2, 0.04)
    assert np.abs(err).max() < 20e-6, np.abs(err).max()
    assert np.all(correction.offset(TipCorrection(), l2, beta2) == 0)  # none: nothing added


def _corrected_arm(arc_m=0.03) -> ArmParams:
    l, beta = _configurations(3000)
    c = correction.fit_offsets(l, beta, _arc_offset(beta, arc_m), np.ones(len(l), bool), 3, 3)
    return dc.replace(ArmParams(), tip_correction=c)


def test_the_corrected_inverse_map_inverts_the_forward_map():
    c = _corrected_arm().tip_correction
    l, beta = _configurations(500, seed=2)
    tip = correction.tip(c, l, beta)
    l_back, beta_back = correction.config_for_tip(c, tip)
    np.testing.assert_allclose(l_back, l, atol=1e-8)
    np.testing.assert_allclose(beta_back, beta, atol=1e-7)
    l_out, beta_out = correction.config_for_tip(c, np.array([[0.0, 0.0, -0.5]]))  # above the mount
    assert np.isinf(l_out[0]) and np.all(np.isnan(beta_out))


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"arm": {"tip_correction": {"radial_degree": 9}}}', "tip_correction.radial_degree"),
        ('{"arm": {"tip_correction": {"axial_degree": 1, "axial_m": [0.1]}}}', "tip_correction.axial_m"),
        ('{"arm": {"tip_correction": {"bend_scale_rad": 0.0}}}', "tip_correction.bend_scale_rad"),
        ('{"arm": {"tip_correction": {"trusted_length_m": [0.5, 0.3]}}}', "tip_correction.trusted_length_m"),
        ('{"arm": {"tip_correction": {"trusted_bend_rad": -1.0}}}', "tip_correction.trusted_bend_rad"),
    ],
)
def test_a_bad_correction_is_refused_by_name(tmp_path, text, message):
    p = run_module(
        "softarm_drake.simulate", "--scenario-text", text, "--trials", "1", "--out", tmp_path / "o", "--quiet"
    )
    assert p.returncode == 2 and message in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()


def test_every_user_of_the_models_tip_map_sees_the_correction():
    """The plant's output, the Drake diagram and the batch simulator behind
    the knowledge build, the inverse static map behind feedforward and
    re-homing, and the lifted learning model's / MPC's output matrix."""
    from softarm_drake.config.scenario import Scenario
    from softarm_drake.controllers.lifted_model import linearization_point, linearize_tick
    from softarm_drake.simulation.batch import StationModel, run_batch
    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.simulation.trials import run_trials
    from softarm_drake.timeline import make_timeline
    from softarm_drake.valves.proportional import ValveParams, pressure_resolution

    arm = _corrected_arm()
    m, plain = derive_model(arm), derive_model(ArmParams())
    # the forward and inverse static maps
    p = np.array([[12e3, 0, 9e3, 0, 0], [6e3, 5e3, 0, 0, 4e3]])
    tip = statics.tip_from_pressures(m, p)
    e, beta = statics.equilibrium_from_pressures(m, p)
    np.testing.assert_allclose(
        tip - statics.tip_from_pressures(plain, p), correction.offset(arm.tip_correction, m.l_fold + e, beta)
    )
    np.testing.assert_allclose(statics.pressures_for_tip(m, tip)[0], p, atol=1e-3)
    target = np.array([[0.05, -0.08, 0.70]])
    held = quadrant.holding_pressures(m, target, 0.0)
    np.testing.assert_allclose(statics.tip_from_pressures(m, held), target, atol=1e-7)  # feedforward
    x_home, _ = dynamics.state_holding_tip(m, target)
    np.testing.assert_allclose(dynamics.tip_position(m, x_home), target, atol=1e-7)  # re-homing
    # the lifted model's output matrix is the corrected map's derivative
    x_eq, p_eq, _ = linearization_point(m, np.array([[0.0, 0.0, 0.604]]), target)
    _, _, c_mat = linearize_tick(m, ValveParams(), 0.025, x_eq, p_eq)
    dx = np.zeros(dynamics.NX)
    dx[1] = 1e-6
    slope = (dynamics.tip_position(m, x_eq[0] + dx) - dynamics.tip_position(m, x_eq[0] - dx)) / 2e-6
    np.testing.assert_allclose(c_mat[0][:, 1], slope, rtol=1e-4)
    slope_plain = (
        dynamics.tip_position(plain, x_eq[0] + dx) - dynamics.tip_position(plain, x_eq[0] - dx)
    ) / 2e-6
    assert np.abs(slope - slope_plain).max() > 1e-3  # the correction changes it
    # the Drake diagram's plant and the batch simulator: the same corrected tip
    s = Scenario()
    sc = dc.replace(s, arm=arm, task=dc.replace(s.task, trials=1, trial_duration_s=4.0))
    result = run_trials(build_diagram(sc), sc)
    c = dc.replace(sc.controller, output_resolution_pa=pressure_resolution(sc.valves))
    tl = make_timeline(0.025, sc.camera, c.period_s, c.offset_s, sc.simulation.log_period_s)
    sm = StationModel(m, sc.valves, sc.camera, c, tl, seed=sc.simulation.seed)
    batch = run_batch(sm, sc.task.start_m, sc.task.target_m, 1, 4.0, keep_trials=(1,))
    np.testing.assert_allclose(batch.logs[1].tip[0], result.trials[0].true_tip, atol=1e-9)
    q = result.trials[0].configuration  # the plant's tip output is the corrected map of its configuration
    np.testing.assert_allclose(
        statics.tip_for_config(m, q[:, 0], q[:, 1:3]), result.trials[0].true_tip, atol=1e-9
    )
    offset = correction.offset(arm.tip_correction, q[:, 0], q[:, 1:3])
    assert np.abs(offset).max() > 0.02  # and the offset it adds is centimetres
    assert json.dumps(dc.asdict(arm))  # the fitted arm file carries it


def test_the_compiled_offset_equals_the_numpy_offset():
    """The planner's compiled copy of the correction (``offset_packed`` on
    ``packed``) gives the numpy offset to rounding, for every pair of
    degrees, at bends in every direction, unbent included."""
    l, beta = _configurations(400, seed=5)
    beta[:20] = 0.0
    rng = np.random.default_rng(2)
    for radial in range(correction.MAX_DEGREE + 1):
        for axial in (0, 1, 3, correction.MAX_DEGREE):
            c = TipCorrection(
                radial_degree=radial,
                axial_degree=axial,
                length_center_m=0.4,
                length_scale_m=0.08,
                bend_scale_rad=0.35,
                radial_m=list(rng.normal(0, 0.01, len(correction.terms(radial)) if radial else 0)),
                axial_m=list(rng.normal(0, 0.01, len(correction.terms(axial)) if axial else 0)),
            )
            p = correction.packed(c)
            got = np.array(
                [correction_kernel.offset_packed(p, a, b[0], b[1]) for a, b in zip(l, beta, strict=True)]
            )
            np.testing.assert_allclose(got, correction.offset(c, l, beta), rtol=1e-12, atol=1e-15)


def test_a_fitted_correction_holds_its_offset_at_the_edge_of_the_poses_it_was_fitted_on():
    """Fitted on lengths 0.29–0.5 m and bends up to 0.5 rad, a correction is
    trusted 10 % of that span and of that bend beyond: inside, its offset is
    its polynomial's; outside (a bend of 1.2 rad, a length of 0.7 m), the
    offset at the trusted edge in the same direction, in the numpy map and
    the planner's compiled one alike. A correction without a trusted region
    (an arm file written before it) extrapolates as it did."""
    l, beta = _configurations(3000)
    c = correction.fit_offsets(l, beta, _arc_offset(beta, 0.03), np.ones(len(l), bool), 3, 3)
    lo, hi = c.trusted_length_m
    span = l.max() - l.min()
    assert lo == pytest.approx(l.min() - 0.1 * span) and hi == pytest.approx(l.max() + 0.1 * span)
    theta_max = np.hypot(beta[:, 0], beta[:, 1]).max()
    assert c.trusted_bend_rad == pytest.approx(1.1 * theta_max)
    free = dc.replace(c, trusted_length_m=[], trusted_bend_rad=0.0)
    direction = np.array([np.cos(0.7), np.sin(0.7)])
    inside_l, inside_beta = np.array([0.51]), 0.53 * direction[None]
    np.testing.assert_array_equal(
        correction.offset(c, inside_l, inside_beta), correction.offset(free, inside_l, inside_beta)
    )
    far_l, far_beta = np.array([0.7]), 1.2 * direction[None]
    edge = correction.offset(c, np.array([hi]), c.trusted_bend_rad * direction[None])
    np.testing.assert_allclose(correction.offset(c, far_l, far_beta), edge, rtol=1e-12, atol=1e-15)
    assert np.abs(correction.offset(free, far_l, far_beta) - edge).max() > 1e-4  # it would have extrapolated
    got = correction_kernel.offset_packed(correction.packed(c), 0.7, *far_beta[0])
    np.testing.assert_allclose(got, edge[0], rtol=1e-12, atol=1e-15)
    short = correction.offset(c, np.array([0.1]), inside_beta)
    np.testing.assert_allclose(
        short, correction.offset(c, np.array([lo]), inside_beta), rtol=1e-12, atol=1e-15
    )


def test_the_compiled_eq6_maps_are_the_kinematics_maps():
    """The compiled kernel's eq. 6 forward and inverse maps (``eq6_tip``,
    ``eq6_inverse``) against :mod:`softarm_drake.arm.kinematics`, unbent
    included: the forward to rounding, the inverse to rounding of the
    kinematics' own tips."""
    from softarm_drake.arm import kinematics

    l, beta = _configurations(300, seed=7)
    beta[:10] = 0.0
    tips = kinematics.tip_from_config(l, beta)
    got = np.array([correction_kernel.eq6_tip(a, b[0], b[1]) for a, b in zip(l, beta, strict=True)])
    np.testing.assert_allclose(got, tips, rtol=1e-12, atol=1e-15)
    back = np.array([correction_kernel.eq6_inverse(*t) for t in tips])
    l_ref, beta_ref = kinematics.config_from_tip(tips)
    np.testing.assert_allclose(back[:, 0], l_ref, rtol=1e-12)
    np.testing.assert_allclose(back[:, 1:], beta_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(back[:, 0], l, rtol=1e-9)


def test_the_inverse_map_inverts_a_correction_that_bends_faster_than_eq6():
    """A correction whose radial part grows faster with the bend than eq. 6's
    tip does (the one fitted to the Cosserat rod, which bends 40 % further
    than the model; its coefficients rounded): a fixed point on eq. 6's
    inverse diverges there, Newton's inverse finds every configuration to
    0.1 µm, and a tip no configuration has is no solution (it used to come
    back as a reachable tip with NaN pressures). Bends up to 1.6 times the
    largest the correction was fitted on."""
    from softarm_drake.arm import kinematics

    c = cosserat_rod_correction()
    l, beta = _configurations(500, seed=4, theta_max=0.15)
    tips = correction.tip(c, l, beta)
    q_l, q_beta = kinematics.config_from_tip(tips)  # the fixed point it replaced
    for _ in range(correction_kernel.INVERSE_ITERATIONS):
        with np.errstate(invalid="ignore", over="ignore"):
            q_l, q_beta = kinematics.config_from_tip(tips - correction.offset(c, q_l, q_beta))
    with np.errstate(invalid="ignore"):
        fixed_point_miss = np.linalg.norm(correction.tip(c, q_l, q_beta) - tips, axis=-1)
    assert np.mean(~(fixed_point_miss < 1e-4)) > 0.5  # it fails on most of them
    l2, beta2 = correction.config_for_tip(c, tips)
    assert np.all(np.isfinite(l2))
    assert np.abs(correction.tip(c, l2, beta2) - tips).max() < 1e-7
    m = derive_model(dc.replace(ArmParams(), tip_correction=c))
    r = statics.reachability(m, np.array([[0.0, 0.0, 0.05], tips[0]]))  # 5 cm below the mount: none
    assert r.no_solution[0] and not r.reachable[0]
    assert not r.no_solution[1]
