"""One robot, two engines: an MJCF file read by MuJoCo (simulation) and pinocchio (planning).

The MJCF file is the single source of truth: a model file, or the one a robot description
(``mjtraj.description``, a ``.toml`` file) generates from a URDF or MJCF. Both engines put every
joint's coordinates at the same addresses, but write a free joint differently: pinocchio's quaternion is xyzw and its
linear velocity is in the body frame, MuJoCo's are wxyz and in the world frame
(``Robot.to_mujoco`` / ``to_pinocchio`` convert; planning is in pinocchio's, simulation in
MuJoCo's). Motor constants live beside the bodies as MJCF ``<custom><numeric>`` entries, one
value per actuator in actuator order:

- ``motor_resistance``: winding resistance R, in ohm (28);
- ``motor_kem``: electro-mechanical constant K_em, in N·m/A (28);
- ``motor_torque_max``: peak torque u_max at zero speed, in N·m (25);
- ``motor_speed_max``: joint speed θ̇_max at zero torque, in rad/s (25).
"""

from __future__ import annotations

import copy
import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from mjtraj.dynamics import joint_damping, rnea
from mjtraj.errors import ModelError

MOTOR_KEYS = ("motor_resistance", "motor_kem", "motor_torque_max", "motor_speed_max")


@dataclass(frozen=True)
class Motors:
    """Motor constants of the actuated joints, in the order of the pinocchio velocity vector."""

    resistance: np.ndarray  # R, ohm (28)
    kem: np.ndarray  # K_em, N·m/A (28)
    torque_max: np.ndarray  # u_max at zero speed, N·m (25)
    speed_max: np.ndarray  # θ̇_max at zero torque, rad/s (25)


