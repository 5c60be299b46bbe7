"""Step 3's active-set QP: its answers are the QP's optimum (KKT, and piqp's answer no better), it
settles from the last QP's active set, and the SQP reaches the same optimum with it as without."""

import numpy as np
import pytest

from mjtraj.solver import SQPOptions, solve
from mjtraj.solver.active_set import ActiveSetQP, _primal
from mjtraj.solver.feasible import FeasibleSQP
from mjtraj.solver.qp import solve_qp
from tests import problems

N, ROWS, KINKS = 30, 20, 25


def _qp(rng, c_shift=0.0, a_shift=0.0):
    """A random convex QP of step 3's form: B ≻ 0, rows G δ ≤ h (δ = 0 inside), kink terms, box."""
    A = rng.normal(size=(N, N))
    B = A @ A.T / N + 0.1 * np.eye(N)
    return {
        "B": B,
        "c": rng.normal(size=N),
        "G": rng.normal(size=(ROWS, N)),
        "h": rng.uniform(0.05, 1.0, ROWS),
        "K": rng.normal(size=(KINKS, N)),
        "a": 0.5 * rng.normal(size=KINKS),
        "lo": np.full(N, -0.3),
        "hi": np.full(N, 0.3),
    }


def _objective(p, d):
    return 0.5 * d @ p["B"] @ d + p["c"] @ d + np.maximum(p["a"] + p["K"] @ d, 0.0).sum()


def _piqp(p):
    """The same QP over (δ, s) as the SQP hands it to piqp."""
    P, q, G, h, lo, hi = FeasibleSQP._piqp_form(p["B"], p["c"], p["G"], p["h"], p["lo"], p["hi"], p["K"], p["a"])
    sol = solve_qp(P, q, G, h, lb=lo, ub=hi)
    assert sol.found
    return sol


def _solve(qp: ActiveSetQP, p):
    return qp.solve(p["B"], p["c"], p["G"], p["h"], np.arange(ROWS), p["K"], p["a"], np.arange(KINKS), p["lo"], p["hi"])


def _adopt(qp: ActiveSetQP, p, sol):
    x = sol.x[:N]
    qp.adopt(x, p["a"] + p["K"] @ x, sol.z[:ROWS], sol.z[ROWS:], np.arange(ROWS), np.arange(KINKS), p["lo"], p["hi"])


def _assert_kkt(p, got, tol=1e-8):
    """The optimality conditions from the answer's own multipliers: rows and box hold, z ≥ 0 only on
    active rows, each term's multiplier is its side's slope (1 above 0, 0 below, in [0, 1] at 0),
    and Bδ + c + Kᵀz_k + Gᵀz_r is 0 on the free variables, of the box's sign on the bounded."""
    d = got.delta
    G, h, e = p["G"], p["h"], p["a"] + p["K"] @ d
    assert np.all(G @ d <= h + tol) and np.all(d >= p["lo"] - tol) and np.all(d <= p["hi"] + tol)
    assert np.all(got.z_rows >= 0.0) and np.all(got.z_rows[G @ d < h - 1e-6] == 0.0)
    np.testing.assert_array_equal(got.z_kinks[e > 1e-6], 1.0)
    np.testing.assert_array_equal(got.z_kinks[e < -1e-6], 0.0)
    np.testing.assert_allclose(got.s, np.maximum(e, 0.0), atol=tol)
    r = p["B"] @ d + p["c"] + p["K"].T @ got.z_kinks + G.T @ got.z_rows
    at_lo, at_hi = d <= p["lo"] + 1e-9, d >= p["hi"] - 1e-9
    free = ~(at_lo | at_hi)
    assert np.max(np.abs(r[free])) <= 1e-7 * (1.0 + np.max(np.abs(p["c"])))
    assert np.all(r[at_lo] >= -1e-7) and np.all(r[at_hi] <= 1e-7)


def test_warm_started_solves_settle_on_the_optimum():
    """40 random QPs, each solved by piqp, whose active set starts the solve of the QP perturbed
    (c and the terms' values by 2 %): at least 36 settle, each on a KKT point that no piqp answer
    beats, δ within piqp's tolerance of piqp's."""
    rng = np.random.default_rng(0)
    settled = 0
    for _ in range(40):
        p = _qp(rng)
        qp = ActiveSetQP(min_size=0)
        _adopt(qp, p, _piqp(p))
        p["c"] = p["c"] + 0.02 * rng.normal(size=N)
        p["a"] = p["a"] + 0.02 * rng.normal(size=KINKS)
        got = _solve(qp, p)
        if got is None:
            continue
        settled += 1
        _assert_kkt(p, got)
        ref = _piqp(p)
        assert _objective(p, got.delta) <= _objective(p, ref.x[:N]) + 1e-9
        np.testing.assert_allclose(got.delta, ref.x[:N], atol=1e-4)
    assert settled >= 36


