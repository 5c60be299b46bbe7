"""The simulation's loop, compiled (numba): MuJoCo's steps, the velocity product, the controller,
the disturbances and the recording, with no Python call per step (docs/validation.md).

Per step k, as mjtraj.sim.simulation describes: ``mj_step1``; J̇ q̇ taken out of each contact's
reference acceleration (``velocity_product``); q, q̇ and the sites recorded; the controller's
torques (``pd_torques``, or the QP of mjtraj.sim.controllers.WholeBodyQP: ``qp_build`` and
``active_set``) from the state the encoders read; the command applied (late, noisy) and the base
pushed; ``mj_step2``; the contacts and their forces recorded.

``advance`` runs steps until the end, or until a step needs Python: a QP its active set did not
settle (piqp solves it, ``NEED_QP``), or more contacts than the record has room for (``FULL``).
Python then does that and calls it again at the same step with ``entry`` APPLY (the torque
given) or RECORD (the contacts left to record).

MuJoCo is called by address (mjtraj.sim.mjc). numba caches this module's compiled code beside
it and checks only this file: after editing mjtraj.sim.mjc, remove this module's entries in
``__pycache__`` (``stepping.*.nbi``, ``.nbc``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from mjtraj.linalg import cholesky, cholesky_solve
from mjtraj.sim.mjc import (
    DIFFERENTIATE_POS,
    FULL_M,
    JAC_BODY,
    JAC_DOT,
    JAC_SITE,
    STEP1,
    STEP2,
    SUB_QUAT,
    Layout,
    address,
    call,
    doubles,
    functions,
    ints,
    pointer,
    read_pointer,
)

DONE, NEED_QP, FULL = 0, 1, 2  # why advance returned
# Views.offsets: mjc.Layout's offsets, in this order
NCON, CONTACT, EFC_AREF, EFC_FORCE, SIZE, POS, FRAME, GEOM, EFC_ADDRESS = range(9)
START, APPLY, RECORD = 0, 1, 2  # where advance enters its first step


class Views(NamedTuple):
    """mjData's fixed arrays the loop reads and writes (the bindings' views of mjData's memory),
    the addresses of mjModel and mjData, MuJoCo's functions (mjc.functions) and the offsets of
    mjc.Layout (ncon, contact, efc_aref, efc_force, mjContact's size, pos, frame, geom,
    efc_address), and each geom's body."""

    m: int
    d: int
    functions: np.ndarray
    offsets: np.ndarray
    geom_body: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qfrc_bias: np.ndarray
    qfrc_passive: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    xmat: np.ndarray
    site_xpos: np.ndarray
    ctrl: np.ndarray
    xfrc_applied: np.ndarray


class PDTables(NamedTuple):
    """FeedforwardPD: u_k = feedforward_k - kp q[qa] - kd q̇[va]."""

    feedforward: np.ndarray  # (T, nu)
    qa: np.ndarray
    va: np.ndarray
    kp: float
    kd: float


