"""The processes of a solve (mjtraj.formulation.workers): a walk's segments evaluated side by side
and a phase's Hessian gradients shared give the same numbers bit for bit as one process; errors
are raised here, a dead worker is said, "auto" is one process inside a pool's worker."""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
import threading

import numpy as np
import pytest

from mjtraj.errors import ArgumentError, OutOfDomainError, SolverError
from mjtraj.formulation.workers import groups, parallel, worker_count
from mjtraj.optimize import build_formulation, optimize
from mjtraj.task import load_task

from .conftest import ROOT

WALK = ROOT / "tasks" / "planar_walk.toml"


@pytest.fixture
def pair():
    """Two formulations of the planar walk, and a point inside (23) near the initial guess."""
    task = load_task(WALK)
    one, two = build_formulation(task), build_formulation(task)
    p = one.initial_guess()
    p = p + 0.01 * one.scale() * np.random.default_rng(4).uniform(-1, 1, p.size) * np.r_[np.ones(p.size - 1), 0.0]
    assert one.domain(p, jacobian=False)[0].max() < 0
    return one, two, p


def _calls(fm, p):
    """What the SQP asks of a walk, twice over (the second time from the contact models' memory
    of the first), flattened to arrays."""
    out = []
    for _ in range(2):
        for jacobian in (False, True):
            e = fm.evaluate(p, jacobian)
            out += [np.atleast_1d(e.f), e.c] + ([e.df, e.dc, e.kinks.jacobian] if jacobian else [])
        out += list(fm.domain(p)) + [fm.curvature(p)]
        p = p * (1 + 1e-6)
    return out


def test_the_segments_in_two_processes_give_the_same_numbers_bit_for_bit(pair):
    serial, split, p = pair
    expected = _calls(serial, p)
    with parallel(split, 2):
        got = _calls(split, p)
        assert len(split.pool.groups) == 2 and all(proc.is_alive() for _, proc, _ in split.pool._workers)
    assert split.pool is None
    assert len(got) == len(expected)
    for a, b in zip(expected, got, strict=True):
        assert np.array_equal(a, b)
    # the workers' contact memories came back: the next calls, here, match one process's too
    for a, b in zip(_calls(serial, 1.01 * p), _calls(split, 1.01 * p), strict=True):
        assert np.array_equal(a, b)


def test_a_segments_error_in_a_worker_is_raised_here_the_first_in_segment_order(pair):
    _, fm, p = pair
    mine = parallel_groups = groups([seg.grid.size for seg in fm.segments], 2)
    theirs = parallel_groups[1][0]  # a segment the forked process evaluates

    def outside(j):
        def evaluate(*args):
            raise OutOfDomainError(f"segment {j} outside (23)")

        return evaluate

    fm.segments[theirs].evaluate = outside(theirs)  # before the fork: the worker has it too
    with parallel(fm, 2):
        assert fm.pool.groups == mine
        with pytest.raises(OutOfDomainError, match=f"segment {theirs} outside"):
            fm.evaluate(p)
        assert fm.counters.out_of_domain == 1
        assert fm.domain(p, jacobian=False)[0].max() < 0  # the worker goes on serving
    for j in range(len(fm.segments)):
        fm.segments[j].evaluate = outside(j)
    with parallel(fm, 2), pytest.raises(OutOfDomainError, match="segment 0 outside"):
        fm.evaluate(p)


def test_a_worker_that_dies_is_a_one_line_error(pair):
    _, fm, p = pair
    with pytest.raises(SolverError, match="a process of the solve .* died"), parallel(fm, 2):
        fm.domain(p)  # the workers start
        for _, process, _ in fm.pool._workers:
            os.kill(process.pid, signal.SIGKILL)
            process.join()
        fm.evaluate(p)
    assert fm.pool is None


def _counts_in_child(queue):
    queue.put((worker_count("auto", 2), worker_count(2, 2)))


