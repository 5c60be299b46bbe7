"""Step 3's QP by a primal-dual interior point in the step δ alone (Mehrotra's predictor-corrector),
on QPs of ``MIN_SIZE`` parameters or more that the active-set method (mjtraj.solver.active_set)
does not settle (70 % on a humanoid's single support):

    min ½δᵀBδ + cᵀδ + Σ_k max(a_k + K_k δ, 0)   s.t.   G δ ≤ h,   lo ≤ δ ≤ hi.

A kink term is a variable s_k with s_k ≥ a_k + K_k δ and s_k ≥ 0, and s_k in the objective: its two
multipliers sum to one (the term's subgradient θ_k), and the Newton system's block of s is
diagonal. Eliminated, each term adds K_kᵀK_k with the weight D₂D₃/(D₂+D₃) (D = multiplier / slack
of its two rows) to the normal matrix B + Gᵀ D₁ G + D_box, which stays n × n whatever the number
of terms; piqp factors the KKT system of (δ, s) and the rows, whose dense part is (n + m)-square
(on a humanoid's single support: 325 parameters and up to 500 terms). A row of G or K depends on
the knots near its sample only, 10-25 % of the columns, and a sample's rows share them: the
normal matrix is summed by groups of rows with the same columns, a dense product each (on the
humanoid 29 groups of 800 rows), and every product with the rows is taken by the same groups.

The inequalities are one vector of slacks w > 0 and multipliers z > 0, in blocks: G's rows, the
terms' s ≥ a + Kδ, s ≥ 0, the upper bounds, the lower bounds (finite ones only).

Near the end the normal matrix's condition reaches 1e20 and the last digits of the stationarity
residual go: a solve that has come within ``STALL_TOLERANCE`` times the tests and then makes no
better point for ``STALL`` iterations ends at its best point. Where it does not converge within
``max_iterations`` (an inconsistent QP, as margins can make one) or the normal matrix is not
positive definite, ``solve`` returns None and the caller solves by piqp.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mjtraj.linalg import forward_solve
from mjtraj.solver.active_set import StepSolution

# from this many parameters. Paired with 200 (one core each, with certification, the cores swapped
# between two runs): the shipped humanoid single support (109) 5.4 -> 4.0 s, the Talos walk (181)
# 10.3 -> 9.1 s, the arm at N = 40 (118) 1.32 -> 1.20 s, the planar and humanoid walks and G1's
# within the cores' ±7 %, energies within 0.06 %; the planar single support and the humanoid double
# support at N = 10 (163) on the same paths. From 20 (the double supports at N = 4, 55 parameters,
# and the arm at N = 10) the Talos double support ends at line_search_failed (521 evaluations
# against 225, the same 83.045 J). On a humanoid's single support (253-325) it takes 40-42 ms a QP
# where piqp takes 60-220 ms, all its kink terms in one solve.
MIN_SIZE = 100
WARM_SHIFT = 1e-3  # a warm start's least slack and multiplier (``solve``)
STALL = 3  # iterations without a better point, once within STALL_TOLERANCE, before the solve stops
STALL_TOLERANCE = 10.0  # a stalled solve's best point counts where it is within this many times the tests


def solve(
    B, c, G, h, K, a, lo, hi, tolerance: float = 1e-8, max_iterations: int = 40, start: tuple | None = None
) -> StepSolution | None:
    """The QP's optimum (δ, s, the rows' multipliers z ≥ 0, the terms' θ ∈ [0, 1]), or None.

    Converged by piqp's tests with its defaults (ε_abs = ``tolerance``, ε_rel = ``tolerance`` / 10):
    the inequalities' residual, the stationarity residual and the duality gap w·z each within
    ε_abs + ε_rel times the size of the terms they sum. ``start``: the ``interior`` of the solution
    of a QP with the same rows, terms and box that differs in h (a second-order correction's
    margins), from which this one starts: its δ and s, its multipliers and the slacks h - Gδ, each
    at least ``WARM_SHIFT`` (on the 84 corrections of a humanoid's single support at N = 10, 14.8
    iterations on average where the cold start takes 17.6)."""
    B, c, h, a, lo, hi = (np.ascontiguousarray(x, dtype=float) for x in (B, c, h, a, lo, hi))
    G, K = (np.ascontiguousarray(x, dtype=float).reshape(-1, c.size) for x in (G, K))
    groups = _patterns(G, K)  # the rows: G's, then the terms'
    sd, ss, sz = start if start is not None else (np.zeros(0), np.zeros(0), np.zeros(0))
    ok, delta, z_rows, theta, s_end, z_end = _interior_point(
        B, c, h, a, lo, hi, groups, tolerance, max_iterations, sd, ss, sz
    )
    if not ok:
        return None
    s = np.maximum(a + K @ delta, 0.0)
    return StepSolution(delta, s, np.maximum(z_rows, 0.0), np.clip(theta, 0.0, 1.0), (delta, s_end, z_end))


@njit(cache=True)
def _row(G, K, i):
    """Row i of [G; K]."""
    return G[i] if i < G.shape[0] else K[i - G.shape[0]]


@njit(cache=True)
def _salt(n):
    """n pseudo-random 64-bit constants (splitmix64): a set of columns' key is the sum of theirs."""
    salt = np.empty(n, dtype=np.uint64)
    state = np.uint64(0x9E3779B97F4A7C15)
    for j in range(n):
        state += np.uint64(0x9E3779B97F4A7C15)
        x = state
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        salt[j] = x ^ (x >> np.uint64(31))
    return salt


