"""A point held on a straight line: the path constraint of section III, x_e(t) = x_path (26).

The robot is a planar two-link chain in the vertical x-z plane whose end point (a site) must stay
on the vertical line x = x_path. In the paper's notation (II-D): z_a = z_e, z_b = x_e = x_path,
q_a is empty and q_b = (θ1, θ2) comes from the inverse geometric model (19). The inverse exists
while -z_max < z_e < z_max with z_max = sqrt((l1 + l2)² - x_path²) (30); the optimizer keeps
|z_e| - z_max + ε ≤ 0 (23).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.dynamics import PhaseDynamics, fully_actuated
from mjtraj.errors import ModelError, TaskError
from mjtraj.ik import PlanarTwoLink, TaskMotion, joint_motion
from mjtraj.model import Robot
from mjtraj.phases.protocol import PhaseDefaults

_AXIS_MINUS_Y = np.array([0.0, -1.0, 0.0])


def planar_chain(robot: Robot, site: str, elbow: int) -> PlanarTwoLink:
    """The two-link chain of a robot whose two hinges turn about -y and whose links lie along x."""
    m = robot.mj_model
    if m.njnt != 2 or any(m.jnt_type[j] != 3 for j in range(2)):  # mjJNT_HINGE
        raise ModelError(f"model {robot.name}: a line-path phase needs a chain of exactly two hinges")
    for j in range(2):
        if not np.allclose(m.jnt_axis[j], _AXIS_MINUS_Y):
            raise ModelError(f"model {robot.name}: joint {m.joint(j).name} must turn about -y (0 -1 0)")
    second_body = m.body(m.jnt_bodyid[1]).name
    link1 = robot.body_position_in_parent(second_body)
    link2 = robot.site_position_in_body(site)
    if m.site_bodyid[m.site(site).id] != m.jnt_bodyid[1]:
        raise ModelError(f'model {robot.name}: site "{site}" is not on the second link {second_body}')
    for name, vec in (("link 1", link1), ("link 2", link2)):
        if abs(vec[1]) > 1e-12 or abs(vec[2]) > 1e-12 or vec[0] <= 0:
            raise ModelError(f"model {robot.name}: {name} must lie along +x of its body, got {vec.tolist()}")
    return PlanarTwoLink(float(link1[0]), float(link2[0]), elbow)


@dataclass(frozen=True)
class LinePath(PhaseDefaults):
    """The end point held on x = x_path, moving from z_start to z_end, at rest at both ends (27)."""

    robot: Robot
    site: str
    x_path: float  # m (26)
    z_start: float  # m (27)
    z_end: float  # m (27)
    elbow: int = 1  # +1: θ2 > 0; -1: the other inverse geometric model solution
    epsilon: float = 1e-3  # margin of (23), m

    @cached_property
    def chain(self) -> PlanarTwoLink:
        return planar_chain(self.robot, self.site, self.elbow)

    @property
    def z_max(self) -> float:
        """Reach along the line (30), in m."""
        reach = self.chain.l1 + self.chain.l2
        return float(np.sqrt(max(reach**2 - self.x_path**2, 0.0)))

    def __post_init__(self):
        reach = self.chain.l1 + self.chain.l2
        if not 0.0 < abs(self.x_path) < reach:
            raise TaskError(f"path.x = {self.x_path} m: the line must lie within the reach 0 < |x| < {reach} m")
        limit = self.z_max - self.epsilon
        for key, z in (("path.z_start", self.z_start), ("path.z_end", self.z_end)):
            if abs(z) > limit:
                raise TaskError(f"{key} = {z} m is unreachable: |z| must be ≤ z_max - ε = {limit:.6g} m (30)")

    # --- reduced formulation (II-D) -------------------------------------------------------
    n_z = 1

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) at every sample: [z - z_max + ε, -z - z_max + ε] (S, 2), and d/dz (S, 2, 1)."""
        z = z[:, 0]
        values = np.stack([z, -z], axis=1) - self.z_max + self.epsilon
        grad = np.broadcast_to(np.array([[1.0], [-1.0]]), (z.size, 2, 1))
        return values, grad

    def task_motion(self, z, zd, zdd, jacobian: bool = True) -> TaskMotion:
        """q_b, q̇_b, q̈_b (19), (22) from z_e and its derivatives, with their Jacobians."""
        points = np.column_stack([np.full(z.shape[0], self.x_path), z[:, 0]])
        q = self.chain.inverse(points)
        _, F1, F2, *F3 = self.chain.derivatives(q, order=3 if jacobian else 2)
        F3 = F3[0] if F3 else None
        return joint_motion(q, F1, F2, F3, np.array([[0.0], [1.0]]), z, zd, zdd, jacobian=jacobian)

    def clamp(self, z: np.ndarray) -> np.ndarray:
        """z pulled back into the domain (for baselines that step outside it; counted)."""
        limit = self.z_max - 0.5 * self.epsilon
        return np.clip(z, -limit, limit)

    # --- full formulation (II-C) ----------------------------------------------------------
    @cached_property
    def q_start(self) -> np.ndarray:
        return self.chain.inverse(np.array([[self.x_path, self.z_start]]))[0]

    @cached_property
    def q_end(self) -> np.ndarray:
        return self.chain.inverse(np.array([[self.x_path, self.z_end]]))[0]

    equality_orders = (0, 1, 2)  # time-derivative order of each row of (12)
    full = True

    def equalities(self, q, v, a):
        """(12) for g(q) = x_e(q) - x_path: [g, G q̇, G q̈ + Ġ q̇] (S, 3) and d/d(q, q̇, q̈) (S, 3, 3n)."""
        p, F1, F2, F3 = self.chain.derivatives(q, order=3)
        G, G2, G3 = F1[:, 0], F2[:, 0], F3[:, 0]  # x row
        G2v = np.einsum("sij,sj->si", G2, v)
        values = np.stack(
            [
                p[:, 0] - self.x_path,
                np.einsum("si,si->s", G, v),
                np.einsum("si,si->s", G, a) + np.einsum("si,si->s", G2v, v),
            ],
            axis=1,
        )
        n = q.shape[1]
        jac = np.zeros((q.shape[0], 3, 3 * n))
        jac[:, 0, :n] = G
        jac[:, 1, :n], jac[:, 1, n : 2 * n] = G2v, G
        jac[:, 2, :n] = np.einsum("sijk,sj,sk->si", G3, v, v) + np.einsum("sij,sj->si", G2, a)
        jac[:, 2, n : 2 * n], jac[:, 2, 2 * n :] = 2.0 * G2v, G
        return values, jac

    def dynamics(self, q, v, a, derivatives: bool = True, fraction: np.ndarray | None = None) -> PhaseDynamics:
        """Fully actuated: u = RNEA (1) with no contact force."""
        return fully_actuated(self.robot.pin_model, self._data, q, v, a, derivatives)

    @cached_property
    def _data(self):
        return self.robot.pin_model.createData()

    def path_violation(self, q: np.ndarray) -> float:
        """max |x_e(q) - x_path| over samples, from pinocchio's placement of the site (Fig. 4)."""
        model, data = self.robot.pin_model, self._data
        frame = self.robot.frame_id(self.site)
        worst = 0.0
        for qi in q:
            pin.framesForwardKinematics(model, data, qi)
            worst = max(worst, abs(data.oMf[frame].translation[0] - self.x_path))
        return worst
