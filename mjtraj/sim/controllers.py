"""Torque controllers that track a plan in MuJoCo (docs/validation.md).

Both act once per step between ``mj_step1`` and ``mj_step2``, so the mass matrix, bias forces
and Jacobians they read belong to the state they control, and give the motor torques they ask
for, in actuator order; the simulation clips them to u_max and counts every clip. Here they are
set up for a plan (``reset``: gains, references per step, the QP's constant rows, as the tables
of mjtraj.sim.stepping); the steps themselves run in the simulation's compiled loop
(mjtraj.sim.stepping), which calls MuJoCo without Python in between.

- ``FeedforwardPD`` (controller (a)): u = u_plan + K_p (q_plan - q) + K_d (q̇_plan - q̇) on the
  actuated joints.
- ``WholeBodyQP`` (controller (b), the default): inverse dynamics with contacts, one QP per step
  (piqp) over the accelerations a and the contact forces f at the planned contact points,

      min  ½ ‖a - a_des‖² + ½ w_f ‖f - f_plan‖²,
           a_des = q̈_plan + K_p (q_plan ⊖ q) + K_d (q̇_plan - q̇)   (every dof, the floating base too)
      s.t. M_root a + h_root = J_rootᵀ f                    (the unactuated rows of (1))
           J_foot a + J̇_foot q̇ = -K_foot J_foot q̇          (stance feet do not slide or turn: rows
                                                             x, y, yaw of J_foot; damped)
           f_z ≥ f_min, |f_t| ≤ μ f_z                         (2D: the exact cone; 3D: inscribed pyramid)
           u_lo ≤ M_act a + h_act - J_actᵀ f ≤ u_hi          (the envelope (25) at the current speed)

  and applies u = M_act a + h_act - J_actᵀ f. The floor holds a stance foot along its normal
  (z, roll, pitch); the QP does not: a foot held there too keeps the compression of its
  contacts, and where the plan moves load from one foot to the other the simulated split lags
  until tracking errors grow. Left to the torques, the compression follows the planned forces
  within a few ms.

  In a walk (``Scheduled``, one QP per contact state), a foot off the floor is tracked in the
  world: its leg's rows of a_des are q̈_plan plus a PD (``swing_kp``, ``swing_kd``) on the foot's
  world pose mapped through the leg's Jacobian, in place of the joint PD, so the foot lands where
  and as flat as planned where the base is a fraction of a mm off (with the joint PD it met the
  floor 10 ms early, bounced, and tipped onto its toe). μ and f_min are the planner's, not the
  floor's: a floor more slippery than the plan assumed shows up as slip.

  Each step is solved by an active-set method on the QP's KKT system, warm-started from the
  inequalities active at the last step (usually none): it keeps a solution only where every KKT
  condition holds, so it is the optimum (stepping.active_set, compiled); piqp solves the steps it
  does not settle in a few rounds (``WholeBodyQP.solve_piqp``, 300-400 µs on the humanoid). Where
  the QP is not solved, the step falls back to controller (a) and the failure is counted.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco
import numpy as np
import piqp

from mjtraj.model import Robot
from mjtraj.sim.plan import Plan
from mjtraj.sim.stepping import PDTables, QPTables, active_set, qp_build, views


@dataclass(frozen=True)
class References:
    """The plan at every step k (interpolated once, before the loop): q (T, nq), q̇ and q̈ (T, nv),
    u (T, nu) in actuator order, contact forces (T, P, k) or None."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    u: np.ndarray
    f: np.ndarray | None

    @classmethod
    def of(cls, plan: Plan, times: np.ndarray) -> References:
        f = plan.at(times, plan.forces) if plan.forces is not None else None
        return cls(*(plan.at(times, x) for x in (plan.q, plan.v, plan.a, plan.u)), f)


