"""Run directories: a run never deletes or overwrites what mjtraj did not make (mjtraj.rundir).

Every case runs in a scratch tree that holds a sentinel file beside and above the run path, and
another run's directory; after each, every one of them is still there, byte for byte.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mjtraj.cli import main
from mjtraj.errors import RunDirectoryError
from mjtraj.rundir import MARKER, RunDirectory, name_problem

from .conftest import ROOT, start_mjtraj, write_task

ARM = "arm2_vertical_line"


@pytest.fixture
def tree(tmp_path, monkeypatch):
    """tmp/work is the current directory; tmp/sentinel.txt, tmp/work/notes.txt, tmp/work/runs/
    other (a finished run of the arm) and tmp/work/data/keep.txt are what must survive."""
    work = tmp_path / "work"
    (work / "data").mkdir(parents=True)
    (tmp_path / "sentinel.txt").write_text("above")
    (work / "notes.txt").write_text("beside")
    (work / "data" / "keep.txt").write_text("a user's folder")
    monkeypatch.chdir(work)
    task = write_task(tmp_path, ARM, name="other", filename="other.toml")
    assert main(["run", str(task), "-q"]) == 0
    before = _snapshot(tmp_path)
    return tmp_path, before


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _survived(root: Path, before: dict[str, bytes]) -> None:
    after = _snapshot(root)
    lost = [k for k in before if k not in after or after[k] != before[k]]
    assert not lost, f"lost or changed: {lost}"


def _one_line(capsys, expect: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mjtraj: error: ") and expect in err[0], err


@pytest.mark.parametrize(
    "name,expect",
    [
        ("", "task.name: is empty"),
        ("..", "is not a run name"),
        (".", "is not a run name"),
        ("../x", "is not a run name"),
        ("/tmp/abs", "is not a run name"),
        ("runs/other", "is not a run name"),
        ("a b", "is not a run name"),
        ("nul\u0000byte", "is not a run name"),
        (".hidden", "is not a run name"),
        ("-o", "is not a run name"),
        ("x" * 300, "has 300 characters, more than 100"),
    ],
)
def test_a_bad_task_name_is_refused_before_anything_is_touched(tree, name, expect, capsys):
    """A task name that is not a plain folder name is a one-line error even with --force, and
    nothing anywhere changes (it was `name = ""` that deleted runs/ and `".."` the current folder)."""
    root, before = tree
    task = write_task(root, ARM, name=name)
    assert main(["run", str(task), "--force", "-q"]) == 2
    _one_line(capsys, expect)
    assert main(["check", str(task)]) == 2
    _one_line(capsys, expect)
    _survived(root, before)


@pytest.mark.parametrize(
    "output,expect",
    [
        (".", "is the current directory or one of its parents"),
        ("..", "is the current directory or one of its parents"),
        ("../..", "is the current directory or one of its parents"),
        ("runs", "was not made by mjtraj"),
        ("data", "was not made by mjtraj"),
        ("notes.txt", "exists and is not a directory"),
        ("/", "is the current directory or one of its parents"),
        ("/proc/x", "is not writable"),
        ("missing/run", "does not exist"),
    ],
)
def test_force_never_replaces_what_mjtraj_did_not_make(tree, output, expect, capsys):
    """-o at the current folder, a parent, the folder of runs, a user's folder or file: refused
    with one line, before the optimization starts, and everything survives."""
    root, before = tree
    task = write_task(root, ARM, name="mine")
    start = time.perf_counter()
    assert main(["run", str(task), "-o", output, "--force", "-q"]) == 2
    _one_line(capsys, expect)
    assert time.perf_counter() - start < 5, "refused up front, not after optimizing"
    _survived(root, before)


def test_force_refuses_a_run_directory_that_a_user_added_files_to(tree, capsys):
    root, _ = tree
    other = Path("runs/other")
    (other / "my_analysis.ipynb").write_text("{}")
    before = _snapshot(root)
    task = write_task(root, ARM, name="other", filename="other.toml")
    assert main(["run", str(task), "--force", "-q"]) == 2
    _one_line(capsys, "holds files mjtraj did not write (my_analysis.ipynb)")
    _survived(root, before)


def test_force_refuses_a_symbolic_link_to_a_run_directory(tree, capsys):
    root, before = tree
    Path("link").symlink_to(Path("runs/other").resolve())
    task = write_task(root, ARM, name="other", filename="other.toml")
    assert main(["run", str(task), "-o", "link", "--force", "-q"]) == 2
    _one_line(capsys, "is a symbolic link")
    _survived(root, before)


def test_force_replaces_a_run_directory_mjtraj_made(tree, capsys):
    """The one thing --force does: replace runs/other, made by mjtraj, with a new run of it."""
    root, before = tree
    task = write_task(root, ARM, name="other", filename="other.toml")
    assert main(["run", str(task), "-q"]) == 2
    _one_line(capsys, "exists; pass --force to replace it")
    old = json.loads(Path("runs/other", MARKER).read_text())
    assert main(["run", str(task), "--force", "-q"]) == 0
    new = json.loads(Path("runs/other", MARKER).read_text())
    assert new["task"] == "other" and set(new["files"]) >= {"report.json", "task.toml", MARKER}
    assert new["created"] >= old["created"]
    assert sorted(p.name for p in root.rglob("*") if ".partial-" in p.name or ".mjtraj-lock" in p.name) == []
    after = _snapshot(root)
    for key in before:
        if not key.startswith("work/runs/other/"):
            assert after[key] == before[key], key


def test_a_second_run_to_the_same_directory_is_refused_while_the_first_runs(tmp_path):
    """A second run to the -o of one under way is refused with one line, with --force too (it
    replaced the first before); the first finishes, its directory whole. The first is the planar
    walk, about 16 s after its first progress line: the single support, 5 s after it, once ended
    before the second attempt, which then ran."""
    task = write_task(tmp_path, "planar_walk", name="ds")
    out = tmp_path / "ds"
    first = start_mjtraj("run", task, "-o", out)
    for force in ([], ["--force"]):
        second = subprocess.run(
            [sys.executable, "-m", "mjtraj", "run", str(task), "-o", str(out), "-q", *force],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 2, second.stderr
        assert "another mjtraj run is writing run directory" in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1 and "Traceback" not in second.stderr
        assert first.poll() is None  # the first was still running: the refusal was its lock's
    first.stderr.read()
    assert first.wait(timeout=300) == 0
    assert json.loads((out / "report.json").read_text())["validation"]["passed"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "task.toml"]


def test_a_directory_made_during_a_run_is_not_replaced_and_the_run_is_kept(tmp_path):
    """The target is checked again, under the lock, just before the rename: a folder that a user
    made meanwhile stays, and the finished run is kept beside it, not deleted."""
    target = tmp_path / "run"
    with pytest.raises(RunDirectoryError, match="this run's results are kept in") as info:
        with RunDirectory(target, force=True) as rd:
            (rd.path / "report.json").write_text("{}")
            target.mkdir()
            (target / "precious.txt").write_text("mine")
            rd.commit("run")
    assert (target / "precious.txt").read_text() == "mine"
    kept = Path(str(info.value).rsplit(" ", 1)[-1])
    assert (kept / "report.json").is_file() and (kept / MARKER).is_file()
    assert not list(tmp_path.glob(".*"))


def test_an_interrupted_run_directory_is_removed_and_the_lock_released(tmp_path):
    target = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        with RunDirectory(target) as rd:
            (rd.path / "report.json").write_text("{}")
            with pytest.raises(RunDirectoryError, match="another mjtraj run is writing"):
                RunDirectory(target).__enter__()
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    with RunDirectory(target) as rd:  # the lock is free again
        rd.commit("run")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_run_names():
    assert name_problem("planar_walk") is None and name_problem("g1.walk-0.4+fast") is None
    assert name_problem("Talos_walk_ü") is None  # letters of any script
    for bad in ("", ".", "..", "a/b", "a\\b", "_x", "x\ny", "x\u0000", " x", "x" * 101):
        assert name_problem(bad), repr(bad)


def test_validate_refuses_a_folder_that_mjtraj_did_not_make(tmp_path):
    """Files named like a run's (task.toml, report.json, trajectory.npz) do not make a folder a
    run directory: validate would overwrite report.json and report.md in it."""
    fake = tmp_path / "fake"
    fake.mkdir()
    for name in ("task.toml", "report.json", "trajectory.npz"):
        (fake / name).write_text("mine")
    before = _snapshot(tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "mjtraj", "validate", str(fake)], capture_output=True, text=True, cwd=ROOT
    )
    assert proc.returncode == 2 and "no .mjtraj-run marker" in proc.stderr, proc.stderr
    _survived(tmp_path, before)


def test_the_sentinel_check_can_fail(tmp_path):
    """The helper this module relies on notices a lost or changed file."""
    (tmp_path / "a").write_text("1")
    before = _snapshot(tmp_path)
    (tmp_path / "a").write_text("2")
    with pytest.raises(AssertionError):
        _survived(tmp_path, before)
    os.remove(tmp_path / "a")
    with pytest.raises(AssertionError):
        _survived(tmp_path, before)


def test_what_a_killed_replacement_left_is_removed_by_the_next_run(tmp_path):
    """A run killed between moving the old run directory aside and removing it leaves
    .NAME.replaced-PID (a marked run directory); the next run to NAME removes it, and nothing
    that is not mjtraj's."""
    target = tmp_path / "run"
    with RunDirectory(target) as rd:
        rd.commit("run")
    left = tmp_path / ".run.replaced-999999999"  # no such process
    target.rename(left)
    mine = tmp_path / ".run.replaced-999999998"  # the same name, but not a run directory
    mine.mkdir()
    (mine / "keep.txt").write_text("mine")
    with RunDirectory(target) as rd:
        assert rd.removed_stale == [left]
        rd.commit("run")
    assert not left.exists() and (mine / "keep.txt").read_text() == "mine"


