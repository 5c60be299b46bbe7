"""A stop that compiled code loses (mjtraj.stop): the run still stops and keeps nothing, a batch's
worker stops rather than report an internal error, and the command line says it was stopped.

Each test loses the stop the way numba's dispatcher does when a signal's handler runs inside it:
the handler's exception is swallowed, or comes back as a SystemError."""

from __future__ import annotations

import signal

import pytest

from mjtraj import batch, stop
from mjtraj.cli import main
from mjtraj.run import run_task
from mjtraj.task import load_task

from .conftest import ARM_TASK

LOST = "CPUDispatcher(<function kkt_on_rows>) returned a result with an exception set"


@pytest.fixture(autouse=True)
def _no_stop_left():
    stop.clear()
    yield
    stop.clear()


def _lose(exc: BaseException) -> None:
    """A signal's handler that asks ``exc``, inside code that drops it."""
    try:
        stop.ask(exc)
    except BaseException:  # noqa: BLE001 (what the compiled code does)
        pass


def _left(folder):
    return sorted(p.name for p in folder.iterdir())


def test_a_stop_lost_during_the_optimization_ends_the_run_at_its_next_iteration(tmp_path):
    iterations = []

    def progress(it):
        iterations.append(it.iteration)
        if it.iteration == 3:
            _lose(SystemExit(128 + signal.SIGTERM))

    with pytest.raises(SystemExit) as exc_info:
        run_task(load_task(ARM_TASK), tmp_path / "arm", callback=progress)
    assert exc_info.value.code == 128 + signal.SIGTERM
    assert iterations == [1, 2, 3]  # the arm takes 27: it stopped at the first chance
    assert _left(tmp_path) == [], "no run directory, no partial directory"


def test_a_stop_lost_after_the_optimization_keeps_no_run_directory(tmp_path):
    """Lost while the run directory's files are written: its commit refuses, the partial goes."""

    def stage(text):
        if text.startswith("writing the run directory"):
            _lose(KeyboardInterrupt())

    with pytest.raises(KeyboardInterrupt):
        run_task(load_task(ARM_TASK), tmp_path / "arm", stage=stage)
    assert _left(tmp_path) == []


def test_a_batch_worker_whose_stop_became_a_system_error_stops(tmp_path, monkeypatch):
    """It used to report an internal error and wait for its next task, while the terminating pool
    held the queue's lock: the batch hung."""

    def lost(*args, **kwargs):
        _lose(SystemExit(128 + signal.SIGTERM))
        raise SystemError(LOST)

    monkeypatch.setattr("mjtraj.run.run_task", lost)
    with pytest.raises(SystemExit) as exc_info:
        batch.run_one(str(ARM_TASK), str(tmp_path / "arm"), force=False, quiet=True)
    assert exc_info.value.code == 128 + signal.SIGTERM
    assert isinstance(exc_info.value.__cause__, SystemError)
    # without a stop, the same failure is the task's internal error, and the batch goes on
    stop.clear()
    monkeypatch.setattr("mjtraj.run.run_task", lambda *a, **k: (_ for _ in ()).throw(SystemError(LOST)))
    outcome = batch.run_one(str(ARM_TASK), str(tmp_path / "arm"), force=False, quiet=True)
    assert outcome.error.startswith("internal error: SystemError") and not outcome.ok


def test_the_command_line_says_interrupted_for_a_lost_ctrl_c_and_forgets_it_after(tmp_path, monkeypatch, capsys):
    def lost(*args, **kwargs):
        _lose(KeyboardInterrupt())
        raise SystemError(LOST)

    monkeypatch.setattr("mjtraj.run.run_task", lost)
    assert main(["run", str(ARM_TASK), "-o", str(tmp_path / "arm"), "-q"]) == 130
    err = capsys.readouterr().err
    assert "interrupted; the run did not finish and left no run directory" in err and "SystemError" not in err
    assert stop.asked() is None  # main ended the stop: a later call in this process runs
    monkeypatch.undo()
    assert main(["run", str(ARM_TASK), "-o", str(tmp_path / "arm"), "-q"]) == 0
    assert (tmp_path / "arm" / "report.json").is_file()


def test_a_batch_worker_whose_stop_was_lost_in_a_task_that_ended_takes_no_next_task(tmp_path, monkeypatch):
    """The stop dropped outright and the task ended well (a Monte Carlo validation, say): the
    worker stops instead of going back to the pool's queue for another task."""
    report = {
        "optimization": {"status": "converged", "iterations": 1, "seconds": 0.0, "energy": 1.0},
        "validation": {"passed": True, "failed": []},
    }
    lost = []

    def ended(task, run_dir, **kwargs):
        if lost:
            _lose(SystemExit(128 + signal.SIGTERM))
        return report

    monkeypatch.setattr("mjtraj.run.run_task", ended)
    work = (str(ARM_TASK), str(tmp_path / "arm"), False, True, 0, 0, False)
    assert batch._star(work)["status"] == "converged"  # no stop: the outcome, for the next task
    lost.append(True)
    with pytest.raises(SystemExit) as exc_info:
        batch._star(work)
    assert exc_info.value.code == 128 + signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # _star's handler is gone either way


def test_a_monte_carlo_validation_whose_stop_was_lost_replaces_no_file(tmp_path):
    """``validate_robustness`` rewrites report.json and adds its files through ``_replacing``: a
    stop lost while they were written leaves the run directory as it was."""
    from mjtraj.run import _replacing

    (tmp_path / "report.json").write_text("before\n")
    with pytest.raises(SystemExit):
        with _replacing(tmp_path) as (capture, written):
            partial = tmp_path / ".report.json.partial"
            partial.write_text("after\n")
            written.append((partial, tmp_path / "report.json"))
            _lose(SystemExit(128 + signal.SIGTERM))
    assert (tmp_path / "report.json").read_text() == "before\n"
    assert _left(tmp_path) == ["report.json"]
