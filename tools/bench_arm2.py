"""Wall time of the arm case (section III) with our SQP and with SLSQP + finite differences.

    python tools/bench_arm2.py [--phases 4-10,20,40] [--slsqp-limit 120] [--repeat 3]

One run, one table: for each N and formulation, our solver's best-of-``repeat`` time, its
iterations and evaluations, SLSQP's time (forward-difference gradients, scipy's default) and the
ratio SLSQP / ours; then our time per phase against N = 10 to show how the cost grows with N.
Targets (issue 2): reduced N = 10 ≤ 0.3 s; ≥ 20x faster than SLSQP-FD on the same problem; cost
no worse than linear in N.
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

from mjtraj.cli import _phases  # noqa: E402
from mjtraj.model import load_robot  # noqa: E402
from mjtraj.optimize import Optimization, build_formulation, optimize  # noqa: E402
from mjtraj.solver import solve  # noqa: E402
from mjtraj.task import load_task  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default=str(ROOT / "tasks" / "arm2_vertical_line.toml"))
    parser.add_argument("--phases", default="4-10,20,40")
    parser.add_argument("--slsqp-limit", type=float, default=120.0, help="seconds per SLSQP run")
    parser.add_argument("--repeat", type=int, default=3, help="runs of our solver; the best time counts")
    args = parser.parse_args()
    task = load_task(args.task)
    robot = load_robot(task.model)
    print(
        f"# bench_arm2: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}"
    )
    print()
    print(
        "| N | method | params | ours: status | ours: it | ours: evals | ours (s) | energy (J) "
        "| SLSQP-FD: status | SLSQP-FD (s) | SLSQP energy (J) | SLSQP out-of-domain evals | SLSQP / ours |"
    )
    print("|" + "---|" * 13)
    ours_time: dict[tuple[int, str], float] = {}
    for n in _phases(args.phases):
        for method in ("reduced", "full"):
            runs = [optimize(task, method=method, n_phases=n, robot=robot) for _ in range(args.repeat)]
            best = min(runs, key=lambda r: r.result.seconds)
            r, v = best.result, best.verification
            ours_time[(n, method)] = r.seconds
            base = optimize_slsqp(task, method, n, robot, args.slsqp_limit)
            b, bv = base.result, base.verification
            ratio = b.seconds / r.seconds
            more = ">" if b.status == "time_limit" else ""
            print(
                f"| {n} | {method} | {r.x.size} | {r.status} | {r.iterations} | {r.evaluations} | {r.seconds:.3f} "
                f"| {v.energy:.6f} | {b.status} | {b.seconds:.2f} | {bv.energy:.6f} | {b.out_of_domain} "
                f"| {more}{ratio:.0f}x |",
                flush=True,
            )
    print()
    print("Cost growth: our time per phase, relative to N = 10 (1.0 = linear in N).")
    print()
    print("| N | reduced | full |")
    print("|---|---|---|")
    for n in sorted({k[0] for k in ours_time}):
        cells = []
        for method in ("reduced", "full"):
            ref = ours_time.get((10, method))
            cells.append(f"{ours_time[(n, method)] / n / (ref / 10):.2f}" if ref else "-")
        print(f"| {n} | {cells[0]} | {cells[1]} |")
    outside_start(task, robot, args.slsqp_limit)


def optimize_slsqp(task, method, n, robot, limit, x0=None):
    """SLSQP with scipy's forward differences (values-only evaluations) on the same formulation."""
    formulation = build_formulation(task, method, n, robot, solver="slsqp")
    if method == "reduced":
        formulation.strict = False  # SLSQP may step outside (23): evaluated clamped, counted
    result = solve(
        formulation,
        "slsqp",
        gradients="fd",
        time_limit=limit,
        max_iterations=1000,
        tolerance=task.optimization.tolerance,
        x0=x0,
    )
    return Optimization(formulation, result, formulation.verify(result.x))


def outside_start(task, robot, limit) -> None:
    """Both solvers from a guess whose z knots lie beyond z_max (23 broken): who evaluates outside."""
    print()
    print("From a guess outside the domain of the inverse geometric model (every interior z knot at")
    print("+-0.36 m, beyond z_max = 0.3438 m): evaluations of the robot where (23) fails.")
    print()
    print("| N | solver | status | time (s) | energy (J) | robot evaluations | of which outside (23) |")
    print("|---|---|---|---|---|---|---|")
    for n in (6, 10):
        formulation = build_formulation(task, "reduced", n, robot)
        x0 = formulation.initial_guess()
        x0[0:-1:3] = np.where(x0[0:-1:3] >= 0, 0.36, -0.36)
        ours = solve(formulation, "sqp", x0=x0)
        energy = formulation.verify(ours.x).energy
        print(
            f"| {n} | ours (feasible 3-step) | {ours.status} | {ours.seconds:.3f} | {energy:.6f} "
            f"| {ours.evaluations} | {ours.out_of_domain} |"
        )
        base = optimize_slsqp(task, "reduced", n, robot, limit, x0=x0)
        b = base.result
        print(
            f"| {n} | SLSQP-FD | {b.status} | {b.seconds:.2f} | {base.verification.energy:.6f} "
            f"| {b.evaluations} | {b.out_of_domain} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
