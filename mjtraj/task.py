"""Task files: TOML data parsed into frozen dataclasses; unknown keys and wrong types rejected.

A task names a model, a phase and how to discretize and solve it. Paths are relative to the task
file. Every error names the file, the key and what is wrong, in one line (TaskError).

    [task]            name, model, phase ("line_path" | "double_support" | "single_support"), description
    line_path:
      [path]          site, x (m), z_start (m), z_end (m), elbow ("positive" | "negative"), epsilon (m)
    double_support, single_support (planar biped):
      [contacts]      mu (default: the model's numeric "friction"), f_min (N), epsilon (m, of (23))
      [pelvis]        start, end: [x (m), z (m), pitch (rad)] of the hip axis, at rest
    double_support:
      [feet]          left_x, right_x: ankle x of each flat foot (m)
    single_support:
      [stance]        foot ("l" | "r"), x: its ankle x (m)
      [swing]         start_x: swing ankle x at lift-off (m), step (m), clearance (m, obstacle (4))
    walk (planar biped, fixed-contact phases chained across contact switches: mjtraj.phases.walk):
      [contacts]      as above
      [walk]          step (m), speed (m/s), steps (1: half cycle, mirrored; 2: full cycle), periodic,
                      clearance (m), height (m, initial guess), double_support_fraction (of a step's time,
                      initial guess) and its _bounds, double_support_phases, single_support_phases (N of
                      each), simulated_cycles (validated in MuJoCo)
      [pelvis]        start, end: rest states, only for a walk that is not periodic
    humanoid_walk (the humanoid's walk: mjtraj.phases.humanoid_walk): [contacts], [walk], [pelvis] (6D) as above
    humanoid_double_support (the 3D humanoid):
      [contacts]      as above
      [feet]          left, right: ankle [x, y] of each flat foot (m)
      [pelvis]        start, end: [x, y, z (m), roll, pitch, yaw (rad)], at rest
    humanoid_single_support:
      [contacts], [pelvis] as above
      [stance]        foot ("l" | "r"), ankle: [x, y] (m)
      [swing]         start: swing ankle [x, y] at lift-off (m), step (m, forward in x), clearance (m)
    [discretization]  phases, samples_per_phase, final_time_initial (s), final_time_bounds ([s, s])
    [criterion]       kind ("energy"), smoothing (W)
    [optimization]    formulation ("reduced" | "full"), solver ("sqp" | "slsqp"), max_iterations, tolerance,
                      hessian ("auto" | "colored" | "bfgs")
    [validation]      controller ("qp" | "pd"), timestep (s), mu (floor μ; -1: the planner's), hold (s),
                      and an upper bound for each metric of mjtraj.sim.validation (see ValidationSpec)
    [recording]       enabled (true | false), stride (log every stride-th simulated step)
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from mjtraj.errors import TaskError
from mjtraj.rundir import name_problem

PHASES = (
    "line_path",
    "double_support",
    "single_support",
    "walk",
    "humanoid_double_support",
    "humanoid_single_support",
    "humanoid_walk",
)
FORMULATIONS = ("reduced", "full")
SOLVERS = ("sqp", "slsqp")
CONTROLLERS = ("qp", "pd")


@dataclass(frozen=True)
class LinePathSpec:
    """The held point and its line, (26)-(27)."""

    site: str
    x: float  # m
    z_start: float  # m
    z_end: float  # m
    elbow: str = "positive"  # sign of θ2 on the inverse geometric model's branch
    epsilon: float = 1e-3  # margin of (23), m


@dataclass(frozen=True)
class ContactSpec:
    """Friction and unilaterality of the fixed feet (6); ε of the legs' existence (23)."""

    mu: float = -1.0  # Coulomb μ; -1: the model's numeric "friction"
    f_min: float = 10.0  # N, least normal force at a heel or toe in contact
    epsilon: float = 1e-3  # m


@dataclass(frozen=True)
class PelvisSpec:
    start: tuple[float, float, float]  # x (m), z (m), pitch (rad) at t = 0, at rest
    end: tuple[float, float, float]


@dataclass(frozen=True)
class FeetSpec:
    left_x: float  # ankle x of the left foot, flat on the floor (m)
    right_x: float


