"""Contact dynamics of the planar biped: QP (14), the margin LP, physics and derivatives."""

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mjtraj.contact import GRAVITY, ContactDynamics, _independent
from mjtraj.ik.planar_leg import PlanarLeg
from mjtraj.model import load_robot

BIPED = Path(__file__).resolve().parents[1] / "assets" / "planar_biped" / "planar_biped.xml"
FEET = ("heel_l", "toe_l", "heel_r", "toe_r")


@pytest.fixture(scope="module")
def biped():
    return load_robot(BIPED)


def standing(pelvis=(0.05, 0.62, 0.05), ankles=((0.0, 0.06), (0.25, 0.06))):
    """A double-support posture with both feet flat on the floor (soles at z = 0)."""
    leg = PlanarLeg(0.3, 0.3)
    x, z, theta = pelvis
    q = np.zeros(9)
    q[:3] = pelvis
    for k, ankle in enumerate(ankles):
        p = np.array([ankle]) - np.array([[x, z]])
        q[3 + 3 * k : 6 + 3 * k] = leg.inverse(p, np.array([theta]), np.array([0.0]))[0]
    return q


def central_differences(contact, q, v, a, caps=None, step=1e-6):
    """f, u and t* of QP (14) differentiated along each of the 27 directions (q, q̇, q̈) by
    central differences: {"f": (8, 27), "u": (6, 27), "t": (27,)}."""
    x = np.concatenate([q, v, a])
    fd = {"f": np.zeros((8, 27)), "u": np.zeros((6, 27)), "t": np.zeros(27)}
    for k in range(27):
        e = np.zeros(27)
        e[k] = step
        plus = contact.solve(*(x + e).reshape(3, 1, 9), derivatives=False, caps=caps)
        minus = contact.solve(*(x - e).reshape(3, 1, 9), derivatives=False, caps=caps)
        fd["f"][:, k] = (plus.f[0] - minus.f[0]) / (2 * step)
        fd["u"][:, k] = (plus.u[0] - minus.u[0]) / (2 * step)
        fd["t"][k] = (plus.margin[0] - minus.margin[0]) / (2 * step)
    return fd


def test_static_double_support_carries_the_weight(biped):
    """At rest the vertical forces sum to m g (1e-9 relative) and the horizontal ones to zero."""
    contact = ContactDynamics(biped, FEET, mu=0.8)
    q = standing()
    sol = contact.solve(q[None], np.zeros((1, 9)), np.zeros((1, 9)), derivatives=False)
    f = sol.f[0].reshape(4, 2)
    weight = biped.total_mass * GRAVITY
    assert f[:, 1].sum() == pytest.approx(weight, rel=1e-9)
    assert abs(f[:, 0].sum()) < 1e-9 * weight
    assert sol.margin[0] < 0 and np.all(f[:, 1] >= -1e-9)
    p, _, _ = contact.jacobians(q[None])
    np.testing.assert_allclose(p[0].reshape(4, 2)[:, 1], 0.0, atol=1e-12)  # every point on the floor


def test_net_contact_force_is_mass_times_com_acceleration_minus_gravity(biped, rng):
    """In motion: Σ f = m (a_com - g), with a_com from pinocchio's centre-of-mass dynamics."""
    contact = ContactDynamics(biped, FEET, mu=0.8)
    q = standing()
    # a motion that keeps both feet fixed: pelvis velocity/acceleration through the leg IK
    v, a = np.zeros(9), np.zeros(9)
    _, J, _ = contact.jacobians(q[None])
    null = np.linalg.svd(J[0])[2][-3:]  # velocities that move no contact point
    v, a = null.T @ rng.normal(0, 0.3, 3), null.T @ rng.normal(0, 1.0, 3)
    sol = contact.solve(q[None], v[None], a[None], derivatives=False)
    model, data = biped.pin_model, biped.pin_model.createData()
    pin.centerOfMass(model, data, q, v, a)
    f = sol.f[0].reshape(4, 2).sum(axis=0)
    m = biped.total_mass
    # the feet's own accelerations are nonzero only through J̇ v, so compare with the exact rate
    # of the total momentum: Σ f + m g = m a_com
    np.testing.assert_allclose(f, m * (data.acom[0][[0, 2]] - np.array([0.0, -GRAVITY])), rtol=1e-8, atol=1e-7)


