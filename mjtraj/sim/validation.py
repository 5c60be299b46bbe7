"""Planned vs simulated: the metrics of docs/validation.md, each against its threshold from the task file.

Metrics (``validation`` block of report.json), over the plan's span [0, t_f] (a ``hold`` after it
only shows whether the robot stays put, and counts for tracking, slip and contacts):

- ``contact_force_rms_error``: RMS over steps and bodies in contact of ‖f_sim - f_plan‖ (net world
  force on each foot), divided by the weight m g;
- ``friction_usage_max_planned`` / ``_simulated``: max ‖f_t‖ / (μ f_n) at the contact points
  (heel, toe) that carry more than 1 % of m g; μ is the planner's in both, so a simulation that
  leans on more friction than the plan allowed shows usage above 1;
- ``foot_friction_usage_max_planned`` / ``_simulated``: the same on each stance foot's net force,
  where it carries more than 1 % of m g: how near the foot as a whole is to sliding (a lightly
  loaded corner may sit on its cone, usage 1, while the foot is far from it);
- ``cop_error_max`` (m): centre of pressure of each planned stance foot (in the plan's contact
  state at the step, the one the controller follows), simulated vs planned, where both carry
  more than 1 % of m g;
- ``slip_max`` (m): largest horizontal drift of a contact point while the plan has it on the
  floor and it carries load, from where it was when that contact began;
- ``unplanned_liftoff_time`` (s): time a foot the plan has on the floor carries less than 1 % of
  m g;
- ``unplanned_contact_time`` (s): time a body the plan has off the floor (a swing foot, or a body
  the plan never puts in contact) carries more;
- ``energy_planned``, ``energy_simulated`` (J): criterion (28), exact max(·, 0), trapezoid rule,
  on the planned torques and joint speeds and on the simulated (applied) ones; their
  ``energy_relative_error``;
- ``tracking_rms`` (rad): RMS over steps and actuated joints of q_sim - q_plan;
- ``base_position_error_max`` (m): the root body's position, simulated vs planned;
- ``base_orientation_error_max`` (rad): the angle between its simulated and planned orientation
  (with the position error: the robot did not fall);
- ``torque_saturation_fraction``: share of (step, motor) pairs where the command was clipped;
- ``realtime_factor``: simulated seconds per wall second (reported, no threshold: it is the
  machine's, not the plan's).

A metric without meaning for the run (contacts of a fixed-base arm) is null and not judged. The
thresholds come from the task's [validation] section (``mjtraj.task.ValidationSpec``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from mjtraj import criteria
from mjtraj.certify import TOLERANCE as CERTIFIED
from mjtraj.contact import GRAVITY
from mjtraj.model import Robot
from mjtraj.sim.plan import Plan
from mjtraj.sim.simulation import SimOptions, SimResult, simulate

# relative slack of a verdict: the certification's tolerance (mjtraj.certify), so that a plan whose
# constraints are certified to 1e-6 of their scale is not failed for that residue (a G1 walk's
# lightly loaded corner has planned friction usage 1 + 6e-7), and a contact sliding on its cone
# (usage 1 ± rounding) passes
TOLERANCE = CERTIFIED


@dataclass(frozen=True)
class Validation:
    """A plan, its simulation and the metrics."""

    plan: Plan
    sim: SimResult
    metrics: dict
    thresholds: dict

    @property
    def verdicts(self) -> dict[str, bool]:
        out = {}
        for name, limit in self.thresholds.items():
            value = self.metrics.get(name)
            if value is not None:
                out[name] = bool(value <= limit * (1 + TOLERANCE) + TOLERANCE)
        return out

    @property
    def passed(self) -> bool:
        return all(self.verdicts.values())

    def summary(self) -> dict:
        """The ``validation`` block of report.json."""
        verdicts = self.verdicts
        return {
            "passed": self.passed,
            **self.metrics,
            "thresholds": dict(self.thresholds),
            "verdicts": verdicts,
            "failed": [name for name, ok in verdicts.items() if not ok],
        }


def _kinematics(m: mujoco.MjModel, q: np.ndarray, site_ids, body_id: int):
    """World positions of sites (S, n, 3) and of one body (S, 3), and the body's orientation
    (S, 3, 3), along configurations q (S, nq)."""
    d = mujoco.MjData(m)
    sites, body, rot = np.empty((len(q), len(site_ids), 3)), np.empty((len(q), 3)), np.empty((len(q), 3, 3))
    for i, qi in enumerate(q):
        d.qpos[:] = qi
        mujoco.mj_kinematics(m, d)
        sites[i] = d.site_xpos[site_ids]
        body[i] = d.xpos[body_id]
        rot[i] = d.xmat[body_id].reshape(3, 3)
    return sites, body, rot


def _angle_between(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Rotation angle of R1ᵀ R2 for stacks of rotation matrices (S, 3, 3), rad."""
    trace = np.einsum("sji,sji->s", R1, R2)
    return np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))


