"""Inequality constraints, each written c ≤ 0 at every sample.

- joint limits (2): q - q_max ≤ 0 and q_min - q ≤ 0, in rad;
- torque-speed envelope (25): ±u/u_max ± θ̇/θ̇_max - 1 ≤ 0 (the paper's rows divided by
  u_max θ̇_max), dimensionless: four rows per joint bound the diamond |u|/u_max + |θ̇|/θ̇_max ≤ 1.
"""

from __future__ import annotations

import numpy as np

ENVELOPE_SIGNS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)


def joint_limits(q, q_lower, q_upper):
    """Values (S, 2n): [q - q_max, q_min - q]; their derivative with respect to q is ±I."""
    return np.concatenate([q - q_upper, q_lower - q], axis=1)


def envelope(u, v, torque_max, speed_max):
    """Values (S, 4, n) of (25) and the constant partials d/du (4, n), d/dθ̇ (4, n)."""
    du = ENVELOPE_SIGNS[:, :1] / torque_max
    dv = ENVELOPE_SIGNS[:, 1:] / speed_max
    values = du[None] * u[:, None, :] + dv[None] * v[:, None, :] - 1.0
    return values, du, dv
