"""From a task to an optimized trajectory: build the phase and formulation, solve, verify."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjtraj.errors import TaskError
from mjtraj.formulation import FORMULATIONS, TrajectoryFormulation, Verification
from mjtraj.model import Robot, load_robot
from mjtraj.phases import LinePath
from mjtraj.solver import SolverResult, SQPOptions, solve
from mjtraj.task import Task


def build_formulation(
    task: Task, method: str | None = None, n_phases: int | None = None, robot: Robot | None = None
) -> TrajectoryFormulation:
    """The formulation a task describes, optionally with another method or number of phases."""
    robot = robot or load_robot(task.model)
    spec = task.path
    robot.frame_id(spec.site)  # a clear error if the site does not exist
    phase = LinePath(
        robot,
        spec.site,
        spec.x,
        spec.z_start,
        spec.z_end,
        elbow=1 if spec.elbow == "positive" else -1,
        epsilon=spec.epsilon,
    )
    method = method or task.optimization.formulation
    if method not in FORMULATIONS:
        raise TaskError(f"formulation {method!r} is unknown; formulations: {', '.join(FORMULATIONS)}")
    disc = task.discretization
    return FORMULATIONS[method](
        phase,
        n_phases=n_phases or disc.phases,
        per_phase=disc.samples_per_phase,
        t_f0=disc.final_time_initial,
        t_f_bounds=disc.final_time_bounds,
        smoothing=task.criterion.smoothing,
    )


@dataclass(frozen=True)
class Optimization:
    """A solved formulation with its dense-grid verification."""

    formulation: TrajectoryFormulation
    result: SolverResult
    verification: Verification

    def summary(self) -> dict:
        """The ``optimization`` block of report.json (DESIGN §7)."""
        r, v = self.result, self.verification
        return {
            "status": r.status,
            "iterations": r.iterations,
            "evaluations": r.evaluations,
            "seconds": r.seconds,
            "energy": v.energy,
            "energy_smoothed": v.energy_smoothed,
            "final_time": float(r.x[-1]),
            "n_params": int(r.x.size),
            "constraint_violation": v.constraint_violation,
            "path_violation": v.path_violation,
            "out_of_domain_evaluations": r.out_of_domain,
            "solver": r.solver,
            "method": self.formulation.method,
            "phases": self.formulation.n_phases,
        }


def optimize(
    task: Task,
    method: str | None = None,
    n_phases: int | None = None,
    solver: str | None = None,
    robot: Robot | None = None,
    callback=None,
) -> Optimization:
    """Solve a task (or a variant of it) and verify the result on a 10x denser grid."""
    formulation = build_formulation(task, method, n_phases, robot)
    solver = solver or task.optimization.solver
    opt = task.optimization
    if solver == "sqp":
        result = solve(
            formulation,
            "sqp",
            SQPOptions(max_iterations=opt.max_iterations, tolerance=opt.tolerance, callback=callback),
        )
    else:
        if formulation.method == "reduced":
            formulation.strict = False  # SLSQP may step outside (23): evaluated clamped, counted
        result = solve(formulation, solver, max_iterations=opt.max_iterations, tolerance=opt.tolerance)
    verification = formulation.verify(result.x) if np.all(np.isfinite(result.x)) else None
    return Optimization(formulation, result, verification)
