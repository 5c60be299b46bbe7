"""Our SQP: feasible three-step mode for the reduced problem (24), l1-merit mode for the full one.

Feasible mode, the paper's procedure (end of II-D):
  1. minimize max d(p), the existence constraints (23), until they hold: only d is evaluated;
  2. minimize max c(p), the inequalities (2), (3), (4), keeping d ≤ 0 at every trial point;
  3. minimize f(p) keeping d ≤ 0 and c ≤ 0 at every accepted iterate.
Every trial point is checked against d before any robot function is evaluated, so the robot is
never evaluated where its inverse geometric model does not exist. Steps 1-2 solve the minimax
QP  min t + ½ δᵀBδ  s.t.  c + Cδ ≤ t,  d + Dδ ≤ 0;  step 3 the QP  min ∇fᵀδ + ½ δᵀBδ  s.t.
c + Cδ ≤ -η. The margins η start at zero and are raised, constraint by constraint, by the
linearization error seen at a rejected trial (a second-order correction), so that steps along
active convex constraints stay feasible.

Infeasible-start mode (problems with equalities, e.g. the full formulation): the QP
min ∇fᵀδ + ½ δᵀBδ  s.t.  h + Hδ = 0, c + Cδ ≤ 0 (elastic if inconsistent), Armijo on the l1
merit f + ν(‖h‖₁ + Σ max(c, 0)), one second-order correction against the Maratos effect.

B approximates the Lagrangian's Hessian in scaled variables x / scale: for problems with knot
structure, the colored finite-difference Hessian (3·(parameters per knot) + 1 gradient
evaluations for any N), refreshed every ``hessian_refresh`` iterations and damped-BFGS-updated in
between; otherwise damped BFGS from the problem's Gauss-Newton curvature. After a failed QP or
line search, B restarts from that curvature (``max_restarts``); a QP piqp fails on is retried with
B + μI. The working set holds the rows near active, the rows a step like the last would
activate, and the rows that blocked a trial of the current iteration. Line-search trials are
evaluated without Jacobians; an accepted point gets them once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mjtraj.solver.qp import QPSolution, check_backend, solve_qp
from mjtraj.solver.result import STATUSES, Iteration, SolverResult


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
    hessian: str = "auto"  # "colored", "bfgs", or "auto" (colored if the problem has colors, else bfgs)
    hessian_refresh: int = 10  # with a colored Hessian: recomputed every this many iterations, BFGS between
    mode: str = "auto"  # "feasible", "infeasible" or "auto" (feasible unless there are equalities)
    callback: Callable[[Iteration], None] | None = None


class _BFGS:
    """Damped BFGS (Powell) on the Lagrangian; identity-scaled at the first update unless started
    from a curvature matrix the problem provides."""

    def __init__(self, n: int, start: np.ndarray | None = None):
        self.B = np.eye(n) if start is None else start
        self.fresh = start is None

    def update(self, s: np.ndarray, r: np.ndarray) -> None:
        sr = float(s @ r)
        if self.fresh and sr > 1e-16:
            self.B = np.eye(s.size) * max(float(r @ r) / sr, 1e-8)
            self.fresh = False
        Bs = self.B @ s
        sBs = float(s @ Bs)
        if sBs <= 1e-300:
            return
        if sr < 0.2 * sBs:
            theta = 0.8 * sBs / (sBs - sr)
            r = theta * r + (1 - theta) * Bs
            sr = float(s @ r)
        self.B += np.outer(r, r) / sr - np.outer(Bs, Bs) / sBs
        self.B = 0.5 * (self.B + self.B.T)


class _HessianModel:
    """B for the QP: the colored finite-difference ∇²L, refreshed every ``hessian_refresh``
    iterations and BFGS-updated in between; or plain BFGS where the problem has no colors."""

    def __init__(self, sqp: SQP, pt: _Point):
        self.sqp = sqp
        self.colored = sqp._uses_colored_hessian()
        self.bfgs = _BFGS(pt.y.size, None if self.colored else sqp._curvature(pt))
        self.lam = {"d": np.zeros(pt.d.size), "c": np.zeros(pt.c.size), "h": np.zeros(pt.h.size)}
        self.age = None  # iterations since the last exact Hessian

    @property
    def curvature_started(self) -> bool:
        return self.colored or not self.bfgs.fresh

    def matrix(self, pt: _Point) -> np.ndarray:
        if self.colored and (self.age is None or self.age >= self.sqp.options.hessian_refresh):
            self.bfgs.B, self.bfgs.fresh, self.age = self.sqp._colored_hessian(pt, self.lam), False, 0
            self.updated = False
        return self.bfgs.B

    def restart(self, pt: _Point) -> None:
        """Forget the quasi-Newton updates: back to the problem's curvature (or the identity)."""
        self.bfgs = _BFGS(pt.y.size, self.sqp._curvature(pt))
        self.colored, self.age, self.updated = False, None, False
        self.restarts += 1

    def refresh(self, pt: _Point) -> None:
        """Forget the quasi-Newton updates without counting a failure (to confirm a stationary
        point): the exact colored Hessian again, or B from the problem's curvature."""
        if self.colored:
            self.age = None
        else:
            self.bfgs = _BFGS(pt.y.size, self.sqp._curvature(pt))
        self.updated = False

    restarts = 0
    updated = False  # B has quasi-Newton updates since it was last computed afresh

    def accept(self, old: _Point, new: _Point, lam: dict[str, np.ndarray]) -> None:
        """Take the QP's multipliers (full-length per kind) and move to the new iterate."""
        self.lam = lam
        self.updated = True
        if self.age is not None:
            self.age += 1
        grad_old = self.sqp._lagrangian_gradient(old, lam)
        self.bfgs.update(new.y - old.y, self.sqp._lagrangian_gradient(new, lam) - grad_old)


