"""Both formulations: parameter counts, every gradient and Jacobian against finite differences."""

import dataclasses
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from mjtraj.errors import OutOfDomainError
from mjtraj.formulation import FullFormulation, ReducedFormulation
from mjtraj.optimize import build_formulation
from mjtraj.solver.sqp import lagrangian_gradient
from mjtraj.task import load_task


def _perturbed_guess(formulation, rng, size=0.02):
    p = formulation.initial_guess()
    return p + size * rng.standard_normal(p.size) * formulation.scale()


@pytest.mark.parametrize(
    "cls,count", [(FullFormulation, lambda n: 6 * n - 5), (ReducedFormulation, lambda n: 3 * n - 2)]
)
def test_parameter_counts(arm_path, cls, count):
    for n in (4, 7, 10):
        assert cls(arm_path, n_phases=n).n_params == count(n)


@pytest.mark.parametrize("cls", [FullFormulation, ReducedFormulation])
def test_gradients_match_central_differences(arm_path, cls, rng):
    """∇f, ∂c/∂p, ∂h/∂p (and ∂d/∂p for the reduced domain) against central differences."""
    fm = cls(arm_path, n_phases=4, per_phase=4)
    p = _perturbed_guess(fm, rng)
    e = fm.evaluate(p)
    d, D = fm.domain(p)
    analytic = np.vstack([e.df[None], e.dc, e.dh, D])

    def values(x):
        ev = fm.evaluate(x)
        return np.concatenate([[ev.f], ev.c, ev.h, fm.domain(x, jacobian=False)[0]])

    scale = fm.scale()
    fd = np.zeros_like(analytic)
    for i in range(p.size):
        step = 1e-6 * scale[i]
        x1, x2 = p.copy(), p.copy()
        x1[i] += step
        x2[i] -= step
        fd[:, i] = (values(x1) - values(x2)) / (2 * step)
    err = np.abs(analytic - fd) / (1.0 + np.abs(fd))
    assert err.max() < 1e-6, f"worst row {np.unravel_index(err.argmax(), err.shape)}: {err.max():.2e}"


@pytest.mark.parametrize("cls", [FullFormulation, ReducedFormulation])
def test_the_criterions_kink_terms_make_it_and_their_jacobian_matches_central_differences(arm_path, cls, rng):
    """The terms e_k the SQP models exactly: Σ φ(e_k) is f, Σ φ'(e_k) ∇e_k is ∇f (t_f's entry but
    for φ(P) - φ'(P) P ≤ δ/2 per term), and ∇e_k matches central differences."""
    fm = cls(arm_path, n_phases=4, per_phase=4)
    p = _perturbed_guess(fm, rng)
    e = fm.evaluate(p)
    k = e.kinks
    assert k.values.size == fm.grid.size * 2 and k.jacobian.shape == (k.values.size, p.size)
    assert fm.evaluate(p, jacobian=False).kinks is None
    exact = fm._criterion_and_inequalities(p, fm.joint_samples(p, fm.grid, False), fm.grid, 0.0, False)[0]
    assert np.maximum(k.values, 0.0).sum() == pytest.approx(exact, rel=1e-12)
    grad = k.jacobian.T @ k.slopes
    np.testing.assert_allclose(grad[:-1], e.df[:-1], rtol=1e-10, atol=1e-12 * np.abs(e.df).max())
    assert abs(grad[-1] - e.df[-1]) <= fm.smoothing / 2 * k.values.size / p[-1]
    step = 1e-6 * fm.scale() * rng.standard_normal(p.size)
    fd = (fm.evaluate(p + step).kinks.values - fm.evaluate(p - step).kinks.values) / 2
    np.testing.assert_allclose(fd, k.jacobian @ step, rtol=0, atol=1e-7 * np.abs(fd).max())
    fm.add_samples([(0.123, 0.456)])  # constraint instants weigh nothing in (28): no kink terms
    np.testing.assert_array_equal(fm.evaluate(p).kinks.values, k.values)


def test_reduced_keeps_the_path_exactly_and_full_does_not_between_knots(arm_path, rng):
    """Reduced: the tip is on x = 0.363 m everywhere; full from a joint-space guess: only near knots."""
    red = ReducedFormulation(arm_path, n_phases=5)
    full = FullFormulation(arm_path, n_phases=5)
    grid = red.grid.denser(10)
    assert red.path_violation(_perturbed_guess(red, rng), grid) < 1e-12
    assert full.path_violation(full.initial_guess(), grid) > 1e-3


def test_reduced_refuses_to_evaluate_outside_the_domain(arm_path):
    """(23) broken at a sample: evaluate raises and counts; nothing robot-side is returned."""
    fm = ReducedFormulation(arm_path, n_phases=4)
    p = fm.initial_guess()
    p[0] = 0.34  # the first interior z knot beyond z_max - ε
    assert fm.domain(p)[0].max() > 0
    with pytest.raises(OutOfDomainError):
        fm.evaluate(p)
    assert fm.counters.out_of_domain == 1


