"""The online hand-size estimate (`handbridge.vision.hand_size`) on rendered hands."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import HandModel
from handbridge.hand.joints import Side
from handbridge.hand.profile import HandProfile
from handbridge.render.source import SyntheticConfig, SyntheticSource
from handbridge.stereo import StereoFrame, default_rig
from handbridge.vision import HandTracker, TrackerConfig
from handbridge.vision.hand_size import HandSizeConfig, HandSizeEstimator, calibrate_profile


def _frames(length: float, side: str, n: int, seed: int) -> list[StereoFrame]:
    cfg = SyntheticConfig(
        sequence="waving",
        frames=n,
        side=side,
        hand_length=length,
        seed=seed,
        masks=False,  # type: ignore[arg-type]
    )
    with SyntheticSource(cfg) as src:
        return list(src)


@pytest.mark.parametrize("depth_points", [0, 30])
def test_tracker_converges_to_the_hands_length_with_bounded_state(depth_points: int) -> None:
    frames = _frames(0.205, "right", 10, seed=21)
    size = HandSizeConfig(min_frames=2, memory=3, every=1, depth_points=depth_points)
    tracker = HandTracker(default_rig(), TrackerConfig(estimate_size=True, size=size))
    assert tracker.model.hand_length == pytest.approx(0.18)
    lengths = []
    for fr in frames:
        obs = tracker.observe(fr.without_truth())
        lengths.append(tracker.model.hand_length)
        assert "hand_size" in obs.timings
    sizer = tracker.sizer
    assert sizer is not None and sizer.known
    # memory bounds the state (past the provisional first measurements)
    assert sizer.samples == size.provisional + 3
    # started 12 % off; the estimate and the model it tracks with end within 1 %
    assert abs(sizer.hand_length / 0.205 - 1.0) < 0.01
    assert abs(tracker.model.hand_length / 0.205 - 1.0) < 0.01
    # rebuilt rarely: a jump at the start, at most a couple of refinements
    assert len(set(lengths)) <= 4


def test_calibrate_profile_measures_a_left_hand_and_keeps_proportions() -> None:
    frames = _frames(0.16, "left", 8, seed=22)
    start = HandProfile(side="right", finger_scales=(1.0, 1.02, 1.0, 1.0, 1.0))
    cal = calibrate_profile(frames, default_rig(), "left", start=start)
    p = cal.profile
    assert p.side == "left" and p.finger_scales == start.finger_scales
    assert abs(p.hand_length / 0.16 - 1.0) < 0.03
    assert cal.frames == 8 and 1 <= p.frames == len(cal.lengths) <= 8
    assert p.spread == pytest.approx(float(np.median(np.abs(cal.lengths - np.median(cal.lengths)))))


def test_calibrate_without_a_hand_says_so() -> None:
    rig = default_rig()
    blank = np.full((rig.left.height, rig.left.width, 3), 90, np.uint8)
    frames = [StereoFrame(blank, blank.copy(), i / 30.0, i / 30.0, i) for i in range(3)]
    with pytest.raises(VisionError, match=r"no frame .* \(3 stereo pairs, the hand found in 0\)"):
        calibrate_profile(frames, rig, "right")


def test_estimator_before_any_sample_and_rescale_hysteresis() -> None:
    model = HandModel.default(hand_length=0.19)
    est = HandSizeEstimator(default_rig(), model)
    assert est.hand_length == 0.19 and est.samples == 0 and est.spread == 0.0
    assert est.rescale(0.19) is None and est.wants()
    grid = est.grid()
    assert len(grid) == 5 and grid[0] < 0.19 < grid[-1]
    assert est.grid(fine=False)[0] == pytest.approx(0.19 * 0.8)


def test_estimator_probes_other_sizes_while_nothing_is_measured() -> None:
    """Frames without a measurement (no fit explains the hand at the model's size)
    rebuild the model at the probe sizes in turn, then the start again, once; a held
    measurement ends the probing; probe_after=0 never probes."""
    model = HandModel.default(hand_length=0.18)
    est = HandSizeEstimator(default_rig(), model, HandSizeConfig(probe_after=3))
    seen = []
    for _ in range(30):
        est.missed()
        length = est.rescale(est.hand_length)
        if length is not None:
            seen.append(length)
            assert est.hand_length == length
    assert seen == pytest.approx([0.1584, 0.2016, 0.144, 0.216, 0.18])
    est._samples.append(0.17)  # a measurement held: no more probes
    for _ in range(6):
        est.missed()
    assert est.rescale(0.17) is None and est.hand_length == 0.17
    off = HandSizeEstimator(default_rig(), model, HandSizeConfig(probe_after=0))
    for _ in range(20):
        off.missed()
        assert off.rescale(0.18) is None


def _unknown_size_track(sequence: str, side: Side, length: float, seed: int) -> float:
    """[m] the model length a tracker not told the size ends at after 12 frames of
    ``sequence`` (clutter, pixel noise 2)."""
    from handbridge.render.effects import SensorEffects

    cfg = SyntheticConfig(
        sequence=sequence,
        frames=12,
        side=side,
        hand_length=length,
        background="clutter",
        effects=SensorEffects(noise_sigma=2.0),
        seed=seed,
    )
    rig = default_rig()
    with SyntheticSource(cfg, rig=rig) as src:
        frames = list(src)
    tracker = HandTracker(rig, TrackerConfig(side=side, estimate_size=True))
    for fr in frames:
        tracker.observe(fr.without_truth())
    return float(tracker.model.hand_length)


def test_a_side_seen_hand_in_a_power_grasp_is_sized_within_a_quarter_percent() -> None:
    """A 0.21 m right hand seen from the side, closing into a power grasp on clutter with
    pixel noise, the size not given: the silhouette rms alone reads it about 0.5 % small and
    a model that far off doubles the tip error (and the 0.5 % hysteresis held it); the
    depth read alongside, past the provisional first measurements, ends within 0.25 %."""
    length = _unknown_size_track("power_grasp", "right", 0.21, seed=706)
    assert abs(length / 0.21 - 1.0) < 0.0025


def test_a_hand_curled_round_a_held_object_is_sized_without_the_rms_bias() -> None:
    """Hands of 0.20-0.22 m curled round a moving held object (fresh renders, clutter, pixel
    noise 2), the size not given: the silhouette rms reads such a hand 0.4-0.9 % small and the
    half-and-half blend with the depth about 0.2 % small (the models ended at -0.21, -0.29 and
    -0.18 %: a model 0.3 % small sits the tips ~1 mm too near along the rays); with the depth
    weighted ``flexed_depth_weight`` for flexed frames the mean bias is within 0.1 %."""
    cases = (("left", 0.22, 731), ("left", 0.20, 732), ("right", 0.20, 733))
    errs = [
        _unknown_size_track("moving_object", side, length, seed) / length - 1.0
        for side, length, seed in cases  # type: ignore[misc]
    ]
    assert abs(float(np.mean(errs))) < 0.001
    assert max(abs(e) for e in errs) < 0.004


def test_an_open_hand_facing_the_cameras_is_sized_by_the_rms_not_the_depth() -> None:
    """A 0.20 m left hand waving open before the cameras on clutter with pixel noise, the
    size not given: the stereo depth reads an open hand about 0.4 % large (a model that far
    off raised the median tip error of waving by half), so such frames take the silhouette
    rms alone (the depth only for hands seen from the side) and the model ends within
    0.2 %."""
    length = _unknown_size_track("waving", "left", 0.20, seed=721)
    assert abs(length / 0.20 - 1.0) < 0.002


def test_provisional_measurements_leave_the_estimate_once_later_ones_are_held() -> None:
    """A poor first measurement (a distorted cold pose) steers the model at first, but the
    estimate is the later measurements' once ``min_frames`` of them are held, and the
    model is rebuilt at it although it lies within 0.5 % of the first."""
    model = HandModel.default(hand_length=0.18)
    cfg = HandSizeConfig(provisional=1, min_frames=3)
    est = HandSizeEstimator(default_rig(), model, cfg)
    est._early.append(0.2175)
    assert est.hand_length == 0.2175 and est.rescale(0.18) == 0.2175
    est._samples.extend([0.2184, 0.2186])
    assert est.hand_length == pytest.approx(0.2184) and not est.known  # all three count
    est._samples.append(0.2185)
    assert est.known and est.hand_length == pytest.approx(0.2185)
    assert est.rescale(0.2175) == pytest.approx(0.2185)
    np.testing.assert_allclose(est.lengths(), [0.2184, 0.2186, 0.2185])
    assert est.samples == 4


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"points": 4}, "points must be odd"),
        ({"refine_span": 0.3, "search_span": 0.2}, "refine_span <= search_span"),
        ({"memory": 2, "min_frames": 5}, "memory >= min_frames"),
        ({"hysteresis": 0.1, "jump": 0.05}, "hysteresis < jump"),
        ({"refits": 0}, "refits >= 1"),
        ({"max_flexion": 0.0}, "max_flexion must be > 0"),
        ({"depth_points": -1}, "depth_points must be >= 0"),
        ({"depth_weight": 1.5}, "depth_weight must be within"),
        ({"flexed_depth_weight": -0.1}, "flexed_depth_weight must be within"),
        ({"provisional": -1}, "provisional must be >= 0"),
        ({"depth_facing": 0.0}, "depth_facing must be within"),
        ({"probe_after": -1}, "probe_after >= 0"),
        ({"probe_steps": (0.1, 0.6)}, "probe_steps within"),
    ],
)
def test_size_config_validation(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        HandSizeConfig(**kw)  # type: ignore[arg-type]


def test_tracker_rejects_estimate_without_fit_and_models_of_the_other_side() -> None:
    with pytest.raises(ConfigError, match="estimate_size needs model_fit"):
        TrackerConfig(estimate_size=True, model_fit=False)
    tracker = HandTracker(default_rig(), TrackerConfig(model_fit=False))
    with pytest.raises(ConfigError, match="'left' hand, the tracker tracks a 'right'"):
        tracker.set_model(HandModel.default(side="left"))
    tracker.set_model(HandModel.default(hand_length=0.2))
    assert tracker.model.hand_length == 0.2
