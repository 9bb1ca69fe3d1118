"""Grasp quality as GraspIt! computes it: the grasp wrench space and its epsilon and volume.

Each contact between the hand and the object pushes with a force inside its Coulomb friction
cone. The cone is linearised by `edges` unit-normal-force vectors on its rim (8 by default,
as in GraspIt's point contact with friction); a soft-finger contact adds two torsional
edges. Each edge force ``f`` at the contact point ``p`` becomes the object wrench
``w = (f, (p - c) x f / L)`` about the object's centre ``c``, the torque divided by a
characteristic length ``L`` (GraspIt uses the object's maximum radius) so that forces and
torques are commensurate and the quality does not depend on the unit of length.

The grasp wrench space (GWS) is the convex hull of the union of all edge wrenches (the L1
"sum of normal forces <= 1" wrench space of Ferrari and Canny). The grasp is in force
closure when the origin lies strictly inside the hull; its epsilon quality is the radius of
the largest ball about the origin that fits in the hull (the minimum over hull facets of
the facet's distance to the origin), and its volume quality is the hull's 6-D volume. Both
are zero without force closure, as in GraspIt's reports.

Units: points [m], normals unit, mu [-], torsion [m], length [m]; epsilon is in units of
the (unit) normal force, volume in those units to the sixth power.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull, QhullError

from handbridge.errors import SimulationError

DEFAULT_EDGES = 8
"""Friction-cone edges per contact (GraspIt's linearisation)."""

CLOSURE_TOLERANCE = 1e-9
"""An epsilon at or below this (in unit-force wrench units) counts as no force closure."""


class GraspQuality(NamedTuple):
    """Quality of one grasp.

    Attributes:
        epsilon: Ferrari-Canny L1 epsilon: radius of the largest origin-centred ball inside
            the grasp wrench space (unit normal force per contact); 0 without closure.
        volume: 6-D volume of the grasp wrench space; 0 without closure.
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
    p = np.asarray(points, dtype=float)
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
    torsion: float = 0.0,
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
            normal force); 0 for GraspIt's hard point contact.

    Returns:
        (k * (edges + 2 if torsion > 0 else edges), 6) wrenches (force, torque / length),
        each with a unit normal force, contact by contact.
    """
    p, n, m = _check_contacts(points, normals, mu)
    c = np.asarray(center, dtype=float).reshape(3)
    if not (np.isfinite(length) and length > 0):
        raise SimulationError(f"characteristic length must be a positive number [m]; got {length}")
    if int(edges) != edges or edges < 3:
        raise SimulationError(f"friction-cone edges must be an integer >= 3; got {edges}")
    if not (np.isfinite(torsion) and torsion >= 0):
        raise SimulationError(f"torsion must be >= 0 [m]; got {torsion}")
    t1, t2 = tangent_bases(n)
    theta = 2.0 * np.pi * np.arange(int(edges)) / int(edges)
    # (k, e, 3): n + mu (cos t1 + sin t2), rim vectors of each cone.
    rim = (
        np.cos(theta)[None, :, None] * t1[:, None, :]
        + np.sin(theta)[None, :, None] * t2[:, None, :]
    )
    forces = n[:, None, :] + m[:, None, None] * rim
    torques = np.cross((p - c)[:, None, :], forces) / length
    wrenches = np.concatenate([forces, torques], axis=2)  # (k, e, 6)
    if torsion > 0:
        spin = np.concatenate(
            [
                np.broadcast_to(n[:, None, :], (len(n), 2, 3)),
                (np.cross(p - c, n) / length)[:, None, :]
                + np.array([1.0, -1.0])[None, :, None] * (torsion / length) * n[:, None, :],
            ],
            axis=2,
        )
        wrenches = np.concatenate([wrenches, spin], axis=1)
    return wrenches.reshape(-1, 6)


def wrench_space_quality(wrenches: ArrayLike, tolerance: float = CLOSURE_TOLERANCE) -> GraspQuality:
    """Epsilon, volume and force closure of the convex hull of a wrench set.

    Args:
        wrenches: (m, 6) primitive wrenches (any units; see `contact_wrenches`).
        tolerance: epsilon at or below which the origin counts as on or outside the hull.

    Returns:
        The quality; `NO_CLOSURE` when the set is empty, does not span 6-D (a degenerate,
        flat hull: e.g. two point contacts cannot resist torque about the line joining
        them) or does not contain the origin strictly inside.
    """
    w = np.asarray(wrenches, dtype=float)
    if w.ndim != 2 or w.shape[1] != 6:
        raise SimulationError(f"wrenches must be (m, 6); got shape {w.shape}")
    if len(w) < 7 or not np.all(np.isfinite(w)):
        return NO_CLOSURE
    scale = float(np.max(np.abs(w)))
    if scale == 0.0 or np.linalg.matrix_rank(w[1:] - w[0], tol=1e-10 * scale) < 6:
        return NO_CLOSURE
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


def grasp_quality(
    points: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    center: ArrayLike,
    length: float | None = None,
    edges: int = DEFAULT_EDGES,
    torsion: float = 0.0,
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
        torsion: soft-finger torsional friction [m]; 0 (hard point contacts) by default.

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
    return wrench_space_quality(contact_wrenches(p, normals, mu, center, length, edges, torsion))


__all__ = [
    "CLOSURE_TOLERANCE",
    "DEFAULT_EDGES",
    "NO_CLOSURE",
    "GraspQuality",
    "contact_wrenches",
    "grasp_quality",
    "tangent_bases",
    "wrench_space_quality",
]
