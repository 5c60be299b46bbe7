"""mjtraj: reduced-parameter trajectory optimization of fixed-contact phases, checked in MuJoCo.

The method is that of Miossec, Yokoi, Kheddar, "A Method for Trajectory Optimization of Robots
having Contacts or Motion Constraints"; equation numbers in docstrings refer to that paper.
From Python: ``load_task`` or ``task_from_dict``, ``solve``, ``validate``, ``run_task``,
``open_run`` (``mjtraj.api``, imported on first use); errors are ``mjtraj.errors`` classes.
"""

from mjtraj.errors import MjtrajError, ModelError, TaskError

__version__ = "0.1.0"

_API = ("Result", "Run", "load_task", "open_run", "run_task", "solve", "task_from_dict", "validate")
__all__ = ["MjtrajError", "ModelError", "TaskError", *_API]


def __getattr__(name: str):
    if name in _API:  # the API pulls in MuJoCo and pinocchio: not for `mjtraj --help`
        from mjtraj import api

        return getattr(api, name)
    raise AttributeError(f"module 'mjtraj' has no attribute {name!r}")
