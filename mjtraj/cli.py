"""Command line: ``mjtraj run TASK.toml... [-o DIR] [-j JOBS] [--force]``, ``mjtraj check TASK.toml...``,
``mjtraj list``, ``mjtraj validate RUN_DIR | PLAN --robot R``, ``mjtraj view RUN_DIR``, ``mjtraj compare TASK.toml``.

A user's mistake (bad task file, unknown name, bad option) prints one line and exits with 2.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from pathlib import Path

from mjtraj import stop
from mjtraj.batch import BatchInterrupted
from mjtraj.errors import MjtrajError
from mjtraj.task import CONTROLLERS, PHASES_MAX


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
    if any(n < 1 or n > PHASES_MAX for n in out):
        raise ValueError(f"every N must be from 1 to {PHASES_MAX}")
    return out


def _phases_arg(text: str) -> list[int]:
    try:
        return _phases(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--phases {text!r}: {exc} (use e.g. 4-10 or 4,6,8)") from None


def _path(text: str) -> str:
    """An argparse type for every path argument: no NUL byte (pathlib raises on it deep inside a
    run, after the work is done) and not longer than the system allows."""
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not a path (it holds a NUL byte)")
    if len(os.fsencode(text)) > 4096:
        raise argparse.ArgumentTypeError(f"a path of {len(text)} characters is longer than 4096")
    return text


def _writable(path: Path, option: str) -> Path:
    """An output file the user named: its folder exists, and it is not a directory or special file."""
    if not path.parent.is_dir():
        raise MjtrajError(f"{option} {path}: folder {path.parent} does not exist")
    if path.is_dir():
        raise MjtrajError(f"{option} {path}: is a directory; name a file")
    if path.exists() and not path.is_file():
        raise MjtrajError(f"{option} {path}: is not a regular file")
    if not os.access(path.parent, os.W_OK):
        raise MjtrajError(f"{option} {path}: folder {path.parent} is not writable")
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


def _run_dirs(tasks, output: str | None) -> list[Path]:
    """One task: -o is its run directory (default runs/NAME). Several: -o is the folder that gets
    one run directory per task name (default runs)."""
    if len(tasks) == 1:
        return [Path(output) if output else Path("runs") / tasks[0].name]
    names = [t.name for t in tasks]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise MjtrajError(f"several tasks are named {', '.join(twice)}: their run directories would collide")
    folder = Path(output) if output else Path("runs")
    return [folder / name for name in names]


def cmd_run(args) -> int:
    from mjtraj.rundir import check_target
    from mjtraj.task import load_task

    tasks = [load_task(path) for path in args.tasks]  # every file checked before anything runs
    outs = _run_dirs(tasks, args.output)
    folder = outs[0].parent
    if len(tasks) > 1 and folder.exists() and not folder.is_dir():
        raise MjtrajError(f"-o {folder}: exists and is not a folder (with several tasks, -o is their folder)")
    made = (len(tasks) > 1 or folder == Path("runs")) and not folder.exists()
    if made:
        if not folder.parent.is_dir():
            raise MjtrajError(f"folder {folder.parent} for the run directories does not exist")
        try:
            folder.mkdir()
        except OSError as exc:
            raise MjtrajError(f"cannot make folder {folder} for the run directories: {exc.strerror}") from None
    try:
        for out in outs:  # every run directory checked before anything runs; again under a lock when written
            check_target(out, args.force)
    except MjtrajError:
        if made:
            folder.rmdir()
        raise
    if len(tasks) == 1:
        return _run_single(tasks[0], outs[0], args)
    from mjtraj.batch import run_batch, summary_table

    def finished(o):
        state = "ok" if o.ok else "FAILED"
        detail = o.error or f"{o.status}, {o.iterations} iterations, {o.seconds:.1f} s, validation {o.validation}"
        print(f"  {state}: {o.task}: {detail}", file=sys.stderr, flush=True)

    jobs = [(str(t.file), str(out)) for t, out in zip(tasks, outs, strict=True)]
    print(f"running {len(jobs)} tasks, {min(args.jobs, len(jobs))} at a time", file=sys.stderr, flush=True)
    outcomes = run_batch(jobs, args.jobs, args.force, args.quiet, report=finished, ray=args.ray)
    print(summary_table(outcomes))
    return 0 if all(o.ok for o in outcomes) else 1


def _run_single(task, out: Path, args) -> int:
    from mjtraj.run import run_task
    from mjtraj.rundir import stale_partials

    for path in stale_partials(out):
        print(f"mjtraj: an earlier run to {out} did not finish; removing what it left ({path.name})", file=sys.stderr)

    def progress(it):
        if not args.quiet:
            print(
                f"  iteration {it.iteration:4d}  step {it.step}  objective {it.objective:12.6g}  "
                f"violation {it.violation:9.2e}",
                file=sys.stderr,
                flush=True,
            )

    def stage(text):
        if not args.quiet:
            print(f"  {text}", file=sys.stderr, flush=True)

    report = run_task(task, out, force=args.force, callback=progress, stage=stage)
    o = report["optimization"]
    cert = o.get("certification")
    certified = "" if cert is None else ", certified" if cert["certified"] else ", NOT certified"
    print(
        f"{task.name}: {o['status']} in {o['iterations']} iterations, {o['seconds']:.2f} s; "
        f"energy {o['energy']:.6g} J, t_f {o['final_time']:.4f} s, constraint violation "
        f"{o['constraint_violation']:.3g}{certified}, placement violation {o['path_violation']:.3g} m -> {out}"
    )
    print(_validation_line(report["validation"]))
    return 0 if o["status"] == "converged" and report["validation"]["passed"] else 1


def cmd_check(args) -> int:
    from mjtraj.description import holds_robot, summary_lines
    from mjtraj.model import load_robot
    from mjtraj.optimize import build_formulation
    from mjtraj.task import load_task

    bad = 0
    for path in args.tasks:  # every file, each bad one in its own line
        if holds_robot(path):  # a robot description: what mjtraj robot prints
            try:
                print("\n".join(summary_lines(load_robot(path))))
            except MjtrajError as exc:
                bad += 1
                print(f"mjtraj: error: {' '.join(str(exc).split())}", file=sys.stderr)
            continue
        try:
            task = load_task(path)
            fm = build_formulation(task)  # loads the model, checks names and the boundary conditions
        except MjtrajError as exc:
            bad += 1
            print(f"mjtraj: error: {' '.join(str(exc).split())}", file=sys.stderr)
            continue
        print(
            f"{path}: ok: {task.phase} of {task.model.name}, {fm.method} formulation, {task.phases_label} "
            f"({fm.n_params} parameters), boundary states reachable, validation with the "
            f"{task.validation.controller} controller"
        )
    return 2 if bad else 0


def _write_output(path: Path, text: str) -> Path:
    """``-o FILE``: the text written whole beside it, then renamed over it; one line if it cannot be."""
    path = _writable(path, "-o")
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise MjtrajError(f"-o {path}: cannot be written: {exc.strerror}") from None
    return path


def cmd_robot(args) -> int:
    from mjtraj.description import is_description, summary_lines
    from mjtraj.model import load_robot

    if not is_description(args.robot):
        raise MjtrajError(f"{args.robot}: not a robot description (a .toml file with [robot] and [feet])")
    robot = load_robot(args.robot)
    if args.output:
        _write_output(Path(args.output), robot.generated.xml)
    print("\n".join(summary_lines(robot)))
    return 0


def cmd_schema(args) -> int:
    from mjtraj.task import schema_json

    text = schema_json()
    if not args.output:
        sys.stdout.write(text)
        return 0
    path = _write_output(Path(args.output), text)
    print(f"wrote the JSON Schema of task files to {path}", file=sys.stderr)
    return 0


def cmd_list(args) -> int:
    from mjtraj.task import load_task

    folder = Path(__file__).resolve().parents[1] / "tasks"
    files = sorted(p for p in folder.glob("*.toml") if not p.name.startswith(".")) if folder.is_dir() else []
    if not files:
        raise MjtrajError(f"no shipped tasks in {folder}")
    tasks = [load_task(path) for path in files]
    shown = [str(p.relative_to(Path.cwd())) if p.is_relative_to(Path.cwd()) else str(p) for p in files]
    width, phase_width = max(len(s) for s in shown), max(len(t.phase) for t in tasks)
    for task, name in zip(tasks, shown, strict=True):
        print(f"{name:<{width}}  {task.phase:<{phase_width}}  {task.description}")
    return 0


def _validation_line(v: dict) -> str:
    if "error" in v:
        return f"  validation: not simulated: {v['error']}"
    verdict = "passed" if v["passed"] else "FAILED (" + ", ".join(v["failed"]) + ")"
    parts = (
        [f"contact force error {v['contact_force_rms_error']:.3g} m g"]
        if v["contact_force_rms_error"] is not None
        else []
    )
    if v["slip_max"] is not None:
        parts.append(f"slip {v['slip_max'] * 1e3:.2f} mm")
    parts += [f"tracking {v['tracking_rms']:.2g} rad", f"energy error {v['energy_relative_error']:.2%}"]
    return f"  validation ({v['controller']}, {v['realtime_factor']:.0f}x real time): {verdict}; " + ", ".join(parts)


def _robustness_line(r: dict) -> str:
    failed = ", ".join(f"{k} {n}" for k, n in r["failures_by_metric"].items())
    return (
        f"  Monte Carlo: {r['passed']} of {r['trials']} trials passed ({r['pass_rate']:.0%}, seed {r['seed']})"
        + (f"; failed bounds: {failed}" if failed else "")
        + f"; worst trial {r['worst_trial']}"
    )


RAY_HELP = (
    "run on Ray instead of local processes: 'local' starts a Ray instance here, 'auto' joins the cluster this "
    'machine is a node of, HOST:PORT the cluster with that head (pip install "mjtraj[ray]")'
)


def cmd_sweep(args) -> int:
    from mjtraj.sweep import Sweep, parse_vary, run_sweep

    if args.seed is not None and not args.trials:
        raise MjtrajError("--seed is for Monte Carlo validation: give --trials N too")
    variations = [parse_vary(text) for text in args.vary]
    output = Path(args.output) if args.output else None  # None: runs/TASK_NAME-sweep
    sweep = Sweep(Path(args.task), variations, output, args.trials or 0, args.seed or 0)
    base, folder = sweep.base, sweep.folder
    if output is None:
        folder.parent.mkdir(exist_ok=True)  # runs/, once the sweep is checked

    def say(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    rows = run_sweep(sweep, args.jobs, args.ray, args.force, say)
    ok = [
        r["status"] == "converged"
        and r["validation"] == "passed"
        and (not args.trials or (r["pass_rate"] or 0) >= base.robustness.required_pass_rate)
        for r in rows
    ]
    print(f"{folder}: {len(rows)} points, {sum(ok)} converged and passed; summary.md, summary.csv")
    return 0 if all(ok) else 1


def cmd_validate(args) -> int:
    from mjtraj.run import validate_plan_file, validate_robustness, validate_run

    target = Path(args.target)
    overrides = dict(controller=args.controller, timestep=args.timestep, mu=args.mu, hold=args.hold)
    if args.seed is not None and not args.trials:
        raise MjtrajError("--seed is for Monte Carlo validation: give --trials N too")
    if args.ray is not None and not args.trials:
        raise MjtrajError("--ray runs Monte Carlo trials: give --trials N too")
    if target.is_file():  # a plan file
        if args.robot is None:
            raise MjtrajError(f"{target} is a plan file: name its robot description with --robot robots/NAME.toml")
        if not Path(args.robot).is_file():
            raise MjtrajError(f"--robot {args.robot}: no such file")
        out = Path(args.output) if args.output else Path("runs") / target.stem
        report = validate_plan_file(target, Path(args.robot), out, args.force, **overrides)
        print(f"{target} -> {out}: plan of {report['plan']['samples']} samples, {report['plan']['contacts']}")
        print(_validation_line(report["validation"]))
        run_dir = out
    else:
        if args.robot is not None or args.output is not None:
            raise MjtrajError(f"--robot and -o are for a plan file; {target} is not a file")
        run_dir = target
        if not run_dir.is_dir():
            raise MjtrajError(f"run directory or plan file {run_dir} does not exist")
        if args.trials:
            report = None
        else:
            report = validate_run(run_dir, **overrides)
            print(f"{run_dir}:")
            print(_validation_line(report["validation"]))
    if args.trials:
        start = time.monotonic()

        def progress(done: int, passed: int) -> None:
            if args.quiet:
                return
            left = (time.monotonic() - start) / done * (args.trials - done)
            print(
                f"  trial {done}/{args.trials}: {passed} passed, about {left:.0f} s left", file=sys.stderr, flush=True
            )

        report = validate_robustness(run_dir, args.trials, args.seed or 0, args.jobs, progress, args.ray, **overrides)
        if not target.is_file():
            print(f"{run_dir}:")
        print(_robustness_line(report["robustness"]))
        return 0 if report["robustness"]["pass_rate"] >= report["robustness"]["required_pass_rate"] else 1
    return 0 if report["validation"]["passed"] else 1


def cmd_view(args) -> int:
    from mjtraj.view import view

    return view(Path(args.run_dir), web=args.web, connect=args.connect)


def _number(kind, low: float, strict: bool, high: float):
    """An argparse type: a finite int or float above ``low`` (or at least ``low`` if not
    ``strict``) and at most ``high``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} must be a finite number")
        if value < low or (strict and value == low):
            bound = "positive" if strict and low == 0 else f"at least {low:g}" if kind is int else f"≥ {low:g}"
            raise argparse.ArgumentTypeError(f"{text} must be {bound}")
        if value > high:
            raise argparse.ArgumentTypeError(f"{text} must be at most {high:g}")
        return value

    return parse


