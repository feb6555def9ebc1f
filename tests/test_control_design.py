"""Controller design pieces: metrics, Oustaloup/FOPID, discrete
laws, MPC, tuning."""

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm_drake.analysis.metrics import step_metrics
from softarm_drake.controllers import fractional as fr
from softarm_drake.controllers.lti import discretize, lti_update
from softarm_drake.controllers.mpc import CondensedMpc, reference_first_move, strictly_proper
from softarm_drake.controllers.settings import FopidGains, MpcParams, OustaloupParams
from softarm_drake.controllers.tuning import closed_loop_step, tune

# --- metrics (acceptance 3) -----------------------------------------------------


@pytest.mark.parametrize(
    "sys",
    [
        ct.tf([4.0], [1.0, 1.2, 4.0]),  # underdamped, 37 % overshoot
        ct.tf([1.0], [2.0, 1.0]),  # first order
        ct.tf([6.0], [1.0, 5.0, 6.0]),  # overdamped
        ct.tf([-0.5, 2.0], [1.0, 2.0, 2.0]),  # non-minimum phase: undershoot
    ],
)
def test_step_metrics_match_control_step_info(sys):
    t = np.linspace(0, 30, 30001)
    _, y = ct.step_response(sys, t)
    ours = step_metrics(t, y, ct.dcgain(sys), y0=0.0)
    ref = ct.step_info(sys, T=t)
    assert ours["rise_time_s"] == pytest.approx(ref["RiseTime"], abs=2e-3)
    assert ours["settling_time_s"] == pytest.approx(ref["SettlingTime"], abs=2e-3)
    assert ours["overshoot_percent"] == pytest.approx(ref["Overshoot"], abs=1e-6)


def test_step_metrics_integrals_on_a_known_error():
    t = np.linspace(0, 2, 20001)
    y = 1 - np.exp(-t)  # e = exp(-t)
    m = step_metrics(t, y, 1.0)
    assert m["ISE"] == pytest.approx((1 - np.exp(-4)) / 2, rel=1e-6)
    assert m["IAE"] == pytest.approx(1 - np.exp(-2), rel=1e-6)
    assert m["ITAE"] == pytest.approx(1 - 3 * np.exp(-2), rel=1e-6)
    assert m["rise_time_s"] is None  # y ends at 0.86: it never reaches 90 %


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=200), st.floats(-1e3, 1e3))
def test_itae_is_never_negative(ys, r):
    t = np.arange(len(ys)) * 0.01
    m = step_metrics(t, np.array(ys), r)
    assert m["ITAE"] >= 0 and m["IAE"] >= 0 and m["ISE"] >= 0


def test_step_metrics_say_none_when_undefined_and_reject_bad_time():
    t = np.linspace(0, 1, 11)
    m = step_metrics(t, np.zeros(11), 1.0)  # never moves
    assert m["rise_time_s"] is None and m["settling_time_s"] is None
    with pytest.raises(ValueError, match="increase"):
        step_metrics(t[::-1], np.zeros(11), 1.0)


# --- Oustaloup / FOPID (acceptance 2) ------------------------------------------

FOMCON_ZEROS = [
    -1.368875e-3,
    -4.806381e-3,
    -1.687612e-2,
    -5.925531e-2,
    -0.2080568,
    -0.7305272,
    -2.565021,
    -9.006280,
    -31.62278,
    -111.0336,
    -389.8604,
]
FOMCON_POLES = [
    -2.565021e-3,
    -9.006280e-3,
    -3.162278e-2,
    -0.1110336,
    -0.3898604,
    -1.368875,
    -4.806381,
    -16.87612,
    -59.25531,
    -208.0568,
    -730.5272,
]


def test_oustaloup_matches_fomcon():
    z, p, k = fr.oustaloup_zpk(0.5, OustaloupParams(1e-3, 1e3, 5))
    np.testing.assert_allclose(np.sort(z)[::-1], FOMCON_ZEROS, rtol=1e-6)
    np.testing.assert_allclose(np.sort(p)[::-1], FOMCON_POLES, rtol=1e-6)
    assert k == pytest.approx(31.6228, rel=1e-6)


def test_oustaloup_magnitude_within_half_a_db_of_the_ideal_operator():
    g = fr.oustaloup_ss(0.5)
    w = np.logspace(-2, 2, 400)
    mag_db = 20 * np.log10(np.abs(np.squeeze(g(1j * w))))
    assert np.max(np.abs(mag_db - 10 * np.log10(w))) < 0.5
    assert abs(g(1j)) == pytest.approx(1.0, abs=1e-3)
    assert np.degrees(np.angle(np.squeeze(g(1j)))) == pytest.approx(45.0, abs=0.5)
    # the cascade and the polynomial form are the same filter
    np.testing.assert_allclose(np.squeeze(g(1j * w)), fr.oustaloup_tf(0.5)(1j * w), rtol=1e-6)


