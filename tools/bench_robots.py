"""Every shipped robot on its tasks, measured: each task run as `mjtraj run` runs it (optimized,
certified, validated in MuJoCo), one table.

    python tools/bench_robots.py [--tasks NAME,...] [--out docs/robots.md]

Per row: the robot and its inverse model, the task, the parameters, iterations and time of the
optimization, the energy (per step for a walk), the planned cost of transport E / (m g L), and
the validation verdict with the metrics that failed.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjtraj.description import summary_lines  # noqa: E402
from mjtraj.model import load_robot  # noqa: E402
from mjtraj.run import run_task  # noqa: E402
from mjtraj.task import load_task  # noqa: E402

TASKS = (
    "planar_double_support",
    "planar_walk",
    "humanoid_double_support",
    "humanoid_walk",
    "talos_double_support",
    "talos_walk",
    "g1_double_support",
    "g1_walk",
)


def _inverse_model(robot) -> str:
    for line in summary_lines(robot):
        if "left leg" in line:
            return "numerical" if "numerical" in line else "closed form"
    return ""


def _row(name: str) -> str:
    task = load_task(ROOT / "tasks" / f"{name}.toml")
    robot = load_robot(task.model)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        report = run_task(task, Path(folder) / task.name)
        wall = time.perf_counter() - start
    o, v = report["optimization"], report["validation"]
    walk = o.get("walk")
    if walk:
        per_step = o["energy"] / walk["steps"]
        energy, cot = f"{per_step:.2f} per step", f"{walk['cost_of_transport']:.3f}"
    else:
        energy, cot = f"{o['energy']:.2f}", "–"
    verdict = "passed" if v["passed"] else "FAILED: " + ", ".join(v["failed"])
    cert = o.get("certification")
    status = o["status"] + ("" if cert is None else ", certified" if cert["certified"] else ", not certified")
    return (
        f"| {robot.name} ({robot.total_mass:.1f} kg, {_inverse_model(robot)}) | {name} | {o['n_params']} | {status} "
        f"| {o['iterations']} | {o['seconds']:.1f} | {wall:.1f} | {energy} | {cot} | {verdict} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names (tasks/NAME.toml)")
    parser.add_argument("--out", help="also write the table to this Markdown file")
    args = parser.parse_args()
    lines = [
        f"Measured on {platform.node()} ({platform.processor() or platform.machine()}), "
        f"{time.strftime('%Y-%m-%d')}, by `python tools/bench_robots.py`.",
        "",
        "| robot (mass, leg inverse) | task | parameters | status | iterations | optimization (s) | run (s) "
        "| energy (J) | cost of transport | validation in MuJoCo |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    for name in args.tasks.split(","):
        row = _row(name.strip())
        print(row, flush=True)
        lines.append(row)
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
    return 0 if all("FAILED" not in row for row in lines[4:]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
