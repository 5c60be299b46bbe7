"""Monte Carlo validation: one plan tracked in many perturbed worlds (docs/validation.md).

Each trial draws, from the ranges of the task's [robustness] section (``RobustnessSpec``), every
body's mass and inertia, the floor's μ and height, an actuation delay, torque noise, encoder noise
and a horizontal push on the base in the middle of the first single support (of a plan that has
none: in its middle), and simulates the plan in that world with the same controller
(``simulate(..., perturbation)``). Trial i of seed s draws from ``SeedSequence([s, i])``, so the
same seed gives the same trials, whatever order or process they run in. A trial passes when it
meets the section's bounds (slip, unplanned lift-off and contact, the base's position and
orientation, torque saturation); every metric of the validation is kept per trial, and summed up
over the trials as median, 95th percentile and worst.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context

import mujoco
import numpy as np

from mjtraj.contact import GRAVITY
from mjtraj.model import Robot
from mjtraj.sim.plan import Plan
from mjtraj.sim.simulation import Perturbation, SimOptions, SimResult, simulate
from mjtraj.sim.validation import TOLERANCE, metrics
from mjtraj.task import ROBUSTNESS_BOUNDS, RobustnessSpec

# metrics summed up over the trials (higher is worse for each): the bounds', then the agreement
SUMMED = (
    *ROBUSTNESS_BOUNDS,
    "contact_force_rms_error",
    "cop_error_max",
    "foot_friction_usage_max_simulated",
    "tracking_rms",
    "energy_relative_error",
)


def push_window(robot: Robot, plan: Plan, duration: float) -> tuple[float, float]:
    """(start, duration) of the push: from the middle of the plan's first single support (a foot
    of the description with every contact point off the floor while another has some on), else
    of the plan."""
    t = plan.t
    if plan.active is not None and plan.sites and robot.feet is not None:
        on = np.stack(
            [
                plan.active[:, [i for i, s in enumerate(plan.sites) if s in foot.contact_sites]].any(axis=1)
                for foot in robot.feet.values()
            ],
            axis=1,
        )
        single = on.any(axis=1) & ~on.all(axis=1)
        if single.any():
            first = int(np.argmax(single))
            last = first + int(np.argmax(~single[first:])) if (~single[first:]).any() else len(t)
            middle = 0.5 * (t[first] + t[last - 1])
            return float(middle), float(min(duration, t[-1] - middle))
    middle = 0.5 * (t[0] + t[-1])
    return float(middle), float(min(duration, t[-1] - middle))


def draw(spec: RobustnessSpec, robot: Robot, plan: Plan, options: SimOptions, seed: int, trial: int) -> Perturbation:
    """Trial ``trial`` of ``seed``: a world drawn from the section's ranges."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, trial]))
    m = robot.mj_model
    scale = 1.0 + rng.uniform(-spec.mass, spec.mass, m.nbody)
    scale[0] = 1.0
    mu = plan.mu if plan.mu is not None else 1.0
    if options.mu is not None:
        mu = options.mu
    delay = int(np.floor(rng.uniform(0.0, spec.delay) / options.timestep + 1e-9)) if spec.delay else 0
    push = np.zeros(3)
    free = m.njnt and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE  # pushed in any horizontal direction
    angle = rng.uniform(0.0, 2 * np.pi)
    magnitude = spec.push * robot.total_mass * GRAVITY
    if robot.feet is not None:
        push[:2] = magnitude * (
            np.array([np.cos(angle), np.sin(angle)]) if free else np.array([np.sign(np.cos(angle)), 0.0])
        )
    start, duration = push_window(robot, plan, spec.push_duration)
    return Perturbation(
        mass_scale=scale,
        floor_height=float(rng.uniform(-spec.floor_height, spec.floor_height)) if robot.feet is not None else 0.0,
        floor_mu=float(mu * (1.0 + rng.uniform(-spec.mu, spec.mu))),
        delay_steps=delay,
        torque_noise=spec.torque_noise * np.asarray(robot.motors.torque_max, dtype=float),
        encoder_noise=spec.encoder_noise,
        velocity_noise=spec.velocity_noise,
        push=push,
        push_start=start,
        push_duration=duration,
        seed=int(rng.integers(2**31)),
    )


def describe(p: Perturbation, robot: Robot) -> dict:
    """What a trial drew, for the report (JSON)."""
    masses = robot.mj_model.body_mass
    return {
        "total_mass_scale": float((masses * p.mass_scale).sum() / masses.sum()),
        "mass_scale_min": float(p.mass_scale[1:].min()) if len(p.mass_scale) > 1 else 1.0,
        "mass_scale_max": float(p.mass_scale[1:].max()) if len(p.mass_scale) > 1 else 1.0,
        "floor_height": p.floor_height,
        "floor_mu": p.floor_mu,
        "delay_steps": p.delay_steps,
        "push": [float(x) for x in p.push[:2]],
        "push_start": p.push_start,
        "push_duration": p.push_duration,
        "seed": p.seed,
    }