@njit(cache=True)
def _patterns(G, K):
    """The rows of A = [G; K] grouped by their nonzero columns, groups in the order of their first
    rows and each group's rows in order: per group its rows, its columns and the block A[rows, cols]
    (and its transpose), concatenated, with the groups' offsets into each. Compiled: 0.2 ms for the
    planar single support's 371 rows, 0.7 ms for a humanoid's 711, against 1.6 and 2.1 ms by a
    Python dictionary of packed rows."""
    rows, n = G.shape[0] + K.shape[0], G.shape[1]
    salt = _salt(n)
    # every row's nonzero columns, and its key
    at = np.zeros(rows + 1, dtype=np.int64)
    nonzero = np.empty(rows * n, dtype=np.int64)
    keys = np.empty(rows, dtype=np.uint64)
    for i in range(rows):
        x = _row(G, K, i)
        k = at[i]
        key = np.uint64(0)
        for j in range(n):
            if x[j] != 0.0:
                nonzero[k] = j
                k += 1
                key += salt[j]
        at[i + 1] = k
        keys[i] = key
    # the groups by an open-addressing table on the keys; a key's slot taken by another group whose
    # columns differ (a collision) moves on to the next slot
    size = 1
    while size < 2 * rows:
        size *= 2
    slots = np.full(size, -1, dtype=np.int64)
    mask = np.uint64(size - 1)
    group = np.empty(rows, dtype=np.int64)
    first = np.empty(rows, dtype=np.int64)  # each group's first row
    ng = 0
    for i in range(rows):
        slot = keys[i] & mask
        while True:
            g = slots[slot]
            if g < 0:  # columns not seen before: a new group
                slots[slot] = ng
                first[ng] = i
                group[i] = ng
                ng += 1
                break
            f = first[g]
            same = keys[f] == keys[i] and at[i + 1] - at[i] == at[f + 1] - at[f]
            if same:
                for r in range(at[i + 1] - at[i]):
                    if nonzero[at[i] + r] != nonzero[at[f] + r]:
                        same = False
                        break
            if same:
                group[i] = g
                break
            slot = (slot + np.uint64(1)) & mask
    sizes = np.zeros(ng, dtype=np.int64)
    for i in range(rows):
        sizes[group[i]] += 1
    rows_at = np.zeros(ng + 1, dtype=np.int64)
    cols_at = np.zeros(ng + 1, dtype=np.int64)
    blocks_at = np.zeros(ng + 1, dtype=np.int64)
    for g in range(ng):
        nc = at[first[g] + 1] - at[first[g]]
        rows_at[g + 1] = rows_at[g] + sizes[g]
        cols_at[g + 1] = cols_at[g] + nc
        blocks_at[g + 1] = blocks_at[g] + nc * sizes[g]
    cols = np.empty(cols_at[ng], dtype=np.int64)
    for g in range(ng):
        cols[cols_at[g] : cols_at[g + 1]] = nonzero[at[first[g]] : at[first[g] + 1]]
    order = np.empty(rows, dtype=np.int64)
    filled = rows_at[:-1].copy()
    for i in range(rows):
        order[filled[group[i]]] = i
        filled[group[i]] += 1
    blocks = np.empty(blocks_at[ng])
    blocks_t = np.empty(blocks_at[ng])
    for g in range(ng):
        nr, nc = sizes[g], cols_at[g + 1] - cols_at[g]
        for r in range(nr):
            x = _row(G, K, order[rows_at[g] + r])
            for k in range(nc):
                v = x[cols[cols_at[g] + k]]
                blocks[blocks_at[g] + r * nc + k] = v
                blocks_t[blocks_at[g] + k * nr + r] = v
    return order, rows_at, cols, cols_at, blocks, blocks_t, blocks_at


