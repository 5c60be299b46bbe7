"""What the fixed-contact phases of a biped share, planar or 3D: feet flat on the floor, the legs'
inverse model, contact dynamics, the checks of a task's numbers.

A phase keeps some feet flat on the floor (their ankles, the foot frames' origins, at fixed
points) and moves the pelvis, and in single support the swing foot, as its reduced coordinates
z_a (II-D), in the robot's ``Space`` (``mjtraj.phases.space``): the legs follow from their inverse
model (``mjtraj.ik.planar_stance``, ``mjtraj.ik.spatial_stance``). Contact forces at the fixed
feet's contact points (heel and toe in the plane, the four sole corners in 3D) come from QP (14),
whose feasibility margin is one more inequality row per sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.contact import ContactDynamics
from mjtraj.description import SIDES
from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import ModelError, TaskError
from mjtraj.model import Robot
from mjtraj.phases.protocol import PhaseDefaults
from mjtraj.phases.space import PLANE, Space, space_of
from mjtraj.phases.transfer import capped_feet, phase_caps


def floor_key(side: str, floor) -> str:
    """How a task names a foot's place on the floor: feet.left_x = x, feet.left = [x, y]."""
    name = "left" if side == "l" else "right"
    values = [float(c) for c in np.atleast_1d(floor)]
    return f"feet.{name}_x = {values[0]}" if len(values) == 1 else f"feet.{name} = {values}"


