"""PID + ILC law: quadrant rule, signs, clamp, anti-windup, faults,
sigma-delta output, and the learning theory (lifted norms)."""

import dataclasses as dc

import numpy as np
import pytest

from softarm_drake.arm.params import ArmParams, derive_model
from softarm_drake.controllers import lifted_model, quadrant
from softarm_drake.controllers import output_stage as stage
from softarm_drake.controllers import pid_ilc_law as law
from softarm_drake.valves.proportional import ValveParams

P = law.PidIlcParams()
TARGET = np.array([0.1, 0.11, 0.67])


def step(params, s, meas, t, valid=True, target=TARGET, n=150, stamp=None):
    records = np.full((1, n, 6), np.nan)
    memory = np.zeros((1, n, 3))
    s, records = law.control_update(
        params, s, records, memory, meas, valid, t if stamp is None else stamp, target, t
    )
    return s, records


@pytest.mark.parametrize(
    "target, channels",
    [
        ([1, 1, 0.7], [2, 1, 0]),
        ([-1, 1, 0.7], [4, 1, 0]),
        ([-1, -1, 0.7], [4, 3, 0]),
        ([1, -1, 0.7], [2, 3, 0]),
    ],
)
def test_quadrant_rule(target, channels):
    """``docs/model.md`` table: Q1 B2/B1, Q2 B4/B1, Q3 B4/B3, Q4 B2/B3; pea drives z."""
    assert quadrant.axis_channels(np.array(target)).tolist() == channels


def test_first_output_is_the_paper_increment_from_zero():
    c = dc.replace(P, output_resolution_pa=0.0)
    s = stage.FeedbackState.initial(1)
    meas = np.array([0.0, 0.0, 0.604])
    s, _ = step(c, s, meas, 0.05)
    eps = -(meas - TARGET)  # all three axes use "pressure increases the coordinate"
    np.testing.assert_allclose(s.fb[0], np.array(c.kp) * eps + np.array(c.ki) * eps * c.period_s)
    cmd = s.command[0]
    assert cmd[0] > 0 and cmd[2] > 0 and cmd[1] > 0 and cmd[3] == 0 and cmd[4] == 0


def test_sign_follows_the_actuator_direction():
    c = dc.replace(P, output_resolution_pa=0.0)
    target = np.array([-0.1, -0.1, 0.67])  # B4 drives x, B3 drives y
    s = stage.FeedbackState.initial(1)
    s, _ = step(c, s, np.array([0.0, 0.0, 0.67]), 0.05, target=target)
    assert s.command[0, 4] > 0 and s.command[0, 3] > 0  # more pressure moves the tip toward -x, -y
    assert s.command[0, 2] == 0 and s.command[0, 1] == 0


def test_clamp_and_anti_windup():
    c = dc.replace(P, output_resolution_pa=0.0, kp=[1e6, 1e6, 1e6], ki=[1e5] * 3)
    s = stage.FeedbackState.initial(1)
    for k in range(10):
        s, _ = step(c, s, np.array([0.0, 0.0, 0.60]), 0.05 + 0.2 * k)
    assert np.all(s.command[0] <= 25e3) and s.command[0, 0] == 25e3
    assert np.all(s.fb[0] <= 25e3 + 1e-9)  # back-calculated, not wound up
    s, _ = step(c, s, np.array([0.2, 0.2, 0.75]), 2.05)  # overshoot: must drop at once
    assert s.command[0, 0] < 25e3


def test_camera_timeout_vents_and_latches():
    s = stage.FeedbackState.initial(1)
    s, _ = step(P, s, np.array([0.0, 0.0, 0.6]), 0.05, stamp=0.0)
    assert s.command[0].sum() > 0
    for t in (0.25, 0.45, 0.65, 0.85):
        s, _ = step(P, s, np.full(3, np.nan), t, valid=False, stamp=0.0)
        assert s.vented[0] == 0
    s, _ = step(P, s, np.full(3, np.nan), 1.05, valid=False, stamp=0.0)
    assert s.vented[0] == 1 and s.reason[0] == stage.REASON_CAMERA_TIMEOUT
    assert np.all(s.command[0] == 0)
    s, _ = step(P, s, np.array([0.0, 0.0, 0.6]), 1.25)  # a good frame does not un-vent
    assert np.all(s.command[0] == 0)