@njit(cache=True)
def _normal_matrix(M, B, weight, order, rows_at, cols, cols_at, blocks, blocks_t, blocks_at):
    """M = B + Σ_i weight_i A_iᵀA_i, a dense product per group of rows with the same columns."""
    M[:] = B
    for g in range(rows_at.size - 1):
        nr, nc = rows_at[g + 1] - rows_at[g], cols_at[g + 1] - cols_at[g]
        block = blocks[blocks_at[g] : blocks_at[g + 1]].reshape(nr, nc)
        block_t = blocks_t[blocks_at[g] : blocks_at[g + 1]].reshape(nc, nr)
        scaled = np.empty((nr, nc))
        for i in range(nr):
            w = weight[order[rows_at[g] + i]]
            for j in range(nc):
                scaled[i, j] = w * block[i, j]
        product = block_t @ scaled
        c = cols[cols_at[g] : cols_at[g + 1]]
        for i in range(nc):
            for j in range(nc):
                M[c[i], c[j]] += product[i, j]


# a group of rows with at most this many nonzeros is multiplied in a loop here, a larger one by BLAS:
# on the arm at N = 40 (127 groups, 7231 nonzeros) BLAS's call per group made A x 0.029 ms where the
# loops take 0.009; on a humanoid's single support (82 groups, 50853) 0.025 ms against 0.013
LOOPED = 256


@njit(cache=True, inline="always")
def _group(g, rows_at, cols_at, blocks_at):
    """Group g's first row and row count, first column and column count, and first block entry."""
    return rows_at[g], rows_at[g + 1] - rows_at[g], cols_at[g], cols_at[g + 1] - cols_at[g], blocks_at[g]


@njit(cache=True)
def _times(out, x, order, rows_at, cols, cols_at, blocks, blocks_t, blocks_at):
    """out = A x, a dense product per group of rows with the same columns (A's nonzeros only);
    the groups as ``_patterns`` gives them (the transposed blocks unused here)."""
    for g in range(rows_at.size - 1):
        r0, nr, c0, nc, b0 = _group(g, rows_at, cols_at, blocks_at)
        if nr * nc > LOOPED:
            y = blocks[b0 : blocks_at[g + 1]].reshape(nr, nc) @ x[cols[c0 : c0 + nc]]
            for i in range(nr):
                out[order[r0 + i]] = y[i]
            continue
        for i in range(nr):
            acc = 0.0
            row = b0 + i * nc
            for j in range(nc):
                acc += blocks[row + j] * x[cols[c0 + j]]
            out[order[r0 + i]] = acc


@njit(cache=True)
def _times_transposed(out, y, order, rows_at, cols, cols_at, blocks, blocks_t, blocks_at):
    """out = Aᵀ y, by the same groups (the transposed blocks where BLAS takes the group)."""
    out[:] = 0.0
    for g in range(rows_at.size - 1):
        r0, nr, c0, nc, b0 = _group(g, rows_at, cols_at, blocks_at)
        if nr * nc > LOOPED:
            x = blocks_t[b0 : blocks_at[g + 1]].reshape(nc, nr) @ y[order[r0 : r0 + nr]]
            for i in range(nc):
                out[cols[c0 + i]] += x[i]
            continue
        for i in range(nr):
            yi = y[order[r0 + i]]
            row = b0 + i * nc
            for j in range(nc):
                out[cols[c0 + j]] += blocks[row + j] * yi