def _energy(t, u, v, robot: Robot) -> float:
    return float(criteria.cumulative_energy(t, u, v, robot.motors.resistance, robot.motors.kem)[-1])


def _time_where(mask: np.ndarray, dt: float) -> float:
    return float(mask.sum() * dt)


def metrics(robot: Robot, plan: Plan, sim: SimResult) -> dict:
    """The metrics of the module docstring; the plan in MuJoCo's coordinates (Plan.in_mujoco)."""
    plan = plan.in_mujoco(robot)
    mu = plan.mu
    m = robot.mj_model
    weight = robot.total_mass * GRAVITY
    loaded = 0.01 * weight
    t = sim.t
    span = t <= plan.t[-1] + 1e-12
    qa = m.jnt_qposadr[m.actuator_trnid[:, 0]]
    va = m.jnt_dofadr[m.actuator_trnid[:, 0]]
    root_body = 1  # the first body under the world carries the floating base (or the arm's root)
    q_plan = plan.at(t, plan.q)
    out = {
        "controller": sim.controller,
        "timestep": sim.timestep,
        "duration": float(t[-1] - t[0]),
        "controller_failures": sim.controller_failures,
        "torque_clips": int(sim.clipped.sum()),
        "torque_saturation_fraction": float(sim.clipped.mean()),
        "tracking_rms": float(np.sqrt(np.mean((sim.q[:, qa] - q_plan[:, qa]) ** 2))),
        "energy_planned": _energy(plan.t, plan.u, plan.v[:, va], robot),
        "energy_simulated": _energy(t[span], sim.u[span], sim.v[span][:, va], robot),
        "realtime_factor": sim.realtime_factor,
    }
    out["energy_relative_error"] = abs(out["energy_simulated"] - out["energy_planned"]) / max(
        abs(out["energy_planned"]), 1e-12
    )
    site_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in plan.sites]
    plan_sites, plan_base, plan_rot = _kinematics(m, plan.q, site_ids, root_body)
    _, sim_base, sim_rot = _kinematics(m, sim.q, site_ids, root_body)
    base_plan = np.stack([np.interp(t, plan.t, plan_base[:, j]) for j in range(3)], axis=1)
    out["base_position_error_max"] = float(np.max(np.linalg.norm(sim_base - base_plan, axis=1)))
    nearest = np.clip(np.searchsorted(plan.t, t), 0, len(plan.t) - 1)
    out["base_orientation_error_max"] = float(np.max(_angle_between(sim_rot, plan_rot[nearest])))
    contact_keys = (
        "contact_force_rms_error",
        "friction_usage_max_planned",
        "friction_usage_max_simulated",
        "foot_friction_usage_max_planned",
        "foot_friction_usage_max_simulated",
        "cop_error_max",
        "slip_max",
        "unplanned_liftoff_time",
        "unplanned_contact_time",
    )
    if not plan.sites and not sim.bodies:
        return out | dict.fromkeys(contact_keys)
    # planned forces in 3D world coordinates: a planar plan carries (f_x, f_z)
    f_plan = plan.forces if plan.forces is not None else np.zeros((len(plan.t), 0, 2))
    if f_plan.shape[2] == 2:
        f_plan = np.stack([f_plan[:, :, 0], np.zeros(f_plan.shape[:2]), f_plan[:, :, 1]], axis=2)
    site_body = [int(m.site_bodyid[s]) for s in site_ids]
    body_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in sim.bodies]
    stance = [b for b in body_ids if b in site_body]
    per_body_plan = np.zeros((len(plan.t), len(body_ids), 3))
    moment_plan = np.zeros((len(plan.t), len(body_ids)))  # Σ f_z x per body
    for j, b in enumerate(body_ids):
        mine = [i for i, sb in enumerate(site_body) if sb == b]
        if mine:
            per_body_plan[:, j] = f_plan[:, mine].sum(axis=1)
            fz = f_plan[:, mine, 2]
            moment_plan[:, j] = (fz * plan_sites[:, mine, 0]).sum(axis=1)
    f_plan_t = plan.at(t, per_body_plan)
    err = np.linalg.norm(sim.force - f_plan_t, axis=2)[span]
    out["contact_force_rms_error"] = float(np.sqrt(np.mean(err**2)) / weight)
    fz_p, ft_p = f_plan[:, :, 2], np.linalg.norm(f_plan[:, :, :2], axis=2)
    carrying = fz_p > loaded
    out["friction_usage_max_planned"] = (
        float(np.max(ft_p[carrying] / (mu * fz_p[carrying]))) if carrying.any() else None
    )
    fz_s, ft_s = sim.point_force[:, :, 2], np.linalg.norm(sim.point_force[:, :, :2], axis=2)
    carrying = fz_s > loaded
    out["friction_usage_max_simulated"] = (
        float(np.max(ft_s[carrying] / (mu * fz_s[carrying]))) if carrying.any() else 0.0
    )
    # which bodies the plan has on the floor at every step (a walk switches them): the state the
    # controller follows (Plan.active_at at the same times)
    on = plan.active_at(t)  # (T, P)
    planned_on = np.zeros((len(t), len(body_ids)), dtype=bool)
    for i, sb in enumerate(site_body):
        planned_on[:, body_ids.index(sb)] |= on[:, i]

    # per stance foot, on its net force: how a flat foot slides (a corner that carries little may
    # sit on its cone while the foot as a whole is far from sliding); a swing foot that brushes the
    # floor is unplanned contact, not a stance foot's friction
    def foot_usage(force: np.ndarray, on: np.ndarray):
        fz, ft = force[..., 2], np.linalg.norm(force[..., :2], axis=-1)
        foot_loaded = on & (fz > loaded)
        return float(np.max(ft[foot_loaded] / (mu * fz[foot_loaded]))) if foot_loaded.any() else None

    stance_cols = [j for j, b in enumerate(body_ids) if b in stance]
    planned_on_samples = np.zeros((len(plan.t), len(body_ids)), dtype=bool)
    on_samples = plan.active if plan.active is not None else np.ones((len(plan.t), len(plan.sites)), dtype=bool)
    for i, sb in enumerate(site_body):
        planned_on_samples[:, body_ids.index(sb)] |= on_samples[:, i]
    out["foot_friction_usage_max_planned"] = foot_usage(
        per_body_plan[:, stance_cols], planned_on_samples[:, stance_cols]
    )
    out["foot_friction_usage_max_simulated"] = (
        foot_usage(sim.force[:, stance_cols], (planned_on & span[:, None])[:, stance_cols]) or 0.0
    )
    # moment and force interpolated apart: a foot loaded at a switch has no CoP before it
    cop_plan_t = plan.at(t, moment_plan) / np.maximum(f_plan_t[:, :, 2], 1e-12)
    cop_errors = [
        np.abs(sim.cop_x[:, j] - cop_plan_t[:, j])[
            span & planned_on[:, j] & (f_plan_t[:, j, 2] > loaded) & (sim.force[:, j, 2] > loaded)
        ]
        for j, b in enumerate(body_ids)
        if b in stance
    ]
    cop_errors = np.concatenate(cop_errors) if cop_errors else np.zeros(0)
    out["cop_error_max"] = float(cop_errors.max()) if cop_errors.size else None
    carries = sim.force[:, :, 2] > loaded
    out["slip_max"] = max(
        (sim.slip(s, on[:, i], carries[:, body_ids.index(site_body[i])]) for i, s in enumerate(plan.sites)),
        default=0.0,
    )
    lifted = (planned_on & ~carries).any(axis=1)
    touching = (~planned_on & carries).any(axis=1)
    out["unplanned_liftoff_time"] = _time_where(lifted, sim.timestep)
    out["unplanned_contact_time"] = _time_where(touching, sim.timestep)
    return out


