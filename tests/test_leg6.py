"""The humanoid's closed-form 6-DoF leg inverse model against MuJoCo's forward kinematics."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjtraj.ik.leg6 import Leg6
from mjtraj.model import load_robot

JOINTS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
LEGS = {"l": Leg6(0.3, 0.3, (0.0, 0.07, 0.0)), "r": Leg6(0.3, 0.3, (0.0, -0.07, 0.0))}


@pytest.fixture(scope="module")
def humanoid():
    return load_robot(Path(__file__).resolve().parents[1] / "robots" / "humanoid.toml")


def _random_pose(m, d, rng):
    """A random pelvis pose and leg angles within the joint ranges (knee bent 0.2 rad at least: inside ε)."""
    d.qpos[:] = m.key("stand").qpos
    quat = rng.normal(size=4)
    d.qpos[0:3], d.qpos[3:7] = rng.uniform(-1, 1, 3), quat / np.linalg.norm(quat)
    for side in "lr":
        for name in JOINTS:
            j = m.joint(f"{name}_{side}").id
            lo, hi = m.jnt_range[j]
            d.qpos[m.jnt_qposadr[j]] = rng.uniform(max(lo, 0.2) if name == "knee" else lo, hi)
    mujoco.mj_kinematics(m, d)


def _leg(m, d, side):
    pelvis, foot = m.body("pelvis").id, m.body(f"foot_{side}").id
    q = np.array([d.qpos[m.jnt_qposadr[m.joint(f"{n}_{side}").id]] for n in JOINTS])
    return (
        d.xpos[pelvis][None],
        d.xmat[pelvis].reshape(1, 3, 3),
        d.site(f"ankle_{side}").xpos[None],
        d.xmat[foot].reshape(1, 3, 3),
        q,
    )


def test_forward_model_is_mujocos(humanoid, rng):
    m, d = humanoid.mj_model, mujoco.MjData(humanoid.mj_model)
    for _ in range(50):
        _random_pose(m, d, rng)
        for side in "lr":
            p, R, ankle, R_foot, q = _leg(m, d, side)
            a, Rf = LEGS[side].forward(p, R, q[None])
            np.testing.assert_allclose(a, ankle, atol=1e-12)
            np.testing.assert_allclose(Rf, R_foot, atol=1e-12)


def test_inverse_round_trip_on_mujocos_kinematics(humanoid, rng):
    """Random postures within the joint ranges whose hip is above the ankle seen from the foot
    (r_z > 0: every posture a walking leg takes): the angles come back to 1e-9 rad."""
    m, d = humanoid.mj_model, mujoco.MjData(humanoid.mj_model)
    checked = 0
    while checked < 200:
        _random_pose(m, d, rng)
        for side in "lr":
            p, R, ankle, R_foot, q = _leg(m, d, side)
            leg = LEGS[side]
            if leg.hip_from_ankle(p, R, ankle, R_foot)[0, 2] <= 0.02:
                continue
            assert leg.margin(p, R, ankle, R_foot)[0] < 0
            np.testing.assert_allclose(leg.inverse(p, R, ankle, R_foot)[0], q, atol=1e-9)
            checked += 1


def test_out_of_reach_is_nan_and_a_positive_margin(humanoid):
    leg = LEGS["l"]
    p, R = np.array([[0.0, 0.0, 0.7]]), np.eye(3)[None]
    # the ankle 0.05 m beyond the straight leg's reach, straight below the hip
    ankle = np.array([[0.0, 0.07, 0.7 - 0.65]])
    assert leg.margin(p, R, ankle, np.eye(3)[None])[0] == pytest.approx(0.05 + leg.epsilon)
    assert np.all(np.isnan(leg.inverse(p, R, ankle, np.eye(3)[None])))
    # just inside: straight-ish knee, a finite answer
    ankle[0, 2] = 0.7 - 0.59
    q = leg.inverse(p, R, ankle, np.eye(3)[None])[0]
    assert np.all(np.isfinite(q)) and 0 < q[3] < 0.5
