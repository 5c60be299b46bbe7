"""Robot descriptions: all mjtraj needs to know about a legged robot, in a small TOML file.

A description names a URDF or MJCF model, the floating base, each foot's frame and sole, how the
joints that are not a leg's are locked, and the motor constants. From it mjtraj writes the MJCF
that MuJoCo simulates (``simulated_mjcf``) and that pinocchio plans with, so both engines read one
file:

- the base body gets a free joint (unless it has one);
- every joint that is not on a leg (the chain from the base to a foot) is removed, its body fixed
  at the locked posture (an SRDF ``group_state`` such as ``half_sitting``, then ``[posture]``
  values, else 0): the locked links' masses stay in the model;
- each leg joint gets a torque motor (gear 1, ctrlrange ±u_max), in the order left leg, right leg;
- each foot gets its sole as a box (the only geometry that touches the floor), the sites mjtraj
  puts forces at (``Foot``) and the motor constants as ``<custom><numeric>`` (``mjtraj.model``);
- a URDF's ``package://NAME/...`` paths become files: NAME is a folder above the model file or
  beside one.

    [robot]     name, model (URDF or MJCF), package (optional: a PyPI distribution that holds the
                model, e.g. "example-robot-data"; otherwise the path is relative to this file),
                base (the floating base body), friction (Coulomb μ of the soles), description
    [posture]   srdf (optional, relative like model), state (the SRDF group_state), values
                (joint → rad; overrides the SRDF)
    [feet.left], [feet.right]
                frame (the foot body; its z axis is the sole's normal), sole_x, sole_y ([min, max] m
                in the foot frame), sole_z (the sole plane's z in the foot frame, m)
    [motors.default], [motors.joints.NAME]
                resistance (Ω), kem (N·m/A), torque_max (N·m), speed_max (rad/s), per leg joint

A constant the file does not give comes from the model (a URDF's ``<limit effort velocity>``, an
MJCF's ``motor_*`` numerics) and else from the default motor model (``DEFAULT_MOTOR``); the robot
lists which constants were defaulted (``Robot.defaulted``).
"""

from __future__ import annotations

import importlib.metadata
import math
import os
import re
import stat
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np
from pydantic.dataclasses import dataclass as checked

from mjtraj.errors import ModelError, TaskError
from mjtraj.model import MOTOR_KEYS
from mjtraj.task import _CONFIG, Name, Position, Text, _number, _section, read_text

SIDES = ("l", "r")
SIDE_NAMES = {"l": "left", "r": "right"}
CORNERS = ("front_left", "front_right", "back_left", "back_right")
SOLE_THICKNESS = 0.02  # m, the sole box mjtraj adds under each foot
SRDF_ROOT = "root_joint"  # an SRDF's name for the floating base, which a posture does not lock

# The default motor model, for a leg joint whose constants neither the description nor the model
# gives: u_max and θ̇_max from the model's limits (there is no default for these), K_em such that
# u_max takes DEFAULT_PEAK_CURRENT, and R such that the Joule loss at u_max, R (u_max / K_em)²,
# is DEFAULT_LOSS_RATIO of the peak mechanical power u_max θ̇_max (a geared servo of the size the
# joint needs: the shipped humanoid's motors lose 0.5 to 2.4 of it).
DEFAULT_PEAK_CURRENT = 20.0  # A
DEFAULT_LOSS_RATIO = 0.5
MOTOR_FIELDS = ("resistance", "kem", "torque_max", "speed_max")


@checked(frozen=True, config=_CONFIG)
class RobotHead:
    name: Name
    model: Text  # URDF (.urdf) or MJCF (.xml)
    base: Name  # the floating base body
    package: Text | None = None  # a PyPI distribution holding the model
    friction: _number(above=0, high=10.0, doc="Coulomb μ of the soles on the floor") | None = None
    description: Text = ""


@checked(frozen=True, config=_CONFIG)
class PostureSpec:
    srdf: Text | None = None
    state: Name | None = None
    values: dict[Name, _number(-100.0, 100.0, unit=" rad")] = field(default_factory=dict)


@checked(frozen=True, config=_CONFIG)
class FootSpec:
    frame: Name
    sole_x: tuple[Position, Position]
    sole_y: tuple[Position, Position]
    sole_z: Position


