"""What the formulations use of a phase, declared: ``Phase`` (the reduced and full formulations),
``FullPhase`` (the full one's equalities), and ``PhaseDefaults``, the values a phase has unless it
says otherwise. Every phase in mjtraj.phases derives from PhaseDefaults and satisfies Phase
(tests/test_phases.py checks it)."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mjtraj.dynamics import PhaseDynamics
from mjtraj.ik.inverse import TaskMotion
from mjtraj.model import Robot


@runtime_checkable
class Phase(Protocol):
    """A fixed-contact phase (or a point held on a path) in its reduced coordinates z (n_z)."""

    robot: Robot
    n_z: int
    z_typical: tuple[float, ...] | None  # how far each z may move (the knots' scale); None: its span
    extra_rows: Mapping[str, int]  # inequality rows per sample beyond (2) and (25), by kind
    initial_lift: tuple[int, float] | None  # (coordinate, height) the first guess lifts mid-phase
    sites: tuple[str, ...]  # contact sites, in the order of the forces

    @property
    def z_start(self) -> Any: ...  # rest state at t = 0 (a float or (n_z,))

    @property
    def z_end(self) -> Any: ...

    @property
    def timed(self) -> bool: ...  # whether dynamics depends on the phase's fraction t / t_f

    def domain(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(23) at every sample, ≤ 0 inside, and its gradient with respect to z."""

    def task_motion(self, z: np.ndarray, zd: np.ndarray, zdd: np.ndarray, jacobian: bool = True) -> TaskMotion:
        """(q, q̇, q̈) from (z, ż, z̈), with their Jacobians (21)-(22) if asked."""

    def dynamics(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, derivatives: bool = True, fraction: np.ndarray | None = None
    ) -> PhaseDynamics:
        """Motor torques (1), contact forces and the extra rows at every sample (``fraction``: each
        sample's t / t_f, for a timed phase)."""

    def clamp(self, z: np.ndarray) -> np.ndarray:
        """z pulled back into the domain (the baselines that step outside it)."""


@runtime_checkable
class FullPhase(Phase, Protocol):
    """A phase the full formulation (II-C) can take: its constraint (12) as equalities in q."""

    equality_orders: tuple[int, ...]

    @property
    def full(self) -> bool: ...  # whether its equalities are implemented (a 3D stance's are not)

    @property
    def q_start(self) -> np.ndarray: ...

    @property
    def q_end(self) -> np.ndarray: ...

    def equalities(self, q: np.ndarray, v: np.ndarray, a: np.ndarray):
        """(12) and its time derivatives at the given samples, with their Jacobians."""

    def path_violation(self, q: np.ndarray) -> float:
        """How far the constraint is from holding along q, m."""


class PhaseDefaults:
    """What a phase is unless it says otherwise."""

    z_typical: tuple[float, ...] | None = None
    extra_rows: Mapping[str, int] = MappingProxyType({})
    initial_lift: tuple[int, float] | None = None
    sites: tuple[str, ...] = ()
    timed: bool = False
    leg_existence = None  # legged phases: (23) from the joints, (values (S, 2), Jacobians), for the full formulation
    contact = None  # phases with contacts: their ContactDynamics (QP (14))
