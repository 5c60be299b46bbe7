"""Small dense strictly convex QPs by the dual active-set method of Goldfarb and Idnani (1983),
compiled (numba), for a batch of problems at once:

    min ½xᵀPx + qᵀx  s.t.  A x = b,  G x ≤ h        (P ≻ 0)

From the unconstrained minimum -P⁻¹q, it adds the equalities, then each time the most violated
inequality, dropping the active rows whose multipliers would turn negative: every iterate is
dual feasible, and the first primal feasible one is the optimum, exactly on its active set. The
factors are J = L⁻ᵀQ and R (P = LLᵀ, QR of L⁻¹ times the active normals), updated by Givens
rotations as the active set changes (the form of Goldfarb and Idnani's paper, as in quadprog).

The contact model's QP (14) and margin LP (mjtraj.contact) are of this kind, 12-25 unknowns and
50-120 rows, solved tens of thousands of times a walk where their last active set no longer
holds. piqp's interior point takes 0.3-2 ms for each, more near a sliver of a feasible set (where
it then fails at its tight tolerance and is asked again at a looser one); this takes a few tens of
µs. What it gives is the optimal active set; the solution comes from the KKT system on it
(``mjtraj.linalg.kkt_on_rows``, which also tests it). The caller (``mjtraj.contact``) keeps
piqp for the rest: a degenerate step (a row dependent on the active ones), too many steps, an
active set whose KKT system fails the test, or a QP found infeasible that the margin LP does not
find infeasible.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mjtraj.linalg import cholesky

EPS = np.finfo(np.float64).eps
ROUNDING = 1e-13  # a row counts as violated beyond this times its terms' size


@njit(cache=True)
def _add_row(R, J, d, iq, r_norm):
    """Append the normal whose Jᵀ-image is d as active row iq: rotate d's entries below iq into
    d[iq] (and J's columns alike), then R's column iq = d[:iq + 1]. The new R_norm, or -1 where
    the normal depends on the active ones (|d[iq]| at rounding)."""
    n = J.shape[0]
    for j in range(n - 1, iq, -1):
        cc, ss = d[j - 1], d[j]
        hh = np.hypot(cc, ss)
        if hh == 0.0:
            continue
        d[j] = 0.0
        ss, cc = ss / hh, cc / hh
        if cc < 0.0:
            cc, ss = -cc, -ss
            d[j - 1] = -hh
        else:
            d[j - 1] = hh
        xny = ss / (1.0 + cc)
        for k in range(n):
            t1, t2 = J[k, j - 1], J[k, j]
            J[k, j - 1] = t1 * cc + t2 * ss
            J[k, j] = xny * (t1 + J[k, j - 1]) - t2
    for i in range(iq + 1):
        R[i, iq] = d[i]
    if abs(d[iq]) <= EPS * r_norm:
        return -1.0
    return max(r_norm, abs(d[iq]))


@njit(cache=True)
def _drop_row(R, J, active, u, iq, qq):
    """Remove active row qq (of iq; the candidate at position iq moves down with the rest) and
    restore R's triangle by Givens rotations (J's columns alike)."""
    n = J.shape[0]
    for i in range(qq, iq):
        active[i] = active[i + 1]
        u[i] = u[i + 1]
    for i in range(qq, iq - 1):
        for k in range(n):
            R[k, i] = R[k, i + 1]
    active[iq] = -1
    u[iq] = 0.0
    for k in range(n):
        R[k, iq - 1] = 0.0
    iq -= 1
    for j in range(qq, iq):
        cc, ss = R[j, j], R[j + 1, j]
        hh = np.hypot(cc, ss)
        if hh == 0.0:
            continue
        cc, ss = cc / hh, ss / hh
        R[j + 1, j] = 0.0
        if cc < 0.0:
            R[j, j] = -hh
            cc, ss = -cc, -ss
        else:
            R[j, j] = hh
        xny = ss / (1.0 + cc)
        for k in range(j + 1, iq):
            t1, t2 = R[j, k], R[j + 1, k]
            R[j, k] = t1 * cc + t2 * ss
            R[j + 1, k] = xny * (t1 + R[j, k]) - t2
        for k in range(n):
            t1, t2 = J[k, j], J[k, j + 1]
            J[k, j] = t1 * cc + t2 * ss
            J[k, j + 1] = xny * (J[k, j] + t1) - t2
    return iq


@njit(cache=True)
def _directions(J, R, normal, iq, d, z, r):
    """d = Jᵀ normal, the primal step z = J[:, iq:] d[iq:] and the dual one r = R⁻¹ d[:iq]."""
    n = J.shape[0]
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += J[k, i] * normal[k]
        d[i] = acc
    for k in range(n):
        acc = 0.0
        for i in range(iq, n):
            acc += J[k, i] * d[i]
        z[k] = acc
    for i in range(iq - 1, -1, -1):
        acc = d[i]
        for j in range(i + 1, iq):
            acc -= R[i, j] * r[j]
        r[i] = acc / R[i, i]


@njit(cache=True)
def _solve(P, q, A, b, G, h, max_steps, x, u, active):
    """One problem: 0 solved, 1 infeasible, 2 degenerate (P not ≻ 0, dependent equalities, or a
    dependent row at a full step), 3 out of steps. x the solution; u[:iq] the multipliers of the
    active rows ``active[:iq]`` (equality i as -1 - i, inequality i as i), in the form
    P x + q = Σ u_k n_k with normals n = A_iᵀ and -G_iᵀ; returns (status, iq)."""
    n, ne, m = q.size, A.shape[0], G.shape[0]
    L = np.zeros((n, n))
    if ne > n or not cholesky(P, L):  # more equalities than unknowns: dependent
        return 2, 0
    J = np.zeros((n, n))  # L⁻ᵀ: column j solves Lᵀ J_j = e_j
    for j in range(n):
        J[j, j] = 1.0 / L[j, j]
        for i in range(j - 1, -1, -1):
            acc = 0.0
            for k in range(i + 1, j + 1):
                acc += L[k, i] * J[k, j]
            J[i, j] = -acc / L[i, i]
    R = np.zeros((n, n))
    d, z, r = np.zeros(n), np.zeros(n), np.zeros(n)
    normal = np.zeros(n)
    _directions(J, R, q, 0, d, z, r)  # no row active: z = J Jᵀ q = P⁻¹q
    for i in range(n):
        x[i] = -z[i]
    r_norm = 1.0
    iq = 0
    for e in range(ne):
        for k in range(n):
            normal[k] = A[e, k]
        _directions(J, R, normal, iq, d, z, r)
        zn = 0.0
        ax = 0.0
        for k in range(n):
            zn += z[k] * normal[k]
            ax += normal[k] * x[k]
        t = 0.0
        if abs(zn) > EPS * (1.0 + abs(ax)):
            t = (b[e] - ax) / zn
        for k in range(n):
            x[k] += t * z[k]
        u[iq] = t
        for k in range(iq):
            u[k] -= t * r[k]
        active[iq] = -1 - e
        r_norm = _add_row(R, J, d, iq, r_norm)
        if r_norm < 0.0:
            return 2, iq
        iq += 1
    held = np.zeros(m, dtype=np.bool_)
    for _ in range(max_steps):
        ip, worst = -1, 0.0
        for i in range(m):
            if held[i]:
                continue
            s, size = h[i], abs(h[i])
            for k in range(n):
                s -= G[i, k] * x[k]
                size = max(size, abs(G[i, k] * x[k]))
            if s < -ROUNDING * (1.0 + size) and s < worst:  # violated beyond its terms' rounding
                ip, worst = i, s
        if ip < 0:
            return 0, iq
        for k in range(n):
            normal[k] = -G[ip, k]
        u[iq] = 0.0
        active[iq] = ip
        s_ip = worst
        while True:  # steps toward row ip: partial ones drop a row, the full one adds ip
            _directions(J, R, normal, iq, d, z, r)
            t1, drop = np.inf, -1
            for k in range(ne, iq):
                if r[k] > 0.0 and u[k] / r[k] < t1:
                    t1, drop = u[k] / r[k], k
            zz, zn = 0.0, 0.0
            for k in range(n):
                zz += z[k] * z[k]
                zn += z[k] * normal[k]
            t2 = -s_ip / zn if zz > EPS and zn > 0.0 else np.inf
            t = min(t1, t2)
            if t == np.inf:
                return 1, iq
            if t2 == np.inf:  # a step in the dual space alone
                for k in range(iq):
                    u[k] -= t * r[k]
                u[iq] += t
                held[active[drop]] = False
                iq = _drop_row(R, J, active, u, iq, drop)
                continue
            for k in range(n):
                x[k] += t * z[k]
            for k in range(iq):
                u[k] -= t * r[k]
            u[iq] += t
            if t == t2:
                r_norm = _add_row(R, J, d, iq, r_norm)
                if r_norm < 0.0:
                    return 2, iq
                held[ip] = True
                iq += 1
                break
            held[active[drop]] = False
            iq = _drop_row(R, J, active, u, iq, drop)
            s_ip = h[ip]
            for k in range(n):
                s_ip -= G[ip, k] * x[k]
    return 3, iq


@njit(cache=True)
def dual_active_set(P, q, A, b, G, h, max_steps):
    """Per problem of a batch (leading axis; P (B, n, n), q (B, n), A (B, ne, n), b (B, ne),
    G (B, m, n), h (B, m)): its status as ``_solve`` gives it, and where solved (0) its optimal
    active rows of G, ``rows[k, :counts[k]]`` (counts -1 elsewhere): the table that
    ``mjtraj.linalg.kkt_on_rows`` takes, whose KKT system on them gives the solution to the
    accuracy of one elimination (here x has moved by up to -P⁻¹q, 1e5 on the margin LP: its rows
    would hold to ~1e-11 only)."""
    B, n = q.shape
    status = np.zeros(B, dtype=np.int64)
    rows = np.zeros((B, n), dtype=np.int64)
    counts = np.full(B, -1, dtype=np.int64)
    x, u = np.zeros(n), np.zeros(n + 1)
    active = np.zeros(n + 1, dtype=np.int64)
    for k in range(B):
        st, iq = _solve(P[k], q[k], A[k], b[k], G[k], h[k], max_steps, x, u, active)
        status[k] = st
        if st != 0:
            continue
        c = 0
        for i in range(iq):
            if active[i] >= 0:
                rows[k, c] = active[i]
                c += 1
        counts[k] = c
    return status, rows, counts