def test_derivatives_match_central_differences(biped, rng):
    """df, du and dt*/d(q, q̇, q̈) against central differences at a state where (14) is feasible.

    The QPs run at 1e-12 here so that the differences resolve f along a foot's heel-toe squeeze."""
    contact = ContactDynamics(biped, FEET, mu=0.8, f_min=5.0, settings={"eps_abs": 1e-12, "eps_rel": 1e-12})
    q = standing()
    v, a = rng.normal(0, 0.2, 9), rng.normal(0, 0.5, 9)
    sol = contact.solve(q[None], v[None], a[None])
    assert sol.margin[0] < 0
    fd = central_differences(contact, q, v, a)
    scale = biped.total_mass * GRAVITY
    # f along a foot's heel-toe squeeze is fixed by ρ alone: the differences carry the QP's
    # tolerance / ρ there, hence the looser check on f than on u
    np.testing.assert_allclose(sol.df[0], fd["f"], atol=5e-4 * scale)
    np.testing.assert_allclose(sol.du[0], fd["u"], atol=2e-7 * scale)
    # t* comes from the LP with a 1e-5 quadratic term: the envelope theorem is exact to that
    np.testing.assert_allclose(sol.dmargin[0], fd["t"], atol=1e-3)


def test_infeasible_friction_is_a_positive_margin_not_a_crash(biped):
    """With μ = 0.01 a leaning posture cannot be held: t* > 0, and u is still finite."""
    contact = ContactDynamics(biped, FEET, mu=0.01)
    q = standing(pelvis=(0.05, 0.62, 0.0))
    a = np.zeros(9)
    a[0] = 3.0  # a horizontal push needs friction
    _, J, _ = contact.jacobians(q[None])
    null = np.linalg.svd(J[0])[2][-3:]
    a = null.T @ (null @ a)
    sol = contact.solve(q[None], np.zeros((1, 9)), a[None])
    assert sol.margin[0] > 0 and np.all(np.isfinite(sol.u))


def test_a_load_cap_holds_and_keeps_the_derivatives_right(biped, rng):
    """A cap on the right foot's load (a walk's weight transfer): Σ f_z(right) ≤ cap where it
    binds, the rest carried by the left foot, and df, du still match central differences."""
    settings = {"eps_abs": 1e-12, "eps_rel": 1e-12}
    free = ContactDynamics(biped, FEET, mu=0.8, f_min=5.0, settings=settings)
    capped = ContactDynamics(biped, FEET, mu=0.8, f_min=5.0, settings=settings, load_groups=((2, 3),))
    q = standing()
    v, a = rng.normal(0, 0.2, 9), rng.normal(0, 0.5, 9)
    unconstrained = free.solve(q[None], v[None], a[None], derivatives=False).f[0].reshape(4, 2)
    cap = 0.5 * unconstrained[2:, 1].sum()
    caps = np.array([[cap]])
    sol = capped.solve(q[None], v[None], a[None], caps=caps)
    f = sol.f[0].reshape(4, 2)
    assert f[2:, 1].sum() == pytest.approx(cap, rel=1e-8)  # it binds
    np.testing.assert_allclose(f.sum(axis=0), unconstrained.sum(axis=0), rtol=1e-8)  # same net force
    assert sol.margin[0] < 0
    fd = central_differences(capped, q, v, a, caps=caps)
    np.testing.assert_allclose(sol.du[0], fd["u"], atol=2e-7 * biped.total_mass * GRAVITY)


