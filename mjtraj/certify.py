"""Certified constraints: every inequality holds on the verification grid, not only at the
optimizer's samples.

The optimizer keeps (2), (3), (4), (6), (23) and (25) at its samples; between them a torque, a
joint or a contact margin can still go over (on the humanoid's single support by 1.2 % of a
motor's envelope). After a converged solve, ``certify`` looks at the grid 10x denser, adds the
instant of each excess's peak (a run of consecutive samples over the tolerance gives one) to the
optimizer's samples, with zero weight in the criterion's quadrature (mjtraj.spline.Grid.extra),
and solves again from the solution; a re-solve that does not converge is undone (the solution
and the samples before it are kept). It stops when the worst excess
is within the tolerance (the plan is certified) or after ``max_rounds`` rounds, and says which.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from mjtraj.solver import SolverResult

TOLERANCE = 1e-6  # of each constraint's natural scale: rad, m, the envelope's 1, a margin in m g
# the shipped tasks take 0-4 rounds; the planar walk with two steps and ``hessian = "colored"`` 7
# (its worst excess by round: 7.2e-4, 1.5e-4, 2.5e-5, 4.1e-6, 2.7e-6, 1.0e-6, 1.6e-6, 6.8e-7)
MAX_ROUNDS = 8


@dataclass(frozen=True)
class Certification:
    """How a solution's constraints fared on the verification grid, and what making them hold cost."""

    certified: bool
    tolerance: float
    rounds: int  # re-solves made
    added_samples: int  # constraint instants added to the optimizer's grids
    iterations: int  # of the re-solves
    seconds: float  # of the checks and the re-solves
    excess_before: float  # worst excess on the dense grid after the first solve
    residual: float  # worst excess on the dense grid at the end
    residual_by_kind: dict[str, float] = field(default_factory=dict)
    reason: str = ""  # why it is not certified; empty if it is

    def summary(self) -> dict:
        """The report's ``certification`` block: every field."""
        return asdict(self)


def peaks(tau: np.ndarray, excess: dict[str, np.ndarray], tolerance: float) -> list[float]:
    """For every kind of constraint, the instant of the largest excess of each run of consecutive
    samples over the tolerance. (Adding the peak's two neighbours as well saves a re-solve on the
    arm and the double support, but made the planar walk's first re-solve fail its line search.)"""
    out: set[float] = set()
    for values in excess.values():
        over = np.flatnonzero(values > tolerance)
        if over.size == 0:
            continue
        for run in np.split(over, np.flatnonzero(np.diff(over) > 1) + 1):
            out.add(float(tau[run[np.argmax(values[run])]]))
    return sorted(out)


def _worst(parts) -> tuple[float, dict[str, float]]:
    kinds: dict[str, float] = {}
    for _, excess in parts:
        for name, values in excess.items():
            kinds[name] = max(kinds.get(name, 0.0), float(values.max(initial=0.0)))
    return max(kinds.values(), default=0.0), kinds


def _chain(first: SolverResult, then: SolverResult) -> SolverResult:
    """One result for a solve and its re-solve: the second's point and status, the work of both."""
    offset = first.iterations
    history = first.history + [replace(it, iteration=it.iteration + offset) for it in then.history]
    return replace(
        then,
        iterations=first.iterations + then.iterations,
        seconds=first.seconds + then.seconds,
        history=history,
        step_ends={**first.step_ends, **then.step_ends},
        accepted=first.accepted + then.accepted,
    )


def certify(
    formulation, result: SolverResult, resolve, tolerance: float = TOLERANCE, max_rounds: int = MAX_ROUNDS
) -> tuple[SolverResult, Certification]:
    """Re-solve ``formulation`` (``resolve(previous) -> SolverResult``, from the previous result's
    point and Hessian) with samples added where the dense grid finds a constraint over
    ``tolerance``, until none is; returns the final result (its counts include the re-solves) and
    the certification."""
    start = time.perf_counter()
    parts = formulation.dense_excess(result.x)
    before, kinds = _worst(parts)
    worst, rounds, added, iterations = before, 0, 0, 0

    def done(certified: bool, reason: str = "") -> Certification:
        return Certification(
            certified, tolerance, rounds, added, iterations, time.perf_counter() - start, before, worst, kinds, reason
        )

    while worst > tolerance:
        if result.status != "converged":
            return result, done(False, f"the optimization did not converge ({result.status}): not re-solved")
        if rounds == max_rounds:
            return result, done(False, f"an excess of {worst:.3g} is left after {rounds} re-solves")
        instants = [peaks(tau, excess, tolerance) for tau, excess in parts]
        samples = formulation.extra_samples
        formulation.add_samples(instants)
        added += sum(len(t) for t in instants)
        again = resolve(result)
        rounds, iterations = rounds + 1, iterations + again.iterations
        if again.status != "converged":  # keep the converged solution and its samples, say what was left
            formulation.extra_samples = samples
            kept = replace(result, seconds=result.seconds + again.seconds)
            return kept, done(False, f"re-solve {rounds} ended {again.status}; kept the solution before it")
        result = _chain(result, again)
        parts = formulation.dense_excess(result.x)
        worst, kinds = _worst(parts)
    return result, done(True)
