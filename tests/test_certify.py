"""Certified constraints (mjtraj.certify): the constraints hold on the 10x grid, not only at the
optimizer's samples, at an energy within 1e-4 of the uncertified one."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from mjtraj.certify import TOLERANCE, peaks
from mjtraj.cli import main
from mjtraj.optimize import build_formulation, optimize
from mjtraj.spline import Grid, SplineTrajectory

from .conftest import write_task


def test_extra_instants_weigh_nothing_and_sample_the_spline_where_they_are():
    """An extra instant leaves the quadrature weights alone and samples the same spline value as
    a regular grid that has that instant."""
    grid = Grid(4, 2).with_extra([0.25, 3.75, 2.0])  # 2.0 is a regular sample: dropped
    assert grid.extra == (0.25, 3.75) and grid.size == 4 * 2 + 1 + 2
    np.testing.assert_array_equal(grid.weights[:9], Grid(4, 2).weights)
    assert np.all(grid.weights[9:] == 0) and grid.tau[9:].tolist() == [0.25, 3.75]
    fm = build_formulation(_arm_task())
    p = fm.initial_guess()
    extra = SplineTrajectory(fm.layout, Grid(fm.n_phases, 8, (0.25,))).evaluate(p, False)[0]
    regular = SplineTrajectory(fm.layout, Grid(fm.n_phases, 8)).evaluate(p, False)[0]
    dense = SplineTrajectory(fm.layout, Grid(fm.n_phases, 16)).evaluate(p, False)[0]
    np.testing.assert_allclose(extra[:, -1], dense[:, 4], atol=1e-12)  # τ = 0.25 is dense sample 4
    np.testing.assert_array_equal(extra[:, :-1], regular)
    with pytest.raises(ValueError):
        Grid(4, 2, (4.5,))


def test_peaks_gives_one_instant_per_run_over_the_tolerance():
    tau = np.arange(10.0)
    excess = {"a": np.array([0, 2, 3, 1, 0, 0, 5, 0, 0, 0]) * 1e-5, "b": np.array([0] * 9 + [1e-3])}
    assert peaks(tau, excess, 1e-6) == [2.0, 6.0, 9.0]
    assert peaks(tau, {"a": np.zeros(10)}, 1e-6) == []


def _arm_task():
    from mjtraj.task import load_task

    from .conftest import ARM_TASK

    return load_task(ARM_TASK)


def test_the_arm_is_certified_at_the_same_energy():
    """The arm at N = 10 exceeds its envelope by 2.6e-4 between the optimizer's samples; certified,
    the worst excess on the 10x grid is within 1e-6 and the energy moves by less than 1e-4."""
    task = _arm_task()
    plain = optimize(dataclasses.replace(task, optimization=dataclasses.replace(task.optimization, certify=False)))
    assert plain.certification is None and plain.verification.constraint_violation > 1e-4
    run = optimize(task)
    c = run.certification
    assert c.certified and c.rounds >= 1 and c.added_samples > 0 and c.reason == ""
    assert c.excess_before == pytest.approx(plain.verification.constraint_violation, rel=1e-6)
    assert run.verification.constraint_violation <= TOLERANCE
    assert abs(run.verification.energy - plain.verification.energy) <= 1e-4 * plain.verification.energy
    assert run.result.status == "converged" and run.result.out_of_domain == 0
    assert run.result.iterations == plain.result.iterations + c.iterations


def test_certification_that_cannot_finish_says_why():
    """No re-solve allowed: the plan is reported as not certified, with the excess left."""
    from mjtraj.certify import certify
    from mjtraj.solver import solve

    fm = build_formulation(_arm_task())
    result = solve(fm, "sqp")
    _, c = certify(fm, result, lambda last: solve(fm, "sqp", x0=last.x), max_rounds=0)
    assert not c.certified and c.residual > 1e-4 and "left after 0 re-solves" in c.reason


def test_the_report_says_whether_the_plan_is_certified(tmp_path, capsys):
    task = write_task(tmp_path, "arm2_vertical_line")
    assert main(["run", str(task), "-o", str(tmp_path / "run"), "-q"]) == 0
    assert ", certified," in capsys.readouterr().out
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    c = report["optimization"]["certification"]
    assert c["certified"] and c["residual"] <= 1e-6 and report["optimization"]["constraint_violation"] <= 1e-6
    assert "**Certified**" in (tmp_path / "run" / "report.md").read_text()