# the same ranges as the task file's keys (mjtraj.task)
_jobs = _number(int, 1, False, 256)
_timestep = _number(float, 0, True, 0.1)
_mu = _number(float, 0, True, 10.0)
_hold = _number(float, 0, False, 3600.0)
_count = _number(int, 1, False, 100000)
_seed = _number(int, 0, False, 2**63 - 1)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``mjtraj run: error: ...``, exit 2), not usage and error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mjtraj", description="Trajectory optimization of fixed-contact phases (reduced-parameter method)."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    p = sub.add_parser(
        "compare",
        help="both formulations (reduced, full) for each number of phases N",
        description="Optimize a task with the reduced (II-D) and the full (II-C) formulation for "
        "each N and print a Markdown table (paper Fig. 3 and 4).",
    )
    p.add_argument("task", type=_path, help="task file (TOML)")
    p.add_argument(
        "--phases", type=_phases_arg, default=_phases("4-10"), help="N values: 4-10, 4,6,8 or 10 (default 4-10)"
    )
    p.add_argument("--json", type=_path, help="also write the rows as JSON to this file")
    p.add_argument("--plot", type=_path, help="also draw time, iterations, energy, path violation against N (PNG)")
    p.add_argument("--solver", choices=("sqp", "slsqp"), help="override the task's solver")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser(
        "run",
        help="optimize a task and write its run directory",
        description="Optimize a task, validate the plan in MuJoCo and write RUN_DIR: task.toml, "
        "trajectory.npz, simulation.npz, report.json, report.md, recording.rrd, solver.log. Exit code 0 if the "
        "optimization converged and the validation passed, 1 if not.",
    )
    p.add_argument("tasks", nargs="+", type=_path, metavar="TASK", help="task file(s) (TOML)")
    p.add_argument(
        "-o",
        "--output",
        type=_path,
        help="run directory (default: runs/TASK_NAME); with several tasks, the folder of their run directories",
    )
    p.add_argument("-j", "--jobs", type=_jobs, default=1, help="tasks run at once, one process each")
    p.add_argument("--ray", metavar="ADDRESS", help=RAY_HELP)
    p.add_argument("--force", action="store_true", help="replace existing run directories")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser(
        "sweep",
        help="run a task over the product of varied values: a summary table and plots",
        description="Run TASK at every point of the product of the --vary values, each point a variant of the "
        "task with its own run directory (DIR/points/NAME), then write DIR/summary.md, DIR/summary.csv and a plot "
        "per varied key. A point that cannot run is a row with its reason. Run again into the same DIR, it runs "
        "only the points not finished (--force: all). Exit code 0 if every point converged and passed its "
        "validation (and its Monte Carlo), 1 if not.",
    )
    p.add_argument("task", type=_path, metavar="TASK", help="the task file (TOML) the points vary")
    p.add_argument(
        "--vary",
        action="append",
        required=True,
        metavar="KEY=VALUES",
        help="SECTION.KEY=LOW:HIGH:N (N values, both ends included) or SECTION.KEY=A,B,... (repeat for a product)",
    )
    p.add_argument("-o", "--output", type=_path, help="the sweep's folder (default: runs/TASK_NAME-sweep)")
    p.add_argument("-j", "--jobs", type=_jobs, default=1, help="points run at once (local processes or Ray workers)")
    p.add_argument("--ray", metavar="ADDRESS", help=RAY_HELP)
    p.add_argument("--trials", type=_count, help="also a Monte Carlo validation of N trials per point")
    p.add_argument("--seed", type=_seed, help="the trials' seed (default 0)")
    p.add_argument("--force", action="store_true", help="run every point again, finished or not")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser(
        "check",
        help="check task files (and robot descriptions) without optimizing",
        description="Read each task file, load its model, check the names it uses and that its "
        "boundary conditions are reachable, without optimizing; a robot description is loaded and "
        "summarized as by mjtraj robot. Exit code 0 if all are fine.",
    )
    p.add_argument("tasks", nargs="+", type=_path, metavar="TASK", help="task file(s) or robot description(s) (TOML)")
    p.set_defaults(func=cmd_check)
    p = sub.add_parser(
        "schema",
        help="write the JSON Schema of task files",
        description="Write the JSON Schema of task files (draft 2020-12) to stdout or a file, for editors that "
        "validate and complete TOML (taplo, Even Better TOML). mjtraj check does every check the schema does, "
        "and those that depend on the model.",
    )
    p.add_argument("-o", "--output", type=_path, help="write it to this file instead of stdout")
    p.set_defaults(func=cmd_schema)
    p = sub.add_parser(
        "robot",
        help="what mjtraj finds in a robot description: legs, inverse models, soles, motors",
        description="Load a robot description (robots/NAME.toml), check that pinocchio and MuJoCo agree on the "
        "model it makes, and print its legs and their inverse models, soles, locked joints and motor constants.",
    )
    p.add_argument("robot", type=_path, help="robot description, robots/NAME.toml")
    p.add_argument("-o", "--output", type=_path, help="also write the generated MJCF (what MuJoCo simulates) here")
    p.set_defaults(func=cmd_robot)
    p = sub.add_parser("list", help="the shipped tasks, one line each", description="The shipped tasks, one line each.")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser(
        "validate",
        help="simulate a run's plan again, or validate a plan file from any planner",
        description="RUN_DIR: track its plan in MuJoCo again (by default as its task.toml says) and "
        "replace the validation block of report.json, report.md and simulation.npz. PLAN (a plan "
        "file, .npz: docs/validation.md) with --robot: track it and write a run directory (-o, "
        "default runs/PLAN_NAME) with the same report and recording as mjtraj run. Exit code 0 "
        "if the validation passed, 1 if not, 2 for a malformed plan or other bad input.",
    )
    p.add_argument("target", type=_path, metavar="RUN_DIR|PLAN", help="run directory or plan file")
    p.add_argument("--robot", type=_path, help="the plan file's robot description (robots/NAME.toml) or model")
    p.add_argument("-o", "--output", type=_path, help="run directory for a plan file (default: runs/PLAN_NAME)")
    p.add_argument("--force", action="store_true", help="replace an existing run directory (a plan file's)")
    p.add_argument(
        "--trials",
        type=_count,
        help="Monte Carlo validation: N trials in perturbed worlds (the task's [robustness]); exit 0 if the "
        "pass rate reaches its required_pass_rate",
    )
    p.add_argument("--seed", type=_seed, help="the trials' seed (default 0): the same seed, the same trials")
    p.add_argument("-j", "--jobs", type=_jobs, default=1, help="trials run at once, one process each")
    p.add_argument("--ray", metavar="ADDRESS", help=RAY_HELP + " (the Monte Carlo trials)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--controller", choices=CONTROLLERS, help="qp: whole-body QP; pd: planned torques + joint PD")
    p.add_argument("--timestep", type=_timestep, help="simulation step, s (default 0.001)")
    p.add_argument("--mu", type=_mu, help="floor friction (default: the planner's)")
    p.add_argument("--hold", type=_hold, help="seconds simulated after the plan's end")
    p.set_defaults(func=cmd_validate)
    p = sub.add_parser(
        "view",
        help="open a run's recording in the Rerun viewer",
        description="Open RUN_DIR/recording.rrd in the Rerun viewer, on the layout mjtraj wrote "
        "(robot planned and simulated, contact forces and cones, plots, the report).",
    )
    p.add_argument("run_dir", type=_path, help="run directory written by mjtraj run")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--web", action="store_true", help="serve a web viewer instead of the native one")
    where.add_argument(
        "--connect",
        nargs="?",
        const="rerun+http://127.0.0.1:9876/proxy",
        metavar="URL",
        help="send the recording to a viewer that is already running (default URL: %(const)s)",
    )
    p.set_defaults(func=cmd_view)
    return parser


