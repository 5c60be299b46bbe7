"""Plan files: a trajectory from any planner, for a robot description, checked field by field.

A plan file is a NumPy ``.npz`` archive (docs/validation.md, "Plan files"). Its keys:

- ``t`` (S,) s, increasing; ``q`` (S, nq) in pinocchio's convention (a free joint's position,
  then its quaternion x y z w); ``qd`` (S, nv), a free joint's linear velocity in the base frame;
  ``qdd`` (S, nv), optional (central differences of ``qd`` where it is missing); ``u`` (S, nu)
  joint torques, N·m;
- ``joint_names`` (J,): the joints q covers, in its order, which must be the robot's (a floating
  base's joint may have another name: each tool names it its own way);
  ``actuated_joints`` (nu,): the joint of each column of ``u``, the robot's actuated joints in
  any order;
- the contacts, either per foot: ``feet`` (F,) the feet's frames (the description's
  ``feet.*.frame``), ``contact`` (S, F) bool (on the floor at the sample) and, where the planner
  has them, ``foot_wrenches`` (S, F, 6): the floor's force (N) and moment (N·m) on the foot about
  its frame's origin, in world axes; or per contact point as mjtraj writes them:
  ``contact_sites`` (P,), ``contact_forces`` (S, P, k) world N, ``contact_active`` (S, P), optional;
- ``mu``, ``f_min`` (optional): the planner's friction and least normal force (default the robot's
  friction, and 0 N).

mjtraj's own ``trajectory.npz`` is one. A foot's wrench becomes forces at its contact points (the
sole corners of a 3D foot, heel and toe of a planar one): the least-norm forces with that resultant
and moment. Where a plan has no forces, those its own motion needs are computed: the floating
base's rows of (1), M q̈ + h = Σ Jᵀ w over the feet on the floor, least-norm between feet in
double support. Either way the plan's dynamic consistency is reported: the largest residual of
(1) over all rows with the planned torques and forces.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from mjtraj.dynamics import inverse_dynamics
from mjtraj.errors import MjtrajError
from mjtraj.model import Robot

PER_FOOT = ("feet", "contact")
PER_POINT = ("contact_sites", "contact_forces")


class PlanFileError(MjtrajError):
    """A plan file that cannot be validated: one line naming the field."""


@dataclass(frozen=True)
class PlanFile:
    """A checked plan: ``arrays`` as trajectory.npz holds them (what validation reads), and what
    was derived: ``source`` (what the file gave), ``dynamics_residual_max`` (N or N·m)."""

    arrays: dict
    source: dict
    dynamics_residual_max: float


def read_plan_file(path: str | Path, robot: Robot) -> PlanFile:
    """Read and check a plan file against a robot; one line naming the field if it is wrong."""
    path = Path(path)
    if not path.is_file():
        raise PlanFileError(f"plan {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            raw = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as exc:
        raise PlanFileError(f"plan {path}: not a NumPy .npz archive ({exc})") from None
    return check_plan(raw, robot, str(path))


def _field(raw: dict, key: str, where: str, shape: tuple, kind: str = "float") -> np.ndarray:
    """raw[key] with the given shape (None: any size), finite; a one-line error otherwise."""
    if key not in raw:
        raise PlanFileError(f"{where}: {key} is missing")
    value = raw[key]
    if kind == "float":
        if not np.issubdtype(value.dtype, np.number) or np.issubdtype(value.dtype, np.complexfloating):
            raise PlanFileError(f"{where}: {key} holds {value.dtype}, not numbers")
        value = value.astype(float)
    elif kind == "bool":
        if value.dtype != bool and not np.issubdtype(value.dtype, np.integer):
            raise PlanFileError(f"{where}: {key} holds {value.dtype}, not booleans")
        if np.issubdtype(value.dtype, np.integer) and not np.isin(value, (0, 1)).all():
            raise PlanFileError(f"{where}: {key} holds values other than 0 and 1")
        value = value.astype(bool)
    elif kind == "str" and value.dtype.kind not in "US":
        raise PlanFileError(f"{where}: {key} holds {value.dtype}, not names")
    expected = tuple(shape)
    if value.ndim != len(expected) or any(e is not None and e != s for e, s in zip(expected, value.shape, strict=True)):
        want = (
            "(" + ", ".join("n" if e is None else str(e) for e in expected) + ("," if len(expected) == 1 else "") + ")"
        )
        raise PlanFileError(f"{where}: {key} has shape {value.shape}, expected {want}")
    if kind == "float" and not np.all(np.isfinite(value)):
        bad = np.argwhere(~np.isfinite(value))[0]
        raise PlanFileError(f"{where}: {key} is not finite at index {tuple(int(i) for i in bad)}")
    return value


def _scalar(raw: dict, key: str, where: str, default: float, low: float) -> float:
    if key not in raw:
        return default
    value = raw[key]
    if value.shape != () or not np.issubdtype(value.dtype, np.number) or not np.isfinite(value) or value < low:
        raise PlanFileError(f"{where}: {key} must be a finite number ≥ {low:g}, got {value!r}")
    return float(value)


def _names(value: np.ndarray) -> list[str]:
    return [str(v) for v in value]


def check_plan(raw: dict, robot: Robot, where: str = "plan") -> PlanFile:
    """The plan's arrays checked against the robot and put in trajectory.npz's form."""
    model = robot.pin_model
    t = _field(raw, "t", where, (None,))
    S = len(t)
    if S < 2:
        raise PlanFileError(f"{where}: t has {S} sample(s), at least 2 are needed")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise PlanFileError(f"{where}: t is not increasing (t[{i}] = {t[i]:.6g}, t[{i + 1}] = {t[i + 1]:.6g})")
    joints = _names(_field(raw, "joint_names", where, (None,), "str"))
    expected = list(model.names[1:])
    if (
        robot.free_joints
        and robot.free_joints[0] == (0, 0)
        and joints[:1] != expected[:1]
        and len(joints) == len(expected)
    ):
        joints = expected[:1] + joints[1:]  # a floating base's joint has a name of each tool's choosing
    if joints != expected:
        extra = [j for j in joints if j not in expected]
        missing = [j for j in expected if j not in joints]
        if extra or missing:
            what = f"not joints of robot {robot.name}: {', '.join(extra)}" if extra else ""
            what += ("; " if what else "") + (f"missing: {', '.join(missing)}" if missing else "")
        else:
            i = next(i for i, (a, b) in enumerate(zip(joints, expected, strict=True)) if a != b)
            what = f"joint {i} is {joints[i]}, robot {robot.name} has {expected[i]} there"
        raise PlanFileError(f"{where}: joint_names do not match robot {robot.name}: {what}")
    q = _field(raw, "q", where, (S, model.nq))
    v = _field(raw, "qd", where, (S, model.nv))
    a = _field(raw, "qdd", where, (S, model.nv)) if "qdd" in raw else np.gradient(v, t, axis=0)
    for qa, _ in robot.free_joints:  # pinocchio's quaternion (x y z w) at qa + 3
        norm = np.linalg.norm(q[:, qa + 3 : qa + 7], axis=1)
        if np.any(np.abs(norm - 1.0) > 1e-6):
            i = int(np.argmax(np.abs(norm - 1.0)))
            raise PlanFileError(
                f"{where}: q's base quaternion (columns {qa + 3}-{qa + 6}) has norm {norm[i]:.6g} at sample {i}"
            )
        q = q.copy()
        q[:, qa + 3 : qa + 7] /= norm[:, None]
    actuated = _names(_field(raw, "actuated_joints", where, (None,), "str"))
    if sorted(actuated) != sorted(robot.actuated_joints):
        extra = sorted(set(actuated) - set(robot.actuated_joints))
        missing = sorted(set(robot.actuated_joints) - set(actuated))
        raise PlanFileError(
            f"{where}: actuated_joints do not match robot {robot.name}'s motors"
            + (f"; not motors: {', '.join(extra)}" if extra else "")
            + (f"; missing: {', '.join(missing)}" if missing else "")
            + ("; a joint is named twice" if not extra and not missing else "")
        )
    u = _field(raw, "u", where, (S, len(actuated)))
    u = u[:, [actuated.index(j) for j in robot.actuated_joints]]  # in the robot's motor order
    mu = _scalar(raw, "mu", where, _robot_friction(robot), 0.0)
    f_min = _scalar(raw, "f_min", where, 0.0, 0.0)
    arrays = {"t": t, "q": q, "qd": v, "qdd": a, "u": u, "joint_names": np.array(expected)}
    arrays["actuated_joints"] = np.array(robot.actuated_joints)
    source = {"joints": len(joints), "samples": S, "duration": float(t[-1] - t[0]), "accelerations": "qdd" in raw}
    if all(k in raw for k in PER_POINT):
        sites, forces, active = _per_point(raw, robot, where, S)
        source["contacts"] = "per point (contact_sites, contact_forces)"
    elif all(k in raw for k in PER_FOOT):
        sites, forces, active, given = _per_foot(raw, robot, where, t, q, v, a)
        source["contacts"] = "per foot (feet, contact" + (", foot_wrenches)" if given else "); forces from the motion")
    elif robot.feet is None and not any(k in raw for k in PER_FOOT + PER_POINT):
        sites, forces, active = (), None, None  # a fixed base: no contacts
        source["contacts"] = "none"
    else:
        per_foot = any(k in raw for k in (*PER_FOOT, "foot_wrenches"))
        per_point = any(k in raw for k in (*PER_POINT, "contact_active"))
        if per_foot and not per_point:
            missing = [k for k in PER_FOOT if k not in raw]
            what = f"{', '.join(missing)} missing (contacts per foot: feet, contact and, optionally, foot_wrenches)"
        elif per_point and not per_foot:
            missing = [k for k in PER_POINT if k not in raw]
            what = f"{', '.join(missing)} missing (contacts per point: contact_sites, contact_forces)"
        elif per_foot:
            what = "the contacts are given both per foot and per point: give one of them"
        else:
            what = "no contacts (feet and contact, or contact_sites and contact_forces) for a robot with feet"
        raise PlanFileError(f"{where}: {what}")
    if sites:
        arrays |= {"contact_sites": np.array(sites), "contact_forces": forces, "mu": np.array(mu)}
        arrays |= {"f_min": np.array(f_min), "contact_active": active}
    residual = _dynamics_residual(robot, arrays, sites, forces)
    return PlanFile(arrays, source, residual)


def _robot_friction(robot: Robot) -> float:
    try:
        return float(robot.numeric("friction")[0])
    except MjtrajError:
        return 1.0


def _per_point(raw, robot: Robot, where: str, S: int):
    sites = _names(_field(raw, "contact_sites", where, (None,), "str"))
    known = [s for foot in (robot.feet or {}).values() for s in foot.contact_sites]
    for s in sites:
        if s not in known:
            raise PlanFileError(
                f"{where}: contact_sites: {s} is not a contact point of robot {robot.name} ({', '.join(known)})"
            )
    k = 2 if robot.feet and next(iter(robot.feet.values())).planar else 3
    forces = _field(raw, "contact_forces", where, (S, len(sites), k))
    active = (
        _field(raw, "contact_active", where, (S, len(sites)), "bool")
        if "contact_active" in raw
        else np.ones((S, len(sites)), dtype=bool)
    )
    return tuple(sites), forces, active


def _feet_of(raw, robot: Robot, where: str):
    if robot.feet is None:
        raise PlanFileError(f"{where}: feet: robot {robot.name} has no feet (its description names none)")
    frames = {foot.body: foot for foot in robot.feet.values()}
    out = []
    for name in _names(_field(raw, "feet", where, (None,), "str")):
        if name not in frames:
            raise PlanFileError(f"{where}: feet: {name} is not a foot of robot {robot.name} ({', '.join(frames)})")
        out.append(frames[name])
    if len({f.body for f in out}) != len(out):
        raise PlanFileError(f"{where}: feet: a foot is named twice")
    return out


def _foot_jacobians(robot: Robot, feet, q: np.ndarray):
    """Per sample and foot: the foot frame's Jacobian (6, nv) at its origin in world axes, and the
    positions of its contact points relative to that origin (P_f, 3), from pinocchio."""
    model = robot.pin_model
    data = model.createData()
    ids = [model.getBodyId(f.body) for f in feet]
    point_ids = [[robot.frame_id(s) for s in f.contact_sites] for f in feet]
    S = q.shape[0]
    J = np.zeros((S, len(feet), 6, model.nv))
    offsets = [np.zeros((S, len(f.contact_sites), 3)) for f in feet]
    for k in range(S):
        pin.computeJointJacobians(model, data, q[k])
        pin.updateFramePlacements(model, data)
        for i, fid in enumerate(ids):
            J[k, i] = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            origin = data.oMf[fid].translation
            for j, pid in enumerate(point_ids[i]):
                offsets[i][k, j] = data.oMf[pid].translation - origin
    return J, offsets


def _wrench_rows(planar: bool) -> list[int]:
    """The wrench components (f_x f_y f_z τ_x τ_y τ_z) a foot exerts: all six, or a planar
    robot's f_x, f_z and τ_y."""
    return [0, 2, 4] if planar else list(range(6))


