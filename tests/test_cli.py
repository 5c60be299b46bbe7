"""The command line: `mjtraj compare`, its JSON and PNG, and one-line errors on bad input."""

import json
import subprocess
import sys

import pytest

from mjtraj.cli import main
from tests.conftest import ARM_TASK, ROOT, write_task

ROW_KEYS = {
    "phases",
    "method",
    "n_params",
    "iterations",
    "evaluations",
    "seconds",
    "energy",
    "final_time",
    "path_violation",
    "constraint_violation",
    "status",
}


def test_compare_writes_table_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "rows.json", tmp_path / "fig.png"
    assert main(["compare", str(ARM_TASK), "--phases", "4,5", "--json", str(out), "--plot", str(png), "-q"]) == 0
    table = capsys.readouterr().out
    assert table.startswith("| N | method |") and table.count("\n| 4 |") == 2
    rows = json.loads(out.read_text())["rows"]
    assert [(r["phases"], r["method"]) for r in rows] == [(4, "reduced"), (4, "full"), (5, "reduced"), (5, "full")]
    assert ROW_KEYS <= set(rows[0])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _run(*args):
    return subprocess.run([sys.executable, "-m", "mjtraj.cli", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.mark.parametrize(
    "content,expect",
    [
        ('[task]\nname="a"\nmodel="nope.xml"\nphase="line_path"\n', "task.model: file"),
        ('[task]\nname="a"\nmodel="../assets/arm2/arm2.xml"\nphase="run"\n', "task.phase: unknown phase"),
        (
            '[task]\nname="a"\nmodel="../assets/arm2/arm2.xml"\nphase="line_path"\n[path]\nsite="tip"\nx=0.363\n'
            "z_start=-0.2\nz_end=0.4\n",
            "path.z_end = 0.4 m is unreachable",
        ),
        (
            '[task]\nname="a"\nmodel="../assets/arm2/arm2.xml"\nphase="line_path"\n[path]\nsite="hand"\nx=0.363\n'
            "z_start=-0.2\nz_end=0.2\n",
            'site "hand" not in model arm2; sites: tip',
        ),
        (
            '[task]\nname="a"\nmodel="../assets/arm2/arm2.xml"\nphase="line_path"\n[path]\nsite="tip"\nx=0.363\n'
            'z_start=-0.2\nz_end=0.2\ncolor="red"\n',
            "path.color: unknown key",
        ),
        (
            '[task]\nname="a"\nmodel="../assets/arm2/arm2.xml"\nphase="line_path"\n[path]\nsite="tip"\nx="far"\n'
            "z_start=-0.2\nz_end=0.2\n",
            "path.x: must be a number",
        ),
        (
            '[task]\nname="a"\nmodel="../assets/arm2/arm2.xml"\nphase="line_path"\n[path]\nsite="tip"\nx=0.363\n'
            "z_start=-0.2\nz_end=0.2\n[discretization]\nphases=0\n",
            "discretization.phases: must be at least 1",
        ),
        ("[task\n", "not valid TOML"),
    ],
)
def test_bad_task_gives_one_line_and_exit_2(tmp_path, content, expect):
    task = tmp_path / "bad.toml"
    task.write_text(content.replace('"../assets/', f'"{ROOT}/assets/'))
    proc = _run("compare", str(task), "--phases", "4")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_bad_phases_and_missing_file_are_one_line_errors(tmp_path):
    for args, expect in (
        (["compare", str(ARM_TASK), "--phases", "9-4"], "range 9-4 is empty"),
        (["compare", str(tmp_path / "none.toml")], "does not exist"),
        (["compare", str(ARM_TASK), "--json", str(tmp_path / "no" / "x.json")], "does not exist"),
    ):
        proc = _run(*args)
        assert proc.returncode == 2 and expect in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def _small_task(tmp_path, name="ds_small", phases=3, extra=""):
    """The shipped double-support task with fewer phases and ``extra`` appended, in tmp_path."""
    text = (ROOT / "tasks" / "planar_double_support.toml").read_text() + extra
    return write_task(tmp_path, text=text, filename=f"{name}.toml", name=name, phases=phases)


def test_run_writes_the_run_directory(tmp_path):
    """mjtraj run: task.toml, model.xml (the MJCF the description made), trajectory.npz,
    simulation.npz, report.json (optimization and validation blocks), report.md, recording.rrd,
    solver.log; no overwrite; mjtraj validate replaces the validation with another controller or
    floor."""
    task = _small_task(tmp_path)
    out = tmp_path / "run"
    try:
        proc = _run("run", str(task), "-o", str(out), "-q")
        assert proc.returncode == 0, proc.stderr
        assert sorted(p.name for p in out.iterdir()) == [
            ".mjtraj-run",
            "model.xml",
            "recording.rrd",
            "report.json",
            "report.md",
            "simulation.npz",
            "solver.log",
            "task.toml",
            "trajectory.npz",
        ]
        report = json.loads((out / "report.json").read_text())
        import numpy as np

        keys = {
            "status",
            "iterations",
            "evaluations",
            "seconds",
            "energy",
            "final_time",
            "n_params",
            "constraint_violation",
            "path_violation",
        }
        assert keys <= set(report["optimization"]) and report["optimization"]["status"] == "converged"

        traj = np.load(out / "trajectory.npz")
        assert {"t", "q", "qd", "qdd", "u", "contact_forces", "contact_sites", "cop_x"} <= set(traj.files)
        assert traj["q"].shape == (traj["t"].size, 9) and traj["contact_forces"].shape == (traj["t"].size, 4, 2)
        assert not list(tmp_path.glob(".run.partial*")), "no partial directory left behind"
        v = report["validation"]
        metrics = {
            "contact_force_rms_error",
            "friction_usage_max_planned",
            "friction_usage_max_simulated",
            "cop_error_max",
            "slip_max",
            "energy_planned",
            "energy_simulated",
            "energy_relative_error",
            "tracking_rms",
            "base_position_error_max",
            "torque_saturation_fraction",
            "realtime_factor",
        }
        assert metrics <= set(v) and v["passed"] is True and v["controller"] == "qp"
        assert set(v["verdicts"]) <= set(v["thresholds"]) and all(v["verdicts"].values())
        assert "## Validation in MuJoCo" in (out / "report.md").read_text()
        sim = np.load(out / "simulation.npz")
        assert sim["body_forces"].shape == (sim["t"].size, 2, 3) and sim["q"].shape == (sim["t"].size, 9)
        # validate again on a floor far more slippery than planned: it fails and says so
        proc = _run("validate", str(out), "--mu", "0.15", "--controller", "pd")
        assert proc.returncode == 1 and "FAILED" in proc.stdout and "slip_max" in proc.stdout, proc.stdout
        again = json.loads((out / "report.json").read_text())
        assert again["validation"]["floor_mu"] == 0.15 and again["validation"]["controller"] == "pd"
        assert again["optimization"] == report["optimization"]
        assert not list(out.glob(".*partial*"))
        assert _run("validate", str(out)).returncode == 0
        again = _run("run", str(task), "-o", str(out), "-q")
        assert again.returncode == 2 and "exists; pass --force" in again.stderr
        assert _run("run", str(task), "-o", str(out), "-q", "--force").returncode == 0
    finally:
        task.unlink()


@pytest.mark.parametrize(
    "extra,expect",
    [
        ('\n[path]\nsite = "tip"\n', "[path]: unknown section for phase double_support"),
        ("\n[feet2]\nx = 1\n", "[feet2]: unknown section"),
    ],
)
def test_bad_biped_task_sections(tmp_path, extra, expect):
    task = _small_task(tmp_path, extra=extra)
    try:
        proc = _run("run", str(task), "-o", str(tmp_path / "r"), "-q")
    finally:
        task.unlink()
    assert proc.returncode == 2 and expect in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "r").exists()


def test_unreachable_pelvis_is_one_line(tmp_path):
    task = _small_task(tmp_path)
    task.write_text(task.read_text().replace("start = [-0.08, 0.60, 0.0]", "start = [-0.08, 0.70, 0.0]"))
    try:
        proc = _run("run", str(task), "-o", str(tmp_path / "r"), "-q")
    finally:
        task.unlink()
    assert proc.returncode == 2, proc.stderr
    assert f"{task}: pelvis.start = [-0.08, 0.7, 0.0]: leg r cannot reach its ankle" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_validate_errors_are_one_line(tmp_path):
    (tmp_path / "notarun").mkdir()
    for args, expect in (
        (["validate", str(tmp_path / "missing")], "does not exist"),
        (["validate", str(tmp_path / "notarun")], "is not a run directory made by mjtraj run"),
        (["validate", str(tmp_path / "notarun"), "--timestep", "-1"], "must be positive"),
        (["validate", str(tmp_path / "notarun"), "--controller", "lqr"], "invalid choice"),
    ):
        proc = _run(*args)
        assert proc.returncode == 2 and expect in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize(
    "extra,expect",
    [
        ('\n[validation]\ncontroller = "lqr"\n', "validation.controller: 'lqr' is not a choice; controllers: qp, pd"),
        ("\n[validation]\nslip = 0.1\n", "validation.slip: unknown key"),
        ("\n[validation]\ntimestep = 0\n", "validation.timestep: must be positive"),
        ("\n[validation]\nslip_max = -1.0\n", "validation.slip_max: must be ≥ 0"),
        ('\n[validation]\ntracking_rms = "small"\n', "validation.tracking_rms: must be a number"),
    ],
)
def test_bad_validation_section(tmp_path, extra, expect):
    task = _small_task(tmp_path, name=f"val_{abs(hash(extra)) % 1000}", extra=extra)
    try:
        proc = _run("run", str(task), "-o", str(tmp_path / "r"), "-q")
    finally:
        task.unlink()
    assert proc.returncode == 2 and expect in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "r").exists()