@pytest.mark.parametrize("cls", [FullFormulation, ReducedFormulation])
def test_curvature_is_positive_semidefinite(arm_path, cls, rng):
    fm = cls(arm_path, n_phases=4)
    H = fm.curvature(_perturbed_guess(fm, rng))
    assert np.linalg.eigvalsh(H).min() > -1e-9 * np.abs(H).max()


def test_verification_reports_exact_energy_close_to_smoothed(arm_path):
    """The exact criterion (δ = 0, dense grid) and the smoothed one differ by less than n δ t_f / 2 + quadrature."""
    fm = ReducedFormulation(arm_path, n_phases=6)
    p = fm.initial_guess()
    v = fm.verify(p)
    assert abs(v.energy - v.energy_smoothed) < 2 * fm.smoothing * p[-1] / 2 + 1e-3


def test_verification_outside_the_domain_reports_undefined_not_a_crash(arm_path):
    """A trajectory beyond z_max has no q(t): energy NaN, existence violation measured."""
    fm = ReducedFormulation(arm_path, n_phases=4)
    p = fm.initial_guess()
    p[0:-1:3] = 0.36
    v = fm.verify(p)
    assert np.isnan(v.energy) and np.isnan(v.path_violation)
    assert v.constraint_violation_by_kind["ik_existence"] > 0.015


TASKS = Path(__file__).resolve().parents[1] / "tasks"


@pytest.mark.parametrize(
    ("task", "smoothing"),
    [
        ("arm2_vertical_line", None),
        ("planar_single_support", None),
        ("humanoid_double_support", None),
        ("planar_walk", None),
        ("humanoid_walk", None),
        ("planar_single_support", 50.0),  # δ in W: φ'' bends the unmodelled terms
        ("humanoid_double_support", 5.0),
    ],
)
def test_the_sample_hessian_matches_differences_of_the_lagrangian_gradient(task, smoothing, rng):
    """sample_hessian (each sample's ∇²ℓ from its own (z, ż, z̈), 2 n_z + 1 evaluations) against
    forward differences of ∇L = ∇f + λ_cᵀ∇c + λ_dᵀ∇d + the kink terms, one per parameter, with
    multipliers on the rows nearest to active and on some kink terms: the knots' block agrees; the
    t_f column is left to the solver. A walk's: its segments' through their maps A_j, t_ds left.
    With a smoothed max (δ > 0) its second derivative bends the terms the QP does not model."""
    task = load_task(TASKS / f"{task}.toml")
    if task.walk is None:
        fm = build_formulation(task, n_phases=3)
    else:  # a cycle: its segments' Hessians through their maps A_j
        walk = dataclasses.replace(task.walk, double_support_phases=2, single_support_phases=3)
        fm = build_formulation(dataclasses.replace(task, walk=walk))
    if smoothing is not None:
        fm.smoothing = smoothing
    scale = fm.scale()
    p = fm.initial_guess() + 1e-3 * scale * rng.uniform(-1, 1, scale.size) * (np.arange(scale.size) < scale.size - 1)
    e, (d, _) = fm.evaluate(p), fm.domain(p)
    lam = {"c": np.zeros(e.c.size), "d": np.zeros(d.size), "h": np.zeros(0)}
    for key, values in (("c", e.c), ("d", d)):
        if values.size:
            lam[key][np.argsort(-values)[:10]] = rng.uniform(0.1, 1.0, min(10, values.size))
    lam["kink_rows"] = rng.choice(e.kinks.values.size, 5, replace=False)
    lam["kink"] = rng.uniform(0.0, 1.0, 5)

    def gradient(x):
        ev, (_, D) = fm.evaluate(x), fm.domain(x)
        rows, k = lam["kink_rows"], ev.kinks
        return ev.df + ev.dc.T @ lam["c"] + D.T @ lam["d"] + k.jacobian[rows].T @ (lam["kink"] - k.slopes[rows])

    g0, n = gradient(p), p.size
    reference = np.zeros((n, n))
    for i in range(n):
        x = p.copy()
        x[i] += 1e-6 * scale[i]
        reference[:, i] = (gradient(x) - g0) / (x[i] - p[i])
    reference = 0.5 * (reference + reference.T) * np.outer(scale, scale)
    H, rest = fm.sample_hessian(p, partial(lagrangian_gradient, lam))
    assert rest.tolist() == [n - 1]
    knots = np.arange(n - 1)
    H = H * np.outer(scale, scale)
    error = np.abs(H[np.ix_(knots, knots)] - reference[np.ix_(knots, knots)]).max()
    assert error <= 1e-5 * np.abs(reference).max()
    assert not H[rest].any()