class QPTables(NamedTuple):
    """WholeBodyQP's constants, references, QP matrices and work arrays (controllers.WholeBodyQP.reset)."""

    va: np.ndarray  # actuated dofs, actuator order
    root: np.ndarray  # unactuated dofs
    sites: np.ndarray  # planned contact sites on the floor
    axes: np.ndarray  # the rows of a site's Jacobian its force has
    feet: np.ndarray  # their bodies
    stance_rows: np.ndarray  # a stance foot's rows held by the QP (of its 6)
    swing_rows: np.ndarray  # a swing foot's rows of its world-pose PD
    swing_body: np.ndarray  # (S,)
    swing_leg: np.ndarray  # the legs' dofs, one after the other
    swing_start: np.ndarray  # (S + 1,): leg s is swing_leg[swing_start[s]:swing_start[s + 1]]
    swing_pos: np.ndarray  # (S, T, 3)
    swing_quat: np.ndarray  # (S, T, 4)
    swing_twist: np.ndarray  # (S, T, 6)
    q: np.ndarray  # references (T, nq), (T, nv), (T, nv), forces (T, n_f)
    v: np.ndarray
    a: np.ndarray
    f: np.ndarray
    kp: float
    kd: float
    force_weight: float
    foot_damping: float
    swing_kp: float
    swing_kd: float
    rounds: int
    torque_max: np.ndarray
    speed_max: np.ndarray
    p_inv: np.ndarray  # the diagonal of P⁻¹
    A: np.ndarray  # the QP: A x = b, h_l ≤ G x ≤ h_u, min ½ xᵀ P x + cᵀ x
    b: np.ndarray
    G: np.ndarray
    h_l: np.ndarray
    h_u: np.ndarray
    c: np.ndarray
    x: np.ndarray  # its solution, where active_set settled it
    h_act: np.ndarray  # the actuated rows of h: u = G[:nu] x + h_act
    working: np.ndarray  # (rows of G,) bool: active at the last step
    upper: np.ndarray  # at h_u (else h_l), where active
    kkt_steps: np.ndarray  # (1,) int64: steps active_set settled
    M: np.ndarray  # work arrays
    Jc: np.ndarray
    jac: np.ndarray  # (12, nv): a foot's J̇ (rows 0-5) and J (rows 6-11)
    dq: np.ndarray
    a_des: np.ndarray


class Disturbance(NamedTuple):
    """A Monte Carlo trial's disturbances per step (mjtraj.sim.simulation.Perturbation): encoder
    noise on q[qa] and q̇[va] (noisy: whether there is any), the commands (T, nu) of which the one
    ``delay`` steps old acts, torque noise (T, nu), the push's steps (T,) bool, force (3,) and body."""

    noisy: bool
    qa: np.ndarray
    va: np.ndarray
    q_noise: np.ndarray
    v_noise: np.ndarray
    commands: np.ndarray
    delay: int
    u_noise: np.ndarray
    push: np.ndarray
    force: np.ndarray
    base: int


class Record(NamedTuple):
    """What the loop records: per step q, q̇, site positions and the torques sent (MuJoCo clips
    them); per contact after each step (``count[0]`` so far): its step, geoms, position, frame
    and force in its frame."""

    q: np.ndarray
    v: np.ndarray
    sites: np.ndarray
    u: np.ndarray
    count: np.ndarray
    step: np.ndarray
    geom: np.ndarray
    pos: np.ndarray
    frame: np.ndarray
    force: np.ndarray


@njit(cache=True)
def _copy(to, values):
    for i in range(values.size):
        to[i] = values[i]


@njit(cache=True)
def pd_torques(pd, views, k, u):
    for i in range(u.size):
        u[i] = pd.feedforward[k, i] - pd.kp * views.qpos[pd.qa[i]] - pd.kd * views.qvel[pd.va[i]]


