"""Eq. 6 and the forward / inverse kinematics of frame A."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm_drake.arm import kinematics as k

lengths = st.floats(0.25, 0.55)
angles = st.floats(-1.2, 1.2)


@given(lengths, angles, angles)
@settings(max_examples=300, deadline=None)
def test_config_tip_config_round_trip(l, bx, by):
    beta = np.array([bx, by])
    if np.hypot(bx, by) > 1.5:  # keep theta < pi/2 (tip below the PBA)
        beta *= 1.5 / np.hypot(bx, by)
    tip = k.tip_from_config(l, beta)
    l2, beta2 = k.config_from_tip(tip)
    assert np.isclose(l2, l, rtol=0, atol=1e-12)
    np.testing.assert_allclose(beta2, beta, atol=1e-9)


@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.4, 1.0))
@settings(max_examples=300, deadline=None)
def test_eq6_holds_for_any_tip(x, y, z):
    tip = np.array([x, y, z])
    l = k.pea_length_from_tip(tip)
    assert np.isclose((z - l) ** 2 + x**2 + y**2, l**2, rtol=1e-12)
    l2, beta = k.config_from_tip(tip)
    np.testing.assert_allclose(k.tip_from_config(l2, beta), tip, atol=1e-12)


def test_straight_arm_and_axes():
    tip = np.array([0.0, 0.0, 0.574])
    l, beta = k.config_from_tip(tip)
    assert np.isclose(l, 0.287) and np.allclose(beta, 0)
    mount, pba, end = k.axis_segments(tip)
    np.testing.assert_allclose(mount, 0)
    np.testing.assert_allclose(pba, [0, 0, 0.287])
    np.testing.assert_allclose(end, tip)


def test_bending_toward_positive_x_moves_tip_to_positive_x():
    tip = k.tip_from_config(0.4, np.array([0.3, 0.0]))
    assert tip[0] > 0 and np.isclose(tip[1], 0) and tip[2] < 0.8
    assert np.isclose(np.linalg.norm(tip - [0, 0, 0.4]), 0.4)


def test_points_above_mount_have_no_solution():
    l, beta = k.config_from_tip(np.array([0.1, 0.0, -0.2]))
    assert not np.isfinite(l) and np.all(np.isnan(beta))
