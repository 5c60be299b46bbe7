"""The processes of a solve: a walk's segments evaluated side by side, a phase's Hessian shared.

An evaluation of a walk is a sum over its segments (mjtraj.formulation.cycle), each evaluated on
its own: the humanoid's double support in 11 ms and its single support in 16 ms, with Jacobians.
While the SQP runs (``parallel``), each further process holds its own copy of some segments and
evaluates them on request, as this one evaluates the others; only the segments' parameters go
out and their evaluations come back (0.7 MB for that double support, under a millisecond).

Every segment is evaluated by the same process throughout a solve, so its contact model's warm
starts and cached solutions (ContactDynamics.memory) follow the same calls as in one process, and
come back to this process when the solve ends: every number is the same as with one process,
bit for bit. Where a segment raises (a point outside (23)), the others are still evaluated, in
either mode, and the first error in segment order is raised.

A phase of its own (a double or single support, the arm) has one unit of work, but its sample
Hessian takes 2 n_z + 1 gradients that each start from the same contact memory
(ReducedFormulation._gradients): the processes share those out (``Workers.spread``), with the
same numbers as one process, where they take long enough to pay for a fork (not on the arm).
The processes start at the first call that needs them.

``workers = "auto"`` takes as many processes as there are CPUs this process may use and units of
work, where this process is not itself a worker of a pool (a batch's or a sweep's, local or on
Ray: those already fill the CPUs) and runs no other thread; an integer asks for that many. Where the platform does not
fork, or this process is a local batch's worker (daemonic: it may not have children), one
process does it all.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import threading
from collections.abc import Sequence
from contextlib import contextmanager

from mjtraj.errors import ArgumentError, SolverError

PR_SET_PDEATHSIG = 1  # prctl(2): the signal a process gets when its parent dies
_POOL_WORKER = False  # set by pool_worker()


def pool_worker() -> None:
    """Mark this process as a worker of a pool that already fills the CPUs (a batch's item on
    Ray, whose workers are not this process's children): "auto" then means this process alone."""
    global _POOL_WORKER
    _POOL_WORKER = True


def usable_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def worker_count(workers: int | str, units: int) -> int:
    """How many processes share ``units`` units of work (module docstring), this one included;
    one where the platform does not fork."""
    if workers != "auto" and not (isinstance(workers, int) and workers >= 1):
        raise ArgumentError(f'workers = {workers!r}: "auto" or a number of processes, at least 1')
    if "fork" not in multiprocessing.get_all_start_methods() or multiprocessing.current_process().daemon:
        return 1  # a daemonic process (a local batch's worker) may not have children
    if workers == "auto":
        # one where this process is a pool's worker, or other threads run (a fork copies only the
        # calling thread, and a lock another one holds would stay held in the child)
        if _POOL_WORKER or multiprocessing.parent_process() is not None or threading.active_count() > 1:
            return 1
        workers = usable_cpus()
    return min(workers, units)


def groups(sizes: Sequence[int], n: int) -> list[list[int]]:
    """Segments (by their sample counts) in n groups of about equal work, largest first into the
    group with the least so far; group 0, with the largest segment, is this process's."""
    out, load = [[] for _ in range(n)], [0] * n
    for j in sorted(range(len(sizes)), key=lambda j: (-sizes[j], j)):
        k = load.index(min(load))
        out[k].append(j)
        load[k] += sizes[j]
    return [sorted(g) for g in out]


def _serve(conn, units, mine: list[int]) -> None:
    """A worker's loop: (method, [(key, unit, args)]) -> ("ok", results) or ("error", (key, the
    exception)); None -> the memories of the contact models of the units it owns, and the end."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the caller's to handle
    try:  # a caller killed outright takes its workers with it (Linux)
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    while True:
        try:
            message = conn.recv()
        except EOFError:  # the caller is gone
            return
        if message is None:
            conn.send([(j, units[j].memory()) for j in mine])
            return
        method, calls = message
        reply = each_call(units, method, calls)
        try:
            conn.send(reply)
        except Exception as exc:  # a result or an error that does not pickle: said, not lost
            key = calls[0][0] if calls else 0
            conn.send(("error", (key, SolverError(f"{method}'s result could not be sent back: {exc}"))))


def each_call(units, method: str, calls) -> tuple[str, object]:
    """Every call (key, unit, args) made, in order, then ("ok", results) or ("error", (key, its
    exception)) for the first that raised."""
    results, error = [], None
    for key, j, args in calls:
        try:
            results.append(getattr(units[j], method)(*args))
        except Exception as exc:  # handed to the caller, who raises it
            error = error or (key, exc)
    return ("error", error) if error is not None else ("ok", results)


DIED = "a process of the solve (mjtraj.formulation.workers) died"


def _send(conn, message) -> None:
    try:
        conn.send(message)
    except OSError:  # a broken pipe: the worker is gone
        raise SolverError(DIED) from None


def _receive(conn):
    try:
        return conn.recv()
    except (EOFError, OSError):
        raise SolverError(DIED) from None


class Workers:
    """Forked processes, one per further group of ``groups``, each with a copy of ``units`` (a
    walk's segments, or a phase's formulation) taken when they start (at the first call):
    ``map`` sends each unit's call to its group's process (group 0: here), ``spread`` shares
    calls that may run anywhere."""

    def __init__(self, units: list, groups: list[list[int]]):
        self.units, self.groups = units, groups
        self._workers: list | None = None  # started by the first call

    def _started(self) -> list:
        if self._workers is None:
            context = multiprocessing.get_context("fork")
            self._workers = []
            for mine in self.groups[1:]:
                here, there = context.Pipe()
                process = context.Process(target=_serve, args=(there, self.units, mine), daemon=True)
                process.start()
                there.close()
                self._workers.append((here, process, mine))
        return self._workers

    def _run(self, method: str, parts: list[list[tuple]]) -> list:
        """parts[0]'s calls here, parts[1 + i] by worker i, at once; the results in key order, or
        the error of the lowest key raised once every call has returned."""
        workers = self._started()
        for (conn, _, _), calls in zip(workers, parts[1:], strict=True):
            _send(conn, (method, calls))
        answers = [each_call(self.units, method, parts[0])]
        answers += [_receive(conn) for conn, _, _ in workers]
        out, errors = {}, {}
        for calls, (status, value) in zip(parts, answers, strict=True):
            if status == "error":
                errors[value[0]] = value[1]
            else:
                out.update(zip((key for key, _, _ in calls), value, strict=True))
        if errors:
            raise errors[min(errors)]
        return [out[key] for key in sorted(out)]

    def map(self, method: str, args: Sequence[tuple]) -> list:
        """``unit.method(*args[j])`` for every unit j, each by its group's process, in unit order;
        the first error in unit order raised once every call has returned."""
        return self._run(method, [[(j, j, args[j]) for j in group] for group in self.groups])

    def spread(self, method: str, args: Sequence[tuple]) -> list:
        """``units[0].method(*a)`` for each a of ``args``, shared out in order among the processes
        (calls that depend on nothing a process keeps: ReducedFormulation.trial_gradients)."""
        chunks = [list(range(len(args)))[k :: len(self.groups)] for k in range(len(self.groups))]
        return self._run(method, [[(i, 0, args[i]) for i in chunk] for chunk in chunks])

    def close(self) -> None:
        """Stop the workers and take back the contact memories of the units they own."""
        for conn, process, _ in self._workers or []:
            _send(conn, None)
            for j, memory in _receive(conn):
                self.units[j].recall(memory)
            process.join()
            conn.close()
        self._workers = None

    def kill(self) -> None:
        for conn, process, _ in self._workers or []:
            process.kill()
            process.join()
            conn.close()
        self._workers = None


@contextmanager
def parallel(formulation, workers: int | str = "auto"):
    """While in it, a walk's segments are evaluated by ``worker_count`` processes, and a phase's
    sample Hessian shares its gradients among them (module docstring); a formulation evaluates
    as it always does where one process is all there is."""
    if getattr(formulation, "pool", True) is not None:
        yield  # a problem that does not take part (no pool attribute), or one already in parallel
        return
    segments = getattr(formulation, "segments", None)
    if segments is not None:
        n = worker_count(workers, len(segments))
        units, owners = segments, groups([seg.grid.size for seg in segments], n)
    elif hasattr(formulation, "sample_hessian"):
        n = worker_count(workers, formulation.sample_hessian_evaluations)
        units, owners = [formulation], [[0]] + [[] for _ in range(n - 1)]
    else:
        n = 1
    if n < 2:
        yield
        return
    pool = Workers(units, owners)
    formulation.pool = pool
    try:
        yield
    except BaseException:
        pool.kill()
        raise
    else:
        pool.close()
    finally:
        formulation.pool = None