def _rotation_pin(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in pinocchio's xyzw order."""
    x, y, z, w = (quat[..., i] for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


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
    # from a robot description (None for a plain model file): the feet (side → Foot), the legs
    # (side → joint names, base to foot) and what the description made (description.Generated)
    feet: dict | None = None
    legs: dict | None = None
    generated: object | None = None
    full_motors: Motors | None = None  # the motors' own constants where ``motors`` are derated (derated)
    cop_margin: float = 0.0  # m: the planner keeps each foot's CoP this far inside its sole (derated)

    def derated(self, torque_margin: float = 0.0, cop_margin: float = 0.0) -> Robot:
        """The robot as a planner with margins sees it: u_max (1 - torque_margin) in (25), and
        each foot's centre of pressure ``cop_margin`` inside its sole (QP (14)'s rows,
        mjtraj.contact); the simulation uses ``nominal``."""
        if torque_margin == 0.0 and cop_margin == 0.0:
            return self
        nominal = self.nominal
        motors = dataclasses.replace(nominal.motors, torque_max=nominal.motors.torque_max * (1.0 - torque_margin))
        return dataclasses.replace(self, motors=motors, full_motors=nominal.motors, cop_margin=cop_margin)

    @property
    def nominal(self) -> Robot:
        """The robot with its motors' own constants and its whole soles."""
        if self.full_motors is None and self.cop_margin == 0.0:
            return self
        return dataclasses.replace(self, motors=self.full_motors or self.motors, full_motors=None, cop_margin=0.0)

    @property
    def q_lower(self) -> np.ndarray:
        """Lower joint limits (2) of the actuated joints, in rad."""
        return self.pin_model.lowerPositionLimit[self.actuated_q_index]

    @property
    def q_upper(self) -> np.ndarray:
        """Upper joint limits (2) of the actuated joints, in rad."""
        return self.pin_model.upperPositionLimit[self.actuated_q_index]

    @property
    def actuated_q_index(self) -> np.ndarray:
        """Index in pinocchio's q of each actuated joint."""
        m = self.pin_model
        return np.array([m.joints[m.getJointId(j)].idx_q for j in self.actuated_joints])

    @property
    def free_joints(self) -> tuple[tuple[int, int], ...]:
        """(qpos address, dof address) of every free joint: the only joints whose coordinates the
        two engines write differently (module docstring)."""
        m = self.mj_model
        free = int(mujoco.mjtJoint.mjJNT_FREE)
        return tuple((int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])) for j in range(m.njnt) if m.jnt_type[j] == free)

    def velocity_map(self, q: np.ndarray) -> np.ndarray:
        """T (nv, nv) with v_pinocchio = T v_mujoco at configuration q (pinocchio's, or MuJoCo's:
        the rotation is the same): a free joint's linear velocity is R^T v_world in pinocchio."""
        T = np.eye(self.mj_model.nv)
        for qa, va in self.free_joints:
            T[va : va + 3, va : va + 3] = _rotation_pin(q[qa + 3 : qa + 7]).T
        return T

    def to_mujoco(self, q, v=None, a=None):
        """pinocchio (q, v, a) → MuJoCo (qpos, qvel, qacc), batched over a leading axis or not.

        A free joint's quaternion is xyzw in pinocchio and wxyz in MuJoCo; its linear velocity is
        local in pinocchio and world in MuJoCo, and so is its acceleration, where
        a_world = R (a_local + ω × v_local)."""
        q = np.array(q, dtype=float)
        out_q = q.copy()
        out_v = None if v is None else np.array(v, dtype=float)
        out_a = None if a is None else np.array(a, dtype=float)
        for qa, va in self.free_joints:
            quat = q[..., qa + 3 : qa + 7]
            out_q[..., qa + 3] = quat[..., 3]
            out_q[..., qa + 4 : qa + 7] = quat[..., :3]
            if v is None:
                continue
            R = _rotation_pin(quat)
            lin, ang = np.asarray(v)[..., va : va + 3], np.asarray(v)[..., va + 3 : va + 6]
            out_v[..., va : va + 3] = np.einsum("...ij,...j->...i", R, lin)
            if a is not None:
                acc = np.asarray(a)[..., va : va + 3] + np.cross(ang, lin)
                out_a[..., va : va + 3] = np.einsum("...ij,...j->...i", R, acc)
        return out_q if v is None else (out_q, out_v) if a is None else (out_q, out_v, out_a)

    def to_pinocchio(self, qpos, qvel=None):
        """MuJoCo (qpos, qvel) → pinocchio (q, v); the inverse of ``to_mujoco``."""
        qpos = np.array(qpos, dtype=float)
        q = qpos.copy()
        v = None if qvel is None else np.array(qvel, dtype=float)
        for qa, va in self.free_joints:
            quat = qpos[..., qa + 3 : qa + 7]  # wxyz
            q[..., qa + 3 : qa + 6] = quat[..., 1:]
            q[..., qa + 6] = quat[..., 0]
            if qvel is not None:
                R = _rotation_pin(q[..., qa + 3 : qa + 7])
                v[..., va : va + 3] = np.einsum("...ji,...j->...i", R, np.asarray(qvel)[..., va : va + 3])
        return q if qvel is None else (q, v)

    @property
    def total_mass(self) -> float:
        """Total mass in kg, from pinocchio's inertias."""
        return float(sum(inertia.mass for inertia in self.pin_model.inertias))

    def numeric(self, name: str) -> np.ndarray:
        """An MJCF ``<custom><numeric>`` value (e.g. ``friction``, the sole's Coulomb μ)."""
        m = self.mj_model
        for i in range(m.nnumeric):
            if m.numeric(i).name == name:
                return np.array(m.numeric(i).data)
        names = [m.numeric(i).name for i in range(m.nnumeric)]
        raise ModelError(f'numeric "{name}" not in model {self.name}; numerics: {", ".join(names)}')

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


def _mj_joint_name_at(mj_model: mujoco.MjModel, idx_q: int) -> str:
    for j in range(mj_model.njnt):
        if mj_model.jnt_qposadr[j] == idx_q:
            return mj_model.joint(j).name
    raise ModelError(f"model {mj_model.names[:20]!r}: no MuJoCo joint at qpos index {idx_q}")


