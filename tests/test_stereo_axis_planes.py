"""A finger's 3D direction from its two image lines (`stereo.axis_planes`), and the
contour tips `TipAssociation.link` builds along it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import HandModel
from handbridge.stereo import StereoRig, default_rig
from handbridge.stereo.axis_planes import axis_directions
from handbridge.vision.association import TipAssociation
from handbridge.vision.contours import resample_count_closed, signed_area
from handbridge.vision.fingertips import FingertipConfig, detect_fingertips
from handbridge.vision.matching import MatchConfig, match_contours
from handbridge.vision.tip_axis import TipAxisConfig
from handbridge.vision.tip_radius import TipRadiusConfig
from handbridge.vision.tracker_config import TrackerConfig
from handbridge.vision.views import View


def _oblique_fingers(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Tip-sphere centres (n, 3) [m] in front of the default rig and unit finger
    directions (n, 3) 35-60 degrees out of the image plane (toward or away from the
    cameras) and turned 20-45 degrees from the image's vertical (toward the baseline)."""
    c = np.column_stack(
        [rng.uniform(-0.02, 0.14, n), rng.uniform(-0.08, 0.06, n), rng.uniform(0.38, 0.55, n)]
    )
    tilt = np.radians(rng.uniform(35.0, 60.0, n)) * rng.choice([-1.0, 1.0], n)
    turn = np.radians(rng.uniform(20.0, 45.0, n)) * rng.choice([-1.0, 1.0], n)
    a = np.column_stack([np.cos(tilt) * np.sin(turn), -np.cos(tilt) * np.cos(turn), np.sin(tilt)])
    return c, a


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_plane_crossing_is_exact_on_exact_projections(rng) -> None:
    rig = default_rig()
    c, a = _oblique_fingers(rng, 60)
    uv, uv_back = rig.project(c), rig.project(c - 0.02 * a)
    dl, dr = uv[0] - uv_back[0], uv[1] - uv_back[1]
    wrong = -a  # a fallback the crossing must not use
    got = axis_directions(rig, uv[0], dl, uv[1], dr, wrong, np.radians(2.0))
    assert got.crossed.all()
    assert _angle_deg(got.direction, a).max() < 1e-4
    # the sign follows the image directions, whatever their lengths
    flip = axis_directions(rig, uv[0], -3.0 * dl, uv[1], -dr, a, np.radians(2.0))
    assert _angle_deg(flip.direction, -a).max() < 1e-4


def test_planes_near_an_epipolar_plane_keep_the_fallback() -> None:
    rig = default_rig()
    # a finger along the baseline: both views see it along their epipolar lines
    c = np.array([[0.05, 0.0, 0.45]])
    a = rig.right_center / np.linalg.norm(rig.right_center)
    uv, uv_back = rig.project(c), rig.project(c - 0.02 * a[None])
    fallback = np.array([[0.0, -1.0, 0.0]])
    got = axis_directions(
        rig, uv[0], uv[0] - uv_back[0], uv[1], uv[1] - uv_back[1], fallback, np.radians(2.0)
    )
    assert not got.crossed[0]
    assert got.angle[0] < np.radians(2.0)
    np.testing.assert_array_equal(got.direction, fallback)
    nan = axis_directions(rig, np.full((1, 2), np.nan), [[0.0, 1.0]], uv[1], [[0.0, 1.0]],
                          fallback, 0.0)  # fmt: skip
    assert not nan.crossed[0]
    np.testing.assert_array_equal(nan.direction, fallback)


def _capsule_contour(
    rig: StereoRig, view: int, ends: tuple[np.ndarray, np.ndarray], r: float
) -> np.ndarray:
    """The (N, 2) [px] image contour of a capsule: the hull of its end spheres' exact
    outlines (each the tangent circle seen from that camera's centre)."""
    eye = (np.zeros(3), rig.right_center)[view]
    rings = []
    for e in ends:
        v = e - eye
        d = float(np.linalg.norm(v))
        w = v / d
        e1 = np.cross(w, [0.0, 1.0, 0.3])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(w, e1)
        t = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
        rho = r * np.sqrt(1.0 - (r / d) ** 2)
        ring = (e - w * r * r / d) + rho * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)
        rings.append(rig.project(ring)[view])
    hull = cv2.convexHull(np.vstack(rings).astype(np.float32)).reshape(-1, 2)
    hull = hull.astype(np.float64)
    if signed_area(hull) < 0:
        hull = hull[::-1]
    perimeter = float(np.hypot(*np.diff(np.vstack([hull, hull[:1]]), axis=0).T).sum())
    return resample_count_closed(hull, int(perimeter))


@pytest.mark.parametrize("seed", [3, 5])
def test_linked_tips_lie_along_oblique_fingers(seed: int) -> None:
    # A linked tip is its sphere centre plus the radius along the finger: with the
    # model's radius (measuring off), two models of other radii give the direction
    # back (tip_1 - tip_2 = (R_1 - R_2) d).
    rig = default_rig()
    rng = np.random.default_rng(seed)
    config = TrackerConfig()
    links = [
        TipAssociation(rig, HandModel.default(side="right", hand_length=length), config,
                       TipRadiusConfig(measure=False))
        for length in (0.15, 0.22)
    ]  # fmt: skip
    c, a = _oblique_fingers(rng, 24)
    errors = []
    for i in range(len(c)):
        r = 0.008
        ends = (c[i], c[i] - 0.12 * a[i])
        views = []
        for view in (0, 1):
            contour = _capsule_contour(rig, view, ends, r)
            tips = detect_fingertips(contour, rig.left.fx * r / c[i, 2], 1.0, config.fingertips)
            views.append(View(contour=contour, tips=tips))
        match = match_contours(views[0].contour, views[1].contour, rig.fundamental, MatchConfig())
        out = [assoc.link(views[0], views[1], match, float(c[i, 2])) for assoc in links]
        ok = out[0].valid & out[1].valid
        near = np.flatnonzero(ok & (np.linalg.norm(out[0].tips - c[i], axis=1) < 0.02))
        if len(near) != 1:  # the capsule's front end not linked
            continue
        near = int(near[0])
        errors.append(_angle_deg((out[1].tips - out[0].tips)[near : near + 1], a[i : i + 1])[0])
    err = np.array(errors)
    assert len(err) >= 8, f"{len(err)} of {len(c)} fingers linked"
    # Each view's point 3 radii back along its own image direction, triangulated
    # (af8fc9c), seeds 3 and 5: median direction error 8.2 and 7.9 deg, max 12.5 and 11.5;
    # the planes of the two views' distal axes crossed: median 0.6 and 0.7, max 1.4 and 1.9.
    assert np.median(err) < 2.0, err
    assert err.max() < 4.0, err


def test_bad_axis_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="min_plane_angle"):
        TipAxisConfig(min_plane_angle=-0.1)
    with pytest.raises(ConfigError, match="axis_arc"):
        FingertipConfig(axis_arc=0.0)
