"""Inverse dynamics (1), u = A(q) q̈ + H(q, q̇) - Jᵀ F_c, with pinocchio's RNEA and its derivatives.

A(q) includes the joints' armature (rotor inertia; pinocchio's RNEA and CRBA add it) and H(q, q̇)
their viscous damping b q̇ (which pinocchio's RNEA leaves out): the torque a motor must give for
a motion of the robot MuJoCo simulates, whose passive force is -b q̇ (``rnea``).

Batched over samples: a Python loop over pinocchio calls (about 1.4 µs each here), results
stacked. ``inverse_dynamics`` is the fully actuated case (no contact forces, section III);
phases with contacts get their torques from ``mjtraj.contact``. Either way a phase hands the
formulation a ``PhaseDynamics``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin


def joint_damping(model: pin.Model) -> np.ndarray | None:
    """The joints' viscous damping b (nv,), or None where there is none: read once per batch, not
    per sample (pinocchio copies the vector at every access)."""
    b = np.array(model.damping)
    return b if b.any() else None


def rnea(model: pin.Model, data: pin.Data, q, v, a, damping: np.ndarray | None) -> np.ndarray:
    """τ = RNEA(q, q̇, q̈) + b q̇ at one state (nv,), ``damping`` = ``joint_damping(model)``."""
    tau = pin.rnea(model, data, q, v, a)
    return tau if damping is None else tau + damping * v


@dataclass(frozen=True)
class InverseDynamics:
    """Torques (S, nv) and, when asked, their partial derivatives (S, nv, nv) each."""

    u: np.ndarray
    du_dq: np.ndarray | None = None
    du_dv: np.ndarray | None = None
    du_da: np.ndarray | None = None  # the mass matrix A(q)


def inverse_dynamics(model: pin.Model, data: pin.Data, q, v, a, derivatives: bool = True) -> InverseDynamics:
    """RNEA at every sample of q, v, a (S, nv); with ∂u/∂q, ∂u/∂q̇, ∂u/∂q̈ if ``derivatives``.

    The loop only calls pinocchio and stores; the damping b q̇ (and b in ∂u/∂q̇) is added once for
    the batch: the same sums as ``rnea`` per sample, to the bit."""
    n_samples = q.shape[0]
    u = np.empty((n_samples, model.nv))
    damping = joint_damping(model)
    if not derivatives:
        for i in range(n_samples):
            u[i] = pin.rnea(model, data, q[i], v[i], a[i])
        if damping is not None:
            u += damping * v
        return InverseDynamics(u)
    du_dq = np.empty((n_samples, model.nv, model.nv))
    du_dv = np.empty_like(du_dq)
    mass = np.empty_like(du_dq)
    for i in range(n_samples):
        du_dq[i], du_dv[i], mass[i] = pin.computeRNEADerivatives(model, data, q[i], v[i], a[i])
        u[i] = data.tau
    if damping is not None:
        u += damping * v
        du_dv += np.diag(damping)
    mass = np.triu(mass) + np.swapaxes(np.triu(mass, 1), 1, 2)  # pinocchio fills the upper triangle
    return InverseDynamics(u, du_dq, du_dv, mass)


@dataclass(frozen=True)
class PhaseDynamics:
    """What a phase's dynamics give the formulation, per sample.

    u (S, nu): motor torques; du (S, nu, 3 nv): their derivatives with respect to (q, q̇, q̈)
    stacked; extra: further inequality rows ≤ 0 by name, (S, k) each, with derivatives
    (S, k, 3 nv) in dextra; forces (S, 2P): contact forces, if any (for reports).
    """

    u: np.ndarray
    du: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    dextra: dict[str, np.ndarray] = field(default_factory=dict)
    forces: np.ndarray | None = None


def fully_actuated(model: pin.Model, data: pin.Data, q, v, a, derivatives: bool = True) -> PhaseDynamics:
    """u = RNEA(q, q̇, q̈) when every joint has a motor (the arm)."""
    dyn = inverse_dynamics(model, data, q, v, a, derivatives)
    if not derivatives:
        return PhaseDynamics(dyn.u)
    return PhaseDynamics(dyn.u, np.concatenate([dyn.du_dq, dyn.du_dv, dyn.du_da], axis=2))
