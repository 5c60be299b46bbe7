"""Robots from their descriptions: the generated model in both engines, the legs' inverse models
(closed form and Newton) and their derivatives, weight at rest, and one-line errors."""

import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from mjtraj.contact import GRAVITY, ContactDynamics
from mjtraj.description import CORNERS, read_description, simulated_mjcf
from mjtraj.errors import MjtrajError
from mjtraj.ik.leg6 import Leg6
from mjtraj.ik.leg_chain import LegChain
from mjtraj.ik.spatial_stance import SpatialFeet
from mjtraj.model import engines_disagree, load_robot

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = sorted((ROOT / "robots").glob("*.toml"))


@pytest.fixture(scope="module")
def robots():
    return {path.stem: load_robot(path) for path in ROBOTS}


@pytest.mark.parametrize("name", [p.stem for p in ROBOTS])
def test_pinocchio_and_mujoco_agree_on_every_generated_model(robots, name):
    """M and RNEA of the generated MJCF agree between the engines at 20 random states (1e-8)."""
    assert engines_disagree(robots[name], samples=20, seed=1) is None


@pytest.mark.parametrize(
    ("name", "urdf", "mass"),
    [
        ("talos", "talos_data/robots/talos_reduced.urdf", 90.272192),
        ("g1", "g1_description/urdf/g1_29dof_rev_1_0.urdf", 33.34114202),
    ],
)
def test_locked_links_keep_their_masses_and_places(robots, name, urdf, mass):
    """The generated model weighs what the URDF does (pinocchio's reading of the URDF), and with
    the legs at zero every body is where MuJoCo's reading of the URDF puts it with the locked
    joints at the posture (to the MJCF's printed precision)."""
    robot = robots[name]
    desc = read_description(robot.path)
    reference = pin.buildModelFromUrdf(str(desc.model_path))
    assert sum(i.mass for i in reference.inertias) == pytest.approx(mass, rel=1e-9)
    assert robot.total_mass == pytest.approx(mass, rel=1e-6)
    from mjtraj.description import _posture, _urdf_spec

    original = _urdf_spec(desc)[0].compile()
    posture, _ = _posture(desc)
    d0 = mujoco.MjData(original)
    for j in range(original.njnt):
        name_j = original.joint(j).name
        if name_j in posture and name_j not in robot.actuated_joints:
            d0.qpos[original.jnt_qposadr[j]] = posture[name_j]
    mujoco.mj_kinematics(original, d0)
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[3] = 1.0  # the free joint at the origin, upright; the legs at zero
    mujoco.mj_kinematics(m, d)
    for b in range(1, m.nbody):
        b0 = mujoco.mj_name2id(original, mujoco.mjtObj.mjOBJ_BODY, m.body(b).name)
        np.testing.assert_allclose(d.xpos[b], d0.xpos[b0], atol=1e-5, err_msg=m.body(b).name)
        np.testing.assert_allclose(d.xmat[b], d0.xmat[b0], atol=1e-5, err_msg=m.body(b).name)


def _chain(robot, side):
    return LegChain.from_model(robot.pin_model, robot.legs[side], robot.feet[side].body, 1e-3)


def test_closed_form_is_found_where_the_geometry_allows_it(robots):
    for side in "lr":
        assert isinstance(_chain(robots["talos"], side).closed_form(), Leg6)
        assert isinstance(_chain(robots["humanoid"], side).closed_form(), Leg6)
        assert _chain(robots["g1"], side).closed_form() is None  # hip axes do not meet


