"""Where a circle fitted to part of a sphere's image puts the sphere's centre.

Under perspective a sphere's silhouette is the cone of rays tangent to it, and its image
is an ellipse elongated away from the principal point, not a circle about the projected
centre. A circle fitted to the whole outline is centred within a few hundredths of a
pixel of the projected centre, but one fitted to the cap arc of a fingertip (the arc
within +-1.25 rad of the apex) is not: on our renders the offset is 0.1-0.2 px and
differs between the two cameras, which see the tip from different angles, so the
triangulated circle centres land about 1 mm nearer the cameras than the sphere's centre
(disparity +0.17 px at 0.45 m with the default rig, exact outlines, no pixels).

`arc_fit_offset` predicts a view's offset from the sphere itself (its outline, the arc
and the algebraic fit redone on exact points); `arc_fit_offsets` gives both views' at a
first estimate of the centres, and `sphere_centres` takes them off both views' circle
centres and triangulates again.

Units: metres, pixels, radians; 3D points in the left camera frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import CalibrationError
from handbridge.stereo.camera import CameraIntrinsics
from handbridge.stereo.rig import StereoRig

OUTLINE_POINTS = 180
"""Points on the modelled outline of each sphere (the arc keeps those within the window)."""


def _weighted_kasa(points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(K, 2) centres of weighted algebraic circle fits of (K, L, 2) point sets."""
    w = weights / np.maximum(weights.sum(axis=1, keepdims=True), 1e-12)
    mean = np.einsum("kl,kld->kd", w, points)
    x = points[..., 0] - mean[:, None, 0]
    y = points[..., 1] - mean[:, None, 1]
    a = np.stack([x, y, np.ones_like(x)], axis=-1)
    b = x * x + y * y
    ata = np.einsum("kl,kli,klj->kij", w, a, a)
    atb = np.einsum("kl,kli,kl->ki", w, a, b)
    sol = np.linalg.solve(ata + 1e-12 * np.eye(3), atb[..., None])[..., 0]
    return mean + 0.5 * sol[:, :2]


