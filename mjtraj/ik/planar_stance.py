"""A planar biped's joint motion from its pelvis motion with both feet fixed (double support), or
with one foot fixed and the other moving (single support): reduced coordinates.

The pelvis pose z = (x, z, pitch) is the planar root's coordinates themselves; with ``swing`` the
task continues with the swing ankle's (x, z) and the swing foot's pitch. Each leg follows from
the planar leg's inverse model (19), from the hip (the pelvis origin) to its ankle: a fixed
ankle's point, or the swing ankle. The inverse exists while each hip-ankle distance stays below
thigh + shank (20); the optimizer keeps it ε below (23).

For the full formulation (II-C) the fixed feet are equalities (12) in q: per foot its sole
point's (x, z) and its pitch, with their first and second time derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.description import SIDES
from mjtraj.errors import ModelError
from mjtraj.ik.inverse import TaskMotion
from mjtraj.ik.planar_leg import PlanarLeg
from mjtraj.kinematics import PlanarPoint
from mjtraj.model import Robot

# ankle - hip as an affine function of the pelvis (x, z, pitch)
HIP_TO_ANKLE = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _turned(c: np.ndarray, angle: np.ndarray, order: int) -> np.ndarray:
    """The ``order``-th derivative of R(α) c with respect to α, at α = ``angle`` (S,): R(α) turns
    (x, z) by α from +x towards +z, and each derivative is a quarter turn more. (S, 2)."""
    a = angle + order * np.pi / 2
    cos, sin = np.cos(a), np.sin(a)
    return np.stack([c[0] * cos - c[1] * sin, c[0] * sin + c[1] * cos], axis=1)


@dataclass(frozen=True)
class LegGeometry:
    """A planar leg as the model has it: the hip joint in the root hinge's frame (``hip``), the
    thigh and shank as two links (``leg``, with their lengths and angles), and the foot frame's
    origin in the ankle joint's frame (``foot``); all (x, z), m."""

    leg: PlanarLeg
    hip: np.ndarray
    foot: np.ndarray

    @classmethod
    def from_model(cls, robot: Robot, side: str, epsilon: float) -> LegGeometry:
        model = robot.pin_model
        root = model.getJointId(robot.generated.planar_root[2])
        ids = [model.getJointId(j) for j in robot.legs[side]]
        for parent, jid in zip([root, *ids[:-1]], ids, strict=True):
            if model.parents[jid] != parent:
                names = model.names[jid], model.names[parent]
                raise ModelError(f"model {robot.name}: leg {side}: {names[0]} does not follow {names[1]}")
        foot = model.frames[robot.frame_id(robot.feet[side].body, pin.FrameType.BODY)]
        if foot.parentJoint != ids[-1] or not np.allclose(foot.placement.rotation, np.eye(3)):
            raise ModelError(f"model {robot.name}: leg {side}: the foot frame must be the ankle's body, not turned")
        d1, d2 = (model.jointPlacements[j].translation[[0, 2]] for j in ids[1:])
        if min(np.linalg.norm(d1), np.linalg.norm(d2)) < 1e-6:
            raise ModelError(f"model {robot.name}: leg {side}: the knee must be apart from the hip and the ankle")
        leg = PlanarLeg(
            float(np.linalg.norm(d1)),
            float(np.linalg.norm(d2)),
            knee=-1,
            epsilon=epsilon,
            thigh_angle=float(np.arctan2(d1[1], d1[0])),
            shank_angle=float(np.arctan2(d2[1], d2[0])),
        )
        hip = model.jointPlacements[ids[0]].translation[[0, 2]].copy()
        return cls(leg, hip, foot.placement.translation[[0, 2]].copy())


