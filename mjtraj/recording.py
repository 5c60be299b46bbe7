"""The Rerun recording of a run: RUN_DIR/recording.rrd, written headless from the run's files.

It is built from what the run directory holds (the model from task.toml, or from the robot
description that the report of a plan file's validation names; trajectory.npz, simulation.npz,
report.json, report.md), so ``mjtraj validate`` can write it again. Time is on the ``time``
timeline in seconds; the optimizer's iterations on the ``iteration`` timeline.

    world/floor, world/planned/<geom> (ghost), world/simulated/<geom> (solid)
    world/forces/planned/<point>, world/forces/simulated/<point>   arrows, 1 mm per N
    world/cones/<point>      the friction cone of a loaded contact, green (unused) to red (full)
    plots/joints/<joint>/{planned, simulated}                        rad
    plots/torques/<motor>/{planned, simulated, upper, lower}         N·m, bounds of (25) at the simulated speed
    plots/contact_forces/<foot>/{planned_x, planned_z, simulated_x, simulated_z}   N, world frame
    plots/friction_usage/<point>/{planned, simulated}                ‖f_t‖ / (μ f_n), loaded contacts
    plots/cop/<foot>/{planned, simulated, heel, toe}                 m, with the foot's bounds
    plots/contact_state/<foot>/planned                               1 on the floor, 0 off (a walk's switches)
    plots/energy/{planned, simulated}                                J, (28) accumulated
    optimizer/{criterion, violation, step}                           per iteration
    optimizer/step_<k>/<joint>                                       rad, the motion at the end of step k
    report                                                           report.md
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mjtraj import criteria
from mjtraj.contact import GRAVITY
from mjtraj.errors import MjtrajError
from mjtraj.model import Robot, load_robot
from mjtraj.optimize import task_robot
from mjtraj.task import load_task

FORCE_SCALE = 1e-3  # m of arrow per N
CONE_LENGTH = 0.15  # m, the drawn height of a friction cone
PLANNED, SIMULATED = (90, 140, 255), (255, 140, 40)
GHOST_ALPHA = 70
_SCALAR_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))  # one coordinate each


def _load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def _time(t: np.ndarray) -> list:
    return [rr.TimeColumn("time", duration=np.asarray(t, dtype=float))]


def _series(rec: rr.RecordingStream, entity: str, t, values, color, name: str, width: float = 1.5) -> None:
    rec.log(entity, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)
    rec.send_columns(entity, indexes=_time(t), columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _geoms(rec: rr.RecordingStream, m: mujoco.MjModel, root: str, q: np.ndarray, t: np.ndarray, alpha: int) -> None:
    """Every geom of the model as a shape under root/<geom>, posed along q (S, nq) at times t."""
    d = mujoco.MjData(m)
    S = len(q)
    pos, mat = np.empty((S, m.ngeom, 3)), np.empty((S, m.ngeom, 3, 3))
    for i in range(S):
        d.qpos[:] = q[i]
        mujoco.mj_kinematics(m, d)
        pos[i], mat[i] = d.geom_xpos, d.geom_xmat.reshape(-1, 3, 3)
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0:
            continue  # the floor is drawn once, as world/floor
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}"
        entity = f"{root}/{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])}_{name}"
        color = tuple(int(255 * c) for c in m.geom_rgba[g][:3]) + (alpha,)
        size, kind = m.geom_size[g], mujoco.mjtGeom(int(m.geom_type[g]))
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            shape = rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            shape = rr.Capsules3D(
                lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[color]
            )
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            shape = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color])
        elif kind in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
            radii = [size[0]] * 3 if kind == mujoco.mjtGeom.mjGEOM_SPHERE else size
            shape = rr.Ellipsoids3D(half_sizes=[radii], colors=[color], fill_mode="solid")
        elif kind == mujoco.mjtGeom.mjGEOM_MESH and m.geom_dataid[g] >= 0:
            vertices, faces, normals = _mesh(m, int(m.geom_dataid[g]))
            shape = rr.Mesh3D(
                vertex_positions=vertices, triangle_indices=faces, vertex_normals=normals, albedo_factor=color
            )
        else:
            continue
        rec.log(entity, shape, static=True)
        rec.send_columns(
            entity,
            indexes=_time(t),
            columns=rr.Transform3D.columns(translation=pos[:, g], mat3x3=mat[:, g].reshape(S, 9)),
        )


def _mesh(m: mujoco.MjModel, mesh: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A MuJoCo mesh in its geom's frame: vertices (V, 3), triangles (F, 3) and vertex normals
    (the area-weighted mean of the faces' normals), for Rerun's Mesh3D."""
    v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
    f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
    vertices = np.asarray(m.mesh_vert[v0 : v0 + nv], dtype=np.float32)
    faces = np.asarray(m.mesh_face[f0 : f0 + nf], dtype=np.uint32)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    face_normals = np.cross(b - a, c - a)
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return vertices, faces, np.where(length > 0, normals / np.maximum(length, 1e-30), 0.0).astype(np.float32)


