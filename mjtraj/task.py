"""Task files: TOML data parsed into frozen dataclasses; unknown keys and wrong types rejected.

A task names a model, a phase and how to discretize and solve it. Paths are relative to the task
file. Every error names the file, the key and what is wrong, in one line (TaskError).

    [task]            name, model, phase ("line_path")
    [path]            site, x (m), z_start (m), z_end (m), elbow ("positive" | "negative"), epsilon (m)
    [discretization]  phases, samples_per_phase, final_time_initial (s), final_time_bounds ([s, s])
    [criterion]       kind ("energy"), smoothing (W)
    [optimization]    formulation ("reduced" | "full"), solver ("sqp" | "slsqp"), max_iterations, tolerance
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from mjtraj.errors import TaskError

PHASES = ("line_path",)
FORMULATIONS = ("reduced", "full")
SOLVERS = ("sqp", "slsqp")


@dataclass(frozen=True)
class LinePathSpec:
    """The held point and its line, (26)-(27)."""

    site: str
    x: float  # m
    z_start: float  # m
    z_end: float  # m
    elbow: str = "positive"  # sign of θ2 on the inverse geometric model's branch
    epsilon: float = 1e-3  # margin of (23), m


@dataclass(frozen=True)
class Discretization:
    phases: int = 10  # N
    samples_per_phase: int = 8  # constraint and quadrature samples per phase
    final_time_initial: float = 1.0  # t_f of the quintic initial guess, s
    final_time_bounds: tuple[float, float] = (0.05, 20.0)  # s


@dataclass(frozen=True)
class Criterion:
    kind: str = "energy"  # (28)
    smoothing: float = 0.01  # δ of the smoothed max, W


@dataclass(frozen=True)
class Optimization:
    formulation: str = "reduced"
    solver: str = "sqp"
    max_iterations: int = 300
    tolerance: float = 1e-9


@dataclass(frozen=True)
class Task:
    name: str
    file: Path
    model: Path
    phase: str
    path: LinePathSpec
    discretization: Discretization
    criterion: Criterion
    optimization: Optimization


def _type_name(t) -> str:
    return {int: "an integer", float: "a number", str: "a string", tuple: "a list of two numbers"}.get(t, str(t))


def _check(value: Any, kind: type, where: str):
    if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind is str and isinstance(value, str):
        return value
    if (
        kind is tuple
        and isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        return (float(value[0]), float(value[1]))
    raise TaskError(f"{where}: must be {_type_name(kind)}, got {value!r}")


_KINDS = {"float": float, "int": int, "str": str, "tuple[float, float]": tuple}


def _section(cls, table: Any, where: str, required: tuple[str, ...] = ()):
    if not isinstance(table, dict):
        raise TaskError(f"{where}: must be a table")
    names = [f.name for f in fields(cls)]
    for key in table:
        if key not in names:
            raise TaskError(f"{where}.{key}: unknown key; keys of [{where.split(': ')[-1]}]: {', '.join(names)}")
    for key in required:
        if key not in table:
            raise TaskError(f"{where}.{key}: missing")
    values = {}
    for f in fields(cls):
        if f.name in table:
            values[f.name] = _check(table[f.name], _KINDS[f.type], f"{where}.{f.name}")
    return cls(**values)


def _positive(value: float, where: str) -> None:
    if not value > 0:
        raise TaskError(f"{where}: must be positive, got {value}")


def load_task(path: str | Path) -> Task:
    """Read and check a task file; raises TaskError naming the key and the problem."""
    path = Path(path)
    if not path.is_file():
        raise TaskError(f"task file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from None
    allowed = {"task", "path", "discretization", "criterion", "optimization"}
    for key in data:
        if key not in allowed:
            raise TaskError(f"{path}: [{key}]: unknown section; sections: {', '.join(sorted(allowed))}")
    head = data.get("task")
    if not isinstance(head, dict):
        raise TaskError(f"{path}: [task]: missing (name, model, phase)")
    for key in head:
        if key not in ("name", "model", "phase"):
            raise TaskError(f"{path}: task.{key}: unknown key; keys of [task]: name, model, phase")
    for key in ("name", "model", "phase"):
        if key not in head:
            raise TaskError(f"{path}: task.{key}: missing")
        _check(head[key], str, f"{path}: task.{key}")
    if head["phase"] not in PHASES:
        raise TaskError(f"{path}: task.phase: unknown phase {head['phase']!r}; phases: {', '.join(PHASES)}")
    model = (path.parent / head["model"]).resolve()
    if not model.is_file():
        raise TaskError(f"{path}: task.model: file {model} does not exist")
    if "path" not in data:
        raise TaskError(f"{path}: [path]: missing (a line_path phase needs site, x, z_start, z_end)")
    spec = _section(LinePathSpec, data["path"], f"{path}: path", required=("site", "x", "z_start", "z_end"))
    if spec.elbow not in ("positive", "negative"):
        raise TaskError(f'{path}: path.elbow: must be "positive" or "negative", got {spec.elbow!r}')
    _positive(spec.epsilon, f"{path}: path.epsilon")
    disc = _section(Discretization, data.get("discretization", {}), f"{path}: discretization")
    if disc.phases < 1:
        raise TaskError(f"{path}: discretization.phases: must be at least 1, got {disc.phases}")
    if disc.samples_per_phase < 1:
        raise TaskError(f"{path}: discretization.samples_per_phase: must be at least 1, got {disc.samples_per_phase}")
    lo, hi = disc.final_time_bounds
    if not 0 < lo < hi:
        raise TaskError(f"{path}: discretization.final_time_bounds: need 0 < low < high, got [{lo}, {hi}]")
    if not lo <= disc.final_time_initial <= hi:
        raise TaskError(
            f"{path}: discretization.final_time_initial: {disc.final_time_initial} s is outside the bounds [{lo}, {hi}]"
        )
    crit = _section(Criterion, data.get("criterion", {}), f"{path}: criterion")
    if crit.kind != "energy":
        raise TaskError(f"{path}: criterion.kind: unknown criterion {crit.kind!r}; criteria: energy")
    if crit.smoothing < 0:
        raise TaskError(f"{path}: criterion.smoothing: must be ≥ 0, got {crit.smoothing}")
    opt = _section(Optimization, data.get("optimization", {}), f"{path}: optimization")
    if opt.formulation not in FORMULATIONS:
        raise TaskError(
            f"{path}: optimization.formulation: {opt.formulation!r}; formulations: {', '.join(FORMULATIONS)}"
        )
    if opt.solver not in SOLVERS:
        raise TaskError(f"{path}: optimization.solver: {opt.solver!r}; solvers: {', '.join(SOLVERS)}")
    if opt.max_iterations < 1:
        raise TaskError(f"{path}: optimization.max_iterations: must be at least 1, got {opt.max_iterations}")
    _positive(opt.tolerance, f"{path}: optimization.tolerance")
    return Task(head["name"], path, model, head["phase"], spec, disc, crit, opt)
