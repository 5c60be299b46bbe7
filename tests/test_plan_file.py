"""Plan files from any planner: `mjtraj validate PLAN --robot R` on a plan this test writes itself
(a humanoid squat, its torques and foot wrenches from pinocchio), and one-line errors, exit 2, for
malformed files."""

import json

import numpy as np
import pinocchio as pin
import pytest

from mjtraj.cli import main
from mjtraj.model import load_robot
from tests.conftest import ROOT

ROBOT = ROOT / "robots" / "humanoid.toml"
LEG = 0.3  # m, the humanoid's thigh and shank


@pytest.fixture(scope="module")
def humanoid():
    return load_robot(ROBOT)


def squat_plan(robot, seconds: float = 2.0, samples: int = 201, depth: float = 0.25) -> dict:
    """Feet flat 0.2 m apart under the hips, the knees bending from 0.15 rad to 0.15 + 2 depth and
    back (hip pitch -θ, knee 2θ, ankle pitch -θ keep the feet flat below the hips as the pelvis
    sinks), at rest at both ends. Torques and foot wrenches solve the equations of motion with
    pinocchio: the floating base's rows by the least-norm wrenches, the joints' by the torques."""
    model = robot.pin_model
    data = model.createData()
    t = np.linspace(0.0, seconds, samples)
    w = 2 * np.pi / seconds
    c = (1 - np.cos(w * t)) / 2  # θ = 0.15 + 2 depth c²: speed and acceleration 0 at both ends
    dc, ddc = w * np.sin(w * t) / 2, w**2 * np.cos(w * t) / 2
    theta = 0.15 + 2 * depth * c**2
    dtheta = 4 * depth * c * dc
    ddtheta = 4 * depth * (dc**2 + c * ddc)
    q = np.tile(pin.neutral(model), (samples, 1))
    v, a = np.zeros((samples, model.nv)), np.zeros((samples, model.nv))
    height = 0.68 - 2 * LEG  # the base above the hips' joint point when the legs are straight: 0.08 m
    q[:, 2] = height + 2 * LEG * np.cos(theta)
    v[:, 2] = -2 * LEG * np.sin(theta) * dtheta
    a[:, 2] = -2 * LEG * (np.cos(theta) * dtheta**2 + np.sin(theta) * ddtheta)
    for side in ("l", "r"):
        for joint, gain in ((f"hip_pitch_{side}", -1.0), (f"knee_{side}", 2.0), (f"ankle_pitch_{side}", -1.0)):
            jm = model.joints[model.getJointId(joint)]
            q[:, jm.idx_q], v[:, jm.idx_v], a[:, jm.idx_v] = gain * theta, gain * dtheta, gain * ddtheta
    feet = [robot.feet[s].body for s in ("l", "r")]
    fids = [model.getFrameId(f, pin.FrameType.BODY) for f in feet]
    u = np.zeros((samples, len(robot.actuated_joints)))
    wrenches = np.zeros((samples, 2, 6))
    act = robot.actuated_v_index
    root = np.setdiff1d(np.arange(model.nv), act)
    for k in range(samples):
        tau = pin.rnea(model, data, q[k], v[k], a[k])
        pin.computeJointJacobians(model, data, q[k])
        pin.updateFramePlacements(model, data)
        J = [pin.getFrameJacobian(model, data, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED) for f in fids]
        B = np.concatenate([Jf[:, root].T for Jf in J], axis=1)
        wk = np.linalg.lstsq(B, tau[root], rcond=None)[0].reshape(2, 6)
        wrenches[k] = wk
        u[k] = (tau - sum(Jf.T @ wf for Jf, wf in zip(J, wk, strict=True)))[act]
    return {
        "t": t,
        "q": q,
        "qd": v,
        "qdd": a,
        "u": u,
        "joint_names": np.array(model.names[1:]),
        "actuated_joints": np.array(robot.actuated_joints),
        "feet": np.array(feet),
        "contact": np.ones((samples, 2), dtype=bool),
        "foot_wrenches": wrenches,
    }


def test_the_squat_keeps_its_feet_on_the_floor(humanoid):
    """The test's own plan is what it says: every sole corner on the floor, still, at every sample."""
    plan = squat_plan(humanoid, samples=21)
    model = humanoid.pin_model
    data = model.createData()
    corners = [s for f in humanoid.feet.values() for s in f.contact_sites]
    first = None
    for qk in plan["q"]:
        pin.framesForwardKinematics(model, data, qk)
        p = np.array([data.oMf[humanoid.frame_id(s)].translation for s in corners])
        first = p if first is None else first
        assert np.abs(p[:, 2]).max() < 1e-12 and np.abs(p - first).max() < 1e-12
    # the wrenches carry the robot: vertical force m g at rest
    weight = humanoid.total_mass * 9.81
    assert plan["foot_wrenches"][0, :, 2].sum() == pytest.approx(weight, rel=1e-9)