@checked(frozen=True, config=_CONFIG)
class MotorSpec:
    resistance: _number(above=0, high=1e3, unit=" Ω") | None = None
    kem: _number(above=0, high=1e3, unit=" N·m/A") | None = None
    torque_max: _number(above=0, high=1e5, unit=" N·m") | None = None
    speed_max: _number(above=0, high=1e3, unit=" rad/s") | None = None


@dataclass(frozen=True)
class Foot:
    """A foot: its body, its sole rectangle in the body frame, and the names of the sites mjtraj
    gives it (the foot frame's origin, the sole's centre and corners)."""

    side: str  # "l" or "r"
    body: str
    sole_x: tuple[float, float]
    sole_y: tuple[float, float]
    sole_z: float
    planar: bool = False  # a planar robot's foot: forces at its heel and toe, in x-z

    @property
    def origin_site(self) -> str:
        return f"ankle_{self.side}"

    @property
    def sole_site(self) -> str:
        """The sole geom, and a site on the sole: its centre (3D), below the ankle (planar)."""
        return f"sole_{self.side}"

    @property
    def heel_site(self) -> str:
        return f"heel_{self.side}"

    @property
    def toe_site(self) -> str:
        return f"toe_{self.side}"

    @property
    def contact_sites(self) -> tuple[str, ...]:
        """Where the planned forces act: heel and toe (planar) or the four corners (3D)."""
        return (self.heel_site, self.toe_site) if self.planar else self.corner_sites

    @property
    def length(self) -> float:
        """Heel to toe, m."""
        return self.sole_x[1] - self.sole_x[0]

    def sites(self) -> dict[str, np.ndarray]:
        """Every site mjtraj gives the foot, with its place in the foot frame."""
        out = {self.origin_site: np.zeros(3)}
        if self.planar:
            out[self.sole_site] = np.array([0.0, 0.0, self.sole_z])
            out[self.heel_site] = np.array([self.sole_x[0], 0.0, self.sole_z])
            out[self.toe_site] = np.array([self.sole_x[1], 0.0, self.sole_z])
            return out
        out[self.sole_site] = self.sole_centre
        return out | {self.corner_site(c): self.corner(c) for c in CORNERS}

    def corner_site(self, corner: str) -> str:
        return f"{corner}_{self.side}"

    @property
    def corner_sites(self) -> tuple[str, ...]:
        return tuple(self.corner_site(c) for c in CORNERS)

    def corner(self, corner: str) -> np.ndarray:
        """A sole corner in the foot frame, m."""
        front, left = corner.split("_")
        x = self.sole_x[1] if front == "front" else self.sole_x[0]
        y = self.sole_y[1] if left == "left" else self.sole_y[0]
        return np.array([x, y, self.sole_z])

    @property
    def sole_centre(self) -> np.ndarray:
        return np.array([sum(self.sole_x) / 2, sum(self.sole_y) / 2, self.sole_z])


@dataclass(frozen=True)
class Description:
    """A robot description file, read and checked; ``model_path`` and ``srdf_path`` resolved."""

    file: Path
    robot: RobotHead
    posture: PostureSpec
    feet: dict[str, Foot]  # side → foot
    motors: dict[str, MotorSpec]  # joint → constants given
    default_motor: MotorSpec
    model_path: Path
    srdf_path: Path | None


def is_description(path: str | Path) -> bool:
    """Whether a model path names a robot description (a TOML file) rather than a model file."""
    return Path(path).suffix.lower() == ".toml"


