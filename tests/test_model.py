"""The arm in both engines: same inertia and inverse dynamics, motor constants read from MJCF."""

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from mjtraj.errors import ModelError
from mjtraj.model import load_robot

ASSETS = sorted((Path(__file__).resolve().parents[1] / "assets").glob("*/*.xml"))


def random_state(robot, rng, spread=1.5):
    """A random configuration (unit quaternions for free joints), velocity and acceleration."""
    nv = robot.pin_model.nv
    q = rng.uniform(-spread, spread, robot.pin_model.nq)
    for qa, _ in robot.free_joints:
        quat = rng.normal(size=4)
        q[qa + 3 : qa + 7] = quat / np.linalg.norm(quat)
    return q, rng.uniform(-5, 5, nv), rng.uniform(-20, 20, nv)


@pytest.mark.parametrize("path", ASSETS, ids=lambda p: p.stem)
def test_mass_matrix_and_inverse_dynamics_agree_with_mujoco(path, rng):
    """pinocchio's crba/rnea equal MuJoCo's mj_fullM/mj_inverse at random states (1), every asset;
    with a free joint through the conventions of Robot.to_mujoco: M_mj = Tᵀ M T, τ_mj = Tᵀ τ.

    Contacts and joint limits are switched off in MuJoCo: they are constraint forces, not (1)."""
    robot = load_robot(path)
    m = robot.mj_model
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
    d, data, nv = mujoco.MjData(m), robot.pin_model.createData(), m.nv
    for _ in range(20):
        q, v, a = random_state(robot, rng)
        d.qpos[:], d.qvel[:], qacc = robot.to_mujoco(q, v, a)
        mujoco.mj_forward(m, d)
        M = np.zeros((nv, nv))
        mujoco.mj_fullM(m, d, M)
        d.qacc[:] = qacc  # after mj_forward, which overwrites qacc
        mujoco.mj_inverse(m, d)
        T = robot.velocity_map(q)
        np.testing.assert_allclose(T.T @ pin.crba(robot.pin_model, data, q) @ T, M, atol=1e-11, err_msg=f"M at q={q}")
        np.testing.assert_allclose(
            T.T @ pin.rnea(robot.pin_model, data, q, v, a),
            d.qfrc_inverse,
            atol=1e-9,
            err_msg=f"rnea at q={q} v={v} a={a}",
        )


@pytest.mark.parametrize("path", ASSETS, ids=lambda p: p.stem)
def test_conversions_between_the_engines_invert_each_other(path, rng):
    robot = load_robot(path)
    for _ in range(5):
        q, v, _ = random_state(robot, rng)
        back_q, back_v = robot.to_pinocchio(*robot.to_mujoco(q, v))
        np.testing.assert_allclose(back_q, q, atol=1e-15)
        np.testing.assert_allclose(back_v, v, atol=1e-12)


@pytest.mark.parametrize("path", ASSETS, ids=lambda p: p.stem)
def test_rnea_derivatives_are_right_on_every_asset(path, rng):
    """∂τ/∂q, ∂τ/∂q̇ from pinocchio equal central differences (composite joints split: pinocchio
    4.1 differentiates them wrongly); q is displaced on the configuration manifold (pin.integrate),
    as pinocchio differentiates."""
    robot = load_robot(path)
    model, data, nv = robot.pin_model, robot.pin_model.createData(), robot.pin_model.nv
    assert not any("Composite" in j.shortname() for j in model.joints)
    for _ in range(3):
        q, v, a = random_state(robot, rng, spread=1.0)
        dq, dv, _ = (x.copy() for x in pin.computeRNEADerivatives(model, data, q, v, a))
        step, fq, fv = 1e-6, np.zeros((nv, nv)), np.zeros((nv, nv))
        for i in range(nv):
            e = np.zeros(nv)
            e[i] = step
            plus, minus = pin.integrate(model, q, e), pin.integrate(model, q, -e)
            fq[:, i] = (pin.rnea(model, data, plus, v, a) - pin.rnea(model, data, minus, v, a)) / (2 * step)
            fv[:, i] = (pin.rnea(model, data, q, v + e, a) - pin.rnea(model, data, q, v - e, a)) / (2 * step)
        np.testing.assert_allclose(dq, fq, atol=1e-5)
        np.testing.assert_allclose(dv, fv, atol=1e-5)