@pytest.mark.parametrize(("name", "closed"), [("talos", True), ("talos", False), ("g1", False), ("humanoid", True)])
def test_leg_inverse_round_trip_against_pinocchio_forward_kinematics(robots, name, closed, rng):
    """Random leg angles (knee bent, within the limits) → pinocchio's foot pose → the inverse
    model gives the angles back (1e-9 rad), from any base pose; the closed form's (23) holds."""
    robot = robots[name]
    model, data = robot.pin_model, robot.pin_model.createData()
    for side in "lr":
        chain = _chain(robot, side)
        leg = chain.closed_form() if closed else chain
        S = 40
        lo, hi = np.maximum(chain.lower, -0.5), np.minimum(chain.upper, 0.5)
        angles = rng.uniform(lo, hi, (S, 6))
        angles[:, 3] = rng.uniform(0.2, min(1.8, chain.upper[3]), S)
        p_base, R_base, p_foot, R_foot = np.zeros((S, 3)), np.zeros((S, 3, 3)), np.zeros((S, 3)), np.zeros((S, 3, 3))
        fid = model.getFrameId(robot.feet[side].body, pin.FrameType.BODY)
        for n in range(S):
            q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
            for jid, value in zip(chain.joint_ids, angles[n], strict=True):
                q[model.joints[jid].idx_q] = value
            pin.framesForwardKinematics(model, data, q)
            base = data.oMi[1]
            p_base[n], R_base[n] = base.translation, base.rotation
            p_foot[n], R_foot[n] = data.oMf[fid].translation, data.oMf[fid].rotation
        got = leg.inverse(p_base, R_base, p_foot, R_foot)
        np.testing.assert_allclose(got, angles, atol=1e-9)
        if closed:  # the closed form's reach is exact; a chain's is the knee's alone (conservative)
            assert np.all(leg.margin(p_base, R_base, p_foot, R_foot) < 0)


def test_numerical_leg_inverse_solves_each_sample_on_its_own(robots, rng):
    """G1's Newton inverse: a pose's angles are the same, bit for bit, alone or among others,
    reached to rounding (1e-14 rad of the angles that made the pose); a pose out of reach and a
    NaN pose give NaN rows and leave the others as they are."""
    chain = _chain(robots["g1"], "l")
    S = 12
    angles = rng.uniform(-0.3, 0.3, (S, 6))
    angles[:, 3] = rng.uniform(0.3, 1.2, S)
    p_base = rng.normal(size=(S, 3)) * 0.1
    R_base = np.array([pin.exp3(rng.normal(size=3) * 0.2) for _ in range(S)])
    p_foot, R_foot = chain.forward(p_base, R_base, angles)
    p_foot[3] += [0.0, 0.0, -2.0]  # 2 m below where the leg reaches
    p_foot[7] = np.nan
    together = chain.inverse(p_base, R_base, p_foot, R_foot)
    alone = np.array([chain.inverse(p_base[s], R_base[s], p_foot[s], R_foot[s])[0] for s in range(S)])
    assert np.array_equal(together, alone, equal_nan=True)
    bad = np.isin(np.arange(S), [3, 7])
    assert np.isnan(together[bad]).all() and np.isfinite(together[~bad]).all()
    np.testing.assert_allclose(together[~bad], angles[~bad], atol=1e-14, rtol=0)


def test_a_leg_reached_only_through_a_singular_jacobian_is_out_of_the_domain(robots, rng):
    """The Newton inverse's regularity test (J's smallest singular value above SINGULAR_FLOOR, by a
    Cholesky factorization of JᵀJ - floor² I) says what LAPACK's SVD says, near the floor too; a
    nearly straight knee (a leg near its singular pose) gives NaN where a bent one gives its angles."""
    from mjtraj.ik.leg_chain import KNEE, SINGULAR_FLOOR
    from mjtraj.ik.newton import above_floor

    U, sigma, Vt = np.linalg.svd(rng.normal(size=(500, 6, 6)) * 0.3)
    sigma[:, -1] = SINGULAR_FLOOR * rng.uniform(0.5, 1.5, 500)
    J = U @ (sigma[:, :, None] * Vt)
    J[7, 2, 3] = np.nan
    want = np.zeros(500, dtype=bool)
    finite = np.isfinite(J).all(axis=(1, 2))
    want[finite] = np.linalg.svd(J[finite], compute_uv=False)[:, -1] > SINGULAR_FLOOR
    assert np.array_equal(above_floor(J, SINGULAR_FLOOR), want) and 0 < want.sum() < 499
    chain = _chain(robots["g1"], "l")
    angles = np.zeros((2, 6))
    angles[:, KNEE] = [0.8, 1e-4]  # bent: its angles; nearly straight: J's smallest singular value ~1e-5
    p_foot, R_foot = chain.forward(np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), angles)
    got = chain.inverse(np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), p_foot, R_foot)
    np.testing.assert_allclose(got[0], angles[0], atol=1e-12)
    assert np.isnan(got[1]).all()


