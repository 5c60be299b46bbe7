"""A 3D biped's joint motion from its pelvis motion with both feet fixed (double support), or
with one foot fixed and the other moving (single support): reduced coordinates.

The pelvis pose z = (x, y, z, roll, pitch, yaw) is the task: R = Rz(yaw) Ry(pitch) Rx(roll).
ZYX angles are singular only at pitch = ±π/2, far from any walking posture. The joint
coordinates θ = (x, y, z, yaw, pitch, roll, left leg (6), right leg (6)) are a vector space,
so the inverse-model derivatives (21)-(22) of ``mjtraj.ik.inverse`` apply as they are. The base
is a serial chain of three world slides and three hinges (yaw about world z, pitch about the
turned y, roll about the turned x, all through the pelvis origin), and each leg continues it.

The robot is a description's (``mjtraj.description``): its legs are the chains from the base to
each foot, six hinges each (``mjtraj.ik.leg_chain``), inverted in closed form where their
geometry allows (``mjtraj.ik.leg6``) and by Newton's method otherwise. The "ankle" is the foot
frame's origin. The forward model y = F(θ) that the leg inverse models invert has 18 rows:
- the base coordinates themselves;
- per foot, the ankle point (x, y, z), the front-left sole corner's (y, z) and the back-left
  corner's z. These six fix the foot's pose near flat: a 3-2-1 fixture of point coordinates. With
  the corners (x1, y1) and (x0, y1) in the foot frame, the fixture's Jacobian with respect to the
  foot's small rotations has determinant x1 y1 (x1 - x0): it is regular for any sole whose front
  edge is ahead of the ankle and whose left edge is left of it. (The back-right corner instead
  of the back-left gives x1 y0 - x0 y1, zero for a sole centred on the ankle.)

Point coordinates on a chain of hinges have closed-form derivatives of every order: with the
chain order i ≤ j ≤ k,

    ∂p/∂θ_k = a_k × (p - o_k),   ∂²p/∂θ_j∂θ_k = a_j × (a_k × (p - o_k)),
    ∂³p/∂θ_i∂θ_j∂θ_k = a_i × (a_j × (a_k × (p - o_k))),

where a and o are each hinge's world axis and a point on it. A world slide contributes its axis
to the first derivative and nothing to the higher ones.

Single support (``swing`` = the moving foot's side): the task is z = (pelvis pose, swing foot
pose), both (x, y, z, roll, pitch, yaw) with ZYX angles. The forward model's rows for the swing
foot (its fixture coordinates) are then a nonlinear function G of the foot's pose,
G = (a, (a + R c_fl)_{y,z}, (a + R c_bl)_z), whose derivatives up to the third come from those of
R = Rz Ry Rx (each factor's k-th derivative is [e]×^k times it); ``joint_motion`` takes them.
(The fixture coordinates themselves as the task were tried first: near 10° of roll their chart
is singular, since the front-left corner's y moves with roll as with yaw.)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from mjtraj.description import SIDES
from mjtraj.errors import ModelError, TaskError
from mjtraj.ik.inverse import TaskMotion, joint_motion
from mjtraj.ik.leg6 import Leg6, rot_x, rot_y, rot_z
from mjtraj.ik.leg_chain import LegChain, leg_chains
from mjtraj.kinematics import cross, joint_placements
from mjtraj.model import Robot
from mjtraj.point_jacobians import chain_second, chain_third

# each foot's fixture: (point, coordinates used); the point is the foot origin or a sole corner
FIXTURE = (("origin", (0, 1, 2)), ("front_left", (1, 2)), ("back_left", (2,)))
# task z = (x, y, z, roll, pitch, yaw) -> base θ = (x, y, z, yaw, pitch, roll)
TASK_TO_BASE = np.array([0, 1, 2, 5, 4, 3])
UNREACHED = 0.01  # m, the (23) value of a leg whose inverse model found no angles


def pelvis_rotation(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), batched: (S, 3, 3)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (S, 4), pinocchio's xyzw order, of rotation matrices (S, 3, 3)."""
    return np.array([pin.Quaternion(Ri).coeffs() for Ri in R])


