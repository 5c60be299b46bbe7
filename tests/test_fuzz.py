"""Property-based fuzzing (hypothesis, bounded and derandomized): mutated shipped tasks and odd
command-line options give exit 2 with one line, or a valid run; never a traceback, never a report
with a non-finite number, never a file changed outside the run directory."""

from __future__ import annotations

import json
import math
import tomllib

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from mjtraj.cli import main

from .conftest import ROOT, write_task

SHIPPED = sorted(p for p in (ROOT / "tasks").glob("*.toml") if not p.name.startswith("."))
FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,  # the same cases on every run: a failure here is reproducible
    database=None,  # nothing written into the checkout
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

ODD_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1, 2**63, -(2**63), 10**12, 1e-300, 1e308, -0.0]),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.floats(min_value=-1.0, max_value=1.0),  # plausible values too, so that some mutations run
    st.integers(min_value=1, max_value=12),
)
ODD_VALUES = st.one_of(
    ODD_NUMBERS,
    st.text(st.characters(exclude_categories=("Cs",)), max_size=40),
    st.booleans(),
    st.lists(ODD_NUMBERS, max_size=8),
    st.just({}),
)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{}"
    return str(value)


def _keys(path):
    data = tomllib.loads(path.read_text())
    return [(section, key) for section, table in data.items() if isinstance(table, dict) for key in table]


@st.composite
def mutations(draw, tasks=SHIPPED):
    """A shipped task's text with one key replaced, removed, or one unknown key added."""
    path = draw(st.sampled_from(tasks))
    section, key = draw(st.sampled_from(_keys(path)))
    lines = path.read_text().splitlines()
    kind = draw(st.sampled_from(["replace", "replace", "scale", "remove", "add"]))
    current = None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if stripped.startswith("["):
            current = stripped.strip("[]").strip()
        elif current == section and stripped.split("=", 1)[0].strip() == key:
            value = tomllib.loads(stripped.split("#", 1)[0]).get(key)
            if kind == "scale" and isinstance(value, int | float) and not isinstance(value, bool):
                factor = draw(st.sampled_from([0.0, 0.5, 0.9, 1.1, 2.0, 10.0, -1.0]))
                lines[i] = f"{key} = {_toml(type(value)(value * factor))}"
            elif kind in ("replace", "scale"):
                lines[i] = f"{key} = {_toml(draw(ODD_VALUES))}"
            elif kind == "remove":
                lines[i] = ""
            else:
                lines.insert(i, f"{draw(st.from_regex(r'[a-z_]{1,12}', fullmatch=True))}_x = 1")
            break
    return path, "\n".join(lines) + "\n"


def _snapshot(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _strict_json(text: str):
    def refuse(token):
        raise ValueError(f"non-finite number {token} in report.json")

    return json.loads(text, parse_constant=refuse)


def _one_line_or_ok(code: int, err: str) -> None:
    event(f"exit {code}")  # shown by --hypothesis-show-statistics
    assert code in (0, 1, 2), code
    assert "Traceback" not in err, err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mjtraj"), err


@FUZZ
@given(case=mutations())
def test_a_mutated_shipped_task_is_checked_in_one_line(case, tmp_path_factory, monkeypatch, capsys):
    """mjtraj check on any one-key mutation of any shipped task: ok, or exit 2 with one line."""
    base, text = case
    folder = tmp_path_factory.mktemp("check")
    monkeypatch.chdir(folder)
    path = write_task(folder, base.stem, text=text)
    code = main(["check", str(path)])
    _one_line_or_ok(code, capsys.readouterr().err)
    assert sorted(p.name for p in folder.iterdir()) == ["task.toml"], "check writes nothing"


@settings(FUZZ, max_examples=25)
@given(case=mutations(tasks=[ROOT / "tasks" / "arm2_vertical_line.toml"]))
def test_a_mutated_task_runs_or_is_refused_and_touches_nothing_else(case, tmp_path_factory, monkeypatch, capsys):
    """mjtraj run on mutations of the arm's task (the fastest to run whole): a run directory whose
    report has only finite numbers, or exit 2 with one line; nothing else in the folder changes."""
    base, text = case
    folder = tmp_path_factory.mktemp("run")
    monkeypatch.chdir(folder)
    path = write_task(folder, base.stem, text=text)
    (folder / "sentinel.txt").write_text("mine")
    before = _snapshot(folder)
    code = main(["run", str(path), "-o", "out", "-q"])
    _one_line_or_ok(code, capsys.readouterr().err)
    after = _snapshot(folder)
    assert {k: v for k, v in after.items() if not k.startswith("out/")} == before
    if code in (0, 1):
        report = _strict_json((folder / "out" / "report.json").read_text())
        assert report["optimization"]["status"] and "validation" in report
    else:
        assert not (folder / "out").exists()


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("arm")
    task = write_task(folder, "arm2_vertical_line")
    assert main(["run", str(task), "-o", str(folder / "run"), "-q"]) == 0
    return folder / "run"


OPTION_VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "-1", "0", "1e308", "1e-9", "abc", "", "1e", "0x10", "4-2", "9-4"]),
    st.sampled_from(["0.002", "0.5", "1", "2", "4", "4,5", "pd", "qp", "out.json", "out.png"]),  # some that work
    st.sampled_from(["a\0b", "x" * 5000]),  # not paths: a NUL byte, too long
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=12),
)


@settings(FUZZ, max_examples=40)
@given(
    command=st.sampled_from(["validate", "compare", "run"]),
    option=st.sampled_from(["--timestep", "--mu", "--hold", "--controller", "--phases", "-j", "--json", "--plot"]),
    value=OPTION_VALUES,
)
def test_odd_option_values_are_refused_in_one_line_or_work(
    arm_run, command, option, value, capsys, tmp_path_factory, monkeypatch
):
    """Every option of validate, compare and run with an odd value: a one-line error (exit 2) or
    a result; a validate that works leaves a report with finite numbers. Run in a folder of its
    own: an output file named by the odd value lands there, and nothing else is written."""
    if value.startswith("-") and value not in ("-1", "-inf"):
        return  # a value like "--x" is another option to argparse, not this one's value
    folder = tmp_path_factory.mktemp("opt")
    monkeypatch.chdir(folder)
    if option in ("--json", "--plot"):
        value = value.lstrip("/")  # relative: inside the folder
    task = write_task(folder, "arm2_vertical_line")
    target = {"validate": str(arm_run), "compare": str(task), "run": str(task)}[command]
    extra = ["-o", str(folder / "out")] if command == "run" else []
    if command == "compare":
        extra = ["--phases", "4"] if option != "--phases" else []
    argv = [command, target, *extra, option, value]
    if command != "validate":
        argv.append("-q")
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: usage errors
        code = exc.code
    _one_line_or_ok(code, capsys.readouterr().err)
    if command == "validate" and code in (0, 1):
        _strict_json((arm_run / "report.json").read_text())
