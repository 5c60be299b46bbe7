"""Certified constraints, measured: every shipped task (and the arm for several N) solved as the
optimizer leaves it and certified on the 10x grid (mjtraj.certify), side by side in one run.

    python tools/bench_certify.py [--tasks NAME,...] [--arm-phases 4-10] [--out docs/certification.md]

Per row: the worst constraint excess on the 10x grid without and with certification, the
energies and their relative difference, the re-solves, the constraint instants added, and the
time of each and their ratio (the extra cost of a certified plan).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjtraj.cli import _phases  # noqa: E402
from mjtraj.optimize import optimize  # noqa: E402
from mjtraj.task import load_task  # noqa: E402

SHIPPED = sorted(p.stem for p in (ROOT / "tasks").glob("*.toml") if not p.name.startswith("."))


def _pair(task, n_phases=None) -> tuple[dict, dict]:
    rows = []
    for certify in (False, True):
        variant = dataclasses.replace(task, optimization=dataclasses.replace(task.optimization, certify=certify))
        start = time.perf_counter()
        run = optimize(variant, n_phases=n_phases)
        seconds = time.perf_counter() - start
        c = run.certification
        rows.append(
            {
                "status": run.result.status,
                "iterations": run.result.iterations,
                "seconds": seconds,
                "energy": run.verification.energy,
                "excess": run.verification.constraint_violation,
                "worst": max(run.verification.constraint_violation_by_kind.items(), key=lambda kv: kv[1])[0],
                "certified": c.certified if c else None,
                "rounds": c.rounds if c else 0,
                "added": c.added_samples if c else 0,
                "reason": c.reason if c else "",
            }
        )
    return rows[0], rows[1]


def _row(label: str, plain: dict, cert: dict) -> str:
    rel = (cert["energy"] - plain["energy"]) / plain["energy"]
    verdict = "yes" if cert["certified"] else f"no: {cert['reason']}"
    return (
        f"| {label} | {plain['status']} | {plain['excess']:.2e} ({plain['worst']}) | {cert['excess']:.2e} | {verdict} "
        f"| {cert['rounds']} | {cert['added']} | {plain['energy']:.6f} | {cert['energy']:.6f} | {rel:+.1e} "
        f"| {plain['iterations']} / {cert['iterations']} | {plain['seconds']:.2f} / {cert['seconds']:.2f} "
        f"| {cert['seconds'] / plain['seconds']:.2f} |"
    )


HEAD = (
    "| task | status | worst excess, plain (kind) | worst excess, certified | certified | re-solves | instants added "
    "| energy plain (J) | energy certified (J) | relative change | iterations plain / certified "
    "| time plain / certified (s) | time ratio |\n|" + "---|" * 13
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=",".join(SHIPPED))
    parser.add_argument("--arm-phases", default="4-10")
    parser.add_argument("--out", help="also write the tables to this Markdown file")
    args = parser.parse_args()
    lines = [
        f"bench_certify: {platform.machine()}, {len(__import__('os').sched_getaffinity(0))} cores, python "
        f"{platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}",
        "",
        "Shipped tasks:",
        "",
        HEAD,
    ]
    print("\n".join(lines), flush=True)
    for name in args.tasks.split(","):
        plain, cert = _pair(load_task(ROOT / "tasks" / f"{name}.toml"))
        lines.append(_row(name, plain, cert))
        print(lines[-1], flush=True)
    arm = load_task(ROOT / "tasks" / "arm2_vertical_line.toml")
    lines += ["", "The paper's arm (section III), reduced formulation, by N:", "", HEAD]
    print("\n".join(lines[-4:]), flush=True)
    for n in _phases(args.arm_phases):
        plain, cert = _pair(arm, n)
        lines.append(_row(f"arm N = {n}", plain, cert))
        print(lines[-1], flush=True)
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
