"""The planar walk: phases chained across contact switches (issue 8).

Continuity of q, q̇, q̈ at every switch and across the period on the dense grid, the derivatives
of the chained problem against central differences, the load transfer of QP (14) at the
switches, the shipped task optimized and walked for two cycles in MuJoCo.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mjtraj.contact import GRAVITY
from mjtraj.optimize import build_formulation
from mjtraj.phases.transfer import SLACK
from mjtraj.run import validate_plan
from mjtraj.sim.plan import Plan
from mjtraj.sim.simulation import SimOptions, SimResult
from mjtraj.sim.validation import validate
from mjtraj.task import load_task

from .conftest import ROOT

WALK = ROOT / "tasks" / "planar_walk.toml"


@pytest.fixture(scope="module")
def walk_task():
    return load_task(WALK)


@pytest.fixture(scope="module")
def cycle(walk_task):
    return build_formulation(walk_task)


def _perturbed(fm, rng, size=0.05):
    """A point near the initial guess, inside the legs' domain (23)."""
    p0 = fm.initial_guess()
    for _ in range(20):
        p = p0 + size * fm.scale() * rng.uniform(-1, 1, p0.size) * np.r_[np.ones(p0.size - 1), 0.0]
        if fm.domain(p, jacobian=False)[0].max() < 0:
            return p
        size *= 0.5
    raise AssertionError("no perturbed point inside the domain")


def test_q_qd_qdd_are_continuous_at_every_switch_and_across_the_period(cycle, rng):
    walk = cycle.walk
    for p in (cycle.initial_guess(), _perturbed(cycle, rng)):
        parts = cycle.segment_motion(p)
        for (t0, a, _), (t1, b, _) in zip(parts[:-1], parts[1:], strict=True):
            assert t0[-1] == pytest.approx(t1[0], abs=1e-12)
            for x, y in ((a.q, b.q), (a.v, b.v), (a.a, b.a)):
                np.testing.assert_allclose(x[-1], y[0], atol=1e-9)
        # periodic: the end is the start mirrored (left and right legs swapped) one stride on
        end, start = parts[-1][1], parts[0][1]
        q_end = end.q[-1].copy()
        q_end[walk.root_x] -= walk.stride
        nu, sites = len(walk.robot.actuated_joints), len(walk.sites)
        none = (np.zeros((1, nu)), np.zeros((1, sites, 2)), np.zeros((1, sites), dtype=bool))
        qm, vm, am, *_ = walk.mirror(start.q[:1], start.v[:1], start.a[:1], *none)
        np.testing.assert_allclose(q_end, qm[0], atol=1e-9)
        np.testing.assert_allclose(end.v[-1], vm[0], atol=1e-9)
        np.testing.assert_allclose(end.a[-1], am[0], atol=1e-9)
        legs = walk.robot.legs  # the planar mirror swaps the legs, joint by joint, signs unchanged
        model = walk.robot.pin_model
        for a, b in zip(legs["l"], legs["r"], strict=True):
            ia, ib = (model.joints[model.getJointId(n)].idx_q for n in (a, b))
            assert qm[0, ia] == start.q[0, ib] and qm[0, ib] == start.q[0, ia]


def test_the_repeated_plan_is_continuous_where_periods_meet(cycle):
    p = cycle.initial_guess()
    arrays = cycle.plan_arrays(p, periods=4)
    t, q = arrays["t"], arrays["q"]
    assert np.all(np.diff(t) > 0)
    assert t[-1] == pytest.approx(4 * cycle.duration(p))
    # the largest change of q between two samples, at the period boundaries and elsewhere
    steps = np.abs(np.diff(q, axis=0)).max(axis=1)
    boundary = np.searchsorted(t, cycle.duration(p) * np.arange(1, 4)) - 1
    assert steps[boundary].max() < 1.5 * np.delete(steps, boundary).max()
    # the swing foot leaves and lands where the phases expect it: at rest
    walk = cycle.walk
    for seg, pj in zip(cycle.segments, cycle.local(p), strict=True):
        if walk.segments[cycle.segments.index(seg)].kind != "single_support":
            continue
        z = seg.spline(seg.grid).evaluate(pj, jacobian=False)[0]
        for k in (0, -1):
            np.testing.assert_allclose(z[1][k, 3:], 0.0, atol=1e-12)  # ankle velocity
            np.testing.assert_allclose(z[2][k, 3:], 0.0, atol=1e-12)  # and acceleration


