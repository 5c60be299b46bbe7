"""Planar double support: both feet flat and fixed on the floor (5), six constraints.

Reduced parametrization (II-D): z_a = the pelvis pose (x, z, pitch), the root coordinates
themselves; q_b = the six leg joints from the planar leg's inverse model (19), each leg from the
hip (x, z) to its fixed ankle. The inverse exists while each hip-ankle distance stays below
thigh + shank (20); the optimizer keeps it ε below (23). Heel and toe forces of both feet come
from QP (14).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import TaskError
from mjtraj.ik.inverse import TaskMotion
from mjtraj.kinematics import PlanarPoint
from mjtraj.phases.stance import SIDES, PlanarStance

# ankle - hip as an affine function of the pelvis (x, z, pitch)
HIP_TO_ANKLE = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def stack_motion(root_z, root_zd, root_zdd, parts, n_z: int) -> TaskMotion:
    """q = (pelvis, left leg, right leg), the pelvis being the first three task coordinates."""
    S = root_z.shape[0]
    eye = np.zeros((S, 3, n_z))
    eye[:, :, :3] = np.eye(3)
    zero = np.zeros((S, 3, n_z))

    def cat(root, key):
        return np.concatenate([root] + [getattr(m, key) for m in parts], axis=1)

    return TaskMotion(
        q=cat(root_z, "q"),
        qd=cat(root_zd, "qd"),
        qdd=cat(root_zdd, "qdd"),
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

    sites = ("heel_l", "toe_l", "heel_r", "toe_r")
    n_z = 3
    z_typical = (0.05, 0.05, 0.1)  # m, m, rad: how much a pelvis coordinate may move
    extra_rows = {"contact_margin": 1}

    def __post_init__(self):
        for key, pose in (("pelvis.start", self.start), ("pelvis.end", self.end)):
            margins = self.domain(np.array([pose]))[0][0]
            if np.any(margins > 0):
                side = SIDES[int(np.argmax(margins))]
                raise TaskError(
                    f"{key} = {[float(x) for x in pose]}: leg {side} cannot reach its ankle "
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

    def task_motion(self, z, zd, zdd) -> TaskMotion:
        """q = (pelvis, left leg, right leg) and its Jacobians with respect to the pelvis (x, z, pitch)."""
        parts = [
            leg.motion(z, zd, zdd, ankle, HIP_TO_ANKLE, pitch_row=2, foot_pitch=0.0)
            for leg, ankle in zip(self.legs, self.ankles, strict=True)
        ]
        return stack_motion(z, zd, zdd, parts, 3)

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

    def dynamics(self, q, v, a, derivatives: bool = True) -> PhaseDynamics:
        return self.contact_dynamics(q, v, a, derivatives)

    def path_violation(self, q: np.ndarray) -> float:
        """max distance of a heel or toe from its place on the floor, m."""
        return self.placement_error(q, self.site_targets(dict(zip(SIDES, self.ankles, strict=True))))

    # --- full formulation (II-C) ----------------------------------------------------------------
    @cached_property
    def q_start(self) -> np.ndarray:
        z = self.z_start[None]
        return self.task_motion(z, 0 * z, 0 * z).q[0]

    @cached_property
    def q_end(self) -> np.ndarray:
        z = self.z_end[None]
        return self.task_motion(z, 0 * z, 0 * z).q[0]

    @cached_property
    def _soles(self):
        """Each foot's sole point (as a planar chain), its target on the floor, its pitch row."""
        out = []
        for k, side in enumerate(SIDES):
            point = PlanarPoint.from_model(self.robot.pin_model, self.robot.frame_id(f"sole_{side}"))
            target = self.ankles[k] + self.robot.site_position_in_body(f"sole_{side}")[[0, 2]]
            pitch = np.zeros(self.robot.pin_model.nv)
            pitch[list(point.hinges)] = 1.0  # foot pitch = θ + hip + knee + ankle
            out.append((point, target, pitch))
        return out

    equality_orders = (0, 0, 0, 1, 1, 1, 2, 2, 2) * 2  # per foot: (x, z, pitch) × (g, G q̇, G q̈ + Ġ q̇)

    def equalities(self, q, v, a):
        """(12) for both feet flat and fixed: g = (sole x, sole z, foot pitch) - target, G q̇,
        G q̈ + Ġ q̇, per foot: (S, 18) and d/d(q, q̇, q̈) (S, 18, 3 nv)."""
        S, nv = q.shape
        values, jacs = [], []
        for point, target, pitch in self._soles:
            p, J, H, T = point.derivatives(q, order=3)
            Hv = np.einsum("scij,sj->sci", H, v)
            pos = [
                p - target,
                np.einsum("scj,sj->sc", J, v),
                np.einsum("scj,sj->sc", J, a) + np.einsum("sci,si->sc", Hv, v),
            ]
            ang = [q @ pitch, v @ pitch, a @ pitch]
            for order in range(3):
                values += [pos[order], ang[order][:, None]]
                jp = np.zeros((S, 2, 3 * nv))
                if order == 0:
                    jp[:, :, :nv] = J
                elif order == 1:
                    jp[:, :, :nv], jp[:, :, nv : 2 * nv] = Hv, J
                else:
                    jp[:, :, :nv] = np.einsum("scijk,sj,sk->sci", T, v, v) + np.einsum("scij,sj->sci", H, a)
                    jp[:, :, nv : 2 * nv], jp[:, :, 2 * nv :] = 2.0 * Hv, J
                ja = np.zeros((S, 1, 3 * nv))
                ja[:, 0, order * nv : (order + 1) * nv] = pitch
                jacs += [jp, ja]
        values = np.concatenate(values, axis=1)
        jacs = np.concatenate(jacs, axis=1)
        return values, jacs
