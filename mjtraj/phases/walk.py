"""A walk: fixed-contact phases chained across contact switches (docs/method.md, Walks), for a
planar or a 3D biped alike.

The feet start with the left ankle at x = 0 (rear) and the right at x = L (front), in 3D under
the hips (y = ± the hip's lateral offset). One step is a double support (the weight goes from the
rear foot to the front one) and a single support on the front foot, during which the rear foot
swings 2L forward and lands in front. ``steps`` = 1 is the half cycle: the next step is its mirror
image in the sagittal plane (left and right swapped, L further on; in 3D y, roll and yaw change
sign), so the periodic half cycle ends at the start's pelvis knot mirrored and moved on by L.
``steps`` = 2 is the full cycle DS → SS (left swing) → DS → SS (right swing).

Each phase keeps its own reduced parametrization (double support: the pelvis pose; single
support: the pelvis and swing foot poses); how they are chained is the formulation's
(mjtraj.formulation.cycle). Here: the phases, where the feet are, the durations the walking
speed allows, and the left/right mirror that turns one step into the next.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.description import SIDES
from mjtraj.errors import ModelError, TaskError
from mjtraj.model import Robot
from mjtraj.phases.double_support import DoubleSupport
from mjtraj.phases.single_support import SingleSupport
from mjtraj.phases.space import Space, space_of

POLAR = np.array([1.0, -1.0, 1.0])  # a point's or a slide's axis in the mirror y -> -y
AXIAL = np.array([-1.0, 1.0, -1.0])  # a hinge's axis (a pseudovector)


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
class Walk:
    """Step length ``step`` (m) at ``speed`` (m/s) over ``steps`` steps (1: half cycle, 2: full).

    Periodic: the state at the end is the state at the start, mirrored ``steps`` times and moved
    on by ``steps`` L (the pelvis knots of the end are those of the start). Not periodic: the
    pelvis starts and ends at rest at ``start`` and ``end``. ``height`` and, in 3D, ``sway`` (m,
    the pelvis' lateral swing) shape the initial guess.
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
    start: tuple | None = None  # pelvis at rest, not periodic
    end: tuple | None = None
    sway: float = 0.03  # m
    numerical: bool = False  # Newton's leg inverse even where a closed form exists (3D)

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

    @cached_property
    def space(self) -> Space:
        return space_of(self.robot)

    @property
    def pelvis_dims(self) -> int:
        """The pelvis pose's coordinates: the first of every phase's z."""
        return self.space.dims

    @property
    def swing_axes(self) -> tuple[int, int]:
        """The swing foot's x and height among its pose's coordinates."""
        return 0, self.space.height

    def _check_feet(self) -> None:
        """In the plane the feet are in line: a step is at least a foot's length (heel to toe)."""
        if self.space.lateral is not None:
            return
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
        """The initial guess of the pelvis at time t (periodic): constant forward speed and height,
        upright, in 3D swaying over the stance foot in single support: y = -sway cos(π (t - t_mid)
        / T_step), t_mid the single support's middle (the right foot's, y < 0), which changes sign
        from one step to the next as the mirror does. Not periodic: from ``start`` to ``end`` at
        constant speed."""
        if not self.periodic:
            tau = t / self.period
            return np.asarray(self.start) + tau * (np.asarray(self.end) - np.asarray(self.start))
        pose = np.zeros(self.space.dims)
        pose[0], pose[self.space.height] = self.guess_pelvis_x0 + self.speed * t, self.height
        if self.space.lateral is not None:
            T = self.step_time
            t_ds = self.double_support_fraction * T
            t_mid = t_ds + 0.5 * (T - t_ds)
            pose[self.space.lateral] = -self.sway * np.cos(np.pi * (t - t_mid) / T)
        return pose

    @cached_property
    def foot_y(self) -> float:
        """In 3D, the ankles' lateral offset: where the left foot's origin is, in the base frame,
        with the leg's hinges at zero (under the hip, for a leg that hangs straight)."""
        from mjtraj.ik.leg_chain import leg_chains

        p, _ = leg_chains(self.robot, self.epsilon)["l"].forward(np.zeros(3), np.eye(3), np.zeros((1, 6)))
        return float(abs(p[0, 1]))

    def _initial_feet(self) -> dict:
        """Where each foot is on the floor at the start: (x), or (x, y) under its hip."""
        if self.space.lateral is None:
            return {"l": (0.0,), "r": (self.step,)}
        return {"l": (0.0, self.foot_y), "r": (self.step, -self.foot_y)}

    @cached_property
    def segments(self) -> tuple[Segment, ...]:
        """Double and single supports in turn; each single support swings the rear foot 2L on."""
        feet = self._initial_feet()
        rear = "l"
        out, t = [], 0.0
        t_ds = self.double_support_fraction * self.step_time
        common = dict(mu=self.mu, f_min=self.f_min, epsilon=self.epsilon, numerical=self.numerical)
        for kind, duration in zip(("double_support", "single_support") * self.steps, self.durations(t_ds), strict=True):
            start, end = (tuple(float(x) for x in self.guess_pelvis(s)) for s in (t, t + duration))
            front = "r" if rear == "l" else "l"
            try:
                if kind == "double_support":
                    # the weight goes from the rear foot (it lifts off next) to the front one (it
                    # landed at the start, but for the first phase of a walk from rest)
                    landing = front if (self.periodic or out) else None
                    phase = DoubleSupport(self.robot, dict(feet), start, end, transfer=(landing, rear), **common)
                    n = self.double_support_phases
                else:
                    phase = SingleSupport(
                        self.robot,
                        {front: feet[front]},
                        start,
                        end,
                        stance=front,
                        swing_start=feet[rear],
                        step=2 * self.step,
                        clearance=self.clearance,
                        profile="sin",
                        **common,
                    )
                    n = self.single_support_phases
                    feet[rear] = (feet[rear][0] + 2 * self.step, *feet[rear][1:])
                    rear = front
            except TaskError as exc:
                raise self._reach_error(t, exc) from None
            out.append(Segment(kind, phase, n))
            t += duration
        return tuple(out)

    @property
    def pelvis_scale(self) -> np.ndarray:
        """Typical magnitudes of the pelvis coordinates (the solver's scaling)."""
        scale = np.array(self.space.pose_typical)
        scale[0] = max(self.stride, 0.05)
        return scale

    @property
    def swing_scale(self) -> np.ndarray:
        scale = np.array(self.space.pose_typical)
        scale[0], scale[self.space.height] = 2 * self.step, max(self.clearance, 0.02)
        return scale

    @property
    def period_signs(self) -> np.ndarray:
        """The end pelvis knot = signs × the start's + period_offset: the half cycle ends at its
        start mirrored, the full one as it was."""
        return np.array(self.space.mirror) if self.steps == 1 else np.ones(self.space.dims)

    @property
    def period_offset(self) -> np.ndarray:
        offset = np.zeros(self.space.dims)
        offset[0] = self.stride
        return offset

    @property
    def sites(self) -> tuple[str, ...]:
        """Every contact point of the walk, in the order of the plan's force arrays."""
        return tuple(site for side in SIDES for site in self.robot.feet[side].contact_sites)

    # --- the sagittal mirror ----------------------------------------------------------------
    @cached_property
    def _free_base(self) -> bool:
        return self.robot.pin_model.joints[1].shortname() == "JointModelFreeFlyer"

    @cached_property
    def _joint_mirror(self) -> tuple[list[tuple[int, int, int, int, float]], dict[int, tuple[int, float]]]:
        """Per one-coordinate joint: its (q, v) index, its mirror's (the same hinge of the other
        leg; a root joint is its own) and the sign that maps one coordinate onto the other. A
        hinge's axis is a pseudovector: the mirror y → -y turns (a_x, a_y, a_z) into (-a_x, a_y,
        -a_z), which is the other hinge's axis (sign +1) or its opposite (sign -1), or the legs
        are not mirror images; a slide's axis is a polar vector, (a_x, -a_y, a_z)."""
        model = self.robot.pin_model
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.neutral(model))
        legs = self.robot.legs
        other = {a: b for a, b in zip(legs["l"], legs["r"], strict=True)}
        other |= {b: a for a, b in other.items()}

        def axis(jid: int) -> tuple[np.ndarray, bool]:
            column = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)[:, model.joints[jid].idx_v]
            hinge = np.linalg.norm(column[3:]) > 1e-9
            return (column[3:] if hinge else column[:3]), hinge

        out, by_v = [], {}
        for jid in range(1, model.njoints):
            joint = model.joints[jid]
            if joint.shortname() == "JointModelFreeFlyer":
                continue
            if joint.nv != 1:
                raise ModelError(f"model {self.robot.name}: joint {model.names[jid]} has {joint.nv} coordinates")
            mate = model.getJointId(other.get(model.names[jid], model.names[jid]))
            a, hinge = axis(jid)
            b, _ = axis(mate)
            dot = float((a * (AXIAL if hinge else POLAR)) @ b)
            if abs(abs(dot) - 1.0) > 1e-6:
                raise ModelError(
                    f"model {self.robot.name}: joints {model.names[jid]} and {model.names[mate]} are not mirror "
                    "images in the sagittal plane; a walk's half cycle needs mirrored legs (walk.steps = 2 does not)"
                )
            sign = float(np.sign(dot))
            out.append((joint.idx_q, joint.idx_v, model.joints[mate].idx_q, model.joints[mate].idx_v, sign))
            by_v[joint.idx_v] = (model.joints[mate].idx_v, sign)
        return out, by_v

    @cached_property
    def _site_mirror(self) -> np.ndarray:
        """For each contact point, the index of its mirror image: the other foot's point at the
        mirrored place in the foot frame (heel to heel; a sole's front-left corner to the other's
        front-right)."""
        sites = self.sites
        places = {s: self.robot.site_position_in_body(s) for s in sites}
        side_of = {s: side for side in SIDES for s in self.robot.feet[side].contact_sites}
        out = []
        for s in sites:
            target = places[s] * POLAR
            others = [o for o in sites if side_of[o] != side_of[s]]
            mate = min(others, key=lambda o: float(np.linalg.norm(places[o] - target)))
            if np.linalg.norm(places[mate] - target) > 1e-6:
                raise ModelError(
                    f"model {self.robot.name}: the soles are not mirror images (no contact point of the other foot "
                    f"at the mirror image of {s}); a walk's half cycle needs mirrored feet (walk.steps = 2 does not)"
                )
            out.append(sites.index(mate))
        return np.array(out)

    def mirror(self, q, v, a, u, f, on):
        """A plan (pinocchio's coordinates) mirrored: a free base's y and its quaternion's x, z
        negated, with its local linear velocity's y and angular velocity's x, z; every other joint
        onto its mirror with the sign of their axes; contact points onto their mirror images,
        forces' y negated."""
        joints, by_v = self._joint_mirror
        q2, v2, a2 = q.copy(), v.copy(), a.copy()
        if self._free_base:
            q2[:, 1] *= -1.0
            q2[:, [3, 5]] *= -1.0  # quaternion xyzw: x, z
            for x2 in (v2, a2):
                x2[:, 1] *= -1.0
                x2[:, [3, 5]] *= -1.0
        for iq, iv, mq, mv, sign in joints:
            q2[:, mq] = q[:, iq] * sign
            v2[:, mv], a2[:, mv] = v[:, iv] * sign, a[:, iv] * sign
        v_of_u = list(self.robot.actuated_v_index)
        u_index = np.array([v_of_u.index(by_v[i][0]) for i in v_of_u])
        u_sign = np.array([by_v[i][1] for i in v_of_u])
        u2 = np.empty_like(u)
        u2[:, u_index] = u * u_sign
        m_sites = self._site_mirror
        f2, on2 = np.empty_like(f), np.empty_like(on)
        f2[:, m_sites], on2[:, m_sites] = f * self.space.force_mirror, on
        return q2, v2, a2, u2, f2, on2

    @cached_property
    def root_x(self) -> int:
        """Index of the base's x in q: the free flyer's, or the planar root's slide."""
        if self._free_base:
            return 0
        model = self.robot.pin_model
        return model.joints[model.getJointId(self.robot.generated.planar_root[0])].idx_q

    def moved_on(self, q: np.ndarray, distance: float) -> np.ndarray:
        """Configurations moved ``distance`` m forward."""
        q = q.copy()
        q[:, self.root_x] += distance
        return q
