"""What both formulations share: samples of (q, q̇, q̈) → torques → criterion and inequalities.

A formulation is a nonlinear program over a parameter vector p (knot values and t_f):

    min f(p)  s.t.  c(p) ≤ 0 (inequalities on the sampling grid),  h(p) = 0 (equalities),
              d(p) ≤ 0 (the domain of definition (23), cheap, without any robot function).

The solver asks ``domain`` first and ``evaluate`` only where the domain holds.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from mjtraj import constraints, criteria
from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import OutOfDomainError
from mjtraj.phases.protocol import Phase
from mjtraj.spline import Columns, Grid, KnotLayout, LocalRows, SplineTrajectory, quintic_knots


@dataclass(frozen=True)
class Kinks:
    """The criterion's terms with a kink: f = Σ_k φ(e_k) + a smooth rest, φ the smoothed max(·, 0)
    of (28) and e_k = h w_s P_sj the energy of joint j's power at sample s (J). The solver models
    max(e_k + ∇e_k·δ, 0) exactly in its QP instead of φ's linearization, which misleads it where a
    power changes sign along a step."""

    values: np.ndarray  # e (K,)
    jacobian: np.ndarray | LocalRows  # ∇e (K, n_params)
    slopes: np.ndarray  # φ'(e) (K,): how much of ∇f each term makes


@dataclass(frozen=True)
class Evaluation:
    """Values and Jacobians of a formulation at one p (robot functions evaluated once)."""

    f: float
    df: np.ndarray | None  # None where only values were asked for
    c: np.ndarray
    dc: np.ndarray | None
    h: np.ndarray
    dh: np.ndarray | None
    kinks: Kinks | None = None  # with the Jacobians, where the criterion has kinks


@dataclass(frozen=True)
class JointSamples:
    """(q, q̇, q̈) on a grid (S, n) each, and their Jacobians with respect to p in each sample's
    own columns (S, n, W), which ``columns`` names (mjtraj.spline.Columns)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    dq: np.ndarray | None = None
    dv: np.ndarray | None = None
    da: np.ndarray | None = None
    columns: Columns | None = None


@dataclass(frozen=True)
class Verification:
    """A solution checked on a grid denser than the optimizer's (the report's optimization block,
    docs/validation.md)."""

    energy: float  # exact criterion (28), J
    energy_smoothed: float  # the criterion the optimizer minimized, on its own grid, J
    path_violation: float  # max |g| of the path/contact constraint (5), m
    constraint_violation: float  # max positive part of every inequality, natural units
    constraint_violation_by_kind: dict[str, float]
    segment_energies: tuple[float, ...] = ()  # a cycle's: exact (28) of each segment, J


@dataclass
class Counters:
    """Robot-function evaluations (of which with Jacobians), domain evaluations, and evaluations
    outside the domain."""

    evaluations: int = 0
    gradient_evaluations: int = 0
    domain_evaluations: int = 0
    out_of_domain: int = 0