def test_auto_is_one_process_inside_a_pools_worker_and_a_count_is_capped_by_the_segments():
    """Inside a forked child "auto" is one process; inside a daemonic one (a local batch's
    worker, which may not have children) a count is one too."""
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    for daemon, expected in ((False, (1, 2)), (True, (1, 1))):
        child = context.Process(target=_counts_in_child, args=(queue,), daemon=daemon)
        child.start()
        assert queue.get(timeout=30) == expected
        child.join()
    assert worker_count("auto", 2) == min(len(os.sched_getaffinity(0)), 2)
    other = threading.Thread(target=threading.Event().wait, args=(5.0,), daemon=True)
    other.start()
    assert worker_count("auto", 2) == 1 and worker_count(2, 2) == 2  # another thread runs
    assert worker_count(8, 3) == 3 and worker_count(1, 3) == 1
    for wrong in (0, "two", 1.5):
        with pytest.raises(ArgumentError, match="workers = "):
            worker_count(wrong, 2)


def test_groups_share_the_samples_largest_first():
    assert groups([13, 17], 2) == [[1], [0]]
    assert groups([13, 17, 13, 17], 2) == [[0, 1], [2, 3]]  # 30 samples each
    assert groups([5, 5, 5], 3) == [[0], [1], [2]]


def test_a_walk_solved_and_certified_in_two_processes_is_the_one_solved_in_one():
    """The whole of optimize: the solve, the certification's re-solves (each its own pool, the
    contact models' memory handed back in between) and the verification."""
    task = load_task(WALK)
    runs = [
        optimize(dataclasses.replace(task, optimization=dataclasses.replace(task.optimization, workers=w)))
        for w in (1, 2)
    ]
    a, b = (r.summary() for r in runs)
    assert np.array_equal(runs[0].result.x, runs[1].result.x)
    assert a["certification"]["certified"] and a["certification"]["rounds"] >= 1
    for key in ("iterations", "evaluations", "energy", "constraint_violation", "contact_qp_failures", "walk"):
        assert a[key] == b[key]


def test_a_phases_hessian_shared_by_two_processes_is_the_one_made_in_one(monkeypatch):
    """The planar single support's sample Hessian with its gradients spread over two processes
    (forced: SPREAD_SECONDS = 0), against one process: the same H, evaluation count and contact
    failures; and the Hessian leaves the contact memory as it found it (the next evaluation is
    the one a formulation that made no Hessian gives)."""
    from functools import partial

    import mjtraj.formulation.reduced as reduced
    from mjtraj.solver.sqp import lagrangian_gradient

    monkeypatch.setattr(reduced, "SPREAD_SECONDS", 0.0)
    task = load_task(ROOT / "tasks" / "planar_single_support.toml")
    serial, split, untouched = (build_formulation(task, n_phases=4) for _ in range(3))
    p = serial.initial_guess()
    e = serial.evaluate(p)
    lam = {"c": np.where(e.c > np.sort(e.c)[-8], 0.5, 0.0), "d": np.zeros(serial.domain(p)[0].size), "h": np.zeros(0)}
    for fm in (split, untouched):
        fm.evaluate(p), fm.domain(p)
    active_sets, cache, _ = serial.phase.contact.memory()
    before = (
        {k: [np.copy(a) if a is not None else None for a in v] for k, v in active_sets.items()},
        dict(cache._previous),
    )
    H1, _ = serial.sample_hessian(p, partial(lagrangian_gradient, lam))
    active_sets, cache, _ = serial.phase.contact.memory()
    assert before[0].keys() == active_sets.keys() and before[1].keys() == cache._previous.keys()
    for key, rows in before[0].items():
        assert all(np.array_equal(a, b) for a, b in zip(rows, active_sets[key], strict=True))
    with parallel(split, 2):
        H2, _ = split.sample_hessian(p, partial(lagrangian_gradient, lam))
        assert split.pool._workers is not None  # the gradients were shared
    assert np.array_equal(H1, H2)
    assert serial.counters == split.counters
    assert serial.phase.contact.failures == split.phase.contact.failures
    q = p * (1 + 1e-6)
    after = [fm.evaluate(q) for fm in (serial, split, untouched)]
    for a in after[1:]:
        assert np.array_equal(after[0].dc, a.dc) and after[0].f == a.f
