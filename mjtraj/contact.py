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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.optimize import linprog

from mjtraj.errors import SolverError
from mjtraj.kinematics import PlanarPoint, SpatialPoint
from mjtraj.model import Robot
from mjtraj.solver.qp import DenseQP, QPSolution, solve_qp

GRAVITY = 9.81
NO_CAP = 100.0  # a load cap that never binds, in m g (finite: the QP backends take no infinite rows)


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
        model = self.robot.pin_model
        if self.dim not in (2, 3):
            raise ValueError(f"contact dimension {self.dim}: 2 (planar) or 3")
        kind = PlanarPoint if self.dim == 2 else SpatialPoint
        self.points = [kind.from_model(model, self.robot.frame_id(s)) for s in self.sites]
        self._data = model.createData()
        self._solvers: dict[str, DenseQP] = {}
        # per-sample solutions of the last two calls by state: the Jacobians at an accepted trial
        # point then reuse the QPs its values-only evaluation solved
        self._previous: dict[bytes, tuple] = {}
        self._current: dict[bytes, tuple] = {}
        nv = model.nv
        act = self.robot.actuated_v_index
        self.root = np.setdiff1d(np.arange(nv), act)
        self.act = act
        m = self.robot.motors
        self.W = m.resistance / m.kem**2
        P = len(self.sites)
        weight = self.robot.total_mass * GRAVITY
        # constant rows on f: unilateral -f_z ≤ -f_min, friction ±f_x - μ f_z ≤ 0 (per point)
        k = self.dim
        if k == 2:  # the exact 2D cone
            per_point = [(0.0, -1.0), (1.0, -self.mu), (-1.0, -self.mu)]
        else:  # the pyramid inscribed in the cone: four facets of slope μ/√2
            m_in = self.mu / np.sqrt(2.0)
            per_point = [(0.0, 0.0, -1.0), (1.0, 0.0, -m_in), (-1.0, 0.0, -m_in), (0.0, 1.0, -m_in), (0.0, -1.0, -m_in)]
        rows = []
        for i in range(P):
            for coef in per_point:
                r = np.zeros(k * P)
                r[k * i : k * i + k] = coef
                rows.append(r)
        h = list(np.tile([-self.f_min] + [0.0] * (len(per_point) - 1), P))
        for group in self.load_groups:  # Σ f_z ≤ cap: the cap is set per sample (solve's ``caps``)
            r = np.zeros(k * P)
            r[[k * i + k - 1 for i in group]] = 1.0
            rows.append(r)
            h.append(NO_CAP * weight)
        self.G_force = np.array(rows)
        self.h_force = np.array(h)
        self.w_force = np.full(len(rows), weight)
        self._cap_rows = np.arange(len(rows) - len(self.load_groups), len(rows))
        self.signs = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)

    def at_rest(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """QP (14) for configuration q held still: forces (P, k) and motor torques (nu,), e.g. the
        plan of a standing keyframe."""
        still = np.zeros((1, self.robot.pin_model.nv))
        sol = self.solve(np.asarray(q)[None], still, still, derivatives=False)
        return sol.f[0].reshape(len(self.sites), self.dim), sol.u[0]

    @property
    def n_forces(self) -> int:
        return self.dim * len(self.sites)

    def jacobians(self, q: np.ndarray, order: int = 1):
        """Stacked contact positions (S, kP), Jacobians (S, kP, nv) and, for order 2, dJ/dq."""
        parts = [pt.derivatives(q, order) for pt in self.points]
        p = np.concatenate([d[0] for d in parts], axis=1)
        J = np.concatenate([d[1] for d in parts], axis=1)
        if order < 2:
            return p, J, None
        return p, J, np.concatenate([d[2] for d in parts], axis=1)

    def solve(self, q, v, a, derivatives: bool = True, caps: np.ndarray | None = None) -> ContactSolution:
        """QP (14) and the margin LP at every sample, with their derivatives if asked; ``caps``
        (S, len(load_groups)): each group's load cap per sample, N (constants: no derivative)."""
        model, data = self.robot.pin_model, self._data
        S, nv = q.shape[0], model.nv  # q has nq columns (nq > nv with a free flyer)
        _, J, dJ = self.jacobians(q, order=2 if derivatives else 1)
        f_all = np.zeros((S, self.n_forces))
        u_all = np.zeros((S, self.act.size))
        t_all = np.zeros(S)
        if derivatives:
            df_all = np.zeros((S, self.n_forces, 3 * nv))
            du_all = np.zeros((S, self.act.size, 3 * nv))
            dt_all = np.zeros((S, 3 * nv))
        for i in range(S):
            if derivatives:
                dtq, dtv, M = pin.computeRNEADerivatives(model, data, q[i], v[i], a[i])
                tau = data.tau.copy()
                M = np.triu(M) + np.triu(M, 1).T
                dtau = np.hstack([dtq, dtv, M])  # (nv, 3nv)
                dJi = np.zeros((self.n_forces, nv, 3 * nv))
                dJi[:, :, :nv] = dJ[i]
                dva = np.zeros((self.act.size, 3 * nv))
                dva[np.arange(self.act.size), nv + self.act] = 1.0
            else:
                tau = pin.rnea(model, data, q[i], v[i], a[i])
                dtau = dJi = dva = None
            h_force = self.h_force
            if caps is not None:
                h_force = h_force.copy()
                h_force[self._cap_rows] = caps[i]
            key = q[i].tobytes() + v[i].tobytes() + a[i].tobytes() + h_force.tobytes()
            out = self._sample(tau, J[i], v[i, self.act], dtau, dJi, dva, key, h_force)
            f_all[i], u_all[i], t_all[i] = out[0], out[1], out[2]
            if derivatives:
                df_all[i], du_all[i], dt_all[i] = out[3], out[4], out[5]
        self._previous, self._current = self._current, {}
        if not derivatives:
            return ContactSolution(f_all, u_all, t_all)
        return ContactSolution(f_all, u_all, t_all, df_all, du_all, dt_all)

    # --- one sample --------------------------------------------------------------------------
    def _rows(self, tau_a, J_a, v_a, h_force):
        """All inequality rows G f ≤ h with their scales w (forces, then the envelope)."""
        m = self.robot.motors
        s1, s2 = self.signs[:, :1], self.signs[:, 1:]
        G_env = (-(s1 / m.torque_max)[:, :, None] * J_a.T[None]).reshape(-1, self.n_forces)  # (4·nu, kP)
        h_env = (1.0 - s2 * v_a / m.speed_max - s1 * tau_a / m.torque_max).ravel()
        G = np.vstack([self.G_force, G_env])
        h = np.concatenate([h_force, h_env])
        w = np.concatenate([self.w_force, np.ones(h_env.size)])
        return G, h, w

    def _sample(self, tau, J, v_a, dtau, dJ, dva, key: bytes, h_force):
        nf = self.n_forces
        J_r, J_a = J[:, self.root], J[:, self.act]
        tau_r, tau_a = tau[self.root], tau[self.act]
        E, e = J_r.T, tau_r
        G, h, w = self._rows(tau_a, J_a, v_a, h_force)
        P = 2.0 * (J_a * self.W) @ J_a.T + 2.0 * self.regularization * np.eye(nf)
        c = -2.0 * (J_a * self.W) @ tau_a - J_a @ v_a
        weight = self.w_force[0]
        if key in self._previous:  # solved at this very state by the last call (a line-search trial)
            lp, qp, active = self._previous[key]
        else:
            lp, qp, active = self._solve_sample(P, c, G, h, w, E, e)
        self._current[key] = (lp, qp, active)
        f_lp, t = lp.x[:nf] * weight, float(lp.x[-1])
        if dtau is not None and active.any():
            active = _independent(E, G, qp.z, active)
        G_act, z_act = G[active], qp.z[active] if active.any() else np.zeros(0)
        f = qp.x
        u = tau_a - J_a.T @ f
        if dtau is None:
            return f, u, t
        # --- derivatives: directions are the 3nv columns of dtau, dJ, dva -----------------
        dJ_r, dJ_a = dJ[:, self.root, :], dJ[:, self.act, :]  # (kP, ·, D)
        dtau_r, dtau_a = dtau[self.root], dtau[self.act]
        JW = J_a * self.W
        dP_f = 2.0 * (np.einsum("fjd,j,j->fd", dJ_a, self.W, J_a.T @ f) + np.einsum("fj,gjd,g->fd", JW, dJ_a, f))
        dc = (
            -2.0 * (np.einsum("fjd,j,j->fd", dJ_a, self.W, tau_a) + JW @ dtau_a)
            - np.einsum("fjd,j->fd", dJ_a, v_a)
            - J_a @ dva
        )
        dE_y = np.einsum("fjd,j->fd", dJ_r, qp.y)  # dEᵀ y
        r1 = dP_f + dc + dE_y
        r2 = -(np.einsum("fjd,f->jd", dJ_r, f) - dtau_r)  # de - dE f
        m = self.robot.motors
        dG_all, dh_all = self._row_derivatives(dJ_a, dtau_a, dva, m)
        dG_act, dh_act = dG_all[active], dh_all[active]
        r1 = r1 + np.einsum("afd,a->fd", dG_act, z_act)
        r3 = dh_act - np.einsum("afd,f->ad", dG_act, f)
        ne, na = E.shape[0], G_act.shape[0]
        K = np.zeros((nf + ne + na, nf + ne + na))
        K[:nf, :nf] = P
        K[:nf, nf : nf + ne] = E.T
        K[nf : nf + ne, :nf] = E
        if na:
            K[:nf, nf + ne :] = G_act.T
            K[nf + ne :, :nf] = G_act
        rhs = np.vstack([-r1, r2, r3])
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:  # degenerate active set (dependent rows): least squares
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        df = sol[:nf]
        du = dtau_a - np.einsum("fjd,f->jd", dJ_a, f) - J_a.T @ df
        # margin gradient (envelope theorem at the LP solution)
        z_lp = lp.z[: G.shape[0]]
        dt = np.einsum("i,i,ifd,f->d", z_lp, 1.0 / w, dG_all, f_lp) - np.einsum("i,i,id->d", z_lp, 1.0 / w, dh_all)
        dt += lp.y @ (np.einsum("fjd,f->jd", dJ_r, f_lp) - dtau_r) / weight  # balance rows were in units of m g
        return f, u, t, df, du, dt

    def _solve_sample(self, P, c, G, h, w, E, e):
        """The margin LP (in units of m g: x = (f / m g, t)) and QP (14), and (14)'s active rows."""
        weight = self.w_force[0]
        lp = self._margin_lp(G * (weight / w)[:, None], h / w, E, e / weight)
        t = float(lp.x[-1])
        qp = self._energy_qp(P, c, G, h, E, e) if t <= 0.0 else None
        solved = qp is not None and qp.found
        if t <= 0.0 and not solved:
            self.failures += 1  # (14) is feasible but no backend tolerance solved it: counted, reported
        if not solved:  # infeasible (14): the balance alone, for a finite u
            qp = solve_qp(P, c, None, None, E, e, backend=self.backend, **self.settings)
            return lp, qp, np.zeros(G.shape[0], dtype=bool)
        return lp, qp, qp.z > 1e-9 * max(1.0, float(np.max(qp.z, initial=0.0)))

    def _energy_qp(self, P, c, G, h, E, e) -> QPSolution:
        """QP (14): from the balance rows alone when that solution keeps every inequality (no row
        active: then it is the convex QP's optimum, exactly); else piqp, and on a failure at the
        tight tolerance piqp again at 1e-8, then 1e-6."""
        n, ne = P.shape[0], E.shape[0]
        K = np.zeros((n + ne, n + ne))
        K[:n, :n], K[:n, n:], K[n:, :n] = P, E.T, E
        try:
            xy = np.linalg.solve(K, np.concatenate([-c, e]))
        except np.linalg.LinAlgError:
            xy = None
        if xy is not None and np.all(G @ xy[:n] <= h):
            return QPSolution(True, xy[:n], np.zeros(G.shape[0]), xy[n:])
        qp = self._dense("qp").solve(P, c, G, h, E, e)
        for settings in ({"eps_abs": 1e-8, "eps_rel": 1e-8}, {"eps_abs": 1e-6, "eps_rel": 1e-6}):
            if qp.found:
                break
            qp = solve_qp(P, c, G, h, E, e, backend=self.backend, **settings)
        return qp

    def _dense(self, name: str) -> DenseQP:
        """A piqp dense solver per kind of subproblem, reused across samples (same shapes)."""
        if name not in self._solvers:
            self._solvers[name] = DenseQP(**self.settings)
        return self._solvers[name]

    def _margin_lp(self, G, h, A, b) -> QPSolution:
        """min t s.t. G x - t ≤ h, A x = b, t ≥ -1 (which bounds it), for x = f / m g.

        piqp takes it with a small quadratic term (it stalls on the bare, degenerate LP), raised
        if it still fails; HiGHS (scipy) is the last resort. Duals in piqp's signs (z ≥ 0)."""
        n = G.shape[1]
        q = np.zeros(n + 1)
        q[-1] = 1.0
        G_lp = np.hstack([G, -np.ones((G.shape[0], 1))])
        A_lp = np.hstack([A, np.zeros((A.shape[0], 1))])
        lb, ub = np.append(np.full(n, -np.inf), -1.0), np.full(n + 1, np.inf)
        lp = self._dense("lp").solve(1e-5 * np.eye(n + 1), q, G_lp, h, A_lp, b, lb, ub)  # shifts t* by < 1e-5
        if lp.found:
            return lp
        lp = solve_qp(1e-3 * np.eye(n + 1), q, G_lp, h, A_lp, b, lb, ub, backend=self.backend, **self.settings)
        if lp.found:
            return lp
        res = linprog(q, A_ub=G_lp, b_ub=h, A_eq=A_lp, b_eq=b, bounds=list(zip(lb, ub, strict=True)), method="highs")
        if res.status != 0:
            raise SolverError(f"contact margin LP failed in piqp and HiGHS: {res.message}")
        return QPSolution(True, res.x, -res.ineqlin.marginals, -res.eqlin.marginals)

    def _row_derivatives(self, dJ_a, dtau_a, dva, m):
        """d G / d(direction) (rows, kP, D) and d h (rows, D); only the envelope rows move."""
        nu, D = dtau_a.shape
        s1, s2 = self.signs[:, :1], self.signs[:, 1:]
        dG_env = -(s1 / m.torque_max)[:, :, None, None] * np.transpose(dJ_a, (1, 0, 2))[None]  # (4, nu, kP, D)
        dh_env = -(s2 / m.speed_max)[:, :, None] * dva[None] - (s1 / m.torque_max)[:, :, None] * dtau_a[None]
        n_force_rows = self.G_force.shape[0]
        dG = np.concatenate([np.zeros((n_force_rows, self.n_forces, D)), dG_env.reshape(4 * nu, self.n_forces, D)])
        dh = np.concatenate([np.zeros((n_force_rows, D)), dh_env.reshape(4 * nu, D)])
        return dG, dh


def _independent(E: np.ndarray, G: np.ndarray, z: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The active rows to differentiate through: a largest set independent of each other and of
    the balance rows E, taken by decreasing multiplier. Where (14) is barely feasible (t* = 0,
    a vertex: e.g. a foot at its load cap with both points at f_min and a cone edge), more rows
    are active than f has unknowns; with all of them the KKT matrix is singular and its solve
    returned derivatives of 1e17. Without the dependent ones it gives a one-sided derivative."""
    rows = np.flatnonzero(active)
    rows = rows[np.argsort(-z[rows])]
    basis = E
    rank = np.linalg.matrix_rank(basis)
    keep = np.zeros_like(active)
    for i in rows:
        trial = np.vstack([basis, G[i]])
        scale = np.linalg.norm(trial, axis=1).max()
        if np.linalg.matrix_rank(trial, tol=1e-9 * scale) > rank:
            basis, rank, keep[i] = trial, rank + 1, True
    return keep
