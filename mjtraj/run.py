"""One run of a task: optimize, verify, validate in MuJoCo, and write the run directory.

RUN_DIR holds ``task.toml`` (the task with every default filled in), ``trajectory.npz`` (the
plan sampled on the 10x verification grid), ``simulation.npz`` (what MuJoCo did with it),
``report.json`` (docs/validation.md: ``optimization`` and ``validation`` blocks), ``report.md``,
``recording.rrd`` (Rerun: mjtraj.recording) and ``solver.log``. The directory is assembled in a
hidden sibling and renamed into place, so a run that is interrupted leaves no half-written
directory; an existing one is replaced only when asked, and only if mjtraj made it (mjtraj.rundir).
``validate_run`` simulates a saved plan again (another controller, step or floor) and replaces
the validation part of the directory, file by file, each written whole before it replaces the old.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
import zipfile
from pathlib import Path

import numpy as np

from mjtraj import stop
from mjtraj.contact import GRAVITY
from mjtraj.errors import MjtrajError
from mjtraj.formulation.cycle import CycleFormulation
from mjtraj.model import Robot, load_robot
from mjtraj.native_output import NativeOutput
from mjtraj.optimize import Optimization, build_phase, floor_friction, optimize, task_robot
from mjtraj.plan_file import read_plan_file
from mjtraj.recording import write_recording
from mjtraj.rundir import MARKER, RunDirectory, RunLock, is_run_directory
from mjtraj.sim.plan import Plan
from mjtraj.sim.simulation import SimOptions, SimResult
from mjtraj.sim.validation import Validation, segment_metrics, validate, walk_metrics
from mjtraj.task import Task, ValidationSpec, load_task


def _toml_value(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def resolved_toml(task: Task) -> str:
    """The task as TOML with every default filled in and the model's absolute path."""
    lines = [
        f"# resolved copy of {task.file}",
        "",
        "[task]",
        f"name = {_toml_value(task.name)}",
        f"model = {_toml_value(str(task.model))}",
        f"phase = {_toml_value(task.phase)}",
        f"description = {_toml_value(task.description)}",
    ]
    for field in dataclasses.fields(task):
        value = getattr(task, field.name)
        if dataclasses.is_dataclass(value):
            lines += ["", f"[{field.name}]"]
            items = dataclasses.asdict(value).items()
            if field.name == "discretization" and task.walk is not None:  # a walk's come from [walk]
                items = [(k, v) for k, v in items if k == "samples_per_phase"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in items if v is not None]  # None: not given
    return "\n".join(lines) + "\n"


def _cop(sites, forces: np.ndarray, positions: np.ndarray) -> dict[str, np.ndarray]:
    """Centre of pressure x of each foot (S, foot) from point forces (S, P, k) and positions; NaN
    where the foot carries nothing."""
    feet = sorted({s[-1] for s in sites})
    cop = []
    for side in feet:
        idx = [i for i, s in enumerate(sites) if s.endswith(side)]
        fz = forces[:, idx, -1]
        total = fz.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cop.append(np.where(total > 0, (fz * positions[:, idx, 0]).sum(axis=1) / total, np.nan))
    return {"cop_feet": np.array(feet), "cop_x": np.stack(cop, axis=1)}  # (S, foot), m


