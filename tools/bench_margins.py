"""The planner's robustness margins traded against energy: each walk planned with a few friction,
torque and CoP margins ([contacts] friction_margin, torque_margin, cop_margin), validated in
MuJoCo, and put through Monte Carlo validation (the task's [robustness] defaults), one table.

    python tools/bench_margins.py [--tasks planar_walk,humanoid_walk] [--trials 50] [--seed 0] [-j 2]
                                  [--margins 0:0:0,0.1:0:0,0.2:0:0,0:0.1:0,0:0:0.01] [--out FILE.md]

Per row: the task, the friction, torque and CoP margins, the optimizer's status and iterations, the
energy per step and cost of transport, the nominal validation's verdict, the largest per-foot
friction usage planned (relative to the floor's μ), and the Monte Carlo pass rate with the bounds
that failed.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import tomllib  # noqa: E402

from mjtraj.api import task_from_dict  # noqa: E402
from mjtraj.run import run_task, validate_robustness  # noqa: E402


def _variant(name: str, friction: float, torque: float, cop: float):
    path = ROOT / "tasks" / f"{name}.toml"
    data = tomllib.loads(path.read_text())
    data.setdefault("contacts", {})
    data["contacts"]["friction_margin"] = friction
    data["contacts"]["torque_margin"] = torque
    data["contacts"]["cop_margin"] = cop
    return task_from_dict(data, path.parent)


def _row(name: str, friction: float, torque: float, cop: float, trials: int, seed: int, jobs: int) -> str:
    task = _variant(name, friction, torque, cop)
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / task.name
        start = time.perf_counter()
        report = run_task(task, out)
        seconds = time.perf_counter() - start
        mc = validate_robustness(out, trials, seed, jobs)["robustness"]
    o, v = report["optimization"], report["validation"]
    walk = o["walk"]
    verdict = "passed" if v["passed"] else "FAILED: " + ", ".join(v["failed"])
    failed = ", ".join(f"{k} {n}" for k, n in mc["failures_by_metric"].items()) or "–"
    return (
        f"| {name} | {friction:g} | {torque:g} | {cop:g} | {o['status']} ({o['iterations']} it, {seconds:.0f} s) | "
        f"{o['energy'] / walk['steps']:.2f} | {walk['cost_of_transport']:.3f} | {verdict} | "
        f"{v['foot_friction_usage_max_planned']:.3f} | {mc['passed']}/{mc['trials']} ({mc['pass_rate']:.0%}) | "
        f"{failed} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="planar_walk,humanoid_walk")
    parser.add_argument(
        "--margins", default="0:0:0,0.1:0:0,0.2:0:0,0:0.1:0,0:0:0.01", help="friction:torque:cop (m) triplets"
    )
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-j", "--jobs", type=int, default=2)
    parser.add_argument("--out", help="also write the table to this Markdown file")
    args = parser.parse_args()
    margins = [tuple(float(x) for x in pair.split(":")) for pair in args.margins.split(",")]
    lines = [
        f"Measured on {platform.node()} ({platform.machine()}), {time.strftime('%Y-%m-%d')}, by "
        f"`python tools/bench_margins.py --trials {args.trials} --seed {args.seed}`.",
        "",
        "| task | friction margin | torque margin | CoP margin (m) | optimization | energy per step (J) "
        "| cost of transport | validation | foot friction usage planned | Monte Carlo passed "
        "| failed bounds (trials) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    for name in args.tasks.split(","):
        for friction, torque, cop in margins:
            line = _row(name, friction, torque, cop, args.trials, args.seed, args.jobs)
            print(line, flush=True)
            lines.append(line)
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
    print(json.dumps({"rows": len(lines) - 4}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
