"""A planar walk: fixed-contact phases chained across contact switches (docs/method.md, Walks).

The feet start with the left ankle at x = 0 (rear) and the right at x = L (front). One step is a
double support (the weight goes from the rear foot to the front one) and a single support on
the front foot, during which the rear foot swings 2L forward and lands in front. ``steps`` = 1
is the half cycle (the next step is its mirror image: left and right swapped, L further on);
``steps`` = 2 is the full cycle DS → SS (left swing) → DS → SS (right swing).

Each phase keeps its own reduced parametrization (double_support: pelvis (x, z, pitch);
single_support: pelvis + swing ankle (x, z, pitch)); how they are chained is the formulation's
(mjtraj.formulation.cycle). Here: the phases, where the feet are, the durations the walking
speed allows, and the left/right mirror that turns one step into the next.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.errors import TaskError
from mjtraj.model import Robot
from mjtraj.phases.double_support import DoubleSupport
from mjtraj.phases.single_support import SingleSupport


@dataclass(frozen=True)
class Segment:
    """One fixed-contact phase of the walk with its number of spline phases N_j."""

    kind: str  # "double_support" | "single_support"
    phase: DoubleSupport | SingleSupport
    n_phases: int

    @property
    def n_z(self) -> int:
        return self.phase.n_z


@dataclass(frozen=True)
class PlanarWalk:
    """Step length ``step`` (m) at ``speed`` (m/s) over ``steps`` steps (1: half cycle, 2: full).

    Periodic: the state at the end is the state at the start, mirrored ``steps`` times and moved
    on by ``steps`` L (the pelvis knots of the end are those of the start). Not periodic: the
    pelvis starts and ends at rest at ``start`` and ``end`` (x, z, pitch).
    """

    robot: Robot
    mu: float
    f_min: float
    epsilon: float
    step: float = 0.3  # m
    speed: float = 0.4  # m/s, mean over the cycle
    steps: int = 1
    periodic: bool = True
    clearance: float = 0.05  # m
    height: float = 0.6  # m, pelvis height of the initial guess (and of the default rest states)
    double_support_fraction: float = 0.25  # of a step's time, initial guess
    double_support_fraction_bounds: tuple[float, float] = (0.1, 0.5)
    double_support_phases: int = 4
    single_support_phases: int = 6
    start: tuple[float, float, float] | None = None  # pelvis at rest, not periodic
    end: tuple[float, float, float] | None = None

    pelvis_dims = 3  # (x, z, pitch): the first coordinates of every phase's z
    swing_axes = (0, 1)  # the swing ankle's x and height among its coordinates (x, z, pitch)

    def __post_init__(self):
        if self.steps not in (1, 2):
            raise TaskError(f"walk.steps = {self.steps}: must be 1 (half cycle, mirrored) or 2 (full cycle)")
        if not self.speed > 0:
            raise TaskError(f"walk.speed = {self.speed}: must be positive (m/s)")
        lo, hi = self.double_support_fraction_bounds
        if not 0 < lo < hi < 1:
            raise TaskError(f"walk.double_support_fraction_bounds = [{lo}, {hi}]: need 0 < low < high < 1")
        if not lo <= self.double_support_fraction <= hi:
            raise TaskError(
                f"walk.double_support_fraction = {self.double_support_fraction}: outside its bounds [{lo}, {hi}]"
            )
        if not self.periodic and (self.start is None or self.end is None):
            raise TaskError("walk.start, walk.end: a walk that is not periodic needs its pelvis rest states")
        self._check_feet()
        self.segments  # the phases check the reach of the legs  # noqa: B018

    def _check_feet(self) -> None:
        """The feet must not overlap: a step is at least a foot's length (heel to toe)."""
        foot = max(f.length for f in self.robot.feet.values())
        if self.step < foot:
            raise TaskError(
                f"walk.step = {self.step}: the feet overlap (a foot is {foot:.3g} m long; a step is at least that)"
            )

    def _reach_error(self, t: float, exc: TaskError) -> TaskError:
        """A phase's reach error, said in the walk's own keys."""
        reason = str(exc).split(": ", 1)[-1]
        return TaskError(
            f"walk.height = {self.height}, walk.step = {self.step}: the initial guess (the pelvis at constant "
            f"height and speed) is out of the legs' reach at t = {t:.3g} s ({reason.split('(')[-1]}"
        )

    # --- timing -----------------------------------------------------------------------------
    @property
    def step_time(self) -> float:
        """Time of one step (one double and one single support), s: L / speed."""
        return self.step / self.speed

    @property
    def period(self) -> float:
        return self.steps * self.step_time

    @property
    def stride(self) -> float:
        """How far the pelvis moves over the optimized steps, m."""
        return self.steps * self.step

    def durations(self, t_ds: float) -> np.ndarray:
        """Duration of every segment for a double-support time t_ds (the one duration parameter)."""
        return np.tile([t_ds, self.step_time - t_ds], self.steps)

    # --- the phases -------------------------------------------------------------------------
    @cached_property
    def guess_pelvis_x0(self) -> float:
        """Pelvis x at t = 0 for a constant speed with single support centred on the stance ankle."""
        return 0.5 * self.step * (1.0 - self.double_support_fraction)

    def guess_pelvis(self, t: float) -> np.ndarray:
        """The initial guess of the pelvis at time t: constant speed, constant height, upright
        (periodic); from ``start`` to ``end`` at constant speed otherwise."""
        if self.periodic:
            return np.array([self.guess_pelvis_x0 + self.speed * t, self.height, 0.0])
        tau = t / self.period
        return np.asarray(self.start) + tau * (np.asarray(self.end) - np.asarray(self.start))

    @cached_property
    def segments(self) -> tuple[Segment, ...]:
        """Double and single supports in turn; each single support swings the rear foot 2L on."""
        feet = self._initial_feet()
        rear = "l"
        out, t = [], 0.0
        t_ds = self.double_support_fraction * self.step_time
        for kind, duration in zip(("double_support", "single_support") * self.steps, self.durations(t_ds), strict=True):
            start, end = (tuple(float(x) for x in self.guess_pelvis(s)) for s in (t, t + duration))
            front = "r" if rear == "l" else "l"
            try:
                if kind == "double_support":
                    # the weight goes from the rear foot (it lifts off next) to the front one (it
                    # landed at the start, but for the first phase of a walk from rest)
                    landing = front if (self.periodic or out) else None
                    phase = self._double_support(dict(feet), start, end, (landing, rear))
                    n = self.double_support_phases
                else:
                    phase = self._single_support(front, feet[front], feet[rear], start, end)
                    n = self.single_support_phases
                    feet[rear] = self._stepped(feet[rear])
                    rear = front
            except TaskError as exc:
                raise self._reach_error(t, exc) from None
            out.append(Segment(kind, phase, n))
            t += duration
        return tuple(out)

    # the planar phases; HumanoidWalk has its own
    def _initial_feet(self) -> dict:
        """Where each foot is at the start: its ankle x."""
        return {"l": 0.0, "r": self.step}

    def _stepped(self, foot):
        """A foot's place after it swung: 2L further on."""
        return foot + 2 * self.step

    @property
    def _common(self) -> dict:
        return dict(robot=self.robot, mu=self.mu, f_min=self.f_min, epsilon=self.epsilon)

    def _double_support(self, feet: dict, start, end, transfer) -> DoubleSupport:
        return DoubleSupport(ankle_x=(feet["l"], feet["r"]), start=start, end=end, transfer=transfer, **self._common)

    def _single_support(self, stance: str, stance_foot, swing_foot, start, end) -> SingleSupport:
        return SingleSupport(
            stance=stance,
            stance_x=stance_foot,
            swing_x=swing_foot,
            step=2 * self.step,
            clearance=self.clearance,
            profile="sin",
            start=start,
            end=end,
            **self._common,
        )

    @property
    def pelvis_scale(self) -> np.ndarray:
        """Typical magnitudes of the pelvis coordinates (the solver's scaling)."""
        return np.array([max(self.stride, 0.05), 0.05, 0.1])

    @property
    def swing_scale(self) -> np.ndarray:
        return np.array([2 * self.step, max(self.clearance, 0.02), 0.1])

    @property
    def period_signs(self) -> np.ndarray:
        """The end pelvis knot = signs × the start's + period_offset: a sagittal plane mirrors
        nothing of (x, z, pitch)."""
        return np.ones(3)

    @property
    def period_offset(self) -> np.ndarray:
        return np.array([self.stride, 0.0, 0.0])

    # --- left/right symmetry ----------------------------------------------------------------
    @cached_property
    def _other_joint(self) -> dict[str, str]:
        """Each leg joint's counterpart on the other leg (the same hinge of the chain); the root's
        joints are their own."""
        legs = self.robot.legs
        pairs = {a: b for a, b in zip(legs["l"], legs["r"], strict=True)}
        return pairs | {b: a for a, b in pairs.items()}

    @cached_property
    def mirror_q(self) -> np.ndarray:
        """Permutation of q (= of q̇: the planar model has no free joint) swapping the legs."""
        model = self.robot.pin_model
        perm = np.arange(model.nq)
        for a, b in self._other_joint.items():
            perm[model.joints[model.getJointId(a)].idx_q] = model.joints[model.getJointId(b)].idx_q
        return perm

    @cached_property
    def mirror_u(self) -> np.ndarray:
        """The same permutation on the actuated joints (motor order)."""
        joints = list(self.robot.actuated_joints)
        return np.array([joints.index(self._other_joint.get(j, j)) for j in joints])

    @cached_property
    def root_x(self) -> int:
        """Index of the pelvis x in q."""
        model = self.robot.pin_model
        return model.joints[model.getJointId(self.robot.generated.planar_root[0])].idx_q

    @property
    def sites(self) -> tuple[str, ...]:
        """Every contact point of the walk, in the order of the plan's force arrays."""
        return tuple(site for side in ("l", "r") for site in self.robot.feet[side].contact_sites)

    def mirror_sites(self) -> np.ndarray:
        """Heel to heel and toe to toe of the other foot."""
        n = len(self.robot.feet["l"].contact_sites)
        return np.concatenate([np.arange(n, 2 * n), np.arange(n)])

    def mirror(self, q, v, a, u, f, on):
        """A plan's samples with the legs swapped: q, q̇, q̈ (S, n), u (S, nu), contact forces
        (S, P, 2) and which points are on the floor (S, P)."""
        mq, mu, ms = self.mirror_q, self.mirror_u, self.mirror_sites()
        return q[:, mq], v[:, mq], a[:, mq], u[:, mu], f[:, ms], on[:, ms]

    def moved_on(self, q: np.ndarray, distance: float) -> np.ndarray:
        """Configurations moved ``distance`` m forward."""
        q = q.copy()
        q[:, self.root_x] += distance
        return q
