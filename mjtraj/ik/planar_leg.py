"""Inverse geometric model of a planar leg: hip, knee, ankle from the hip and foot poses (19).

At zero angles the leg hangs along -z. With torso pitch θ, the thigh's absolute angle from +x is
φ = θ + hip - π/2, the shank's φ + knee, and the foot's pitch ψ = θ + hip + knee + ankle. The
ankle relative to the hip, p = A - H, is a two-link chain in (φ, knee), solved on the branch
where the knee bends the chosen way; then hip = φ - θ + π/2 and ankle = ψ - φ - knee - π/2.
The inverse exists while |p| < thigh + shank (20); the optimizer keeps |p| - (thigh + shank) + ε
≤ 0 (23).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.ik.inverse import TaskMotion, joint_motion
from mjtraj.ik.planar_two_link import PlanarTwoLink

# q_leg = L_CHAIN @ (φ, knee) + (terms in θ and ψ) + const
L_CHAIN = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])


@dataclass(frozen=True)
class PlanarLeg:
    """Thigh and shank lengths (m); ``knee`` = -1 bends like a human knee facing +x."""

    thigh: float
    shank: float
    knee: int = -1
    epsilon: float = 1e-3

    @cached_property
    def chain(self) -> PlanarTwoLink:
        return PlanarTwoLink(self.thigh, self.shank, self.knee)

    def forward(self, pitch, angles) -> tuple[np.ndarray, np.ndarray]:
        """Ankle relative to the hip (S, 2) and foot pitch (S,) for torso pitch (S,), angles (S, 3)."""
        phi = pitch + angles[:, 0] - np.pi / 2
        p = self.chain.forward(np.column_stack([phi, angles[:, 1]]))
        return p, pitch + angles.sum(axis=1)

    def inverse(self, hip_to_ankle, pitch, foot_pitch) -> np.ndarray:
        """(hip, knee, ankle) (S, 3) for the ankle relative to the hip (S, 2), pitches (S,)."""
        c = self.chain.inverse(hip_to_ankle)
        return np.column_stack([c[:, 0] - pitch + np.pi / 2, c[:, 1], foot_pitch - c[:, 0] - c[:, 1] - np.pi / 2])

    def reach(self, hip_to_ankle) -> tuple[np.ndarray, np.ndarray]:
        """(23): |p| - (thigh + shank) + ε (S,), and its gradient with respect to p (S, 2)."""
        r = np.linalg.norm(hip_to_ankle, axis=1)
        return r - (self.thigh + self.shank) + self.epsilon, hip_to_ankle / r[:, None]

    def motion(
        self, z, zd, zdd, y0, Y, pitch_row, foot_pitch_row=None, foot_pitch=0.0, jacobian: bool = True
    ) -> TaskMotion:
        """Leg joint motion and its Jacobians with respect to the task coordinates z (S, m).

        p = y0 + Y z is the ankle relative to the hip (Y: 2 x m); the torso pitch is z[:, pitch_row];
        the foot pitch is z[:, foot_pitch_row], or the constant ``foot_pitch`` (a foot on the ground).
        Without ``jacobian``, (q, q̇, q̈) alone.
        """
        p = y0 + z @ Y.T
        c = self.chain.inverse(p)
        _, F1, F2, *F3 = self.chain.derivatives(c, order=3 if jacobian else 2)
        F3 = F3[0] if F3 else None
        m = joint_motion(c, F1, F2, F3, Y, z, zd, zdd, jacobian=jacobian)
        L_z = np.zeros((3, z.shape[1]))
        L_z[0, pitch_row] = -1.0
        if foot_pitch_row is not None:
            L_z[2, foot_pitch_row] = 1.0
        q = c @ L_CHAIN.T + z @ L_z.T
        q[:, 0] += np.pi / 2
        q[:, 2] -= np.pi / 2
        if foot_pitch_row is None:
            q[:, 2] += foot_pitch
        qd, qdd = m.qd @ L_CHAIN.T + zd @ L_z.T, m.qdd @ L_CHAIN.T + zdd @ L_z.T
        if not jacobian:
            return TaskMotion(q, qd, qdd)
        return TaskMotion(
            q=q,
            qd=qd,
            qdd=qdd,
            dq_dz=L_CHAIN @ m.dq_dz + L_z,
            dqd_dz=L_CHAIN @ m.dqd_dz,
            dqdd_dz=L_CHAIN @ m.dqdd_dz,
            dqdd_dzd=L_CHAIN @ m.dqdd_dzd,
        )
