"""Parameter sweeps (mjtraj sweep) on local processes and on a local Ray instance, and Monte Carlo
trials on Ray."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time

import pytest

from mjtraj.errors import ArgumentError
from mjtraj.sweep import parse_vary, points

from .conftest import start_mjtraj, write_task


def _mjtraj(*args, timeout=900):
    return subprocess.run(
        [sys.executable, "-m", "mjtraj", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def test_vary_reads_ranges_and_lists_and_names_what_is_wrong(tmp_path):
    assert parse_vary("walk.speed=0.2:0.6:5").values == (0.2, 0.3, 0.4, 0.5, 0.6)
    assert parse_vary("walk.step=0.2,0.3").values == (0.2, 0.3)
    assert parse_vary("walk.steps=1,2").values == (1, 2)  # integers stay integers
    assert parse_vary("swing.profile=sin,sin2").values == ("sin", "sin2")
    for text, message in (
        ("walk.speed", "KEY=VALUES"),
        ("speed=0.2", "SECTION.KEY"),
        ("task.name=a,b", "[task]"),
        ("walk.speed=0.2:0.6", "LOW:HIGH:N"),
        ("walk.speed=0.2:0.6:0", "1 ≤ N"),
        ("walk.speed=0.2:nan:3", "finite"),
        ("walk.step=0.2,0.2", "twice"),
        ("walk.step=0.2,", "empty"),
    ):
        with pytest.raises(ArgumentError, match=message.replace("[", r"\[")):
            parse_vary(text)
    task = write_task(tmp_path)
    for vary, message in (
        ("feet.left_xx=1,2", "unknown key; keys of [feet]: left_x, right_x"),
        ("walk.step=1", "no section [walk]"),
    ):
        proc = _mjtraj("sweep", task, "--vary", vary, "-o", tmp_path / "sweep")
        assert proc.returncode == 2 and f"--vary {vary.split('=')[0]}: {message}" in proc.stderr, proc.stderr
        assert not (tmp_path / "sweep").exists()
    names = [p.name for p in points("walk", [parse_vary("walk.speed=0.2,0.4"), parse_vary("walk.step=0.3")])]
    assert names == ["walk-walk.speed_0.2-walk.step_0.3", "walk-walk.speed_0.4-walk.step_0.3"]


def _rows(folder):
    with open(folder / "summary.csv") as f:
        return list(csv.DictReader(f))


def test_a_sweep_runs_every_point_and_a_failing_point_is_a_row_with_its_reason(tmp_path):
    """Four points of a short double support, two of them with the rear foot out of the legs'
    reach: the two others run, converge and pass, and the two get a row saying why; a re-run
    runs nothing and leaves the finished points as they were."""
    task = write_task(tmp_path, name="ds", phases=3)
    out = tmp_path / "sweep"
    args = ("sweep", task, "--vary", "feet.left_x=-0.15,-1.5", "--vary", "contacts.f_min=10,20", "-o", out, "-j", "2")
    proc = _mjtraj(*args)
    assert proc.returncode == 1, proc.stderr  # not every point passed
    rows = _rows(out)
    assert [(r["feet.left_x"], r["contacts.f_min"]) for r in rows] == [
        ("-0.15", "10"),
        ("-0.15", "20"),
        ("-1.5", "10"),
        ("-1.5", "20"),
    ]
    for r in rows[:2]:
        assert r["status"] == "converged" and r["validation"] == "passed", r
        report = json.loads((out / "points" / os.path.basename(r["run_dir"]) / "report.json").read_text())
        assert float(r["energy_per_step"]) == pytest.approx(report["optimization"]["energy"], rel=1e-12)
    for r in rows[2:]:
        assert r["status"] == "no result" and "leg l cannot reach its ankle" in r["reason"], r
    assert (out / "feet.left_x.png").stat().st_size > 1000 and (out / "contacts.f_min.png").is_file()
    md = (out / "summary.md").read_text()
    assert "4 points: 2 with a result, 2 converged and passed their validation." in md
    # the resolved task of each point is in its run directory, with the point's values
    resolved = (out / "points" / os.path.basename(rows[1]["run_dir"]) / "task.toml").read_text()
    assert "f_min = 20" in resolved and "left_x = -0.15" in resolved
    stamps = {p: (p / "report.json").stat().st_mtime_ns for p in (out / "points").iterdir()}
    again = _mjtraj(*args)
    assert "4 points, 2 finished before, 2 that cannot run, 0 to run" in again.stderr, again.stderr
    assert {p: (p / "report.json").stat().st_mtime_ns for p in (out / "points").iterdir()} == stamps
    other = _mjtraj("sweep", task, "--vary", "contacts.f_min=10,30", "-o", out)
    assert other.returncode == 2 and "holds another sweep" in other.stderr


@pytest.mark.slow
@pytest.mark.parametrize("executor", [(), ("--ray", "local")], ids=["local", "ray"])
def test_a_sweep_killed_half_way_finishes_only_the_missing_points_when_run_again(tmp_path, executor):
    """SIGKILL of the sweep after the first of three points, on local processes or a local Ray
    instance: the re-run keeps the finished points' run directories as they were and runs the
    others (the killed worker's partial directory is cleaned up). A local worker dies with the
    sweep; a Ray worker may still finish the point it holds (a double support of 3 phases takes
    about a second), so on Ray one or two points are done when it is gone."""
    task = write_task(tmp_path, name="ds", phases=3)
    out = tmp_path / "sweep"
    args = ("sweep", task, "--vary", "contacts.f_min=10,15,20", "-o", out, "-j", "1", *executor)
    proc = start_mjtraj(*args, until="[1/3]", timeout=300)
    proc.kill()  # the sweep's parent: local workers die with it (PR_SET_PDEATHSIG), Ray's are left to Ray
    proc.wait(timeout=30)
    time.sleep(1.0)  # the worker notices its parent is gone
    deadline = time.time() + 120
    while _ray_workers("_ray_one") and time.time() < deadline:
        time.sleep(0.2)  # a Ray worker finishing or dropping the point it held
    done = [p for p in (out / "points").iterdir() if (p / "report.json").is_file()]
    assert len(done) == 1 or (executor and len(done) == 2), list((out / "points").iterdir())
    stamps = {p: (p / "report.json").stat().st_mtime_ns for p in done}
    again = _mjtraj(*args)
    assert again.returncode == 0, again.stderr
    assert f"{3 - len(done)} to run" in again.stderr
    assert {p: (p / "report.json").stat().st_mtime_ns for p in done} == stamps
    assert all(r["status"] == "converged" and r["validation"] == "passed" for r in _rows(out))
    assert sorted(p.name for p in (out / "points").iterdir()) == sorted(
        f"ds-contacts.f_min_{v}" for v in ("10", "15", "20")
    )


def _walk_task(folder):
    """The planar walk made short: N = 2 and 3 per phase, tolerance 1e-4, one simulated cycle."""
    return write_task(
        folder,
        "planar_walk",
        name="walk",
        double_support_phases=2,
        single_support_phases=3,
        tolerance=1e-4,
        simulated_cycles=1,
    )


@pytest.mark.slow
def test_a_sweep_on_ray_gives_the_numbers_of_mjtraj_run(tmp_path):
    """A 4-point sweep of the planar walk on a local Ray instance with 2 workers: every point's
    energy, iterations and validation are those of mjtraj run on the same variant."""
    task = _walk_task(tmp_path)
    out = tmp_path / "sweep"
    proc = _mjtraj(
        "sweep",
        task,
        "--vary",
        "walk.speed=0.35,0.45",
        "--vary",
        "walk.step=0.28,0.32",
        "-o",
        out,
        "--ray",
        "local",
        "-j",
        "2",
    )
    assert proc.returncode in (0, 1), proc.stderr
    (tmp_path / "alone").mkdir()
    for r in _rows(out):
        name = os.path.basename(r["run_dir"])
        alone = _mjtraj("run", out / "tasks" / f"{name}.toml", "-o", tmp_path / "alone" / name, "-q")
        assert alone.returncode in (0, 1), alone.stderr
        report = json.loads((tmp_path / "alone" / name / "report.json").read_text())
        o = report["optimization"]
        assert r["status"] == o["status"] and int(r["iterations"]) == o["iterations"]
        assert float(r["energy_per_step"]) == pytest.approx(o["energy"] / o["walk"]["steps"], rel=1e-12)
        assert r["validation"] == ("passed" if report["validation"]["passed"] else r["validation"])


def test_monte_carlo_on_ray_gives_the_numbers_of_local_processes(tmp_path):
    """8 trials of seed 3 on a local Ray instance and on 2 local processes: the same trials."""
    task = write_task(tmp_path, name="ds", phases=3)
    run = tmp_path / "run"
    assert _mjtraj("run", task, "-o", run, "-q").returncode == 0
    results = {}
    for how in (("-j", "2"), ("--ray", "local", "-j", "2")):
        proc = _mjtraj("validate", run, "--trials", "8", "--seed", "3", *how, "-q")
        assert proc.returncode in (0, 1), proc.stderr
        results[how] = json.loads((run / "robustness.json").read_text())["trials"]
    local, on_ray = results.values()
    assert [t["index"] for t in on_ray] == list(range(8))
    assert on_ray == local  # what each trial drew, its metrics, the bounds it failed: identical


def _ray_workers(function: str) -> list[int]:
    """Pids of the Ray workers running ``function`` (Ray titles them ray::FUNCTION)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    if f"ray::{function}".encode() in f.read():
                        pids.append(int(entry))
            except OSError:
                pass
    return pids


@pytest.mark.slow
def test_a_ray_worker_that_dies_loses_only_its_point_which_a_rerun_redoes(tmp_path):
    """SIGKILL of the Ray worker running one of three points: that point is a row saying it lost
    its worker, the two others finish; run again, the sweep runs that point only."""
    task = write_task(tmp_path, name="ds", phases=3)
    out = tmp_path / "sweep"
    args = ("sweep", task, "--vary", "contacts.f_min=10,15,20", "-o", out, "--ray", "local", "-j", "1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "mjtraj", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    deadline, victim = time.time() + 120, None
    while victim is None and time.time() < deadline:
        workers = _ray_workers("_ray_one")
        if workers and list((out / "points").glob(".*partial*")):
            victim = workers[0]
            os.kill(victim, 9)
        time.sleep(0.2)
    assert victim is not None, "no Ray worker seen running a point"
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err
    rows = _rows(out)
    lost = [r for r in rows if r["status"] == "no result"]
    assert len(lost) == 1 and "lost its Ray worker" in lost[0]["reason"], rows
    assert sum(r["status"] == "converged" for r in rows) == 2
    again = _mjtraj(*args)
    assert again.returncode == 0, again.stderr
    assert "2 finished before, 0 that cannot run, 1 to run" in again.stderr
