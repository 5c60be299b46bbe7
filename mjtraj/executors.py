"""Where the work of a batch, a sweep or a Monte Carlo validation runs: local processes (``-j``,
in ``mjtraj.batch`` and ``mjtraj.sim.robustness``) or a Ray cluster (``--ray``).

``--ray local`` starts a Ray instance on this machine (as many workers as ``-j``, or its cores);
``--ray auto`` joins the cluster this machine is a node of (``ray start`` ran here); ``--ray
ADDRESS`` joins the cluster at ADDRESS (``HOST:PORT`` of its head, or ``ray://HOST:PORT``). Every
node needs mjtraj installed and the same paths to the task files, models and output folder (a
shared directory): a worker writes its run directory there itself, through the same atomic rename
as a local run. Ray is an optional extra: ``pip install "mjtraj[ray]"``.

Each item is one Ray task with no retry: a worker that dies loses that item only, which comes back
as a ``Lost`` result (the batch or sweep reports it, a re-run redoes it). Ctrl-C interrupts the
running items as it interrupts local workers: each removes the run directory it was assembling.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from mjtraj.errors import MjtrajError


@dataclass(frozen=True)
class Lost:
    """An item whose worker died (or whose task Ray could not run): why."""

    reason: str


def _ray():
    try:
        import ray
    except ImportError:
        raise MjtrajError('--ray: Ray is not installed here; pip install "mjtraj[ray]"') from None
    return ray


def connect(address: str, workers: int | None = None):
    """Start or join Ray (module docstring); the ray module."""
    ray = _ray()
    if ray.is_initialized():
        return ray
    options = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        if address == "local":
            ray.init(num_cpus=workers or os.cpu_count() or 1, **options)
        else:
            ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise MjtrajError(f"--ray {address}: cannot start or join Ray: {' '.join(str(exc).split())[:300]}") from None
    return ray


def ray_map(fn: Callable, items: Iterable[tuple], address: str, workers: int | None = None) -> Iterator[tuple]:
    """(index, fn(*item) or Lost) for each item, in the order they end, each item a Ray task.
    An interruption (Ctrl-C) cancels the items not yet ended, killing their workers."""
    ray = connect(address, workers)
    remote = ray.remote(num_cpus=1, max_retries=0)(fn)
    pending = {remote.remote(*item): i for i, item in enumerate(items)}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(done[0])
            try:
                yield index, ray.get(done[0])
            except ray.exceptions.RayError as exc:
                yield index, Lost(f"lost its Ray worker: {type(exc).__name__}")
    finally:
        # an interruption: a KeyboardInterrupt in each running item, so that it removes its partial
        # run directory as a local worker does; then what has not ended in 10 s is killed
        for ref in pending:
            ray.cancel(ref)
        if pending:
            _, left = ray.wait(list(pending), num_returns=len(pending), timeout=10.0)
            for ref in left:
                ray.cancel(ref, force=True)
