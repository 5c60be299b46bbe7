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

Where the problem exposes its criterion's kink terms (f = Σ_k max(e_k, 0) + a smooth rest: the
energy (28), one term per joint and sample), step 3's QP takes the terms a step may carry across 0
exactly, with one variable each: min (∇f - Σ φ'_k ∇e_k)ᵀδ + Σ s_k + ½δᵀBδ s.t. s_k ≥ e_k + ∇e_kᵀδ,
s_k ≥ 0 (a composite step). Linearizing the max instead, as a smooth f would be, predicts nothing
useful where a power changes sign along the step, and ~100 of 492 do per step on the humanoid.
B then models the Lagrangian of that QP: the kink terms count with their multipliers, not φ'.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from mjtraj.solver import interior_point
from mjtraj.solver.active_set import ActiveSetQP
from mjtraj.solver.qp import QPSolution, solve_qp
from mjtraj.solver.quasi_newton import DampedBFGS
from mjtraj.solver.result import STATUSES
from mjtraj.solver.sqp import SQPCore, _full, _HessianModel, _Point

# The active-set method's tries are worth it while more of them settle than break even against the
# solver that takes what they leave: below ``worth`` settling of late, every ``probe``-th time only.
# piqp: a try that does not settle costs a quarter of piqp's solve (the humanoid walk: 4.6 ms against
# 18 ms). The interior point: about what one that settles saves (~30 ms against ~40 ms on the
# humanoid's single support; 10 ms against 12 ms on the planar one, where 27 % settle and the
# failed tries took 0.55 s of 3.6 s, against 0.16 s with this gate, the same 37 iterations).
PIQP_GATE = {"worth": 0.25, "probe": 4}
INTERIOR_POINT_GATE = {"worth": 0.5, "probe": 16}


class FeasibleSQP(SQPCore):
    """Steps 1-3 of the module docstring; every accepted iterate keeps d ≤ 0 and, from step 3, c ≤ 0."""

    mode = "feasible"

    def __post_init__(self):
        super().__post_init__()
        # how often a line search kept the first trial point it evaluated, by whether its QP was a
        # correction (``_line_search_feasible``): a forgetting average
        self.kept_rate = {False: 0.5, True: 0.5}
        # whether the interior point takes every QP the active set leaves (enabled, and from its size)
        self.uses_interior_point = self.options.interior_point and self.scale.size >= interior_point.MIN_SIZE
        # step 3's QPs, warm-started from the last one's active set (gated as its fallback's: above).
        # Where the interior point takes every QP, their rate forgets slowly (each outcome weighs
        # 0.1): the 2-step planar walk (271 parameters) settles nearly all, and with weights of 0.2 a
        # burst of 3-4 failures shut the active set out for 90 of its 237 QPs (11.2 s against 7.4 s)
        if self.uses_interior_point:
            self.active_set = ActiveSetQP(**INTERIOR_POINT_GATE, memory=0.9)
        else:
            self.active_set = ActiveSetQP(**PIQP_GATE)

    _interior_last = None  # ((point, B, row keys, kink rows, box), iterate) of the last interior-point QP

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
        bfgs = DampedBFGS(pt.y.size)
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
                # t no lower than -φ: a step as far inside as the point is outside, not the deepest
                # the box allows (a certification re-solve, a few samples over by 1e-2, went from
                # 76.0 J to 81.8 J and converged 0.6 % above where it began)
                lb=np.append(lo, -phi),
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
        hessian = self.hessian_model = _HessianModel(self, pt)
        kappa = {"d": np.zeros(pt.d.size), "c": np.zeros(pt.c.size)}  # curvature per row, per ‖δ‖∞²
        expected = self.radius  # expected step length, sets the margins η = κ expected²
        confirming = False  # pt passed the test under a BFGS B, and is being tried with B afresh
        while True:
            if self._out_of_iterations():
                return "iteration_limit", pt
            found, failure, boxed, confirm = None, None, False, False
            B = hessian.matrix(pt)
            kr = self._kink_rows(pt)
            for attempt in range(opts.max_corrections + 1):
                dr = self._rows("d", pt.d, pt.D)
                cr = self._rows("c", pt.c, pt.C)
                sol = None
                if (self._uses_active_set(pt) or self.uses_interior_point) and pt.kinks is not None:
                    # every kink term modelled exactly costs the active-set method nothing where it
                    # settles (a term off or on its side is no row), the interior point one diagonal
                    # weight per term: the rounds below in one QP, the same step (the terms not
                    # modelled there stay on their side of 0 along it)
                    modelled = np.arange(pt.kinks.values.size)
                    sol = self._tilted_qp(B, pt, dr, cr, modelled, kappa, expected, fallback=False)
                if sol is None:
                    while True:  # kr grows each round: at most all the kink terms
                        sol = self._tilted_qp(B, pt, dr, cr, kr, kappa, expected)
                        more = self._crossed(pt, kr, sol)
                        if not more.size:
                            break
                        # kinks the step crosses, unmodelled: the QP again with them (a step, or a verdict
                        # of stationarity, from a model that misses them is wrong: seen at 1 % above the optimum)
                        kr = np.union1d(kr, more)
                    modelled = kr
                if sol is None:
                    failure = "qp_failed"
                    break
                delta = sol.x[: pt.y.size]
                slope = self._model_change(pt, modelled, delta)
                norm = float(np.max(np.abs(delta)))
                if -slope <= opts.tolerance * (1.0 + abs(pt.f)) or norm <= opts.step_tolerance:
                    if not self._trust_bound(pt.y, delta) or self._stationary_without_box(
                        B, pt, dr, cr, modelled, kappa
                    ):
                        if hessian.to_confirm:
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
                found, blocked = self._line_search_feasible(pt, delta, slope, kappa, may_correct, attempt > 0)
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
                "c": _full(pt.c.size, cr, sol.z[dr.size : dr.size + cr.size]),
                "h": np.zeros(pt.h.size),
                "kink_rows": modelled,
                "kink": sol.z[dr.size + cr.size :],
            }
            hessian.accept(pt, trial, lam)
            self._adapt_radius(alpha, norm)
            expected = min(self.radius, alpha * norm)
            for k in kappa.values():
                k *= 0.5  # curvature is local: let old estimates fade
            pt = trial
            self._record(3, pt, pt.f, alpha * norm, alpha)

    def _kink_rows(self, pt: _Point) -> np.ndarray:
        """Kink terms the QP models exactly, to begin with: those a step like the last one would
        take across 0 (before the first step: those a step to the box's corner could); the QP's
        own step adds those it crosses (``_crossed``)."""
        k = pt.kinks
        if k is None:
            return np.zeros(0, dtype=int)
        if self.last_delta is None:
            change = np.minimum(np.abs(k.jacobian).sum(axis=1) * self.radius, np.abs(k.values).max() * 0.1)
        else:
            change = np.abs(k.jacobian @ self.last_delta)
        return np.flatnonzero(np.abs(k.values) <= change)

    @staticmethod
    def _crossed(pt: _Point, kr: np.ndarray, sol: QPSolution | None) -> np.ndarray:
        """Kink terms outside kr whose linearization changes sign along the QP's step."""
        if sol is None or pt.kinks is None:
            return np.zeros(0, dtype=int)
        e = pt.kinks.values
        moved = e + pt.kinks.jacobian @ sol.x[: pt.y.size]
        crossed = (np.sign(moved) != np.sign(e)) & (np.abs(moved - e) > 0.0)
        crossed[kr] = False
        return np.flatnonzero(crossed)

    @staticmethod
    def _model_change(pt: _Point, kr: np.ndarray, delta: np.ndarray) -> float:
        """The QP model's first-order change of f along δ: ∇f·δ, with the kink terms kr taken
        as max(e + ∇e·δ, 0) - max(e, 0) instead of φ'(e) ∇e·δ (both convex in δ: Armijo's slope)."""
        slope = float(pt.g @ delta)
        if kr.size:
            e, de = pt.kinks.values[kr], pt.kinks.jacobian[kr] @ delta
            slope += float(np.sum(np.maximum(e + de, 0.0) - np.maximum(e, 0.0) - pt.kinks.slopes[kr] * de))
        return slope

    def _tilted_qp(self, B, pt: _Point, dr, cr, kr, kappa, expected, fallback: bool = True) -> QPSolution | None:
        """min gᵀδ + ½δᵀBδ s.t. d + Dδ ≤ -η_d, c + Cδ ≤ -η_c, box; with kink terms kr, over (δ, s):
        min (g - Σ_kr φ'∇e)ᵀδ + Σ s + ½δᵀBδ s.t. also s ≥ e + ∇e·δ, s ≥ 0 (the exact max).

        The margins η are relaxed (to zero at the end) until the QP is consistent and its step
        descends, so they never hide a descent direction nor fake a stationary point. Each QP is
        solved by the active-set method where enabled; where it does not settle (or is not
        enabled), by the interior point in δ alone (mjtraj.solver.interior_point) from its
        ``MIN_SIZE`` parameters, else or where that does not converge by piqp. The
        solution's active set starts the next one; without ``fallback``, None where neither the
        active-set method nor the interior point gets there.
        """
        n, m = pt.y.size, kr.size
        G = np.vstack([pt.D[dr], pt.C[cr]])
        margin = np.concatenate([kappa["d"][dr], kappa["c"][cr]]) * expected**2
        h = np.concatenate([-pt.d[dr], -pt.c[cr]])
        lo, hi = self._box(pt.y)
        keys = np.concatenate([dr, pt.d.size + cr])  # a row's index among all of d's and c's
        K = pt.kinks.jacobian[kr] if m else np.zeros((0, n))
        e = pt.kinks.values[kr] if m else np.zeros(0)
        g = pt.g - K.T @ pt.kinks.slopes[kr] if m else pt.g
        qp, active = None, self._uses_active_set(pt)
        while True:
            found = self.active_set.solve(B, g, G, h - margin, keys, K, e, kr, lo, hi) if active else None
            if found is None and self.uses_interior_point:
                # a second-order correction (the same point, B, rows, terms and box; other margins)
                # starts from the QP it corrects
                shape, start = (pt, B, keys, kr, lo, hi), None
                if self._interior_last is not None:
                    last, iterate = self._interior_last
                    if last[0] is pt and last[1] is B and all(map(np.array_equal, last[2:], shape[2:])):
                        start = iterate
                found = interior_point.solve(B, g, G, h - margin, K, e, lo, hi, start=start)
                self._interior_last = None if found is None else (shape, found.interior)
                if found is not None and active:
                    d = found.delta
                    self.active_set.adopt(d, e + K @ d, found.z_rows, found.z_kinks, keys, kr, lo, hi)
            if found is not None:
                x = np.concatenate([found.delta, found.s])
                sol = QPSolution(True, x, np.concatenate([found.z_rows, found.z_kinks]), np.zeros(0))
            elif not fallback:
                return None
            else:
                qp = qp or self._piqp_form(B, g, G, h, lo, hi, K, e)
                sol = solve_qp(
                    *qp[:3], qp[3] - np.append(margin, np.zeros(m)), lb=qp[4], ub=qp[5], backend=self.options.qp_backend
                )
                if sol.found and active:
                    x = sol.x[:n]
                    self.active_set.adopt(x, e + K @ x, sol.z[: keys.size], sol.z[keys.size :], keys, kr, lo, hi)
            if not margin.any():
                return sol if sol.found else self._regularized_qp(*(qp or self._piqp_form(B, g, G, h, lo, hi, K, e)))
            if sol.found and self._model_change(pt, kr, sol.x[:n]) < 0.0:
                return sol
            margin *= 0.25
            if np.max(margin, initial=0.0) < 1e-14:
                margin[:] = 0.0

    def _uses_active_set(self, pt: _Point) -> bool:
        """Whether step 3's QPs go to the active-set method first (enabled, and large enough)."""
        return self.options.active_set and pt.y.size >= self.active_set.min_size

    @staticmethod
    def _piqp_form(B, g, G, h, lo, hi, K, e):
        """The QP over (δ, s) with the kink variables s ≥ e + Kδ, s ≥ 0 (P, q, G, h, lo, hi)."""
        n, m = g.size, e.size
        if not m:
            return B, g, G, h, lo, hi
        G = np.block([[G, np.zeros((G.shape[0], m))], [K, -np.eye(m)]])
        P = np.zeros((n + m, n + m))
        P[:n, :n] = B
        P[n:, n:] = np.eye(m) * 1e-10 * max(float(np.trace(B)) / n, 1e-12)
        q = np.concatenate([g, np.ones(m)])
        lo, hi = np.concatenate([lo, np.zeros(m)]), np.concatenate([hi, np.full(m, np.inf)])
        # mostly the sparse kink block [∇e, -I]: piqp's sparse solver is the faster from m ≈ 3n/4 (11x at
        # m = 3n on the arm; 2.3x at m = n, 1.3x at 0.84 n, 0.5x at 0.3 n on a humanoid's single support)
        if 4 * m >= 3 * n:
            P, G = sparse.csc_matrix(P), sparse.csc_matrix(G)
        return P, q, G, np.concatenate([h, -e]), lo, hi

    def _regularized_qp(self, B, g, G, h, lo, hi) -> QPSolution | None:
        """The QP again with B + μI, μ growing: an ill-conditioned B (cond ~1e13 seen) stalls piqp."""
        mu = 1e-8 * max(float(B.diagonal().sum()) / B.shape[0], 1e-12)
        eye = sparse.identity(B.shape[0], format="csc") if sparse.issparse(B) else np.eye(B.shape[0])
        for _ in range(4):
            sol = solve_qp(B + mu * eye, g, G, h, lb=lo, ub=hi, backend=self.options.qp_backend)
            if sol.found:
                return sol
            mu *= 100.0
        return None

    def _line_search_feasible(self, pt: _Point, delta, slope, kappa, may_correct: bool, corrected: bool = False):
        """Backtrack until feasible and Armijo, learning the curvature of the rows that block: a
        trial that breaks rows is cut where they would reach 0 (``_feasible_fraction``), one that
        fails Armijo halved.

        Returns ((alpha, point), False) on success; (None, True) when the full step broke a
        constraint and ``may_correct`` (retry the QP with the margins learnt); (None, False) when
        backtracking found nothing.

        A trial point needs values only, the accepted one Jacobians too. Where the first point
        evaluated is likely kept, it is evaluated with them, so that the accepted point is not
        evaluated twice: likely is a kept rate above one half among the last first points of
        steps of the same kind (a QP's first step, or one after a ``corrected`` QP), an average
        that forgets (the walks keep ~80 % of them, a humanoid's single support ~20 %).
        """
        opts = self.options
        norm2 = float(np.max(np.abs(delta))) ** 2
        alpha = 1.0
        evaluated = 0  # trial points evaluated (the domain let them through)

        def first_kept(kept: bool) -> None:
            if evaluated == 1:
                self.kept_rate[corrected] = 0.75 * self.kept_rate[corrected] + 0.25 * kept

        for _ in range(opts.max_backtracks):
            trial = self._domain(pt.y + alpha * delta)
            values, base, jac, name = trial.d, pt.d, pt.D, "d"
            if np.max(values, initial=-1.0) <= self.tol_c:
                self._evaluate(trial, jacobian=evaluated == 0 and self.kept_rate[corrected] > 0.5)
                evaluated += 1
                values, base, jac, name = trial.c, pt.c, pt.C, "c"
            bad = np.nonzero(values > self.tol_c)[0]
            if bad.size:
                along = jac[bad] @ delta  # the broken rows' linear change per unit step
                err = values[bad] - base[bad] - alpha * along
                kappa[name][bad] = np.maximum(kappa[name][bad], np.maximum(err, 0.0) / (alpha**2 * norm2))
                self.forced.update((name, int(i)) for i in bad)
                if name == "c":
                    first_kept(False)
                if alpha == 1.0 and may_correct:
                    return None, True
                alpha = _feasible_fraction(base[bad], along, err, alpha)
                continue
            kept = trial.f <= pt.f + opts.armijo * alpha * slope
            first_kept(kept)
            if kept:
                return (alpha, trial), False
            alpha *= 0.5
        return None, False

    def _stationary_without_box(self, B, pt: _Point, dr, cr, kr, kappa) -> bool:
        """The convergence test again with a box 100x wider: the QP's own step, not the box's."""
        radius = self.radius
        self.radius = radius * 100.0
        try:
            sol = self._tilted_qp(B, pt, dr, cr, kr, kappa, radius)
        finally:
            self.radius = radius
        if sol is None:
            return False
        return -self._model_change(pt, kr, sol.x[: pt.y.size]) <= self.options.tolerance * (1.0 + abs(pt.f))


def _feasible_fraction(value, slope, error, alpha: float) -> float:
    """The next step fraction after the trial at ``alpha`` broke rows (``value`` ≤ 0 at the point,
    linear change ``slope`` along δ, ``error`` the trial's value less its linearization): each row
    as the parabola value + t·slope + t²·error/alpha² through both, 0.9 times the first t where one
    of them reaches 0, at most 0.9 alpha; half of alpha where none does (a row already at 0).
    Halving instead held the humanoid's single support to half steps for its first 20 iterations:
    each after two corrections that still broke 1-6 rows (by 1.5e-5 at the median)."""
    a = error / alpha**2
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.maximum(slope**2 - 4.0 * a * value, 0.0))
        q = -0.5 * (slope + np.where(slope >= 0.0, disc, -disc))
        roots = np.stack([q / a, value / q])  # the parabola's two roots (stable form); inf/nan where none
    roots = np.where((roots > 0.0) & (roots <= alpha), roots, np.inf)
    first = float(np.min(roots, initial=np.inf))
    return 0.9 * min(first, alpha) if np.isfinite(first) else 0.5 * alpha
