"""The SQP's quasi-Newton matrices B of the Lagrangian: damped BFGS, and its partitioned form.

The reduced problem's Lagrangian is a sum of terms of a few parameters each: a sample's criterion,
rows and kink terms depend on its spline phase's two knots and the duration (mjtraj.spline.Columns),
and a walk's segments on their own knots. ``PartitionedBFGS`` keeps one damped-BFGS matrix per
element, the terms of the samples with the same columns (a spline phase; Griewank & Toint 1982,
"Partitioned variable metric updates for large structured optimization problems"), updated with
that element's own change of gradient, and B is their sum (``hessian = "partitioned"``). Each
element learns its curvature from every step, where one BFGS matrix over all the parameters learns
one direction a step. Paired against one matrix, with certification, one process each:

| walk | iterations | time | energy |
|---|---|---|---|
| planar, 1 step | 343 → 218 | 5.5 → 4.1 s | 77.275 → 77.261 J |
| planar, 2 steps | 531 → 294 | 17.6 → 11.8 s | 154.918 → 154.460 J |
| humanoid | 166 → 124 | 7.2 → 5.7 s | 38.087 → 38.215 J |
| Talos | 196 → 159 | 9.6 → 9.5 s | 50.803 → 50.854 J |
| G1 | 270 → 254 | 14.5 → 22.9 s | line_search_failed, not certified |

The shipped planar walk takes it. The 3D walks keep one matrix: G1's crawls from its 211th
iteration on a kink of f that the QP does not model (steps of 1e-5 of the QP's, f within 3e-7),
and the humanoid's energy is 0.34 % higher at its tolerance (0.09 % lower solved to 1e-7).

Each element starts from its samples' Gauss-Newton blocks (the problem's ``sample_curvature``).
The elements' gradients are the Lagrangian's terms grouped: a row (c, d, h or a kink term) goes to
the first element holding all its nonzero columns; what of ∇f the kink terms do not carry (nothing,
on the reduced formulation, whose criterion is its kink terms' φ) to the element holding its
columns. Where no element holds it (the kink terms not modelled: ``SQPOptions.kinks`` False),
``PartitionedBFGS.start`` returns None and the SQP keeps one matrix.
"""

from __future__ import annotations

import numpy as np

# ∇f's part outside the kink terms counts as zero in a column where it is within this of max |∇f|
# (the sums' rounding; on the reduced formulation it is 0 to 1e-16 of it)
RESIDUAL_ROUNDING = 1e-12


class DampedBFGS:
    """Damped BFGS (Powell) on the Lagrangian; identity-scaled at the first update unless started
    from a curvature matrix the problem provides."""

    def __init__(self, n: int, start: np.ndarray | None = None):
        self.B = np.eye(n) if start is None else start
        self.fresh = start is None

    def update(self, s: np.ndarray, r: np.ndarray) -> None:
        sr = float(s @ r)
        if self.fresh and sr > 1e-16:
            self.B = np.eye(s.size) * max(float(r @ r) / sr, 1e-8)
            self.fresh = False
        Bs = self.B @ s
        sBs = float(s @ Bs)
        if sBs <= 1e-300:
            return
        if sr < 0.2 * sBs:
            theta = 0.8 * sBs / (sBs - sr)
            r = theta * r + (1 - theta) * Bs
            sr = float(s @ r)
        self.B += np.outer(r, r) / sr - np.outer(Bs, Bs) / sBs
        self.B = 0.5 * (self.B + self.B.T)


