"""Analytic inverse geometric model of a planar two-link chain (the arm of section III, a leg).

Angles are positive from +x towards +z; θ1 is absolute, θ2 relative to link 1. The end point is
p(θ) = l1 (cos θ1, sin θ1) + l2 (cos(θ1+θ2), sin(θ1+θ2)) in the chain's (x, z) plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjtraj.errors import OutOfDomainError

_MAX_INDEX = {d: np.maximum.reduce(np.indices((2,) * d)) for d in range(1, 4)}  # max(j1..jd) per entry


@dataclass(frozen=True)
class PlanarTwoLink:
    """Two links of lengths l1, l2 (m); ``elbow`` = +1 for θ2 > 0, -1 for the other solution."""

    l1: float
    l2: float
    elbow: int = 1

    def forward(self, theta: np.ndarray) -> np.ndarray:
        """End-point positions (S, 2) for joint angles (S, 2)."""
        return self.derivatives(theta, order=0)[0]

    def derivatives(self, theta: np.ndarray, order: int = 3) -> list[np.ndarray]:
        """p and its derivative tensors with respect to θ up to ``order``: (S,2), (S,2,2), ...

        Every derivative of link i's term l_i (cos φ_i, sin φ_i), φ_i = Σ_{j≤i} θ_j, is the
        same vector turned by a quarter turn per order, for any mix of the joints j ≤ i.
        """
        theta = np.atleast_2d(theta)
        phi = np.cumsum(theta, axis=1)  # (S, 2)
        lengths = np.array([self.l1, self.l2])
        out = []
        for d in range(order + 1):
            turned = np.stack([np.cos(phi + d * np.pi / 2), np.sin(phi + d * np.pi / 2)], axis=1)
            term = turned * lengths  # (S, 2 coords, 2 links)
            if d == 0:
                out.append(term.sum(axis=2))
                continue
            # links i ≥ j for each j: the entry for joints (j1..jd) is the sum over i ≥ max(j)
            tail = np.cumsum(term[:, :, ::-1], axis=2)[:, :, ::-1]
            out.append(tail[:, :, _MAX_INDEX[d]])
        return out

    def inverse(self, p: np.ndarray) -> np.ndarray:
        """Joint angles (S, 2) reaching p (S, 2) on this elbow branch; raises outside (20)."""
        p = np.atleast_2d(p)
        r2 = np.sum(p**2, axis=1)
        c2 = (r2 - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)
        if np.any(np.abs(c2) > 1.0):
            raise OutOfDomainError(f"point out of reach of the two-link chain (|cos θ2| = {np.abs(c2).max():.6g} > 1)")
        theta2 = self.elbow * np.arccos(c2)
        theta1 = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(self.l2 * np.sin(theta2), self.l1 + self.l2 * np.cos(theta2))
        return np.stack([theta1, theta2], axis=1)