def test_a_settled_set_starts_the_next_solve():
    """After a solve settles, the same QP again settles in its first round (the memory holds its set)."""
    rng = np.random.default_rng(1)
    p = _qp(rng)
    qp = ActiveSetQP(min_size=0)
    _adopt(qp, p, _piqp(p))
    first = _solve(qp, p)
    assert first is not None
    qp.rounds = 1
    again = _solve(qp, p)
    assert again is not None
    np.testing.assert_allclose(again.delta, first.delta, atol=1e-12)


def test_dependent_rows_give_the_optimum_or_nothing():
    """Every row of G twice (a degenerate vertex): the working set keeps an independent subset; an
    answer, where it settles, is the optimum."""
    rng = np.random.default_rng(2)
    answers = 0
    for _ in range(10):
        p = _qp(rng)
        twice = dict(p, G=np.vstack([p["G"], p["G"]]), h=np.concatenate([p["h"], p["h"]]))
        ref = _piqp(twice)
        qp = ActiveSetQP(min_size=0)
        x = ref.x[:N]
        keys = np.arange(2 * ROWS)
        qp.adopt(x, p["a"] + p["K"] @ x, ref.z[: 2 * ROWS], ref.z[2 * ROWS :], keys, np.arange(KINKS), p["lo"], p["hi"])
        got = qp.solve(p["B"], p["c"], twice["G"], twice["h"], keys, p["K"], p["a"], np.arange(KINKS), p["lo"], p["hi"])
        if got is not None:
            answers += 1
            _assert_kkt(twice, got)
            assert _objective(p, got.delta) <= _objective(p, x) + 1e-9
    assert answers >= 8


def test_a_working_set_larger_than_the_variables_is_reduced_once_only(monkeypatch):
    """A working set of more members than variables (every row and kink term held, 45 on 30
    variables: a degenerate vertex) is cut to an independent subset once per solve; where the
    rounds grow past the variables again they stop (from this start, the rounds before that rule
    went on for 5-16 factorizations, half of them past 30, and none settled). An answer is the
    optimum. (That one cut still settles a vertex given twice: the test of dependent rows.)"""
    from mjtraj.solver import active_set

    rng = np.random.default_rng(4)
    sizes = []
    real = active_set._cholesky
    monkeypatch.setattr(active_set, "_cholesky", lambda S: sizes.append(S.shape[0]) or real(S))
    for _ in range(10):
        p = _qp(rng)
        qp = ActiveSetQP(min_size=0)
        qp._remember(np.arange(ROWS), np.arange(KINKS), np.zeros(KINKS, dtype=int), np.zeros(N, dtype=int))
        sizes.clear()
        got = _solve(qp, p)
        assert sizes[0] == ROWS + KINKS and sum(size > N for size in sizes) == 1, sizes
        if got is not None:
            _assert_kkt(p, got)
            assert _objective(p, got.delta) <= _objective(p, _piqp(p).x[:N]) + 1e-9


def test_an_indefinite_b_is_left_to_piqp():
    rng = np.random.default_rng(3)
    p = _qp(rng)
    p["B"] = p["B"] - 2.0 * np.max(np.linalg.eigvalsh(p["B"])) * np.eye(N)
    assert _solve(ActiveSetQP(min_size=0), p) is None


@pytest.mark.parametrize("make", (problems.kinked, *problems.FEASIBLE), ids=lambda f: f.__name__)
def test_the_sqp_reaches_the_published_optimum_with_and_without_it(make):
    """The kinked problem (six kinks at the optimum) and HS35, HS76, Rosenbrock on a disk in the
    feasible mode: f* to 1e-8 either way (x to the published solver test's 2e-4)."""
    prob = make()
    for active_set in (True, False):
        result = solve(make(), "sqp", SQPOptions(mode="feasible", active_set=active_set))
        assert result.status == "converged", (active_set, result.log_lines()[-3:])
        assert result.objective == pytest.approx(prob.f_star, rel=1e-8, abs=1e-8), active_set
        np.testing.assert_allclose(result.x, prob.x_star, atol=2e-4)


def test_a_qp_below_its_size_is_left_to_piqp_untried():
    rng = np.random.default_rng(4)
    p = _qp(rng)
    qp = ActiveSetQP(min_size=N + 1)
    _adopt(qp, p, _piqp(p))
    assert _solve(qp, p) is None and qp.skipped == 1 and qp.settled == qp.unsettled == 0
    qp.min_size = N
    assert _solve(qp, p) is not None and qp.settled == 1