def _feet_standing(robot, numerical):
    """Both feet flat under the hips, the base 0.9 of the leg's reach above the ankles."""
    chains = {s: _chain(robot, s) for s in "lr"}
    ankles = {}
    for s, chain in chains.items():
        p, _ = chain.forward(np.zeros(3), np.eye(3), np.zeros((1, 6)))
        ankles[s] = np.array([p[0, 0], p[0, 1], -robot.feet[s].sole_z])
    height = -robot.feet["l"].sole_z + 0.9 * chains["l"].reach - chains["l"].hip[2]
    feet = SpatialFeet(robot, ankles, {s: np.eye(3) for s in "lr"}, 1e-3, numerical=numerical)
    return feet, height


def _motion(height, t):
    amp, w = np.array([0.03, 0.02, -0.02, 0.05, 0.04, 0.06]), np.array([1.0, 1.3, 0.7, 1.7, 0.9, 1.1])
    base = np.array([0.0, 0.0, height, 0.0, 0.0, 0.0])
    t = np.asarray(t)[:, None]
    return base + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_joint_motion_derivatives_against_central_differences(robots, name):
    """Along a smooth 6D base motion with both feet fixed, the legs keep the feet in place
    (pinocchio, 1e-9 m) and the Jacobians (21)-(22) of (θ, θ̇, θ̈) with respect to (z, ż)
    equal central differences (1e-6 relative)."""
    robot = robots[name]
    feet, height = _feet_standing(robot, numerical=True)
    t = np.array([0.3, 0.8, 1.4])
    z, zd, zdd = _motion(height, t)
    motion = feet.motion(z, zd, zdd)
    assert np.all(np.isfinite(motion.q))
    model, data = robot.pin_model, robot.pin_model.createData()
    for q in feet.to_pinocchio(motion.q):
        pin.framesForwardKinematics(model, data, q)
        for s in "lr":
            np.testing.assert_allclose(
                data.oMf[robot.frame_id(robot.feet[s].origin_site)].translation, feet.ankles[s], atol=1e-9
            )
    step = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = step
        p, m = feet.motion(z + e, zd, zdd), feet.motion(z - e, zd, zdd)
        for got, plus, minus in ((motion.dq_dz, p.q, m.q), (motion.dqd_dz, p.qd, m.qd), (motion.dqdd_dz, p.qdd, m.qdd)):
            fd = (plus - minus) / (2 * step)
            np.testing.assert_allclose(got[:, :, k], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
        p, m = feet.motion(z, zd + e, zdd), feet.motion(z, zd - e, zdd)
        fd = (p.qdd - m.qdd) / (2 * step)
        np.testing.assert_allclose(motion.dqdd_dzd[:, :, k], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_numerical_and_closed_form_legs_give_the_same_motion_on_talos(robots):
    """Where both apply, Newton's angles and so the derivatives (21)-(22) are the closed form's."""
    robot = robots["talos"]
    (closed, height), (newton, _) = _feet_standing(robot, False), _feet_standing(robot, True)
    assert isinstance(closed.legs["l"], Leg6) and isinstance(newton.legs["l"], LegChain)
    z, zd, zdd = _motion(height, np.array([0.2, 0.9, 1.6]))
    a, b = closed.motion(z, zd, zdd), newton.motion(z, zd, zdd)
    for field in ("q", "qd", "qdd", "dq_dz", "dqd_dz", "dqdd_dz", "dqdd_dzd"):
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), atol=1e-9, err_msg=field)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_planned_forces_at_rest_carry_the_weight(robots, name):
    """QP (14) at rest on both flat feet: the corner forces sum to (0, 0, m g) (1e-9 m g)."""
    robot = robots[name]
    feet, height = _feet_standing(robot, numerical=True)
    q = feet.to_pinocchio(feet.theta(np.array([[0.0, 0.0, height, 0.0, 0.0, 0.0]])))[0]
    sites = tuple(robot.feet[s].corner_site(c) for s in "lr" for c in CORNERS)
    f, u = ContactDynamics(robot, sites, mu=0.8, f_min=10.0, dim=3).at_rest(q)
    weight = robot.total_mass * GRAVITY
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0, weight], atol=1e-9 * weight)
    assert np.all(f[:, 2] >= 10.0 - 1e-6) and u.shape == (12,)