@dataclass(frozen=True)
class PlanarFeet:
    """Feet flat with their ankles (the foot frames' origins) at ``ankles`` (side → (x, z)); with
    ``swing`` ("l" or "r") that foot moves instead, by the last three task coordinates.
    ``epsilon``: the margin of (23), m."""

    robot: Robot
    ankles: dict
    epsilon: float = 1e-3
    swing: str | None = None

    @property
    def n_z(self) -> int:
        return 3 if self.swing is None else 6

    @cached_property
    def geometry(self) -> dict[str, LegGeometry]:
        return {side: LegGeometry.from_model(self.robot, side, self.epsilon) for side in SIDES}

    @cached_property
    def legs(self) -> dict[str, PlanarLeg]:
        return {side: g.leg for side, g in self.geometry.items()}

    @cached_property
    def fixed(self) -> dict[str, np.ndarray]:
        """The fixed feet's ankle points."""
        return {s: np.asarray(a, dtype=float) for s, a in self.ankles.items() if s != self.swing}

    @cached_property
    def q_order(self) -> np.ndarray:
        """Where (root x, z, pitch, left leg, right leg) sit in the model's q (= q̇)."""
        model, root = self.robot.pin_model, self.robot.generated.planar_root
        names = (*root, *self.robot.legs["l"], *self.robot.legs["r"])
        return np.array([model.joints[model.getJointId(n)].idx_q for n in names])

    def leg_map(self, side: str, z: np.ndarray, order: int = 3):
        """The leg's ankle joint relative to its hip joint, p = G(z) (S, 2), and its derivatives up
        to ``order``: G1 (S, 2, n_z), G2 (S, 2, n_z, n_z), G3 (None where G is affine); and the
        task coordinate of the foot's pitch (None: flat on the floor).

        p = (foot origin - R(ψ) foot) - (root + R(θ) hip), the foot origin fixed or the swing
        ankle z[:, 3:5] with ψ = z[:, 5]; R(θ) c is nonlinear in the pitches only."""
        g, S = self.geometry[side], z.shape[0]
        Y = np.zeros((2, self.n_z))
        Y[:, :3] = HIP_TO_ANKLE
        turns = [(2, g.hip)]  # (pitch coordinate, offset it turns)
        if side == self.swing:
            Y[:, 3:5] = np.eye(2)
            y0, pitch_row = np.zeros(2), 5
            turns.append((5, g.foot))
        else:
            y0, pitch_row = self.fixed[side] - g.foot, None
        p = y0 + z @ Y.T
        turns = [(k, c) for k, c in turns if np.any(c)]
        if not turns:
            return p, Y, None, None, pitch_row
        G1 = np.broadcast_to(Y, (S, 2, self.n_z)).copy()
        G2 = np.zeros((S, 2, self.n_z, self.n_z))
        G3 = np.zeros((S, 2, self.n_z, self.n_z, self.n_z)) if order >= 3 else None
        for k, c in turns:
            p = p - _turned(c, z[:, k], 0)
            G1[:, :, k] -= _turned(c, z[:, k], 1)
            G2[:, :, k, k] -= _turned(c, z[:, k], 2)
            if G3 is not None:
                G3[:, :, k, k, k] -= _turned(c, z[:, k], 3)
        return p, G1, G2, G3, pitch_row

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The inverse model's existence domain (23): the legs' reach (S, 2), ≤ 0 inside, and
        d/dz. The closed form holds wherever (20) does, whatever the feet's pitch."""
        return self.leg_reach(z)

    def leg_reach(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) per leg, |hip - ankle| - (A + B) + ε (S, 2), and d/dz (S, 2, n_z)."""
        z = np.atleast_2d(z)
        values, grads = np.zeros((z.shape[0], 2)), np.zeros((z.shape[0], 2, self.n_z))
        for i, side in enumerate(SIDES):
            p, G1, *_ = self.leg_map(side, z, order=1)
            value, dp = self.legs[side].reach(p)
            values[:, i], grads[:, i] = value, (dp @ G1 if G1.ndim == 2 else np.einsum("sc,scm->sm", dp, G1))
        return values, grads

    def pinocchio_motion(self, z, zd, zdd, jacobian: bool = True) -> TaskMotion:
        """q = (pelvis, left leg, right leg) at the model's addresses, and its Jacobians with
        respect to the task coordinates."""
        parts = []
        for side in SIDES:
            p, G1, G2, G3, pitch_row = self.leg_map(side, z, order=3 if jacobian else 2)
            parts.append(
                self.legs[side].motion_of(
                    p, G1, G2, G3, z, zd, zdd, pitch_row=2, foot_pitch_row=pitch_row, jacobian=jacobian
                )
            )
        return _stack_motion(z[:, :3], zd[:, :3], zdd[:, :3], parts, self.n_z, self.q_order)

    def clamp(self, z: np.ndarray) -> np.ndarray:
        """Pelvis pulled back within reach of every ankle (for baselines; counted)."""
        z = z.copy()
        for side in SIDES:
            leg = self.legs[side]
            p = self.leg_map(side, z, order=1)[0]
            r = np.linalg.norm(p, axis=1)
            limit = leg.thigh + leg.shank - 0.5 * self.epsilon
            far = r > limit
            z[far, :2] += p[far] * (1.0 - limit / r[far])[:, None]  # the hips move with the pelvis
        return z

    # --- full formulation (II-C) ------------------------------------------------------------
    def leg_existence(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) from the joints: per leg, |hip - ankle| - (A + B) + ε, where |hip - ankle|² =
        A² + B² + 2AB cos(knee). The reduced formulation keeps it by its domain; the full one must
        be held to it too, or it straightens the knees the reduced one may not (S, 2) and d/dq
        (S, 2, nv)."""
        model = self.robot.pin_model
        values, jac = np.zeros((q.shape[0], 2)), np.zeros((q.shape[0], 2, model.nv))
        for i, side in enumerate(SIDES):
            leg = self.legs[side]
            joint = model.joints[model.getJointId(self.robot.legs[side][1])]
            A, B, theta = leg.thigh, leg.shank, leg.knee_bend(q[:, joint.idx_q])
            reach = np.sqrt(A**2 + B**2 + 2 * A * B * np.cos(theta))
            values[:, i] = reach - (A + B) + leg.epsilon
            jac[:, i, joint.idx_v] = -A * B * np.sin(theta) / reach
        return values, jac

    @property
    def equality_orders(self) -> tuple[int, ...]:
        """Per fixed foot: (x, z, pitch) × (g, G q̇, G q̈ + Ġ q̇)."""
        return (0, 0, 0, 1, 1, 1, 2, 2, 2) * len(self.fixed)

    def _sole(self, side: str, ankle: np.ndarray):
        """A foot's sole point (as a planar chain), its target on the floor, its pitch row."""
        sole = self.robot.feet[side].sole_site
        point = PlanarPoint.from_model(self.robot.pin_model, self.robot.frame_id(sole))
        target = ankle + self.robot.site_position_in_body(sole)[[0, 2]]
        pitch = np.zeros(self.robot.pin_model.nv)
        pitch[list(point.hinges)] = 1.0  # foot pitch = θ + hip + knee + ankle
        return point, target, pitch

    def equalities(self, q, v, a):
        """(12) for the fixed feet, flat: per foot, g = (sole x, sole z, foot pitch) - target, G q̇,
        G q̈ + Ġ q̇: (S, 9 per foot) and d/d(q, q̇, q̈)."""
        S, nv = q.shape
        values, jacs = [], []
        for side, ankle in self.fixed.items():
            point, target, pitch = self._sole(side, ankle)
            p, J, H, T = point.derivatives(q, order=3)
            Hv = np.einsum("scij,sj->sci", H, v)
            acc = np.einsum("scj,sj->sc", J, a) + np.einsum("sci,si->sc", Hv, v)
            pos = [p - target, np.einsum("scj,sj->sc", J, v), acc]
            ang = [q @ pitch, v @ pitch, a @ pitch]
            for order in range(3):
                values += [pos[order], ang[order][:, None]]
                jp = np.zeros((S, 2, 3 * nv))
                if order == 0:
                    jp[:, :, :nv] = J
                elif order == 1:
                    jp[:, :, :nv], jp[:, :, nv : 2 * nv] = Hv, J
                else:
                    jp[:, :, :nv] = np.einsum("scijk,sj,sk->sci", T, v, v) + np.einsum("scij,sj->sci", H, a)
                    jp[:, :, nv : 2 * nv], jp[:, :, 2 * nv :] = 2.0 * Hv, J
                ja = np.zeros((S, 1, 3 * nv))
                ja[:, 0, order * nv : (order + 1) * nv] = pitch
                jacs += [jp, ja]
        return np.concatenate(values, axis=1), np.concatenate(jacs, axis=1)


def _stack_motion(root_z, root_zd, root_zdd, parts, n_z: int, order: np.ndarray) -> TaskMotion:
    """q = (pelvis, left leg, right leg), the pelvis being the first three task coordinates, put
    at the model's addresses ``order``."""

    def cat(root, key):
        stacked = np.concatenate([root] + [getattr(m, key) for m in parts], axis=1)
        out = np.empty_like(stacked)
        out[:, order] = stacked
        return out

    q, qd, qdd = cat(root_z, "q"), cat(root_zd, "qd"), cat(root_zdd, "qdd")
    if parts[0].dq_dz is None:  # asked for without Jacobians
        return TaskMotion(q, qd, qdd)
    S = root_z.shape[0]
    eye = np.zeros((S, 3, n_z))
    eye[:, :, :3] = np.eye(3)
    zero = np.zeros((S, 3, n_z))
    return TaskMotion(
        q=q,
        qd=qd,
        qdd=qdd,
        dq_dz=cat(eye, "dq_dz"),
        dqd_dz=cat(zero, "dqd_dz"),
        dqdd_dz=cat(zero, "dqdd_dz"),
        dqdd_dzd=cat(zero, "dqdd_dzd"),
    )