@dataclass(frozen=True)
class Stance(PhaseDefaults):
    """Feet flat with their ankles above ``ankles`` (side → the place on the floor: (x) or (x, y));
    the pelvis from ``start`` to ``end``, at rest at both ends. μ, f_min (N), ε of (23) (m);
    ``numerical``: Newton's leg inverse even where a closed form exists (3D)."""

    robot: Robot
    ankles: dict
    start: tuple
    end: tuple
    mu: float = 0.8
    f_min: float = 10.0
    epsilon: float = 1e-3
    numerical: bool = False

    swing = None  # the foot that moves, in single support

    @cached_property
    def space(self) -> Space:
        return space_of(self.robot)

    @property
    def full(self) -> bool:
        """The full formulation (II-C) takes the planar phases (their feet as equalities (12))."""
        return self.space is PLANE

    def ankle_height(self, side: str) -> float:
        """The foot origin (the "ankle") above the floor with the foot flat, m."""
        return -self.robot.feet[side].sole_z

    def ankle_point(self, side: str, floor) -> np.ndarray:
        return self.space.ankle_point(floor, self.ankle_height(side))

    @property
    def placed(self) -> dict:
        """Where every foot is on the floor at the start (side → (x) or (x, y))."""
        return dict(self.ankles)

    @cached_property
    def feet(self):
        """The legs' inverse model, the feet other than the swing foot fixed."""
        ankles = {s: self.ankle_point(s, f) for s, f in self.placed.items()}
        return self.space.feet(self.robot, ankles, self.epsilon, self.swing, self.numerical, self.tilt)

    tilt = 0.5  # rad, in 3D the bound on a swing foot's angles (the spatial legs' domain)

    @cached_property
    def fixed_feet(self) -> dict[str, np.ndarray]:
        """The ankle points of the feet on the floor."""
        return {s: self.ankle_point(s, f) for s, f in self.ankles.items() if s != self.swing}

    @property
    def sites(self) -> tuple[str, ...]:
        """The contact points of the feet on the floor, in the order of the forces."""
        return tuple(site for side in SIDES if side in self.fixed_feet for site in self.robot.feet[side].contact_sites)

    @property
    def z_start(self) -> np.ndarray:
        return np.asarray(self.start, dtype=float)

    @property
    def z_end(self) -> np.ndarray:
        return np.asarray(self.end, dtype=float)

    def check_pose(self, key: str, pose) -> None:
        """A pelvis (dims,) with a foot pose after it in single support must be a pose of the
        space, within reach of every leg; else one line naming it."""
        d = self.space.dims
        if np.shape(self.start) != (d,) or np.shape(self.end) != (d,):
            raise TaskError(f"pelvis.start, pelvis.end: a {self.space.name} pelvis pose has {d} coordinates")
        margins = self.domain(np.asarray(pose, dtype=float)[None])[0][0][:2]
        if np.any(margins > 0):
            side = SIDES[int(np.argmax(margins))]
            if side == self.swing:
                which = "the swing leg cannot reach its ankle"
            elif self.swing is not None:
                which = "the stance leg cannot reach its ankle"
            else:
                which = f"leg {side} cannot reach its ankle at {floor_key(side, self.ankles[side])}"
            raise TaskError(
                f"{key} = {[float(x) for x in pose[:d]]}: {which} "
                f"(hip-ankle distance exceeds thigh + shank - ε by {margins.max():.4g} m)"
            )

    def soles_overlap(self, a: str, floor_a, b: str, floor_b) -> bool:
        """Whether feet a and b, flat and pointing +x at those places, overlap (in the plane:
        whether their heel-to-toe spans do)."""
        fa, fb = self.robot.feet[a], self.robot.feet[b]
        pa, pb = np.atleast_1d(floor_a), np.atleast_1d(floor_b)
        spans = [(fa.sole_x, fb.sole_x)] + ([(fa.sole_y, fb.sole_y)] if self.space.lateral else [])
        return all(pa[k] + sa[0] < pb[k] + sb[1] and pb[k] + sb[0] < pa[k] + sa[1] for k, (sa, sb) in enumerate(spans))

    # --- the inverse model's domain (23) ----------------------------------------------------
    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23): the legs' inverse model's existence domain at every sample, per leg (S, 2) then
        any bound of the model on a swing foot's pose, and d/dz."""
        return self.feet.domain(np.atleast_2d(z))

    def task_motion(self, z, zd, zdd, jacobian: bool = True):
        """pinocchio's (q, v, a) and their Jacobians with respect to (z, ż, z̈)."""
        return self.feet.pinocchio_motion(z, zd, zdd, jacobian)

    def clamp(self, z: np.ndarray) -> np.ndarray:
        """z pulled back within the legs' reach (for baselines; counted)."""
        return self.feet.clamp(z)

    # --- contact dynamics (14) --------------------------------------------------------------
    transfer = None  # (landing, lifting) side of a walk's double support

    @property
    def timed(self) -> bool:
        """Whether the contact model depends on the phase's fraction (the load caps of a walk)."""
        return self.transfer is not None

    @cached_property
    def contact(self) -> ContactDynamics:
        groups = tuple(points for _, points in capped_feet(self.sites, self.transfer))
        return ContactDynamics(
            self.robot, self.sites, self.mu, self.f_min, dim=self.space.contact_dim, load_groups=groups
        )

    def dynamics(self, q, v, a, derivatives: bool = True, fraction: np.ndarray | None = None) -> PhaseDynamics:
        sol = self.contact.solve(q, v, a, derivatives, phase_caps(self, fraction))
        extra = {"contact_margin": sol.margin[:, None]}
        if not derivatives:
            return PhaseDynamics(sol.u, extra=extra, forces=sol.f)
        return PhaseDynamics(sol.u, sol.du, extra, {"contact_margin": sol.dmargin[:, None]}, sol.f)

    # --- checks -----------------------------------------------------------------------------
    @cached_property
    def _data(self):
        return self.robot.pin_model.createData()

    def path_violation(self, q: np.ndarray) -> float:
        """max distance of a contact point from its place on the floor (pinocchio's kinematics), m."""
        model, data, axes = self.robot.pin_model, self._data, list(self.space.world)
        ids, targets = [], []
        for side, ankle in self.fixed_feet.items():
            for site in self.robot.feet[side].contact_sites:
                ids.append(self.robot.frame_id(site))
                targets.append(ankle + self.robot.site_position_in_body(site)[axes])
        worst = 0.0
        for qi in q:
            pin.framesForwardKinematics(model, data, qi)
            for fid, target in zip(ids, targets, strict=True):
                worst = max(worst, float(np.linalg.norm(data.oMf[fid].translation[axes] - target)))
        return worst

    # --- full formulation (II-C): the fixed feet as equalities (12) at the knots --------------
    @property
    def leg_existence(self):
        """(23) from the joints, for the full formulation (``PlanarFeet.leg_existence``)."""
        return self.feet.leg_existence if self.full else None

    @property
    def equality_orders(self) -> tuple[int, ...]:
        return self.feet.equality_orders

    def equalities(self, q, v, a):
        """(12) for the fixed feet, flat: (S, 9 per foot) and d/d(q, q̇, q̈) (``PlanarFeet``)."""
        if not self.full:
            raise ModelError("the full formulation (II-C) takes planar phases only")
        return self.feet.equalities(q, v, a)

    @cached_property
    def q_start(self) -> np.ndarray:
        z = self.z_start[None]
        return self.task_motion(z, 0 * z, 0 * z).q[0]

    @cached_property
    def q_end(self) -> np.ndarray:
        z = self.z_end[None]
        return self.task_motion(z, 0 * z, 0 * z).q[0]
