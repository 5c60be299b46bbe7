"""The arm in both engines: same inertia and inverse dynamics, motor constants read from MJCF."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from mjtraj.errors import ModelError
from mjtraj.model import load_robot


def test_mass_matrix_and_inverse_dynamics_agree_with_mujoco(arm, rng):
    """pinocchio's crba/rnea equal MuJoCo's mj_fullM/mj_inverse at random states (1)."""
    m, d = arm.mj_model, mujoco.MjData(arm.mj_model)
    data = arm.pin_model.createData()
    for _ in range(20):
        q, v, a = rng.uniform(-1.5, 1.5, 2), rng.uniform(-5, 5, 2), rng.uniform(-20, 20, 2)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        M = np.zeros((2, 2))
        mujoco.mj_fullM(m, d, M)
        d.qacc[:] = a  # after mj_forward, which overwrites qacc
        mujoco.mj_inverse(m, d)
        np.testing.assert_allclose(pin.crba(arm.pin_model, data, q), M, atol=1e-12, err_msg=f"M at q={q}")
        np.testing.assert_allclose(
            pin.rnea(arm.pin_model, data, q, v, a), d.qfrc_inverse, atol=1e-10, err_msg=f"rnea at q={q} v={v} a={a}"
        )


def test_arm_numbers_are_those_of_the_design_brief(arm):
    """Masses, lengths (through the tip site), limits and motor constants of DESIGN §2."""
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
