"""The partitioned BFGS (mjtraj.solver.quasi_newton).

The samples' Gauss-Newton blocks of a walk against its segments' matrices chained by the maps
A_j (an independent path), the elements' gradients against the Lagrangian's, each element's
secant equation, the fallback to one matrix, the certification's warm start, and the shipped
planar walk's iterations against one matrix."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from mjtraj import criteria
from mjtraj.optimize import build_formulation, optimize
from mjtraj.solver.quasi_newton import PartitionedBFGS
from mjtraj.solver.sqp import _HessianModel, _Point, lagrangian_gradient
from mjtraj.spline import Columns
from mjtraj.task import load_task

from .conftest import ROOT

WALK = ROOT / "tasks" / "planar_walk.toml"


@pytest.fixture(scope="module")
def cycle():
    return build_formulation(load_task(WALK))


def _point(cycle, rng):
    p0 = cycle.initial_guess()
    step = 0.02 * cycle.scale() * rng.uniform(-1, 1, p0.size)
    step[-1] = 0.0
    return p0 + step


def _dense_curvature(fm, p):
    """(28)'s Gauss-Newton matrix with every sample's Jacobians over all the parameters."""
    s = fm.joint_samples(p, fm.grid, jacobian=True)
    motors, va = fm.robot.motors, fm.robot.actuated_v_index
    dyn = fm._dynamics(s, fm.grid, True)
    du, dv = s.columns.dense(fm._chain(dyn.du, s)), s.columns.dense(s.dv[:, va])
    power, dP = fm._power(dyn.u, s.v[:, va], du, dv)
    slope, bend = criteria.smooth_max0_derivatives(power, fm.smoothing)
    w = p[-1] / fm.n_phases * fm.grid.weights[:, None]
    joule = w * slope * 2.0 * motors.resistance / motors.kem**2
    return np.einsum("sj,sjp,sjq->pq", w * bend, dP, dP) + np.einsum("sj,sjp,sjq->pq", joule, du, du)


def test_a_walks_sample_curvature_is_its_segments_chained_by_their_maps(cycle, rng):
    """The samples' blocks in the cycle's columns, summed, against each segment's matrix over all
    its parameters chained by A_j (signs and fixed knots included): Σ_j A_jᵀ B_j A_j."""
    p = _point(cycle, rng)
    columns, blocks = cycle.sample_curvature(p)
    parts = zip(cycle.maps, cycle.segments, cycle.local(p), strict=True)
    expected = sum(A.T @ _dense_curvature(seg, pj) @ A for (A, _), seg, pj in parts)
    tol = 1e-10 * np.abs(expected).max()
    assert columns.square(blocks) == pytest.approx(expected, rel=1e-10, abs=tol)
    assert cycle.curvature(p) == pytest.approx(expected, rel=1e-10, abs=tol)


def test_columns_square_sums_each_samples_block_in_its_columns(rng):
    n, index = 5, np.array([[0, 2, 5], [2, 3, 4]])  # 5: the dropped column
    blocks = rng.normal(size=(2, 3, 3))
    expected = np.zeros((n + 1, n + 1))
    for s in range(2):
        expected[np.ix_(index[s], index[s])] += blocks[s]
    assert Columns(index, n).square(blocks) == pytest.approx(expected[:n, :n])


def _start(cycle, p):
    e = cycle.evaluate(p)
    columns, blocks = cycle.sample_curvature(p)
    return e, PartitionedBFGS.start(columns, blocks, np.ones(p.size), e.df, e.kinks)


def test_a_walks_elements_are_its_spline_phases_and_their_gradients_sum_to_the_lagrangians(cycle, rng):
    p = _point(cycle, rng)
    e, bfgs = _start(cycle, p)
    assert bfgs is not None
    assert len(bfgs.columns) == sum(cycle.n_phases)  # one element per spline phase of every segment
    assert all(c[-1] == p.size - 1 for c in bfgs.columns)  # each holds t_ds
    d, D = cycle.domain(p)
    lam = {"c": np.zeros(e.c.size), "d": np.zeros(d.size), "h": np.zeros(0)}
    lam["c"][rng.choice(e.c.size, 40, replace=False)] = rng.uniform(0, 5, 40)
    lam["d"][rng.choice(d.size, 5, replace=False)] = rng.uniform(0, 5, 5)
    lam["kink_rows"] = np.sort(rng.choice(e.kinks.values.size, 30, replace=False))
    lam["kink"] = rng.uniform(0, 1, 30)
    parts = bfgs.gradients(lam, e.df, e.dc, e.dh, D, e.kinks)
    full = lagrangian_gradient(lam, e.df, e.dc, e.dh, D, e.kinks)
    assert parts.sum(axis=0) == pytest.approx(full, rel=1e-9, abs=1e-9 * np.abs(full).max())
    for k, c in enumerate(bfgs.columns):  # every row lies in its element's columns
        outside = np.setdiff1d(np.arange(p.size), c)
        assert np.abs(parts[k, outside]).max(initial=0.0) <= 1e-12 * np.abs(full).max()
    # B is the elements' matrices summed, each from its samples' blocks plus a ridge
    columns, blocks = cycle.sample_curvature(p)
    gauss_newton = columns.square(blocks)
    ridges = bfgs.B - gauss_newton
    assert np.abs(ridges - np.diag(np.diag(ridges))).max() <= 1e-9 * np.abs(gauss_newton).max()
    assert np.all(np.diag(ridges) > 0.0)


def test_each_element_keeps_its_own_secant_equation(rng):
    n = 7
    columns = [np.array([0, 1, 2, 6]), np.array([2, 3, 4, 6]), np.array([4, 5, 6])]
    starts = [np.eye(c.size) for c in columns]
    bfgs = PartitionedBFGS(columns, starts, n, 0)
    A = []
    for c in columns:
        M = rng.normal(size=(c.size, c.size))
        A.append(M @ M.T + c.size * np.eye(c.size))
    s = rng.normal(size=n)
    old = np.zeros((len(columns), n))
    new = np.zeros((len(columns), n))
    for k, c in enumerate(columns):
        new[k, c] = A[k] @ s[c]  # the element's change of gradient along s: its own Hessian's
    bfgs.update(s, old, new)
    for k, c in enumerate(columns):
        assert bfgs.elements[k].B @ s[c] == pytest.approx(A[k] @ s[c])
    assert bfgs.B @ s == pytest.approx(sum(np.bincount(c, A[k] @ s[c], minlength=n) for k, c in enumerate(columns)))


def test_without_kink_terms_the_criterion_spans_every_element_and_one_matrix_is_kept(cycle, rng):
    p = _point(cycle, rng)
    e = cycle.evaluate(p)
    columns, blocks = cycle.sample_curvature(p)
    assert PartitionedBFGS.start(columns, blocks, np.ones(p.size), e.df, None) is None


def test_a_certification_re_solve_starts_from_the_last_solves_partitioned_matrix(cycle, rng):
    p = _point(cycle, rng)
    e = cycle.evaluate(p)
    d, D = cycle.domain(p)
    scale = np.ones(p.size)
    pt = _Point(p.copy(), d, D, e.f, e.df, e.c, e.dc, e.h, e.dh, e.kinks)

    def sqp(warm):
        return SimpleNamespace(
            problem=cycle,
            options=SimpleNamespace(hessian="partitioned", hessian_refresh=None),
            scale=scale,
            warm_hessian=warm,
            _uses_colored_hessian=lambda: False,
            _x=lambda y: y,
            _curvature=lambda pt: None,
        )

    first = _HessianModel(sqp(None), pt)
    assert isinstance(first.bfgs, PartitionedBFGS) and not first.to_confirm
    first.bfgs.elements[0].B = first.bfgs.elements[0].B * 2.0  # as an update would have changed it
    first.bfgs._B = None
    again = _HessianModel(sqp(first.bfgs.copy()), pt)
    assert again.bfgs.B == pytest.approx(first.bfgs.B)
    assert again.to_confirm  # quasi-Newton updates of another solve: a verdict is taken again afresh
    one = sqp(None)
    one.options.hessian = "bfgs"
    assert not isinstance(_HessianModel(one, pt).bfgs, PartitionedBFGS)  # one matrix unless asked


def test_the_planar_walk_takes_fewer_iterations_partitioned_than_with_one_matrix():
    task = load_task(WALK)

    def solve(hessian):
        opt = dataclasses.replace(task.optimization, hessian=hessian, certify=False, workers=1)
        return optimize(dataclasses.replace(task, optimization=opt)).summary()

    partitioned, one = solve("partitioned"), solve("bfgs")
    assert partitioned["status"] == one["status"] == "converged"
    assert partitioned["iterations"] < 0.8 * one["iterations"]  # 131 against 239 here
    assert partitioned["energy"] == pytest.approx(one["energy"], rel=5e-3)
