"""From a task to an optimized trajectory: build the phase and formulation, solve, verify."""

from __future__ import annotations

from dataclasses import dataclass

from mjtraj.certify import Certification, certify
from mjtraj.errors import ModelError, TaskError
from mjtraj.formulation import FORMULATIONS, TrajectoryFormulation, Verification
from mjtraj.formulation.cycle import CycleFormulation
from mjtraj.model import Robot, load_robot
from mjtraj.phases import LinePath
from mjtraj.phases.double_support import DoubleSupport
from mjtraj.phases.protocol import FullPhase
from mjtraj.phases.single_support import SingleSupport
from mjtraj.phases.walk import Walk
from mjtraj.solver import SolverResult, SQPOptions, solve
from mjtraj.task import Task


def build_phase(task: Task, robot: Robot):
    """The phase a task describes (its constraints (5), reduced coordinates and dynamics)."""
    try:
        return _build_phase(task, robot)
    except TaskError as exc:  # the phase checks reachability: say which file
        raise TaskError(f"{task.file}: {exc}") from None


def floor_friction(task: Task, robot: Robot) -> float:
    """The floor's μ: the task's, or the model's numeric "friction" where the task gives none."""
    if task.contacts.mu != -1.0:
        return task.contacts.mu
    try:
        return float(robot.numeric("friction")[0])
    except ModelError:
        raise TaskError('contacts.mu: not given, and the model has no numeric "friction" to take it from') from None


def task_robot(task: Task) -> Robot:
    """The task's model in both engines; a model that does not load is the task file's error."""
    try:
        return load_robot(task.model)
    except ModelError as exc:
        raise TaskError(f"{task.file}: task.model: {exc}") from None


def _build_phase(task: Task, robot: Robot):
    if task.phase == "line_path":
        spec = task.path
        try:
            robot.frame_id(spec.site)
        except ModelError as exc:
            raise TaskError(f"path.site: {exc}") from None
        elbow = 1 if spec.elbow == "positive" else -1
        return LinePath(robot, spec.site, spec.x, spec.z_start, spec.z_end, elbow=elbow, epsilon=spec.epsilon)
    c = task.contacts
    robot = robot.derated(c.torque_margin, c.cop_margin)  # the planner's; validation uses robot.nominal
    spatial = task.phase.startswith("humanoid_")  # the task sections of a 3D robot's phases
    kind = "3D" if spatial else "planar"
    if robot.feet is None or robot.feet["l"].planar == spatial:
        raise TaskError(
            f"task.model: a {task.phase} phase needs the description of a {kind} robot (robots/NAME.toml: base, "
            f"feet, motors{', a planar root' if not spatial else ''}), not {task.model.name}"
        )
    mu = floor_friction(task, robot) * (1.0 - c.friction_margin)
    common = dict(mu=mu, f_min=c.f_min, epsilon=c.epsilon)
    phase = task.phase.removeprefix("humanoid_")
    if phase == "walk":
        return _walk(task, robot, mu)
    if phase == "double_support":
        feet = (task.feet.left, task.feet.right) if spatial else ((task.feet.left_x,), (task.feet.right_x,))
        return DoubleSupport(robot, dict(zip("lr", feet, strict=True)), task.pelvis.start, task.pelvis.end, **common)
    st, sw = task.stance, task.swing
    return SingleSupport(
        robot,
        {st.foot: st.ankle if spatial else (st.x,)},
        task.pelvis.start,
        task.pelvis.end,
        stance=st.foot,
        swing_start=sw.start if spatial else (sw.start_x,),
        step=sw.step,
        clearance=sw.clearance,
        profile=sw.profile,
        **common,
    )


def _walk(task: Task, robot: Robot, mu: float) -> Walk:
    """A walk's phases from its [walk] section."""
    c, w = task.contacts, task.walk
    return Walk(
        robot,
        mu=mu,
        f_min=c.f_min,
        epsilon=c.epsilon,
        step=w.step,
        speed=w.speed,
        steps=w.steps,
        periodic=w.periodic,
        clearance=w.clearance,
        height=w.height,
        double_support_fraction=w.double_support_fraction,
        double_support_fraction_bounds=w.double_support_fraction_bounds,
        double_support_phases=w.double_support_phases,
        single_support_phases=w.single_support_phases,
        start=task.pelvis.start if task.pelvis else None,
        end=task.pelvis.end if task.pelvis else None,
    )


