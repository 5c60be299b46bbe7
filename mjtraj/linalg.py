"""Small dense linear algebra that the contact model runs per problem of a batch, compiled (numba):
the largest independent set of active rows (``independent_rows``), QP (14)'s and the margin LP's
KKT systems on given active rows (``kkt_on_rows``), and the elimination they and the legs'
Newton steps (``mjtraj.ik.newton``) solve with (``lu_solve``); the Cholesky factor and its
solves (``cholesky``, ``cholesky_solve``, ``forward_solve``) of the simulation's QP controller
(``mjtraj.sim.stepping``), of step 3's primal active-set method (``mjtraj.solver.active_set``)
and of the contact QPs' dual one (``mjtraj.solver.dual_active_set``).

A batch's problems each have a handful of rows (a sole's corners: up to ~30 active rows in 25
unknowns); as numpy operations over the batch, the Python and allocation overhead of each small
operation was the cost (on the G1 walk: 1.6 ms and 0.87 ms a call, 13 % of its solve between
them). Here each problem is a plain loop: ~0.08 ms and ~0.2 ms a call.

``cross3`` (a cross product of scalars) and ``stacked`` (a batch's arrays as the kernels take
them) serve the other kernel modules too.

numba caches compiled code beside each module and checks only that module's file: after editing
this one, the kernels of other modules that call ``lu_solve`` or ``cross3`` (``mjtraj.ik.newton``,
``mjtraj.point_jacobians``) keep their cached copy until their own file changes or their
``__pycache__`` entries are removed (also ``mjtraj.sim.stepping``, ``mjtraj.solver.active_set``,
``mjtraj.solver.dual_active_set`` and ``mjtraj.ik.newton``, which call the Cholesky functions).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def stacked(x, count: int, shape: tuple) -> np.ndarray:
    """x broadcast to (count, *shape) as a read-only contiguous float array: the one layout the
    kernels are compiled for (a shared matrix, or a batch's slice, becomes one C array). Read-only
    always: numba compiles a kernel again for each mix of writable and read-only arguments, and
    the mixes a solve met (a copy here, a view there) made three of kkt_on_rows and of
    dual_active_set, 13 s of a fresh install's first planar walk. An x already so laid out comes
    back as a view, without the broadcast's cost (~5 µs, 70 000 calls in a G1 walk's solve)."""
    full = (count, *shape)
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == full and x.flags.c_contiguous:
        out = x.view()
    else:  # a new array, or a view of the broadcast (never x itself)
        out = np.ascontiguousarray(np.broadcast_to(x, full), dtype=float)
    out.flags.writeable = False
    return out


@njit(cache=True, inline="always")
def cross3(a0, a1, a2, b0, b1, b2):
    """a × b of two 3-vectors given by their components."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def independent_rows(E, G, z, active):
    """Per problem b of a batch (leading axis): which of its active rows (``active`` (B, rows))
    to keep, a largest set independent of each other and of the balance rows E (B, ne, n), taken
    by decreasing multiplier z (B, rows); G (B, rows, n). Greedy Gram-Schmidt, projected out
    twice: E's rows first (kept where their residual exceeds ``max(ne, n)`` eps times E's longest
    row, numpy's matrix_rank tolerance), then a row of G where its distance to the span so far
    exceeds 1e-9 times the longest row of that span and its own length."""
    B, ne, n = E.shape
    keep = np.zeros(active.shape, dtype=np.bool_)
    eps = np.finfo(np.float64).eps
    Q = np.empty((n, n))  # orthonormal rows spanning what is kept so far
    r = np.empty(n)
    c = np.empty(n)
    for b in range(B):
        k = 0
        scale = 0.0
        for j in range(ne):
            scale = max(scale, np.sqrt(np.sum(E[b, j] ** 2)))
        tol_E = scale * max(ne, n) * eps
        rows = np.flatnonzero(active[b])
        order = rows[np.argsort(-z[b, rows])]
        for t in range(ne + order.size):
            g = E[b, t] if t < ne else G[b, order[t - ne]]
            r[:] = g
            for _ in range(2):
                for i in range(k):
                    acc = 0.0
                    for m in range(n):
                        acc += Q[i, m] * r[m]
                    c[i] = acc
                for i in range(k):
                    for m in range(n):
                        r[m] -= c[i] * Q[i, m]
            length = np.sqrt(np.sum(r**2))
            size = np.sqrt(np.sum(g**2))
            if t < ne:
                on = length > tol_E and k < n
            else:
                on = k < n and length > 1e-9 * max(scale, size)
            if on:
                Q[k] = r / length
                k += 1
                if t >= ne:
                    keep[b, order[t - ne]] = True
                    scale = max(scale, size)
    return keep


