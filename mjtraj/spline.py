"""Piecewise quintic Hermite trajectories on N equal phases, with t_f as a parameter (10)-(11).

Knots t_k = k t_f / N, k = 0..N, carry (x_k, ẋ_k, ẍ_k) for every coordinate. On phase k, with
h = t_f / N and s = (t - t_k) / h in [0, 1], the quintic matching the six end values is

    x(s) = Σ_r  h^r [B_r(s) x_k^(r) + E_r(s) x_{k+1}^(r)],     r = 0, 1, 2,

so that every sample of the d-th time derivative at a fixed s is Σ_r h^(r-d) P[d][r] @ knots with
constant matrices P. The grid is fixed in s, so ∂/∂t_f of any sample is explicit, and each sample
touches the knots of its own phase only (the banded structure the solver exploits).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from mjtraj.errors import ArgumentError

# Coefficients (ascending powers of s) of the six Hermite basis quintics: B_0, B_1, B_2 weigh the
# start knot's (x, h ẋ, h² ẍ), E_0, E_1, E_2 the end knot's. Solved once from the 6x6 system.
_POW = np.arange(6)


def _hermite_coefficients() -> np.ndarray:
    def row(s: float, d: int) -> np.ndarray:
        c = np.array([np.prod(np.arange(p - d + 1, p + 1)) if p >= d else 0.0 for p in _POW])
        return c * np.where(_POW >= d, float(s) ** np.maximum(_POW - d, 0), 0.0)

    conditions = np.array([row(0, 0), row(0, 1), row(0, 2), row(1, 0), row(1, 1), row(1, 2)])
    return np.linalg.solve(conditions, np.eye(6)).T  # row i: coefficients of basis i


_COEF = _hermite_coefficients()


def hermite_basis(s: np.ndarray, d: int) -> np.ndarray:
    """d-th s-derivative of the six basis quintics at s, shape (len(s), 6)."""
    s = np.asarray(s, dtype=float)
    out = np.zeros((s.size, 6))
    for p in range(d, 6):
        factor = np.prod(np.arange(p - d + 1, p + 1))
        out += np.outer(s ** (p - d), _COEF[:, p] * factor)
    return out


@dataclass(frozen=True)
class Grid:
    """Sampling instants fixed in phase fraction: phase index and s in [0, 1] per sample.

    ``per_phase`` samples per phase at s = j / per_phase (j = 0..per_phase-1), plus the final
    knot: N·per_phase + 1 samples, knots included. Quadrature weights are Simpson's rule per
    phase (per_phase even) or the trapezoid rule (odd), in units of h.

    ``extra`` instants τ = phase + s in [0, N] follow the regular samples with zero weight: the
    constraints are kept there too, the criterion's quadrature is unchanged (mjtraj.certify adds
    them where a denser grid finds a constraint exceeded between the regular samples).
    """

    n_phases: int
    per_phase: int
    extra: tuple[float, ...] = ()

    def __post_init__(self):
        if self.n_phases < 1 or self.per_phase < 1:
            raise ArgumentError("a grid needs at least one phase and one sample per phase")
        if any(not 0.0 <= tau <= self.n_phases for tau in self.extra):
            raise ArgumentError(f"extra instants must lie in [0, {self.n_phases}]")

    @cached_property
    def phase(self) -> np.ndarray:
        k = np.repeat(np.arange(self.n_phases), self.per_phase)
        extra = np.minimum(np.floor(np.asarray(self.extra, dtype=float)), self.n_phases - 1).astype(int)
        return np.concatenate([k, [self.n_phases - 1], extra])

    @cached_property
    def s(self) -> np.ndarray:
        s = np.tile(np.arange(self.per_phase) / self.per_phase, self.n_phases)
        extra = np.asarray(self.extra, dtype=float)
        return np.concatenate([s, [1.0], extra - self.phase[self.regular_size :]])

    @property
    def regular_size(self) -> int:
        """Samples of the regular grid (the extra ones follow them)."""
        return self.n_phases * self.per_phase + 1

    @property
    def size(self) -> int:
        return self.regular_size + len(self.extra)

    @property
    def tau(self) -> np.ndarray:
        """Each sample's instant in phases, phase + s, in [0, N]."""
        return self.phase + self.s

    def with_extra(self, instants) -> Grid:
        """This grid with more zero-weight instants (τ in [0, N]; repeats are dropped)."""
        known = set(self.extra) | set(self.tau[: self.regular_size].tolist())
        new = sorted({float(t) for t in instants} - known)
        return Grid(self.n_phases, self.per_phase, tuple(sorted(self.extra + tuple(new))))

    def times(self, t_f: float) -> np.ndarray:
        """Sample instants in s for a final time t_f."""
        return (self.phase + self.s) * t_f / self.n_phases

    @cached_property
    def weights(self) -> np.ndarray:
        """Quadrature weights such that ∫ f dt ≈ h Σ w_i f_i."""
        m = self.per_phase
        if m % 2 == 0:
            local = np.ones(m + 1)
            local[1:-1:2], local[2:-1:2] = 4.0, 2.0
            local /= 3.0 * m
        else:
            local = np.full(m + 1, 1.0 / m)
            local[[0, -1]] = 0.5 / m
        w = np.zeros(self.size)  # the extra instants weigh nothing
        for k in range(self.n_phases):
            w[k * m : k * m + m + 1] += local
        return w

    def denser(self, factor: int) -> Grid:
        """The same phases sampled ``factor`` times more densely (verification grid, no extras)."""
        return Grid(self.n_phases, self.per_phase * factor)


