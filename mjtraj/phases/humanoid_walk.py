"""The humanoid walking: its double and single supports chained across contact switches.

As the planar walk (``mjtraj.phases.walk``), with the 3D phases: the feet under the hips (ankles
at y = ± the hip's lateral offset), the left one at x = 0 and the right one at x = L; a double
support (pelvis in 6D, QP (14) moving the weight to the front foot), then a single support on
the front foot while the rear one swings 2L forward in 6D. The half cycle's next step is its
mirror image in the sagittal plane: y, roll and yaw change sign, left and right swap. So the
periodic half cycle ends at the start's pelvis knot mirrored (y, roll, yaw and their rates
negated) and moved on by L.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.description import CORNERS, SIDES
from mjtraj.errors import ModelError
from mjtraj.ik.leg_chain import LegChain, leg_chains
from mjtraj.phases.humanoid_double_support import HumanoidDoubleSupport
from mjtraj.phases.humanoid_single_support import HumanoidSingleSupport
from mjtraj.phases.walk import PlanarWalk

MIRROR_POSE = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])  # (x, y, z, roll, pitch, yaw) in a sagittal mirror


@dataclass(frozen=True)
class HumanoidWalk(PlanarWalk):
    """Step ``step`` (m) at ``speed`` (m/s); the fields of PlanarWalk. ``height`` and ``sway``
    (m, the pelvis' lateral swing) shape the initial guess."""

    sway: float = 0.03  # m
    numerical: bool = False  # Newton's leg inverse even where a closed form exists

    pelvis_dims = 6  # (x, y, z, roll, pitch, yaw)
    swing_axes = (0, 2)  # the swing foot's x and height among (x, y, z, roll, pitch, yaw)

    def _check_feet(self) -> None:
        """The feet are side by side under the hips: they cannot overlap."""

    @cached_property
    def _chains(self) -> dict[str, LegChain]:
        return leg_chains(self.robot, self.epsilon)

    @cached_property
    def foot_y(self) -> float:
        """The ankles' lateral offset: where the left foot's origin is, in the base frame, with the
        leg's hinges at zero (under the hip, for a leg that hangs straight)."""
        p, _ = self._chains["l"].forward(np.zeros(3), np.eye(3), np.zeros((1, 6)))
        return float(abs(p[0, 1]))

    def guess_pelvis(self, t: float) -> np.ndarray:
        """Constant forward speed and height, upright, swaying over the stance foot in single
        support: y = -sway cos(π (t - t_mid) / T_step), t_mid the single support's middle (the
        right foot's, y < 0), which changes sign from one step to the next as the mirror does."""
        if not self.periodic:
            tau = t / self.period
            return np.asarray(self.start) + tau * (np.asarray(self.end) - np.asarray(self.start))
        T = self.step_time
        t_ds = self.double_support_fraction * T
        t_mid = t_ds + 0.5 * (T - t_ds)
        y = -self.sway * np.cos(np.pi * (t - t_mid) / T)
        return np.array([self.guess_pelvis_x0 + self.speed * t, y, self.height, 0.0, 0.0, 0.0])

    def _initial_feet(self) -> dict:
        """Where each foot is at the start: its ankle (x, y), under its hip."""
        return {"l": (0.0, self.foot_y), "r": (self.step, -self.foot_y)}

    def _stepped(self, foot):
        return (foot[0] + 2 * self.step, foot[1])

    @property
    def _common(self) -> dict:
        return dict(mu=self.mu, f_min=self.f_min, epsilon=self.epsilon, numerical=self.numerical)

    def _double_support(self, feet: dict, start, end, transfer) -> HumanoidDoubleSupport:
        return HumanoidDoubleSupport(self.robot, feet, start, end, transfer=transfer, **self._common)

    def _single_support(self, stance: str, stance_foot, swing_foot, start, end) -> HumanoidSingleSupport:
        return HumanoidSingleSupport(
            self.robot,
            {stance: stance_foot},
            start,
            end,
            stance=stance,
            swing_start=swing_foot,
            step=2 * self.step,
            clearance=self.clearance,
            **self._common,
        )

    @property
    def pelvis_scale(self) -> np.ndarray:
        return np.array([max(self.stride, 0.05), 0.05, 0.05, 0.1, 0.1, 0.1])

    @property
    def swing_scale(self) -> np.ndarray:
        return np.array([2 * self.step, 0.05, max(self.clearance, 0.02), 0.1, 0.1, 0.1])

    @property
    def period_signs(self) -> np.ndarray:
        """The half cycle ends at its start mirrored (y, roll, yaw negated); the full one as it was."""
        return MIRROR_POSE if self.steps == 1 else np.ones(6)

    @property
    def period_offset(self) -> np.ndarray:
        return np.array([self.stride, 0.0, 0.0, 0.0, 0.0, 0.0])

    @property
    def sites(self) -> tuple[str, ...]:
        return tuple(self.robot.feet[s].corner_site(c) for s in SIDES for c in CORNERS)

    # --- the sagittal mirror ----------------------------------------------------------------
    @cached_property
    def _joint_mirror(self) -> tuple[np.ndarray, np.ndarray]:
        """For the leg joints in v order (after the free flyer's 6): the v index of the mirrored
        joint (the same hinge of the other leg) and the sign that maps one angle onto the other.
        An axis is a pseudovector: the mirror y → -y turns (a_x, a_y, a_z) into (-a_x, a_y, -a_z),
        which is the other hinge's axis (sign +1) or its opposite (sign -1), or the legs are not
        mirror images."""
        model, chains = self.robot.pin_model, self._chains
        data = model.createData()
        q = np.zeros(model.nq)
        q[6] = 1.0  # the free flyer's quaternion (xyzw)
        pin.forwardKinematics(model, data, q)
        axis = {
            jid: data.oMi[jid].rotation @ ch.axes[k] for ch in chains.values() for k, jid in enumerate(ch.joint_ids)
        }
        pairs = {}
        for a, b in (("l", "r"), ("r", "l")):
            for ja, jb in zip(chains[a].joint_ids, chains[b].joint_ids, strict=True):
                dot = float(axis[ja] * np.array([-1.0, 1.0, -1.0]) @ axis[jb])
                if abs(abs(dot) - 1.0) > 1e-6:
                    raise ModelError(
                        f"model {self.robot.name}: joints {model.names[ja]} and {model.names[jb]} are not mirror "
                        "images in the sagittal plane; a walk's half cycle needs mirrored legs (walk.steps = 2 too)"
                    )
                pairs[ja] = (jb, np.sign(dot))
        index, sign = np.zeros(model.nv - 6, dtype=int), np.zeros(model.nv - 6)
        for ja, (jb, s) in pairs.items():
            index[model.joints[ja].idx_v - 6] = model.joints[jb].idx_v
            sign[model.joints[ja].idx_v - 6] = s
        return index, sign

    def mirror(self, q, v, a, u, f, on):
        """A plan (pinocchio's coordinates) mirrored: base y and the quaternion's x, z negated, the
        local linear velocity's y and the angular velocity's x, z; the legs swapped with the signs
        of their axes; contact points swapped left/right (front_left_l ↔ front_right_r) with f_y
        negated."""
        index, sign = self._joint_mirror
        q2, v2, a2 = q.copy(), v.copy(), a.copy()
        q2[:, 1] *= -1.0
        q2[:, [3, 5]] *= -1.0  # quaternion xyzw: x, z
        legs_q = q[:, 7:]
        q2[:, 1 + index] = legs_q * sign  # leg joint with v index i sits at q index i + 1
        for x, x2 in ((v, v2), (a, a2)):
            x2[:, 1] *= -1.0
            x2[:, [3, 5]] *= -1.0
            x2[:, index] = x[:, 6:] * sign
        v_of_u = list(self.robot.actuated_v_index)
        u_index = np.array([v_of_u.index(index[v - 6]) for v in v_of_u])
        u_sign = sign[np.array(v_of_u) - 6]
        u2 = np.empty_like(u)
        u2[:, u_index] = u * u_sign
        sites, feet = list(self.sites), self.robot.feet
        swap = {"front_left": "front_right", "front_right": "front_left", "back_left": "back_right"}
        swap["back_right"] = "back_left"
        mirrored = [feet[o].corner_site(swap[c]) for s, o in (("l", "r"), ("r", "l")) for c in CORNERS]
        m_sites = np.array([sites.index(name) for name in mirrored])
        f2, on2 = np.empty_like(f), np.empty_like(on)
        f2[:, m_sites], on2[:, m_sites] = f * np.array([1.0, -1.0, 1.0]), on
        return q2, v2, a2, u2, f2, on2

    def moved_on(self, q: np.ndarray, distance: float) -> np.ndarray:
        q = q.copy()
        q[:, 0] += distance
        return q