def split_composite_joints(model: pin.Model, mj_model: mujoco.MjModel) -> pin.Model:
    """The same model with every JointModelComposite replaced by a chain of its sub-joints.

    pinocchio 4.1 computes wrong derivatives for composite joints (tests/test_model.py), which
    buildModelFromMJCF makes from a body with several joints (a planar root: slide x, slide z,
    hinge y). The chain has massless links between the sub-joints and the body's inertia on
    the last one; q and v keep their order, so they stay MuJoCo's. Frames follow their joints.
    """
    if not any("Composite" in j.shortname() for j in model.joints):
        return model
    new = pin.Model()
    new.name, new.gravity = model.name, model.gravity
    joint_map = {0: 0}  # old joint -> the new joint that carries its body (the chain's last)
    chains: dict[int, list[int]] = {}  # old joint -> the new joints that replace it
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        parent, placement = joint_map[model.parents[jid]], model.jointPlacements[jid]
        chains[jid] = []
        if "Composite" in jm.shortname():
            comp = jm.extract()
            idx_q = jm.idx_q
            for k, (sub, sub_place) in enumerate(zip(comp.joints, comp.jointPlacements, strict=True)):
                name = _mj_joint_name_at(mj_model, idx_q)
                parent = new.addJoint(parent, sub, placement * sub_place if k == 0 else sub_place, name)
                chains[jid].append(parent)
                idx_q += sub.nq
        else:
            parent = new.addJoint(parent, jm, placement, model.names[jid])
            chains[jid].append(parent)
        joint_map[jid] = parent
        new.appendBodyToJoint(parent, model.inertias[jid], pin.SE3.Identity())
    for attr in ("lowerPositionLimit", "upperPositionLimit", "effortLimit", "velocityLimit", "armature", "damping"):
        setattr(new, attr, getattr(model, attr).copy())
    frame_map = {0: 0}
    for fid in range(1, len(model.frames)):
        f = model.frames[fid]
        if f.type == pin.FrameType.JOINT:  # one joint frame per joint of the chain, chained
            parent_frame = frame_map[f.parentFrame]
            for jid in chains[f.parentJoint]:
                parent_frame = new.addJointFrame(jid, parent_frame)
            frame_map[fid] = parent_frame
            continue
        nf = pin.Frame(f)
        nf.parentJoint, nf.parentFrame = joint_map[f.parentJoint], frame_map[f.parentFrame]
        frame_map[fid] = new.addFrame(nf, False)
    return new


def _check_coordinates(mj_model: mujoco.MjModel, pin_model: pin.Model, path: Path) -> None:
    """Both engines must put every joint's coordinates at the same addresses; free joints are the
    one difference in how they are written (Robot.to_mujoco), ball joints are not supported."""
    if mj_model.nq != pin_model.nq or mj_model.nv != pin_model.nv:
        raise ModelError(
            f"{path}: MuJoCo has nq, nv = {mj_model.nq}, {mj_model.nv}, pinocchio {pin_model.nq}, {pin_model.nv}"
        )
    for j in range(mj_model.njnt):
        if mj_model.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_BALL):
            raise ModelError(f"{path}: joint {mj_model.joint(j).name} is a ball joint, which mjtraj does not support")
        name = mj_model.joint(j).name
        if not pin_model.existJointName(name):
            continue  # an unnamed free joint: pinocchio names it otherwise; checked by its address below
        pj = pin_model.joints[pin_model.getJointId(name)]
        if (pj.idx_q, pj.idx_v) != (mj_model.jnt_qposadr[j], mj_model.jnt_dofadr[j]):
            raise ModelError(f"{path}: joint {name} has other coordinates in pinocchio than in MuJoCo")


def load_robot(path: str | Path) -> Robot:
    """Load an MJCF file, or the MJCF a robot description (``.toml``) makes, into MuJoCo and
    pinocchio and check the two agree on the joints (and, for a description, on M and RNEA)."""
    from mjtraj import description

    path = Path(path)
    if description.is_description(path):
        desc = description.read_description(path)
        made = description.simulated_mjcf(desc)
        with tempfile.TemporaryDirectory(prefix="mjtraj-robot-") as folder:
            file = Path(folder) / f"{desc.robot.name}.xml"
            file.write_text(made.xml, encoding="utf-8")
            robot = _load_mjcf(file)
        planar = made.planar_root is not None
        feet = {side: dataclasses.replace(foot, planar=planar) for side, foot in desc.feet.items()}
        robot = dataclasses.replace(robot, path=desc.file, feet=feet, legs=made.legs, generated=made)
        problem = engines_disagree(robot)
        if problem:
            raise ModelError(f"{path}: pinocchio and MuJoCo disagree on the generated model: {problem}")
        return robot
    return _load_mjcf(path)