@dataclass(frozen=True)
class HermiteSampler:
    """Linear maps from knot values to samples on a grid, for derivative orders d = 0, 1, 2.

    Knots are stacked as rows 3k + r (knot k, derivative order r) of a (3(N+1), n_coord) array. A
    sample reads the 6 rows of its phase's two knots only: the maps are kept in those, (3, S, 6),
    so that sampling costs O(S) whatever N (a dense (S, 3(N+1)) map made the arm's N = 40 spend a
    fifth of its solve forming and multiplying zeros).
    """

    grid: Grid

    @cached_property
    def _basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The Hermite basis (3, S, 6) at every sample for d = 0, 1, 2 (slot 3j + r of a sample:
        knot row 3(k + j) + r of its phase k), each slot's power r - d of h, and the knot rows
        (S, 6) each sample reads."""
        g = self.grid
        basis = np.stack([hermite_basis(g.s, d) for d in range(3)])
        powers = (np.tile(np.arange(3), 2)[None, :] - np.arange(3)[:, None]).astype(float)  # (3, 6)
        rows = 3 * g.phase[:, None] + np.arange(6)[None, :]
        return basis, powers[:, None, :], rows

    def local(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """W[d] (3, S, 6), dW[d]/dh and the knot rows (S, 6) they read, for phase duration h:
        sample^(d)_s = W[d, s] @ knots[rows[s]]."""
        basis, powers, rows = self._basis
        return basis * h**powers, basis * (powers * h ** (powers - 1.0)), rows

    def sample(self, knots: np.ndarray, t_f: float) -> np.ndarray:
        """(3, S, n_coord): value, first and second time derivative at every sample."""
        W, _, rows = self.local(t_f / self.grid.n_phases)
        return np.einsum("dsj,sjc->dsc", W, knots[rows])


@dataclass(frozen=True)
class KnotLayout:
    """Which knot values are parameters: p = [knots[free] in (k, r, coord) order, t_f].

    ``fixed`` holds the values of the knots that are not parameters (boundary conditions (7)).
    """

    fixed: np.ndarray  # (N+1, 3, n_coord)
    free: np.ndarray  # bool, same shape

    @property
    def n_phases(self) -> int:
        return self.fixed.shape[0] - 1

    @property
    def n_coord(self) -> int:
        return self.fixed.shape[2]

    @property
    def n_params(self) -> int:
        return int(self.free.sum()) + 1

    @classmethod
    def rest_to_rest(cls, start: np.ndarray, end: np.ndarray, n_phases: int) -> KnotLayout:
        """Interior knots free; start and end at rest (ẋ = ẍ = 0) at the given values."""
        start, end = np.atleast_1d(start), np.atleast_1d(end)
        fixed = np.zeros((n_phases + 1, 3, start.size))
        fixed[0, 0], fixed[-1, 0] = start, end
        free = np.zeros(fixed.shape, dtype=bool)
        free[1:-1] = True
        return cls(fixed, free)

    def knots(self, p: np.ndarray) -> np.ndarray:
        """(3(N+1), n_coord) knot array for parameters p."""
        k = self.fixed.copy()
        k[self.free] = p[:-1]
        return k.reshape(-1, self.n_coord)

    def params(self, knots: np.ndarray, t_f: float) -> np.ndarray:
        """Inverse of ``knots``: the parameter vector holding these knots and t_f."""
        return np.append(np.asarray(knots).reshape(self.fixed.shape)[self.free], t_f)

    @cached_property
    def param_knot(self) -> np.ndarray:
        """Knot index of every parameter (N + 1 for t_f, which touches every sample)."""
        k, _, _ = np.nonzero(self.free)
        return np.append(k, self.n_phases + 1)

    def hessian_colors(self) -> tuple[np.ndarray, np.ndarray]:
        """Groups of parameters with disjoint Hessian columns, and the Hessian's sparsity.

        A knot's parameters act on its two phases only, so two parameters interact iff their
        knots differ by at most one (t_f interacts with all). Parameters with the same slot in
        knots k, k+3, k+6, ... share a color: 3·(parameters per knot) + 1 colors for any N.
        """
        knot = self.param_knot
        _, r, c = np.nonzero(self.free)
        slot = np.append(r * self.n_coord + c, -1)
        colors = np.where(slot >= 0, (knot % 3) * 3 * self.n_coord + slot, 9 * self.n_coord)
        near = np.abs(knot[:, None] - knot[None, :]) <= 1
        near[-1, :] = near[:, -1] = True
        return colors, near

    @cached_property
    def _free_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Row (3k + r) and coordinate of every free parameter, in parameter order."""
        k, r, c = np.nonzero(self.free)
        return 3 * k + r, c