def test_a_stop_while_the_run_directory_is_made_leaves_nothing(tmp_path, monkeypatch):
    """SIGTERM arriving between making the hidden directory and marking it UNFINISHED (a sweep's
    worker stopped as it starts its next point) is held until the directory is marked, then stops
    the run, which removes the directory and releases the lock; also with another thread running,
    which may be the one the kernel gives the signal to."""
    import signal
    import threading

    other = threading.Event()
    threading.Thread(target=other.wait, daemon=True).start()

    from mjtraj import rundir

    target = tmp_path / "run"
    made = Path.mkdir

    def mkdir_then_terminated(self, *args, **kwargs):
        made(self, *args, **kwargs)
        if self.name.startswith(".run.partial-"):
            os.kill(os.getpid(), signal.SIGTERM)  # held: delivered once UNFINISHED is written

    def terminated(signum, frame):
        assert (target.parent / f".run.partial-{os.getpid()}" / rundir.UNFINISHED).is_file()
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        monkeypatch.setattr(Path, "mkdir", mkdir_then_terminated)
        with pytest.raises(SystemExit):
            with RunDirectory(target) as rd:
                rd.commit("run")
        monkeypatch.undo()
    finally:
        signal.signal(signal.SIGTERM, previous)
        other.set()
    assert list(tmp_path.iterdir()) == []
    with RunDirectory(target) as rd:  # the lock is free again
        rd.commit("run")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_empty_directory_of_a_killed_run_is_removed_by_the_next_run(tmp_path):
    """A run killed outright (SIGKILL) between making its hidden directory and marking it leaves an
    empty .NAME.partial-PID; the next run removes it. One with a file in it that is not UNFINISHED
    is not mjtraj's to remove."""
    target = tmp_path / "run"
    empty = tmp_path / ".run.partial-999999999"  # no such process
    empty.mkdir()
    mine = tmp_path / ".run.partial-999999998"
    mine.mkdir()
    (mine / "keep.txt").write_text("mine")
    with RunDirectory(target) as rd:
        assert rd.removed_stale == [empty]
        rd.commit("run")
    assert not empty.exists() and (mine / "keep.txt").read_text() == "mine"
