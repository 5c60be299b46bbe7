"""The algebra of ``mjtraj.kinematics.spatial_points``, compiled (numba): the positions, velocity
Jacobian columns and their derivatives dJ/dq of the points on one chain (a sole's corners), from
the chain's joint placements.

As numpy operations batched over samples, points and column pairs, the (S, K, n, n, 3)
temporaries and the small operations on them were the cost (~0.4 ms a call, 8 % of the G1 walk's
one-process solve); here each sample is a plain loop that writes straight into the stacked
arrays. The formulas are SpatialPoint's (its docstring).

Also the blocks of a 3D stance's forward-model tensors, per foot (``chain_second``,
``chain_third``: ``SpatialFeet.forward_tensors``' F2 and F3[·, ·, ·, w] on the foot's fixture rows
and its chain's 12 coordinates), as nested cross products of the chain's axes and the fixture
points' velocities.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mjtraj.linalg import cross3


@njit(cache=True)
def chain_points(R, T, cols, local, slide, parents, offsets, rows, index, base, order, p_all, J_all, dJ_all):
    """Write the points' rows of p_all (S, 3P), J_all (S, 3P, nv) and, for ``order`` 2, dJ_all
    (S, 3P, nv, nv) with dJ[..., j, t] = ∂J_j/∂t.

    R (S, J, 3, 3), T (S, J, 3): the world placements of the joints involved; per velocity column
    c of the chain (n of them): the placement ``cols[c]`` its axis and origin come from, its axis
    ``local[c]`` in that frame, whether it is a slide, and its v index ``index[c]``; per point k:
    the placement ``parents[k]`` it is fixed in, its offset there and its first row ``rows[k]``.
    The first ``base`` columns are the free flyer's: they move the whole chain."""
    S, n, K = R.shape[0], cols.size, parents.size
    A, O = np.empty((n, 3)), np.empty((n, 3))
    P, C = np.empty((K, 3)), np.empty((K, n, 3))
    da, do = np.zeros((n, n, 3)), np.zeros((n, n, 3))
    for s in range(S):
        for c in range(n):
            f = cols[c]
            for r in range(3):
                A[c, r] = R[s, f, r, 0] * local[c, 0] + R[s, f, r, 1] * local[c, 1] + R[s, f, r, 2] * local[c, 2]
                O[c, r] = T[s, f, r]
        for k in range(K):
            f = parents[k]
            for r in range(3):
                P[k, r] = (
                    R[s, f, r, 0] * offsets[k, 0] + R[s, f, r, 1] * offsets[k, 1] + R[s, f, r, 2] * offsets[k, 2]
                ) + T[s, f, r]
                p_all[s, rows[k] + r] = P[k, r]
            for c in range(n):
                if slide[c]:
                    C[k, c, 0], C[k, c, 1], C[k, c, 2] = A[c, 0], A[c, 1], A[c, 2]
                else:
                    C[k, c, 0], C[k, c, 1], C[k, c, 2] = cross3(
                        A[c, 0], A[c, 1], A[c, 2], P[k, 0] - O[c, 0], P[k, 1] - O[c, 1], P[k, 2] - O[c, 2]
                    )
                for r in range(3):
                    J_all[s, rows[k] + r, index[c]] = C[k, c, r]
        if order < 2:
            continue
        # direction t turns (or moves) column j where j lies downstream of t, or t is the base's
        for t in range(n):
            for j in range(n):
                if not (t < base or j > t):
                    da[t, j, 0] = da[t, j, 1] = da[t, j, 2] = 0.0
                    do[t, j, 0] = do[t, j, 1] = do[t, j, 2] = 0.0
                elif slide[t]:
                    da[t, j, 0] = da[t, j, 1] = da[t, j, 2] = 0.0
                    do[t, j, 0], do[t, j, 1], do[t, j, 2] = A[t, 0], A[t, 1], A[t, 2]
                else:
                    da[t, j, 0], da[t, j, 1], da[t, j, 2] = cross3(A[t, 0], A[t, 1], A[t, 2], A[j, 0], A[j, 1], A[j, 2])
                    do[t, j, 0], do[t, j, 1], do[t, j, 2] = cross3(
                        A[t, 0], A[t, 1], A[t, 2], O[j, 0] - O[t, 0], O[j, 1] - O[t, 1], O[j, 2] - O[t, 2]
                    )
        for k in range(K):
            for t in range(n):
                for j in range(n):
                    if slide[j]:
                        v0, v1, v2 = da[t, j, 0], da[t, j, 1], da[t, j, 2]
                    else:
                        x0, x1, x2 = cross3(
                            da[t, j, 0],
                            da[t, j, 1],
                            da[t, j, 2],
                            P[k, 0] - O[j, 0],
                            P[k, 1] - O[j, 1],
                            P[k, 2] - O[j, 2],
                        )
                        y0, y1, y2 = cross3(
                            A[j, 0],
                            A[j, 1],
                            A[j, 2],
                            C[k, t, 0] - do[t, j, 0],
                            C[k, t, 1] - do[t, j, 1],
                            C[k, t, 2] - do[t, j, 2],
                        )
                        v0, v1, v2 = x0 + y0, x1 + y1, x2 + y2
                    dJ_all[s, rows[k], index[j], index[t]] = v0
                    dJ_all[s, rows[k] + 1, index[j], index[t]] = v1
                    dJ_all[s, rows[k] + 2, index[j], index[t]] = v2


