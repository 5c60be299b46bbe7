"""Our SQP: what its two modes share, and ``solve_sqp``, which picks the mode.

- ``FeasibleSQP`` (mjtraj.solver.feasible): the paper's three steps for the reduced problem (24),
  every accepted iterate feasible and no robot function evaluated outside the domain (23).
- ``InfeasibleStartSQP`` (mjtraj.solver.infeasible): l1 merit for problems with equalities (the
  full formulation).

Shared here (``SQPCore``): scaled variables x / scale, evaluation with and without Jacobians,
the working set, the box, the record of iterations, and B, the Lagrangian's Hessian model: for
problems with knot structure a finite-difference Hessian, from each sample's own state where the
problem offers it (``sample_hessian``: 2·(coordinates) + 2 gradient evaluations for any N on a
phase, 2·(a segment's most coordinates) + 2 on a walk, recomputed every 3·(coordinates) + 2
iterations), from colored knot parameters otherwise (the full formulation: 3·(parameters per
knot) + 1, recomputed after as many iterations), or every ``hessian_refresh``, wherever the convergence
test wants B afresh, and where the box has shrunk ``BOX_COLLAPSE``-fold since the last one
(``_HessianModel.matrix``), damped-BFGS-updated in between; otherwise damped BFGS from the
problem's Gauss-Newton curvature, one matrix over all the parameters or, with ``hessian =
"partitioned"``, one per element of the samples' columns (mjtraj.solver.quasi_newton).
After a failed QP or line search, B restarts from that curvature (``max_restarts``). The working
set holds the rows near active, the rows a step like the last would activate, and the rows that
blocked a trial of the current iteration. Line-search trials are evaluated without Jacobians; an
accepted point gets them once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import ClassVar

import numpy as np

from mjtraj.solver.qp import check_backend
from mjtraj.solver.quasi_newton import DampedBFGS, PartitionedBFGS
from mjtraj.solver.result import Iteration, SolverResult


@dataclass(frozen=True)
class SQPOptions:
    """Options of the SQP; tolerances are on scaled variables x / scale."""

    max_iterations: int = 300  # accepted iterations, all steps together
    tolerance: float = 1e-9  # optimality: |∇f·δ| ≤ tolerance (1 + |f|)
    step_tolerance: float = 1e-10  # ‖δ‖∞ below which the iterate is stationary
    feasibility_tolerance: float = 1e-9  # max |h| accepted as feasible (infeasible-start mode)
    inequality_tolerance: float = 1e-10  # a row c ≤ this holds (rows that are 0 by construction)
    trust_radius: float = 0.1  # initial bound on ‖δ‖∞
    working_set_reach: float = 3.0  # rows that a step this many times the last would activate enter the QP
    working_set_near: float = 0.02  # rows this close to active always enter the QP
    working_set_first: float = 0.3  # before the first step: rows this close to active
    armijo: float = 1e-4
    max_backtracks: int = 40
    max_corrections: int = 2  # QP re-solves with learnt margins per iteration (step 3)
    max_restarts: int = 5  # Hessian restarts after a failed QP or line search (step 3)
    qp_backend: str = "piqp"
    # step 3's QPs by the active-set method warm-started from the last QP's (solver.active_set),
    # by qp_backend where it does not settle; False: by qp_backend only
    active_set: bool = True
    # from interior_point.MIN_SIZE parameters, step 3's QPs that the active-set method leaves by the
    # interior point in δ alone (solver.interior_point), by qp_backend where it does not converge;
    # False: by qp_backend, as below that size
    interior_point: bool = True
    # "colored", "bfgs", "partitioned" (BFGS by elements: solver.quasi_newton), or "auto" (colored
    # where the problem offers it, else bfgs)
    hessian: str = "auto"
    # with a colored Hessian: recomputed every this many iterations, BFGS between; None: the problem's
    # period (from the samples' states: 5 on the arm, 20 on the humanoid's double support), else as
    # many iterations as the colors cost evaluations (over the knots: 10 and 55)
    hessian_refresh: int | None = None
    kinks: bool = True  # step 3 models the criterion's max(·, 0) terms exactly where the problem exposes them
    mode: str = "auto"  # "feasible", "infeasible" or "auto" (feasible unless there are equalities)
    # processes that work for it (a walk's segments, a phase's Hessian: mjtraj.formulation.workers): "auto" or a count
    workers: int | str = "auto"
    callback: Callable[[Iteration], None] | None = None


BOX_COLLAPSE = 16.0  # the box shrunk this much since the last finite-difference ∇²L: compute it again


class _HessianModel:
    """B for the QP: the colored finite-difference ∇²L, computed afresh where asked (and every
    ``hessian_refresh`` iterations, by default the problem's ``sample_hessian_period`` or as many
    as the colors cost evaluations) and BFGS-updated in between; or plain BFGS where the problem
    has no colors."""

    radius_at_exact: float | None = None  # the box's radius when the last ∇²L was computed

    def __init__(self, sqp: SQPCore, pt: _Point):
        self.sqp = sqp
        self.colored = sqp._uses_colored_hessian()
        self.lam = {"d": np.zeros(pt.d.size), "c": np.zeros(pt.c.size), "h": np.zeros(pt.h.size)}
        self.age = None  # iterations since the last exact Hessian
        self.period = sqp.options.hessian_refresh  # iterations between exact Hessians
        if self.colored and self.period is None:  # the problem's, else the colors' cost in evaluations
            problem = sqp.problem
            period = getattr(problem, "sample_hessian_period", None)
            self.period = period if period is not None else len(np.unique(problem.hessian_colors()[0]))
        warm = sqp.warm_hessian
        if isinstance(warm, PartitionedBFGS) and warm.n == pt.y.size and not self.colored:
            # a re-solve's samples lie in the phases of the last solve's: its elements, as below
            self.bfgs, self.age, self.updated = warm.copy(), 0, True
        elif isinstance(warm, np.ndarray) and warm.shape == (pt.y.size, pt.y.size):
            # a re-solve (more samples, same parameters): the last solve's B, as if BFGS-updated, so
            # that a verdict of stationarity is taken again under B afresh, unless B came from a
            # colored Hessian: that one (confirmed where the last solve stopped, a few samples ago)
            # stands for one of this solve (the humanoid's single support spent 100 s of its 122 s of
            # certification on a Hessian per round; without them its energy is within 0.01 %)
            self.bfgs = DampedBFGS(pt.y.size, warm.copy())
            self.bfgs.fresh, self.age, self.updated = False, 0, True
            self.inherited = self.colored
        elif self.colored:
            self.bfgs = DampedBFGS(pt.y.size)  # B comes from the first ``matrix``
        else:
            self.bfgs = self._afresh(pt)

    def _afresh(self, pt: _Point) -> PartitionedBFGS | DampedBFGS:
        """B from the problem's curvature: partitioned (``_quasi_newton``) or one matrix."""
        return self._quasi_newton(pt) or DampedBFGS(pt.y.size, self.sqp._curvature(pt))

    def _quasi_newton(self, pt: _Point) -> PartitionedBFGS | None:
        """With ``hessian = "partitioned"``, B partitioned by the problem's samples
        (mjtraj.solver.quasi_newton) where it offers their curvature and pt its Jacobians; else
        None (one damped-BFGS matrix)."""
        problem = self.sqp.problem
        if self.sqp.options.hessian != "partitioned" or not hasattr(problem, "sample_curvature") or pt.g is None:
            return None
        columns, blocks = problem.sample_curvature(self.sqp._x(pt.y))
        return PartitionedBFGS.start(columns, blocks, self.sqp.scale, pt.g, pt.kinks)

    @property
    def curvature_started(self) -> bool:
        return self.colored or not self.bfgs.fresh

    def matrix(self, pt: _Point) -> np.ndarray:
        if self.colored and (self.age is None or self.age >= self.period or self._box_collapsed()):
            self.bfgs.B, self.bfgs.fresh, self.age = self.sqp._colored_hessian(pt, self.lam), False, 0
            self.updated = False
            self.radius_at_exact = self.sqp.radius
        return self.bfgs.B

    def _box_collapsed(self) -> bool:
        """Whether the box has shrunk ``BOX_COLLAPSE``-fold in the two or more iterations since
        ∇²L was last computed. The line searches then keep half and quarter steps, because the
        quasi-Newton updates have steered B's steps into kinks of f that the QP does not model
        (the contact QP (14)'s active sets). The humanoid's single support crawled with the box
        at 4e-4 from its 13th iteration to its 39th, where the next ∇²L came: from there it took
        full steps, and the box was back to 1.6 within 11 iterations. Recomputing ∇²L at the
        collapse takes it from 120 iterations to 104, at the same energy, still certified. On the
        other shipped tasks the box never collapses: nothing changes there."""
        if self.radius_at_exact is None or self.age < 2:
            return False
        return self.sqp.radius < self.radius_at_exact / BOX_COLLAPSE

    def restart(self, pt: _Point) -> None:
        """Forget the quasi-Newton updates: back to the problem's curvature (or the identity)."""
        self.bfgs = self._afresh(pt)
        self.colored, self.age, self.updated, self.inherited = False, None, False, False
        self.restarts += 1

    def refresh(self, pt: _Point) -> None:
        """Forget the quasi-Newton updates without counting a failure (to confirm a stationary
        point): the exact colored Hessian again, or B from the problem's curvature."""
        if self.colored:
            self.age = None
        else:
            self.bfgs = self._afresh(pt)
        self.updated = False

    restarts = 0
    updated = False  # B has quasi-Newton updates since it was last computed afresh
    inherited = False  # B is a colored Hessian's from the solve this one re-solves (certification)

    @property
    def to_confirm(self) -> bool:
        """Whether a verdict of stationarity under B must be taken again under B afresh: B has
        quasi-Newton updates, more than the one step taken from a colored Hessian of this solve
        (the humanoid's double support: a confirmation's Hessian, one short step, then another
        Hessian at a point where f agreed to 1e-7, 55 evaluations for the same verdict), and is not
        a colored Hessian inherited from the solve this one re-solves."""
        if not self.updated or self.inherited:
            return False
        return not (self.colored and self.age is not None and self.age <= 1)

    def accept(self, old: _Point, new: _Point, lam: dict[str, np.ndarray]) -> None:
        """Take the QP's multipliers (full-length per kind) and move to the new iterate."""
        self.lam = lam
        self.updated = True
        if self.age is not None:
            self.age += 1
        if isinstance(self.bfgs, PartitionedBFGS):
            parts = [self.bfgs.gradients(lam, q.g, q.C, q.H, q.D, q.kinks) for q in (old, new)]
            self.bfgs.update(new.y - old.y, *parts)
            return
        grad_old = self.sqp._lagrangian_gradient(old, lam)
        self.bfgs.update(new.y - old.y, self.sqp._lagrangian_gradient(new, lam) - grad_old)


