"""The load transfer of a walk's double support: caps on each switching foot's load in QP (14).

In a double support between two single supports, the weight moves from the foot that lifts off
at the end to the one that landed at the start. Along the phase's fraction s = t / t_f,

    Σ f_z(landing) ≤ n f_min + m g (b + k s),     Σ f_z(lifting) ≤ n f_min + m g (b + k (1 - s)),

n the foot's contact points, k the rate, b the slack. At a touchdown the landing foot takes
over from near n f_min (its least load), and at lift-off the lifting foot is down to it, instead
of QP (14) moving the weight at once, which a real contact (and MuJoCo's) cannot do. The slack b
keeps (14) strictly feasible at s = 0 and 1: with b = 0 the cap and the f_min rows would pin
that foot's forces whatever the motion, and the margin t* would sit at 0 with degenerate duals.
"""

from __future__ import annotations

import numpy as np

from mjtraj.contact import GRAVITY

RATE = 2.0  # k, m g per unit of s
SLACK = 0.02  # b, m g


def capped_feet(sites, transfer) -> list[tuple[int, tuple[int, ...]]]:
    """For the landing (+1) and the lifting (-1) foot of ``transfer`` = (landing, lifting) sides
    ("l", "r" or None): the ramp's sign and the foot's contact points (indices into ``sites``)."""
    out = []
    for role, side in zip((1, -1), transfer or (), strict=False):
        if side is not None:
            out.append((role, tuple(i for i, s in enumerate(sites) if s.endswith(f"_{side}"))))
    return out


def load_caps(capped, f_min: float, weight: float, fraction: np.ndarray) -> np.ndarray:
    """Each capped foot's load cap (S, feet), N, at the phase fractions s (S,)."""
    columns = []
    for role, points in capped:
        ramp = fraction if role > 0 else 1.0 - fraction
        columns.append(len(points) * f_min + weight * (SLACK + RATE * ramp))
    return np.stack(columns, axis=1)


def phase_caps(phase, fraction: np.ndarray) -> np.ndarray | None:
    """A double support's load caps at its fractions s (None where it transfers no load): the
    phase has robot, sites, f_min and ``transfer``."""
    if phase.transfer is None:
        return None
    weight = phase.robot.total_mass * GRAVITY
    return load_caps(capped_feet(phase.sites, phase.transfer), phase.f_min, weight, fraction)