@dataclass(frozen=True)
class Columns:
    """The parameters each sample depends on: its phase's two knots and t_f (the banded structure
    of the reduced problem, a fifth of the columns at N = 10). A per-sample Jacobian is kept in
    those columns only, (S, ..., W), and spread over all n_params at the end; ``index`` (S, W)
    names them, padded with n_params (a column that is dropped)."""

    index: np.ndarray
    n_params: int
    _flat: dict = field(default_factory=dict, compare=False, repr=False)  # R -> flat targets of (S, R, W)

    def dense(self, local: np.ndarray) -> np.ndarray:
        """(S, ..., W) -> (S, ..., n_params)."""
        shape = local.shape
        S, W, width = shape[0], shape[-1], self.n_params + 1
        R = local.size // (S * W)
        flat = self._flat.get(R)
        if flat is None:  # row s·R + r of the (S·R, width) result takes sample s's columns
            flat = (np.arange(S * R)[:, None] * width + np.repeat(self.index, R, axis=0)).ravel()
            self._flat[R] = flat
        out = np.zeros(S * R * width)
        out[flat] = local.ravel()
        return out.reshape(shape[:-1] + (width,))[..., :-1]

    def rows(self, local: np.ndarray) -> np.ndarray:
        """(S, ..., W) -> the Jacobian of the rows of every sample, sample-major: (rows, n_params)."""
        return self.dense(local).reshape(-1, self.n_params)

    def total(self, local: np.ndarray) -> np.ndarray:
        """Σ over samples of (S, W): the gradient of a sum of per-sample terms (n_params,)."""
        return np.bincount(self.index.ravel(), local.ravel(), minlength=self.n_params + 1)[:-1]

    def square(self, local: np.ndarray) -> np.ndarray:
        """Σ over samples of (S, W, W), each block in its sample's columns: the Hessian of a sum of
        per-sample terms (n_params, n_params)."""
        width = self.n_params + 1
        pairs = (self.index[:, :, None] * width + self.index[:, None, :]).ravel()
        out = np.bincount(pairs, local.ravel(), minlength=width * width).reshape(width, width)
        return out[:-1, :-1]

    def local_rows(self, *locals: np.ndarray) -> LocalRows:
        """The rows ``rows`` would make of each of ``locals`` (S, ..., W), stacked, kept in the
        samples' columns until some are read."""
        blocks = tuple((b.reshape(b.shape[0], -1, b.shape[-1]), self.index) for b in locals)
        return LocalRows(blocks, self.n_params)


@dataclass(frozen=True)
class LocalRows:
    """A Jacobian's rows kept in each sample's own columns, made dense only where read: blocks
    (S, R, W) with the (S, W) index of their columns (Columns), stacked as ``Columns.rows`` stacks
    them (block by block, sample-major), starting at row ``offset`` of ``n_rows`` (the others zero).
    The Lagrangian's gradient reads the few rows with a multiplier of thousands, for each of a
    sample Hessian's gradients, whose samples have columns of their own (S·W of them): the dense
    matrix would be 30 MB a gradient on a humanoid's single support."""

    blocks: tuple[tuple[np.ndarray, np.ndarray], ...]
    n_params: int
    offset: int = 0
    n_rows: int | None = None  # default: the blocks' own rows

    @property
    def own_rows(self) -> int:
        return sum(b.shape[0] * b.shape[1] for b, _ in self.blocks)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.own_rows if self.n_rows is None else self.n_rows), self.n_params

    @property
    def size(self) -> int:
        return self.shape[0] * self.shape[1]

    def placed(self, offset: int, n_rows: int) -> LocalRows:
        """These rows as rows offset, offset + 1, ... of a stack of n_rows."""
        return LocalRows(self.blocks, self.n_params, self.offset + offset, n_rows)

    def __getitem__(self, rows) -> np.ndarray:
        """The dense rows ``rows`` (an integer array): (rows, n_params)."""
        rows = np.asarray(rows) - self.offset
        out = np.zeros((rows.size, self.n_params + 1))
        start = 0
        for block, index in self.blocks:
            S, R, _ = block.shape
            mine = np.flatnonzero((rows >= start) & (rows < start + S * R))
            if mine.size:
                s, r = np.divmod(rows[mine] - start, R)
                out[mine[:, None], index[s]] = block[s, r]
            start += S * R
        return out[:, :-1]


