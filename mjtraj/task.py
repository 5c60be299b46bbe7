"""Task files: TOML data parsed into frozen dataclasses checked by pydantic (`schema()`: the JSON
Schema of the same fields, for editors).

A task names a model, a phase and how to discretize and solve it. Paths are relative to the task
file. Every number is finite and inside its key's range, every vector has its length, no key is
unknown, the model is a regular file and the whole task fits in memory (memory_estimate), all
checked before anything is built. Every error names the file, the key and what is wrong, in one
line (TaskError).

    [task]            name, model, phase ("line_path" | "double_support" | "single_support"), description
    line_path:
      [path]          site, x (m), z_start (m), z_end (m), elbow ("positive" | "negative"), epsilon (m)
    double_support, single_support (a planar robot; the same phases as humanoid_*, mjtraj.phases):
      [contacts]      mu (default: the model's numeric "friction"), f_min (N), epsilon (m, of (23))
      [pelvis]        start, end: [x (m), z (m), pitch (rad)] of the root (the base's origin), at rest
    double_support:
      [feet]          left_x, right_x: ankle x of each flat foot (m)
    single_support:
      [stance]        foot ("l" | "r"), x: its ankle x (m)
      [swing]         start_x: swing ankle x at lift-off (m), step (m), clearance (m, obstacle (4)),
                      profile ("sin2" | "sin": the clearance bump, flat at lift-off and landing or not)
    walk (planar biped, fixed-contact phases chained across contact switches: mjtraj.phases.walk):
      [contacts]      as above
      [walk]          step (m), speed (m/s), steps (1: half cycle, mirrored; 2: full cycle), periodic,
                      clearance (m), height (m, initial guess), double_support_fraction (of a step's time,
                      initial guess) and its _bounds, double_support_phases, single_support_phases (N of
                      each), simulated_cycles (validated in MuJoCo)
      [pelvis]        start, end: rest states, only for a walk that is not periodic
    humanoid_walk (a 3D robot's walk: mjtraj.phases.walk): [contacts], [walk], [pelvis] (6D) as above
    humanoid_double_support (a 3D robot):
      [contacts]      as above
      [feet]          left, right: ankle [x, y] of each flat foot (m)
      [pelvis]        start, end: [x, y, z (m), roll, pitch, yaw (rad)], at rest
    humanoid_single_support:
      [contacts], [pelvis] as above
      [stance]        foot ("l" | "r"), ankle: [x, y] (m)
      [swing]         start: swing ankle [x, y] at lift-off (m), step (m, forward in x), clearance (m),
                      profile ("sin" | "sin2")
    [discretization]  phases, samples_per_phase, final_time_initial (s), final_time_bounds ([s, s])
    [criterion]       kind ("energy"), smoothing (W)
    [optimization]    formulation ("reduced" | "full"), solver ("sqp" | "slsqp"), max_iterations, tolerance,
                      hessian ("auto" | "colored" | "bfgs" | "partitioned"), certify, workers ("auto" | processes that
                      work for the SQP: a walk's segments side by side, a phase's Hessian gradients)
    [validation]      controller ("qp" | "pd"), timestep (s), mu (floor μ; -1: the planner's), hold (s),
                      and an upper bound for each metric of mjtraj.sim.validation (see ValidationSpec)
    [recording]       enabled (true | false), stride (log every stride-th simulated step)
"""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
import types
import typing
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass as checked

from mjtraj.errors import TaskError
from mjtraj.rundir import NAME_LIMIT, NAME_PATTERN, name_problem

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

# Every section is a frozen dataclass checked by pydantic when it is made (from a task file or in
# code): strict types (no "1" for 1, no true for 1), no NaN or ±inf, no unknown key, and each
# number inside a range wide enough for any walking robot and narrow enough that nothing
# overflows. The JSON Schema of task files (`mjtraj schema`) comes from the same fields.
_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
LENGTH_MAX = 100.0  # m, any position or distance in a task
TIME_MAX = 1e4  # s
PHASES_MAX = 200  # N of one phase


def _number(low=None, high=None, *, above=None, unit="", doc=""):
    """A float field's type: at least ``low`` (or above ``above``), at most ``high``; ``unit`` goes
    into error messages, ``doc`` into the schema."""
    return Annotated[float, Field(ge=low, gt=above, le=high, description=doc, json_schema_extra={"unit": unit})]


