"""scipy's SLSQP as a baseline: an ordinary SQP that may step outside (23) while it converges.

With ``gradients="fd"`` scipy approximates every gradient by forward differences (the baseline of
the benchmark); with ``"analytic"`` it is given ours. A problem evaluated outside its domain is
evaluated on the clamped extension and the evaluation is counted (``out_of_domain``).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import Bounds, minimize

from mjtraj.solver.result import SolverResult


def solve_slsqp(problem, max_iterations: int = 500, tolerance: float = 1e-9, gradients: str = "fd",
                x0: np.ndarray | None = None) -> SolverResult:
    """Minimize f subject to c ≤ 0, h = 0 and the domain d ≤ 0 with SLSQP, in scaled variables."""
    start = time.perf_counter()
    scale = np.asarray(problem.scale(), dtype=float)
    x0 = problem.initial_guess() if x0 is None else x0
    cache: dict[bytes, object] = {}

    def evaluation(y):
        key = y.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = problem.evaluate(y * scale)
        return cache[key]

    def domain(y):
        return problem.domain(y * scale, jacobian=gradients == "analytic")

    analytic = gradients == "analytic"
    constraints = [
        {"type": "ineq", "fun": lambda y: -evaluation(y).c, **({"jac": lambda y: -evaluation(y).dc * scale} if analytic else {})},
        {"type": "ineq", "fun": lambda y: -domain(y)[0], **({"jac": lambda y: -domain(y)[1] * scale} if analytic else {})},
    ]
    if evaluation(x0 / scale).h.size:
        constraints.append({"type": "eq", "fun": lambda y: evaluation(y).h,
                            **({"jac": lambda y: evaluation(y).dh * scale} if analytic else {})})
    if not domain(x0 / scale)[0].size:
        constraints.pop(1)
    res = minimize(
        lambda y: evaluation(y).f, x0 / scale, method="SLSQP",
        jac=(lambda y: evaluation(y).df * scale) if analytic else None,
        bounds=Bounds(np.asarray(problem.lower) / scale, np.asarray(problem.upper) / scale),
        constraints=constraints, options={"maxiter": max_iterations, "ftol": tolerance},
    )
    final = problem.evaluate(res.x * scale)
    d = problem.domain(res.x * scale, jacobian=False)[0]
    violation = max(np.max(final.c, initial=0.0), np.max(np.abs(final.h), initial=0.0), np.max(d, initial=0.0), 0.0)
    status = "converged" if res.success else ("iteration_limit" if res.status == 9 else "line_search_failed")
    c = problem.counters
    return SolverResult(
        x=res.x * scale, status=status, message=str(res.message), solver=f"slsqp-{gradients}",
        iterations=int(res.nit), evaluations=c.evaluations, domain_evaluations=c.domain_evaluations,
        out_of_domain=c.out_of_domain, seconds=time.perf_counter() - start, objective=float(final.f),
        violation=float(violation),
    )