def test_a_vertex_of_the_feasible_set_gives_finite_derivatives(biped):
    """A state of the full walking cycle's second double support (steps = 2) where (14) is only
    just feasible (t* = -4e-6): more rows are active than f has unknowns, and with all of them
    the KKT solve gave du of 1e17, which made the SQP's QP fail. From independent rows: bounded."""
    contact = ContactDynamics(biped, FEET, mu=0.8, f_min=10.0, load_groups=((0, 1), (2, 3)))
    q = np.array(
        [
            0.47785407712091288,
            0.60512454814380445,
            -1.1671543735058757e-04,
            0.59400912513489679,
            -0.74692713199004224,
            0.15303472229249593,
            -0.016402667112391800,
            -0.59770921849815495,
            0.61422860104789745,
        ]
    )
    v = np.array(
        [
            0.6355626366444059,
            0.009224550708284185,
            0.07952475724583793,
            -0.5996047203622547,
            -1.1873912879618256,
            1.7074712510782422,
            -2.2938353233999185,
            2.3311291969753207,
            -0.11681863082124,
        ]
    )
    a = np.array(
        [
            2.24134927293793,
            -4.115376435656038,
            7.616138449815732,
            6.079700603581556,
            -33.03679159636515,
            19.340952542967862,
            -2.573133463040798,
            -20.464025570591634,
            15.4210205838167,
        ]
    )
    caps = np.array([[940.2761000000002, 160.38110000000003]])
    sol = contact.solve(q[None], v[None], a[None], caps=caps)
    assert -1e-4 < sol.margin[0] < 0
    assert np.all(np.isfinite(sol.du)) and np.abs(sol.du).max() < 1e4


def test_the_rows_kept_are_a_largest_independent_set_taken_by_decreasing_multiplier(rng):
    """_independent on a batch: rows in general position kept whole; a row that repeats a
    larger multiplier's row, or a combination of such rows and the balance rows, dropped; a
    vertex with more active rows than unknowns keeps as many as the unknowns allow."""
    n, ne = 6, 2
    E = rng.normal(size=(3, ne, n))
    G = rng.normal(size=(3, 9, n))
    z = rng.uniform(1.0, 2.0, size=(3, 9))
    active = np.zeros((3, 9), dtype=bool)
    active[0, [0, 2, 5]] = True  # independent
    active[1, [1, 3, 4, 6]] = True
    G[1, 4] = 2.0 * G[1, 1] - 3.0 * E[1, 0]  # dependent on a larger multiplier's row and E
    z[1, 1], z[1, 4] = 5.0, 0.5
    G[1, 6] = -G[1, 3]  # the same facet reversed; its multiplier larger: 3 is the one dropped
    z[1, 6], z[1, 3] = 4.0, 1.5
    active[2] = True  # nine rows and two balance rows for six unknowns
    keep = _independent(E, G, z, active)
    assert keep[0].tolist() == active[0].tolist()
    assert np.flatnonzero(keep[1]).tolist() == [1, 6]
    assert keep[2].sum() == n - ne and not (keep & ~active).any()
    first = np.argsort(-z[2])[: n - ne]  # in general position the largest multipliers' rows
    assert np.flatnonzero(keep[2]).tolist() == sorted(first.tolist())
    for b in range(3):
        stack = np.vstack([E[b], G[b, keep[b]]])
        assert np.linalg.matrix_rank(stack) == stack.shape[0]


