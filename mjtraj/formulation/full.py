"""Full formulation (II-C): joint knots as parameters, the path constraint (12) at the knots.

p = [q_k, q̇_k, q̈_k for k = 1..N-1, t_f]: 3n(N-1) + 1 parameters (6N - 5 for the arm). The
boundary knots are fixed by (27): q_0, q_N from the inverse geometric model, at rest. Between the
knots nothing holds the path, which is why its violation shrinks only as N grows (Fig. 4).
For the legged phases the legs' existence condition (23), a bound on each knee's bend, is an
inequality here: the reduced formulation keeps it through its domain, so both solve the same
problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.formulation.base import JointSamples, TrajectoryFormulation
from mjtraj.spline import Columns, Grid, KnotLayout


@dataclass
class FullFormulation(TrajectoryFormulation):
    method = "full"

    @cached_property
    def layout(self) -> KnotLayout:
        return KnotLayout.rest_to_rest(self.phase.q_start, self.phase.q_end, self.n_phases)

    def joint_samples(self, p: np.ndarray, grid: Grid, jacobian: bool) -> JointSamples:
        X, J, columns = self.spline(grid).evaluate(p, jacobian)
        if J is None:
            return JointSamples(*X)
        return JointSamples(*X, *J, columns)

    def _criterion_and_inequalities(self, p, s: JointSamples, grid: Grid, delta: float, jacobian: bool = True):
        """The base rows, and for the legged phases (23) from the joints (``phase.leg_existence``):
        the same constraint the reduced formulation keeps through its domain."""
        f, df, c, dc, kinks = super()._criterion_and_inequalities(p, s, grid, delta, jacobian)
        if self.phase.leg_existence is None:
            return f, df, c, dc, kinks
        values, jac = self.phase.leg_existence(s.q)
        c = np.concatenate([c, values.ravel()])
        if jacobian:
            dc = np.vstack([dc, s.columns.rows(np.einsum("slj,sjw->slw", jac, s.dq))])
        return f, df, c, dc, kinks

    def _constraint_kinds(self, grid: Grid) -> list[tuple[str, slice]]:
        kinds = super()._constraint_kinds(grid)
        if self.phase.leg_existence is not None:
            end = kinds[-1][1].stop
            kinds.append(("ik_existence", slice(end, end + 2 * grid.size)))
        return kinds

    @cached_property
    def _knot_rows(self) -> np.ndarray:
        return np.arange(1, self.n_phases) * self.per_phase  # interior knots on the grid

    def equalities(self, p: np.ndarray, s: JointSamples, jacobian: bool = True):
        """(12) at the interior knots k = 1..N-1: 3 rows each (position, velocity, acceleration).

        Rows in one unit (m): velocity rows times h0, acceleration rows times h0², h0 = t_f0 / N.
        """
        k = self._knot_rows
        values, jac = self.phase.equalities(s.q[k], s.v[k], s.a[k])
        units = (self.t_f0 / self.n_phases) ** np.asarray(self.phase.equality_orders)
        values = (values * units).ravel()
        if not jacobian:
            return values, None
        dqva = np.concatenate([s.dq[k], s.dv[k], s.da[k]], axis=1)  # (K, 3n, W): the samples' own columns
        local = np.einsum("kij,kjw->kiw", jac * units[:, None], dqva)
        return values, Columns(s.columns.index[k], p.size).rows(local)