@njit(cache=True)
def _swing_targets(qp, views, k, a_des):
    """A swing leg's target accelerations (controllers.WholeBodyQP): the planned ones plus a PD on
    its foot's world pose, mapped through the leg's Jacobian (damped least squares)."""
    fns, m, d = views.functions, views.m, views.d
    nv = views.qvel.size
    jac = qp.jac[6:]
    err = np.empty(6)
    for s in range(qp.swing_body.size):
        body = qp.swing_body[s]
        call(
            fns[JAC_BODY],
            (pointer(m), pointer(d), pointer(address(jac)), pointer(address(jac) + 24 * nv), np.int32(body)),
        )
        for i in range(3):
            err[i] = qp.swing_pos[s, k, i] - views.xpos[body, i]
        rot = np.empty(3)
        call(
            fns[SUB_QUAT],
            (pointer(address(rot)), pointer(address(qp.swing_quat[s, k])), pointer(address(views.xquat[body]))),
        )
        for i in range(3):  # in the world frame
            err[3 + i] = (
                views.xmat[body, 3 * i] * rot[0]
                + views.xmat[body, 3 * i + 1] * rot[1]
                + views.xmat[body, 3 * i + 2] * rot[2]
            )
        leg = qp.swing_leg[qp.swing_start[s] : qp.swing_start[s + 1]]
        rows = qp.swing_rows
        n = rows.size
        task = np.empty(n)
        J = np.empty((n, leg.size))
        for r in range(n):
            row = rows[r]
            rate = 0.0
            for j in range(nv):
                rate += jac[row, j] * views.qvel[j]
            task[r] = qp.swing_kp * err[row] + qp.swing_kd * (qp.swing_twist[s, k, row] - rate)
            for j in range(leg.size):
                J[r, j] = jac[row, leg[j]]
        JJ = np.empty((n, n))  # J Jᵀ + 1e-6 I
        for r in range(n):
            for c in range(r + 1):
                s_ = 1e-6 if r == c else 0.0
                for j in range(leg.size):
                    s_ += J[r, j] * J[c, j]
                JJ[r, c] = JJ[c, r] = s_
        if cholesky(JJ, JJ):  # J Jᵀ + 1e-6 I is positive definite but for NaN
            cholesky_solve(JJ, task)
        for j in range(leg.size):
            s_ = 0.0
            for r in range(n):
                s_ += J[r, j] * task[r]
            a_des[leg[j]] = qp.a[k, leg[j]] + s_


@njit(cache=True)
def qp_build(qp, views, k):
    """WholeBodyQP's QP at step k (controllers' module docstring): A, b, G's torque rows, the
    torque limits at the current speed, c, and h_act."""
    fns, m, d = views.functions, views.m, views.d
    nv = views.qvel.size
    M, Jc, A, b, G = qp.M, qp.Jc, qp.A, qp.b, qp.G
    n_root, n_act, kf = qp.root.size, qp.va.size, qp.axes.size
    v = views.qvel
    call(fns[FULL_M], (pointer(m), pointer(d), pointer(address(M))))
    jacp = qp.jac[:3]
    for i in range(qp.sites.size):
        call(fns[JAC_SITE], (pointer(m), pointer(d), pointer(address(jacp)), pointer(0), np.int32(qp.sites[i])))
        for a in range(kf):
            _copy(Jc[i * kf + a], jacp[qp.axes[a]])
    r = n_root
    fj = qp.jac
    rows = qp.stance_rows
    for bid in qp.feet:
        base = address(fj)
        at = pointer(address(views.xpos) + 24 * bid)
        call(fns[JAC_DOT], (pointer(m), pointer(d), pointer(base), pointer(base + 24 * nv), at, np.int32(bid)))
        call(fns[JAC_BODY], (pointer(m), pointer(d), pointer(base + 48 * nv), pointer(base + 72 * nv), np.int32(bid)))
        for i in range(rows.size):
            row = rows[i]
            _copy(A[r + i, :nv], fj[6 + row])
            rate, speed = 0.0, 0.0  # J̇ q̇, J q̇
            for j in range(nv):
                rate += fj[row, j] * v[j]
                speed += fj[6 + row, j] * v[j]
            b[r + i] = -(rate + qp.foot_damping * speed)
        r += rows.size
    n_f = Jc.shape[0]
    for i in range(n_root):
        dof = qp.root[i]
        _copy(A[i, :nv], M[dof])
        for j in range(n_f):
            A[i, nv + j] = -Jc[j, dof]
        b[i] = -(views.qfrc_bias[dof] - views.qfrc_passive[dof])
    for i in range(n_act):
        dof = qp.va[i]
        _copy(G[i, :nv], M[dof])
        for j in range(n_f):
            G[i, nv + j] = -Jc[j, dof]
        h = views.qfrc_bias[dof] - views.qfrc_passive[dof]
        qp.h_act[i] = h
        width = qp.torque_max[i] * max(1.0 - abs(v[dof]) / qp.speed_max[i], 0.0)
        qp.h_l[i] = -width - h
        qp.h_u[i] = width - h
    nq = views.qpos.size
    call(
        fns[DIFFERENTIATE_POS],
        (
            pointer(m),
            pointer(address(qp.dq)),
            np.float64(1.0),
            pointer(address(views.qpos)),
            pointer(address(qp.q) + 8 * nq * k),
        ),
    )
    a_des = qp.a_des
    for j in range(nv):
        a_des[j] = qp.a[k, j] + qp.kp * qp.dq[j] + qp.kd * (qp.v[k, j] - v[j])
    _swing_targets(qp, views, k, a_des)
    for j in range(nv):
        qp.c[j] = -a_des[j]
    for j in range(n_f):
        qp.c[nv + j] = -qp.force_weight * qp.f[k, j]


