"""The humanoid tasks for N = 4..10: time, iterations, energy and violations in one run.

    python tools/bench_humanoid.py [--phases 4-10] [--tasks humanoid_double_support]

Target (issue 7): each task with N = 10 solved in ≤ 30 s on the 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjtraj.cli import _phases  # noqa: E402
from mjtraj.model import load_robot  # noqa: E402
from mjtraj.optimize import optimize  # noqa: E402
from mjtraj.task import load_task  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", default="4-10")
    parser.add_argument("--tasks", default="humanoid_double_support,humanoid_single_support")
    args = parser.parse_args()
    print(
        f"# bench_humanoid: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    print()
    print(
        "| task | N | params | status | iterations | evaluations | outside (23) | time (s) | energy (J) "
        "| t_f (s) | corner placement violation (m) | worst constraint excess (dense grid) |"
    )
    print("|" + "---|" * 12)
    for name in args.tasks.split(","):
        task = load_task(ROOT / "tasks" / f"{name}.toml")
        robot = load_robot(task.model)
        for n in _phases(args.phases):
            run = optimize(task, n_phases=n, robot=robot)
            r, v = run.result, run.verification
            worst = max(v.constraint_violation_by_kind, key=v.constraint_violation_by_kind.get)
            print(
                f"| {name} | {n} | {r.x.size} | {r.status} | {r.iterations} | {r.evaluations} | {r.out_of_domain} "
                f"| {r.seconds:.2f} | {v.energy:.4f} | {r.x[-1]:.4f} | {v.path_violation:.1e} "
                f"| {worst} {v.constraint_violation:.1e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