def trajectory_arrays(run: Optimization, factor: int = 10, periods: int = 1) -> dict[str, np.ndarray]:
    """The plan on the verification grid: t, q, qd, qdd, u, contact forces and centres of pressure.

    A walk's plan covers ``periods`` repetitions of its optimized steps (what is validated)."""
    fm = run.formulation
    if isinstance(fm, CycleFormulation):
        out = fm.plan_arrays(run.result.x, factor, periods)
        contact = fm.walk.segments[0].phase.contact  # a double support: every contact point of the walk
        positions = contact.jacobians(out["q"])[0].reshape(len(out["t"]), len(fm.walk.sites), contact.dim)
        return out | _cop(fm.walk.sites, out["contact_forces"], positions)
    grid = fm.grid.denser(factor)
    samples, dyn = fm.torques(run.result.x, grid)
    out = {
        "t": grid.times(run.result.x[-1]),
        "q": samples.q,
        "qd": samples.v,
        "qdd": samples.a,
        "u": dyn.u,
        "params": run.result.x,
        "joint_names": np.array(fm.robot.pin_model.names[1:]),
        "actuated_joints": np.array(fm.robot.actuated_joints),
    }
    sites = fm.phase.sites
    if dyn.forces is not None and sites:
        k = fm.phase.contact.dim  # 2: (f_x, f_z); 3: (f_x, f_y, f_z)
        forces = dyn.forces.reshape(len(grid.s), len(sites), k)
        positions, _, _ = fm.phase.contact.jacobians(samples.q)
        positions = positions.reshape(len(grid.s), len(sites), k)
        out["contact_sites"] = np.array(sites)
        out["mu"], out["f_min"] = np.array(fm.phase.mu), np.array(fm.phase.f_min)
        out["contact_forces"] = forces  # (S, point, (f_x, f_z) or (f_x, f_y, f_z)) in world, N
        out |= _cop(sites, forces, positions)
    return out


def plan_arrays(task: Task, run: Optimization) -> dict[str, np.ndarray]:
    """The plan that is validated: trajectory_arrays over the cycles a periodic walk simulates."""
    periods = 1
    if task.walk is not None and task.walk.periodic:
        periods = task.walk.simulated_cycles * 2 // task.walk.steps
    arrays = trajectory_arrays(run, periods=periods)
    if "mu" in arrays and task.contacts is not None:  # the floor's μ, not the planner's μ (1 - margin)
        arrays["mu"] = np.array(floor_friction(task, run.formulation.robot))
    return arrays


def optimizer_arrays(run: Optimization, factor: int = 10) -> dict[str, np.ndarray]:
    """The optimizer's story: per accepted iterate (iteration, step, objective, max violation),
    and the joint trajectory at the end of each of the three steps (feasible mode) on the
    verification grid: step numbers (K,), times (K, S), q (K, S, nq)."""
    r, fm = run.result, run.formulation
    out = {
        "history": np.array(
            [[it.iteration, it.step, it.objective, it.violation] for it in r.history], dtype=float
        ).reshape(-1, 4)
    }
    steps, times, qs = [], [], []
    for step, x in sorted(r.step_ends.items()):
        try:
            t, q = fm.joint_motion(x, factor)
        except MjtrajError:  # outside the inverse model's domain: nothing to show
            continue
        if np.all(np.isfinite(q)):
            steps.append(step)
            times.append(t)
            qs.append(q)
    nq = fm.robot.pin_model.nq
    size = len(fm.joint_motion(r.x, factor)[0])
    out["step_ends"] = np.array(steps, dtype=int)
    out["step_end_t"] = np.array(times).reshape(len(steps), size)
    out["step_end_q"] = np.array(qs).reshape(len(steps), size, nq)
    return out


def report_markdown(task: Task, summary: dict) -> str:
    o = summary["optimization"]
    lines = [
        f"# {task.name}",
        "",
        f"Phase `{task.phase}`, model `{task.model.name}`, {o['method']} formulation, {task.phases_label}.",
        "",
        "## Optimization",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| status | {o['status']} |",
        f"| iterations | {o['iterations']} |",
        f"| robot evaluations (of which outside (23)) | {o['evaluations']} ({o['out_of_domain_evaluations']}) |",
        f"| time | {o['seconds']:.2f} s |",
        f"| energy (28), exact on the dense grid | {o['energy']:.6g} J |",
        f"| energy as optimized (optimizer's grid, max smoothed by δ = {o['smoothing']:g} W) "
        f"| {o['energy_smoothed']:.6g} J |",
        f"| final time t_f | {o['final_time']:.4f} s |",
        f"| parameters | {o['n_params']} |",
        f"| constraint violation (dense grid) | {o['constraint_violation']:.3g} |",
        f"| path / contact-placement violation | {o['path_violation']:.3g} m |",
        f"| samples where QP (14) went unsolved | {o['contact_qp_failures']} |",
        "",
        "Worst excess per kind of constraint on the 10x denser grid: "
        + ", ".join(f"{k} {v:.3g}" for k, v in o["constraint_violation_by_kind"].items())
        + ".",
        "",
    ]
    if "certification" in o:
        lines += [certification_line(o["certification"]), ""]
    if "walk" in o:
        lines += walk_markdown(o["walk"])
    if "validation" in summary:
        lines += validation_markdown(summary["validation"])
    if "robustness" in summary:
        lines += robustness_markdown(summary["robustness"])
    return "\n".join(lines)