@njit(cache=True)
def chain_second(a, d1, point_of, coord_of, first_hinge):
    """A stance foot's block of F2 (``SpatialFeet.forward_tensors``), rows (point, coordinate) r of
    ``point_of``, ``coord_of``: out[s, r, j, k] = (a_j × d1[f, k])[x] for j ≤ k (symmetric), zero
    where j or k is a slide (below ``first_hinge``). a (S, K, 3): the chain elements' axes;
    d1 (S, F, K, 3): the fixture points' velocities per unit rate of each."""
    S, K, R = a.shape[0], a.shape[1], point_of.size
    out = np.zeros((S, R, K, K))
    for s in range(S):
        for r in range(R):
            f, x = point_of[r], coord_of[r]
            y, z = (x + 1) % 3, (x + 2) % 3
            for j in range(first_hinge, K):
                for k in range(j, K):
                    v = a[s, j, y] * d1[s, f, k, z] - a[s, j, z] * d1[s, f, k, y]
                    out[s, r, j, k] = v
                    out[s, r, k, j] = v
    return out


@njit(cache=True)
def chain_third(a, d1, wh, point_of, coord_of, first_hinge):
    """The same block of F3[·, ·, ·, w], wh (S, K) the direction's rates of the chain (zero on
    slides): for j ≤ k both hinges, C_j × d2[j, k] + a_j × ((C_k - C_j) × d1[k]) + a_j × (a_k × D_k)
    with d2[j, k] = a_j × d1[k], C_j = Σ_{l ≤ j} wh_l a_l, D_k = Σ_{l > k} wh_l d1[l]
    (``forward_tensors``' F3; D_k as Σ_{l ≥ k} less its own term)."""
    S, F, K, R = d1.shape[0], d1.shape[1], d1.shape[2], point_of.size
    out = np.zeros((S, R, K, K))
    C, D = np.empty((K, 3)), np.empty((F, K, 3))
    for s in range(S):
        for c in range(3):
            C[0, c] = wh[s, 0] * a[s, 0, c]
            for j in range(1, K):
                C[j, c] = C[j - 1, c] + wh[s, j] * a[s, j, c]
            for f in range(F):  # Σ_{l ≥ k} by a cumulative sum from the end, then the k-th term off
                total = 0.0
                for k in range(K - 1, -1, -1):
                    term = wh[s, k] * d1[s, f, k, c]
                    total += term
                    D[f, k, c] = total - term
        for r in range(R):
            f, x = point_of[r], coord_of[r]
            y, z = (x + 1) % 3, (x + 2) % 3
            for j in range(first_hinge, K):
                aj, Cj = a[s, j], C[j]
                for k in range(j, K):
                    dk = d1[s, f, k]
                    d2 = cross3(aj[0], aj[1], aj[2], dk[0], dk[1], dk[2])
                    e = cross3(C[k, 0] - Cj[0], C[k, 1] - Cj[1], C[k, 2] - Cj[2], dk[0], dk[1], dk[2])
                    g = cross3(a[s, k, 0], a[s, k, 1], a[s, k, 2], D[f, k, 0], D[f, k, 1], D[f, k, 2])
                    t1 = Cj[y] * d2[z] - Cj[z] * d2[y]
                    t2 = aj[y] * e[z] - aj[z] * e[y]
                    t3 = aj[y] * g[z] - aj[z] * g[y]
                    v = t1 + t2 + t3
                    out[s, r, j, k] = v
                    out[s, r, k, j] = v
    return out