def validate(robot: Robot, plan: Plan, options: SimOptions, thresholds: dict[str, float]) -> Validation:
    """Simulate a plan and judge it: each metric named in ``thresholds`` must stay under its bound
    (the task's [validation] section: ``ValidationSpec.thresholds``)."""
    sim = simulate(robot, plan, options)
    plan = plan.in_mujoco(robot)  # the metrics compare in MuJoCo's coordinates
    return Validation(plan, sim, metrics(robot, plan, sim), dict(thresholds))


SEGMENT_KEYS = (
    "energy_planned",
    "energy_simulated",
    "energy_relative_error",
    "contact_force_rms_error",
    "friction_usage_max_planned",
    "friction_usage_max_simulated",
    "foot_friction_usage_max_planned",
    "foot_friction_usage_max_simulated",
    "cop_error_max",
    "slip_max",
    "tracking_rms",
)


def _window(plan: Plan, sim: SimResult, t0: float, t1: float) -> tuple[Plan, SimResult]:
    """The plan's samples in [t0, t1] and the simulated steps in [t0, t1)."""
    ps = (plan.t >= t0 - 1e-12) & (plan.t <= t1 + 1e-12)
    ss = (sim.t >= t0 - 1e-12) & (sim.t < t1 - 1e-12)
    plan_w = dataclasses.replace(
        plan,
        t=plan.t[ps],
        q=plan.q[ps],
        v=plan.v[ps],
        a=plan.a[ps],
        u=plan.u[ps],
        forces=None if plan.forces is None else plan.forces[ps],
        active=None if plan.active is None else plan.active[ps],
    )
    sim_w = dataclasses.replace(
        sim,
        t=sim.t[ss],
        q=sim.q[ss],
        v=sim.v[ss],
        u=sim.u[ss],
        clipped=sim.clipped[ss],
        force=sim.force[ss],
        cop_x=sim.cop_x[ss],
        point_force=sim.point_force[ss],
        site_positions={k: x[ss] for k, x in sim.site_positions.items()},
    )
    return plan_w, sim_w