def holds_robot(path: str | Path) -> bool:
    """Whether a TOML file is a robot description ([robot], no [task]); False if it is not a
    regular file (a fifo would block) or cannot be read: the task reader then says why."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return False
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return "robot" in data and "task" not in data


def _package_file(package: str, relative: str, where: str) -> Path:
    """A file of an installed distribution, found by the end of its path."""
    try:
        dist = importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        raise ModelError(f'{where}: package "{package}" is not installed (pip install {package})') from None
    tail = "/" + relative.strip("/")
    for f in dist.files or ():
        if ("/" + str(f)).endswith(tail):
            return Path(dist.locate_file(f))
    raise ModelError(f'{where}: "{relative}" is not a file of package {package}')


def _resolve(head_package: str | None, relative: str, base: Path, where: str) -> Path:
    if head_package is not None:
        return _package_file(head_package, relative, where)
    path = Path(os.path.abspath(base / relative))
    if not path.is_file():
        raise ModelError(f"{where}: file {path} does not exist")
    return path


def read_description(path: str | Path) -> Description:
    """A description file, checked; every error one line naming the file and the key."""
    path = Path(os.path.abspath(path))
    text = read_text(path, "robot description")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from None
    if "task" in data:
        raise TaskError(f"{path}: a task file, not a robot description (mjtraj check or mjtraj run it)")
    for key in data:
        if key not in ("robot", "posture", "feet", "motors"):
            raise TaskError(f"{path}: [{key}]: unknown section; sections: robot, posture, feet, motors")
    if "robot" not in data:
        raise TaskError(f"{path}: [robot]: missing (name, model, base)")
    head = _section(RobotHead, data["robot"], f"{path}: robot")
    posture = _section(PostureSpec, data.get("posture", {}), f"{path}: posture")
    if (posture.srdf is None) != (posture.state is None):
        raise TaskError(f"{path}: posture: srdf and state go together (an SRDF file and its group_state)")
    feet_table = data.get("feet", {})
    if not isinstance(feet_table, dict) or set(feet_table) != {"left", "right"}:
        got = ", ".join(sorted(feet_table)) if isinstance(feet_table, dict) else "not a table"
        raise TaskError(f"{path}: [feet]: needs [feet.left] and [feet.right], got {got or 'none'}")
    feet = {}
    for side in SIDES:
        spec = _section(FootSpec, feet_table[SIDE_NAMES[side]], f"{path}: feet.{SIDE_NAMES[side]}")
        for key in ("sole_x", "sole_y"):
            lo, hi = getattr(spec, key)
            if not lo < hi:
                raise TaskError(f"{path}: feet.{SIDE_NAMES[side]}.{key}: need min < max, got [{lo}, {hi}]")
        feet[side] = Foot(side, spec.frame, spec.sole_x, spec.sole_y, spec.sole_z)
    motors_table = data.get("motors", {})
    if not isinstance(motors_table, dict) or not set(motors_table) <= {"default", "joints"}:
        raise TaskError(f"{path}: [motors]: takes [motors.default] and [motors.joints.NAME] only")
    default = _section(MotorSpec, motors_table.get("default", {}), f"{path}: motors.default")
    joints = motors_table.get("joints", {})
    if not isinstance(joints, dict):
        raise TaskError(f"{path}: motors.joints: must be a table of joint tables")
    motors = {name: _section(MotorSpec, spec, f"{path}: motors.joints.{name}") for name, spec in joints.items()}
    model_path = _resolve(head.package, head.model, path.parent, f"{path}: robot.model")
    if model_path.suffix.lower() not in (".urdf", ".xml", ".mjcf"):
        raise TaskError(f"{path}: robot.model: {model_path.name} is neither a URDF (.urdf) nor an MJCF (.xml)")
    srdf = None if posture.srdf is None else _resolve(head.package, posture.srdf, path.parent, f"{path}: posture.srdf")
    return Description(path, head, posture, feet, motors, default, model_path, srdf)


# --- the simulated MJCF --------------------------------------------------------------------------
def _package_paths(text: str, model: Path, where: str) -> str:
    """A URDF's ``package://NAME/rest`` made absolute: NAME is a folder above the model or beside one."""

    def resolve(match: re.Match) -> str:
        name, rest = match.group(1), match.group(2)
        for folder in model.parents:
            for candidate in (folder, folder / name):
                if candidate.name == name and candidate.is_dir():
                    return str(candidate / rest)
        raise ModelError(f'{where}: package "{name}" of "{match.group(0)}" is not a folder above or beside the model')

    return re.sub(r"package://([^/\"']+)/([^\"']+)", resolve, text)


