"""Inverse geometric models (19): the arm (both branches), the planar leg, their derivatives (21)-(22)."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mjtraj.errors import OutOfDomainError
from mjtraj.ik import PlanarTwoLink
from mjtraj.ik.planar_leg import PlanarLeg
from mjtraj.model import load_robot
from mjtraj.phases.line_path import planar_chain


@pytest.mark.parametrize("elbow", [1, -1])
def test_inverse_then_forward_returns_the_point(elbow, rng):
    """FK(IK(p)) = p on both branches; θ2 has the branch's sign."""
    chain = PlanarTwoLink(0.25, 0.25, elbow)
    r = rng.uniform(0.05, 0.49, 50)
    phi = rng.uniform(-np.pi, np.pi, 50)
    p = np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    q = chain.inverse(p)
    np.testing.assert_allclose(chain.forward(q), p, atol=1e-12)
    assert np.all(np.sign(q[:, 1]) == elbow)


def test_chain_matches_pinocchio_site_placement(arm, rng):
    """The analytic chain's end point is the tip site's (x, z) in pinocchio (independent source)."""
    chain = planar_chain(arm, "tip", 1)
    data = arm.pin_model.createData()
    for q in rng.uniform(-1.5, 1.5, (20, 2)):
        pin.framesForwardKinematics(arm.pin_model, data, q)
        tip = data.oMf[arm.frame_id("tip")].translation
        np.testing.assert_allclose(chain.forward(q[None])[0], tip[[0, 2]], atol=1e-14)


def test_derivative_tensors_match_finite_differences(rng):
    """∂p/∂θ, ∂²p/∂θ², ∂³p/∂θ³ against central differences of the order below."""
    chain = PlanarTwoLink(0.3, 0.2)
    q = rng.uniform(-1, 1, (1, 2))
    tensors = chain.derivatives(q, order=3)
    step = 1e-6
    for order in range(1, 4):
        for j in range(2):
            e = np.zeros((1, 2))
            e[0, j] = step
            fd = (chain.derivatives(q + e, order - 1)[order - 1] - chain.derivatives(q - e, order - 1)[order - 1]) / (
                2 * step
            )
            np.testing.assert_allclose(tensors[order][..., j], fd, atol=1e-8)


def test_joint_motion_and_its_jacobians_match_finite_differences(arm_path, rng):
    """q̇ = h1 ż, q̈ = h1 z̈ + h2[ż, ż]; and d(q, q̇, q̈)/d(z, ż, z̈) against central differences."""
    z, zd, zdd = np.array([[0.05]]), np.array([[0.7]]), np.array([[-3.0]])

    def motion(z, zd, zdd):
        return arm_path.task_motion(z, zd, zdd)

    m = motion(z, zd, zdd)
    step = 1e-6
    # q̇ and q̈ are the time derivatives of q(z(t)) for z(t) = z + ż t + z̈ t²/2
    qp = motion(z + zd * step + 0.5 * zdd * step**2, zd, zdd).q
    qm = motion(z - zd * step + 0.5 * zdd * step**2, zd, zdd).q
    np.testing.assert_allclose((qp - qm) / (2 * step), m.qd, atol=1e-8)
    np.testing.assert_allclose((qp - 2 * m.q + qm) / step**2, m.qdd, atol=1e-3)
    for name, dz in (("z", (step, 0, 0)), ("zd", (0, step, 0)), ("zdd", (0, 0, step))):
        plus = motion(z + dz[0], zd + dz[1], zdd + dz[2])
        minus = motion(z - dz[0], zd - dz[1], zdd - dz[2])
        fd = [(getattr(plus, k) - getattr(minus, k)) / (2 * step) for k in ("q", "qd", "qdd")]
        expect = {
            "z": (m.dq_dz, m.dqd_dz, m.dqdd_dz),
            "zd": (0 * m.dq_dz, m.dq_dz, m.dqdd_dzd),
            "zdd": (0 * m.dq_dz, 0 * m.dq_dz, m.dq_dz),
        }[name]
        for k in range(3):
            np.testing.assert_allclose(expect[k][..., 0], fd[k], atol=2e-6, err_msg=f"d{('q', 'qd', 'qdd')[k]}/d{name}")


