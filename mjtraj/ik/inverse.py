"""Joint motion from task motion through an inverse geometric model, with derivatives (21)-(22).

Let q = h(y) invert a forward model y = F(q) (square, n = m), and let the task coordinates be a
function y = G(z) of the parameters' coordinates z, most often affine (y = y0 + Y z: G1 = Y, G2 =
G3 = 0). Differentiating F(q(z)) = G(z), with q's derivatives h1, h2, h3 with respect to z:

    h1 = F1⁻¹ G1
    h2 = F1⁻¹ (G2 - F2[h1, h1])
    h3 = F1⁻¹ (G3 - F2[h1, h2] (three terms) - F3[h1, h1, h1])

and along a motion z(t):  q̇ = h1 ż,  q̈ = h1 z̈ + h2[ż, ż]. The Jacobians of (q, q̇, q̈) with
respect to (z, ż, z̈) then need h1, h2 and h3. Everything is batched over samples (leading axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TaskMotion:
    """(q, q̇, q̈) at every sample and their Jacobians with respect to (z, ż, z̈).

    Shapes: q, qd, qdd (S, n); dq_dz etc. (S, n, m), None where the motion was asked for without
    them. Absent entries are structurally zero: dq/dż = dq/dz̈ = dq̇/dz̈ = 0, dq̇/dż = dq̈/dz̈ = dq/dz.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    dq_dz: np.ndarray | None = None
    dqd_dz: np.ndarray | None = None
    dqdd_dz: np.ndarray | None = None
    dqdd_dzd: np.ndarray | None = None


def _blocks(F) -> list:
    """A tensor (S, n, n, n) as one block of all rows and columns, or the blocks as given."""
    return [(slice(None), slice(None), F)] if isinstance(F, np.ndarray) else F


def joint_motion(q, F1, F2, F3, Y, z, zd, zdd, G2=None, G3=None, jacobian: bool = True) -> TaskMotion:
    """Joint motion and its Jacobians from the forward model's derivative tensors at q = h(y).

    F1 (S, n, n); F2 (S, n, n, n), or its nonzero blocks [(rows, cols, F2[:, rows, cols, cols])]
    where the forward model's rows each depend on some coordinates only (a stance's feet on their
    legs and the base); F3 a function of w (S, n) returning F3[·, ·, ·, w] (S, n, n, n) or its
    blocks likewise (which is all that is used of F3), or the tensor (S, n, n, n, n);
    Y (n, m) or (S, n, m): the task's first derivative G1 with respect to the parameter
    coordinates; G2 (S, n, m, m), G3 (S, n, m, m, m) or the function w ↦ G3[·, ·, ·, w]: its
    higher ones where it is not affine; z, zd, zdd (S, m). Without ``jacobian``, (q, q̇, q̈) alone
    (F3 and G3 unused).
    """
    F1inv = np.linalg.inv(F1)
    h1 = F1inv @ Y  # (S, n, m)
    S, n, m = h1.shape
    F2 = _blocks(F2)
    # F2[h1] per block (S, rows, m, cols): Σ_k F2[s, j, k, l] h1[s, k, a]
    F2h1 = [(rows, cols, h1[:, cols].transpose(0, 2, 1)[:, None] @ T) for rows, cols, T in F2]
    rhs2 = np.zeros((S, n, m, m))  # -F2[h1, h1]
    for rows, cols, P in F2h1:
        rhs2[:, rows] -= P @ h1[:, cols][:, None]
    if G2 is not None:
        rhs2 = rhs2 + G2
    h2 = (F1inv @ rhs2.reshape(S, n, m * m)).reshape(S, n, m, m)
    qd = (h1 @ zd[:, :, None])[:, :, 0]
    h2zd = (h2 @ zd[:, None, :, None])[..., 0]  # h2[ż] (S, n, m)
    qdd = (h1 @ zdd[:, :, None])[:, :, 0] + (h2zd @ zd[:, :, None])[:, :, 0]
    if not jacobian:
        return TaskMotion(q, qd, qdd)
    # only h3[ż] is needed: with w = h1 ż = q̇ and h2ż = h2[ż],
    # h3[a, b, ż] = -F1⁻¹ (F2[h1_a, h2ż_b] + F2[h1_b, h2ż_a] + F2[w, h2_ab] + F3[h1_a, h1_b, w] - G3[a, b, ż])
    rhs = np.zeros((S, n, m, m))
    for (rows, cols, P), (_, _, T2) in zip(F2h1, F2, strict=True):
        T = P @ h2zd[:, cols][:, None]
        F2w = (qd[:, cols][:, None, None, :] @ T2)[:, :, 0, :]  # F2[w] (S, rows, cols): Σ_k F2[s, j, k, l] w_k
        c = F2w.shape[-1]
        rhs[:, rows] = T + T.transpose(0, 1, 3, 2) + (F2w @ h2[:, cols].reshape(S, c, m * m)).reshape(S, -1, m, m)
    F3w = F3(qd) if callable(F3) else (F3 @ qd[:, None, None, :, None])[..., 0]
    for rows, cols, T3 in _blocks(F3w):
        rhs[:, rows] += (h1[:, cols].transpose(0, 2, 1)[:, None] @ T3) @ h1[:, cols][:, None]
    if G3 is not None:
        rhs = rhs - (G3(zd) if callable(G3) else (G3 @ zd[:, None, None, :, None])[..., 0])
    h3zd = -(F1inv @ rhs.reshape(S, n, m * m)).reshape(S, n, m, m)
    dqdd_dz = (h2 @ zdd[:, None, :, None])[..., 0] + (h3zd @ zd[:, None, :, None])[..., 0]
    return TaskMotion(q, qd, qdd, h1, h2zd, dqdd_dz, 2.0 * h2zd)
