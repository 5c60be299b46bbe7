"""Quintic Hermite splines (10)-(11): knot values, C² continuity, Jacobians, quadrature, colors."""

import numpy as np
import pytest

from mjtraj.spline import Grid, HermiteSampler, KnotLayout, SplineTrajectory, hermite_basis


def test_basis_interpolates_the_six_end_conditions():
    """B_r matches (x, x', x'') at s = 0 and E_r at s = 1, every other condition zero."""
    for d in range(3):
        at0, at1 = hermite_basis(np.array([0.0]), d)[0], hermite_basis(np.array([1.0]), d)[0]
        expect0, expect1 = np.zeros(6), np.zeros(6)
        expect0[d], expect1[3 + d] = 1.0, 1.0
        np.testing.assert_allclose(at0, expect0, atol=1e-12)
        np.testing.assert_allclose(at1, expect1, atol=1e-12)


def _phase_value(knots, k, s, d, h):
    """d-th time derivative on phase k at fraction s, straight from the basis."""
    b = hermite_basis(np.array([s]), d)[0]
    return sum(h ** (r - d) * (b[r] * knots[3 * k + r] + b[3 + r] * knots[3 * (k + 1) + r]) for r in range(3))


def test_samples_hit_the_knots_and_are_c2_continuous(rng):
    """At every knot the samples equal (x_k, ẋ_k, ẍ_k), and phase k-1's end equals phase k's start."""
    n, t_f = 5, 1.7
    h = t_f / n
    knots = rng.standard_normal((3 * (n + 1), 2))
    X = HermiteSampler(Grid(n, 4)).sample(knots, t_f)
    at_knots = np.arange(n + 1) * 4
    for r in range(3):
        np.testing.assert_allclose(X[r][at_knots], knots[r::3], atol=1e-12)
    for k in range(1, n):
        for d in range(3):
            np.testing.assert_allclose(
                _phase_value(knots, k - 1, 1.0, d, h),
                _phase_value(knots, k, 0.0, d, h),
                atol=1e-10,
                err_msg=f"derivative {d} jumps at knot {k}",
            )


def test_time_derivatives_are_derivatives_of_the_samples(rng):
    """ẋ and ẍ samples equal finite differences of x and ẋ in time."""
    n, t_f = 3, 0.9
    knots = rng.standard_normal((3 * (n + 1), 1))
    dense = Grid(n, 2000)
    X = HermiteSampler(dense).sample(knots, t_f)
    t = dense.times(t_f)
    inner = slice(1, -1)
    np.testing.assert_allclose(
        np.gradient(X[0][:, 0], t)[inner], X[1][inner, 0], rtol=0, atol=2e-4 * np.abs(X[1]).max()
    )
    np.testing.assert_allclose(
        np.gradient(X[1][:, 0], t)[inner], X[2][inner, 0], rtol=0, atol=2e-3 * np.abs(X[2]).max()
    )


def test_parameter_jacobian_matches_central_differences(rng):
    """d samples / d p, t_f included, against central differences (tolerance 1e-7 relative)."""
    layout = KnotLayout.rest_to_rest(np.array([0.1, -0.2]), np.array([0.5, 0.3]), 4)
    traj = SplineTrajectory(layout, Grid(4, 5))
    p = np.append(rng.standard_normal(layout.n_params - 1), 0.8)
    X, local, columns = traj.evaluate(p)
    J = np.moveaxis(columns.dense(np.moveaxis(local, 0, 1)), 0, 1)  # (3, S, n_coord, n_params)
    assert local.shape[-1] == 6 * 2 + 1  # each sample: its phase's two knots and t_f
    step = 1e-6
    for i in range(p.size):
        e = np.zeros(p.size)
        e[i] = step
        fd = (traj.evaluate(p + e, False)[0] - traj.evaluate(p - e, False)[0]) / (2 * step)
        np.testing.assert_allclose(J[..., i], fd, atol=1e-7 * (1 + np.abs(fd).max()), err_msg=f"parameter {i}")


def test_parameter_counts_are_those_of_the_paper():
    """Full: 3n(N-1) + 1 = 6N - 5 for the arm; reduced: 3N - 2 (section III-A)."""
    for n in range(4, 11):
        assert KnotLayout.rest_to_rest(np.zeros(2), np.ones(2), n).n_params == 6 * n - 5
        assert KnotLayout.rest_to_rest(np.zeros(1), np.ones(1), n).n_params == 3 * n - 2


@pytest.mark.parametrize("per_phase", [1, 3, 4, 8])
def test_quadrature_weights_integrate_polynomials(per_phase):
    """Simpson (even per-phase counts) is exact for cubics; the trapezoid rule for lines."""
    grid = Grid(3, per_phase)
    t_f = 2.0
    t = grid.times(t_f)
    h = t_f / 3
    degree = 3 if per_phase % 2 == 0 else 1
    integral = h * grid.weights @ (t**degree)
    assert integral == pytest.approx(t_f ** (degree + 1) / (degree + 1), rel=1e-12)


def test_hessian_colors_group_parameters_with_disjoint_columns():
    """Within a color, no two parameters share a nonzero row of the Hessian sparsity."""
    layout = KnotLayout.rest_to_rest(np.zeros(2), np.ones(2), 9)
    colors, near = layout.hessian_colors()
    assert np.unique(colors).size == 3 * 6 + 1
    for color in np.unique(colors):
        members = np.nonzero(colors == color)[0]
        hits = near[:-1][:, members].sum(axis=1)  # every row but t_f's
        assert hits.max() <= 1, f"color {color} overlaps"


def test_local_rows_read_as_the_dense_rows(rng):
    """LocalRows gives, for any rows asked (in any order, repeated, in several blocks), exactly
    the rows Columns.rows makes of the same blocks, and zero rows where it is placed among others."""
    lay = KnotLayout.rest_to_rest(np.zeros(2), np.ones(2), 4)
    _, J, columns = SplineTrajectory(lay, Grid(4, 3)).evaluate(np.append(rng.standard_normal(lay.n_params - 1), 1.3))
    first = rng.standard_normal(J.shape[1:3] + (2,) + J.shape[3:])  # (S, n_coord, 2, W)
    second = rng.standard_normal((J.shape[1], 3, J.shape[3]))
    dense = np.concatenate([columns.rows(first), columns.rows(second)])
    local = columns.local_rows(first, second)
    assert local.shape == dense.shape
    rows = np.concatenate([rng.permutation(dense.shape[0])[:15], [0, 0, dense.shape[0] - 1]])
    np.testing.assert_array_equal(local[rows], dense[rows])
    placed = local.placed(5, dense.shape[0] + 9)
    assert placed.shape == (dense.shape[0] + 9, lay.n_params)
    np.testing.assert_array_equal(placed[rows + 5], dense[rows])
    np.testing.assert_array_equal(placed[np.array([0, 4, dense.shape[0] + 5, dense.shape[0] + 8])], 0.0)
