"""Torque controllers that track a plan in MuJoCo (docs/validation.md).

Both are called once per step between ``mj_step1`` and ``mj_step2``, so the mass matrix, bias
forces and Jacobians they read belong to the state they control. Each returns the motor torques
it asks for, in actuator order; the simulation clips them to u_max and counts every clip.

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
  condition holds, so it is the optimum (WholeBodyQP._active_set: ~20 µs a solve on the humanoid,
  piqp 300-400 µs); piqp solves the steps it does not settle in a few rounds. Where the QP is
  not solved, the step falls back to controller (a) and the failure is counted.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco
import numpy as np
import piqp
from scipy.linalg.lapack import dposv as _posv
from scipy.linalg.lapack import dpotrf as _potrf
from scipy.linalg.lapack import dpotrs as _potrs

from mjtraj.model import Robot
from mjtraj.sim.plan import Plan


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


def _as_slice(index: np.ndarray):
    """A slice for a run of consecutive indices (a view, no copy), else the index array."""
    if len(index) and np.all(np.diff(index) == 1):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def _actuated(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """qpos and dof address of the joint each actuator drives (one joint per motor, gear 1)."""
    joints = m.actuator_trnid[:, 0]
    return m.jnt_qposadr[joints], m.jnt_dofadr[joints]


@dataclass
class FeedforwardPD:
    """Planned torques plus joint PD on the actuated joints, gains in N·m/rad and N·m·s/rad."""

    kp: float = 400.0
    kd: float = 20.0
    failures: int = 0

    def reset(self, robot: Robot, m: mujoco.MjModel, d: mujoco.MjData, plan: Plan, times) -> None:
        qa, va = _actuated(m)
        ref = References.of(plan, times)
        self._qa, self._va = _as_slice(qa), _as_slice(va)
        # the feedforward part per step, u_plan + K_p q_plan + K_d q̇_plan, computed once
        self._feedforward = ref.u + self.kp * ref.q[:, qa] + self.kd * ref.v[:, va]

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData, k: int) -> np.ndarray:
        return self._feedforward[k] - self.kp * d.qpos[self._qa] - self.kd * d.qvel[self._va]


@dataclass
class WholeBodyQP:
    """Inverse-dynamics tracking with contact forces, one piqp QP per step (module docstring).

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
    failures: int = 0
    active_set_rounds: int = 4  # KKT solves a step tries before piqp (_active_set)
    settings: dict = field(default_factory=dict)  # piqp settings
    _solver: piqp.DenseSolver | None = field(default=None, repr=False)

    def reset(self, robot: Robot, m: mujoco.MjModel, d: mujoco.MjData, plan: Plan, times) -> None:
        self._qa, self._va = _actuated(m)
        self._ref = References.of(plan, times)
        nv = m.nv
        self._root = np.setdiff1d(np.arange(nv), self._va)
        self._sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in plan.sites]
        bodies = []
        for sid in self._sites:
            if m.site_bodyid[sid] not in bodies:
                bodies.append(int(m.site_bodyid[sid]))
        self._feet = bodies
        k = plan.forces.shape[2] if plan.forces is not None else 2
        # planar plans carry (f_x, f_z) and hold a foot's (x, z, pitch); 3D ones (f_x, f_y, f_z), all six
        self._axes = slice(0, 3, 2) if k == 2 else slice(0, 3)
        self._foot_rows = slice(0, 6, 2) if k == 2 else slice(0, 6)
        self._k = k
        mu = plan.mu if plan.mu is not None else 1.0
        self._mu = mu if k == 2 else mu / np.sqrt(2.0)
        self._torque_max = robot.motors.torque_max
        self._speed_max = robot.motors.speed_max
        n_f, n_root, n_act = len(self._sites) * k, len(self._root), len(self._va)
        # a stance foot's rows of J_foot q̈ = ...: those the floor does not hold (x, y, yaw; planar:
        # x); along its normal the floor holds it (module docstring)
        self._stance_rows = np.array([0]) if k == 2 else np.array([0, 1, 5])
        self._stance_jac_rows = self._stance_rows + 6  # the same rows of J in _foot_jac
        self._foot_dim = len(self._stance_rows)
        n_foot = len(self._feet) * self._foot_dim
        self._n = n = nv + n_f
        self._M = np.zeros((nv, nv))
        self._Jc = np.zeros((n_f, nv))
        self._jacp = np.zeros((3, nv))
        self._jac6 = np.zeros((6, nv))
        self._foot_jac = np.zeros((12, nv))  # a stance foot's J̇ (rows 0-5) and J (rows 6-11)
        self._dq = np.zeros(nv)
        self._P = np.asfortranarray(np.diag(np.concatenate([np.ones(nv), np.full(n_f, self.force_weight)])))
        # A x = b: root rows [M_root, -J_rootᵀ], foot rows [J_foot, 0]; G x in [h_l, h_u]: torque
        # rows [M_act, -J_actᵀ] (set per step), friction rows ±f_t - μ f_z ≤ 0 per tangential
        # axis and point, then f_z ≥ f_min (as planned) per point
        self._A = np.zeros((n_root + n_foot, n), order="F")
        self._b = np.zeros(n_root + n_foot)
        rows = []
        for i in range(len(self._sites)):
            for t in range(k - 1):
                for sign in (1.0, -1.0):
                    row = np.zeros(n)
                    row[nv + i * k + t] = sign
                    row[nv + i * k + k - 1] = -self._mu
                    rows.append(row)
        n_fr = len(rows)
        rows += list(np.eye(n)[nv + k - 1 :: k])
        self._G = np.zeros((n_act + len(rows), n), order="F")
        if rows:
            self._G[n_act:] = rows
        self._h_l = np.concatenate([np.zeros(n_act), np.full(n_fr, -np.inf), np.full(len(rows) - n_fr, plan.f_min)])
        self._h_u = np.concatenate([np.zeros(n_act + n_fr), np.full(len(rows) - n_fr, np.inf)])
        self._c = np.zeros(n)
        self._P_inv = 1.0 / np.diag(self._P)
        self._n_root, self._n_act = n_root, n_act
        self._root_s, self._va_s = _as_slice(self._root), _as_slice(self._va)
        self._working = np.zeros(0, dtype=int)  # rows of G active at the last step
        self._upper = np.zeros(len(self._h_u), dtype=bool)  # at h_u (else at h_l), where active
        self.kkt_steps = 0  # steps solved without piqp (_active_set)
        self._solver = None
        self.failures = 0
        self._fallback = FeedforwardPD()
        self._fallback.reset(robot, m, d, plan, times)
        self._swing = [self._swing_reference(m, name) for name in self.swing]

    def _swing_reference(self, m: mujoco.MjModel, name: str):
        """A swing foot's planned world pose and twist at every step, and the actuated dofs that
        move it (its leg): (body, leg dofs, position (T, 3), orientation (T, 4), twist (T, 6))."""
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        chain, b = set(), body
        while b > 0:
            chain.add(b)
            b = m.body_parentid[b]
        leg = np.array([v for v in self._va if m.dof_bodyid[v] in chain])
        scratch = mujoco.MjData(m)
        T = len(self._ref.q)
        pos, quat, twist = np.zeros((T, 3)), np.zeros((T, 4)), np.zeros((T, 6))
        jac = np.zeros((6, m.nv))
        for k in range(T):
            scratch.qpos[:] = self._ref.q[k]
            mujoco.mj_kinematics(m, scratch)
            mujoco.mj_comPos(m, scratch)
            mujoco.mj_jacBody(m, scratch, jac[:3], jac[3:], body)
            pos[k], quat[k], twist[k] = scratch.xpos[body], scratch.xquat[body], jac @ self._ref.v[k]
        return body, leg, pos, quat, twist

    def _swing_targets(self, m: mujoco.MjModel, d: mujoco.MjData, step: int, a_des: np.ndarray) -> None:
        """A swing leg's target accelerations: the planned ones plus a PD on its foot's world
        pose, mapped through the leg's Jacobian (damped least squares), in place of the joint PD:
        the foot then lands where and as flat as planned though the base is off its plan."""
        rows, jac, err = self._foot_rows, self._jac6, np.zeros(6)
        for body, leg, pos, quat, twist in self._swing:
            mujoco.mj_jacBody(m, d, jac[:3], jac[3:], body)
            err[:3] = pos[step] - d.xpos[body]
            mujoco.mju_subQuat(err[3:], quat[step], d.xquat[body])  # in the foot's frame
            err[3:] = d.xmat[body].reshape(3, 3) @ err[3:]
            task = (self.swing_kp * err + self.swing_kd * (twist[step] - jac @ d.qvel))[rows]
            J = jac[rows, leg]
            JJ = J @ J.T
            JJ.flat[:: len(task) + 1] += 1e-6
            a_des[leg] = self._ref.a[step, leg] + J.T @ _posv(JJ, task, lower=True, overwrite_a=True)[1]

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData, step: int) -> np.ndarray:
        nv, va, root, k, ref = m.nv, self._va_s, self._root_s, self._k, self._ref
        M, Jc, A, G, b = self._M, self._Jc, self._A, self._G, self._b
        n_root, n_act = self._n_root, self._n_act
        mujoco.mj_fullM(m, d, M)
        h = d.qfrc_bias - d.qfrc_passive
        v = d.qvel
        jacp, fj, axes, rows = self._jacp, self._foot_jac, self._axes, self._stance_rows
        for i, sid in enumerate(self._sites):
            mujoco.mj_jacSite(m, d, jacp, None, sid)
            Jc[i * k : (i + 1) * k] = jacp[axes]
        r, dim = n_root, self._foot_dim
        for bid in self._feet:
            mujoco.mj_jacDot(m, d, fj[0:3], fj[3:6], d.xpos[bid], bid)
            mujoco.mj_jacBody(m, d, fj[6:9], fj[9:12], bid)
            A[r : r + dim, :nv] = fj[self._stance_jac_rows]
            rates = fj @ v  # J̇ q̇, J q̇
            b[r : r + dim] = -(rates[:6] + self.foot_damping * rates[6:])[rows]
            r += dim
        A[:n_root, :nv] = M[root]
        A[:n_root, nv:] = -Jc[:, root].T
        b[:n_root] = -h[root]
        G[:n_act, :nv] = M[va]
        G[:n_act, nv:] = -Jc[:, va].T
        h_act = h[va]
        width = self._torque_max * np.maximum(1.0 - np.abs(v[va]) / self._speed_max, 0.0)
        self._h_l[:n_act] = -width - h_act
        self._h_u[:n_act] = width - h_act
        mujoco.mj_differentiatePos(m, self._dq, 1.0, d.qpos, ref.q[step])
        c = self._c
        a_des = ref.a[step] + self.kp * self._dq + self.kd * (ref.v[step] - v)
        if self._swing:
            self._swing_targets(m, d, step, a_des)
        c[:nv] = -a_des
        if ref.f is not None:
            c[nv:] = -self.force_weight * ref.f[step].ravel()
        x = self._active_set()
        if x is None:
            x = self._piqp()
            if x is None:
                self.failures += 1
                return self._fallback(m, d, step)
        return G[:n_act] @ x + h_act

    def _active_set(self) -> np.ndarray | None:
        """The QP's solution by its KKT system on a working set W of rows of G held at one of
        their limits, W first the set active at the last step (usually empty), then grown by the
        rows its solution breaks and shrunk by those whose multiplier has the wrong sign, for
        ``active_set_rounds`` rounds. A solution is kept only where it satisfies every inequality
        and every multiplier of W is ≥ 0: the KKT conditions of the convex QP, so it is the
        optimum. None where no round gets there (piqp then solves it)."""
        G, lower, upper, at_upper = self._G, self._h_l, self._h_u, self._upper
        working = self._working
        for _ in range(self.active_set_rounds):
            solution = self._kkt(working)
            if solution is None:
                break
            x, y = solution
            g = G @ x
            excess = np.maximum(g - upper, lower - g)
            # multipliers ≥ 0 of the rows of W: -y at an upper limit, y at a lower one
            wrong = np.where(at_upper[working], -y, y) < -1e-9 if working.size else None
            if excess.max() <= 1e-9 and (wrong is None or not wrong.any()):
                self._working = working
                self.kkt_steps += 1
                return x
            broken = np.flatnonzero(excess > 1e-9)
            at_upper[broken] = g[broken] > upper[broken]
            working = np.union1d(working[~wrong] if wrong is not None else working, broken)
        self._working = np.zeros(0, dtype=int)
        return None

    def _kkt(self, working: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """x, and the multipliers y of the rows ``working`` of G, where the QP is solved with
        A x = b and those rows at their limits as equalities (y of E x = r: P x + c = Eᵀ y). P is
        diagonal: x = P⁻¹(Eᵀy - c) and (E P⁻¹ Eᵀ) y = r + E P⁻¹ c, a small SPD system (None where
        it is singular: rows of W that depend on the others)."""
        E, r, p_inv = self._A, self._b, self._P_inv
        if working.size:
            limits = np.where(self._upper[working], self._h_u[working], self._h_l[working])
            E, r = np.vstack([E, self._G[working]]), np.concatenate([r, limits])
        if not E.shape[0]:
            return -p_inv * self._c, np.zeros(0)
        EP = E * p_inv
        chol, info = _potrf(EP @ E.T, lower=True, overwrite_a=True, clean=False)
        if info:
            return None
        y, info = _potrs(chol, r + EP @ self._c, lower=True)
        return p_inv * (E.T @ y - self._c), y[self._A.shape[0] :]

    def _piqp(self) -> np.ndarray | None:
        A, G = self._A, self._G
        b = self._b
        if A.shape[0] == 0:  # a fixed base without contacts: no equalities
            A = b = None
        if self._solver is None:
            self._solver = piqp.DenseSolver()
            for key, value in self.settings.items():
                setattr(self._solver.settings, key, value)
            self._solver.setup(self._P, self._c, A, b, G, self._h_l, self._h_u, None, None)
        else:
            self._solver.update(None, self._c, A, b, G, self._h_l, self._h_u, None, None)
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
        for state in states:
            on = np.flatnonzero(state)
            sub = dataclasses.replace(
                plan, sites=tuple(plan.sites[i] for i in on), forces=plan.forces[:, on], active=None
            )
            feet = {site_body[i] for i in on}
            swing = tuple(
                dict.fromkeys(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in site_body if b not in feet)
            )
            controller = self.make(swing=swing) if issubclass(self.make, WholeBodyQP) else self.make()
            controller.reset(robot, m, d, sub, times)
            self._controllers.append(controller)

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData, step: int) -> np.ndarray:
        return self._controllers[self._which[step]](m, d, step)

    @property
    def failures(self) -> int:
        return sum(c.failures for c in self._controllers)

    @property
    def kkt_steps(self) -> int | None:
        steps = [getattr(c, "kkt_steps", None) for c in self._controllers]
        return None if None in steps else sum(steps)
