"""Monte Carlo validation: the same seed gives the same trials (in one process or two), and a plan
spoiled on purpose fails more trials than the one it was made from."""

import json

import numpy as np
import pytest

from mjtraj.cli import main
from tests.conftest import ROOT
from tests.test_plan_file import ROBOT, humanoid, squat_plan  # noqa: F401 (the fixture)


def _validated_squat(tmp_path, robot, name="squat") -> tuple:
    path = tmp_path / f"{name}.npz"
    np.savez(path, **squat_plan(robot, seconds=1.0, samples=101))
    out = tmp_path / name
    assert main(["validate", str(path), "--robot", str(ROBOT), "-o", str(out)]) == 0
    return path, out


def _trials(run_dir) -> list:
    return json.loads((run_dir / "robustness.json").read_text())["trials"]


def test_the_same_seed_gives_the_same_trials(tmp_path, humanoid, capsys):  # noqa: F811
    _, run = _validated_squat(tmp_path, humanoid)
    capsys.readouterr()
    assert main(["validate", str(run), "--trials", "4", "--seed", "7"]) in (0, 1)
    err = capsys.readouterr().err
    assert "trial 1/4" in err and "trial 4/4" in err  # progress on stderr
    first = _trials(run)
    assert main(["validate", str(run), "--trials", "4", "--seed", "7", "-j", "2"]) in (0, 1)
    second = _trials(run)
    assert [t["drawn"] for t in first] == [t["drawn"] for t in second]
    assert [t["metrics"] for t in first] == [t["metrics"] for t in second]
    assert main(["validate", str(run), "--trials", "4", "--seed", "8"]) in (0, 1)
    assert [t["drawn"] for t in _trials(run)] != [t["drawn"] for t in first]
    report = json.loads((run / "report.json").read_text())
    r = report["robustness"]
    assert r["trials"] == 4 and r["seed"] == 8 and 0 <= r["pass_rate"] <= 1
    assert set(r["metrics"]["slip_max"]) == {"median", "p95", "worst"}
    assert (run / "robustness_worst.npz").is_file() and (run / "robustness_worst.rrd").is_file()
    assert "## Monte Carlo validation" in (run / "report.md").read_text()
    # the trials differ from each other, and each one from the nominal world
    masses = {t["drawn"]["total_mass_scale"] for t in first}
    assert len(masses) == 4 and 1.0 not in masses


def test_a_spoiled_plan_fails_more_trials(tmp_path, humanoid):  # noqa: F811
    """Tracked by planned torques and joint PD (controller pd), the squat with its torques × 0.8
    fails more of the same eight trials than the squat itself."""
    plan = squat_plan(humanoid, seconds=1.0, samples=101)
    good_path, bad_path = tmp_path / "squat.npz", tmp_path / "weak.npz"
    np.savez(good_path, **plan)
    np.savez(bad_path, **(plan | {"u": 0.8 * plan["u"]}))
    for path in (good_path, bad_path):
        out = tmp_path / path.stem
        args = ["validate", str(path), "--robot", str(ROBOT), "-o", str(out), "--controller", "pd"]
        main([*args, "--trials", "8", "--seed", "0", "-j", "2"])
    good, bad = (json.loads((tmp_path / n / "report.json").read_text())["robustness"] for n in ("squat", "weak"))
    assert good["passed"] == 8
    assert bad["passed"] < good["passed"]


def test_monte_carlo_arguments(tmp_path, capsys):
    assert main(["validate", str(ROOT / "tasks"), "--seed", "3"]) == 2
    assert "give --trials N too" in capsys.readouterr().err


def test_margins_keep_the_plan_inside_the_derated_limits():
    """friction_margin m: the planar double support, which uses its whole cone (usage 1.0), plans
    within μ (1 - m) of the floor's μ, which the validation keeps; torque_margin: the envelope (25)
    of u_max (1 - m), while the simulation's motors keep their own u_max; cop_margin d: the feet's
    centres of pressure d inside their soles (0.014 m from an edge without it)."""
    import tomllib

    from mjtraj.api import solve, task_from_dict, validate

    path = ROOT / "tasks" / "planar_double_support.toml"
    data = tomllib.loads(path.read_text())
    data["contacts"] = data.get("contacts", {}) | {"friction_margin": 0.2, "torque_margin": 0.3, "cop_margin": 0.02}
    task = task_from_dict(data, path.parent)
    result = solve(task)
    assert result.status == "converged"
    plan = result.plan()
    robot = result.optimization.formulation.robot
    nominal = robot.nominal
    assert np.allclose(robot.motors.torque_max, 0.7 * nominal.motors.torque_max)
    f = plan["contact_forces"]
    loaded = f[:, :, -1] > 1.0
    usage = np.abs(f[:, :, 0])[loaded] / (float(plan["mu"]) * f[:, :, -1][loaded])
    assert float(plan["mu"]) == 0.8 and usage.max() <= 0.8 * (1 + 1e-6) and usage.max() > 0.79
    u, v = plan["u"], plan["qd"][:, robot.actuated_v_index]
    reach = np.abs(u) / robot.motors.torque_max + np.abs(v) / robot.motors.speed_max
    assert reach.max() <= 1 + 1e-6  # (25) with the derated u_max
    # cop_margin d: each foot's centre of pressure at least d from its heel and its toe
    sites = [str(s) for s in plan["contact_sites"]]
    closest = np.inf
    for foot in robot.feet.values():
        idx = [i for i, s in enumerate(sites) if s in foot.sites()]
        x = np.array([foot.sites()[sites[i]][0] for i in idx])
        fz = f[:, idx, -1]
        cop = fz @ x / fz.sum(axis=1)
        closest = min(closest, (cop - foot.sole_x[0]).min(), (foot.sole_x[1] - cop).min())
    assert closest >= 0.02 - 1e-6
    check = validate(task, result)
    assert check["friction_usage_max_planned"] == pytest.approx(usage.max(), rel=1e-6)
