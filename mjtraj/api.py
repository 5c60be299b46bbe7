"""mjtraj from Python: load or build a task, optimize it (``solve``), validate the plan in MuJoCo,
write (``run_task``) and open run directories. ``import mjtraj`` gives these names at the package
top.

Units are SI throughout: m, rad, s, N, N·m, J. Errors are ``mjtraj.errors`` classes (``TaskError``
for a task that is wrong, ``ModelError`` for a model or robot description) with a one-line
message naming the key or file.

    import mjtraj
    task = mjtraj.load_task("tasks/planar_double_support.toml")
    result = mjtraj.solve(task)                # the feasible SQP, certified on the 10x grid
    print(result.status, result.energy)        # "converged", J
    check = mjtraj.validate(task, result)      # tracked in MuJoCo by the QP controller
    print(check["passed"], check["cop_error_max"])
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjtraj.errors import MjtrajError, TaskError
from mjtraj.optimize import Optimization
from mjtraj.optimize import optimize as _optimize
from mjtraj.run import _read_run, plan_arrays, validate_plan
from mjtraj.run import run_task as _run_task
from mjtraj.task import Task, load_task, task_from_text, task_toml

__all__ = ["Result", "Run", "load_task", "task_from_dict", "solve", "validate", "run_task", "open_run"]


def task_from_dict(data: dict, folder: str | Path = ".") -> Task:
    """A task built in code: ``data`` has the sections and keys of a task file (``tasks/README.md``),
    e.g. ``{"task": {"name": ..., "model": ..., "phase": ...}, "contacts": {...}, ...}``; relative
    paths in it are relative to ``folder``. Checked as a task file is."""
    try:
        text = task_toml(data)
    except (TypeError, ValueError) as exc:
        raise TaskError(f"task_from_dict: {exc}") from None
    return task_from_text(text, Path(folder) / "task_from_dict")


@dataclass(frozen=True)
class Result:
    """An optimized task: ``status`` ("converged", "iteration_limit", ...), ``energy`` (J, exact,
    on the 10x grid), ``final_time`` (s), ``summary`` (the ``optimization`` block of report.json),
    ``optimization`` (the solver's objects: formulation, iterates, verification)."""

    task: Task
    optimization: Optimization

    @property
    def summary(self) -> dict:
        return self.optimization.summary()

    @property
    def status(self) -> str:
        return self.optimization.result.status

    @property
    def energy(self) -> float:
        return float(self.optimization.verification.energy)

    @property
    def final_time(self) -> float:
        return float(self.optimization.formulation.duration(self.optimization.result.x))

    def plan(self) -> dict[str, np.ndarray]:
        """The plan on the 10x grid, over the cycles a walk simulates: t (S,) s, q (S, nq), qd and
        qdd (S, nv) in pinocchio's coordinates, u (S, motors) N·m, contact forces (S, points, 2|3)
        N in the world frame, and more (the keys of a run's trajectory.npz)."""
        return plan_arrays(self.task, self.optimization)


def solve(task: Task) -> Result:
    """Optimize a task as ``mjtraj run`` does (its [optimization] section: the solver, the Hessian,
    the certification on the 10x grid)."""
    return Result(task, _optimize(task))


def validate(task: Task, result: Result, **overrides) -> dict:
    """Track the plan in MuJoCo and judge it: the ``validation`` block of report.json (``passed``,
    every metric of docs/validation.md, ``failed``). ``overrides``: controller ("qp" | "pd"),
    timestep (s), mu (the floor's μ), hold (s)."""
    block, _ = validate_plan(result.optimization.formulation.robot.nominal, result.plan(), task.validation, **overrides)
    return block


def run_task(task: Task, out_dir: str | Path, force: bool = False) -> dict:
    """What ``mjtraj run`` does: optimize, validate, write the run directory ``out_dir`` (replaced
    only with ``force``, and only if mjtraj made it); returns the report (report.json)."""
    return _run_task(task, Path(out_dir), force=force)


@dataclass(frozen=True)
class Run:
    """A run directory read back: its resolved ``task``, ``report`` (report.json), ``plan``
    (trajectory.npz) and ``simulation`` (simulation.npz; None without one)."""

    path: Path
    task: Task
    report: dict
    plan: dict[str, np.ndarray]
    simulation: dict[str, np.ndarray] | None


def open_run(path: str | Path) -> Run:
    """Read a run directory made by ``mjtraj run``; MjtrajError naming the file if it is not one."""
    path = Path(path)
    task, report, plan = _read_run(path)
    simulation = None
    if (path / "simulation.npz").is_file():
        try:
            with np.load(path / "simulation.npz", allow_pickle=False) as data:
                simulation = {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError) as exc:
            raise MjtrajError(f"{path / 'simulation.npz'}: cannot be read: {exc}") from None
    return Run(path, task, copy.deepcopy(report), plan, simulation)