def _description(tmp_path, **changes):
    """The humanoid's description copied beside its model, with lines replaced."""
    text = (ROOT / "robots" / "humanoid.toml").read_text()
    text = text.replace('model = "../assets/humanoid/humanoid.xml"', f'model = "{ROOT}/assets/humanoid/humanoid.xml"')
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('frame = "foot_l"', 'frame = "shank_l"', "has 4 joints"),
        ('frame = "foot_l"', 'frame = "nothing"', "no body 'nothing'"),
        ('base = "pelvis"', 'base = "thigh_l"', "from 'thigh_l' to 'foot_l' has 3 joints"),
        ("sole_z = -0.08\n", "sole_z = -0.08\nextra = 1\n", "feet.left.extra: unknown key"),
        ('name = "humanoid"', 'name = "humanoid"\nfriction = -1.0', "robot.friction"),
        ("[feet.left]", "[posture]\nvalues = { wrist = 0.1 }\n\n[feet.left]", "no joint 'wrist'"),
        ('base = "pelvis"', 'base = "pelvis"\npackage = "no-such-package-here"', "is not installed"),
        ("sole_x = [-0.08, 0.14]", "sole_x = [0.14, -0.08]", "need min < max"),
    ],
)
def test_bad_descriptions_are_one_line_errors(tmp_path, old, new, message):
    path = _description(tmp_path, **{old: new})
    with pytest.raises(MjtrajError, match=message.replace("(", r"\(")) as info:
        load_robot(path)
    assert "\n" not in str(info.value)
    proc = subprocess.run(
        [sys.executable, "-m", "mjtraj", "robot", str(path)], capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_mjtraj_robot_prints_the_legs_and_writes_the_model(tmp_path):
    out = tmp_path / "talos.xml"
    proc = subprocess.run(
        [sys.executable, "-m", "mjtraj", "robot", str(ROOT / "robots" / "talos.toml"), "-o", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "90.27 kg" in proc.stdout and "20 joints at talos.srdf half_sitting" in proc.stdout
    assert proc.stdout.count("inverse model closed form") == 2 and "resistance" not in proc.stderr
    assert mujoco.MjModel.from_xml_path(str(out)).nu == 12


def test_a_model_with_its_own_keyframes_keeps_them_and_the_soles(robots):
    """The shipped humanoid's MJCF needs nothing locked or added: its keyframe stays, and the sole
    boxes are the only geometry that touches the floor."""
    m = robots["humanoid"].mj_model
    assert m.nkey == 1 and m.key("stand").qpos.shape == (19,)
    touching = sorted(m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i])
    assert touching == ["floor", "sole_l", "sole_r"]


def test_a_description_outside_the_checkout_needs_no_code(tmp_path):
    """The humanoid's model and a description of it copied elsewhere load and plan a standing pose."""
    shutil.copy(ROOT / "assets" / "humanoid" / "humanoid.xml", tmp_path / "mine.xml")
    text = (ROOT / "robots" / "humanoid.toml").read_text().replace("../assets/humanoid/humanoid.xml", "mine.xml")
    (tmp_path / "mine.toml").write_text(text)
    robot = load_robot(tmp_path / "mine.toml")
    assert simulated_mjcf(read_description(tmp_path / "mine.toml")).legs == robot.legs


def test_the_recording_draws_meshes_and_frames_the_robot(robots):
    """A URDF robot's visual meshes become Rerun meshes (faces inside the vertex list, unit
    normals but at vertices of degenerate faces); the 3D view opens on the robot: its target
    within the bodies' box, the eye outside it."""
    from mjtraj.recording import _mesh, eye

    m = robots["talos"].mj_model
    meshes = [g for g in range(m.ngeom) if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_MESH)]
    assert meshes and all(m.geom_contype[g] == 0 for g in meshes)  # visual only: the soles touch the floor
    vertices, faces, normals = _mesh(m, int(m.geom_dataid[meshes[0]]))
    norms = np.linalg.norm(normals, axis=1)
    assert faces.max() < len(vertices) and np.all((np.abs(norms - 1) < 1e-5) | (norms == 0))
    assert np.mean(norms > 0) > 0.99  # zero only where no face has area
    d = mujoco.MjData(m)
    d.qpos[2], d.qpos[3] = 1.0, 1.0
    mujoco.mj_kinematics(m, d)
    low, high = d.xpos[1:].min(axis=0), d.xpos[1:].max(axis=0)
    controls = eye(m, d.qpos[None].copy())
    target = np.asarray(controls.look_target.as_arrow_array().to_pylist()[0])
    position = np.asarray(controls.position.as_arrow_array().to_pylist()[0])
    assert np.all(target[:2] >= low[:2] - 1e-9) and np.all(target[:2] <= high[:2] + 1e-9)
    assert np.linalg.norm(position - target) > np.linalg.norm(high - low)


def _strider_xml() -> str:
    """A planar biped of the test's own: other names, a 0.32 m thigh, its right leg listed first,
    hinges about +y, motors with their own limits, no <custom> numerics."""

    def leg(side: str, y: float) -> str:
        return f"""
      <body name="{side}_upper" pos="0 {y} 0">
        <joint name="{side}_hip" type="hinge" axis="0 1 0" range="-2.0 1.2"/>
        <inertial pos="0 0 -0.15" mass="6.5" diaginertia="0.055 0.055 0.01"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.32" size="0.05"/>
        <body name="{side}_lower" pos="0 0 -0.32">
          <joint name="{side}_knee" type="hinge" axis="0 1 0" range="0 2.4"/>
          <inertial pos="0 0 -0.15" mass="3.5" diaginertia="0.027 0.027 0.004"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.04"/>
          <body name="{side}_sole" pos="0 0 -0.3">
            <joint name="{side}_ankle" type="hinge" axis="0 1 0" range="-0.8 0.8"/>
            <inertial pos="0.05 0 -0.04" mass="1" diaginertia="0.001 0.0035 0.004"/>
            <geom type="box" pos="0.05 0 -0.04" size="0.1 0.05 0.02"/>
          </body>
        </body>
      </body>"""

    motors = "".join(
        f'<motor joint="{s}_{j}" ctrlrange="-{u} {u}"/>' for s in "RL" for j, u in (("hip", 150), ("knee", 150))
    ) + "".join(f'<motor joint="{s}_ankle" gear="10" ctrlrange="-10 10"/>' for s in "RL")
    return f"""<mujoco model="strider">
  <compiler angle="radian"/>
  <worldbody>
    <geom name="ground" type="plane" size="10 1 0.1"/>
    <body name="hips" pos="0 0 1.0">
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="pz" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 0.25" mass="34" diaginertia="1.2 1.2 0.3"/>
      <geom type="box" pos="0 0 0.25" size="0.1 0.15 0.25"/>{leg("R", -0.1)}{leg("L", 0.1)}
    </body>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>
"""


STRIDER = """
[robot]
name = "strider"
model = "strider.xml"
base = "hips"

[feet.left]
frame = "L_sole"
sole_x = [-0.05, 0.15]
sole_y = [-0.05, 0.05]
sole_z = -0.06

[feet.right]
frame = "R_sole"
sole_x = [-0.05, 0.15]
sole_y = [-0.05, 0.05]
sole_z = -0.06

[motors.default]
resistance = 0.3
kem = 2.0
speed_max = 8.0
"""

STRIDER_WALK = """
[task]
name = "strider_walk"
model = "strider.toml"
phase = "walk"

[contacts]
epsilon = 0.01

[walk]
step = 0.3
speed = 0.4
height = 0.62
double_support_fraction_bounds = [0.2, 0.5]
double_support_phases = 3
single_support_phases = 4
simulated_cycles = 1

[discretization]
samples_per_phase = 4

[optimization]
max_iterations = 600
tolerance = 1e-5
hessian = "colored"
certify = false
"""


def test_a_planar_biped_of_its_own_walks_from_a_description_alone(tmp_path):
    """The test's own planar biped (strider: other names and lengths, right leg first, +y hinges,
    no numerics) walks with mjtraj run from a description and a task file: converged, and the
    plan passes every default validation bound in MuJoCo."""
    (tmp_path / "strider.xml").write_text(_strider_xml())
    (tmp_path / "strider.toml").write_text(STRIDER)
    (tmp_path / "walk.toml").write_text(STRIDER_WALK)
    robot = load_robot(tmp_path / "strider.toml")
    assert robot.feet["l"].planar and robot.legs["r"] == ("R_hip", "R_knee", "R_ankle")
    assert robot.motors.torque_max.tolist() == [150.0, 150.0, 100.0, 150.0, 150.0, 100.0]  # from the motors
    proc = subprocess.run(
        [sys.executable, "-m", "mjtraj", "run", str(tmp_path / "walk.toml"), "-o", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    import json

    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["optimization"]["status"] == "converged" and report["validation"]["passed"]
    assert (tmp_path / "run" / "model.xml").is_file()  # what was simulated


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        "talos_walk",
        "g1_walk",
    ],
)
def test_the_walks_of_talos_and_g1_converge_and_pass_their_validation(tmp_path, name):
    """tasks/talos_walk.toml and tasks/g1_walk.toml as mjtraj run runs them: converged, certified,
    never evaluated outside (23), and every default validation bound met in MuJoCo."""
    from mjtraj.run import run_task
    from mjtraj.task import load_task

    report = run_task(load_task(ROOT / "tasks" / f"{name}.toml"), tmp_path / name)
    o = report["optimization"]
    assert o["status"] == "converged" and o["certification"]["certified"]
    assert o["out_of_domain_evaluations"] == 0
    assert report["validation"]["passed"], report["validation"]["failed"]


def test_a_body_with_two_locked_joints_is_fixed_where_both_put_it(tmp_path):
    """Joints of one body compose in order (J_1 then J_2, each about its anchor): an arm with
    two hinges and a slide, locked at its posture, sits where MuJoCo puts it at those values."""
    xml = (ROOT / "assets" / "humanoid" / "humanoid.xml").read_text()
    arm = """<site name="pelvis" pos="0 0 0" size="0.02"/>
      <body name="arm" pos="0.05 0.2 0.4">
        <joint name="shoulder_a" type="hinge" axis="0 1 0" pos="0 0 0.05"/>
        <joint name="shoulder_b" type="hinge" axis="1 0 0.3" pos="0.02 0 0"/>
        <joint name="reach" type="slide" axis="0 0 1"/>
        <inertial pos="0 0 -0.2" mass="3" diaginertia="0.02 0.02 0.004"/>
      </body>"""
    xml = xml.replace('<site name="pelvis" pos="0 0 0" size="0.02"/>', arm, 1)
    (tmp_path / "armed.xml").write_text(xml)
    text = (ROOT / "robots" / "humanoid.toml").read_text().replace("../assets/humanoid/humanoid.xml", "armed.xml")
    values = {"shoulder_a": 0.7, "shoulder_b": -0.4, "reach": 0.05}
    text = text.replace(
        "[feet.left]", "[posture]\nvalues = { shoulder_a = 0.7, shoulder_b = -0.4, reach = 0.05 }\n\n[feet.left]"
    )
    (tmp_path / "armed.toml").write_text(text)
    robot = load_robot(tmp_path / "armed.toml")
    original = mujoco.MjModel.from_xml_path(str(tmp_path / "armed.xml"))
    d0, d = mujoco.MjData(original), mujoco.MjData(robot.mj_model)
    d0.qpos[3] = d.qpos[3] = 1.0
    for name, value in values.items():
        d0.qpos[original.jnt_qposadr[original.joint(name).id]] = value
    mujoco.mj_kinematics(original, d0)
    mujoco.mj_kinematics(robot.mj_model, d)
    b0, b = original.body("arm").id, robot.mj_model.body("arm").id
    np.testing.assert_allclose(d.xpos[b], d0.xpos[b0], atol=1e-6)
    np.testing.assert_allclose(d.xmat[b], d0.xmat[b0], atol=1e-6)
    assert robot.generated.locked == ("shoulder_a", "shoulder_b", "reach")


def _offset_strider_xml() -> str:
    """A planar biped whose legs are offset the way models in the wild are (gymnasium's walker2d):
    the hips 0.12 m below the root hinge, joints placed away from their bodies' origins, a knee
    2 cm ahead of the hip, each foot frame 5 cm ahead of its ankle joint, a root slide with a ref,
    and leg joints with armature and damping (the planner's (1) includes both)."""

    def leg(side: str, y: float) -> str:
        return f"""
      <body name="{side}_thigh" pos="0 {y} -0.12">
        <joint name="{side}_hip" type="hinge" axis="0 -1 0" range="-1.2 2.0"/>
        <inertial pos="0.01 0 -0.15" mass="6.5" diaginertia="0.055 0.055 0.01"/>
        <body name="{side}_shin" pos="0.02 0 -0.45">
          <joint name="{side}_knee" type="hinge" axis="0 -1 0" pos="0 0 0.15" range="-2.4 0"/>
          <inertial pos="0 0 0" mass="3.5" diaginertia="0.027 0.027 0.004"/>
          <body name="{side}_foot" pos="0.05 0 -0.15">
            <joint name="{side}_ankle" type="hinge" axis="0 -1 0" pos="-0.05 0 0" range="-0.8 0.8"/>
            <inertial pos="0 0 -0.04" mass="1" diaginertia="0.001 0.0035 0.004"/>
          </body>
        </body>
      </body>"""

    motors = "".join(
        f'<motor joint="{s}_{j}" ctrlrange="-{u} {u}"/>' for s in "LR" for j, u in (("hip", 150), ("knee", 150))
    ) + "".join(f'<motor joint="{s}_ankle" ctrlrange="-100 100"/>' for s in "LR")
    return f"""<mujoco model="offset_strider">
  <compiler angle="radian"/>
  <default><joint armature="0.01" damping="0.1"/></default>
  <worldbody>
    <geom name="ground" type="plane" size="10 1 0.1"/>
    <body name="torso" pos="0 0 1.25">
      <joint name="rx" type="slide" axis="1 0 0" pos="0 0 -1.25" armature="0" damping="0"/>
      <joint name="rz" type="slide" axis="0 0 1" pos="0 0 -1.25" ref="1.25" armature="0" damping="0"/>
      <joint name="ry" type="hinge" axis="0 1 0" armature="0" damping="0"/>
      <inertial pos="0 0 0.2" mass="34" diaginertia="1.2 1.2 0.3"/>{leg("L", 0.1)}{leg("R", -0.1)}
    </body>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>
"""


OFFSET_STRIDER = (
    STRIDER.replace("strider", "offset_strider")
    .replace('base = "hips"', 'base = "torso"')
    .replace("_sole", "_foot")
    .replace("[-0.05, 0.15]", "[-0.1, 0.1]")
)


@pytest.fixture(scope="module")
def offset_strider(tmp_path_factory):
    folder = tmp_path_factory.mktemp("offset_strider")
    (folder / "offset_strider.xml").write_text(_offset_strider_xml())
    (folder / "offset_strider.toml").write_text(OFFSET_STRIDER)
    return load_robot(folder / "offset_strider.toml"), folder


def test_a_planar_leg_with_offsets_is_inverted_exactly(offset_strider, rng):
    """The offsets are in the inverse model, not dropped: the pelvis and swing foot poses go
    through the planar legs' inverse and back through pinocchio's forward kinematics to 1e-9 (the
    stance foot flat at its ankle point, the swing foot at its pose), and the Jacobians of
    (q, q̇, q̈) equal central differences."""
    from mjtraj.ik.planar_stance import PlanarFeet

    robot, _ = offset_strider
    assert engines_disagree(robot, samples=20, seed=1) is None  # M and RNEA with armature and damping
    assert robot.pin_model.damping[robot.actuated_v_index].tolist() == [0.1] * 6
    geometry = PlanarFeet(robot, {}).geometry["l"]
    np.testing.assert_allclose(geometry.hip, [0.0, -0.12], atol=1e-12)
    np.testing.assert_allclose(geometry.foot, [0.05, 0.0], atol=1e-12)
    assert geometry.leg.thigh == pytest.approx(np.hypot(0.02, 0.30))
    stance = np.array([0.0, 0.06])
    feet = PlanarFeet(robot, {"l": stance, "r": np.array([-0.2, 0.06])}, 1e-3, swing="r")
    model, data = robot.pin_model, robot.pin_model.createData()
    frames = {s: robot.frame_id(robot.feet[s].origin_site) for s in "lr"}
    for _ in range(10):
        z = np.array([[0.0, 0.66, 0.0, -0.1, 0.12, 0.0]]) + rng.uniform(-0.05, 0.05, (1, 6))
        m = feet.pinocchio_motion(z, 0 * z, 0 * z)
        pin.framesForwardKinematics(model, data, m.q[0])
        for side, (point, pitch) in {"l": (stance, 0.0), "r": (z[0, 3:5], z[0, 5])}.items():
            M = data.oMf[frames[side]]
            np.testing.assert_allclose(M.translation[[0, 2]], point, atol=1e-9)
            assert np.arctan2(M.rotation[2, 0], M.rotation[0, 0]) == pytest.approx(pitch, abs=1e-9)  # about -y
    z = np.array([[0.01, 0.66, 0.04, -0.08, 0.1, 0.1]])
    zd, zdd = rng.uniform(-1, 1, (1, 6)), rng.uniform(-3, 3, (1, 6))
    m, step = feet.pinocchio_motion(z, zd, zdd), 1e-6
    for j in range(6):
        e = np.zeros((1, 6))
        e[0, j] = step
        for key, (a, b, c) in {"z": (e, 0 * e, 0 * e), "zd": (0 * e, e, 0 * e), "zdd": (0 * e, 0 * e, e)}.items():
            plus, minus = feet.pinocchio_motion(z + a, zd + b, zdd + c), feet.pinocchio_motion(z - a, zd - b, zdd - c)
            fd = {k: (getattr(plus, k) - getattr(minus, k))[0] / (2 * step) for k in ("q", "qd", "qdd")}
            expected = {
                "z": {"q": m.dq_dz, "qd": m.dqd_dz, "qdd": m.dqdd_dz},
                "zd": {"q": 0 * m.dq_dz, "qd": m.dq_dz, "qdd": m.dqdd_dzd},
                "zdd": {"q": 0 * m.dq_dz, "qd": 0 * m.dq_dz, "qdd": m.dq_dz},
            }[key]
            for k in ("q", "qd", "qdd"):
                np.testing.assert_allclose(expected[k][0][:, j], fd[k], atol=1e-6, err_msg=f"d{k}/d{key}[{j}]")
    values, grads = feet.leg_reach(z)
    for j in range(6):
        e = np.zeros((1, 6))
        e[0, j] = step
        fd = (feet.leg_reach(z + e)[0] - feet.leg_reach(z - e)[0]) / (2 * step)
        np.testing.assert_allclose(grads[0, :, j], fd[0], atol=1e-8)


OFFSET_STRIDER_DS = """
[task]
name = "offset_strider_ds"
model = "offset_strider.toml"
phase = "double_support"

[contacts]
epsilon = 0.01

[feet]
left_x = -0.12
right_x = 0.12

[pelvis]
start = [-0.02, 0.71, 0.0]
end = [0.02, 0.71, 0.0]

[discretization]
phases = 6
samples_per_phase = 4
final_time_initial = 1.0
final_time_bounds = [0.3, 3.0]

[optimization]
max_iterations = 200
tolerance = 1e-6
hessian = "bfgs"
"""


def test_a_planar_biped_with_offset_legs_plans_and_passes_its_validation(offset_strider):
    """A double support of the offset biped from its description alone: converged, certified,
    never outside (23), its feet where the task puts them (placement 1e-9 m), and the plan
    passes every default validation bound in MuJoCo."""
    from mjtraj.run import run_task
    from mjtraj.task import load_task

    _, folder = offset_strider
    (folder / "ds.toml").write_text(OFFSET_STRIDER_DS)
    report = run_task(load_task(folder / "ds.toml"), folder / "run")
    o = report["optimization"]
    assert o["status"] == "converged" and o["certification"]["certified"], o["status"]
    assert o["out_of_domain_evaluations"] == 0 and o["path_violation"] < 1e-9
    assert report["validation"]["passed"], report["validation"]["failed"]