def eye(m: mujoco.MjModel, q: np.ndarray) -> rrb.EyeControls3D:
    """Where the 3D view opens: at the robot's bodies over the plan (MuJoCo's q (S, nq)), from the
    front left and a little above, far enough to see the whole robot and the way it goes."""
    d = mujoco.MjData(m)
    points = []
    for qi in q[:: max(1, len(q) // 20)]:
        d.qpos[:] = qi
        mujoco.mj_kinematics(m, d)
        points.append(d.xpos[1:].copy())
    points = np.concatenate(points)
    low, high = points.min(axis=0), points.max(axis=0)
    low[2] = 0.0  # the floor under the feet
    target = (low + high) / 2
    size = float(np.linalg.norm(high - low))
    position = target + max(size, 0.5) * np.array([0.55, -1.1, 0.35])
    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=position, look_target=target, eye_up=[0.0, 0.0, 1.0])


def _usage_color(usage: np.ndarray) -> np.ndarray:
    """Green at 0, yellow at 0.5, red at 1 and beyond; (T, 4) uint8."""
    u = np.clip(np.nan_to_num(usage), 0.0, 1.0)
    red = np.clip(2 * u, 0, 1)
    green = np.clip(2 * (1 - u), 0, 1)
    return np.stack([255 * red, 255 * green, np.zeros_like(u), np.full_like(u, 255)], axis=1).astype(np.uint8)


def _energy_cumulative(t, u, v, robot: Robot) -> np.ndarray:
    return criteria.cumulative_energy(t, u, v, robot.motors.resistance, robot.motors.kem)


def blueprint(
    joints: list[str],
    motors: list[str],
    feet: list[str],
    points: list[str],
    steps: list[int],
    switches: bool = False,
    eye_controls: rrb.EyeControls3D | None = None,
):
    """The layout the viewer opens on: the robot and the report on the left, the plots on the right."""
    joint_views = [rrb.TimeSeriesView(origin=f"plots/joints/{j}", name=j) for j in joints]
    torque_views = [rrb.TimeSeriesView(origin=f"plots/torques/{j}", name=f"{j} torque") for j in motors]
    contact_tabs = [rrb.TimeSeriesView(origin=f"plots/contact_forces/{f}", name=f"{f} force") for f in feet]
    contact_tabs += [rrb.TimeSeriesView(origin=f"plots/cop/{f}", name=f"{f} CoP") for f in feet]
    if switches:
        contact_tabs += [rrb.TimeSeriesView(origin=f"plots/contact_state/{f}", name=f"{f} on the floor") for f in feet]
    usage_views = [rrb.TimeSeriesView(origin=f"plots/friction_usage/{p}", name=f"{p} usage") for p in points]
    optimizer = [
        rrb.TimeSeriesView(origin="optimizer/criterion", name="criterion per iteration"),
        rrb.TimeSeriesView(origin="optimizer/violation", name="max violation per iteration"),
    ] + [rrb.TimeSeriesView(origin=f"optimizer/step_{k}", name=f"joints at the end of step {k}") for k in steps]
    tabs = [
        rrb.Grid(*joint_views, name="joints: planned vs simulated"),
        rrb.Grid(*torque_views, name="torques and their limits"),
    ]
    if contact_tabs:
        tabs.append(rrb.Grid(*contact_tabs, name="contact forces and CoP"))
    if usage_views:
        tabs.append(rrb.Grid(*usage_views, name="friction-cone usage"))
    tabs.append(rrb.Grid(*optimizer, name="optimizer"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="world", name="robot: planned (ghost) and simulated", eye_controls=eye_controls
                ),
                rrb.TextDocumentView(origin="report", name="report"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.Tabs(*tabs),
                rrb.TimeSeriesView(origin="plots/energy", name="energy (28), cumulative"),
                row_shares=[3, 1],
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=False,
    )


def _named_robot(run_dir: Path):
    """The run's name and robot: from its task.toml, or, for the validation of a plan file
    (mjtraj.run.validate_plan_file), from the robot description its report names."""
    if (run_dir / "task.toml").is_file():
        task = load_task(run_dir / "task.toml")
        return task.name, task_robot(task)
    try:
        plan = json.loads((run_dir / "report.json").read_text(encoding="utf-8"))["plan"]
        return plan["name"], load_robot(plan["robot"])
    except (KeyError, TypeError, ValueError) as exc:
        raise MjtrajError(f"{run_dir} is not a run directory: task.toml is missing ({exc})") from None


def write_recording(
    run_dir: Path, path: Path | None = None, stride: int = 1, simulation: str = "simulation.npz"
) -> Path:
    """Write the recording of a run directory (to RUN_DIR/recording.rrd unless ``path``), with
    every ``stride``-th simulated step of ``simulation`` (the worst Monte Carlo trial's:
    robustness_worst.npz)."""
    run_dir = Path(run_dir)
    path = Path(path) if path is not None else run_dir / "recording.rrd"
    for name in ("trajectory.npz", "report.json"):
        if not (run_dir / name).is_file():
            raise MjtrajError(f"{run_dir} is not a run directory: {name} is missing")
    name, robot = _named_robot(run_dir)
    m = robot.mj_model
    plan = _load(run_dir / "trajectory.npz")
    # planned in pinocchio's coordinates, drawn with MuJoCo's kinematics (free joints differ)
    plan["q"], plan["qd"] = robot.to_mujoco(plan["q"], plan["qd"])
    if "step_end_q" in plan:
        plan["step_end_q"] = robot.to_mujoco(plan["step_end_q"])
    sim = _load(run_dir / simulation) if (run_dir / simulation).is_file() else None
    report_md = (run_dir / "report.md").read_text() if (run_dir / "report.md").is_file() else ""
    mu = float(plan["mu"]) if "mu" in plan else None
    weight = robot.total_mass * GRAVITY
    joints = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    motors = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(m.nu)]
    qa = m.jnt_qposadr[m.actuator_trnid[:, 0]]
    va = m.jnt_dofadr[m.actuator_trnid[:, 0]]
    sites = [str(s) for s in plan.get("contact_sites", [])]
    bodies = [str(b) for b in sim["bodies"]] if sim is not None else []
    steps = [int(k) for k in plan.get("step_ends", [])]

    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    # a new id per recording: two runs of one task opened together stay apart in the viewer
    rec = rr.RecordingStream("mjtraj", recording_id=f"{name}-{uuid.uuid4().hex[:8]}")
    try:
        layout = blueprint(
            joints, motors, bodies, sites + _others(sim, sites), steps, "contact_active" in plan, eye(m, plan["q"])
        )
        rec.save(tmp, default_blueprint=layout)
        rec.log("report", rr.TextDocument(report_md, media_type=rr.MediaType.MARKDOWN), static=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        floor = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == 0 and int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_PLANE)
        ]
        for g in floor:
            half = [m.geom_size[g][0], m.geom_size[g][1], 0.001]
            rec.log(
                "world/floor",
                rr.Boxes3D(half_sizes=[half], centers=[m.geom_pos[g] - [0, 0, 0.001]], colors=[(200, 200, 200, 255)]),
                static=True,
            )
        t_plan = plan["t"]
        _geoms(rec, m, "world/planned", plan["q"], t_plan, GHOST_ALPHA)
        for j, name in enumerate(joints):
            adr = m.jnt_qposadr[j]
            if m.jnt_type[j] in _SCALAR_JOINTS:
                _series(rec, f"plots/joints/{name}/planned", t_plan, plan["q"][:, adr], PLANNED, "planned")
        for i, name in enumerate(motors):
            _series(rec, f"plots/torques/{name}/planned", t_plan, plan["u"][:, i], PLANNED, "planned")
        _series(
            rec,
            "plots/energy/planned",
            t_plan,
            _energy_cumulative(t_plan, plan["u"], plan["qd"][:, va], robot),
            PLANNED,
            "planned",
        )
        if sites:
            _planned_contacts(rec, m, plan, sites, mu, weight)
        if sim is not None:
            _simulated(rec, m, robot, plan, sim, joints, motors, qa, va, sites, mu, weight, stride)
        _optimizer(rec, m, plan, joints)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _others(sim, sites: list[str]) -> list[str]:
    """Contact points of the simulation that the plan does not have (bodies touching unplanned)."""
    if sim is None:
        return []
    return [str(p) for p in sim["points"] if str(p) not in sites]