def arc_fit_offset(
    camera: CameraIntrinsics,
    centres_cam: ArrayLike,
    radius: ArrayLike,
    direction: ArrayLike,
    half_arc: float,
) -> np.ndarray:
    """(K, 2) [px] where a circle fitted to each sphere's image arc is centred, minus
    where the sphere's centre projects.

    Args:
        camera: the camera (its own frame: centre at the origin).
        centres_cam: (K, 3) [m] sphere centres in that camera's frame.
        radius: (K,) [m] sphere radii.
        direction: (K, 2) image direction of each arc's middle (the fingertip's apex)
            from the centre (need not be unit).
        half_arc: half the arc [rad] around ``direction`` that the circle is fitted to.

    Returns NaN rows for spheres that hold the camera centre or lie behind it.
    """
    c = np.asarray(centres_cam, dtype=np.float64).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(c),))
    d2 = np.asarray(direction, dtype=np.float64).reshape(-1, 2)
    if len(d2) != len(c):
        raise CalibrationError(f"{len(c)} sphere centres but {len(d2)} arc directions")
    if not 0.0 < half_arc <= np.pi:
        raise CalibrationError(f"half_arc must be in (0, pi] rad; got {half_arc!r}")
    k = len(c)
    if k == 0:
        return np.zeros((0, 2))
    dist = np.linalg.norm(c, axis=1)
    ok = (c[:, 2] > 0) & (dist > r) & np.isfinite(dist)
    dist = np.where(ok, dist, 1.0)
    rr = np.where(ok, r, 0.0)
    axis = c / dist[:, None]
    # The tangent circle: where the rays from the camera centre touch the sphere.
    ring_centre = c - axis * (rr * rr / dist)[:, None]
    ring_radius = rr * np.sqrt(np.maximum(1.0 - (rr / dist) ** 2, 0.0))
    helper = np.where(np.abs(axis[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    t = np.linspace(0.0, 2.0 * np.pi, OUTLINE_POINTS, endpoint=False)
    ring = ring_centre[:, None, :] + ring_radius[:, None, None] * (
        np.cos(t)[None, :, None] * e1[:, None, :] + np.sin(t)[None, :, None] * e2[:, None, :]
    )
    uv = camera.project(ring.reshape(-1, 3)).reshape(k, OUTLINE_POINTS, 2)
    uv0 = camera.project(np.where(ok[:, None], c, [[0.0, 0.0, 1.0]]))
    rel = uv - uv0[:, None, :]
    unit = d2 / np.maximum(np.linalg.norm(d2, axis=1, keepdims=True), 1e-12)
    cos = np.einsum("kld,kd->kl", rel, unit) / np.maximum(np.linalg.norm(rel, axis=2), 1e-12)
    weights = (cos >= np.cos(half_arc)).astype(np.float64)
    fitted = _weighted_kasa(np.nan_to_num(uv), weights)
    out = fitted - uv0
    out[~ok | (weights.sum(axis=1) < 3)] = np.nan
    return out


def arc_fit_offsets(
    rig: StereoRig,
    X0: ArrayLike,
    radius: ArrayLike,
    direction_left: ArrayLike,
    direction_right: ArrayLike,
    half_arc: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(left, right)`` (K, 2) [px] arc-fit offsets (`arc_fit_offset`) of spheres at
    ``X0`` in both views; zero for a sphere whose offset cannot be modelled in either.

    Args:
        rig: the stereo rig.
        X0: (K, 3) [m] the spheres' centres (a first estimate: the offsets change little
            over a millimetre), left camera frame.
        radius: (K,) [m] the spheres' radii.
        direction_left, direction_right: (K, 2) each arc's middle direction per view.
        half_arc: half the fitted arc [rad].
    """
    x0 = np.asarray(X0, dtype=np.float64).reshape(-1, 3)
    if len(x0) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    safe = np.where(np.isfinite(x0), x0, 0.0)
    off_l = arc_fit_offset(rig.left, safe, radius, direction_left, half_arc)
    off_r = arc_fit_offset(rig.right, rig.to_right(safe), radius, direction_right, half_arc)
    bad = ~(np.isfinite(off_l).all(axis=1) & np.isfinite(off_r).all(axis=1))
    bad |= ~np.isfinite(x0).all(axis=1)
    off_l[bad] = 0.0
    off_r[bad] = 0.0
    return off_l, off_r


def sphere_centres(
    rig: StereoRig,
    centres_left: ArrayLike,
    centres_right: ArrayLike,
    radius: ArrayLike,
    direction_left: ArrayLike,
    direction_right: ArrayLike,
    half_arc: float,
) -> np.ndarray:
    """(K, 3) [m] sphere centres from the two views' arc-fitted circle centres: the
    circle centres triangulated (midpoint), their arc-fit offsets there (`arc_fit_offsets`)
    taken off, and triangulated again.

    Args:
        rig: the stereo rig.
        centres_left, centres_right: (K, 2) [px] the fitted circle centres per view.
        radius: (K,) [m] the spheres' radii.
        direction_left, direction_right: (K, 2) each arc's middle direction per view.
        half_arc: half the fitted arc [rad].
    """
    cl = np.asarray(centres_left, dtype=np.float64).reshape(-1, 2)
    cr = np.asarray(centres_right, dtype=np.float64).reshape(-1, 2)
    if len(cl) != len(cr):
        raise CalibrationError(f"{len(cl)} left circle centres but {len(cr)} right ones")
    if len(cl) == 0:
        return np.zeros((0, 3))
    x0 = rig.triangulate(cl, cr, "midpoint")
    off_l, off_r = arc_fit_offsets(rig, x0, radius, direction_left, direction_right, half_arc)
    return rig.triangulate(cl - off_l, cr - off_r, "midpoint")


__all__ = ["OUTLINE_POINTS", "arc_fit_offset", "arc_fit_offsets", "sphere_centres"]