@njit(cache=True)
def _largest(x):
    """max |x_i| over x's finite entries (0 for none)."""
    out = 0.0
    for v in x:
        if abs(v) < np.inf:
            out = max(out, abs(v))
    return out


@njit(cache=True)
def _cholesky_solve(L, r):
    """x with L Lᵀ x = r: forward along L's rows, then back by taking each solved x_i times row i
    of L off the rows above (L's rows read in order, no transpose formed)."""
    x = r.copy()
    forward_solve(L, x)
    for i in range(x.size - 1, -1, -1):
        x[i] /= L[i, i]
        xi = x[i]
        for p in range(i):
            x[p] -= L[i, p] * xi
    return x


@njit(cache=True)
def _factor(M):
    """M's lower Cholesky factor; where M is not positive definite in floating point (B's condition
    with the multipliers' weights near convergence), M + ε max(diag M) I for ε = 1e-14, 1e-12;
    else an empty array."""
    try:
        return np.linalg.cholesky(M)
    except Exception:  # noqa: BLE001 (numba raises no exception classes)
        pass
    scale = np.max(np.diag(M))
    for eps in (1e-14, 1e-12):
        Mr = M.copy()
        for i in range(M.shape[0]):
            Mr[i, i] += eps * scale
        try:
            return np.linalg.cholesky(Mr)
        except Exception:  # noqa: BLE001
            pass
    return np.empty((0, 0))


