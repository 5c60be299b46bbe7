"""The numerical inverse model of a six-hinge leg (``mjtraj.ik.leg_chain``), compiled.

Newton's method on the foot pose, sample by sample, in one compiled loop (numba): the forward
model, the orientation error, the geometric Jacobian and its 6x6 solve cost a few microseconds a
step here, where the same steps as numpy operations on a batch cost ~300 µs for 16 samples (the
G1 walk spent a fifth of its solve in them). Each sample stops one step after its own
tolerance, so its angles depend on its pose alone, not on the other samples of the call.

The chain comes as constant arrays (``LegChain.newton_constants``): per hinge its placement's
rotation R_k, its Rodrigues terms R_k [a_k]x and R_k [a_k]x², its offset p_k and its axis after the
placement R_k a_k, and the foot frame's placement in the last hinge's.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mjtraj.linalg import cholesky, cross3, lu_solve


@njit(cache=True, error_model="numpy")
def _frames(q, p_base, R_base, Rp, RK, RK2, pp, bp, Rf, pf, origins, axes, R_foot_out):
    """Hinge origins (6, 3) and axes (6, 3), the foot's orientation into R_foot_out; returns its origin."""
    M = R_base.copy()
    p = p_base.copy()
    local = np.empty((3, 3))
    nxt = np.empty((3, 3))
    for k in range(6):
        for i in range(3):
            p[i] += M[i, 0] * pp[k, 0] + M[i, 1] * pp[k, 1] + M[i, 2] * pp[k, 2]
            origins[k, i] = p[i]
            axes[k, i] = M[i, 0] * bp[k, 0] + M[i, 1] * bp[k, 1] + M[i, 2] * bp[k, 2]
        s, c = np.sin(q[k]), 1.0 - np.cos(q[k])
        for i in range(3):
            for j in range(3):
                local[i, j] = Rp[k, i, j] + s * RK[k, i, j] + c * RK2[k, i, j]
        for i in range(3):
            for j in range(3):
                nxt[i, j] = M[i, 0] * local[0, j] + M[i, 1] * local[1, j] + M[i, 2] * local[2, j]
        M[:, :] = nxt
    foot = np.empty(3)
    for i in range(3):
        foot[i] = p[i] + M[i, 0] * pf[0] + M[i, 1] * pf[1] + M[i, 2] * pf[2]
        for j in range(3):
            R_foot_out[i, j] = M[i, 0] * Rf[0, j] + M[i, 1] * Rf[1, j] + M[i, 2] * Rf[2, j]
    return foot


@njit(cache=True, error_model="numpy")
def _jacobian(origins, axes, foot, J):
    """The foot's geometric Jacobian (6, 6) in the world: rows (linear, angular), a column per hinge."""
    for k in range(6):
        a0, a1, a2 = axes[k, 0], axes[k, 1], axes[k, 2]
        J[0, k], J[1, k], J[2, k] = cross3(
            a0, a1, a2, foot[0] - origins[k, 0], foot[1] - origins[k, 1], foot[2] - origins[k, 2]
        )
        J[3, k], J[4, k], J[5, k] = a0, a1, a2


@njit(cache=True, error_model="numpy")
def _absmax(x):
    """max |x_i|, NaN if any x_i is."""
    out = 0.0
    for v in x:
        if np.isnan(v):
            return np.nan
        out = max(out, abs(v))
    return out


@njit(cache=True, error_model="numpy")
def solve(seed, Rp, RK, RK2, pp, bp, Rf, pf, p_base, R_base, p_foot, R_foot, iterations, tolerance, max_step):
    """Per sample s: angles q (S, 6) from ``seed`` by at most ``iterations`` Newton steps (each at
    most ``max_step`` rad), stopped one step after the foot pose's error is below ``tolerance``
    (quadratic convergence: that step takes it to rounding, so the angles do not depend on where
    the tolerance cut); that error (S,) and the Jacobian (S, 6, 6) at the angles returned."""
    S = p_foot.shape[0]
    q_out = np.empty((S, 6))
    err_out = np.empty(S)
    J_out = np.empty((S, 6, 6))
    origins, axes = np.empty((6, 3)), np.empty((6, 3))
    R, E, J = np.empty((3, 3)), np.empty((3, 3)), np.empty((6, 6))
    e = np.empty(6)
    for s in range(S):
        q = seed.copy()
        error = np.inf
        polished = False
        for it in range(iterations + 1):
            foot = _frames(q, p_base[s], R_base[s], Rp, RK, RK2, pp, bp, Rf, pf, origins, axes, R)
            if it == iterations or polished:
                break  # the frames at the last step's angles
            for i in range(3):
                e[i] = p_foot[s, i] - foot[i]
                for j in range(3):  # E = R_foot Rᵀ
                    E[i, j] = R_foot[s, i, 0] * R[j, 0] + R_foot[s, i, 1] * R[j, 1] + R_foot[s, i, 2] * R[j, 2]
            # log3(E): its rotation vector, for angles below π
            cos = min(max((E[0, 0] + E[1, 1] + E[2, 2] - 1.0) / 2.0, -1.0), 1.0)
            angle = np.arccos(cos)
            sin = np.sin(angle)
            scale = angle / sin if sin > 1e-9 else 1.0 + angle * angle / 6.0
            e[3] = (E[2, 1] - E[1, 2]) / 2.0 * scale
            e[4] = (E[0, 2] - E[2, 0]) / 2.0 * scale
            e[5] = (E[1, 0] - E[0, 1]) / 2.0 * scale
            error = _absmax(e)
            polished = error < tolerance  # converged: one step more takes it to rounding
            _jacobian(origins, axes, foot, J)
            for i in range(6):
                J[i, i] += 1e-12
            step = e.copy()
            if not lu_solve(J, step):  # singular: the sample fails
                step[:] = np.nan
            factor = min(1.0, max_step / max(_absmax(step), 1e-300))
            for i in range(6):
                q[i] += step[i] * factor
        _jacobian(origins, axes, foot, J_out[s])
        q_out[s] = q
        err_out[s] = error
    return q_out, err_out, J_out


@njit(cache=True, error_model="numpy")
def above_floor(J, floor):
    """Per sample: whether J's (S, n, n) smallest singular value exceeds ``floor``, as JᵀJ - floor² I
    being positive definite (``mjtraj.linalg.cholesky`` runs through); False where J is not finite.
    A 6x6 factorization here costs well under a microsecond where LAPACK's SVD of the batch took
    ~90 µs a call with numpy's overhead."""
    S, n = J.shape[0], J.shape[1]
    out = np.zeros(S, dtype=np.bool_)
    M = np.empty((n, n))
    for s in range(S):
        if not np.all(np.isfinite(J[s])):
            continue
        for i in range(n):
            for j in range(n):
                v = 0.0
                for k in range(n):
                    v += J[s, k, i] * J[s, k, j]
                M[i, j] = v
            M[i, i] -= floor * floor
        out[s] = cholesky(M, M)
    return out
