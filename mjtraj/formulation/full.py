"""Full formulation (II-C): joint knots as parameters, the path constraint (12) at the knots.

p = [q_k, q̇_k, q̈_k for k = 1..N-1, t_f]: 3n(N-1) + 1 parameters (6N - 5 for the arm). The
boundary knots are fixed by (27): q_0, q_N from the inverse geometric model, at rest. Between the
knots nothing holds the path, which is why its violation shrinks only as N grows (Fig. 4).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.formulation.base import JointSamples, TrajectoryFormulation
from mjtraj.spline import Grid, KnotLayout


@dataclass
class FullFormulation(TrajectoryFormulation):
    method = "full"

    @cached_property
    def layout(self) -> KnotLayout:
        return KnotLayout.rest_to_rest(self.phase.q_start, self.phase.q_end, self.n_phases)

    @property
    def n_params(self) -> int:
        return self.layout.n_params

    def initial_guess(self) -> np.ndarray:
        """One quintic from the initial to the final joint state over t_f0 (section III-B)."""
        return _quintic_guess(self.layout, self.t_f0)

    def scale(self) -> np.ndarray:
        return _knot_scale(self.layout, self.t_f0)

    def joint_samples(self, p: np.ndarray, grid: Grid, jacobian: bool) -> JointSamples:
        X, J = self.spline(grid).evaluate(p, jacobian)
        if J is None:
            return JointSamples(*X)
        return JointSamples(*X, *J)

    @cached_property
    def _knot_rows(self) -> np.ndarray:
        return np.arange(1, self.n_phases) * self.per_phase  # interior knots on the grid

    def equalities(self, p: np.ndarray, s: JointSamples, jacobian: bool = True):
        """(12) at the interior knots k = 1..N-1: 3 rows each (position, velocity, acceleration).

        Rows in one unit (m): velocity rows times h0, acceleration rows times h0², h0 = t_f0 / N.
        """
        k = self._knot_rows
        values, jac = self.phase.equalities(s.q[k], s.v[k], s.a[k])
        units = (self.t_f0 / self.n_phases) ** np.arange(3)
        values = (values * units).ravel()
        if not jacobian:
            return values, None
        dqva = np.concatenate([s.dq[k], s.dv[k], s.da[k]], axis=1)  # (K, 3n, P)
        return values, np.einsum("kij,kjp->kip", jac * units[:, None], dqva).reshape(-1, p.size)


def _quintic_guess(layout: KnotLayout, t_f: float) -> np.ndarray:
    """Knots sampled from x(τ) = x0 + (x_N - x0)(10τ³ - 15τ⁴ + 6τ⁵), rest to rest."""
    n = layout.n_phases
    start, end = layout.fixed[0, 0], layout.fixed[-1, 0]
    tau = np.arange(n + 1) / n
    shape = np.stack(
        [
            10 * tau**3 - 15 * tau**4 + 6 * tau**5,
            (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / t_f,
            (60 * tau - 180 * tau**2 + 120 * tau**3) / t_f**2,
        ],
        axis=1,
    )
    knots = shape[:, :, None] * (end - start)[None, None, :]
    knots[:, 0] += start
    return layout.params(knots, t_f)


def _knot_scale(layout: KnotLayout, t_f: float, typical=None) -> np.ndarray:
    """Scale of a knot value of order r: span of its coordinate times (N / t_f)^r; t_f: t_f0.

    The span is the distance between the rest states, at least ``typical`` (a magnitude per
    coordinate for those that do not move between them; 1 where none is given)."""
    span = np.abs(layout.fixed[-1, 0] - layout.fixed[0, 0])
    floor = np.ones_like(span) if typical is None else np.asarray(typical, dtype=float)
    span = np.maximum(span, floor) if typical is not None else np.where(span > 1e-9, span, 1.0)
    per_order = (layout.n_phases / t_f) ** np.arange(3)
    scale = span[None, None, :] * per_order[None, :, None] * np.ones(layout.fixed.shape)
    return np.append(scale[layout.free], t_f)