def _urdf_spec(desc: Description) -> tuple[mujoco.MjSpec, dict[str, tuple[float, float]]]:
    """MuJoCo's reading of a URDF (its mesh paths made absolute), and each joint's (effort,
    velocity) limits."""
    where = f"{desc.file}: robot.model"
    text = _package_paths(desc.model_path.read_text(encoding="utf-8"), desc.model_path, where)
    limits = {}
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"{where}: {desc.model_path.name} is not valid XML: {exc}") from None
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is not None:
            limits[joint.get("name")] = (float(limit.get("effort", "nan")), float(limit.get("velocity", "nan")))
    for mujoco_tag in root.findall("mujoco"):
        root.remove(mujoco_tag)
    ET.SubElement(root, "mujoco").append(
        ET.Element("compiler", strippath="false", discardvisual="false", fusestatic="false")
    )
    try:
        spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except ValueError as exc:
        raise ModelError(f"{where}: MuJoCo cannot read it: {' '.join(str(exc).split())}") from None
    spec.option.timestep = 0.001
    return spec, limits


def _actuator_limits(model: mujoco.MjModel) -> dict[str, tuple[float, float]]:
    """Per joint driven by an MJCF motor (a direct torque: gain × gear × ctrl, no bias), the
    largest torque it gives (its ctrlrange, and its forcerange where that is tighter), and no
    speed limit: (torque, NaN)."""
    out = {}
    for i in range(model.nu):
        if model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT or model.actuator_biastype[i] != 0:
            continue
        gain = abs(model.actuator_gainprm[i, 0] * model.actuator_gear[i, 0])
        torque = gain * np.abs(model.actuator_ctrlrange[i]).max() if model.actuator_ctrllimited[i] else math.inf
        if model.actuator_forcelimited[i]:
            torque = min(torque, abs(model.actuator_gear[i, 0]) * np.abs(model.actuator_forcerange[i]).max())
        if math.isfinite(torque) and torque > 0:
            out[model.joint(model.actuator_trnid[i, 0]).name] = (float(torque), math.nan)
    return out


def _posture(desc: Description) -> tuple[dict[str, float], str]:
    """Locked joint values (joint → value) and where they came from."""
    values, source = {}, "0"
    if desc.srdf_path is not None:
        where = f"{desc.file}: posture.srdf"
        try:
            root = ET.fromstring(desc.srdf_path.read_text(encoding="utf-8"))
        except (ET.ParseError, UnicodeDecodeError) as exc:
            raise ModelError(f"{where}: {desc.srdf_path.name} is not valid XML: {exc}") from None
        states = {s.get("name"): s for s in root.iter("group_state")}
        if desc.posture.state not in states:
            raise TaskError(
                f"{desc.file}: posture.state: no group_state {desc.posture.state!r} in {desc.srdf_path.name}; "
                f"states: {', '.join(sorted(n for n in states if n)) or 'none'}"
            )
        for joint in states[desc.posture.state].iter("joint"):
            parts = joint.get("value", "").split()
            if joint.get("name") != SRDF_ROOT and len(parts) == 1:
                values[joint.get("name")] = float(parts[0])
        source = f"{desc.srdf_path.name} {desc.posture.state}"
    values.update(desc.posture.values)
    if desc.posture.values:
        source = f"{source} and [posture] values" if desc.srdf_path is not None else "[posture] values, the rest 0"
    return values, source


def _chain(spec: mujoco.MjSpec, base: mujoco.MjsBody, foot: mujoco.MjsBody) -> list:
    """The joints on the way from the base body down to the foot body, base first."""
    joints, body = [], foot
    while body.name != base.name:
        joints = list(body.joints) + joints
        body = body.parent
        if body is None or body.name == "world":
            return []
    return joints


def _planar_root(base: mujoco.MjsBody, model: mujoco.MjModel) -> tuple[str, str, str] | None:
    """The base's joints if they make it a planar robot's root: slide along x, slide along z and
    a hinge about y, in this order; None otherwise."""
    joints = list(base.joints)
    if len(joints) != 3:
        return None
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j.name) for j in joints]
    slide, hinge = int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)
    kinds = [int(model.jnt_type[i]) for i in ids]
    axes = [np.abs(model.jnt_axis[i]) for i in ids]
    expected = np.eye(3)[[0, 2, 1]]
    if kinds != [slide, slide, hinge] or any(np.abs(a - e).max() > 1e-9 for a, e in zip(axes, expected, strict=True)):
        return None
    return tuple(j.name for j in joints)