@dataclass(frozen=True)
class SpatialFeet:
    """Feet fixed at ankle points ``ankles`` (side → (3,)) with orientations ``feet``
    (side → (3, 3)); ``epsilon`` is the legs' existence margin (23), m. With ``swing`` ("l" or
    "r") that foot moves instead, by the last six task coordinates (module docstring)."""

    robot: Robot
    ankles: dict
    feet: dict
    epsilon: float = 1e-3
    swing: str | None = None

    @property
    def n_z(self) -> int:
        return 6 if self.swing is None else 12

    numerical: bool = False  # Newton's method on every leg, even one with a closed form
    tilt: float = 0.5  # rad, bound on the swing foot's roll, pitch and yaw (the legs' branch holds far beyond)

    def __post_init__(self):
        self.chains  # noqa: B018  (a model file or a planar robot: one line, now)
        for side, foot in self.robot.feet.items():
            (x1, y1, _), (x0, _, _) = foot.corner("front_left"), foot.corner("back_left")
            if x1 * y1 * (x1 - x0) < 1e-5:
                raise ModelError(
                    f"model {self.robot.name}: the {side} sole's front edge must be ahead of the foot frame's "
                    f"origin and its left edge left of it (sole_x max {x1}, sole_y max {y1})"
                )

    @cached_property
    def chains(self) -> dict[str, LegChain]:
        """Each leg's chain of hinges, from the model."""
        return leg_chains(self.robot, self.epsilon)

    @cached_property
    def legs(self) -> dict[str, Leg6 | LegChain]:
        """Each leg's inverse model: the closed form where the geometry allows, Newton's otherwise."""
        out = {}
        for side, chain in self.chains.items():
            closed = None if self.numerical else chain.closed_form()
            out[side] = closed if closed is not None else chain
        return out

    @cached_property
    def leg_v(self) -> dict[str, np.ndarray]:
        model = self.robot.pin_model
        return {s: np.array([model.joints[j].idx_v for j in self.chains[s].joint_ids]) for s in SIDES}

    @cached_property
    def corners(self) -> tuple[np.ndarray, np.ndarray]:
        """The front-left and back-left sole corners relative to the ankle (the swing foot's), in
        the foot frame."""
        foot = self.robot.feet[self.swing or "l"]
        return foot.corner("front_left"), foot.corner("back_left")

    def foot_poses(self, z: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every foot's ankle (S, 3) and orientation (S, 3, 3) for task coordinates z."""
        S = z.shape[0]
        out = {
            s: (np.broadcast_to(self.ankles[s], (S, 3)), np.broadcast_to(self.feet[s], (S, 3, 3)))
            for s in SIDES
            if s != self.swing
        }
        if self.swing is not None:
            out[self.swing] = (z[:, 6:9], pelvis_rotation(z[:, 9], z[:, 10], z[:, 11]))
        return out

    def swing_fixture(self, pose: np.ndarray):
        """The swing foot's fixture coordinates G (S, 6) for its pose (S, 6) = (x, y, z, roll,
        pitch, yaw), and their derivatives G1 (S, 6, 6), G2 (S, 6, 6, 6), G3 (S, 6, 6, 6, 6) (the
        motion without Jacobians takes its rates from ``swing_rates`` instead)."""
        S = pose.shape[0]
        roll, pitch, yaw = pose[:, 3], pose[:, 4], pose[:, 5]
        factors = (rot_z(yaw), rot_y(pitch), rot_x(roll))

        def R_derivative(orders):  # ∂^(i+j+k) R / ∂yaw^i ∂pitch^j ∂roll^k
            out = np.broadcast_to(np.eye(3), (S, 3, 3))
            for factor, axis, k in zip(factors, (2, 1, 0), orders, strict=True):
                out = out @ _HAT_POWERS[axis, k] @ factor
            return out

        fl, bl = self.corners
        # the three rows that move with the angles: (corner, coordinate)
        moving = ((fl, 1), (fl, 2), (bl, 2))
        angle_order = {3: 2, 4: 1, 5: 0}  # pose index -> position in (yaw, pitch, roll) orders
        G = np.zeros((S, 6))
        G1, G2 = np.zeros((S, 6, 6)), np.zeros((S, 6, 6, 6))
        G3 = np.zeros((S, 6, 6, 6, 6))
        G[:, :3] = pose[:, :3]
        G1[:, np.arange(3), np.arange(3)] = 1.0
        R = R_derivative((0, 0, 0))
        for row, (c, k) in enumerate(moving, start=3):
            G[:, row] = pose[:, k] + (R @ c)[:, k]
            G1[:, row, k] = 1.0
        cache = {}  # the derivative's corners, by orders (a derivative's index permutations share them)
        for indices in (
            [(a,) for a in range(3, 6)]
            + [(a, b) for a in range(3, 6) for b in range(3, 6)]
            + [(a, b, c) for a in range(3, 6) for b in range(3, 6) for c in range(3, 6)]
        ):
            orders = [0, 0, 0]
            for a in indices:
                orders[angle_order[a]] += 1
            key = tuple(orders)
            if key not in cache:
                dR = R_derivative(key)
                cache[key] = [dR @ c for c, _ in moving]
            for row, ((_, k), corner) in enumerate(zip(moving, cache[key], strict=True), start=3):
                (G1, G2, G3)[len(indices) - 1][(slice(None), row, *indices)] = corner[:, k]
        return G, G1, G2, G3

    def swing_rates(self, pose: np.ndarray, rate: np.ndarray, acceleration: np.ndarray):
        """The swing foot's fixture coordinates' rates G1 ṗ and accelerations G1 p̈ + G2[ṗ, ṗ] (S, 6)
        each along its pose's motion (p, ṗ, p̈), without G1 and G2: R = Z Y X by the product rule,
        each factor F(φ) = exp(φ [e]×) with Ḟ = φ̇ [e]× F and F̈ = (φ̈ [e]× + φ̇² [e]×²) F."""
        F, dF, ddF = [], [], []
        for angle, axis, k in ((pose[:, 5], 2, 5), (pose[:, 4], 1, 4), (pose[:, 3], 0, 3)):  # yaw, pitch, roll
            M = (rot_x, rot_y, rot_z)[axis](angle)
            HM = _HAT_POWERS[axis, 1] @ M
            r, a = rate[:, k, None, None], acceleration[:, k, None, None]
            F.append(M)
            dF.append(r * HM)
            ddF.append(a * HM + r**2 * (_HAT_POWERS[axis, 2] @ M))
        (Z, Y, X), (dZ, dY, dX), (ddZ, ddY, ddX) = F, dF, ddF
        Rd = dZ @ Y @ X + Z @ dY @ X + Z @ Y @ dX
        Rdd = ddZ @ Y @ X + Z @ ddY @ X + Z @ Y @ ddX + 2.0 * (dZ @ dY @ X + dZ @ Y @ dX + Z @ dY @ dX)
        yd, ydd = np.zeros((pose.shape[0], 6)), np.zeros((pose.shape[0], 6))
        yd[:, :3], ydd[:, :3] = rate[:, :3], acceleration[:, :3]
        fl, bl = self.corners
        for row, (c, k) in enumerate(((fl, 1), (fl, 2), (bl, 2)), start=3):  # as in ``swing_fixture``
            yd[:, row] = rate[:, k] + (Rd @ c)[:, k]
            ydd[:, row] = acceleration[:, k] + (Rdd @ c)[:, k]
        return yd, ydd

    @cached_property
    def _swing_rows(self) -> np.ndarray:
        """The swing foot's six fixture rows of the forward model y = F(θ)."""
        return 6 + 6 * SIDES.index(self.swing) + np.arange(6)

    @cached_property
    def _solved(self) -> dict:
        """θ of the last two calls of ``theta`` (z's bytes → θ, read-only): an evaluation asks for
        the same samples' angles for the domain (23) and for the motion."""
        return {}

    def theta(self, z: np.ndarray) -> np.ndarray:
        """Joint coordinates θ (S, 18) for task coordinates z (S, 6 or 12); NaN legs where out of reach."""
        z = np.ascontiguousarray(np.atleast_2d(z), dtype=float)
        key = (z.shape, z.tobytes())
        solved = self._solved
        if key in solved:
            return solved[key]
        theta = self._theta(z)
        theta.flags.writeable = False
        if len(solved) >= 2:
            del solved[next(iter(solved))]
        solved[key] = theta
        return theta

    def _theta(self, z: np.ndarray) -> np.ndarray:
        R = pelvis_rotation(z[:, 3], z[:, 4], z[:, 5])
        theta = np.zeros((z.shape[0], 18))
        theta[:, :6] = z[:, TASK_TO_BASE]
        poses = self.foot_poses(z)
        for i, side in enumerate(SIDES):
            theta[:, 6 + 6 * i : 12 + 6 * i] = self.legs[side].inverse(z[:, :3], R, *poses[side])
        return theta

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The inverse model's existence domain (23), ≤ 0 inside, and d/dz: per leg its reach
        (``leg_reach``), UNREACHED where the inverse model finds no angles although the reach
        allows them (a numerical leg's miss: outside, so the feasible SQP backs off from such a
        point as from any other outside it); with a swing foot, ±angle - tilt for its roll, pitch
        and yaw. (S, 2) or (S, 8)."""
        z = np.atleast_2d(z)
        reach, grads = self.leg_reach(z)
        reach = np.where(self.unreached(z), np.maximum(reach, UNREACHED), reach)
        if self.swing is None:
            return reach, grads
        S = z.shape[0]
        values, jac = np.zeros((S, 8)), np.zeros((S, 8, 12))
        values[:, :2], jac[:, :2] = reach, grads
        values[:, 2:5], values[:, 5:8] = z[:, 9:12] - self.tilt, -z[:, 9:12] - self.tilt
        jac[:, 2:5, 9:12], jac[:, 5:8, 9:12] = np.eye(3), -np.eye(3)
        return values, jac

    def leg_reach(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) per leg, |hip - ankle| - (A + B) + ε (S, 2), for task coordinates z (the swing
        foot's ankle z[:, 6:9]), and d/dz (S, 2, n_z). The distance does not depend on the foot's
        orientation."""
        z = np.atleast_2d(z)
        ankles = {s: self.ankles[s] for s in SIDES if s != self.swing}
        if self.swing is not None:
            ankles[self.swing] = z[:, 6:9]
        values, d_pelvis, units = self.reach(z, ankles)
        grads = np.zeros((z.shape[0], 2, self.n_z))
        grads[:, :, :6] = d_pelvis
        if self.swing is not None:
            i = SIDES.index(self.swing)
            grads[:, i, 6:9] = -units[:, i]
        return values, grads

    def reach(self, z: np.ndarray, ankles: dict):
        """Each leg's |hip - ankle| - (A + B) + ε (S, 2) for the pelvis z[:, :6] and ankle points
        (side → (3,) or (S, 3)), its gradient with respect to the pelvis pose (S, 2, 6), and the
        unit vectors from ankle to hip (S, 2, 3) (the gradient's with respect to -ankle)."""
        S = z.shape[0]
        theta = z[:, TASK_TO_BASE]
        R, dR = rotation_derivatives(theta[:, 3], theta[:, 4], theta[:, 5])
        values, grads, units = np.zeros((S, 2)), np.zeros((S, 2, 6)), np.zeros((S, 2, 3))
        for i, side in enumerate(SIDES):
            leg = self.legs[side]
            offset = np.asarray(leg.hip)
            r = z[:, :3] + R @ offset - ankles[side]
            norm = np.linalg.norm(r, axis=1)
            values[:, i] = norm - leg.reach + leg.epsilon
            units[:, i] = r / norm[:, None]
            dtheta = np.zeros((S, 6))
            dtheta[:, :3] = units[:, i]
            dtheta[:, 3:] = np.einsum("si,sijk,j->sk", units[:, i], dR, offset)
            grads[:, i][:, TASK_TO_BASE] = dtheta
        return values, grads, units

    def clamp(self, z: np.ndarray) -> np.ndarray:
        raise TaskError("the 3D phases run with the feasible SQP only (no clamped baseline)")

    def unreached(self, z: np.ndarray) -> np.ndarray:
        """(S, 2) bool: where a leg's inverse model finds no angles for task coordinates z (inside
        its reach, Newton's method can still miss: a stretched knee, the other knee branch)."""
        theta = self.theta(z)
        return np.stack([np.isnan(theta[:, 6 + 6 * i : 12 + 6 * i]).any(axis=1) for i in range(len(SIDES))], axis=1)

    def margin(self, z: np.ndarray) -> np.ndarray:
        """(23) per leg (S, 2): ≤ 0 where both legs reach their ankles with room ε."""
        z = np.atleast_2d(z)
        R = pelvis_rotation(z[:, 3], z[:, 4], z[:, 5])
        poses = self.foot_poses(z)
        return np.stack([self.legs[s].margin(z[:, :3], R, *poses[s]) for s in SIDES], axis=1)

    def to_pinocchio(self, theta: np.ndarray) -> np.ndarray:
        """pinocchio's q (S, 19): base position, quaternion (xyzw), the legs at their addresses."""
        theta = np.atleast_2d(theta)
        model = self.robot.pin_model
        q = np.zeros((theta.shape[0], model.nq))
        q[:, :3] = theta[:, :3]
        q[:, 3:7] = quaternion_xyzw(pelvis_rotation(theta[:, 5], theta[:, 4], theta[:, 3]))
        for i, side in enumerate(SIDES):
            q[:, self.leg_v[side] + 1] = theta[:, 6 + 6 * i : 12 + 6 * i]  # nq = nv + 1: after the quaternion
        return q

    @cached_property
    def _chain_constants(self):
        """What ``_chains`` reads of the model: the legs' joints (2, 6); per foot, its fixture
        points' parent joints and offsets in them (F, 3); the legs' joint axes in their frames (2, 6, 3)."""
        model, feet = self.robot.pin_model, self.robot.feet
        fixture = []
        for s in SIDES:
            sites = [feet[s].origin_site if p == "origin" else feet[s].corner_site(p) for p, _ in FIXTURE]
            frames = [self.robot.frame_id(site) for site in sites]
            parents = [model.frames[fid].parentJoint for fid in frames]
            fixture.append((parents, np.array([model.frames[fid].placement.translation for fid in frames])))
        joint_ids = np.array([self.chains[side].joint_ids for side in SIDES])
        return joint_ids, fixture, np.array([self.chains[side].axes for side in SIDES])

    def _chains(self, theta: np.ndarray):
        """Per sample and foot: the 12 chain elements' world axis and a point on it (the base's
        three slides and three hinges (yaw, pitch, roll), then the leg's joints), and the fixture
        points' world positions (S, 2, len(FIXTURE), 3)."""
        model = self.robot.pin_model
        S = theta.shape[0]
        q = self.to_pinocchio(theta)
        axes, origins = np.zeros((S, 2, 12, 3)), np.zeros((S, 2, 12, 3))
        points = np.zeros((S, 2, len(FIXTURE), 3))
        joint_ids, fixture, local = self._chain_constants
        # the base: slides along the world axes, hinges about z, the yawed y, the yawed-pitched x
        Rz, Ry = rot_z(theta[:, 3]), rot_y(theta[:, 4])
        base = np.zeros((S, 6, 3))
        base[:, [0, 1, 2, 3], [0, 1, 2, 2]] = 1.0
        base[:, 4] = Rz[:, :, 1]
        base[:, 5] = (Rz @ Ry)[:, :, 0]
        axes[:, :, :6], origins[:, :, :6] = base[:, None], theta[:, None, None, :3]
        H = joint_placements(model, q)
        Hj = H[:, joint_ids]  # (S, 2, 6, 4, 4)
        R, T = Hj[..., :3, :3], Hj[..., :3, 3]
        for i, (parents, offsets) in enumerate(fixture):  # each fixture point from its joint's placement
            Hp = H[:, parents]
            points[:, i] = (Hp[:, :, :3, :3] @ offsets[:, :, None])[..., 0] + Hp[:, :, :3, 3]
        axes[:, :, 6:] = np.einsum("sikab,ikb->sika", R, local)
        origins[:, :, 6:] = T
        return axes, origins, points

    def _first_order(self, theta: np.ndarray):
        """y = F(θ) (S, 18), F1 (S, 18, 18), and per foot what the higher derivatives are made of:
        its rows and columns, the chain elements' axes a (S, 12, 3) and d1 (S, F, 12, 3), the
        fixture points' velocities per unit rate of each element, d1[k] = a_k × (p - o_k) (a
        slide's a_k)."""
        S = theta.shape[0]
        axes, origins, points = self._chains(theta)
        y, F1 = np.zeros((S, 18)), np.zeros((S, 18, 18))
        y[:, :6] = theta[:, :6]
        F1[:, np.arange(6), np.arange(6)] = 1.0
        feet = []
        for i in range(len(SIDES)):
            cols = np.concatenate([np.arange(6), 6 + 6 * i + np.arange(6)])
            rows = 6 + 6 * i + np.arange(_POINT_OF.size)
            a, o, p = axes[:, i], origins[:, i], points[:, i]  # (S, 12, 3), (S, 12, 3), (S, F, 3)
            d1 = np.where(_SLIDE[None, None, :, None], a[:, None], cross(a[:, None], p[:, :, None] - o[:, None]))
            y[:, rows] = p[:, _POINT_OF, _COORD_OF]
            F1[:, rows[:, None], cols[None, :]] = d1[:, _POINT_OF, :, _COORD_OF].transpose(1, 0, 2)
            feet.append((rows, cols, a, d1))
        return y, F1, feet

    @staticmethod
    def _bias(feet, w: np.ndarray) -> np.ndarray:
        """F2[w, w] (S, 18) without the tensor: F2[j, k] = a_j × d1[k] for j ≤ k (zero with a slide),
        so F2[w, w] = Σ_k w_k (C_k + C_(k-1)) × d1[k] over hinges, C_k = Σ_(l ≤ k) w_l a_l."""
        out = np.zeros(w.shape)
        for rows, cols, a, d1 in feet:
            wh = w[:, cols] * _HINGE  # (S, 12)
            C = np.cumsum(wh[:, :, None] * a, axis=1)  # (S, 12, 3)
            terms = cross((2.0 * C - wh[:, :, None] * a)[:, None], d1)  # (S, F, 12, 3)
            out[:, rows] = np.einsum("sk,sfkc->sfc", wh, terms)[:, _POINT_OF, _COORD_OF]
        return out

    def forward_tensors(self, theta: np.ndarray):
        """y = F(θ) (S, 18), its derivative tensors F1 (S, 18, 18), F2 as its blocks per foot
        [(rows, columns, F2[:, rows, columns, columns])] (a foot's rows depend on the base's and its
        leg's coordinates only: ``joint_motion``'s sparse form), and F3 as the function
        w ↦ F3[·, ·, ·, w] of a direction w (S, 18), as blocks likewise: all that ``joint_motion``
        uses of it."""
        theta = np.atleast_2d(theta)
        y, F1, feet = self._first_order(theta)
        feet = [(rows, cols, np.ascontiguousarray(a), d1) for rows, cols, a, d1 in feet]
        # d2[j, k] = a_j × d1[k] (j ≤ k, symmetric), zero with a slide; d3 likewise (compiled:
        # mjtraj.point_jacobians.chain_second, chain_third)
        F2 = [(rows, cols, chain_second(a, d1, _POINT_OF, _COORD_OF, _FIRST_HINGE)) for rows, cols, a, d1 in feet]

        def F3(w: np.ndarray) -> list:
            """F3[·, ·, ·, w] without the tensor, per foot: for j ≤ k, Σ_l d3[sort(j, k, l)] w_l splits
            by where l falls, d3[m1, m2, m3] = a_m1 × d2[m2, m3] (zero if any is a slide):
            l ≤ j: C_j × d2[j, k];  j < l ≤ k: a_j × ((C_k - C_j) × d1[k]);  l > k: a_j × (a_k × D_k),
            with C_j = Σ_{l ≤ j} w_l a_l and D_k = Σ_{l > k} w_l d1[l] over hinges."""
            return [
                (rows, cols, chain_third(a, d1, w[:, cols] * _HINGE, _POINT_OF, _COORD_OF, _FIRST_HINGE))
                for rows, cols, a, d1 in feet
            ]

        return y, F1, F2, F3

    def pinocchio_motion(self, z, zd, zdd, jacobian: bool = True) -> TaskMotion:
        """pinocchio's (q, v, a) for the pelvis motion and their Jacobians with respect to (z, ż, z̈),
        q's in the tangent space (``base_to_pinocchio`` of ``motion``)."""
        m = base_to_pinocchio(self.motion(z, zd, zdd, jacobian), self.leg_v, self.robot.pin_model.nv)
        return TaskMotion(self.to_pinocchio(m.q), m.qd, m.qdd, m.dq_dz, m.dqd_dz, m.dqdd_dz, m.dqdd_dzd)

    def motion(self, z: np.ndarray, zd: np.ndarray, zdd: np.ndarray, jacobian: bool = True) -> TaskMotion:
        """θ, θ̇, θ̈ (S, 18) for the task motion (z, ż, z̈) (S, 6 or 12), and their Jacobians (21)-(22)
        (without ``jacobian``: θ, θ̇, θ̈ alone, ``_motion_values``)."""
        theta = self.theta(z)
        if not jacobian:
            return self._motion_values(theta, z, zd, zdd)
        _, F1, F2, F3 = self.forward_tensors(theta)
        Y = np.zeros((18, self.n_z))
        Y[np.arange(6), TASK_TO_BASE] = 1.0
        if self.swing is None:
            return joint_motion(theta, F1, F2, F3, Y, z, zd, zdd)
        # the swing foot's fixture rows: G(pose) with its derivatives
        S, m = z.shape[0], self.n_z
        rows = self._swing_rows
        _, G1s, G2s, G3s = self.swing_fixture(z[:, 6:12])
        G1 = np.broadcast_to(Y, (S, 18, m)).copy()
        G2 = np.zeros((S, 18, m, m))
        sw = 6 + np.arange(6)
        G1[:, rows[:, None], sw[None, :]] = G1s
        G2[:, rows[:, None, None], sw[None, :, None], sw[None, None, :]] = G2s

        def G3(w: np.ndarray) -> np.ndarray:
            """G3[·, ·, ·, w]: the swing foot's rows and pose coordinates only."""
            out = np.zeros((S, 18, m, m))
            along = (G3s @ w[:, None, None, sw, None])[..., 0]
            out[:, rows[:, None, None], sw[None, :, None], sw[None, None, :]] = along
            return out

        return joint_motion(theta, F1, F2, F3, G1, z, zd, zdd, G2, G3)

    def _motion_values(self, theta, z, zd, zdd) -> TaskMotion:
        """θ, θ̇, θ̈ alone, from F(θ(t)) = G(z(t)): θ̇ = F1⁻¹ G1 ż and θ̈ = F1⁻¹ (G1 z̈ + G2[ż, ż] -
        F2[θ̇, θ̇]), the bias F2[θ̇, θ̇] without F2 (``_bias``) and the swing foot's rows' rates
        without G1, G2 (``swing_rates``); the task's base rows are θ's own (G1 selects them)."""
        _, F1, feet = self._first_order(theta)
        yd, ydd = np.zeros(theta.shape), np.zeros(theta.shape)
        yd[:, :6], ydd[:, :6] = zd[:, TASK_TO_BASE], zdd[:, TASK_TO_BASE]
        if self.swing is not None:
            rows = self._swing_rows
            yd[:, rows], ydd[:, rows] = self.swing_rates(z[:, 6:12], zd[:, 6:12], zdd[:, 6:12])
        qd = np.linalg.solve(F1, yd[:, :, None])[:, :, 0]
        qdd = np.linalg.solve(F1, (ydd - self._bias(feet, qd))[:, :, None])[:, :, 0]
        return TaskMotion(theta, qd, qdd)


def euler_rates(yaw, pitch, roll):
    """E (S, 3, 3) with ω_local = E (ψ̇, ϑ̇, φ̇) for R = Rz(ψ) Ry(ϑ) Rx(φ), and ∂E/∂(ψ, ϑ, φ)
    (S, 3, 3, 3), ∂²E (S, 3, 3, 3, 3): E = [Rxᵀ Ryᵀ e_z, Rxᵀ e_y, e_x]."""
    sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
    S = np.shape(pitch)[0]
    z = np.zeros(S)

    def E_of(sp, cp, sr, cr):
        return np.stack(
            [np.stack([-sp, z, z + 1.0], -1), np.stack([cp * sr, cr, z], -1), np.stack([cp * cr, -sr, z], -1)], -2
        )

    E = E_of(sp, cp, sr, cr)
    # derivatives: d/dϑ turns (sp, cp) into (cp, -sp); d/dφ turns (sr, cr) into (cr, -sr); nothing in ψ
    dE = np.zeros((S, 3, 3, 3))
    dE[..., 1] = np.stack(
        [np.stack([-cp, z, z], -1), np.stack([-sp * sr, z, z], -1), np.stack([-sp * cr, z, z], -1)], -2
    )
    dE[..., 2] = np.stack(
        [np.stack([z, z, z], -1), np.stack([cp * cr, -sr, z], -1), np.stack([-cp * sr, -cr, z], -1)], -2
    )
    d2E = np.zeros((S, 3, 3, 3, 3))
    d2E[..., 1, 1] = np.stack(
        [np.stack([sp, z, z], -1), np.stack([-cp * sr, z, z], -1), np.stack([-cp * cr, z, z], -1)], -2
    )
    d2E[..., 1, 2] = d2E[..., 2, 1] = np.stack(
        [np.stack([z, z, z], -1), np.stack([-sp * cr, z, z], -1), np.stack([sp * sr, z, z], -1)], -2
    )
    d2E[..., 2, 2] = np.stack(
        [np.stack([z, z, z], -1), np.stack([-cp * sr, -cr, z], -1), np.stack([-cp * cr, sr, z], -1)], -2
    )
    return E, dE, d2E


# ``forward_tensors``' constants: a chain's 12 elements (3 slides, then hinges); the fixture's rows
# of one foot, (point, coordinate) in FIXTURE order
_FIRST_HINGE = 3
_SLIDE = np.arange(12) < _FIRST_HINGE
_POINT_OF = np.array([f for f, (_, coords) in enumerate(FIXTURE) for _ in coords])
_COORD_OF = np.array([c for _, coords in FIXTURE for c in coords])
_HINGE = (~_SLIDE).astype(float)
_HAT = np.cross(np.eye(3)[:, None, :], -np.eye(3)[None])  # [e_k]× for k = 0, 1, 2
_HAT_POWERS = np.array([[np.linalg.matrix_power(h, k) for k in range(4)] for h in _HAT])  # [e_axis]×^k


def rotation_derivatives(yaw, pitch, roll):
    """R (S, 3, 3) = Rz(ψ) Ry(ϑ) Rx(φ) and ∂R/∂(ψ, ϑ, φ) (S, 3, 3, 3)."""
    Rz, Ry, Rx = rot_z(yaw), rot_y(pitch), rot_x(roll)
    R = Rz @ Ry @ Rx
    dR = np.stack([_HAT[2] @ R, Rz @ _HAT[1] @ Ry @ Rx, R @ _HAT[0]], axis=-1)
    return R, dR


def base_to_pinocchio(motion: TaskMotion, leg_v: dict, nv: int) -> TaskMotion:
    """pinocchio's v, a for a θ motion and the Jacobians of (q, v, a) with respect to the same
    task coordinates, q's in the tangent space (as pinocchio differentiates); the returned q is
    still θ (``SpatialFeet.to_pinocchio`` gives pinocchio's q).

    v_lin = Rᵀ ṗ, ω = E Θ̇ (local); a_lin = Rᵀ p̈ - ω × v_lin, α = E Θ̈ + Ė Θ̇; a tangent step
    δθ moves the base by (Rᵀ δp, E δΘ). So T = blockdiag(Rᵀ, E, I) maps θ's Jacobians, and the
    Θ-dependence of v and a adds the rest.
    """
    th, thd, thdd = motion.q, motion.qd, motion.qdd
    S = th.shape[0]
    yaw, pitch, roll = th[:, 3], th[:, 4], th[:, 5]
    R, dR = rotation_derivatives(yaw, pitch, roll)
    E, dE, d2E = euler_rates(yaw, pitch, roll)
    Rt = np.swapaxes(R, 1, 2)
    pd, Thd = thd[:, :3], thd[:, 3:6]
    pdd, Thdd = thdd[:, :3], thdd[:, 3:6]
    v_lin = np.einsum("sij,sj->si", Rt, pd)
    omega = np.einsum("sij,sj->si", E, Thd)
    Edot = np.einsum("sijk,sk->sij", dE, Thd)
    a_lin = np.einsum("sij,sj->si", Rt, pdd) - np.cross(omega, v_lin)
    alpha = np.einsum("sij,sj->si", E, Thdd) + np.einsum("sij,sj->si", Edot, Thd)
    # the map to pinocchio's coordinates, by θ's order: (p, Θ, legs) -> v index
    index = np.zeros(18, dtype=int)
    index[:6] = np.arange(6)
    index[6:12], index[12:] = leg_v["l"], leg_v["r"]
    v, a = np.zeros((S, nv)), np.zeros((S, nv))
    v[:, :3], v[:, 3:6], a[:, :3], a[:, 3:6] = v_lin, omega, a_lin, alpha
    v[:, index[6:]], a[:, index[6:]] = thd[:, 6:], thdd[:, 6:]
    if motion.dq_dz is None:  # asked for without Jacobians
        return TaskMotion(th, v, a)
    T = np.zeros((S, nv, 18))
    T[:, :3, :3], T[:, 3:6, 3:6] = Rt, E
    T[:, index[6:], np.arange(6, 18)] = 1.0
    # ∂v/∂θ and ∂a/∂θ, ∂a/∂θ̇ beyond T (only the base rows depend on Θ and on the rates)
    dRt = np.swapaxes(dR, 1, 2)  # (S, 3, 3, 3): ∂Rᵀ/∂Θ_k in the last axis
    dv_lin = np.einsum("sijk,sj->sik", dRt, pd)  # (S, 3, 3): over Θ
    domega = np.einsum("sijk,sj->sik", dE, Thd)
    dv_th = np.zeros((S, nv, 18))
    dv_th[:, :3, 3:6], dv_th[:, 3:6, 3:6] = dv_lin, domega
    hat = lambda w: np.cross(w[:, None, :], -np.eye(3)[None])  # noqa: E731  [w]× per sample
    da_th = np.zeros((S, nv, 18))
    da_th[:, :3, 3:6] = (
        np.einsum("sijk,sj->sik", dRt, pdd)
        - np.einsum("sij,sjk->sik", hat(omega), dv_lin)
        + np.einsum("sij,sjk->sik", hat(v_lin), domega)
    )
    da_th[:, 3:6, 3:6] = np.einsum("sijk,sj->sik", dE, Thdd) + np.einsum("sijkl,sl,sj->sik", d2E, Thd, Thd)
    da_thd = np.zeros((S, nv, 18))
    da_thd[:, :3, :3] = -np.einsum("sij,sjk->sik", hat(omega), Rt)
    da_thd[:, :3, 3:6] = np.einsum("sij,sjk->sik", hat(v_lin), E)
    da_thd[:, 3:6, 3:6] = Edot + np.einsum("sijk,sj->sik", dE, Thd)
    dq = T @ motion.dq_dz
    dqd = T @ motion.dqd_dz + dv_th @ motion.dq_dz
    dqdd = T @ motion.dqdd_dz + da_thd @ motion.dqd_dz + da_th @ motion.dq_dz
    # with respect to ż: v through T (the TaskMotion identity), a through θ̈ and θ̇
    dqdd_dzd = T @ motion.dqdd_dzd + da_thd @ motion.dq_dz
    return TaskMotion(th, v, a, dq, dqd, dqdd, dqdd_dzd)
