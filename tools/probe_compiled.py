"""How fast a compiled per-sample kernel would be: the humanoid walk's single-support contact
points (p, J and the second derivatives over the 18 velocities, at 30 samples: what
``spatial_points`` computes for an evaluation at order 2) written symbolically in CasADi, run
by CasADi's virtual machine and JIT-compiled by the system's C compiler, against numpy.

    pip install casadi && python tools/probe_compiled.py [--compiler gcc]

Prints the three times, the compilation's, and the largest differences of p and J from
``spatial_points`` (the probe's second derivatives are the symmetric ∂²p/∂v², not dJ along
pin.integrate's directions, so they are not compared). CasADi is not a dependency of mjtraj.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjtraj.kinematics import spatial_points  # noqa: E402
from mjtraj.optimize import build_formulation  # noqa: E402
from mjtraj.task import load_task  # noqa: E402

SAMPLES = 30
REPEAT = 50


def _skew(ca, a):
    return ca.vertcat(ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0))


def _exp(ca, w):
    """Rodrigues' formula, safe at w = 0."""
    theta = ca.sqrt(ca.dot(w, w) + 1e-300)
    K = _skew(ca, w)
    return ca.SX.eye(3) + ca.sin(theta) / theta * K + (1 - ca.cos(theta)) / theta**2 * (K @ K)


def _points_function(ca, model, points):
    """(p, J, ∂²p/∂v²) at q of the points, J and the second derivatives along pinocchio's
    tangent directions at q (free flyer: local linear, local angular; then the hinges)."""
    q, v = ca.SX.sym("q", model.nq), ca.SX.sym("v", model.nv)
    x, y, z, w = q[3], q[4], q[5], q[6]
    R_base = ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )
    placements = {1: (R_base @ _exp(ca, v[3:6]), q[0:3] + R_base @ v[0:3])}
    for j in range(2, model.njoints):
        R, p = placements[model.parents[j]]
        local = model.jointPlacements[j]
        joint = model.joints[j]
        name = joint.shortname()
        axis = {"X": [1, 0, 0], "Y": [0, 1, 0], "Z": [0, 0, 1]}.get(name[-1]) if name[-2] in "RP" else None
        axis = axis if axis is not None else list(joint.extract().axis)
        angle = q[joint.idx_q] + v[joint.idx_v]
        placements[j] = (R @ ca.DM(local.rotation) @ _exp(ca, ca.DM(axis) * angle), p + R @ ca.DM(local.translation))
    corners = []
    for pt in points:
        frame = model.frames[pt.frame_id]
        R, p = placements[frame.parentJoint]
        corners.append(p + R @ ca.DM(frame.placement.translation))
    P = ca.vertcat(*corners)
    J = ca.jacobian(P, v)
    H = ca.jacobian(ca.vec(J), v)
    at_q = ca.Function("points", [q, v], [P, J, H])
    return ca.Function("points_at_q", [q], at_q(q, ca.DM.zeros(model.nv)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--compiler", default="gcc", help="the C compiler CasADi's JIT calls (default gcc)")
    args = parser.parse_args()
    try:
        import casadi as ca
    except ImportError:
        raise SystemExit("probe_compiled: needs casadi (pip install casadi), not a dependency of mjtraj") from None
    fm = build_formulation(load_task(ROOT / "tasks" / "humanoid_walk.toml"))
    single_support = fm.segments[1].phase  # the walk's second segment: one foot on the floor
    points = single_support.contact.spec.points
    model = points[0].model
    rng = np.random.default_rng(0)
    q0 = pin.neutral(model)
    qs = np.array([pin.integrate(model, q0, 0.1 * rng.standard_normal(model.nv)) for _ in range(SAMPLES)])

    def timed(fn) -> float:
        fn()
        start = time.perf_counter()
        for _ in range(REPEAT):
            fn()
        return (time.perf_counter() - start) / REPEAT * 1e3

    def numpy_call():
        # a fresh configuration each call: joint_placements caches the last one
        return spatial_points(points, qs + 1e-12 * rng.standard_normal(qs.shape) * (np.arange(model.nq) > 6), 2)

    rows = [("numpy spatial_points (order 2)", timed(numpy_call))]
    f = _points_function(ca, model, points)
    Q = ca.DM(qs.T)
    mapped = f.map(SAMPLES)
    rows.append((f"CasADi virtual machine ({f.n_nodes()} SX nodes)", timed(lambda: mapped(Q))))
    out = mapped(Q)
    p_np, J_np, _ = spatial_points(points, qs, 2)
    P = np.array(out[0]).T
    J = np.array(out[1]).reshape(3 * len(points), SAMPLES, model.nv).transpose(1, 0, 2)
    compiled = "not run"
    try:
        start = time.perf_counter()
        options = {"jit": True, "compiler": "shell", "jit_options": {"compiler": args.compiler, "flags": ["-O2"]}}
        fj = ca.Function("points_jit", [q := ca.SX.sym("q", model.nq)], f(q), options)
        mapped_jit = fj.map(SAMPLES)
        mapped_jit(Q)
        compiled = f"{time.perf_counter() - start:.1f} s"
        rows.append((f"CasADi JIT ({args.compiler} -O2)", timed(lambda: mapped_jit(Q))))
    except RuntimeError as err:
        compiled = f"failed: {str(err).splitlines()[0][:120]}"
    print(f"{len(points)} contact points, {model.nv} velocities, {SAMPLES} samples; ms per call, mean of {REPEAT}:")
    print("| kernel | ms | against numpy |\n|---|---|---|")
    for name, ms in rows:
        print(f"| {name} | {ms:.3f} | {rows[0][1] / ms:.1f}x |")
    print(f"JIT compilation: {compiled}")
    print(f"largest difference from spatial_points: p {np.abs(P - p_np).max():.1e}, J {np.abs(J - J_np).max():.1e}")


if __name__ == "__main__":
    main()
