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
    """Values (S, 4, n) of (25), rows in the order of ENVELOPE_SIGNS."""
    a, b = u / torque_max, v / speed_max
    return np.stack([a + b, a - b, -a + b, -a - b], axis=1) - 1.0


def envelope_jacobian(du, dv, torque_max, speed_max):
    """d(25)/dp (S, 4, n, P) from du/dp and dθ̇/dp (S, n, P)."""
    a, b = du / torque_max[:, None], dv / speed_max[:, None]
    plus, minus = a + b, a - b
    return np.stack([plus, minus, -minus, -plus], axis=1)
