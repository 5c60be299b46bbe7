"""Inverse geometric model of a planar leg: hip, knee, ankle from the hip and foot poses (19).

The thigh, from the hip joint to the knee joint, is at the angle β1 from the torso's +x at zero
angles (-π/2: it hangs along -z), the shank, from knee to ankle joint, at β2 from the thigh's.
With torso pitch θ the thigh's absolute angle from +x is φ1 = θ + hip + β1 and the shank's
φ1 + φ2, φ2 = knee + β2 - β1; the foot's pitch is ψ = θ + hip + knee + ankle. The ankle joint
relative to the hip joint, p = A - H, is a two-link chain in (φ1, φ2), solved on the branch where
the knee bends the chosen way; then hip = φ1 - θ - β1, knee = φ2 - β2 + β1 and ankle =
ψ - φ1 - φ2 + β2. The inverse exists while |p| < thigh + shank (20); the optimizer keeps
|p| - (thigh + shank) + ε ≤ 0 (23).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.ik.inverse import TaskMotion, joint_motion
from mjtraj.ik.planar_two_link import PlanarTwoLink

# q_leg = L_CHAIN @ (φ1, φ2) + (terms in θ and ψ) + offsets
L_CHAIN = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])


@dataclass(frozen=True)
class PlanarLeg:
    """Thigh and shank lengths (m) and angles β1, β2 (rad); ``knee`` = -1 bends like a human knee
    facing +x."""

    thigh: float
    shank: float
    knee: int = -1
    epsilon: float = 1e-3
    thigh_angle: float = -np.pi / 2  # β1
    shank_angle: float = -np.pi / 2  # β2

    @property
    def offsets(self) -> np.ndarray:
        """(hip, knee, ankle) = L_CHAIN (φ1, φ2) + (terms in θ and ψ) + offsets."""
        b1, b2 = self.thigh_angle, self.shank_angle
        return np.array([-b1, b1 - b2, b2])

    def knee_bend(self, knee: np.ndarray) -> np.ndarray:
        """φ2, the chain's relative angle, of a knee angle."""
        return knee + self.shank_angle - self.thigh_angle

    @cached_property
    def chain(self) -> PlanarTwoLink:
        return PlanarTwoLink(self.thigh, self.shank, self.knee)

    def forward(self, pitch, angles) -> tuple[np.ndarray, np.ndarray]:
        """Ankle relative to the hip (S, 2) and foot pitch (S,) for torso pitch (S,), angles (S, 3)."""
        phi = pitch + angles[:, 0] + self.thigh_angle
        p = self.chain.forward(np.column_stack([phi, self.knee_bend(angles[:, 1])]))
        return p, pitch + angles.sum(axis=1)

    def inverse(self, hip_to_ankle, pitch, foot_pitch) -> np.ndarray:
        """(hip, knee, ankle) (S, 3) for the ankle relative to the hip (S, 2), pitches (S,)."""
        c = self.chain.inverse(hip_to_ankle)
        b = self.offsets
        return np.column_stack([c[:, 0] - pitch + b[0], c[:, 1] + b[1], foot_pitch - c[:, 0] - c[:, 1] + b[2]])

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
        return self.motion_of(y0 + z @ Y.T, Y, None, None, z, zd, zdd, pitch_row, foot_pitch_row, foot_pitch, jacobian)

    def motion_of(
        self, p, G1, G2, G3, z, zd, zdd, pitch_row, foot_pitch_row=None, foot_pitch=0.0, jacobian: bool = True
    ) -> TaskMotion:
        """As ``motion``, for the ankle relative to the hip p = G(z) (S, 2) of any smooth map G with
        derivatives G1 ((2, m) or (S, 2, m)), G2 (S, 2, m, m), G3 (S, 2, m, m, m) (None: zero)."""
        c = self.chain.inverse(p)
        _, F1, F2, *F3 = self.chain.derivatives(c, order=3 if jacobian else 2)
        F3 = F3[0] if F3 else None
        m = joint_motion(c, F1, F2, F3, G1, z, zd, zdd, G2, G3, jacobian=jacobian)
        L_z = np.zeros((3, z.shape[1]))
        L_z[0, pitch_row] = -1.0
        if foot_pitch_row is not None:
            L_z[2, foot_pitch_row] = 1.0
        q = c @ L_CHAIN.T + z @ L_z.T + self.offsets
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