def _count(high: int, doc: str = "", low: int = 1):
    return Annotated[int, Field(ge=low, le=high, description=doc)]


Position = _number(-LENGTH_MAX, LENGTH_MAX, unit=" m")
Angle = _number(-2 * math.pi, 2 * math.pi, unit=" rad")
Distance = _number(above=0, high=LENGTH_MAX, unit=" m")
Clearance = _number(0, 10.0, unit=" m", doc="least height of the swing sole at mid-step, m (obstacle (4))")
Epsilon = _number(above=0, high=1.0, unit=" m", doc="margin of the existence condition (23), m")
Duration = _number(above=0, high=TIME_MAX, unit=" s")
Bound = _number(0, 1e9)
Text = Annotated[str, Field(max_length=500)]
Name = Annotated[str, Field(min_length=1, max_length=200)]
Pose3 = tuple[Position, Position, Angle]
Pose6 = tuple[Position, Position, Position, Angle, Angle, Angle]


@checked(frozen=True, config=_CONFIG)
class LinePathSpec:
    """The held point and its line, (26)-(27)."""

    site: Name
    x: Position  # m
    z_start: Position  # m
    z_end: Position  # m
    elbow: Literal["positive", "negative"] = "positive"  # sign of θ2 on the inverse geometric model's branch
    epsilon: Epsilon = 1e-3  # margin of (23), m


@checked(frozen=True, config=_CONFIG)
class ContactSpec:
    """Friction and unilaterality of the fixed feet (6); ε of the legs' existence (23)."""

    mu: _number(-1.0, 10.0, doc="Coulomb μ; -1: the model's numeric friction") = -1.0
    f_min: _number(0, 1e5, unit=" N", doc="least normal force at a sole point in contact, N") = 10.0
    epsilon: Epsilon = 1e-3  # m
    # robustness margins of the planner: a plan that passes only at nominal values will not survive
    # a slipperier floor or a heavier payload (Monte Carlo validation shows it)
    friction_margin: _number(0, 0.9, doc="plan within μ (1 - friction_margin); the floor keeps μ") = 0.0
    torque_margin: _number(0, 0.9, doc="plan within the envelope (25) of u_max (1 - torque_margin)") = 0.0
    cop_margin: _number(0, 0.1, unit=" m", doc="plan each foot's centre of pressure this far inside its sole, m") = 0.0


@checked(frozen=True, config=_CONFIG)
class PelvisSpec:
    start: Pose3  # x (m), z (m), pitch (rad) at t = 0, at rest
    end: Pose3


@checked(frozen=True, config=_CONFIG)
class FeetSpec:
    left_x: Position  # ankle x of the left foot, flat on the floor (m)
    right_x: Position


@checked(frozen=True, config=_CONFIG)
class HumanoidFeetSpec:
    left: tuple[Position, Position]  # ankle (x, y) of the left foot, flat on the floor, pointing +x (m)
    right: tuple[Position, Position]


@checked(frozen=True, config=_CONFIG)
class HumanoidPelvisSpec:
    start: Pose6  # x, y, z (m), roll, pitch, yaw (rad), at rest
    end: Pose6


@checked(frozen=True, config=_CONFIG)
class StanceSpec:
    foot: Literal["l", "r"]
    x: Position  # its ankle x (m)


@checked(frozen=True, config=_CONFIG)
class HumanoidStanceSpec:
    foot: Literal["l", "r"]
    ankle: tuple[Position, Position]  # its ankle (x, y), m


@checked(frozen=True, config=_CONFIG)
class HumanoidSwingSpec:
    start: tuple[Position, Position]  # swing ankle (x, y) at lift-off, m
    step: _number(above=0, high=LENGTH_MAX, unit=" m", doc="m, forward in x")
    clearance: Clearance = 0.04  # m, least height of the sole corners at mid-step (obstacle (4))
    profile: Literal["sin", "sin2"] = "sin"  # the clearance bump: sin (lifts at a slope) or sin2 (flat at the ends)


@checked(frozen=True, config=_CONFIG)
class SwingSpec:
    start_x: Position  # swing ankle x at lift-off (m)
    step: _number(-LENGTH_MAX, LENGTH_MAX, unit=" m", doc="m, forward; not 0")
    clearance: Clearance = 0.05  # m, least height of heel and toe at mid-step (obstacle (4))
    profile: Literal["sin", "sin2"] = "sin2"  # the clearance bump: sin2 (flat at the ends) or sin (lifts at a slope)


