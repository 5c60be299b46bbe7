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
rounds (primal-dual: fast where the last set is close, but it need not converge, and on the
walks a third of the solves do not, the kink terms flipping back and forth). Then a primal
active-set method (``_primal``), which does converge: from a feasible point, each step lowers the
objective, so a working set never comes back; its final set is checked as the rounds' are (its
steps compiled with numba: ``_primal_steps``). Where
neither gets there (or the rows are dependent), the caller solves the QP by the interior point
(mjtraj.solver.interior_point) or piqp and gives its active set (``adopt``) to the next solve.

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
from numba import njit

from mjtraj.linalg import cholesky, cholesky_solve, forward_solve

ON, AT, OFF = 1, 0, -1  # a kink term's state


@dataclass(frozen=True)
class StepSolution:
    """δ, the kink variables s = max(a + Kδ, 0), the rows' multipliers z (≥ 0) and the terms' (in [0, 1])."""

    delta: np.ndarray
    s: np.ndarray
    z_rows: np.ndarray
    z_kinks: np.ndarray
    interior: tuple | None = None  # the interior point's last iterate (δ, s, z), to start a neighbour from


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
    Rq, piv = sl.qr(Y, mode="r", pivoting=True, check_finite=False)  # R alone: the same R, 35-40 % less work
    d = np.abs(np.diag(Rq))
    return np.sort(piv[: int(np.sum(d > 1e-9 * d[0]))])


class _Gate:
    """Whether to try a method that may not get there: a forgetting average of how often it did
    (each outcome's weight 1 - ``memory``); below ``worth`` it is tried every ``probe``-th time only."""

    def __init__(self, worth: float, probe: int, memory: float = 0.8):
        self.rate, self.worth, self.probe, self._since = 1.0, worth, probe, 0
        self.memory = memory

    def open(self) -> bool:
        """Whether to try now (a skip counts towards the next probe)."""
        if self.rate < self.worth and self._since < self.probe - 1:
            self._since += 1
            return False
        self._since = 0
        return True

    def record(self, success: bool) -> None:
        self.rate = self.memory * self.rate + (1.0 - self.memory) * success


