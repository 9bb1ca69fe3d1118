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
from handbridge.jit import njit
from handbridge.stereo.camera import CameraIntrinsics, pinhole_pixels
from handbridge.stereo.rig import StereoRig

OUTLINE_POINTS = 180
"""Points on the modelled outline of each sphere (the arc keeps those within the window)."""


@njit
def _ring_angles(n: int) -> np.ndarray:
    """(n, 2) the cosines and sines of the angles 2 pi j / n, j = 0..n-1."""
    out = np.empty((n, 2))
    for j in range(n):
        t = 2.0 * np.pi * j / n
        out[j, 0] = np.cos(t)
        out[j, 1] = np.sin(t)
    return out


_RING_ANGLES: list[np.ndarray] = []
"""`_ring_angles` (`OUTLINE_POINTS`), once computed (`ring_angles`)."""


def ring_angles() -> np.ndarray:
    """(`OUTLINE_POINTS`, 2) the outline's angles' cosines and sines (computed once)."""
    if not _RING_ANGLES:
        _RING_ANGLES.append(_ring_angles(OUTLINE_POINTS))
    return _RING_ANGLES[0]


@njit
def _tangent_rings(
    centres: np.ndarray, radius: np.ndarray, angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(K, n, 3) points on each sphere's tangent circle (where the rays from the camera
    centre touch it), at the angles of ``angles`` (n, 2) (their cosines and sines:
    `ring_angles`), and (K,) whether the sphere can be imaged (in front of the camera,
    not holding its centre); a sphere that cannot gets its centre's place, unused."""
    k = centres.shape[0]
    n = angles.shape[0]
    ring = np.empty((k, n, 3))
    ok = np.zeros(k, dtype=np.bool_)
    for i in range(k):
        cx, cy, cz = centres[i, 0], centres[i, 1], centres[i, 2]
        r = radius[i]
        dist = np.sqrt(cx * cx + cy * cy + cz * cz)
        if not (cz > 0.0 and dist > r and np.isfinite(dist)):
            ring[i, :, 0] = 0.0
            ring[i, :, 1] = 0.0
            ring[i, :, 2] = 1.0
            continue
        ok[i] = True
        ax, ay, az = cx / dist, cy / dist, cz / dist
        back = r * r / dist
        ox, oy, oz = cx - ax * back, cy - ay * back, cz - az * back
        rho = r * np.sqrt(max(1.0 - (r / dist) ** 2, 0.0))
        hx, hy, hz = (0.0, 1.0, 0.0) if abs(ay) < 0.9 else (1.0, 0.0, 0.0)
        e1x, e1y, e1z = ay * hz - az * hy, az * hx - ax * hz, ax * hy - ay * hx
        norm = np.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        e1x, e1y, e1z = e1x / norm, e1y / norm, e1z / norm
        e2x, e2y, e2z = ay * e1z - az * e1y, az * e1x - ax * e1z, ax * e1y - ay * e1x
        for j in range(n):
            c, s = angles[j, 0], angles[j, 1]
            ring[i, j, 0] = ox + rho * (c * e1x + s * e2x)
            ring[i, j, 1] = oy + rho * (c * e1y + s * e2y)
            ring[i, j, 2] = oz + rho * (c * e1z + s * e2z)
    return ring, ok