def _per_foot(raw, robot: Robot, where: str, t, q, v, a):
    feet = _feet_of(raw, robot, where)
    S, F = len(t), len(feet)
    contact = _field(raw, "contact", where, (S, F), "bool")
    planar = feet[0].planar
    rows = _wrench_rows(planar)
    J, offsets = _foot_jacobians(robot, feet, q)
    given = "foot_wrenches" in raw
    if given:
        wrenches = _field(raw, "foot_wrenches", where, (S, F, 6))
        off = np.abs(wrenches) * ~contact[:, :, None]
        if np.any(off > 1e-9):
            k, i = (int(x) for x in np.argwhere(off.max(axis=2) > 1e-9)[0])
            raise PlanFileError(
                f"{where}: foot_wrenches: foot {feet[i].body} is off the floor at sample {k} but carries a wrench"
            )
    else:
        wrenches = _wrenches_from_motion(robot, contact, J, rows, q, v, a)
    # each foot's wrench as forces at its contact points: least-norm, same resultant and moment
    k_dim = 2 if planar else 3
    axes = [0, 2] if planar else [0, 1, 2]
    sites, forces = [], []
    for i, foot in enumerate(feet):
        r = offsets[i]  # (S, P, 3)
        P = r.shape[1]
        A = np.zeros((S, 6, 3 * P))
        for j in range(P):
            A[:, :3, 3 * j : 3 * j + 3] = np.eye(3)
            A[:, 3:, 3 * j : 3 * j + 3] = _skew(r[:, j])  # moment of f at r: r × f
        cols = [3 * j + c for j in range(P) for c in axes]
        A = A[:, rows][:, :, cols]
        f = np.einsum("sij,sj->si", np.linalg.pinv(A), wrenches[:, i, rows])
        forces.append(f.reshape(S, P, k_dim))
        sites += list(foot.contact_sites)
    forces = np.concatenate(forces, axis=1)
    active = np.concatenate(
        [np.repeat(contact[:, [i]], len(f.contact_sites), axis=1) for i, f in enumerate(feet)], axis=1
    )
    return tuple(sites), forces, active, given


