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

    def __post_init__(self):
        # the chain's velocity columns, made once (they depend on the model alone)
        object.__setattr__(self, "columns", _chain_columns(self.model, self.chain))

    def derivatives(self, q: np.ndarray, order: int = 2) -> list[np.ndarray]:
        """p (S, 3), J (S, 3, nv) and, for order 2, dJ (S, 3, nv, nv) with dJ[..., j, t] = ∂J_j/∂t."""
        p, J, dJ = spatial_points([self], q, order)
        return [p, J] if order < 2 else [p, J, dJ]


def _chain_columns(model: pin.Model, chain: tuple[int, ...]):
    """A chain's velocity columns: v indices, slide mask, the joint each column's axis and origin
    belong to, and that axis in the joint's frame (a free flyer: its three slides, then its three
    hinges, along the base's axes)."""
    index, slide, owner, local = [], [], [], []
    for j in chain:
        joint = model.joints[j]
        name = joint.shortname()
        if name == "JointModelFreeFlyer":
            for k in range(6):
                index.append(joint.idx_v + k)
                slide.append(k < 3)
                owner.append(j)
                local.append(np.eye(3)[k % 3])
            continue
        axis = {"X": 0, "Y": 1, "Z": 2}.get(name[-1]) if name[-2] in "RP" else None
        index.append(joint.idx_v)
        slide.append(name.startswith("JointModelP"))
        owner.append(j)
        local.append(np.eye(3)[axis] if axis is not None else np.asarray(joint.extract().axis, dtype=float))
    return np.array(index), np.array(slide), np.array(owner), np.array(local)


_LAST_PLACEMENTS: list = [None]  # (model, q's bytes, placements) of the last call


def joint_placements(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Every joint's world placement (S, njoints, 4, 4) at the configurations q (S, nq), one
    forward kinematics per sample. The last call's are kept (read-only): the legs' chains and the
    contact points ask for the same samples one after the other in an evaluation."""
    q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
    key = q.tobytes()
    last = _LAST_PLACEMENTS[0]
    if last is not None and last[0] is model and last[1] == key:
        return last[2]
    data = model.createData()
    H = np.empty((q.shape[0], model.njoints, 4, 4))
    for s in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[s])
        H[s] = [M.homogeneous for M in data.oMi]
    H.flags.writeable = False
    _LAST_PLACEMENTS[0] = (model, key, H)
    return H


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis, broadcast (np.cross without its axis juggling), each component
    written into the result in place (np.stack of the three cost 4x as much on dJ's arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def spatial_points(points, q: np.ndarray, order: int = 2):
    """Positions (S, 3P), Jacobians (S, 3P, nv) and, for order 2, dJ (S, 3P, nv, nv) of several
    SpatialPoints of one model (rows 3i..3i+2: point i), with SpatialPoint's formulas: one forward
    kinematics per sample for all of them, and the columns' algebra per chain that points share
    (a sole's corners) in compiled code (``mjtraj.point_jacobians``)."""
    from mjtraj.point_jacobians import chain_points

    q = np.atleast_2d(q)
    model = points[0].model
    S, nv, P = q.shape[0], model.nv, len(points)
    joints = sorted({j for pt in points for j in pt.chain} | {model.frames[pt.frame_id].parentJoint for pt in points})
    slot = {j: i for i, j in enumerate(joints)}
    H = joint_placements(model, q)[:, joints]  # forward kinematics per sample
    R, T = np.ascontiguousarray(H[:, :, :3, :3]), np.ascontiguousarray(H[:, :, :3, 3])
    p_all = np.zeros((S, 3 * P))
    J_all = np.zeros((S, 3 * P, nv))
    dJ_all = np.zeros((S, 3 * P, nv, nv)) if order >= 2 else np.zeros((1, 1, 1, 1))
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, pt in enumerate(points):
        groups.setdefault(pt.chain, []).append(i)
    for chain, members in groups.items():
        index, slide, owner, local = points[members[0]].columns
        frames = [model.frames[points[i].frame_id] for i in members]
        chain_points(
            R,
            T,
            np.array([slot[j] for j in owner]),
            np.ascontiguousarray(local, dtype=float),
            np.ascontiguousarray(slide, dtype=bool),
            np.array([slot[f.parentJoint] for f in frames]),
            np.array([f.placement.translation for f in frames]),
            3 * np.array(members),
            np.ascontiguousarray(index),
            6 if model.joints[chain[0]].shortname() == "JointModelFreeFlyer" else 0,
            order,
            p_all,
            J_all,
            dJ_all,
        )
    return p_all, J_all, dJ_all if order >= 2 else None
