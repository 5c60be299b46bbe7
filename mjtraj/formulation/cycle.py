"""A walking cycle as one nonlinear program: fixed-contact phases chained across contact switches.

Each segment j (a double or single support of a walk: mjtraj.phases.walk, planar or 3D) is a
reduced formulation of its own phase, with its own knots z_k = (z, ż, z̈) on N_j spline phases and its own duration
T_j. The cycle's parameter vector p holds what is free, and every segment's parameters are an
affine function of it, p_j = A_j p + b_j:

- shared parameters: the pelvis knots ((x, z, pitch), or the 6D pose in 3D) form one
  sequence across the cycle; the knot
  at a switch is the last knot of one segment and the first of the next. The pelvis, its speed
  and its acceleration are therefore continuous at every switch by construction;
- fixed values: the swing foot's knots at lift-off and landing, at rest (ż = z̈ = 0) where the
  foot is on the floor. A swing foot thus leaves and lands with zero velocity and zero
  acceleration, where the next phase holds it;
- the legs follow from the pelvis and the ankles by the same inverse model in both phases, so
  q, q̇ and q̈ (not only the pelvis) are continuous at every switch: no equality constraint is
  needed, and every iterate of the feasible solver stays a continuous walk;
- durations: every double support lasts t_ds (the last parameter), every single support
  L / speed - t_ds, so the walking speed is the task's; t_ds is bounded by fractions of a step;
- periodicity (option): the pelvis knot at the end of the cycle is the one at its start, times
  the walk's signs (its left/right mirror: the humanoid's y, roll and yaw and their rates change
  sign over a half cycle, nothing of the planar (x, z, pitch)) and moved on by the stride; the
  legs then match the start mirrored (half cycle) or as they were (full cycle). Not periodic: the
  end knots are rest states of the task.

The criterion is the sum of the segments' (28); inequalities, domains (23) and Jacobians are the
segments' stacked, chained through A_j. While a solve runs, the segments may be evaluated side by
side in several processes (mjtraj.formulation.workers), with the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, partial

import numpy as np

from mjtraj.contact import GRAVITY
from mjtraj.errors import OutOfDomainError
from mjtraj.formulation.base import Counters, Evaluation, JointSamples, Kinks, Verification
from mjtraj.formulation.reduced import ReducedFormulation
from mjtraj.formulation.workers import Workers, each_call
from mjtraj.phases.walk import Walk
from mjtraj.spline import Columns, KnotLayout, LocalRows, bump_knots, quintic_knots


@dataclass
class SegmentFormulation(ReducedFormulation):
    """A segment's reduced formulation with every knot a parameter (the cycle fixes some of them)."""

    @cached_property
    def layout(self) -> KnotLayout:
        shape = (self.n_phases + 1, 3, self.phase.n_z)
        return KnotLayout(np.zeros(shape), np.ones(shape, dtype=bool))


