"""Parameter sweeps: ``mjtraj sweep TASK --vary walk.speed=0.2:0.6:5 --vary walk.step=0.2,0.3``.

The points are the product of the varied values. Each point is a variant of the task, its own
task file (``DIR/tasks/NAME.toml``, the task with those values and its own name) run as ``mjtraj
run`` runs it into its run directory ``DIR/points/NAME`` (which keeps the resolved task.toml), and
optionally validated by Monte Carlo (``--trials``). The sweep writes ``summary.md`` and
``summary.csv`` (the varied values, status, energy per step, cost of transport, t_ds, validation,
Monte Carlo pass rate, or the reason a point has no result) and, per varied key, ``KEY.png``:
energy and cost of transport against it.

A point whose variant is not a valid task, or that the robot cannot do, is a row with its reason;
so is one whose worker died. No point stops the others. A point is finished when its run
directory exists (with its Monte Carlo block when the sweep asks for one): a sweep run again into
the same DIR skips the finished points and runs the others (after Ctrl-C, a killed sweep, a lost
worker); ``--force`` redoes every point. ``DIR/sweep.json`` says what the sweep is; DIR holding
another sweep is an error.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mjtraj.errors import ArgumentError, MjtrajError, TaskError
from mjtraj.rundir import is_run_directory, name_problem
from mjtraj.task import task_toml

SWEEP_FILE = "sweep.json"
POINTS = "points"
TASKS = "tasks"
RANGE_POINTS_MAX = 1000


@dataclass(frozen=True)
class Variation:
    """One varied key of the task ("section.key") and its values."""

    key: str
    values: tuple


def _scalar(text: str):
    """A value as TOML reads it (1, 0.2, true, "sin"); a bare word is a string."""
    text = text.strip()
    try:
        return tomllib.loads(f"x = {text}")["x"]
    except tomllib.TOMLDecodeError:
        return text


def parse_vary(text: str) -> Variation:
    """``section.key=LOW:HIGH:N`` (N values from LOW to HIGH, both included) or ``section.key=A,B,...``."""
    if "=" not in text:
        raise ArgumentError(f"--vary {text}: KEY=VALUES, e.g. walk.speed=0.2:0.6:5 or walk.step=0.2,0.3")
    key, spec = (part.strip() for part in text.split("=", 1))
    parts = key.split(".")
    if len(parts) != 2 or not all(parts):
        raise ArgumentError(f"--vary {text}: the key is SECTION.KEY, e.g. walk.speed")
    if parts[0] == "task":
        raise ArgumentError(f"--vary {text}: [task] is what the sweep varies, not a key of it")
    if ":" in spec:
        bounds = spec.split(":")
        try:
            low, high, n = float(bounds[0]), float(bounds[1]), int(bounds[2])
        except (ValueError, IndexError):
            raise ArgumentError(f"--vary {text}: a range is LOW:HIGH:N (two numbers, then a count)") from None
        if len(bounds) != 3 or not (math.isfinite(low) and math.isfinite(high)) or not 1 <= n <= RANGE_POINTS_MAX:
            raise ArgumentError(
                f"--vary {text}: a range is LOW:HIGH:N with finite bounds and 1 ≤ N ≤ {RANGE_POINTS_MAX}"
            )
        values = tuple(float(f"{v:.12g}") for v in np.linspace(low, high, n))
    else:
        values = tuple(_scalar(v) for v in spec.split(","))
        if any(v == "" for v in values):
            raise ArgumentError(f"--vary {text}: an empty value")
    if len(set(map(repr, values))) != len(values):
        raise ArgumentError(f"--vary {text}: a value is given twice")
    return Variation(key, values)


def _label(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


@dataclass(frozen=True)
class Point:
    """One point of the sweep: its values (key → value) and its name."""

    values: dict
    name: str


def points(base: str, variations: list[Variation]) -> list[Point]:
    """The product of the values, each point named base-key_value-...: a run name (or base-NNN
    where that would not be one)."""
    keys = [v.key for v in variations]
    out = []
    combos = list(itertools.product(*(v.values for v in variations)))
    for i, combo in enumerate(combos):
        name = "-".join([base] + [f"{k}_{_label(v)}" for k, v in zip(keys, combo, strict=True)])
        if name_problem(name):
            name = f"{base}-{i:0{len(str(len(combos)))}d}"
        out.append(Point(dict(zip(keys, combo, strict=True)), name))
    return out


def variant(data: dict, task_file: Path, point: Point) -> str:
    """The task file of a point: the base task's tables with the point's values, its name, and
    the model's path made absolute (the variant lives in the sweep's folder)."""
    out = {section: dict(table) if isinstance(table, dict) else table for section, table in data.items()}
    head = dict(out.get("task", {}))
    head["name"] = point.name
    if isinstance(head.get("model"), str):
        head["model"] = os.path.abspath(task_file.parent / head["model"])
    out["task"] = head
    for key, value in point.values.items():
        section, name = key.split(".")
        if section in out and not isinstance(out[section], dict):
            raise TaskError(f"--vary {key}: {section} is not a section of {task_file}")
        out.setdefault(section, {})[name] = value
    return task_toml(out)


def key_problem(phase: str, key: str) -> str | None:
    """Why a task of ``phase`` has no key ``key`` ("section.key"), or None: a typo is the sweep's
    one-line error, not a row per point."""
    import dataclasses

    from mjtraj.task import COMMON_SECTIONS, PHASE_SECTIONS

    section, name = key.split(".")
    sections = PHASE_SECTIONS[phase] | COMMON_SECTIONS
    if section not in sections:
        return f"no section [{section}] in a {phase} task; sections: {', '.join(sorted(sections))}"
    names = [f.name for f in dataclasses.fields(sections[section])]
    if name not in names:
        return f"unknown key; keys of [{section}]: {', '.join(names)}"
    return None


@dataclass
class Sweep:
    """A sweep of ``task_file`` over ``variations`` into ``folder`` (module docstring; None:
    runs/TASK_NAME-sweep)."""

    task_file: Path
    variations: list[Variation]
    folder: Path | None = None
    trials: int = 0
    seed: int = 0
    points: list[Point] = field(init=False)

    def __post_init__(self):
        from mjtraj.task import load_task

        self.base = load_task(self.task_file)  # the base task itself must be valid
        with open(self.task_file, "rb") as f:
            self.data = tomllib.load(f)
        keys = [v.key for v in self.variations]
        if len(set(keys)) != len(keys):
            raise ArgumentError(
                f"--vary: a key is varied twice ({', '.join(sorted({k for k in keys if keys.count(k) > 1}))})"
            )
        for v in self.variations:
            problem = key_problem(self.base.phase, v.key)
            if problem:
                raise ArgumentError(f"--vary {v.key}: {problem}")
        if self.folder is None:
            self.folder = Path("runs") / f"{self.base.name}-sweep"
        self.points = points(self.base.name, self.variations)
        names = [p.name for p in self.points]
        if len(set(names)) != len(names):
            raise ArgumentError("--vary: two points would have the same name (values that print alike)")

    @property
    def definition(self) -> dict:
        return {
            "task": str(self.task_file.resolve()),
            "vary": {v.key: list(v.values) for v in self.variations},
            "trials": self.trials,
            "seed": self.seed,
        }

    def prepare(self) -> None:
        """Make the folder (or check it holds this sweep) and write every point's task file."""
        sweep_file = self.folder / SWEEP_FILE
        if self.folder.exists():
            if not self.folder.is_dir():
                raise MjtrajError(f"-o {self.folder}: exists and is not a folder")
            if sweep_file.is_file():
                previous = json.loads(sweep_file.read_text())
                if previous != self.definition:
                    raise MjtrajError(
                        f"-o {self.folder}: holds another sweep ({previous.get('task')}, varying "
                        f"{', '.join(previous.get('vary', {}))}); give this one its own folder"
                    )
            elif any(self.folder.iterdir()):
                raise MjtrajError(f"-o {self.folder}: a folder that is not a sweep's and not empty")
        elif not self.folder.parent.is_dir():
            raise MjtrajError(f"-o {self.folder}: its folder {self.folder.parent} does not exist")
        (self.folder / POINTS).mkdir(parents=True, exist_ok=True)
        (self.folder / TASKS).mkdir(exist_ok=True)
        _write_atomic(sweep_file, json.dumps(self.definition, indent=2) + "\n")
        for p in self.points:
            _write_atomic(self.task_path(p), variant(self.data, self.task_file, p))

    def task_path(self, point: Point) -> Path:
        return self.folder / TASKS / f"{point.name}.toml"

    def run_dir(self, point: Point) -> Path:
        return self.folder / POINTS / point.name

    def check(self, point: Point) -> str | None:
        """Why the point cannot run (its variant is not a valid task, or the robot cannot do it),
        or None."""
        from mjtraj.optimize import build_phase, task_robot
        from mjtraj.task import load_task

        try:
            task = load_task(self.task_path(point))
            build_phase(task, task_robot(task))
        except MjtrajError as exc:
            return str(exc).replace(f"{self.task_path(point)}: ", "")
        return None

    def report(self, point: Point) -> dict | None:
        """The point's report if it is finished (module docstring), else None."""
        run_dir = self.run_dir(point)
        if not is_run_directory(run_dir) or not (run_dir / "report.json").is_file():
            return None
        report = json.loads((run_dir / "report.json").read_text())
        if self.trials:
            block = report.get("robustness")
            if not block or block.get("trials") != self.trials or block.get("seed") != self.seed:
                return None
        return report


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