def _planar_legs(spec, model, base, root, legs, where) -> None:
    """Check a planar robot against what the planar phases take, and turn every hinge about -y
    (mjtraj's convention: a positive angle turns +x towards +z): a hinge about +y has its axis and
    range negated, which renames its coordinate and changes nothing else. The root hinge must be at
    the base's origin and the root's coordinates measure from there (the base's pos and the root
    joints' ref set to 0); the legs' bodies may sit anywhere in the plane (the hips below the root,
    a knee ahead of the hip, a foot frame ahead of its ankle: ``mjtraj.ik.planar_stance``), but not
    turned."""
    by_name = {j.name: j for j in spec.joints}

    def jid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    for name in (root[2], *legs["l"], *legs["r"]):
        if model.jnt_axis[jid(name)][1] > 0:
            by_name[name].axis = -np.asarray(model.jnt_axis[jid(name)])
            lo, hi = by_name[name].range  # in the file's unit (degrees unless compiler angle="radian")
            by_name[name].range = [-hi, -lo]
    anchor = model.jnt_pos[jid(root[2])]
    if np.abs(anchor[[0, 2]]).max() > 1e-9:
        raise TaskError(f"{where}: robot.model: the root hinge {root[2]!r} must be at the base body's origin")
    for side, names in legs.items():
        bodies = [model.body(model.jnt_bodyid[jid(n)]) for n in names]
        for body in bodies:
            if np.abs(body.quat - [1, 0, 0, 0]).max() > 1e-9:
                raise TaskError(
                    f"{where}: robot.model: the {SIDE_NAMES[side]} leg's body {body.name!r} is turned in its parent "
                    "(a planar leg's bodies keep the base's orientation at zero angles)"
                )
    for name in root:
        by_name[name].ref = 0.0
    base.pos = [0.0, 0.0, 0.0]  # the root coordinates (x, z) are then the root hinge's point


def _quat_mul(a, b):
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def _lock(spec, original, posture: dict, keep: set, base, desc: Description) -> list[str]:
    """Remove every joint not in ``keep`` (but the base's free joint), its body fixed where the
    joint at its posture value put it: x_parent = T_body J_1(q_1) J_2(q_2) ... in the body's joint
    order, J = the hinge's rotation about its anchor or the slide's translation. The locked joints'
    names."""
    where = f"{desc.file}"
    joint_names = {spec.joints[i].name for i in range(len(spec.joints))}
    strangers = sorted(set(posture) - joint_names)
    if strangers:
        raise TaskError(f"{where}: posture: no joint {strangers[0]!r} in {desc.model_path.name}")
    locked, poses = [], {}  # body id -> its (pos, quat) with the joints locked so far
    for joint in list(spec.joints):
        if joint.name in keep:
            continue
        body = joint.parent
        if joint.type == mujoco.mjtJoint.mjJNT_FREE:
            if body.name != base.name:
                raise TaskError(f"{where}: robot.model: body {body.name!r} has a free joint; only the base may")
            continue
        if body.name == base.name:
            raise TaskError(f"{where}: robot.base: the base {base.name!r} has a {joint.type.name} joint; it must float")
        jid = mujoco.mj_name2id(original, mujoco.mjtObj.mjOBJ_JOINT, joint.name)
        kind = int(original.jnt_type[jid])
        if kind not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise TaskError(f"{where}: robot.model: joint {joint.name!r} is a ball joint, which mjtraj cannot lock")
        value = posture.get(joint.name, 0.0)
        bid = int(original.jnt_bodyid[jid])
        pos, quat = poses.get(bid, (original.body_pos[bid].copy(), original.body_quat[bid].copy()))
        axis, anchor = original.jnt_axis[jid], original.jnt_pos[jid]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat)
        R = R.reshape(3, 3)
        if kind == int(mujoco.mjtJoint.mjJNT_HINGE):
            turn = np.zeros(4)
            mujoco.mju_axisAngle2Quat(turn, axis, value)
            Rj = np.zeros(9)
            mujoco.mju_quat2Mat(Rj, turn)
            pos = pos + R @ (anchor - Rj.reshape(3, 3) @ anchor)
            quat = _quat_mul(quat, turn)
        else:
            pos = pos + R @ (axis * value)
        poses[bid] = (pos, quat)
        body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
        body.pos, body.quat = pos, quat
        locked.append(joint.name)
        spec.delete(joint)
    return locked


