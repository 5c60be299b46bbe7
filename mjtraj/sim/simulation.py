"""A plan played in MuJoCo with planned feedforward torques plus joint PD (controller (a), DESIGN §6).

The model is the robot's own MJCF (same masses, same floor); the sole and floor friction are set
to the planner's μ, the step to ``timestep``. The simulation starts from the planned initial state.
At every step the motors get u = u_plan(t) + K_p (q_plan - q) + K_d (q̇_plan - q̇) on the actuated
joints, clipped to u_max (every clip is counted). Contact forces come from ``mj_contactForce``,
turned into the world frame and summed per foot, as the force the floor exerts on the foot.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mjtraj.model import Robot


@dataclass(frozen=True)
class SimResult:
    """Simulated samples at every step: time (S,), q and q̇ (S, nq / nv), applied torques (S, nu),
    clipped (S, nu) bool, foot forces {foot geom: (S, 3) world, N}, foot positions {site: (S, 3)}."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    clipped: np.ndarray
    foot_forces: dict[str, np.ndarray]
    site_positions: dict[str, np.ndarray]

    def slip(self, site: str) -> float:
        """Largest horizontal distance a site moved from where it started, m."""
        p = self.site_positions[site]
        return float(np.max(np.linalg.norm(p[:, :2] - p[0, :2], axis=1)))


def _interpolate(t, t_plan, values):
    """Linear interpolation of planned samples (S, k) at times t (T,), held at the ends: (T, k)."""
    return np.stack([np.interp(t, t_plan, values[:, j]) for j in range(values.shape[1])], axis=1)


def simulate(
    robot: Robot,
    t_plan,
    q_plan,
    v_plan,
    u_plan,
    feet: tuple[str, ...],
    sites: tuple[str, ...] = (),
    mu: float | None = None,
    timestep: float = 1e-3,
    kp: float = 400.0,
    kd: float = 20.0,
    duration: float | None = None,
) -> SimResult:
    """Track a plan (t, q, q̇, u samples; u for the actuated joints) and record what happens.

    ``feet`` are the geoms whose contact forces are summed (one entry per foot); ``sites`` are
    recorded in the world frame (for slip). ``duration`` defaults to the plan's length.
    """
    m = robot.mj_model
    saved = (m.opt.timestep, m.geom_friction.copy())
    try:
        m.opt.timestep = timestep
        if mu is not None:
            m.geom_friction[:, 0] = mu
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = q_plan[0], v_plan[0]
        mujoco.mj_forward(m, d)
        steps = int(round((duration if duration is not None else t_plan[-1] - t_plan[0]) / timestep))
        qa = robot.actuated_q_index
        va = robot.actuated_v_index
        limit = robot.motors.torque_max
        foot_ids = {name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) for name in feet}
        site_ids = {name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) for name in sites}
        # the reference at every step, interpolated once rather than inside the step loop
        times = t_plan[0] + timestep * np.arange(steps + 1)
        q_refs, v_refs, u_ffs = (_interpolate(times, t_plan, x) for x in (q_plan, v_plan, u_plan))
        out_t, out_q, out_v, out_u, out_clip = [], [], [], [], []
        forces = {name: [] for name in feet}
        positions = {name: [] for name in sites}
        wrench = np.zeros(6)
        for k, t in enumerate(times):
            q_ref, v_ref = q_refs[k], v_refs[k]
            u = u_ffs[k] + kp * (q_ref[qa] - d.qpos[qa]) + kd * (v_ref[va] - d.qvel[va])
            clipped = np.abs(u) > limit
            u = np.clip(u, -limit, limit)
            d.ctrl[:] = u
            per_foot = {name: np.zeros(3) for name in feet}
            for i in range(d.ncon):
                contact = d.contact[i]
                for name, gid in foot_ids.items():
                    if gid in (contact.geom1, contact.geom2):
                        mujoco.mj_contactForce(m, d, i, wrench)
                        world = contact.frame.reshape(3, 3).T @ wrench[:3]  # on geom2, from geom1
                        per_foot[name] += world if contact.geom2 == gid else -world
            for name in feet:
                forces[name].append(per_foot[name])
            for name, sid in site_ids.items():
                positions[name].append(d.site_xpos[sid].copy())
            out_t.append(t)
            out_q.append(d.qpos.copy())
            out_v.append(d.qvel.copy())
            out_u.append(u)
            out_clip.append(clipped)
            mujoco.mj_step(m, d)
        return SimResult(
            np.array(out_t),
            np.array(out_q),
            np.array(out_v),
            np.array(out_u),
            np.array(out_clip),
            {k: np.array(v) for k, v in forces.items()},
            {k: np.array(v) for k, v in positions.items()},
        )
    finally:
        m.opt.timestep, m.geom_friction[:] = saved[0], saved[1]