def test_below_its_worth_it_is_tried_every_probe_th_time():
    """Settling rarely of late (rate 0.1), it is tried every 16th time under the interior point's
    gate (worth 0.5), each settled try raising the rate by a fifth of what it lacks; at the rate
    that leaves (0.42), every time under piqp's (worth 0.25)."""
    rng = np.random.default_rng(4)
    p = _qp(rng)
    left = 0.1 * 0.8**2 + 0.2 * 0.8 + 0.2  # the rate after two settled tries from 0.1
    for worth, probe, rate, expected in ((0.5, 16, 0.1, [15, 31]), (0.25, 4, left, list(range(32)))):
        qp = ActiveSetQP(min_size=0, worth=worth, probe=probe)
        _adopt(qp, p, _piqp(p))
        qp._gate.rate = rate
        tried = [_solve(qp, p) is not None for _ in range(32)]
        assert np.flatnonzero(tried).tolist() == expected and qp.skipped == 32 - len(expected)
        if worth == 0.5:
            assert qp._gate.rate == pytest.approx(left)


def _primal_kkt(p):
    """The primal method from δ = 0 on p, its working set checked (one round from it, no changes)."""
    L = np.linalg.cholesky(p["B"])
    Li = np.linalg.inv(L)
    problem = (Li, p["c"], p["G"], p["h"], p["K"], p["a"], p["lo"], p["hi"])
    start = _primal(p["B"], *problem)
    if start is None:
        return None
    qp = ActiveSetQP(min_size=0)
    found, _ = qp._rounds(problem, *start, 1)
    assert found is not None, "the primal method's working set fails the KKT test"
    return qp._settle(*found[:8], np.arange(p["G"].shape[0]), np.arange(p["a"].size), found[8])


def test_the_primal_method_ends_on_the_optimum():
    """From δ = 0, where the rows hold and where some are broken (margins: they start as penalties),
    with a wide box: every QP ends on a KKT point no worse than piqp's."""
    rng = np.random.default_rng(5)
    for trial in range(20):
        p = _qp(rng)
        p["lo"], p["hi"] = np.full(N, -3.0), np.full(N, 3.0)
        if trial % 2:
            p["h"] = p["h"] - 0.3
        ref = _piqp(p)
        got = _primal_kkt(p)
        assert got is not None, trial
        _assert_kkt(p, got)
        assert _objective(p, got.delta) <= _objective(p, ref.x[:N]) + 1e-9
        np.testing.assert_allclose(got.delta, ref.x[:N], atol=1e-4)


def test_the_primal_method_takes_a_row_four_times():
    """A row broken at δ = 0, four times over (a sole's corners under one margin), active at the
    optimum: held once, the others tie; the optimum is piqp's."""
    rng = np.random.default_rng(6)
    p = _qp(rng)
    p["lo"], p["hi"] = np.full(N, -3.0), np.full(N, 3.0)
    x0 = _piqp(p).x[:N]
    row = x0 / np.linalg.norm(x0)  # broken at the optimum without it (g·x0 > 0 > h), and at δ = 0
    p["G"] = np.vstack([p["G"], np.tile(row, (4, 1))])
    p["h"] = np.concatenate([p["h"], np.full(4, -0.2)])
    keys = np.arange(p["G"].shape[0])
    ref = _piqp(dict(p))
    assert np.allclose(p["G"][-4:] @ ref.x[:N], -0.2, atol=1e-6)  # the row is active at the optimum
    L = np.linalg.cholesky(p["B"])
    problem = (np.linalg.inv(L), p["c"], p["G"], p["h"], p["K"], p["a"], p["lo"], p["hi"])
    start = _primal(p["B"], *problem)
    assert start is not None and start[0][-4:].sum() == 1
    qp = ActiveSetQP(min_size=0)
    found, _ = qp._rounds(problem, *start, 1)
    assert found is not None
    got = qp._settle(*found[:8], keys, np.arange(KINKS), found[8])
    assert _objective(p, got.delta) <= _objective(p, ref.x[:N]) + 1e-9


def test_the_primal_method_finds_no_step_where_there_is_none():
    """Rows that no step in the box satisfies (δ_0 ≤ -1 in a box of ±0.3): None, as piqp finds none."""
    rng = np.random.default_rng(7)
    p = _qp(rng)
    row = np.zeros(N)
    row[0] = 1.0
    p["G"], p["h"] = np.vstack([p["G"], row]), np.append(p["h"], -1.0)
    assert not solve_qp(
        *FeasibleSQP._piqp_form(p["B"], p["c"], p["G"], p["h"], p["lo"], p["hi"], p["K"], p["a"])[:4],
        lb=np.concatenate([p["lo"], np.zeros(KINKS)]),
        ub=np.concatenate([p["hi"], np.full(KINKS, np.inf)]),
    ).found
    L = np.linalg.cholesky(p["B"])
    assert _primal(p["B"], np.linalg.inv(L), p["c"], p["G"], p["h"], p["K"], p["a"], p["lo"], p["hi"]) is None
