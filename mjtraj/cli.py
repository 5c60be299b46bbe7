"""Command line: ``mjtraj run TASK.toml [-o RUN_DIR] [--force]``, ``mjtraj compare TASK.toml --phases 4-10``.

A user's mistake (bad task file, unknown name, bad option) prints one line and exits with 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mjtraj.errors import MjtrajError


def _phases(text: str) -> list[int]:
    """'4-10', '4,6,8' or '10' → list of N; raises ValueError with a readable message."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            lo, _, hi = part.partition("-")
            lo_i, hi_i = int(lo), int(hi)
            if lo_i > hi_i:
                raise ValueError(f"range {part} is empty")
            out.extend(range(lo_i, hi_i + 1))
        else:
            out.append(int(part))
    if any(n < 1 for n in out):
        raise ValueError("every N must be at least 1")
    return out


def _phases_arg(text: str) -> list[int]:
    try:
        return _phases(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--phases {text!r}: {exc} (use e.g. 4-10 or 4,6,8)") from None


def _writable(path: Path, option: str) -> Path:
    if not path.parent.is_dir():
        raise MjtrajError(f"{option} {path}: folder {path.parent} does not exist")
    return path


def cmd_compare(args) -> int:
    from mjtraj import compare
    from mjtraj.task import load_task

    task = load_task(args.task)
    json_path = _writable(Path(args.json), "--json") if args.json else None
    plot_path = _writable(Path(args.plot), "--plot") if args.plot else None

    def progress(row):
        print(
            f"  N={row['phases']:<3d} {row['method']:<8s} {row['status']:<18s} {row['seconds']:7.3f} s  "
            f"E={row['energy']:.6f} J",
            file=sys.stderr,
            flush=True,
        )

    rows = compare.compare(task, args.phases, solver=args.solver, progress=None if args.quiet else progress)
    print(compare.markdown_table(rows))
    if json_path:
        compare.write_json(rows, json_path)
    if plot_path:
        compare.plot(rows, plot_path, title=f"{task.name}: reduced (II-D) vs full (II-C)")
    return 0


def cmd_run(args) -> int:
    from mjtraj.run import run_task
    from mjtraj.task import load_task

    task = load_task(args.task)
    out = Path(args.output) if args.output else Path("runs") / task.name
    if out.exists() and not args.force:
        raise MjtrajError(f"run directory {out} exists; pass --force to replace it")
    if args.output is None:
        out.parent.mkdir(exist_ok=True)

    def progress(it):
        if not args.quiet:
            print(
                f"  iteration {it.iteration:4d}  step {it.step}  objective {it.objective:12.6g}  "
                f"violation {it.violation:9.2e}",
                file=sys.stderr,
                flush=True,
            )

    report = run_task(task, out, force=args.force, callback=progress)
    o = report["optimization"]
    print(
        f"{task.name}: {o['status']} in {o['iterations']} iterations, {o['seconds']:.2f} s; "
        f"energy {o['energy']:.6g} J, t_f {o['final_time']:.4f} s, constraint violation "
        f"{o['constraint_violation']:.3g}, placement violation {o['path_violation']:.3g} m -> {out}"
    )
    return 0 if o["status"] == "converged" else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mjtraj", description="Trajectory optimization of fixed-contact phases (reduced-parameter method)."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser(
        "compare",
        help="both formulations (reduced, full) for each number of phases N",
        description="Optimize a task with the reduced (II-D) and the full (II-C) formulation for "
        "each N and print a Markdown table (paper Fig. 3 and 4).",
    )
    p.add_argument("task", help="task file (TOML)")
    p.add_argument(
        "--phases", type=_phases_arg, default=_phases("4-10"), help="N values: 4-10, 4,6,8 or 10 (default 4-10)"
    )
    p.add_argument("--json", help="also write the rows as JSON to this file")
    p.add_argument("--plot", help="also draw time, iterations, energy, path violation against N to this PNG")
    p.add_argument("--solver", choices=("sqp", "slsqp"), help="override the task's solver")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser(
        "run",
        help="optimize a task and write its run directory",
        description="Optimize a task and write RUN_DIR: task.toml, trajectory.npz, report.json, "
        "report.md, solver.log. Exit code 0 if the optimization converged, 1 if not.",
    )
    p.add_argument("task", help="task file (TOML)")
    p.add_argument("-o", "--output", help="run directory (default: runs/TASK_NAME)")
    p.add_argument("--force", action="store_true", help="replace an existing run directory")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except MjtrajError as exc:
        print(f"mjtraj: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mjtraj: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