@njit(cache=True)
def _interior_point(B, c, h, a, lo, hi, groups, tol, max_iterations, sd, ss, sz):
    """``solve``, compiled, on A = [G; K] given by its groups of rows (``_patterns``), from (sd, ss,
    sz) where they have this QP's sizes (``solve``'s start), else cold: (converged, δ, z of G's
    rows, θ, and the last s and z, empty where the solve stalled)."""
    n, r, m = c.size, h.size, a.size
    upper, lower = np.flatnonzero(np.isfinite(hi)), np.flatnonzero(np.isfinite(lo))
    # the blocks of the inequality vector: G's rows, s ≥ a + Kδ, s ≥ 0, upper, lower bounds
    b1, b2, b3, b4 = r, r + m, r + 2 * m, r + 2 * m + upper.size
    total = b4 + lower.size
    bound = np.concatenate((h, -a, np.zeros(m), hi[upper], -lo[lower]))
    Ad = np.empty(b2)  # A δ, by its groups of rows

    def inequalities(d, s, Ad):  # the left-hand sides of the inequality vector at (δ, s), from A δ
        y = np.empty(total)
        y[:b2] = Ad
        y[b1:b2] -= s
        y[b2:b3] = -s
        y[b3:b4] = d[upper]
        y[b4:] = -d[lower]
        return y

    def transposed(y):  # the inequality vector's Jacobian transposed, times y: (in δ, in s)
        x = np.empty(n)
        _times_transposed(x, y[:b2], *groups)
        x[upper] += y[b3:b4]
        x[lower] -= y[b4:]
        return x, -y[b1:b2] - y[b2:b3]

    # start: δ = 0 in the box, s above both of its rows, every slack ≥ 1, multipliers ½ or 1
    d = np.minimum(np.maximum(np.zeros(n), lo), hi)
    _times(Ad, d, *groups)
    s = np.maximum(a + Ad[b1:], 0.0) + 1.0
    w = np.maximum(bound - inequalities(d, s, Ad), 1.0)
    z = np.ones(total)
    z[b1:b3] = 0.5
    if sd.size == n and ss.size == m and sz.size == total:  # a neighbour's optimum, kept off 0 (``solve``)
        d = np.minimum(np.maximum(sd, lo), hi)
        _times(Ad, d, *groups)
        s = np.maximum(ss, np.maximum(a + Ad[b1:], 0.0)) + WARM_SHIFT
        w = np.maximum(bound - inequalities(d, s, Ad), WARM_SHIFT)
        z = np.maximum(sz, WARM_SHIFT)
    M = np.empty((n, n))
    weight = np.empty(b2)
    best, best_d, best_z, since = np.inf, d.copy(), z.copy(), 0
    for _ in range(max_iterations):
        zd, zs = transposed(z)
        Bd = B @ d
        rd = Bd + c + zd  # stationarity in δ, in s
        rs = 1.0 + zs
        _times(Ad, d, *groups)
        lhs = inequalities(d, s, Ad)
        rp = lhs + w - bound
        mu = (w @ z) / max(total, 1)
        primal = _largest(rp)
        dual = max(_largest(rd), _largest(rs))
        if not (np.isfinite(primal) and np.isfinite(dual) and np.isfinite(mu)):
            return False, d, z[:b1], z[b1:b2], s, z
        # piqp's tests with its defaults: absolute tol + relative tol / 10 of the terms' sizes
        quadratic, linear = d @ Bd, c @ d + np.sum(s)
        merit = max(
            primal / (tol * (1.0 + 0.1 * max(_largest(lhs), _largest(bound)))),
            dual / (tol * (1.0 + 0.1 * max(_largest(Bd), _largest(c), _largest(zd), 1.0))),
            (w @ z) / (tol * (1.0 + 0.1 * max(abs(quadratic), abs(linear)))),
        )
        if merit <= 1.0:
            return True, d, z[:b1], z[b1:b2], s, z
        if merit < best:
            best, best_d, best_z, since = merit, d.copy(), z.copy(), 0
        elif best <= STALL_TOLERANCE:
            since += 1
            if since >= STALL:
                break
        D = z / w
        D2, D3 = D[b1:b2], D[b2:b3]
        inv = 1.0 / (D2 + D3)
        weight[:b1] = D[:b1]
        weight[b1:] = D2 * D3 * inv
        _normal_matrix(M, B, weight, *groups)
        for i in range(upper.size):
            M[upper[i], upper[i]] += D[b3 + i]
        for i in range(lower.size):
            M[lower[i], lower[i]] += D[b4 + i]
        L = _factor(M)
        if L.shape[0] != n:  # not positive definite, even with a regularization at rounding level
            break
        # predictor (no centring), then the corrector: Mehrotra's centring and second-order term
        complementarity = w * z
        sigma_mu = 0.0
        for corrector in range(2):
            t = D * rp - complementarity / w  # Δz = D (JΔx) + t
            rho_s = -rs + t[b1:b2] + t[b2:b3]
            # the s block eliminated: its part of the right-hand side joins t's on the terms' rows
            t_kinks = t.copy()
            t_kinks[b1:b2] -= D2 * rho_s * inv
            td = transposed(t_kinks)[0]
            dd = _cholesky_solve(L, -rd - td)
            _times(Ad, dd, *groups)
            ds = (rho_s + D2 * Ad[b1:]) * inv
            Jdx = inequalities(dd, ds, Ad)
            dz = D * Jdx + t
            dw = -rp - Jdx
            alpha = 1.0
            for i in range(total):
                if dw[i] < 0.0:
                    alpha = min(alpha, -w[i] / dw[i])
                if dz[i] < 0.0:
                    alpha = min(alpha, -z[i] / dz[i])
            if not corrector:
                affine = ((w + alpha * dw) @ (z + alpha * dz)) / max(total, 1)
                sigma_mu = (affine / mu) ** 3 * mu
                complementarity = w * z + dw * dz - sigma_mu
        alpha *= 0.99
        d += alpha * dd
        s += alpha * ds
        w += alpha * dw
        z += alpha * dz
    # stalled (the normal matrix's condition reaches 1e20 near the end and the last digits of the
    # stationarity residual go): the best point where it is within STALL_TOLERANCE times the tests
    return best <= STALL_TOLERANCE, best_d, best_z[:b1], best_z[b1:b2], np.zeros(0), np.zeros(0)
