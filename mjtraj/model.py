"""One robot, two engines: an MJCF file read by MuJoCo (simulation) and pinocchio (planning).

The MJCF file is the single source of truth. Motor constants live beside the bodies as MJCF
``<custom><numeric>`` entries, one value per actuator in actuator order:

- ``motor_resistance``: winding resistance R, in ohm (28);
- ``motor_kem``: electro-mechanical constant K_em, in N·m/A (28);
- ``motor_torque_max``: peak torque u_max at zero speed, in N·m (25);
- ``motor_speed_max``: joint speed θ̇_max at zero torque, in rad/s (25).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from mjtraj.errors import ModelError

MOTOR_KEYS = ("motor_resistance", "motor_kem", "motor_torque_max", "motor_speed_max")


@dataclass(frozen=True)
class Motors:
    """Motor constants of the actuated joints, in the order of the pinocchio velocity vector."""

    resistance: np.ndarray  # R, ohm (28)
    kem: np.ndarray  # K_em, N·m/A (28)
    torque_max: np.ndarray  # u_max at zero speed, N·m (25)
    speed_max: np.ndarray  # θ̇_max at zero torque, rad/s (25)


@dataclass(frozen=True)
class Robot:
    """A robot loaded in both engines, with the names that tie them together."""

    path: Path
    name: str
    mj_model: mujoco.MjModel
    pin_model: pin.Model
    motors: Motors
    actuated_joints: tuple[str, ...]  # joint names, actuator order
    actuated_v_index: np.ndarray  # index in pinocchio's v of each actuated joint

    @property
    def q_lower(self) -> np.ndarray:
        """Lower joint limits (2) of the actuated joints, in rad."""
        return self.pin_model.lowerPositionLimit[self._q_index]

    @property
    def q_upper(self) -> np.ndarray:
        """Upper joint limits (2) of the actuated joints, in rad."""
        return self.pin_model.upperPositionLimit[self._q_index]

    @property
    def _q_index(self) -> np.ndarray:
        m = self.pin_model
        return np.array([m.joints[m.getJointId(j)].idx_q for j in self.actuated_joints])

    @property
    def total_mass(self) -> float:
        """Total mass in kg, from pinocchio's inertias."""
        return float(sum(inertia.mass for inertia in self.pin_model.inertias))

    def frame_id(self, name: str, frame_type=pin.FrameType.OP_FRAME) -> int:
        """Pinocchio frame id of a site (MJCF sites become OP_FRAMEs); lists the sites if absent."""
        m = self.pin_model
        if not m.existFrame(name, frame_type):
            sites = [f.name for f in m.frames if f.type == frame_type]
            raise ModelError(f'site "{name}" not in model {self.name}; sites: {", ".join(sites) or "none"}')
        return m.getFrameId(name, frame_type)

    def site_position_in_body(self, name: str) -> np.ndarray:
        """Position of a site in its parent body's frame, in m (from MuJoCo)."""
        sid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_SITE, name)
        if sid < 0:
            sites = [self.mj_model.site(i).name for i in range(self.mj_model.nsite)]
            raise ModelError(f'site "{name}" not in model {self.name}; sites: {", ".join(sites)}')
        return np.array(self.mj_model.site_pos[sid])

    def body_position_in_parent(self, name: str) -> np.ndarray:
        """Position of a body's frame in its parent body's frame, in m (from MuJoCo)."""
        bid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            bodies = [self.mj_model.body(i).name for i in range(1, self.mj_model.nbody)]
            raise ModelError(f'body "{name}" not in model {self.name}; bodies: {", ".join(bodies)}')
        return np.array(self.mj_model.body_pos[bid])


def _read_motors(mj_model: mujoco.MjModel, path: Path) -> Motors:
    numerics = {mj_model.numeric(i).name: np.array(mj_model.numeric(i).data) for i in range(mj_model.nnumeric)}
    values = []
    for key in MOTOR_KEYS:
        if key not in numerics:
            raise ModelError(f'{path}: missing <custom><numeric name="{key}"> (one value per actuator)')
        value = numerics[key]
        if value.shape != (mj_model.nu,):
            raise ModelError(f"{path}: numeric {key} has {value.size} values, model has {mj_model.nu} actuators")
        if np.any(value <= 0):
            raise ModelError(f"{path}: numeric {key} must be positive, got {value.tolist()}")
        values.append(value)
    return Motors(*values)


def load_robot(path: str | Path) -> Robot:
    """Load an MJCF file into MuJoCo and pinocchio and check the two agree on the joints."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file {path} does not exist")
    try:
        mj_model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ModelError(f"{path}: MuJoCo cannot load it: {str(exc).splitlines()[0]}") from None
    try:
        pin_model = pin.buildModelFromMJCF(str(path))
    except Exception as exc:  # pinocchio raises bare RuntimeError/ValueError from C++
        text = str(exc).strip()
        reason = text.split("message:")[-1].strip().splitlines()[0] if text else type(exc).__name__
        raise ModelError(f"{path}: pinocchio cannot load it: {reason}") from None
    composite = [j.shortname() for j in pin_model.joints if "Composite" in j.shortname()]
    if composite:
        raise ModelError(
            f"{path}: bodies with several joints are not supported yet "
            "(pinocchio 4.1 gets JointModelComposite derivatives wrong, DESIGN §8)"
        )
    motors = _read_motors(mj_model, path)
    joints = []
    for i in range(mj_model.nu):
        if mj_model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ModelError(f"{path}: actuator {mj_model.actuator(i).name} does not drive a joint")
        joints.append(mj_model.joint(mj_model.actuator_trnid[i, 0]).name)
    v_index = np.array([pin_model.joints[pin_model.getJointId(j)].idx_v for j in joints])
    name = mj_model.names[: mj_model.names.index(b"\0")].decode() or path.stem
    return Robot(path, name, mj_model, pin_model, motors, tuple(joints), v_index)