def test_split_root_keeps_kinematics_and_names():
    """The biped's planar root (slide x, slide z, pitch) becomes three joints named as in MJCF;
    frames and dynamics are those of pinocchio's composite model."""
    path = Path(__file__).resolve().parents[1] / "assets" / "planar_biped" / "planar_biped.xml"
    robot = load_robot(path)
    names = list(robot.pin_model.names)
    assert names[1:4] == ["root_x", "root_z", "root_pitch"]
    composite = pin.buildModelFromMJCF(str(path))
    q = np.linspace(-0.4, 0.4, 9)
    d1, d2 = robot.pin_model.createData(), composite.createData()
    pin.framesForwardKinematics(robot.pin_model, d1, q)
    pin.framesForwardKinematics(composite, d2, q)
    for site in ("heel_l", "toe_l", "sole_r", "pelvis"):
        np.testing.assert_allclose(
            d1.oMf[robot.frame_id(site)].homogeneous,
            d2.oMf[composite.getFrameId(site, pin.FrameType.OP_FRAME)].homogeneous,
            atol=1e-14,
        )
    np.testing.assert_allclose(pin.crba(robot.pin_model, d1, q), pin.crba(composite, d2, q), atol=1e-12)


def test_arm_numbers_are_those_of_the_design_brief(arm):
    """Masses, lengths (through the tip site), limits and motor constants of assets/arm2/README.md."""
    assert arm.total_mass == pytest.approx(3.5)
    assert [i.mass for i in arm.pin_model.inertias[1:]] == pytest.approx([2.0, 1.5])
    assert [i.inertia[1, 1] for i in arm.pin_model.inertias[1:]] == pytest.approx(
        [2.0 * 0.25**2 / 12, 1.5 * 0.25**2 / 12]
    )
    np.testing.assert_allclose(arm.q_upper, [np.pi / 2] * 2)
    np.testing.assert_allclose(arm.q_lower, [-np.pi / 2] * 2)
    np.testing.assert_allclose(arm.motors.resistance, [1.0, 1.0])
    np.testing.assert_allclose(arm.motors.kem, [5.0, 5.0])
    np.testing.assert_allclose(arm.motors.torque_max, [20.0, 20.0])
    np.testing.assert_allclose(arm.motors.speed_max, [6.0, 6.0])
    data = arm.pin_model.createData()
    pin.framesForwardKinematics(arm.pin_model, data, np.zeros(2))
    np.testing.assert_allclose(data.oMf[arm.frame_id("tip")].translation, [0.5, 0.0, 0.0], atol=1e-15)
    pin.framesForwardKinematics(arm.pin_model, data, np.array([0.3, 0.0]))
    assert data.oMf[arm.frame_id("tip")].translation[2] > 0, "positive angles turn +x towards +z"


def test_missing_site_lists_the_sites(arm):
    with pytest.raises(ModelError, match='site "foot" not in model arm2; sites: tip'):
        arm.frame_id("foot")


def test_missing_motor_constants_are_named(tmp_path):
    xml = tmp_path / "m.xml"
    xml.write_text(
        '<mujoco><worldbody><body name="b"><joint name="j" type="hinge"/><geom size="0.1"/></body></worldbody>'
        '<actuator><motor joint="j"/></actuator></mujoco>'
    )
    with pytest.raises(ModelError, match="motor_resistance"):
        load_robot(xml)
    with pytest.raises(ModelError, match="does not exist"):
        load_robot(tmp_path / "nope.xml")


def test_engine_errors_become_one_line(tmp_path):
    """A file MuJoCo or pinocchio rejects gives one line with the engine's own reason."""
    xml = tmp_path / "empty.xml"
    xml.write_text("<mujoco><worldbody/></mujoco>")
    with pytest.raises(ModelError) as info:
        load_robot(xml)
    assert "\n" not in str(info.value) and "cannot load it: " in str(info.value)