def _terminated(signum, frame):
    stop.ask(SystemExit(128 + signum))


def _interrupted(signum, frame):
    stop.ask(KeyboardInterrupt())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # SIGTERM unwinds like Ctrl-C, so that cleanup runs; both are recorded in case compiled code
    # loses them (mjtraj.stop). Ctrl-C is taken only where it is not ignored (a background job).
    previous = signal.signal(signal.SIGTERM, _terminated)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupted)
    try:
        try:
            return args.func(args)
        except Exception as exc:  # what a stop became in compiled code is that stop
            stop.reraise(exc)
            raise
    except MjtrajError as exc:
        print(f"mjtraj: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line, always
        return 2
    except KeyboardInterrupt:
        print("mjtraj: interrupted; the run did not finish and left no run directory", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `mjtraj robot R | head`: the reader had enough
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except BatchInterrupted as exc:
        word = "terminated" if exc.signal_exit == 128 + signal.SIGTERM else "interrupted"
        print(f"mjtraj: {word}; {exc.left_on_disk()}", file=sys.stderr)
        return exc.signal_exit if exc.signal_exit is not None else 130
    except SystemExit as exc:
        if exc.code == 128 + signal.SIGTERM:
            print("mjtraj: terminated; the run did not finish and left no run directory", file=sys.stderr)
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        if previous_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)
        stop.clear()


if __name__ == "__main__":
    sys.exit(main())