def _actuated(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """qpos and dof address of the joint each actuator drives (one joint per motor, gear 1)."""
    joints = m.actuator_trnid[:, 0]
    return m.jnt_qposadr[joints].astype(np.int64), m.jnt_dofadr[joints].astype(np.int64)


def _rows(values, shape=None) -> np.ndarray:
    """A C-contiguous float array, the layout the compiled loop is built for."""
    out = np.ascontiguousarray(values, dtype=float)
    return out if shape is None else out.reshape(shape)


@dataclass
class FeedforwardPD:
    """Planned torques plus joint PD on the actuated joints, gains in N·m/rad and N·m·s/rad."""

    kp: float = 400.0
    kd: float = 20.0
    failures: int = 0

    def reset(self, robot: Robot, m: mujoco.MjModel, d: mujoco.MjData, plan: Plan, times) -> None:
        qa, va = _actuated(m)
        ref = References.of(plan, times)
        # the feedforward part per step, u_plan + K_p q_plan + K_d q̇_plan, computed once
        feedforward = _rows(ref.u + self.kp * ref.q[:, qa] + self.kd * ref.v[:, va])
        self.pd = PDTables(feedforward, qa, va, float(self.kp), float(self.kd))
        self.qp = None

    def segments(self, steps: int) -> list[tuple[int, int, FeedforwardPD]]:
        """The steps this controller controls: all of them."""
        return [(0, steps, self)]


@dataclass
class WholeBodyQP:
    """Inverse-dynamics tracking with contact forces, one QP per step (module docstring), solved in
    the compiled loop (mjtraj.sim.stepping: ``qp_build``, ``active_set``), by piqp where that does
    not settle it (``solve_piqp``).

    Gains in 1/s² and 1/s act on accelerations of every dof; ``force_weight`` w_f in (m/s²)²/N²
    picks the internal forces of double support close to the plan's; ``foot_damping`` K_foot
    (1/s) drives a stance foot's velocity back to zero.
    """

    kp: float = 400.0
    kd: float = 40.0
    force_weight: float = 1e-5
    foot_damping: float = 20.0
    swing: tuple[str, ...] = ()  # feet off the floor in this contact state (a walk's): tracked in the world
    swing_kp: float = 2500.0  # 1/s², their world-pose PD
    swing_kd: float = 100.0  # 1/s
    # the steps it controls where a schedule gives it some only (Scheduled): its swing feet's
    # references are computed at those; None: at every step
    steps: np.ndarray | None = None
    failures: int = 0
    active_set_rounds: int = 4  # KKT solves a step tries before piqp (stepping.active_set)
    settings: dict = field(default_factory=dict)  # piqp settings
    _solver: piqp.DenseSolver | None = field(default=None, repr=False)

    def reset(self, robot: Robot, m: mujoco.MjModel, d: mujoco.MjData, plan: Plan, times) -> None:
        _, va = _actuated(m)
        ref = References.of(plan, times)
        nv, T = m.nv, len(times)
        root = np.setdiff1d(np.arange(nv), va).astype(np.int64)
        sites = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in plan.sites], dtype=np.int64)
        feet = np.array(list(dict.fromkeys(int(m.site_bodyid[s]) for s in sites)), dtype=np.int64)
        k = plan.forces.shape[2] if plan.forces is not None else 2
        # planar plans carry (f_x, f_z) and hold a foot's (x, z, pitch); 3D ones (f_x, f_y, f_z), all six
        axes = np.array([0, 2] if k == 2 else [0, 1, 2], dtype=np.int64)
        swing_rows = np.array([0, 2, 4] if k == 2 else range(6), dtype=np.int64)
        mu = plan.mu if plan.mu is not None else 1.0
        mu = mu if k == 2 else mu / np.sqrt(2.0)
        n_f, n_root, n_act = len(sites) * k, len(root), len(va)
        # a stance foot's rows of J_foot q̈ = ...: those the floor does not hold (x, y, yaw; planar:
        # x); along its normal the floor holds it (module docstring)
        stance_rows = np.array([0] if k == 2 else [0, 1, 5], dtype=np.int64)
        n_foot = len(feet) * len(stance_rows)
        n = nv + n_f
        self._P = np.diag(np.concatenate([np.ones(nv), np.full(n_f, self.force_weight)]))
        # A x = b: root rows [M_root, -J_rootᵀ], foot rows [J_foot, 0]; G x in [h_l, h_u]: torque
        # rows [M_act, -J_actᵀ] (set per step), friction rows ±f_t - μ f_z ≤ 0 per tangential
        # axis and point, then f_z ≥ f_min (as planned) per point
        rows = []
        for i in range(len(sites)):
            for t in range(k - 1):
                for sign in (1.0, -1.0):
                    row = np.zeros(n)
                    row[nv + i * k + t] = sign
                    row[nv + i * k + k - 1] = -mu
                    rows.append(row)
        n_fr = len(rows)
        rows += list(np.eye(n)[nv + k - 1 :: k])
        G = np.zeros((n_act + len(rows), n))
        if rows:
            G[n_act:] = rows
        h_l = np.concatenate([np.zeros(n_act), np.full(n_fr, -np.inf), np.full(len(rows) - n_fr, plan.f_min)])
        h_u = np.concatenate([np.zeros(n_act + n_fr), np.full(len(rows) - n_fr, np.inf)])
        swing = [self._swing_reference(m, name, va, ref, self.steps) for name in self.swing]
        legs = [leg for _, leg, _, _, _ in swing]
        forces = ref.f.reshape(T, -1) if ref.f is not None else np.zeros((T, n_f))
        self.qp = QPTables(
            va,
            root,
            sites,
            axes,
            feet,
            stance_rows,
            swing_rows,
            np.array([body for body, *_ in swing], dtype=np.int64),
            np.concatenate(legs + [np.zeros(0, dtype=np.int64)]).astype(np.int64),
            np.cumsum([0] + [len(leg) for leg in legs]).astype(np.int64),
            _rows([p for *_, p, _, _ in swing], (len(swing), T, 3)),
            _rows([quat for *_, quat, _ in swing], (len(swing), T, 4)),
            _rows([twist for *_, twist in swing], (len(swing), T, 6)),
            _rows(ref.q),
            _rows(ref.v),
            _rows(ref.a),
            _rows(forces),
            float(self.kp),
            float(self.kd),
            float(self.force_weight),
            float(self.foot_damping),
            float(self.swing_kp),
            float(self.swing_kd),
            int(self.active_set_rounds),
            _rows(robot.motors.torque_max),
            _rows(robot.motors.speed_max),
            1.0 / np.diag(self._P),
            np.zeros((n_root + n_foot, n)),
            np.zeros(n_root + n_foot),
            G,
            h_l,
            h_u,
            np.zeros(n),
            np.zeros(n),
            np.zeros(n_act),
            np.zeros(len(h_l), dtype=bool),
            np.zeros(len(h_l), dtype=bool),
            np.zeros(1, dtype=np.int64),
            np.zeros((nv, nv)),
            np.zeros((n_f, nv)),
            np.zeros((12, nv)),
            np.zeros(nv),
            np.zeros(nv),
        )
        self._solver = None
        self.failures = 0
        fallback = FeedforwardPD()
        fallback.reset(robot, m, d, plan, times)
        self.pd = fallback.pd

    @staticmethod
    def _swing_reference(m: mujoco.MjModel, name: str, va: np.ndarray, ref: References, steps=None):
        """A swing foot's planned world pose and twist at each of ``steps`` (None: every step; zero
        at the others, which the controller does not control), and the actuated dofs that move it
        (its leg): (body, leg dofs, position (T, 3), orientation (T, 4), twist (T, 6))."""
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        chain, b = set(), body
        while b > 0:
            chain.add(b)
            b = m.body_parentid[b]
        leg = np.array([v for v in va if m.dof_bodyid[v] in chain], dtype=np.int64)
        scratch = mujoco.MjData(m)
        T = len(ref.q)
        pos, quat, twist = np.zeros((T, 3)), np.zeros((T, 4)), np.zeros((T, 6))
        jac = np.zeros((6, m.nv))
        for k in range(T) if steps is None else steps:
            scratch.qpos[:] = ref.q[k]
            mujoco.mj_kinematics(m, scratch)
            mujoco.mj_comPos(m, scratch)
            mujoco.mj_jacBody(m, scratch, jac[:3], jac[3:], body)
            pos[k], quat[k], twist[k] = scratch.xpos[body], scratch.xquat[body], jac @ ref.v[k]
        return body, leg, pos, quat, twist

    def segments(self, steps: int) -> list[tuple[int, int, WholeBodyQP]]:
        """The steps this controller controls: all of them."""
        return [(0, steps, self)]

    @property
    def kkt_steps(self) -> int:
        """Steps the active set settled without piqp."""
        return int(self.qp.kkt_steps[0])

    def build(self, m: mujoco.MjModel, d: mujoco.MjData, step: int) -> None:
        """The QP of ``step`` at the state in ``d`` (after mj_step1), in ``self.qp``."""
        qp_build(self.qp, views(m, d), step)

    def solve_active_set(self) -> np.ndarray | None:
        """The QP's solution by the active set, where it settles it (stepping.active_set), else None."""
        return self.qp.x.copy() if active_set(self.qp) else None

    def solve_piqp(self) -> np.ndarray | None:
        """The QP's solution by piqp, None where piqp does not solve it."""
        qp = self.qp
        A, b = (qp.A, qp.b) if qp.A.shape[0] else (None, None)  # a fixed base without contacts: none
        if self._solver is None:
            self._solver = piqp.DenseSolver()
            for key, value in self.settings.items():
                setattr(self._solver.settings, key, value)
            self._solver.setup(self._P, qp.c, A, b, qp.G, qp.h_l, qp.h_u, None, None)
        else:
            self._solver.update(None, qp.c, A, b, qp.G, qp.h_l, qp.h_u, None, None)
        if self._solver.solve() != piqp.PIQP_SOLVED:
            return None
        return np.asarray(self._solver.result.x)