def smoothing(task: Task, method: str, solver: str) -> float:
    """δ of (28)'s smoothed max, W: the task's, or by default 0 (the exact max) where the SQP runs in
    its feasible mode (the reduced formulation, walks included), whose QP models the max exactly,
    and 0.01 W for the solvers that need a smooth criterion (SLSQP; the SQP's infeasible-start mode
    on the full formulation)."""
    if task.criterion.smoothing is not None:
        return task.criterion.smoothing
    return 0.0 if (solver == "sqp" and method == "reduced") else 0.01


def build_formulation(
    task: Task,
    method: str | None = None,
    n_phases: int | None = None,
    robot: Robot | None = None,
    solver: str | None = None,
) -> TrajectoryFormulation:
    """The formulation a task describes, optionally with another method or number of phases, for
    the task's solver or another (which sets the default smoothing of (28))."""
    robot = robot or task_robot(task)
    phase = build_phase(task, robot)
    method = method or task.optimization.formulation
    delta = smoothing(task, method, solver or task.optimization.solver)
    if isinstance(phase, Walk):
        if method != "reduced" or n_phases is not None:
            raise TaskError("a walk is optimized with the reduced formulation, its N given per phase in [walk]")
        return CycleFormulation(phase, per_phase=task.discretization.samples_per_phase, smoothing=delta)
    if method not in FORMULATIONS:
        raise TaskError(f"formulation {method!r} is unknown; formulations: {', '.join(FORMULATIONS)}")
    if method == "full" and not (isinstance(phase, FullPhase) and phase.full):
        raise TaskError(f"the full formulation of a {task.phase} phase is not implemented yet; use reduced")
    disc = task.discretization
    return FORMULATIONS[method](
        phase,
        n_phases=n_phases or disc.phases,
        per_phase=disc.samples_per_phase,
        t_f0=disc.final_time_initial,
        t_f_bounds=disc.final_time_bounds,
        smoothing=delta,
    )


def _contact_failures(fm) -> int:
    """Samples where QP (14) was feasible but went unsolved, over a walk's segments too."""
    phases = [seg.phase for seg in fm.segments] if isinstance(fm, CycleFormulation) else [fm.phase]
    contacts = {id(ph.contact): ph.contact for ph in phases if ph.contact is not None}
    return sum(c.failures for c in contacts.values())


@dataclass(frozen=True)
class Optimization:
    """A solved formulation with its dense-grid verification (and certification, mjtraj.certify)."""

    formulation: TrajectoryFormulation | CycleFormulation
    result: SolverResult
    verification: Verification
    certification: Certification | None = None

    def summary(self) -> dict:
        """The ``optimization`` block of report.json (docs/validation.md)."""
        r, v, fm = self.result, self.verification, self.formulation
        out = {
            "status": r.status,
            "iterations": r.iterations,
            "evaluations": r.evaluations,
            "seconds": r.seconds,
            "energy": v.energy,
            "energy_smoothed": v.energy_smoothed,
            "smoothing": fm.smoothing,
            "final_time": fm.duration(r.x),
            "n_params": int(r.x.size),
            "constraint_violation": v.constraint_violation,
            "path_violation": v.path_violation,
            "out_of_domain_evaluations": r.out_of_domain,
            # samples where QP (14) was feasible but piqp solved it at no tolerance (0 expected)
            "contact_qp_failures": _contact_failures(fm),
            "solver": r.solver,
            "method": self.formulation.method,
            "phases": fm.n_phases,
        }
        if self.certification is not None:
            out["certification"] = self.certification.summary()
        if isinstance(fm, CycleFormulation):
            out["walk"] = fm.report(r.x, v)
        return out


def optimize(
    task: Task,
    method: str | None = None,
    n_phases: int | None = None,
    solver: str | None = None,
    robot: Robot | None = None,
    callback=None,
) -> Optimization:
    """Solve a task (or a variant of it), certify its constraints on the 10x denser grid where the
    task asks for it (the feasible SQP only: mjtraj.certify), and verify the result there."""
    solver = solver or task.optimization.solver
    formulation = build_formulation(task, method, n_phases, robot, solver)
    opt = task.optimization
    certification = None
    if solver == "sqp":
        options = SQPOptions(
            max_iterations=opt.max_iterations,
            tolerance=opt.tolerance,
            hessian=opt.hessian,
            workers=opt.workers,
            callback=callback,
        )
        result = solve(formulation, "sqp", options)
        if opt.certify:
            result, certification = certify(
                formulation, result, lambda last: solve(formulation, "sqp", options, x0=last.x, hessian=last.hessian)
            )
    else:
        if formulation.method == "reduced":
            formulation.strict = False  # SLSQP may step outside (23): evaluated clamped, counted
        result = solve(formulation, solver, max_iterations=opt.max_iterations, tolerance=opt.tolerance)
    return Optimization(formulation, result, formulation.verify(result.x), certification)
