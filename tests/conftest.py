"""Shared fixtures: the arm of section III loaded once, its path phase and its task."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis.configuration import set_hypothesis_home_dir

from mjtraj.model import load_robot
from mjtraj.phases import LinePath
from mjtraj.task import load_task

ROOT = Path(__file__).resolve().parents[1]
# hypothesis keeps a cache even without a database: in a temporary folder, not in the checkout,
# removed when the test run ends (one was left in /tmp per run)
_HYPOTHESIS_HOME = tempfile.mkdtemp(prefix="mjtraj-hypothesis-")
atexit.register(shutil.rmtree, _HYPOTHESIS_HOME, ignore_errors=True)
set_hypothesis_home_dir(_HYPOTHESIS_HOME)
ARM = ROOT / "assets" / "arm2" / "arm2.xml"
ARM_TASK = ROOT / "tasks" / "arm2_vertical_line.toml"
Z_MAX = float(np.sqrt(0.5**2 - 0.363**2))


@pytest.fixture(scope="session")
def arm():
    return load_robot(ARM)


@pytest.fixture(scope="session")
def arm_path(arm):
    return LinePath(arm, "tip", 0.363, -Z_MAX + 0.1, Z_MAX - 0.1)


@pytest.fixture(scope="session")
def arm_task():
    return load_task(ARM_TASK)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


@pytest.fixture(scope="session")
def shipped_run():
    """The shipped task ``name`` optimized as it is, once per test session: shipped_run(name)."""
    from mjtraj.optimize import optimize

    runs = {}

    def get(name: str):
        if name not in runs:
            runs[name] = optimize(load_task(ROOT / "tasks" / f"{name}.toml"))
        return runs[name]

    return get


def write_task(
    folder: Path, base: str = "planar_double_support", text: str | None = None, filename: str = "task.toml", **keys
) -> Path:
    """A copy of the shipped task ``base`` in ``folder`` (never in tasks/), its model path made
    absolute; ``keys`` replace the first line that sets each key (``name="x"`` → ``name = "x"``),
    values written as TOML (strings quoted, lists as lists)."""
    import json

    source = ROOT / "tasks" / f"{base}.toml"
    lines = (text if text is not None else source.read_text()).splitlines()
    model = _key(lines, "model")
    if "model" not in keys and isinstance(model, str):  # relative to the shipped task: made absolute
        keys["model"] = str((source.parent / model).resolve())
    for key, value in keys.items():
        toml = json.dumps(value) if isinstance(value, str | list) else repr(value).lower()
        for i, line in enumerate(lines):
            if line.split("=", 1)[0].strip() == key:
                lines[i] = f"{key} = {toml}"
                break
        else:
            raise KeyError(f"{source} sets no {key}")
    path = folder / filename
    path.write_text("\n".join(lines) + "\n")
    return path


def _key(lines: list[str], key: str):
    """The value of the first line that sets ``key``, or None where there is none or it is not TOML."""
    import tomllib

    for line in lines:
        if line.split("=", 1)[0].strip() == key:
            try:
                return tomllib.loads(line).get(key)
            except tomllib.TOMLDecodeError:
                return None
    return None


def start_mjtraj(*args: str, until: str = "iteration", timeout: float = 120.0):
    """``python -m mjtraj ARGS`` started, returned once a line of its stderr holds ``until`` (or
    after ``timeout`` s): e.g. the optimizer under way, or a batch's task finished."""
    import signal
    import subprocess
    import sys
    import time

    def interruptible():  # a suite started in the background (`cmd &`) ignores SIGINT, and so would mjtraj
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(
        [sys.executable, "-m", "mjtraj", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=interruptible,
    )
    deadline = time.time() + timeout
    for line in proc.stderr:
        if until in line or time.time() > deadline:
            break
    return proc
