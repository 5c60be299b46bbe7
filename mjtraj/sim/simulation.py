"""A plan played in MuJoCo by a torque controller, with what the floor does to the feet (docs/validation.md).

The model is a copy of the robot's own MJCF model (same bodies, masses and floor). Contact is set
to approximate the planner's rigid, Coulomb contacts:

- Coulomb μ of every geom = the planner's μ (or another ``mu`` to test a plan against);
- elliptic friction cones (the exact cone, as in QP (14)), ``impratio`` 10 so that sticking
  contacts creep less (MuJoCo's friction is soft: a tangential load makes a contact drift a
  little, which shows up as slip);
- contact ``solref`` (time constant 4 ms = 4 steps, critically damped) instead of MuJoCo's
  20 ms: a stiffer floor, a standing robot sinks ~1 mm instead of ~10 mm;
- step ``timestep`` (1 ms), Euler integration, the controller called between ``mj_step1`` and
  ``mj_step2`` so it sees the state it acts on;
- the velocity product (``velocity_product``): MuJoCo's soft contact sets each contact row's
  J q̈ = a_ref - R f, with a_ref from the row's distance and speed, and leaves out J̇ q̇, although
  the point's acceleration is J q̈ + J̇ q̇. For a foot that stands while its leg moves, J̇ q̇ is
  1-2 m/s² and shifts where the contact comes to rest by J̇ q̇ / K: once R f < J̇ q̇ (a corner
  carrying less than ~45 N on the planar walk's rear toe) the corner leaves the floor while the
  plan, and the force balance, still load it, and the foot's CoP jumps to its other end.
  The loop subtracts J̇ q̇ from a_ref (``stepping.velocity_product``), so the law holds on the true
  acceleration.

The plan (in pinocchio's coordinates, as planned) is turned into MuJoCo's (free joints differ:
Robot.to_mujoco). The simulation starts from the planned initial state (floating base and
joints), moved by µm so that each contact is compressed as it is at rest under its planned load
(``preload``: from the planned state itself every contact would carry the same load at first),
and runs for the plan's duration plus ``hold`` seconds at the final reference. Motor torques are clipped to u_max
and every clip is recorded. Per step it records q, q̇, the applied torques, the world-frame force
the floor exerts on each body that touches it and at each contact point (the force
``mj_contactForce`` gives, in the world frame), each body's centre of pressure, and the positions
of the planned contact points. The steps run in a compiled loop (mjtraj.sim.stepping), MuJoCo
called from it without Python in between; its wall time is the real-time factor's (the first
simulation of a process loads the compiled loop first, a fraction of a second, not counted).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from mjtraj.contact import GRAVITY
from mjtraj.errors import ModelError
from mjtraj.model import Robot
from mjtraj.sim import mjc, stepping
from mjtraj.sim.controllers import FeedforwardPD, Scheduled, WholeBodyQP
from mjtraj.sim.plan import Plan

CONTROLLERS = {"qp": WholeBodyQP, "pd": FeedforwardPD}


@dataclass(frozen=True)
class SimOptions:
    """How the plan is simulated (see the module docstring for the contact model)."""

    controller: str = "qp"
    timestep: float = 1e-3  # s
    mu: float | None = None  # floor μ; None: the planner's
    hold: float = 0.0  # s simulated after the plan's end, at its final reference
    solref_timeconst: float = 0.004  # s
    impratio: float = 10.0
    margin: float = 5e-5  # m
    velocity_product: bool = True  # add J̇ q̇ to each contact's reference acceleration (module docstring)
    preload: bool = True  # start with every contact compressed by its planned load (``preload``)


@dataclass(frozen=True)
class Perturbation:
    """What differs from the plan's world in one Monte Carlo trial (mjtraj.sim.robustness): each
    body's mass and inertia scaled by ``mass_scale`` (nbody,), the floor ``floor_height`` m higher,
    its Coulomb μ ``floor_mu``, the motors acting ``delay_steps`` steps late with Gaussian torque
    noise of std ``torque_noise`` (nu,) N·m, the controller reading the joints with Gaussian noise
    of std ``encoder_noise`` rad and their speeds with ``velocity_noise`` rad/s (the floating base
    as it is: its estimate is not modelled), and a horizontal ``push`` force (N, world) on the base
    body from ``push_start`` for ``push_duration`` s. ``seed`` draws the noise."""

    mass_scale: np.ndarray
    floor_height: float
    floor_mu: float
    delay_steps: int
    torque_noise: np.ndarray
    encoder_noise: float
    velocity_noise: float
    push: np.ndarray
    push_start: float
    push_duration: float
    seed: int


@dataclass(frozen=True)
class SimResult:
    """Simulated samples at every step k (time t_k, before the step).

    q (T, nq), v (T, nv), u (T, nu) applied (clipped) torques, clipped (T, nu) bool;
    per body touching the floor ``bodies``: force (T, B, 3) world frame, N, on the body;
    cop_x (T, B) m (NaN without load); per contact point ``points`` (planned sites, then other
    bodies): point_force (T, P, 3); site positions {planned contact site: (T, 3)}; wall time in
    seconds; controller failures (steps where the QP fell back to feedforward + PD).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    clipped: np.ndarray
    bodies: tuple[str, ...]
    force: np.ndarray
    cop_x: np.ndarray
    points: tuple[str, ...]
    point_force: np.ndarray
    site_positions: dict[str, np.ndarray]
    wall_seconds: float
    controller: str
    controller_failures: int
    timestep: float
    kkt_steps: int | None = None  # QP controller: steps its active-set KKT solves settled (no piqp)
    preload_shift: float = 0.0  # largest change of a coordinate by ``preload`` at the start

    def slip(self, site: str, planned: np.ndarray | None = None, loaded: np.ndarray | None = None) -> float:
        """Largest horizontal distance a site moved while on the floor, m: over each run of steps
        where the plan has it on the floor (``planned``, (T,) bool; default: throughout) and its
        body carries load (``loaded``, (T,) bool; default: always), from where it was at the run's
        first such step."""
        p = self.site_positions[site][:, :2]
        keep = np.ones(len(p), dtype=bool) if planned is None else planned.copy()
        if loaded is not None:
            keep &= loaded
        worst, start = 0.0, None
        for k in range(len(p)):
            if not keep[k]:
                if planned is not None and not planned[k]:
                    start = None  # off the floor as planned: the next contact starts afresh
                continue
            if start is None:
                start = p[k]
            worst = max(worst, float(np.linalg.norm(p[k] - start)))
        return worst

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return float(len(self.t) * self.timestep / self.wall_seconds)