def test_derivatives_where_the_envelope_binds_match_central_differences(biped, rng):
    """With the most loaded motor's u_max just under the torque (14) gives it freely, its row
    of the envelope (25) binds (double support moves load between the feet to meet it): df, du
    and dt* still match central differences, through that row's dependence on q, q̇ and q̈."""
    settings = {"eps_abs": 1e-12, "eps_rel": 1e-12}
    q = standing()
    v, a = rng.normal(0, 0.2, 9), rng.normal(0, 0.5, 9)
    free = ContactDynamics(biped, FEET, mu=0.8, f_min=5.0, settings=settings)
    sol = free.solve(q[None], v[None], a[None], derivatives=False)
    j = int(np.argmax(np.abs(sol.u[0]) / biped.motors.torque_max))
    motors = biped.motors
    # (25) at the motor's speed: |u| / u_max + |θ̇| / θ̇_max ≤ 1; make it bind at 97 % of |u|
    speed = abs(v[biped.actuated_v_index[j]]) / motors.speed_max[j]
    torque_max = motors.torque_max.copy()
    torque_max[j] = 0.97 * abs(sol.u[0, j]) / (1.0 - speed)
    tight = dataclasses.replace(biped, motors=dataclasses.replace(motors, torque_max=torque_max))
    contact = ContactDynamics(tight, FEET, mu=0.8, f_min=5.0, settings=settings)
    sol = contact.solve(q[None], v[None], a[None])
    assert sol.margin[0] < 0
    u = sol.u[0, j]
    assert abs(u) / torque_max[j] + speed == pytest.approx(1.0, abs=1e-9)  # it binds
    fd = central_differences(contact, q, v, a)
    scale = biped.total_mass * GRAVITY
    np.testing.assert_allclose(sol.df[0], fd["f"], atol=5e-4 * scale)
    np.testing.assert_allclose(sol.du[0], fd["u"], atol=2e-7 * scale)
    np.testing.assert_allclose(sol.dmargin[0], fd["t"], atol=1e-3)


def _no_dual_active_set(*args):
    """The contact model's dual active-set method turned off: every QP it would take left to piqp."""
    count = args[4].shape[0]
    return [None] * count, np.zeros(count, dtype=bool)


def test_the_active_set_warm_start_gives_the_interior_point_solution(biped, rng, monkeypatch):
    """A second call at nearby states first tries each sample's last active sets (an exact KKT
    solve, kept only where it is the optimum): forces, torques, margins and their derivatives
    equal those of a model that solves every QP by piqp afresh (both without the dual active-set
    method, whose sets differ from piqp's at a degenerate optimum, and so the derivatives there)."""
    from mjtraj import contact as contact_module

    q0 = standing(pelvis=(0.2, 0.58, 0.05))  # over the front foot: with f_min = 80 N, rows bind
    q = q0 + rng.normal(0, 0.01, (4, 9))
    v, a = rng.normal(0, 0.2, (4, 9)), rng.normal(0, 0.5, (4, 9))
    # piqp's solutions throughout (the dual active-set method's KKT solves would count as kept)
    monkeypatch.setattr(contact_module, "_on_dual_active_set", _no_dual_active_set)
    warm = ContactDynamics(biped, FEET, mu=0.8, f_min=80.0)
    warm.solve(q, v, a)
    kept = []
    exact = contact_module._on_active_sets

    def spy(P, q, A, b, G, h, rows, *rest):
        out = exact(P, q, A, b, G, h, rows, *rest)
        kept.extend(sol for r, sol in zip(rows, out, strict=True) if r is not None and r.size)
        return out

    monkeypatch.setattr(contact_module, "_on_active_sets", spy)
    moved = q + rng.normal(0, 1e-4, q.shape)
    got = warm.solve(moved, v, a)
    assert any(k is not None for k in kept)  # the last active sets served some samples
    assert np.all(got.margin < 0)  # (14) feasible at every sample
    fresh = ContactDynamics(biped, FEET, mu=0.8, f_min=80.0).solve(moved, v, a)
    scale = biped.total_mass * GRAVITY
    for name in ("f", "u", "df", "du"):
        np.testing.assert_allclose(getattr(got, name), getattr(fresh, name), atol=1e-7 * scale)
    np.testing.assert_allclose(got.margin, fresh.margin, atol=1e-9)
    np.testing.assert_allclose(got.dmargin, fresh.dmargin, atol=1e-6)


