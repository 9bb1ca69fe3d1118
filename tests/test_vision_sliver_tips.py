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

_DIP = np.array([0.0, 0.0, 0.5])
"""[m] the index finger's distal joint (left camera frame)."""
_AXIS = np.array([1.0, 0.0, -0.577]) / np.linalg.norm([1.0, 0.0, -0.577])
"""Its distal bone's direction: along +u, turned 30 degrees toward the cameras."""
_RADIUS = 0.008
"""[m] the tip sphere's radius."""
_TIP = _DIP + 0.016 * _AXIS
"""[m] the fingertip's end, 16 mm beyond the joint."""
_sight = _TIP / np.linalg.norm(_TIP)
_rim = _AXIS - (_AXIS @ _sight) * _sight
_RIM = _TIP - _RADIUS * _AXIS + _RADIUS * _rim / np.linalg.norm(_rim)
"""[m] where the outline's end lies in both views: the tip sphere's rim along the bone's
direction square to the line of sight (about 4 mm from the tip's end)."""
_RADII = np.full(5, _RADIUS)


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


def _scene(other_row: float = 0.0, other_col: float = 0.0):  # type: ignore[no-untyped-def]
    """The rig, left and right `View` and `Silhouette`: in the left view the index tip
    shows only as a 2 px sliver beyond an object (a part on ``View.slivers``); in the
    right view its end forms the hand's outline, ``other_row`` [px] below and
    ``other_col`` [px] right of where the tip's rim projects (0: the same point)."""
    rig = default_rig()
    uv = rig.project(_RIM[None])
    origin = (int(uv[0][0, 0]) - 40, int(uv[0][0, 1]) - 40)
    sliver = np.zeros((80, 80), bool)
    end = uv[0][0] - origin
    sliver[int(end[1]) - 2 : int(end[1]) + 3, int(end[0]) - 1 : int(end[0]) + 1] = True
    part = _cap(uv[0][0], 2.0)[6:-6]  # the sliver's own rim: its arc only
    hand = np.zeros_like(sliver)
    hand[10:70, 5:20] = True
    left = View(mask=hand, origin=origin, parts=[part], whole=hand | sliver, slivers=sliver)
    right = View(mask=hand, origin=(int(uv[1][0, 0]) - 40, int(uv[1][0, 1]) - 40))
    outline_r = _cap(uv[1][0] + np.array([other_col, other_row]), 6.0)
    sils = (
        Silhouette(np.zeros((2, 2)), np.zeros(2), np.zeros((0, 2)), 1.0, np.zeros((0, 2))),
        Silhouette(np.zeros((2, 2)), np.zeros(2), outline_r, 1.0, outline_r),
    )
    return rig, (left, right), sils


def _fitted(shift: np.ndarray, dip: np.ndarray = _DIP) -> np.ndarray:
    """(21, 3) [m] keypoints with the index finger's tip and distal joint where they are,
    moved by ``shift`` (3,) [m] (the distal joint at ``dip``; the others far off)."""
    kp = np.tile(np.array([0.1, 0.1, 0.5]), (21, 1))
    kp[TIP_INDICES[1]] = _TIP + shift
    kp[TIP_INDICES[1] - 1] = dip + shift
    return kp


def test_a_tip_beyond_an_object_is_measured_at_the_slivers_far_end() -> None:
    """The fit put the finger 8 mm too far (one pixel of disparity: what the outline
    cannot pin); the sliver's end and the other view's outline end (the tip sphere's
    rim, about 4 mm from the tip's end) measure the tip within a millimetre."""
    rig, views, sils = _scene()
    assert np.linalg.norm(_RIM - _TIP) > 0.003
    shift = np.array([0.0, 0.0, 0.008])
    wanted = np.array([False, True, False, False, False])
    cfg = SliverTipConfig()
    tips, ok = sliver_tips(rig, cfg, views, sils, _fitted(shift), _RADII, wanted)
    assert ok.tolist() == [False, True, False, False, False]
    assert np.linalg.norm(tips[1] - _TIP) < 1e-3
    assert np.isnan(tips[[0, 2, 3, 4]]).all()
    # not asked for, or switched off: nothing measured
    none = np.zeros(5, bool)
    assert not sliver_tips(rig, cfg, views, sils, _fitted(shift), _RADII, none)[1].any()
    off = SliverTipConfig(enabled=False)
    assert not sliver_tips(rig, off, views, sils, _fitted(shift), _RADII, wanted)[1].any()


def test_an_end_off_the_epipolar_line_is_not_a_measurement() -> None:
    """The other view's outline end 3 px below the sliver's epipolar line (a
    neighbour's tip, a knuckle): no tip is measured."""
    rig, views, sils = _scene(other_row=3.0)
    wanted = np.array([False, True, False, False, False])
    _, ok = sliver_tips(rig, SliverTipConfig(), views, sils, _fitted(np.zeros(3)), _RADII, wanted)
    assert not ok.any()


def test_a_tip_off_its_expected_depth_is_not_kept() -> None:
    """The other view's outline end 3 px short along the epipolar line (another point of
    the finger): triangulated, it lies 14 mm nearer, about a centimetre off the fitted
    distal bone's reach (not where that finger's tip can be): withheld; a looser
    ``bone_tol`` keeps it."""
    rig, views, sils = _scene(other_col=-3.0)
    wanted = np.array([False, True, False, False, False])
    kp = _fitted(np.zeros(3))
    assert not sliver_tips(rig, SliverTipConfig(), views, sils, kp, _RADII, wanted)[1].any()
    loose = SliverTipConfig(bone_tol=0.05)
    assert sliver_tips(rig, loose, views, sils, kp, _RADII, wanted)[1][1]


def test_a_tip_shown_without_a_sliver_is_left_to_the_fit() -> None:
    """No sliver near the fitted tip (the part's mask not on ``View.slivers``): the
    fit's verdict stands."""
    rig, views, sils = _scene()
    left = View(mask=views[0].mask, origin=views[0].origin, parts=views[0].parts)
    wanted = np.array([False, True, False, False, False])
    kp = _fitted(np.zeros(3))
    _, ok = sliver_tips(rig, SliverTipConfig(), (left, views[1]), sils, kp, _RADII, wanted)
    assert not ok.any()


@pytest.mark.parametrize("field", ["near_px", "window_px", "epipolar_px", "bone_tol"])
def test_sliver_tip_settings_must_be_positive(field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        SliverTipConfig(**{field: 0.0})
    with pytest.raises(ConfigError, match="end_px"):
        SliverTipConfig(end_px=-1.0)
