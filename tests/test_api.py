"""The Python API (mjtraj.api, at the package top): the README's example run verbatim, tasks built
in code, run directories written and read back."""

from __future__ import annotations

import contextlib
import io
import os
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

import mjtraj

ROOT = Path(__file__).resolve().parents[1]


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## From Python", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the README's From Python section has no python block"
    return match.group(1)


def test_the_readme_python_example_runs_verbatim_and_says_what_it_found(monkeypatch):
    """The README's example, executed as written from the repository's root: the planar double
    support converges, passes in MuJoCo, and the plan it returns is the run's arrays."""
    monkeypatch.chdir(ROOT)
    out = io.StringIO()
    scope: dict = {}
    with contextlib.redirect_stdout(out):
        exec(compile(_readme_example(), "README.md", "exec"), scope)  # noqa: S102
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("converged ") and lines[0].endswith(" s")
    assert lines[1].startswith("passed CoP error")
    result, check, plan = scope["result"], scope["check"], scope["plan"]
    assert result.energy == pytest.approx(73.1339, rel=1e-3)
    assert check["passed"] and check["cop_error_max"] < 0.03
    assert plan["q"].shape[0] == plan["t"].shape[0] and np.all(np.diff(plan["t"]) > 0)
    assert plan["t"][-1] == pytest.approx(result.final_time)


def test_a_task_built_in_code_equals_the_file_it_mirrors():
    """task_from_dict on the sections of a shipped task file gives the task load_task reads."""
    path = ROOT / "tasks" / "humanoid_walk.toml"
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    built = mjtraj.task_from_dict(data, folder=path.parent)
    loaded = mjtraj.load_task(path)
    assert built.model == loaded.model
    for section in ("walk", "contacts", "discretization", "optimization", "validation"):
        assert getattr(built, section) == getattr(loaded, section)
    data["walk"]["speed"] = 0.3  # a variant, as a sweep makes one
    assert mjtraj.task_from_dict(data, folder=path.parent).walk.speed == 0.3


BIPED = "../robots/planar_biped.toml"


@pytest.mark.parametrize(
    "data, words",
    [
        ({"task": {"name": "x", "model": BIPED, "phase": "double_support"}}, "[pelvis]: missing"),
        ({"task": {"name": "x", "model": "nowhere.toml", "phase": "double_support"}}, "task.model"),
        ({"task": {"name": "x", "model": BIPED, "phase": "flying"}}, "unknown phase"),
        ({"task": {"name": "x", "model": object(), "phase": "walk"}}, "not a task value"),
        ({"task": "x"}, "must be a dict"),
    ],
)
def test_a_bad_task_built_in_code_is_one_line_naming_what_is_wrong(data, words):
    with pytest.raises(mjtraj.TaskError) as caught:
        mjtraj.task_from_dict(data, folder=ROOT / "tasks")
    message = str(caught.value)
    assert words in message and "\n" not in message


def test_run_task_writes_a_run_directory_that_open_run_reads_back(tmp_path):
    """run_task does what `mjtraj run` does; open_run returns its task, report, plan and simulation,
    and refuses a folder that is not a run directory in one line."""
    task = mjtraj.load_task(ROOT / "tasks" / "arm2_vertical_line.toml")
    report = mjtraj.run_task(task, tmp_path / "arm")
    back = mjtraj.open_run(tmp_path / "arm")
    assert back.report == report and back.task.name == task.name
    assert back.report["optimization"]["status"] == "converged"
    assert back.plan["q"].shape[1] == 2 and back.simulation is not None
    assert back.simulation["t"][-1] == pytest.approx(back.plan["t"][-1], abs=1e-3)  # the plan's span, at 1 ms
    os.makedirs(tmp_path / "plain")
    with pytest.raises(mjtraj.MjtrajError, match="not a run directory"):
        mjtraj.open_run(tmp_path / "plain")
    with pytest.raises(mjtraj.MjtrajError, match="--force"):
        mjtraj.run_task(task, tmp_path / "arm")  # an existing run directory needs force