class ActiveSetQP:
    """The active-set solver with its memory: the last settled (or adopted) working set, by key."""

    def __init__(
        self,
        rounds: int = 16,
        tolerance: float = 1e-9,
        patience: int = 3,
        min_size: int = 128,
        worth: float = 0.25,
        probe: int = 4,
        memory: float = 0.8,
    ):
        self.rounds = rounds
        self.patience = patience  # rounds without fewer changes before giving up
        self.tolerance = tolerance
        self.rows: set[int] = set()  # keys of the rows held as equalities
        self.kinks: dict[int, int] = {}  # key -> ON, AT or OFF
        self.bounds = np.zeros(0, dtype=int)  # per variable: -1 at lo, +1 at hi, 0 free
        self._B: np.ndarray | None = None
        self._Li: np.ndarray | None = None
        self.settled = 0  # solves that settled (for benchmarks)
        self.primal_settled = 0  # of them, by the primal method's working set
        # the primal method, where the rounds do not settle: at most n/2 steps (the walks' QPs take
        # 40-90, ~0.05 ms each compiled, where piqp takes 15-20 ms; a single support's 150-900) and n/8
        # bounds met (the walks' meet 0-3, the single supports' 50-170: one step each). A try costs
        # about a quarter of piqp's solve (the humanoid walk: 4.6 ms against 18 ms), so it is worth
        # it while a quarter of the tries end: below that, every 4th time only (with the gate at one
        # half and every 16th, the humanoid walk sent 115 QPs to piqp, 2.4 s; now 29, 0.7 s)
        self.primal = True
        self._primal_gate = _Gate(0.25, 4)
        self.unsettled = 0
        self.skipped = 0
        # a solve is tried every ``probe``-th time only while fewer than ``worth`` settle (one that
        # does not costs a few rounds, the fallback's solve then too; piqp's: every 4th below a quarter)
        self._gate = _Gate(worth, probe, memory)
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
        """The QP's optimum, or None where the solve is skipped (a QP below ``min_size``, or settling
        has been rare lately) or neither method gets there: the primal-dual rounds from the last
        working set (within ``rounds``, with fewer changes than the fewest so far at least every
        ``patience`` rounds), then the primal method (``_primal``)."""
        if c.size < self.min_size or not self._gate.open():
            self.skipped += 1
            return None
        Li = self._inverse_factor(B)
        if Li is None:
            return self._fail()
        n = c.size
        R = np.array([k in self.rows for k in row_keys.tolist()], dtype=bool)
        state = np.array(
            [self.kinks.get(k, ON if a_k > 0.0 else OFF) for k, a_k in zip(kink_keys.tolist(), a, strict=True)],
            dtype=int,
        )
        bound = self.bounds.copy() if self.bounds.size == n else np.zeros(n, dtype=int)
        problem = (Li, c, G, h, K, a, lo, hi)
        found, first = self._rounds(problem, R, state, bound, self.rounds)
        if found is None and self.primal and self._primal_gate.open():
            start = _primal(B, *problem, start=first, tol=self.tolerance, max_steps=n // 2)
            if start is not None:
                found, _ = self._rounds(problem, *start, 1)  # its working set, checked as the rounds check
                self.primal_settled += found is not None
            self._primal_gate.record(found is not None)
        if found is None:
            return self._fail()
        delta, e, R, lam, held, state, theta, at_idx, bound = found
        return self._settle(delta, e, R, lam, held, state, theta, at_idx, row_keys, kink_keys, bound)

    def _rounds(self, problem, R, state, bound, rounds: int):
        """The primal-dual rounds from the working set (R, state, bound), changed in place: what
        ``_settle`` takes where one passes every KKT test, else None; and the first round's δ."""
        Li, c, G, h, K, a, lo, hi = problem
        tol = self.tolerance
        best, since, first, reduced = None, 0, None, False
        for _ in range(rounds):
            on, at = state == ON, state == AT
            held, at_idx, fixed = np.flatnonzero(R), np.flatnonzero(at), np.flatnonzero(bound)
            sign = bound[fixed].astype(float)
            # the working set's rows A δ = b: rows of G, kinks at 0, bounds (±δ_j = ±lo_j or hi_j)
            b = np.concatenate([h[held], -a[at_idx], np.where(sign > 0, hi[fixed], -lo[fixed])])
            if b.size > c.size:
                # more members than variables, a degenerate vertex: an independent subset is kept
                # once (rows given twice), but a second time the rounds thrash (on the humanoid's
                # single support, 90 % of the tries that fail, 7 rounds and 3-4 reductions each; no
                # try that settles, on the single supports and 3D walks, holds more than 0.6 n)
                if reduced:
                    break
                reduced = True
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
            if first is None:
                first = delta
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
                return (delta, e, R, lam, held, state, theta, at_idx, bound), first
            if best is None or count < best:
                best, since = count, 0
            else:
                since += 1
                if since >= self.patience:
                    break  # no progress
            R[broken] = True
            R[held[dropped]] = False
            state[to_kink] = AT
            state[at_idx[over]], state[at_idx[under]] = ON, OFF
            bound[below], bound[above] = -1, 1
            bound[fixed[released]] = 0
        return None, first

    def _fail(self) -> None:
        self.unsettled += 1
        self._gate.record(False)
        return None

    def _settle(self, delta, e, R, lam, held, state, theta, at_idx, row_keys, kink_keys, bound) -> StepSolution:
        self.settled += 1
        self._gate.record(True)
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


def _primal(B, Li, c, G, h, K, a, lo, hi, start=None, tol: float = 1e-9, max_steps: int | None = None):
    """A working set for the QP by a primal active-set method (R, kink states, bound states as
    ``ActiveSetQP._rounds`` takes them), or None where it does not end within ``max_steps`` steps
    and n/8 bounds met, or the QP has no solution.

    Every iterate satisfies the rows and the box and lowers the objective: each step goes towards
    the minimizer on the working set's face until a row or bound blocks it (then held), past the
    kinks it crosses while the objective still falls along it (exact, piecewise-quadratic line
    search), stopping at one where it stops falling (then held at it, θ its multiplier); at a
    face's minimizer the member with the worst multiplier leaves. It starts at δ = 0, or at
    ``start`` (the rounds' first δ, put in the box and scaled towards 0 until it keeps the rows)
    where the objective is lower there. Rows broken at δ = 0 (the margins of step 3) start as
    exact penalties M max(G_i δ - h_i, 0), kink terms with M ten times the multiplier a row could
    need to balance c and every kink term at once; they must end held or inside (else None: no
    step satisfies them, as where margins exclude every step).
    """
    args = (np.ascontiguousarray(x, dtype=float) for x in (B, Li, c, G, h, K, a, lo, hi))
    first = np.zeros(c.size) if start is None else np.ascontiguousarray(start, dtype=float)
    found, R, state, bound = _primal_steps(*args, first, start is not None, tol, max_steps or 0)
    return (R, state, bound) if found else None


@njit(cache=True)
def _add_row(y, alpha, x):
    """y += alpha x, in place."""
    for j in range(y.size):
        y[j] += alpha * x[j]


@njit(cache=True)
def _factor(Yt, m):
    """The lower Cholesky factor of S = Y Yᵀ's first m rows' Gram matrix (Y's columns as the rows
    of Yt), or None where S is singular or nearly (cond ≳ 1e20), as ``_cholesky``."""
    Y = Yt[:m]
    S = Y @ Y.T
    if not cholesky(S, S):
        return False, S
    d_min, d_max = np.inf, 0.0
    for i in range(m):
        d_min, d_max = min(d_min, abs(S[i, i])), max(d_max, abs(S[i, i]))
    return (m == 0 or d_min > 1e-10 * d_max), S


@njit(cache=True)
def _primal_steps(B, Li, c, G, h, K, a, lo, hi, start, has_start, tol, max_steps):
    """``_primal``, compiled: (found, R, kink states, bound states)."""
    n, nk = c.size, a.size
    soft, hard = np.flatnonzero(h < 0.0), np.flatnonzero(h >= 0.0)
    Gh, hh = G[hard], h[hard]
    Kx = np.empty((nk + soft.size, n))  # the kinks' rows, then the penalized rows'
    ax = np.empty(nk + soft.size)
    Kx[:nk], ax[:nk] = K, a
    column_sums = np.abs(K).sum(axis=0)
    M = 10.0 * (np.sqrt(c @ c) + np.sqrt(column_sums @ column_sums))
    w = np.ones(Kx.shape[0])
    for i in range(soft.size):
        Kx[nk + i], ax[nk + i] = G[soft[i]], -h[soft[i]]
        w[nk + i] = M / max(np.sqrt(Kx[nk + i] @ Kx[nk + i]), 1e-300)
    delta, bound = np.zeros(n), np.zeros(n, dtype=np.int64)
    R_none = np.zeros(G.shape[0], dtype=np.bool_)
    if has_start:
        d = np.empty(n)
        for j in range(n):
            d[j] = min(max(start[j], lo[j]), hi[j])
        Gd = Gh @ d
        scale = np.inf
        for i in range(hard.size):
            if Gd[i] > hh[i]:
                scale = min(scale, hh[i] / Gd[i])
        scale = 1.0 if scale == np.inf else scale  # δ = 0 keeps the rows
        for j in range(n):
            d[j] *= scale
        e0 = Kx @ d
        positive, positive0 = np.empty(ax.size), np.empty(ax.size)
        for k in range(ax.size):
            positive[k], positive0[k] = max(ax[k] + e0[k], 0.0), max(ax[k], 0.0)
        value = 0.5 * d @ (B @ d) + c @ d + w @ positive
        if value < w @ positive0:
            delta = d
            if scale == 1.0:
                for j in range(n):
                    if d[j] >= hi[j] and hi[j] > 0.0:
                        bound[j] = 1
                    if d[j] <= lo[j] and lo[j] < 0.0:
                        bound[j] = -1
    e = Kx @ delta
    state = np.empty(e.size, dtype=np.int64)
    for k in range(e.size):
        e[k] = ax[k] + e[k]
        state[k] = ON if e[k] > 0.0 else OFF
    held = np.zeros(hard.size, dtype=np.bool_)
    # the working set: kinds (0 row, 1 kink, 2 bound) and indices, and L⁻¹ Aᵀ of its members as the
    # rows of Yt (a bound's signed); Ls the factor of S = YᵀY, updated as members come and go
    capacity = n + 1
    kinds, idx = np.empty(capacity, dtype=np.int64), np.empty(capacity, dtype=np.int64)
    Yt = np.empty((capacity, n))
    m = 0
    for j in range(n):
        if bound[j] != 0:
            kinds[m], idx[m] = 2, j
            for r in range(n):
                Yt[m, r] = Li[r, j] * bound[j]
            m += 1
    ok, Ls = _factor(Yt, m)
    if not ok:
        return False, R_none, state[:nk].copy(), bound
    Bd = B @ delta
    on_sum = np.zeros(n)  # Σ_on w_k K_k
    for k in range(Kx.shape[0]):
        if state[k] == ON:
            _add_row(on_sum, w[k], Kx[k])
    Gd = Gh @ delta
    nh = hard.size
    A = np.empty((nh + Kx.shape[0], n))  # the hard rows and the kinks' rows, one product a step
    A[:nh], A[nh:] = Gh, Kx
    ties = np.empty(ax.size)
    for k in range(ax.size):
        ties[k] = tol * (1.0 + abs(ax[k]))
    minimizer = False
    boxed = 0
    steps = max_steps if max_steps > 0 else 2 * (n + Kx.shape[0] + hard.size)
    for _ in range(steps):
        gradient = np.empty(n)
        for j in range(n):
            gradient[j] = Bd[j] + c[j] + on_sum[j]
        u = Li @ gradient
        if m:
            mu = Yt[:m] @ u
            cholesky_solve(Ls, mu)
            for i in range(m):
                mu[i] = -mu[i]
            v = Yt[:m].T @ mu
            for j in range(n):
                v[j] = u[j] + v[j]
        else:
            mu, v = np.zeros(0), u
        p = Li.T @ v
        size, reach = 0.0, 0.0
        for j in range(n):
            p[j] = -p[j]
            size, reach = max(size, abs(p[j])), max(reach, abs(delta[j]))
        if minimizer or size <= tol * max(1.0, reach):
            minimizer = False
            bad = np.empty(m)
            largest = 0.0
            for i in range(m):
                bad[i] = -mu[i]
                if kinds[i] == 1:
                    wi = w[idx[i]]
                    bad[i] = max(-mu[i], mu[i] - wi) / max(wi, 1.0)
                largest = max(largest, abs(mu[i]))
            if m == 0 or bad.max() <= tol * max(1.0, largest):
                for k in range(nk, Kx.shape[0]):
                    if state[k] == ON:
                        return False, R_none, state[:nk].copy(), bound  # a row still broken
                R = np.zeros(G.shape[0], dtype=np.bool_)
                for i in range(hard.size):
                    R[hard[i]] = held[i]
                for i in range(soft.size):
                    if state[nk + i] == AT:
                        R[soft[i]] = True
                return True, R, state[:nk].copy(), bound
            i = int(np.argmax(bad))
            kind, j = kinds[i], idx[i]
            for r in range(i, m - 1):
                kinds[r], idx[r] = kinds[r + 1], idx[r + 1]
                Yt[r] = Yt[r + 1]
            m -= 1
            ok, Ls = _factor(Yt, m)
            if not ok:
                return False, R_none, state[:nk].copy(), bound
            if kind == 0:
                held[j] = False
            elif kind == 1:
                state[j] = ON if mu[i] > w[j] else OFF
                if state[j] == ON:
                    _add_row(on_sum, w[j], Kx[j])
            else:
                bound[j] = 0
            continue
        # the longest step along p that keeps the rows and the box, the first member to block it
        Ap = A @ p
        Gp, Kp = Ap[:nh], Ap[nh:]
        limit, block_kind, block_index = 1.0, -1, -1
        best, at_best = np.inf, -1
        for i in range(nh):
            if Gp[i] > tol * size and not held[i]:
                r = max(hh[i] - Gd[i], 0.0) / Gp[i]
                if r < best:
                    best, at_best = r, i
        if at_best >= 0 and best < limit:
            limit, block_kind, block_index = best, 0, at_best
        best, at_best = np.inf, -1
        for j in range(n):
            if bound[j] == 0 and abs(p[j]) > tol * size:
                r = max(hi[j] - delta[j] if p[j] > 0.0 else delta[j] - lo[j], 0.0) / abs(p[j])
                if r < best:
                    best, at_best = r, j
        if at_best >= 0 and best < limit:
            limit, block_kind, block_index = best, 2, at_best
        # the kinks crossed before it, in order: each raises the slope by w |K p|; the step ends
        # where the slope reaches 0, before a kink or at one (then held)
        at = np.empty(Kx.shape[0])
        ahead = np.empty(Kx.shape[0], dtype=np.int64)
        count = 0
        for k in range(Kx.shape[0]):
            at[k] = abs(e[k]) / abs(Kp[k]) if state[k] * Kp[k] < 0.0 else np.inf  # on and falling, off and rising
            if at[k] < limit:  # in the order they are crossed, ties by index (insertion, stable)
                t = count
                while t > 0 and at[ahead[t - 1]] > at[k]:
                    ahead[t] = ahead[t - 1]
                    t -= 1
                ahead[t] = k
                count += 1
        ahead = ahead[:count]
        Bp = B @ p
        curvature = p @ Bp
        if not curvature > 0.0:
            return False, R_none, state[:nk].copy(), bound  # B not positive definite along p
        slope = gradient @ p  # at α = 0
        add_kind, add_index = -1, -1
        jump = 0.0  # the slope's rise from the kinks crossed so far
        count = ahead.size  # kinks crossed (flipped)
        stopped = False
        for t in range(ahead.size):
            k = ahead[t]
            before = slope + jump + at[k] * curvature  # the slope just before kink k
            rise = w[k] * abs(Kp[k])
            if before >= 0.0 or before + rise >= 0.0:
                count, stopped = t, True
                if before >= 0.0:
                    alpha = -(before - at[k] * curvature) / curvature
                else:
                    alpha, add_kind, add_index = at[k], 1, k
                break
            jump += rise
        if not stopped:
            rest = slope + jump
            if rest + limit * curvature > 0.0:
                alpha = -rest / curvature
            else:
                alpha, add_kind, add_index = limit, block_kind, block_index
        # a step that ends inside the face without crossing a kink ends at its minimizer
        minimizer = add_kind < 0 and count == 0
        for t in range(count):
            k = ahead[t]
            _add_row(on_sum, -(state[k] * w[k]), Kx[k])  # on: -w K, off: +w K
            state[k] = -state[k]
        alpha = max(alpha, 0.0)
        _add_row(delta, alpha, p)
        _add_row(Bd, alpha, Bp)
        _add_row(Gd, alpha, Gp)
        _add_row(e, alpha, Kp)
        # a term on at its kink (a tie: the rows of a sole's corners are one row four times) is
        # taken off: the same value, and a step that raises it crosses it at once
        for k in range(Kx.shape[0]):
            if state[k] == ON and e[k] <= ties[k]:
                _add_row(on_sum, -w[k], Kx[k])
                state[k] = OFF
        if add_kind >= 0:
            j = add_index
            kinds[m], idx[m] = add_kind, j
            if add_kind == 0:
                held[j] = True
                column = Li @ Gh[j]
            elif add_kind == 1:
                if state[j] == ON:
                    _add_row(on_sum, -w[j], Kx[j])
                state[j] = AT
                e[j] = 0.0
                column = Li @ Kx[j]
            else:
                boxed += 1
                if boxed > n // 8:
                    return False, R_none, state[:nk].copy(), bound  # many bounds: piqp is faster
                bound[j] = 1 if p[j] > 0.0 else -1
                delta[j] = hi[j] if p[j] > 0.0 else lo[j]
                column = np.empty(n)
                for r in range(n):
                    column[r] = Li[r, j] * bound[j]
            # the factor of S grown by the new member's row (a member independent of the others:
            # its row moved along p, theirs did not)
            row = Yt[:m] @ column
            forward_solve(Ls, row)
            norm2 = column @ column
            pivot = norm2 - row @ row
            if pivot <= 1e-14 * norm2:
                return False, R_none, state[:nk].copy(), bound
            grown = np.zeros((m + 1, m + 1))
            grown[:m, :m] = Ls
            grown[m, :m] = row
            grown[m, m] = np.sqrt(pivot)
            Ls = grown
            Yt[m] = column
            m += 1
    return False, R_none, state[:nk].copy(), bound
