"""What the planar biped's fixed-contact phases share: legs, fixed feet, contact dynamics, checks.

A phase keeps some feet flat on the floor (their ankles at fixed points) and moves the pelvis,
and in single support the swing foot, as its reduced coordinates z_a (II-D); the legs follow
from the planar leg's inverse model (19). Contact forces at the fixed feet's heel and toe come
from QP (14), whose feasibility margin is one more inequality row per sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.contact import ContactDynamics
from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import ModelError
from mjtraj.ik.planar_leg import PlanarLeg
from mjtraj.model import Robot

SIDES = ("l", "r")


def planar_leg(robot: Robot, side: str, epsilon: float) -> tuple[PlanarLeg, float]:
    """The leg's lengths from the model, and the ankle's height above a flat sole, m."""
    thigh = -robot.body_position_in_parent(f"shank_{side}")[2]
    shank = -robot.body_position_in_parent(f"foot_{side}")[2]
    sole = robot.site_position_in_body(f"sole_{side}")
    if thigh <= 0 or shank <= 0:
        raise ModelError(f"model {robot.name}: leg {side} must hang along -z")
    return PlanarLeg(float(thigh), float(shank), knee=-1, epsilon=epsilon), float(-sole[2])


@dataclass(frozen=True)
class PlanarStance:
    """Base of the planar phases: the robot, friction μ, f_min (N), ε of (23) (m)."""

    robot: Robot
    mu: float
    f_min: float
    epsilon: float

    sites = ()  # contact sites: a class attribute or property of each phase

    @cached_property
    def legs(self) -> tuple[PlanarLeg, PlanarLeg]:
        return tuple(planar_leg(self.robot, side, self.epsilon)[0] for side in SIDES)

    @cached_property
    def ankle_height(self) -> float:
        return planar_leg(self.robot, "l", self.epsilon)[1]

    @cached_property
    def contact(self) -> ContactDynamics:
        return ContactDynamics(self.robot, self.sites, self.mu, self.f_min)

    @cached_property
    def _data(self):
        return self.robot.pin_model.createData()

    def contact_dynamics(self, q, v, a, derivatives: bool) -> PhaseDynamics:
        sol = self.contact.solve(q, v, a, derivatives)
        extra = {"contact_margin": sol.margin[:, None]}
        if not derivatives:
            return PhaseDynamics(sol.u, extra=extra, forces=sol.f)
        return PhaseDynamics(sol.u, sol.du, extra, {"contact_margin": sol.dmargin[:, None]}, sol.f)

    def site_targets(self, ankles: dict[str, np.ndarray]) -> np.ndarray:
        """Where each contact site must stay: on the floor below its fixed foot's ankle."""
        return np.array([ankles[s[-1]] + self.robot.site_position_in_body(s)[[0, 2]] for s in self.sites])

    def placement_error(self, q: np.ndarray, targets: np.ndarray) -> float:
        """max distance of a contact site from its place on the floor (pinocchio's kinematics), m."""
        model, data = self.robot.pin_model, self._data
        ids = [self.robot.frame_id(s) for s in self.sites]
        worst = 0.0
        for qi in q:
            pin.framesForwardKinematics(model, data, qi)
            for fid, target in zip(ids, targets, strict=True):
                worst = max(worst, float(np.linalg.norm(data.oMf[fid].translation[[0, 2]] - target)))
        return worst
