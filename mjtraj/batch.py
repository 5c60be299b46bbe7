"""Several tasks at once: ``mjtraj run A.toml B.toml ... -j JOBS``.

Each task runs in its own process (at most JOBS at a time), writes its own run directory and
reports back one row; a task that fails (does not converge, fails its validation, or raises)
does not stop the others. At the end a Markdown table sums them up. Interrupting the batch
(Ctrl-C, SIGTERM) stops every worker, and each removes the run directory it was assembling.
"""

from __future__ import annotations

import multiprocessing
import signal
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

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
    raise SystemExit(128 + signum)


def _init_worker() -> None:
    # SIGTERM from the parent becomes an exception, so a worker cleans up its partial directory;
    # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_one(task_file: str, run_dir: str, force: bool, quiet: bool) -> Outcome:
    """Run one task (in a worker process) and say how it went; never raises for a task's failure."""
    from mjtraj.run import run_task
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

        report = run_task(task, Path(run_dir), force=force, callback=progress)
    except MjtrajError as exc:
        return Outcome(task.name if task else Path(task_file).stem, task_file, run_dir, error=str(exc))
    except Exception as exc:  # a bug must not take the other tasks down; say where it happened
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
    return asdict(run_one(*args))


def run_batch(jobs: list[tuple[str, str]], processes: int, force: bool, quiet: bool, report=None) -> list[Outcome]:
    """Run (task file, run directory) pairs in ``processes`` worker processes; ``report`` is
    called with each Outcome as it arrives. Returns the outcomes in the order of ``jobs``."""
    context = multiprocessing.get_context("spawn")  # no fork of a parent that has loaded MuJoCo
    outcomes: dict[str, Outcome] = {}
    pool = context.Pool(min(processes, len(jobs)), initializer=_init_worker)
    try:
        work = [(task, out, force, quiet) for task, out in jobs]
        for row in pool.imap_unordered(_star, work):
            outcome = Outcome(**row)
            outcomes[outcome.file] = outcome
            if report:
                report(outcome)
        pool.close()
        pool.join()
    except BaseException:
        pool.terminate()  # SIGTERM to every worker: each removes its partial directory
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
