"""Task files (mjtraj.task): every number finite and in range, files that are files, sizes that
fit, one line naming the key; and the JSON Schema that editors use."""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import jsonschema
import pytest

from mjtraj.cli import main
from mjtraj.errors import TaskError
from mjtraj.task import load_task, schema

from .conftest import ROOT, write_task

SHIPPED = sorted(p for p in (ROOT / "tasks").glob("*.toml") if not p.name.startswith("."))


def _numbers(data: dict, prefix: str = ""):
    """(dotted key, value) of every number and every vector element in a TOML table."""
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _numbers(value, f"{prefix}{key}.")
        elif isinstance(value, int | float) and not isinstance(value, bool):
            yield f"{prefix}{key}", None
        elif isinstance(value, list) and all(isinstance(v, int | float) for v in value):
            for i in range(len(value)):
                yield f"{prefix}{key}", i


def _set(text: str, section: str, key: str, index: int | None, value: str) -> str:
    """The TOML text with section.key (or its element) set to ``value`` (TOML syntax)."""
    data = tomllib.loads(text)
    old = data[section][key]
    if index is not None:
        items = [repr(float(v)) for v in old]
        items[index] = value
        value = "[" + ", ".join(items) + "]"
    lines, current = text.splitlines(), None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if stripped.startswith("[") and not stripped.startswith("[["):
            current = stripped.strip("[]").strip()
        elif current == section and stripped.split("=", 1)[0].strip() == key:
            lines[i] = f"{key} = {value}"
            return "\n".join(lines) + "\n"
    raise AssertionError(f"{section}.{key} not found")


def _resolved(path: Path) -> str:
    """The task with every default written out (RUN_DIR/task.toml), so every key is mutated."""
    from mjtraj.run import resolved_toml

    return resolved_toml(load_task(path))


RESOLVED = {task: _resolved(task) for task in SHIPPED}
CASES = [
    (task, key, index)
    for task in SHIPPED
    for key, index in _numbers(tomllib.loads(RESOLVED[task]))
    if not key.startswith("task.")
]


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e308"])
def test_no_number_of_any_shipped_task_takes_nan_inf_or_a_huge_value(tmp_path, value):
    """Each number (and vector element) of every shipped task, its defaults written out, replaced
    in turn: load_task says which key in one line (they passed before, then gave tracebacks,
    hangs, floods of solver warnings or false successes)."""
    assert len(CASES) >= 250  # every number of every section, defaults included (about 80 without)
    for task, dotted, index in CASES:
        section, key = dotted.split(".", 1)
        text = _set(RESOLVED[task], section, key, index, value)
        path = write_task(tmp_path, task.stem, text=text)
        with pytest.raises(TaskError) as info:
            load_task(path)
        message = str(info.value)
        assert f"{section}.{key}" in message and "\n" not in message, (task.name, dotted, message)
        if value == "nan" or "inf" in value:
            assert any(s in message for s in ("finite", "must be at", "must be ≥", "an integer")), message