def contact_model(robot: Robot, mu: float, options: SimOptions) -> mujoco.MjModel:
    """A copy of the robot's MuJoCo model with the contact parameters of the module docstring."""
    m = copy.deepcopy(robot.mj_model)
    m.opt.timestep = options.timestep
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    m.opt.impratio = options.impratio
    m.geom_friction[:, 0] = mu
    m.geom_solref[:] = (options.solref_timeconst, 1.0)
    m.geom_margin[:] = options.margin
    # the motors' peak torque, applied by MuJoCo's own control clamp
    m.actuator_ctrllimited[:] = 1
    m.actuator_ctrlrange[:] = np.stack([-robot.motors.torque_max, robot.motors.torque_max], axis=1)
    return m


def _check_contacts(m: mujoco.MjModel) -> None:
    """The recording reads each contact's force from efc_force as (normal, t1, t2): it needs
    elliptic cones and condim 3 on every colliding geom (what ``mj_contactForce`` then returns)."""
    dims = {int(m.geom_condim[g]) for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]}
    if dims - {3}:
        raise ModelError(f"colliding geoms have condim {sorted(dims)}; the simulation records condim 3 only")


def preload(m: mujoco.MjModel, d: mujoco.MjData, plan: Plan, iterations: int = 3) -> float:
    """Move the initial configuration (by µm) so that every contact is compressed as MuJoCo's
    soft contact is at rest under its planned load: its distance from the contact surface
    (dist - margin) = -R f / (K imp), with f the planned normal force of its point shared among
    the MuJoCo contacts nearest that point (a box foot's corners). Started from the planned
    state itself, every contact has the same compression whatever its load, and for the first
    few ms the floor pushes on a foot that has just landed as on one that carries the robot.
    Least-squares steps on the contacts' normal distances; returns the largest change of a
    coordinate (m or rad)."""
    site_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in plan.sites]
    forces = plan.forces[0, :, -1] if plan.forces is not None else np.zeros(len(site_ids))
    start = d.qpos.copy()
    jac = np.zeros((3, m.nv))
    for _ in range(iterations):
        # each contact of a body with planned points: its point (the nearest), its body, the
        # sign of that body's side (the contact's distance grows along the normal for geom2)
        contacts = []
        for i in range(d.ncon):
            con = d.contact[i]
            side = 1 if m.geom_bodyid[con.geom[1]] else 0
            body = int(m.geom_bodyid[con.geom[side]])
            mine = [j for j, s in enumerate(site_ids) if m.site_bodyid[s] == body]
            if con.efc_address >= 0 and mine:
                j = min(mine, key=lambda j: np.linalg.norm(d.site_xpos[site_ids[j]] - con.pos))
                contacts.append((con, j, body, 1.0 if side else -1.0))
        if not contacts:
            return 0.0
        share = np.bincount([j for _, j, _, _ in contacts], minlength=len(site_ids))
        J, gap = np.zeros((len(contacts), m.nv)), np.zeros(len(contacts))
        for r, (con, j, body, sign) in enumerate(contacts):
            a = con.efc_address
            K, _, imp, _ = d.efc_KBIP[a]
            gap[r] = -d.efc_R[a] * max(forces[j], 0.0) / share[j] / (K * imp) - (con.dist - con.includemargin)
            mujoco.mj_jac(m, d, jac, None, con.pos, body)
            J[r] = sign * (con.frame[:3] @ jac)
        mujoco.mj_integratePos(m, d.qpos, np.linalg.lstsq(J, gap, rcond=None)[0], 1.0)
        mujoco.mj_forward(m, d)
    return float(np.max(np.abs(d.qpos - start)))