# --- the summary ----------------------------------------------------------------------------------
COLUMNS = (
    "status",
    "iterations",
    "seconds",
    "energy_per_step",
    "cost_of_transport",
    "t_ds",
    "validation",
    "pass_rate",
    "run_dir",
    "reason",
)


def row(sweep: Sweep, point: Point, report: dict | None, reason: str | None) -> dict:
    """One point's row of the summary (None where it has no such number)."""
    out = dict(point.values)
    out.update({c: None for c in COLUMNS})
    if report is None:
        out.update(status="no result", reason=reason or "not run")
        return out
    o, v = report["optimization"], report.get("validation", {})
    walk = o.get("walk")
    out.update(
        status=o["status"],
        iterations=o["iterations"],
        seconds=o["seconds"],
        energy_per_step=o["energy"] / walk["steps"] if walk else o["energy"],
        cost_of_transport=walk.get("cost_of_transport") if walk else None,
        t_ds=walk.get("double_support_time") if walk else None,
        validation=("passed" if v.get("passed") else "FAILED: " + ", ".join(v.get("failed", [])))
        if "passed" in v
        else "not simulated",
        run_dir=str(sweep.run_dir(point)),
    )
    if report.get("robustness"):
        out["pass_rate"] = report["robustness"]["pass_rate"]
    return out