@njit(cache=True)
def active_set(qp) -> bool:
    """The QP's solution in qp.x by its KKT system on a working set W of rows of G held at one of
    their limits: W first the set active at the last step (usually empty), then grown by the rows
    its solution breaks and shrunk by those whose multiplier has the wrong sign, for ``rounds``
    rounds. A solution is kept only where it satisfies every inequality and every multiplier of W
    is ≥ 0: the KKT conditions of the convex QP, so it is the optimum. False where no round gets
    there (piqp then solves it); W is then emptied."""
    A, b, G, p_inv, c, x = qp.A, qp.b, qp.G, qp.p_inv, qp.c, qp.x
    n_eq, n = A.shape
    n_g = G.shape[0]
    working = qp.working.copy()
    upper = qp.upper
    for _ in range(qp.rounds):
        rows = np.flatnonzero(working)
        size = n_eq + rows.size
        E = np.empty((size, n))
        y = np.empty(size)  # r, then the multipliers
        for i in range(size):
            source = A[i] if i < n_eq else G[rows[i - n_eq]]
            for j in range(n):
                E[i, j] = source[j]
            if i < n_eq:
                y[i] = b[i]
            else:
                y[i] = qp.h_u[rows[i - n_eq]] if upper[rows[i - n_eq]] else qp.h_l[rows[i - n_eq]]
        S = np.empty((size, size))  # E P⁻¹ Eᵀ, and y = r + E P⁻¹ c
        for i in range(size):
            for j in range(n):
                y[i] += E[i, j] * p_inv[j] * c[j]
            for l in range(i + 1):
                s = 0.0
                for j in range(n):
                    s += E[i, j] * p_inv[j] * E[l, j]
                S[i, l] = S[l, i] = s
        if size and not cholesky(S, S):
            break
        cholesky_solve(S, y)
        for j in range(n):
            s = -c[j]
            for i in range(size):
                s += E[i, j] * y[i]
            x[j] = p_inv[j] * s
        g = np.empty(n_g)
        for i in range(n_g):
            s = 0.0
            for j in range(n):
                s += G[i, j] * x[j]
            g[i] = s
        settled = True
        broken = np.zeros(n_g, dtype=np.bool_)
        for i in range(n_g):
            if g[i] - qp.h_u[i] > 1e-9 or qp.h_l[i] - g[i] > 1e-9:
                broken[i] = True
                settled = False
        wrong = np.zeros(n_g, dtype=np.bool_)
        for i in range(rows.size):
            multiplier = -y[n_eq + i] if upper[rows[i]] else y[n_eq + i]
            if multiplier < -1e-9:
                wrong[rows[i]] = True
                settled = False
        if settled:
            qp.working[:] = working
            qp.kkt_steps[0] += 1
            return True
        for i in range(n_g):
            if broken[i]:
                upper[i] = g[i] > qp.h_u[i]
            working[i] = (working[i] and not wrong[i]) or broken[i]
    qp.working[:] = False
    return False


@njit(cache=True)
def qp_torques(qp, u):
    """u = G[:nu] x + h_act: the torques of the QP's solution."""
    G, x = qp.G, qp.x
    for i in range(u.size):
        s = qp.h_act[i]
        for j in range(x.size):
            s += G[i, j] * x[j]
        u[i] = s


