"""MuJoCo validation (docs/validation.md): the simulated contact forces are MuJoCo's, a standing robot
carries m g, the shipped plans pass their thresholds, and a spoiled plan fails them."""

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjtraj.contact import GRAVITY, ContactDynamics
from mjtraj.model import load_robot
from mjtraj.run import trajectory_arrays
from mjtraj.sim.plan import Plan
from mjtraj.sim.simulation import SimOptions, contact_model, simulate
from mjtraj.sim.stepping import add_velocity_product, record_contacts
from mjtraj.sim.validation import validate
from mjtraj.task import ValidationSpec

BIPED = Path(__file__).resolve().parents[1] / "robots" / "planar_biped.toml"
SITES = ("heel_l", "toe_l", "heel_r", "toe_r")
THRESHOLDS = ValidationSpec().thresholds


@pytest.fixture(scope="module")
def biped():
    return load_robot(BIPED)


def standing_plan(robot, duration=1.0) -> Plan:
    """The 'stand' keyframe held still, with the forces and torques of QP (14)."""
    q = np.array(robot.mj_model.key("stand").qpos)
    zero = np.zeros((1, robot.mj_model.nv))
    sol = ContactDynamics(robot, SITES, mu=0.8, f_min=10.0).solve(q[None], zero, zero, derivatives=False)
    f = sol.f.reshape(1, len(SITES), 2)
    two = np.zeros((2, robot.mj_model.nv))
    return Plan(
        np.array([0.0, duration]),
        np.vstack([q, q]),
        two,
        two,
        np.vstack([sol.u, sol.u]),
        SITES,
        np.vstack([f, f]),
        0.8,
        10.0,
    )


def test_recorded_contact_forces_are_mj_contactForce(biped):
    """The contacts the simulation's loop records after a step (its force read from efc_force) are
    what mj_contactForce returns, contact by contact."""
    m = contact_model(biped, 0.8, SimOptions())
    d = mujoco.MjData(m)
    d.qpos[:] = m.key("stand").qpos
    for _ in range(30):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    assert d.ncon >= 4
    geoms, _, frames, forces = record_contacts(m, d)
    assert len(forces) == d.ncon
    wrench = np.zeros(6)
    for i in range(d.ncon):
        mujoco.mj_contactForce(m, d, i, wrench)
        np.testing.assert_allclose(forces[i], wrench[:3], atol=1e-12)
        np.testing.assert_array_equal(geoms[i], d.contact.geom[i])
        np.testing.assert_array_equal(frames[i], d.contact.frame[i])


@pytest.mark.parametrize("controller", ["qp", "pd"])
def test_static_double_support_held_for_one_second_carries_the_weight(biped, controller):
    """Both controllers hold the standing keyframe for 1 s at 1 ms steps: the simulated vertical
    force is m g within 1 % (last 0.5 s), no foot slips 2 mm, no torque clips, posture held."""
    plan = standing_plan(biped)
    result = simulate(biped, plan, SimOptions(controller=controller))
    late = result.t >= 0.5
    weight = biped.total_mass * GRAVITY
    vertical = result.force[late, :, 2].sum(axis=1)
    assert np.mean(vertical) == pytest.approx(weight, rel=0.01)
    assert np.all(np.abs(vertical - weight) < 0.01 * weight)  # at every step, not only on average
    assert abs(result.force[late, :, 0].sum(axis=1).mean()) < 1e-3 * weight  # no net horizontal force
    assert max(result.slip(s) for s in SITES) < 2e-3
    assert not result.clipped.any() and result.controller_failures == 0
    np.testing.assert_allclose(result.q[-1][3:], plan.q[0][3:], atol=0.02)


def test_planned_and_simulated_forces_per_point_agree_when_standing(biped):
    """The corners of each box foot gather at its heel and toe: the simulated heel/toe forces of a
    still robot add up per foot to the planned ones within 2 % of m g."""
    plan = standing_plan(biped)
    result = validate(biped, plan, SimOptions(), THRESHOLDS)
    assert result.sim.points == SITES
    assert result.passed, result.summary()["failed"]
    weight = biped.total_mass * GRAVITY
    late = result.sim.t >= 0.5
    for foot, idx in (("foot_l", [0, 1]), ("foot_r", [2, 3])):
        sim = result.sim.point_force[late][:, idx].sum(axis=1)[:, [0, 2]].mean(axis=0)
        planned = plan.forces[0, idx].sum(axis=0)
        np.testing.assert_allclose(sim, planned, atol=0.02 * weight, err_msg=foot)


def test_simulation_leaves_the_robot_model_as_it_found_it(biped):
    before = (biped.mj_model.opt.timestep, biped.mj_model.geom_friction.copy(), biped.mj_model.geom_solref.copy())
    simulate(biped, standing_plan(biped, 0.01), SimOptions(mu=0.3, timestep=2e-3))
    assert biped.mj_model.opt.timestep == before[0]
    np.testing.assert_array_equal(biped.mj_model.geom_friction, before[1])
    np.testing.assert_array_equal(biped.mj_model.geom_solref, before[2])


