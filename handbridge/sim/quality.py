"""Grasp quality as GraspIt! computes it: the grasp wrench space and its epsilon and volume.

Each contact between the hand and the object pushes with a force inside its Coulomb friction
cone. The cone is linearised by `edges` unit-normal-force vectors on its rim (8 by default,
as in GraspIt's point contact with friction); a soft-finger contact (MuJoCo's ``condim``
4: torsional friction, a torque about the normal up to the torsion coefficient times the
normal force) adds two torsional edges, each contact with its own coefficient. Each edge
force ``f`` at the contact point ``p`` becomes the object wrench
``w = (f, (p - c) x f / L)`` about the object's centre ``c``, the torque divided by a
characteristic length ``L`` (GraspIt uses the object's maximum radius) so that forces and
torques are commensurate and the quality does not depend on the unit of length.

The grasp wrench space (GWS) is the convex hull of the union of all edge wrenches (the L1
"sum of normal forces <= 1" wrench space of Ferrari and Canny). The grasp is in force
closure when the origin lies strictly inside the hull; its epsilon quality is the radius of
the largest ball about the origin that fits in the hull (the minimum over hull facets of
the facet's distance to the origin), and its volume quality is the hull's 6-D volume. Both
are zero without force closure, as in GraspIt's reports.

Two ways to the epsilon. The full hull (Qhull, `scipy.spatial.ConvexHull`) gives epsilon
and volume, but a 6-D hull of k contacts' 8k edge wrenches has thousands of facets (about
1,700 for 5 contacts, 20,000 for 20) and costs tens to hundreds of milliseconds. Epsilon
alone needs only the facets near the origin: the expanding polytope of `epsilon`, the
default when the volume is not asked for; numerical trouble falls back to the hull.

Units: points [m], normals unit, mu [-], torsion [m], length [m]; epsilon is in units of
the (unit) normal force, volume in those units to the sixth power.
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull, QhullError

from handbridge.errors import SimulationError
from handbridge.jit import njit
from handbridge.sim.epsilon import (
    _EPA_BELOW,
    _EPA_FLAT,
    _EPA_MAX_POINTS,
    _EPA_OK,
    EPA_TOLERANCE,
    FLAT_TOLERANCE,
    _as_wrenches,
    _inner_radius,
)

_log = logging.getLogger(__name__)

DEFAULT_EDGES = 8
"""Friction-cone edges per contact (GraspIt's linearisation)."""

CLOSURE_TOLERANCE = 1e-9
"""An epsilon at or below this (in unit-force wrench units) counts as no force closure."""


class GraspQuality(NamedTuple):
    """Quality of one grasp.

    Attributes:
        epsilon: Ferrari-Canny L1 epsilon: radius of the largest origin-centred ball inside
            the grasp wrench space (unit normal force per contact); 0 without closure.
        volume: 6-D volume of the grasp wrench space; 0 without closure, NaN when it was
            not asked for (``volume=False``).
        force_closure: whether the origin lies strictly inside the wrench space.
    """

    epsilon: float
    volume: float
    force_closure: bool


NO_CLOSURE = GraspQuality(0.0, 0.0, False)
"""The quality of a grasp that cannot resist every wrench (including no contacts at all)."""


def tangent_bases(normals: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents per unit normal, (t1, t2) with (t1, t2, n) right-handed.

    Args:
        normals: (k, 3) unit contact normals.

    Returns:
        t1, t2: (k, 3) each.
    """
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    # Cross with the world axis least aligned with n: never near-parallel.
    helper = np.zeros_like(n)
    helper[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
    t1 = np.cross(helper, n)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def _check_contacts(
    points: ArrayLike, normals: ArrayLike, mu: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.ascontiguousarray(points, dtype=float)
    n = np.asarray(normals, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or n.shape != p.shape:
        raise SimulationError(
            f"contact points and normals must both be (k, 3); got {p.shape} and {n.shape}"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
        raise SimulationError("contact points and normals must be finite (got NaN or inf)")
    norms = np.linalg.norm(n, axis=1)
    if np.any(norms < 1e-9):
        raise SimulationError("contact normals must be non-zero vectors")
    m = np.broadcast_to(np.asarray(mu, dtype=float), (len(p),)).copy()
    if np.any(~np.isfinite(m)) or np.any(m < 0):
        raise SimulationError(f"friction coefficients must be finite and >= 0; got {mu!r}")
    return p, n / norms[:, None], m


def contact_wrenches(
    points: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    center: ArrayLike,
    length: float,
    edges: int = DEFAULT_EDGES,
    torsion: ArrayLike = 0.0,
) -> np.ndarray:
    """The primitive wrenches of linearised friction cones, GraspIt-style.

    Args:
        points: (k, 3) contact points [m] on the object.
        normals: (k, 3) contact normals pointing INTO the object (the direction the hand
            pushes); normalised here.
        mu: Coulomb friction coefficient [-], a scalar or (k,).
        center: (3,) the object's reference point (centre of mass) [m].
        length: characteristic length [m] dividing the torques (GraspIt: object's max radius).
        edges: friction-cone edges per contact (>= 3).
        torsion: soft-finger torsional friction [m] (torque about the normal per unit
            normal force), a scalar or (k,); 0 for GraspIt's hard point contact.

    Returns:
        (k * (edges + 2 if any torsion > 0 else edges), 6) wrenches (force, torque /
        length), each with a unit normal force, contact by contact (a hard contact's two
        spin rows, when others have torsion, are its normal force alone).
    """
    p, n, m = _check_contacts(points, normals, mu)
    c = np.asarray(center, dtype=float).reshape(3)
    if not (np.isfinite(length) and length > 0):
        raise SimulationError(f"characteristic length must be a positive number [m]; got {length}")
    if int(edges) != edges or edges < 3:
        raise SimulationError(f"friction-cone edges must be an integer >= 3; got {edges}")
    tor = _check_torsion(torsion, len(p))
    theta = 2.0 * np.pi * np.arange(int(edges)) / int(edges)
    return _edge_wrenches(p, n, m, c, float(length), np.cos(theta), np.sin(theta), tor)


def _check_torsion(torsion: ArrayLike, k: int) -> np.ndarray:
    """The torsion coefficients [m] as a (k,) array; finite and >= 0, else an error."""
    t = np.asarray(torsion, dtype=float)
    if t.ndim > 1 or (t.ndim == 1 and len(t) != k):
        raise SimulationError(f"torsion must be a scalar or ({k},), one per contact; got {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(t >= 0)):
        raise SimulationError(f"torsion must be finite and >= 0 [m]; got {torsion!r}")
    return np.ascontiguousarray(np.broadcast_to(t, (k,)))


@njit
def _edge_wrenches(
    p: np.ndarray,
    n: np.ndarray,
    mu: np.ndarray,
    c: np.ndarray,
    length: float,
    cos: np.ndarray,
    sin: np.ndarray,
    torsion: np.ndarray,
) -> np.ndarray:
    """The rows of `contact_wrenches`: per contact, its ``len(cos)`` rim forces
    n + mu (cos t1 + sin t2) with their torques about c over length, then (any torsion
    > 0) the two spin wrenches (n, ((p - c) x n +- torsion[i] n) / length). Tangents as
    `tangent_bases`. (k * (e [+ 2]), 6)."""
    k, e = len(p), len(cos)
    per = e + 2 if np.any(torsion > 0) else e
    out = np.empty((k * per, 6))
    t1, t2, r, f = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(k):
        a = 0
        for j in range(1, 3):
            if abs(n[i, j]) < abs(n[i, a]):
                a = j
        # t1 = e_a x n, normalised; t2 = n x t1
        h = np.zeros(3)
        h[a] = 1.0
        t1[0] = h[1] * n[i, 2] - h[2] * n[i, 1]
        t1[1] = h[2] * n[i, 0] - h[0] * n[i, 2]
        t1[2] = h[0] * n[i, 1] - h[1] * n[i, 0]
        norm = np.sqrt(t1[0] ** 2 + t1[1] ** 2 + t1[2] ** 2)
        for d in range(3):
            t1[d] /= norm
        t2[0] = n[i, 1] * t1[2] - n[i, 2] * t1[1]
        t2[1] = n[i, 2] * t1[0] - n[i, 0] * t1[2]
        t2[2] = n[i, 0] * t1[1] - n[i, 1] * t1[0]
        for d in range(3):
            r[d] = p[i, d] - c[d]
        for q in range(per):
            row = i * per + q
            if q < e:
                for d in range(3):
                    f[d] = n[i, d] + mu[i] * (cos[q] * t1[d] + sin[q] * t2[d])
                spin = 0.0
            else:
                for d in range(3):
                    f[d] = n[i, d]
                spin = torsion[i] if q == e else -torsion[i]
            out[row, 0], out[row, 1], out[row, 2] = f[0], f[1], f[2]
            out[row, 3] = (r[1] * f[2] - r[2] * f[1] + spin * f[0]) / length
            out[row, 4] = (r[2] * f[0] - r[0] * f[2] + spin * f[1]) / length
            out[row, 5] = (r[0] * f[1] - r[1] * f[0] + spin * f[2]) / length
    return out


class MergedContacts(NamedTuple):
    """Contacts after merging the repeats of one patch (see `merge_contacts`).

    Attributes:
        points: (c, 3) mean contact point of each cluster [m].
        normals: (c, 3) unit mean normal of each cluster.
        mu: (c,) mean friction coefficient of each cluster [-].
        counts: (c,) contacts merged into each cluster.
        torsion: (c,) mean torsional friction of each cluster [m].
    """

    points: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    counts: np.ndarray
    torsion: np.ndarray


@njit
def _merge_clusters(
    points: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    torsion: np.ndarray,
    groups: np.ndarray,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Leader clustering: each contact not yet taken in turn leads a cluster of the
    untaken contacts of its group within ``radius`` [m] of it (no chaining: a line of
    contacts along a phalanx stays several clusters). Returns per cluster the mean point
    (c, 3), the summed normal (c, 3), the mean friction (c,), the count (c,) and the mean
    torsion (c,)."""
    k = len(points)
    labels = np.full(k, -1, np.int64)
    n = 0
    r2 = radius * radius
    for i in range(k):
        if labels[i] >= 0:
            continue
        labels[i] = n
        for j in range(i + 1, k):
            if labels[j] < 0 and groups[j] == groups[i]:
                d = 0.0
                for a in range(3):
                    d += (points[j, a] - points[i, a]) ** 2
                if d <= r2:
                    labels[j] = n
        n += 1
    pos, nsum = np.zeros((n, 3)), np.zeros((n, 3))
    mean_mu, counts, mean_tor = np.zeros(n), np.zeros(n, np.int64), np.zeros(n)
    for i in range(k):
        c = labels[i]
        counts[c] += 1
        mean_mu[c] += mu[i]
        mean_tor[c] += torsion[i]
        for a in range(3):
            pos[c, a] += points[i, a]
            nsum[c, a] += normals[i, a]
    for c in range(n):
        mean_mu[c] /= counts[c]
        mean_tor[c] /= counts[c]
        for a in range(3):
            pos[c, a] /= counts[c]
    return pos, nsum, mean_mu, counts, mean_tor


def merge_contacts(
    points: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    groups: ArrayLike,
    radius: float,
    torsion: ArrayLike = 0.0,
) -> MergedContacts:
    """Merge the contacts MuJoCo reports several times for one patch into one each.

    A geom pair can give several contacts for one touching patch (up to 4 for box-box,
    more for meshes), and several geoms of one finger link can touch at one place; their
    friction cones are physically one contact's. Clusters: contacts of the same group
    (robot body) within ``radius`` of the cluster's first contact; each becomes one contact
    at the mean point with the normalised mean normal and the mean friction and torsion
    (the patch's torsional capacity is its coefficient times its total normal force). A cluster
    whose normals cancel out (pinched between opposite faces) is dropped.

    Args:
        points: (k, 3) contact points [m].
        normals: (k, 3) contact normals into the object.
        mu: friction coefficients [-], scalar or (k,).
        groups: (k,) integer group of each contact (e.g. its robot body id).
        radius: merge radius [m]; 0 merges only exact repeats.
        torsion: torsional friction [m], scalar or (k,).

    Returns:
        The merged contacts.
    """
    p, n, m = _check_contacts(points, normals, mu)
    g = np.asarray(groups, dtype=np.int64).reshape(-1)
    if len(g) != len(p):
        raise SimulationError(f"groups must be ({len(p)},), one per contact; got {len(g)}")
    if not (math.isfinite(radius) and radius >= 0):
        raise SimulationError(f"merge radius must be a finite number >= 0 [m]; got {radius}")
    tor = _check_torsion(torsion, len(p))
    if len(p) == 0:
        return MergedContacts(p, n, m, np.zeros(0, dtype=np.int64), tor)
    pos, nsum, mean_mu, counts, mean_tor = _merge_clusters(p, n, m, tor, g, float(radius))
    norms = np.linalg.norm(nsum, axis=1)
    ok = norms > 1e-9 * counts
    return MergedContacts(
        pos[ok], nsum[ok] / norms[ok, None], mean_mu[ok], counts[ok], mean_tor[ok]
    )


def _hull_quality(w: np.ndarray, tolerance: float) -> GraspQuality:
    """Epsilon and volume from the full Qhull hull (w spans 6-D)."""
    try:
        hull = ConvexHull(w)
    except QhullError:
        # Precision trouble on a nearly flat set: joggled input gives a close answer.
        try:
            hull = ConvexHull(w, qhull_options="QJ")
        except QhullError:
            return NO_CLOSURE
    # Facets: normal . x + offset <= 0 inside, unit normals; -offset = distance of the origin.
    epsilon = float(np.min(-hull.equations[:, -1]))
    if epsilon <= tolerance:
        return NO_CLOSURE
    return GraspQuality(epsilon, float(hull.volume), True)


def wrench_space_quality(
    wrenches: ArrayLike, tolerance: float = CLOSURE_TOLERANCE, volume: bool = True
) -> GraspQuality:
    """Epsilon, volume and force closure of the convex hull of a wrench set.

    Args:
        wrenches: (m, 6) primitive wrenches (any units; see `contact_wrenches`).
        tolerance: epsilon at or below which the origin counts as on or outside the hull.
        volume: also compute the volume, from the full hull (Qhull; slow: tens to hundreds
            of ms for 5-20 contacts); False: epsilon alone by the expanding polytope (a
            millisecond or less), the volume NaN for a grasp in force closure.

    Returns:
        The quality; `NO_CLOSURE` when the set is empty, does not span 6-D (a degenerate,
        flat hull: e.g. two point contacts cannot resist torque about the line joining
        them) or does not contain the origin strictly inside.
    """
    w = _as_wrenches(wrenches)
    if len(w) < 7 or not np.all(np.isfinite(w)):
        return NO_CLOSURE
    scale = float(np.max(np.abs(w)))
    if scale == 0.0:
        return NO_CLOSURE
    if not volume and len(w) <= _EPA_MAX_POINTS:
        lower, _, status, _, _ = _inner_radius(
            w, EPA_TOLERANCE * scale, FLAT_TOLERANCE * scale, tolerance
        )
        if status in (_EPA_FLAT, _EPA_BELOW) or (status == _EPA_OK and lower <= tolerance):
            return NO_CLOSURE
        if status == _EPA_OK:
            return GraspQuality(float(lower), math.nan, True)
        _log.debug("expanding polytope failed on %d wrenches; using the full hull", len(w))
    if np.linalg.matrix_rank(w[1:] - w[0], tol=FLAT_TOLERANCE * scale) < 6:
        return NO_CLOSURE
    return _hull_quality(w, tolerance)


def grasp_quality(
    points: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    center: ArrayLike,
    length: float | None = None,
    edges: int = DEFAULT_EDGES,
    torsion: ArrayLike = 0.0,
    volume: bool = True,
) -> GraspQuality:
    """GraspIt's epsilon (Ferrari-Canny L1) and volume qualities of a set of contacts.

    Args:
        points: (k, 3) contact points on the object [m].
        normals: (k, 3) contact normals pointing into the object.
        mu: friction coefficient [-], scalar or (k,).
        center: (3,) the object's centre of mass [m] (torque reference).
        length: characteristic length [m] scaling torques; None uses the largest distance
            of a contact from `center` (pass the object's maximum radius, as GraspIt does,
            to compare grasps of one object).
        edges: friction-cone edges per contact.
        torsion: soft-finger torsional friction [m], scalar or (k,); 0 (hard point
            contacts) by default.
        volume: also the volume (full hull, slow); False: epsilon alone (fast), the
            volume NaN under force closure. See `wrench_space_quality`.

    Returns:
        `GraspQuality(epsilon, volume, force_closure)`; `NO_CLOSURE` for no contacts.
    """
    if np.asarray(points).size == 0:
        return NO_CLOSURE
    p, normals, mu = _check_contacts(points, normals, mu)
    if length is None:
        length = float(np.max(np.linalg.norm(p - np.asarray(center, dtype=float), axis=1)))
        if length <= 0:
            return NO_CLOSURE
    w = contact_wrenches(p, normals, mu, center, length, edges, torsion)
    return wrench_space_quality(w, volume=volume)


__all__ = [
    "CLOSURE_TOLERANCE",
    "DEFAULT_EDGES",
    "NO_CLOSURE",
    "GraspQuality",
    "MergedContacts",
    "contact_wrenches",
    "grasp_quality",
    "merge_contacts",
    "tangent_bases",
    "wrench_space_quality",
]
