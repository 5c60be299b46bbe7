"""Planar point kinematics against pinocchio (position, Jacobian) and finite differences."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mjtraj.kinematics import PlanarPoint
from mjtraj.model import load_robot

BIPED = Path(__file__).resolve().parents[1] / "assets" / "planar_biped" / "planar_biped.xml"


@pytest.fixture(scope="module")
def biped():
    return load_robot(BIPED)


@pytest.mark.parametrize("site", ["heel_l", "toe_l", "sole_r", "pelvis"])
def test_position_and_jacobian_equal_pinocchio(biped, site, rng):
    model, data = biped.pin_model, biped.pin_model.createData()
    point = PlanarPoint.from_model(model, biped.frame_id(site))
    for q in rng.uniform(-1, 1, (10, model.nq)):
        p, J = point.derivatives(q, order=1)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        fid = biped.frame_id(site)
        np.testing.assert_allclose(p[0], data.oMf[fid].translation[[0, 2]], atol=1e-13)
        Jp = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[[0, 2]]
        np.testing.assert_allclose(J[0], Jp, atol=1e-13)


def test_higher_derivatives_match_finite_differences(biped, rng):
    point = PlanarPoint.from_model(biped.pin_model, biped.frame_id("toe_r"))
    q = rng.uniform(-1, 1, (1, 9))
    tensors = point.derivatives(q, order=3)
    step = 1e-6
    for order in (2, 3):
        for j in range(9):
            e = np.zeros((1, 9))
            e[0, j] = step
            fd = (point.derivatives(q + e, order - 1)[order - 1] - point.derivatives(q - e, order - 1)[order - 1]) / (
                2 * step
            )
            np.testing.assert_allclose(tensors[order][..., j], fd, atol=1e-8, err_msg=f"order {order}, v {j}")


def test_joint_placements_are_pinocchios_and_follow_q():
    """The shared forward kinematics: every joint's oMi as pinocchio gives it, the same array
    again for the same q, new values for another q."""
    from mjtraj.kinematics import joint_placements

    model = pin.buildSampleModelHumanoid()  # a free flyer and 28 hinges
    data = model.createData()
    rng = np.random.default_rng(3)
    q = np.array([pin.randomConfiguration(model) for _ in range(3)])
    H = joint_placements(model, q)
    for s in range(3):
        pin.forwardKinematics(model, data, q[s])
        for j in range(model.njoints):
            np.testing.assert_allclose(H[s, j], data.oMi[j].homogeneous, atol=1e-14)
    assert joint_placements(model, q.copy()) is H
    q2 = q.copy()
    q2[:, -1] += rng.normal(0, 0.1, 3)
    assert not np.allclose(joint_placements(model, q2), H)
