"""What the compiled libraries say, kept off the console and out of the current directory.

piqp prints its warnings from C++ straight to the process's stdout, and MuJoCo reports unstable
states through its warning handler, which prints them and appends them to ``MUJOCO_LOG.TXT`` in the
current directory. On a bad problem that is tens of thousands of lines that ``-q`` cannot stop.
``NativeOutput`` points file descriptors 1 and 2 at a file for as long as a run optimizes and
simulates, and takes MuJoCo's warnings through ``mujoco.set_mju_user_warning``; ``console()``
gives the terminal back for a progress line. The run directory then gets the messages, bounded:
the optimizer's log in ``solver.log`` ends with the libraries' lines, and MuJoCo's warnings go to
the run's own ``MUJOCO_LOG.TXT``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections import Counter
from pathlib import Path

import mujoco

MAX_LINES = 2000  # kept of each kind of message; the rest are counted


def _flush_python() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()


def _flush_c() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


class NativeOutput:
    """fds 1 and 2 go to ``path`` (created, or appended to) and MuJoCo's warnings are collected
    while the context is entered; nothing is redirected where the descriptors are not open."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.mujoco_warnings: Counter[str] = Counter()
        self._saved: tuple[int, int] | None = None
        self._previous_warning = None

    def __enter__(self) -> NativeOutput:
        _flush_python()
        _flush_c()
        self._saved = (os.dup(1), os.dup(2))
        self._to_file()
        self._previous_warning = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self._warning)
        return self

    def _to_file(self) -> None:
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_CLOEXEC, 0o644)
        try:
            os.dup2(fd, 1)
            os.dup2(fd, 2)
        finally:
            os.close(fd)

    def _warning(self, message: str) -> None:
        self.mujoco_warnings[" ".join(str(message).split())] += 1

    def _restore(self) -> None:
        _flush_c()
        assert self._saved is not None
        os.dup2(self._saved[0], 1)
        os.dup2(self._saved[1], 2)

    def __exit__(self, *exc) -> None:
        if self._saved is None:
            return
        mujoco.set_mju_user_warning(self._previous_warning)
        self._restore()
        for fd in self._saved:
            os.close(fd)
        self._saved = None

    @contextlib.contextmanager
    def console(self):
        """The terminal's stdout and stderr for the duration (a progress line), then the file again."""
        if self._saved is None:
            yield
            return
        _flush_python()
        self._restore()
        try:
            yield
        finally:
            _flush_python()
            self._to_file()

    def library_lines(self) -> tuple[list[str], int]:
        """What the libraries printed: at most MAX_LINES lines (then a line saying how many more),
        and how many lines there were in all."""
        lines, total = [], 0
        try:
            with open(self.path, encoding="utf-8", errors="replace") as f:
                for line in f:
                    total += 1
                    if len(lines) < MAX_LINES:
                        lines.append(line.rstrip("\n")[:1000])
        except FileNotFoundError:
            return [], 0
        return lines + ([f"... and {total - MAX_LINES} more lines"] if total > MAX_LINES else []), total

    def counts(self) -> dict[str, int]:
        """Lines the libraries printed and MuJoCo warnings so far (the report's ``messages``)."""
        return {"library_lines": self.library_lines()[1], "mujoco_warnings": sum(self.mujoco_warnings.values())}

    def mujoco_log(self) -> str | None:
        """MuJoCo's warnings, each once with its count, or None if there were none."""
        if not self.mujoco_warnings:
            return None
        lines = [f"{count:8d} x  {text}" for text, count in self.mujoco_warnings.most_common(MAX_LINES)]
        rest = len(self.mujoco_warnings) - MAX_LINES
        if rest > 0:
            lines.append(f"... and {rest} more kinds of warning")
        return "MuJoCo warnings during this run (count, message):\n" + "\n".join(lines) + "\n"
