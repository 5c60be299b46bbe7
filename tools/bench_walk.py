"""The walks: solve time, iterations, energy and cost of transport per variant, in one run.

    python tools/bench_walk.py [--variants planar_walk:1:4/6,...,humanoid_walk:1:3/4] [--no-validate]

A variant is task:steps:N_ds/N_ss (steps 1: the periodic half cycle, 2: the full cycle; N per
double and single support) of tasks/TASK.toml. Each is also simulated for two cycles in MuJoCo
(the task's validation) unless --no-validate. Targets (issue 8): the planar cycle solved in
≤ 20 s, the humanoid cycle in ≤ 120 s, on the 2-core machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjtraj.model import load_robot  # noqa: E402
from mjtraj.optimize import optimize  # noqa: E402
from mjtraj.run import trajectory_arrays, validate_plan  # noqa: E402
from mjtraj.task import load_task  # noqa: E402


def _variant(text: str) -> tuple[str, int, int, int]:
    name, steps, phases = text.split(":")
    n_ds, n_ss = phases.split("/")
    return name, int(steps), int(n_ds), int(n_ss)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--variants",
        default="planar_walk:1:4/6,planar_walk:1:3/5,planar_walk:1:5/8,planar_walk:2:4/6,humanoid_walk:1:3/4",
    )
    parser.add_argument("--no-validate", action="store_true")
    args = parser.parse_args()
    print(
        f"# bench_walk: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    print()
    print(
        "| task | steps | N (DS/SS) | params | status | iterations | evaluations | outside (23) | time (s) "
        "| energy per step (J) | J/m | cost of transport | t_ds (s) | worst excess (dense grid) | MuJoCo, 2 cycles |"
    )
    print("|" + "---|" * 15)
    robots = {}
    for text in args.variants.split(","):
        name, steps, n_ds, n_ss = _variant(text)
        task = load_task(ROOT / "tasks" / f"{name}.toml")
        robot = robots.setdefault(task.model, load_robot(task.model))
        walk = dataclasses.replace(task.walk, steps=steps, double_support_phases=n_ds, single_support_phases=n_ss)
        variant = dataclasses.replace(task, walk=walk)
        run = optimize(variant, robot=robot)
        r, v = run.result, run.verification
        w = run.summary()["walk"]
        worst = max(v.constraint_violation_by_kind, key=v.constraint_violation_by_kind.get)
        sim = "–"
        if not args.no_validate:
            arrays = trajectory_arrays(run, periods=walk.simulated_cycles * 2 // steps)
            block, _ = validate_plan(robot, arrays, task.validation)
            sim = "passed" if block["passed"] else "failed: " + ", ".join(block["failed"])
            sim += f" ({block['distance_simulated']:.3f} m, {block['realtime_factor']:.0f}x)"
        print(
            f"| {name} | {steps} | {n_ds}/{n_ss} | {r.x.size} | {r.status} | {r.iterations} | {r.evaluations} "
            f"| {r.out_of_domain} | {r.seconds:.2f} | {v.energy / steps:.3f} | {w['energy_per_metre']:.1f} "
            f"| {w['cost_of_transport']:.4f} | {w['double_support_time']:.4f} | {worst} {v.constraint_violation:.1e} "
            f"| {sim} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
