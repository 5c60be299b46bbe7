"""Closed-form inverse model of a 6-DoF leg: hip yaw, roll, pitch; knee; ankle pitch, roll.

The hip axes (z, x, y of the pelvis frame after the preceding rotations) meet at the hip point,
the ankle axes (y, x) at the ankle point, and the leg hangs along -z at zero angles with thigh A
and shank B. Then the foot frame is R_foot = R_pelvis Rz(q1) Rx(q2) Ry(q3) Ry(q4) Ry(q5) Rx(q6),
and the hip relative to the ankle, in the foot frame, r = R_footᵀ (p_hip - p_ankle), fixes the
knee and the ankle (Kajita et al., Introduction to Humanoid Robotics, §2.5):

    |r|² = A² + B² + 2AB cos q4                        (q4 ≥ 0: the knee bends backwards)
    q6 = atan2(r_y, r_z),  q5 = -atan2(r_x, sign(r_z) √(r_y² + r_z²)) - asin(A sin q4 / |r|)

and the hip rotation Rz(q1) Rx(q2) Ry(q3) = R_pelvisᵀ R_foot Rx(q6)ᵀ Ry(q4 + q5)ᵀ gives the rest.
The inverse exists while |r| < A + B; like the planar legs (23), the optimizer is to keep
|r| - (A + B) + ε ≤ 0, which ``margin`` returns. It is taken on the branch with the hip above
the ankle seen from the foot (r_z > 0, so |q6| < π/2): the other one turns the foot over, far
outside any joint range. Everything is batched over a leading axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _rotation(a, axis: int) -> np.ndarray:
    """Rotations (..., 3, 3) by the angles a (...) about the coordinate axis 0, 1 or 2."""
    c, s = np.cos(a), np.sin(a)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    R = np.zeros(np.shape(c) + (3, 3))
    R[..., axis, axis] = 1.0
    R[..., i, i], R[..., i, j] = c, -s
    R[..., j, i], R[..., j, j] = s, c
    return R


def rot_x(a):
    return _rotation(a, 0)


def rot_y(a):
    return _rotation(a, 1)


def rot_z(a):
    return _rotation(a, 2)


@dataclass(frozen=True)
class Leg6:
    """Thigh A and shank B (m), the hip point in the pelvis frame (m), existence margin ε (m)."""

    thigh: float
    shank: float
    hip: tuple[float, float, float]
    epsilon: float = 1e-3

    @property
    def reach(self) -> float:
        """The largest hip-to-ankle distance, m: the leg straight."""
        return self.thigh + self.shank

    def forward(self, p_pelvis, R_pelvis, q):
        """Ankle point (S, 3) and foot orientation (S, 3, 3) for joint angles q (S, 6)."""
        q = np.atleast_2d(q)
        R_thigh = R_pelvis @ rot_z(q[:, 0]) @ rot_x(q[:, 1]) @ rot_y(q[:, 2])
        R_shank = R_thigh @ rot_y(q[:, 3])
        hip = p_pelvis + np.einsum("sij,j->si", R_pelvis, np.asarray(self.hip))
        down = np.array([0.0, 0.0, -1.0])
        ankle = hip + self.thigh * R_thigh @ down + self.shank * R_shank @ down
        R_foot = R_shank @ rot_y(q[:, 4]) @ rot_x(q[:, 5])
        return ankle, R_foot

    def hip_from_ankle(self, p_pelvis, R_pelvis, p_ankle, R_foot):
        """r = R_footᵀ (p_hip - p_ankle) (S, 3): the hip seen from the ankle, in the foot frame."""
        hip = p_pelvis + np.einsum("sij,j->si", R_pelvis, np.asarray(self.hip))
        return np.einsum("sji,sj->si", R_foot, hip - p_ankle)

    def margin(self, p_pelvis, R_pelvis, p_ankle, R_foot):
        """|r| - (A + B) + ε per sample: the inverse exists (with room ε) where it is ≤ 0 (23)."""
        r = self.hip_from_ankle(p_pelvis, R_pelvis, p_ankle, R_foot)
        return np.linalg.norm(r, axis=1) - (self.thigh + self.shank) + self.epsilon

    def inverse(self, p_pelvis, R_pelvis, p_ankle, R_foot):
        """Joint angles (S, 6) that put the ankle at p_ankle with the foot at R_foot; NaN where
        the ankle is out of reach (or the foot turned over, r_z ≤ 0)."""
        A, B = self.thigh, self.shank
        r = self.hip_from_ankle(p_pelvis, R_pelvis, p_ankle, R_foot)
        C = np.linalg.norm(r, axis=1)
        with np.errstate(invalid="ignore"):
            cos_knee = (C**2 - A**2 - B**2) / (2 * A * B)
            reachable = (cos_knee <= 1.0) & (cos_knee >= -1.0) & (r[:, 2] > 0.0)
            q4 = np.where(reachable, np.arccos(np.clip(cos_knee, -1.0, 1.0)), np.nan)
            q6 = np.arctan2(r[:, 1], r[:, 2])
            alpha = np.arcsin(np.clip(A * np.sin(q4) / C, -1.0, 1.0))
            q5 = -np.arctan2(r[:, 0], np.sign(r[:, 2]) * np.hypot(r[:, 1], r[:, 2])) - alpha
            R = np.swapaxes(R_pelvis, -1, -2) @ R_foot @ np.swapaxes(rot_x(q6), -1, -2)
            R = R @ np.swapaxes(rot_y(q4 + q5), -1, -2)
            q1 = np.arctan2(-R[:, 0, 1], R[:, 1, 1])
            q2 = np.arctan2(R[:, 2, 1], -R[:, 0, 1] * np.sin(q1) + R[:, 1, 1] * np.cos(q1))
            q3 = np.arctan2(-R[:, 2, 0], R[:, 2, 2])
        q = np.stack([q1, q2, q3, q4, q5, q6], axis=1)
        return np.where(reachable[:, None], q, np.nan)
