"""Planar double support: both feet flat and fixed on the floor (5), six constraints.

Reduced parametrization (II-D): z_a = the pelvis pose (x, z, pitch), the root coordinates
themselves; q_b = the six leg joints from the planar leg's inverse model (19), each leg from the
hip (x, z) to its fixed ankle. The inverse exists while each hip-ankle distance stays below
thigh + shank (20); the optimizer keeps it ε below (23). Heel and toe forces of both feet come
from QP (14).

In a walk (``transfer``), QP (14) caps the loads of the feet that land and lift off
(``mjtraj.phases.transfer``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.contact import ContactDynamics
from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import TaskError
from mjtraj.ik.inverse import TaskMotion
from mjtraj.phases.stance import SIDES, PlanarStance, require_planar
from mjtraj.phases.transfer import capped_feet, phase_caps

# ankle - hip as an affine function of the pelvis (x, z, pitch)
HIP_TO_ANKLE = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def stack_motion(root_z, root_zd, root_zdd, parts, n_z: int, order: np.ndarray) -> TaskMotion:
    """q = (pelvis, left leg, right leg), the pelvis being the first three task coordinates, put
    at the model's addresses ``order`` (``PlanarStance.q_order``)."""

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


@dataclass(frozen=True)
class DoubleSupport(PlanarStance):
    """Feet flat with ankles at ``ankle_x`` (left, right); the pelvis from ``start`` to ``end``."""

    ankle_x: tuple[float, float] = (0.0, 0.0)  # m
    start: tuple[float, float, float] = (0.0, 0.6, 0.0)  # pelvis (x, z, pitch) at t = 0: m, m, rad
    end: tuple[float, float, float] = (0.0, 0.6, 0.0)

    transfer: tuple[str | None, str | None] | None = None  # (landing, lifting) side, each "l", "r" or None

    n_z = 3
    z_typical = (0.05, 0.05, 0.1)  # m, m, rad: how much a pelvis coordinate may move
    extra_rows = {"contact_margin": 1}

    @property
    def sites(self) -> tuple[str, ...]:
        return tuple(site for side in SIDES for site in self.robot.feet[side].contact_sites)

    def __post_init__(self):
        require_planar(self.robot)
        gap, length = abs(self.ankle_x[1] - self.ankle_x[0]), self.foot_length
        if gap < length:
            raise TaskError(
                f"feet.right_x = {self.ankle_x[1]}, feet.left_x = {self.ankle_x[0]}: the feet overlap "
                f"(ankles {gap:.3g} m apart, a foot is {length:.3g} m long)"
            )
        for key, pose in (("pelvis.start", self.start), ("pelvis.end", self.end)):
            margins = self.domain(np.array([pose]))[0][0]
            if np.any(margins > 0):
                i = int(np.argmax(margins))
                raise TaskError(
                    f"{key} = {[float(x) for x in pose]}: leg {SIDES[i]} cannot reach its ankle at "
                    f"feet.{('left', 'right')[i]}_x = {self.ankle_x[i]} "
                    f"(hip-ankle distance exceeds thigh + shank - ε by {margins.max():.4g} m)"
                )

    @cached_property
    def ankles(self) -> np.ndarray:
        """(2, 2): the fixed ankle points (x, z) of the left and right feet."""
        return np.array([[x, self.ankle_height] for x in self.ankle_x])

    @property
    def z_start(self) -> np.ndarray:
        return np.array(self.start)

    @property
    def z_end(self) -> np.ndarray:
        return np.array(self.end)

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) per leg at every sample (S, 2) and d/dz (S, 2, 3)."""
        values, grads = [], []
        for leg, ankle in zip(self.legs, self.ankles, strict=True):
            value, dp = leg.reach(ankle - z[:, :2])
            grad = np.zeros((z.shape[0], 3))
            grad[:, :2] = -dp
            values.append(value)
            grads.append(grad)
        return np.stack(values, axis=1), np.stack(grads, axis=1)

    def task_motion(self, z, zd, zdd, jacobian: bool = True) -> TaskMotion:
        """q = (pelvis, left leg, right leg) and its Jacobians with respect to the pelvis (x, z, pitch)."""
        parts = [
            leg.motion(z, zd, zdd, ankle, HIP_TO_ANKLE, pitch_row=2, foot_pitch=0.0, jacobian=jacobian)
            for leg, ankle in zip(self.legs, self.ankles, strict=True)
        ]
        return stack_motion(z, zd, zdd, parts, 3, self.q_order)

    def clamp(self, z: np.ndarray) -> np.ndarray:
        """Pelvis pulled back within reach of both ankles (for baselines; counted)."""
        z = z.copy()
        for leg, ankle in zip(self.legs, self.ankles, strict=True):
            p = ankle - z[:, :2]
            r = np.linalg.norm(p, axis=1)
            limit = leg.thigh + leg.shank - 0.5 * self.epsilon
            far = r > limit
            z[far, :2] = ankle - p[far] * (limit / r[far])[:, None]
        return z

    @property
    def timed(self) -> bool:
        """Whether the contact model depends on the phase's fraction (the load caps of a walk)."""
        return self.transfer is not None

    @cached_property
    def contact(self) -> ContactDynamics:
        groups = tuple(points for _, points in capped_feet(self.sites, self.transfer))
        return ContactDynamics(self.robot, self.sites, self.mu, self.f_min, load_groups=groups)

    def dynamics(self, q, v, a, derivatives: bool = True, fraction: np.ndarray | None = None) -> PhaseDynamics:
        caps = phase_caps(self, fraction)
        return self.contact_dynamics(q, v, a, derivatives, caps)

    def path_violation(self, q: np.ndarray) -> float:
        """max distance of a heel or toe from its place on the floor, m."""
        return self.placement_error(q, self.site_targets(dict(zip(SIDES, self.ankles, strict=True))))

    # --- full formulation (II-C) ----------------------------------------------------------------
    equality_orders = (0, 0, 0, 1, 1, 1, 2, 2, 2) * 2  # per foot: (x, z, pitch) × (g, G q̇, G q̈ + Ġ q̇)

    @cached_property
    def _fixed_feet(self):
        return dict(zip(SIDES, self.ankles, strict=True))

    def equalities(self, q, v, a):
        """(12) for both feet flat and fixed: (S, 18) and d/d(q, q̇, q̈) (S, 18, 3 nv)."""
        return self.foot_equalities(q, v, a, self._fixed_feet)
