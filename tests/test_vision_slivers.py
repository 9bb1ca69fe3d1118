"""Fingertip slivers smaller than a part (``TrackerConfig.sliver_area``): a fingertip
showing a few pixels beyond an object's edge joins the hand's fit silhouette where an
object borders it, and only there."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_vision_support import SKIN_TONES_BGR, background
from test_vision_tracker import skin  # noqa: F401  (the module's skin model fixture)

from handbridge.errors import ConfigError
from handbridge.stereo import default_rig
from handbridge.vision import HandTracker, SkinModel, TrackerConfig


def _scene(bar_end: int, bar_colour: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A plain image with a skin ellipse (the hand, right end at u = 365), a bar of
    ``bar_colour`` over u 355..``bar_end`` across it, and the mask of the skin left
    beyond the bar (the sliver)."""
    img = background(np.random.default_rng(0), 480, 640)
    cv2.ellipse(img, (320, 240), (45, 28), 0.0, 0.0, 360.0, SKIN_TONES_BGR[0], -1)
    cv2.rectangle(img, (355, 200), (bar_end, 280), bar_colour, -1)
    sliver = np.all(img == SKIN_TONES_BGR[0], axis=2)
    sliver[:, : bar_end + 1] = False
    return img, sliver


def _view(img: np.ndarray, skin_model: SkinModel, grouped: bool, cfg: TrackerConfig):  # type: ignore[no-untyped-def]
    tracker = HandTracker(default_rig(), cfg, skin=skin_model)
    proc = tracker._views[0]
    blobs = proc.blobs(img, tracker._frames)
    assert blobs
    if not grouped:
        proc._grouped.clear()
    return proc.region(img, blobs[0], 0.5)


def _joined(view, sliver: np.ndarray) -> int:  # type: ignore[no-untyped-def]
    """How many of the sliver's pixels lie on the view's fit silhouette."""
    assert view.silhouette is not None
    x0, y0 = view.origin
    h, w = view.silhouette.shape
    want = sliver[y0 : y0 + h, x0 : x0 + w]
    assert want.sum() == sliver.sum()  # within the region
    return int((view.silhouette & want).sum())


@pytest.mark.parametrize("grouped", [True, False])
def test_a_fingertip_sliver_smaller_than_a_part_joins_beside_an_object(
    skin: SkinModel,  # noqa: F811
    grouped: bool,
) -> None:
    """The tip 2 px beyond a held object's edge (under ``part_area``'s 30 px^2, as a
    fingertip just past a cylinder in one view) joins the silhouette, not the tracked
    mask; with ``sliver_area`` 0 it stays out (as before)."""
    img, sliver = _scene(363, (200, 120, 40))
    cfg = TrackerConfig()
    n = int(sliver.sum())
    assert cfg.sliver_area * cfg.min_hand_area <= n < cfg.part_area * cfg.min_hand_area
    view = _view(img, skin, grouped, cfg)
    assert view.parts and view.mask is not None
    assert _joined(view, sliver) >= 0.9 * n
    x0, y0 = view.origin
    h, w = view.mask.shape
    assert not (view.mask & sliver[y0 : y0 + h, x0 : x0 + w]).any()
    off = _view(img, skin, grouped, TrackerConfig(sliver_area=0.0))
    assert _joined(off, sliver) == 0


def test_a_sliver_beyond_background_or_below_sliver_area_stays_out(
    skin: SkinModel,  # noqa: F811
) -> None:
    """The same sliver beyond a bar of the background's colour (no object borders it)
    is no part of the hand, nor one under ``sliver_area`` beside an object."""
    img, sliver = _scene(363, (150, 120, 100))
    assert _joined(_view(img, skin, False, TrackerConfig()), sliver) == 0
    img, sliver = _scene(364, (200, 120, 40))
    cfg = TrackerConfig()
    assert 0 < sliver.sum() < cfg.sliver_area * cfg.min_hand_area
    assert _joined(_view(img, skin, False, cfg), sliver) == 0


def test_sliver_area_must_lie_within_part_area() -> None:
    with pytest.raises(ConfigError, match="sliver_area"):
        TrackerConfig(sliver_area=0.03)
    with pytest.raises(ConfigError, match="sliver_area"):
        TrackerConfig(sliver_area=-0.001)


def _pair_views(right_sliver: bool):  # type: ignore[no-untyped-def]
    """Left and right `View` of a hand (a disc) at 0.5 m with a sliver beside it in the
    left view; in the right view the same sliver where a point at that depth moves to
    (``right_sliver``) or nothing there."""
    from handbridge.vision.views import View

    rig = default_rig()
    p = np.array([[0.0, 0.0, 0.5], [0.0, 0.05, 0.45]])  # the palm; the fingertip, nearer
    uv = rig.project(p)
    views = []
    for k in range(2):
        hand = np.zeros((200, 240), bool)
        origin = (int(uv[k][0, 0]) - 120, int(uv[k][0, 1]) - 100)
        cv2.circle(hand.view(np.uint8), (120, 100), 30, 1, -1)
        tip = np.rint(uv[k][1] - origin).astype(int)
        sliver = np.zeros_like(hand)
        if k == 0 or right_sliver:
            sliver[tip[1] - 2 : tip[1] + 3, tip[0] - 2 : tip[0] + 2] = True
        ys, xs = np.nonzero(sliver)
        contour = np.column_stack([xs, ys]).astype(np.float64) + origin
        views.append(
            View(
                mask=hand,
                origin=origin,
                parts=[contour] if sliver.any() else [],
                whole=hand | sliver if sliver.any() else None,
                slivers=sliver if sliver.any() else None,
            )
        )
    return rig, views


@pytest.mark.parametrize("paired", [True, False])
def test_a_sliver_stays_only_where_the_other_view_shows_it(paired: bool) -> None:
    """A sliver (5 cm nearer than the palm) that the other view shows at its depth
    stays in the fit's silhouette; one that view does not show leaves it (a speck
    of skin colour beside an object, or a tip hidden in the other view: in one view
    only it fitted hidden thumbs onto the slivers, 7-25 mm off)."""
    from handbridge.vision.slivers import paired_slivers

    rig, views = _pair_views(paired)
    left, right = paired_slivers(rig, (views[0], views[1]), (0.38, 0.53))
    assert views[0].slivers is not None
    if paired:
        assert left.slivers is not None and left.whole is not None and left.parts
        assert right.slivers is not None
    else:
        assert left.slivers is None and left.whole is None and not left.parts
    assert left.mask is views[0].mask
    # no depth known: no sliver is kept
    left, _ = paired_slivers(rig, (views[0], views[1]), (np.nan, np.nan))
    assert left.slivers is None
