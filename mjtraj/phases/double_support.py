"""Double support: both feet flat and fixed on the floor (5), the pelvis moves from rest to rest.

Reduced parametrization (II-D): z_a = the pelvis pose, (x, z, pitch) for a planar robot, (x, y, z,
roll, pitch, yaw) in 3D; q_b = the legs' joints from their inverse model (``mjtraj.phases.stance``),
each leg from its hip to its fixed ankle. The inverse exists while each hip-ankle distance stays
below thigh + shank (20); the optimizer keeps it ε below (23). The contact forces of both feet
(heel and toe in the plane, the sole corners in 3D, with the inscribed friction pyramid) come from
QP (14).

In a walk (``transfer``), QP (14) caps the loads of the feet that land and lift off
(``mjtraj.phases.transfer``).
"""

from __future__ import annotations

from dataclasses import dataclass

from mjtraj.description import SIDES
from mjtraj.errors import TaskError
from mjtraj.phases.stance import Stance, floor_key


@dataclass(frozen=True)
class DoubleSupport(Stance):
    """Both feet flat with their ankles above ``ankles`` (side → (x) or (x, y), yaw 0); the pelvis
    from ``start`` to ``end``, at rest at both ends."""

    transfer: tuple | None = None  # (landing, lifting) side, each "l", "r" or None: a walk's double support

    extra_rows = {"contact_margin": 1}

    @property
    def n_z(self) -> int:
        return self.space.dims

    @property
    def z_typical(self) -> tuple[float, ...]:
        return self.space.pose_typical

    def __post_init__(self):
        if set(self.ankles) != set(SIDES):
            raise TaskError("feet: a double support places both feet")
        if self.soles_overlap("l", self.ankles["l"], "r", self.ankles["r"]):
            raise TaskError(f"{floor_key('r', self.ankles['r'])}, {floor_key('l', self.ankles['l'])}: the feet overlap")
        for key, pose in (("pelvis.start", self.start), ("pelvis.end", self.end)):
            self.check_pose(key, pose)