@checked(frozen=True, config=_CONFIG)
class WalkSpec:
    """A walking cycle of fixed-contact phases (mjtraj.phases.walk)."""

    step: Distance  # m, how far each foot lands ahead of the other
    speed: _number(above=0, high=20.0, unit=" m/s", doc="mean speed, m/s: a step lasts step / speed")
    steps: _count(2, "1: half cycle (DS, SS), its mirror image the next step; 2: full cycle") = 1
    periodic: bool = True  # the end state is the start state moved on by the stride
    clearance: Clearance = 0.05  # m, least height of the swing heel and toe at mid-step (obstacle (4))
    height: Distance = 0.6  # m, pelvis height of the initial guess
    double_support_fraction: _number(above=0, high=1.0, doc="of a step's time, initial guess") = 0.25
    double_support_fraction_bounds: tuple[_number(0, 1.0), _number(0, 1.0)] = (0.1, 0.5)
    double_support_phases: _count(100, "N of each double support") = 4
    single_support_phases: _count(100, "N of each single support") = 6
    simulated_cycles: _count(1000, "cycles (two steps each) tracked in MuJoCo") = 2


@checked(frozen=True, config=_CONFIG)
class Discretization:
    phases: _count(PHASES_MAX, "N, equal phases of the quintic spline (10)") = 10
    samples_per_phase: _count(100, "constraint and quadrature samples per phase") = 8
    final_time_initial: Duration = 1.0  # t_f of the quintic initial guess, s
    final_time_bounds: tuple[Duration, Duration] = (0.05, 20.0)  # s


@checked(frozen=True, config=_CONFIG)
class Criterion:
    kind: Literal["energy"] = "energy"  # (28)
    # None: 0 (the exact max) where the SQP runs in its feasible mode, 0.01 W elsewhere (optimize.smoothing)
    smoothing: _number(0, 1e4, unit=" W", doc="δ of the smoothed max of (28), W") | None = None


@checked(frozen=True, config=_CONFIG)
class OptimizationSpec:
    formulation: Literal[FORMULATIONS] = "reduced"
    solver: Literal[SOLVERS] = "sqp"
    max_iterations: _count(100_000) = 300
    tolerance: _number(above=0, high=1.0, doc="stationarity tolerance of the SQP") = 1e-9
    hessian: Literal["auto", "colored", "bfgs", "partitioned"] = "auto"  # "auto": colored where the problem offers it
    certify: bool = True  # re-solve with samples added until every constraint holds on the 10x grid (mjtraj.certify)
    # processes that work for the SQP (a walk's segments side by side, a phase's Hessian gradients
    # shared): "auto" as many as CPUs (mjtraj.formulation.workers), 1 this process alone; the same
    # numbers either way
    workers: Literal["auto"] | _count(256, "processes that work for the SQP") = "auto"


@checked(frozen=True, config=_CONFIG)
class ValidationSpec:
    """How the plan is checked in MuJoCo (docs: validation) and the bound each metric must stay under."""

    controller: Literal[CONTROLLERS] = "qp"  # "qp": whole-body inverse-dynamics QP; "pd": planned torques + joint PD
    timestep: _number(above=0, high=0.1, unit=" s", doc="simulation step, s") = 0.001
    mu: _number(-1.0, 10.0, doc="floor μ; -1: the planner's") = -1.0
    hold: _number(0, 3600.0, unit=" s", doc="s simulated after the plan's end") = 0.0
    contact_force_rms_error: Bound = 0.05  # of m g
    friction_usage_max_planned: Bound = 1.0
    friction_usage_max_simulated: Bound = 1.0
    foot_friction_usage_max_planned: Bound = 1.0  # on each foot's net force
    foot_friction_usage_max_simulated: Bound = 1.0
    cop_error_max: Bound = 0.03  # m
    slip_max: Bound = 0.002  # m
    unplanned_liftoff_time: Bound = 0.01  # s
    unplanned_contact_time: Bound = 0.02  # s
    energy_relative_error: Bound = 0.05
    tracking_rms: Bound = 0.01  # rad
    base_position_error_max: Bound = 0.01  # m
    base_orientation_error_max: Bound = 0.05  # rad
    torque_saturation_fraction: Bound = 0.01

    @property
    def thresholds(self) -> dict[str, float]:
        """Metric name → upper bound."""
        options = ("controller", "timestep", "mu", "hold")
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in options}


