"""Several tasks at once: ``mjtraj run A.toml B.toml ... -j JOBS [--ray ADDRESS]``, and the points of
a sweep (``mjtraj.sweep``).

Each task runs in its own process (at most JOBS at a time), or as a task on a Ray cluster
(``mjtraj.executors``), writes its own run directory and reports back one row; a task that fails
(does not converge, fails its validation, or raises; or loses its Ray worker) does not stop the
others. At the end a Markdown table sums them up. Interrupting the batch
(Ctrl-C, SIGTERM) stops every worker, and each removes the run directory it was assembling; the
message says which finished run directories were kept. Workers also stop when the parent is
killed outright.
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing
import os
import signal
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

from mjtraj import stop
from mjtraj.errors import MjtrajError


@dataclass(frozen=True)
class Outcome:
    """What one task of a batch came to."""

    task: str
    file: str
    run_dir: str
    status: str = "error"  # the optimizer's status, or "error"
    iterations: int = 0
    seconds: float = 0.0
    energy: float = float("nan")
    validation: str = "–"  # "passed", "FAILED: metric, ...", or "–" when not simulated
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "converged" and self.validation == "passed" and not self.error


def _terminate(signum, frame):
    # once: a second SIGTERM (the parent's death signal, after pool.terminate's) must not break
    # into the cleanup that the first one started; recorded, in case compiled code loses it
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    stop.ask(SystemExit(128 + signum))


PR_SET_PDEATHSIG = 1  # prctl(2): the signal a process gets when its parent dies


def _init_worker(parent: int) -> None:
    # Ctrl-C is the parent's to handle; SIGTERM ends an idle worker at once (run_one turns it into
    # an exception while a task runs, so that the task removes its partial directory)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a parent killed outright (SIGKILL) cannot terminate its workers: the kernel sends them
    # SIGTERM instead (Linux), and a worker whose parent is already gone stops at once
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:
        raise SystemExit(128 + signal.SIGTERM)


def run_one(
    task_file: str, run_dir: str, force: bool, quiet: bool, trials: int = 0, seed: int = 0, reuse: bool = False
) -> Outcome:
    """Run one task (in a worker process) and say how it went; never raises for a task's failure.
    With ``trials``, also its Monte Carlo validation of ``seed``; with ``reuse``, a finished run
    directory is kept as it is (a sweep's point run again: only its Monte Carlo, if missing)."""
    from mjtraj.run import run_task, validate_robustness
    from mjtraj.rundir import is_run_directory
    from mjtraj.task import load_task

    task = None
    try:
        task = load_task(task_file)
        last = [0.0]

        def progress(it):  # one line every 2 s at most, so that parallel tasks stay readable
            now = time.monotonic()
            if not quiet and now - last[0] > 2.0:
                last[0] = now
                print(
                    f"  [{task.name}] step {it.step} iteration {it.iteration:4d} criterion {it.objective:12.6g} "
                    f"violation {it.violation:9.2e}",
                    file=sys.stderr,
                    flush=True,
                )

        finished = reuse and is_run_directory(Path(run_dir)) and (Path(run_dir) / "report.json").is_file()
        if finished:
            report = json.loads((Path(run_dir) / "report.json").read_text())
        else:
            report = run_task(task, Path(run_dir), force=force, callback=progress)
        block = report.get("robustness") or {}
        if trials and (block.get("trials"), block.get("seed")) != (trials, seed):
            report = validate_robustness(Path(run_dir), trials, seed)
    except MjtrajError as exc:
        stop.reraise(exc)  # a failure while the worker is being stopped is that stop (mjtraj.stop)
        return Outcome(task.name if task else Path(task_file).stem, task_file, run_dir, error=str(exc))
    except Exception as exc:  # a bug must not take the other tasks down; say where it happened
        stop.reraise(exc)
        where = traceback.extract_tb(exc.__traceback__)[-1]
        message = f"internal error: {type(exc).__name__}: {exc} ({Path(where.filename).name}:{where.lineno})"
        return Outcome(task.name if task else Path(task_file).stem, task_file, run_dir, error=message)
    o, v = report["optimization"], report["validation"]
    if "error" in v:
        verdict = "not simulated"
    else:
        verdict = "passed" if v["passed"] else "FAILED: " + ", ".join(v["failed"])
    return Outcome(task.name, task_file, run_dir, o["status"], o["iterations"], o["seconds"], o["energy"], verdict)


def _star(args) -> dict:
    signal.signal(signal.SIGTERM, _terminate)
    try:
        outcome = run_one(*args)
        stop.check()  # a worker stopped by a signal that compiled code lost takes no next task
        return asdict(outcome)
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


class BatchInterrupted(BaseException):
    """A batch stopped by Ctrl-C or SIGTERM, with what it left on disk: the run directories of the
    tasks that had finished (the unfinished ones removed their partial directories)."""

    def __init__(self, signal_exit: int | None, finished: list[Outcome]):
        self.signal_exit, self.finished = signal_exit, finished
        super().__init__(self.left_on_disk())

    def left_on_disk(self) -> str:
        kept = [o.run_dir for o in self.finished if Path(o.run_dir).is_dir()]
        if not kept:
            return "no task had finished; the batch left no run directory"
        what = "run directory" if len(kept) == 1 else "run directories"
        return f"kept {len(kept)} {what} finished before it ({', '.join(kept)}); the unfinished tasks left none"


def _ray_one(*args) -> dict:
    from mjtraj.formulation.workers import pool_worker

    pool_worker()  # the cluster's CPUs are Ray's to share: one process per task
    return asdict(run_one(*args))


def run_batch(
    jobs: list[tuple[str, str]],
    processes: int,
    force: bool,
    quiet: bool,
    report=None,
    ray: str | None = None,
    trials: int = 0,
    seed: int = 0,
    reuse: bool = False,
) -> list[Outcome]:
    """Run (task file, run directory) pairs in ``processes`` worker processes, or on Ray at
    ``ray`` (``mjtraj.executors``); ``report`` is called with each Outcome as it arrives (a task
    whose Ray worker died is one with that error). Returns the outcomes in the order of ``jobs``;
    an interruption raises BatchInterrupted, which says which run directories were kept."""
    work = [(task, out, force, quiet, trials, seed, reuse) for task, out in jobs]
    outcomes: dict[str, Outcome] = {}
    if ray is not None:
        from mjtraj.executors import Lost, ray_map

        try:
            for index, row in ray_map(_ray_one, work, ray, processes):
                task, out = jobs[index]
                outcome = (
                    Outcome(Path(task).stem, task, out, error=row.reason) if isinstance(row, Lost) else Outcome(**row)
                )
                outcomes[outcome.file] = outcome
                if report:
                    report(outcome)
        except (KeyboardInterrupt, SystemExit) as exc:
            code = exc.code if isinstance(exc, SystemExit) else None
            raise BatchInterrupted(code, list(outcomes.values())) from None
        return [outcomes[task] for task, _ in jobs]
    context = multiprocessing.get_context("spawn")  # no fork of a parent that has loaded MuJoCo
    pool = context.Pool(min(processes, len(jobs)), initializer=_init_worker, initargs=(os.getpid(),))
    try:
        for row in pool.imap_unordered(_star, work):
            outcome = Outcome(**row)
            outcomes[outcome.file] = outcome
            if report:
                report(outcome)
        pool.close()
        pool.join()
    except (KeyboardInterrupt, SystemExit) as exc:
        pool.terminate()  # SIGTERM to every worker: each removes its partial directory
        pool.join()
        code = exc.code if isinstance(exc, SystemExit) else None
        raise BatchInterrupted(code, list(outcomes.values())) from None
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    return [outcomes[task] for task, _ in jobs]


def summary_table(outcomes: list[Outcome]) -> str:
    lines = [
        "| task | status | iterations | time (s) | energy (J) | validation | run directory |",
        "|---|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        status = o.status if not o.error else f"error: {o.error}"
        lines.append(
            f"| {o.task} | {status} | {o.iterations} | {o.seconds:.2f} | {o.energy:.6g} | {o.validation} "
            f"| {o.run_dir} |"
        )
    passed = sum(o.ok for o in outcomes)
    lines.append("")
    lines.append(f"{passed} of {len(outcomes)} tasks converged and passed their validation.")
    return "\n".join(lines)