def engines_disagree(robot: Robot, samples: int = 3, seed: int = 0) -> str | None:
    """Where pinocchio's joint limits, M or RNEA differ from MuJoCo's (M and RNEA at random states,
    relative 1e-8), or None.
    Contacts and limits are off in MuJoCo: they are constraint forces, not the dynamics (1)."""
    for j in range(robot.mj_model.njnt):  # the joint limits the planner keeps are the simulated ones
        if robot.mj_model.jnt_limited[j] and robot.pin_model.existJointName(robot.mj_model.joint(j).name):
            name = robot.mj_model.joint(j).name
            idx = robot.pin_model.joints[robot.pin_model.getJointId(name)].idx_q
            lims = robot.pin_model.lowerPositionLimit[idx], robot.pin_model.upperPositionLimit[idx]
            if np.abs(np.array(lims) - robot.mj_model.jnt_range[j]).max() > 1e-9:
                return f"joint {name} has limits {lims} in pinocchio, {tuple(robot.mj_model.jnt_range[j])} in MuJoCo"
    m = copy.deepcopy(robot.mj_model)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
    d, data, nv = mujoco.MjData(m), robot.pin_model.createData(), m.nv
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        q = pin.randomConfiguration(robot.pin_model, -np.ones(robot.pin_model.nq), np.ones(robot.pin_model.nq))
        v, a = rng.uniform(-2, 2, nv), rng.uniform(-5, 5, nv)
        d.qpos[:], d.qvel[:], qacc = robot.to_mujoco(q, v, a)
        mujoco.mj_forward(m, d)
        M = np.zeros((nv, nv))
        mujoco.mj_fullM(m, d, M)
        d.qacc[:] = qacc
        mujoco.mj_inverse(m, d)
        T = robot.velocity_map(q)
        M_pin = T.T @ pin.crba(robot.pin_model, data, q) @ T
        tau = T.T @ rnea(robot.pin_model, data, q, v, a, joint_damping(robot.pin_model))
        for what, ours, theirs in (("M", M_pin, M), ("RNEA", tau, d.qfrc_inverse)):
            error = float(np.abs(ours - theirs).max())
            if error > 1e-8 * max(1.0, float(np.abs(theirs).max())):
                return f"{what} differs by {error:.3g}"
    return None


def _load_mjcf(path: Path) -> Robot:
    if not path.is_file():
        raise ModelError(f"model file {path} does not exist")
    try:
        mj_model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ModelError(f"{path}: MuJoCo cannot load it: {' '.join(str(exc).split())}") from None
    try:
        pin_model = pin.buildModelFromMJCF(str(path))
    except Exception as exc:  # pinocchio raises bare RuntimeError/ValueError from C++
        text = str(exc).strip()
        reason = text.split("message:")[-1].strip().splitlines()[0] if text else type(exc).__name__
        raise ModelError(f"{path}: pinocchio cannot load it: {reason}") from None
    pin_model = split_composite_joints(pin_model, mj_model)
    motors = _read_motors(mj_model, path)
    joints = []
    for i in range(mj_model.nu):
        if mj_model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ModelError(f"{path}: actuator {mj_model.actuator(i).name} does not drive a joint")
        joints.append(mj_model.joint(mj_model.actuator_trnid[i, 0]).name)
    v_index = np.array([pin_model.joints[pin_model.getJointId(j)].idx_v for j in joints])
    _check_coordinates(mj_model, pin_model, path)
    name = mj_model.names[: mj_model.names.index(b"\0")].decode() or path.stem
    return Robot(path, name, mj_model, pin_model, motors, tuple(joints), v_index)
