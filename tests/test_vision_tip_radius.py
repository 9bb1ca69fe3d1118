"""A contour tip is its circle centre plus the fingertip radius its own circle fits
measure in both views (`handbridge.vision.tip_radius`), not the hand model's."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand.joints import TIP_INDICES
from handbridge.render.source import SyntheticConfig, SyntheticSource
from handbridge.stereo import default_rig
from handbridge.vision import HandTracker, TrackerConfig
from handbridge.vision.tip_radius import TipRadiusConfig, measured_radius, tip_radius


def test_a_spheres_circle_radii_in_both_views_give_its_radius() -> None:
    rig = default_rig()
    centres = np.array([[0.02, -0.01, 0.45], [-0.03, 0.04, 0.60]])
    r = np.array([0.009, 0.006])  # [m]
    z_right = rig.to_right(centres)[:, 2]
    px_l = r * rig.left.fx / centres[:, 2]
    px_r = r * rig.right.fx / z_right
    np.testing.assert_allclose(measured_radius(rig, centres, px_l, px_r), r, rtol=1e-9)
    # within the band around the model's radius: the measurement; outside: clipped
    np.testing.assert_allclose(tip_radius(rig, centres, px_l, px_r, 0.008), r)
    np.testing.assert_allclose(tip_radius(rig, centres, px_l, px_r, 0.012), [0.009, 0.0084])
    # not measured, behind the camera, or measuring off: the model's radius
    behind = centres * np.array([1.0, 1.0, -1.0])
    assert np.isnan(measured_radius(rig, behind, px_l, px_r)).all()
    np.testing.assert_allclose(tip_radius(rig, behind, px_l, px_r, 0.008), 0.008)
    off = TipRadiusConfig(measure=False)
    np.testing.assert_allclose(tip_radius(rig, centres, px_l, px_r, 0.008, off), 0.008)


@pytest.mark.parametrize("band", [(0.0, 1.3), (1.1, 1.3), (0.7, 0.9)])
def test_the_band_must_hold_the_models_radius(band: tuple[float, float]) -> None:
    with pytest.raises(ConfigError, match="band"):
        TipRadiusConfig(band=band)


def _contour_tip_error(length: float) -> float:
    """Median error [m] of the contour tracker's (no fit) seen tips on a 0.16 m hand
    tracked with a model of ``length`` [m]."""
    rig = default_rig()
    cfg = SyntheticConfig(
        sequence="waving", frames=8, side="right", hand_length=0.16, seed=4242, masks=False
    )
    with SyntheticSource(cfg, rig=rig) as src:
        frames = list(src)
    tracker = HandTracker(rig, TrackerConfig(side="right", hand_length=length, model_fit=False))
    errors: list[float] = []
    for frame in frames:
        assert frame.truth is not None
        obs = tracker.observe(frame.without_truth())
        e = np.linalg.norm(obs.tips - frame.truth.keypoints_left[list(TIP_INDICES)], axis=1)
        errors += e[obs.tips_seen].tolist()
    assert len(errors) >= 30
    return float(np.median(errors))


def test_contour_tips_of_a_hand_thinner_than_the_model_are_not_pushed_past_the_tip() -> None:
    # a model 31 % too long has fingertips 31 % too thick: with its radius every contour
    # tip lands beyond the finger's end (2.9 mm median); measured, 1.4 mm
    told_true = _contour_tip_error(0.16)
    told_long = _contour_tip_error(0.21)
    assert told_long < 2.0e-3
    assert told_long < 1.3 * told_true