def certification_line(c: dict) -> str:
    """What certification (mjtraj.certify) came to, in one sentence."""
    cost = (
        f"{c['rounds']} re-solves with {c['added_samples']} constraint instants added, "
        f"{c['iterations']} iterations, {c['seconds']:.2f} s"
    )
    if c["certified"]:
        if c["rounds"] == 0:
            return f"**Certified**: every constraint holds on the 10x grid within {c['tolerance']:g}."
        return (
            f"**Certified**: every constraint holds on the 10x grid within {c['tolerance']:g} "
            f"(it was exceeded by {c['excess_before']:.3g}; {cost})."
        )
    return f"**Not certified**: {c['reason']}; worst excess {c['residual']:.3g} on the 10x grid ({cost})."


def walk_markdown(w: dict) -> list[str]:
    """The walk's timing, cost of transport and energy per phase, as optimized (one period)."""
    lines = [
        "## Walk",
        "",
        f"{'Periodic' if w['periodic'] else 'Rest-to-rest'} "
        f"{'half cycle (mirrored each step)' if w['steps'] == 1 else 'full cycle'}: "
        f"{w['steps']} step(s) of {w['step_length']:g} m at {w['speed']:g} m/s, {w['distance']:g} m in "
        f"{w['period']:.4g} s. Double support {w['double_support_time']:.4g} s, single support "
        f"{w['single_support_time']:.4g} s per step.",
        "",
        f"Energy per metre walked {w['energy_per_metre']:.4g} J/m, cost of transport E/(m g d) "
        f"{w['cost_of_transport']:.4g}.",
        "",
        "| phase | start | duration | N | energy (28) |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {s['kind']} | {s['start']:.4g} s | {s['duration']:.4g} s | {s['phases']} | {s['energy']:.5g} J |"
        for s in w["segments"]
    ]
    return lines + [""]