def _check_directional_derivatives(fm, rng, domain: bool = True):
    """f, c (and the domain (23)) along a random direction near the initial guess: the chained
    Jacobians against central differences."""
    p = _perturbed(fm, rng, 0.02)
    e = fm.evaluate(p)
    direction = fm.scale() * rng.standard_normal(p.size) * 1e-3
    eps = 1e-3
    plus, minus = fm.evaluate(p + eps * direction, False), fm.evaluate(p - eps * direction, False)
    assert (plus.f - minus.f) / (2 * eps) == pytest.approx(e.df @ direction, rel=1e-5)
    dc = (plus.c - minus.c) / (2 * eps)
    assert np.abs(dc - e.dc @ direction).max() < 1e-4 * max(np.abs(dc).max(), 1.0)
    # the criterion's kink terms (what the SQP models exactly): every segment's, in the cycle's p
    k, kp, km = e.kinks, fm.evaluate(p + eps * direction).kinks, fm.evaluate(p - eps * direction).kinks
    de = (kp.values - km.values) / (2 * eps)
    assert np.abs(de - k.jacobian @ direction).max() < 1e-4 * max(np.abs(de).max(), 1e-9)
    np.testing.assert_allclose((k.jacobian.T @ k.slopes)[:-1], e.df[:-1], rtol=1e-9, atol=1e-12)
    if domain:
        D = fm.domain(p)[1]
        dp, dm = fm.domain(p + eps * direction, False)[0], fm.domain(p - eps * direction, False)[0]
        np.testing.assert_allclose((dp - dm) / (2 * eps), D @ direction, atol=1e-9)


def test_cycle_derivatives_match_central_differences(cycle, rng):
    _check_directional_derivatives(cycle, rng)


def test_the_weight_moves_between_feet_without_a_jump_at_the_switches(walked):
    """QP (14)'s load caps on the optimized walk: the foot that lands takes over from ~2 f_min,
    the one that lifts off is down to it (where (14) is feasible, as it is at a solution)."""
    run, arrays, _, _ = walked
    walk = run.formulation.walk
    weight = run.formulation.robot.total_mass * GRAVITY
    fz, seg, sites = arrays["contact_forces"][:, :, 1], arrays["segment"], list(walk.sites)
    ds = walk.segments[0].phase
    landing, lifting = ds.transfer
    least = 2 * walk.f_min + SLACK * weight
    first, last = np.flatnonzero(seg == 0)[[0, -1]]
    load = {s: fz[:, [sites.index(f"heel_{s}"), sites.index(f"toe_{s}")]].sum(axis=1) for s in "lr"}
    assert load[landing][first] <= least * (1 + 1e-6)
    assert load[lifting][last] <= least * (1 + 1e-6)
    assert load[lifting][last + 1] == 0.0  # the next sample is in single support: that foot is off
    assert np.all(arrays["contact_active"][seg == 1][:, [sites.index(f"heel_{lifting}")]] == 0)


def test_slip_counts_each_contact_from_where_it_began():
    """A foot that lands elsewhere each step has not slipped; one that drifts while on the floor has."""
    T = 6
    pos = np.zeros((T, 3))
    pos[3:, 0] = 0.6  # stepped 0.6 m on while off the floor
    pos[5, 0] = 0.601  # then drifted 1 mm on it
    planned = np.array([1, 1, 0, 1, 1, 1], dtype=bool)
    sim = SimResult(
        *([None] * 10),
        site_positions={"toe": pos},
        wall_seconds=1.0,
        controller="qp",
        controller_failures=0,
        timestep=1e-3,
    )
    assert sim.slip("toe", planned) == pytest.approx(0.001)
    assert sim.slip("toe") == pytest.approx(0.601)  # a plan that never switches: from the start


