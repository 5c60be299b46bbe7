"""Crocoddyl's Talos walk as an mjtraj plan file, for `mjtraj validate PLAN --robot robots/talos.toml`.

Run in the Crocoddyl venv (tools/peers/README.md):
    croco-venv/bin/python tools/peers/croco_export_talos_walk.py OUT.npz [step height dt step_knots support_knots steps]

It solves the walk that croco_talos_walk.py times (crocoddyl.utils.biped.SimpleBipedGaitProblem,
FDDP, example-robot-data's Talos legs with the upper body locked at half_sitting, the same URDF and
posture as robots/talos.toml) and writes the plan file of docs/validation.md: per running node its
time, q, v, the forward dynamics' acceleration, the torques, and each foot's contact state and the
wrench the solver found for it. Crocoddyl's 6D contacts act at the sole frames
(``*_sole_link``, LOCAL_WORLD_ALIGNED); the file gives each wrench about the frame of the foot that
robots/talos.toml names (``leg_*_6_link``, the sole frame's parent), in world axes. An impulse node
(a touchdown: a velocity jump, no time, no control) is not a sample: the state after it is the
next sample. The plan ends at the last running node, one node before the last touchdown (the
problem's terminal state is that touchdown's, before its impulse, with no control). Prints one
JSON line: samples, duration, distance, solve time.
"""

import json
import sys
import time
from pathlib import Path

import crocoddyl
import numpy as np
import pinocchio
from crocoddyl.utils.biped import SimpleBipedGaitProblem

sys.path.insert(0, str(Path(__file__).resolve().parent))
from croco_talos_walk_model import talos_legs  # noqa: E402

FEET = {"left_sole_link": "leg_left_6_link", "right_sole_link": "leg_right_6_link"}


def solve(step: float, height: float, dt: float, knots: int, support: int, steps: int):
    model = talos_legs()
    q0 = model.referenceConfigurations["half_sitting"].copy()
    x0 = np.concatenate([q0, np.zeros(model.nv)])
    gait = SimpleBipedGaitProblem(model, "right_sole_link", "left_sole_link", fwddyn=True)
    problems, seconds = [], 0.0
    for _ in range(max(steps // 2, 1)):
        problem = gait.createWalkingProblem(x0, step, height, dt, knots, support)
        solver = crocoddyl.SolverFDDP(problem)
        solver.th_stop = 1e-9
        start = time.perf_counter()
        solver.solve([x0] * (problem.T + 1), problem.quasiStatic([x0] * problem.T), 200, False)
        seconds += time.perf_counter() - start
        problems.append(solver)
        x0 = solver.xs[-1]
    return model, gait, problems, seconds


def samples(model, solvers):
    """Per running node: t, q, v, a, u and the wrench of each sole contact (world axes, about the
    sole frame's origin), or None off the floor."""
    t = 0.0
    out = []
    pending = False  # the last node was an impulse: the next state replaces the last sample's
    for solver in solvers:
        problem = solver.problem
        for k, (m, d) in enumerate(zip(problem.runningModels, problem.runningDatas, strict=True)):
            if m.nu == 0:  # an impulse node: the touchdown's velocity jump
                pending = True
                continue
            x, u = np.asarray(solver.xs[k]), np.asarray(solver.us[k])
            contacts = d.differential.multibody.contacts.contacts.todict()
            wrench = {}
            for name in FEET:
                c = contacts.get(f"{name}_contact")
                wrench[name] = None if c is None else np.concatenate([c.f.linear, c.f.angular])
            row = (t, x[: model.nq], x[model.nq :], np.asarray(d.differential.xout), u, wrench)
            if pending and out:
                out[-1] = (out[-1][0], *row[1:])  # the post-impulse state at the touchdown's time
                pending = False
            else:
                out.append(row)
            t += m.dt
    return out


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    path = Path(sys.argv[1])
    args = [float(a) for a in sys.argv[2:]]
    step, height, dt, knots, support, steps = (args + [0.2, 0.04, 0.03, 25, 5, 2][len(args) :])[:6]
    model, gait, solvers, seconds = solve(step, height, dt, int(knots), int(support), int(steps))
    rows = samples(model, solvers)
    data = model.createData()
    S = len(rows)
    wrenches = np.zeros((S, 2, 6))
    contact = np.zeros((S, 2), dtype=bool)
    for k, (_, q, _, _, _, wrench) in enumerate(rows):
        pinocchio.framesForwardKinematics(model, data, q)
        for i, (sole, foot) in enumerate(FEET.items()):
            if wrench[sole] is None:
                continue
            f, tau = wrench[sole][:3], wrench[sole][3:]
            arm = data.oMf[model.getFrameId(sole)].translation - data.oMf[model.getFrameId(foot)].translation
            wrenches[k, i] = np.concatenate([f, tau + np.cross(arm, f)])
            contact[k, i] = True
    names = list(model.names[1:])
    np.savez(
        path,
        t=np.array([r[0] for r in rows]),
        q=np.array([r[1] for r in rows]),
        qd=np.array([r[2] for r in rows]),
        qdd=np.array([r[3] for r in rows]),
        u=np.array([r[4] for r in rows]),
        joint_names=np.array(names),
        actuated_joints=np.array(names[1:]),
        feet=np.array(list(FEET.values())),
        contact=contact,
        foot_wrenches=wrenches,
        mu=np.array(gait.mu),
        f_min=np.array(0.0),
    )
    q = np.array([r[1] for r in rows])
    print(
        json.dumps(
            {
                "plan": str(path),
                "samples": S,
                "duration_s": round(float(rows[-1][0]), 3),
                "distance_m": round(float(q[-1, 0] - q[0, 0]), 3),
                "solve_seconds": round(seconds, 3),
                "mu": gait.mu,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