def _skew(r: np.ndarray) -> np.ndarray:
    """[r]× for each row of r (S, 3) → (S, 3, 3)."""
    out = np.zeros((len(r), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -r[:, 2], r[:, 1]
    out[:, 1, 0], out[:, 1, 2] = r[:, 2], -r[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -r[:, 1], r[:, 0]
    return out


def _inverse_dynamics(robot: Robot, q, v, a) -> np.ndarray:
    model = robot.pin_model
    return inverse_dynamics(model, model.createData(), q, v, a, derivatives=False).u


def _root_rows(robot: Robot) -> np.ndarray:
    return np.setdiff1d(np.arange(robot.pin_model.nv), robot.actuated_v_index)


def _wrenches_from_motion(robot: Robot, contact, J, rows, q, v, a) -> np.ndarray:
    """The feet's wrenches (S, F, 6) that the plan's motion needs: the unactuated rows of (1),
    M q̈ + h = Σ_f J_fᵀ w_f over the feet on the floor, least-norm where two feet share the load."""
    tau = _inverse_dynamics(robot, q, v, a)
    root = _root_rows(robot)
    S, F = contact.shape
    out = np.zeros((S, F, 6))
    for k in range(S):
        on = np.flatnonzero(contact[k])
        if not len(on):
            continue
        B = np.concatenate([J[k, i][np.ix_(rows, root)].T for i in on], axis=1)  # (root, |rows| per foot)
        w = np.linalg.lstsq(B, tau[k, root], rcond=None)[0].reshape(len(on), len(rows))
        out[k, on[:, None], rows] = w
    return out


def _dynamics_residual(robot: Robot, arrays: dict, sites, forces) -> float:
    """max over samples and rows of |M q̈ + h - Sᵀ u - Σ J_pᵀ f_p| (N or N·m)."""
    q, v, a, u = arrays["q"], arrays["qd"], arrays["qdd"], arrays["u"]
    model = robot.pin_model
    data = model.createData()
    tau = _inverse_dynamics(robot, q, v, a)
    tau[:, robot.actuated_v_index] -= u
    if sites:
        ids = [robot.frame_id(s) for s in sites]
        axes = [0, 2] if forces.shape[2] == 2 else [0, 1, 2]
        for k in range(len(q)):
            pin.computeJointJacobians(model, data, q[k])
            pin.updateFramePlacements(model, data)
            for j, fid in enumerate(ids):
                Jp = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[axes]
                tau[k] -= Jp.T @ forces[k, j]
    return float(np.abs(tau).max())
