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


@dataclass(frozen=True)
class SpatialPoint:
    """A frame's origin on a tree of revolute and prismatic joints under a free flyer (or a fixed
    base), in 3D.

    Its velocity Jacobian column for a revolute joint (world axis a_j through o_j) is
    a_j × (p - o_j), for a prismatic one a_j; for the free flyer's linear and angular coordinates
    (pinocchio's: local to the base) R e_k and (R e_k) × (p - p_b). Every column is
    differentiated along each tangent direction t of the configuration (as pin.integrate moves
    q): a revolute joint t turns the axes, origins and the point downstream of it about its
    axis, a prismatic one moves them along its axis, the base rotation turns everything about
    R e_k through p_b, the base translation moves everything. These
    give dJ/dq exactly, which pinocchio's kinematic Hessians (spatial, not point velocities)
    do not directly.
    """

    name: str
    frame_id: int
    chain: tuple[int, ...]  # joint ids from the root to the frame's joint
    model: pin.Model

    @classmethod
    def from_model(cls, model: pin.Model, frame_id: int) -> SpatialPoint:
        path, j = [], model.frames[frame_id].parentJoint
        while j > 0:
            path.append(j)
            j = model.parents[j]
        path.reverse()
        for j in path:
            kind = model.joints[j].shortname()
            if kind != "JointModelFreeFlyer" and not kind.startswith(("JointModelR", "JointModelP")):
                raise ModelError(
                    f"frame {model.frames[frame_id].name}: joint {model.names[j]} ({kind}) is not supported"
                )
        return cls(model.frames[frame_id].name, frame_id, tuple(path), model)

    def _columns(self, data):
        """Per velocity column on the chain: (v index, kind, world axis, world origin)."""
        out = []
        for j in self.chain:
            joint, M = self.model.joints[j], data.oMi[j]
            if joint.shortname() == "JointModelFreeFlyer":
                for k in range(3):
                    out.append((joint.idx_v + k, "slide", M.rotation[:, k], M.translation))
                for k in range(3):
                    out.append((joint.idx_v + 3 + k, "hinge", M.rotation[:, k], M.translation))
            else:
                name = joint.shortname()
                axis = {"X": 0, "Y": 1, "Z": 2}.get(name[-1]) if name[-2] in "RP" else None
                local = np.eye(3)[axis] if axis is not None else joint.extract().axis
                kind = "slide" if name.startswith("JointModelP") else "hinge"
                out.append((joint.idx_v, kind, M.rotation @ local, M.translation))
        return out

    def derivatives(self, q: np.ndarray, order: int = 2) -> list[np.ndarray]:
        """p (S, 3), J (S, 3, nv) and, for order 2, dJ (S, 3, nv, nv) with dJ[..., j, t] = ∂J_j/∂t."""
        q = np.atleast_2d(q)
        S, nv = q.shape[0], self.model.nv
        data = self.model.createData()
        p = np.zeros((S, 3))
        A, O = None, None
        for s in range(S):  # forward kinematics per sample; the algebra below is batched
            pin.framesForwardKinematics(self.model, data, q[s])
            p[s] = data.oMf[self.frame_id].translation
            cols = self._columns(data)
            if A is None:
                index = np.array([c[0] for c in cols])
                slide = np.array([c[1] == "slide" for c in cols])
                A, O = np.zeros((S, len(cols), 3)), np.zeros((S, len(cols), 3))
            A[s] = [c[2] for c in cols]
            O[s] = [c[3] for c in cols]
        n = len(index)
        lever = p[:, None] - O  # (S, n, 3)
        columns = np.where(slide[None, :, None], A, np.cross(A, lever))
        J = np.zeros((S, 3, nv))
        J[:, :, index] = np.swapaxes(columns, 1, 2)
        if order < 2:
            return [p, J]
        # direction t (axis 1) moves column j (axis 2): all of the robot for the base's
        # directions, what lies downstream of t for a joint
        base = np.arange(n) < self._n_base
        turned = base[:, None] | (np.arange(n)[None, :] > np.arange(n)[:, None])  # (t, j)
        a_t, a_j = A[:, :, None], A[:, None, :]
        o_t, o_j = O[:, :, None], O[:, None, :]
        mask = turned[None, :, :, None]
        slide_t = slide[None, :, None, None]
        dp = np.where(slide[None, :, None], A, np.cross(A, lever))[:, :, None]  # (S, t, 1, 3)
        da = np.where(slide_t, 0.0, np.cross(a_t, a_j) * mask)
        do = np.where(slide_t, a_t * mask, np.cross(a_t, o_j - o_t) * mask)
        value = np.where(slide[None, None, :, None], da, np.cross(da, p[:, None, None] - o_j) + np.cross(a_j, dp - do))
        dJ = np.zeros((S, 3, nv, nv))
        dJ[:, :, index[:, None], index[None, :]] = np.transpose(value, (0, 3, 2, 1))  # (S, 3, j, t)
        return [p, J, dJ]

    @property
    def _n_base(self) -> int:
        """Columns of the free flyer (6) at the head of the chain, or 0 on a fixed base."""
        return 6 if self.chain and self.model.joints[self.chain[0]].shortname() == "JointModelFreeFlyer" else 0
