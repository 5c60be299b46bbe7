"""Planar single support: the stance foot flat and fixed (5), the swing foot stepping over.

Reduced parametrization (II-D): z_a = (pelvis x, z, pitch, swing ankle x, z, pitch); the stance
leg reaches from the hip to the fixed stance ankle, the swing leg from the hip to the swing
ankle, both by the planar leg's inverse model (19), each with its existence constraint (23).
The swing foot starts on the floor and lands ``step`` further on, at rest (27). Obstacle (4): the
swing foot's heel and toe stay above the clearance profile

    b(x) = h_min sin²(π (x - x_0) / (x_1 - x_0))  for x between the point's lift-off x_0 and
    landing x_1 (0 elsewhere), i.e. b(x) - z ≤ 0,

so they never go below the floor and clear h_min at mid-step. With ``profile`` "sin" the bump is
h_min sin(π (x - x_0) / (x_1 - x_0)): it leaves the floor at a slope π h_min / (x_1 - x_0) instead
of flat, so the foot lifts before it moves on and lands from above instead of skimming the floor
(what a walk needs: a foot millimetres above the floor scuffs it at the least tracking error).
Heel and toe forces of the stance foot come from QP (14): f_z ≥ f_min at both keeps the centre
of pressure inside the foot.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import TaskError
from mjtraj.ik.inverse import TaskMotion
from mjtraj.kinematics import PlanarPoint
from mjtraj.phases.double_support import HIP_TO_ANKLE, stack_motion
from mjtraj.phases.stance import SIDES, PlanarStance, require_planar


@dataclass(frozen=True)
class SingleSupport(PlanarStance):
    """Stance foot ``stance`` ("l" or "r") with its ankle at ``stance_x``; the swing ankle steps
    from ``swing_x`` to ``swing_x + step`` over the clearance ``clearance`` (m)."""

    stance: str = "l"
    stance_x: float = 0.0  # m
    swing_x: float = -0.2  # m, swing ankle at lift-off
    step: float = 0.4  # m
    clearance: float = 0.05  # m
    profile: str = "sin2"  # the clearance bump: "sin2" (flat at lift-off and landing) or "sin"
    start: tuple[float, float, float] = (0.0, 0.6, 0.0)  # pelvis (x, z, pitch)
    end: tuple[float, float, float] = (0.0, 0.6, 0.0)

    n_z = 6
    z_typical = (0.05, 0.05, 0.1, 0.1, 0.05, 0.1)
    extra_rows = {"contact_margin": 1, "clearance": 2}

    def __post_init__(self):
        require_planar(self.robot)
        if self.stance not in SIDES:
            raise TaskError(f'stance.foot = "{self.stance}": must be "l" or "r"')
        if self.clearance < 0:
            raise TaskError(f"swing.clearance = {self.clearance}: must be ≥ 0 m")
        length = self.foot_length
        for key, x in (("swing.start_x", self.swing_x), ("swing.step", self.swing_x + self.step)):
            if abs(x - self.stance_x) < length:
                where = "lifts off from" if key == "swing.start_x" else "lands on"
                raise TaskError(
                    f"{key}: the swing foot {where} the stance foot (ankles {abs(x - self.stance_x):.3g} m apart at "
                    f"x = {x:.3g} m, a foot is {length:.3g} m long)"
                )
        for key, z in (("start", self.z_start), ("end", self.z_end)):
            margins = self.domain(z[None])[0][0]
            if np.any(margins > 0):
                which = ("stance", "swing")[int(np.argmax(margins))]
                raise TaskError(
                    f"pelvis.{key} = {[float(x) for x in z[:3]]}: the {which} leg cannot reach its ankle "
                    f"(hip-ankle distance exceeds thigh + shank - ε by {margins.max():.4g} m)"
                )

    @property
    def swing(self) -> str:
        return "r" if self.stance == "l" else "l"

    @property
    def sites(self) -> tuple[str, ...]:  # the stance foot's contacts
        return self.robot.feet[self.stance].contact_sites

    @cached_property
    def stance_ankle(self) -> np.ndarray:
        return np.array([self.stance_x, self.ankle_height])

    @property
    def z_start(self) -> np.ndarray:
        return np.array([*self.start, self.swing_x, self.ankle_height, 0.0])

    @property
    def z_end(self) -> np.ndarray:
        return np.array([*self.end, self.swing_x + self.step, self.ankle_height, 0.0])

    @cached_property
    def _legs(self):
        stance = self.legs[SIDES.index(self.stance)]
        swing = self.legs[SIDES.index(self.swing)]
        Y_stance = np.hstack([HIP_TO_ANKLE, np.zeros((2, 3))])
        Y_swing = np.hstack([HIP_TO_ANKLE, np.eye(2), np.zeros((2, 1))])
        return stance, Y_stance, swing, Y_swing

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) for the stance and the swing leg (S, 2), and d/dz (S, 2, 6)."""
        stance, Y_st, swing, Y_sw = self._legs
        v1, d1 = stance.reach(self.stance_ankle + z @ Y_st.T)
        v2, d2 = swing.reach(z @ Y_sw.T)
        return np.stack([v1, v2], axis=1), np.stack([d1 @ Y_st, d2 @ Y_sw], axis=1)

    def task_motion(self, z, zd, zdd, jacobian: bool = True) -> TaskMotion:
        stance, Y_st, swing, Y_sw = self._legs
        m_st = stance.motion(z, zd, zdd, self.stance_ankle, Y_st, pitch_row=2, foot_pitch=0.0, jacobian=jacobian)
        m_sw = swing.motion(z, zd, zdd, np.zeros(2), Y_sw, pitch_row=2, foot_pitch_row=5, jacobian=jacobian)
        parts = [m_st, m_sw] if self.stance == "l" else [m_sw, m_st]
        return stack_motion(z[:, :3], zd[:, :3], zdd[:, :3], parts, 6, self.q_order)

    def clamp(self, z: np.ndarray) -> np.ndarray:
        """Swing ankle and pelvis pulled back within reach (for baselines; counted)."""
        z = z.copy()
        stance, _, swing, _ = self._legs
        for leg, point in ((stance, lambda z: self.stance_ankle), (swing, lambda z: z[:, 3:5])):
            p = point(z) - z[:, :2]
            r = np.linalg.norm(p, axis=1)
            limit = leg.thigh + leg.shank - 0.5 * self.epsilon
            far = r > limit
            z[far, :2] = point(z)[far] - p[far] * (limit / r[far])[:, None]
        return z

    # --- obstacle (4): the swing foot's clearance ----------------------------------------------
    @cached_property
    def _swing_points(self) -> list[tuple[PlanarPoint, float, float]]:
        """Heel and toe of the swing foot with their lift-off and landing x."""
        out = []
        for site in self.robot.feet[self.swing].contact_sites:
            point = PlanarPoint.from_model(self.robot.pin_model, self.robot.frame_id(site))
            dx = self.robot.site_position_in_body(site)[0]
            out.append((point, self.swing_x + dx, self.swing_x + self.step + dx))
        return out

    def clearance_rows(self, q: np.ndarray, derivatives: bool):
        """b(x) - z ≤ 0 for the swing heel and toe (S, 2), with d/dq (S, 2, nv)."""
        values, grads = [], []
        for point, x0, x1 in self._swing_points:
            p, J = point.derivatives(q, order=1)
            phase = np.clip((p[:, 0] - x0) / (x1 - x0), 0.0, 1.0)
            inside = (phase > 0) & (phase < 1)
            if self.profile == "sin":
                bump = self.clearance * np.sin(np.pi * phase)
                dbump = np.where(inside, self.clearance * np.pi * np.cos(np.pi * phase) / (x1 - x0), 0.0)
            else:
                bump = self.clearance * np.sin(np.pi * phase) ** 2
                dbump = np.where(inside, self.clearance * np.pi * np.sin(2 * np.pi * phase) / (x1 - x0), 0.0)
            values.append(bump - p[:, 1])
            if derivatives:
                grads.append(dbump[:, None] * J[:, 0] - J[:, 1])
        if not derivatives:
            return np.stack(values, axis=1), None
        return np.stack(values, axis=1), np.stack(grads, axis=1)

    def dynamics(self, q, v, a, derivatives: bool = True, fraction: np.ndarray | None = None) -> PhaseDynamics:
        dyn = self.contact_dynamics(q, v, a, derivatives)
        rows, drows = self.clearance_rows(q, derivatives)
        dyn.extra["clearance"] = rows
        if derivatives:
            full = np.zeros(rows.shape + (3 * q.shape[1],))
            full[:, :, : q.shape[1]] = drows
            dyn.dextra["clearance"] = full
        return dyn

    def path_violation(self, q: np.ndarray) -> float:
        """max distance of the stance heel or toe from its place on the floor, m."""
        return self.placement_error(q, self.site_targets({self.stance: self.stance_ankle}))

    # --- full formulation (II-C) ----------------------------------------------------------------
    equality_orders = (0, 0, 0, 1, 1, 1, 2, 2, 2)  # the stance foot: (x, z, pitch) × (g, G q̇, G q̈ + Ġ q̇)

    def equalities(self, q, v, a):
        """(12) for the stance foot flat and fixed: (S, 9) and d/d(q, q̇, q̈) (S, 9, 3 nv)."""
        return self.foot_equalities(q, v, a, {self.stance: self.stance_ankle})
