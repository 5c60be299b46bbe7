"""What piqp and MuJoCo print goes to the run directory, bounded, not to the console or to the
current directory (mjtraj.native_output)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import piqp

import mjtraj.run
from mjtraj.cli import main
from mjtraj.native_output import MAX_LINES, NativeOutput

from .conftest import write_task

PIQP_SAYS = "h_l[i] and h_u[i] are both close to -/+ infinity"


def _talk(piqp_times: int = 1, mujoco_times: int = 1) -> None:
    """Make piqp print from C++ (a row with both bounds infinite) and MuJoCo warn (a NaN state)."""
    for _ in range(piqp_times):
        solver = piqp.DenseSolver()
        solver.setup(np.eye(2), np.ones(2), None, None, np.eye(2), None, np.array([np.inf, 1.0]))
        solver.solve()
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    for _ in range(mujoco_times):  # MuJoCo warns once per data and kind of warning
        data = mujoco.MjData(model)
        data.qvel[:] = np.nan
        mujoco.mj_step(model, data)


def test_the_libraries_messages_go_to_the_file_and_progress_to_the_console(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    with NativeOutput(tmp_path / "out.log") as native:
        _talk(piqp_times=3, mujoco_times=5)
        with native.console():
            print("progress line", flush=True)
    out, err = capfd.readouterr()
    assert "progress line" in out and PIQP_SAYS not in out + err
    lines, total = native.library_lines()
    assert total == 9 and sum(PIQP_SAYS in line for line in lines) == 3  # piqp prints 3 lines a time
    assert sum(native.mujoco_warnings.values()) == 5 and "Nan, Inf or huge value" in native.mujoco_log()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.log"], "no MUJOCO_LOG.TXT in the current folder"


def test_the_file_is_read_back_bounded(tmp_path):
    with NativeOutput(tmp_path / "out.log") as native:
        _talk(piqp_times=MAX_LINES)
    lines, total = native.library_lines()
    assert total == 3 * MAX_LINES and len(lines) == MAX_LINES + 1 and lines[-1] == f"... and {2 * MAX_LINES} more lines"


def test_a_run_keeps_the_libraries_messages_in_its_directory(tmp_path, monkeypatch, capfd):
    """A run during whose simulation piqp prints 300 times and MuJoCo warns 1000 times: the console
    has the progress lines and the summary only; solver.log and the run's MUJOCO_LOG.TXT have the
    messages, the report counts them, the current folder gets nothing."""
    monkeypatch.chdir(tmp_path)
    original = mjtraj.run.validate_plan

    def noisy(*args, **kwargs):
        _talk(piqp_times=300, mujoco_times=1000)
        return original(*args, **kwargs)

    monkeypatch.setattr(mjtraj.run, "validate_plan", noisy)
    task = write_task(tmp_path, "arm2_vertical_line")
    assert main(["run", str(task), "-o", "run"]) == 0
    out, err = capfd.readouterr()
    assert PIQP_SAYS not in out + err and "Nan, Inf" not in out + err
    assert "iteration" in err and "simulating the plan" in err and "arm2_vertical_line: converged" in out
    progress = ("  iteration ", "  optimizing ", "  simulating ", "  writing ")
    assert all(line.startswith(progress) for line in err.splitlines()), err
    assert len(out.splitlines()) == 2  # the summary: optimization and validation
    run = tmp_path / "run"
    log = (run / "solver.log").read_text()
    assert "What piqp and MuJoCo printed during the run (900 lines)" in log and log.count(PIQP_SAYS) == 300
    assert "1000 x  Nan, Inf or huge value" in (run / "MUJOCO_LOG.TXT").read_text()
    report = json.loads((run / "report.json").read_text())
    assert report["messages"] == {"library_lines": 900, "mujoco_warnings": 1000}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "task.toml"]
    assert not list(run.glob(".native*"))