ROBUSTNESS_BOUNDS = (
    "slip_max",
    "unplanned_liftoff_time",
    "unplanned_contact_time",
    "base_position_error_max",
    "base_orientation_error_max",
    "torque_saturation_fraction",
)


@checked(frozen=True, config=_CONFIG)
class RobustnessSpec:
    """Monte Carlo validation (``mjtraj validate RUN --trials N``, mjtraj.sim.robustness): what each
    trial draws, and the bounds a trial must meet to pass. The nominal validation's other metrics
    (force, CoP and energy agreement) are reported per trial, not judged: a heavier robot on
    another floor is not expected to load its feet as planned, only to walk the plan without
    slipping, falling or losing a foot."""

    mass: _number(0, 0.5, doc="each body's mass and inertia scaled by 1 + U(-mass, mass)") = 0.05
    mu: _number(0, 0.9, doc="the floor's μ: the planner's × (1 + U(-mu, mu))") = 0.1
    floor_height: _number(0, 0.05, unit=" m", doc="the floor raised by U(-floor_height, floor_height), m") = 0.005
    delay: _number(0, 0.05, unit=" s", doc="the motors act U(0, delay) s late (whole steps)") = 0.002
    torque_noise: _number(0, 0.5, doc="Gaussian torque noise per step, std as a fraction of u_max") = 0.01
    encoder_noise: _number(0, 0.1, unit=" rad", doc="Gaussian noise on the joint angles the controller reads, std") = (
        5e-4
    )
    velocity_noise: _number(0, 10.0, unit=" rad/s", doc="Gaussian noise on the joint speeds it reads, std") = 0.02
    push: _number(0, 2.0, doc="a horizontal push on the base in single support, of m g, random direction") = 0.05
    push_duration: _number(0, 1.0, unit=" s", doc="s, from the middle of the first single support") = 0.1
    required_pass_rate: _number(0, 1.0, doc="share of trials that must pass (the exit code of mjtraj validate)") = 0.95
    slip_max: Bound = 0.005  # m
    unplanned_liftoff_time: Bound = 0.02  # s
    # a swing foot that lands a few ms early on a floor raised by some mm is what an open-loop
    # timing does, not a failure: reported, judged only if a bound is given
    unplanned_contact_time: Bound | None = None  # s
    base_position_error_max: Bound = 0.05  # m
    base_orientation_error_max: Bound = 0.1  # rad
    torque_saturation_fraction: Bound = 0.05

    @property
    def thresholds(self) -> dict[str, float]:
        """Metric name → the bound a trial must meet (the bounds given)."""
        return {name: getattr(self, name) for name in ROBUSTNESS_BOUNDS if getattr(self, name) is not None}

    @property
    def ranges(self) -> dict[str, float]:
        """What the trials draw: key → range (docstring of each field)."""
        skip = (*ROBUSTNESS_BOUNDS, "required_pass_rate")
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}


@checked(frozen=True, config=_CONFIG)
class RecordingSpec:
    """The Rerun recording of a run (recording.rrd)."""

    enabled: bool = True
    stride: _count(1_000_000, "log every stride-th simulated step (1: every step)") = 1


@checked(frozen=True, config=_CONFIG)
class TaskHead:
    """The [task] section."""

    name: Annotated[str, Field(max_length=NAME_LIMIT, pattern=f"^{NAME_PATTERN}$", description="run name")]
    model: Annotated[str, Field(min_length=1, max_length=4096, description="MJCF file, relative to the task file")]
    phase: Literal[PHASES]
    description: Text = ""  # one line, shown by mjtraj list


@dataclass(frozen=True)
class Task:
    name: str
    file: Path
    model: Path
    phase: str
    discretization: Discretization
    criterion: Criterion
    optimization: OptimizationSpec
    validation: ValidationSpec = ValidationSpec()
    recording: RecordingSpec = RecordingSpec()
    robustness: RobustnessSpec = RobustnessSpec()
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
COMMON_SECTIONS = {
    "discretization": Discretization,
    "criterion": Criterion,
    "optimization": OptimizationSpec,
    "validation": ValidationSpec,
    "recording": RecordingSpec,
    "robustness": RobustnessSpec,
}
# what a list of choices is called in an error message
_CHOICES = {"formulation": "formulations", "solver": "solvers", "controller": "controllers", "kind": "criteria"}
_WORDS = {2: "two", 3: "three", 6: "six"}


def _required(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.default is MISSING)