@pytest.mark.parametrize("name", ["planar_double_support", "planar_single_support"])
def test_shipped_planar_tasks_pass_the_validation(name, shipped_run, biped):
    """Each shipped task's plan tracked by the whole-body QP: the thresholds of issue 4 hold, and
    every threshold of the task's [validation] section too."""
    run = shipped_run(name)
    plan = Plan.from_arrays(trajectory_arrays(run))
    task_spec = ValidationSpec()  # the shipped tasks keep the defaults
    result = validate(biped, plan, SimOptions(controller="qp"), task_spec.thresholds)
    v = result.summary()
    assert v["contact_force_rms_error"] <= 0.05
    assert v["slip_max"] <= 2e-3
    assert v["friction_usage_max_simulated"] <= 1 + 1e-9
    assert v["energy_relative_error"] <= 0.05
    assert v["tracking_rms"] <= 0.01
    assert v["controller_failures"] == 0 and v["torque_clips"] == 0
    assert result.passed, v["failed"]


def test_a_plan_with_scaled_torques_fails(shipped_run, biped):
    """Torques × 0.8: with feedforward + PD the robot is not where the plan says, and with either
    controller the planned energy is no longer what the motors spend: the check fails."""
    plan = Plan.from_arrays(trajectory_arrays(shipped_run("planar_double_support")))
    spoiled = dataclasses.replace(plan, u=0.8 * plan.u)
    for controller in ("pd", "qp"):
        v = validate(biped, spoiled, SimOptions(controller=controller), THRESHOLDS).summary()
        assert not v["passed"] and "energy_relative_error" in v["failed"], (controller, v["failed"])
    v = validate(biped, spoiled, SimOptions(controller="pd"), THRESHOLDS).summary()
    assert "contact_force_rms_error" in v["failed"]


def test_a_floor_more_slippery_than_planned_fails(shipped_run, biped):
    """The double-support plan leans on friction up to μ = 0.8; on a floor of μ = 0.15 the feet
    slide and the validation fails on slip and forces, while μ = 0.8 itself passes."""
    plan = Plan.from_arrays(trajectory_arrays(shipped_run("planar_double_support")))
    v = validate(biped, plan, SimOptions(mu=0.15), THRESHOLDS).summary()
    assert not v["passed"]
    assert v["slip_max"] > 2e-3 and {"slip_max", "contact_force_rms_error"} <= set(v["failed"])
    assert validate(biped, plan, SimOptions(mu=0.8), THRESHOLDS).passed


def test_the_compiled_loop_reads_mjdata_where_the_bindings_do(biped):
    """The offsets the compiled loop reads mjData's arena at (mujoco.introspect's layout) pass the
    check against the bindings' own values with contacts present; an offset one int off fails it
    with a one-line error instead of reading the wrong memory."""
    from mjtraj.sim.mjc import Layout

    m = contact_model(biped, 0.8, SimOptions())
    d = mujoco.MjData(m)
    d.qpos[:] = m.key("stand").qpos
    mujoco.mj_forward(m, d)
    assert d.ncon
    layout = Layout.of_installed()
    layout.check(m, d)
    for field in ("ncon", "contact", "efc_aref", "efc_force", "size", "pos", "frame", "geom", "efc_address"):
        with pytest.raises(RuntimeError, match="layout differs"):
            dataclasses.replace(layout, **{field: getattr(layout, field) + 4}).check(m, d)


def test_the_loop_gives_the_same_run_where_it_hands_steps_to_python(biped, monkeypatch):
    """The compiled loop stops where a step needs Python and goes on from there: a contact record
    with room for one contact (grown at every stop) gives the same simulation bit for bit, and a
    QP controller whose active set never settles a step (piqp solves all of them, no fallback)
    gives the active set's steps within piqp's tolerance."""
    import functools

    from mjtraj.sim import simulation, stepping
    from mjtraj.sim.controllers import WholeBodyQP

    plan = standing_plan(biped, duration=0.3)
    reference = simulate(biped, plan)
    assert reference.kkt_steps == len(reference.t) and reference.controller_failures == 0
    empty = stepping.empty_record
    monkeypatch.setattr(stepping, "empty_record", lambda T, m, capacity: empty(T, m, 1))
    cramped = simulate(biped, plan)
    np.testing.assert_array_equal(cramped.q, reference.q)
    np.testing.assert_array_equal(cramped.point_force, reference.point_force)
    monkeypatch.setattr(stepping, "empty_record", empty)
    monkeypatch.setitem(simulation.CONTROLLERS, "qp", functools.partial(WholeBodyQP, active_set_rounds=0))
    by_piqp = simulate(biped, plan)
    assert by_piqp.kkt_steps == 0 and by_piqp.controller_failures == 0
    np.testing.assert_allclose(by_piqp.q, reference.q, atol=1e-6)
    np.testing.assert_allclose(by_piqp.force, reference.force, atol=1e-2 * biped.total_mass)