@dataclass
class Scheduled:
    """One controller per contact state of a plan whose contacts switch (a walk), each built for
    the contact points on the floor in that state (a foot off the floor in it is a swing foot,
    tracked in the world: WholeBodyQP.swing); step k is controlled by the one of the state the
    plan is in at t_k (Plan.active_at). Failures and KKT-only steps are summed."""

    make: type
    _controllers: list = field(default_factory=list, repr=False)

    def reset(self, robot: Robot, m: mujoco.MjModel, d: mujoco.MjData, plan: Plan, times) -> None:
        states, which = np.unique(plan.active_at(times), axis=0, return_inverse=True)
        self._which = which.ravel()
        self._controllers = []
        site_body = [int(m.site_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s)]) for s in plan.sites]
        for j, state in enumerate(states):
            on = np.flatnonzero(state)
            sub = dataclasses.replace(
                plan, sites=tuple(plan.sites[i] for i in on), forces=plan.forces[:, on], active=None
            )
            feet = {site_body[i] for i in on}
            swing = tuple(
                dict.fromkeys(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in site_body if b not in feet)
            )
            if issubclass(self.make, WholeBodyQP):
                controller = self.make(swing=swing, steps=np.flatnonzero(self._which == j))
            else:
                controller = self.make()
            controller.reset(robot, m, d, sub, times)
            self._controllers.append(controller)

    def segments(self, steps: int) -> list[tuple[int, int, WholeBodyQP | FeedforwardPD]]:
        """The runs of steps in one contact state, each with its controller: (start, stop, controller)."""
        which = self._which[:steps]
        starts = np.flatnonzero(np.diff(which)) + 1
        bounds = [0, *starts.tolist(), steps]
        return [(a, b, self._controllers[which[a]]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]

    @property
    def failures(self) -> int:
        return sum(c.failures for c in self._controllers)

    @property
    def kkt_steps(self) -> int | None:
        steps = [getattr(c, "kkt_steps", None) for c in self._controllers]
        return None if None in steps else sum(steps)