def _tuples(value: Any) -> Any:
    """TOML arrays as tuples (the sections' vectors are tuples)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _field_meta(cls, name: str) -> tuple[Any, str]:
    """A field's annotation and the unit its error messages carry."""
    info = cls.__pydantic_fields__.get(name)
    if info is None:
        return None, ""
    extra = info.json_schema_extra
    return info.annotation, extra.get("unit", "") if isinstance(extra, dict) else ""


def _message(cls, error: dict, where: str) -> str:
    """One pydantic error as mjtraj says it: ``where.key: what is wrong, got value``."""
    loc = [str(part) for part in error["loc"]]
    key = loc[0] if loc else ""
    name = f"{where}.{key}" + "".join(f"[{i}]" for i in loc[1:])
    kind, ctx, value = error["type"], error.get("ctx") or {}, error.get("input")
    annotation, unit = _field_meta(cls, key)
    arms = [a for a in typing.get_args(annotation) if a is not type(None)] if _is_union(annotation) else []
    if len(arms) > 1 and len(loc) == 2:  # a value no arm of a union takes (workers: "auto" or a count)
        return f"{where}.{key}: must be {' or '.join(_arm_words(a) for a in arms)}, got {_shown(value)}"
    size = len(typing.get_args(annotation)) if typing.get_origin(annotation) is tuple else 0
    if size and (kind in ("tuple_type", "too_short", "too_long") or (kind == "missing" and len(loc) == 2)):
        got = f", got {_shown(value)}" if kind != "missing" else ""
        return f"{where}.{key}: must be a list of {_WORDS.get(size, size)} numbers{got}"
    if kind == "missing":
        return f"{name}: missing"
    if kind == "finite_number":
        return f"{name}: must be a finite number, got {_shown(value)}"
    if kind in ("float_type", "float_parsing"):
        return f"{name}: must be a number, got {_shown(value)}"
    if kind in ("int_type", "int_from_float", "int_parsing"):
        return f"{name}: must be an integer, got {_shown(value)}"
    if kind == "bool_type":
        return f"{name}: must be true or false, got {_shown(value)}"
    if kind == "string_type":
        return f"{name}: must be a string, got {_shown(value)}"
    if kind == "literal_error":
        choices = ", ".join(str(c) for c in typing.get_args(annotation))
        return f"{name}: {value!r} is not a choice; {_CHOICES.get(key, 'choices')}: {choices}"
    if kind == "greater_than":
        above = "positive" if ctx["gt"] == 0 else f"above {ctx['gt']:g}{unit}"
        return f"{name}: must be {above}, got {_shown(value)}"
    if kind == "greater_than_equal":
        low = ctx["ge"]
        if isinstance(value, int) and not isinstance(value, float):
            return f"{name}: must be at least {low:g}, got {value}"
        return f"{name}: must be ≥ {low:g}{unit}, got {_shown(value)}"
    if kind == "less_than_equal":
        return f"{name}: must be at most {ctx['le']:g}{unit}, got {_shown(value)}"
    if kind == "string_too_long":
        return f"{name}: at most {ctx['max_length']} characters, got {len(value)}"
    if kind == "string_too_short":
        return f"{name}: must not be empty"
    return f"{name}: {error['msg']}, got {_shown(value)}"


def _is_union(annotation) -> bool:
    return typing.get_origin(annotation) in (typing.Union, types.UnionType)


def _arm_words(arm) -> str:
    """One arm of a union as an error message says it: "auto", an integer from 1 to 256."""
    if typing.get_origin(arm) is Literal:
        return " or ".join(f'"{c}"' if isinstance(c, str) else str(c) for c in typing.get_args(arm))
    base, *meta = typing.get_args(arm) if typing.get_origin(arm) is Annotated else (arm,)
    items = [item for m in meta for item in getattr(m, "metadata", [m])]
    low = next((item.ge for item in items if hasattr(item, "ge")), None)
    high = next((item.le for item in items if hasattr(item, "le")), None)
    word = "an integer" if base is int else "a number"
    return word if low is None or high is None else f"{word} from {low:g} to {high:g}"


def _shown(value: Any) -> str:
    text = repr(list(value) if isinstance(value, tuple) else value)
    return text if len(text) <= 60 else text[:57] + "..."


