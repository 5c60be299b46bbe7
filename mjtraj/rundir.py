"""Run directories: made by mjtraj, marked as such, and the only directories a run replaces.

A run directory is assembled in a hidden sibling, ``.NAME.partial-PID``, that holds a file
``UNFINISHED`` while the run is under way, and it is renamed into place when every file is
written. Its marker file ``.mjtraj-run`` (JSON: the mjtraj version, the task, the files written)
says that mjtraj made it. ``--force`` replaces an existing directory only if it carries the marker
and holds nothing but files mjtraj writes: never the current directory or one of its parents, a
folder of runs such as ``runs/``, a symbolic link, or a directory a user made or added files to.

One run at a time writes a given run directory: a second one is refused at its start. The lock is
``.NAME.mjtraj-lock`` beside the run directory, an empty file held with ``flock`` for the whole
run (the kernel releases it when the process dies, however it dies) and removed at the end. The
target is checked again under that lock just before the rename.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import signal
import stat
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from mjtraj import stop
from mjtraj.errors import RunDirectoryError

MARKER = ".mjtraj-run"
UNFINISHED = "UNFINISHED"
NAME_LIMIT = 100  # characters of a run name (and so of its directory)
# every file name mjtraj writes into a run directory (validate_run rewrites some of them)
RUN_FILES = frozenset(
    {
        MARKER,
        "task.toml",
        "trajectory.npz",
        "simulation.npz",
        "report.json",
        "report.md",
        "recording.rrd",
        "solver.log",
        "MUJOCO_LOG.TXT",
        "model.xml",
        "robustness.json",
        "robustness_worst.npz",
        "robustness_worst.rrd",
    }
)
NAME_PATTERN = r"[^\W_][\w.+-]*"  # a letter or digit, then letters, digits, _ . + -
_NAME = re.compile(NAME_PATTERN)
_LEFT_BY_MJTRAJ = re.compile(r"\..+\.partial-\d+(\.npz)?")  # what a killed `validate` or recording leaves


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a run directory, or None if it can: 1 to NAME_LIMIT characters,
    letters, digits, '_', '-', '+', '.', starting with a letter or digit (so no path separator,
    no '..', no hidden or option-like name)."""
    if not name:
        return "is empty"
    if len(name) > NAME_LIMIT:
        return f"has {len(name)} characters, more than {NAME_LIMIT}"
    if not _NAME.fullmatch(name):
        return (
            f"{name!r} is not a run name: use letters, digits, '_', '-', '+' and '.', starting with a letter or "
            "digit (no path separators, spaces or control characters)"
        )
    return None


def _foreign(path: Path) -> list[str]:
    """Entries of a marked run directory that mjtraj did not write."""
    try:
        listed = set(json.loads((path / MARKER).read_text()).get("files", ()))
    except (OSError, ValueError, AttributeError):
        listed = set()
    return sorted(
        p.name
        for p in path.iterdir()
        if not (p.name in RUN_FILES or p.name in listed or _LEFT_BY_MJTRAJ.fullmatch(p.name)) or p.is_dir()
    )