@dataclass(frozen=True)
class HumanoidFeetSpec:
    left: tuple[float, float]  # ankle (x, y) of the left foot, flat on the floor, pointing +x (m)
    right: tuple[float, float]


@dataclass(frozen=True)
class HumanoidPelvisSpec:
    start: tuple[float, float, float, float, float, float]  # x, y, z (m), roll, pitch, yaw (rad), at rest
    end: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class StanceSpec:
    foot: str  # "l" or "r"
    x: float  # its ankle x (m)


@dataclass(frozen=True)
class HumanoidStanceSpec:
    foot: str  # "l" or "r"
    ankle: tuple[float, float]  # its ankle (x, y), m


@dataclass(frozen=True)
class HumanoidSwingSpec:
    start: tuple[float, float]  # swing ankle (x, y) at lift-off, m
    step: float  # m, forward in x
    clearance: float = 0.04  # m, least height of the sole corners at mid-step (obstacle (4))


@dataclass(frozen=True)
class SwingSpec:
    start_x: float  # swing ankle x at lift-off (m)
    step: float  # m, forward
    clearance: float = 0.05  # m, least height of heel and toe at mid-step (obstacle (4))


@dataclass(frozen=True)
class WalkSpec:
    """A walking cycle of fixed-contact phases (mjtraj.phases.walk)."""

    step: float  # m, how far each foot lands ahead of the other
    speed: float  # m/s, mean: a step lasts step / speed
    steps: int = 1  # 1: half cycle (DS, SS), its mirror image the next step; 2: full cycle
    periodic: bool = True  # the end state is the start state moved on by the stride
    clearance: float = 0.05  # m, least height of the swing heel and toe at mid-step (obstacle (4))
    height: float = 0.6  # m, pelvis height of the initial guess
    double_support_fraction: float = 0.25  # of a step's time, initial guess
    double_support_fraction_bounds: tuple[float, float] = (0.1, 0.5)
    double_support_phases: int = 4  # N of each double support
    single_support_phases: int = 6  # N of each single support
    simulated_cycles: int = 2  # cycles (two steps each) tracked in MuJoCo


@dataclass(frozen=True)
class Discretization:
    phases: int = 10  # N
    samples_per_phase: int = 8  # constraint and quadrature samples per phase
    final_time_initial: float = 1.0  # t_f of the quintic initial guess, s
    final_time_bounds: tuple[float, float] = (0.05, 20.0)  # s


@dataclass(frozen=True)
class Criterion:
    kind: str = "energy"  # (28)
    smoothing: float = 0.01  # δ of the smoothed max, W


@dataclass(frozen=True)
class Optimization:
    formulation: str = "reduced"
    solver: str = "sqp"
    max_iterations: int = 300
    tolerance: float = 1e-9
    hessian: str = "auto"  # "colored", "bfgs" or "auto" (colored where the problem has knot colors)


@dataclass(frozen=True)
class ValidationSpec:
    """How the plan is checked in MuJoCo (DESIGN §6) and the bound each metric must stay under."""

    controller: str = "qp"  # "qp": whole-body inverse-dynamics QP; "pd": planned torques + joint PD
    timestep: float = 0.001  # s
    mu: float = -1.0  # floor μ; -1: the planner's (another value tests the plan on another floor)
    hold: float = 0.0  # s simulated after the plan's end, at its final reference
    contact_force_rms_error: float = 0.05  # of m g
    friction_usage_max_planned: float = 1.0
    friction_usage_max_simulated: float = 1.0
    cop_error_max: float = 0.03  # m
    slip_max: float = 0.002  # m
    unplanned_liftoff_time: float = 0.01  # s
    unplanned_contact_time: float = 0.02  # s
    energy_relative_error: float = 0.05
    tracking_rms: float = 0.01  # rad
    base_position_error_max: float = 0.01  # m
    base_orientation_error_max: float = 0.05  # rad
    torque_saturation_fraction: float = 0.01

    @property
    def thresholds(self) -> dict[str, float]:
        """Metric name → upper bound."""
        options = ("controller", "timestep", "mu", "hold")
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in options}


