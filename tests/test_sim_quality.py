"""Grasp wrench space, epsilon and volume against analytic values and an independent
brute-force facet enumeration (every 6-subset of wrenches spanning a supporting hyperplane),
which shares no code with the qhull-based implementation; the expanding-polytope epsilon
(``volume=False``) against both and against the full hull on random grasps."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from handbridge.errors import SimulationError
from handbridge.sim.epsilon import EPA_TOLERANCE, epsilon_search
from handbridge.sim.quality import (
    NO_CLOSURE,
    contact_wrenches,
    grasp_quality,
    merge_contacts,
    tangent_bases,
    wrench_space_quality,
)


def brute_force_quality(w: np.ndarray, tol: float = 1e-9) -> tuple[float, float]:
    """(epsilon, volume) of conv(w) by enumerating all 6-subsets, independent of qhull.

    A subset spans a facet hyperplane a.x = 1 when every wrench has a.x <= 1 (origin inside
    then gives a.x <= 1 for the interior side); the facet's distance to the origin is 1/|a|.
    For points in general position each facet is exactly one simplex, and the hull's volume
    is the sum of the cones from the origin over them, |det| / 6!.
    """
    subsets = np.array(list(itertools.combinations(range(len(w)), 6)))
    eps, volume = np.inf, 0.0
    for chunk in np.array_split(subsets, max(1, len(subsets) // 50000)):
        mats = w[chunk]  # (c, 6, 6), rows are points
        det = np.linalg.det(mats)
        ok = np.abs(det) > 1e-14
        mats, det = mats[ok], det[ok]
        a = np.linalg.solve(mats, np.ones((len(mats), 6, 1)))[..., 0]  # (c, 6)
        support = (a @ w.T).max(axis=1)
        facet = support <= 1.0 + tol
        if np.any(facet):
            eps = min(eps, float(np.min(1.0 / np.linalg.norm(a[facet], axis=1))))
            volume += float(np.sum(np.abs(det[facet]))) / math.factorial(6)
    return eps, volume


def sphere_contacts(directions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    return radius * d, -d


def test_cross_polytope_analytic():
    w = np.concatenate([np.eye(6), -np.eye(6)])
    q = wrench_space_quality(w)
    assert q.force_closure
    assert q.epsilon == pytest.approx(1 / math.sqrt(6), rel=1e-9)
    assert q.volume == pytest.approx(2**6 / math.factorial(6), rel=1e-9)
    fast = wrench_space_quality(w, volume=False)
    assert fast.force_closure and math.isnan(fast.volume)
    assert fast.epsilon == pytest.approx(1 / math.sqrt(6), rel=1e-12)


def test_shifted_hypercube_analytic():
    corners = np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
    w = corners + np.array([0.5, 0, 0, 0, 0, 0])
    q = wrench_space_quality(w)
    assert q.epsilon == pytest.approx(0.5, rel=1e-9)
    assert q.volume == pytest.approx(64.0, rel=1e-9)
    assert wrench_space_quality(w, volume=False).epsilon == pytest.approx(0.5, rel=1e-12)
    # Shifted by more than the half-width, the origin leaves the hull: no closure.
    outside = corners + np.array([0, 0, 0, 1.2, 0, 0])
    assert wrench_space_quality(outside) == NO_CLOSURE
    assert wrench_space_quality(outside, volume=False) == NO_CLOSURE
    # The search still measures how far outside: the nearest facet is 0.2 beyond.
    assert epsilon_search(outside).epsilon == pytest.approx(-0.2, rel=1e-12)


def test_single_contact_wrenches_analytic():
    # Contact on the -x face of an object centred at the origin, pushing +x, mu = 0.5.
    w = contact_wrenches([[-0.05, 0.0, 0.0]], [[2.0, 0.0, 0.0]], 0.5, [0, 0, 0], 0.1, edges=8)
    assert w.shape == (8, 6)
    np.testing.assert_allclose(w[:, 0], 1.0)  # unit normal force on every edge
    np.testing.assert_allclose(np.hypot(w[:, 1], w[:, 2]), 0.5)  # on the cone's rim
    # torque = p x f / L = (0, 0.05 fz, -0.05 fy) / 0.1
    np.testing.assert_allclose(w[:, 3], 0.0, atol=1e-15)
    np.testing.assert_allclose(w[:, 4], 0.5 * w[:, 2])
    np.testing.assert_allclose(w[:, 5], -0.5 * w[:, 1])
    # The 8 edges are evenly spaced around the rim.
    ang = np.sort(np.mod(np.arctan2(w[:, 2], w[:, 1]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(ang), np.pi / 4, atol=1e-12)


def numpy_wrenches(p, n, mu, c, length, edges, torsion):
    """The former numpy formulation of `contact_wrenches` (reference for the kernel)."""
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    t1, t2 = tangent_bases(n)
    theta = 2.0 * np.pi * np.arange(edges) / edges
    rim = np.cos(theta)[None, :, None] * t1[:, None] + np.sin(theta)[None, :, None] * t2[:, None]
    forces = n[:, None, :] + np.asarray(mu)[:, None, None] * rim
    torques = np.cross((p - c)[:, None, :], forces) / length
    w = np.concatenate([forces, torques], axis=2)
    if torsion > 0:
        spin_t = (np.cross(p - c, n) / length)[:, None, :] + np.array([1.0, -1.0])[
            None, :, None
        ] * (torsion / length) * n[:, None, :]
        spin = np.concatenate([np.broadcast_to(n[:, None, :], (len(n), 2, 3)), spin_t], axis=2)
        w = np.concatenate([w, spin], axis=1)
    return w.reshape(-1, 6)


@pytest.mark.parametrize(("edges", "torsion"), [(8, 0.0), (5, 0.003)])
def test_compiled_wrenches_equal_the_numpy_formulation(rng, edges, torsion):
    p = rng.normal(scale=0.03, size=(9, 3))
    n = rng.normal(size=(9, 3))
    n[0] = [0, 0, -2.0]  # axis-aligned normals pick their helper axis by a tie
    mu = rng.uniform(0, 1, 9)
    c = rng.normal(scale=0.01, size=3)
    got = contact_wrenches(p, n, mu, c, 0.04, edges=edges, torsion=torsion)
    np.testing.assert_allclose(got, numpy_wrenches(p, n, mu, c, 0.04, edges, torsion), atol=1e-14)


def test_tangent_bases_orthonormal(rng):
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t1, t2 = tangent_bases(n)
    frames = np.stack([t1, t2, n], axis=2)
    np.testing.assert_allclose(
        frames.transpose(0, 2, 1) @ frames, np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(frames), 1.0)


def test_two_opposing_point_contacts_on_box_have_no_closure():
    # Textbook: two hard frictional point contacts cannot resist torque about the line
    # joining them, so the wrench space is 5-D and epsilon is 0.
    a = 0.03
    pts, nrm = [[-a, 0, 0], [a, 0, 0]], [[1, 0, 0], [-1, 0, 0]]
    w = contact_wrenches(pts, nrm, 0.5, [0, 0, 0], a)
    np.testing.assert_allclose(w[:, 3], 0.0, atol=1e-15)  # no torque about x at all
    assert np.linalg.matrix_rank(w) == 5
    assert grasp_quality(pts, nrm, 0.5, [0, 0, 0], a) == NO_CLOSURE
    assert grasp_quality(pts, nrm, 0.5, [0, 0, 0], a, volume=False) == NO_CLOSURE
    assert epsilon_search(w).status == "flat"


@pytest.mark.parametrize("mu", [0.3, 0.8])
def test_two_opposing_soft_contacts_on_box_match_brute_force(mu):
    # Soft fingers (torsional friction) close the missing torque: force closure.
    a, torsion = 0.03, 0.005
    pts, nrm = [[-a, 0, 0], [a, 0, 0]], [[1, 0, 0], [-1, 0, 0]]
    q = grasp_quality(pts, nrm, mu, [0, 0, 0], a, torsion=torsion)
    w = contact_wrenches(pts, nrm, mu, [0, 0, 0], a, torsion=torsion)
    eps, _ = brute_force_quality(w)
    assert q.force_closure
    assert q.epsilon == pytest.approx(eps, rel=1e-7)
    fast = grasp_quality(pts, nrm, mu, [0, 0, 0], a, torsion=torsion, volume=False)
    assert fast.force_closure
    assert fast.epsilon == pytest.approx(q.epsilon, rel=1e-10)
    # Analytic bound: the wrench -e_x direction (pull +x / push -x) is resisted only by
    # the second contact's unit normal force, so epsilon <= 1; torsion bounds it by
    # torsion / a about the x axis.
    assert q.epsilon <= min(1.0, torsion / a) + 1e-12
    # Friction helps: more friction, larger epsilon.
    assert grasp_quality(pts, nrm, mu + 0.2, [0, 0, 0], a, torsion=torsion).epsilon > q.epsilon


@pytest.mark.parametrize(
    ("name", "directions"),
    [
        ("three", np.array([[np.cos(t), np.sin(t), 0.0] for t in 2 * np.pi * np.arange(3) / 3])),
        ("four", np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)),
    ],
)
def test_fingers_on_sphere_match_brute_force(name, directions):
    pts, nrm = sphere_contacts(directions, 0.04)
    q = grasp_quality(pts, nrm, 0.5, [0, 0, 0], 0.04)
    eps, _ = brute_force_quality(contact_wrenches(pts, nrm, 0.5, [0, 0, 0], 0.04))
    assert q.force_closure, name
    assert q.epsilon == pytest.approx(eps, rel=1e-7)
    assert grasp_quality(pts, nrm, 0.5, [0, 0, 0], 0.04, volume=False).epsilon == pytest.approx(
        q.epsilon, rel=1e-10
    )
    # On a sphere the normal forces pass through the centre: frictionless fingers have
    # no torque at all, so no closure, whatever their number.
    assert grasp_quality(pts, nrm, 0.0, [0, 0, 0], 0.04) == NO_CLOSURE
    assert grasp_quality(pts, nrm, 0.0, [0, 0, 0], 0.04, volume=False) == NO_CLOSURE


def test_four_fingers_beat_three_on_sphere():
    three = np.array([[np.cos(t), np.sin(t), 0.0] for t in 2 * np.pi * np.arange(3) / 3])
    four = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    q3 = grasp_quality(*sphere_contacts(three, 0.04), 0.5, [0, 0, 0], 0.04)
    q4 = grasp_quality(*sphere_contacts(four, 0.04), 0.5, [0, 0, 0], 0.04)
    assert q4.epsilon > q3.epsilon
    assert q4.volume > q3.volume


def test_volume_matches_brute_force_in_general_position(rng):
    # Perturbed grasp wrenches are in general position (simplicial facets), where the
    # brute-force cone sum gives the exact volume.
    tetra = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    pts, nrm = sphere_contacts(tetra + rng.normal(scale=0.2, size=(4, 3)), 0.04)
    w = contact_wrenches(pts, nrm, 0.6, [0, 0, 0], 0.04, edges=4)
    w = w + rng.normal(scale=1e-3, size=w.shape)
    q = wrench_space_quality(w)
    eps, vol = brute_force_quality(w)
    assert q.force_closure
    assert q.epsilon == pytest.approx(eps, rel=1e-7)
    assert q.volume == pytest.approx(vol, rel=1e-7)


def test_no_closure_cases():
    # All contacts on the top face pushing down: nothing resists an upward push.
    top = np.array([[x, y, 0.025] for x in (-0.02, 0.02) for y in (-0.02, 0.02)])
    down = np.tile([0.0, 0.0, -1.0], (4, 1))
    assert grasp_quality(top, down, 0.8, [0, 0, 0], 0.035) == NO_CLOSURE
    assert grasp_quality(top, down, 0.8, [0, 0, 0], 0.035, volume=False) == NO_CLOSURE
    # No contacts, one contact.
    assert grasp_quality(np.zeros((0, 3)), np.zeros((0, 3)), 0.5, [0, 0, 0], 0.03) == NO_CLOSURE
    assert grasp_quality([[0, 0, 0.03]], [[0, 0, -1]], 0.5, [0, 0, 0], 0.03) == NO_CLOSURE


def random_grasp(rng: np.random.Generator, k: int) -> np.ndarray:
    """Edge wrenches of k contacts on a sphere, a cylinder or a box, with random friction
    (some of them in force closure, some not)."""
    shape = rng.integers(3)
    if shape == 0:  # sphere: points on the surface, normals to the centre
        d = rng.normal(size=(k, 3))
        pts, nrm = sphere_contacts(d, 0.04)
    elif shape == 1:  # cylinder along z: radial normals
        t = rng.uniform(0, 2 * np.pi, k)
        pts = np.column_stack([0.03 * np.cos(t), 0.03 * np.sin(t), rng.uniform(-0.05, 0.05, k)])
        nrm = -np.column_stack([np.cos(t), np.sin(t), np.zeros(k)])
    else:  # box: points on random faces, the face normals (exactly parallel normals)
        axis, side = rng.integers(3, size=k), rng.choice([-1.0, 1.0], size=k)
        pts = rng.uniform(-0.02, 0.02, size=(k, 3))
        pts[np.arange(k), axis] = 0.025 * side
        nrm = np.zeros((k, 3))
        nrm[np.arange(k), axis] = -side
    mu = rng.uniform(0.2, 1.0, k)
    torsion = float(rng.choice([0.0, 0.004]))
    return contact_wrenches(pts, nrm, mu, [0, 0, 0], 0.05, torsion=torsion)


def test_expanding_polytope_matches_the_hull_on_random_grasps(rng):
    closures = 0
    for trial in range(60):
        w = random_grasp(rng, int(rng.integers(2, 9)))
        hull, fast = wrench_space_quality(w), wrench_space_quality(w, volume=False)
        assert fast.force_closure == hull.force_closure, trial
        assert fast.epsilon == pytest.approx(hull.epsilon, rel=1e-9, abs=1e-12), trial
        closures += hull.force_closure
        search = epsilon_search(w)
        if search.status == "ok" and hull.force_closure:
            assert search.epsilon <= hull.epsilon + 1e-12 <= search.upper + 2e-12
            assert search.upper - search.epsilon <= EPA_TOLERANCE * np.abs(w).max()
    assert 10 <= closures <= 50  # both outcomes are exercised


def test_expanding_polytope_with_repeated_wrenches(rng):
    # MuJoCo reports one patch several times: duplicate and near-duplicate contacts.
    three = np.array([[np.cos(t), np.sin(t), 0.2] for t in 2 * np.pi * np.arange(3) / 3])
    p, n = sphere_contacts(three, 0.04)
    w = contact_wrenches(p, n, 0.5, [0, 0, 0], 0.04)
    twice = np.concatenate([w, w, w + rng.normal(scale=1e-13, size=w.shape)])
    ref = wrench_space_quality(w)
    assert ref.force_closure
    assert wrench_space_quality(twice, volume=False).epsilon == pytest.approx(ref.epsilon, rel=1e-9)


def test_epsilon_search_rejects_bad_input():
    with pytest.raises(SimulationError, match=r"7\.\.4095 finite wrenches; got 3"):
        epsilon_search(np.eye(6)[:3])
    with pytest.raises(SimulationError, match=r"\(m, 6\)"):
        epsilon_search(np.zeros((10, 5)))


def test_length_scaling_is_unit_free():
    three = np.array([[np.cos(t), np.sin(t), 0.3] for t in 2 * np.pi * np.arange(3) / 3])
    p, n = sphere_contacts(three, 0.04)
    q_m = grasp_quality(p, n, 0.5, [0, 0, 0], 0.04)
    q_mm = grasp_quality(p * 1000, n, 0.5, [0, 0, 0], 40.0)
    assert q_mm.epsilon == pytest.approx(q_m.epsilon, rel=1e-9)
    assert q_mm.volume == pytest.approx(q_m.volume, rel=1e-9)


def test_bad_inputs_raise():
    with pytest.raises(SimulationError, match=r"\(k, 3\)"):
        grasp_quality(np.zeros((2, 2)), np.zeros((2, 2)), 0.5, [0, 0, 0], 0.03)
    with pytest.raises(SimulationError, match="non-zero"):
        grasp_quality([[0, 0, 0.03]], [[0, 0, 0]], 0.5, [0, 0, 0], 0.03)
    with pytest.raises(SimulationError, match="friction"):
        grasp_quality([[0, 0, 0.03]], [[0, 0, -1]], -0.1, [0, 0, 0], 0.03)
    with pytest.raises(SimulationError, match="NaN"):
        grasp_quality([[0, np.nan, 0.03]], [[0, 0, -1]], 0.5, [0, 0, 0], 0.03)
    with pytest.raises(SimulationError, match="edges"):
        contact_wrenches([[0, 0, 0.03]], [[0, 0, -1]], 0.5, [0, 0, 0], 0.03, edges=2)
    with pytest.raises(SimulationError, match="length"):
        contact_wrenches([[0, 0, 0.03]], [[0, 0, -1]], 0.5, [0, 0, 0], 0.0)
    with pytest.raises(SimulationError, match=r"\(m, 6\)"):
        wrench_space_quality(np.zeros((10, 5)))


def test_merge_contacts_joins_repeats_of_one_patch():
    # Body 0: four contacts of one box-box patch (2 mm apart) and one 20 mm away; body 1:
    # one contact at the same place as body 0's patch (another finger: kept apart).
    pts = np.array(
        [[0, 0, 0], [0.002, 0, 0], [0, 0.002, 0], [0.002, 0.002, 0], [0.02, 0, 0], [0, 0, 0]]
    )
    nrm = np.tile([0.0, 0.0, -1.0], (6, 1))
    nrm[1] = [0.0, 0.1, -1.0]
    merged = merge_contacts(pts, nrm, [0.4, 0.6, 0.5, 0.5, 0.5, 0.9], [0, 0, 0, 0, 0, 1], 0.005)
    np.testing.assert_array_equal(merged.counts, [4, 1, 1])
    np.testing.assert_allclose(merged.points[0], [0.001, 0.001, 0.0])
    np.testing.assert_allclose(np.linalg.norm(merged.normals, axis=1), 1.0)
    assert merged.normals[0, 1] > 0  # the tilted normal counts in the mean
    np.testing.assert_allclose(merged.mu, [0.5, 0.5, 0.9])
    # No chaining: contacts 4 mm apart along a line, radius 5 mm -> every other one leads.
    line = np.column_stack([0.004 * np.arange(6), np.zeros(6), np.zeros(6)])
    assert len(merge_contacts(line, nrm, 0.5, np.zeros(6), 0.005).counts) == 3
    # Opposite normals in one cluster cancel: dropped; radius 0 merges exact repeats only.
    flip = merge_contacts(pts[:2], [[0, 0, 1], [0, 0, -1]], 0.5, [0, 0], 0.005)
    assert len(flip.points) == 0
    assert len(merge_contacts(pts, nrm, 0.5, np.zeros(6), 0.0).counts) == 5
    with pytest.raises(SimulationError, match=r"groups must be \(6,\)"):
        merge_contacts(pts, nrm, 0.5, [0, 1], 0.005)
    with pytest.raises(SimulationError, match="merge radius"):
        merge_contacts(pts, nrm, 0.5, np.zeros(6), -1.0)