@dataclass
class Generated:
    """What ``simulated_mjcf`` made: the MJCF text, the legs (side → joint names), the locked
    joints and the posture's source, and the constants that were defaulted (joint → fields)."""

    xml: str
    legs: dict[str, tuple[str, ...]]
    locked: tuple[str, ...]
    posture_source: str
    motors: dict[str, dict[str, float]]
    defaulted: dict[str, tuple[str, ...]]
    friction: float
    friction_defaulted: bool
    planar_root: tuple[str, ...] | None = None  # a planar robot's root joints (slide x, slide z, pitch)


def simulated_mjcf(desc: Description) -> Generated:
    """The MJCF mjtraj simulates and plans with, from a description (module docstring)."""
    where = f"{desc.file}"
    urdf = desc.model_path.suffix.lower() == ".urdf"
    if urdf:
        spec, limits = _urdf_spec(desc)
    else:
        try:
            spec = mujoco.MjSpec.from_file(str(desc.model_path))
        except ValueError as exc:
            raise ModelError(f"{where}: robot.model: MuJoCo cannot read it: {' '.join(str(exc).split())}") from None
        limits = {}
    try:
        original = spec.compile()
    except ValueError as exc:
        raise ModelError(f"{where}: robot.model: MuJoCo cannot compile it: {' '.join(str(exc).split())}") from None
    bodies = {b.name: b for b in spec.bodies}
    if desc.robot.base not in bodies:
        raise TaskError(f"{where}: robot.base: no body {desc.robot.base!r} in {desc.model_path.name}")
    base = bodies[desc.robot.base]
    root = _planar_root(base, original)
    planar = root is not None
    legs = {}
    for side, foot in desc.feet.items():
        key = f"{where}: feet.{SIDE_NAMES[side]}.frame"
        if foot.body not in bodies:
            raise TaskError(f"{key}: no body {foot.body!r} in {desc.model_path.name}")
        chain = _chain(spec, base, bodies[foot.body])
        if not chain:
            raise TaskError(f"{key}: body {foot.body!r} is not below the base {desc.robot.base!r}")
        hinges = [j for j in chain if j.type == mujoco.mjtJoint.mjJNT_HINGE]
        size = 3 if planar else 6
        if len(hinges) != size or len(chain) != size:
            names = ", ".join(j.name or "(unnamed)" for j in chain)
            raise TaskError(
                f"{key}: the leg from {desc.robot.base!r} to {foot.body!r} has {len(chain)} joints "
                f"({len(hinges)} hinges: {names}); a {'planar' if planar else '3D'} leg has {size} hinges"
            )
        legs[side] = tuple(j.name for j in chain)
    leg_joints = [j for side in SIDES for j in legs[side]]
    if planar:
        _planar_legs(spec, original, base, root, legs, where)
    # motor constants: the description, then the model, then the default motor model
    numerics = {original.numeric(i).name: np.array(original.numeric(i).data) for i in range(original.nnumeric)}
    actuated = [original.joint(original.actuator_trnid[i, 0]).name for i in range(original.nu)]
    model_motor: dict[str, dict[str, float]] = {j: {} for j in leg_joints}
    for f, key in zip(MOTOR_FIELDS, MOTOR_KEYS, strict=True):
        if key in numerics and numerics[key].size == len(actuated):
            for joint, value in zip(actuated, numerics[key], strict=True):
                if joint in model_motor:
                    model_motor[joint][f] = float(value)
    limits = _actuator_limits(original) | limits
    for joint in leg_joints:
        effort, velocity = limits.get(joint, (math.nan, math.nan))
        if effort > 0 and "torque_max" not in model_motor[joint]:
            model_motor[joint]["torque_max"] = effort
        if velocity > 0 and "speed_max" not in model_motor[joint]:
            model_motor[joint]["speed_max"] = velocity
    unknown = sorted(set(desc.motors) - set(leg_joints))
    if unknown:
        raise TaskError(f"{where}: motors.joints.{unknown[0]}: not a leg joint; leg joints: {', '.join(leg_joints)}")
    motors, defaulted = {}, {}
    for joint in leg_joints:
        given = desc.motors.get(joint, MotorSpec())
        values, missing = {}, []
        for f in MOTOR_FIELDS:
            value = getattr(given, f)
            if value is None:
                value = model_motor[joint].get(f)
            if value is None and getattr(desc.default_motor, f) is not None:
                value = getattr(desc.default_motor, f)
            if value is None:
                missing.append(f)
            values[f] = value
        for f in ("torque_max", "speed_max"):
            if values[f] is None:
                raise TaskError(
                    f"{where}: motors.joints.{joint}.{f}: not given, and the model has no limit to take it from"
                )
        if values["kem"] is None:
            values["kem"] = values["torque_max"] / DEFAULT_PEAK_CURRENT
        if values["resistance"] is None:
            loss = DEFAULT_LOSS_RATIO * values["torque_max"] * values["speed_max"]
            values["resistance"] = loss / (values["torque_max"] / values["kem"]) ** 2
        motors[joint] = values
        if missing:
            defaulted[joint] = tuple(missing)
    friction = desc.robot.friction
    friction_defaulted = False
    if friction is None:
        friction = float(numerics["friction"][0]) if "friction" in numerics else 0.8
        friction_defaulted = "friction" not in numerics
    posture, source = _posture(desc)
    locked = _lock(spec, original, posture, set(leg_joints) | set(root or ()), base, desc)
    floating = planar or any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in base.joints)
    if not floating:
        base.add_freejoint(name="root")
    # keyframes stay where they still fit: nothing locked, nothing added, the same motors
    same = floating and not locked and original.nu == len(leg_joints)
    for element in list(spec.actuators) + list(spec.sensors) + list(spec.numerics) + ([] if same else list(spec.keys)):
        spec.delete(element)
    for element in list(spec.equalities) + list(spec.tendons) + list(spec.excludes) + list(spec.pairs):
        spec.delete(element)
    if urdf:  # a URDF's collision geometry (MuJoCo's group 0): the soles replace it
        for geom in list(spec.geoms):
            if geom.group == 0 and geom.parent.name != "world":
                spec.delete(geom)
    # only the soles touch the floor
    floor = None
    for geom in spec.geoms:
        if geom.parent.name == "world" and geom.type == mujoco.mjtGeom.mjGEOM_PLANE:
            floor = geom
        else:
            geom.contype, geom.conaffinity = 0, 0
    if floor is None:
        floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
        floor.rgba = [0.85, 0.85, 0.85, 1]
    floor.contype, floor.conaffinity = 1, 1
    existing_sites = {s.name: s for s in spec.sites}
    for side, foot in desc.feet.items():
        body = bodies[foot.body]
        for geom in list(body.geoms):
            if geom.name == foot.sole_site:
                spec.delete(geom)
        centre = foot.sole_centre
        half = [(foot.sole_x[1] - foot.sole_x[0]) / 2, (foot.sole_y[1] - foot.sole_y[0]) / 2, SOLE_THICKNESS / 2]
        sole = body.add_geom(
            name=foot.sole_site,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=half,
            pos=centre + [0, 0, SOLE_THICKNESS / 2],
            rgba=[0.3, 0.3, 0.35, 1],
        )
        sole.contype, sole.conaffinity, sole.mass, sole.density = 1, 1, 0.0, 0.0
        for name, position in replace(foot, planar=planar).sites().items():
            if name in existing_sites:
                site = existing_sites[name]
                if site.parent.name != body.name or np.abs(np.asarray(site.pos) - position).max() > 1e-9:
                    raise TaskError(
                        f"{where}: feet.{SIDE_NAMES[side]}: the model has a site {name!r} elsewhere than mjtraj "
                        f"puts it ({position.tolist()} in {body.name!r}); rename it"
                    )
                continue
            body.add_site(name=name, pos=position, size=[0.008, 0.008, 0.008])
    for joint in leg_joints:
        limit = motors[joint]["torque_max"]
        spec.add_actuator(
            name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT, ctrllimited=1, ctrlrange=[-limit, limit]
        )
    for f, key in zip(MOTOR_FIELDS, MOTOR_KEYS, strict=True):
        spec.add_numeric(name=key, data=[motors[j][f] for j in leg_joints])
    spec.add_numeric(name="friction", data=[friction])
    spec.modelname = desc.robot.name
    try:
        compiled = spec.compile()
    except ValueError as exc:
        raise ModelError(f"{where}: the simulated model does not compile: {' '.join(str(exc).split())}") from None
    # every body's inertia written out, as MuJoCo computed it (from geoms where the model has no
    # <inertial>): pinocchio reads <inertial> only
    for body in spec.bodies:
        if body.name == "world" or not body.name:
            continue
        i = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_BODY, body.name)
        body.mass, body.ipos, body.iquat = compiled.body_mass[i], compiled.body_ipos[i], compiled.body_iquat[i]
        body.inertia, body.explicitinertial = compiled.body_inertia[i], True
        body.fullinertia = [np.nan] * 6  # the principal axes are in iquat now
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compile()
    return Generated(spec.to_xml(), legs, tuple(locked), source, motors, defaulted, friction, friction_defaulted, root)


