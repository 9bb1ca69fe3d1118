"""Fingertips measured at a sliver's far end (`handbridge.vision.sliver_tips`): a tip
showing in one view only as a sliver beyond an object is triangulated from the sliver's
end and the other view's outline, and kept only at the finger's expected depth."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES
from handbridge.stereo import default_rig
from handbridge.vision.model_fit import Silhouette
from handbridge.vision.sliver_tips import SliverTipConfig, sliver_tips
from handbridge.vision.views import View

_TIP = np.array([0.016, 0.0, 0.5])
"""[m] the index fingertip's end (left camera frame): 16 mm beyond its distal joint."""
_DIP = np.array([0.0, 0.0, 0.5])


def _cap(end: np.ndarray, r: float, n: int = 24) -> np.ndarray:
    """(N, 2) [px] a finger's end pointing along +u: a half circle of radius ``r``
    ending at ``end``, with its two sides running 10 px back."""
    a = np.linspace(-np.pi / 2, np.pi / 2, n)
    centre = end - np.array([r, 0.0])
    arc = centre + r * np.column_stack([np.cos(a), np.sin(a)])
    back = np.linspace(10.0, 0.0, 6)[:, None] * np.array([[-1.0, 0.0]])
    top = centre + np.array([0.0, -r]) + back
    bottom = centre + np.array([0.0, r]) + back[::-1]
    return np.vstack([top, arc, bottom[::-1]])


def _scene(other_row: float = 0.0):  # type: ignore[no-untyped-def]
    """The rig, left and right `View` and `Silhouette`: in the left view the index tip
    shows only as a 2 px sliver beyond an object (a part on ``View.slivers``); in the
    right view its end forms the hand's outline, ``other_row`` [px] below where the tip
    projects (0: the same point)."""
    rig = default_rig()
    uv = rig.project(_TIP[None])
    origin = (int(uv[0][0, 0]) - 40, int(uv[0][0, 1]) - 40)
    sliver = np.zeros((80, 80), bool)
    end = uv[0][0] - origin
    sliver[int(end[1]) - 2 : int(end[1]) + 3, int(end[0]) - 1 : int(end[0]) + 1] = True
    part = _cap(uv[0][0], 2.0)[6:-6]  # the sliver's own rim: its arc only
    hand = np.zeros_like(sliver)
    hand[10:70, 5:20] = True
    left = View(mask=hand, origin=origin, parts=[part], whole=hand | sliver, slivers=sliver)
    right = View(mask=hand, origin=(int(uv[1][0, 0]) - 40, int(uv[1][0, 1]) - 40))
    outline_r = _cap(uv[1][0] + np.array([0.0, other_row]), 6.0)
    sils = (
        Silhouette(np.zeros((2, 2)), np.zeros(2), np.zeros((0, 2)), 1.0, np.zeros((0, 2))),
        Silhouette(np.zeros((2, 2)), np.zeros(2), outline_r, 1.0, outline_r),
    )
    return rig, (left, right), sils


def _fitted(tip: np.ndarray, dip: np.ndarray = _DIP) -> np.ndarray:
    """(21, 3) [m] keypoints with the index finger's tip and distal joint at ``tip`` and
    ``dip`` (the others far off)."""
    kp = np.tile(np.array([0.1, 0.1, 0.5]), (21, 1))
    kp[TIP_INDICES[1]] = tip
    kp[TIP_INDICES[1] - 1] = dip
    return kp


def test_a_tip_beyond_an_object_is_measured_at_the_slivers_far_end() -> None:
    """The fit put the tip 8 mm too far in depth (one pixel of disparity: what the
    outline cannot pin); the sliver's end and the other view's outline measure it
    within a millimetre."""
    rig, views, sils = _scene()
    fit_tip = _TIP + np.array([0.0, 0.0, 0.008])
    wanted = np.array([False, True, False, False, False])
    tips, ok = sliver_tips(rig, views, sils, _fitted(fit_tip), wanted, SliverTipConfig())
    assert ok.tolist() == [False, True, False, False, False]
    assert np.linalg.norm(tips[1] - _TIP) < 1e-3
    assert np.isnan(tips[[0, 2, 3, 4]]).all()
    # not asked for, or switched off: nothing measured
    none = np.zeros(5, bool)
    assert not sliver_tips(rig, views, sils, _fitted(fit_tip), none, SliverTipConfig())[1].any()
    off = SliverTipConfig(enabled=False)
    assert not sliver_tips(rig, views, sils, _fitted(fit_tip), wanted, off)[1].any()


def test_an_end_off_the_epipolar_line_is_not_a_measurement() -> None:
    """The other view's outline end 3 px below the sliver's epipolar line (a
    neighbour's tip, a knuckle): no tip is measured."""
    rig, views, sils = _scene(other_row=3.0)
    wanted = np.array([False, True, False, False, False])
    _, ok = sliver_tips(rig, views, sils, _fitted(_TIP), wanted, SliverTipConfig())
    assert not ok.any()


def test_a_tip_off_its_expected_depth_is_not_kept() -> None:
    """The fitted distal joint 3 cm nearer the cameras: the measured point lies 7 mm
    off the bone's length from it (not where that finger can reach): withheld; a
    looser ``bone_tol`` keeps it."""
    rig, views, sils = _scene()
    dip = _DIP + np.array([0.0, 0.0, -0.03])
    fit_tip = _TIP + np.array([0.0, 0.0, 0.008])
    wanted = np.array([False, True, False, False, False])
    _, ok = sliver_tips(rig, views, sils, _fitted(fit_tip, dip), wanted, SliverTipConfig())
    assert not ok.any()
    loose = SliverTipConfig(bone_tol=0.01)
    assert sliver_tips(rig, views, sils, _fitted(fit_tip, dip), wanted, loose)[1][1]


def test_a_tip_shown_without_a_sliver_is_left_to_the_fit() -> None:
    """No sliver near the fitted tip (the part's mask not on ``View.slivers``): the
    fit's verdict stands."""
    rig, views, sils = _scene()
    left = View(mask=views[0].mask, origin=views[0].origin, parts=views[0].parts)
    wanted = np.array([False, True, False, False, False])
    _, ok = sliver_tips(rig, (left, views[1]), sils, _fitted(_TIP), wanted, SliverTipConfig())
    assert not ok.any()


@pytest.mark.parametrize("field", ["near_px", "window_px", "epipolar_px", "bone_tol"])
def test_sliver_tip_settings_must_be_positive(field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        SliverTipConfig(**{field: 0.0})
    with pytest.raises(ConfigError, match="end_px"):
        SliverTipConfig(end_px=-1.0)
