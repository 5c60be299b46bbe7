"""The task runner: malformed task files, check and list, batches, and runs that are killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mjtraj.cli import main

from .conftest import ROOT, start_mjtraj, write_task

BAD = sorted((Path(__file__).parent / "bad_tasks").glob("*.toml"))


def _expect(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), path
    return first.removeprefix("# expect: ")


def test_the_corpus_is_large_enough():
    assert len(BAD) >= 30


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_a_malformed_task_is_one_line_naming_the_key(path, tmp_path, capsys):
    """run and check: exit code 2, one line naming the key and the problem, no run directory."""
    out = tmp_path / "run"
    for argv in (["run", str(path), "-o", str(out), "-q"], ["check", str(path)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mjtraj: error: "), err
        assert _expect(path) in lines[0], (lines[0], _expect(path))
    assert list(tmp_path.iterdir()) == [], "nothing written, not even a partial directory"


def test_a_malformed_task_has_no_traceback_from_the_command_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "mjtraj", "run", str(BAD[0]), "-o", str(tmp_path / "r")], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and len(proc.stderr.splitlines()) == 1
    # without -q too: an unreachable target is one line, no progress line before it
    unreachable = next(p for p in BAD if "unreachable_foot" in p.name)
    proc = subprocess.run(
        [sys.executable, "-m", "mjtraj", "run", str(unreachable), "-o", str(tmp_path / "r")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr


def test_check_and_list_the_shipped_tasks(capsys):
    shipped = sorted((ROOT / "tasks").glob("*.toml"))
    assert main(["check", *map(str, shipped)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(shipped) and all(": ok: " in line and "reachable" in line for line in lines)
    assert main(["list"]) == 0
    listed = capsys.readouterr().out.strip().splitlines()
    assert len(listed) == len(shipped)
    for path, line in zip(shipped, listed, strict=True):
        assert path.name in line and len(line.split()) > 3  # name, phase, a description


@pytest.mark.parametrize("command", ["run", "check", "list", "compare", "validate", "view"])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0 and "usage: mjtraj " + command in capsys.readouterr().out


def _mjtraj(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "mjtraj", *args], capture_output=True, text=True, **kwargs)


def test_a_batch_runs_in_parallel_and_one_failure_does_not_stop_the_others(tmp_path):
    good = write_task(tmp_path, filename="good.toml", name="batch_good", phases=3)
    short = write_task(tmp_path, filename="short.toml", name="batch_short", phases=3, max_iterations=2)
    out = tmp_path / "runs"
    try:
        proc = _mjtraj("run", str(good), str(short), "-o", str(out), "-j", "2", "-q")
        assert proc.returncode == 1, proc.stderr  # one did not converge
        table = proc.stdout
        assert "| batch_good | converged |" in table and "| batch_short | iteration_limit |" in table, table
        assert "1 of 2 tasks converged and passed" in table
        assert json.loads((out / "batch_good" / "report.json").read_text())["validation"]["passed"]
        assert (out / "batch_short" / "report.json").is_file()  # written, and says it did not converge
        assert not list(out.glob(".*partial*"))
        # the no-overwrite rule holds for a batch too, before anything runs
        before = (out / "batch_good" / "report.json").stat().st_mtime_ns
        again = _mjtraj("run", str(good), str(short), "-o", str(out), "-j", "2", "-q")
        assert again.returncode == 2 and "exists; pass --force" in again.stderr
        assert (out / "batch_good" / "report.json").stat().st_mtime_ns == before
    finally:
        good.unlink()
        short.unlink()


def test_a_killed_run_leaves_a_marked_partial_directory_that_the_next_run_removes(tmp_path):
    task = ROOT / "tasks" / "planar_double_support.toml"
    out = tmp_path / "ds"
    proc = start_mjtraj("run", task, "-o", out)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert not out.exists()
    (partial,) = list(tmp_path.glob(".ds.partial-*"))
    assert "did not finish" in (partial / "UNFINISHED").read_text()
    assert not (partial / "report.json").exists()
    again = _mjtraj("run", str(task), "-o", str(out), "-q", timeout=300)
    assert again.returncode == 0, again.stderr
    assert "did not finish; removing what it left" in again.stderr
    assert not list(tmp_path.glob(".ds.partial-*")) and (out / "report.json").is_file()


def test_a_terminated_run_cleans_up_and_says_so(tmp_path):
    task = ROOT / "tasks" / "planar_double_support.toml"
    out = tmp_path / "ds"
    proc = start_mjtraj("run", task, "-o", out)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM
    assert "terminated; the run did not finish and left no run directory" in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


# shipped tasks too long for this test: run end to end by their own tests (the humanoid walk, the
# Talos and G1 walks by slow ones, the humanoid single support by tests/test_humanoid.py; the
# Talos and G1 double supports by tools/bench_robots.py)
SLOW_TASKS = {
    "humanoid_walk",
    "humanoid_single_support",
    "talos_double_support",
    "talos_walk",
    "g1_double_support",
    "g1_walk",
}


def test_every_shipped_task_runs_end_to_end_and_passes(tmp_path):
    """mjtraj run tasks/*.toml -j 2: each converges, passes its validation, and has a recording."""
    shipped = sorted(
        str(p) for p in (ROOT / "tasks").glob("*.toml") if not p.name.startswith(".") and p.stem not in SLOW_TASKS
    )
    proc = _mjtraj("run", *shipped, "-o", str(tmp_path), "-j", "2", "-q", timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"{len(shipped)} of {len(shipped)} tasks converged and passed" in proc.stdout, proc.stdout
    for path in shipped:
        run = tmp_path / Path(path).stem
        report = json.loads((run / "report.json").read_text())
        assert report["optimization"]["status"] == "converged"
        assert report["validation"]["passed"] and report["validation"]["failed"] == [], run.name
        assert (run / "recording.rrd").stat().st_size > 0


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_workers_die_with_a_batch_parent_that_is_killed(tmp_path):
    """SIGKILL of the batch's parent: its workers stop too (they used to finish their tasks, write
    complete run directories, then die on a broken pipe), and each removes its partial directory.
    The tasks are planar walks, about 10 s after their first progress line with their certification
    and simulation: the double support ends about 2 s after it, and once did so before the kill."""
    tasks = [write_task(tmp_path, "planar_walk", filename=f"{n}.toml", name=n) for n in "ab"]
    out = tmp_path / "runs"
    proc = start_mjtraj("run", *tasks, "-o", out, "-j", "2")
    workers = _children(proc.pid)
    assert len(workers) >= 2, workers
    proc.kill()
    proc.wait(timeout=30)
    deadline = time.time() + 30
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers), "workers outlived their parent"
    assert sorted(p.name for p in out.iterdir()) == [], "no run directory, no partial directory"


def test_an_interrupted_batch_says_which_run_directories_it_kept(tmp_path):
    """Ctrl-C after one task of a batch finished: the message names the run directory kept (it
    said 'left no run directory'), and the unfinished task left nothing."""
    arm = write_task(tmp_path, "arm2_vertical_line", filename="arm.toml", name="arm")
    # the planar walk: about 15 s with its certification, long after the arm is done
    slow = write_task(tmp_path, "planar_walk", filename="slow.toml", name="slow")
    out = tmp_path / "runs"
    proc = start_mjtraj("run", arm, slow, "-o", out, "-j", "2", until="ok: arm")
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert (
        f"interrupted; kept 1 run directory finished before it ({out / 'arm'}); the unfinished tasks left none" in err
    )
    assert "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["arm"]