def test_a_plan_says_which_contacts_are_on_the_floor_between_its_samples():
    t = np.array([0.0, 1.0, 2.0])
    active = np.array([[1, 1], [1, 1], [1, 0]], dtype=bool)
    plan = Plan(t, *(np.zeros((3, 1)) for _ in range(4)), sites=("a", "b"), active=active)
    assert plan.switches
    on = plan.active_at(np.array([0.0, 1.0, 1.5, 2.0]))
    np.testing.assert_array_equal(on[:, 1], [True, True, False, False])  # the switch after t = 1
    assert not dataclasses.replace(plan, active=None).switches


@pytest.fixture(scope="module")
def walked(shipped_run, walk_task):
    """The shipped walk optimized, and its plan over two cycles simulated in MuJoCo."""
    from mjtraj.run import trajectory_arrays

    run = shipped_run("planar_walk")
    arrays = trajectory_arrays(run, periods=walk_task.walk.simulated_cycles * 2 // walk_task.walk.steps)
    block, result = validate_plan(run.formulation.robot, arrays, walk_task.validation)
    return run, arrays, block, result


def test_the_shipped_walk_converges_at_its_speed(walked, walk_task):
    run, arrays, _, _ = walked
    summary = run.summary()
    w = summary["walk"]
    assert summary["status"] == "converged"
    assert summary["out_of_domain_evaluations"] == 0
    assert summary["path_violation"] < 1e-12  # the stance feet stay put, by construction
    lo, hi = walk_task.walk.double_support_fraction_bounds
    step_time = walk_task.walk.step / walk_task.walk.speed
    assert lo * step_time - 1e-9 <= w["double_support_time"] <= hi * step_time + 1e-9
    assert w["double_support_time"] + w["single_support_time"] == pytest.approx(step_time)
    assert sum(s["energy"] for s in w["segments"]) == pytest.approx(summary["energy"], rel=1e-9)
    weight = run.formulation.robot.total_mass * GRAVITY
    assert w["cost_of_transport"] == pytest.approx(summary["energy"] / (weight * w["distance"]))
    assert arrays["t"][-1] == pytest.approx(4 * step_time)  # two cycles of two steps


def test_two_simulated_cycles_walk_and_do_not_fall(walked):
    _, _, block, result = walked
    assert block["controller_failures"] == 0
    assert block["base_position_error_max"] < 0.01  # m: height and progress as planned
    assert block["base_orientation_error_max"] < 0.05  # rad: upright
    assert block["distance_simulated"] == pytest.approx(4 * 0.3, abs=0.01)
    assert block["energy_relative_error"] < 0.05
    assert block["energy_per_metre_simulated"] == pytest.approx(block["energy_simulated"] / block["distance_simulated"])
    assert len(block["segments"]) == 8
    for seg in block["segments"]:  # each phase, planned vs simulated
        assert seg["contact_force_rms_error"] < 0.15 and seg["tracking_rms"] < 0.01
    # the torso stays up over the whole simulation, not only at the samples compared
    assert np.all(result.sim.q[:, 1] > 0.55)


def test_two_simulated_cycles_pass_every_bound_of_the_task(walked):
    _, _, block, _ = walked
    assert block["passed"] and block["failed"] == []
    assert block["cop_error_max"] < 0.03 and block["contact_force_rms_error"] < 0.01


def test_the_simulation_starts_under_the_planned_loads_and_keeps_the_swing_foot_on_its_path(walked):
    """The simulation starts with each contact compressed by its planned load (preload), so the
    first steps carry the planned forces; the swing foot follows its planned path in the world
    (the base is off its plan by a fraction of a mm) and meets the floor when planned."""
    import mujoco

    run, _, block, result = walked
    sim, plan = result.sim, result.plan
    m = run.formulation.robot.mj_model
    weight = run.formulation.robot.total_mass * GRAVITY
    site_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in plan.sites]
    body_of = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.site_bodyid[s]) for s in site_ids]
    f_plan = plan.at(sim.t[:5], plan.forces)[:, :, -1]
    per_body = np.stack([f_plan[:, [b == name for b in body_of]].sum(axis=1) for name in sim.bodies], axis=1)
    assert np.abs(sim.force[:5, :, 2] - per_body).max() < 0.01 * weight
    assert 0.0 < sim.preload_shift < 1e-3  # m or rad: µm at the contacts
    d = mujoco.MjData(m)
    q_plan, on = plan.at(sim.t, plan.q), plan.active_at(sim.t)
    planned = np.zeros((len(sim.t), len(site_ids), 3))
    for k in range(len(sim.t)):
        d.qpos[:] = q_plan[k]
        mujoco.mj_kinematics(m, d)
        planned[k] = d.site_xpos[site_ids]
    simulated = np.stack([sim.site_positions[s] for s in plan.sites], axis=1)
    assert np.linalg.norm(simulated - planned, axis=2)[~on].max() < 1e-3  # m, over four swings
    assert block["unplanned_contact_time"] < 0.02 and block["unplanned_liftoff_time"] < 0.01


