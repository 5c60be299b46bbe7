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
from mjtraj.kinematics import PlanarPoint
from mjtraj.model import Robot
from mjtraj.phases.protocol import PhaseDefaults

SIDES = ("l", "r")


def require_planar(robot: Robot) -> None:
    """A planar phase needs a planar robot's description (its root, legs and feet)."""
    if robot.feet is None or not robot.feet["l"].planar:
        raise ModelError(
            f"model {robot.name}: a planar phase needs the description of a planar robot (robots/NAME.toml "
            "whose base has a planar root: slide x, slide z, hinge about y)"
        )


def planar_leg(robot: Robot, side: str, epsilon: float) -> tuple[PlanarLeg, float]:
    """The leg's lengths from the model (hip to knee, knee to ankle), and the ankle's height above
    a flat sole, m."""
    model = robot.pin_model
    knee, ankle = (model.getJointId(j) for j in robot.legs[side][1:])
    thigh, shank = -model.jointPlacements[knee].translation[2], -model.jointPlacements[ankle].translation[2]
    if thigh <= 0 or shank <= 0:
        raise ModelError(f"model {robot.name}: leg {side} must hang along -z")
    return PlanarLeg(float(thigh), float(shank), knee=-1, epsilon=epsilon), float(-robot.feet[side].sole_z)


@dataclass(frozen=True)
class PlanarStance(PhaseDefaults):
    """Base of the planar phases: the robot, friction μ, f_min (N), ε of (23) (m)."""

    robot: Robot
    mu: float
    f_min: float
    epsilon: float

    @cached_property
    def legs(self) -> tuple[PlanarLeg, PlanarLeg]:
        return tuple(planar_leg(self.robot, side, self.epsilon)[0] for side in SIDES)

    @cached_property
    def ankle_height(self) -> float:
        return planar_leg(self.robot, "l", self.epsilon)[1]

    @cached_property
    def foot_length(self) -> float:
        """Heel to toe, m (the longer foot)."""
        return max(foot.length for foot in self.robot.feet.values())

    @cached_property
    def q_order(self) -> np.ndarray:
        """Where (root x, z, pitch, left leg, right leg) sit in the model's q (= q̇)."""
        model, root = self.robot.pin_model, self.robot.generated.planar_root
        names = (*root, *self.robot.legs["l"], *self.robot.legs["r"])
        return np.array([model.joints[model.getJointId(n)].idx_q for n in names])

    def site_side(self, site: str) -> str:
        """The foot ("l" or "r") a contact site belongs to."""
        return next(s for s, foot in self.robot.feet.items() if site in foot.sites())

    @cached_property
    def contact(self) -> ContactDynamics:
        return ContactDynamics(self.robot, self.sites, self.mu, self.f_min)

    @cached_property
    def _data(self):
        return self.robot.pin_model.createData()

    def contact_dynamics(self, q, v, a, derivatives: bool, caps: np.ndarray | None = None) -> PhaseDynamics:
        sol = self.contact.solve(q, v, a, derivatives, caps)
        extra = {"contact_margin": sol.margin[:, None]}
        if not derivatives:
            return PhaseDynamics(sol.u, extra=extra, forces=sol.f)
        return PhaseDynamics(sol.u, sol.du, extra, {"contact_margin": sol.dmargin[:, None]}, sol.f)

    def site_targets(self, ankles: dict[str, np.ndarray]) -> np.ndarray:
        """Where each contact site must stay: on the floor below its fixed foot's ankle."""
        return np.array([ankles[self.site_side(s)] + self.robot.site_position_in_body(s)[[0, 2]] for s in self.sites])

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

    # --- full formulation (II-C): the fixed feet as equalities (12) at the knots ------------------
    def leg_existence(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) from the joints, for the full formulation: per leg, |hip - ankle| - (A + B) + ε,
        where |hip - ankle|² = A² + B² + 2AB cos(knee). The reduced formulation keeps it by its
        domain; the full one must be held to it too, or it straightens the knees the reduced
        one may not (S, 2) and d/dq (S, 2, nv)."""
        model = self.robot.pin_model
        values, jac = np.zeros((q.shape[0], 2)), np.zeros((q.shape[0], 2, model.nv))
        for i, (side, leg) in enumerate(zip(SIDES, self.legs, strict=True)):
            joint = model.joints[model.getJointId(self.robot.legs[side][1])]
            A, B, theta = leg.thigh, leg.shank, q[:, joint.idx_q]
            reach = np.sqrt(A**2 + B**2 + 2 * A * B * np.cos(theta))
            values[:, i] = reach - (A + B) + leg.epsilon
            jac[:, i, joint.idx_v] = -A * B * np.sin(theta) / reach
        return values, jac

    @cached_property
    def q_start(self) -> np.ndarray:
        z = self.z_start[None]
        return self.task_motion(z, 0 * z, 0 * z).q[0]

    @cached_property
    def q_end(self) -> np.ndarray:
        z = self.z_end[None]
        return self.task_motion(z, 0 * z, 0 * z).q[0]

    def _sole(self, side: str, ankle: np.ndarray):
        """A foot's sole point (as a planar chain), its target on the floor, its pitch row."""
        sole = self.robot.feet[side].sole_site
        point = PlanarPoint.from_model(self.robot.pin_model, self.robot.frame_id(sole))
        target = ankle + self.robot.site_position_in_body(sole)[[0, 2]]
        pitch = np.zeros(self.robot.pin_model.nv)
        pitch[list(point.hinges)] = 1.0  # foot pitch = θ + hip + knee + ankle
        return point, target, pitch

    def foot_equalities(self, q, v, a, ankles: dict[str, np.ndarray]):
        """(12) for feet flat and fixed with their ankles at ``ankles``: per foot, g = (sole x,
        sole z, foot pitch) - target, G q̇, G q̈ + Ġ q̇: (S, 9 per foot) and d/d(q, q̇, q̈)."""
        S, nv = q.shape
        values, jacs = [], []
        for side, ankle in ankles.items():
            point, target, pitch = self._sole(side, ankle)
            p, J, H, T = point.derivatives(q, order=3)
            Hv = np.einsum("scij,sj->sci", H, v)
            acc = np.einsum("scj,sj->sc", J, a) + np.einsum("sci,si->sc", Hv, v)
            pos = [p - target, np.einsum("scj,sj->sc", J, v), acc]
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
        return np.concatenate(values, axis=1), np.concatenate(jacs, axis=1)
