"""Planar forward kinematics of a point of a planar tree, with derivatives to third order.

For a robot in the x-z plane whose joints are slides along x and z followed by hinges about -y
(the planar biped, the arm), a point's position is

    p(q) = s(q) + Σ_k R(Φ_k) c_k,     Φ_k = q_{r_1} + … + q_{r_k},

with s the slides, c_k the constant offset (in the x-z plane) from hinge k to the next hinge or
to the point, and R(Φ) the rotation by Φ from +x towards +z. Every derivative with respect to
hinges i1..id is Σ_{k ≥ max(i)} R(Φ_k + dπ/2) c_k, and derivatives involving a slide vanish past
the first order. The contact Jacobians J(q) and the derivative of Jᵀf at a fixed world force f
(which pinocchio's external-force derivatives, in local frames, do not give) come from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mjtraj.errors import ModelError

_AXES = {"JointModelPX": 0, "JointModelPZ": 1}


@dataclass(frozen=True)
class PlanarPoint:
    """A frame's origin as a planar chain: slide columns, hinge columns, offsets c_k (K+1, 2)."""

    name: str
    nv: int
    slides: tuple[tuple[int, int], ...]  # (v index, world axis 0 = x, 1 = z)
    hinges: tuple[int, ...]  # v index of each hinge from root to leaf
    offsets: np.ndarray  # c_0 .. c_K in (x, z)

    @classmethod
    def from_model(cls, model: pin.Model, frame_id: int) -> PlanarPoint:
        """Read the chain from root to a frame; the model must be planar (x-z, hinges about -y)."""
        frame = model.frames[frame_id]
        path, j = [], frame.parentJoint
        while j > 0:
            path.append(j)
            j = model.parents[j]
        path.reverse()
        slides, hinges, offsets = [], [], [np.zeros(2)]
        for j in path:
            placement = model.jointPlacements[j]
            if not np.allclose(placement.rotation, np.eye(3)):
                raise ModelError(f"frame {frame.name}: joint {model.names[j]} is rotated; planar kinematics needs none")
            offsets[-1] = offsets[-1] + placement.translation[[0, 2]]
            kind = model.joints[j].shortname()
            if kind in _AXES:
                if hinges:
                    raise ModelError(f"frame {frame.name}: slide {model.names[j]} after a hinge is not planar-root")
                slides.append((model.joints[j].idx_v, _AXES[kind]))
            elif kind == "JointModelRevoluteUnaligned" and np.allclose(model.joints[j].extract().axis, [0, -1, 0]):
                hinges.append(model.joints[j].idx_v)
                offsets.append(np.zeros(2))
            elif kind == "JointModelRY" or (kind == "JointModelRevoluteUnaligned"):
                raise ModelError(f"frame {frame.name}: hinge {model.names[j]} must turn about -y")
            else:
                raise ModelError(f"frame {frame.name}: joint {model.names[j]} ({kind}) is not planar")
        offsets[-1] = offsets[-1] + frame.placement.translation[[0, 2]]
        return cls(frame.name, model.nv, tuple(slides), tuple(hinges), np.array(offsets))

    def derivatives(self, q: np.ndarray, order: int = 2) -> list[np.ndarray]:
        """p (S, 2) and its derivative tensors with respect to v up to ``order``: (S, 2, nv, …)."""
        q = np.atleast_2d(q)
        S = q.shape[0]
        angles = np.zeros((S, len(self.hinges) + 1))
        if self.hinges:
            angles[:, 1:] = np.cumsum(q[:, list(self.hinges)], axis=1)
        out = []
        for d in range(order + 1):
            phi = angles + d * np.pi / 2
            c, s = np.cos(phi), np.sin(phi)
            w = np.stack(
                [c * self.offsets[:, 0] - s * self.offsets[:, 1], s * self.offsets[:, 0] + c * self.offsets[:, 1]],
                axis=1,
            )  # (S, 2, K+1): R(Φ_k + dπ/2) c_k
            if d == 0:
                p = w.sum(axis=2)
                for idx, axis in self.slides:
                    p[:, axis] += q[:, idx]
                out.append(p)
                continue
            tail = np.cumsum(w[:, :, ::-1], axis=2)[:, :, ::-1]  # Σ_{k ≥ i}
            tensor = np.zeros((S, 2) + (self.nv,) * d)
            hinge_pos = {v: i + 1 for i, v in enumerate(self.hinges)}  # hinge i acts on Φ_k, k ≥ i + 1
            for combo in np.ndindex(*(len(self.hinges),) * d):
                cols = tuple(self.hinges[i] for i in combo)
                tensor[(slice(None), slice(None)) + cols] = tail[:, :, max(hinge_pos[c] for c in cols)]
            if d == 1:
                for idx, axis in self.slides:
                    tensor[:, axis, idx] = 1.0
            out.append(tensor)
        return out
