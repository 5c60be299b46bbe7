"""A 3D leg as the model has it: six hinges from the base frame to the foot frame, with a numerical
inverse model, and the closed form (``mjtraj.ik.leg6``) where the geometry allows it.

The chain is read from pinocchio's model: each hinge's placement in its parent's frame, its axis
in its own frame, and the foot frame's placement in the last hinge's. Nothing is assumed of the
order or direction of the axes or of the link offsets.

The inverse model solves forward(q) = (p_foot, R_foot) by Newton's method on the foot pose, with
the geometric Jacobian (six hinges, a square system), from a seed with the knee (the fourth
hinge) bent the way its limits allow: so it stays on the branch with that knee sign, the one a
walking robot uses, and it is deterministic (the same pose gives the same angles, whatever was
solved before or beside it: each sample is solved on its own, in compiled code,
``mjtraj.ik.newton``). A pose it does not reach to 1e-12 in ``NEWTON_ITERATIONS`` steps, or
reaches only through a Jacobian whose smallest singular value is under ``SINGULAR_FLOOR`` (a
stretched knee), gives NaN: out of the domain, as the closed form's. The derivatives (21)-(22)
do not depend on how the angles were found: ``mjtraj.ik.inverse`` takes them from the forward
model.

The existence condition (23) is the reach: the distance from the first hinge's origin (fixed in
the base) to the foot frame's origin (fixed in the foot) stays ε below its largest value over the
knee's range, the other hinges at zero. Where the hip axes do not meet (G1's), other hinges can
stretch the leg a little further: the bound is conservative there, and a pose Newton does not
reach is out of the domain all the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.errors import ModelError
from mjtraj.ik.leg6 import Leg6

NEWTON_ITERATIONS = 30
NEWTON_TOLERANCE = 1e-12  # m and rad on the foot pose
SINGULAR_FLOOR = 1e-3  # smallest singular value of the leg Jacobian at a solution, m
KNEE = 3  # the knee is the fourth hinge: three at the hip, one at the knee, two at the ankle
KNEE_SEED = 0.6  # rad, the seed's knee bend
NEWTON_STEP = 0.5  # rad, the largest step of an angle


def leg_chains(robot, epsilon: float) -> dict:
    """Each leg of a robot description's 3D robot (side → LegChain); ModelError for a model file
    or a planar robot, which have none."""
    if robot.feet is None or robot.feet["l"].planar:
        raise ModelError(
            f"model {robot.name}: a 3D phase needs the description of a 3D robot (robots/NAME.toml with a "
            "floating base, its feet and 6-hinge legs)"
        )
    model = robot.pin_model
    return {s: LegChain.from_model(model, robot.legs[s], robot.feet[s].body, epsilon) for s in robot.legs}


@dataclass(frozen=True)
class LegChain:
    """Six hinges from the base frame to the foot frame; ε is the margin of (23), m."""

    placements: tuple  # per hinge (R (3, 3), p (3,)) in its parent's frame (the first: the base's)
    axes: np.ndarray  # (6, 3) unit axes, each in its hinge's frame
    foot: tuple  # (R, p) of the foot frame in the last hinge's frame
    lower: np.ndarray  # (6,) joint limits, rad
    upper: np.ndarray
    joint_ids: tuple[int, ...]  # pinocchio joint ids, base to foot
    epsilon: float = 1e-3

    @classmethod
    def from_model(cls, model: pin.Model, joints: tuple[str, ...], foot_frame: str, epsilon: float) -> LegChain:
        """The chain of the named joints (base to foot) and the foot body's frame."""
        ids = tuple(model.getJointId(j) for j in joints)
        placements, axes = [], []
        for k, jid in enumerate(ids):
            if k > 0 and model.parents[jid] != ids[k - 1]:
                raise ModelError(f"leg joints {joints}: {joints[k]} does not follow {joints[k - 1]}")
            jm = model.joints[jid]
            short = jm.shortname()
            if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
                axis = np.eye(3)["XYZ".index(short[-1])]
            elif "RevoluteUnaligned" in short and "Unbounded" not in short:
                axis = np.asarray(jm.extract().axis, dtype=float)
            else:
                raise ModelError(f"leg joint {joints[k]}: a {short}, not a hinge")
            M = model.jointPlacements[jid]
            placements.append((M.rotation.copy(), M.translation.copy()))
            axes.append(axis / np.linalg.norm(axis))
        fid = model.getFrameId(foot_frame, pin.FrameType.BODY)
        if fid >= len(model.frames) or model.frames[fid].parentJoint != ids[-1]:
            raise ModelError(f"foot frame {foot_frame}: not carried by the leg's last joint {joints[-1]}")
        F = model.frames[fid].placement
        idx_q = [model.joints[j].idx_q for j in ids]
        return cls(
            tuple(placements),
            np.array(axes),
            (F.rotation.copy(), F.translation.copy()),
            model.lowerPositionLimit[idx_q].copy(),
            model.upperPositionLimit[idx_q].copy(),
            ids,
            epsilon,
        )

    # --- forward model --------------------------------------------------------------------------
    def forward(self, p_base, R_base, q):
        """The foot's origin (S, 3) and orientation (S, 3, 3), for base poses (S, 3), (S, 3, 3) and
        angles q (S, 6)."""
        q = np.atleast_2d(q)
        S = q.shape[0]
        Rp, RK, RK2, pp, _, Rf, pf = self.newton_constants
        angles = np.ascontiguousarray(q.T)[:, :, None, None]  # (6, S, 1, 1)
        local = Rp[:, None] + np.sin(angles) * RK[:, None] + (1 - np.cos(angles)) * RK2[:, None]  # R_k turn_k
        R = np.broadcast_to(R_base, (S, 3, 3))
        p = np.broadcast_to(p_base, (S, 3))
        for k in range(6):
            p = p + R @ pp[k]
            R = R @ local[k]
        return p + R @ pf, R @ Rf

    @cached_property
    def hip(self) -> np.ndarray:
        """The first hinge's origin in the base frame, m."""
        return self.placements[0][1]

    @cached_property
    def reach(self) -> float:
        """The largest distance from the hip to the foot origin over the knee's range (the other
        hinges at zero), m."""
        knee = np.linspace(max(self.lower[KNEE], -np.pi), min(self.upper[KNEE], np.pi), 721)
        q = np.zeros((knee.size, 6))
        q[:, KNEE] = knee
        p, _ = self.forward(np.zeros(3), np.eye(3), q)
        return float(np.linalg.norm(p - self.hip, axis=1).max())

    def margin(self, p_base, R_base, p_foot, R_foot):
        """(23): |hip - foot| - reach + ε per sample, ≤ 0 inside the domain."""
        hip = p_base + np.einsum("sij,j->si", np.broadcast_to(R_base, (len(p_base), 3, 3)), self.hip)
        return np.linalg.norm(hip - p_foot, axis=1) - self.reach + self.epsilon

    # --- inverse model --------------------------------------------------------------------------
    @cached_property
    def seed(self) -> np.ndarray:
        """Zero angles (clipped into the limits) with the knee bent by KNEE_SEED the way its
        limits allow."""
        q = np.clip(np.zeros(6), self.lower, self.upper)
        bend = KNEE_SEED if self.upper[KNEE] >= KNEE_SEED else -KNEE_SEED
        q[KNEE] = bend
        return q

    def inverse(self, p_base, R_base, p_foot, R_foot):
        """Angles (S, 6) that put the foot at (p_foot, R_foot); NaN where Newton does not reach it
        on the seed's knee branch or the leg is stretched (module docstring). Newton's steps are
        compiled (``mjtraj.ik.newton``)."""
        from mjtraj.ik import newton
        from mjtraj.linalg import stacked

        p_foot = np.atleast_2d(p_foot)
        S = p_foot.shape[0]
        q, error, J = newton.solve(
            self.seed,
            *self.newton_constants,
            stacked(p_base, S, (3,)),
            stacked(R_base, S, (3, 3)),
            stacked(p_foot, S, (3,)),
            stacked(R_foot, S, (3, 3)),
            NEWTON_ITERATIONS,
            NEWTON_TOLERANCE,
            NEWTON_STEP,
        )
        regular = newton.above_floor(J, SINGULAR_FLOOR)  # J's smallest singular value above it (not NaN)
        ok = (error < 1e-10) & (np.sign(q[:, KNEE]) == np.sign(self.seed[KNEE])) & regular
        return np.where(ok[:, None], q, np.nan)

    @cached_property
    def newton_constants(self) -> tuple[np.ndarray, ...]:
        """The chain as ``mjtraj.ik.newton.solve`` takes it: per hinge R_k, R_k [a_k]x, R_k [a_k]x²
        (R_k times Rodrigues' I + sin θ [a]x + (1 - cos θ) [a]x²), p_k and R_k a_k; the foot's R and p."""
        Rp = np.array([R for R, _ in self.placements])
        K = np.array([np.cross(a, -np.eye(3)) for a in self.axes])
        axes = np.einsum("kij,kj->ki", Rp, self.axes)
        pp = np.array([p for _, p in self.placements])
        Rf, pf = self.foot
        arrays = (Rp, Rp @ K, Rp @ K @ K, pp, axes, Rf, pf)
        return tuple(np.ascontiguousarray(a, dtype=float) for a in arrays)

    # --- the closed form ------------------------------------------------------------------------
    def closed_form(self) -> Leg6 | None:
        """The same leg as a ``Leg6`` where its geometry is that one's: hip yaw, roll, pitch about
        the base's z, x, y through one point; the knee straight below it, the ankle pitch straight
        below the knee and the ankle roll through the same point; no rotation in any placement.
        None otherwise."""
        eye, tol = np.eye(3), 1e-12
        if any(np.abs(R - eye).max() > tol for R, _ in self.placements) or np.abs(self.foot[0] - eye).max() > tol:
            return None
        expected = np.array([eye[2], eye[0], eye[1], eye[1], eye[1], eye[0]])
        if np.abs(self.axes - expected).max() > tol:
            return None
        offsets = [p for _, p in self.placements]
        thigh, shank = -offsets[3][2], -offsets[4][2]
        straight = all(np.abs(offsets[k]).max() < tol for k in (1, 2, 5)) and np.abs(self.foot[1]).max() < tol
        if not straight or np.abs(offsets[3][:2]).max() > tol or np.abs(offsets[4][:2]).max() > tol:
            return None
        if thigh <= 0 or shank <= 0:
            return None
        return Leg6(float(thigh), float(shank), tuple(float(x) for x in offsets[0]), self.epsilon)