@njit(cache=True)
def lu_solve(K, rhs):
    """x with K x = rhs by Gaussian elimination with partial pivoting (K and rhs overwritten);
    False where a pivot is exactly zero (K singular), as LAPACK's getrf reports it."""
    m = K.shape[0]
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(K[r, col]) > abs(K[piv, col]):
                piv = r
        if K[piv, col] == 0.0:
            return False
        if piv != col:
            for j in range(m):
                K[col, j], K[piv, j] = K[piv, j], K[col, j]
            rhs[col], rhs[piv] = rhs[piv], rhs[col]
        for r in range(col + 1, m):
            f = K[r, col] / K[col, col]
            if f != 0.0:
                for j in range(col, m):
                    K[r, j] -= f * K[col, j]
                rhs[r] -= f * rhs[col]
    for r in range(m - 1, -1, -1):
        acc = rhs[r]
        for j in range(r + 1, m):
            acc -= K[r, j] * rhs[j]
        rhs[r] = acc / K[r, r]
    return True


@njit(cache=True)
def cholesky(S, L) -> bool:
    """S's lower Cholesky factor into L (S symmetric, read below its diagonal; L may be S, the
    factor then in place); False where a pivot is not positive (S singular or indefinite), as
    LAPACK's potrf reports it."""
    n = S.shape[0]
    for j in range(n):
        s = S[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0.0:
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = S[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / L[j, j]
    return True


@njit(cache=True)
def forward_solve(L, r):
    """y with L y = r (L lower triangular), r overwritten by y."""
    for i in range(r.size):
        s = r[i]
        for p in range(i):
            s -= L[i, p] * r[p]
        r[i] = s / L[i, i]


@njit(cache=True)
def cholesky_solve(L, r):
    """x with L Lᵀ x = r (L from ``cholesky``), r overwritten by x."""
    forward_solve(L, r)
    for i in range(r.size - 1, -1, -1):
        s = r[i]
        for p in range(i + 1, r.size):
            s -= L[p, i] * r[p]
        r[i] = s / L[i, i]


@njit(cache=True)
def kkt_on_rows(P, q, A, b, G, h, rows, counts, tolerance):
    """Per problem k of a batch: min ½xᵀPx + qᵀx s.t. Ax = b, Gx ≤ h solved as if exactly the rows
    ``rows[k, :counts[k]]`` of G were active (``counts[k]`` < 0: not tried), from the KKT system
    P x + q + Aᵀy + G_rowsᵀz = 0, A x = b, G_rows x = h_rows. ``ok[k]`` where that system is
    regular and solved (residual within 1e-10 of its right side), every other row holds to
    ``tolerance`` and z ≥ -1e-12 max(1, |z|) (the KKT conditions of a convex QP, z to rounding);
    then x (g, n), y (g, ne) and z (g, rows of G), zero off the set, hold its solution."""
    g, n = q.shape
    ne, nr = A.shape[1], G.shape[1]
    ok = np.zeros(g, dtype=np.bool_)
    X, Y, Z = np.zeros((g, n)), np.zeros((g, ne)), np.zeros((g, nr))
    for k in range(g):
        na = counts[k]
        if na < 0 or na + ne > n:
            continue
        m = n + ne + na
        K = np.zeros((m, m))
        rhs = np.empty(m)
        K[:n, :n] = P[k]
        for i in range(ne):
            for j in range(n):
                K[n + i, j] = K[j, n + i] = A[k, i, j]
            rhs[n + i] = b[k, i]
        for i in range(na):
            row = rows[k, i]
            for j in range(n):
                K[n + ne + i, j] = K[j, n + ne + i] = G[k, row, j]
            rhs[n + ne + i] = h[k, row]
        for j in range(n):
            rhs[j] = -q[k, j]
        K0, rhs0 = K.copy(), rhs.copy()
        if not lu_solve(K, rhs):
            continue
        sol = rhs
        if not np.all(np.isfinite(sol)):
            continue
        residual, size = 0.0, 0.0
        for i in range(m):
            acc = -rhs0[i]
            for j in range(m):
                acc += K0[i, j] * sol[j]
            residual = max(residual, abs(acc))
            size = max(size, abs(rhs0[i]))
        if residual > 1e-10 * (1.0 + size):
            continue
        zmax = 0.0
        for i in range(na):
            zmax = max(zmax, abs(sol[n + ne + i]))
        floor = -1e-12 * max(1.0, zmax)
        good = True
        for i in range(na):
            if sol[n + ne + i] < floor:
                good = False
        held = np.zeros(nr, dtype=np.bool_)
        for i in range(na):
            held[rows[k, i]] = True
        for r in range(nr):
            if good and not held[r]:
                acc = -h[k, r]
                for j in range(n):
                    acc += G[k, r, j] * sol[j]
                if acc > tolerance:
                    good = False
        if not good:
            continue
        ok[k] = True
        X[k] = sol[:n]
        Y[k] = sol[n : n + ne]
        for i in range(na):
            Z[k, rows[k, i]] = sol[n + ne + i]
    return ok, X, Y, Z