def judge(values: dict, thresholds: dict) -> list[str]:
    """The bounds a trial exceeds (a metric without meaning for the run, None, is not judged)."""
    return [k for k, bound in thresholds.items() if values.get(k) is not None and values[k] > bound * (1 + TOLERANCE)]


def severity(values: dict, thresholds: dict) -> float:
    """How far a trial is from passing: its largest metric over bound ratio."""
    ratios = [values[k] / bound for k, bound in thresholds.items() if values.get(k) is not None and bound > 0]
    return max(ratios, default=0.0)


@dataclass(frozen=True)
class Trial:
    index: int
    drawn: dict
    metrics: dict
    failed: list
    severity: float


def run_trial(robot: Robot, plan: Plan, options: SimOptions, spec: RobustnessSpec, seed: int, index: int):
    """One trial: (Trial, its SimResult)."""
    p = draw(spec, robot, plan, options, seed, index)
    sim = simulate(robot, plan, options, p)
    values = metrics(robot, plan.in_mujoco(robot), sim)
    values = {k: v for k, v in values.items() if k != "realtime_factor"}
    thresholds = spec.thresholds
    return Trial(index, describe(p, robot), values, judge(values, thresholds), severity(values, thresholds)), sim


_WORK = {}  # what the forked workers share: robot, plan, options, spec, seed


def _worker(index: int):
    w = _WORK
    trial, _ = run_trial(w["robot"], w["plan"], w["options"], w["spec"], w["seed"], index)
    return trial


def _ray_trial(robot: Robot, plan: Plan, options: SimOptions, spec: RobustnessSpec, seed: int, index: int) -> Trial:
    return run_trial(robot, plan, options, spec, seed, index)[0]


def monte_carlo(
    robot: Robot,
    plan: Plan,
    options: SimOptions,
    spec: RobustnessSpec,
    trials: int,
    seed: int,
    jobs: int = 1,
    progress=None,
    ray: str | None = None,
) -> tuple[dict, list[Trial], SimResult | None]:
    """``trials`` trials of ``seed``: the report's ``robustness`` block, the trials, and the worst
    trial's simulation (simulated again in this process: the same draws give the same run).
    ``progress(done, passed)`` is called as each trial ends (in the order they end; the trials
    are reported by index)."""
    indices = list(range(trials))
    results: list[Trial] = []

    def ended(trial: Trial) -> None:
        results.append(trial)
        if progress is not None:
            progress(len(results), sum(1 for r in results if not r.failed))

    if ray is not None:
        from mjtraj.errors import MjtrajError
        from mjtraj.executors import Lost, connect, ray_map

        shared = [connect(ray, jobs).put(x) for x in (robot, plan, options, spec)]
        for _, trial in ray_map(_ray_trial, [(*shared, seed, i) for i in indices], ray, jobs):
            if isinstance(trial, Lost):
                raise MjtrajError(f"Monte Carlo on Ray: a trial {trial.reason}; run it again")
            ended(trial)
    elif jobs > 1 and trials > 1:
        _WORK.update(robot=robot, plan=plan, options=options, spec=spec, seed=seed)
        try:
            with ProcessPoolExecutor(
                max_workers=min(jobs, trials, os.cpu_count() or 1), mp_context=get_context("fork")
            ) as pool:
                for future in as_completed([pool.submit(_worker, i) for i in indices]):
                    ended(future.result())
        finally:
            _WORK.clear()
    else:
        for i in indices:
            ended(run_trial(robot, plan, options, spec, seed, i)[0])
    results.sort(key=lambda r: r.index)
    worst = max(results, key=lambda r: r.severity) if results else None
    worst_sim = run_trial(robot, plan, options, spec, seed, worst.index)[1] if worst is not None else None
    passed = sum(1 for r in results if not r.failed)
    summary = {}
    for key in SUMMED:
        values = np.array([r.metrics[key] for r in results if r.metrics.get(key) is not None], dtype=float)
        if values.size:
            summary[key] = {
                "median": float(np.median(values)),
                "p95": float(np.percentile(values, 95)),
                "worst": float(values.max()),
            }
    failures = {}
    for r in results:
        for k in r.failed:
            failures[k] = failures.get(k, 0) + 1
    block = {
        "trials": trials,
        "seed": seed,
        "passed": passed,
        "pass_rate": passed / trials if trials else None,
        "required_pass_rate": spec.required_pass_rate,
        "ranges": spec.ranges,
        "thresholds": spec.thresholds,
        "failures_by_metric": failures,
        "metrics": summary,
        "worst_trial": worst.index if worst is not None else None,
        "worst_failed": worst.failed if worst is not None else [],
    }
    return block, results, worst_sim
