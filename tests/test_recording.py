"""The Rerun recording of a run, read back from the file: entities, values, blueprint."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from mjtraj.run import write_run
from mjtraj.task import load_task

from .conftest import ROOT

RERUN = [sys.executable, "-m", "rerun"]  # the CLI of the installed rerun-sdk, whatever PATH holds


def _columns(path, store=None) -> dict[str, dict[str, list]]:
    """entity → column → values (the chunks of one entity concatenated in file order); durations
    (the "time" timeline) as integer nanoseconds."""
    reader = RrdReader(path)
    out: dict[str, dict[str, list]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        columns = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            column = batch.column(name)
            if pa.types.is_duration(column.type) or pa.types.is_timestamp(column.type):  # as integer ns
                column = column.cast(pa.int64())
            columns.setdefault(name, []).extend(column.to_pylist())
    return out


@pytest.fixture(scope="module")
def run_dir(shipped_run, tmp_path_factory):
    """The shipped single-support task written as a run directory (optimized once per session)."""
    task = load_task(ROOT / "tasks" / "planar_single_support.toml")
    out = tmp_path_factory.mktemp("runs") / "ss"
    write_run(task, shipped_run("planar_single_support"), out)
    return out


@pytest.fixture(scope="module")
def data(run_dir):
    return _columns(run_dir / "recording.rrd")


def test_recording_verifies_and_holds_every_part_of_the_run(run_dir, data):
    proc = subprocess.run(RERUN + ["rrd", "verify", str(run_dir / "recording.rrd")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    expected = [
        "/report",
        "/world/floor",
        "/world/planned/torso_geom_1",
        "/world/simulated/torso_geom_1",
        "/world/simulated/foot_l_sole_l",
        "/world/forces/planned/heel_l",
        "/world/forces/simulated/toe_l",
        "/world/cones/heel_l",
        "/plots/joints/knee_l/planned",
        "/plots/joints/knee_l/simulated",
        "/plots/torques/knee_l/planned",
        "/plots/torques/knee_l/simulated",
        "/plots/torques/knee_l/upper",
        "/plots/torques/knee_l/lower",
        "/plots/contact_forces/foot_l/planned_z",
        "/plots/contact_forces/foot_l/simulated_z",
        "/plots/contact_forces/foot_r/simulated_z",  # the swing foot: planned off the floor
        "/plots/friction_usage/toe_l/planned",
        "/plots/friction_usage/toe_l/simulated",
        "/plots/cop/foot_l/planned",
        "/plots/cop/foot_l/simulated",
        "/plots/cop/foot_l/heel",
        "/plots/cop/foot_l/toe",
        "/plots/energy/planned",
        "/plots/energy/simulated",
        "/optimizer/criterion",
        "/optimizer/violation",
        "/optimizer/step_1/knee_l",
        "/optimizer/step_2/knee_l",
        "/optimizer/step_3/knee_l",
    ]
    missing = [e for e in expected if e not in data]
    assert not missing, missing
    assert data["/report"]["TextDocument:text"][0] == [(run_dir / "report.md").read_text()]


def test_logged_values_are_the_reports_and_the_arrays(run_dir, data):
    report = json.loads((run_dir / "report.json").read_text())
    v = report["validation"]
    energy = data["/plots/energy/simulated"]["Scalars:scalars"]
    assert energy[-1][0] == pytest.approx(v["energy_simulated"], rel=1e-9)
    assert data["/plots/energy/planned"]["Scalars:scalars"][-1][0] == pytest.approx(v["energy_planned"], rel=1e-9)
    sim = np.load(run_dir / "simulation.npz")
    plan = np.load(run_dir / "trajectory.npz")
    knee = np.array([x[0] for x in data["/plots/joints/knee_l/simulated"]["Scalars:scalars"]])
    np.testing.assert_array_equal(knee, sim["q"][:, 4])
    times = np.array(data["/plots/joints/knee_l/planned"]["time"]) * 1e-9
    np.testing.assert_allclose(times, plan["t"], atol=1e-9)  # seconds on the "time" timeline
    fz = np.array([x[0] for x in data["/plots/contact_forces/foot_l/simulated_z"]["Scalars:scalars"]])
    np.testing.assert_array_equal(fz, sim["body_forces"][:, 0, 2])
    criterion = data["/optimizer/criterion"]
    assert criterion["iteration"] == [int(i) for i in plan["history"][:, 0]]
    assert report["optimization"]["iterations"] == len(criterion["iteration"])
    # a planned force arrow is the planned heel force at the heel, 1 mm per N
    arrows = data["/world/forces/planned/heel_l"]["Arrows3D:vectors"]
    np.testing.assert_allclose(np.array(arrows[0][0])[[0, 2]], 1e-3 * plan["contact_forces"][0, 0], atol=1e-12)


def test_blueprint_views_and_their_origins(run_dir):
    """What a person sees when the viewer opens, read from the blueprint stored in the file."""
    reader = RrdReader(run_dir / "recording.rrd")
    (store,) = reader.blueprints()
    views = [
        (c["ViewBlueprint:class_identifier"][0][0], c["ViewBlueprint:space_origin"][0][0])
        for c in _columns(run_dir / "recording.rrd", store=store).values()
        if "ViewBlueprint:space_origin" in c
    ]
    assert ("3D", "world") in views
    assert ("TextDocument", "report") in views
    assert ("TimeSeries", "plots/energy") in views
    for origin in (
        "plots/joints/knee_l",
        "plots/torques/knee_l",
        "plots/contact_forces/foot_l",
        "plots/cop/foot_l",
        "plots/friction_usage/toe_l",
        "optimizer/criterion",
        "optimizer/violation",
        "optimizer/step_3",
    ):
        assert ("TimeSeries", origin) in views, origin
    assert sum(kind == "3D" for kind, _ in views) == 1


def test_validate_rewrites_the_recording(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    proc = subprocess.run(
        [sys.executable, "-m", "mjtraj", "validate", str(copy), "--controller", "pd"], capture_output=True, text=True
    )
    assert proc.returncode in (0, 1), proc.stderr
    v = json.loads((copy / "report.json").read_text())["validation"]
    energy = _columns(copy / "recording.rrd")["/plots/energy/simulated"]["Scalars:scalars"]
    assert v["controller"] == "pd" and energy[-1][0] == pytest.approx(v["energy_simulated"], rel=1e-9)
    assert not list(copy.glob(".*partial*"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the server's streamed file has none
def test_view_connect_sends_the_recording_to_a_running_viewer(run_dir, tmp_path):
    """A headless Rerun gRPC server stands in for the viewer; what it receives is the recording."""
    port, received = _free_port(), tmp_path / "received.rrd"
    server = subprocess.Popen(  # a session of its own: `python -m rerun` starts the viewer binary as a child
        RERUN + ["--serve-grpc", "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.time() + 20
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        proc = subprocess.run(
            [sys.executable, "-m", "mjtraj", "view", str(run_dir), "--connect", f"rerun+http://127.0.0.1:{port}/proxy"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 0, proc.stderr
        time.sleep(1.0)
    finally:  # the whole process group: terminating the wrapper alone left the server running
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=20)
    deadline = time.time() + 20
    while _group_alive(server.pid) and time.time() < deadline:
        time.sleep(0.1)
    assert not _group_alive(server.pid), "the Rerun server outlived the test"
    stores = RrdReader(received).recordings()  # the file arrives as its own recording
    got = {entity for store in stores for entity in _columns(received, store=store)}
    assert "/plots/energy/simulated" in got and "/world/simulated/torso_geom_1" in got


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_view_errors_are_one_line(tmp_path):
    for args, expect in (
        ([str(tmp_path / "none")], "does not exist"),
        ([str(tmp_path)], "has no recording.rrd"),
    ):
        proc = subprocess.run([sys.executable, "-m", "mjtraj", "view", *args], capture_output=True, text=True)
        assert proc.returncode == 2 and expect in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
