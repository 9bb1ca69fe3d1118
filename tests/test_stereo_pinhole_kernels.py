"""The compiled paths of cameras without distortion give the numpy paths' bits: the
projection and normalisation of `CameraIntrinsics` and `axis_planes.axis_directions`
(its kernels against `_axis_directions_numpy`, the twin kept for distorting lenses)."""

from __future__ import annotations

import cv2
import numpy as np

from handbridge.stereo import CameraIntrinsics, StereoRig, default_rig
from handbridge.stereo.axis_planes import _axis_directions_numpy, _pinhole_directions


def _turned_rig() -> StereoRig:
    """Two different pinhole cameras verged toward each other (a rotation with all
    its entries non-zero, so every term of the matrix products counts)."""
    left = CameraIntrinsics(
        np.array([[601.3, 0, 322.7], [0, 598.9, 241.1], [0, 0, 1]]), [], 640, 480
    )
    right = CameraIntrinsics(
        np.array([[588.2, 0, 318.4], [0, 590.6, 236.3], [0, 0, 1]]), [], 640, 480
    )
    R, _ = cv2.Rodrigues(np.array([0.03, -0.12, 0.02]))
    return StereoRig(left, right, R, np.array([-0.064, 0.002, 0.004]))


def _lines(rng: np.random.Generator, k: int) -> tuple[np.ndarray, ...]:
    pl, pr = rng.uniform(-40.0, 680.0, (k, 2)), rng.uniform(-40.0, 680.0, (k, 2))
    dl = rng.normal(size=(k, 2)) * rng.uniform(1e-3, 20.0, (k, 1))
    dr = rng.normal(size=(k, 2)) * rng.uniform(1e-3, 20.0, (k, 1))
    return pl, dl, pr, dr, rng.normal(size=(k, 3)), rng.random(k) > 0.15


def test_the_axis_kernels_give_the_numpy_twins_bits_on_random_lines() -> None:
    rng = np.random.default_rng(181)
    for rig in (default_rig(), _turned_rig()):
        assert not (rig.left.has_distortion or rig.right.has_distortion)
        for trial in range(300):
            pl, dl, pr, dr, fb, finite = _lines(rng, trial % 9)
            if trial % 7 == 0 and len(dl):  # degenerate: a zero image direction
                dl[0] = 0.0
            for min_angle in (0.0, 0.05, 0.4):
                want = _axis_directions_numpy(rig, pl, dl, pr, dr, fb, finite, min_angle)
                got = _pinhole_directions(rig, pl, dl, pr, dr, fb, finite, min_angle)
                for name, a, b in zip(want._fields, want, got, strict=True):
                    assert a.dtype == b.dtype and a.shape == b.shape, name
                    assert np.array_equal(a, b, equal_nan=True), (name, trial, min_angle)


def test_pinhole_projection_and_normalisation_give_the_numpy_formulas_bits() -> None:
    rng = np.random.default_rng(182)
    cam = _turned_rig().right
    K, Ki = cam.K, cam.K_inv
    X = np.column_stack([rng.normal(size=(500, 2)), rng.uniform(-0.2, 2.0, 500)])
    X[:5, 2] = [0.0, -0.0, np.nan, 1e-300, -1.0]
    z = X[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = X[:, :2] / np.where(z > 0, z, np.nan)[:, None]
    want = np.stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], axis=1)
    assert np.array_equal(cam.project(X), want, equal_nan=True)
    assert np.isnan(cam.project(X[:3])).all() and np.isfinite(cam.project(X[3:4])).all()
    uv = rng.uniform(-100.0, 800.0, (500, 2))
    want = np.stack([Ki[0, 0] * uv[:, 0] + Ki[0, 2], Ki[1, 1] * uv[:, 1] + Ki[1, 2]], axis=1)
    assert np.array_equal(cam.pixels_to_normalized(uv), want)
    assert np.array_equal(cam.pixels_to_normalized(uv[:0]), np.zeros((0, 2)))
    assert not Ki.flags.writeable and cam.K_inv is Ki  # computed once, not mutable


def test_the_fused_arc_offsets_give_the_numpy_glues_bits() -> None:
    """`arc_fit_offset` of a pinhole camera (one compiled call) against its rings,
    projection and fits glued in numpy as for a distorting lens; the rings' angles are
    numpy's."""
    from handbridge.stereo.sphere_image import (
        OUTLINE_POINTS,
        _arc_circle_offsets,
        _tangent_rings,
        arc_fit_offset,
        ring_angles,
    )

    angles = ring_angles()  # computed once, numpy's cosines and sines
    t = 2.0 * np.pi * np.arange(OUTLINE_POINTS) / OUTLINE_POINTS
    assert np.array_equal(angles, np.column_stack([np.cos(t), np.sin(t)]))
    rng = np.random.default_rng(184)
    cam = _turned_rig().left
    K = cam.K
    for trial in range(200):
        k = trial % 7
        c = np.column_stack([rng.normal(0.0, 0.1, (k, 2)), rng.uniform(-0.05, 0.8, k)])
        r = rng.uniform(0.004, 0.02, k)
        if k:
            c[0] = [0.0, 0.0, 0.005]  # one holding the camera centre
        d = rng.normal(size=(k, 2))
        half = float(rng.uniform(0.3, 3.0))
        got = arc_fit_offset(cam, c, r, d, half)
        ring, ok = _tangent_rings(c, r, angles)
        X = np.vstack([ring.reshape(-1, 3), np.where(ok[:, None], c, [[0.0, 0.0, 1.0]])])
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = X[:, :2] / np.where(X[:, 2] > 0, X[:, 2], np.nan)[:, None]
        uv = np.stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], axis=1)
        rings = np.ascontiguousarray(uv[: k * OUTLINE_POINTS].reshape(k, OUTLINE_POINTS, 2))
        want = _arc_circle_offsets(
            rings, np.ascontiguousarray(uv[k * OUTLINE_POINTS :]), d, float(np.cos(half)), ok
        )
        assert np.array_equal(got, want, equal_nan=True), trial


def test_pinhole_midpoint_triangulation_gives_the_normalise_then_triangulate_bits() -> None:
    from handbridge.stereo.triangulation import triangulate_midpoint

    rng = np.random.default_rng(185)
    for rig in (default_rig(), _turned_rig()):
        for n in (0, 1, 7, 300):
            X = np.column_stack([rng.normal(0.0, 0.15, (n, 2)), rng.uniform(0.2, 1.5, n)])
            pl, pr = rig.project(X)
            pl, pr = pl + rng.normal(0.0, 2.0, (n, 2)), pr + rng.normal(0.0, 2.0, (n, 2))
            xl, xr = rig.left.pixels_to_normalized(pl), rig.right.pixels_to_normalized(pr)
            want = triangulate_midpoint(xl, xr, rig.R, rig.T)
            got = rig.triangulate(pl, pr, "midpoint")
            assert np.array_equal(got, want, equal_nan=True), n