def _planned_contacts(rec, m, plan, sites, mu, weight) -> None:
    t = plan["t"]
    d = mujoco.MjData(m)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in sites]
    positions = np.empty((len(t), len(sites), 3))
    for i, q in enumerate(plan["q"]):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        positions[i] = d.site_xpos[ids]
    f = plan["contact_forces"]  # (S, P, 2): (f_x, f_z), or (S, P, 3)
    f3 = f if f.shape[2] == 3 else np.stack([f[:, :, 0], np.zeros(f.shape[:2]), f[:, :, 1]], axis=2)
    for p, site in enumerate(sites):
        rec.send_columns(
            f"world/forces/planned/{site}",
            indexes=_time(t),
            columns=rr.Arrows3D.columns(
                origins=positions[:, p], vectors=FORCE_SCALE * f3[:, p], colors=[PLANNED] * len(t)
            ),
        )
        loaded = f3[:, p, 2] > 0.01 * weight
        usage = np.where(loaded, np.linalg.norm(f3[:, p, :2], axis=1) / (mu * np.maximum(f3[:, p, 2], 1e-12)), np.nan)
        _series(rec, f"plots/friction_usage/{site}/planned", t, usage, PLANNED, "planned")
    body_of = [int(m.site_bodyid[i]) for i in ids]
    for b in sorted(set(body_of)):
        foot = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        mine = [p for p in range(len(sites)) if body_of[p] == b]
        total = f3[:, mine].sum(axis=1)
        _series(rec, f"plots/contact_forces/{foot}/planned_x", t, total[:, 0], PLANNED, "planned f_x", 1.0)
        _series(rec, f"plots/contact_forces/{foot}/planned_z", t, total[:, 2], PLANNED, "planned f_z")
        fz = f3[:, mine, 2]
        cop = (fz * positions[:, mine, 0]).sum(axis=1) / np.maximum(fz.sum(axis=1), 1e-12)
        cop = np.where(fz.sum(axis=1) > 0.01 * weight, cop, np.nan)  # a foot off the floor has no CoP
        _series(rec, f"plots/cop/{foot}/planned", t, cop, PLANNED, "planned")
        if "contact_active" in plan:
            on = plan["contact_active"][:, mine].any(axis=1).astype(float)
            _series(rec, f"plots/contact_state/{foot}/planned", t, on, PLANNED, "on the floor (planned)")
        xs = positions[:, mine, 0]
        _series(rec, f"plots/cop/{foot}/heel", t, xs.min(axis=1), (120, 120, 120), "heel edge", 1.0)
        _series(rec, f"plots/cop/{foot}/toe", t, xs.max(axis=1), (120, 120, 120), "toe edge", 1.0)


