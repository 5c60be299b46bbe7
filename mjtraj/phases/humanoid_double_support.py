"""Humanoid double support: both feet flat and fixed, the pelvis moves in 6D from rest to rest.

Reduced coordinates z = pelvis (x, y, z, roll, pitch, yaw); the legs follow from the closed-form
leg IK (``mjtraj.ik.humanoid_stance``), so the feet hold at every instant. Contact forces are
3D at the four sole corners of each foot, chosen by QP (14) with the inscribed friction pyramid
(``ContactDynamics(dim=3)``). The existence condition (23) is each leg's reach, with margin ε.
In a walk (``transfer``), QP (14) caps the loads of the feet that land and lift off
(``mjtraj.phases.transfer``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.contact import ContactDynamics
from mjtraj.description import CORNERS, SIDES
from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import TaskError
from mjtraj.ik.humanoid_stance import TASK_TO_BASE, FixedFeet, rotation_derivatives
from mjtraj.ik.inverse import TaskMotion
from mjtraj.ik.leg_chain import leg_chains
from mjtraj.model import Robot
from mjtraj.phases.protocol import PhaseDefaults
from mjtraj.phases.transfer import capped_feet, phase_caps

UNREACHED = 0.01  # m, the (23) value of a leg whose inverse model found no angles


@dataclass(frozen=True)
class HumanoidDoubleSupport(PhaseDefaults):
    """Feet flat with their ankles at ``ankles`` (side → (x, y), on the floor, yaw 0); the pelvis
    from ``start`` to ``end`` (x, y, z, roll, pitch, yaw), at rest at both ends."""

    robot: Robot
    ankles: dict
    start: tuple
    end: tuple
    mu: float = 0.8
    f_min: float = 10.0
    epsilon: float = 1e-3
    transfer: tuple | None = None  # (landing, lifting) side, each "l", "r" or None: a walk's double support
    numerical: bool = False  # Newton's leg inverse even where a closed form exists

    n_z = 6
    z_typical = (0.05, 0.05, 0.05, 0.1, 0.1, 0.1)
    extra_rows = {"contact_margin": 1}

    def __post_init__(self):
        leg_chains(self.robot, self.epsilon)  # a model file or a planar robot: one line, now
        for key, pose in (("pelvis.start", self.start), ("pelvis.end", self.end)):
            margins = self.domain(np.array([pose]))[0][0]
            if np.any(margins > 0):
                side = SIDES[int(np.argmax(margins))]
                raise TaskError(
                    f"{key} = {[float(x) for x in pose]}: leg {side} cannot reach its ankle "
                    f"(hip-ankle distance exceeds thigh + shank - ε by {margins.max():.4g} m)"
                )

    @property
    def sites(self) -> tuple[str, ...]:
        return tuple(self.robot.feet[s].corner_site(c) for s in SIDES for c in CORNERS)

    def ankle_height(self, side: str) -> float:
        """The foot origin (the "ankle") above the floor with the foot flat, m."""
        return -self.robot.feet[side].sole_z

    @cached_property
    def feet(self) -> FixedFeet:
        ankles = {s: np.array([*self.ankles[s], self.ankle_height(s)]) for s in SIDES}
        return FixedFeet(self.robot, ankles, {s: np.eye(3) for s in SIDES}, self.epsilon, numerical=self.numerical)

    @property
    def z_start(self) -> np.ndarray:
        return np.asarray(self.start, dtype=float)

    @property
    def z_end(self) -> np.ndarray:
        return np.asarray(self.end, dtype=float)

    @cached_property
    def contact(self) -> ContactDynamics:
        groups = tuple(points for _, points in capped_feet(self.sites, self.transfer))
        return ContactDynamics(self.robot, self.sites, self.mu, self.f_min, dim=3, load_groups=groups)

    @property
    def timed(self) -> bool:
        """Whether the contact model depends on the phase's fraction (the load caps of a walk)."""
        return self.transfer is not None

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) per leg (S, 2) and d/dz (S, 2, 6): |r| - (A + B) + ε, r = R_footᵀ (hip - ankle)
        with the feet flat (R_foot = I) and hip = p + R(Θ) hip_offset."""
        z = np.atleast_2d(z)
        values, grads, _ = self.leg_reach(z, self.feet.ankles)
        return self.unreached_as_outside(z, values), grads

    def unreached_as_outside(self, z: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """The legs' (23) values (S, 2), UNREACHED where the inverse model finds no angles although
        the reach allows them (a numerical leg's miss): outside the domain, so the feasible SQP
        backtracks from such a point as from any other outside it."""
        return np.where(self.feet.unreached(z), np.maximum(reach, UNREACHED), reach)

    def leg_reach(self, z: np.ndarray, ankles: dict):
        """Each leg's |hip - ankle| - (A + B) + ε (S, 2) for the pelvis z[:, :6] and ankle points
        (side → (3,) or (S, 3)), its gradient with respect to the pelvis pose (S, 2, 6), and the
        unit vectors from ankle to hip (S, 2, 3) (the gradient's with respect to -ankle). The
        distance does not depend on the foot's orientation."""
        S = z.shape[0]
        theta = z[:, TASK_TO_BASE]
        R, dR = rotation_derivatives(theta[:, 3], theta[:, 4], theta[:, 5])
        values, grads, units = np.zeros((S, 2)), np.zeros((S, 2, 6)), np.zeros((S, 2, 3))
        for i, side in enumerate(SIDES):
            leg = self.feet.legs[side]
            offset = np.asarray(leg.hip)
            r = z[:, :3] + R @ offset - ankles[side]
            norm = np.linalg.norm(r, axis=1)
            values[:, i] = norm - leg.reach + leg.epsilon
            units[:, i] = r / norm[:, None]
            dtheta = np.zeros((S, 6))
            dtheta[:, :3] = units[:, i]
            dtheta[:, 3:] = np.einsum("si,sijk,j->sk", units[:, i], dR, offset)
            grads[:, i][:, TASK_TO_BASE] = dtheta
        return values, grads, units

    def task_motion(self, z, zd, zdd, jacobian: bool = True) -> TaskMotion:
        """pinocchio's (q, v, a) and their Jacobians with respect to the pelvis (z, ż, z̈)."""
        return self.feet.pinocchio_motion(z, zd, zdd, jacobian)

    def clamp(self, z: np.ndarray) -> np.ndarray:
        raise TaskError("the humanoid phases run with the feasible SQP only (no clamped baseline yet)")

    def dynamics(self, q, v, a, derivatives: bool = True, fraction: np.ndarray | None = None) -> PhaseDynamics:
        sol = self.contact.solve(q, v, a, derivatives, phase_caps(self, fraction))
        extra = {"contact_margin": sol.margin[:, None]}
        if not derivatives:
            return PhaseDynamics(sol.u, extra=extra, forces=sol.f)
        return PhaseDynamics(sol.u, sol.du, extra, {"contact_margin": sol.dmargin[:, None]}, sol.f)

    def path_violation(self, q: np.ndarray) -> float:
        """max distance of a sole corner from where it stands (pinocchio's kinematics), m."""
        model = self.robot.pin_model
        data = model.createData()
        ids = [self.robot.frame_id(s) for s in self.sites]
        pin.framesForwardKinematics(model, data, q[0])
        targets = [data.oMf[i].translation.copy() for i in ids]
        worst = 0.0
        for qi in q:
            pin.framesForwardKinematics(model, data, qi)
            for fid, target in zip(ids, targets, strict=True):
                worst = max(worst, float(np.linalg.norm(data.oMf[fid].translation - target)))
        return worst
