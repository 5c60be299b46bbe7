"""A plan as the simulation sees it: samples of q, q̇, q̈, u and the planned contact forces.

It is read from the arrays of ``trajectory.npz`` (the optimized motion on the 10x verification
grid), so a saved run can be validated again without optimizing. Between samples the reference
is interpolated linearly; on the 10x grid (a few ms apart) that is far below the tracking error.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjtraj.errors import MjtrajError


@dataclass(frozen=True)
class Plan:
    """Planned samples: t (S,), q (S, nq), v and a (S, nv), motor torques u (S, nu), contact
    points ``sites`` in contact throughout with world forces ``forces`` (S, P, 2) as (f_x, f_z),
    and the planner's contact model: Coulomb ``mu`` and least normal force ``f_min`` (N)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    u: np.ndarray
    sites: tuple[str, ...] = ()
    forces: np.ndarray | None = None
    mu: float | None = None
    f_min: float = 0.0
    engine: str = "pinocchio"  # whose coordinates q, v, a are in (they differ for free joints)

    def in_mujoco(self, robot) -> Plan:
        """The same plan in MuJoCo's coordinates (Robot.to_mujoco), as the simulation needs it."""
        if self.engine == "mujoco":
            return self
        q, v, a = robot.to_mujoco(self.q, self.v, self.a)
        return dataclasses.replace(self, q=q, v=v, a=a, engine="mujoco")

    @classmethod
    def from_arrays(cls, arrays) -> Plan:
        """From the arrays of ``trajectory.npz`` (or the dict ``run.trajectory_arrays`` returns)."""
        sites = tuple(str(s) for s in arrays["contact_sites"]) if "contact_sites" in arrays else ()
        forces = np.asarray(arrays["contact_forces"]) if sites else None
        return cls(
            np.asarray(arrays["t"]),
            np.asarray(arrays["q"]),
            np.asarray(arrays["qd"]),
            np.asarray(arrays["qdd"]),
            np.asarray(arrays["u"]),
            sites,
            forces,
            float(arrays["mu"]) if sites else None,
            float(arrays["f_min"]) if sites else 0.0,
        )

    @classmethod
    def load(cls, path: str | Path) -> Plan:
        path = Path(path)
        if not path.is_file():
            raise MjtrajError(f"plan {path} does not exist")
        try:
            with np.load(path) as data:
                return cls.from_arrays({k: data[k] for k in data.files})
        except (KeyError, ValueError, OSError) as exc:
            raise MjtrajError(f"plan {path} is not a trajectory.npz of mjtraj: {exc}") from None

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def at(self, times: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Samples (S, ...) interpolated linearly at ``times`` (T,), held at the ends: (T, ...).
        (Quaternions come out a little short of unit length; MuJoCo normalizes them.)"""
        flat = values.reshape(len(self.t), -1)
        out = np.stack([np.interp(times, self.t, flat[:, j]) for j in range(flat.shape[1])], axis=1)
        return out.reshape((len(times),) + values.shape[1:])
