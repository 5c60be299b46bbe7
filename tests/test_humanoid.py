"""The 3D humanoid (issue 7, first part): its model, the free-joint conventions between the two
engines in the simulation, and standing still with both controllers."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjtraj.contact import GRAVITY, ContactDynamics
from mjtraj.equilibrium import equilibrium_forces
from mjtraj.model import load_robot
from mjtraj.sim.plan import Plan
from mjtraj.sim.simulation import SimOptions
from mjtraj.sim.validation import validate
from mjtraj.task import ValidationSpec

ROOT = Path(__file__).resolve().parents[1]
CORNERS = tuple(f"{c}_{s}" for s in "lr" for c in ("front_left", "front_right", "back_left", "back_right"))


@pytest.fixture(scope="module")
def humanoid():
    return load_robot(ROOT / "assets" / "humanoid" / "humanoid.xml")


def test_standing_keyframe_has_flat_soles_under_the_hips(humanoid):
    m = humanoid.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = m.key("stand").qpos
    mujoco.mj_kinematics(m, d)
    for site in CORNERS:
        assert abs(d.site(site).xpos[2]) < 1e-6, site
    for side, y in (("l", 0.07), ("r", -0.07)):
        np.testing.assert_allclose(d.site(f"ankle_{side}").xpos, [0.0, y, 0.08], atol=1e-6)
    assert humanoid.total_mass == pytest.approx(60.4)
    assert len(humanoid.actuated_joints) == 12 and humanoid.free_joints == ((0, 0),)


def test_equilibrium_forces_carry_the_weight_inside_the_pyramid(humanoid):
    """At rest the corner forces sum to (0, 0, m g) (1e-9 of m g), each has f_z ≥ f_min and lies
    in the inscribed friction pyramid; the torques close the unactuated rows."""
    q = humanoid.to_pinocchio(humanoid.mj_model.key("stand").qpos)
    f, u = equilibrium_forces(humanoid, q, CORNERS, mu=0.8, f_min=10.0, k=3)
    weight = humanoid.total_mass * GRAVITY
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0, weight], atol=1e-9 * weight)
    assert np.all(f[:, 2] >= 10.0 - 1e-6)
    assert np.all(np.abs(f[:, :2]) <= 0.8 / np.sqrt(2) * f[:, 2][:, None] + 1e-6)
    np.testing.assert_allclose(f[:4].sum(axis=0), f[4:].sum(axis=0), atol=1e-6 * weight)  # symmetric stance
    assert u.shape == (12,)


def test_equilibrium_forces_agree_with_qp_14_on_the_planar_biped():
    """The same problem solved by the planar contact model: same forces at rest (1e-6 of m g)."""
    biped = load_robot(ROOT / "assets" / "planar_biped" / "planar_biped.xml")
    q = np.array(biped.mj_model.key("stand").qpos)
    sites = ("heel_l", "toe_l", "heel_r", "toe_r")
    f, u = equilibrium_forces(biped, q, sites, mu=0.8, f_min=10.0, k=2)
    zero = np.zeros((1, biped.pin_model.nv))
    ref = ContactDynamics(biped, sites, mu=0.8, f_min=10.0).solve(q[None], zero, zero, derivatives=False)
    weight = biped.total_mass * GRAVITY
    np.testing.assert_allclose(f.ravel(), ref.f[0], atol=1e-6 * weight)
    np.testing.assert_allclose(u, ref.u[0], atol=1e-6 * weight)


@pytest.mark.parametrize("controller", ["qp", "pd"])
def test_humanoid_stands_for_one_second_in_mujoco(humanoid, controller):
    """The stand keyframe held at 1 ms steps, the plan in pinocchio's coordinates converted to
    MuJoCo's: simulated vertical force m g within 1 % at every step of the last 0.5 s, no
    slip, the posture held, every validation threshold met."""
    q = humanoid.to_pinocchio(humanoid.mj_model.key("stand").qpos)
    f, u = equilibrium_forces(humanoid, q, CORNERS, mu=0.8, f_min=10.0, k=3)
    still = np.zeros((2, humanoid.pin_model.nv))
    plan = Plan(
        np.array([0.0, 1.0]), np.vstack([q, q]), still, still, np.vstack([u, u]), CORNERS, np.stack([f, f]), 0.8, 10.0
    )
    result = validate(humanoid, plan, SimOptions(controller=controller), ValidationSpec().thresholds)
    sim, weight = result.sim, humanoid.total_mass * GRAVITY
    late = sim.t >= 0.5
    vertical = sim.force[late, :, 2].sum(axis=1)
    assert np.all(np.abs(vertical - weight) < 0.01 * weight)
    assert result.metrics["slip_max"] < 1e-4 and result.metrics["controller_failures"] == 0
    np.testing.assert_allclose(sim.q[-1], humanoid.mj_model.key("stand").qpos, atol=2e-3)
    assert result.passed, result.summary()["failed"]
