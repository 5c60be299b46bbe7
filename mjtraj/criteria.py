"""Energy criterion (28): ∫ Σ_j max(R_j u_j² / K_em,j² + u_j θ̇_j, 0) dt.

Joule losses in the windings plus the mechanical power given to the robot; power the robot gives
back is dissipated, not reused (the max). The optimizer works on a smoothed max,
smax(x) = (x + sqrt(x² + δ²)) / 2 with δ in W, which exceeds max(x, 0) by at most δ/2 per joint:
the gap on the criterion is at most n δ t_f / 2 and is reported beside the exact value.
"""

from __future__ import annotations

import numpy as np


def joint_power(u, v, resistance, kem):
    """Electrical power drawn per joint, R u²/K² + u θ̇, in W, shape (S, n)."""
    return resistance * u**2 / kem**2 + u * v


def smooth_max0(x, delta):
    """(x + sqrt(x² + δ²)) / 2 and its derivative; δ = 0 gives the exact max(x, 0)."""
    root = np.sqrt(x**2 + delta**2)
    if delta == 0.0:
        return np.maximum(x, 0.0), (x > 0).astype(float)
    return 0.5 * (x + root), 0.5 * (1.0 + x / root)


def smooth_max0_derivatives(x, delta):
    """First and second derivatives of the smoothed max at x (the second is 0 for δ = 0)."""
    if delta == 0.0:
        return (x > 0).astype(float), np.zeros_like(x)
    root = np.sqrt(x**2 + delta**2)
    return 0.5 * (1.0 + x / root), 0.5 * delta**2 / root**3


def energy_density(u, v, resistance, kem, delta):
    """Integrand of (28) per sample (S,), and its partials with respect to u and θ̇ (S, n)."""
    power = joint_power(u, v, resistance, kem)
    value, slope = smooth_max0(power, delta)
    return value.sum(axis=1), slope * (2.0 * resistance * u / kem**2 + v), slope * u


def cumulative_energy(t, u, v, resistance, kem) -> np.ndarray:
    """(28) with the exact max(·, 0), accumulated by the trapezoid rule along samples t (S,):
    how planned and simulated motions are compared (the last value is the energy)."""
    power = np.maximum(joint_power(u, v, resistance, kem), 0.0).sum(axis=1)
    return np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(t))])