@dataclass
class TrajectoryFormulation(ABC):
    """Common part of the full (II-C) and reduced (II-D) formulations."""

    phase: Phase
    n_phases: int
    per_phase: int = 8
    t_f0: float = 1.0  # initial final time of the quintic initial guess, s
    t_f_bounds: tuple[float, float] = (0.05, 20.0)
    smoothing: float = 0.01  # δ of the smoothed max in (28), W
    counters: Counters = field(default_factory=Counters)

    def __post_init__(self):
        self.robot = self.phase.robot
        self.grid = Grid(self.n_phases, self.per_phase)
        self._data = self.robot.pin_model.createData()
        self._splines: dict[Grid, SplineTrajectory] = {}
        self.pool = None  # processes that share its Hessian's gradients while a solve runs (workers.parallel)

    def memory(self):
        """What an evaluation leaves for the next ones: the contact model's warm starts, cached
        solutions and failure count (ContactDynamics.memory), or None for a phase without one."""
        contact = self.phase.contact
        return None if contact is None else contact.memory()

    def recall(self, memory) -> None:
        """Continue from (a copy of) ``memory``, as ``memory()`` gave it."""
        if memory is not None:
            self.phase.contact.recall(memory)

    def spline(self, grid: Grid) -> SplineTrajectory:
        """The knot layout sampled on a grid (cached: its sampling matrices are constant)."""
        if grid not in self._splines:
            self._splines[grid] = SplineTrajectory(self.layout, grid)
        return self._splines[grid]

    # --- what each formulation defines ----------------------------------------------------
    method: ClassVar[str] = ""  # "full" or "reduced"

    @property
    @abstractmethod
    def layout(self) -> KnotLayout:
        """Which knot values are parameters, and the fixed boundary knots (7)."""

    @abstractmethod
    def joint_samples(self, p: np.ndarray, grid: Grid, jacobian: bool) -> JointSamples: ...

    typical = None  # magnitude per coordinate for those that do not move between the rest states

    @property
    def n_params(self) -> int:
        return self.layout.n_params

    def initial_guess(self) -> np.ndarray:
        """One quintic from the initial to the final state over t_f0 (section III-B)."""
        return _quintic_guess(self.layout, self.t_f0)

    def scale(self) -> np.ndarray:
        """Typical magnitude of each parameter; the solver works on p / scale."""
        return _knot_scale(self.layout, self.t_f0, self.typical)

    def domain(self, p: np.ndarray, jacobian: bool = True):
        """(23) on the sampling grid: values ≤ 0 required, and their Jacobian; empty if none."""
        self.counters.domain_evaluations += 1
        return np.zeros(0), np.zeros((0, p.size))

    def equalities(self, p: np.ndarray, samples: JointSamples, jacobian: bool = True):
        return np.zeros(0), np.zeros((0, p.size)) if jacobian else None

    def duration(self, p: np.ndarray) -> float:
        """The motion's duration t_f, s."""
        return float(p[-1])

    def joint_motion(self, p: np.ndarray, factor: int = 10) -> tuple[np.ndarray, np.ndarray]:
        """Times (S,) and joint positions (S, nq) on the grid ``factor`` times denser."""
        grid = self.grid.denser(factor)
        return grid.times(p[-1]), self.joint_samples(p, grid, jacobian=False).q

    def path_violation(self, p: np.ndarray, grid: Grid) -> float:
        """Worst error of the phase's constraint (5) on a grid, from pinocchio (independent), m."""
        return self.phase.path_violation(self.joint_samples(p, grid, jacobian=False).q)

    # --- shared machinery -------------------------------------------------------------------
    @property
    def lower(self) -> np.ndarray:
        lo = np.full(self.n_params, -np.inf)
        lo[-1] = self.t_f_bounds[0]
        return lo

    @property
    def upper(self) -> np.ndarray:
        hi = np.full(self.n_params, np.inf)
        hi[-1] = self.t_f_bounds[1]
        return hi

    def _constraint_kinds(self, grid: Grid) -> list[tuple[str, slice]]:
        nu, size = self.robot.actuated_v_index.size, grid.size
        kinds = [("joint_limits", 2 * nu * size), ("envelope", 4 * nu * size)]
        kinds += [(name, k * size) for name, k in self.phase.extra_rows.items()]
        out, start = [], 0
        for name, count in kinds:
            out.append((name, slice(start, start + count)))
            start += count
        return out

    def evaluate(self, p: np.ndarray, jacobian: bool = True) -> Evaluation:
        """Criterion, inequalities and equalities at p, with their Jacobians if asked."""
        self.counters.evaluations += 1
        self.counters.gradient_evaluations += jacobian
        s = self.joint_samples(p, self.grid, jacobian=jacobian)
        f, df, c, dc, kinks = self._criterion_and_inequalities(p, s, self.grid, self.smoothing, jacobian)
        h, dh = self.equalities(p, s, jacobian)
        return Evaluation(f, df, c, dc, h, dh, kinks)

    def _criterion_and_inequalities(
        self, p, s: JointSamples, grid: Grid, delta: float, jacobian: bool = True, local: bool = False, dyn=None
    ):
        """f, ∇f, c, its Jacobian and the kink terms at the samples s; with ``local`` the rows'
        Jacobians (c's, the kinks') are LocalRows, made dense only where read. ``dyn``: the phase's
        dynamics at s, where the caller has them already."""
        robot = self.robot
        motors = robot.motors
        qa, va = robot.actuated_q_index, robot.actuated_v_index
        dyn = self._dynamics(s, grid, jacobian) if dyn is None else dyn
        u, v = dyn.u, s.v[:, va]
        h = p[-1] / self.n_phases
        density, d_du, d_dv = criteria.energy_density(u, v, motors.resistance, motors.kem, delta)
        f = h * float(grid.weights @ density)
        limits = constraints.joint_limits(s.q[:, qa], robot.q_lower, robot.q_upper)
        env = constraints.envelope(u, v, motors.torque_max, motors.speed_max)
        c = np.concatenate([limits.ravel(), env.ravel()] + [dyn.extra[name].ravel() for name in dyn.extra])
        if not jacobian:
            return f, None, c, None, None
        # per sample in its own columns (mjtraj.spline.Columns), spread over p at the end
        cols = s.columns
        du = self._chain(dyn.du, s)
        dv = s.dv[:, va]
        per_sample = np.einsum("si,siw->sw", d_du, du) + np.einsum("si,siw->sw", d_dv, dv)
        df = cols.total(h * grid.weights[:, None] * per_sample)
        df[-1] += f / p[-1]
        kinks = self._kinks(u, v, du, dv, grid, h, delta, cols, local)
        dq = s.dq[:, va]  # tangent (v) rows: with a free flyer, q has one more entry than v
        dlimits = np.concatenate([dq, -dq], axis=1)  # (S, 2nu, W)
        denv = constraints.envelope_jacobian(du, dv, motors.torque_max, motors.speed_max)
        blocks = [dlimits, denv] + [self._chain(dyn.dextra[n], s) for n in dyn.extra]
        if local:
            return f, df, c, cols.local_rows(*blocks), kinks
        return f, df, c, np.concatenate([cols.rows(b) for b in blocks]), kinks

    def _kinks(self, u, v, du, dv, grid: Grid, h: float, delta: float, columns: Columns, local: bool = False) -> Kinks:
        """e = h w_s P_sj per (sample, joint), its Jacobian (t_f = p[-1] also through h) and φ';
        the samples the quadrature weighs only (not the constraint instants certification adds)."""
        weighed = grid.weights > 0.0
        power, dP = self._power(u[weighed], v[weighed], du[weighed], dv[weighed])
        w = grid.weights[weighed, None]
        de = (h * w)[..., None] * dP
        de[..., -1] += w * power / self.n_phases  # t_f: the samples' last column
        slopes, _ = criteria.smooth_max0_derivatives(power, delta)
        weighed_columns = Columns(columns.index[weighed], columns.n_params)
        jacobian = weighed_columns.local_rows(de) if local else weighed_columns.rows(de)
        return Kinks((h * w * power).ravel(), jacobian, slopes.ravel())

    def _power(self, u, v, du, dv) -> tuple[np.ndarray, np.ndarray]:
        """Each joint's electrical power P = R u²/K² + u θ̇ (S, n) and its Jacobian (S, n, columns of du)."""
        motors = self.robot.motors
        power = criteria.joint_power(u, v, motors.resistance, motors.kem)
        return power, (2.0 * motors.resistance * u / motors.kem**2 + v)[..., None] * du + u[..., None] * dv

    def _dynamics(self, s: JointSamples, grid: Grid, jacobian: bool) -> PhaseDynamics:
        """The phase's torques and contact forces at the samples; a phase whose contact model
        changes along it (``timed``: a walk's double support) also gets each sample's fraction of
        the phase, t / t_f."""
        fraction = (grid.phase + grid.s) / grid.n_phases if self.phase.timed else None
        return self.phase.dynamics(s.q, s.v, s.a, jacobian, fraction=fraction)

    def _chain(self, d_qva: np.ndarray, s: JointSamples) -> np.ndarray:
        """d/dp of a per-sample quantity from its derivatives with respect to (q, q̇, q̈) stacked."""
        nv = self.robot.pin_model.nv
        return d_qva[:, :, :nv] @ s.dq + d_qva[:, :, nv : 2 * nv] @ s.dv + d_qva[:, :, 2 * nv :] @ s.da

    def hessian_colors(self) -> tuple[np.ndarray, np.ndarray]:
        """Column groups and sparsity of ∇²L, for the solver's finite-difference Hessian."""
        return self.layout.hessian_colors()

    def curvature(self, p: np.ndarray) -> np.ndarray:
        """PSD approximation of ∇²f from first derivatives only (a Gauss-Newton matrix of (28)):
        the samples' blocks (``sample_curvature``) summed."""
        columns, blocks = self.sample_curvature(p)
        return columns.square(blocks)

    def sample_curvature(self, p: np.ndarray) -> tuple[Columns, np.ndarray]:
        """``curvature``'s terms, one per sample in its own columns: (Columns, (S, W, W)).

        With P = R u²/K² + u θ̇ and φ the smoothed max, sample s's is h w_s Σ_j [φ''(P) ∇P ∇Pᵀ +
        φ'(P) (2R/K²) ∇u ∇uᵀ]; the indefinite part of the mechanical power is left to BFGS. A
        partitioned BFGS (mjtraj.solver.quasi_newton) starts each of its elements from these.
        """
        s = self.joint_samples(p, self.grid, jacobian=True)
        motors = self.robot.motors
        va = self.robot.actuated_v_index
        dyn = self._dynamics(s, self.grid, True)
        du = self._chain(dyn.du, s)
        u, v, dv = dyn.u, s.v[:, va], s.dv[:, va]
        power, dP = self._power(u, v, du, dv)
        slope, bend = criteria.smooth_max0_derivatives(power, self.smoothing)
        h = p[-1] / self.n_phases
        w = h * self.grid.weights[:, None]
        joule = w * slope * 2.0 * motors.resistance / motors.kem**2
        blocks = np.einsum("sj,sjp,sjq->spq", w * bend, dP, dP) + np.einsum("sj,sjp,sjq->spq", joule, du, du)
        return s.columns, blocks

    def verify(self, p: np.ndarray, factor: int = 10) -> Verification:
        """Exact criterion and worst violations on a grid ``factor`` times denser.

        Where the trajectory leaves the domain of its inverse geometric model (a baseline solver
        may end there), q(t) does not exist: energy and path violation are NaN and the existence
        violation says by how much (23) fails.
        """
        dense = self.grid.denser(factor)
        excess, energy = self._dense_excess(p, dense)
        kinds = {name: float(values.max(initial=0.0)) for name, values in excess.items()}
        if energy is None:
            nan = float("nan")
            return Verification(nan, nan, nan, kinds["ik_existence"], kinds)
        s_opt = self.joint_samples(p, self.grid, jacobian=False)
        smoothed, *_ = self._criterion_and_inequalities(p, s_opt, self.grid, self.smoothing, jacobian=False)
        return Verification(
            energy=energy,
            energy_smoothed=smoothed,
            path_violation=self.path_violation(p, dense),
            constraint_violation=max(kinds.values()),
            constraint_violation_by_kind=kinds,
        )

    def dense_excess(self, p: np.ndarray, factor: int = 10) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """On the grid ``factor`` times denser: each sample's instant τ (phase + s) and, per kind of
        constraint, its worst excess there (positive part, natural units); one entry, as a walk has
        one per segment (mjtraj.certify)."""
        dense = self.grid.denser(factor)
        return [(dense.tau, self._dense_excess(p, dense)[0])]

    def add_samples(self, instants: list) -> None:
        """Keep the constraints also at these instants τ (one list, as dense_excess gives)."""
        (taus,) = instants
        self.grid = self.grid.with_extra(taus)

    @property
    def extra_samples(self) -> list[tuple[float, ...]]:
        """The instants added to the grid (one tuple, as a walk has one per segment)."""
        return [self.grid.extra]

    @extra_samples.setter
    def extra_samples(self, extras: list[tuple[float, ...]]) -> None:
        (extra,) = extras
        self.grid = Grid(self.n_phases, self.per_phase, tuple(extra))

    def _dense_excess(self, p: np.ndarray, dense: Grid) -> tuple[dict[str, np.ndarray], float | None]:
        """Per kind, the worst excess at each sample of ``dense`` (S,), and the exact criterion
        (28) there; None for the criterion where q(t) does not exist (only (23) is then known)."""
        excess: dict[str, np.ndarray] = {}
        d = self._domain_values(p, dense)
        if d.size:
            excess["ik_existence"] = np.maximum(d.reshape(dense.size, -1).max(axis=1), 0.0)
        try:
            s = self.joint_samples(p, dense, jacobian=False)
        except OutOfDomainError:
            return excess, None
        energy, _, c, *_ = self._criterion_and_inequalities(p, s, dense, 0.0, jacobian=False)
        for name, sl in self._constraint_kinds(dense):
            rows = np.maximum(c[sl].reshape(dense.size, -1).max(axis=1, initial=-np.inf), 0.0)
            excess[name] = np.maximum(excess[name], rows) if name in excess else rows
        return excess, energy

    def _domain_values(self, p: np.ndarray, grid: Grid) -> np.ndarray:
        return np.zeros(0)

    def torques(self, p: np.ndarray, grid: Grid) -> tuple[JointSamples, PhaseDynamics]:
        """Joint samples and the phase's dynamics (torques (1), contact forces) on a grid."""
        s = self.joint_samples(p, grid, jacobian=False)
        return s, self._dynamics(s, grid, False)