@pytest.mark.parametrize(
    "meas, reason",
    [([np.nan, 0, 0.6], stage.REASON_BAD_MEASUREMENT), ([5.0, 0, 0.6], stage.REASON_BAD_MEASUREMENT)],
)
def test_bad_measurements_vent(meas, reason):
    s = stage.FeedbackState.initial(1)
    s, _ = step(P, s, np.array(meas), 0.05)
    assert s.vented[0] == 1 and s.reason[0] == reason and np.all(s.command[0] == 0)


def test_non_finite_target_vents():
    s = stage.FeedbackState.initial(1)
    s, _ = step(P, s, np.array([0.0, 0.0, 0.6]), 0.05, target=np.array([np.nan, 0, 0.6]))
    assert s.vented[0] == 1 and s.reason[0] == stage.REASON_BAD_TARGET


def test_sigma_delta_output_keeps_the_mean_on_the_dac_grid():
    res = 218.5
    c = dc.replace(P, output_resolution_pa=res, kp=[0, 0, 0], kd=[0, 0, 0])
    s = stage.FeedbackState.initial(1)
    s.fb[:] = [7100.0, 6000.0, 7250.0]
    outs = []
    for k in range(400):
        s, _ = step(c, s, TARGET, 0.05 + 0.2 * k)
        outs.append(s.command[0, 0])
    outs = np.array(outs)
    assert np.allclose(outs / res, np.round(outs / res))
    assert abs(outs.mean() - 7250.0) < res / 100


# --- learning ---------------------------------------------------------------
MODEL = derive_model(ArmParams())
START = np.array([[0.0, 0.0, 0.604]])


@pytest.fixture(scope="module")
def design():
    return lifted_model.design(MODEL, ValveParams(), P, 0.025, START, TARGET[None], 60)


def test_lifted_model_is_causal(design):
    t = design.lifted[0]
    assert np.allclose(t[:3, :], 0)  # the first frame precedes any command
    assert np.allclose(np.triu(t, 1), 0)  # no effect before the cause
    assert np.abs(t[3:6, 0:3]).max() > 0


def test_norm_optimal_operator_contracts(design):
    """Trial-to-trial operator (I - γ K H): symmetric, eigenvalues in (0, 1),
    2-norm < 1 -> monotone contraction (not just a spectral radius)."""
    assert 0 < design.contraction[0] < 1