def _cell(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def summary_markdown(sweep: Sweep, rows: list[dict]) -> str:
    keys = [v.key for v in sweep.variations]
    columns = keys + [c for c in COLUMNS if c != "run_dir"]
    done = sum(r["status"] != "no result" for r in rows)
    ok = sum(r["status"] == "converged" and r["validation"] == "passed" for r in rows)
    lines = [
        f"# Sweep of {sweep.base.name}",
        "",
        f"{sweep.task_file}, varying {', '.join(f'{v.key} over {list(v.values)}' for v in sweep.variations)}"
        + (f"; Monte Carlo {sweep.trials} trials, seed {sweep.seed}" if sweep.trials else "")
        + ".",
        f"{len(rows)} points: {done} with a result, {ok} converged and passed their validation.",
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "---|" * len(columns),
    ]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r[c]).replace("|", "/") for c in columns) + " |")
    return "\n".join(lines) + "\n"


def summary_csv(sweep: Sweep, rows: list[dict]) -> str:
    keys = [v.key for v in sweep.variations]
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(keys + list(COLUMNS))
    for r in rows:
        writer.writerow(["" if r[c] is None else r[c] for c in keys + list(COLUMNS)])
    return buf.getvalue()


def plot(sweep: Sweep, rows: list[dict], key: str, path: Path) -> None:
    """Energy per step and cost of transport against ``key``, one line per combination of the
    other keys' values; points without a result left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    others = [v.key for v in sweep.variations if v.key != key]
    walk = any(r["cost_of_transport"] is not None for r in rows)
    metrics = [
        ("energy_per_step", "energy per step (J)" if walk else "energy (J)"),
        ("cost_of_transport", "cost of transport"),
    ]
    metrics = [m for m in metrics if any(r[m[0]] is not None for r in rows)]
    fig, axes = plt.subplots(1, max(len(metrics), 1), figsize=(5.5 * max(len(metrics), 1), 4.0), squeeze=False)
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in others), []).append(r)
    numeric = all(
        isinstance(v, int | float) and not isinstance(v, bool)
        for v in next(var.values for var in sweep.variations if var.key == key)
    )
    for ax, (metric, label) in zip(axes[0], metrics, strict=False):
        for group, members in groups.items():
            pts = [(m[key], m[metric], m["validation"] == "passed") for m in members if m[metric] is not None]
            if not pts:
                continue
            xs = [p[0] if numeric else str(p[0]) for p in pts]
            legend = ", ".join(f"{k} = {_label(v)}" for k, v in zip(others, group, strict=True)) or None
            line = ax.plot(xs, [p[1] for p in pts], marker="o", label=legend)[0]
            failed = [(x, p[1]) for x, p in zip(xs, pts, strict=True) if not p[2]]
            if failed:
                ax.scatter(*zip(*failed, strict=True), marker="x", s=80, color=line.get_color(), zorder=3)
        ax.set_xlabel(key)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if others:
            ax.legend(fontsize=8)
    fig.suptitle(f"{sweep.base.name}: against {key} (x: validation failed)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)


# --- running it -----------------------------------------------------------------------------------
def run_sweep(sweep: Sweep, jobs: int = 1, ray: str | None = None, force: bool = False, say=None) -> list[dict]:
    """Run the points that are not finished (all with ``force``) on local processes or Ray, and
    write the summary as each ends and at the end, however it ends; the rows, in point order.
    ``say(line)`` gets the progress: points done, running, failed, time left."""
    import time

    from mjtraj.batch import run_batch

    say = say or (lambda line: None)
    sweep.prepare()
    rows, queued, finished, refused = {}, [], 0, 0
    for p in sweep.points:
        report = None if force else sweep.report(p)
        if report is not None:
            rows[p.name], finished = row(sweep, p, report, None), finished + 1
            continue
        reason = sweep.check(p)
        if reason is not None:
            rows[p.name], refused = row(sweep, p, None, reason), refused + 1
            continue
        rows[p.name] = row(sweep, p, None, "not run yet")
        queued.append(p)
    by_dir = {str(sweep.run_dir(p)): p for p in queued}
    where = f"on Ray ({ray})" if ray else f"in {jobs} local process{'es' if jobs > 1 else ''}"
    say(
        f"sweep of {sweep.base.name}: {len(sweep.points)} points, {finished} finished before, {refused} that cannot "
        f"run, {len(queued)} to run {where}"
    )
    start, state = time.monotonic(), {"done": 0, "failed": 0}

    def ended(outcome) -> None:
        p = by_dir[outcome.run_dir]
        report = sweep.report(p)
        rows[p.name] = row(sweep, p, report, outcome.error or None)
        state["done"] += 1
        state["failed"] += report is None or rows[p.name]["validation"] != "passed"
        running = min(len(queued) - state["done"], jobs if not ray else len(queued))
        left = (time.monotonic() - start) / state["done"] * (len(queued) - state["done"])
        say(
            f"  [{state['done']}/{len(queued)}] {p.name}: {rows[p.name]['status']}"
            f"{', ' + outcome.error if outcome.error else ''}; {state['failed']} failed, {running} running, "
            f"about {left:.0f} s left"
        )
        _write_rows(sweep, rows, plots=False)

    try:
        if queued:
            work = [(str(sweep.task_path(p)), str(sweep.run_dir(p))) for p in queued]
            run_batch(
                work, jobs, force, True, report=ended, ray=ray, trials=sweep.trials, seed=sweep.seed, reuse=not force
            )
    finally:
        _write_rows(sweep, rows, plots=True)
    return [rows[p.name] for p in sweep.points]


def _write_rows(sweep: Sweep, rows: dict, plots: bool) -> None:
    ordered = [rows[p.name] for p in sweep.points]
    _write_atomic(sweep.folder / "summary.md", summary_markdown(sweep, ordered))
    _write_atomic(sweep.folder / "summary.csv", summary_csv(sweep, ordered))
    if plots:
        for v in sweep.variations:
            plot(sweep, ordered, v.key, sweep.folder / f"{v.key}.png")