def test_a_foot_the_plan_has_lifted_has_no_planned_cop(walked):
    """At a lift-off instant the plan's last double-support sample still loads the foot, while the
    controller (Plan.active_at) has switched to single support: the CoP of that step is not
    judged, however far off it is. Off-plan contact there is what unplanned_contact_time is for."""
    import mujoco

    from mjtraj.sim.validation import metrics

    run, _, block, result = walked
    sim, plan = result.sim, result.plan
    robot = run.formulation.robot
    m = robot.mj_model
    site_body = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.site_bodyid[m.site(s).id]) for s in plan.sites]
    on = plan.active_at(sim.t)
    load = plan.at(sim.t, plan.forces)[:, :, -1]
    weight = robot.total_mass * GRAVITY
    spoilt = sim.cop_x.copy()
    force = sim.force.copy()
    hits = 0
    for j, body in enumerate(sim.bodies):
        mine = [i for i, b in enumerate(site_body) if b == body]
        lifted = ~on[:, mine].any(axis=1) & (load[:, mine].sum(axis=1) > 0.01 * weight)
        spoilt[lifted, j] += 0.5  # m: off the foot
        force[lifted, j, 2] = np.maximum(force[lifted, j, 2], 0.05 * weight)
        hits += int(lifted.sum())
    assert hits >= 4  # every lift-off of two cycles
    out = metrics(robot, plan, dataclasses.replace(sim, cop_x=spoilt, force=force))
    assert out["cop_error_max"] == pytest.approx(block["cop_error_max"])


def test_without_the_velocity_product_the_unloading_foot_leaves_the_floor_early(walked, walk_task):
    """MuJoCo's contact acts on J q̈ and leaves out J̇ q̇: on the rear leg, which moves while its
    foot stands, J̇ q̇ lifts the toe out of the floor once its load falls under J̇ q̇ / R (~45 N
    per corner here), while the plan still has it loaded; the CoP of that foot then jumps to
    its heel. SimOptions.velocity_product puts the term back (the test above)."""
    run, arrays, _, _ = walked
    options = SimOptions(velocity_product=False)
    result = validate(run.formulation.robot, Plan.from_arrays(arrays), options, walk_task.validation.thresholds)
    assert result.metrics["cop_error_max"] > 0.1  # m: about the distance from heel to toe


# --- the humanoid's walk ------------------------------------------------------------------------
HUMANOID_WALK = ROOT / "tasks" / "humanoid_walk.toml"


@pytest.fixture(scope="module")
def humanoid_cycle():
    return build_formulation(load_task(HUMANOID_WALK))