def _quintic_guess(layout: KnotLayout, t_f: float) -> np.ndarray:
    """Knots sampled from x(τ) = x0 + (x_N - x0)(10τ³ - 15τ⁴ + 6τ⁵), rest to rest."""
    start, end = layout.fixed[0, 0], layout.fixed[-1, 0]
    knots = quintic_knots(layout.n_phases, t_f)[:, :, None] * (end - start)[None, None, :]
    knots[:, 0] += start
    return layout.params(knots, t_f)


def _knot_scale(layout: KnotLayout, t_f: float, typical=None) -> np.ndarray:
    """Scale of a knot value of order r: span of its coordinate times (N / t_f)^r; t_f: t_f0.

    The span is the distance between the rest states, at least ``typical`` (a magnitude per
    coordinate for those that do not move between them; 1 where none is given)."""
    scale = slot_scale(layout, t_f, typical)[None] * np.ones(layout.fixed.shape)
    return np.append(scale[layout.free], t_f)


def slot_scale(layout: KnotLayout, t_f: float, typical=None) -> np.ndarray:
    """``_knot_scale`` of one knot's slots (order r, coordinate): (3, n_coord)."""
    span = np.abs(layout.fixed[-1, 0] - layout.fixed[0, 0])
    floor = np.ones_like(span) if typical is None else np.asarray(typical, dtype=float)
    span = np.maximum(span, floor) if typical is not None else np.where(span > 1e-9, span, 1.0)
    per_order = (layout.n_phases / t_f) ** np.arange(3)
    return per_order[:, None] * span[None, :]