def test_the_array_realisation_is_python_controls_block_algebra():
    """The FOPID is built on arrays for speed (the tuner builds ~1,700); the
    reference is the same cascade and sum built with python-control's own
    ``series`` / ``parallel``: the same matrices, state for state."""
    import control as ct

    def reference(g, band):
        def oust(alpha):
            if alpha == 0:
                return ct.ss([], [], [], [[1.0]])
            zeros, poles, gain = fr.oustaloup_zpk(alpha, band)
            sys = ct.ss([], [], [], [[gain]])
            for z, p in zip(zeros, poles, strict=True):
                sys = ct.series(sys, ct.ss([[p]], [[1.0]], [[p - z]], [[1.0]]))
            return sys

        sys = ct.ss([], [], [], [[g.kp]])
        if g.ki:
            sys = ct.parallel(
                sys, g.ki * ct.series(oust(1.0 - g.lam), ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]]))
            )
        if g.kd:
            sys = ct.parallel(sys, g.kd * oust(g.mu))
        return sys

    for g, band in (
        (FopidGains(kp=50, ki=100, kd=0.5, lam=0.8, mu=0.5), OustaloupParams()),
        (FopidGains(kp=2.0, ki=0.0, kd=1.5, lam=1.0, mu=0.3), OustaloupParams(1e-2, 1e2, 3)),
        (FopidGains(kp=1.0, ki=3.0, kd=0.0, lam=1.0, mu=0.0), OustaloupParams()),
        (FopidGains(kp=0.7, ki=0.2, kd=0.1, lam=1.6, mu=0.9), OustaloupParams(1e-3, 1e3, 5)),
    ):
        ours, ref = fr.fopid_ss(g, band), reference(g, band)
        for name in ("A", "B", "C", "D"):
            np.testing.assert_array_equal(getattr(ours, name), getattr(ref, name), err_msg=f"{name} of {g}")


def test_fopid_follows_the_fractional_operator_in_band():
    g = FopidGains(kp=50, ki=100, kd=0.5, lam=0.8, mu=0.5)
    c = fr.fopid_ss(g)
    w = np.logspace(-1, 2, 30)
    ideal = g.kp + g.ki / (1j * w) ** g.lam + g.kd * (1j * w) ** g.mu
    np.testing.assert_allclose(np.abs(np.squeeze(c(1j * w))), np.abs(ideal), rtol=0.01)
    # the integral is a true integrator: infinite DC gain, zero steady-state error
    assert abs(np.squeeze(c(1j * 1e-9))) > 1e9


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(alpha=1.5), "alpha"),
        (dict(band=OustaloupParams(10, 1, 5)), "band"),
        (dict(band=OustaloupParams(1e-3, 1e3, 0)), "order"),
    ],
)
def test_oustaloup_rejects_bad_settings(bad, match):
    with pytest.raises(ValueError, match=match):
        fr.oustaloup_zpk(bad.get("alpha", 0.5), bad.get("band", OustaloupParams()))


# --- discrete laws ---------------------------------------------------------------


def test_tustin_pid_tracks_the_continuous_loop():
    plant = ct.tf([2.0], [0.5, 1.0])
    c = fr.pid_tf(1.5, 2.0, 0.1, 20.0)
    t = np.arange(0, 5, 1e-3)
    _, y_c = ct.step_response(ct.feedback(c * plant, 1), t)
    law = discretize(ct.ss(c), 1e-3)
    cd = ct.ss(law.a, law.b, law.c.reshape(1, -1), [[law.d]], 1e-3)
    _, y_d, _, _ = closed_loop_step(ct.sample_system(ct.ss(plant), 1e-3), cd, 1.0, 5.0 - 1e-3)
    assert np.max(np.abs(y_d - y_c)) < 0.01


def test_conditional_integration_freezes_the_state_in_saturation():
    law = discretize(ct.ss(fr.pid_tf(1.0, 10.0, 0.0, 1.0)), 0.01)
    x = np.zeros(law.n)
    for _ in range(100):  # a large error into a low limit
        u, x = lti_update(law, x, 5.0, 0.0, 1.0)
    assert u == 1.0
    assert np.allclose(x, 0.0)  # no wind-up
    u, x2 = lti_update(law, x, -0.1, -1.0, 1.0)  # inside the range: integrates at once
    assert u < 1.0 and not np.allclose(x2, 0.0)


# --- MPC (acceptance 4) ---------------------------------------------------------


def _random_problem(seed):
    rng = np.random.default_rng(seed)
    sys = ct.drss(3, 1, 1)
    sys = ct.ss(sys.A * 0.95, sys.B, sys.C, 0 * sys.D, True)
    params = MpcParams(
        prediction_horizon=10,
        control_horizon=2,
        output_weight=float(rng.uniform(0.5, 5)),
        move_weight=float(rng.uniform(0.01, 1)),
        u_min=-1.0,
        u_max=float(rng.uniform(0.2, 2)),
        du_max=float(rng.uniform(0.05, 1)),
    )
    x = rng.normal(size=3)
    return sys, params, x, rng.uniform(-0.5, 0.5, 1), rng.uniform(-5, 5, 1), rng.normal(0, 0.1, 1)