@dataclass(frozen=True)
class SplineTrajectory:
    """A KnotLayout sampled on a grid: samples and their Jacobian with respect to p."""

    layout: KnotLayout
    grid: Grid

    @cached_property
    def sampler(self) -> HermiteSampler:
        if self.grid.n_phases != self.layout.n_phases:
            raise ArgumentError("grid and knot layout disagree on the number of phases")
        return HermiteSampler(self.grid)

    @cached_property
    def _local(self):
        """Per sample: its columns (knot k, k + 1 of its phase, each (r, coord), then t_f); per
        column, the slot 3j + r of the sampler's local maps it reads; which are parameters; and each
        column's coordinate as a one-hot (n_coord, 6 n_coord)."""
        lay, g = self.layout, self.grid
        nc, n_params = lay.n_coord, lay.n_params
        param = np.full(lay.fixed.shape, n_params)  # (N+1, 3, n_coord): parameter index, or the pad
        param[lay.free] = np.arange(n_params - 1)
        j, r, c = (a.ravel() for a in np.meshgrid(np.arange(2), np.arange(3), np.arange(nc), indexing="ij"))
        knot = g.phase[:, None] + j[None, :]  # (S, 6 n_coord)
        index = np.concatenate([param[knot, r[None, :], c[None, :]], np.full((g.size, 1), n_params - 1)], axis=1)
        free = index[:, :-1] < n_params
        return Columns(index, n_params), 3 * j + r, free, np.arange(nc)[:, None] == c[None, :]

    def evaluate(self, p: np.ndarray, jacobian: bool = True):
        """Samples X (3, S, n_coord) and, if asked, dX/dp in each sample's columns: (3, S,
        n_coord, W) and the Columns that name them."""
        t_f = p[-1]
        n = self.layout.n_phases
        W, dW, knot_rows = self.sampler.local(t_f / n)
        near = self.layout.knots(p)[knot_rows]  # (S, 6, n_coord): the knots each sample reads
        X = np.einsum("dsj,sjc->dsc", W, near)
        if not jacobian:
            return X, None, None
        columns, slot, free, onehot = self._local
        weights = W[:, :, slot] * free  # (3, S, 6 n_coord)
        J = np.empty(X.shape + (slot.size + 1,))
        J[..., :-1] = weights[:, :, None, :] * onehot
        J[..., -1] = np.einsum("dsj,sjc->dsc", dW, near) / n
        return X, J, columns


def bump_knots(n_phases: int, t_f: float) -> np.ndarray:
    """b(τ) = 64 τ³ (1 - τ)³ (1 at mid-time, at rest with zero acceleration at both ends) and its
    first two time derivatives at the N + 1 knots of a motion of duration t_f: (N + 1, 3)."""
    tau = np.arange(n_phases + 1) / n_phases
    return np.stack(
        [
            64 * tau**3 * (1 - tau) ** 3,
            64 * (3 * tau**2 * (1 - tau) ** 3 - 3 * tau**3 * (1 - tau) ** 2) / t_f,
            64 * (6 * tau * (1 - tau) ** 3 - 18 * tau**2 * (1 - tau) ** 2 + 6 * tau**3 * (1 - tau)) / t_f**2,
        ],
        axis=1,
    )


def quintic_knots(n_phases: int, t_f: float) -> np.ndarray:
    """s(τ) = 10τ³ - 15τ⁴ + 6τ⁵ (0 to 1, at rest with zero acceleration at both ends) and its first
    two time derivatives at the N + 1 knots of a motion of duration t_f: (N + 1, 3)."""
    tau = np.arange(n_phases + 1) / n_phases
    return np.stack(
        [
            10 * tau**3 - 15 * tau**4 + 6 * tau**5,
            (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / t_f,
            (60 * tau - 180 * tau**2 + 120 * tau**3) / t_f**2,
        ],
        axis=1,
    )