@pytest.mark.parametrize("torque_scale", [1.0, 0.2])
def test_qp_controller_active_set_solve_is_piqps_optimum(shipped_run, biped, torque_scale):
    """Where the controller's active-set KKT solves settle a step, they give the QP's solution:
    the same as piqp's on the same problem, at states along the single-support plan. With the
    motors' peak torque at a fifth, torque rows are active at half the states (the working set
    is not empty), and each solve starts from the last state's active set, as in a simulation."""
    from mjtraj.sim.controllers import WholeBodyQP

    plan = Plan.from_arrays(trajectory_arrays(shipped_run("planar_single_support")))
    m = contact_model(biped, 0.8, SimOptions())
    d = mujoco.MjData(m)
    times = plan.t[::40]
    controller = WholeBodyQP(settings={"eps_abs": 1e-10, "eps_rel": 1e-10})
    weak = dataclasses.replace(
        biped, motors=dataclasses.replace(biped.motors, torque_max=torque_scale * biped.motors.torque_max)
    )
    controller.reset(weak, m, d, plan, times)
    compared = active = 0
    for k in range(len(times)):
        d.qpos[:], d.qvel[:] = plan.q[40 * k] + 1e-3, plan.v[40 * k]  # a little off the plan
        mujoco.mj_step1(m, d)
        controller.build(m, d, k)  # the QP's matrices at this state
        shortcut = controller.solve_active_set()  # from the last state's working set, as in a simulation
        if shortcut is None:
            continue
        # the forces' weight w_f = 1e-5 is weak: the objective barely moves with f, and piqp's 1e-10
        # tolerance leaves f uncertain by ~1e-4 N; the shortcut is feasible and no worse than piqp's
        ref = controller.solve_piqp()
        qp = controller.qp
        P, c, A, G = controller._P, qp.c, qp.A, qp.G
        cost, cost_ref = (0.5 * x @ P @ x + c @ x for x in (shortcut, ref))
        np.testing.assert_allclose(A @ shortcut, qp.b, atol=1e-8)
        assert np.all(G @ shortcut >= qp.h_l - 1e-8) and np.all(G @ shortcut <= qp.h_u + 1e-8)
        assert cost <= cost_ref + 1e-10 * (1.0 + abs(cost_ref))
        nv = m.nv
        np.testing.assert_allclose(shortcut[:nv], ref[:nv], atol=1e-6, rtol=1e-6)
        np.testing.assert_allclose(shortcut[nv:], ref[nv:], atol=1e-3, rtol=1e-6)
        compared += 1
        active += qp.working.any()
    assert compared >= len(times) // 2
    if torque_scale < 1.0:
        assert active >= len(times) // 3


def test_the_velocity_product_is_each_contact_points_jdot_qdot(biped, rng):
    """MuJoCo's soft contact sets J q̈ = a_ref - R f at each contact row, though the point's
    acceleration is J q̈ + J̇ q̇. add_velocity_product subtracts J̇ q̇ from a_ref, row by row in
    the contact frame. Checked against J̇ q̇ by differences: the Jacobian of the same material
    point of the foot at q and at q + h q̇, with the planar biped's legs moving while its feet
    stay on the floor, where the term is not small."""
    m = contact_model(biped, 0.8, SimOptions())
    d = mujoco.MjData(m)
    d.qpos[:] = m.key("stand").qpos
    mujoco.mj_forward(m, d)
    # velocities that move no foot: the null space of the feet's Jacobians
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    rows = []
    for foot in ("foot_l", "foot_r"):
        mujoco.mj_jacBody(m, d, jacp, jacr, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, foot))
        rows += [jacp[0].copy(), jacp[2].copy(), jacr[1].copy()]
    null = np.linalg.svd(np.array(rows))[2][-3:]
    d.qvel[:] = null.T @ rng.normal(0.0, 3.0, 3)  # joint speeds of a few rad/s, as in a walk
    mujoco.mj_fwdPosition(m, d)
    mujoco.mj_fwdVelocity(m, d)
    assert d.ncon == 8  # the two box soles' corners
    aref = d.efc_aref.copy()
    add_velocity_product(m, d)
    h = 1e-7
    moved = mujoco.MjData(m)
    moved.qpos[:] = d.qpos
    mujoco.mj_integratePos(m, moved.qpos, d.qvel, h)
    mujoco.mj_kinematics(m, moved)
    mujoco.mj_comPos(m, moved)
    largest = 0.0
    for i in range(d.ncon):
        con = d.contact[i]
        a = con.efc_address
        foot = int(m.geom_bodyid[con.geom[1]])
        assert m.geom_bodyid[con.geom[0]] == 0  # geom1 is the floor: the foot's point is geom2's
        local = d.xmat[foot].reshape(3, 3).T @ (con.pos - d.xpos[foot])
        J0, J1 = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, J0, None, con.pos, foot)
        mujoco.mj_jac(m, moved, J1, None, moved.xpos[foot] + moved.xmat[foot].reshape(3, 3) @ local, foot)
        term = con.frame.reshape(3, 3) @ ((J1 - J0) @ d.qvel / h)
        np.testing.assert_allclose(aref[a : a + 3] - d.efc_aref[a : a + 3], term, atol=1e-5)
        largest = max(largest, abs(term[0]))
    assert largest > 0.1  # m/s², normal: comparable to R f of a corner carrying a few newtons
