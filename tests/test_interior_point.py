"""Step 3's interior point in δ alone: its answers are the QP's optimum (the KKT conditions from its
own multipliers, piqp's answer no better), its normal matrix by groups of rows is the dense one,
it gives None where the QP has no solution or B is not positive definite, and the SQP reaches the
published optima with it."""

import numpy as np
import pytest

from mjtraj.solver import SQPOptions, interior_point, solve
from tests import problems
from tests.test_active_set import N, _objective, _piqp, _qp


def _solve(p):
    return interior_point.solve(p["B"], p["c"], p["G"], p["h"], p["K"], p["a"], p["lo"], p["hi"])


def _assert_kkt(p, got, tol=1e-7):
    """The optimality conditions from the answer's multipliers, to the solver's tolerance: rows and
    box hold, z ≥ 0 and complementary to the rows' slack (to 1e-7, ten times its gap test), each
    term's θ in [0, 1] and complementary to its side (θ e ≈ 0 below the kink, (1 - θ) e ≈ 0 above),
    and Bδ + c + Kᵀθ + Gᵀz is 0 on the free variables, of the box's sign on the bounded."""
    d = got.delta
    G, h, e = p["G"], p["h"], p["a"] + p["K"] @ d
    assert np.all(G @ d <= h + tol) and np.all(d >= p["lo"] - tol) and np.all(d <= p["hi"] + tol)
    assert np.all(got.z_rows >= 0.0) and np.max(got.z_rows * (h - G @ d), initial=0.0) <= 1e-7
    assert np.all((got.z_kinks >= 0.0) & (got.z_kinks <= 1.0))
    assert np.max(np.where(e < 0.0, -got.z_kinks * e, (1.0 - got.z_kinks) * e), initial=0.0) <= 1e-7
    np.testing.assert_allclose(got.s, np.maximum(e, 0.0), atol=1e-12)
    r = p["B"] @ d + p["c"] + p["K"].T @ got.z_kinks + G.T @ got.z_rows
    at_lo, at_hi = d <= p["lo"] + 1e-6, d >= p["hi"] - 1e-6
    free = ~(at_lo | at_hi)
    assert np.max(np.abs(r[free]), initial=0.0) <= 1e-6 * (1.0 + np.max(np.abs(p["c"])))
    assert np.all(r[at_lo] >= -1e-6) and np.all(r[at_hi] <= 1e-6)


def test_it_reaches_the_optimum_that_piqp_reaches():
    """40 random QPs of step 3's form (rows, kink terms, box): each converges to a KKT point whose
    objective is piqp's to 1e-8, δ within piqp's tolerance of piqp's."""
    rng = np.random.default_rng(10)
    for _ in range(40):
        p = _qp(rng)
        got = _solve(p)
        assert got is not None
        _assert_kkt(p, got)
        ref = _piqp(p).x[:N]
        assert _objective(p, got.delta) == pytest.approx(_objective(p, ref), rel=1e-8, abs=1e-8)
        np.testing.assert_allclose(got.delta, ref, atol=1e-4)


def test_the_margins_broken_at_zero_are_met():
    """Rows that δ = 0 breaks (h < 0, as step 3's margins make them): the answer keeps them."""
    rng = np.random.default_rng(11)
    for _ in range(10):
        p = _qp(rng)
        p["h"][:3] = -0.02
        got = _solve(p)
        assert got is not None
        _assert_kkt(p, got)
        assert _objective(p, got.delta) == pytest.approx(_objective(p, _piqp(p).x[:N]), rel=1e-8, abs=1e-8)


def test_a_correction_started_from_the_qp_it_corrects_reaches_its_optimum_sooner():
    """A second-order correction's QP (the rows' h lowered by margins, the active ones' included)
    started from the optimum of the QP it corrects: the same optimum as from the cold start (KKT,
    piqp's objective), within a budget of iterations that the cold start does not meet; a start of
    another QP's sizes is not taken."""
    rng = np.random.default_rng(14)
    sooner = 0
    for _ in range(20):
        p = _qp(rng)
        first = _solve(p)
        assert first is not None and first.interior is not None
        q = dict(p, h=p["h"] - 1e-4 * rng.uniform(0.5, 1.0, p["h"].size))
        args = (q["B"], q["c"], q["G"], q["h"], q["K"], q["a"], q["lo"], q["hi"])
        warm = interior_point.solve(*args, start=first.interior)
        assert warm is not None
        _assert_kkt(q, warm)
        assert _objective(q, warm.delta) == pytest.approx(_objective(q, _piqp(q).x[:N]), rel=1e-8, abs=1e-8)
        budget = 8
        if interior_point.solve(*args, max_iterations=budget) is None:
            assert interior_point.solve(*args, max_iterations=budget, start=first.interior) is not None
            sooner += 1
        other = (first.interior[0][:-1], first.interior[1], first.interior[2])
        cold = interior_point.solve(*args)
        np.testing.assert_array_equal(interior_point.solve(*args, start=other).delta, cold.delta)
    assert sooner >= 15


def test_the_normal_matrix_by_groups_is_the_dense_one():
    """Rows that share their columns in groups (a sample's rows, knots near it), in shuffled order:
    B + Σ w_i a_iᵀa_i summed group by group equals the dense product to rounding."""
    rng = np.random.default_rng(12)
    n, rows = 40, 90
    A = np.zeros((rows, n))
    for i in range(rows):
        first = 4 * rng.integers(0, 8)
        A[i, first : first + 9] = rng.normal(size=9)  # one of 8 windows
        if i % 3 == 0:
            A[i, 30:34] = rng.normal(size=4)  # a second run of columns
    A = A[rng.permutation(rows)]
    B = np.eye(n)
    w = rng.uniform(0.1, 10.0, rows)
    M = np.empty((n, n))
    groups = interior_point._patterns(A[:50], A[50:])  # as G and K: rows 0-49, then 50-89
    assert groups[1].size - 1 <= 16
    interior_point._normal_matrix(M, B, w, *groups)
    np.testing.assert_allclose(M, B + A.T @ (w[:, None] * A), rtol=1e-13, atol=1e-12)