@njit(cache=True)
def velocity_product(views):
    """Subtract each contact's J̇ q̇ (in its frame; geom2's point relative to geom1's) from its rows
    of efc_aref, between mj_step1 and mj_step2 (mjtraj.sim.simulation's docstring: why)."""
    fns, m, d, off = views.functions, views.m, views.d, views.offsets
    nv = views.qvel.size
    n = ints(d + off[NCON], 1)[0]
    contacts = read_pointer(d + off[CONTACT])
    aref = read_pointer(d + off[EFC_AREF])
    jdot = np.empty((3, nv))
    acc = np.empty(3)
    for i in range(n):
        con = contacts + off[SIZE] * i
        row = ints(con + off[EFC_ADDRESS], 1)[0]
        if row < 0:
            continue
        geoms = ints(con + off[GEOM], 2)
        pos = con + off[POS]
        acc[:] = 0.0
        for side in range(2):
            body = views.geom_body[geoms[side]]
            if body == 0:  # the world does not move
                continue
            call(
                fns[JAC_DOT], (pointer(m), pointer(d), pointer(address(jdot)), pointer(0), pointer(pos), np.int32(body))
            )
            sign = 1.0 if side == 1 else -1.0
            for a in range(3):
                s = 0.0
                for j in range(nv):
                    s += jdot[a, j] * views.qvel[j]
                acc[a] += sign * s
        frame = doubles(con + off[FRAME], 9)
        target = doubles(aref + 8 * row, 3)
        for a in range(3):
            target[a] -= frame[3 * a] * acc[0] + frame[3 * a + 1] * acc[1] + frame[3 * a + 2] * acc[2]


@njit(cache=True)
def _record_contacts(views, record, k) -> bool:
    """The contacts after the step and their forces (efc_force: normal, t1, t2; what
    mj_contactForce gives with elliptic cones and condim 3). False where the record is full."""
    d, off = views.d, views.offsets
    n = ints(d + off[NCON], 1)[0]
    count = record.count[0]
    if count + n > record.step.size:
        return False
    contacts = read_pointer(d + off[CONTACT])
    force = read_pointer(d + off[EFC_FORCE])
    for i in range(n):
        con = contacts + off[SIZE] * i
        row = ints(con + off[EFC_ADDRESS], 1)[0]
        if row < 0:
            continue
        j = record.count[0]
        record.step[j] = k
        _copy(record.geom[j], ints(con + off[GEOM], 2))
        _copy(record.pos[j], doubles(con + off[POS], 3))
        _copy(record.frame[j], doubles(con + off[FRAME], 9))
        _copy(record.force[j], doubles(force + 8 * row, 3))
        record.count[0] = j + 1
    return True