def _perturb_model(m: mujoco.MjModel, p: Perturbation) -> None:
    """Masses and inertias scaled, the floor (the world's colliding geoms) raised."""
    m.body_mass[:] *= p.mass_scale
    m.body_inertia[:] *= p.mass_scale[:, None]
    floor = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0 and (m.geom_contype[g] or m.geom_conaffinity[g])]
    m.geom_pos[floor, 2] += p.floor_height


def _disturbance(m: mujoco.MjModel, p: Perturbation, times: np.ndarray) -> stepping.Disturbance:
    """A trial's disturbances in the loop: the controller reads noisy joints, its torques act late
    and noisy, and the base is pushed."""
    rng = np.random.default_rng(p.seed)
    joints = m.actuator_trnid[:, 0]  # the motors' joints: what the encoders read
    T = len(times)
    noisy = bool(p.encoder_noise or p.velocity_noise)
    shape = (T, len(joints))
    q_noise = rng.normal(0.0, p.encoder_noise, shape) if noisy else np.zeros(shape)
    v_noise = rng.normal(0.0, p.velocity_noise, shape) if noisy else np.zeros(shape)
    return stepping.Disturbance(
        noisy,
        m.jnt_qposadr[joints].astype(np.int64),
        m.jnt_dofadr[joints].astype(np.int64),
        q_noise,
        v_noise,
        np.zeros((T, m.nu)),  # the commands; the one delay_steps old acts
        int(p.delay_steps),
        np.ascontiguousarray(rng.normal(0.0, 1.0, (T, m.nu)) * p.torque_noise),
        (times >= p.push_start) & (times < p.push_start + p.push_duration),
        np.asarray(p.push, dtype=float),
        int(m.jnt_bodyid[0]) if m.njnt else 0,  # the root joint's body
    )


def _run(m, d, controller, T: int, disturbance, velocity_product: bool, load: bool = False) -> stepping.Record:
    """The loop (mjtraj.sim.stepping.advance) over each run of steps with one controller, piqp
    solving the QPs the active set leaves, the contact record grown where it is full. ``load``:
    no step, only the compiled loop loaded for each controller (numba's cache)."""
    views = stepping.views(m, d)
    record = stepping.empty_record(T, m, 8 * T)
    command = np.zeros(m.nu)
    for start, stop, control in controller.segments(T):
        k, entry = start, stepping.START
        while True:
            k, why = stepping.advance(
                views,
                k,
                start if load else stop,
                entry,
                command,
                control.pd,
                control.qp,
                disturbance,
                record,
                velocity_product,
            )
            if why == stepping.DONE:
                break
            if why == stepping.NEED_QP:
                x = control.solve_piqp()
                if x is None:  # command holds controller (a)'s torques
                    control.failures += 1
                else:
                    control.qp.x[:] = x
                    stepping.qp_torques(control.qp, command)
                entry = stepping.APPLY
            elif why == stepping.FULL:
                record = stepping.grown(record)
                entry = stepping.RECORD
    return record


