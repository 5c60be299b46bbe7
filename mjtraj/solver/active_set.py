"""Step 3's QP by an active-set method on its KKT system, warm-started from the last QP's active set.

The QP of step 3 (``FeasibleSQP._tilted_qp``) in the step δ alone, with its kink terms as the
piecewise-linear terms they model:

    min ½δᵀBδ + cᵀδ + Σ_k max(a_k + K_k δ, 0)   s.t.   G δ ≤ h,   lo ≤ δ ≤ hi.

A working set says which rows of G hold as equalities, which bounds hold δ_j, and per kink term
whether it is on (a + Kδ > 0: the term is K_k δ), off (< 0: nothing) or at its kink (a + Kδ = 0,
with a multiplier θ_k ∈ [0, 1], its subgradient). Given one, the KKT system is an equality QP,
solved with B's Cholesky factor and the Schur complement of the working set's rows. Then every
condition is checked: the rows and bounds outside the set hold, the set's multipliers are ≥ 0,
θ ∈ [0, 1], the terms on and off are on their side. The QP is convex (B ≻ 0), so a point that
passes is its optimum. Otherwise the rows that break are added, those with a multiplier of the
wrong sign dropped, the terms that changed side put at their kink (or moved off it), for a few
rounds; where that does not settle (or the rows are dependent), the caller solves the QP by piqp
and gives its active set (``adopt``) to the next solve.

The SQP solves several QPs per iteration with one B (margins relaxed, kink terms added,
corrections) and the next iteration's differs little: their active sets are the last one's, up to
a few rows. Rows, terms and bounds are remembered by the caller's keys (a row's index among all
of d's and c's rows, a term's among all kink terms), so a set carries over when the working set's
rows change. A settled solve takes 1-3 ms on the walks (136-181 parameters, up to 360 terms)
where piqp's interior point takes 5-20 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl

ON, AT, OFF = 1, 0, -1  # a kink term's state


@dataclass(frozen=True)
class StepSolution:
    """δ, the kink variables s = max(a + Kδ, 0), the rows' multipliers z (≥ 0) and the terms' (in [0, 1])."""

    delta: np.ndarray
    s: np.ndarray
    z_rows: np.ndarray
    z_kinks: np.ndarray


def _cholesky(S: np.ndarray) -> np.ndarray | None:
    """S's lower Cholesky factor, or None where S is singular or nearly (cond ≳ 1e20)."""
    try:
        Ls = sl.cholesky(S, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    d = np.abs(np.diag(Ls))
    return Ls if d.min() > 1e-10 * d.max() else None


def _independent(Y: np.ndarray) -> np.ndarray:
    """Indices of a largest set of linearly independent columns of Y (QR with column pivoting)."""
    _, Rq, piv = sl.qr(Y, mode="economic", pivoting=True, check_finite=False)
    d = np.abs(np.diag(Rq))
    return np.sort(piv[: int(np.sum(d > 1e-9 * d[0]))])


class ActiveSetQP:
    """The active-set solver with its memory: the last settled (or adopted) working set, by key."""

    def __init__(self, rounds: int = 16, tolerance: float = 1e-9, patience: int = 3, min_size: int = 128):
        self.rounds = rounds
        self.patience = patience  # rounds without fewer changes before giving up
        self.tolerance = tolerance
        self.rows: set[int] = set()  # keys of the rows held as equalities
        self.kinks: dict[int, int] = {}  # key -> ON, AT or OFF
        self.bounds = np.zeros(0, dtype=int)  # per variable: -1 at lo, +1 at hi, 0 free
        self._B: np.ndarray | None = None
        self._Li: np.ndarray | None = None
        self.settled = 0  # solves that settled (for benchmarks)
        self.unsettled = 0
        self.skipped = 0
        # how often a solve settles, a forgetting average: below ``worth`` solves are tried only every
        # ``probe``-th time (a solve that does not settle costs a few rounds, piqp's then too)
        self.rate, self.worth, self.probe, self._since = 1.0, 0.25, 4, 0
        # below this many variables, piqp alone: its dense solve takes 0.7 ms on the arm at N = 10
        # (28 parameters), as long as a settled one, and 5 ms at N = 40 (118), where only 16 % of
        # the sets settle and those that do not cost 8 ms
        self.min_size = min_size

    def _inverse_factor(self, B: np.ndarray) -> np.ndarray | None:
        """L⁻¹ with B = L Lᵀ (B⁻¹ = L⁻ᵀ L⁻¹), kept while B is the same matrix."""
        if self._B is None or self._B.shape != B.shape or not np.array_equal(self._B, B):
            try:
                L = sl.cholesky(B, lower=True, check_finite=False)
                self._Li = sl.solve_triangular(L, np.eye(B.shape[0]), lower=True, check_finite=False)
            except np.linalg.LinAlgError:
                self._Li = None
            self._B = B.copy()
        return self._Li

    def solve(self, B, c, G, h, row_keys, K, a, kink_keys, lo, hi) -> StepSolution | None:
        """The QP's optimum, or None where the working set does not settle (within ``rounds``, with
        fewer changes than the fewest so far at least every ``patience`` rounds) or the solve is
        skipped (a QP below ``min_size``, or settling has been rare lately)."""
        if c.size < self.min_size or (self.rate < self.worth and self._since < self.probe - 1):
            self._since += 1
            self.skipped += 1
            return None
        self._since = 0
        Li = self._inverse_factor(B)
        if Li is None:
            return self._fail()
        n, tol = c.size, self.tolerance
        R = np.array([k in self.rows for k in row_keys.tolist()], dtype=bool)
        state = np.array(
            [self.kinks.get(k, ON if a_k > 0.0 else OFF) for k, a_k in zip(kink_keys.tolist(), a, strict=True)],
            dtype=int,
        )
        bound = self.bounds.copy() if self.bounds.size == n else np.zeros(n, dtype=int)
        best, since = None, 0
        for _ in range(self.rounds):
            on, at = state == ON, state == AT
            held, at_idx, fixed = np.flatnonzero(R), np.flatnonzero(at), np.flatnonzero(bound)
            sign = bound[fixed].astype(float)
            # the working set's rows A δ = b: rows of G, kinks at 0, bounds (±δ_j = ±lo_j or hi_j)
            b = np.concatenate([h[held], -a[at_idx], np.where(sign > 0, hi[fixed], -lo[fixed])])
            d0 = -Li.T @ (Li @ (c + K[on].sum(axis=0)))
            if b.size:
                Y = np.hstack([Li @ G[held].T, Li @ K[at_idx].T, Li[:, fixed] * sign])  # L⁻¹ Aᵀ
                Ls = _cholesky(Y.T @ Y)
                if Ls is None:  # dependent members (a degenerate vertex): keep an independent subset
                    out = np.setdiff1d(np.arange(b.size), _independent(Y))
                    part = np.searchsorted([held.size, held.size + at_idx.size], out, side="right")
                    R[held[out[part == 0]]] = False
                    state[at_idx[out[part == 1] - held.size]] = OFF
                    bound[fixed[out[part == 2] - held.size - at_idx.size]] = 0
                    continue
                Ad0 = np.concatenate([G[held] @ d0, K[at_idx] @ d0, sign * d0[fixed]])
                mu = sl.cho_solve((Ls, True), Ad0 - b, check_finite=False)
                delta = d0 - Li.T @ (Y @ mu)
            else:
                mu, delta = np.zeros(0), d0
            lam, theta, nu = np.split(mu, [held.size, held.size + at_idx.size])
            dual_tol = tol * max(1.0, float(np.max(np.abs(mu), initial=0.0)))
            e = a + K @ delta
            broken = ~R & (G @ delta - h > tol)
            dropped = lam < -dual_tol
            to_kink = (on & (e < -tol)) | ((state == OFF) & (e > tol))
            over, under = theta > 1.0 + tol, theta < -tol
            free = bound == 0
            below, above = free & (delta < lo - tol), free & (delta > hi + tol)
            released = nu < -dual_tol
            count = sum(int(x.sum()) for x in (broken, dropped, to_kink, over, under, below, above, released))
            if count == 0:
                return self._settle(delta, e, R, lam, held, state, theta, at_idx, row_keys, kink_keys, bound)
            if best is None or count < best:
                best, since = count, 0
            else:
                since += 1
                if since >= self.patience:
                    break  # no progress: piqp
            R[broken] = True
            R[held[dropped]] = False
            state[to_kink] = AT
            state[at_idx[over]], state[at_idx[under]] = ON, OFF
            bound[below], bound[above] = -1, 1
            bound[fixed[released]] = 0
        return self._fail()

    def _fail(self) -> None:
        self.unsettled += 1
        self.rate *= 0.8
        return None

    def _settle(self, delta, e, R, lam, held, state, theta, at_idx, row_keys, kink_keys, bound) -> StepSolution:
        self.settled += 1
        self.rate = 0.8 * self.rate + 0.2
        z_rows = np.zeros(R.size)
        z_rows[held] = lam
        z_kinks = (state == ON).astype(float)
        z_kinks[at_idx] = theta
        s = np.maximum(e, 0.0)
        s[at_idx] = 0.0
        self._remember(row_keys[R], kink_keys, state, bound)
        return StepSolution(delta, s, np.maximum(z_rows, 0.0), np.clip(z_kinks, 0.0, 1.0))

    def _remember(self, active_keys, kink_keys, state, bound) -> None:
        self.rows = set(active_keys.tolist())
        self.kinks = dict(zip(kink_keys.tolist(), state.tolist(), strict=True))
        self.bounds = bound

    def adopt(self, delta, e, z_rows, z_kinks, row_keys, kink_keys, lo, hi) -> None:
        """Take another solver's optimum's active set (rows with a multiplier, terms by their
        multiplier, bounds at which δ sits) as the next solve's start."""
        tol = 1e-7
        scale = max(float(np.max(z_rows, initial=0.0)), 1.0)
        state = np.where(z_kinks > 1.0 - tol, ON, np.where(z_kinks < tol, OFF, AT))
        state[(state == ON) & (e < 0.0)] = AT  # an "on" term below its kink: at it
        span = np.maximum(hi - lo, 1e-12)
        bound = np.where(delta <= lo + tol * span, -1, np.where(delta >= hi - tol * span, 1, 0))
        self._remember(row_keys[z_rows > tol * scale], kink_keys, state, bound)
