"""Contact dynamics of fixed-contact phases: (1) with contact forces, QP (14), friction (6).

Contact points (sites) are held fixed on the floor and push with forces in the world frame:
planar f_i = (f_x, f_z) (``dim`` 2, the planar biped) or 3D f_i = (f_x, f_y, f_z) (``dim`` 3, the
humanoid's sole corners). With τ = RNEA(q, q̇, q̈), the unactuated root rows balance the contact forces,
τ_root = J_rootᵀ f, and the motors supply u = τ_act - J_actᵀ f (1). Where several points touch
(double support, or heel and toe of one foot), f is not unique; at every sample QP (14) picks

    min_f  Σ_j R_j u_j² / K_j² + u_j θ̇_j  + ρ ‖f‖²
    s.t.   J_rootᵀ f = τ_root,   f_z ≥ f_min,   |f_x| ≤ μ f_z (the exact cone in 2D;
           in 3D the inscribed pyramid |f_x|, |f_y| ≤ μ/√2 f_z, four facets, inside the cone),
           ±u_j / u_max ± θ̇_j / θ̇_max ≤ 1 (25),

and, where a walk moves the weight between feet, per sample s a cap on a foot's load
Σ_{i ∈ foot} f_z,i ≤ cap_s (``load_groups``, caps given to ``solve``: a double support ramps the
landing foot's load up from 2 f_min and the lifting foot's down to it, so the forces are
continuous at the contact switches up to f_min per point). Its objective is
the Joule + mechanical-power part of (28) (the max(·, 0) is left to the criterion; ρ = 1e-6
W/N² makes the split between points of one foot unique). Its solution's derivatives with
respect to (q, q̇, q̈) (q̇'s tangent space for a free flyer) come from the KKT system on the
active set. Whether (14) is feasible at
all is measured by the margin LP

    t* = min_{f, t} t   s.t.   J_rootᵀ f = τ_root,   (G f - h) / w ≤ t,

with rows w in units of m g for forces and 1 for (25), and t ≥ -1 (a margin of a full m g, or
of the whole envelope, says nothing more): t* ≤ 0 iff (14) is feasible, and its
gradient is the envelope theorem's zᵀ ∂((G f - h)/w) + yᵀ ∂(J_rootᵀ f - τ_root). The optimizer
keeps t* ≤ 0 at every sample; where it fails (step 2), u comes from (14) without inequalities.

``ContactModel`` holds what a motion does not change (the points, the constant rows);
``ContactDynamics`` solves (14) and the LP at every sample, as KKT systems for all samples at
once where one is the optimum (``_on_active_sets``: no row active, or the sample's last active
set), by the dual active-set method otherwise (``_on_dual_active_set``: its active set, then the
KKT system on it), by piqp where that fails, differentiates them, and keeps the last two calls'
solutions in a ``SampleCache``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.optimize import linprog

from mjtraj.dynamics import inverse_dynamics
from mjtraj.errors import ArgumentError, SolverError, TaskError
from mjtraj.kinematics import PlanarPoint, SpatialPoint, spatial_points
from mjtraj.model import Robot
from mjtraj.solver.qp import DenseQP, QPSolution, solve_qp

GRAVITY = 9.81
LP_SHIFT = 1e-5  # bound on how far the margin LP's quadratic term moves t* (_margin_lp)
# widenings of (14)'s rows (units w: m g for forces), tried in turn where its feasible set is a
# sliver that piqp does not find (_energy_qp); the least that piqp solves is kept
RELAX = (1e-10, 1e-9, 1e-8, 1e-7)
MAX_DUAL_STEPS = 500  # active-set changes before the dual active-set method hands a QP to piqp
NO_CAP = 100.0  # a load cap that never binds, in m g (finite: the QP backends take no infinite rows)


FOOT = 0.1  # m, the length that makes a CoP row (N m) the size of a force row in the margin LP's units


def _cop_rows(robot: Robot, sites, k: int) -> np.ndarray:
    """With a CoP margin d (Robot.cop_margin): per foot and side of its sole, Σ_i f_z,i (x_i - x_edge)
    ≤ 0 with x_edge that side moved d inward (x_i the foot's points in its frame, which stays flat
    and unturned on the floor): the foot's centre of pressure at least d inside its sole."""
    d = robot.cop_margin
    if d == 0.0 or robot.feet is None:
        return np.zeros((0, k * len(sites)))
    out = []
    for foot in robot.feet.values():
        placed = foot.sites()
        mine = [(i, placed[s]) for i, s in enumerate(sites) if s in placed]
        if not mine:
            continue
        for axis in [0] if foot.planar else [0, 1]:
            low, high = foot.sole_x if axis == 0 else foot.sole_y
            if high - low <= 2 * d:
                raise TaskError(f"contacts.cop_margin = {d} m: foot {foot.body}'s sole is {high - low:.3g} m across")
            for edge, sign in ((high - d, 1.0), (low + d, -1.0)):
                r = np.zeros(k * len(sites))
                for i, p in mine:
                    r[k * i + k - 1] = sign * (p[axis] - edge)
                out.append(r)
    return np.array(out).reshape(-1, k * len(sites))


