"""Inverse dynamics (1), u = A(q) q̈ + H(q, q̇) - Jᵀ F_c, with pinocchio's RNEA and its derivatives.

Batched over samples: a Python loop over pinocchio calls (about 1.4 µs each here), results
stacked. This module handles the fully actuated case (no contact forces), as in section III.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class InverseDynamics:
    """Torques (S, nv) and, when asked, their partial derivatives (S, nv, nv) each."""

    u: np.ndarray
    du_dq: np.ndarray | None = None
    du_dv: np.ndarray | None = None
    du_da: np.ndarray | None = None  # the mass matrix A(q)


def inverse_dynamics(model: pin.Model, data: pin.Data, q, v, a, derivatives: bool = True) -> InverseDynamics:
    """RNEA at every sample of q, v, a (S, nv); with ∂u/∂q, ∂u/∂q̇, ∂u/∂q̈ if ``derivatives``."""
    n_samples = q.shape[0]
    u = np.empty((n_samples, model.nv))
    if not derivatives:
        for i in range(n_samples):
            u[i] = pin.rnea(model, data, q[i], v[i], a[i])
        return InverseDynamics(u)
    du_dq = np.empty((n_samples, model.nv, model.nv))
    du_dv = np.empty_like(du_dq)
    mass = np.empty_like(du_dq)
    rnea_derivatives = pin.computeRNEADerivatives
    for i in range(n_samples):
        du_dq[i], du_dv[i], mass[i] = rnea_derivatives(model, data, q[i], v[i], a[i])
        u[i] = data.tau
    mass = np.triu(mass) + np.swapaxes(np.triu(mass, 1), 1, 2)  # pinocchio fills the upper triangle
    return InverseDynamics(u, du_dq, du_dv, mass)
