"""Humanoid single support: one foot flat and fixed, the other steps forward over a clearance.

Reduced coordinates z = (pelvis x, y, z, roll, pitch, yaw; swing ankle x, y, z, swing foot roll,
pitch, yaw), ZYX angles (``mjtraj.ik.humanoid_stance``); the legs follow from the closed-form leg IK, so the stance foot
holds at every instant. Both ends are at rest with the swing foot flat on the floor: it lifts
off at ``swing_start`` and lands ``step`` further on in x. Obstacle (4): each of the swing
foot's four sole corners stays above

    b(x) = h_min sin(π (x - x_0) / (x_1 - x_0))   between its lift-off x_0 and landing x_1

(the profile that lifts the foot before it moves on, as the planar walk's). The swing foot also
keeps ``gap`` m to the side of the stance foot: its corners' y stays beyond the stance sole's
inner edge by that much (the soles collide in MuJoCo; a swing foot that rolls or turns in while
it passes the stance foot kicks it). Contact forces are
3D at the stance foot's four corners, from QP (14) with the inscribed pyramid, f_z ≥ f_min at
each: the centre of pressure stays inside the foot. (23) is each leg's reach, with margin ε,
and the swing foot's angles within ±``tilt`` rad (the leg IK's branch, hip above the ankle seen
from the foot, holds far beyond).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.description import CORNERS, SIDES
from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import TaskError
from mjtraj.ik.humanoid_stance import FixedFeet
from mjtraj.ik.inverse import TaskMotion
from mjtraj.ik.leg_chain import leg_chains
from mjtraj.kinematics import SpatialPoint
from mjtraj.phases.humanoid_double_support import HumanoidDoubleSupport


@dataclass(frozen=True)
class HumanoidSingleSupport(HumanoidDoubleSupport):
    """Stance foot ``stance`` ("l" or "r") flat with its ankle at ``ankles[stance]`` (x, y); the
    other from ``swing_start`` (x, y) to ``step`` m further in x over ``clearance`` m; the pelvis
    from ``start`` to ``end`` (6D), at rest at both ends."""

    stance: str = "l"
    swing_start: tuple = (0.0, 0.0)
    step: float = 0.3
    clearance: float = 0.04
    tilt: float = 0.5  # rad, bound on the swing foot's roll, pitch and yaw
    gap: float = 0.01  # m, least lateral distance of the swing sole's corners from the stance sole

    n_z = 12
    z_typical = (0.05, 0.05, 0.05, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05, 0.1, 0.1, 0.1)
    extra_rows = {"contact_margin": 1, "clearance": 4, "foot_separation": 4}

    @property
    def initial_lift(self) -> tuple[int, float]:
        """The initial guess lifts the swing ankle's height (z[8]) by 1.5 clearance mid-step."""
        return 8, 1.5 * self.clearance

    def __post_init__(self):
        leg_chains(self.robot, self.epsilon)  # a model file or a planar robot: one line, now
        if self.stance not in SIDES:
            raise TaskError(f'stance.foot = "{self.stance}": must be "l" or "r"')
        if not self.step > 0:
            raise TaskError(f"swing.step = {self.step}: must be positive (a step forward, m)")
        if self.clearance < 0:
            raise TaskError(f"swing.clearance = {self.clearance}: must be ≥ 0 m")
        for key, pose in (("pelvis.start", self.z_start), ("pelvis.end", self.z_end)):
            margins = self.domain(pose[None])[0][0][:2]
            if np.any(margins > 0):
                which = "stance" if int(np.argmax(margins)) == SIDES.index(self.stance) else "swing"
                raise TaskError(
                    f"{key} = {[float(x) for x in pose[:6]]}: the {which} leg cannot reach its ankle "
                    f"(hip-ankle distance exceeds thigh + shank - ε by {margins.max():.4g} m)"
                )

    @property
    def swing(self) -> str:
        return "r" if self.stance == "l" else "l"

    @property
    def sites(self) -> tuple[str, ...]:  # the stance foot's corners
        return self.robot.feet[self.stance].corner_sites

    @cached_property
    def feet(self) -> FixedFeet:
        ankles = {
            self.stance: np.array([*self.ankles[self.stance], self.ankle_height(self.stance)]),
            self.swing: np.array([*self.swing_start, self.ankle_height(self.swing)]),
        }
        eye = {s: np.eye(3) for s in SIDES}
        return FixedFeet(self.robot, ankles, eye, self.epsilon, swing=self.swing, numerical=self.numerical)

    def _flat(self, x: float, y: float) -> np.ndarray:
        """The swing foot's pose flat on the floor with its ankle at (x, y)."""
        return np.array([x, y, self.ankle_height(self.swing), 0.0, 0.0, 0.0])

    @property
    def z_start(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.start, dtype=float), self._flat(*self.swing_start)])

    @property
    def z_end(self) -> np.ndarray:
        x, y = self.swing_start
        return np.concatenate([np.asarray(self.end, dtype=float), self._flat(x + self.step, y)])

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) per leg and the swing foot's angles (S, 8) and d/dz (S, 8, 12): the legs' reach
        (``leg_reach``, the swing leg's to the ankle z[:, 6:9]) and ±angle - tilt."""
        z = np.atleast_2d(z)
        S = z.shape[0]
        ankles = {self.stance: self.feet.ankles[self.stance], self.swing: z[:, 6:9]}
        reach, d_pelvis, units = self.leg_reach(z, ankles)
        values, grads = np.zeros((S, 8)), np.zeros((S, 8, 12))
        values[:, :2], grads[:, :2, :6] = self.unreached_as_outside(z, reach), d_pelvis
        swing = SIDES.index(self.swing)
        grads[:, swing, 6:9] = -units[:, swing]
        values[:, 2:5], values[:, 5:8] = z[:, 9:12] - self.tilt, -z[:, 9:12] - self.tilt
        grads[:, 2:5, 9:12], grads[:, 5:8, 9:12] = np.eye(3), -np.eye(3)
        return values, grads

    def task_motion(self, z, zd, zdd, jacobian: bool = True) -> TaskMotion:
        """pinocchio's (q, v, a) and their Jacobians with respect to (z, ż, z̈)."""
        return self.feet.pinocchio_motion(z, zd, zdd, jacobian)

    # --- obstacle (4): the swing foot's clearance ----------------------------------------------
    @cached_property
    def _swing_corners(self) -> list[tuple[SpatialPoint, float, float]]:
        """The swing foot's sole corners with their lift-off and landing x."""
        model, foot = self.robot.pin_model, self.robot.feet[self.swing]
        out = []
        for c in CORNERS:
            x0 = self.swing_start[0] + foot.corner(c)[0]
            point = SpatialPoint.from_model(model, self.robot.frame_id(foot.corner_site(c)))
            out.append((point, x0, x0 + self.step))
        return out

    def clearance_rows(self, q: np.ndarray, derivatives: bool):
        """b(x) - z ≤ 0 for the swing foot's corners (S, 4), with d/dq (S, 4, nv), tangent."""
        values, grads = [], []
        for point, x0, x1 in self._swing_corners:
            p, J = point.derivatives(q, order=1)
            phase = np.clip((p[:, 0] - x0) / (x1 - x0), 0.0, 1.0)
            inside = (phase > 0) & (phase < 1)
            bump = self.clearance * np.sin(np.pi * phase)
            dbump = np.where(inside, self.clearance * np.pi * np.cos(np.pi * phase) / (x1 - x0), 0.0)
            values.append(bump - p[:, 2])
            if derivatives:
                grads.append(dbump[:, None] * J[:, 0] - J[:, 2])
        if not derivatives:
            return np.stack(values, axis=1), None
        return np.stack(values, axis=1), np.stack(grads, axis=1)

    @cached_property
    def _inner_edge(self) -> tuple[float, float]:
        """The stance sole's inner edge y and the side the swing foot stays on (+1: left of it)."""
        sole_y = self.robot.feet[self.stance].sole_y
        side = 1.0 if self.swing == "l" else -1.0
        return float(self.ankles[self.stance][1] + (sole_y[1] if side > 0 else sole_y[0])), side

    def separation_rows(self, q: np.ndarray, derivatives: bool):
        """side (edge - y) + gap ≤ 0 for the swing sole's corners (S, 4), with d/dq (S, 4, nv)."""
        edge, side = self._inner_edge
        values, grads = [], []
        for point, _, _ in self._swing_corners:
            p, J = point.derivatives(q, order=1)
            values.append(side * (edge - p[:, 1]) + self.gap)
            if derivatives:
                grads.append(-side * J[:, 1])
        if not derivatives:
            return np.stack(values, axis=1), None
        return np.stack(values, axis=1), np.stack(grads, axis=1)

    def dynamics(self, q, v, a, derivatives: bool = True, fraction: np.ndarray | None = None) -> PhaseDynamics:
        dyn = super().dynamics(q, v, a, derivatives)
        for name, rows_of in (("clearance", self.clearance_rows), ("foot_separation", self.separation_rows)):
            rows, drows = rows_of(q, derivatives)
            dyn.extra[name] = rows
            if derivatives:
                full = np.zeros(rows.shape + (3 * v.shape[1],))
                full[:, :, : v.shape[1]] = drows
                dyn.dextra[name] = full
        return dyn