def _section(cls, table: Any, where: str):
    """A section made from its TOML table; TaskError naming the key if it is not one."""
    if not isinstance(table, dict):
        raise TaskError(f"{where}: must be a table")
    names = [f.name for f in fields(cls)]
    for key in table:  # unknown keys first: a misspelt key is the likeliest mistake
        if key not in names:
            raise TaskError(f"{where}.{key}: unknown key; keys of [{where.split(': ')[-1]}]: {', '.join(names)}")
    try:
        return cls(**{k: _tuples(v) for k, v in table.items()})
    except pydantic.ValidationError as exc:
        raise TaskError(_message(cls, exc.errors()[0], where)) from None


def read_text(path: Path, what: str) -> str:
    """A file's text, UTF-8; TaskError in one line naming the file when it is not a regular,
    readable UTF-8 file (a directory, fifo or device is said to be one, not "missing")."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise TaskError(f"{what} {path} does not exist") from None
    except OSError as exc:
        raise TaskError(f"{what} {path}: {exc.strerror}") from None
    if stat.S_ISDIR(mode):
        raise TaskError(f"{what} {path} is a directory, not a file")
    if not stat.S_ISREG(mode):
        raise TaskError(f"{what} {path} is not a regular file (a fifo, socket or device)")
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TaskError(f"{what} {path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise TaskError(f"{what} {path}: cannot be read: {exc.strerror}") from None


def regular_file(path: Path, where: str) -> Path:
    """``path`` if it is a regular file; TaskError naming ``where`` if not."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise TaskError(f"{where}: file {path} does not exist") from None
    except OSError as exc:
        raise TaskError(f"{where}: file {path}: {exc.strerror}") from None
    if not stat.S_ISREG(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "not a regular file"
        raise TaskError(f"{where}: {path} is {kind}")
    return path


MEMORY_LIMIT = 8 * 2**30  # bytes a task may ask for (the machine this runs on has 24 GiB)


def memory_estimate(task: Task) -> dict[str, float]:
    """Bytes the largest arrays of a run take, from the task alone (before anything is built):
    the optimizer's dense constraint Jacobian and Hessian, and the simulation's per-step arrays.
    Generous per-sample sizes (up to 40 coordinates a knot, 200 constraint rows a sample)."""
    d, w = task.discretization, task.walk
    if w is not None:
        segments = w.steps * 2
        phases = w.steps * (w.double_support_phases + w.single_support_phases)
        duration = w.simulated_cycles * 2 * w.step / w.speed
    else:
        segments, phases, duration = 1, d.phases, d.final_time_bounds[1]
    params = (phases + segments) * 3 * 40
    samples = phases * d.samples_per_phase * 10  # the dense verification grid is 10x the optimizer's
    steps = (duration + task.validation.hold) / task.validation.timestep
    return {
        "optimizer": 8.0 * (samples * 200 * params + 3 * params**2),
        "simulation": 8.0 * steps * 400,
    }


def _check_size(task: Task, path: Path) -> None:
    need = memory_estimate(task)
    if sum(need.values()) > MEMORY_LIMIT:
        part = max(need, key=need.get)
        keys = (
            "validation.timestep, validation.hold, walk.simulated_cycles"
            if part == "simulation"
            else "discretization.phases, discretization.samples_per_phase, walk.*_phases"
        )
        raise TaskError(
            f"{path}: the task needs about {sum(need.values()) / 2**30:.3g} GiB ({part} arrays), more than the "
            f"{MEMORY_LIMIT / 2**30:g} GiB limit: make it smaller ({keys})"
        )


def load_task(path: str | Path) -> Task:
    """Read and check a task file; raises TaskError naming the key and the problem."""
    path = Path(path)
    return task_from_text(read_text(path, "task file"), path)


def task_toml(data: dict) -> str:
    """TOML text of nested dicts of numbers, strings, booleans and lists (what a task holds)."""

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(float(v)) if isinstance(v, float) else str(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(str(k))} = {value(x)}" for k, x in v.items()) + " }"
        raise TypeError(f"{v!r} ({type(v).__name__}) is not a task value")

    lines = []
    for section, table in data.items():
        if not isinstance(table, dict):
            raise TypeError(f"section {section!r} must be a dict of keys, got {type(table).__name__}")
        lines.append(f"[{section}]")
        lines += [f"{json.dumps(str(k))} = {value(v)}" for k, v in table.items()]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # what was written reads back
    return text


