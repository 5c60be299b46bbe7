"""Reduced formulation (II-D): Cartesian knots z_a as parameters, q_b by the inverse model.

p = [z_a,k, ż_a,k, z̈_a,k for k = 1..N-1, t_f]: 3 n_z (N-1) + 1 parameters (3N - 2 for the arm).
The path constraint holds exactly at every instant; the price is the existence constraint (23),
outside of which nothing is defined, so the solver must keep (23) at every trial point.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj import criteria
from mjtraj.errors import OutOfDomainError
from mjtraj.formulation.base import JointSamples, Kinks, TrajectoryFormulation, slot_scale
from mjtraj.spline import Columns, Grid, KnotLayout, LocalRows, bump_knots

# (23) counts as holding up to this (the solver's inequality tolerance); the inverse model itself
# exists up to ε = 1e-3 m beyond
DOMAIN_TOLERANCE = 1e-10
# a Hessian's gradients are shared with the solve's other processes where doing them here would
# take longer than this (a fork costs ~20 ms once, an exchange well under 1 ms): not on the arm
SPREAD_SECONDS = 0.05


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
        return self._joint_samples_at((z, zd, zdd), dZ, columns, jacobian)

    def _joint_samples_at(self, Z, dZ, columns, jacobian: bool) -> JointSamples:
        """(q, q̇, q̈) at the task samples Z = (z, ż, z̈) and, if asked, their Jacobians (21)-(22)
        through dZ (3, S, n_z, W), the task samples' Jacobian in the columns ``columns`` names."""
        m = self.phase.task_motion(*Z, jacobian=jacobian)
        if not jacobian:
            return JointSamples(m.q, m.qd, m.qdd)
        dz, dzd, dzdd = dZ
        dq = _times(m.dq_dz, dz)
        dv = _times(m.dqd_dz, dz) + _times(m.dq_dz, dzd)
        da = _times(m.dqdd_dz, dz) + _times(m.dqdd_dzd, dzd) + _times(m.dq_dz, dzdd)
        return JointSamples(m.q, m.qd, m.qdd, dq, dv, da, columns)

    # --- ∇²L from the samples' own states --------------------------------------------------
    @property
    def sample_hessian_evaluations(self) -> int:
        """What ``sample_hessian`` costs, with the solver's difference along t_f: one gradient
        at the samples' states, one per slot (order z or ż, coordinate) of a sample, one along t_f."""
        return 2 * self.layout.n_coord + 2

    @property
    def sample_hessian_period(self) -> int:
        """The iterations from one ``sample_hessian`` to the next (BFGS between): 3 n_z + 2, what it
        costs with its z̈ columns by differences too. Refreshed every 2 n_z + 2 (its cost), the Talos
        double support's end crawls (steps of 1e-12, 64 iterations and 1206 evaluations to
        line_search_failed, against 35 and 225 to convergence at the same 83.0457 J)."""
        return 3 * self.layout.n_coord + 2

    def sample_hessian(self, p: np.ndarray, lagrangian, step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """∇²L over the knot parameters, and the parameters whose columns it leaves to the solver
        (t_f). ``lagrangian(df, dc, dh, dd, kinks)`` is the solver's ∇L from the criterion's,
        the rows' and the kink terms' Jacobians in any columns. L is a sum over samples of terms
        ℓ_s(Z_s, t_f) of the sample's own state Z_s = (z, ż, z̈), and Z_s is linear in the knots:
        ∇²_KK L = Σ_s J_sᵀ ∇²ℓ_s J_s. Each ∇²ℓ_s (3 n_z square) has its z and ż columns from
        differences of the samples' gradients, all samples moved at once along one slot: 2 n_z + 1
        evaluations for any N, against 9 n_z + 1 for the knots' colors; a sample whose moved z
        would leave (23) is moved the other way, or not at all (its column then zero). Its z̈
        columns: by symmetry off the z̈ block, and that block exactly (``_acceleration_block``)."""
        Z, dZ, columns = self._z_samples(p, self.grid, True)
        t_f, (_, S, nz) = float(p[-1]), Z.shape
        scale = slot_scale(self.layout, self.t_f0, self.typical)
        trials, moves = [Z], []
        for r in range(2):
            for c in range(nz):
                moved = np.full(S, step * scale[r, c])
                if r == 0:  # (23) depends on z alone
                    for sign in (-1.0, 0.0):
                        trial = Z[0].copy()
                        trial[:, c] += moved
                        outside = np.max(self.phase.domain(trial)[0], axis=1, initial=-np.inf) > DOMAIN_TOLERANCE
                        moved[outside] *= sign
                trial = Z.copy()
                trial[r, :, c] += moved
                trials.append(trial)
                moves.append(moved)
        (base, block), *gradients = self._gradients(trials, t_f, lagrangian)
        local = np.zeros((S, 3 * nz, 3 * nz))
        for k, (moved, gradient) in enumerate(zip(moves, gradients, strict=True)):  # slot k = r n_z + c
            on = moved != 0.0
            local[on, :, k] = (gradient[on] - base[on]) / moved[on, None]
        acc = slice(2 * nz, 3 * nz)
        local[:, : 2 * nz, acc] = local[:, acc, : 2 * nz].transpose(0, 2, 1)
        local[:, acc, acc] = block
        local = 0.5 * (local + local.transpose(0, 2, 1))
        J = dZ[..., :-1].transpose(1, 0, 2, 3).reshape(S, 3 * nz, -1)  # the knots' columns of each sample
        blocks = J.transpose(0, 2, 1) @ local @ J
        n = self.n_params
        knots = Columns(columns.index[:, :-1], n)  # padded with n: a column that is dropped
        return knots.square(blocks), np.array([n - 1])

    def row_counts(self, p: np.ndarray) -> tuple[int, int, int]:
        """How many inequality rows c, domain rows d and kink terms an evaluation at p has (the
        sizes of ``evaluate``'s and ``domain``'s outputs)."""
        c = self._constraint_kinds(self.grid)[-1][1].stop
        kinks = int(np.count_nonzero(self.grid.weights > 0.0)) * self.robot.actuated_v_index.size
        return c, self.domain(p, jacobian=False)[0].size, kinks

    def _gradients(self, trials: list[np.ndarray], t_f: float, lagrangian) -> list:
        """``_sample_gradients`` at each of the samples' states ``trials``, the first with its
        ``_acceleration_block``, each from the contact model's memory as it is now, which is as
        before afterwards (their failures counted): no trial depends on another, so the processes
        of a solve may share them (``pool.spread``: mjtraj.formulation.workers) with the same
        numbers, once the first alone took long enough (SPREAD_SECONDS) to pay for them."""
        n = len(trials)
        self.counters.evaluations += n
        self.counters.gradient_evaluations += n
        memory = self.memory()
        args = [(Z, t_f, lagrangian, memory) for Z in trials]
        start = time.perf_counter()
        out = [self.trial_gradients(*args[0], second=True)]
        if self.pool is not None and (time.perf_counter() - start) * (n - 1) > SPREAD_SECONDS:
            out += self.pool.spread("trial_gradients", args[1:])
        else:
            out += [self.trial_gradients(*a) for a in args[1:]]
        self.recall(memory)
        if memory is not None:
            self.phase.contact.failures += sum(failures for _, failures in out)
        return [gradient for gradient, _ in out]

    def trial_gradients(self, Z: np.ndarray, t_f: float, lagrangian, memory, second: bool = False) -> tuple:
        """``_sample_gradients`` at Z from the contact model's ``memory`` (with ``second``, also its
        ``_acceleration_block``), and the samples whose QP (14) failed on the way (``_gradients``)."""
        self.recall(memory)
        gradient = self._sample_gradients(Z, t_f, lagrangian, second)
        return gradient, 0 if memory is None else self.phase.contact.failures - memory.failures

    def _sample_gradients(self, Z: np.ndarray, t_f: float, lagrangian, second: bool = False):
        """∇ℓ_s with respect to each sample's own (z, ż, z̈) (slot r·n_z + coordinate): (S, 3 n_z).
        The criterion, rows and domain as ``evaluate`` and ``domain`` make them, with each sample's
        columns its own (and t_f's last, dropped). With ``second``, also ``_acceleration_block``."""
        _, S, nz = Z.shape
        W = 3 * nz
        dZ = np.zeros((3, S, nz, W + 1))  # each sample's Z in its own columns: identity blocks
        for r in range(3):
            dZ[r, :, np.arange(nz), r * nz + np.arange(nz)] = 1.0
        index = np.concatenate([np.arange(S * W).reshape(S, W), np.full((S, 1), S * W)], axis=1)
        columns = Columns(index, S * W + 1)
        samples = self._joint_samples_at(Z, dZ, columns, True)
        dyn = self._dynamics(samples, self.grid, True)
        duration = np.array([t_f])  # what the criterion reads of p
        _, df, _, dc, kinks = self._criterion_and_inequalities(
            duration, samples, self.grid, self.smoothing, local=True, dyn=dyn
        )
        _, grad = self.phase.domain(Z[0])
        dd = columns.local_rows(_times(grad, dZ[0]))
        gradient = lagrangian(df, dc, np.zeros((0, df.size)), dd, kinks)[:-1].reshape(S, W)
        if not second:
            return gradient
        return gradient, self._acceleration_block(samples, dyn, kinks, lagrangian, t_f, nz)

    def _acceleration_block(self, samples: JointSamples, dyn, kinks, lagrangian, t_f: float, nz: int) -> np.ndarray:
        """∇²ℓ_s over each sample's z̈ (S, n_z, n_z), exactly. z̈ moves q̈ = h1 z̈ + h2[ż, ż] alone,
        affinely, hence the torques u = τ_a - J_aᵀ f affinely too (RNEA is affine in q̈, and QP (14)'s
        forces in τ on its active set), with U = ∂u/∂z̈; every row is affine in u (the envelope (25))
        or free of it (limits, clearances, the domain), the margin LP's t* piecewise linear but for
        its 1e-5 quadratic term. What bends is each term φ(P) of (28), P = R u²/K² + u θ̇:
        ∂²P/∂z̈² = (2R/K²) UᵀU with ∂P/∂z̈ = (2R u/K² + θ̇) U, so with e = h w P the block is
        Σ_j ω_j h w (2R_j/K_j²) U_jᵀU_j + (the unmodelled terms) h w φ''(P) ∂P∂Pᵀ, ω a term's
        weight in ∇L: its QP multiplier where the QP modelled it, else φ'(P). ω and which terms
        are modelled are read off ``lagrangian`` itself, which is linear in the Jacobians: given the
        terms' identity as their Jacobian it returns Σ_modelled (multiplier - slope) e_k."""
        motors, va = self.robot.motors, self.robot.actuated_v_index
        weighed = self.grid.weights > 0.0
        U = self._chain(dyn.du, samples)[weighed][..., 2 * nz : 3 * nz]  # (S_w, n_u, n_z)
        Sw, nu = U.shape[:2]
        K = Sw * nu
        identity = LocalRows(((np.broadcast_to(np.eye(nu), (Sw, nu, nu)), np.arange(K).reshape(Sw, nu)),), K)
        none = LocalRows((), K)

        def modelled(slopes: np.ndarray) -> np.ndarray:  # Σ_modelled (multiplier - slope) e_k, per term
            terms = Kinks(kinks.values, identity, slopes)
            return lagrangian(np.zeros(K), none, np.zeros((0, K)), none, terms).reshape(Sw, nu)

        h = t_f / self.n_phases
        hw = h * self.grid.weights[weighed, None]
        slopes = kinks.slopes.reshape(Sw, nu)
        joule = hw * (slopes + modelled(kinks.slopes)) * 2.0 * motors.resistance / motors.kem**2
        block = np.zeros((samples.q.shape[0], nz, nz))
        block[weighed] = np.einsum("sj,sja,sjb->sab", joule, U, U)
        if self.smoothing > 0.0:
            u, v = dyn.u[weighed], samples.v[weighed][:, va]
            power = criteria.joint_power(u, v, motors.resistance, motors.kem)
            _, bend = criteria.smooth_max0_derivatives(power, self.smoothing)
            unmodelled = 1.0 - (modelled(np.zeros(K)) - modelled(np.ones(K)))
            dP = (2.0 * motors.resistance * u / motors.kem**2 + v)[..., None] * U
            block[weighed] += np.einsum("sj,sja,sjb->sab", hw * bend * unmodelled, dP, dP)
        return block


def _times(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B per sample; with one task coordinate (inner dimension 1) an outer product, broadcast:
    there matmul's per-sample loop is 3x slower than einsum, and einsum than the product."""
    return A * B if A.shape[-1] == 1 else A @ B
