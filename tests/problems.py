"""Small nonlinear programs with published optima, in the formulation protocol the solver uses.

Hock & Schittkowski, "Test Examples for Nonlinear Programming Codes" (1981): problems 35, 71,
76 and 21, and Rosenbrock's function on a disk with a domain outside which it is undefined; and
a criterion with kinks like the energy's max(·, 0), whose optimum sits on every kink.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mjtraj.errors import OutOfDomainError
from mjtraj.formulation.base import Counters, Evaluation, Kinks


@dataclass
class Problem:
    """f, c ≤ 0 and h = 0 given as callables returning (value, gradient/Jacobian)."""

    name: str
    x0: np.ndarray
    f_star: float
    x_star: np.ndarray
    objective: object
    inequalities: object = None
    equalities: object = None
    domain_fn: object = None  # (d, D) with d ≤ 0 where f, c, h are defined
    kinks: object = None  # (e, ∇e, φ'(e)) of the criterion's kink terms (formulation.base.Kinks)
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    counters: Counters = field(default_factory=Counters)
    visited: list = field(default_factory=list)  # every point where f was evaluated

    def __post_init__(self):
        n = self.x0.size
        self.lower = np.full(n, -np.inf) if self.lower is None else self.lower
        self.upper = np.full(n, np.inf) if self.upper is None else self.upper

    @property
    def n_params(self):
        return self.x0.size

    def initial_guess(self):
        return self.x0.copy()

    def scale(self):
        return np.ones(self.x0.size)

    def domain(self, x, jacobian=True):
        self.counters.domain_evaluations += 1
        if self.domain_fn is None:
            return np.zeros(0), np.zeros((0, x.size))
        return self.domain_fn(x)

    def evaluate(self, x, jacobian=True):
        self.counters.evaluations += 1
        if self.domain_fn is not None and np.max(self.domain_fn(x)[0]) > 0:
            self.counters.out_of_domain += 1
            raise OutOfDomainError(f"{self.name} evaluated outside its domain at {x}")
        self.visited.append(x.copy())
        f, g = self.objective(x)
        c, C = self.inequalities(x) if self.inequalities else (np.zeros(0), np.zeros((0, x.size)))
        h, H = self.equalities(x) if self.equalities else (np.zeros(0), np.zeros((0, x.size)))
        kinks = Kinks(*self.kinks(x)) if self.kinks is not None else None
        return Evaluation(float(f), g, np.atleast_1d(c), np.atleast_2d(C), np.atleast_1d(h), np.atleast_2d(H), kinks)


def hs035() -> Problem:
    def f(x):
        x1, x2, x3 = x
        value = 9 - 8 * x1 - 6 * x2 - 4 * x3 + 2 * x1**2 + 2 * x2**2 + x3**2 + 2 * x1 * x2 + 2 * x1 * x3
        return value, np.array([-8 + 4 * x1 + 2 * x2 + 2 * x3, -6 + 4 * x2 + 2 * x1, -4 + 2 * x3 + 2 * x1])

    def c(x):
        return np.array([x[0] + x[1] + 2 * x[2] - 3]), np.array([[1.0, 1.0, 2.0]])

    return Problem("HS35", np.array([0.5, 0.5, 0.5]), 1 / 9, np.array([4 / 3, 7 / 9, 4 / 9]), f, c, lower=np.zeros(3))


def hs071() -> Problem:
    def f(x):
        x1, x2, x3, x4 = x
        value = x1 * x4 * (x1 + x2 + x3) + x3
        return value, np.array([x4 * (2 * x1 + x2 + x3), x1 * x4, x1 * x4 + 1, x1 * (x1 + x2 + x3)])

    def c(x):
        x1, x2, x3, x4 = x
        return np.array([25 - x1 * x2 * x3 * x4]), -np.array([[x2 * x3 * x4, x1 * x3 * x4, x1 * x2 * x4, x1 * x2 * x3]])

    def h(x):
        return np.array([x @ x - 40]), 2 * x[None, :]

    return Problem(
        "HS71",
        np.array([1.0, 5.0, 5.0, 1.0]),
        17.0140173,
        np.array([1.0, 4.7429994, 3.8211503, 1.3794082]),
        f,
        c,
        h,
        lower=np.ones(4),
        upper=np.full(4, 5.0),
    )


def hs076() -> Problem:
    Q = np.array([[2, 0, -1, 0], [0, 1, 0, 0], [-1, 0, 2, 1], [0, 0, 1, 1]], dtype=float)
    lin = np.array([-1.0, -3.0, 1.0, -1.0])
    A = np.array([[1.0, 2, 1, 1], [3, 1, 2, -1], [0, -1, -4, 0]])
    b = np.array([5.0, 4.0, -1.5])

    def f(x):
        return 0.5 * x @ Q @ x + lin @ x, Q @ x + lin

    return Problem(
        "HS76",
        np.full(4, 0.5),
        -4.681818181,
        np.array([0.2727273, 2.090909, 0.0, 0.5454545]),
        f,
        lambda x: (A @ x - b, A),
        lower=np.zeros(4),
    )


def hs021() -> Problem:
    """Started where its inequality fails: step 2 of the feasible mode must restore it."""
    return Problem(
        "HS21",
        np.array([2.0, 40.0]),
        -99.96,
        np.array([2.0, 0.0]),
        lambda x: (0.01 * x[0] ** 2 + x[1] ** 2 - 100, np.array([0.02 * x[0], 2 * x[1]])),
        lambda x: (np.array([10 - 10 * x[0] + x[1]]), np.array([[-10.0, 1.0]])),
        lower=np.array([2.0, -50.0]),
        upper=np.array([50.0, 50.0]),
    )


def rosenbrock_disk(x0=(1.6, 1.6)) -> Problem:
    """Rosenbrock on x² + y² ≤ 2 (active at the optimum (1, 1)); undefined beyond x² + y² = 3."""

    def f(x):
        a, b = x
        return (1 - a) ** 2 + 100 * (b - a**2) ** 2, np.array([-2 * (1 - a) - 400 * a * (b - a**2), 200 * (b - a**2)])

    return Problem(
        "rosenbrock_disk",
        np.array(x0, dtype=float),
        0.0,
        np.array([1.0, 1.0]),
        f,
        lambda x: (np.array([x @ x - 2]), 2 * x[None, :]),
        domain_fn=lambda x: (np.array([x @ x - 3]), 2 * x[None, :]),
    )


def kinked(n: int = 6) -> Problem:
    """f(y) = Σ_i 3 max(x_i - 1, 0) + (x_i - 2)², x = R y (R a rotation, so that no coordinate
    is separable), s.t. Σ y ≤ 10: the smooth part pulls every x_i to 2, the kinks hold it at 1.
    Optimum x = 1 (y = Rᵀ1), f* = n, with every term on its kink and inside the slope's jump."""
    R = np.linalg.qr(np.random.default_rng(3).standard_normal((n, n)))[0]

    def terms(y):
        e = 3.0 * (R @ y - 1.0)
        return e, 3.0 * R, (e > 0).astype(float)

    def f(y):
        x = R @ y
        e, de, slopes = terms(y)
        return np.maximum(e, 0.0).sum() + ((x - 2.0) ** 2).sum(), de.T @ slopes + 2.0 * R.T @ (x - 2.0)

    return Problem(
        "kinked",
        R.T @ np.full(n, 0.2),
        float(n),
        R.T @ np.ones(n),
        f,
        lambda y: (np.array([y.sum() - 10.0]), np.ones((1, n))),
        kinks=terms,
    )


FEASIBLE = (hs035, hs076, hs021, rosenbrock_disk)
