"""One run of a task: optimize, verify, and write the run directory.

RUN_DIR holds ``task.toml`` (the task with every default filled in), ``trajectory.npz`` (the
plan sampled on the 10x verification grid), ``report.json`` (DESIGN §7), ``report.md`` and
``solver.log``. The directory is assembled in a hidden sibling and renamed into place, so a run
that is interrupted leaves no half-written directory; an existing one is replaced only when asked.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import numpy as np

from mjtraj.errors import MjtrajError
from mjtraj.optimize import Optimization, optimize
from mjtraj.task import Task


def _toml_value(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def resolved_toml(task: Task) -> str:
    """The task as TOML with every default filled in and the model's absolute path."""
    lines = [
        f"# resolved copy of {task.file}",
        "",
        "[task]",
        f"name = {_toml_value(task.name)}",
        f"model = {_toml_value(str(task.model))}",
        f"phase = {_toml_value(task.phase)}",
    ]
    for field in dataclasses.fields(task):
        value = getattr(task, field.name)
        if dataclasses.is_dataclass(value):
            lines += ["", f"[{field.name}]"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in dataclasses.asdict(value).items()]
    return "\n".join(lines) + "\n"


def trajectory_arrays(run: Optimization, factor: int = 10) -> dict[str, np.ndarray]:
    """The plan on the verification grid: t, q, qd, qdd, u, contact forces and centres of pressure."""
    fm = run.formulation
    grid = fm.grid.denser(factor)
    samples, dyn = fm.torques(run.result.x, grid)
    out = {
        "t": grid.times(run.result.x[-1]),
        "q": samples.q,
        "qd": samples.v,
        "qdd": samples.a,
        "u": dyn.u,
        "params": run.result.x,
        "joint_names": np.array(fm.robot.pin_model.names[1:]),
        "actuated_joints": np.array(fm.robot.actuated_joints),
    }
    sites = getattr(fm.phase, "sites", ())
    if dyn.forces is not None and sites:
        forces = dyn.forces.reshape(len(grid.s), len(sites), 2)
        positions, _, _ = fm.phase.contact.jacobians(samples.q)
        positions = positions.reshape(len(grid.s), len(sites), 2)
        out["contact_sites"] = np.array(sites)
        out["contact_forces"] = forces  # (S, point, (f_x, f_z)) in world, N
        feet = sorted({s[-1] for s in sites})
        cop = []
        for side in feet:
            idx = [i for i, s in enumerate(sites) if s.endswith(side)]
            fz = forces[:, idx, 1]
            cop.append((fz * positions[:, idx, 0]).sum(axis=1) / np.maximum(fz.sum(axis=1), 1e-12))
        out["cop_feet"] = np.array(feet)
        out["cop_x"] = np.stack(cop, axis=1)  # (S, foot), m
    return out


def report_markdown(task: Task, summary: dict) -> str:
    o = summary["optimization"]
    lines = [
        f"# {task.name}",
        "",
        f"Phase `{task.phase}`, model `{task.model.name}`, {o['method']} formulation, N = {o['phases']}.",
        "",
        "## Optimization",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| status | {o['status']} |",
        f"| iterations | {o['iterations']} |",
        f"| robot evaluations (of which outside (23)) | {o['evaluations']} ({o['out_of_domain_evaluations']}) |",
        f"| time | {o['seconds']:.2f} s |",
        f"| energy (28), exact on the dense grid | {o['energy']:.6g} J |",
        f"| energy as optimized (smoothed max, optimizer's grid) | {o['energy_smoothed']:.6g} J |",
        f"| final time t_f | {o['final_time']:.4f} s |",
        f"| parameters | {o['n_params']} |",
        f"| constraint violation (dense grid) | {o['constraint_violation']:.3g} |",
        f"| path / contact-placement violation | {o['path_violation']:.3g} m |",
        f"| samples where QP (14) went unsolved | {o['contact_qp_failures']} |",
        "",
        "Worst excess per kind of constraint on the 10x denser grid: "
        + ", ".join(f"{k} {v:.3g}" for k, v in o["constraint_violation_by_kind"].items())
        + ".",
        "",
    ]
    return "\n".join(lines)


def run_task(task: Task, out_dir: Path, force: bool = False, callback=None) -> dict:
    """Optimize a task and write its run directory; returns the report."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not force:
        raise MjtrajError(f"run directory {out_dir} exists; pass --force to replace it")
    if not out_dir.parent.is_dir():
        raise MjtrajError(f"folder {out_dir.parent} for the run directory does not exist")
    run = optimize(task, callback=callback)
    summary = {"task": task.name, "phase": task.phase, "optimization": run.summary()}
    summary["optimization"]["constraint_violation_by_kind"] = run.verification.constraint_violation_by_kind
    tmp = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        (tmp / "task.toml").write_text(resolved_toml(task))
        np.savez(tmp / "trajectory.npz", **trajectory_arrays(run))
        (tmp / "report.json").write_text(json.dumps(summary, indent=2) + "\n")
        (tmp / "report.md").write_text(report_markdown(task, summary))
        (tmp / "solver.log").write_text("\n".join(run.result.log_lines()) + "\n")
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary
