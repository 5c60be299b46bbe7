"""scipy's SLSQP as a baseline: an ordinary SQP that may step outside (23) while it converges.

With ``gradients="fd"`` scipy approximates every gradient by forward differences (the baseline of
the benchmark); with ``"analytic"`` it is given ours. A problem evaluated outside its domain is
evaluated on the clamped extension and the evaluation is counted (``out_of_domain``). Points are
cached so that the differences of f, c and h at one perturbed point cost one evaluation.
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np
from scipy.optimize import Bounds, minimize

from mjtraj.solver.result import SolverResult


def solve_slsqp(
    problem,
    max_iterations: int = 500,
    tolerance: float = 1e-9,
    gradients: str = "fd",
    x0: np.ndarray | None = None,
    time_limit: float | None = None,
) -> SolverResult:
    """Minimize f subject to c ≤ 0, h = 0 and the domain d ≤ 0 with SLSQP, in scaled variables."""
    start = time.perf_counter()
    scale = np.asarray(problem.scale(), dtype=float)
    x0 = problem.initial_guess() if x0 is None else x0
    cache: OrderedDict[bytes, object] = OrderedDict()
    room = 2 * x0.size + 8
    analytic = gradients == "analytic"

    def evaluation(y):
        key = y.tobytes()
        if key not in cache:
            cache[key] = problem.evaluate(y * scale, jacobian=analytic)
            if len(cache) > room:
                cache.popitem(last=False)
        return cache[key]

    def domain(y):
        return problem.domain(y * scale, jacobian=analytic)

    def group(kind, fun, jac):
        return {"type": kind, "fun": fun, **({"jac": jac} if analytic else {})}

    constraints = [group("ineq", lambda y: -evaluation(y).c, lambda y: -evaluation(y).dc * scale)]
    if domain(x0 / scale)[0].size:
        constraints.append(group("ineq", lambda y: -domain(y)[0], lambda y: -domain(y)[1] * scale))
    if evaluation(x0 / scale).h.size:
        constraints.append(group("eq", lambda y: evaluation(y).h, lambda y: evaluation(y).dh * scale))

    timed_out = []

    def stop_on_time(intermediate_result):
        if time_limit is not None and time.perf_counter() - start > time_limit:
            timed_out.append(True)
            raise StopIteration

    res = minimize(
        lambda y: evaluation(y).f,
        x0 / scale,
        method="SLSQP",
        jac=(lambda y: evaluation(y).df * scale) if analytic else None,
        bounds=Bounds(np.asarray(problem.lower) / scale, np.asarray(problem.upper) / scale),
        constraints=constraints,
        options={"maxiter": max_iterations, "ftol": tolerance},
        callback=stop_on_time,
    )
    seconds = time.perf_counter() - start
    final = problem.evaluate(res.x * scale, jacobian=False)
    d = problem.domain(res.x * scale, jacobian=False)[0]
    violation = max(np.max(final.c, initial=0.0), np.max(np.abs(final.h), initial=0.0), np.max(d, initial=0.0), 0.0)
    if timed_out:
        status, message = "time_limit", f"stopped after {time_limit} s"
    elif res.success:
        status, message = "converged", str(res.message)
    else:
        status = "iteration_limit" if res.status == 9 else "line_search_failed"
        message = str(res.message)
    c = problem.counters
    return SolverResult(
        x=res.x * scale,
        status=status,
        message=message,
        solver=f"slsqp-{gradients}",
        iterations=int(res.nit),
        evaluations=c.evaluations,
        domain_evaluations=c.domain_evaluations,
        out_of_domain=c.out_of_domain,
        seconds=seconds,
        objective=float(final.f),
        violation=float(violation),
    )