@dataclass(frozen=True)
class RecordingSpec:
    """The Rerun recording of a run (recording.rrd)."""

    enabled: bool = True
    stride: int = 1  # log every stride-th simulated step (1: every step)


@dataclass(frozen=True)
class Task:
    name: str
    file: Path
    model: Path
    phase: str
    discretization: Discretization
    criterion: Criterion
    optimization: Optimization
    validation: ValidationSpec = ValidationSpec()
    recording: RecordingSpec = RecordingSpec()
    description: str = ""  # one line, shown by mjtraj list
    path: LinePathSpec | None = None
    contacts: ContactSpec | None = None
    pelvis: PelvisSpec | HumanoidPelvisSpec | None = None
    feet: FeetSpec | HumanoidFeetSpec | None = None
    stance: StanceSpec | HumanoidStanceSpec | None = None
    swing: SwingSpec | HumanoidSwingSpec | None = None
    walk: WalkSpec | None = None

    @property
    def phases_label(self) -> str:
        """N as a user reads it: one number, or one per kind of phase of a walk."""
        if self.walk is not None:
            w = self.walk
            return f"N = {w.double_support_phases} per double support, {w.single_support_phases} per single support"
        return f"N = {self.discretization.phases}"


# the sections each phase reads (besides task, discretization, criterion, optimization)
PHASE_SECTIONS = {
    "line_path": {"path": LinePathSpec},
    "double_support": {"contacts": ContactSpec, "pelvis": PelvisSpec, "feet": FeetSpec},
    "single_support": {"contacts": ContactSpec, "pelvis": PelvisSpec, "stance": StanceSpec, "swing": SwingSpec},
    "walk": {"contacts": ContactSpec, "walk": WalkSpec, "pelvis": PelvisSpec},
    "humanoid_walk": {"contacts": ContactSpec, "walk": WalkSpec, "pelvis": HumanoidPelvisSpec},
    "humanoid_double_support": {"contacts": ContactSpec, "pelvis": HumanoidPelvisSpec, "feet": HumanoidFeetSpec},
    "humanoid_single_support": {
        "contacts": ContactSpec,
        "pelvis": HumanoidPelvisSpec,
        "stance": HumanoidStanceSpec,
        "swing": HumanoidSwingSpec,
    },
}


def _type_name(t) -> str:
    return {
        int: "an integer",
        float: "a number",
        str: "a string",
        bool: "true or false",
        tuple: "a list of two numbers",
        "tuple3": "a list of three numbers",
        "tuple6": "a list of six numbers",
    }.get(t, str(t))