@dataclass
class CycleFormulation:
    """The walk's segments as one problem over p (module docstring)."""

    walk: Walk
    per_phase: int = 4
    smoothing: float = 0.01
    counters: Counters = field(default_factory=Counters)

    method = "reduced"

    def __post_init__(self):
        self.robot = self.walk.robot
        self.phase = self.walk  # what a run reads: sites, mu, f_min
        self.segments = [
            SegmentFormulation(s.phase, n_phases=s.n_phases, per_phase=self.per_phase, smoothing=self.smoothing)
            for s in self.walk.segments
        ]
        self.pool: Workers | None = None  # the processes evaluating segments while a solve runs (workers.parallel)
        self._build_maps()

    # --- the parameter vector ---------------------------------------------------------------
    def _build_maps(self) -> None:
        walk = self.walk
        K = sum(s.n_phases for s in walk.segments)  # pelvis knots 0..K
        P = walk.pelvis_dims
        index = np.full((K + 1, 3, P), -1)
        fixed = np.zeros((K + 1, 3, P))
        sign = np.ones((K + 1, 3, P))
        count = 0

        def take(n: int) -> np.ndarray:
            nonlocal count
            out = np.arange(count, count + n)
            count += n
            return out

        if walk.periodic:  # the end knot: the start's mirrored (signs) and moved on (offset)
            index[:K] = take(3 * P * K).reshape(K, 3, P)
            index[K] = index[0]
            sign[K] = walk.period_signs
            fixed[K, 0] = walk.period_offset
        else:
            index[1:K] = take(3 * P * (K - 1)).reshape(K - 1, 3, P)
            fixed[0, 0], fixed[K, 0] = walk.start, walk.end
        self.pelvis_index, self.pelvis_fixed, self.pelvis_sign = index, fixed, sign
        self.swing_index, self.swing_fixed = [], []
        for seg in walk.segments:
            if seg.kind != "single_support":
                self.swing_index.append(None)
                self.swing_fixed.append(None)
                continue
            n, W = seg.n_phases, seg.n_z - P
            si, sf = np.full((n + 1, 3, W), -1), np.zeros((n + 1, 3, W))
            si[1:n] = take(3 * W * (n - 1)).reshape(n - 1, 3, W)
            sf[0, 0], sf[n, 0] = seg.phase.z_start[P:], seg.phase.z_end[P:]
            self.swing_index.append(si)
            self.swing_fixed.append(sf)
        self.n_params = count + 1  # + t_ds
        self.knot_offsets = np.cumsum([0] + [s.n_phases for s in walk.segments])
        self.maps = []
        self._scatter = []  # per segment: local knot columns, their global columns, d t_j / d t_ds
        for j, seg in enumerate(walk.segments):
            g, n = self.knot_offsets[j], seg.n_phases
            idx, val = self.pelvis_index[g : g + n + 1], self.pelvis_fixed[g : g + n + 1]
            sgn = self.pelvis_sign[g : g + n + 1]
            if self.swing_index[j] is not None:
                idx = np.concatenate([idx, self.swing_index[j]], axis=2)
                val = np.concatenate([val, self.swing_fixed[j]], axis=2)
                sgn = np.concatenate([sgn, np.ones(self.swing_index[j].shape)], axis=2)
            idx, val, sgn = idx.ravel(), val.ravel(), sgn.ravel()  # (k, r, coord) order: KnotLayout's
            A = np.zeros((idx.size + 1, self.n_params))
            rows = np.flatnonzero(idx >= 0)
            A[rows, idx[rows]] = sgn[rows]
            b = np.append(val, 0.0)
            if seg.kind == "double_support":
                A[-1, -1] = 1.0
            else:
                A[-1, -1], b[-1] = -1.0, walk.step_time
            self.maps.append((A, b))
            self._scatter.append((rows, idx[rows], sgn[rows], A[-1, -1]))

    def _global(self, j: int, jac: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """jac @ A_j for a Jacobian with respect to segment j's parameters: A_j selects (each knot
        parameter is ± one cycle parameter or fixed, t_j is ±t_ds), so a scatter of columns (a
        segment touches each cycle parameter once); into ``out`` (zeros) where given."""
        knots, columns, signs, time_sign = self._scatter[j]
        if out is None:
            out = np.zeros(jac.shape[:-1] + (self.n_params,))
        out[..., columns] = jac[..., knots] * signs
        out[..., -1] += time_sign * jac[..., -1]
        return out

    def local(self, p: np.ndarray) -> list[np.ndarray]:
        """Every segment's parameters p_j = A_j p + b_j."""
        return [A @ p + b for A, b in self.maps]

    def _map(self, method: str, args: list[tuple]) -> list:
        """``segment.method(*args[j])`` for every segment j, by the pool's processes while a solve
        has one, else here; every call is made before the first error (in segment order) is raised."""
        if self.pool is not None:
            return self.pool.map(method, args)
        status, value = each_call(self.segments, method, [(j, j, a) for j, a in enumerate(args)])
        if status == "error":
            raise value[1]
        return value

    @property
    def lower(self) -> np.ndarray:
        lo = np.full(self.n_params, -np.inf)
        lo[-1] = self.walk.double_support_fraction_bounds[0] * self.walk.step_time
        return lo

    @property
    def upper(self) -> np.ndarray:
        hi = np.full(self.n_params, np.inf)
        hi[-1] = self.walk.double_support_fraction_bounds[1] * self.walk.step_time
        return hi

    def durations(self, p: np.ndarray) -> np.ndarray:
        return self.walk.durations(p[-1])

    def switch_times(self, p: np.ndarray) -> np.ndarray:
        """Start of every segment and the end of the cycle, s."""
        return np.concatenate([[0.0], np.cumsum(self.durations(p))])

    def duration(self, p: np.ndarray) -> float:
        return float(self.switch_times(p)[-1])

    # --- initial guess and scale ------------------------------------------------------------
    def _knot_times(self, t_ds: float) -> np.ndarray:
        times = [0.0]
        for seg, T in zip(self.walk.segments, self.walk.durations(t_ds), strict=True):
            times += list(times[-1] + T * np.arange(1, seg.n_phases + 1) / seg.n_phases)
        return np.array(times)

    def initial_guess(self) -> np.ndarray:
        """The pelvis at constant speed and height (walk.guess_pelvis); each swing ankle on a
        quintic in x and a bump in z, 1.5 clearance high mid-step, at rest at both ends."""
        walk = self.walk
        t_ds = walk.double_support_fraction * walk.step_time
        p = np.zeros(self.n_params)
        p[-1] = t_ds
        times = self._knot_times(t_ds)
        pelvis = np.zeros_like(self.pelvis_fixed)
        for k, t in enumerate(times):
            pelvis[k, 0] = walk.guess_pelvis(t)
            pelvis[k, 1] = (walk.guess_pelvis(t + 1e-3) - walk.guess_pelvis(t - 1e-3)) / 2e-3
        free = self.pelvis_index >= 0
        # the end knot is the start's mirrored and moved on: sign (start) + offset
        p[self.pelvis_index[free]] = ((pelvis - self.pelvis_fixed) * self.pelvis_sign)[free]
        for j, seg in enumerate(walk.segments):
            if self.swing_index[j] is None:
                continue
            n, T = seg.n_phases, walk.durations(t_ds)[j]
            P = walk.pelvis_dims
            ax, az = walk.swing_axes  # the swing coordinates of x and of the height
            x0, x1 = seg.phase.z_start[P + ax], seg.phase.z_end[P + ax]
            z0 = seg.phase.z_start[P + az]
            s, bump = quintic_knots(n, T).T, bump_knots(n, T).T
            knots = np.zeros((n + 1, 3, seg.n_z - P))
            knots[:, 0] = seg.phase.z_start[P:]  # the rest (lateral place, angles) as at lift-off
            for r in range(3):
                knots[:, r, ax] = (x0 if r == 0 else 0.0) + (x1 - x0) * s[r]
                knots[:, r, az] = (z0 if r == 0 else 0.0) + 1.5 * walk.clearance * bump[r]
            idx = self.swing_index[j]
            p[idx[idx >= 0]] = knots[idx >= 0]
        return p

    def scale(self) -> np.ndarray:
        """Pelvis knots: the stride (x), 0.05 m (z), 0.1 rad (pitch); swing knots: 2L, the
        clearance, 0.1 rad; per derivative order r times (knots per second)^r; t_ds: a step's time."""
        walk = self.walk
        rate = sum(s.n_phases for s in walk.segments) / walk.period
        per_order = rate ** np.arange(3)
        scale = np.ones(self.n_params)
        pelvis, swing = walk.pelvis_scale, walk.swing_scale
        for index, size in [(self.pelvis_index, pelvis)] + [(i, swing) for i in self.swing_index if i is not None]:
            values = per_order[None, :, None] * size[None, None, :] * np.ones(index.shape)
            scale[index[index >= 0]] = values[index >= 0]
        scale[-1] = walk.step_time
        return scale

    # --- the problem ------------------------------------------------------------------------
    def domain(self, p: np.ndarray, jacobian: bool = True):
        self.counters.domain_evaluations += 1
        values, grads = [], []
        for j, (d, D) in enumerate(self._map("domain", [(pj, jacobian) for pj in self.local(p)])):
            values.append(d)
            if jacobian:
                grads.append(self._global(j, D))
        return np.concatenate(values), np.concatenate(grads) if jacobian else None

    def evaluate(self, p: np.ndarray, jacobian: bool = True) -> Evaluation:
        self.counters.evaluations += 1
        self.counters.gradient_evaluations += jacobian
        f, df, c, blocks, kinks = 0.0, np.zeros(p.size), [], [], []
        try:
            evaluations = self._map("evaluate", [(pj, jacobian) for pj in self.local(p)])
        except OutOfDomainError:
            self.counters.out_of_domain += 1
            raise
        for j, e in enumerate(evaluations):
            f += e.f
            c.append(e.c)
            if jacobian:
                df += self._global(j, e.df)
                blocks.append(e.dc)  # in the segment's columns: scattered below
                kinks.append(Kinks(e.kinks.values, self._global(j, e.kinks.jacobian), e.kinks.slopes))
        dc = None
        if jacobian:  # the segments' rows, each scattered into the cycle's columns in place
            dc, start = np.zeros((sum(b.shape[0] for b in blocks), p.size)), 0
            for j, block in enumerate(blocks):
                self._global(j, block, out=dc[start : start + block.shape[0]])
                start += block.shape[0]
        empty = np.zeros((0, p.size))
        return Evaluation(
            f,
            df if jacobian else None,
            np.concatenate(c),
            dc,
            np.zeros(0),
            empty if jacobian else None,
            _joined(kinks) if jacobian else None,
        )

    # --- ∇²L from the samples' own states --------------------------------------------------
    @property
    def sample_hessian_evaluations(self) -> int:
        """What ``sample_hessian`` costs in evaluations of the cycle, with the solver's difference
        along t_ds: each segment's samples' Hessian takes 2 n_z + 1 of its own gradients, so all
        of them at most 2 n_z + 1 of the cycle's (which evaluate every segment once), and t_ds one."""
        return 2 * max(seg.layout.n_coord for seg in self.segments) + 2

    @property
    def sample_hessian_period(self) -> int:
        """The iterations between two ``sample_hessian`` (ReducedFormulation.sample_hessian_period)."""
        return max(seg.sample_hessian_period for seg in self.segments)

    def sample_hessian(self, p: np.ndarray, lagrangian, step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """∇²L over the cycle's parameters, and the parameter whose column it leaves to the solver
        (t_ds). L is the sum of the segments' Lagrangians, each over its own parameters
        p_j = A_j p + b_j, so ∇²L = Σ_j A_jᵀ ∇²L_j A_j with ∇²L_j the segment's samples' Hessian
        (ReducedFormulation.sample_hessian; its t_j row and column are zero). Segment j's rows are
        its block of the cycle's stack (``_padded``)."""
        self.counters.domain_evaluations += 1  # the rows' sizes
        local = self.local(p)
        counts = np.array(self._map("row_counts", [(pj,) for pj in local]))
        offsets = np.vstack([np.zeros(3, dtype=int), np.cumsum(counts, axis=0)])
        H = np.zeros((self.n_params, self.n_params))
        parts = [(pj, partial(_padded, lagrangian, offsets[j], offsets[-1]), step) for j, pj in enumerate(local)]
        for j, (Hj, _) in enumerate(self._map("sample_hessian", parts)):
            H += self._global(j, self._global(j, Hj.T).T)  # A_jᵀ ∇²L_j A_j
        self.counters.evaluations += self.sample_hessian_evaluations - 1  # the solver takes t_ds's
        return H, np.array([self.n_params - 1])

    def curvature(self, p: np.ndarray) -> np.ndarray:
        """Σ_j A_jᵀ B_j A_j of the segments' Gauss-Newton matrices of (28): the samples' blocks
        (``sample_curvature``) summed."""
        columns, blocks = self.sample_curvature(p)
        return columns.square(blocks)

    def sample_curvature(self, p: np.ndarray) -> tuple[Columns, np.ndarray]:
        """The segments' samples' Gauss-Newton blocks (ReducedFormulation.sample_curvature) in the
        cycle's columns: a segment's column is ± one of the cycle's or fixed (dropped), its t_j ± t_ds.
        Segments of fewer columns are padded with the dropped column n_params and zeros."""
        parts = self._map("sample_curvature", [(pj,) for pj in self.local(p)])
        width = max(columns.index.shape[1] for columns, _ in parts)
        indices, all_blocks = [], []
        for j, (columns, blocks) in enumerate(parts):
            knots, cycle_columns, signs, time_sign = self._scatter[j]
            n_local = columns.n_params
            target = np.full(n_local + 1, self.n_params)  # the segment's columns (and its padding) in the cycle's
            sign = np.zeros(n_local + 1)
            target[knots], sign[knots] = cycle_columns, signs
            target[n_local - 1], sign[n_local - 1] = self.n_params - 1, time_sign
            index = np.full((columns.index.shape[0], width), self.n_params)
            signed = np.zeros((blocks.shape[0], width, width))
            w = columns.index.shape[1]
            index[:, :w] = target[columns.index]
            signed[:, :w, :w] = blocks * (sign[columns.index][:, :, None] * sign[columns.index][:, None, :])
            indices.append(index)
            all_blocks.append(signed)
        return Columns(np.concatenate(indices), self.n_params), np.concatenate(all_blocks)

    def verify(self, p: np.ndarray, factor: int = 10) -> Verification:
        """The segments' verifications on their 10x grids: energies summed, violations maxed."""
        parts = [seg.verify(pj, factor) for seg, pj in zip(self.segments, self.local(p), strict=True)]
        kinds: dict[str, float] = {}
        for v in parts:
            for k, x in v.constraint_violation_by_kind.items():
                kinds[k] = max(kinds.get(k, 0.0), x)
        return Verification(
            energy=float(sum(v.energy for v in parts)),
            energy_smoothed=float(sum(v.energy_smoothed for v in parts)),
            path_violation=float(max(v.path_violation for v in parts)),
            constraint_violation=float(max(v.constraint_violation for v in parts)),
            constraint_violation_by_kind=kinds,
            segment_energies=tuple(float(v.energy) for v in parts),
        )

    def dense_excess(self, p: np.ndarray, factor: int = 10) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Per segment, on its grid ``factor`` times denser: instants τ and each kind's excess."""
        return [seg.dense_excess(pj, factor)[0] for seg, pj in zip(self.segments, self.local(p), strict=True)]

    def add_samples(self, instants: list) -> None:
        """Keep each segment's constraints also at its instants τ (a list per segment)."""
        for seg, taus in zip(self.segments, instants, strict=True):
            seg.add_samples([taus])

    @property
    def extra_samples(self) -> list[tuple[float, ...]]:
        return [seg.grid.extra for seg in self.segments]

    @extra_samples.setter
    def extra_samples(self, extras: list[tuple[float, ...]]) -> None:
        for seg, extra in zip(self.segments, extras, strict=True):
            seg.extra_samples = [extra]

    @property
    def n_phases(self) -> list[int]:
        return [s.n_phases for s in self.walk.segments]

    def report(self, p: np.ndarray, verification: Verification) -> dict:
        """The ``walk`` part of the optimization block: timing, cost of transport, per segment."""
        walk = self.walk
        weight = self.robot.total_mass * GRAVITY
        starts, durations = self.switch_times(p), self.durations(p)
        segments = []
        for j, seg in enumerate(self.segments):
            segments.append(
                {
                    "kind": walk.segments[j].kind,
                    "start": float(starts[j]),
                    "duration": float(durations[j]),
                    "phases": seg.n_phases,
                    "energy": verification.segment_energies[j],
                }
            )
        energy = verification.energy
        return {
            "steps": walk.steps,
            "step_length": walk.step,
            "speed": walk.speed,
            "periodic": walk.periodic,
            "distance": walk.stride,
            "period": self.duration(p),
            "double_support_time": float(p[-1]),
            "single_support_time": float(walk.step_time - p[-1]),
            "energy_per_metre": energy / walk.stride,  # J/m
            "cost_of_transport": energy / (weight * walk.stride),  # E / (m g d)
            "segments": segments,
        }

    # --- the plan ---------------------------------------------------------------------------
    def segment_motion(self, p: np.ndarray, factor: int = 10) -> list[tuple[np.ndarray, JointSamples, object]]:
        """Per segment on its grid ``factor`` times denser: times in the cycle, joint samples, and
        the phase's dynamics (torques, contact forces)."""
        out = []
        starts = self.switch_times(p)
        for seg, pj, t0 in zip(self.segments, self.local(p), starts, strict=False):
            grid = seg.grid.denser(factor)
            s, dyn = seg.torques(pj, grid)
            out.append((t0 + grid.times(pj[-1]), s, dyn))
        return out

    def joint_motion(self, p: np.ndarray, factor: int = 10) -> tuple[np.ndarray, np.ndarray]:
        """Times (S,) and joint positions (S, nq) along the cycle, the switch samples once."""
        parts = self.segment_motion(p, factor)
        t = np.concatenate([parts[0][0]] + [t[1:] for t, _, _ in parts[1:]])
        q = np.concatenate([parts[0][1].q] + [s.q[1:] for _, s, _ in parts[1:]])
        return t, q

    def plan_arrays(self, p: np.ndarray, factor: int = 10, periods: int = 1) -> dict[str, np.ndarray]:
        """The plan on the 10x grids, over ``periods`` repetitions of the optimized steps (each
        repetition mirrored for a half cycle and moved on by the stride).

        A sample at a switch appears once, as the end of the segment before it (its torques and
        forces are that segment's; those of the next start one sample later). Forces are given at
        every contact point of the walk, (f_x, f_z) in world coordinates, zero where the point is
        off the floor, with ``contact_active`` (S, 4) saying which are on it."""
        walk = self.walk
        sites = walk.sites
        t_all, q_all, v_all, a_all, u_all, f_all, on_all, seg_all = [], [], [], [], [], [], [], []
        for j, (t, s, dyn) in enumerate(self.segment_motion(p, factor)):
            first = 0 if j == 0 else 1
            phase = walk.segments[j].phase
            cols = [sites.index(x) for x in phase.sites]
            k = phase.contact.dim
            f = np.zeros((len(t), len(sites), k))
            f[:, cols] = dyn.forces.reshape(len(t), len(cols), k)
            on = np.zeros((len(t), len(sites)), dtype=bool)
            on[:, cols] = True
            for store, x in zip(
                (t_all, q_all, v_all, a_all, u_all, f_all, on_all), (t, s.q, s.v, s.a, dyn.u, f, on), strict=True
            ):
                store.append(x[first:])
            seg_all.append(np.full(len(t) - first, j))
        t, q, v, a, u, f, on, seg = (
            np.concatenate(x) for x in (t_all, q_all, v_all, a_all, u_all, f_all, on_all, seg_all)
        )
        period = self.duration(p)
        reps = {k: [] for k in ("t", "q", "qd", "qdd", "u", "f", "on", "seg")}
        for r in range(periods):
            mirrored = walk.steps == 1 and r % 2 == 1
            qr, vr, ar, ur, fr, onr = walk.mirror(q, v, a, u, f, on) if mirrored else (q, v, a, u, f, on)
            qr = walk.moved_on(qr, r * walk.stride)
            first = 0 if r == 0 else 1
            for key, x in zip(
                reps, (t + r * period, qr, vr, ar, ur, fr, onr, seg + r * len(self.segments)), strict=True
            ):
                reps[key].append(x[first:])
        out = {k: np.concatenate(x) for k, x in reps.items()}
        kinds = [s.kind for s in walk.segments] * periods
        starts = np.concatenate([self.switch_times(p)[:-1] + r * period for r in range(periods)])
        return {
            "t": out["t"],
            "q": out["q"],
            "qd": out["qd"],
            "qdd": out["qdd"],
            "u": out["u"],
            "params": p,
            "joint_names": np.array(self.robot.pin_model.names[1:]),
            "actuated_joints": np.array(self.robot.actuated_joints),
            "contact_sites": np.array(sites),
            "mu": np.array(walk.mu),
            "f_min": np.array(walk.f_min),
            "contact_forces": out["f"],
            "contact_active": out["on"],
            "segment": out["seg"],  # index of the segment each sample belongs to
            "segment_kinds": np.array(kinds),
            "segment_start": starts,
            "period": np.array(period),
            "stride": np.array(walk.stride),
        }


def _padded(lagrangian, before: np.ndarray, total: np.ndarray, df, dc, dh, dd, kinks: Kinks) -> np.ndarray:
    """``lagrangian`` of one segment's Jacobians: its rows c, d and kink terms (counts ``total``
    in the cycle's stack, the segment's from ``before``) among zero rows for the other segments'."""

    def rows(block, k: int):
        if isinstance(block, LocalRows):
            return block.placed(before[k], total[k])
        out = np.zeros((total[k],) + block.shape[1:])
        out[before[k] : before[k] + block.shape[0]] = block
        return out

    kinks = Kinks(rows(kinks.values, 2), rows(kinks.jacobian, 2), rows(kinks.slopes, 2))
    return lagrangian(df, rows(dc, 0), dh, rows(dd, 1), kinks)


def _joined(kinks: list[Kinks]) -> Kinks:
    """The segments' kink terms as one (their Jacobians already over the cycle's parameters)."""
    return Kinks(
        np.concatenate([k.values for k in kinks]),
        np.concatenate([k.jacobian for k in kinks]),
        np.concatenate([k.slopes for k in kinks]),
    )
