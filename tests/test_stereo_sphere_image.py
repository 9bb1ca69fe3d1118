"""A fingertip's cap-arc circle under perspective, and the tip sphere triangulated from it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handbridge.errors import CalibrationError
from handbridge.hand import HandModel
from handbridge.stereo import StereoRig, default_rig
from handbridge.stereo.sphere_image import arc_fit_offset, sphere_centres
from handbridge.vision.association import TipAssociation
from handbridge.vision.contours import resample_count_closed, signed_area
from handbridge.vision.fingertips import detect_fingertips
from handbridge.vision.matching import MatchConfig, match_contours
from handbridge.vision.tip_radius import TipRadiusConfig
from handbridge.vision.tracker_config import TrackerConfig
from handbridge.vision.views import View

HALF_ARC = 1.25
"""The fingertip detector's cap arc [rad] (`FingertipConfig.fit_half_arc`)."""


def _outline(centre: np.ndarray, radius: float, eye: np.ndarray, n: int = 720) -> np.ndarray:
    """(n, 3) the exact silhouette of a sphere seen from ``eye``: its tangent circle."""
    v = centre - eye
    d = float(np.linalg.norm(v))
    w = v / d
    e1 = np.cross(w, [0.0, 1.0, 0.3])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(w, e1)
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = radius * np.sqrt(1.0 - (radius / d) ** 2)
    return (centre - w * radius**2 / d) + ring * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)


def _arc_circle(p: np.ndarray, centre_px: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """Kasa circle centre of the outline points ``p`` within HALF_ARC of ``toward``."""
    rel = p - centre_px
    cos = rel @ toward / np.linalg.norm(rel, axis=1)
    q = p[cos >= np.cos(HALF_ARC)]
    a = np.column_stack([2 * q[:, 0], 2 * q[:, 1], np.ones(len(q))])
    sol = np.linalg.lstsq(a, (q**2).sum(axis=1), rcond=None)[0]
    return sol[:2]


def _fingertips(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tip-sphere centres (n, 3) [m], finger directions (n, 3) and radii (n,) [m] of
    fingers in front of the default rig, pointing up and partly toward the cameras."""
    c = np.column_stack(
        [rng.uniform(-0.05, 0.2, n), rng.uniform(-0.12, 0.08, n), rng.uniform(0.38, 0.6, n)]
    )
    a = np.column_stack([rng.uniform(-0.4, 0.4, n), -np.ones(n), rng.uniform(-0.7, 0.2, n)])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return c, a, rng.uniform(0.006, 0.009, n)


def _eyes(rig: StereoRig) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(3), rig.right_center


def test_arc_circles_triangulate_near_and_sphere_centres_removes_it(rng) -> None:
    rig = default_rig()
    c, a, r = _fingertips(rng, 40)
    uv = rig.project(c)
    uv_apex = rig.project(c + a * r[:, None])
    centres = np.zeros((2, len(c), 2))
    directions = np.zeros((2, len(c), 2))
    for view, eye in enumerate(_eyes(rig)):
        for i in range(len(c)):
            p = rig.project(_outline(c[i], r[i], eye))[view]
            d = uv_apex[view][i] - uv[view][i]
            directions[view, i] = d / np.linalg.norm(d)
            centres[view, i] = _arc_circle(p, uv[view][i], directions[view, i])
        offset = arc_fit_offset(
            rig.left if view == 0 else rig.right,
            c if view == 0 else rig.to_right(c),
            r,
            directions[view],
            HALF_ARC,
        )
        np.testing.assert_allclose(offset, centres[view] - uv[view], atol=0.03)
    plain = rig.triangulate(centres[0], centres[1], "midpoint")
    # The cause: the cap-arc circles' centres triangulate nearer the cameras.
    assert np.median(plain[:, 2] - c[:, 2]) < -0.0004
    fixed = sphere_centres(rig, centres[0], centres[1], r, directions[0], directions[1], HALF_ARC)
    assert np.abs(fixed - c).max() < 1e-4


def _capsule_contour(rig: StereoRig, view: int, ends: tuple[np.ndarray, np.ndarray], r: float):
    """The (N, 2) [px] image contour of a capsule (the hull of its end spheres' images)."""
    eye = _eyes(rig)[view]
    pts = np.vstack([rig.project(_outline(e, r, eye))[view] for e in ends])
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if signed_area(hull) < 0:
        hull = hull[::-1]
    perimeter = float(np.hypot(*np.diff(np.vstack([hull, hull[:1]]), axis=0).T).sum())
    return resample_count_closed(hull, int(perimeter))


@pytest.mark.parametrize("seed", [0, 1])
def test_linked_contour_tips_are_not_pulled_toward_the_cameras(seed: int) -> None:
    # A linked tip is its sphere centre plus the model's tip radius along the finger
    # (the measured radius off: this checks the centre): two models of other radii give
    # the centre back (tip_1 - (tip_1 - tip_2) R_1 / dR).
    rig = default_rig()
    rng = np.random.default_rng(seed)
    config = TrackerConfig()
    links = []
    for length in (0.16, 0.21):
        model = HandModel.default(side="right", hand_length=length)
        assoc = TipAssociation(rig, model, config, TipRadiusConfig(measure=False))
        links.append((assoc, float(np.mean(model.finger_radii[1:]))))
    errors = []
    c, a, r = _fingertips(rng, 16)
    for i in range(len(c)):
        ends = (c[i], c[i] - 0.09 * a[i])
        views = []
        for view in (0, 1):
            contour = _capsule_contour(rig, view, ends, float(r[i]))
            tips = detect_fingertips(contour, rig.left.fx * r[i] / c[i, 2], 1.0, config.fingertips)
            views.append(View(contour=contour, tips=tips))
        match = match_contours(views[0].contour, views[1].contour, rig.fundamental, MatchConfig())
        out = [assoc.link(views[0], views[1], match, float(c[i, 2])) for assoc, _ in links]
        assert out[0].valid.any(), f"finger {i}: no linked tip"
        (_, r1), (_, r2) = links
        centres = out[0].tips - (out[0].tips - out[1].tips) * r1 / (r1 - r2)
        found = centres[out[0].valid]
        errors.append(found[np.argmin(np.linalg.norm(found - c[i], axis=1))] - c[i])
    err = np.array(errors)
    # Before the arc-fit offsets were taken off (b5641b3), seeds 0 and 1: median depth
    # error -0.06 and -0.49 mm, median error 0.57 and 0.59 mm; now under 0.01 and 0.05 mm.
    assert abs(np.median(err[:, 2])) < 0.0002, err * 1e3
    assert np.median(np.linalg.norm(err, axis=1)) < 0.0004, err * 1e3


def test_bad_arguments_are_refused() -> None:
    rig = default_rig()
    with pytest.raises(CalibrationError, match="half_arc"):
        arc_fit_offset(rig.left, np.array([[0.0, 0.0, 0.5]]), 0.008, np.array([[0, -1.0]]), 0.0)
    with pytest.raises(CalibrationError, match="directions"):
        arc_fit_offset(rig.left, np.array([[0.0, 0.0, 0.5]]), 0.008, np.zeros((2, 2)), 1.0)
    with pytest.raises(CalibrationError, match="right ones"):
        sphere_centres(rig, np.zeros((2, 2)), np.zeros((1, 2)), 0.008, np.zeros((2, 2)),
                       np.zeros((1, 2)), 1.0)  # fmt: skip
