"""Fitted tips inside the silhouette reported on image evidence (`handbridge.vision.tip_edges`,
`handbridge.vision.one_view`): the edges along a fitted fingertip's projected outline in
both views, and a tip forming the outline in one view."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handbridge.errors import ConfigError, VisionError
from handbridge.stereo import default_rig
from handbridge.vision.one_view import OneViewConfig, one_view_tips
from handbridge.vision.tip_edges import TipEdgeConfig, outline_edges

_RADIUS = 0.008
"""[m] every tip sphere's radius."""
_RADII = np.full(5, _RADIUS)
_INDEX = np.array([False, True, False, False, False])


def _hand(offset: np.ndarray | None = None) -> np.ndarray:
    """(21, 3) [m] keypoints whose index finger's distal bone runs along +x at 0.5 m (the
    other fingers 6 cm apart below it); ``offset`` moves the whole hand."""
    kp = np.zeros((21, 3))
    for f in range(5):
        base = np.array([-0.04, 0.06 * (f - 1), 0.5])
        for j in range(4):
            kp[4 * f + 1 + j] = base + np.array([0.02 * j, 0.0, 0.0])
    kp[0] = np.array([-0.1, 0.0, 0.5])
    return kp + (np.zeros(3) if offset is None else offset)


def _render(kp: np.ndarray, inside: int = 120, finger: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Both views of a uniform patch of skin (``inside``) with the index finger's distal
    capsule (joint to tip sphere, radius `_RADIUS`) drawn brighter (``finger``)."""
    rig = default_rig()
    d = kp[8] - kp[7]
    d /= np.linalg.norm(d)
    centre = kp[8] - _RADIUS * d
    images = []
    for v, cam in enumerate((rig.left, rig.right)):
        img = np.full((cam.height, cam.width, 3), inside, np.uint8)
        uv_c = rig.project(centre[None])[v][0]
        uv_j = rig.project(kp[7][None])[v][0]
        r = cam.fx * _RADIUS / centre[2]
        shift = 4  # sub-pixel drawing
        c = np.rint(uv_c * 2**shift).astype(int)
        cv2.circle(img, tuple(c), round(r * 2**shift), (finger,) * 3, -1, cv2.LINE_AA, shift)
        ax = (uv_c - uv_j) / np.linalg.norm(uv_c - uv_j)
        n = np.array([-ax[1], ax[0]]) * r
        quad = np.array([uv_j + n, uv_c + n, uv_c - n, uv_j - n]) * 2**shift
        cv2.fillPoly(img, [np.rint(quad).astype(np.int32)], (finger,) * 3, cv2.LINE_AA, shift)
        images.append(img)
    return images[0], images[1]


def test_a_tip_placed_on_its_fingers_edges_is_supported_in_both_views() -> None:
    rig = default_rig()
    kp = _hand()
    images = _render(kp)
    support = outline_edges(rig, kp, _RADII, images, _INDEX, TipEdgeConfig())
    assert support[1] >= 0.9
    assert np.isnan(support[[0, 2, 3, 4]]).all()  # only the tips asked for


def test_a_tip_fitted_beside_the_finger_the_images_show_is_not_supported() -> None:
    rig = default_rig()
    images = _render(_hand())
    cfg = TipEdgeConfig()
    # the fit 5 mm off across the finger (about 4-5 px): the edges lie beyond tol_px
    moved = _hand(np.array([0.0, 0.005, 0.0]))
    assert outline_edges(rig, moved, _RADII, images, _INDEX, cfg)[1] < 0.5
    # 6 mm along it: the end cap's edge misses
    along = _hand(np.array([0.006, 0.0, 0.0]))
    assert outline_edges(rig, along, _RADII, images, _INDEX, cfg)[1] < cfg.fraction


def test_an_image_without_edges_supports_no_tip() -> None:
    rig = default_rig()
    kp = _hand()
    flat = _render(kp, finger=120)  # the finger drawn in the skin's own colour
    assert outline_edges(rig, kp, _RADII, flat, _INDEX, TipEdgeConfig())[1] == 0.0
    # a faint edge, under min_gradient, does not count either
    faint = _render(kp, finger=124)
    assert outline_edges(rig, kp, _RADII, faint, _INDEX, TipEdgeConfig())[1] == 0.0
    assert outline_edges(rig, kp, _RADII, faint, _INDEX, TipEdgeConfig(min_gradient=1.0))[1] > 0.9


def test_a_tip_projected_outside_the_image_has_no_support() -> None:
    rig = default_rig()
    kp = _hand(np.array([0.6, 0.0, 0.0]))  # far right of both views
    images = _render(_hand())
    assert np.isnan(outline_edges(rig, kp, _RADII, images, _INDEX, TipEdgeConfig())[1])


def test_bad_inputs_and_settings_are_refused() -> None:
    rig = default_rig()
    images = _render(_hand())
    with pytest.raises(VisionError, match="keypoints"):
        outline_edges(rig, np.zeros((20, 3)), _RADII, images, _INDEX, TipEdgeConfig())
    with pytest.raises(ConfigError, match="fraction"):
        TipEdgeConfig(fraction=0.0)
    with pytest.raises(ConfigError, match="tol_px"):
        TipEdgeConfig(tol_px=7.0)
    with pytest.raises(ConfigError, match="search_px"):
        TipEdgeConfig(search_px=-1.0)
    with pytest.raises(ConfigError, match="min_gradient"):
        TipEdgeConfig(min_gradient=-1.0)


def test_a_tip_forming_one_views_outline_is_shown() -> None:
    cfg = OneViewConfig()
    tip = np.zeros((2, 5), np.int64)
    finger = np.zeros((2, 5), np.int64)
    tip[1, 2], finger[1, 2] = 12, 6  # the middle tip on the right view's outline
    tip[0, 3], finger[1, 3] = 12, 6  # the ring's counts in different views: not shown
    tip[0, 4], finger[0, 4] = 12, 2  # the little finger's own points too few
    assert one_view_tips(tip, finger, cfg).tolist() == [False, False, True, False, False]
    assert not one_view_tips(tip, finger, OneViewConfig(enabled=False)).any()
    assert one_view_tips(tip, finger, OneViewConfig(finger_points=2)).tolist() == [
        False,
        False,
        True,
        False,
        True,
    ]
    with pytest.raises(VisionError, match=r"\(2, 5\)"):
        one_view_tips(tip[:, :4], finger, cfg)
    with pytest.raises(ConfigError, match="tip_points"):
        OneViewConfig(tip_points=0)
    with pytest.raises(ConfigError, match="finger_points"):
        OneViewConfig(finger_points=1.5)  # type: ignore[arg-type]


@pytest.mark.slow
def test_withheld_tips_inside_the_silhouette_are_reported_on_the_images_evidence() -> None:
    """A random-pose render the rules were not tuned on (seed 6303; tuning used
    6201-6228): the ring tip forming the left view's outline (frame 7) and the middle
    tip in front of the palm whose edges both views show (frame 14), each withheld by
    the occluder test (clutter beside the tip), are reported from the fit within 2 mm."""
    from handbridge.hand import TIP_INDICES
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.vision import HandTracker, TrackerConfig

    rig = default_rig()
    cfg = SyntheticConfig(
        frames=30,
        sequence="random",
        side="right",
        hand_length=0.21,
        background="clutter",
        seed=6303,
        with_object=False,
    )
    tracker = HandTracker(rig, TrackerConfig(side="right", estimate_size=True))
    found = {}
    with SyntheticSource(cfg, rig=rig) as src:
        for i, frame in enumerate(src):
            obs = tracker.observe(frame.without_truth())
            if i in (7, 14):
                err = np.linalg.norm(
                    obs.tips - frame.truth.keypoints_left[list(TIP_INDICES)], axis=1
                )
                found[i] = (tuple(tracker._fit.last_verdict), obs.tips_source, err)
            if i == 14:
                break
    verdict, source, err = found[7]
    assert verdict[3] == "one_view" and source[3] == "fit" and err[3] < 0.002
    verdict, source, err = found[14]
    assert verdict[2] == "edges" and source[2] == "fit" and err[2] < 0.002