def _format(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def validation_markdown(v: dict) -> list[str]:
    if "error" in v:
        return ["## Validation in MuJoCo", "", f"Not simulated: {v['error']}.", ""]
    lines = [
        "## Validation in MuJoCo",
        "",
        f"Controller `{v['controller']}`, step {v['timestep'] * 1e3:g} ms, "
        + (f"floor μ {v['floor_mu']:g}, " if v["floor_mu"] is not None else "no contacts, ")
        + f"{v['duration']:.3f} s simulated at {v['realtime_factor']:.1f}x real time"
        + (", contacts with J̇q̇" if v.get("velocity_product") else "")
        + ". "
        f"**{'PASSED' if v['passed'] else 'FAILED'}**" + (f" ({', '.join(v['failed'])})." if v["failed"] else "."),
        "",
        "| metric | planned / simulated | bound | passed |",
        "|---|---|---|---|",
    ]
    for name, bound in v["thresholds"].items():
        verdict = v["verdicts"].get(name)
        lines.append(
            f"| {name} | {_format(v[name])} | {bound:g} | {_format(verdict) if verdict is not None else 'n/a'} |"
        )
    lines += [
        f"| energy (28) planned / simulated | {v['energy_planned']:.5g} J / {v['energy_simulated']:.5g} J | | |",
        f"| torque clips (step × motor) | {v['torque_clips']} | | |",
        f"| controller fallbacks to feedforward + PD | {v['controller_failures']} | | |",
        "",
    ]
    if "segments" in v:
        if v["cost_of_transport_simulated"] is not None:
            lines += [
                f"Simulated: {v['distance_simulated']:.4g} m walked, {v['energy_per_metre_simulated']:.4g} J/m, "
                f"cost of transport {v['cost_of_transport_simulated']:.4g}.",
                "",
            ]
        lines += [
            "Per phase, planned vs simulated:",
            "",
            "| phase | from | to | energy planned / simulated | force RMS error (m g) "
            "| friction usage planned / simulated: per point, per foot | CoP error | slip | tracking RMS |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for s in v["segments"]:
            lines.append(
                f"| {s['kind']} | {s['start']:.3f} s | {s['end']:.3f} s | {_format(s['energy_planned'])} / "
                f"{_format(s['energy_simulated'])} J | {_format(s['contact_force_rms_error'])} | "
                f"{_format(s['friction_usage_max_planned'])} / {_format(s['friction_usage_max_simulated'])}, "
                f"{_format(s.get('foot_friction_usage_max_planned'))} / "
                f"{_format(s.get('foot_friction_usage_max_simulated'))} | "
                f"{_format(s['cop_error_max'])} m | {_format(s['slip_max'])} m | {_format(s['tracking_rms'])} rad |"
            )
        lines.append("")
    return lines


def sim_options(spec: ValidationSpec, **overrides) -> tuple[SimOptions, ValidationSpec]:
    """The simulation a task's [validation] section asks for, with command-line overrides."""
    spec = dataclasses.replace(spec, **{k: v for k, v in overrides.items() if v is not None})
    return SimOptions(
        controller=spec.controller, timestep=spec.timestep, mu=None if spec.mu == -1.0 else spec.mu, hold=spec.hold
    ), spec


def validate_plan(
    robot: Robot, arrays: dict, spec: ValidationSpec, unjudged: tuple[str, ...] = (), **overrides
) -> tuple[dict, Validation | None]:
    """The ``validation`` block for a plan (trajectory arrays), and the Validation behind it;
    the metrics ``unjudged`` are reported without their bounds."""
    if not all(np.all(np.isfinite(arrays[k])) for k in ("q", "qd", "qdd", "u")):
        return {"passed": False, "error": "the plan is not finite (it leaves the inverse model's domain)"}, None
    options, spec = sim_options(spec, **overrides)
    plan = Plan.from_arrays(arrays)
    thresholds = {k: v for k, v in spec.thresholds.items() if k not in unjudged}
    result = validate(robot, plan, options, thresholds)
    floor_mu = options.mu if options.mu is not None else plan.mu
    block = result.summary()
    block = {
        "passed": block.pop("passed"),
        "floor_mu": floor_mu,
        "hold": options.hold,
        # the contact model's corrections (mjtraj.sim.simulation): J̇ q̇ in the contact law, and
        # how far the start was moved to compress each contact by its planned load
        "velocity_product": options.velocity_product,
        "preload_shift": result.sim.preload_shift if options.preload else None,
        **block,
    }
    if "segment_start" in arrays:  # a walk: per phase, and what it cost per metre
        block["segments"] = segment_metrics(robot, result, arrays["segment_start"], arrays["segment_kinds"])
        # the walking direction is the first coordinate of the root joint: the planar biped's
        # root_x slide, the humanoid's free joint
        block |= walk_metrics(robot, result, int(robot.mj_model.jnt_qposadr[0]))
    return block, result


def simulation_arrays(sim: SimResult) -> dict[str, np.ndarray]:
    """What MuJoCo did, per step: t, q, qd, u (applied), clipped, per body and per contact point
    the world force on the robot, each body's centre of pressure, the planned sites' positions."""
    return {
        "t": sim.t,
        "q": sim.q,
        "qd": sim.v,
        "u": sim.u,
        "clipped": sim.clipped,
        "bodies": np.array(sim.bodies),
        "body_forces": sim.force,
        "cop_x": sim.cop_x,
        "points": np.array(sim.points),
        "point_forces": sim.point_force,
        "sites": np.array(list(sim.site_positions)),
        "site_positions": np.stack(list(sim.site_positions.values()), axis=1)
        if sim.site_positions
        else np.zeros((len(sim.t), 0, 3)),
    }


NATIVE_OUTPUT = ".native-output"  # what the compiled libraries print, in the directory being assembled


def _on_console(native: NativeOutput, fn):
    """``fn`` (a progress callback, or None) printing to the terminal, not to the libraries' file;
    each call first raises a stop that compiled code lost (mjtraj.stop)."""

    def call(*args):
        stop.check()
        if fn is not None:
            with native.console():
                fn(*args)

    return call


def run_task(task: Task, out_dir: Path, force: bool = False, callback=None, stage=None) -> dict:
    """Optimize a task, validate the plan in MuJoCo and write its run directory; returns the report.

    The directory is assembled in a hidden sibling from the start and renamed into place at the
    end (mjtraj.rundir); an interrupted run (KeyboardInterrupt, SIGTERM turned into SystemExit)
    removes it, a killed one leaves it with an UNFINISHED marker, removed by the next run to the
    same place. An existing directory is replaced only with ``force`` and only if mjtraj made it.
    What piqp and MuJoCo print goes to the run's solver.log and MUJOCO_LOG.TXT, not the console."""
    with RunDirectory(out_dir, force, about=f"mjtraj run of {task.file}") as rd:
        with NativeOutput(rd.path / NATIVE_OUTPUT) as native:
            stage = _on_console(native, stage)
            robot = task_robot(task)
            build_phase(task, robot)  # a task the robot cannot do is its one-line error, before any progress
            stage(f"optimizing {task.name} ({task.optimization.formulation}, {task.phases_label})")
            run = optimize(task, robot=robot, callback=_on_console(native, callback))
            return _write(task, run, rd, native, stage)


def write_run(task: Task, run: Optimization, out_dir: Path, force: bool = False) -> dict:
    """Validate an optimized task in MuJoCo and write its run directory; returns the report."""
    with RunDirectory(out_dir, force, about=f"mjtraj run of {task.file}") as rd:
        with NativeOutput(rd.path / NATIVE_OUTPUT) as native:
            return _write(task, run, rd, native)


def _library_messages(native: NativeOutput, folder: Path, when: str) -> list[str]:
    """The libraries' lines for solver.log; MuJoCo's warnings written to folder/MUJOCO_LOG.TXT."""
    mujoco_log = native.mujoco_log()
    if mujoco_log:
        (folder / "MUJOCO_LOG.TXT").write_text(mujoco_log)
    lines, total = native.library_lines()
    return ["", f"# What piqp and MuJoCo printed during {when} ({total} lines)", *lines] if total else []


def _write(task: Task, run: Optimization, rd: RunDirectory, native: NativeOutput, stage=None) -> dict:
    stage = stage or (lambda text: None)
    tmp = rd.path
    robot = run.formulation.robot.nominal  # the motors' own limits (a torque margin derates the planner's)
    summary = {"task": task.name, "phase": task.phase, "optimization": run.summary()}
    summary["optimization"]["constraint_violation_by_kind"] = run.verification.constraint_violation_by_kind
    arrays = plan_arrays(task, run)
    stage(f"simulating the plan in MuJoCo ({task.validation.controller} controller)")
    summary["validation"], result = validate_plan(robot, arrays, task.validation)
    summary["messages"] = native.counts()  # of the optimization and the simulation: solver.log, MUJOCO_LOG.TXT
    arrays |= optimizer_arrays(run)
    stage("writing the run directory" + (" and the Rerun recording" if task.recording.enabled else ""))
    (tmp / "task.toml").write_text(resolved_toml(task))
    stride = task.recording.stride if task.recording.enabled else None
    _write_results(tmp, robot, arrays, result, summary, report_markdown(task, summary), stride)
    library = _library_messages(native, tmp, "the run")
    (tmp / "solver.log").write_text("\n".join(run.result.log_lines() + library) + "\n")
    (tmp / NATIVE_OUTPUT).unlink()
    rd.commit(task.name)
    return summary


_PLAN_KEYS = ("t", "q", "qd", "qdd", "u")


def _write_results(folder: Path, robot: Robot, arrays: dict, result, summary: dict, markdown: str, stride) -> None:
    """What a run directory holds of a validated plan: model.xml (the MJCF a robot description
    made: what was simulated), trajectory.npz, simulation.npz, report.json, report.md, and the
    recording (every ``stride``-th step; None: no recording)."""
    if robot.generated is not None:
        (folder / "model.xml").write_text(robot.generated.xml)
    np.savez(folder / "trajectory.npz", **arrays)
    if result is not None:
        np.savez(folder / "simulation.npz", **simulation_arrays(result.sim))
    (folder / "report.json").write_text(json.dumps(summary, indent=2) + "\n")
    (folder / "report.md").write_text(markdown)
    if stride is not None:
        write_recording(folder, stride=stride)


def plan_markdown(name: str, summary: dict) -> str:
    """report.md of a plan file's validation."""
    p = summary["plan"]
    lines = [
        f"# {name}",
        "",
        f"Plan file `{p['file']}` for robot `{p['robot']}`: {p['samples']} samples over {p['duration']:.4g} s, "
        f"contacts {p['contacts']}"
        + ("" if p["accelerations"] else ", accelerations by central differences of the velocities")
        + ".",
        "",
        f"Largest residual of the equations of motion (1) with the planned torques and contact forces: "
        f"{p['dynamics_residual_max']:.3g} N or N·m ({p['dynamics_residual_relative']:.3g} of m g).",
        "",
    ]
    lines += validation_markdown(summary["validation"])
    if "robustness" in summary:
        lines += robustness_markdown(summary["robustness"])
    return "\n".join(lines)


def validate_plan_file(plan_path: Path, robot_path: Path, out_dir: Path, force: bool = False, **overrides) -> dict:
    """Track a plan file (mjtraj.plan_file) for a robot description in MuJoCo and write a run
    directory as ``mjtraj run`` does (trajectory.npz, simulation.npz, report.json with a ``plan``
    block in place of ``optimization``, report.md, the recording, model.xml); returns the report."""
    plan_path, robot_path = Path(plan_path).resolve(), Path(robot_path).resolve()
    robot = load_robot(robot_path)
    plan = read_plan_file(plan_path, robot)  # a wrong field is its one-line error, before anything is written
    name = plan_path.stem
    spec = ValidationSpec()
    with RunDirectory(out_dir, force, about=f"mjtraj validate of {plan_path}") as rd:
        with NativeOutput(rd.path / NATIVE_OUTPUT) as native:
            arrays = dict(plan.arrays)
            weight = robot.total_mass * GRAVITY
            summary = {
                "plan": {
                    "name": name,
                    "file": str(plan_path),
                    "robot": str(robot_path),
                    **plan.source,
                    "dynamics_residual_max": plan.dynamics_residual_max,
                    "dynamics_residual_relative": plan.dynamics_residual_max / weight if robot.feet else None,
                }
            }
            # a foot's wrench split among its corners by mjtraj (least norm) is not the planner's:
            # its per-point friction usage is reported, the per-foot one judged
            unjudged = ("friction_usage_max_planned",) if plan.source["contacts"].startswith("per foot") else ()
            summary["validation"], result = validate_plan(robot, arrays, spec, unjudged, **overrides)
            summary["messages"] = native.counts()
            tmp = rd.path
            _write_results(tmp, robot, arrays, result, summary, plan_markdown(name, summary), 1)
            library = _library_messages(native, tmp, "the validation")
            (tmp / "solver.log").write_text("\n".join(library) + "\n")
            (tmp / NATIVE_OUTPUT).unlink()
            rd.commit(name)
    return summary


def robustness_markdown(r: dict) -> list[str]:
    """report.md's Monte Carlo section."""
    lines = [
        "## Monte Carlo validation",
        "",
        f"{r['trials']} trials (seed {r['seed']}): **{r['passed']} passed ({r['pass_rate']:.0%})**. Each draws "
        + ", ".join(f"{k} {v:g}" for k, v in r["ranges"].items())
        + " ([robustness] of docs/validation.md); a trial passes within "
        + ", ".join(f"{k} {v:g}" for k, v in r["thresholds"].items())
        + ".",
        "",
    ]
    if r["failures_by_metric"]:
        lines += ["Failed trials per bound: " + ", ".join(f"{k} {n}" for k, n in r["failures_by_metric"].items()), ""]
    lines += ["| metric | median | 95th percentile | worst |", "|---|---|---|---|"]
    for key, stats in r["metrics"].items():
        lines.append(f"| {key} | {stats['median']:.3g} | {stats['p95']:.3g} | {stats['worst']:.3g} |")
    lines += [
        "",
        f"The worst trial, {r['worst_trial']}"
        + (f" (failed: {', '.join(r['worst_failed'])})" if r["worst_failed"] else "")
        + ", is in robustness_worst.npz and robustness_worst.rrd.",
        "",
    ]
    return lines


@contextlib.contextmanager
def _replacing(run_dir: Path):
    """Files that replace some of a run directory's (the caller holds its lock): yields the path
    that captures what the libraries print and the list ``_write_beside`` fills; at the end every
    file is renamed into place, or, if the block fails, removed, and the run directory is as it was."""
    capture = run_dir / f"{NATIVE_OUTPUT}.partial-{os.getpid()}"
    written: list = []
    try:
        yield capture, written
        stop.check()  # a stop that compiled code lost replaces nothing (mjtraj.stop)
    except BaseException:
        for path, _ in written:
            path.unlink(missing_ok=True)
        raise
    finally:
        capture.unlink(missing_ok=True)
    for path, target in written:
        os.replace(path, target)


def _write_beside(run_dir: Path, texts: dict, arrays: dict, written: list) -> None:
    """Each file written whole beside its target (a hidden partial name), appended to ``written``
    as (partial, target) for the caller to rename into place, or remove if something fails."""
    for name, values in arrays.items():
        path = run_dir / f".{name}.partial-{os.getpid()}.npz"
        np.savez(path, **values)
        written.append((path, run_dir / name))
    for name, text in texts.items():
        path = run_dir / f".{name}.partial-{os.getpid()}"
        path.write_text(text)
        written.append((path, run_dir / name))


def validate_robustness(
    run_dir: Path, trials: int, seed: int = 0, jobs: int = 1, progress=None, ray: str | None = None, **overrides
) -> dict:
    """Monte Carlo validation of a run directory's plan (mjtraj.sim.robustness): ``trials`` trials
    of ``seed`` in worlds drawn from its task's [robustness] section (a plan file's: the defaults),
    on the simulation its [validation] section and ``overrides`` set. Adds the ``robustness`` block
    to report.json and report.md, and writes robustness.json (every trial: what it drew, its
    metrics, the bounds it failed), robustness_worst.npz and robustness_worst.rrd (the worst
    trial's simulation and recording), each beside its target before it replaces it.
    ``progress(done, passed)`` is called as each trial ends; ``ray``: the trials run on Ray there
    (``mjtraj.executors``)."""
    from mjtraj.sim.robustness import monte_carlo

    run_dir = Path(run_dir)
    robot, summary, arrays, validation, robustness, stride, markdown = _run_parts(run_dir)
    options, _ = sim_options(validation, **overrides)
    plan = Plan.from_arrays(arrays)
    with RunLock(run_dir):
        with _replacing(run_dir) as (capture, written):
            with NativeOutput(capture) as native:
                report = _on_console(native, progress)
                block, results, worst = monte_carlo(robot, plan, options, robustness, trials, seed, jobs, report, ray)
            summary["robustness"] = block
            files = {
                "report.json": json.dumps(summary, indent=2) + "\n",
                "report.md": markdown(summary),
                "robustness.json": json.dumps(
                    {"robustness": block, "trials": [dataclasses.asdict(r) for r in results]}, indent=1
                )
                + "\n",
            }
            _write_beside(run_dir, files, {"robustness_worst.npz": simulation_arrays(worst)} if worst else {}, written)
        if worst is not None:
            write_recording(run_dir, run_dir / "robustness_worst.rrd", stride=stride, simulation="robustness_worst.npz")
    return summary


def _run_parts(run_dir: Path):
    """What Monte Carlo validation needs of a run directory, a task's or a plan file's: robot,
    report, plan arrays, validation and robustness sections, recording stride, and how its
    report.md is written without the Monte Carlo section."""
    from mjtraj.task import RobustnessSpec

    if is_run_directory(run_dir) and not (run_dir / "task.toml").is_file():  # a plan file's validation
        summary = json.loads((run_dir / "report.json").read_text(encoding="utf-8"))
        robot = load_robot(summary["plan"]["robot"])
        with np.load(run_dir / "trajectory.npz", allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        name = summary["plan"]["name"]
        return robot, summary, arrays, ValidationSpec(), RobustnessSpec(), 1, lambda s: plan_markdown(name, s)
    task, summary, arrays = _read_run(run_dir)
    robot = task_robot(task)
    return (
        robot,
        summary,
        arrays,
        task.validation,
        task.robustness,
        task.recording.stride,
        lambda s: report_markdown(task, s),
    )


def _read_run(run_dir: Path) -> tuple[Task, dict, dict[str, np.ndarray]]:
    """A run directory's task, report and plan, each checked: one line naming the file if not."""
    if not is_run_directory(run_dir):
        raise MjtrajError(f"{run_dir} is not a run directory made by mjtraj run (it has no {MARKER} marker)")
    if not (run_dir / "task.toml").is_file() and (run_dir / "report.json").is_file():
        try:
            source = json.loads((run_dir / "report.json").read_text(encoding="utf-8"))["plan"]["file"]
        except (KeyError, TypeError, ValueError, OSError):
            source = None
        if source is not None:
            raise MjtrajError(
                f"{run_dir} holds the validation of the plan file {source}: validate that file again "
                "(mjtraj validate PLAN --robot ROBOT -o DIR --force)"
            )
    for name in ("task.toml", "trajectory.npz", "report.json"):
        if not (run_dir / name).is_file():
            raise MjtrajError(f"{run_dir} is not a complete run directory: {name} is missing")
    task = load_task(run_dir / "task.toml")
    path = run_dir / "report.json"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MjtrajError(f"{path}: not valid JSON: {exc}") from None
    except OSError as exc:
        raise MjtrajError(f"{path}: cannot be read: {exc.strerror}") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("optimization"), dict):
        raise MjtrajError(f"{path}: not a report of mjtraj run (no optimization block)")
    path = run_dir / "trajectory.npz"
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise MjtrajError(f"{path}: cannot be read: {exc}") from None
    missing = [k for k in _PLAN_KEYS if k not in arrays]
    if missing:
        raise MjtrajError(f"{path}: not a plan: {', '.join(missing)} missing")
    size = arrays["t"].shape[:1]
    for key in _PLAN_KEYS[1:]:
        if arrays[key].ndim != 2 or arrays[key].shape[:1] != size:
            raise MjtrajError(f"{path}: {key} has shape {arrays[key].shape}, not ({size[0]}, n) like t")
    return task, summary, arrays


def validate_run(run_dir: Path, **overrides) -> dict:
    """Simulate the plan of a run directory again (``overrides``: controller, timestep, mu, hold)
    and replace its validation: the report's block, report.md, simulation.npz and the recording;
    what piqp and MuJoCo printed is added to solver.log (and MUJOCO_LOG.TXT). Each file is written
    whole beside the old one before it replaces it, under the run lock."""
    run_dir = Path(run_dir)
    task, summary, arrays = _read_run(run_dir)
    with RunLock(run_dir):
        with _replacing(run_dir) as (capture, written):
            with NativeOutput(capture) as native:
                summary["validation"], result = validate_plan(task_robot(task), arrays, task.validation, **overrides)
                summary["messages"] = native.counts()
            log = (run_dir / "solver.log").read_text() if (run_dir / "solver.log").is_file() else ""
            library = _library_messages(native, run_dir, f"mjtraj validate at {time.strftime('%Y-%m-%d %H:%M:%S')}")
            files = {
                "report.json": json.dumps(summary, indent=2) + "\n",
                "report.md": report_markdown(task, summary),
                "solver.log": log + "\n".join(library) + ("\n" if library else ""),
            }
            arrays_out = {"simulation.npz": simulation_arrays(result.sim)} if result is not None else {}
            _write_beside(run_dir, files, arrays_out, written)
        if task.recording.enabled:
            write_recording(run_dir, stride=task.recording.stride)
    return summary