def summary_lines(robot) -> list[str]:
    """What a description gave: the robot, its legs and which inverse model each takes, the soles,
    the locked joints, the motors (defaulted constants marked *), for ``mjtraj robot``."""
    from mjtraj.ik.leg_chain import LegChain

    made: Generated = robot.generated
    kind = f"planar (root {', '.join(made.planar_root)})" if made.planar_root else "3D (free-floating base)"
    lines = [
        f"{robot.path}: {robot.name}, {robot.total_mass:.2f} kg, {kind}, nq = {robot.pin_model.nq}, "
        f"{len(robot.actuated_joints)} motors",
        f"  locked: {len(made.locked)} joints at {made.posture_source}" if made.locked else "  locked: none",
    ]
    for side in SIDES:
        foot = robot.feet[side]
        if foot.planar:
            from mjtraj.ik.planar_stance import LegGeometry

            leg = LegGeometry.from_model(robot, side, 1e-3).leg
            ik = f"closed form (planar, hip-knee-ankle; thigh {leg.thigh:.3f} m, shank {leg.shank:.3f} m)"
            lines.append(f"  {SIDE_NAMES[side]} leg: {', '.join(robot.legs[side])}; inverse model {ik}")
            lines.append(
                f"  {SIDE_NAMES[side]} sole: heel to toe {foot.length:.3f} m, {-foot.sole_z:.3f} m below the ankle"
            )
            continue
        chain = LegChain.from_model(robot.pin_model, robot.legs[side], foot.body, 1e-3)
        closed = chain.closed_form()
        if closed is not None:
            ik = f"closed form (hip axes meet; thigh {closed.thigh:.3f} m, shank {closed.shank:.3f} m)"
        else:
            ik = f"numerical (Newton; reach {chain.reach:.3f} m)"
        lines.append(f"  {SIDE_NAMES[side]} leg: {', '.join(robot.legs[side])}; inverse model {ik}")
        length, width = foot.sole_x[1] - foot.sole_x[0], foot.sole_y[1] - foot.sole_y[0]
        lines.append(
            f"  {SIDE_NAMES[side]} sole: {length:.3f} x {width:.3f} m, {-foot.sole_z:.3f} m below {foot.body}'s origin"
        )
    lines.append(f"  sole friction μ = {made.friction:g}" + (" (defaulted)" if made.friction_defaulted else ""))
    lines.append("  motors (* defaulted):")
    lines.append(f"    {'joint':<28} {'R (ohm)':>9} {'K_em (N·m/A)':>13} {'u_max (N·m)':>12} {'speed_max (rad/s)':>18}")
    for joint in robot.actuated_joints:
        values, defaulted = made.motors[joint], made.defaulted.get(joint, ())
        cells = [f"{values[f]:.4g}" + ("*" if f in defaulted else " ") for f in MOTOR_FIELDS]
        lines.append(f"    {joint:<28} {cells[0]:>9} {cells[1]:>13} {cells[2]:>12} {cells[3]:>18}")
    if made.defaulted:
        lines.append(
            f"  * default motor model: K_em = u_max / {DEFAULT_PEAK_CURRENT:g} A, R such that the Joule loss at u_max "
            f"is {DEFAULT_LOSS_RATIO:g} u_max speed_max"
        )
    lines.append("  pinocchio and MuJoCo agree on the generated model (M, RNEA)")
    return lines
