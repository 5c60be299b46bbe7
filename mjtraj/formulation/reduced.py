"""Reduced formulation (II-D): Cartesian knots z_a as parameters, q_b by the inverse model.

p = [z_a,k, ż_a,k, z̈_a,k for k = 1..N-1, t_f]: 3 n_z (N-1) + 1 parameters (3N - 2 for the arm).
The path constraint holds exactly at every instant; the price is the existence constraint (23),
outside of which nothing is defined, so the solver must keep (23) at every trial point.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.errors import OutOfDomainError
from mjtraj.formulation.base import JointSamples, TrajectoryFormulation
from mjtraj.spline import Grid, KnotLayout, bump_knots

# (23) counts as holding up to this (the solver's inequality tolerance); the inverse model itself
# exists up to ε = 1e-3 m beyond
DOMAIN_TOLERANCE = 1e-10


@dataclass
class ReducedFormulation(TrajectoryFormulation):
    method = "reduced"
    strict: bool = True  # raise on evaluation outside (23); baselines set False (then clamped, counted)

    @cached_property
    def layout(self) -> KnotLayout:
        return KnotLayout.rest_to_rest(
            np.atleast_1d(self.phase.z_start), np.atleast_1d(self.phase.z_end), self.n_phases
        )

    def initial_guess(self) -> np.ndarray:
        """The quintic from rest to rest (III-B); a phase with an obstacle to clear
        (``initial_lift`` = (coordinate, height)) lifts that coordinate by height·64τ³(1 - τ)³ on
        the way, so the first iterate starts above it (a swing foot on the floor left the
        humanoid's single support at N = 5 in a local minimum of the constraints' maximum)."""
        p = super().initial_guess()
        lift = self.phase.initial_lift
        if lift is None:
            return p
        coordinate, height = lift
        knots = self.layout.knots(p).reshape(self.layout.fixed.shape)
        knots[:, :, coordinate] += height * bump_knots(self.n_phases, p[-1])
        return self.layout.params(knots, p[-1])

    @property
    def typical(self):
        return self.phase.z_typical

    def _z_samples(self, p, grid, jacobian):
        return self.spline(grid).evaluate(p, jacobian)

    def domain(self, p: np.ndarray, jacobian: bool = True):
        self.counters.domain_evaluations += 1
        Z, dZ, columns = self._z_samples(p, self.grid, jacobian)
        values, grad = self.phase.domain(Z[0])
        if not jacobian:
            return values.ravel(), None
        return values.ravel(), columns.rows(_times(grad, dZ[0]))

    def _domain_values(self, p, grid):
        Z, _, _ = self._z_samples(p, grid, False)
        return self.phase.domain(Z[0])[0].ravel()

    def joint_samples(self, p: np.ndarray, grid: Grid, jacobian: bool) -> JointSamples:
        Z, dZ, columns = self._z_samples(p, grid, jacobian)
        z, zd, zdd = Z
        if grid is self.grid and np.max(self.phase.domain(z)[0]) > DOMAIN_TOLERANCE:
            self.counters.out_of_domain += 1
            if self.strict:
                raise OutOfDomainError("robot function evaluated outside the existence domain (23)")
            z = self.phase.clamp(z)
        m = self.phase.task_motion(z, zd, zdd, jacobian=jacobian)
        if not jacobian:
            return JointSamples(m.q, m.qd, m.qdd)
        dz, dzd, dzdd = dZ
        dq = _times(m.dq_dz, dz)
        dv = _times(m.dqd_dz, dz) + _times(m.dq_dz, dzd)
        da = _times(m.dqdd_dz, dz) + _times(m.dqdd_dzd, dzd) + _times(m.dq_dz, dzdd)
        return JointSamples(m.q, m.qd, m.qdd, dq, dv, da, columns)


def _times(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B per sample; with one task coordinate (inner dimension 1) an outer product, broadcast:
    there matmul's per-sample loop is 3x slower than einsum, and einsum than the product."""
    return A * B if A.shape[-1] == 1 else A @ B
