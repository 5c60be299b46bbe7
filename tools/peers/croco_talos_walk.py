"""Peer anchor: Crocoddyl's own biped walking problem on Talos legs, timed on this machine.

Run in a venv with crocoddyl (pip crocoddyl==3.2.1 brings pinocchio and example-robot-data):
    python croco_talos_walk.py [step_length] [step_height] [time_step] [step_knots] [support_knots] [steps]
Prints one JSON line: solve seconds, iterations, cost, speed (m/s), and the mechanical work and
Joule-like sum(tau^2) dt of the plan, so it can be set beside mjtraj's humanoid walk.
"""

import json
import sys
import time
from pathlib import Path

import crocoddyl
import numpy as np
from crocoddyl.utils.biped import SimpleBipedGaitProblem

sys.path.insert(0, str(Path(__file__).resolve().parent))
from croco_talos_walk_model import talos_legs  # noqa: E402

args = [float(a) for a in sys.argv[1:]]
step, height, dt, knots, support, steps = (args + [0.2, 0.04, 0.03, 25, 5, 2][len(args) :])[:6]
knots, support, steps = int(knots), int(support), int(steps)


model = talos_legs()
q0 = model.referenceConfigurations["half_sitting"].copy()
x0 = np.concatenate([q0, np.zeros(model.nv)])
gait = SimpleBipedGaitProblem(model, "right_sole_link", "left_sole_link", fwddyn=True)
total_t, total_iter, xs_all, us_all, dist = 0.0, 0, [], [], 0.0
for _ in range(steps // 2):
    problem = gait.createWalkingProblem(x0, step, height, dt, knots, support)
    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = 1e-9
    xs = [x0] * (solver.problem.T + 1)
    us = solver.problem.quasiStatic([x0] * solver.problem.T)
    t0 = time.perf_counter()
    solver.solve(xs, us, 200, False)
    total_t += time.perf_counter() - t0
    total_iter += solver.iter
    xs_all += list(solver.xs[:-1])
    us_all += list(solver.us)
    dist += solver.xs[-1][0] - x0[0]
    x0 = solver.xs[-1]
pairs = [(x, u) for x, u in zip(xs_all, us_all, strict=True) if len(u) == model.nv - 6]  # impulse nodes have no control
xs_a = np.array([x for x, _ in pairs])
us_a = np.array([u for _, u in pairs])
qd = xs_a[:, model.nq + 6 :]
work = float(np.sum(np.abs(us_a * qd)) * dt)
tau2 = float(np.sum(us_a**2) * dt)
duration = len(us_all) * dt
print(
    json.dumps(
        {
            "solver": "crocoddyl FDDP",
            "robot": "talos_legs",
            "mass": float(sum(x.mass for x in model.inertias)),
            "seconds": round(total_t, 3),
            "iterations": total_iter,
            "nodes": len(us_all),
            "distance_m": round(float(dist), 3),
            "duration_s": round(duration, 3),
            "speed": round(float(dist) / duration, 3),
            "abs_mech_work_J": round(work, 2),
            "sum_tau2_dt": round(tau2, 1),
        }
    )
)
