"""Acceleration -> attitude/thrust converters, attitude control and the mixer (pure numpy, SPEC §9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from herdsim.controllers.attitude import (
    AttitudeMixer,
    allocation_matrix,
    attitude_error,
    attitude_moment,
    collective_thrust,
    mix,
    pd_gains,
)
from herdsim.controllers.converter import (
    GRAVITY,
    accel_to_attitude_thrust,
    euler_to_matrix,
    get_converter,
    limit_tilt,
    matrix_to_euler,
    matrix_to_quat,
    paper_accel_to_attitude_thrust,
    paper_attitude_thrust,
    quat_to_matrix,
)

MASS = 1.325
ROTOR_XY = np.array([[0.13, -0.13], [0.13, 0.13], [-0.13, 0.13], [-0.13, -0.13]])
YAW_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])
K_M = 0.0201


def achieved_acceleration(rot_d: np.ndarray, thrust: np.ndarray, mass: float = MASS) -> np.ndarray:
    """World acceleration with ideal attitude tracking (R = R_d): thrust R_d ẑ / m - g ẑ."""
    return thrust[..., None] * rot_d[..., :, 2] / mass - np.array([0.0, 0.0, GRAVITY])


@pytest.mark.parametrize("name", ["geometric", "paper"])
def test_zero_acceleration_is_level_hover(name):
    rot_d, thrust = get_converter(name)(np.zeros(3), 0.0, MASS)
    np.testing.assert_allclose(rot_d, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(matrix_to_quat(rot_d), [1, 0, 0, 0], atol=1e-15)
    assert thrust == pytest.approx(MASS * GRAVITY, rel=1e-15)


@pytest.mark.parametrize("name", ["geometric", "paper"])
@pytest.mark.parametrize("axis", [0, 1])
def test_horizontal_acceleration_tilts_thrust_toward_it(name, axis):
    acc = np.zeros(3)
    acc[axis] = 2.0
    rot_d, _ = get_converter(name)(acc, 0.0, MASS)
    b3 = rot_d[:, 2]
    assert b3[axis] > 0.15 and abs(b3[1 - axis]) < 1e-12
    roll, pitch, _ = matrix_to_euler(rot_d)
    if axis == 0:  # ENU: positive pitch about +y tilts thrust to +x
        assert pitch == pytest.approx(math.atan(2.0 / GRAVITY), rel=1e-9) and abs(roll) < 1e-12
    else:  # positive roll about +x tilts thrust to -y
        assert roll == pytest.approx(-math.atan(2.0 / GRAVITY), rel=1e-9) and abs(pitch) < 1e-12


@pytest.mark.parametrize("name", ["geometric", "paper"])
def test_ideal_tracking_reproduces_commanded_acceleration(name):
    rng = np.random.default_rng(0)
    acc = rng.normal(0.0, 2.0, (200, 3))
    yaw = rng.uniform(-math.pi, math.pi, 200)
    rot_d, thrust = get_converter(name)(acc, yaw, MASS)
    np.testing.assert_allclose(achieved_acceleration(rot_d, thrust), acc, atol=1e-6)
    np.testing.assert_allclose(rot_d.swapaxes(-1, -2) @ rot_d, np.broadcast_to(np.eye(3), rot_d.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot_d), 1.0, atol=1e-12)
    heading = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)])
    if name == "geometric":  # b2 ⟂ (cos ψ, sin ψ, 0): the body x axis points along the desired heading
        np.testing.assert_allclose(np.einsum("ni,ni->n", rot_d[:, :, 1], heading), 0.0, atol=1e-12)
    assert np.all(np.einsum("ni,ni->n", rot_d[:, :, 0], heading) > 0.0)


@pytest.mark.parametrize("name", ["geometric", "paper"])
def test_batched_equals_looped(name):
    rng = np.random.default_rng(1)
    acc = rng.normal(0.0, 3.0, (4, 5, 3))
    yaw = rng.uniform(-3, 3, (4, 5))
    convert = get_converter(name)
    rot_d, thrust = convert(acc, yaw, MASS, max_tilt=0.5)
    for i in range(4):
        for j in range(5):
            r, t = convert(acc[i, j], yaw[i, j], MASS, max_tilt=0.5)
            np.testing.assert_allclose(rot_d[i, j], r, atol=1e-15)
            np.testing.assert_allclose(thrust[i, j], t, rtol=1e-15)


def test_paper_and_geometric_agree_for_small_tilts():
    rng = np.random.default_rng(2)
    acc = np.column_stack([rng.uniform(-0.1, 0.1, (50, 2)), np.zeros(50)])
    yaw = rng.uniform(-math.pi, math.pi, 50)
    geo, t_geo = accel_to_attitude_thrust(acc, yaw, MASS)
    pap, t_pap = paper_accel_to_attitude_thrust(acc, yaw, MASS)
    # Same thrust direction and magnitude exactly; roll/pitch agree to first order (< 1e-3 rad, < 1 %).
    np.testing.assert_allclose(pap[..., 2], geo[..., 2], atol=1e-14)
    np.testing.assert_allclose(t_pap, t_geo, rtol=1e-14)
    for a, b in zip(matrix_to_euler(geo)[:2], matrix_to_euler(pap)[:2], strict=True):
        assert np.max(np.abs(a - b)) < 1e-3
        assert np.max(np.abs(a - b)) <= 0.01 * np.max(np.abs(a))
    roll, pitch, _ = paper_attitude_thrust(acc[:, 0], acc[:, 1], 0.0, 0.0, MASS)
    np.testing.assert_allclose(pitch, acc[:, 0] / GRAVITY, rtol=1e-3)  # θ ≈ a_x/g, φ ≈ -a_y/g
    np.testing.assert_allclose(roll, -acc[:, 1] / GRAVITY, rtol=1e-3)


def test_tilt_limit_keeps_vertical_and_caps_angle():
    max_tilt = math.radians(30)
    acc = np.array([[20.0, 0.0, 0.0], [3.0, 4.0, 2.0], [1.0, 0.0, 0.0], [0.0, 5.0, -30.0]])
    limited = limit_tilt(acc, GRAVITY, max_tilt)
    np.testing.assert_allclose(limited[:3, 2], acc[:3, 2])  # vertical kept
    assert limited[3, 2] + GRAVITY == pytest.approx(0.05 * GRAVITY)  # never ask for less than 5 % of g up
    np.testing.assert_allclose(limited[2], acc[2])  # inside the limit: untouched
    rot_d, _ = accel_to_attitude_thrust(acc, 0.0, MASS, max_tilt=max_tilt)
    tilt = np.arccos(rot_d[:, 2, 2])
    assert np.all(tilt <= max_tilt + 1e-12)
    assert tilt[0] == pytest.approx(max_tilt, rel=1e-12)
    direction = limited[1, :2] / np.linalg.norm(limited[1, :2])
    np.testing.assert_allclose(direction, [0.6, 0.8])  # scaling keeps the horizontal direction


def test_rotation_helpers_round_trip():
    rng = np.random.default_rng(3)
    roll, pitch, yaw = rng.uniform(-1.2, 1.2, (3, 100))
    rot = euler_to_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(np.column_stack(matrix_to_euler(rot)), np.column_stack([roll, pitch, yaw]),
                               atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(rot)), rot, atol=1e-12)


def test_attitude_error_and_moment():
    rot_d = euler_to_matrix(0.0, 0.0, 0.0)
    rot = euler_to_matrix(0.01, -0.02, 0.03)
    np.testing.assert_allclose(attitude_error(rot_d, rot), [0.01, -0.02, 0.03], atol=1e-3)
    np.testing.assert_allclose(attitude_error(rot, rot), 0.0, atol=1e-16)
    inertia = np.diag([0.0113, 0.0122, 0.0224])
    k_r, k_omega = pd_gains(np.diag(inertia), 20.0, 0.9)
    np.testing.assert_allclose(k_r, np.diag(inertia) * 400.0)
    np.testing.assert_allclose(k_omega, np.diag(inertia) * 36.0)
    omega = np.array([0.3, -0.2, 0.5])
    moment = attitude_moment(rot, rot, omega, inertia, k_r, k_omega)
    np.testing.assert_allclose(moment, -k_omega * omega + np.cross(omega, inertia @ omega), atol=1e-15)
    assert collective_thrust(np.array([0.0, 0.0, 13.0]), rot) == pytest.approx(13.0 * rot[2, 2])


def test_mixer_inverts_allocation():
    alloc = allocation_matrix(ROTOR_XY, YAW_SIGN, K_M)
    inv = np.linalg.inv(alloc)
    assert np.linalg.matrix_rank(alloc) == 4  # diagonal rotors share a yaw sign (SPEC A18): full rank
    wrench = np.array([13.0, 0.05, -0.08, 0.02])
    rotors = mix(wrench, inv, f_max=10.0)
    np.testing.assert_allclose(alloc @ rotors, wrench, atol=1e-12)
    np.testing.assert_allclose(inv[:, 0], 0.25)


def test_mixer_saturation_keeps_thrust_when_yaw_saturates():
    alloc = allocation_matrix(ROTOR_XY, YAW_SIGN, K_M)
    inv = np.linalg.inv(alloc)
    f_max = 6.0
    wrench = np.array([13.0, 0.0, 0.0, 2.0])  # yaw needs far more differential thrust than available
    rotors = mix(wrench, inv, f_max)
    assert rotors.sum() == pytest.approx(13.0, rel=1e-12)
    assert np.all(rotors >= 0.0) and np.all(rotors <= f_max + 1e-12)
    achieved = alloc @ rotors
    assert 0.0 < achieved[3] < 2.0 and achieved[3] == pytest.approx(K_M * (4 * f_max - 13.0), rel=1e-9)
    # Roll/pitch keep priority over yaw: a feasible roll moment is fully delivered.
    rotors = mix(np.array([13.0, 0.2, 0.0, 2.0]), inv, f_max)
    np.testing.assert_allclose((alloc @ rotors)[:3], [13.0, 0.2, 0.0], atol=1e-12)


def test_fused_attitude_mixer_matches_reference():
    rng = np.random.default_rng(4)
    n = 64
    inertia = np.diag([0.0113, 0.0122, 0.0224])
    inertia[0, 2] = inertia[2, 0] = 0.0007  # also a general (non-principal) inertia
    k_r, k_omega = pd_gains(np.diag(inertia), [20.0, 20.0, 8.0], 0.9)
    alloc = allocation_matrix(ROTOR_XY, YAW_SIGN, K_M)
    f_max = 3.0 * MASS * GRAVITY / 4
    fused = AttitudeMixer(n, inertia, k_r, k_omega, alloc, f_max)
    rot_d = euler_to_matrix(*rng.uniform(-0.3, 0.3, (3, n)))
    rot = euler_to_matrix(*rng.uniform(-0.3, 0.3, (3, n)))
    omega = rng.normal(0.0, 1.0, (n, 3))
    thrust = rng.uniform(5.0, 30.0, n)
    out = np.empty((n, 4))
    fused(np.ascontiguousarray(rot_d.swapaxes(1, 2)), rot, omega, thrust, out=out)
    force_des = thrust[:, None] * rot_d[:, :, 2]
    wrench = np.column_stack([collective_thrust(force_des, rot),
                              attitude_moment(rot_d, rot, omega, inertia, k_r, k_omega)])
    np.testing.assert_allclose(fused.wrench(), wrench, atol=1e-12)
    np.testing.assert_allclose(out, mix(wrench, np.linalg.inv(alloc), f_max), atol=1e-12)
    assert np.all(out >= 0.0) and np.all(out <= f_max)


@settings(max_examples=200, deadline=None)
@given(acc=arrays(np.float64, (7, 3), elements=st.floats(-1e6, 1e6, allow_nan=False)),
       yaw=st.floats(-10.0, 10.0), name=st.sampled_from(["geometric", "paper"]),
       limited=st.booleans())
def test_random_accelerations_give_finite_outputs(acc, yaw, name, limited):
    rot_d, thrust = get_converter(name)(acc, yaw, MASS, max_tilt=0.6 if limited else None)
    assert np.all(np.isfinite(rot_d)) and np.all(np.isfinite(thrust)) and np.all(thrust > 0.0)
    quat = matrix_to_quat(rot_d)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(rot_d.swapaxes(-1, -2) @ rot_d, np.broadcast_to(np.eye(3), rot_d.shape), atol=1e-9)
    assert np.all(rot_d[:, 2, 2] > 0.0)  # thrust axis always points up
