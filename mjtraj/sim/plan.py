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
    points ``sites`` with world forces ``forces`` (S, P, 2) as (f_x, f_z) or (S, P, 3), the
    planner's contact model: Coulomb ``mu`` and least normal force ``f_min`` (N), and which points
    are on the floor at each sample, ``active`` (S, P) bool (None: all of them throughout; a walk
    switches contacts). A sample at a switch belongs to the phase that ends there."""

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
    active: np.ndarray | None = None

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
            active=np.asarray(arrays["contact_active"], dtype=bool) if "contact_active" in arrays else None,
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
    def switches(self) -> bool:
        """Whether the contacts change along the plan."""
        return self.active is not None and not np.all(self.active == self.active[0])

    def active_at(self, times: np.ndarray) -> np.ndarray:
        """Which contact points are on the floor at ``times`` (T,): (T, P) bool. Between two samples,
        the later one's (so a switch happens right after the sample that ends a phase)."""
        if self.active is None:
            return np.ones((len(times), len(self.sites)), dtype=bool)
        k = np.clip(np.searchsorted(self.t, times, side="left"), 0, len(self.t) - 1)
        return self.active[k]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def at(self, times: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Samples (S, ...) interpolated linearly at ``times`` (T,), held at the ends: (T, ...).
        (Quaternions come out a little short of unit length; MuJoCo normalizes them.)"""
        flat = values.reshape(len(self.t), -1)
        out = np.stack([np.interp(times, self.t, flat[:, j]) for j in range(flat.shape[1])], axis=1)
        return out.reshape((len(times),) + values.shape[1:])
