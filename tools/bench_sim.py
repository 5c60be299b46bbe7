"""Real-time factor of each controller on each shipped task, side by side in one run.

    python tools/bench_sim.py [--tasks arm2_vertical_line,planar_double_support,...] [--repeat 3]

Each task is optimized once (as shipped); its plan (a walk's over the cycles ``mjtraj run``
validates) is then simulated at 1 ms steps with the whole-body QP controller and with
feedforward + PD, ``--repeat`` times each, interleaved so that both see the same machine load.
The table gives the best real-time factor (simulated seconds per wall second, recording
included), the QP/PD ratio, and the validation verdict of each. Targets (issue 18): the QP
controller ≥ 50x real time on the planar biped, ≥ 20x on the humanoid. The PD column is what
the loop costs with a controller that does next to nothing: MuJoCo's step, the contacts'
velocity product and the recording.
A last row holds the humanoid's standing keyframe for 1 s (18 dofs, 8 corners with 3D forces,
QP (14)'s forces at rest as the plan): how the QP controller scales to the humanoid.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjtraj.contact import ContactDynamics  # noqa: E402
from mjtraj.description import CORNERS  # noqa: E402
from mjtraj.model import load_robot  # noqa: E402
from mjtraj.optimize import optimize  # noqa: E402
from mjtraj.run import plan_arrays, sim_options  # noqa: E402
from mjtraj.sim.plan import Plan  # noqa: E402
from mjtraj.sim.validation import validate  # noqa: E402
from mjtraj.task import load_task  # noqa: E402

CONTROLLERS = ("qp", "pd")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--tasks",
        default="arm2_vertical_line,planar_double_support,planar_single_support,planar_walk,humanoid_double_support,humanoid_walk",
    )
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(
        f"# bench_sim: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    print()
    print(
        "| task | simulated (s) | steps | QP: real-time factor | QP: steps without piqp | QP: validation "
        "| PD: real-time factor | PD: validation | QP / PD |"
    )
    print("|" + "---|" * 9)
    cases = [(name, None) for name in args.tasks.split(",")] + [("humanoid_stand (keyframe, 1 s)", "humanoid")]
    for name, special in cases:
        if special == "humanoid":
            robot, plan = _humanoid_stand()
            task = load_task(ROOT / "tasks" / "planar_double_support.toml")  # for its [validation] defaults
        else:
            task = load_task(ROOT / "tasks" / f"{name}.toml")
            robot = load_robot(task.model)
            plan = Plan.from_arrays(plan_arrays(task, optimize(task, robot=robot)))
        best = dict.fromkeys(CONTROLLERS, 0.0)
        last = {}
        for _ in range(args.repeat):
            for controller in CONTROLLERS:
                options, spec = sim_options(task.validation, controller=controller)
                result = validate(robot, plan, options, spec.thresholds)
                best[controller] = max(best[controller], result.sim.realtime_factor)
                last[controller] = result
        qp, pd = last["qp"], last["pd"]

        def verdict(result):
            return "passed" if result.passed else "FAILED: " + ", ".join(result.summary()["failed"])

        print(
            f"| {name} | {qp.sim.t[-1] - qp.sim.t[0]:.3f} | {len(qp.sim.t)} | {best['qp']:.1f}x "
            f"| {qp.sim.kkt_steps} of {len(qp.sim.t)} | {verdict(qp)} | {best['pd']:.1f}x | {verdict(pd)} "
            f"| {best['qp'] / best['pd']:.2f} |",
            flush=True,
        )


def _humanoid_stand():
    robot = load_robot(ROOT / "robots" / "humanoid.toml")
    corners = tuple(f"{c}_{s}" for s in "lr" for c in CORNERS)
    q = robot.to_pinocchio(robot.mj_model.key("stand").qpos)
    f, u = ContactDynamics(robot, corners, mu=0.8, f_min=10.0, dim=3).at_rest(q)
    still = np.zeros((2, robot.pin_model.nv))
    return robot, Plan(
        np.array([0.0, 1.0]), np.vstack([q, q]), still, still, np.vstack([u, u]), corners, np.stack([f, f]), 0.8, 10.0
    )


if __name__ == "__main__":
    main()
