"""Inverse dynamics (1) and its derivatives; energy (28) and constraints (2), (25)."""

import copy

import mujoco
import numpy as np
import pytest

from mjtraj import constraints, criteria
from mjtraj.dynamics import inverse_dynamics


def test_rnea_derivatives_match_finite_differences(arm, rng):
    """∂u/∂q, ∂u/∂q̇ and A(q) = ∂u/∂q̈ against central differences (1e-6)."""
    model, data = arm.pin_model, arm.pin_model.createData()
    q, v, a = rng.uniform(-1, 1, (3, 5, 2))
    dyn = inverse_dynamics(model, data, q, v, a)
    step = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = step
        for arg, jac in ((0, dyn.du_dq), (1, dyn.du_dv), (2, dyn.du_da)):
            plus, minus = [q, v, a], [q, v, a]
            plus[arg], minus[arg] = plus[arg] + e, minus[arg] - e
            fd = (inverse_dynamics(model, data, *plus, False).u - inverse_dynamics(model, data, *minus, False).u) / (
                2 * step
            )
            np.testing.assert_allclose(jac[:, :, j], fd, atol=1e-6)


def test_inverse_dynamics_equals_mujoco_inverse(arm, rng):
    """The batched torques equal MuJoCo's mj_inverse sample by sample."""
    q, v, a = rng.uniform(-1, 1, (3, 4, 2))
    u = inverse_dynamics(arm.pin_model, arm.pin_model.createData(), q, v, a, False).u
    d = mujoco.MjData(arm.mj_model)
    for i in range(4):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[i], v[i], a[i]
        mujoco.mj_inverse(arm.mj_model, d)
        np.testing.assert_allclose(u[i], d.qfrc_inverse, atol=1e-10)


def test_damped_joints_in_inverse_dynamics_and_derivatives(arm, rng):
    """With viscous damping b: u = RNEA + b q̇ equals MuJoCo's mj_inverse (whose passive force is
    -b q̇), ∂u/∂q̇ central differences, and the values-only batch equals pinocchio's RNEA + b q̇
    sample by sample to the bit."""
    import pinocchio as pin

    b = np.array([0.3, 0.7])
    model = pin.Model(arm.pin_model)
    model.damping = b
    mj_model = copy.copy(arm.mj_model)
    mj_model.dof_damping[:] = b
    data = model.createData()
    q, v, a = rng.uniform(-1, 1, (3, 6, 2))
    dyn = inverse_dynamics(model, data, q, v, a)
    values = inverse_dynamics(model, data, q, v, a, False).u
    np.testing.assert_allclose(dyn.u, values, atol=1e-12)  # pinocchio's RNEA and its derivatives' τ
    d = mujoco.MjData(mj_model)
    step = 1e-6
    for i in range(6):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[i], v[i], a[i]
        mujoco.mj_inverse(mj_model, d)
        np.testing.assert_allclose(values[i], d.qfrc_inverse, atol=1e-10)
        np.testing.assert_array_equal(values[i], pin.rnea(model, data, q[i], v[i], a[i]) + b * v[i])
    for j in range(2):
        e = np.zeros(2)
        e[j] = step
        fd = (
            inverse_dynamics(model, data, q, v + e, a, False).u - inverse_dynamics(model, data, q, v - e, a, False).u
        ) / (2 * step)
        np.testing.assert_allclose(dyn.du_dv[:, :, j], fd, atol=1e-6)


def test_static_holding_torque_is_gravity(arm):
    """Arm horizontal at rest: u1 = g (m1 l1/2 + m2 (l1 + l2/2)), u2 = g m2 l2/2."""
    u = inverse_dynamics(
        arm.pin_model, arm.pin_model.createData(), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), False
    ).u[0]
    np.testing.assert_allclose(u, [9.81 * (2.0 * 0.125 + 1.5 * 0.375), 9.81 * 1.5 * 0.125], rtol=1e-12)


def test_smoothed_max_is_above_max_by_at_most_half_delta(rng):
    x = rng.uniform(-1, 1, 1000)
    for delta in (0.01, 0.1):
        value, slope = criteria.smooth_max0(x, delta)
        gap = value - np.maximum(x, 0)
        assert np.all(gap >= 0) and gap.max() <= delta / 2 + 1e-15
        step = 1e-7
        fd = (criteria.smooth_max0(x + step, delta)[0] - criteria.smooth_max0(x - step, delta)[0]) / (2 * step)
        np.testing.assert_allclose(slope, fd, atol=1e-6)


def test_energy_density_is_joule_plus_mechanical_power():
    """max(R u²/K² + u θ̇, 0) summed over joints; regeneration is not credited (28)."""
    u = np.array([[10.0, -4.0]])
    v = np.array([[1.0, 3.0]])
    R, K = np.array([1.0, 1.0]), np.array([5.0, 5.0])
    value, _, _ = criteria.energy_density(u, v, R, K, 0.0)
    assert value[0] == pytest.approx((100 / 25 + 10) + max(16 / 25 - 12, 0))


def test_envelope_is_the_diamond_of_25():
    """±u/u_max ± θ̇/θ̇_max ≤ 1: corners feasible, beyond them not."""
    tm, sm = np.array([20.0]), np.array([6.0])
    inside = constraints.envelope(np.array([[10.0]]), np.array([[2.9]]), tm, sm)
    outside = constraints.envelope(np.array([[10.0]]), np.array([[-3.1]]), tm, sm)
    assert inside.max() < 0 < outside.max()