@njit(cache=True)
def advance(views, k, stop, entry, command, pd, qp, disturbance, record, with_velocity_product):
    """Steps k … stop - 1 (module docstring). Returns the step it stopped at and why (DONE,
    NEED_QP: the QP of step k is built and the fallback torques of pd are in ``command``;
    FULL: step k is done, its contacts not recorded)."""
    fns, m, d = views.functions, views.m, views.d
    nu = record.u.shape[1]
    u = np.empty(nu)
    q_read, v_read = np.empty(views.qpos.size), np.empty(views.qvel.size)
    while k < stop:
        if entry == START:
            call(fns[STEP1], (pointer(m), pointer(d)))
            if with_velocity_product:
                velocity_product(views)
            _copy(record.q[k], views.qpos)
            _copy(record.v[k], views.qvel)
            _copy(record.sites[k].ravel(), views.site_xpos.ravel())
            noisy = False
            if disturbance is not None:
                noisy = disturbance.noisy
            if noisy:
                _copy(q_read, views.qpos)
                _copy(v_read, views.qvel)
                for i in range(disturbance.qa.size):
                    views.qpos[disturbance.qa[i]] += disturbance.q_noise[k, i]
                    views.qvel[disturbance.va[i]] += disturbance.v_noise[k, i]
            if qp is None:
                pd_torques(pd, views, k, u)
            else:
                qp_build(qp, views, k)
                if active_set(qp):
                    qp_torques(qp, u)
                else:
                    pd_torques(pd, views, k, command)
                    if noisy:
                        _copy(views.qpos, q_read)
                        _copy(views.qvel, v_read)
                    return k, NEED_QP
            if noisy:
                _copy(views.qpos, q_read)
                _copy(views.qvel, v_read)
        elif entry == APPLY:
            _copy(u, command)
        if entry != RECORD:
            if disturbance is not None:
                _copy(disturbance.commands[k], u)
                acting = disturbance.commands[max(k - disturbance.delay, 0)]
                for i in range(nu):
                    u[i] = acting[i] + disturbance.u_noise[k, i]
                for a in range(3):
                    views.xfrc_applied[disturbance.base, a] = disturbance.force[a] if disturbance.push[k] else 0.0
            _copy(record.u[k], u)
            _copy(views.ctrl, u)  # MuJoCo clips it to ±u_max (simulation.contact_model)
            call(fns[STEP2], (pointer(m), pointer(d)))
        entry = START
        if not _record_contacts(views, record, k):
            return k, FULL
        k += 1
    return k, DONE


def views(m, d) -> Views:
    """The Views of a model and its data (mjc.Layout.check first where the layout is in doubt)."""
    layout = Layout.of_installed()
    fields = ("ncon", "contact", "efc_aref", "efc_force", "size", "pos", "frame", "geom", "efc_address")
    offsets = np.array([getattr(layout, f) for f in fields], dtype=np.int64)  # in the order of NCON ...
    return Views(
        m._address,
        d._address,
        functions(),
        offsets,
        m.geom_bodyid.astype(np.int64),
        d.qpos,
        d.qvel,
        d.qfrc_bias,
        d.qfrc_passive,
        d.xpos,
        d.xquat,
        d.xmat,
        d.site_xpos,
        d.ctrl,
        d.xfrc_applied,
    )


def empty_record(T: int, m, capacity: int) -> Record:
    """A Record for T steps of model m with room for ``capacity`` contacts."""
    return Record(
        np.empty((T, m.nq)),
        np.empty((T, m.nv)),
        np.empty((T, m.nsite, 3)),
        np.empty((T, m.nu)),
        np.zeros(1, dtype=np.int64),
        *_contact_arrays(capacity),
    )


def _contact_arrays(capacity: int):
    return (
        np.empty(capacity, dtype=np.int64),
        np.empty((capacity, 2), dtype=np.int32),
        np.empty((capacity, 3)),
        np.empty((capacity, 9)),
        np.empty((capacity, 3)),
    )


def grown(record: Record) -> Record:
    """The record with twice the room for contacts, what it holds kept."""
    arrays = _contact_arrays(2 * max(record.step.size, 1))
    for new, old in zip(arrays, record[5:], strict=True):
        new[: old.shape[0]] = old
    return record._replace(**dict(zip(Record._fields[5:], arrays, strict=True)))


def contacts(record: Record):
    """The recorded contacts: step (n,), geoms (n, 2), positions (n, 3), frames (n, 9), forces in
    the contact frame (n, 3: normal, t1, t2)."""
    n = int(record.count[0])
    return record.step[:n], record.geom[:n], record.pos[:n], record.frame[:n], record.force[:n]


def record_contacts(m, d) -> tuple:
    """The current contacts and their forces, as the loop records them after a step (``contacts``
    without the step)."""
    record = empty_record(1, m, max(d.ncon, 1))
    _record_contacts(views(m, d), record, 0)
    return contacts(record)[1:]


def add_velocity_product(m, d) -> None:
    """``velocity_product`` on a model and its data, between mj_step1 and mj_step2."""
    velocity_product(views(m, d))