def test_humanoid_walk_is_continuous_at_the_switch_and_periodic_mirrored(humanoid_cycle, rng):
    """q, v, a (pinocchio's, the free flyer's in the tangent space) equal at the switch, and the
    end of the half cycle is its start mirrored in the sagittal plane, one step on (1e-9)."""
    fm, walk = humanoid_cycle, humanoid_cycle.walk
    for p in (fm.initial_guess(), _perturbed(fm, rng, 0.02)):
        parts = fm.segment_motion(p)
        (_, a, _), (_, b, _) = parts
        for x, y in ((a.q, b.q), (a.v, b.v), (a.a, b.a)):
            np.testing.assert_allclose(x[-1], y[0], atol=1e-9)
        first, last = parts[0][1], parts[-1][1]
        none = np.zeros((1, 8, 3)), np.ones((1, 8), dtype=bool)
        q, v, acc, _, _, _ = walk.mirror(first.q[:1], first.v[:1], first.a[:1], np.zeros((1, 12)), *none)
        np.testing.assert_allclose(walk.moved_on(q, walk.stride), last.q[-1:], atol=1e-9)
        np.testing.assert_allclose(v, last.v[-1:], atol=1e-9)
        np.testing.assert_allclose(acc, last.a[-1:], atol=1e-9)


def test_the_sagittal_mirror_is_a_symmetry_of_the_humanoids_dynamics(humanoid_cycle, rng):
    """RNEA of a mirrored motion is the mirrored RNEA: the leg torques swap sides with the signs of
    their axes (what the repeated plan's torques use), the base wrench mirrors."""
    import pinocchio as pin

    fm, walk = humanoid_cycle, humanoid_cycle.walk
    robot = fm.robot
    model, data = robot.pin_model, robot.pin_model.createData()
    s = fm.segment_motion(_perturbed(fm, rng, 0.02))[1][1]
    va = robot.actuated_v_index
    for i in (0, 7, 19):
        q, v, a = s.q[i : i + 1], s.v[i : i + 1], s.a[i : i + 1]
        tau = pin.rnea(model, data, q[0], v[0], a[0])
        none = np.zeros((1, 8, 3)), np.ones((1, 8), dtype=bool)
        qm, vm, am, um, _, _ = walk.mirror(q, v, a, tau[va][None], *none)
        tau_m = pin.rnea(model, data, qm[0], vm[0], am[0])
        np.testing.assert_allclose(tau_m[va], um[0], atol=1e-8 * np.abs(tau).max())
        np.testing.assert_allclose(tau_m[:6], tau[:6] * np.array([1, -1, 1, -1, 1, -1]), atol=1e-8 * np.abs(tau).max())


def test_humanoid_cycle_derivatives_match_central_differences(humanoid_cycle, rng):
    _check_directional_derivatives(humanoid_cycle, rng, domain=False)


@pytest.mark.slow
def test_the_humanoid_walks_two_cycles_in_mujoco(tmp_path):
    """mjtraj run tasks/humanoid_walk.toml: optimized (about 2 min) and tracked for two cycles:
    it walks 0.8 m upright on its plan, and every bound holds."""
    import json

    from mjtraj.cli import main

    out = tmp_path / "hw"
    main(["run", str(HUMANOID_WALK), "-o", str(out), "-q"])
    report = json.loads((out / "report.json").read_text())
    v = report["validation"]
    assert report["optimization"]["status"] == "converged"
    assert v["passed"] and v["failed"] == []
    assert v["distance_simulated"] == pytest.approx(0.8, abs=0.01)
    assert v["base_position_error_max"] < 0.01 and v["base_orientation_error_max"] < 0.05


