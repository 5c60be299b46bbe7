"""Where a legged phase's poses live: the sagittal plane of a planar robot or 3D space.

A pose (the pelvis', a swing foot's) is its position then its angles: (x, z, pitch) in the plane,
(x, y, z, roll, pitch, yaw) in space (ZYX angles, ``mjtraj.ik.spatial_stance``). A foot's place on
the floor is (x) or (x, y). The phases (double and single support, the walk) are written once over
a ``Space``; what differs between the two is here: the coordinates, the point kinematics, the legs'
inverse model, the contact forces' dimension and the left/right mirror.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjtraj.errors import ModelError
from mjtraj.kinematics import PlanarPoint, SpatialPoint
from mjtraj.model import Robot


@dataclass(frozen=True)
class Space:
    """The coordinates of a pose and what follows from them (module docstring)."""

    name: str  # "planar" | "3D"
    dims: int  # coordinates of a pose
    positions: int  # its first ``positions`` are a point's world coordinates, the rest angles
    height: int  # the pose coordinate that is the height above the floor
    lateral: int | None  # the one that is y, where there is one
    world: tuple[int, ...]  # the world axes (of x, y, z) that a point's coordinates are
    point: type  # a frame's origin as a function of q: PlanarPoint or SpatialPoint
    mirror: tuple[float, ...]  # a pose's signs in the sagittal mirror y -> -y
    swing_typical: tuple[float, ...]  # how far a swing foot's pose coordinates may move (the knots' scale)

    @property
    def floor(self) -> int:
        """How many coordinates a foot's place on the floor has: (x) or (x, y)."""
        return self.positions - 1

    @property
    def contact_dim(self) -> int:
        """Components of a contact force: (f_x, f_z) or (f_x, f_y, f_z)."""
        return self.positions

    @property
    def force_mirror(self) -> np.ndarray:
        """A contact force's signs in the sagittal mirror (a polar vector's)."""
        return np.array([1.0, -1.0, 1.0])[list(self.world)]

    @property
    def pose_typical(self) -> tuple[float, ...]:
        """How far a pelvis coordinate may move: 5 cm, 0.1 rad."""
        return (0.05,) * self.positions + (0.1,) * (self.dims - self.positions)

    def ankle_point(self, floor, height: float) -> np.ndarray:
        """A foot frame's origin (positions,) with the foot flat at ``floor`` (x) or (x, y)."""
        floor = tuple(float(c) for c in np.atleast_1d(floor))
        if len(floor) != self.floor:
            raise ModelError(f"a foot's place on the floor of a {self.name} robot has {self.floor} coordinates")
        return np.array([*floor, height])

    def flat(self, floor, height: float) -> np.ndarray:
        """A foot's pose (dims,) flat on the floor at ``floor``, pointing +x."""
        return np.concatenate([self.ankle_point(floor, height), np.zeros(self.dims - self.positions)])

    def feet(self, robot: Robot, ankles: dict, epsilon: float, swing: str | None, numerical: bool, tilt: float):
        """The legs' inverse model with the feet other than ``swing`` flat at ``ankles`` (side ->
        ankle point): ``PlanarFeet`` or ``SpatialFeet`` (``tilt``: its bound on a swing foot's
        angles)."""
        if self is PLANE:
            from mjtraj.ik.planar_stance import PlanarFeet

            if numerical:
                raise ModelError(f"model {robot.name}: a planar leg has its closed form only (no numerical inverse)")
            return PlanarFeet(robot, ankles, epsilon, swing=swing)
        from mjtraj.ik.spatial_stance import SpatialFeet

        eye = {s: np.eye(3) for s in ankles}
        return SpatialFeet(robot, ankles, eye, epsilon, swing=swing, numerical=numerical, tilt=tilt)


PLANE = Space(
    name="planar",
    dims=3,
    positions=2,
    height=1,
    lateral=None,
    world=(0, 2),
    point=PlanarPoint,
    mirror=(1.0, 1.0, 1.0),
    swing_typical=(0.1, 0.05, 0.1),
)
SPACE = Space(
    name="3D",
    dims=6,
    positions=3,
    height=2,
    lateral=1,
    world=(0, 1, 2),
    point=SpatialPoint,
    mirror=(1.0, -1.0, 1.0, -1.0, 1.0, -1.0),  # y, roll and yaw change sign
    swing_typical=(0.05, 0.05, 0.05, 0.1, 0.1, 0.1),
)


def space_of(robot: Robot) -> Space:
    """The space of a robot description's phases; ModelError for a model without one (a model
    file: no base, no feet)."""
    if robot.feet is None:
        raise ModelError(
            f"model {robot.name}: a legged phase needs a robot description (robots/NAME.toml: base, feet, motors), "
            "not a model file"
        )
    return PLANE if robot.feet["l"].planar else SPACE