@pytest.mark.parametrize("seed", range(6))
def test_mpc_first_move_matches_an_independent_qp(seed):
    np.random.seed(seed)  # noqa: NPY002 (control.drss draws from the global generator)
    sys, params, x, u_prev, r, d = _random_problem(seed)
    mpc = CondensedMpc(sys.A, sys.B, sys.C, params)
    du = mpc.solve(x, u_prev, r, d)[:1]
    ref = reference_first_move(sys.A, sys.B, sys.C, params, x, u_prev, r, d)
    assert mpc.last_status == "solved"
    np.testing.assert_allclose(du, ref, atol=1e-4 * max(1.0, params.du_max))


def test_mpc_closed_loop_respects_its_constraints_and_removes_an_offset():
    a, b, c = np.array([[0.9, 0.2], [0.0, 0.8]]), np.array([[0.0], [0.5]]), np.array([[1.0, 0.0]])
    params = MpcParams(output_weight=1.0, move_weight=0.01, u_min=0.0, u_max=1.5, du_max=0.1)
    mpc = CondensedMpc(a, b, c, params)
    x_true, x_hat, u = np.zeros(2), np.zeros(2), np.zeros(1)
    us = []
    for _ in range(300):
        y = c @ x_true + 0.3  # an unmodelled output offset
        du = mpc.solve(x_hat, u, np.array([2.0]), y - c @ x_hat)
        u_new = np.clip(u + du[:1], 0.0, 1.5)
        assert abs(u_new - u)[0] <= 0.1 + 1e-7 and 0 - 1e-9 <= u_new[0] <= 1.5 + 1e-9
        u = u_new
        us.append(u[0])
        x_true = a @ x_true + b @ u
        x_hat = a @ x_hat + b @ u
    assert abs((c @ x_true)[0] + 0.3 - 2.0) < 1e-4  # offset-free
    assert max(us) <= 1.5 + 1e-9


def test_strictly_proper_keeps_the_measured_output():
    a, b, c, d = np.array([[0.5]]), np.array([[1.0]]), np.array([[2.0]]), np.array([[3.0]])
    a2, b2, c2 = strictly_proper(a, b, c, d)
    xi = np.array([0.7, 0.4])  # x and u_{k-1}
    assert (c2 @ xi)[0] == pytest.approx(2.0 * 0.7 + 3.0 * 0.4)
    assert np.allclose(a2 @ xi + b2 @ [1.0], [0.5 * 0.7 + 1.0, 1.0])


def test_mpc_rejects_bad_settings():
    with pytest.raises(ValueError, match="control_horizon"):
        CondensedMpc(
            np.eye(1), np.ones((1, 1)), np.ones((1, 1)), MpcParams(prediction_horizon=2, control_horizon=3)
        )
    with pytest.raises(ValueError, match="u_min < u_max"):
        CondensedMpc(np.eye(1), np.ones((1, 1)), np.ones((1, 1)), MpcParams(u_min=1.0, u_max=0.0))


# --- tuning ----------------------------------------------------------------------


@pytest.mark.parametrize("criterion", ["ISE", "IAE", "ITAE"])
@pytest.mark.slow
def test_tuning_improves_the_criterion_within_the_actuator_range(criterion):
    plant = ct.tf([2.0], [1.0, 3.0, 2.0])
    res = tune("pid", plant, dt=0.01, reference=1.0, duration_s=6.0, criterion=criterion, u_limit=5.0)
    start = tune(
        "pid",
        plant,
        dt=0.01,
        reference=1.0,
        duration_s=6.0,
        criterion=criterion,
        u_limit=5.0,
        max_evaluations=1,
    )
    assert res.cost < start.cost
    assert res.metrics["settling_time_s"] is not None


def test_an_mpc_run_repeated_in_one_process_gives_identical_commands():
    """The solver's warm start lives in the controller's Context: the same
    MpcController run again on a fresh context, after a run of its own,
    commands exactly the same (without it, the OSQP workspace carries the
    first run's last iterate into the second, and the commands differ in
    their last digits)."""
    from softarm_drake.controllers.mpc import MpcController

    a = np.array([[0.9, 0.1], [0.0, 0.8]])
    b = np.array([[0.0], [0.5]])
    c = np.array([[1.0, 0.0]])
    ctrl = MpcController(a=a, b=b, c=c, dt=0.01, params=MpcParams())

    def run():
        ctx = ctrl.CreateDefaultContext()
        x, out = np.zeros(2), []
        for k in range(60):
            ctrl.GetInputPort("reference").FixValue(ctx, [1.0 if (k // 15) % 2 == 0 else -0.5])
            ctrl.GetInputPort("measurement").FixValue(ctx, c @ x)
            ctx.SetDiscreteState(ctrl.EvalUniquePeriodicDiscreteUpdate(ctx))
            u = ctrl.GetOutputPort("command").Eval(ctx).copy()
            x = a @ x + b @ u
            out.append(u)
        return np.array(out)

    first, again = run(), run()
    assert np.ptp(first) > 0.5  # it moved
    assert np.array_equal(first, again)
