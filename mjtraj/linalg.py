"""Small dense linear algebra that the contact model runs per sample, compiled (numba).

A batch's problems each have a handful of rows (a sole's corners: up to ~30 active rows in 25
unknowns); as numpy operations over the batch, one row position at a time, the Python and
allocation overhead of each small operation was the cost (1.6 ms a call on the G1 walk, 6 % of
its solve). Here each problem is a plain loop: ~0.09 ms a call.
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
