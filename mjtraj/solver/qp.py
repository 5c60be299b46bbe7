"""QP subproblems of the SQP, solved by a backend chosen by name through qpsolvers (piqp default)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import qpsolvers

from mjtraj.errors import SolverError


@dataclass(frozen=True)
class QPSolution:
    """Primal step and multipliers (inequality z ≥ 0, equality y) of one QP, or found = False."""

    found: bool
    x: np.ndarray | None = None
    z: np.ndarray | None = None
    y: np.ndarray | None = None


def check_backend(name: str) -> None:
    if name not in qpsolvers.available_solvers:
        raise SolverError(f'QP solver "{name}" is not installed; available: {", ".join(qpsolvers.available_solvers)}')


def solve_qp(P, q, G=None, h=None, A=None, b=None, lb=None, ub=None, backend: str = "piqp", **settings) -> QPSolution:
    """min ½ xᵀPx + qᵀx  s.t.  Gx ≤ h, Ax = b, lb ≤ x ≤ ub (``settings`` go to the backend)."""
    if G is not None and G.shape[0] == 0:
        G = h = None
    if A is not None and A.shape[0] == 0:
        A = b = None
    problem = qpsolvers.Problem(P, q, G, h, A, b, lb, ub)
    try:
        sol = qpsolvers.solve_problem(problem, solver=backend, **settings)
    except qpsolvers.SolverError as exc:  # wrap, do not leak the backend's exception
        raise SolverError(f"QP backend {backend} failed: {exc}") from None
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return QPSolution(False)
    z = sol.z if sol.z is not None else np.zeros(0)
    y = sol.y if sol.y is not None else np.zeros(0)
    return QPSolution(True, sol.x, np.maximum(z, 0.0), y)


class DenseQP:
    """piqp's dense solver called directly, without the qpsolvers wrapper: for the many small QPs
    of the contact model (two per sample), it saves about 35 µs of the 60 µs a solve costs. Same
    problem form and multiplier signs as ``solve_qp`` (z ≥ 0 for G x ≤ h, y for A x = b).

    Every solve sets piqp up afresh (5 µs): after an ``update`` piqp's answer can depend, in its
    last bits, on the problems it solved before, and a solution must depend on its problem alone
    (the processes of mjtraj.formulation.workers then give the same numbers as one).
    """

    def __init__(self, **settings):
        self.settings = settings
        self._h_l = None

    def solve(self, P, q, G, h, A, b, lb=None, ub=None) -> QPSolution:
        import piqp

        P, G, A = (np.asfortranarray(M, dtype=float) for M in (P, G, A))
        if self._h_l is None or self._h_l.shape != h.shape:
            self._h_l = np.full(h.shape, -np.inf)
        solver = piqp.DenseSolver()
        for key, value in self.settings.items():
            setattr(solver.settings, key, value)
        solver.setup(P, q, A, b, G, self._h_l, h, lb, ub)
        status = solver.solve()
        if status != piqp.PIQP_SOLVED:
            return QPSolution(False)
        r = solver.result
        return QPSolution(True, np.array(r.x), np.maximum(np.array(r.z_u) - np.array(r.z_l), 0.0), np.array(r.y))
