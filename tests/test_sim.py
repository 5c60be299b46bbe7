"""MuJoCo check of plans: a static double-support posture carries m g in simulation too."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjtraj.contact import GRAVITY, ContactDynamics
from mjtraj.model import load_robot
from mjtraj.sim import simulate

BIPED = Path(__file__).resolve().parents[1] / "assets" / "planar_biped" / "planar_biped.xml"


def test_static_double_support_held_for_one_second_carries_the_weight():
    """Planned QP (14) torques + PD hold the standing keyframe for 1 s at 1 ms steps: the simulated
    vertical contact force equals m g within 1 % (last 0.5 s), no foot slips 2 mm, no torque clips."""
    robot = load_robot(BIPED)
    q = np.array(robot.mj_model.key("stand").qpos)
    plan_t = np.array([0.0, 1.0])
    zero = np.zeros((1, 9))
    u = (
        ContactDynamics(robot, ("heel_l", "toe_l", "heel_r", "toe_r"), mu=0.8, f_min=10.0)
        .solve(q[None], zero, zero, derivatives=False)
        .u
    )
    result = simulate(
        robot,
        plan_t,
        np.vstack([q, q]),
        np.zeros((2, 9)),
        np.vstack([u, u]),
        feet=("sole_l", "sole_r"),
        sites=("heel_l", "toe_r"),
        mu=0.8,
    )
    late = result.t >= 0.5
    vertical = sum(f[late, 2] for f in result.foot_forces.values())
    weight = robot.total_mass * GRAVITY
    assert np.mean(vertical) == pytest.approx(weight, rel=0.01)
    assert result.slip("heel_l") < 2e-3 and result.slip("toe_r") < 2e-3
    assert not result.clipped.any()
    np.testing.assert_allclose(result.q[-1][3:], q[3:], atol=0.02)  # the posture is held


def test_simulation_leaves_the_model_as_it_found_it():
    robot = load_robot(BIPED)
    before = (robot.mj_model.opt.timestep, robot.mj_model.geom_friction.copy())
    q = np.array(robot.mj_model.key("stand").qpos)
    simulate(
        robot,
        np.array([0.0, 0.01]),
        np.vstack([q, q]),
        np.zeros((2, 9)),
        np.zeros((2, 6)),
        feet=("sole_l",),
        mu=0.3,
        timestep=2e-3,
    )
    assert robot.mj_model.opt.timestep == before[0]
    np.testing.assert_array_equal(robot.mj_model.geom_friction, before[1])
    assert mujoco.MjData(robot.mj_model).qpos.shape == (9,)
