"""One exception family for every mistake mjtraj reports to a user."""


class MjtrajError(Exception):
    """Base of every error mjtraj raises on purpose; the CLI prints it as one line, exit 2."""


class TaskError(MjtrajError):
    """A task file is malformed: unknown key, wrong type, value out of range, unreachable target."""


class ModelError(MjtrajError):
    """A model file is missing, unreadable, or lacks a name the task refers to."""


class SolverError(MjtrajError):
    """A solver name or option is unknown, or a QP backend failed in a way it should not."""


class OutOfDomainError(MjtrajError):
    """A robot function was asked for where the inverse geometric model has no solution (23)."""


class RunDirectoryError(MjtrajError):
    """A run directory cannot be written or replaced: it is not mjtraj's, it is in use, or its folder
    is missing or read-only."""


class ArgumentError(MjtrajError, ValueError):
    """A library function was called with arguments it cannot take (a grid without samples, a
    contact dimension other than 2 or 3): a mistake of the calling code, still a ValueError."""
