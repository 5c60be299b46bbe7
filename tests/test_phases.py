"""The planar biped's phases: feet held exactly, gradients, and the physics of optimized plans."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mjtraj.contact import GRAVITY
from mjtraj.errors import TaskError
from mjtraj.formulation import FullFormulation, ReducedFormulation
from mjtraj.model import load_robot
from mjtraj.phases.double_support import DoubleSupport
from mjtraj.phases.single_support import SingleSupport
from mjtraj.solver import SQPOptions, solve
from mjtraj.task import load_task

ROOT = Path(__file__).resolve().parents[1]
BIPED = ROOT / "robots" / "planar_biped.toml"


@pytest.fixture(scope="module")
def biped():
    return load_robot(BIPED)


def double_support(biped):
    return DoubleSupport(
        biped, {"l": (-0.15,), "r": (0.15,)}, (-0.08, 0.60, 0.0), (0.08, 0.60, 0.0), mu=0.8, f_min=10.0, epsilon=1e-3
    )


def single_support(biped):
    return SingleSupport(
        biped,
        {"l": (0.0,)},
        (-0.02, 0.60, 0.0),
        (0.02, 0.60, 0.0),
        mu=0.8,
        f_min=10.0,
        epsilon=1e-3,
        stance="l",
        swing_start=(-0.2,),
        step=0.4,
        clearance=0.05,
    )


@pytest.mark.parametrize("make", [double_support, single_support])
def test_fixed_feet_stay_exactly_in_place(biped, make, rng):
    """Reduced coordinates: for any pelvis (and swing) motion the stance contacts do not move."""
    phase = make(biped)
    fm = ReducedFormulation(phase, n_phases=3, per_phase=4)
    p = fm.initial_guess() + 0.02 * rng.standard_normal(fm.n_params) * fm.scale()
    assert fm.path_violation(p, fm.grid.denser(10)) < 1e-12


@pytest.mark.parametrize("cls", [ReducedFormulation, FullFormulation])
@pytest.mark.parametrize("make", [double_support, single_support])
def test_formulation_gradients_match_central_differences(biped, make, cls, rng):
    """∇f, ∂c/∂p (limits, envelope, contact margin, clearance), ∂h/∂p (the feet's (12) in the
    full formulation) and ∂d/∂p (the legs' (23) in the reduced one) against differences.

    QP (14) runs at 1e-12 here: at its default 1e-10 the differences carry the QP's tolerance
    (1e-3 relative on the envelope rows), not the derivatives' error (8e-6)."""
    phase = make(biped)
    phase.contact.settings = {"eps_abs": 1e-12, "eps_rel": 1e-12}
    fm = cls(phase, n_phases=2, per_phase=2)
    p = fm.initial_guess() + 0.01 * rng.standard_normal(fm.n_params) * fm.scale()
    e = fm.evaluate(p)
    d, D = fm.domain(p)
    analytic = np.vstack([e.df[None], e.dc, e.dh, D])

    def values(x):
        ev = fm.evaluate(x, jacobian=False)
        return np.concatenate([[ev.f], ev.c, ev.h, fm.domain(x, jacobian=False)[0]])

    fd = np.zeros_like(analytic)
    for i, s in enumerate(fm.scale()):
        step = 1e-6 * s
        x1, x2 = p.copy(), p.copy()
        x1[i] += step
        x2[i] -= step
        fd[:, i] = (values(x1) - values(x2)) / (2 * step)
    scale = np.maximum(1.0, np.abs(fd).max(axis=1, keepdims=True))
    err = np.abs(analytic - fd) / scale
    assert err.max() < 1e-4, f"worst row {np.unravel_index(err.argmax(), err.shape)}: {err.max():.2e}"


def test_unreachable_pelvis_is_a_task_error(biped):
    with pytest.raises(TaskError, match="pelvis.start .* leg l cannot reach its ankle"):
        DoubleSupport(biped, {"l": (-0.4,), "r": (0.4,)}, (0.0, 0.6, 0.0), (0.0, 0.6, 0.0), epsilon=1e-3)


@pytest.fixture(scope="module")
def solved_double_support(biped):
    fm = ReducedFormulation(double_support(biped), n_phases=3, per_phase=4)
    result = solve(fm, "sqp", SQPOptions(max_iterations=150, tolerance=1e-7, hessian="bfgs"))
    return fm, result


def test_double_support_optimization_is_feasible_and_never_leaves_the_domain(solved_double_support):
    fm, result = solved_double_support
    assert result.status == "converged", result.log_lines()[-3:]
    assert result.out_of_domain == 0
    v = fm.verify(result.x)
    assert v.path_violation < 1e-12
    assert v.constraint_violation_by_kind["envelope"] < 1e-3
    assert v.constraint_violation_by_kind["contact_margin"] < 5e-3


def test_planned_forces_balance_the_motion(solved_double_support, biped):
    """On the dense grid: Σ f = m (a_com - g) (1e-6 of m g), f_z ≥ f_min and |f_x| ≤ μ f_z
    within the dense-grid margin, and at rest at the start the vertical forces carry m g."""
    fm, result = solved_double_support
    grid = fm.grid.denser(10)
    s, dyn = fm.torques(result.x, grid)
    model, data = biped.pin_model, biped.pin_model.createData()
    m, weight = biped.total_mass, biped.total_mass * GRAVITY
    forces = dyn.forces.reshape(grid.size, 4, 2)
    for i in range(grid.size):
        pin.centerOfMass(model, data, s.q[i], s.v[i], s.a[i])
        expected = m * data.acom[0][[0, 2]] + np.array([0.0, weight])
        np.testing.assert_allclose(forces[i].sum(axis=0), expected, atol=1e-6 * weight)
    assert forces[0, :, 1].sum() == pytest.approx(weight, rel=1e-9)  # at rest at t = 0
    slack = 5e-3 * weight  # the dense grid's contact-margin excess, in force units
    assert np.all(forces[:, :, 1] >= fm.phase.f_min - slack)
    assert np.all(np.abs(forces[:, :, 0]) <= fm.phase.mu * forces[:, :, 1] + slack)


def test_single_support_optimization_reaches_feasibility_with_clearance(biped):
    """Step 2 makes the step feasible (contact margin, clearance); step 3 keeps it so and lowers
    the energy. Convergence is not asserted here (this 3-phase problem may stop on a failed line
    search); tools/bench_biped.py reports it per N."""
    fm = ReducedFormulation(single_support(biped), n_phases=3, per_phase=4, t_f0=0.8)
    result = solve(fm, "sqp", SQPOptions(max_iterations=40, tolerance=1e-7, hessian="bfgs"))
    assert result.status in ("converged", "iteration_limit", "line_search_failed"), result.status
    assert result.out_of_domain == 0
    e = fm.evaluate(result.x)
    assert e.c.max() <= 1e-10  # every constraint at every sample of the optimizer's grid
    s = fm.joint_samples(result.x, fm.grid, jacobian=False)
    heights, _ = fm.phase.clearance_rows(s.q, False)
    mid = fm.grid.size // 2
    assert -heights[mid].max() >= -1e-10  # heel and toe above the bump at mid-step
    step3 = [it.objective for it in result.history if it.step == 3]
    assert len(step3) > 1 and step3[-1] < step3[0], "step 3 lowers the energy"


@pytest.mark.parametrize("name", ["planar_double_support", "planar_single_support"])
def test_shipped_tasks_hold_their_constraints_on_the_dense_grid(name, shipped_run):
    """The shipped tasks as they are (N = 10): converged, no evaluation outside (23), the fixed
    feet in place, and certified: on the 10x grid friction and unilaterality (the contact margin,
    which also keeps the CoP between heel and toe), the envelope, the clearance, the joint limits
    and (23) hold within 1e-6 (between the optimizer's samples they went over by up to 1.5e-4)."""
    run = shipped_run(name)
    assert run.result.status == "converged", run.result.log_lines()[-2:]
    assert run.result.out_of_domain == 0
    assert run.certification.certified, run.certification
    v = run.verification
    assert v.path_violation < 1e-12
    for kind in ("contact_margin", "envelope", "clearance", "joint_limits", "ik_existence"):
        assert v.constraint_violation_by_kind.get(kind, 0.0) <= 1e-6, (kind, v.constraint_violation_by_kind)
    assert run.summary()["contact_qp_failures"] == 0


def test_reduced_and_full_energies_are_close_on_the_biped():
    """The shipped double-support task at N = 4 in both formulations (the paper's Fig. 3 on the
    biped): both converge; the energies agree within 1 %; the full formulation's feet slide
    between its knots (4e-4 m and more) where the reduced one's stay put (1e-12 m)."""
    from mjtraj.optimize import optimize
    from mjtraj.task import load_task

    task = load_task(ROOT / "tasks" / "planar_double_support.toml")
    reduced, full = (optimize(task, method=m, n_phases=4) for m in ("reduced", "full"))
    assert reduced.result.status == "converged" and full.result.status == "converged"
    e_red, e_full = reduced.verification.energy, full.verification.energy
    assert abs(e_full - e_red) <= 0.01 * e_red, (e_red, e_full)
    assert reduced.verification.path_violation < 1e-12
    assert full.verification.path_violation > 4e-4
    # the full formulation keeps (23) through the knees, as the reduced one does through its domain
    assert full.verification.constraint_violation_by_kind["ik_existence"] < 1e-3


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "tasks").glob("*.toml")))
def test_every_shipped_phase_declares_the_phase_protocol(name):
    """What the formulations use of a phase is declared (mjtraj.phases.protocol), not probed: every
    shipped task's phase, and every segment of a walk, is a Phase; those the full formulation takes
    are FullPhases."""
    from mjtraj.optimize import build_phase, task_robot
    from mjtraj.phases.protocol import FullPhase, Phase
    from mjtraj.phases.walk import Walk

    task = load_task(ROOT / "tasks" / f"{name}.toml")
    phase = build_phase(task, task_robot(task))
    phases = [s.phase for s in phase.segments] if isinstance(phase, Walk) else [phase]
    for ph in phases:
        assert isinstance(ph, Phase), type(ph).__name__
    if task.phase in ("line_path", "double_support", "single_support"):
        assert isinstance(phase, FullPhase) and phase.full
    if isinstance(phase, Walk):
        assert any(s.phase.timed for s in phase.segments)  # a walk's double support moves the load