@pytest.mark.parametrize(
    "keys,expect",
    [
        ({"phases": 10**12}, "discretization.phases: must be at most 200, got 1000000000000"),
        ({"samples_per_phase": 0}, "discretization.samples_per_phase: must be at least 1"),
        ({"tolerance": float("inf")}, "optimization.tolerance: must be a finite number"),
        ({"f_min": float("nan")}, "contacts.f_min: must be a finite number"),
        ({"max_iterations": 2.5}, "optimization.max_iterations: must be an integer, got 2.5"),
        ({"max_iterations": True}, "optimization.max_iterations: must be an integer, got True"),
        ({"left_x": "0.1"}, "feet.left_x: must be a number, got '0.1'"),
        ({"start": [0.0, 0.6]}, "pelvis.start: must be a list of three numbers"),
        ({"start": [0.0, 0.6, "up"]}, "pelvis.start[2]: must be a number"),
        ({"formulation": "medium"}, "optimization.formulation: 'medium' is not a choice; formulations: reduced, full"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_key(tmp_path, keys, expect, capsys):
    path = write_task(tmp_path, **keys)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err


@pytest.mark.parametrize("value", ["0", '"all"', "2.5"])
def test_workers_is_auto_or_a_count_in_one_line(tmp_path, value, capsys):
    text = (ROOT / "tasks" / "planar_double_support.toml").read_text()
    path = write_task(tmp_path, text=text.replace("[optimization]", f"[optimization]\nworkers = {value}", 1))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    shown = value.strip('"')
    shown = repr(shown) if value.startswith('"') else shown
    expect = f'optimization.workers: must be "auto" or an integer from 1 to 256, got {shown}'
    assert err == [f"mjtraj: error: {path}: {expect}"]


def test_a_simulation_too_large_for_memory_is_refused_before_anything_is_built(tmp_path):
    """A 1 µs step held for an hour is 3.6e9 steps: refused by the estimate, naming the keys."""
    text = (ROOT / "tasks" / "arm2_vertical_line.toml").read_text() + "\n[validation]\ntimestep = 1e-6\nhold = 3600.0\n"
    path = write_task(tmp_path, text=text)
    with pytest.raises(TaskError, match=r"needs about .* GiB \(simulation arrays\).*validation.timestep"):
        load_task(path)


def test_task_files_that_are_not_files_or_not_text(tmp_path, capsys):
    """A directory, a fifo, bytes that are not UTF-8, a read error (EIO: /proc/self/mem is a
    regular file that cannot be read from its start), a symlink loop for the model: each one line
    naming the file and what it is (a directory or fifo used to "not exist")."""
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b'[task]\nname = "caf\xe9"\n')
    loop = tmp_path / "loop.xml"
    loop.symlink_to(tmp_path / "loop.xml")
    looped = write_task(tmp_path, filename="looped.toml", model=str(loop))
    for path, expect in (
        (tmp_path, "is a directory, not a file"),
        (fifo, "is not a regular file"),
        (binary, "not UTF-8 text (byte 18)"),
        (looped, "task.model: file"),
        (tmp_path / "none.toml", "does not exist"),
        (Path("/proc/self/mem"), "cannot be read: Input/output error"),
    ):
        assert main(["check", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expect in err[0] and str(path.name) in err[0], err
    assert main(["check", str(looped)]) == 2
    assert "Too many levels of symbolic links" in capsys.readouterr().err


def test_every_shipped_task_satisfies_the_json_schema_and_bad_ones_do_not():
    """The schema that `mjtraj schema` writes accepts every shipped task and rejects a value out of
    range, an unknown key, a section of another phase and a vector of the wrong length. (JSON
    Schema has no NaN: finiteness is mjtraj check's alone.)"""
    spec = schema()
    jsonschema.Draft202012Validator.check_schema(spec)
    validator = jsonschema.Draft202012Validator(spec)
    for task in SHIPPED:
        data = tomllib.loads(task.read_text())
        errors = list(validator.iter_errors(data))
        assert not errors, (task.name, errors[0].message)
    data = tomllib.loads((ROOT / "tasks" / "planar_double_support.toml").read_text())
    for spoil in (
        lambda d: d["contacts"].update(f_min=-1.0),
        lambda d: d["contacts"].update(colour="red"),
        lambda d: d.update(path={"site": "tip", "x": 0.3, "z_start": 0.0, "z_end": 0.1}),
        lambda d: d["pelvis"].update(start=[0.0, 0.6]),
        lambda d: d["discretization"].update(phases=10**6),
    ):
        copy = json.loads(json.dumps(data))
        spoil(copy)
        assert not validator.is_valid(copy), copy


def test_check_reports_every_bad_file_not_only_the_first(tmp_path, capsys):
    """check A B C with A and C bad: a line for each, B's ok line, exit 2."""
    first = write_task(tmp_path, filename="a.toml", phases=0)
    good = write_task(tmp_path, "arm2_vertical_line", filename="b.toml")
    last = write_task(tmp_path, filename="c.toml", f_min=float("nan"))
    assert main(["check", str(first), str(good), str(last)]) == 2
    out, err = capsys.readouterr()
    errors = err.strip().splitlines()
    assert len(errors) == 2 and "a.toml: discretization.phases" in errors[0] and "c.toml: contacts.f_min" in errors[1]
    assert out.count(": ok: ") == 1 and "b.toml" in out


def test_schema_command_writes_the_schema(tmp_path, capsys):
    out = tmp_path / "mjtraj-task.schema.json"
    assert main(["schema", "-o", str(out)]) == 0
    assert json.loads(out.read_text()) == schema()
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out)["title"] == "mjtraj task file"
    assert main(["schema", "-o", str(tmp_path)]) == 2


@pytest.mark.parametrize(
    "args,expect",
    [
        (["validate", "RUN", "--timestep", "nan"], "--timestep: nan must be a finite number"),
        (["validate", "RUN", "--hold", "inf"], "--hold: inf must be a finite number"),
        (["validate", "RUN", "--mu", "1e308"], "--mu: 1e308 must be at most 10"),
        (["run", "TASK", "-j", "0"], "-j/--jobs: 0 must be at least 1"),
        (["compare", "TASK", "--json", "DIR"], "--json DIR: is a directory"),
        (["compare", "TASK", "--phases", "4-1000000"], "--phases"),
        (["compare", "TASK", "--json", "a\0b"], "--json: 'a\\x00b' is not a path (it holds a NUL byte)"),
        (["validate", "a\0b"], "is not a path"),
        (["run", "TASK", "-o", "a\0b"], "is not a path"),
    ],
)
def test_bad_options_are_one_line(tmp_path, args, expect, capsys):
    task = write_task(tmp_path, "arm2_vertical_line")
    args = [str(task) if a == "TASK" else str(tmp_path) if a in ("RUN", "DIR") else a for a in args]
    expect = expect.replace("DIR", str(tmp_path))
    with pytest.raises(SystemExit) as info:
        code = main(args)
        raise SystemExit(code)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err


def test_a_spoiled_run_directory_is_one_line_naming_the_file(tmp_path, capsys):
    """validate on a run whose trajectory.npz was truncated or whose report.json holds [1, 2, 3]."""
    task = write_task(tmp_path, "arm2_vertical_line")
    run = tmp_path / "run"
    assert main(["run", str(task), "-o", str(run), "-q"]) == 0
    capsys.readouterr()
    good = {name: (run / name).read_bytes() for name in ("trajectory.npz", "report.json")}
    for name, content, expect in (
        ("trajectory.npz", good["trajectory.npz"][:1000], "trajectory.npz: cannot be read"),
        ("report.json", b"[1, 2, 3]", "report.json: not a report of mjtraj run"),
        ("report.json", b"\xff\xfe", "report.json: not valid JSON"),
    ):
        (run / name).write_bytes(content)
        assert main(["validate", str(run)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expect in err[0], err
        (run / name).write_bytes(good[name])
    assert main(["validate", str(run)]) == 0
    assert Path(run / "report.json").read_bytes() != b"[1, 2, 3]"
