"""The SQP on problems with published optima, its feasibility guarantees, and the baseline."""

import numpy as np
import pytest

from mjtraj.errors import SolverError
from mjtraj.formulation import ReducedFormulation
from mjtraj.solver import SQPOptions, solve
from mjtraj.solver.feasible import _feasible_fraction
from tests import problems


@pytest.mark.parametrize("make", problems.FEASIBLE + (problems.hs071,), ids=lambda f: f.__name__)
def test_reaches_the_published_optimum(make):
    """HS35, HS76, HS21 (infeasible start), Rosenbrock on a disk, HS71 (equalities): f* to 1e-6."""
    prob = make()
    result = solve(prob, "sqp")
    assert result.status == "converged", result.log_lines()[-3:]
    assert result.objective == pytest.approx(prob.f_star, rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(result.x, prob.x_star, atol=2e-4)


@pytest.mark.parametrize("make", problems.FEASIBLE, ids=lambda f: f.__name__)
def test_feasible_mode_never_accepts_an_infeasible_iterate(make):
    """After steps 1 and 2, every accepted iterate satisfies every inequality (step 3 keeps them),
    up to the solver's inequality tolerance (1e-10)."""
    prob = make()
    options = SQPOptions(mode="feasible")
    tol = options.inequality_tolerance
    result = solve(prob, "sqp", options)
    step3 = [x for x, it in zip(result.accepted, result.history, strict=True) if it.step == 3]
    assert step3, "no step-3 iterations"
    for x in step3:
        e = prob.evaluate(x)
        assert np.max(e.c, initial=-1) <= tol
        assert np.max(prob.domain(x)[0], initial=-1) <= tol
    kept = [x for x, it in zip(result.accepted, result.history, strict=True) if it.step == 2]
    for x in kept:
        assert np.max(prob.domain(x)[0], initial=-1) <= tol, "step 2 must keep the domain"


def test_domain_restored_before_any_evaluation():
    """Rosenbrock started outside its domain: step 1 uses the domain only; zero evaluations outside."""
    prob = problems.rosenbrock_disk(x0=(2.0, 2.0))
    result = solve(prob, "sqp")
    assert result.converged and result.out_of_domain == 0
    assert 1 in result.step_ends and result.history[0].step == 1
    for x in prob.visited:
        assert x @ x <= 3.0


def test_the_kinks_of_the_criterion_are_modelled_in_the_qp():
    """A criterion whose optimum sits on six kinks at once: with the kinks in the QP (the composite
    step) the SQP lands on every one of them in a few iterations; seeing only f and ∇f (a jump in
    ∇f at each kink) it does not converge in ten times as many."""
    prob = problems.kinked()
    result = solve(prob, "sqp")
    assert result.status == "converged", result.log_lines()[-3:]
    assert result.objective == pytest.approx(prob.f_star, rel=1e-9)
    np.testing.assert_allclose(result.x, prob.x_star, atol=1e-8)
    assert result.iterations <= 10
    blind = solve(problems.kinked(), "sqp", SQPOptions(kinks=False, max_iterations=10 * result.iterations))
    assert blind.status != "converged" or blind.iterations > 2 * result.iterations


def test_the_interior_point_takes_what_the_active_set_leaves_from_100_parameters():
    """From 100 parameters (where enabled) the interior point takes every QP the active set leaves,
    below it never; a kinked problem of 150 parameters whose active set settles nothing is solved
    by it to its optimum, piqp taking none of its QPs."""
    import mjtraj.solver.feasible as feasible
    from mjtraj.solver import interior_point
    from mjtraj.solver.active_set import ActiveSetQP
    from mjtraj.solver.feasible import FeasibleSQP

    assert interior_point.MIN_SIZE == 100
    for n, takes in ((99, False), (100, True), (150, True)):
        assert FeasibleSQP(problems.kinked(n), SQPOptions()).uses_interior_point is takes, n
        assert FeasibleSQP(problems.kinked(n), SQPOptions(interior_point=False)).uses_interior_point is False

    calls, piqp = [], []
    solve_ip, solve_as = interior_point.solve, ActiveSetQP.solve

    def counted(*args, **kwargs):
        calls.append(1)
        return solve_ip(*args, **kwargs)

    solve_qp = feasible.solve_qp

    def counted_piqp(*args, **kwargs):
        piqp.append(1)
        return solve_qp(*args, **kwargs)

    interior_point.solve, ActiveSetQP.solve = counted, lambda self, *args: self._fail()
    feasible.solve_qp = counted_piqp
    try:
        prob = problems.kinked(150)
        result = solve(prob, "sqp")
    finally:
        interior_point.solve, ActiveSetQP.solve, feasible.solve_qp = solve_ip, solve_as, solve_qp
    assert result.status == "converged", result.log_lines()[-3:]
    assert result.objective == pytest.approx(prob.f_star, rel=1e-8)
    assert calls and not piqp, (len(calls), len(piqp))


def test_iteration_limit_is_reported():
    result = solve(problems.hs076(), "sqp", SQPOptions(max_iterations=1))
    assert result.status == "iteration_limit" and result.iterations == 1


def test_unknown_solver_names_the_choices():
    with pytest.raises(SolverError, match="solvers: sqp, slsqp"):
        solve(problems.hs035(), "knitro")


def test_reduced_arm_from_a_guess_outside_the_domain_never_evaluates_outside(arm_path):
    """z knots pushed beyond z_max (23 broken): the three steps restore it with zero bad evaluations."""
    fm = ReducedFormulation(arm_path, n_phases=6)
    p0 = fm.initial_guess()
    p0[0:-1:3] = np.sign(p0[0:-1:3] + 1e-9) * 0.36  # every interior z knot beyond z_max = 0.3438 m
    assert fm.domain(p0)[0].max() > 0
    result = solve(fm, "sqp", x0=p0)
    assert result.converged
    assert result.out_of_domain == 0 and fm.counters.out_of_domain == 0
    assert result.history[0].step == 1
    reference = solve(ReducedFormulation(arm_path, n_phases=6), "sqp")
    assert result.objective == pytest.approx(reference.objective, rel=1e-5)


def test_slsqp_baseline_solves_hs_problems():
    for make in (problems.hs035, problems.hs071):
        prob = make()
        result = solve(prob, "slsqp", gradients="analytic")
        assert result.objective == pytest.approx(prob.f_star, rel=1e-5)


def _stub_sqp(n: int, computed: list, warm=None):
    """What _HessianModel reads of its SQP, for n colored parameters: each colored Hessian it
    computes is the identity, and the point it was computed at is appended to ``computed``."""
    from types import SimpleNamespace

    return SimpleNamespace(
        radius=0.1,
        _uses_colored_hessian=lambda: True,
        options=SimpleNamespace(hessian_refresh=None),
        problem=SimpleNamespace(hessian_colors=lambda: (np.arange(n), np.eye(n, dtype=bool))),
        warm_hessian=warm,
        _colored_hessian=lambda pt, lam: computed.append(pt) or np.eye(n),
        _lagrangian_gradient=lambda pt, lam: pt.y.copy(),
    )


def _stub_point(n: int, y: float):
    from mjtraj.solver.sqp import _Point

    return _Point(np.full(n, y), np.zeros(0), None, c=np.zeros(0), h=np.zeros(0))


def test_a_verdict_is_confirmed_under_a_fresh_hessian_unless_one_step_old():
    """Stationarity seen under a BFGS-updated B is checked again under B computed afresh; a B one
    step from this solve's colored Hessian counts as afresh (a second Hessian there repeated the
    verdict for 55 evaluations), and so does the colored B a certification re-solve starts from;
    a BFGS B from another solve does not."""
    from mjtraj.solver.sqp import _HessianModel

    n = 3
    computed = []

    def sqp(warm=None):
        return _stub_sqp(n, computed, warm)

    def point(y):
        return _stub_point(n, y)

    model = _HessianModel(sqp(), point(0.0))
    model.matrix(point(0.0))
    assert len(computed) == 1 and not model.to_confirm
    model.accept(point(0.0), point(1.0), model.lam)
    assert model.updated and not model.to_confirm  # one step from the colored Hessian
    model.accept(point(1.0), point(2.0), model.lam)
    assert model.to_confirm  # two
    model.refresh(point(2.0))
    model.matrix(point(2.0))
    assert len(computed) == 2 and not model.to_confirm
    warm = _HessianModel(sqp(np.eye(n)), point(0.0))
    for k in range(5):
        warm.accept(point(k), point(k + 1.0), warm.lam)
    assert not warm.to_confirm  # the re-solved solve's colored Hessian stands for one of this solve
    quasi_newton = sqp(np.eye(n))
    quasi_newton._uses_colored_hessian = lambda: False
    quasi_newton._curvature = lambda pt: None
    warm = _HessianModel(quasi_newton, point(0.0))
    assert warm.to_confirm  # another solve's BFGS B: not afresh


def test_the_hessian_is_computed_again_where_the_box_collapses():
    """A colored ∇²L is recomputed before its period where the box has shrunk BOX_COLLAPSE-fold
    since the last one (two iterations or more ago), and not where it shrank less."""
    from mjtraj.solver.sqp import BOX_COLLAPSE, _HessianModel

    n = 3
    computed = []
    sqp = _stub_sqp(n, computed)

    def point(y):
        return _stub_point(n, y)

    model = _HessianModel(sqp, point(0.0))
    model.matrix(point(0.0))
    assert len(computed) == 1 and model.period == n
    model.accept(point(0.0), point(1.0), model.lam)
    sqp.radius = 0.1 / (2 * BOX_COLLAPSE)
    model.matrix(point(1.0))
    assert len(computed) == 1  # one iteration old: kept
    model.accept(point(1.0), point(2.0), model.lam)
    sqp.radius = 0.1 / (0.5 * BOX_COLLAPSE)
    model.matrix(point(2.0))
    assert len(computed) == 1  # shrunk less than BOX_COLLAPSE-fold: kept
    sqp.radius = 0.1 / (2 * BOX_COLLAPSE)
    model.matrix(point(2.0))
    assert len(computed) == 2 and model.age == 0 and model.radius_at_exact == sqp.radius


def test_an_accepted_trial_point_is_evaluated_once(arm_path):
    """A line search whose first trial points have mostly been kept evaluates its first with
    Jacobians: kept, it is not evaluated again. No point is evaluated with Jacobians twice, and
    on the arm some accepted points are evaluated once only."""
    fm = ReducedFormulation(arm_path, n_phases=6)
    calls = []
    evaluate = fm.evaluate

    def recording(p, jacobian=True):
        calls.append((np.asarray(p).tobytes(), jacobian))
        return evaluate(p, jacobian)

    fm.evaluate = recording
    result = solve(fm, "sqp")
    assert result.converged
    with_jacobians = [key for key, jacobian in calls if jacobian]
    assert len(with_jacobians) == len(set(with_jacobians))
    accepted = {np.asarray(x).tobytes() for x in result.accepted}
    once = [key for key in accepted if sum(k == key for k, _ in calls) == 1]
    assert len(once) >= 3, (len(once), result.iterations)


def test_a_step_that_breaks_a_curved_row_is_cut_where_the_row_reaches_zero():
    """The fraction after a trial broke rows is 0.9 times where the first of their parabolas
    (through the point, its slope along δ and the trial) reaches 0, each row below 0 there. Halving
    would take 0.5 for a row a full step breaks by 1e-6."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        k, alpha = int(rng.integers(1, 6)), float(rng.choice([1.0, 0.5, 0.3]))
        value, slope, error = -rng.uniform(0, 1, k), rng.normal(0, 2, k), rng.normal(0, 1, k)
        broken = value + alpha * slope + error > 0
        if not broken.any():
            continue
        value, slope, error = value[broken], slope[broken], error[broken]
        t = _feasible_fraction(value, slope, error, alpha)
        grid = np.linspace(0.0, alpha, 200001)[1:]
        parabolas = value[:, None] + grid * slope[:, None] + grid**2 * (error / alpha**2)[:, None]
        first = grid[np.argmax((parabolas >= 0).any(axis=0))]
        assert t == pytest.approx(0.9 * first, abs=2e-5 * alpha)
        assert np.all(value + t * slope + t**2 * error / alpha**2 <= 0.0)
    one = _feasible_fraction(np.array([-1e-3]), np.array([1e-3]), np.array([1e-6]), 1.0)
    assert one == pytest.approx(0.9, abs=1e-3)


def test_a_full_step_past_a_curved_constraint_is_cut_near_it_not_halved():
    """min -x + y² on the disk x² + y² ≤ 1, with no second-order correction: the linearized disk
    lets each step past the circle, and the step kept is 0.9 of the way to it (the disk is its own
    parabola along a line), not a power of one half. Every iterate stays in the disk."""
    prob = problems.Problem(
        "disk",
        np.array([0.0, 0.3]),
        -1.0,
        np.array([1.0, 0.0]),
        lambda x: (-x[0] + x[1] ** 2, np.array([-1.0, 2.0 * x[1]])),
        lambda x: (np.array([x @ x - 1.0]), 2.0 * x[None, :]),
    )
    result = solve(prob, "sqp", SQPOptions(max_corrections=0))
    assert result.status == "converged", result.log_lines()[-3:]
    assert result.objective == pytest.approx(-1.0, abs=1e-6)
    alphas = [it.alpha for it in result.history]
    assert any(0.5 < a < 1.0 for a in alphas), alphas
    assert all(x @ x <= 1.0 + 1e-10 for x in result.accepted)