@pytest.mark.slow
def test_a_walk_from_rest_to_rest_converges_and_stops(walk_task):
    """periodic = false: one step from standing to standing (at 0.25 m/s, pelvis rest states
    given), converged, at rest at both ends, the stance feet in place."""
    from mjtraj.optimize import optimize
    from mjtraj.task import PelvisSpec

    walk = dataclasses.replace(walk_task.walk, periodic=False, speed=0.25)
    pelvis = PelvisSpec(start=(0.15, 0.58, 0.0), end=(0.34, 0.58, 0.0))
    run = optimize(dataclasses.replace(walk_task, walk=walk, pelvis=pelvis))
    assert run.result.status == "converged" and run.result.out_of_domain == 0
    assert run.verification.path_violation < 1e-12
    parts = run.formulation.segment_motion(run.result.x)
    start, end = parts[0][1], parts[-1][1]
    for s, k in ((start, 0), (end, -1)):
        np.testing.assert_allclose(s.v[k], 0.0, atol=1e-12)
        np.testing.assert_allclose(s.a[k], 0.0, atol=1e-12)
    np.testing.assert_allclose(start.q[0][:3], pelvis.start, atol=1e-12)
    np.testing.assert_allclose(end.q[-1][:3], pelvis.end, atol=1e-12)


def test_a_walks_run_directory_reports_each_phase_and_records_the_switches(walked, walk_task, tmp_path):
    """write_run on the shipped walk: report.md has the walk's timing and cost of transport and a
    planned-vs-simulated row per simulated phase; the recording has each foot's planned contact
    state, and no planned CoP while a foot is off the floor."""
    from mjtraj.run import write_run
    from tests.test_recording import _columns

    run = walked[0]
    out = tmp_path / "walk"
    write_run(walk_task, run, out)
    report = (out / "report.md").read_text()
    assert "## Walk" in report and "cost of transport" in report
    assert report.count("| double_support | ") == 1 + 4 and report.count("| single_support | ") == 1 + 4
    cols = _columns(out / "recording.rrd")
    on = np.array([v[0] for v in cols["/plots/contact_state/foot_l/planned"]["Scalars:scalars"]])
    cop = np.array([v[0] if v else np.nan for v in cols["/plots/cop/foot_l/planned"]["Scalars:scalars"]])
    assert set(np.unique(on)) == {0.0, 1.0}
    assert len(on) == len(cop) and np.all(np.isnan(cop[on == 0.0]))


def test_each_scheduled_controller_has_its_swing_references_at_the_steps_it_controls(walked):
    """A walk's controllers (one per contact state) compute their swing feet's planned poses at
    their own steps only: there they equal the computation at every step, and the schedule's
    segments give every step to the controller that has its references."""
    import mujoco

    from mjtraj.sim.controllers import References, Scheduled, WholeBodyQP, _actuated
    from mjtraj.sim.simulation import contact_model

    run, arrays, _, _ = walked
    robot = run.formulation.robot.nominal
    plan = Plan.from_arrays(arrays).in_mujoco(robot)
    options = SimOptions()
    m = contact_model(robot, 1.0, options)
    d = mujoco.MjData(m)
    times = plan.t[0] + options.timestep * np.arange(int(round(plan.duration / options.timestep)) + 1)
    scheduled = Scheduled(WholeBodyQP)
    scheduled.reset(robot, m, d, plan, times)
    owner = np.full(times.size, -1)
    for start, stop, controller in scheduled.segments(times.size):
        owner[start:stop] = scheduled._controllers.index(controller)
    assert np.all(owner >= 0)
    every, swinging = References.of(plan, times), 0
    for j, controller in enumerate(scheduled._controllers):
        np.testing.assert_array_equal(controller.steps, np.flatnonzero(owner == j))
        for s, name in enumerate(controller.swing):
            swinging += 1
            _, _, pos, quat, twist = WholeBodyQP._swing_reference(m, name, _actuated(m)[1], every)
            for mine, full in ((controller.qp.swing_pos, pos), (controller.qp.swing_quat, quat)):
                np.testing.assert_array_equal(mine[s, controller.steps], full[controller.steps])
            np.testing.assert_array_equal(controller.qp.swing_twist[s, controller.steps], twist[controller.steps])
    assert swinging == 2  # the planar walk's two single supports, a swing foot each