def test_an_active_set_that_is_not_the_optimum_is_refused():
    """min ½‖x‖² - x₀ s.t. x₀ ≤ 0.5, x₁ ≤ 1: the first row is active (x₀ = 0.5, z = 0.5). With
    the second row as well its multiplier would be negative; without the first, x₀ = 1 breaks
    it: both guesses are refused, the right one gives the optimum."""
    from mjtraj.contact import _on_active_sets

    def _on_active_set(P, q, A, b, G, h, rows):
        return _on_active_sets(P, q, A[None], b[None], G[None], h[None], [rows])[0]

    P, q, A, b = np.eye(2), np.array([-1.0, 0.0]), np.zeros((0, 2)), np.zeros(0)
    G, h = np.eye(2), np.array([0.5, 1.0])
    right = _on_active_set(P, q, A, b, G, h, np.array([0]))
    np.testing.assert_allclose(right.x, [0.5, 0.0])
    np.testing.assert_allclose(right.z, [0.5, 0.0])
    assert _on_active_set(P, q, A, b, G, h, np.array([0, 1])) is None
    assert _on_active_set(P, q, A, b, G, h, np.array([1])) is None
    # more active rows than unknowns (a degenerate vertex): the KKT system is singular, not tried
    G3, h3 = np.vstack([G, [[1.0, 1.0]]]), np.array([0.5, 1.0, 1.5])
    assert _on_active_set(P, q, A, b, G3, h3, np.array([0, 1, 2])) is None


def test_a_batch_shared_or_per_problem_reaches_one_compiled_kernel():
    """A batch's P and q shared (broadcast) or per problem, views or copies: the kernels get one
    layout (mjtraj.linalg.stacked), so numba compiles each once (every mix of writable and
    read-only arguments would be a compile of its own, seconds each on a fresh install)."""
    from mjtraj.contact import _on_active_sets
    from mjtraj.linalg import kkt_on_rows

    P, q = np.eye(2), np.array([-1.0, 0.0])
    A, b = np.zeros((2, 0, 2)), np.zeros((2, 0))
    G, h = np.stack([np.eye(2)] * 2), np.array([[0.5, 1.0], [0.5, 1.0]])
    rows = [np.array([0]), np.array([0])]
    shared = _on_active_sets(P, q, A, b, G, h, rows)
    each = _on_active_sets(np.stack([P, P]), np.stack([q, q]), A, b, G, h, rows)
    for one, other in zip(shared, each, strict=True):
        np.testing.assert_allclose(one.x, [0.5, 0.0])
        np.testing.assert_array_equal(one.x, other.x)
    assert len(kkt_on_rows.signatures) == 1, kkt_on_rows.signatures


def test_the_dual_active_set_method_gives_the_interior_point_solution(biped, rng, monkeypatch):
    """Where no last active set serves, QP (14) and the margin LP go to the dual active-set method
    (and the KKT system on the active set it finds): forces, torques, margins and derivatives equal
    those of a model that hands every such QP to piqp."""
    from mjtraj import contact as contact_module

    q = standing(pelvis=(0.2, 0.58, 0.05)) + rng.normal(0, 0.01, (6, 9))  # f_min = 80 N: rows bind
    v, a = rng.normal(0, 0.2, (6, 9)), rng.normal(0, 0.5, (6, 9))
    solved = []
    dual = contact_module._on_dual_active_set

    def spy(*args):
        out = dual(*args)
        solved.extend(sol for sol in out[0] if sol is not None)
        return out

    monkeypatch.setattr(contact_module, "_on_dual_active_set", spy)
    got = ContactDynamics(biped, FEET, mu=0.8, f_min=80.0).solve(q, v, a)
    assert len(solved) >= q.shape[0]  # every sample's LP at least
    monkeypatch.setattr(contact_module, "_on_dual_active_set", _no_dual_active_set)
    piqp = ContactDynamics(biped, FEET, mu=0.8, f_min=80.0).solve(q, v, a)
    assert np.all(got.margin < 0)
    scale = biped.total_mass * GRAVITY
    for name in ("f", "u", "df", "du"):
        np.testing.assert_allclose(getattr(got, name), getattr(piqp, name), atol=1e-7 * scale)
    np.testing.assert_allclose(got.margin, piqp.margin, atol=1e-9)
    np.testing.assert_allclose(got.dmargin, piqp.dmargin, atol=1e-6)
