"""The two discretizations of the paper: full (II-C) and reduced (II-D)."""

from mjtraj.formulation.base import Evaluation, TrajectoryFormulation, Verification
from mjtraj.formulation.full import FullFormulation
from mjtraj.formulation.reduced import ReducedFormulation

FORMULATIONS = {"full": FullFormulation, "reduced": ReducedFormulation}

__all__ = [
    "FORMULATIONS",
    "Evaluation",
    "FullFormulation",
    "ReducedFormulation",
    "TrajectoryFormulation",
    "Verification",
]