PER_STEP = ("t", "q", "qd", "u", "clipped", "body_forces", "cop_x", "point_forces", "site_positions")


def _simulated(rec, m, robot, plan, sim, joints, motors, qa, va, sites, mu, weight, stride: int = 1) -> None:
    planar = "contact_forces" not in plan or plan["contact_forces"].shape[2] == 2
    # energy at every step first (its last value is the report's), then every stride-th step kept
    t_all = sim["t"]
    span_all = t_all <= plan["t"][-1] + 1e-12
    energy_all = _energy_cumulative(t_all[span_all], sim["u"][span_all], sim["qd"][span_all][:, va], robot)
    keep = np.unique(np.r_[np.arange(0, len(t_all), stride), np.flatnonzero(span_all)[-1], len(t_all) - 1])
    sim = {k: (v[keep] if k in PER_STEP else v) for k, v in sim.items()}
    t = sim["t"]
    _geoms(rec, m, "world/simulated", sim["q"], t, 255)
    for j, name in enumerate(joints):
        if m.jnt_type[j] in _SCALAR_JOINTS:
            _series(rec, f"plots/joints/{name}/simulated", t, sim["q"][:, m.jnt_qposadr[j]], SIMULATED, "simulated")
    speed = sim["qd"][:, va]
    width = robot.motors.torque_max * np.maximum(1.0 - np.abs(speed) / robot.motors.speed_max, 0.0)
    for i, name in enumerate(motors):
        _series(rec, f"plots/torques/{name}/simulated", t, sim["u"][:, i], SIMULATED, "simulated")
        _series(rec, f"plots/torques/{name}/upper", t, width[:, i], (200, 60, 60), "limit (25)", 1.0)
        _series(rec, f"plots/torques/{name}/lower", t, -width[:, i], (200, 60, 60), "limit (25)", 1.0)
    span = t <= plan["t"][-1] + 1e-12
    _series(rec, "plots/energy/simulated", t[span], energy_all[keep[span]], SIMULATED, "simulated")
    for b, foot in enumerate(str(x) for x in sim["bodies"]):
        force = sim["body_forces"][:, b]
        _series(rec, f"plots/contact_forces/{foot}/simulated_x", t, force[:, 0], SIMULATED, "simulated f_x", 1.0)
        _series(rec, f"plots/contact_forces/{foot}/simulated_z", t, force[:, 2], SIMULATED, "simulated f_z")
        _series(rec, f"plots/cop/{foot}/simulated", t, sim["cop_x"][:, b], SIMULATED, "simulated")
    points = [str(p) for p in sim["points"]]
    site_names = [str(s) for s in sim["sites"]]
    d = mujoco.MjData(m)
    for p, point in enumerate(points):
        f = sim["point_forces"][:, p]
        if point in site_names:
            origin = sim["site_positions"][:, site_names.index(point)]
        else:  # a body the plan keeps off the floor: its origin
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, point)
            origin = np.empty((len(t), 3))
            for i, q in enumerate(sim["q"]):
                d.qpos[:] = q
                mujoco.mj_kinematics(m, d)
                origin[i] = d.xpos[body]
        rec.send_columns(
            f"world/forces/simulated/{point}",
            indexes=_time(t),
            columns=rr.Arrows3D.columns(origins=origin, vectors=FORCE_SCALE * f, colors=[SIMULATED] * len(t)),
        )
        loaded = f[:, 2] > 0.01 * weight
        usage = np.where(loaded, np.linalg.norm(f[:, :2], axis=1) / (mu * np.maximum(f[:, 2], 1e-12)), np.nan)
        _series(rec, f"plots/friction_usage/{point}/simulated", t, usage, SIMULATED, "simulated")
        if mu is not None:
            # the friction cone through the contact point, hidden when unloaded: its two edges in
            # the x-z plane for a planar plan, the four edges of the inscribed pyramid for a 3D one
            if planar:
                edges = np.array([[-mu, 0.0, 1.0], [0.0, 0.0, 0.0], [mu, 0.0, 1.0]])
            else:
                m3 = mu / np.sqrt(2.0)
                tips = [[m3, 0.0, 1.0], [0.0, m3, 1.0], [-m3, 0.0, 1.0], [0.0, -m3, 1.0]]
                edges = np.array([tips[0], [0, 0, 0], tips[1], [0, 0, 0], tips[2], [0, 0, 0], tips[3]])
            edges = edges * CONE_LENGTH / np.hypot(mu, 1.0)
            strips = origin[:, None, :] + edges[None]
            colors = _usage_color(usage)
            colors[~loaded, 3] = 0
            rec.send_columns(
                f"world/cones/{point}",
                indexes=_time(t),
                columns=rr.LineStrips3D.columns(strips=strips, colors=colors),
            )