def test_the_products_by_groups_are_the_dense_ones():
    """A x and Aᵀ y by the same groups, with an all-zero row among them, equal the dense products."""
    rng = np.random.default_rng(13)
    n, rows = 40, 60
    A = np.zeros((rows, n))
    for i in range(1, rows):
        first = 4 * rng.integers(0, 8)
        A[i, first : first + 9] = rng.normal(size=9)
    A = A[rng.permutation(rows)]
    groups = interior_point._patterns(A[:25], A[25:])
    x, y = rng.normal(size=n), rng.normal(size=rows)
    Ax, Aty = np.full(rows, np.nan), np.full(n, np.nan)
    interior_point._times(Ax, x, *groups)
    interior_point._times_transposed(Aty, y, *groups)
    np.testing.assert_allclose(Ax, A @ x, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(Aty, A.T @ y, rtol=1e-13, atol=1e-13)


def test_the_groups_are_the_rows_distinct_columns_in_order_of_first_rows():
    """[G; K]'s rows grouped by their nonzero columns as a dictionary of each row's pattern groups
    them: the groups in the order of their first rows, each group's rows in order, its columns and
    the block A[rows, cols] and its transpose; an all-zero row and a one-column row among them."""
    rng = np.random.default_rng(14)
    n, rows = 30, 200
    A = np.zeros((rows, n))
    for i in range(rows):
        first = 3 * rng.integers(0, 9)
        A[i, first : first + rng.integers(1, 5)] = rng.normal()  # windows of 1-4 columns from 9 starts
    A[7] = 0.0
    A[11, :] = 0.0
    A[11, 29] = -0.5
    index: dict[bytes, list[int]] = {}
    for i, key in enumerate(A != 0.0):
        index.setdefault(key.tobytes(), []).append(i)
    order, rows_at, cols, cols_at, blocks, blocks_t, blocks_at = interior_point._patterns(A[:120], A[120:])
    assert rows_at.size - 1 == len(index)
    for g, members in enumerate(index.values()):
        assert order[rows_at[g] : rows_at[g + 1]].tolist() == members
        c = np.flatnonzero(A[members[0]])
        assert cols[cols_at[g] : cols_at[g + 1]].tolist() == c.tolist()
        block = A[members][:, c]
        assert np.array_equal(blocks[blocks_at[g] : blocks_at[g + 1]], block.ravel())
        assert np.array_equal(blocks_t[blocks_at[g] : blocks_at[g + 1]], block.T.ravel())


def test_an_inconsistent_qp_gives_none():
    """G δ ≤ -1 and -G δ ≤ -1 for one row: no δ holds both; the caller then goes to piqp."""
    rng = np.random.default_rng(13)
    p = _qp(rng)
    p["G"] = np.vstack([p["G"][:1], -p["G"][:1]])
    p["h"] = np.array([-1.0, -1.0])
    assert _solve(p) is None


def test_an_indefinite_b_gives_none():
    rng = np.random.default_rng(14)
    p = _qp(rng)
    p["B"] = p["B"] - 2.0 * np.max(np.linalg.eigvalsh(p["B"])) * np.eye(N)
    assert _solve(p) is None


def test_a_box_alone_gives_the_clipped_minimizer():
    """No rows, no terms, B diagonal: δ = clip(-c / diag B, lo, hi)."""
    rng = np.random.default_rng(15)
    b, c = rng.uniform(0.5, 2.0, N), rng.normal(size=N)
    lo, hi = np.full(N, -0.3), np.full(N, 0.3)
    got = interior_point.solve(np.diag(b), c, np.zeros((0, N)), np.zeros(0), np.zeros((0, N)), np.zeros(0), lo, hi)
    assert got is not None
    # δ within gap / z of a bound with a small multiplier z
    np.testing.assert_allclose(got.delta, np.clip(-c / b, lo, hi), atol=1e-5)
    assert got.z_rows.size == 0 and got.z_kinks.size == 0


@pytest.mark.parametrize("make", (problems.kinked, *problems.FEASIBLE), ids=lambda f: f.__name__)
def test_the_sqp_reaches_the_published_optimum_with_it(make, monkeypatch):
    """The interior point's size threshold at 0: it takes every step QP without the active-set
    method, those the method leaves with it; f* to 1e-8 (x to the published solver test's 2e-4)."""
    monkeypatch.setattr(interior_point, "MIN_SIZE", 0)
    solved = []
    original = interior_point.solve
    monkeypatch.setattr(interior_point, "solve", lambda *a, **k: solved.append(original(*a, **k)) or solved[-1])
    prob = make()
    for active_set in (True, False):
        solved.clear()
        result = solve(make(), "sqp", SQPOptions(mode="feasible", active_set=active_set))
        assert result.status == "converged", (active_set, result.log_lines()[-3:])
        assert result.objective == pytest.approx(prob.f_star, rel=1e-8, abs=1e-8), active_set
        np.testing.assert_allclose(result.x, prob.x_star, atol=2e-4)
        assert any(s is not None for s in solved), "no step by the interior point"