def _gather(records: tuple, T: int, body_ids: list[int], points: list[tuple[int, int]], m, sites_xpos, loaded: float):
    """World forces on each body (T, B, 3) and at each contact point (T, P, 3), CoP x per body
    (T, B). A MuJoCo contact counts for the point of its body nearest to it: a planned contact
    site (the four corners of a box foot gather at its heel and toe, as in the plan) or, on a
    body the plan does not put in contact, the body itself."""
    force, moment_x = np.zeros((T, len(body_ids), 3)), np.zeros((T, len(body_ids)))
    point_force = np.zeros((T, len(points), 3))
    step, geoms, pos, frames, local = records
    if len(step):
        world = np.einsum("cji,cj->ci", frames.reshape(-1, 3, 3), local)  # on geom2, from geom1
        column = np.full(m.nbody, -1)
        column[body_ids] = np.arange(len(body_ids))
        for side, sign in ((0, -1.0), (1, 1.0)):
            j = column[m.geom_bodyid[geoms[:, side]]]
            on = np.flatnonzero(j >= 0)
            j = j[on]
            np.add.at(force, (step[on], j), sign * world[on])
            np.add.at(moment_x, (step[on], j), sign * world[on, 2] * pos[on, 0])
            # nearest point of the same body
            best, distance = np.full(len(on), -1), np.full(len(on), np.inf)
            for p, (body, site) in enumerate(points):
                mine = np.asarray(body_ids)[j] == body
                if site < 0:
                    dist = np.where(mine, 0.0, np.inf)
                else:
                    dist = np.where(mine, np.linalg.norm(pos[on] - sites_xpos[step[on], site], axis=1), np.inf)
                closer = dist < distance
                best[closer], distance[closer] = p, dist[closer]
            np.add.at(point_force, (step[on], best), sign * world[on])
    with np.errstate(invalid="ignore", divide="ignore"):
        carried = force[:, :, 2] > loaded
        cop_x = np.where(carried, moment_x / np.where(carried, force[:, :, 2], 1.0), np.nan)
    return force, point_force, cop_x


def simulate(
    robot: Robot, plan: Plan, options: SimOptions = SimOptions(), perturbation: Perturbation | None = None
) -> SimResult:
    """Track ``plan`` with the controller ``options.controller``, in the plan's world or in the one
    ``perturbation`` makes."""
    floor_mu = options.mu if options.mu is not None else plan.mu if plan.mu is not None else 1.0
    if perturbation is not None:
        floor_mu = perturbation.floor_mu
    m = contact_model(robot, floor_mu, options)
    if perturbation is not None:
        _perturb_model(m, perturbation)
    d = mujoco.MjData(m)
    if plan.q.shape[1] != m.nq or plan.v.shape[1] != m.nv:
        raise ModelError(f"the plan has {plan.q.shape[1]} coordinates, the model {robot.name} has {m.nq}")
    plan = plan.in_mujoco(robot)
    d.qpos[:], d.qvel[:] = plan.q[0], plan.v[0]
    mujoco.mj_forward(m, d)
    _check_contacts(m)
    shift = preload(m, d, plan) if options.preload else 0.0
    steps = int(round((plan.duration + options.hold) / options.timestep))
    times = plan.t[0] + options.timestep * np.arange(steps + 1)
    make = CONTROLLERS[options.controller]
    # the QP holds the feet on the floor: where the plan switches contacts, one per contact state
    controller = Scheduled(make) if plan.switches and issubclass(make, WholeBodyQP) else make()
    controller.reset(robot, m, d, plan, times)
    limit = robot.motors.torque_max
    weight = robot.total_mass * GRAVITY
    # every body with a geom that collides, world excluded: the feet
    body_ids = sorted({int(m.geom_bodyid[g]) for g in range(m.ngeom) if m.geom_contype[g] and m.geom_bodyid[g]})
    site_ids = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in plan.sites}
    T = len(times)
    disturbance = None if perturbation is None else _disturbance(m, perturbation, times)
    mjc.Layout.of_installed().check(m, d)
    _run(m, d, controller, T, disturbance, options.velocity_product, load=True)  # not timed
    start = time.perf_counter()
    record = _run(m, d, controller, T, disturbance, options.velocity_product)
    wall = time.perf_counter() - start
    out_sites = record.sites
    out_clip = np.abs(record.u) > limit
    out_u = np.clip(record.u, -limit, limit)  # what the motors applied
    # contact points: the planned sites, then every other body that touches the floor
    points = [(int(m.site_bodyid[sid]), sid) for sid in site_ids.values()]
    planned_bodies = {b for b, _ in points}
    points += [(b, -1) for b in body_ids if b not in planned_bodies]
    force, point_force, cop_x = _gather(stepping.contacts(record), T, body_ids, points, m, out_sites, 0.01 * weight)
    point_names = list(site_ids) + [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b, s in points if s < 0]
    positions = {s: out_sites[:, sid] for s, sid in site_ids.items()}
    return SimResult(
        times,
        record.q,
        record.v,
        out_u,
        out_clip,
        tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in body_ids),
        force,
        cop_x,
        tuple(point_names),
        point_force,
        positions,
        wall,
        options.controller,
        controller.failures,
        options.timestep,
        getattr(controller, "kkt_steps", None),
        shift,
    )