@dataclass(frozen=True)
class ContactSolution:
    """Per sample: forces f (S, kP), motor torques u (S, nu), margin t* (S,); derivatives with
    respect to (q, q̇, q̈) stacked as 3 nv columns: df (S, kP, 3nv), du (S, nu, 3nv), dt (S, 3nv)."""

    f: np.ndarray
    u: np.ndarray
    margin: np.ndarray
    df: np.ndarray | None = None
    du: np.ndarray | None = None
    dmargin: np.ndarray | None = None


@dataclass(frozen=True)
class ContactModel:
    """The data of QP (14) that a motion does not change: the contact points (``jacobians``), the
    actuated and root velocity indices, R/K², and the constant rows on f: unilateral -f_z ≤ -f_min,
    friction (the exact cone in 2D, the inscribed pyramid in 3D), a load cap per group, each row
    with its scale w (m g). ``rows`` adds the envelope's rows at a state."""

    robot: Robot
    dim: int
    points: tuple
    root: np.ndarray
    act: np.ndarray
    W: np.ndarray  # R / K² per motor, W/(N m)²
    G_force: np.ndarray
    h_force: np.ndarray
    w_force: np.ndarray
    cap_rows: np.ndarray  # the load caps' rows (their h is set per sample)
    signs: np.ndarray  # (s1, s2) of the envelope's four rows per motor

    @classmethod
    def build(cls, robot: Robot, sites, mu: float, f_min: float, dim: int, load_groups) -> ContactModel:
        model = robot.pin_model
        if dim not in (2, 3):
            raise ArgumentError(f"contact dimension {dim}: 2 (planar) or 3")
        kind = PlanarPoint if dim == 2 else SpatialPoint
        points = tuple(kind.from_model(model, robot.frame_id(s)) for s in sites)
        act = robot.actuated_v_index
        m = robot.motors
        P, k = len(sites), dim
        weight = robot.total_mass * GRAVITY
        if k == 2:  # the exact 2D cone
            per_point = [(0.0, -1.0), (1.0, -mu), (-1.0, -mu)]
        else:  # the pyramid inscribed in the cone: four facets of slope μ/√2
            m_in = mu / np.sqrt(2.0)
            per_point = [(0.0, 0.0, -1.0), (1.0, 0.0, -m_in), (-1.0, 0.0, -m_in), (0.0, 1.0, -m_in), (0.0, -1.0, -m_in)]
        rows = []
        for i in range(P):
            for coef in per_point:
                r = np.zeros(k * P)
                r[k * i : k * i + k] = coef
                rows.append(r)
        h = list(np.tile([-f_min] + [0.0] * (len(per_point) - 1), P))
        cop_rows = _cop_rows(robot, sites, k)
        rows += list(cop_rows)
        h += [0.0] * len(cop_rows)
        for group in load_groups:  # Σ f_z ≤ cap: the cap is set per sample (solve's ``caps``)
            r = np.zeros(k * P)
            r[[k * i + k - 1 for i in group]] = 1.0
            rows.append(r)
            h.append(NO_CAP * weight)
        return cls(
            robot,
            dim,
            points,
            np.setdiff1d(np.arange(model.nv), act),
            act,
            m.resistance / m.kem**2,
            np.array(rows),
            np.array(h),
            # units of the margin LP: m g for a force row, m g FOOT for a CoP row (N m)
            np.array([weight] * (P * len(per_point)) + [weight * FOOT] * len(cop_rows) + [weight] * len(load_groups)),
            np.arange(len(rows) - len(load_groups), len(rows)),
            np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float),
        )

    @property
    def n_forces(self) -> int:
        return self.dim * len(self.points)

    def jacobians(self, q: np.ndarray, order: int = 1):
        """Stacked contact positions (S, kP), Jacobians (S, kP, nv) and, for order 2, dJ/dq."""
        if self.dim == 3:
            return spatial_points(self.points, q, order)
        parts = [pt.derivatives(q, order) for pt in self.points]
        p = np.concatenate([d[0] for d in parts], axis=1)
        J = np.concatenate([d[1] for d in parts], axis=1)
        if order < 2:
            return p, J, None
        return p, J, np.concatenate([d[2] for d in parts], axis=1)

    def rows(self, tau_a, J_a, v_a, h_force):
        """All inequality rows G f ≤ h at every sample's state, with their scales w (forces, then
        the envelope): tau_a, v_a (S, nu), J_a (S, kP, nu), h_force (S, force rows) give G
        (S, rows, kP), h (S, rows) and w (rows,)."""
        m = self.robot.motors
        S, s1, s2 = J_a.shape[0], self.signs[:, :1], self.signs[:, 1:]
        G_env = -(s1 / m.torque_max)[None, :, :, None] * J_a.transpose(0, 2, 1)[:, None]  # (S, 4, nu, kP)
        h_env = 1.0 - s2 * v_a[:, None] / m.speed_max - s1 * tau_a[:, None] / m.torque_max  # (S, 4, nu)
        n_force = self.G_force.shape[0]
        G = np.empty((S, n_force + G_env.shape[1] * G_env.shape[2], self.n_forces))
        G[:, :n_force], G[:, n_force:] = self.G_force, G_env.reshape(S, -1, self.n_forces)
        h = np.concatenate([h_force, h_env.reshape(S, -1)], axis=1)
        w = np.concatenate([self.w_force, np.ones(G.shape[1] - n_force)])
        return G, h, w