def test_a_plan_written_by_the_test_validates(tmp_path, humanoid, capsys):
    """A squat from this test (not mjtraj's optimizer) with its foot wrenches: tracked in MuJoCo,
    a run directory with the report, and every default bound met. Without its wrenches, mjtraj
    computes the same ones from the motion."""
    path = tmp_path / "squat.npz"
    np.savez(path, **squat_plan(humanoid))
    out = tmp_path / "run"
    assert main(["validate", str(path), "--robot", str(ROBOT), "-o", str(out)]) == 0
    assert "passed" in capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert report["validation"]["passed"], report["validation"]["failed"]
    assert report["plan"]["contacts"] == "per foot (feet, contact, foot_wrenches)"
    assert report["plan"]["dynamics_residual_max"] < 1e-9  # the wrenches' corner forces keep (1)
    v = report["validation"]
    assert v["contact_force_rms_error"] < 0.02 and v["cop_error_max"] < 0.01
    for name in ("trajectory.npz", "simulation.npz", "report.md", "recording.rrd", "model.xml", ".mjtraj-run"):
        assert (out / name).is_file(), name
    with np.load(out / "trajectory.npz") as given:
        forces = given["contact_forces"]
        assert forces.shape == (201, 8, 3)
        assert forces[0, :, 2].sum() == pytest.approx(humanoid.total_mass * 9.81, rel=1e-9)

    plan = squat_plan(humanoid)
    del plan["foot_wrenches"]
    bare = tmp_path / "bare.npz"
    np.savez(bare, **plan)
    assert main(["validate", str(bare), "--robot", str(ROBOT), "-o", str(tmp_path / "bare")]) == 0
    with np.load(tmp_path / "bare" / "trajectory.npz") as derived:
        assert np.abs(derived["contact_forces"] - forces).max() < 1e-6
    report = json.loads((tmp_path / "bare" / "report.json").read_text())
    assert report["plan"]["contacts"] == "per foot (feet, contact); forces from the motion"


def test_mjtrajs_own_trajectory_is_a_plan_file(tmp_path, humanoid, capsys):
    """trajectory.npz as mjtraj run writes it (per contact point) is read as a plan file: here the
    test's squat validated once, its trajectory.npz validated again, with the same numbers."""
    path = tmp_path / "squat.npz"
    np.savez(path, **squat_plan(humanoid, seconds=1.0, samples=101))
    assert main(["validate", str(path), "--robot", str(ROBOT), "-o", str(tmp_path / "a")]) == 0
    again = tmp_path / "a" / "trajectory.npz"
    assert main(["validate", str(again), "--robot", str(ROBOT), "-o", str(tmp_path / "b")]) == 0
    first, second = (json.loads((tmp_path / d / "report.json").read_text())["validation"] for d in "ab")
    assert second["contact_force_rms_error"] == pytest.approx(first["contact_force_rms_error"], rel=1e-9)
    assert second["energy_simulated"] == pytest.approx(first["energy_simulated"], rel=1e-9)
    # a plan file's run directory is not re-validated as a run's: one line says what to do
    assert main(["validate", str(tmp_path / "a")]) == 2
    assert "validate that file again" in capsys.readouterr().err


def _spoil(plan: dict, key: str, value) -> dict:
    out = dict(plan)
    if value is None:
        del out[key]
    else:
        out[key] = value
    return out


