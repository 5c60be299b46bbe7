"""Both planar biped tasks, N = 4..12: time, iterations, energy and violations in one run.

    python tools/bench_biped.py [--phases 4-12] [--tasks planar_double_support,planar_single_support]

Target (issue 3): each task with N = 10 solved in ≤ 5 s on the 2-core machine, with zero
out-of-domain evaluations. Both formulations of both phases, side by side.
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
    parser.add_argument("--phases", default="4-12")
    parser.add_argument("--tasks", default="planar_double_support,planar_single_support")
    args = parser.parse_args()
    print(
        f"# bench_biped: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    print()
    print(
        "| task | N | method | params | status | iterations | evaluations | outside (23) | time (s) "
        "| energy (J) | energy on the optimizer's grid (J) | t_f (s) | placement violation (m) "
        "| worst constraint excess (dense grid) |"
    )
    print("|" + "---|" * 14)
    for name in args.tasks.split(","):
        task = load_task(ROOT / "tasks" / f"{name}.toml")
        robot = load_robot(task.model)
        for n in _phases(args.phases):
            for method in ("reduced", "full"):
                run = optimize(task, method=method, n_phases=n, robot=robot)
                r, v = run.result, run.verification
                worst = max(v.constraint_violation_by_kind, key=v.constraint_violation_by_kind.get)
                print(
                    f"| {name} | {n} | {method} | {r.x.size} | {r.status} | {r.iterations} | {r.evaluations} "
                    f"| {r.out_of_domain} | {r.seconds:.2f} | {v.energy:.4f} | {v.energy_smoothed:.4f} "
                    f"| {r.x[-1]:.4f} | {v.path_violation:.1e} | {worst} {v.constraint_violation:.1e} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