def test_out_of_reach_raises():
    with pytest.raises(OutOfDomainError):
        PlanarTwoLink(0.25, 0.25).inverse(np.array([[0.6, 0.0]]))


def test_path_boundary_is_reachable_and_inside_the_joint_limits(arm_path, arm):
    """The task's rest states exist (30) and respect (2)."""
    for q in (arm_path.q_start, arm_path.q_end):
        assert np.all(q >= arm.q_lower) and np.all(q <= arm.q_upper)
    assert arm_path.z_max == pytest.approx(np.sqrt(0.25 - 0.363**2))


BIPED = Path(__file__).resolve().parents[1] / "robots" / "planar_biped.toml"


def _biped_leg_state(robot, q, side):
    """Hip (x, z), ankle (x, z) and foot pitch of one leg from pinocchio's kinematics."""
    data = robot.pin_model.createData()
    pin.forwardKinematics(robot.pin_model, data, q)
    ankle = data.oMi[robot.pin_model.getJointId(f"ankle_{side}")]
    hip = data.oMi[robot.pin_model.getJointId(f"hip_{side}")]
    R = ankle.rotation
    return hip.translation[[0, 2]], ankle.translation[[0, 2]], np.arctan2(R[2, 0], R[0, 0])


def test_planar_leg_round_trip_against_pinocchio(rng):
    """Angles → pinocchio FK → PlanarLeg.inverse returns the angles (knee bent backwards)."""
    robot = load_robot(BIPED)
    leg = PlanarLeg(0.3, 0.3)
    for _ in range(20):
        q = np.zeros(9)
        q[:3] = rng.uniform(-0.3, 0.3, 3)
        q[3:6] = [rng.uniform(-0.8, 1.5), rng.uniform(-2.0, -0.1), rng.uniform(-0.7, 0.7)]
        hip, ankle, psi = _biped_leg_state(robot, q, "l")
        p_fwd, psi_fwd = leg.forward(np.array([q[2]]), q[None, 3:6])
        np.testing.assert_allclose(p_fwd[0], ankle - hip, atol=1e-12)
        assert np.angle(np.exp(1j * (psi_fwd[0] - psi))) == pytest.approx(0.0, abs=1e-12)
        back = leg.inverse((ankle - hip)[None], np.array([q[2]]), np.array([q[2] + q[3:6].sum()]))[0]
        np.testing.assert_allclose(back, q[3:6], atol=1e-10)


def test_planar_leg_motion_jacobians_match_finite_differences(rng):
    """Pelvis (x, z, θ) and swing ankle (x, z, ψ) as task coordinates: d(q, q̇, q̈)/d(z, ż, z̈)."""
    leg = PlanarLeg(0.3, 0.3)
    Y = np.array([[-1.0, 0, 0, 1, 0, 0], [0, -1.0, 0, 0, 1, 0]])
    y0 = np.zeros(2)
    z = np.array([[0.02, 0.60, 0.05, 0.15, 0.08, 0.1]])
    zd, zdd = rng.uniform(-1, 1, (1, 6)), rng.uniform(-3, 3, (1, 6))

    def motion(z, zd, zdd):
        return leg.motion(z, zd, zdd, y0, Y, pitch_row=2, foot_pitch_row=5)

    m = motion(z, zd, zdd)
    step = 1e-6
    for j in range(6):
        e = np.zeros((1, 6))
        e[0, j] = step
        for which, (a, b, c) in {"z": (e, 0 * e, 0 * e), "zd": (0 * e, e, 0 * e), "zdd": (0 * e, 0 * e, e)}.items():
            plus, minus = motion(z + a, zd + b, zdd + c), motion(z - a, zd - b, zdd - c)
            fd = [(getattr(plus, k) - getattr(minus, k))[0] / (2 * step) for k in ("q", "qd", "qdd")]
            expect = {
                "z": (m.dq_dz, m.dqd_dz, m.dqdd_dz),
                "zd": (0 * m.dq_dz, m.dq_dz, m.dqdd_dzd),
                "zdd": (0 * m.dq_dz, 0 * m.dq_dz, m.dq_dz),
            }[which]
            for k in range(3):
                np.testing.assert_allclose(expect[k][0, :, j], fd[k], atol=2e-6, err_msg=f"{k} / d{which}[{j}]")
