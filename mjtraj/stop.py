"""A stop asked by a signal, kept for the rest of the process, so that compiled code cannot lose it.

A signal's handler raises its exception (SystemExit for SIGTERM, KeyboardInterrupt for Ctrl-C) in
whatever Python code runs at that moment. Inside a call into compiled code the exception can come
back as another one or not at all: a SIGTERM that lands in a call of a numba function comes back
as ``SystemError: CPUDispatcher(...) returned a result with an exception set``, which ``except
Exception`` takes for an ordinary failure. A batch's worker then reported an internal error and
waited for its next task, while its pool, terminating, held the queue's lock: the batch hung (6 of
135 batches interrupted during the planar walk). A stop that is dropped outright lets a run go on
to its end and keep its run directory.

So the handlers record the stop here (``ask``); the places that must not go on after it raise it
again (``check``: every progress line and stage of a run and of a Monte Carlo validation, the
commit of a run directory and the files that replace some of one, a batch worker's next task), and
a failure while a stop is asked is that stop (``reraise``). ``clear`` ends it, for a process that goes
on (the command line's ``main`` called from Python).
"""

from __future__ import annotations

from typing import NoReturn

_asked: tuple[type[BaseException], tuple] | None = None


def ask(stop: BaseException) -> NoReturn:
    """Record ``stop`` (the first one asked is kept) and raise it."""
    global _asked
    if _asked is None:
        _asked = (type(stop), stop.args)
    raise stop


def asked() -> BaseException | None:
    """A new instance of the stop asked in this process, or None."""
    return None if _asked is None else _asked[0](*_asked[1])


def check() -> None:
    """Raise the stop asked in this process, if one was."""
    stop = asked()
    if stop is not None:
        raise stop


def reraise(failure: BaseException) -> None:
    """Raise the stop asked in this process in place of ``failure`` (what the stop became in
    compiled code), if one was; else return."""
    stop = asked()
    if stop is not None:
        raise stop from failure


def clear() -> None:
    global _asked
    _asked = None
