"""The algebra of ``mjtraj.kinematics.spatial_points``, compiled (numba): the positions, velocity
Jacobian columns and their derivatives dJ/dq of the points on one chain (a sole's corners), from
the chain's joint placements.

As numpy operations batched over samples, points and column pairs, the (S, K, n, n, 3)
temporaries and the small operations on them were the cost (~0.4 ms a call, 8 % of the G1 walk's
one-process solve); here each sample is a plain loop that writes straight into the stacked
arrays. The formulas are SpatialPoint's (its docstring).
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