def check_target(target: Path, force: bool) -> None:
    """Raise RunDirectoryError unless a run may write ``target``: a new directory in an existing,
    writable folder, or with ``force`` a run directory that mjtraj made."""
    target = Path(target)
    here = Path(os.path.realpath(Path.cwd()))
    if target.name in ("", ".", "..") or Path(os.path.realpath(target)) in (here, *here.parents):
        raise RunDirectoryError(
            f"run directory {target} is the current directory or one of its parents; name a new folder"
        )
    parent = target.parent
    if not parent.is_dir():
        raise RunDirectoryError(f"folder {parent} for the run directory does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunDirectoryError(f"folder {parent} for the run directory is not writable")
    if target.is_symlink():
        raise RunDirectoryError(f"run directory {target} is a symbolic link; mjtraj replaces only directories it made")
    if not target.exists():
        return
    if not target.is_dir():
        raise RunDirectoryError(f"run directory {target} exists and is not a directory")
    if not force:
        raise RunDirectoryError(f"run directory {target} exists; pass --force to replace it")
    if not (target / MARKER).is_file():
        raise RunDirectoryError(
            f"{target} was not made by mjtraj (it has no {MARKER} marker); --force replaces only run directories: "
            "remove or rename it yourself"
        )
    foreign = _foreign(target)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise RunDirectoryError(
            f"run directory {target} holds files mjtraj did not write ({shown}); --force does not replace it: "
            "move them out first"
        )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale_partials(target: Path) -> list[Path]:
    """Hidden directories of earlier runs to ``target`` that were killed before they finished: the
    directory being assembled (marked UNFINISHED), or the run directory being replaced (marked as
    a run directory, moved aside just before the new one took its place), and an empty directory
    being assembled (a run killed outright between making it and marking it)."""
    target = Path(target)
    out = []
    for kind, marker in (("partial", UNFINISHED), ("replaced", MARKER)):
        for path in target.parent.glob(f".{glob_escape(target.name)}.{kind}-*"):
            pid = path.name.rsplit("-", 1)[-1]
            if path.is_dir() and not path.is_symlink() and (not pid.isdigit() or not _alive(int(pid))):
                # only what a run of mjtraj left
                if (path / marker).is_file() or (kind == "partial" and not any(path.iterdir())):
                    out.append(path)
    return out


def glob_escape(text: str) -> str:
    """``text`` matched literally by Path.glob."""
    return re.sub(r"([*?\[])", r"[\1]", text)


@contextmanager
def _signals_held():
    """SIGTERM and SIGINT held back for the block (a few file operations that must happen together):
    one that arrives meanwhile is recorded, and its handler runs as the block ends. Python runs
    signal handlers in the main thread (a mask would not do: any other thread may take a signal
    sent to the process); in another thread the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived: list[int] = []
    previous = {}
    for signum in (signal.SIGTERM, signal.SIGINT):
        handler = signal.getsignal(signum)
        if handler is not None:  # None: a handler not set from Python, left in place
            previous[signum] = handler
            signal.signal(signum, lambda number, frame: arrived.append(number))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if arrived:
            handler = previous[arrived[0]]
            if callable(handler):
                handler(arrived[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(arrived[0])


class RunLock:
    """An exclusive flock on ``.NAME.mjtraj-lock`` beside the run directory ``target``, for as
    long as one run or validation writes it; a second one is refused at once."""

    def __init__(self, target: Path):
        self.target = Path(target)
        self.path = self.target.parent / f".{self.target.name}.mjtraj-lock"
        self.fd: int | None = None

    def acquire(self) -> None:
        target = self.target
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise RunDirectoryError(
                    f"folder {target.parent} for the run directory is not writable ({self.path.name}: {exc.strerror})"
                ) from None
            st = os.fstat(fd)
            if not (stat.S_ISREG(st.st_mode) and st.st_size == 0):
                os.close(fd)
                raise RunDirectoryError(f"{self.path} is in the way of the run directory's lock; it is not mjtraj's")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                partials = target.parent.glob(f".{glob_escape(target.name)}.partial-*")
                holders = [p.name.rsplit("-", 1)[-1] for p in partials]
                who = f" (process {', '.join(holders)})" if holders else ""
                raise RunDirectoryError(
                    f"another mjtraj run is writing run directory {target}{who}; wait for it or choose another -o"
                ) from None
            try:  # the holder before us may have removed the file after we opened it: lock the one in place
                same = os.stat(self.path, follow_symlinks=False).st_ino == st.st_ino
            except FileNotFoundError:
                same = False
            if same:
                self.fd = fd
                return
            os.close(fd)

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        if self.fd is not None:
            try:
                self.path.unlink()  # while still holding it: a waiting run then locks a new file
            except FileNotFoundError:
                pass
            os.close(self.fd)
            self.fd = None


class RunDirectory:
    """The making of one run directory, as a context manager:

        with RunDirectory(target, force, about="mjtraj run of task.toml") as rd:
            (rd.path / "report.json").write_text(...)   # rd.path: the hidden partial directory
            rd.commit()                                  # marker, re-check, rename into place

    Leaving the block without ``commit`` (an error, Ctrl-C, SIGTERM) removes the partial directory;
    a process killed outright leaves it, marked UNFINISHED, for the next run to the same place."""

    def __init__(self, target: Path, force: bool = False, about: str = "mjtraj run"):
        self.target, self.force, self.about = Path(target), force, about
        self.path: Path | None = None
        self._lock = RunLock(self.target)
        self.removed_stale: list[Path] = []

    def __enter__(self) -> RunDirectory:
        check_target(self.target, self.force)
        self._lock.acquire()
        try:
            check_target(self.target, self.force)  # again, now that no other run can change it
            for path in stale_partials(self.target):
                shutil.rmtree(path, ignore_errors=True)
                self.removed_stale.append(path)
            path = self.target.parent / f".{self.target.name}.partial-{os.getpid()}"
            if path.exists() and (path / UNFINISHED).is_file():
                shutil.rmtree(path)
            with _signals_held():  # a stop lands before the directory or after its UNFINISHED, not between
                path.mkdir()
                self.path = path
                (path / UNFINISHED).write_text(
                    f"{self.about} into {self.target}, started {time.strftime('%Y-%m-%d %H:%M:%S')} by process "
                    f"{os.getpid()}, did not finish: this directory is what it left. Nothing in {self.target} was "
                    "changed.\n"
                )
        except OSError as exc:
            self.__exit__(None, None, None)
            raise RunDirectoryError(f"cannot write run directory {self.target}: {exc.strerror or exc}") from None
        except BaseException:  # a stop (SIGTERM, Ctrl-C) as the directory was made: nothing is left of it
            self.__exit__(None, None, None)
            raise
        return self

    def commit(self, task_name: str) -> None:
        """Mark the finished directory as mjtraj's and rename it into place; an existing run
        directory is replaced only if it may be (check_target, again under the lock)."""
        from mjtraj import __version__

        assert self.path is not None
        stop.check()  # a run stopped by a signal that compiled code lost is not kept (mjtraj.stop)
        (self.path / UNFINISHED).unlink()
        files = sorted(p.name for p in self.path.iterdir()) + [MARKER]
        marker = {"mjtraj": __version__, "task": task_name, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        (self.path / MARKER).write_text(json.dumps(marker | {"files": files}, indent=2) + "\n")
        try:
            check_target(self.target, self.force)
        except RunDirectoryError as exc:  # made behind our back: keep this run's results beside it
            kept = self.target.with_name(f"{self.target.name}.{os.getpid()}")
            os.replace(self.path, kept)
            self.path = None
            raise RunDirectoryError(f"{exc}; this run's results are kept in {kept}") from None
        old = None
        with _signals_held():  # a stop lands before both renames or after them: never with the target moved away
            if self.target.exists():
                old = self.target.parent / f".{self.target.name}.replaced-{os.getpid()}"
                os.replace(self.target, old)
            os.replace(self.path, self.target)
            self.path = None
        if old is not None:
            shutil.rmtree(old)

    def __exit__(self, kind, value, tb) -> None:
        try:
            if self.path is not None:
                shutil.rmtree(self.path, ignore_errors=True)
                self.path = None
        finally:
            self._lock.release()


def is_run_directory(path: Path) -> bool:
    """A directory that mjtraj run made (it carries the marker)."""
    return Path(path).is_dir() and not Path(path).is_symlink() and (Path(path) / MARKER).is_file()