@pytest.mark.parametrize(
    "how,expect",
    [
        (lambda p: _spoil(p, "q", p["q"][:, :-1]), "q has shape (21, 18), expected (21, 19)"),
        (lambda p: _spoil(p, "u", np.where(np.arange(12) == 3, np.nan, p["u"])), "u is not finite at index (0, 3)"),
        (lambda p: _spoil(p, "contact", p["contact"][:-1]), "contact has shape (20, 2), expected (21, 2)"),
        (lambda p: _spoil(p, "t", p["t"][::-1]), "t is not increasing"),
        (
            lambda p: _spoil(p, "joint_names", np.array([*p["joint_names"][:-1], "wrist"])),
            "joint_names do not match robot humanoid: not joints of robot humanoid: wrist; missing: ankle_roll_r",
        ),
        (
            lambda p: _spoil(p, "joint_names", p["joint_names"][[0, 2, 1, *range(3, 13)]]),
            "joint 1 is hip_roll_l, robot humanoid has hip_yaw_l there",
        ),
        (
            lambda p: _spoil(p, "actuated_joints", p["actuated_joints"][:-1]),
            "actuated_joints do not match robot humanoid's motors; missing: ankle_roll_r",
        ),
        (lambda p: _spoil(p, "u", p["u"][:, :-1]), "u has shape (21, 11), expected (21, 12)"),
        (lambda p: _spoil(p, "feet", np.array(["foot_l", "hand"])), "feet: hand is not a foot of robot humanoid"),
        (lambda p: _spoil(p, "qd", None), "qd is missing"),
        (
            lambda p: _spoil(p, "contact", None),
            "contact missing (contacts per foot: feet, contact and, optionally, foot_wrenches)",
        ),
        (
            lambda p: _spoil(p, "foot_wrenches", p["foot_wrenches"][:, :, :3]),
            "foot_wrenches has shape (21, 2, 3), expected (21, 2, 6)",
        ),
        (lambda p: _spoil(p, "mu", np.array(-0.5)), "mu must be a finite number ≥ 0"),
        (
            lambda p: _spoil(p, "contact", np.tile([True, False], (21, 1))),
            "foot_wrenches: foot foot_r is off the floor at sample 0 but carries a wrench",
        ),
        (lambda p: _spoil(p, "q", p["q"].astype(str)), "q holds <U"),
    ],
)
def test_a_malformed_plan_file_gets_one_line_naming_the_field(tmp_path, humanoid, capsys, how, expect):
    path = tmp_path / "bad.npz"
    np.savez(path, **how(squat_plan(humanoid, samples=21)))
    out = tmp_path / "run"
    assert main(["validate", str(path), "--robot", str(ROBOT), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert expect in err and err.count("\n") == 1, err
    assert not out.exists() and not list(tmp_path.glob(".run*"))  # nothing written


def test_plan_file_arguments(tmp_path, humanoid, capsys):
    path = tmp_path / "squat.npz"
    np.savez(path, **squat_plan(humanoid, samples=21))
    assert main(["validate", str(path)]) == 2
    assert "name its robot description with --robot" in capsys.readouterr().err
    assert main(["validate", str(path), "--robot", str(tmp_path / "nope.toml")]) == 2
    assert "--robot" in capsys.readouterr().err
    (tmp_path / "junk.npz").write_text("not an archive")
    assert main(["validate", str(tmp_path / "junk.npz"), "--robot", str(ROBOT), "-o", str(tmp_path / "r")]) == 2
    assert "not a NumPy .npz archive" in capsys.readouterr().err


def test_friction_usage_per_foot_beside_per_point(tmp_path, humanoid):
    """A lightly loaded corner on its friction cone reads 1.0 per point, while its foot, whose net
    force is nearly vertical, reads what it is far from sliding."""
    path = tmp_path / "squat.npz"
    np.savez(path, **squat_plan(humanoid, seconds=1.0, samples=101))
    assert main(["validate", str(path), "--robot", str(ROBOT), "-o", str(tmp_path / "a")]) == 0
    with np.load(tmp_path / "a" / "trajectory.npz") as data:
        plan = {k: data[k] for k in data.files}
    forces = plan["contact_forces"].copy()
    mu = float(plan["mu"])
    # the first corner pushes sideways at μ f_n, the next one of its foot takes it back: the foot's
    # net force is unchanged
    side = mu * forces[:, 0, 2]
    forces[:, 0, 1] += side
    forces[:, 1, 1] -= side
    plan["contact_forces"] = forces
    spoiled = tmp_path / "corner.npz"
    np.savez(spoiled, **plan)
    main(["validate", str(spoiled), "--robot", str(ROBOT), "-o", str(tmp_path / "b")])
    before = json.loads((tmp_path / "a" / "report.json").read_text())["validation"]
    v = json.loads((tmp_path / "b" / "report.json").read_text())["validation"]
    assert before["friction_usage_max_planned"] < 0.2 and v["friction_usage_max_planned"] > 0.99
    assert v["foot_friction_usage_max_planned"] == pytest.approx(before["foot_friction_usage_max_planned"], rel=1e-9)
    assert v["foot_friction_usage_max_planned"] < 0.1 and v["foot_friction_usage_max_simulated"] < 0.1
