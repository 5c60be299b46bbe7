"""What a solver returns: the solution, a termination status, counts and the iteration log."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STATUSES = {
    "converged": "first-order optimality reached within tolerance",
    "iteration_limit": "stopped at the iteration limit before convergence",
    "infeasible": "the constraints could not be satisfied (a local minimum of their maximum is positive)",
    "line_search_failed": "no acceptable step along the search direction",
    "qp_failed": "the QP subproblem could not be solved",
    "time_limit": "stopped at the time limit before convergence",
}


@dataclass(frozen=True)
class Iteration:
    """One accepted iterate. ``step`` is 1, 2, 3 (feasible mode) or 0 (infeasible-start mode)."""

    iteration: int
    step: int
    objective: float  # f in steps 3 and 0, the maximum constraint in steps 1 and 2
    violation: float  # max positive part of all constraints (domain, inequalities, |equalities|)
    step_norm: float  # ∞-norm of the accepted step in scaled variables
    alpha: float
    evaluations: int


@dataclass(frozen=True)
class SolverResult:
    """Result of one optimization; ``x`` is the last accepted iterate in problem units."""

    x: np.ndarray
    status: str
    message: str
    solver: str
    iterations: int
    evaluations: int  # robot-function evaluations (values and gradients)
    domain_evaluations: int
    out_of_domain: int  # robot-function evaluations where (23) failed; must be 0 for a feasible solver
    seconds: float
    objective: float
    violation: float
    history: list[Iteration] = field(default_factory=list)
    step_ends: dict[int, np.ndarray] = field(default_factory=dict)  # x at the end of each step
    accepted: list[np.ndarray] = field(default_factory=list)  # every accepted iterate, in order
    # the SQP's last B (scaled variables), or its partitioned form (solver.quasi_newton): a re-solve can start from it
    hessian: object | None = None

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def log_lines(self) -> list[str]:
        """The iteration log as aligned text lines."""
        lines = [f"{'iter':>5} {'step':>4} {'objective':>14} {'violation':>10} {'|d|':>9} {'alpha':>7} {'evals':>6}"]
        for it in self.history:
            lines.append(
                f"{it.iteration:5d} {it.step:4d} {it.objective:14.8g} {it.violation:10.3e} "
                f"{it.step_norm:9.2e} {it.alpha:7.4f} {it.evaluations:6d}"
            )
        lines.append(f"status: {self.status} ({self.message})")
        return lines