@njit
def _arc_circle_offsets(
    uv: np.ndarray, uv0: np.ndarray, direction: np.ndarray, cos_half: float, ok: np.ndarray
) -> np.ndarray:
    """(K, 2) [px] the centre of an algebraic (Kasa) circle fit to each outline's points
    within the arc about ``direction`` (angle to it, seen from the projected centre
    ``uv0``, at most acos(``cos_half``)), minus ``uv0``; NaN where not ``ok`` or fewer than
    3 points lie in the arc."""
    k, n = uv.shape[0], uv.shape[1]
    out = np.full((k, 2), np.nan)
    inside = np.zeros(n, dtype=np.bool_)
    for i in range(k):
        if not ok[i]:
            continue
        dx, dy = direction[i, 0], direction[i, 1]
        dn = max(np.sqrt(dx * dx + dy * dy), 1e-12)
        dx, dy = dx / dn, dy / dn
        m = 0
        mx = 0.0
        my = 0.0
        for j in range(n):
            rx, ry = uv[i, j, 0] - uv0[i, 0], uv[i, j, 1] - uv0[i, 1]
            rn = max(np.sqrt(rx * rx + ry * ry), 1e-12)
            inside[j] = (rx * dx + ry * dy) / rn >= cos_half  # False for NaN points
            if inside[j]:
                m += 1
                mx += uv[i, j, 0]
                my += uv[i, j, 1]
        if m < 3:
            continue
        mx /= m
        my /= m
        a = np.zeros((3, 3))
        b = np.zeros(3)
        for j in range(n):
            if inside[j]:
                x, y = uv[i, j, 0] - mx, uv[i, j, 1] - my
                q = x * x + y * y
                a[0, 0] += x * x
                a[0, 1] += x * y
                a[0, 2] += x
                a[1, 1] += y * y
                a[1, 2] += y
                b[0] += x * q
                b[1] += y * q
                b[2] += q
        a[1, 0], a[2, 0], a[2, 1], a[2, 2] = a[0, 1], a[0, 2], a[1, 2], float(m)
        for p in range(3):
            a[p, p] += 1e-12 * m  # the normalised fit's ridge, in these unnormalised sums
        sol = np.linalg.solve(a, b)
        out[i, 0] = mx + 0.5 * sol[0] - uv0[i, 0]
        out[i, 1] = my + 0.5 * sol[1] - uv0[i, 1]
    return out


@njit
def _pinhole_arc_offsets(
    centres: np.ndarray,
    radius: np.ndarray,
    direction: np.ndarray,
    K: np.ndarray,
    cos_half: float,
    angles: np.ndarray,
) -> np.ndarray:
    """`arc_fit_offset` of a camera without distortion (camera matrix ``K`` (3, 3)) in
    one compiled call: the same rings, projection and fits as its numpy glue."""
    k = centres.shape[0]
    ring, ok = _tangent_rings(centres, radius, angles)
    points = np.empty((k * OUTLINE_POINTS + k, 3))
    points[: k * OUTLINE_POINTS] = ring.reshape(k * OUTLINE_POINTS, 3)
    for i in range(k):  # a centre that cannot be imaged: a placeholder, unused
        for a in range(3):
            points[k * OUTLINE_POINTS + i, a] = centres[i, a] if ok[i] else (1.0 if a == 2 else 0.0)
    uv = pinhole_pixels(points, K)
    rings_uv = uv[: k * OUTLINE_POINTS].reshape(k, OUTLINE_POINTS, 2)
    return _arc_circle_offsets(rings_uv, uv[k * OUTLINE_POINTS :].copy(), direction, cos_half, ok)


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
    c = np.ascontiguousarray(np.asarray(centres_cam, dtype=np.float64).reshape(-1, 3))
    r = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(c),)))
    d2 = np.ascontiguousarray(np.asarray(direction, dtype=np.float64).reshape(-1, 2))
    if len(d2) != len(c):
        raise CalibrationError(f"{len(c)} sphere centres but {len(d2)} arc directions")
    if not 0.0 < half_arc <= np.pi:
        raise CalibrationError(f"half_arc must be in (0, pi] rad; got {half_arc!r}")
    k = len(c)
    if k == 0:
        return np.zeros((0, 2))
    if not camera.has_distortion:
        return _pinhole_arc_offsets(c, r, d2, camera.K, float(np.cos(half_arc)), ring_angles())
    ring, ok = _tangent_rings(c, r, ring_angles())
    centres = np.where(ok[:, None], c, [[0.0, 0.0, 1.0]])
    uv = camera.project(np.vstack([ring.reshape(-1, 3), centres]))  # one lens-model pass
    uv0 = np.ascontiguousarray(uv[k * OUTLINE_POINTS :])
    rings_uv = np.ascontiguousarray(uv[: k * OUTLINE_POINTS].reshape(k, OUTLINE_POINTS, 2))
    return _arc_circle_offsets(rings_uv, uv0, d2, float(np.cos(half_arc)), ok)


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
