"""The infeasible-start SQP, for problems with equalities (the full formulation).

min ∇fᵀδ + ½ δᵀBδ  s.t.  h + Hδ = 0, c + Cδ ≤ 0 (elastic if inconsistent), Armijo on the l1
merit f + ν(‖h‖₁ + Σ max(c, 0)), one second-order correction against the Maratos effect.
"""

from __future__ import annotations

import numpy as np

from mjtraj.solver.qp import QPSolution, solve_qp
from mjtraj.solver.result import STATUSES
from mjtraj.solver.sqp import SQPCore, _full, _HessianModel, _Point


class InfeasibleStartSQP(SQPCore):
    """SQP on the l1 merit f + ν(‖h‖₁ + Σ max(c, 0)) from any start point."""

    mode = "infeasible"

    def _run(self, pt: _Point):
        return self._infeasible_start(pt)

    def _infeasible_start(self, pt: _Point):
        opts = self.options
        hessian = self.hessian_model = _HessianModel(self, pt)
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
