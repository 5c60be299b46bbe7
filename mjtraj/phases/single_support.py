"""Single support: the stance foot flat and fixed (5), the swing foot stepping over.

Reduced parametrization (II-D): z_a = (pelvis pose, swing foot pose), each (x, z, pitch) for a
planar robot, (x, y, z, roll, pitch, yaw) in 3D; the stance leg reaches from its hip to the fixed
stance ankle, the swing leg from its hip to the swing ankle, both by the legs' inverse model, each
with its existence constraint (23) (in 3D the swing foot's angles also stay within ±``tilt``:
``mjtraj.ik.spatial_stance``). The swing
foot starts flat on the floor and lands ``step`` further on in x, at rest (27). Obstacle (4): the
swing foot's contact points (heel and toe, or the sole corners) stay above the clearance profile

    b(x) = h_min sin²(π (x - x_0) / (x_1 - x_0))  for x between the point's lift-off x_0 and
    landing x_1 (0 elsewhere), i.e. b(x) - z ≤ 0,

so they never go below the floor and clear h_min at mid-step. With ``profile`` "sin" the bump is
h_min sin(π (x - x_0) / (x_1 - x_0)): it leaves the floor at a slope π h_min / (x_1 - x_0) instead
of flat, so the foot lifts before it moves on and lands from above instead of skimming the floor
(what a walk needs: a foot millimetres above the floor scuffs it at the least tracking error).
In 3D the swing foot also keeps ``gap`` m to the side of the stance foot: its corners' y stays
beyond the stance sole's inner edge by that much (a swing foot that rolls or turns in while it
passes the stance foot kicks it). The stance foot's forces come from QP (14): f_z ≥ f_min at each
contact point keeps the centre of pressure inside the foot.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mjtraj.description import SIDES
from mjtraj.dynamics import PhaseDynamics
from mjtraj.errors import TaskError
from mjtraj.phases.stance import Stance


@dataclass(frozen=True)
class SingleSupport(Stance):
    """Stance foot ``stance`` ("l" or "r") flat with its ankle above ``ankles[stance]``; the other
    from ``swing_start`` to ``step`` m further in x over ``clearance`` m; the pelvis from ``start``
    to ``end``, at rest at both ends."""

    stance: str = "l"
    swing_start: tuple = (0.0,)  # the swing ankle's place on the floor at lift-off: (x) or (x, y)
    step: float = 0.3  # m, forward in x
    clearance: float = 0.04  # m
    profile: str = "sin2"  # the clearance bump: "sin2" (flat at lift-off and landing) or "sin"
    tilt: float = 0.5  # rad, in 3D the bound on the swing foot's angles (the spatial legs' domain)
    gap: float = 0.01  # m, least lateral distance of the swing sole's corners from the stance sole (3D)

    @property
    def n_z(self) -> int:
        return 2 * self.space.dims

    @property
    def z_typical(self) -> tuple[float, ...]:
        return self.space.pose_typical + self.space.swing_typical

    @property
    def extra_rows(self) -> dict[str, int]:
        n = len(self.robot.feet[self.swing].contact_sites)
        rows = {"contact_margin": 1, "clearance": n}
        return rows | ({"foot_separation": n} if self.space.lateral is not None else {})

    @property
    def initial_lift(self) -> tuple[int, float]:
        """The initial guess lifts the swing ankle's height by 1.5 clearance mid-step."""
        return self.space.dims + self.space.height, 1.5 * self.clearance

    def __post_init__(self):
        if self.stance not in SIDES:
            raise TaskError(f'stance.foot = "{self.stance}": must be "l" or "r"')
        if set(self.ankles) != {self.stance}:
            raise TaskError("stance: a single support places the stance foot only")
        if self.step == 0:
            raise TaskError("swing.step = 0: must not be 0 (m, forward)")
        if self.clearance < 0:
            raise TaskError(f"swing.clearance = {self.clearance}: must be ≥ 0 m")
        if self.profile not in ("sin", "sin2"):
            raise TaskError(f'swing.profile = "{self.profile}": "sin" or "sin2"')
        stance_floor = self.ankles[self.stance]
        for key, floor in (("swing.start", self.swing_start), ("swing.step", self.landing)):
            if self.soles_overlap(self.swing, floor, self.stance, stance_floor):
                where = "lifts off from" if key == "swing.start" else "lands on"
                gap = abs(float(np.atleast_1d(floor)[0]) - float(np.atleast_1d(stance_floor)[0]))
                raise TaskError(
                    f"{key}: the swing foot {where} the stance foot (ankles {gap:.3g} m apart in x at "
                    f"x = {float(np.atleast_1d(floor)[0]):.3g} m)"
                )
        self.check_pose("pelvis.start", self.z_start)
        self.check_pose("pelvis.end", self.z_end)

    @property
    def swing(self) -> str:
        return "r" if self.stance == "l" else "l"

    @property
    def placed(self) -> dict:
        return dict(self.ankles) | {self.swing: self.swing_start}

    @property
    def landing(self) -> tuple:
        """The swing ankle's place on the floor where it lands."""
        floor = np.atleast_1d(np.asarray(self.swing_start, dtype=float)).copy()
        floor[0] += self.step
        return tuple(float(c) for c in floor)

    @property
    def z_start(self) -> np.ndarray:
        flat = self.space.flat(self.swing_start, self.ankle_height(self.swing))
        return np.concatenate([np.asarray(self.start, dtype=float), flat])

    @property
    def z_end(self) -> np.ndarray:
        flat = self.space.flat(self.landing, self.ankle_height(self.swing))
        return np.concatenate([np.asarray(self.end, dtype=float), flat])

    # --- obstacle (4): the swing foot's clearance; the feet's separation (3D) -----------------
    @cached_property
    def _swing_points(self) -> list[tuple[object, float, float]]:
        """The swing foot's contact points with their lift-off and landing x."""
        out = []
        x0 = float(np.atleast_1d(self.swing_start)[0])
        for site in self.robot.feet[self.swing].contact_sites:
            point = self.space.point.from_model(self.robot.pin_model, self.robot.frame_id(site))
            dx = self.robot.site_position_in_body(site)[0]
            out.append((point, x0 + dx, x0 + self.step + dx))
        return out

    def clearance_rows(self, q: np.ndarray, derivatives: bool):
        """b(x) - z ≤ 0 for the swing foot's contact points (S, n), with d/dq (S, n, nv)."""
        h = self.space.height
        values, grads = [], []
        for point, x0, x1 in self._swing_points:
            p, J = point.derivatives(q, order=1)[:2]
            phase = np.clip((p[:, 0] - x0) / (x1 - x0), 0.0, 1.0)
            inside = (phase > 0) & (phase < 1)
            if self.profile == "sin":
                bump = self.clearance * np.sin(np.pi * phase)
                dbump = np.where(inside, self.clearance * np.pi * np.cos(np.pi * phase) / (x1 - x0), 0.0)
            else:
                bump = self.clearance * np.sin(np.pi * phase) ** 2
                dbump = np.where(inside, self.clearance * np.pi * np.sin(2 * np.pi * phase) / (x1 - x0), 0.0)
            values.append(bump - p[:, h])
            if derivatives:
                grads.append(dbump[:, None] * J[:, 0] - J[:, h])
        if not derivatives:
            return np.stack(values, axis=1), None
        return np.stack(values, axis=1), np.stack(grads, axis=1)

    @cached_property
    def _inner_edge(self) -> tuple[float, float]:
        """The stance sole's inner edge y and the side the swing foot stays on (+1: left of it)."""
        sole_y = self.robot.feet[self.stance].sole_y
        side = 1.0 if self.swing == "l" else -1.0
        return float(self.ankles[self.stance][1] + (sole_y[1] if side > 0 else sole_y[0])), side

    def separation_rows(self, q: np.ndarray, derivatives: bool):
        """side (edge - y) + gap ≤ 0 for the swing sole's corners (S, 4), with d/dq (S, 4, nv)."""
        edge, side = self._inner_edge
        values, grads = [], []
        for point, _, _ in self._swing_points:
            p, J = point.derivatives(q, order=1)[:2]
            values.append(side * (edge - p[:, 1]) + self.gap)
            if derivatives:
                grads.append(-side * J[:, 1])
        if not derivatives:
            return np.stack(values, axis=1), None
        return np.stack(values, axis=1), np.stack(grads, axis=1)

    def dynamics(self, q, v, a, derivatives: bool = True, fraction: np.ndarray | None = None) -> PhaseDynamics:
        dyn = super().dynamics(q, v, a, derivatives)
        rows_of = {"clearance": self.clearance_rows}
        if self.space.lateral is not None:
            rows_of["foot_separation"] = self.separation_rows
        for name, rows_fn in rows_of.items():
            rows, drows = rows_fn(q, derivatives)
            dyn.extra[name] = rows
            if derivatives:
                full = np.zeros(rows.shape + (3 * v.shape[1],))
                full[:, :, : v.shape[1]] = drows
                dyn.dextra[name] = full
        return dyn