def _optimizer(rec, m, plan, joints) -> None:
    history = plan.get("history")
    if history is not None and len(history):
        index = [rr.TimeColumn("iteration", sequence=history[:, 0].astype(int))]
        rec.log(
            "optimizer/criterion",
            rr.SeriesLines(names=["criterion (step 3: energy; steps 1-2: max constraint)"]),
            static=True,
        )
        rec.send_columns("optimizer/criterion", indexes=index, columns=rr.Scalars.columns(scalars=history[:, 2]))
        rec.log("optimizer/violation", rr.SeriesLines(names=["max violation"]), static=True)
        rec.send_columns("optimizer/violation", indexes=index, columns=rr.Scalars.columns(scalars=history[:, 3]))
        rec.send_columns("optimizer/step", indexes=index, columns=rr.Scalars.columns(scalars=history[:, 1]))
    for k, step in enumerate(plan.get("step_ends", [])):
        for j, name in enumerate(joints):
            if m.jnt_type[j] in _SCALAR_JOINTS:
                _series(
                    rec,
                    f"optimizer/step_{int(step)}/{name}",
                    plan["step_end_t"][k],
                    plan["step_end_q"][k][:, m.jnt_qposadr[j]],
                    (60 + 60 * int(step), 120, 200),
                    name,
                )
