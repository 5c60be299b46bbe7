"""The dual active-set method of Goldfarb and Idnani for the contact model's small QPs: its active
set, through the KKT system on it, is the optimum (no worse than piqp's, the KKT conditions hold),
an infeasible QP is reported as such, and a degenerate vertex (more rows through the optimum than
unknowns, as a margin LP's pyramid facets tie) is still solved."""

import numpy as np
import pytest

from mjtraj.contact import _on_dual_active_set
from mjtraj.solver.dual_active_set import dual_active_set
from mjtraj.solver.qp import solve_qp


def _random_qps(rng, count, n=12, ne=3, m=60):
    """Strictly convex QPs with equalities and rows, feasible by construction (a point x0 keeps
    the equalities and every row with a random slack, some zero)."""
    M = rng.standard_normal((count, n, n))
    P = M @ M.transpose(0, 2, 1) + 0.1 * np.eye(n)
    q = rng.standard_normal((count, n))
    A, G = rng.standard_normal((count, ne, n)), rng.standard_normal((count, m, n))
    x0 = 0.3 * rng.standard_normal((count, n))
    slack = rng.random((count, m)) * (rng.random((count, m)) > 0.2)
    return P, q, A, np.einsum("kij,kj->ki", A, x0), G, np.einsum("kij,kj->ki", G, x0) + slack


def _kkt(P, q, A, b, G, h, sol, tol=1e-9):
    x, y, z = sol.x, sol.y, sol.z
    assert np.abs(A @ x - b).max(initial=0.0) <= tol and (G @ x - h).max() <= tol
    assert z.min() >= 0.0 and np.abs(z * (G @ x - h)).max() <= tol
    np.testing.assert_allclose(P @ x + q + A.T @ y + G.T @ z, 0.0, atol=tol * (1 + np.abs(q).max()))


def test_random_qps_reach_the_optimum_that_piqp_reaches(rng):
    """200 random QPs: every one solved, the KKT conditions hold to 1e-9, the objective no worse
    than piqp's at 1e-10 (to 1e-9 relative: piqp's rows hold to its tolerance only), x within
    piqp's tolerance of piqp's."""
    P, q, A, b, G, h = _random_qps(rng, 200)
    solutions, infeasible = _on_dual_active_set(P, q, A, b, G, h)
    assert not infeasible.any()
    for k, sol in enumerate(solutions):
        assert sol is not None, f"problem {k}"
        _kkt(P[k], q[k], A[k], b[k], G[k], h[k], sol)
        ref = solve_qp(P[k], q[k], G[k], h[k], A[k], b[k], eps_abs=1e-10, eps_rel=1e-10)

        def objective(x, k=k):
            return 0.5 * x @ P[k] @ x + q[k] @ x

        assert objective(sol.x) <= objective(ref.x) + 1e-9 * (1 + abs(objective(ref.x)))
        np.testing.assert_allclose(sol.x, ref.x, atol=1e-5)


def test_an_infeasible_qp_is_reported_and_not_solved():
    """x₀ ≤ -1 and x₀ ≥ 1: status 1 (infeasible), and no solution."""
    P, q = np.eye(2)[None], np.zeros((1, 2))
    A, b = np.zeros((1, 0, 2)), np.zeros((1, 0))
    G, h = np.array([[[1.0, 0.0], [-1.0, 0.0]]]), np.array([[-1.0, -1.0]])
    status, _, counts = dual_active_set(P, q, A, b, G, h, 100)
    assert status[0] == 1 and counts[0] == -1
    solutions, infeasible = _on_dual_active_set(P, q, A, b, G, h)
    assert solutions == [None] and infeasible.tolist() == [True]


def test_a_degenerate_vertex_is_solved():
    """min ½‖x‖² + 10 x₂ s.t. four facets |x₀|, |x₁| ≤ x₂ - 1 (a pyramid's apex at (0, 0, 1), all
    four active there, three independent) and x₂ ≥ 1: the apex, with the multipliers summing to
    the 11 the objective pushes with (its z's split is not unique)."""
    P, q = np.eye(3)[None], np.array([[0.0, 0.0, 10.0]])
    A, b = np.zeros((1, 0, 3)), np.zeros((1, 0))
    G = np.array([[[1.0, 0.0, -1.0], [-1.0, 0.0, -1.0], [0.0, 1.0, -1.0], [0.0, -1.0, -1.0], [0.0, 0.0, -1.0]]])
    h = np.array([[-1.0, -1.0, -1.0, -1.0, -1.0]])
    (sol,), _ = _on_dual_active_set(P, q, A, b, G, h)
    assert sol is not None
    np.testing.assert_allclose(sol.x, [0.0, 0.0, 1.0], atol=1e-12)
    assert np.sum(sol.z) == pytest.approx(11.0)
    _kkt(P[0], q[0], A[0], b[0], G[0], h[0], sol)


def test_more_equalities_than_unknowns_are_degenerate_not_solved():
    """Three equalities on two unknowns: status 2 (dependent), no solution, nothing written out of
    bounds (numba does not check them)."""
    P, q = np.eye(2)[None], np.zeros((1, 2))
    A, b = np.array([[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]]), np.array([[1.0, 1.0, 2.0]])
    G, h = np.zeros((1, 0, 2)), np.zeros((1, 0))
    status, _, counts = dual_active_set(P, q, A, b, G, h, 100)
    assert status[0] == 2 and counts[0] == -1