def _check(value: Any, kind: type, where: str):
    if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind is str and isinstance(value, str):
        return value
    if kind is bool and isinstance(value, bool):
        return value
    size = {tuple: 2, "tuple3": 3, "tuple6": 6}.get(kind)
    numbers = isinstance(value, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if size and numbers and len(value) == size:
        return tuple(float(v) for v in value)
    raise TaskError(f"{where}: must be {_type_name(kind)}, got {value!r}")


_KINDS = {
    "float": float,
    "int": int,
    "str": str,
    "bool": bool,
    "tuple[float, float]": tuple,
    "tuple[float, float, float]": "tuple3",
    "tuple[float, float, float, float, float, float]": "tuple6",
}


def _required(cls) -> tuple[str, ...]:
    from dataclasses import MISSING

    return tuple(f.name for f in fields(cls) if f.default is MISSING)


def _section(cls, table: Any, where: str, required: tuple[str, ...] | None = None):
    required = _required(cls) if required is None else required
    if not isinstance(table, dict):
        raise TaskError(f"{where}: must be a table")
    names = [f.name for f in fields(cls)]
    for key in table:
        if key not in names:
            raise TaskError(f"{where}.{key}: unknown key; keys of [{where.split(': ')[-1]}]: {', '.join(names)}")
    for key in required:
        if key not in table:
            raise TaskError(f"{where}.{key}: missing")
    values = {}
    for f in fields(cls):
        if f.name in table:
            values[f.name] = _check(table[f.name], _KINDS[f.type], f"{where}.{f.name}")
    return cls(**values)


def _positive(value: float, where: str) -> None:
    if not value > 0:
        raise TaskError(f"{where}: must be positive, got {value}")


def load_task(path: str | Path) -> Task:
    """Read and check a task file; raises TaskError naming the key and the problem."""
    path = Path(path)
    if not path.is_file():
        raise TaskError(f"task file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from None
    head = data.get("task")
    if not isinstance(head, dict):
        raise TaskError(f"{path}: [task]: missing (name, model, phase)")
    for key in head:
        if key not in ("name", "model", "phase", "description"):
            raise TaskError(f"{path}: task.{key}: unknown key; keys of [task]: name, model, phase, description")
    description = _check(head.get("description", ""), str, f"{path}: task.description")
    for key in ("name", "model", "phase"):
        if key not in head:
            raise TaskError(f"{path}: task.{key}: missing")
        _check(head[key], str, f"{path}: task.{key}")
    problem = name_problem(head["name"])
    if problem:
        raise TaskError(f"{path}: task.name: {problem}")
    phase = head["phase"]
    if phase not in PHASES:
        raise TaskError(f"{path}: task.phase: unknown phase {phase!r}; phases: {', '.join(PHASES)}")
    sections = PHASE_SECTIONS[phase]
    allowed = {"task", "discretization", "criterion", "optimization", "validation", "recording", *sections}
    for key in data:
        if key not in allowed:
            raise TaskError(
                f"{path}: [{key}]: unknown section for phase {phase}; sections: {', '.join(sorted(allowed))}"
            )
    model = (path.parent / head["model"]).resolve()
    if not model.is_file():
        raise TaskError(f"{path}: task.model: file {model} does not exist")
    specs = {}
    for name, cls in sections.items():
        if phase in ("walk", "humanoid_walk") and name == "pelvis":
            continue  # rest states of a walk that is not periodic: read with [walk] below
        if name not in data and _required(cls):
            raise TaskError(f"{path}: [{name}]: missing (a {phase} phase needs {', '.join(_required(cls))})")
        specs[name] = _section(cls, data.get(name, {}), f"{path}: {name}")
    if phase in ("walk", "humanoid_walk"):
        pelvis = PelvisSpec if phase == "walk" else HumanoidPelvisSpec
        specs["pelvis"] = _walk_pelvis(specs["walk"], data.get("pelvis"), path, pelvis)
        for key in ("phases", "final_time_initial", "final_time_bounds"):
            if key in data.get("discretization", {}):
                raise TaskError(
                    f"{path}: discretization.{key}: a walk takes its phases from walk.double_support_phases and "
                    "walk.single_support_phases, and its durations from walk.step / walk.speed"
                )
    _check_specs(specs, path)
    disc = _section(Discretization, data.get("discretization", {}), f"{path}: discretization")
    if disc.phases < 1:
        raise TaskError(f"{path}: discretization.phases: must be at least 1, got {disc.phases}")
    if disc.samples_per_phase < 1:
        raise TaskError(f"{path}: discretization.samples_per_phase: must be at least 1, got {disc.samples_per_phase}")
    lo, hi = disc.final_time_bounds
    if not 0 < lo < hi:
        raise TaskError(f"{path}: discretization.final_time_bounds: need 0 < low < high, got [{lo}, {hi}]")
    if not lo <= disc.final_time_initial <= hi:
        raise TaskError(
            f"{path}: discretization.final_time_initial: {disc.final_time_initial} s is outside the bounds [{lo}, {hi}]"
        )
    crit = _section(Criterion, data.get("criterion", {}), f"{path}: criterion")
    if crit.kind != "energy":
        raise TaskError(f"{path}: criterion.kind: unknown criterion {crit.kind!r}; criteria: energy")
    if crit.smoothing < 0:
        raise TaskError(f"{path}: criterion.smoothing: must be ≥ 0, got {crit.smoothing}")
    opt = _section(Optimization, data.get("optimization", {}), f"{path}: optimization")
    if opt.formulation not in FORMULATIONS:
        raise TaskError(
            f"{path}: optimization.formulation: {opt.formulation!r}; formulations: {', '.join(FORMULATIONS)}"
        )
    if opt.solver not in SOLVERS:
        raise TaskError(f"{path}: optimization.solver: {opt.solver!r}; solvers: {', '.join(SOLVERS)}")
    if opt.hessian not in ("auto", "colored", "bfgs"):
        raise TaskError(f"{path}: optimization.hessian: {opt.hessian!r}; choices: auto, colored, bfgs")
    if opt.max_iterations < 1:
        raise TaskError(f"{path}: optimization.max_iterations: must be at least 1, got {opt.max_iterations}")
    _positive(opt.tolerance, f"{path}: optimization.tolerance")
    val = _section(ValidationSpec, data.get("validation", {}), f"{path}: validation")
    if val.controller not in CONTROLLERS:
        raise TaskError(f"{path}: validation.controller: {val.controller!r}; controllers: {', '.join(CONTROLLERS)}")
    _positive(val.timestep, f"{path}: validation.timestep")
    if val.mu != -1.0 and val.mu <= 0:
        raise TaskError(f"{path}: validation.mu: must be positive (or -1 for the planner's), got {val.mu}")
    if val.hold < 0:
        raise TaskError(f"{path}: validation.hold: must be ≥ 0 s, got {val.hold}")
    for name, bound in val.thresholds.items():
        if bound < 0:
            raise TaskError(f"{path}: validation.{name}: a bound must be ≥ 0, got {bound}")
    rec = _section(RecordingSpec, data.get("recording", {}), f"{path}: recording")
    if rec.stride < 1:
        raise TaskError(f"{path}: recording.stride: must be at least 1, got {rec.stride}")
    return Task(head["name"], path, model, phase, disc, crit, opt, val, rec, description, **specs)


def _walk_pelvis(walk: WalkSpec, table, path: Path, cls) -> PelvisSpec | HumanoidPelvisSpec | None:
    """A periodic walk has no rest states; one that is not needs them."""
    if walk.periodic:
        if table is not None:
            raise TaskError(f"{path}: [pelvis]: a periodic walk has no rest states (set walk.periodic = false)")
        return None
    if table is None:
        raise TaskError(f"{path}: [pelvis]: missing (a walk with periodic = false starts and ends at rest)")
    return _section(cls, table, f"{path}: pelvis")


def _check_specs(specs: dict, path: Path) -> None:
    """Ranges of the phase sections' values (reachability is the phase's own check)."""
    spec = specs.get("path")
    if spec is not None:
        if spec.elbow not in ("positive", "negative"):
            raise TaskError(f'{path}: path.elbow: must be "positive" or "negative", got {spec.elbow!r}')
        _positive(spec.epsilon, f"{path}: path.epsilon")
    contacts = specs.get("contacts")
    if contacts is not None:
        if contacts.mu != -1.0 and contacts.mu <= 0:
            raise TaskError(f"{path}: contacts.mu: must be positive, got {contacts.mu}")
        if contacts.f_min < 0:
            raise TaskError(f"{path}: contacts.f_min: must be ≥ 0 N, got {contacts.f_min}")
        _positive(contacts.epsilon, f"{path}: contacts.epsilon")
    stance = specs.get("stance")
    if stance is not None and stance.foot not in ("l", "r"):
        raise TaskError(f'{path}: stance.foot: must be "l" or "r", got {stance.foot!r}')
    walk = specs.get("walk")
    if walk is not None:
        _positive(walk.step, f"{path}: walk.step")
        _positive(walk.speed, f"{path}: walk.speed")
        _positive(walk.height, f"{path}: walk.height")
        if walk.clearance < 0:
            raise TaskError(f"{path}: walk.clearance: must be ≥ 0 m, got {walk.clearance}")
        for key in ("double_support_phases", "single_support_phases", "simulated_cycles"):
            if getattr(walk, key) < 1:
                raise TaskError(f"{path}: walk.{key}: must be at least 1, got {getattr(walk, key)}")
    swing = specs.get("swing")
    if swing is not None:
        if swing.clearance < 0:
            raise TaskError(f"{path}: swing.clearance: must be ≥ 0 m, got {swing.clearance}")
        if swing.step == 0:
            raise TaskError(f"{path}: swing.step: must not be 0 (a step goes somewhere)")
        if isinstance(swing, HumanoidSwingSpec) and swing.step < 0:
            raise TaskError(f"{path}: swing.step: the humanoid steps forward (positive x), got {swing.step}")