def test_monotone_convergence_on_the_nominal_model(design):
    """On the lifted linear model e = e0 + T ff the Q-filtered learning update
    is the affine map ff -> M ff + c with M = Q (I - γ K H): the distance to its
    fixed point shrinks by at least the reported contraction ‖M‖₂ every
    trial, and the error falls to a fraction of the first. e0 is an error
    some feedforward within [0, P_limit] cancels (so the clip stays inactive)."""
    t = design.lifted[0]
    n = t.shape[0]
    k = np.arange(n // 3)
    wanted = np.tile(design.u_ref[0], n // 3).reshape(-1, 3)
    wanted += 3e3 * np.exp(-k / 8.0)[:, None] * np.array([1.0, 0.8, 1.2])
    e0 = -t @ wanted.reshape(-1)
    op = lifted_model.learning_operator(design, design.lifted)[0]
    prior = np.tile(design.u_ref[0], n // 3)
    offset = lifted_model.lifted_q(design.q, n // 3) @ (
        design.gain * design.inverse[0] @ (-design.we * t.T @ e0 + design.wr * prior)
    )
    fixed = np.linalg.solve(np.eye(n) - op, offset)
    mem = prior.reshape(1, -1, 3).copy()
    records = np.zeros((1, n // 3, 6))
    dists, e_norms = [], []
    for trial in range(20):
        e = e0 + t @ mem.reshape(-1)
        records[0, :, 0:3] = e.reshape(-1, 3)
        dists.append(np.linalg.norm(mem.reshape(-1) - fixed))
        e_norms.append(np.linalg.norm(e[3:]))
        mem = law.learning_update(P, records, mem, design, TARGET[None], np.array([trial + 1]))
    ratios = np.array(dists[1:]) / np.array(dists[:-1])
    assert np.all(ratios <= design.contraction[0] + 1e-9)
    assert design.contraction[0] < 1
    assert e_norms[-1] < 0.2 * e_norms[0]


def test_spectral_radius_below_one_does_not_prove_monotone_convergence():
    """The ``docs/planning.md`` anchor: P-type ILC on a first-order plant, spectral radius
    0.5, still blows up before converging; the lifted 2-norm says so."""
    n, a, b = 60, 0.9, 1.0
    markov = b * a ** np.arange(n)
    t = np.zeros((n, n))
    for i in range(n):
        t[i, : i + 1] = markov[i::-1]
    op = np.eye(n) - 0.5 * t  # gamma = 0.5, diagonal 1 - 0.5 = 0.5
    assert max(abs(np.linalg.eigvals(op))) == pytest.approx(0.5)
    assert np.linalg.norm(op, 2) > 1
    e = np.ones(n)
    peak = max(np.linalg.norm(np.linalg.matrix_power(op, k) @ e) for k in range(1, 30))
    assert peak > 1e3 * np.linalg.norm(e)


def test_paper_law_adds_the_clamped_previous_output_every_step():
    c = dc.replace(P, output_resolution_pa=0.0, kp=[0, 0, 0], kd=[0, 0, 0])
    c = dc.replace(c, ilc=dc.replace(c.ilc, law="paper", paper_set_pa=[100.0] * 3))
    s = stage.FeedbackState.initial(1)
    records = np.full((1, 10, 6), np.nan)
    memory = np.full((1, 10, 3), 5e3)  # previous trial's outputs
    for k in range(3):  # three fresh frames
        s, records = law.control_update(c, s, records, memory, TARGET, True, 0.2 * k, TARGET, 0.05 + 0.2 * k)
    np.testing.assert_allclose(s.fb[0], [300.0] * 3)  # min(5 kPa, P_set) per step
    new = law.learning_update(c, records, memory)
    np.testing.assert_allclose(new[0, :3], records[0, :3, 3:6])


def test_a_repeated_frame_counts_as_no_frame():
    """The paper's law accumulates its increment: a frame taken twice would
    double that step. A frame whose capture time is not later than the last
    one used (a repeat, or an older one) is no frame: the output holds, and
    the timeout vents if no fresh frame comes."""
    c = dc.replace(P, output_resolution_pa=0.0, kd=[0, 0, 0])
    s = law.FeedbackState.initial(1)
    meas = np.array([0.05, 0.05, 0.62])
    s, _ = step(c, s, meas, 0.05, stamp=0.0)
    once = (s.fb.copy(), s.command.copy())
    s, _ = step(c, s, meas, 0.25, stamp=0.0)  # the same frame again
    np.testing.assert_array_equal(s.fb, once[0])
    np.testing.assert_array_equal(s.command, once[1])
    s, _ = step(c, s, meas, 0.45, stamp=-0.2)  # an older one
    np.testing.assert_array_equal(s.fb, once[0])
    for t in (0.65, 0.85, 1.05):  # repeats only: no fresh frame within the timeout
        s, _ = step(c, s, meas, t, stamp=0.0)
    assert s.vented[0] == 1 and s.reason[0] == stage.REASON_CAMERA_TIMEOUT
    assert np.all(s.command[0] == 0)
    fresh = law.FeedbackState.initial(1)
    fresh, _ = step(c, fresh, meas, 0.05, stamp=0.0)
    fresh, _ = step(c, fresh, meas, 0.25, stamp=0.2)  # a fresh frame: the increment again
    np.testing.assert_allclose(fresh.fb, 2 * once[0])
