"""Contact forces that hold a robot still: QP (14) at rest, for planar and 3D point contacts.

At rest (q̇ = q̈ = 0) the motors supply u = g_act(q) - J_actᵀ f, and the contact forces f at the
points ``sites`` (world frame) balance the unactuated rows, J_rootᵀ f = g_root(q). Among the
forces that do, this picks the ones of least Joule loss Σ R u² / K² + ρ‖f‖², with f_n ≥ f_min
and Coulomb friction: the exact cone |f_x| ≤ μ f_z for planar contacts (k = 2: (f_x, f_z)),
the inscribed pyramid |f_x|, |f_y| ≤ μ/√2 f_z for 3D ones (k = 3: four facets, inside the cone
whatever the direction of the tangential force). It is how a standing keyframe gets its planned
forces and torques.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from mjtraj.errors import SolverError
from mjtraj.model import Robot
from mjtraj.solver.qp import solve_qp


def point_jacobians(robot: Robot, q: np.ndarray, sites, k: int) -> np.ndarray:
    """(P·k, nv): the world-frame velocity of each site point, rows (x, z) for k = 2, (x, y, z) for 3."""
    model = robot.pin_model
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = [0, 2] if k == 2 else [0, 1, 2]
    blocks = []
    for site in sites:
        J = pin.getFrameJacobian(model, data, robot.frame_id(site), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        blocks.append(J[rows])
    return np.vstack(blocks)


def equilibrium_forces(robot: Robot, q, sites, mu: float, f_min: float = 0.0, k: int = 3, regularization=1e-6):
    """Forces (P, k) and motor torques (nu,) that hold configuration q (pinocchio's) at rest."""
    model = robot.pin_model
    nv = model.nv
    tau = pin.rnea(model, model.createData(), q, np.zeros(nv), np.zeros(nv))
    J = point_jacobians(robot, q, sites, k)
    act = robot.actuated_v_index
    root = np.setdiff1d(np.arange(nv), act)
    J_a, J_r = J[:, act], J[:, root]
    W = robot.motors.resistance / robot.motors.kem**2
    n = J.shape[0]
    P = 2.0 * (J_a * W) @ J_a.T + 2.0 * regularization * np.eye(n)
    c = -2.0 * (J_a * W) @ tau[act]
    slope = mu if k == 2 else mu / np.sqrt(2.0)
    G, h = [], []
    for i in range(len(sites)):
        z = i * k + k - 1
        row = np.zeros(n)
        row[z] = -1.0
        G.append(row)
        h.append(-f_min)
        for t in range(k - 1):
            for sign in (1.0, -1.0):
                row = np.zeros(n)
                row[i * k + t], row[z] = sign, -slope
                G.append(row)
                h.append(0.0)
    sol = solve_qp(P, c, np.array(G), np.array(h), J_r.T, tau[root], eps_abs=1e-10, eps_rel=1e-10)
    if not sol.found:
        raise SolverError(
            f"no contact forces at {', '.join(sites)} hold this posture still with μ = {mu} and f_min = {f_min} N"
        )
    f = sol.x
    return f.reshape(len(sites), k), tau[act] - J_a.T @ f