def _full(size: int, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    out = np.zeros(size)
    out[rows] = values
    return out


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

    @property
    def evaluated(self) -> bool:
        return self.c is not None


@dataclass
class SQP:
    """The solver; one instance per solve."""

    problem: object
    options: SQPOptions = field(default_factory=SQPOptions)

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
        return mode == "colored" or (mode == "auto" and hasattr(self.problem, "hessian_colors"))

    def _lagrangian_gradient(self, pt: _Point, lam: dict[str, np.ndarray]) -> np.ndarray:
        grad = pt.g + pt.C.T @ lam["c"] + pt.H.T @ lam["h"]
        if pt.D is not None and pt.D.size:
            grad = grad + pt.D.T @ lam["d"]
        return grad

    def _colored_hessian(self, pt: _Point, lam: dict[str, np.ndarray], step: float = 1e-6) -> np.ndarray:
        """∇²L by forward differences of ∇L, one evaluation per column group (colors).

        Perturbed points are checked against the domain (23) first and mirrored if they leave it,
        so no robot function is evaluated outside it.
        """
        colors, near = self.problem.hessian_colors()
        base = self._lagrangian_gradient(pt, lam)
        n = pt.y.size
        H = np.zeros((n, n))
        known = np.zeros((n, n), dtype=bool)
        for color in np.unique(colors):
            members = np.nonzero(colors == color)[0]
            for sign in (1.0, -1.0):
                e = np.zeros(n)
                e[members] = sign * step
                y = np.clip(pt.y + e, self.lower, self.upper)
                trial = self._domain(y)
                if np.max(trial.d, initial=-1.0) <= self.tol_c:
                    break
            else:
                continue  # both sides leave the domain: this group keeps a zero block (ridge later)
            self._evaluate(trial)
            diff = (self._lagrangian_gradient(trial, lam) - base) / (y - pt.y)[members].mean()
            hits = near[:, members]  # (n, |members|): which member a row's entry belongs to
            single = hits.sum(axis=1) == 1
            rows = np.nonzero(single)[0]
            cols = members[np.argmax(hits[rows], axis=1)]
            H[rows, cols] = diff[rows]
            known[rows, cols] = True
        fill = ~known & known.T
        H[fill] = H.T[fill]
        return _convexify(H)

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

    def _stationary_without_box(self, B, pt: _Point, dr, cr, kappa) -> bool:
        """The convergence test again with a box 100x wider: the QP's own step, not the box's."""
        radius = self.radius
        self.radius = radius * 100.0
        try:
            sol = self._tilted_qp(B, pt, dr, cr, kappa, radius)
        finally:
            self.radius = radius
        if sol is None:
            return False
        return -float(pt.g @ sol.x) <= self.options.tolerance * (1.0 + abs(pt.f))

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
    def solve(self, x0: np.ndarray | None = None) -> SolverResult:
        start = time.perf_counter()
        p = self.problem
        x0 = p.initial_guess() if x0 is None else np.asarray(x0, dtype=float)
        pt = self._domain(x0 / self.scale)
        self._last_y = pt.y
        mode = self.options.mode
        if mode == "auto":
            mode = "feasible"
            if pt.d.size == 0:
                probe = self._evaluate(_Point(pt.y, pt.d, pt.D))
                mode = "infeasible" if probe.h.size else "feasible"
                pt = probe
        if mode == "feasible":
            status, message, pt = self._feasible(pt)
        else:
            if not pt.evaluated:
                pt = self._evaluate(pt)
            status, message, pt = self._infeasible_start(pt)
        c = p.counters
        objective = pt.f if pt.evaluated else float(np.max(pt.d, initial=np.nan))
        return SolverResult(
            x=self._x(pt.y),
            status=status,
            message=message,
            solver=f"sqp-{mode}",
            iterations=len(self.history),
            evaluations=c.evaluations,
            domain_evaluations=c.domain_evaluations,
            out_of_domain=c.out_of_domain,
            seconds=time.perf_counter() - start,
            objective=float(objective),
            violation=self._violation(pt),
            history=self.history,
            step_ends=self.step_ends,
            accepted=self.accepted,
        )

    def _out_of_iterations(self) -> bool:
        return len(self.history) >= self.options.max_iterations

    # --- feasible mode -------------------------------------------------------------------------
    def _feasible(self, pt: _Point):
        if np.max(pt.d, initial=-1.0) > self.tol_c:
            ok, message, pt = self._minimax(pt, step=1)
            if not ok:
                return message, STATUSES.get(message, message), pt
        self.step_ends[1] = self._x(pt.y)
        if not pt.evaluated:
            pt = self._evaluate(pt)
        if np.max(pt.c, initial=-1.0) > self.tol_c:
            ok, message, pt = self._minimax(pt, step=2)
            if not ok:
                return message, STATUSES.get(message, message), pt
        self.step_ends[2] = self._x(pt.y)
        status, pt = self._descend(pt)
        self.step_ends[3] = self._x(pt.y)
        return status, STATUSES[status], pt

    def _trial_step12(self, y, step: int) -> tuple[_Point | None, np.ndarray]:
        """Trial point for step 1 or 2; None if it breaks a kept constraint (then which rows)."""
        trial = self._domain(y)
        if step == 1:
            return trial, trial.d
        bad = np.nonzero(trial.d > self.tol_c)[0]
        if bad.size:
            return None, bad
        self._evaluate(trial, jacobian=False)
        return trial, trial.c

    def _minimax(self, pt: _Point, step: int):
        """Steps 1 and 2: drive the maximum of the targets (d, then c) to ≤ 0."""
        opts = self.options
        bfgs = _BFGS(pt.y.size)
        target_name = "d" if step == 1 else "c"
        while True:
            T, TJ = (pt.d, pt.D) if step == 1 else (pt.c, pt.C)
            phi = float(np.max(T))
            if phi <= self.tol_c:
                return True, "", pt
            if self._out_of_iterations():
                return False, "iteration_limit", pt
            tr = self._rows(target_name, T, TJ, min(phi, 0.0))
            G = [np.hstack([TJ[tr], -np.ones((tr.size, 1))])]
            hh = [-T[tr]]
            kr = np.zeros(0, dtype=int)
            if step == 2:
                kr = self._rows("d", pt.d, pt.D)
                G.append(np.hstack([pt.D[kr], np.zeros((kr.size, 1))]))
                hh.append(-pt.d[kr])
            n = pt.y.size
            P = np.zeros((n + 1, n + 1))
            P[:n, :n] = bfgs.B
            q = np.zeros(n + 1)
            q[-1] = 1.0
            lo, hi = self._box(pt.y)
            sol = solve_qp(
                P,
                q,
                np.vstack(G),
                np.concatenate(hh),
                lb=np.append(lo, -np.inf),
                ub=np.append(hi, np.inf),
                backend=opts.qp_backend,
            )
            if not sol.found:
                return False, "qp_failed", pt
            delta, t_model = sol.x[:n], sol.x[n]
            predicted = phi - t_model
            # a local minimum of the maximum above 0; a tiny predicted decrease is no verdict when the
            # model reaches feasibility (t ≤ 0), as near a feasible point whose max is only a few 1e-9
            stalled = predicted <= opts.tolerance * (1.0 + abs(phi)) or np.max(np.abs(delta)) <= opts.step_tolerance
            if stalled and t_model > self.tol_c:
                return False, "infeasible", pt
            alpha, trial = 1.0, None
            for _ in range(opts.max_backtracks):
                cand, values = self._trial_step12(pt.y + alpha * delta, step)
                if cand is None:
                    self.forced.update(("d", int(i)) for i in values)
                elif np.max(values) <= phi - opts.armijo * alpha * predicted:
                    trial = cand
                    break
                alpha *= 0.5
            if trial is None:
                return False, "line_search_failed", pt
            if step == 2:
                self._complete(trial)
            lam = sol.z[: tr.size]
            grad_old = TJ[tr].T @ lam
            TJn = trial.D if step == 1 else trial.C
            grad_new = TJn[tr].T @ lam
            if step == 2 and kr.size:
                mu = sol.z[tr.size :]
                grad_old += pt.D[kr].T @ mu
                grad_new += trial.D[kr].T @ mu
            bfgs.update(trial.y - pt.y, grad_new - grad_old)
            norm = alpha * np.max(np.abs(delta))
            self._adapt_radius(alpha, np.max(np.abs(delta)))
            pt = trial
            self._record(step, pt, float(np.max(trial.d if step == 1 else trial.c)), norm, alpha)

    def _descend(self, pt: _Point) -> tuple[str, _Point]:
        """Step 3: feasible descent on f keeping every inequality (domain d and c) ≤ 0."""
        opts = self.options
        hessian = _HessianModel(self, pt)
        kappa = {"d": np.zeros(pt.d.size), "c": np.zeros(pt.c.size)}  # curvature per row, per ‖δ‖∞²
        expected = self.radius  # expected step length, sets the margins η = κ expected²
        confirming = False  # pt passed the test under a BFGS B, and is being tried with B afresh
        while True:
            if self._out_of_iterations():
                return "iteration_limit", pt
            found, failure, boxed, confirm = None, None, False, False
            B = hessian.matrix(pt)
            for attempt in range(opts.max_corrections + 1):
                dr = self._rows("d", pt.d, pt.D)
                cr = self._rows("c", pt.c, pt.C)
                sol = self._tilted_qp(B, pt, dr, cr, kappa, expected)
                if sol is None:
                    failure = "qp_failed"
                    break
                delta = sol.x
                slope = float(pt.g @ delta)
                norm = float(np.max(np.abs(delta)))
                if -slope <= opts.tolerance * (1.0 + abs(pt.f)) or norm <= opts.step_tolerance:
                    if not self._trust_bound(pt.y, delta) or self._stationary_without_box(B, pt, dr, cr, kappa):
                        if hessian.updated:
                            # a quasi-Newton B can make a point look stationary that is not (the
                            # planar walk stopped at 85.6 J, 11 % above the 76.8 J it then reached):
                            # the verdict is taken again with B computed afresh
                            hessian.refresh(pt)
                            confirm = confirming = True
                            break
                        return "converged", pt
                    # small only because the box is small (shrunk after failures): no verdict
                    failure, boxed = "line_search_failed", True
                    break
                may_correct = attempt < opts.max_corrections
                found, blocked = self._line_search_feasible(pt, delta, slope, kappa, may_correct)
                if found is not None or not blocked:
                    break
                expected = norm  # blocked by curvature: retry with the margins just learnt
            if confirm:
                continue
            if found is None:
                failure = failure or "line_search_failed"
                if hessian.restarts < opts.max_restarts:
                    # a spoilt quasi-Newton matrix is the usual cause: start afresh; where QP (14)'s
                    # value has a kink (its active set changes), only a shorter step gets past it
                    hessian.restart(pt)
                    self.radius *= 4.0 if boxed else 0.25
                    continue
                if confirming and failure == "line_search_failed":
                    return "converged", pt  # no descent from it under B afresh either: it stands
                return failure, pt
            alpha, trial = found
            confirming = False
            hessian.restarts = 0  # the budget is for failures in a row
            self._complete(trial)
            lam = {
                "d": _full(pt.d.size, dr, sol.z[: dr.size]),
                "c": _full(pt.c.size, cr, sol.z[dr.size :]),
                "h": np.zeros(pt.h.size),
            }
            hessian.accept(pt, trial, lam)
            self._adapt_radius(alpha, norm)
            expected = min(self.radius, alpha * norm)
            for k in kappa.values():
                k *= 0.5  # curvature is local: let old estimates fade
            pt = trial
            self._record(3, pt, pt.f, alpha * norm, alpha)

    def _tilted_qp(self, B, pt: _Point, dr, cr, kappa, expected) -> QPSolution | None:
        """min gᵀδ + ½δᵀBδ s.t. d + Dδ ≤ -η_d, c + Cδ ≤ -η_c, box.

        The margins η are relaxed (to zero at the end) until the QP is consistent and its step
        descends, so they never hide a descent direction nor fake a stationary point.
        """
        G = np.vstack([pt.D[dr], pt.C[cr]])
        margin = np.concatenate([kappa["d"][dr], kappa["c"][cr]]) * expected**2
        base = np.concatenate([-pt.d[dr], -pt.c[cr]])
        lo, hi = self._box(pt.y)
        while True:
            sol = solve_qp(B, pt.g, G, base - margin, lb=lo, ub=hi, backend=self.options.qp_backend)
            if not margin.any():
                return sol if sol.found else self._regularized_qp(B, pt.g, G, base, lo, hi)
            if sol.found and float(pt.g @ sol.x) < 0.0:
                return sol
            margin *= 0.25
            if np.max(margin) < 1e-14:
                margin[:] = 0.0

    def _regularized_qp(self, B, g, G, h, lo, hi) -> QPSolution | None:
        """The QP again with B + μI, μ growing: an ill-conditioned B (cond ~1e13 seen) stalls piqp."""
        mu = 1e-8 * max(float(np.trace(B)) / B.shape[0], 1e-12)
        for _ in range(4):
            sol = solve_qp(B + mu * np.eye(B.shape[0]), g, G, h, lb=lo, ub=hi, backend=self.options.qp_backend)
            if sol.found:
                return sol
            mu *= 100.0
        return None

    def _line_search_feasible(self, pt: _Point, delta, slope, kappa, may_correct: bool):
        """Backtrack until feasible and Armijo, learning the curvature of the rows that block.

        Returns ((alpha, point), False) on success; (None, True) when the full step broke a
        constraint and ``may_correct`` (retry the QP with the margins learnt); (None, False) when
        backtracking found nothing.
        """
        opts = self.options
        norm2 = float(np.max(np.abs(delta))) ** 2
        alpha = 1.0
        for _ in range(opts.max_backtracks):
            trial = self._domain(pt.y + alpha * delta)
            values, base, jac, name = trial.d, pt.d, pt.D, "d"
            if np.max(values, initial=-1.0) <= self.tol_c:
                self._evaluate(trial, jacobian=False)
                values, base, jac, name = trial.c, pt.c, pt.C, "c"
            bad = np.nonzero(values > self.tol_c)[0]
            if bad.size:
                err = values[bad] - base[bad] - alpha * (jac[bad] @ delta)
                kappa[name][bad] = np.maximum(kappa[name][bad], np.maximum(err, 0.0) / (alpha**2 * norm2))
                self.forced.update((name, int(i)) for i in bad)
                if alpha == 1.0 and may_correct:
                    return None, True
                alpha *= 0.5
                continue
            if trial.f <= pt.f + opts.armijo * alpha * slope:
                return (alpha, trial), False
            alpha *= 0.5
        return None, False

    # --- infeasible-start mode -----------------------------------------------------------------
    def _infeasible_start(self, pt: _Point):
        opts = self.options
        hessian = _HessianModel(self, pt)
        if hessian.curvature_started:
            self.radius = np.inf  # a curvature-based B makes the first steps sane: no box needed
        nu = 1.0

        def viol1(q: _Point) -> float:
            return float(np.abs(q.h).sum() + np.maximum(q.c, 0.0).sum())

        def merit(q: _Point) -> float:
            return q.f + nu * viol1(q)

        while True:
            if self._out_of_iterations():
                return "iteration_limit", STATUSES["iteration_limit"], pt
            cr = self._rows("c", pt.c, pt.C)
            B = hessian.matrix(pt)
            sol = self._equality_qp(B, pt, cr, pt.h, pt.c)
            if sol is None:
                return "qp_failed", STATUSES["qp_failed"], pt
            delta = sol.x[: pt.y.size]
            multipliers = np.concatenate([np.abs(sol.y), sol.z])
            if multipliers.size:
                nu = max(nu, 1.5 * float(np.max(multipliers)) + 1e-6)
            slope = float(pt.g @ delta)
            feasible = max(np.max(np.abs(pt.h), initial=0.0), np.max(pt.c, initial=0.0)) <= opts.feasibility_tolerance
            small = abs(slope) <= opts.tolerance * (1.0 + abs(pt.f)) or np.max(np.abs(delta)) <= opts.step_tolerance
            if feasible and small:
                return "converged", STATUSES["converged"], pt
            direction = slope - nu * viol1(pt)
            if direction >= 0 and np.max(np.abs(delta)) <= opts.step_tolerance:
                status = "infeasible" if not feasible else "converged"
                return status, STATUSES[status], pt
            m0 = merit(pt)
            trial, alpha = None, 1.0
            full = self._evaluate(self._domain(pt.y + delta), jacobian=False)
            if merit(full) <= m0 + opts.armijo * direction:
                trial = full
            else:  # second-order correction, then backtracking on the plain step
                soc = self._equality_qp(B, pt, cr, full.h - pt.H @ delta, full.c[cr] - pt.C[cr] @ delta, shifted=True)
                if soc is not None:
                    cand = self._evaluate(self._domain(pt.y + soc.x[: pt.y.size]), jacobian=False)
                    if merit(cand) <= m0 + opts.armijo * direction:
                        trial, delta = cand, soc.x[: pt.y.size]
                alpha = 0.5
                while trial is None and alpha > 2.0**-opts.max_backtracks:
                    cand = self._evaluate(self._domain(pt.y + alpha * delta), jacobian=False)
                    if merit(cand) <= m0 + opts.armijo * alpha * direction:
                        trial = cand
                        break
                    alpha *= 0.5
            if trial is None:
                return "line_search_failed", STATUSES["line_search_failed"], pt
            self._complete(trial)
            lam = {"d": np.zeros(pt.d.size), "c": _full(pt.c.size, cr, sol.z[: cr.size]), "h": sol.y}
            hessian.accept(pt, trial, lam)
            norm = alpha * np.max(np.abs(delta))
            self._adapt_radius(alpha, np.max(np.abs(delta)))
            pt = trial
            self._record(0, pt, pt.f, norm, alpha)

    def _equality_qp(self, B, pt: _Point, cr, h_const, c_const, shifted: bool = False) -> QPSolution | None:
        """min gᵀδ + ½δᵀBδ s.t. h + Hδ = 0, c + Cδ ≤ 0 on rows cr; elastic (ℓ∞ slack) if inconsistent."""
        c_rows = c_const if shifted else c_const[cr]
        lo, hi = self._box(pt.y)
        sol = solve_qp(B, pt.g, pt.C[cr], -c_rows, pt.H, -h_const, lo, hi, backend=self.options.qp_backend)
        mu = 1e-8 * max(float(np.trace(B)) / B.shape[0], 1e-12)
        for _ in range(3):  # an ill-conditioned B stalls piqp: B + μI, μ growing
            if sol.found:
                return sol
            B = B + mu * np.eye(B.shape[0])
            mu *= 100.0
            sol = solve_qp(B, pt.g, pt.C[cr], -c_rows, pt.H, -h_const, lo, hi, backend=self.options.qp_backend)
        if sol.found:
            return sol
        n, m = pt.y.size, h_const.size
        P = np.zeros((n + 1, n + 1))
        P[:n, :n] = B
        q = np.append(pt.g, 1e3 * (1.0 + np.max(np.abs(pt.g))))
        G = np.vstack(
            [
                np.hstack([pt.H, -np.ones((m, 1))]),
                np.hstack([-pt.H, -np.ones((m, 1))]),
                np.hstack([pt.C[cr], -np.ones((cr.size, 1))]),
            ]
        )
        hh = np.concatenate([-h_const, h_const, -c_rows])
        sol = solve_qp(P, q, G, hh, lb=np.append(lo, 0.0), ub=np.append(hi, np.inf), backend=self.options.qp_backend)
        if not sol.found:
            return None
        z = sol.z
        return QPSolution(True, sol.x, z[2 * m :], z[:m] - z[m : 2 * m])