def task_from_text(text: str, path: Path) -> Task:
    """A task from the TOML text of a task file; ``path`` names it in messages, and relative paths
    in it are relative to its folder."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: not valid TOML: {exc}") from None
    head = data.get("task")
    if not isinstance(head, dict):
        raise TaskError(f"{path}: [task]: missing (name, model, phase)")
    for key in ("name", "model", "phase"):
        if key in head and not isinstance(head[key], str):
            raise TaskError(f"{path}: task.{key}: must be a string, got {_shown(head[key])}")
    if isinstance(head.get("name"), str) and name_problem(head["name"]):
        raise TaskError(f"{path}: task.name: {name_problem(head['name'])}")
    if isinstance(head.get("phase"), str) and head["phase"] not in PHASES:
        raise TaskError(f"{path}: task.phase: unknown phase {head['phase']!r}; phases: {', '.join(PHASES)}")
    head = _section(TaskHead, head, f"{path}: task")
    phase = head.phase
    sections = PHASE_SECTIONS[phase]
    allowed = {"task", *COMMON_SECTIONS, *sections}
    for key in data:
        if key not in allowed:
            raise TaskError(
                f"{path}: [{key}]: unknown section for phase {phase}; sections: {', '.join(sorted(allowed))}"
            )
    model = regular_file(Path(os.path.abspath(path.parent / head.model)), f"{path}: task.model")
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
    common = {name: _section(cls, data.get(name, {}), f"{path}: {name}") for name, cls in COMMON_SECTIONS.items()}
    disc = common["discretization"]
    lo, hi = disc.final_time_bounds
    if not 0 < lo < hi:
        raise TaskError(f"{path}: discretization.final_time_bounds: need 0 < low < high, got [{lo}, {hi}]")
    if not lo <= disc.final_time_initial <= hi:
        raise TaskError(
            f"{path}: discretization.final_time_initial: {disc.final_time_initial} s is outside the bounds [{lo}, {hi}]"
        )
    val = common["validation"]
    if val.mu != -1.0 and val.mu <= 0:
        raise TaskError(f"{path}: validation.mu: must be positive (or -1 for the planner's), got {val.mu}")
    task = Task(
        head.name,
        path,
        model,
        phase,
        disc,
        common["criterion"],
        common["optimization"],
        val,
        common["recording"],
        common["robustness"],
        head.description,
        **specs,
    )
    _check_size(task, path)
    return task


def schema() -> dict:
    """The JSON Schema of task files (draft 2020-12), for editors that validate and complete TOML
    (taplo, Even Better TOML): every section and key with its type, range, default and meaning;
    which sections each phase takes. Cross-key rules (reachability, bounds that depend on each
    other) are mjtraj's own checks: `mjtraj check`."""
    defs: dict[str, Any] = {}

    def ref(cls) -> dict:
        adapter = pydantic.TypeAdapter(cls)
        out = adapter.json_schema(ref_template="#/$defs/{model}")
        defs.update(out.pop("$defs", {}))
        defs[cls.__name__] = out
        return {"$ref": f"#/$defs/{cls.__name__}"}

    properties = {"task": ref(TaskHead)} | {name: ref(cls) for name, cls in COMMON_SECTIONS.items()}
    rules = []
    for phase, sections in PHASE_SECTIONS.items():
        own = {name: ref(cls) for name, cls in sections.items()}
        required = [n for n, cls in sections.items() if _required(cls) and not (n == "pelvis" and "walk" in sections)]
        rules.append(
            {
                "if": {"properties": {"task": {"properties": {"phase": {"const": phase}}}}},
                "then": {
                    "properties": properties | own,
                    "required": ["task", *required],
                    "additionalProperties": False,
                },
            }
        )
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "mjtraj task file",
        "description": "A fixed-contact phase or a walk to optimize and validate in MuJoCo (mjtraj run TASK.toml).",
        "type": "object",
        "required": ["task"],
        "properties": {"task": properties["task"]},
        "allOf": rules,
        "$defs": defs,
    }


def schema_json() -> str:
    return json.dumps(schema(), indent=2, ensure_ascii=False) + "\n"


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
    """What the sections' types cannot say (reachability is the phase's own check)."""
    contacts = specs.get("contacts")
    if contacts is not None and contacts.mu != -1.0 and contacts.mu <= 0:
        raise TaskError(f"{path}: contacts.mu: must be positive (or -1 for the model's), got {contacts.mu}")
    swing = specs.get("swing")
    if swing is not None and swing.step == 0:
        raise TaskError(f"{path}: swing.step: must not be 0 (a step goes somewhere)")
