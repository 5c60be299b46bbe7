"""The findings of section III-B reproduced on the arm (Fig. 3 and 4), N = 4..10."""

import numpy as np
import pytest

from mjtraj.compare import compare


@pytest.fixture(scope="module")
def rows(arm_task):
    return compare(arm_task, list(range(4, 11)))


def _by(rows, method):
    return [r for r in rows if r["method"] == method]


def test_every_run_converges_and_reduced_never_leaves_the_domain(rows):
    assert all(r["status"] == "converged" for r in rows), [(r["phases"], r["method"], r["status"]) for r in rows]
    assert all(r["out_of_domain_evaluations"] == 0 for r in rows)


def test_reduced_path_violation_is_nil_at_every_n(rows):
    """Reduced: the path holds to ≤ 1e-9 m at every instant of the 10x denser grid (Fig. 4)."""
    assert max(r["path_violation"] for r in _by(rows, "reduced")) <= 1e-9


def test_full_path_violation_shrinks_as_n_grows(rows):
    """Full: the path holds only at knots; its violation decreases with N (Fig. 4)."""
    v = [r["path_violation"] for r in _by(rows, "full")]
    assert all(b < a for a, b in zip(v, v[1:], strict=False)), v
    assert v[0] > 1e-4 and v[-1] < v[0] / 10


def test_energies_of_the_two_formulations_are_close(rows):
    """Fig. 3 bottom: energies close; the full one no higher than it may be by violating the path."""
    for red, full in zip(_by(rows, "reduced"), _by(rows, "full"), strict=True):
        gap = (red["energy"] - full["energy"]) / red["energy"]
        assert abs(gap) < 1e-3, (red["phases"], gap)
    gaps = [r["energy"] - f["energy"] for r, f in zip(_by(rows, "reduced"), _by(rows, "full"), strict=True)]
    assert np.argmax(gaps) == 0, "the gap is largest for the fewest phases, where the path is violated most"


def test_parameter_counts(rows):
    for r in rows:
        assert r["n_params"] == (3 * r["phases"] - 2 if r["method"] == "reduced" else 6 * r["phases"] - 5)
