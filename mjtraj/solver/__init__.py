"""Solvers chosen by name: ``"sqp"`` (ours: mjtraj.solver.feasible or .infeasible, picked by
solve_sqp) or ``"slsqp"``."""

from __future__ import annotations

from functools import cache

from threadpoolctl import ThreadpoolController

from mjtraj.errors import SolverError
from mjtraj.formulation.workers import parallel
from mjtraj.solver.result import STATUSES, Iteration, SolverResult
from mjtraj.solver.slsqp import solve_slsqp
from mjtraj.solver.sqp import SQPOptions, solve_sqp

SOLVERS = ("sqp", "slsqp")


@cache
def _blas() -> ThreadpoolController:
    """The BLAS libraries loaded (numpy's, scipy's), found once: a search costs 1.5 ms, a limit 0.04 ms."""
    return ThreadpoolController()


def solve(problem, solver: str = "sqp", options: SQPOptions | None = None, **kwargs) -> SolverResult:
    """Solve a formulation with the named solver (``slsqp`` takes ``gradients="fd"|"analytic"``;
    ``sqp`` takes ``hessian``, a B to start from: a previous result's, for a re-solve)."""
    if solver == "sqp":
        # one BLAS thread: the step QPs' matrices (100-500 wide) are too small for two to gain,
        # and two cost 6x on the active-set solves (1.8x on the humanoid walk)
        # (and the processes that work for it, forked inside this limit, inherit it)
        options = options or SQPOptions()
        with _blas().limit(limits=1, user_api="blas"), parallel(problem, options.workers):
            return solve_sqp(problem, options, kwargs.get("x0"), kwargs.get("hessian"))
    if solver == "slsqp":
        return solve_slsqp(problem, **kwargs)
    raise SolverError(f'solver "{solver}" is unknown; solvers: {", ".join(SOLVERS)}')


__all__ = ["SOLVERS", "STATUSES", "Iteration", "SQPOptions", "SolverResult", "solve", "solve_sqp"]
