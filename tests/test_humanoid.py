"""The 3D humanoid (issue 7, first part): its model, the free-joint conventions between the two
engines in the simulation, and standing still with both controllers."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjtraj.contact import GRAVITY, ContactDynamics
from mjtraj.ik.spatial_stance import SpatialFeet
from mjtraj.model import load_robot
from mjtraj.sim.plan import Plan
from mjtraj.sim.simulation import SimOptions
from mjtraj.sim.validation import validate
from mjtraj.task import ValidationSpec

ROOT = Path(__file__).resolve().parents[1]
CORNERS = tuple(f"{c}_{s}" for s in "lr" for c in ("front_left", "front_right", "back_left", "back_right"))


def standing(robot, f_min=10.0):
    """The stand keyframe (pinocchio's q) with QP (14)'s forces (8, 3) and torques at rest."""
    q = robot.to_pinocchio(robot.mj_model.key("stand").qpos)
    return (q, *ContactDynamics(robot, CORNERS, mu=0.8, f_min=f_min, dim=3).at_rest(q))


@pytest.fixture(scope="module")
def humanoid():
    return load_robot(ROOT / "robots" / "humanoid.toml")


def test_standing_keyframe_has_flat_soles_under_the_hips(humanoid):
    m = humanoid.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = m.key("stand").qpos
    mujoco.mj_kinematics(m, d)
    for site in CORNERS:
        assert abs(d.site(site).xpos[2]) < 1e-6, site
    for side, y in (("l", 0.07), ("r", -0.07)):
        np.testing.assert_allclose(d.site(f"ankle_{side}").xpos, [0.0, y, 0.08], atol=1e-6)
    assert humanoid.total_mass == pytest.approx(60.4)
    assert len(humanoid.actuated_joints) == 12 and humanoid.free_joints == ((0, 0),)


def test_forces_at_rest_carry_the_weight_inside_the_pyramid(humanoid):
    """QP (14) at rest: the corner forces sum to (0, 0, m g) (1e-9 of m g), each has f_z ≥ f_min
    and lies in the inscribed friction pyramid; the stance is symmetric."""
    _, f, u = standing(humanoid)
    weight = humanoid.total_mass * GRAVITY
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0, weight], atol=1e-9 * weight)
    assert np.all(f[:, 2] >= 10.0 - 1e-6)
    assert np.all(np.abs(f[:, :2]) <= 0.8 / np.sqrt(2) * f[:, 2][:, None] + 1e-6)
    np.testing.assert_allclose(f[:4].sum(axis=0), f[4:].sum(axis=0), atol=1e-6 * weight)  # symmetric stance
    assert u.shape == (12,)


@pytest.mark.parametrize("controller", ["qp", "pd"])
def test_humanoid_stands_for_one_second_in_mujoco(humanoid, controller):
    """The stand keyframe held at 1 ms steps, the plan in pinocchio's coordinates converted to
    MuJoCo's: simulated vertical force m g within 1 % at every step of the last 0.5 s, no
    slip, the posture held, every validation threshold met."""
    q, f, u = standing(humanoid)
    still = np.zeros((2, humanoid.pin_model.nv))
    plan = Plan(
        np.array([0.0, 1.0]), np.vstack([q, q]), still, still, np.vstack([u, u]), CORNERS, np.stack([f, f]), 0.8, 10.0
    )
    result = validate(humanoid, plan, SimOptions(controller=controller), ValidationSpec().thresholds)
    sim, weight = result.sim, humanoid.total_mass * GRAVITY
    late = sim.t >= 0.5
    vertical = sim.force[late, :, 2].sum(axis=1)
    assert np.all(np.abs(vertical - weight) < 0.01 * weight)
    assert result.metrics["slip_max"] < 1e-4 and result.metrics["controller_failures"] == 0
    np.testing.assert_allclose(sim.q[-1], humanoid.mj_model.key("stand").qpos, atol=2e-3)
    assert result.passed, result.summary()["failed"]


def test_point_jacobians_and_their_derivatives_match_pinocchio_and_differences(humanoid, rng):
    """SpatialPoint: J = pinocchio's LOCAL_WORLD_ALIGNED point Jacobian; dJ/dq = central
    differences of it along the tangent directions (pin.integrate), free flyer included."""
    import pinocchio as pin

    from mjtraj.kinematics import SpatialPoint

    model, data = humanoid.pin_model, humanoid.pin_model.createData()
    q = humanoid.to_pinocchio(humanoid.mj_model.key("stand").qpos)
    q[7:] += rng.uniform(-0.3, 0.3, 12)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)

    def jacobian(x, fid):
        pin.computeJointJacobians(model, data, x)
        pin.updateFramePlacements(model, data)
        return pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3].copy()

    for site in ("front_left_l", "back_right_r"):
        fid = humanoid.frame_id(site)
        p, J, dJ = SpatialPoint.from_model(model, fid).derivatives(q)
        np.testing.assert_allclose(J[0], jacobian(q, fid), atol=1e-14)
        step, fd = 1e-6, np.zeros((3, model.nv, model.nv))
        for k in range(model.nv):
            e = np.zeros(model.nv)
            e[k] = step
            fd[:, :, k] = (jacobian(pin.integrate(model, q, e), fid) - jacobian(pin.integrate(model, q, -e), fid)) / (
                2 * step
            )
        np.testing.assert_allclose(dJ[0], fd, atol=1e-8)


def test_contact_qp_14_in_3d_and_its_derivatives(humanoid, rng):
    """QP (14) with 3D corner forces: at rest the forces carry m g; in motion df, du,
    dt*/d(q, q̇, q̈) match central differences (q on the manifold)."""
    import pinocchio as pin

    model, nv = humanoid.pin_model, humanoid.pin_model.nv
    contact = ContactDynamics(humanoid, CORNERS, mu=0.8, f_min=5.0, dim=3)
    q = humanoid.to_pinocchio(humanoid.mj_model.key("stand").qpos)
    zero = np.zeros((1, nv))
    still = contact.solve(q[None], zero, zero, derivatives=False)
    weight = humanoid.total_mass * GRAVITY
    np.testing.assert_allclose(still.f[0].reshape(8, 3).sum(axis=0), [0, 0, weight], atol=1e-8 * weight)
    v, a = rng.normal(0, 0.2, nv), rng.normal(0, 0.5, nv)
    sol = contact.solve(q[None], v[None], a[None])
    assert sol.margin[0] < 0
    step = 1e-6
    fd = {"f": np.zeros((24, 3 * nv)), "u": np.zeros((12, 3 * nv)), "t": np.zeros(3 * nv)}
    for k in range(3 * nv):
        e = np.zeros(3 * nv)
        e[k] = step
        states = []
        for sign in (1.0, -1.0):
            d = sign * e
            states.append(
                ((pin.integrate(model, q, d[:nv]))[None], (v + d[nv : 2 * nv])[None], (a + d[2 * nv :])[None])
            )
        plus, minus = (contact.solve(*s, derivatives=False) for s in states)
        fd["f"][:, k] = (plus.f[0] - minus.f[0]) / (2 * step)
        fd["u"][:, k] = (plus.u[0] - minus.u[0]) / (2 * step)
        fd["t"][k] = (plus.margin[0] - minus.margin[0]) / (2 * step)
    np.testing.assert_allclose(sol.df[0], fd["f"], atol=1e-5 * weight)
    np.testing.assert_allclose(sol.du[0], fd["u"], atol=1e-6 * weight)
    np.testing.assert_allclose(sol.dmargin[0], fd["t"], atol=1e-3)


@pytest.fixture(scope="module")
def fixed_feet(humanoid):
    m = humanoid.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = m.key("stand").qpos
    mujoco.mj_kinematics(m, d)
    ankles = {s: d.site(f"ankle_{s}").xpos.copy() for s in "lr"}
    feet = {s: d.xmat[m.body(f"foot_{s}").id].reshape(3, 3).copy() for s in "lr"}
    return SpatialFeet(humanoid, ankles, feet)


def _pelvis_motion(t):
    """A smooth pelvis motion about the standing pose: (x, y, z, roll, pitch, yaw) and rates."""
    amp, w = np.array([0.03, 0.02, -0.02, 0.05, 0.04, 0.06]), np.array([1.0, 1.3, 0.7, 1.7, 0.9, 1.1])
    base = np.array([0.0, 0.0, 0.64, 0.0, 0.0, 0.0])
    t = np.asarray(t)[:, None]
    return base + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)


def test_the_margin_lp_on_a_degenerate_vertex_is_warm_started(humanoid, rng, monkeypatch):
    """With 3D corners the margin LP's optimum is a degenerate vertex: a corner that carries no
    tangential force ties its four pyramid facets (three independent), more rows than the LP has
    free unknowns. Kept as a basis, that active set solves the LP at nearby states as a KKT
    system: the second call solves none of them afresh (neither by the dual active-set method nor
    by piqp), and its margins and their gradients equal a fresh model's."""
    import pinocchio as pin

    from mjtraj import contact as contact_module

    model, nv = humanoid.pin_model, humanoid.pin_model.nv
    q0 = humanoid.to_pinocchio(humanoid.mj_model.key("stand").qpos)
    q = np.array([pin.integrate(model, q0, rng.normal(0, 0.01, nv)) for _ in range(4)])
    v, a = rng.normal(0, 0.2, (4, nv)), rng.normal(0, 0.5, (4, nv))
    warm = ContactDynamics(humanoid, CORNERS, mu=0.8, f_min=5.0, dim=3)
    unknowns = 3 * len(CORNERS) + 1  # the LP's: f / m g and t
    lps, afresh = [], []  # the LPs the dual active-set method solved; any LP by piqp
    dual, piqp = contact_module._on_dual_active_set, ContactDynamics._margin_lp

    def spy_dual(P, q, A, b, G, h):
        out = dual(P, q, A, b, G, h)
        if G.shape[-1] == unknowns:
            lps.extend((A[k], G[k], h[k], sol) for k, sol in enumerate(out[0]))
        return out

    def spy_piqp(self, *args):
        afresh.append(args)
        return piqp(self, *args)

    monkeypatch.setattr(contact_module, "_on_dual_active_set", spy_dual)
    monkeypatch.setattr(ContactDynamics, "_margin_lp", spy_piqp)
    warm.solve(q, v, a)
    assert len(lps) == 4 and not afresh  # the first call: every LP by the dual active-set method
    A_lp, G_lp, h_lp, lp = lps[0]
    tight = np.flatnonzero(np.abs(G_lp @ lp.x - h_lp) <= 1e-9)
    assert tight.size + A_lp.shape[0] > G_lp.shape[1]  # degenerate: more rows hold than unknowns
    moved = np.array([pin.integrate(model, qi, rng.normal(0, 1e-7, nv)) for qi in q])
    got = warm.solve(moved, v, a)
    assert len(lps) == 4 and not afresh  # the second: none afresh
    monkeypatch.setattr(contact_module, "_on_dual_active_set", dual)
    monkeypatch.setattr(ContactDynamics, "_margin_lp", piqp)
    fresh = ContactDynamics(humanoid, CORNERS, mu=0.8, f_min=5.0, dim=3).solve(moved, v, a)
    assert np.all(got.margin < 0)
    np.testing.assert_allclose(got.margin, fresh.margin, atol=1e-7)
    np.testing.assert_allclose(got.dmargin, fresh.dmargin, atol=1e-5)
    weight = humanoid.total_mass * GRAVITY
    np.testing.assert_allclose(got.f, fresh.f, atol=1e-7 * weight)


def dense(blocks, S: int, n: int) -> np.ndarray:
    """The (S, n, n, n) tensor of blocks [(rows, columns, T[:, rows, columns, columns])]."""
    out = np.zeros((S, n, n, n))
    for rows, cols, T in blocks:
        out[:, rows[:, None, None], cols[None, :, None], cols[None, None, :]] = T
    return out


def _dense_tensors(feet, theta):
    """forward_tensors with F2 as the tensor (S, 18, 18, 18)."""
    y, F1, F2, F3 = feet.forward_tensors(theta)
    return y, F1, dense(F2, theta.shape[0], 18), F3


def test_fixed_feet_forward_model_and_its_derivative_tensors(fixed_feet):
    """y = F(θ) holds the feet where they were put, and F1, F2, F3 (nested cross products; F3
    read along each axis) equal central differences of y, F1, F2."""
    theta = fixed_feet.theta(np.array([[0.02, 0.01, 0.64, 0.05, -0.03, 0.04]]))
    y, F1, F2, F3_along = _dense_tensors(fixed_feet, theta)
    F3 = np.stack([dense(F3_along(np.eye(18)[k][None]), 1, 18) for k in range(18)], axis=-1)
    for i, side in enumerate("lr"):
        np.testing.assert_allclose(y[0, 6 + 6 * i : 9 + 6 * i], fixed_feet.ankles[side], atol=1e-12)
    step, fd = 1e-6, [np.zeros((18,) * n) for n in (2, 3, 4)]
    for k in range(18):
        e = np.zeros(18)
        e[k] = step
        plus, minus = _dense_tensors(fixed_feet, theta + e)[:3], _dense_tensors(fixed_feet, theta - e)[:3]
        for n in range(3):
            fd[n][..., k] = (plus[n][0] - minus[n][0]) / (2 * step)
    for got, want in zip((F1, F2, F3), fd, strict=True):
        np.testing.assert_allclose(got[0], want, atol=1e-8)


def test_fixed_feet_joint_motion_and_its_jacobians(fixed_feet, humanoid):
    """Along a smooth pelvis motion the legs keep both feet in place (pinocchio's kinematics,
    1e-9 m); θ̇ and θ̈ equal time differences of θ(t); the Jacobians with respect to (z, ż, z̈)
    equal central differences (1e-7)."""
    import pinocchio as pin

    t = np.array([0.3, 0.8, 1.4])
    z, zd, zdd = _pelvis_motion(t)
    motion = fixed_feet.motion(z, zd, zdd)
    model, data = humanoid.pin_model, humanoid.pin_model.createData()
    for q in fixed_feet.to_pinocchio(motion.q):
        pin.framesForwardKinematics(model, data, q)
        for side in "lr":
            np.testing.assert_allclose(
                data.oMf[humanoid.frame_id(f"ankle_{side}")].translation, fixed_feet.ankles[side], atol=1e-9
            )
    h = 1e-5
    plus, minus = fixed_feet.theta(_pelvis_motion(t + h)[0]), fixed_feet.theta(_pelvis_motion(t - h)[0])
    np.testing.assert_allclose(motion.qd, (plus - minus) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(motion.qdd, (plus - 2 * motion.q + minus) / h**2, atol=1e-3)
    step = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = step
        p, m = fixed_feet.motion(z + e, zd, zdd), fixed_feet.motion(z - e, zd, zdd)
        np.testing.assert_allclose(motion.dq_dz[:, :, k], (p.q - m.q) / (2 * step), atol=1e-7)
        np.testing.assert_allclose(motion.dqd_dz[:, :, k], (p.qd - m.qd) / (2 * step), atol=1e-7)
        np.testing.assert_allclose(motion.dqdd_dz[:, :, k], (p.qdd - m.qdd) / (2 * step), atol=1e-7)
        p, m = fixed_feet.motion(z, zd + e, zdd), fixed_feet.motion(z, zd - e, zdd)
        np.testing.assert_allclose(motion.dqdd_dzd[:, :, k], (p.qdd - m.qdd) / (2 * step), atol=1e-7)
    assert np.all(fixed_feet.margin(z) < 0)


def test_pinocchio_motion_keeps_the_feet_still_and_its_jacobians_are_right(fixed_feet, humanoid):
    """θ-motion → pinocchio's (q, v, a): v = dq/dt on the manifold and a = dv/dt (differences in
    time); pinocchio sees both ankles at rest, velocity and classical acceleration 0 (1e-8);
    the Jacobians with respect to (z, ż, z̈), q's in the tangent space, equal central
    differences (1e-7)."""
    import pinocchio as pin

    model, data = humanoid.pin_model, humanoid.pin_model.createData()

    def motion(z, zd, zdd):
        m = fixed_feet.pinocchio_motion(z, zd, zdd)
        return m.q, m

    t = np.array([0.3, 0.8, 1.4])
    z, zd, zdd = _pelvis_motion(t)
    q, pm = motion(z, zd, zdd)
    np.testing.assert_allclose(q, fixed_feet.to_pinocchio(fixed_feet.theta(z)), atol=1e-15)
    h = 1e-5
    (q_p, m_p), (q_m, m_m) = motion(*_pelvis_motion(t + h)), motion(*_pelvis_motion(t - h))
    dq_dt = np.array([pin.difference(model, a, b) for a, b in zip(q_m, q_p, strict=True)]) / (2 * h)
    np.testing.assert_allclose(pm.qd, dq_dt, atol=1e-8)
    np.testing.assert_allclose(pm.qdd, (m_p.qd - m_m.qd) / (2 * h), atol=1e-8)
    for i in range(len(t)):
        pin.forwardKinematics(model, data, q[i], pm.qd[i], pm.qdd[i])
        pin.updateFramePlacements(model, data)
        for side in "lr":
            fid = humanoid.frame_id(f"ankle_{side}")
            frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            assert np.abs(pin.getFrameVelocity(model, data, fid, frame).vector).max() < 1e-8
            assert np.abs(pin.getFrameClassicalAcceleration(model, data, fid, frame).vector).max() < 1e-8
    step = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = step
        (qp, p), (qm, m) = motion(z + e, zd, zdd), motion(z - e, zd, zdd)
        dq = np.array([pin.difference(model, a, b) for a, b in zip(qm, qp, strict=True)]) / (2 * step)
        np.testing.assert_allclose(pm.dq_dz[:, :, k], dq, atol=1e-7)
        np.testing.assert_allclose(pm.dqd_dz[:, :, k], (p.qd - m.qd) / (2 * step), atol=1e-7)
        np.testing.assert_allclose(pm.dqdd_dz[:, :, k], (p.qdd - m.qdd) / (2 * step), atol=1e-7)
        (_, p), (_, m) = motion(z, zd + e, zdd), motion(z, zd - e, zdd)
        np.testing.assert_allclose(pm.dq_dz[:, :, k], (p.qd - m.qd) / (2 * step), atol=1e-7)  # dv/dż = dq/dz
        np.testing.assert_allclose(pm.dqdd_dzd[:, :, k], (p.qdd - m.qdd) / (2 * step), atol=1e-7)
        (_, p), (_, m) = motion(z, zd, zdd + e), motion(z, zd, zdd - e)
        np.testing.assert_allclose(pm.dq_dz[:, :, k], (p.qdd - m.qdd) / (2 * step), atol=1e-7)  # da/dz̈ = dq/dz


def test_humanoid_double_support_task_is_feasible_balanced_and_passes_in_mujoco(shipped_run, humanoid):
    """The shipped humanoid task: converged, zero evaluations outside (23), the sole corners in
    place (1e-12 m); along the plan the corner forces sum to m (a_com - g) at every dense sample
    (1e-6 m g); tracked in MuJoCo by the QP controller it meets every validation bound."""
    import pinocchio as pin

    from mjtraj.run import trajectory_arrays

    run = shipped_run("humanoid_double_support")
    assert run.result.status == "converged" and run.result.out_of_domain == 0
    assert run.verification.path_violation < 1e-12
    arrays = trajectory_arrays(run)
    model, data = humanoid.pin_model, humanoid.pin_model.createData()
    weight = humanoid.total_mass * GRAVITY
    for i in range(0, len(arrays["t"]), 7):
        pin.centerOfMass(model, data, arrays["q"][i], arrays["qd"][i], arrays["qdd"][i])
        expected = humanoid.total_mass * data.acom[0] + np.array([0.0, 0.0, weight])
        np.testing.assert_allclose(arrays["contact_forces"][i].sum(axis=0), expected, atol=1e-6 * weight)
    result = validate(humanoid, Plan.from_arrays(arrays), SimOptions(controller="qp"), ValidationSpec().thresholds)
    assert result.passed, result.summary()["failed"]
    assert result.metrics["contact_force_rms_error"] < 0.05 and result.metrics["slip_max"] < 2e-3


@pytest.fixture(scope="module")
def swinging(humanoid):
    """The left foot fixed flat, the right one moving in 6D (single support)."""
    h = 0.08
    ankles = {"l": np.array([0.0, 0.07, h]), "r": np.array([-0.15, -0.07, h])}
    return SpatialFeet(humanoid, ankles, {s: np.eye(3) for s in "lr"}, 0.01, swing="r")


def _step_motion(t):
    """Pelvis and swing-foot poses along a smooth motion, with their rates: (S, 12) each."""
    z, zd, zdd = _pelvis_motion(t)
    amp = np.array([0.1, 0.01, 0.04, 0.1, 0.15, 0.08])
    w = np.array([1.1, 0.8, 1.5, 1.2, 0.9, 1.3])
    base = np.array([0.0, -0.07, 0.1, 0.0, 0.0, 0.0])
    tt = np.asarray(t)[:, None]
    foot = (base + amp * np.sin(w * tt), amp * w * np.cos(w * tt), -amp * w * w * np.sin(w * tt))
    return tuple(np.hstack([a, b]) for a, b in zip((z, zd, zdd), foot, strict=True))


@pytest.mark.parametrize("feet", ["fixed_feet", "swinging"])
def test_the_motion_without_jacobians_is_the_one_with_them(feet, request, rng):
    """The values-only motion (θ̈ from the bias F2[θ̇, θ̇], no tensor) gives the θ, θ̇, θ̈ of the
    motion with Jacobians (1e-12 relative): the bias is F2 contracted twice, and the swing foot's
    rows' rates are those of its G1 and G2."""
    feet = request.getfixturevalue(feet)
    t = np.array([0.2, 0.9, 1.6])
    z, zd, zdd = _step_motion(t) if feet.swing else _pelvis_motion(t)
    values, full = feet.motion(z, zd, zdd, jacobian=False), feet.motion(z, zd, zdd)
    assert values.dq_dz is None
    for got, want in ((values.q, full.q), (values.qd, full.qd), (values.qdd, full.qdd)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    theta, w = feet.theta(z), rng.normal(size=(3, 18))
    _, _, F2, _ = _dense_tensors(feet, theta)
    bias = feet._bias(feet._first_order(theta)[2], w)
    np.testing.assert_allclose(bias, np.einsum("sjkl,sk,sl->sj", F2, w, w), atol=1e-12)
    if feet.swing:  # the swing foot's rows' rates and accelerations, as its pose's G1 and G2 give them
        pose, rate, acceleration = z[:, 6:], zd[:, 6:], zdd[:, 6:]
        _, G1, G2, _ = feet.swing_fixture(pose)
        yd, ydd = feet.swing_rates(pose, rate, acceleration)
        np.testing.assert_allclose(yd, np.einsum("sij,sj->si", G1, rate), atol=1e-12)
        want = np.einsum("sij,sj->si", G1, acceleration) + np.einsum("sijk,sj,sk->si", G2, rate, rate)
        np.testing.assert_allclose(ydd, want, atol=1e-12)


def test_the_swing_foot_pose_drives_its_fixture_rows_with_the_right_derivatives(swinging, rng):
    """G (the forward model's rows of the swing foot) of its 6D pose: F(θ(z)) = G(z), and G1, G2,
    G3 equal central differences of G, G1, G2."""
    pose = np.array([[0.02, -0.07, 0.12, 0.1, -0.15, 0.08]])
    G, G1, G2, G3 = swinging.swing_fixture(pose)
    z = np.hstack([[[0.0, 0.02, 0.62, 0.03, 0.02, -0.02]], pose])
    y = swinging.forward_tensors(swinging.theta(z))[0]
    np.testing.assert_allclose(y[0, 12:], G[0], atol=1e-12)
    step = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = step
        plus, minus = swinging.swing_fixture(pose + e), swinging.swing_fixture(pose - e)
        for n, got in enumerate((G1, G2, G3)):
            np.testing.assert_allclose(got[0][..., k], (plus[n][0] - minus[n][0]) / (2 * step), atol=1e-8)


def test_single_support_joint_motion_moves_the_swing_foot_and_keeps_the_stance_foot(swinging, humanoid):
    """Along a motion of pelvis and swing foot, pinocchio puts the stance ankle where it is fixed
    and the swing ankle and sole where z says (1e-9); θ̇, θ̈ are time differences of θ(t), and
    the Jacobians with respect to (z, ż) equal central differences (1e-7)."""
    import pinocchio as pin

    from mjtraj.ik.spatial_stance import pelvis_rotation

    t = np.array([0.2, 0.9, 1.6])
    z, zd, zdd = _step_motion(t)
    motion = swinging.motion(z, zd, zdd)
    model, data = humanoid.pin_model, humanoid.pin_model.createData()
    R = pelvis_rotation(z[:, 9], z[:, 10], z[:, 11])
    for i, q in enumerate(swinging.to_pinocchio(motion.q)):
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[humanoid.frame_id("ankle_l")].translation, swinging.ankles["l"], atol=1e-9)
        np.testing.assert_allclose(data.oMf[humanoid.frame_id("ankle_r")].translation, z[i, 6:9], atol=1e-9)
        np.testing.assert_allclose(data.oMf[humanoid.frame_id("ankle_r")].rotation, R[i], atol=1e-9)
    h = 1e-5
    plus, minus = swinging.theta(_step_motion(t + h)[0]), swinging.theta(_step_motion(t - h)[0])
    np.testing.assert_allclose(motion.qd, (plus - minus) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(motion.qdd, (plus - 2 * motion.q + minus) / h**2, atol=1e-3)
    step = 1e-6
    for k in range(12):
        e = np.zeros(12)
        e[k] = step
        p, m = swinging.motion(z + e, zd, zdd), swinging.motion(z - e, zd, zdd)
        np.testing.assert_allclose(motion.dq_dz[:, :, k], (p.q - m.q) / (2 * step), atol=1e-7)
        np.testing.assert_allclose(motion.dqd_dz[:, :, k], (p.qd - m.qd) / (2 * step), atol=1e-7)
        np.testing.assert_allclose(motion.dqdd_dz[:, :, k], (p.qdd - m.qdd) / (2 * step), atol=1e-6)
        p, m = swinging.motion(z, zd + e, zdd), swinging.motion(z, zd - e, zdd)
        np.testing.assert_allclose(motion.dqdd_dzd[:, :, k], (p.qdd - m.qdd) / (2 * step), atol=1e-7)


@pytest.mark.slow
def test_humanoid_single_support_task_steps_over_and_passes_in_mujoco(shipped_run, humanoid):
    """The shipped step: converged, zero evaluations outside (23), the stance corners in place
    (1e-12 m), the swing foot from flat to flat 0.3 m on, clearing 4 cm mid-step and never
    closer than 1 cm to the stance sole's side; tracked in MuJoCo it meets every bound."""
    import pinocchio as pin

    from mjtraj.run import trajectory_arrays

    run = shipped_run("humanoid_single_support")
    assert run.result.status == "converged" and run.result.out_of_domain == 0
    assert run.verification.path_violation < 1e-12
    arrays = trajectory_arrays(run)
    model, data = humanoid.pin_model, humanoid.pin_model.createData()
    corners = [humanoid.frame_id(f"{c}_r") for c in ("front_left", "front_right", "back_left", "back_right")]
    heights, ys, xs = [], [], []
    for q in arrays["q"]:
        pin.framesForwardKinematics(model, data, q)
        p = np.array([data.oMf[f].translation for f in corners])
        heights.append(p[:, 2].min())
        ys.append(p[:, 1].max())
        xs.append(p[:, 0].mean())
    heights, ys, xs = map(np.array, (heights, ys, xs))
    assert heights[0] == pytest.approx(0.0, abs=1e-9) and heights[-1] == pytest.approx(0.0, abs=1e-9)
    assert xs[-1] - xs[0] == pytest.approx(0.3, abs=1e-9)
    middle = np.argmin(np.abs(xs - 0.5 * (xs[0] + xs[-1])))
    assert heights[middle] >= 0.04 - 1e-3
    assert ys.max() <= 0.07 - 0.06 - 0.01 + 1e-3  # stance sole's inner edge, less the gap
    result = validate(humanoid, Plan.from_arrays(arrays), SimOptions(controller="qp"), ValidationSpec().thresholds)
    assert result.passed, result.summary()["failed"]


def test_single_support_domain_and_its_gradient(humanoid, rng):
    """(23) of both legs (the swing leg to the moving ankle) and the swing foot's angle bounds:
    the gradient equals central differences (1e-8)."""
    from mjtraj.phases.single_support import SingleSupport

    phase = SingleSupport(
        humanoid,
        {"l": (0.0, 0.07)},
        (0.0, 0.05, 0.62, 0, 0, 0),
        (0.02, 0.05, 0.62, 0, 0, 0),
        swing_start=(-0.15, -0.07),
    )
    assert np.all(phase.domain(phase.z_start[None])[0] < 0)  # the rest state is inside
    z = phase.z_start[None] + 0.02 * rng.standard_normal((4, 12))
    values, grads = phase.domain(z)
    assert values.shape == (4, 8)
    step = 1e-6
    for k in range(12):
        e = np.zeros(12)
        e[k] = step
        np.testing.assert_allclose(
            grads[..., k], (phase.domain(z + e)[0] - phase.domain(z - e)[0]) / (2 * step), atol=1e-8
        )
