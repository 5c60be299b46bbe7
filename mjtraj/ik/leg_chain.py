"""A 3D leg as the model has it: six hinges from the base frame to the foot frame, with a numerical
inverse model, and the closed form (``mjtraj.ik.leg6``) where the geometry allows it.

The chain is read from pinocchio's model: each hinge's placement in its parent's frame, its axis
in its own frame, and the foot frame's placement in the last hinge's. Nothing is assumed of the
order or direction of the axes or of the link offsets.

The inverse model solves forward(q) = (p_foot, R_foot) by Newton's method on the foot pose, with
the geometric Jacobian (six hinges, a square system), from a seed with the knee (the fourth
hinge) bent the way its limits allow: so it stays on the branch with that knee sign, the one a
walking robot uses, and it is deterministic (the same pose gives the same angles, whatever was
solved before). A pose it does not reach to 1e-12 in ``NEWTON_ITERATIONS`` steps, or reaches only
through a Jacobian whose smallest singular value is under ``SINGULAR_FLOOR`` (a stretched knee),
gives NaN: out of the domain, as the closed form's. The derivatives (21)-(22) do not depend on
how the angles were found: ``mjtraj.ik.inverse`` takes them from the forward model.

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
from mjtraj.kinematics import cross

NEWTON_ITERATIONS = 30
NEWTON_TOLERANCE = 1e-12  # m and rad on the foot pose
SINGULAR_FLOOR = 1e-3  # smallest singular value of the leg Jacobian at a solution, m
KNEE = 3  # the knee is the fourth hinge: three at the hip, one at the knee, two at the ankle
KNEE_SEED = 0.6  # rad, the seed's knee bend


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


_EYE = np.eye(3)


def log3(R: np.ndarray) -> np.ndarray:
    """The rotation vectors (S, 3) of rotations (S, 3, 3), for angles below π."""
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1) / 2
    sin = np.sin(angle)
    scale = np.where(sin > 1e-9, angle / np.where(sin > 1e-9, sin, 1.0), 1.0 + angle**2 / 6)
    return vee * scale[:, None]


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
    def frames(self, p_base, R_base, q):
        """Every hinge's world origin (S, 6, 3) and axis (S, 6, 3), and the foot's origin (S, 3) and
        orientation (S, 3, 3), for base poses (S, 3), (S, 3, 3) and angles q (S, 6)."""
        q = np.atleast_2d(q)
        S = q.shape[0]
        R = np.broadcast_to(R_base, (S, 3, 3))
        p = np.broadcast_to(p_base, (S, 3))
        origins, axes = np.empty((S, 6, 3)), np.empty((S, 6, 3))
        # every hinge's rotation at once (Rodrigues: I + sin θ [a]x + (1 - cos θ) [a]x²), hinge-major
        angles = np.ascontiguousarray(q.T)[:, :, None, None]  # (6, S, 1, 1)
        K, K2 = self.hats
        turns = _EYE + np.sin(angles) * K + (1 - np.cos(angles)) * K2  # (6, S, 3, 3)
        for k, (Rk, pk) in enumerate(self.placements):
            p = p + R @ pk
            R = R @ Rk
            origins[:, k], axes[:, k] = p, R @ self.axes[k]
            R = R @ turns[k]
        Rf, pf = self.foot
        return origins, axes, p + R @ pf, R @ Rf

    def forward(self, p_base, R_base, q):
        """The foot's origin (S, 3) and orientation (S, 3, 3)."""
        _, _, p, R = self.frames(p_base, R_base, q)
        return p, R

    @cached_property
    def hats(self) -> tuple[np.ndarray, np.ndarray]:
        """Every hinge's [axis]x and its square, (6, 1, 3, 3) each (Rodrigues' matrices, made once)."""
        K = np.array([np.cross(a, -_EYE) for a in self.axes])
        return K[:, None], (K @ K)[:, None]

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
        on the seed's knee branch or the leg is stretched (module docstring)."""
        p_foot = np.atleast_2d(p_foot)
        S = p_foot.shape[0]
        R_base = np.broadcast_to(R_base, (S, 3, 3))
        R_foot = np.broadcast_to(R_foot, (S, 3, 3))
        q = np.tile(self.seed, (S, 1))
        error = np.full(S, np.inf)
        for _ in range(NEWTON_ITERATIONS):
            origins, axes, p, R = self.frames(p_base, R_base, q)
            e = np.concatenate([p_foot - p, log3(R_foot @ np.swapaxes(R, 1, 2))], axis=1)
            error = np.abs(e).max(axis=1)
            if error.max() < NEWTON_TOLERANCE:
                break
            J = self.jacobian(origins, axes, p)
            with np.errstate(all="ignore"):
                step = np.linalg.solve(J + 1e-12 * np.eye(6), e[:, :, None])[:, :, 0]
            big = np.abs(step).max(axis=1, keepdims=True)
            q = q + step * np.minimum(1.0, 0.5 / np.maximum(big, 1e-300))  # at most 0.5 rad a step
        else:  # not converged: the frames at the last step's angles (else the last iteration's are)
            origins, axes, p, _ = self.frames(p_base, R_base, q)
        sigma = np.linalg.svd(self.jacobian(origins, axes, p), compute_uv=False)[:, -1]
        ok = (error < 1e-10) & (np.sign(q[:, KNEE]) == np.sign(self.seed[KNEE])) & (sigma > SINGULAR_FLOOR)
        return np.where(ok[:, None], q, np.nan)

    @staticmethod
    def jacobian(origins, axes, p_foot) -> np.ndarray:
        """The foot's geometric Jacobian (S, 6, 6) in the world: rows (linear, angular)."""
        J = np.empty((origins.shape[0], 6, 6))
        J[:, :3] = np.swapaxes(cross(axes, p_foot[:, None] - origins), 1, 2)
        J[:, 3:] = np.swapaxes(axes, 1, 2)
        return J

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