def segment_metrics(robot: Robot, result: Validation, starts: np.ndarray, kinds) -> list[dict]:
    """The metrics of SEGMENT_KEYS over each phase [start_j, start_j+1) of a walk's plan."""
    plan, sim = result.plan, result.sim
    ends = np.append(starts[1:], plan.t[-1])
    out = []
    for kind, t0, t1 in zip(kinds, starts, ends, strict=True):
        values = metrics(robot, *_window(plan, sim, float(t0), float(t1)))
        out.append({"kind": str(kind), "start": float(t0), "end": float(t1)} | {k: values[k] for k in SEGMENT_KEYS})
    return out


def walk_metrics(robot: Robot, result: Validation, root_x: int) -> dict:
    """Distance the simulated pelvis walked, and the simulated energy per metre and cost of
    transport E / (m g d) over the plan's span."""
    sim, plan = result.sim, result.plan
    span = sim.t <= plan.t[-1] + 1e-12
    x = sim.q[span][:, root_x]
    distance = float(x[-1] - x[0])
    energy = result.metrics["energy_simulated"]
    weight = robot.total_mass * GRAVITY
    return {
        "distance_simulated": distance,
        "energy_per_metre_simulated": energy / distance if distance > 0 else None,
        "cost_of_transport_simulated": energy / (weight * distance) if distance > 0 else None,
    }