def _full(size: int, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    out = np.zeros(size)
    out[rows] = values
    return out


def lagrangian_gradient(lam: dict[str, np.ndarray], g, C, H, D, kinks) -> np.ndarray:
    """∇f + Σ λ ∇(rows) from the Jacobians g (∇f), C, H, D (rows c, h, d) and the kink terms',
    in whichever columns they share, over the rows with a multiplier only (the working set's: a
    few of thousands). Kink terms the QP modelled exactly (rows ``lam["kink_rows"]``) count with
    their QP multiplier in place of φ': the Lagrangian of the model, without φ's jump."""
    grad = g + H.T @ lam["h"]
    rows = lam.get("kink_rows")
    if rows is not None and rows.size:
        grad = grad + kinks.jacobian[rows].T @ (lam["kink"] - kinks.slopes[rows])
    for name, jac in (("c", C), ("d", D)):
        if jac is None or not jac.size:
            continue
        rows = np.flatnonzero(lam[name])
        if rows.size:
            grad = grad + jac[rows].T @ lam[name][rows]
    return grad


def _convexify(H: np.ndarray) -> np.ndarray:
    """The QP needs B ≻ 0: eigenvalues replaced by their modulus, floored."""
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    w = np.abs(w)
    w = np.maximum(w, max(1e-8 * float(np.max(w, initial=0.0)), 1e-10))
    return (V * w) @ V.T


@dataclass
class _Point:
    """An iterate in scaled variables with what has been evaluated there."""

    y: np.ndarray
    d: np.ndarray
    D: np.ndarray | None
    f: float = np.nan
    g: np.ndarray | None = None
    c: np.ndarray | None = None
    C: np.ndarray | None = None
    h: np.ndarray | None = None
    H: np.ndarray | None = None
    kinks: object | None = None  # the criterion's kink terms (formulation.base.Kinks), ∇ in scaled variables

    @property
    def evaluated(self) -> bool:
        return self.c is not None


@dataclass
class SQPCore:
    """What both modes share; one instance per solve (``solve_sqp`` picks the mode)."""

    mode: ClassVar[str] = ""

    problem: object
    options: SQPOptions = field(default_factory=SQPOptions)
    warm_hessian: object | None = None  # B to start from (a previous solve's ``hessian``, scaled variables)

    def __post_init__(self):
        check_backend(self.options.qp_backend)
        p = self.problem
        self.scale = np.asarray(p.scale(), dtype=float)
        self.lower = np.asarray(p.lower) / self.scale
        self.upper = np.asarray(p.upper) / self.scale
        self.history: list[Iteration] = []
        self.accepted: list[np.ndarray] = []
        self.step_ends: dict[int, np.ndarray] = {}
        self.radius = self.options.trust_radius
        self.tol_c = self.options.inequality_tolerance
        self.last_delta: np.ndarray | None = None  # the last accepted step (sets the working set's reach)
        self.forced: set[tuple[str, int]] = set()
        self.hessian_model: _HessianModel | None = None  # step 3's (or the infeasible mode's): the result's B

    # --- evaluation in scaled variables -----------------------------------------------------
    def _x(self, y):
        return y * self.scale

    def _domain(self, y) -> _Point:
        d, D = self.problem.domain(self._x(y))
        return _Point(y, np.asarray(d), None if D is None else D * self.scale)

    def _evaluate(self, pt: _Point, jacobian: bool = True) -> _Point:
        """Robot functions at pt: values, and their Jacobians if asked (trial points need none)."""
        e = self.problem.evaluate(self._x(pt.y), jacobian=jacobian)
        pt.f, pt.c, pt.h = e.f, e.c, e.h
        if jacobian:
            pt.g, pt.C, pt.H = e.df * self.scale, e.dc * self.scale, e.dh * self.scale
            if e.kinks is not None and self.options.kinks:
                pt.kinks = replace(e.kinks, jacobian=e.kinks.jacobian * self.scale)
        return pt

    def _complete(self, pt: _Point) -> _Point:
        """Jacobians at an accepted trial point, evaluated there once."""
        return pt if pt.g is not None else self._evaluate(pt, jacobian=True)

    def _curvature(self, pt: _Point) -> np.ndarray | None:
        """The problem's PSD curvature estimate in scaled variables, regularized, if it has one."""
        if not hasattr(self.problem, "curvature"):
            return None
        H = self.problem.curvature(self._x(pt.y)) * np.outer(self.scale, self.scale)
        ridge = 1e-3 * max(float(np.max(np.diag(H))), 1e-12)
        return H + ridge * np.eye(pt.y.size)

    def _uses_colored_hessian(self) -> bool:
        mode = self.options.hessian
        offers = hasattr(self.problem, "sample_hessian") or hasattr(self.problem, "hessian_colors")
        return mode == "colored" or (mode == "auto" and offers)

    def _lagrangian_gradient(self, pt: _Point, lam: dict[str, np.ndarray]) -> np.ndarray:
        """∇L at pt (``lagrangian_gradient``)."""
        return lagrangian_gradient(lam, pt.g, pt.C, pt.H, pt.D, pt.kinks)

    def _colored_hessian(self, pt: _Point, lam: dict[str, np.ndarray], step: float = 1e-6) -> np.ndarray:
        """∇²L by forward differences of ∇L (``hessian = "colored"``): from the samples' own states
        where the problem offers it (``_sample_hessian``), else one evaluation per column group
        (colors).

        Perturbed points are checked against the domain (23) first and mirrored if they leave it,
        so no robot function is evaluated outside it.
        """
        if hasattr(self.problem, "sample_hessian"):
            return self._sample_hessian(pt, lam, step)
        colors, near = self.problem.hessian_colors()
        base = self._lagrangian_gradient(pt, lam)
        n = pt.y.size
        H = np.zeros((n, n))
        known = np.zeros((n, n), dtype=bool)
        for color in np.unique(colors):
            members = np.nonzero(colors == color)[0]
            trial = self._difference_point(pt, members, step)
            if trial is None:
                continue  # a zero block (ridge later)
            diff = self._lagrangian_gradient(trial, lam) - base
            moved = trial.y - pt.y
            hits = near[:, members]  # (n, |members|): which member a row's entry belongs to
            single = hits.sum(axis=1) == 1
            rows = np.nonzero(single)[0]
            cols = members[np.argmax(hits[rows], axis=1)]
            keep = moved[cols] != 0.0  # a member a bound held has no column from this difference
            rows, cols = rows[keep], cols[keep]
            H[rows, cols] = diff[rows] / moved[cols]
            known[rows, cols] = True
        fill = ~known & known.T
        H[fill] = H.T[fill]
        return _convexify(H)

    def _sample_hessian(self, pt: _Point, lam: dict[str, np.ndarray], step: float) -> np.ndarray:
        """∇²L from the problem's per-sample second derivatives (``sample_hessian``), and the
        columns it leaves to the solver (t_f, which moves every sample) by forward differences of
        ∇L, each a group of its own as in ``_colored_hessian``."""
        H, rest = self.problem.sample_hessian(self._x(pt.y), partial(lagrangian_gradient, lam))
        H = H * np.outer(self.scale, self.scale)
        base = self._lagrangian_gradient(pt, lam)
        for i in rest:
            trial = self._difference_point(pt, np.array([i]), step)
            if trial is not None:  # else a zero column (ridge later)
                column = (self._lagrangian_gradient(trial, lam) - base) / (trial.y[i] - pt.y[i])
                H[:, i] = H[i, :] = column
        return _convexify(H)

    def _difference_point(self, pt: _Point, members: np.ndarray, step: float) -> _Point | None:
        """pt with its ``members`` moved by +step, evaluated with Jacobians; by -step where that
        leaves the domain (23) or the bounds hold them; None where both sides do."""
        for sign in (1.0, -1.0):
            y = pt.y.copy()
            y[members] = np.clip(y[members] + sign * step, self.lower[members], self.upper[members])
            if not np.any(y[members] != pt.y[members]):
                continue  # held by the bounds on this side
            trial = self._domain(y)
            if np.max(trial.d, initial=-1.0) <= self.tol_c:
                return self._evaluate(trial)
        return None

    @staticmethod
    def _violation(pt: _Point) -> float:
        parts = [np.max(pt.d, initial=0.0)]
        if pt.evaluated:
            parts += [np.max(pt.c, initial=0.0), np.max(np.abs(pt.h), initial=0.0)]
        return float(max(max(parts), 0.0))

    def _rows(self, name: str, values: np.ndarray, jac: np.ndarray, floor: float = 0.0) -> np.ndarray:
        """Working set: rows within ``near`` of ``floor``, rows that a step like the last one,
        ``reach`` times over, would bring to ``floor``, and rows that blocked a trial of this
        iteration. Before the first step, rows within ``first`` of ``floor``."""
        opts = self.options
        if self.last_delta is None:
            rows = values >= floor - opts.working_set_first
        else:
            change = np.abs(jac @ self.last_delta)
            rows = (values >= floor - opts.working_set_near) | (values + opts.working_set_reach * change >= floor)
        for kind, i in self.forced:
            if kind == name:
                rows[i] = True
        return np.nonzero(rows)[0]

    def _box(self, y):
        r = self.radius
        return np.maximum(self.lower - y, -r), np.minimum(self.upper - y, r)

    def _record(self, step, pt: _Point, objective, step_norm, alpha):
        it = Iteration(
            len(self.history) + 1,
            step,
            float(objective),
            self._violation(pt),
            float(step_norm),
            float(alpha),
            self.problem.counters.evaluations,
        )
        self.history.append(it)
        self.accepted.append(self._x(pt.y))
        self.forced.clear()  # rows that blocked this iteration's trials need not stay in later QPs
        self.last_delta = pt.y - self._last_y
        self._last_y = pt.y
        if self.options.callback is not None:
            self.options.callback(it)

    def _trust_bound(self, y, delta) -> bool:
        """Whether the step is held by the box ‖δ‖∞ ≤ radius rather than by the bounds or the model."""
        r = self.radius
        held_low = (delta <= -0.99 * r) & (self.lower - y < -r)
        held_high = (delta >= 0.99 * r) & (self.upper - y > r)
        return bool(np.any(held_low | held_high))

    def _adapt_radius(self, alpha: float, step_norm: float) -> None:
        """The box ‖δ‖∞ ≤ radius is a safeguard, not the step control (the line search is)."""
        if alpha == 1.0 and step_norm >= 0.9 * self.radius:
            self.radius = min(2.0 * self.radius, 1e4)
        elif alpha <= 0.25:
            self.radius = max(0.5 * self.radius, 2.0 * alpha * step_norm, 1e-6)

    # --- driver -----------------------------------------------------------------------------
    def solve(self, start: _Point, started: float) -> SolverResult:
        """Solve from the start point ``solve_sqp`` probed (at perf_counter time ``started``)."""
        p = self.problem
        self._last_y = start.y
        status, message, pt = self._run(start)
        c = p.counters
        objective = pt.f if pt.evaluated else float(np.max(pt.d, initial=np.nan))
        return SolverResult(
            x=self._x(pt.y),
            status=status,
            message=message,
            solver=f"sqp-{self.mode}",
            iterations=len(self.history),
            evaluations=c.evaluations,
            domain_evaluations=c.domain_evaluations,
            out_of_domain=c.out_of_domain,
            seconds=time.perf_counter() - started,
            objective=float(objective),
            violation=self._violation(pt),
            history=self.history,
            step_ends=self.step_ends,
            accepted=self.accepted,
            hessian=None if self.hessian_model is None else self._result_hessian(),
        )

    def _result_hessian(self):
        """B for a re-solve to start from: the matrix, or a copy of the partitioned one."""
        bfgs = self.hessian_model.bfgs
        return bfgs.copy() if isinstance(bfgs, PartitionedBFGS) else bfgs.B

    def _run(self, pt: _Point) -> tuple[str, str, _Point]:
        raise NotImplementedError

    def _out_of_iterations(self) -> bool:
        return len(self.history) >= self.options.max_iterations


def solve_sqp(
    problem, options: SQPOptions | None = None, x0: np.ndarray | None = None, hessian: object | None = None
) -> SolverResult:
    """Our SQP on a problem: feasible mode unless ``options.mode`` says otherwise or, in "auto",
    the problem has no domain rows and has equalities (probed at the start point); from B =
    ``hessian`` (a previous result's) where given."""
    from mjtraj.solver.feasible import FeasibleSQP
    from mjtraj.solver.infeasible import InfeasibleStartSQP

    started = time.perf_counter()
    options = options or SQPOptions()
    solver = FeasibleSQP(problem, options, hessian)
    x0 = problem.initial_guess() if x0 is None else np.asarray(x0, dtype=float)
    pt = solver._domain(x0 / solver.scale)
    mode = options.mode
    if mode == "auto":
        mode = "feasible"
        if pt.d.size == 0:
            pt = solver._evaluate(_Point(pt.y, pt.d, pt.D))
            mode = "infeasible" if pt.h.size else "feasible"
    if mode != "feasible":
        solver = InfeasibleStartSQP(problem, options, hessian)
        if not pt.evaluated:
            pt = solver._evaluate(pt)
    return solver.solve(start=pt, started=started)
