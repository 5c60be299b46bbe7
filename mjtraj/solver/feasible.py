"""The feasible SQP: the paper's procedure (end of II-D) for the reduced problem (24).

  1. minimize max d(p), the existence constraints (23), until they hold: only d is evaluated;
  2. minimize max c(p), the inequalities (2), (3), (4), keeping d ≤ 0 at every trial point;
  3. minimize f(p) keeping d ≤ 0 and c ≤ 0 at every accepted iterate.
Every trial point is checked against d before any robot function is evaluated, so the robot is
never evaluated where its inverse geometric model does not exist. Steps 1-2 solve the minimax
QP  min t + ½ δᵀBδ  s.t.  c + Cδ ≤ t,  d + Dδ ≤ 0;  step 3 the QP  min ∇fᵀδ + ½ δᵀBδ  s.t.
c + Cδ ≤ -η. The margins η start at zero and are raised, constraint by constraint, by the
linearization error seen at a rejected trial (a second-order correction), so that steps along
active convex constraints stay feasible.
"""

from __future__ import annotations

import numpy as np

from mjtraj.solver.qp import QPSolution, solve_qp
from mjtraj.solver.result import STATUSES
from mjtraj.solver.sqp import _BFGS, SQPCore, _full, _HessianModel, _Point


class FeasibleSQP(SQPCore):
    """Steps 1-3 of the module docstring; every accepted iterate keeps d ≤ 0 and, from step 3, c ≤ 0."""

    mode = "feasible"

    def _run(self, pt: _Point):
        return self._feasible(pt)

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
