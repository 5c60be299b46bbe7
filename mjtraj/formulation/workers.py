"""A walk's segments evaluated side by side in forked processes, one group of segments each.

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

``workers = "auto"`` takes as many processes as there are CPUs this process may use and segments,
where this process is not itself a worker of a pool (a batch's or a sweep's, local or on Ray:
those already fill the CPUs); an integer asks for that many. Where the platform does not fork,
one process evaluates them all.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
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


def worker_count(workers: int | str, segments: int) -> int:
    """How many processes evaluate ``segments`` segments (module docstring), this one included;
    one where the platform does not fork."""
    if workers != "auto" and not (isinstance(workers, int) and workers >= 1):
        raise ArgumentError(f'workers = {workers!r}: "auto" or a number of processes, at least 1')
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    if workers == "auto":
        if _POOL_WORKER or multiprocessing.parent_process() is not None:
            return 1
        workers = usable_cpus()
    return min(workers, segments)


def groups(sizes: Sequence[int], n: int) -> list[list[int]]:
    """Segments (by their sample counts) in n groups of about equal work, largest first into the
    group with the least so far; group 0, with the largest segment, is this process's."""
    out, load = [[] for _ in range(n)], [0] * n
    for j in sorted(range(len(sizes)), key=lambda j: (-sizes[j], j)):
        k = load.index(min(load))
        out[k].append(j)
        load[k] += sizes[j]
    return [sorted(g) for g in out]


def _memory(segment):
    contact = getattr(segment.phase, "contact", None)
    return None if contact is None else contact.memory()


def _serve(conn, segments, mine: list[int]) -> None:
    """A worker's loop: (method, [(segment, args)]) -> ("ok", results) or ("error", exception);
    None -> the memories of its segments' contact models, and the end."""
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
            conn.send([(j, _memory(segments[j])) for j in mine])
            return
        method, calls = message
        reply = each_call(segments, method, calls)
        try:
            conn.send(reply)
        except Exception as exc:  # a result or an error that does not pickle: said, not lost
            conn.send(("error", (calls[0][0], SolverError(f"a segment's {method} could not be sent back: {exc}"))))


def each_call(segments, method: str, calls) -> tuple[str, object]:
    """Every call made, in order, then ("ok", results) or ("error", (segment, its exception)) for
    the first that raised."""
    results, error = [], None
    for j, args in calls:
        try:
            results.append(getattr(segments[j], method)(*args))
        except Exception as exc:  # handed to the caller, who raises it
            error = error or (j, exc)
    return ("error", error) if error is not None else ("ok", results)


DIED = "a process evaluating the walk's segments died"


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


class SegmentWorkers:
    """Segments ``groups[0]`` evaluated here, each further group by a forked process of its own."""

    def __init__(self, segments: list, groups: list[list[int]]):
        self.segments, self.groups = segments, groups
        context = multiprocessing.get_context("fork")
        self._workers = []
        for mine in groups[1:]:
            here, there = context.Pipe()
            process = context.Process(target=_serve, args=(there, segments, mine), daemon=True)
            process.start()
            there.close()
            self._workers.append((here, process, mine))

    def map(self, method: str, args: Sequence[tuple]) -> list:
        """``segment.method(*args[j])`` for every segment j, in segment order; the first error in
        segment order raised once every call has returned."""
        for conn, _, mine in self._workers:
            _send(conn, (method, [(j, args[j]) for j in mine]))
        answers = [(self.groups[0], each_call(self.segments, method, [(j, args[j]) for j in self.groups[0]]))]
        for conn, _, mine in self._workers:
            answers.append((mine, _receive(conn)))
        out, errors = {}, {}
        for mine, (status, value) in answers:
            if status == "error":
                errors[value[0]] = value[1]
            else:
                out.update(zip(mine, value, strict=True))
        if errors:
            raise errors[min(errors)]
        return [out[j] for j in range(len(self.segments))]

    def close(self) -> None:
        """Stop the workers and take back their segments' contact memories."""
        for conn, process, _ in self._workers:
            _send(conn, None)
            for j, memory in _receive(conn):
                if memory is not None:
                    self.segments[j].phase.contact.recall(memory)
            process.join()
            conn.close()
        self._workers = []

    def kill(self) -> None:
        for conn, process, _ in self._workers:
            process.kill()
            process.join()
            conn.close()
        self._workers = []


@contextmanager
def parallel(formulation, workers: int | str = "auto"):
    """While in it, a walk's segments are evaluated by ``worker_count`` processes (module
    docstring); a formulation of one phase, or one process, evaluates as it always does."""
    segments = getattr(formulation, "segments", None)
    n = 1 if segments is None or formulation.pool is not None else worker_count(workers, len(segments))
    if n < 2:
        yield
        return
    pool = SegmentWorkers(segments, groups([seg.grid.size for seg in segments], n))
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