class PartitionedBFGS:
    """B = Σ_k U_kᵀ B_k U_k over elements k of columns U_k, each B_k a damped BFGS (module docstring)."""

    fresh = False  # every element starts from its curvature

    def __init__(self, columns: list[np.ndarray], matrices: list[np.ndarray], n: int, residual: int):
        self.columns = columns
        self.elements = [DampedBFGS(c.size, m) for c, m in zip(columns, matrices, strict=True)]
        self.n = n
        self.residual = residual  # the element that takes ∇f's part outside the kink terms
        outside = np.ones((n, len(columns)))
        for k, c in enumerate(columns):
            outside[c, k] = 0.0
        self._outside = outside  # (n, elements): 1 where a column is not the element's
        self._B: np.ndarray | None = None

    @classmethod
    def start(cls, sample_columns, blocks: np.ndarray, scale: np.ndarray, g, kinks) -> PartitionedBFGS | None:
        """Elements from the samples' columns (``sample_columns``: Columns, padded with n_params),
        the largest sets not within another, each from its samples' blocks (S, W, W) in scaled
        variables with a ridge of 1e-3 of its largest diagonal entry (as one matrix's is); None
        where ∇f (``g``) is not carried by the kink terms and one element (module docstring)."""
        n = scale.size
        index = sample_columns.index
        member = np.zeros((index.shape[0], n + 1), dtype=bool)
        member[np.arange(index.shape[0])[:, None], index] = True
        member = member[:, :n]
        sets, first = np.unique(member, axis=0, return_inverse=True)
        first = first.ravel()  # each sample's set
        order = np.argsort(-sets.sum(axis=1), kind="stable")
        kept: list[np.ndarray] = []
        for i in order:
            if sets[i].any() and not any(np.all(e[sets[i]]) for e in kept):
                kept.append(sets[i])
        columns = [np.flatnonzero(e) for e in kept]
        starts = [np.zeros((c.size, c.size)) for c in columns]
        position = np.full((len(kept), n + 1), -1)
        for k, c in enumerate(columns):
            position[k, c] = np.arange(c.size)
        owner = [next(k for k, e in enumerate(kept) if np.all(e[sets[i]])) for i in range(len(sets))]
        for s in range(index.shape[0]):
            k = owner[first[s]]
            at = position[k, index[s]]
            keep = at >= 0
            starts[k][np.ix_(at[keep], at[keep])] += blocks[s][np.ix_(keep, keep)]
        matrices = []
        for c, B in zip(columns, starts, strict=True):
            B = B * np.outer(scale[c], scale[c])
            ridge = 1e-3 * max(float(np.max(np.diag(B), initial=0.0)), 1e-12)
            matrices.append(B + ridge * np.eye(c.size))
        out = cls(columns, matrices, n, 0)
        residual = g if kinks is None else g - kinks.jacobian.T @ kinks.slopes
        support = np.abs(residual) > RESIDUAL_ROUNDING * max(float(np.max(np.abs(g), initial=0.0)), 1e-300)
        holding = np.flatnonzero(support.astype(float) @ out._outside == 0.0)
        if not holding.size:
            return None
        out.residual = int(holding[0])
        return out

    def copy(self) -> PartitionedBFGS:
        return PartitionedBFGS(self.columns, [e.B.copy() for e in self.elements], self.n, self.residual)

    @property
    def B(self) -> np.ndarray:
        if self._B is None:
            B = np.zeros((self.n, self.n))
            for c, e in zip(self.columns, self.elements, strict=True):
                B[np.ix_(c, c)] += e.B
            self._B = B
        return self._B

    def gradients(self, lam: dict[str, np.ndarray], g, C, H, D, kinks) -> np.ndarray:
        """The elements' parts of ∇L (sqp.lagrangian_gradient), (elements, n): they sum to it."""
        out = np.zeros((len(self.columns), self.n))
        rows_weights = []
        for name, jac in (("c", C), ("d", D), ("h", H)):
            if jac is None or not jac.size:
                continue
            rows = np.flatnonzero(lam[name])
            if rows.size:
                rows_weights.append((jac[rows], lam[name][rows]))
        residual = g
        if kinks is not None:
            weights = kinks.slopes.copy()  # φ', and the QP's multiplier where it modelled the term
            modelled = lam.get("kink_rows")
            if modelled is not None and modelled.size:
                weights[modelled] = lam["kink"]
            rows_weights.append((kinks.jacobian, weights))
            residual = g - kinks.jacobian.T @ kinks.slopes
        for jac, weights in rows_weights:
            # a row's element: the first with all its nonzero columns (else the one missing fewest)
            owner = np.argmin((jac != 0.0).astype(float) @ self._outside, axis=1)
            for k in np.unique(owner):
                mine = owner == k
                out[k] += jac[mine].T @ weights[mine]
        out[self.residual] += residual
        return out

    def update(self, s: np.ndarray, old: np.ndarray, new: np.ndarray) -> None:
        """Each element's damped-BFGS update with its own step and change of gradient."""
        for c, e, a, b in zip(self.columns, self.elements, old, new, strict=True):
            e.update(s[c], b[c] - a[c])
        self._B = None