class SampleCache:
    """QP (14)'s per-sample solutions of the last two ``solve`` calls, by state (q, q̇, q̈, caps):
    where a line search evaluated a trial point without Jacobians, the Jacobians at the point it
    accepts then reuse the QPs solved there. ``next_call`` forgets the older call's."""

    def __init__(self):
        self._previous: dict[bytes, tuple] = {}
        self._current: dict[bytes, tuple] = {}

    def get(self, key: bytes):
        return self._previous.get(key)

    def put(self, key: bytes, value: tuple) -> None:
        self._current[key] = value

    def next_call(self) -> None:
        self._previous, self._current = self._current, {}

    def copy(self) -> SampleCache:
        out = SampleCache()
        out._previous, out._current = dict(self._previous), dict(self._current)
        return out


class ContactMemory(NamedTuple):
    """What ContactDynamics keeps from one call for the next (``memory``, ``recall``)."""

    active_sets: dict
    cache: SampleCache
    failures: int


@dataclass
class ContactDynamics:
    """Planar point contacts at ``sites``, friction μ, unilateral f_min (N), QP (14) per sample."""

    robot: Robot
    sites: tuple[str, ...]
    mu: float
    f_min: float = 0.0
    regularization: float = 1e-6  # ρ, W/N²
    backend: str = "piqp"
    # tight tolerances: along a foot's heel-toe squeeze only ρ fixes f, so piqp's default 1e-8
    # would leave f uncertain by 1e-8 / ρ = 1e-2 N
    settings: dict = field(default_factory=lambda: {"eps_abs": 1e-10, "eps_rel": 1e-10})
    dim: int = 2  # 2: planar forces (f_x, f_z), the exact cone; 3: (f_x, f_y, f_z), the inscribed pyramid
    load_groups: tuple[tuple[int, ...], ...] = ()  # points whose total normal force may be capped per sample
    points: list = field(init=False)
    failures: int = field(init=False, default=0)  # samples where (14) was feasible but not solved

    def __post_init__(self):
        self.spec = ContactModel.build(self.robot, self.sites, self.mu, self.f_min, self.dim, self.load_groups)
        self._data = self.robot.pin_model.createData()
        self._solvers: dict[str, DenseQP] = {}
        self._lp_const: tuple | None = None
        self._active_sets: dict[tuple[int, int], tuple] = {}  # per sample slot: the LP's and (14)'s last active rows
        self.cache = SampleCache()

    def memory(self) -> ContactMemory:
        """What a call leaves for the next ones: the samples' last active sets, the cached
        solutions and the failure count (a process that evaluated this model hands it back:
        mjtraj.formulation.workers)."""
        return ContactMemory(self._active_sets, self.cache, self.failures)

    def recall(self, memory: ContactMemory) -> None:
        """Continue from (a copy of) ``memory`` as if its calls had been made here."""
        self._active_sets, self.cache, self.failures = dict(memory.active_sets), memory.cache.copy(), memory.failures

    def at_rest(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """QP (14) for configuration q held still: forces (P, k) and motor torques (nu,), e.g. the
        plan of a standing keyframe."""
        still = np.zeros((1, self.robot.pin_model.nv))
        sol = self.solve(np.asarray(q)[None], still, still, derivatives=False)
        return sol.f[0].reshape(len(self.sites), self.dim), sol.u[0]

    @property
    def n_forces(self) -> int:
        return self.spec.n_forces

    def jacobians(self, q: np.ndarray, order: int = 1):
        """Stacked contact positions (S, kP), Jacobians (S, kP, nv) and, for order 2, dJ/dq."""
        return self.spec.jacobians(q, order)

    def solve(self, q, v, a, derivatives: bool = True, caps: np.ndarray | None = None) -> ContactSolution:
        """QP (14) and the margin LP at every sample, with their derivatives if asked; ``caps``
        (S, len(load_groups)): each group's load cap per sample, N (constants: no derivative).
        The QPs are solved for all samples at once where a KKT system on a known active set does,
        then by the dual active-set method, by piqp sample by sample where neither does
        (``_solve_samples``); their derivatives for all samples at once (``_derivatives``)."""
        model, data, spec = self.robot.pin_model, self._data, self.spec
        S = q.shape[0]  # q has nq columns (nq > nv with a free flyer)
        _, J, dJ = self.jacobians(q, order=2 if derivatives else 1)
        dyn = inverse_dynamics(model, data, q, v, a, derivatives)
        tau_all = dyn.u
        dtau_all = np.concatenate([dyn.du_dq, dyn.du_dv, dyn.du_da], axis=2) if derivatives else None
        h_force = np.tile(spec.h_force, (S, 1))
        if caps is not None:
            h_force[:, spec.cap_rows] = caps
        J_r, J_a, v_a = J[:, :, spec.root], J[:, :, spec.act], v[:, spec.act]
        tau_r, tau_a = tau_all[:, spec.root], tau_all[:, spec.act]
        G, h, w = spec.rows(tau_a, J_a, v_a, h_force)
        keys = [q[i].tobytes() + v[i].tobytes() + a[i].tobytes() + h_force[i].tobytes() for i in range(S)]
        # solved at this very state by the last call (a line-search trial): reused
        found = [self.cache.get(key) for key in keys]
        todo = np.array([i for i in range(S) if found[i] is None], dtype=int)
        if todo.size:
            solved = self._solve_samples(todo, S, J_r, J_a, v_a, tau_r, tau_a, G, h, w)
            for i, sol in zip(todo, solved, strict=True):
                found[i] = sol
        for i in range(S):
            self.cache.put(keys[i], found[i])
        actives = [active for _, _, active in found]
        on = [i for i in range(S) if derivatives and actives[i].any()]
        if on:
            z = np.array([found[i][1].z for i in on])
            kept = _independent(J_r[on].transpose(0, 2, 1), G[on], z, np.array([actives[i] for i in on]))
            for i, active in zip(on, kept, strict=True):
                actives[i] = active
        solutions = [(lp, qp, actives[i], G[i]) for i, (lp, qp, _) in enumerate(found)]
        self.cache.next_call()
        f_all = np.array([sol[1].x for sol in solutions])
        u_all = tau_a - (J_a.transpose(0, 2, 1) @ f_all[:, :, None])[:, :, 0]
        t_all = np.array([float(sol[0].x[-1]) for sol in solutions])
        if not derivatives:
            return ContactSolution(f_all, u_all, t_all)
        df, du, dt = self._derivatives(J, dJ, tau_all, dtau_all, v_a, solutions)
        return ContactSolution(f_all, u_all, t_all, df, du, dt)

    def _solve_samples(self, todo, S, J_r, J_a, v_a, tau_r, tau_a, G, h, w) -> list[tuple]:
        """The margin LP (in units of m g: x = (f / m g, t)), QP (14) and its active rows at the
        samples ``todo`` of S. Each is first solved as a KKT system, for all of them at once
        (``_on_active_sets``): the LP and (14) on the active sets they had at the same sample in
        the last call, (14) also with no row active; kept only where it is the optimum. The rest by
        the dual active-set method, for all of them at once (``_on_dual_active_set``), and what
        that leaves by piqp, sample by sample (``_margin_lp``, ``_energy_qp``)."""
        spec, n = self.spec, self.n_forces
        weight = spec.w_force[0]
        slots = [(S, int(i)) for i in todo]
        previous = [self._active_sets.get(slot, (None, None)) for slot in slots]
        E, e, G, h = J_r[todo].transpose(0, 2, 1), tau_r[todo], G[todo], h[todo]
        JW = J_a[todo] * spec.W
        P = 2.0 * JW @ J_a[todo].transpose(0, 2, 1) + 2.0 * self.regularization * np.eye(n)
        c = -2.0 * (JW @ tau_a[todo][:, :, None])[:, :, 0] - (J_a[todo] @ v_a[todo][:, :, None])[:, :, 0]
        # the margin LP: G x - t ≤ h, A x = b in units of m g
        P_lp, q_lp, lb, _ = self._lp_constants(n)
        G_lp = np.empty((todo.size, G.shape[1], n + 1))
        G_lp[:, :, :n], G_lp[:, :, n] = G * (weight / w)[None, :, None], -1.0
        A_lp = np.zeros((todo.size, E.shape[1], n + 1))
        A_lp[:, :, :n] = E
        h_lp, b_lp = h / w, e / weight
        lps = _on_active_sets(P_lp, q_lp, A_lp, b_lp, G_lp, h_lp, [p[0] for p in previous])
        lp_rows = [p[0] for p in previous]
        # not the optimum, or the bound t ≥ -1 active: the dual active-set method with the bound as
        # a row (its multiplier dropped, as piqp's box multipliers are), piqp where it fails
        redo = [k for k, lp in enumerate(lps) if lp is None or lp.x[-1] <= lb[-1]]
        if redo:
            bound = np.zeros((len(redo), 1, n + 1))
            bound[:, 0, n] = -1.0  # -t ≤ 1
            G_b, h_b = (
                np.concatenate([G_lp[redo], bound], axis=1),
                np.concatenate([h_lp[redo], np.ones((len(redo), 1))], axis=1),
            )
            dual, _ = _on_dual_active_set(P_lp, q_lp, A_lp[redo], b_lp[redo], G_b, h_b)
            for k, lp in zip(redo, dual, strict=True):
                lps[k] = (
                    QPSolution(True, lp.x, lp.z[:-1], lp.y)
                    if lp is not None
                    else self._margin_lp(G_lp[k], h_lp[k], A_lp[k], b_lp[k])
                )
            # its vertex is degenerate (a point with no tangential load ties its four pyramid
            # facets, three of them independent): kept as a basis, its KKT system is regular
            x, z = np.array([lps[k].x for k in redo]), np.array([lps[k].z for k in redo])
            for k, rows in zip(redo, _basis(A_lp[redo], G_lp[redo], h_lp[redo], x, z), strict=True):
                lp_rows[k] = rows
        t = np.array([lp.x[-1] for lp in lps])
        # (14) is tried wherever the LP cannot tell it infeasible: its quadratic term moves t* by
        # up to LP_SHIFT, and the optimizer holds t* ≤ 0 only to its tolerance
        qps: list[QPSolution | None] = [None] * todo.size
        tried = np.flatnonzero(t <= LP_SHIFT)
        # no row active: the balance rows alone, the convex QP's optimum exactly where it keeps every row
        none = [np.zeros(0, dtype=int)] * tried.size
        alone = _on_active_sets(P[tried], c[tried], E[tried], e[tried], G[tried], h[tried], none, 0.0)
        for k, qp in zip(tried, alone, strict=True):
            qps[k] = qp
        rest = np.array([k for k in tried if qps[k] is None], dtype=int)
        warm = _on_active_sets(P[rest], c[rest], E[rest], e[rest], G[rest], h[rest], [previous[k][1] for k in rest])
        for k, qp in zip(rest, warm, strict=True):
            qps[k] = qp
        # the others by the dual active-set method, piqp where it fails
        cold = np.array([k for k in rest if qps[k] is None], dtype=int)
        dual = self._dual_energy_qps(P[cold], c[cold], G[cold], h[cold], w, E[cold], e[cold], t[cold])
        for k, qp in zip(cold, dual, strict=True):
            qps[k] = qp if qp is not None else self._energy_qp(P[k], c[k], G[k], h[k], w, E[k], e[k])
        out = []
        for k, (slot, lp, qp) in enumerate(zip(slots, lps, qps, strict=True)):
            solved = qp is not None and qp.found
            rows = _active_rows(qp.z) if solved else None
            self._active_sets[slot] = (lp_rows[k], rows)
            if t[k] <= 0.0 and not solved:
                self.failures += 1  # (14) is feasible but no backend tolerance solved it: counted, reported
            active = np.zeros(G.shape[1], dtype=bool)
            if solved:
                active[rows] = True
            else:  # infeasible (14): the balance alone, for a finite u
                qp = solve_qp(P[k], c[k], None, None, E[k], e[k], backend=self.backend, **self.settings)
            out.append((lp, qp, active))
        return out

    # --- derivatives, all samples at once ----------------------------------------------------
    def _derivatives(self, J, dJ, tau, dtau, v_a, solutions):
        """df, du and dt* along the 3nv directions (q, q̇, q̈) of every sample, from the KKT
        system of (14) on its active rows and the envelope theorem at the LP's solution.

        J (S, kP, nv) depends on q alone, so every term through dJ (S, kP, nv, nv) fills the
        first nv columns; the envelope's rows (s1 u_j / u_max + s2 q̇_j / q̇_max ≤ 1) are the
        only rows of G and h that move: row (s, j) has dG = -(s1 / u_max,j) dJ_a[:, j] and
        dh = -(s1 / u_max,j) dτ_a,j - (s2 / q̇_max,j) e_{q̇_j}."""
        S, nf, nv = J.shape[0], self.n_forces, J.shape[2]
        root, act, nu = self.spec.root, self.spec.act, self.spec.act.size
        m = self.robot.motors
        s1, s2 = self.spec.signs[:, 0], self.spec.signs[:, 1]
        g1 = s1[:, None] / m.torque_max * np.ones(nu)  # (4, nu): dG and dh of envelope row (s, j)
        g2 = s2[:, None] / m.speed_max * np.ones(nu)
        v_cols = nv + act
        weight = self.spec.w_force[0]
        n_force_rows = self.spec.G_force.shape[0]
        f = np.array([sol[1].x for sol in solutions])
        y = np.array([sol[1].y for sol in solutions])
        f_lp = np.array([sol[0].x[:nf] * weight for sol in solutions])
        y_lp = np.array([sol[0].y for sol in solutions])
        z_lp = np.array([sol[0].z[: n_force_rows + 4 * nu] for sol in solutions])
        active = np.array([sol[2] for sol in solutions])
        z = np.zeros(active.shape)  # the active rows' multipliers
        for i, (_, qp, on, _) in enumerate(solutions):
            if on.any():  # none where (14) is infeasible: its fallback has no inequality rows
                z[i, on] = qp.z[on]
        J_a, dJ_a, dJ_r = J[:, :, act], dJ[:, :, act], dJ[:, :, root]
        tau_a, dtau_a, dtau_r = tau[:, act], dtau[:, act], dtau[:, root]
        JW = J_a * self.spec.W
        P = 2.0 * JW @ J_a.transpose(0, 2, 1) + 2.0 * self.regularization * np.eye(nf)
        # Σ_f f_f dJ_f, and the torques' derivative at fixed f: du = du_f - J_aᵀ df
        dJa_f = np.einsum("sf,sfjd->sjd", f, dJ_a)
        du_f = dtau_a.copy()
        du_f[:, :, :nv] -= dJa_f
        dr_f = dtau_r.copy()  # de - dE f, the balance rows
        dr_f[:, :, :nv] -= np.einsum("sf,sfjd->sjd", f, dJ_r)
        # r1 = dP f + dc + dEᵀ y + dG_actᵀ z: the terms through dJ contract it with one vector per sample
        z_env = z[:, n_force_rows:].reshape(S, 4, nu)
        vec = np.zeros((S, nv))
        vec[:, act] = 2.0 * self.spec.W * (np.einsum("sfj,sf->sj", J_a, f) - tau_a) - v_a
        vec[:, act] -= np.einsum("skj,kj->sj", z_env, g1)
        vec[:, root] = y
        r1 = -2.0 * JW @ dtau_a
        r1[:, :, v_cols] -= J_a
        r1[:, :, :nv] += np.einsum("sfjd,sj->sfd", dJ, vec) + 2.0 * JW @ dJa_f
        # r3 = dh_act - dG_act f: zero on the force rows, on the envelope's row (s, j)
        # -(s1 / u_max,j) du_f,j - (s2 / q̇_max,j) e_{q̇_j}
        r3_env = -g1[None, :, :, None] * du_f[:, None]  # (S, 4, nu, 3nv)
        r3_env[:, :, np.arange(nu), v_cols] -= g2[None]
        r3_env = r3_env.reshape(S, 4 * nu, 3 * nv)
        D = 3 * nv
        ne = root.size
        df = np.zeros((S, nf, D))
        counts = active.sum(axis=1)
        for na in np.unique(counts):
            group = np.flatnonzero(counts == na)
            n = nf + ne + na
            K = np.zeros((group.size, n, n))
            rhs = np.zeros((group.size, n, D))
            K[:, :nf, :nf] = P[group]
            K[:, :nf, nf : nf + ne] = J[group][:, :, root]
            K[:, nf : nf + ne, :nf] = J[group][:, :, root].transpose(0, 2, 1)
            rhs[:, :nf] = -r1[group]
            rhs[:, nf : nf + ne] = dr_f[group]
            for g, i in enumerate(group):
                rows = np.flatnonzero(active[i])
                if na:
                    G_act = solutions[i][3][rows]
                    K[g, :nf, nf + ne :] = G_act.T
                    K[g, nf + ne :, :nf] = G_act
                    env_rows = rows[rows >= n_force_rows] - n_force_rows
                    rhs[g, n - env_rows.size :] = r3_env[i, env_rows]
            try:
                df[group] = np.linalg.solve(K, rhs)[:, :nf]
            except np.linalg.LinAlgError:  # a degenerate active set (dependent rows): least squares
                for g, i in enumerate(group):
                    df[i] = np.linalg.lstsq(K[g], rhs[g], rcond=None)[0][:nf]
        du = du_f - J_a.transpose(0, 2, 1) @ df
        # margin gradient (envelope theorem at the LP solution): the envelope rows' zᵀ (dG f - dh)
        # and the balance rows' yᵀ (dE f - de), those in units of m g
        zw = z_lp[:, n_force_rows:].reshape(S, 4, nu)  # w = 1 on the envelope
        du_lp = dtau_a.copy()
        du_lp[:, :, :nv] -= np.einsum("sf,sfjd->sjd", f_lp, dJ_a)
        dr_lp = dtau_r.copy()
        dr_lp[:, :, :nv] -= np.einsum("sf,sfjd->sjd", f_lp, dJ_r)
        dt = np.einsum("sj,sjd->sd", np.einsum("skj,kj->sj", zw, g1), du_lp)
        dt[:, v_cols] += np.einsum("skj,kj->sj", zw, g2)
        dt -= np.einsum("sr,srd->sd", y_lp, dr_lp) / weight
        return df, du, dt

    @staticmethod
    def _dual_energy_qps(P, c, G, h, w, E, e, t) -> list[QPSolution | None]:
        """QP (14) at a batch of samples by the dual active-set method; where it finds (14)
        infeasible, again with every row widened by each of RELAX in turn, as ``_energy_qp`` widens
        them for piqp. A sample it leaves is None (piqp's then), or not found where (14) is
        infeasible at every widening and the margin LP says so too (t* > 0: piqp would only
        confirm it, at 10 ms a sample after all its tries)."""
        solved, infeasible = _on_dual_active_set(P, c, E, e, G, h)
        left = np.flatnonzero(infeasible)
        for relax in RELAX:
            if not left.size:
                break
            wider = h[left] + relax * w
            again, still = _on_dual_active_set(P[left], c[left], E[left], e[left], G[left], wider)
            for k, qp in zip(left, again, strict=True):
                solved[k] = qp
            left = left[still]
        for k in left:
            if t[k] > 0.0:
                solved[k] = QPSolution(False)
        return solved

    def _energy_qp(self, P, c, G, h, w, E, e) -> QPSolution:
        """QP (14) by piqp where neither a KKT system nor the dual active-set method solved it
        (``_solve_samples``), and on a failure at the tight tolerance piqp again at 1e-8, then
        1e-6, then with every row widened by each of RELAX in turn (in its unit w: m g for
        forces). Those serve where the optimizer has driven t* to 0: the feasible set is then a sliver
        (t* = -3e-9 at a G1 walk's touchdown) that piqp's interior point does not find, and without it
        the forces would come from the balance alone, off the cone by tens of newtons.

        A solution of (14) itself is then solved again as the KKT system on its active rows
        (``_on_active_sets``), kept where that is the optimum: piqp stops on its residuals, and
        along a flat valley of (14) (cond P 7e4 at a planar-biped sample) its forces lay 6.9e-5 N off
        the optimum, which a KKT solve on the sample's rows at the next call would find
        instead: the same state would get other forces by the path it came."""
        qp = self._dense("qp").solve(P, c, G, h, E, e)
        for settings in ({"eps_abs": 1e-8, "eps_rel": 1e-8}, {"eps_abs": 1e-6, "eps_rel": 1e-6}):
            if qp.found:
                break
            qp = solve_qp(P, c, G, h, E, e, backend=self.backend, **settings)
        if qp.found:
            rows = [_active_rows(qp.z)]
            exact = _on_active_sets(P[None], c[None], E[None], e[None], G[None], h[None], rows)[0]
            return exact if exact is not None else qp
        for relax in RELAX:
            if qp.found:
                break
            qp = solve_qp(P, c, G, h + relax * w, E, e, backend=self.backend, **self.settings)
        return qp

    def _dense(self, name: str) -> DenseQP:
        """A piqp dense solver per kind of subproblem, reused across samples (same shapes)."""
        if name not in self._solvers:
            self._solvers[name] = DenseQP(**self.settings)
        return self._solvers[name]

    def _lp_constants(self, n: int):
        """The margin LP's P = 1e-5 I, q = e_t and bounds t ≥ -1 (_margin_lp), made once."""
        if self._lp_const is None or self._lp_const[1].size != n + 1:
            q = np.zeros(n + 1)
            q[-1] = 1.0
            lb, ub = np.append(np.full(n, -np.inf), -1.0), np.full(n + 1, np.inf)
            self._lp_const = (np.asfortranarray(1e-5 * np.eye(n + 1)), q, lb, ub)
        return self._lp_const

    def _margin_lp(self, G_lp, h, A_lp, b) -> QPSolution:
        """min t s.t. G x - t ≤ h, A x = b, t ≥ -1 (which bounds it), for x = f / m g, given as
        G_lp = [G, -1], A_lp = [A, 0] (``_solve_samples``).

        piqp takes it with a small quadratic term (it stalls on the bare, degenerate LP), raised
        if it still fails; HiGHS (scipy) is the last resort. Duals in piqp's signs (z ≥ 0)."""
        n = G_lp.shape[1] - 1
        P, q, lb, ub = self._lp_constants(n)
        lp = self._dense("lp").solve(P, q, G_lp, h, A_lp, b, lb, ub)  # shifts t* by < 1e-5
        if lp.found:
            return lp
        lp = solve_qp(1e-3 * np.eye(n + 1), q, G_lp, h, A_lp, b, lb, ub, backend=self.backend, **self.settings)
        if lp.found:
            return lp
        res = linprog(q, A_ub=G_lp, b_ub=h, A_eq=A_lp, b_eq=b, bounds=list(zip(lb, ub, strict=True)), method="highs")
        if res.status != 0:
            raise SolverError(f"contact margin LP failed in piqp and HiGHS: {res.message}")
        return QPSolution(True, res.x, -res.ineqlin.marginals, -res.eqlin.marginals)


def _active_rows(z: np.ndarray) -> np.ndarray:
    """The rows whose multiplier is not an interior point's residue."""
    return np.flatnonzero(z > 1e-9 * max(1.0, float(np.max(z, initial=0.0))))


def _basis(E: np.ndarray, G: np.ndarray, h: np.ndarray, x: np.ndarray, z: np.ndarray) -> list[np.ndarray]:
    """Per problem of a batch (leading axis), the active rows of a solution x of
    min ½xᵀPx + qᵀx s.t. E x = b, G x ≤ h reduced to a basis (``_independent``): the rows with a
    multiplier (``_active_rows``) and those x holds with equality to an interior point's accuracy
    (1e-7). On a degenerate vertex more rows are active than the unknowns less the equalities (a
    point of the margin LP with no tangential load ties its four pyramid facets, three of them
    independent, some with z = 0): their KKT system is singular; on the basis it is regular and
    has the same solution."""
    active = np.abs((G @ x[:, :, None])[:, :, 0] - h) <= 1e-7 * np.maximum(1.0, np.abs(h))
    for b in range(active.shape[0]):
        active[b, _active_rows(z[b])] = True
    return [np.flatnonzero(keep) for keep in _independent(E, G, z, active)]


def _on_active_sets(P, q, A, b, G, h, rows: list, tolerance: float = 1e-11) -> list[QPSolution | None]:
    """Per problem of a batch (leading axis; P and q may be shared), min ½xᵀPx + qᵀx s.t. Ax = b,
    Gx ≤ h (P ≻ 0) solved as if exactly its ``rows`` of G were active (None: not tried): the KKT
    system P x + q + Aᵀy + G_rowsᵀz = 0, A x = b, G_rows x = h_rows. A solution is the optimum, and
    returned, only if the system is solved (residual within 1e-10 of its right side), every other
    row holds (to ``tolerance``) and every z ≥ 0 (the KKT conditions of a convex QP); else None.
    With more rows and equalities than unknowns the system is singular and not tried. The
    optimizer's trial points lie close together, so a sample's active set seldom changes between
    calls: this is a tenth of an interior-point solve's time. Each problem in compiled code
    (``mjtraj.linalg.kkt_on_rows``)."""
    g = G.shape[0]
    if g == 0:
        return []
    counts = np.array([-1 if r is None else r.size for r in rows], dtype=np.int64)
    table = np.zeros((g, max(int(counts.max()), 1)), dtype=np.int64)
    for k, r in enumerate(rows):
        if r is not None:
            table[k, : r.size] = r
    return _on_table(_batch(P, q, A, b, G, h), table, counts, tolerance)


def _batch(P, q, A, b, G, h) -> list[np.ndarray]:
    """A batch's arrays (leading axis; P and q may be shared) as the kernels take them."""
    from mjtraj.linalg import stacked

    g, n = G.shape[0], P.shape[-1]
    shapes = ((n, n), (n,), A.shape[1:], b.shape[1:], G.shape[1:], h.shape[1:])
    return [stacked(x, g, shape) for x, shape in zip((P, q, A, b, G, h), shapes, strict=True)]


def _on_table(arrays, table, counts, tolerance: float = 1e-11) -> list[QPSolution | None]:
    """``_on_active_sets`` on the rows ``table[k, :counts[k]]`` (counts < 0: not tried) of a
    ``_batch``: the solutions that pass ``mjtraj.linalg.kkt_on_rows``' test, None elsewhere."""
    from mjtraj.linalg import kkt_on_rows

    ok, x, y, z = kkt_on_rows(*arrays, table, counts, tolerance)
    return [QPSolution(True, x[k], z[k], y[k]) if ok[k] else None for k in range(counts.size)]


def _on_dual_active_set(P, q, A, b, G, h) -> tuple[list[QPSolution | None], np.ndarray]:
    """Per problem of a batch (leading axis; P and q may be shared), min ½xᵀPx + qᵀx s.t. Ax = b,
    Gx ≤ h (P ≻ 0): its optimal active set by the dual active-set method
    (``mjtraj.solver.dual_active_set``), the solution from the KKT system on it, as
    ``_on_active_sets`` solves and tests it, None where either fails; and which problems the
    method found infeasible."""
    from mjtraj.solver.dual_active_set import dual_active_set

    if G.shape[0] == 0:
        return [], np.zeros(0, dtype=bool)
    arrays = _batch(P, q, A, b, G, h)
    status, table, counts = dual_active_set(*arrays, MAX_DUAL_STEPS)
    return _on_table(arrays, table, counts), status == 1


def _independent(E: np.ndarray, G: np.ndarray, z: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Per problem of a batch (leading axis), a largest set of the active rows independent of each
    other and of the balance rows E, taken by decreasing multiplier: the rows to differentiate
    through, or a basis (``_basis``). Where (14) is barely feasible (t* = 0, a vertex: e.g. a foot
    at its load cap with both points at f_min and a cone edge), more rows are active than f has
    unknowns; with all of them the KKT matrix is singular and its solve returned derivatives of
    1e17. Without the dependent ones it gives a one-sided derivative. Greedy Gram-Schmidt, each
    problem in compiled code (``mjtraj.linalg.independent_rows``)."""
    from mjtraj.linalg import independent_rows, stacked

    arrays = (stacked(x, x.shape[0], x.shape[1:]) for x in (E, G, z))
    return independent_rows(*arrays, np.ascontiguousarray(active, dtype=bool))
