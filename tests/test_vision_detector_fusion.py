"""Fusion of detections with the tracker: schedule, crops, seeds, anchors, filling, and
the tracker with a fake detector (garbage, one view only, two hands). No backend needed."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES, HandModel
from handbridge.stereo import default_rig
from handbridge.vision.detector import Detection, detection_from_keypoints, pair_detections
from handbridge.vision.detector.fusion import (
    DETECTOR_CONFIDENCE,
    HELD_CONFIDENCE,
    DetectedHand,
    DetectorFusion,
    FusionConfig,
)

TIPS = list(TIP_INDICES)


def _pose(seed: int = 0, offset: tuple[float, float, float] = (0.0, 0.0, 0.5)):  # type: ignore[no-untyped-def]
    model = HandModel.default(side="right", hand_length=0.18)
    pose = model.random_pose(np.random.default_rng(seed))
    w = np.eye(4)
    w[:3, :3] = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]).T
    w[:3, 3] = offset
    pose = pose.with_wrist_pose(w)
    return model, pose, model.forward(pose)


class ProjectingDetector:
    """Detects given 3D hands by projecting them (into the camera `_images` marks)."""

    name = "projecting"

    def __init__(self, hands: list[np.ndarray], views: tuple[bool, bool] = (True, True)) -> None:
        self.rig = default_rig()
        self.hands = hands
        self.views = views
        self.calls = 0
        self.hints: list[Detection | None] = []
        self.searches: list[bool] = []
        self.fallbacks: list[bool | None] = []
        self.cams: list[int] = []

    def detect(
        self,
        image: np.ndarray,
        hint: Detection | None = None,
        search: bool = True,
        fallback: bool | None = None,
    ) -> list[Detection]:
        cam = int(image[0, 0, 0] == RIGHT_MARK)  # `_images`: the right one is marked
        self.calls += 1
        self.hints.append(hint)
        self.searches.append(search)
        self.fallbacks.append(fallback)
        self.cams.append(cam)
        if not self.views[cam]:
            return []
        return [detection_from_keypoints(self.rig.project(h)[cam], "right") for h in self.hands]

    def close(self) -> None:
        pass


RIGHT_MARK = 7
"""The first pixel of `_images`' right image (the fake detector tells the views apart)."""


def _images() -> tuple[np.ndarray, np.ndarray]:
    right = np.zeros((480, 640, 3), np.uint8)
    right[0, 0, 0] = RIGHT_MARK
    return np.zeros((480, 640, 3), np.uint8), right


def test_schedule_runs_on_cold_starts_few_tips_and_every_kth_frame() -> None:
    model, _, kp = _pose()
    fusion = DetectorFusion(default_rig(), ProjectingDetector([kp]), model, FusionConfig(every=4))
    fusion.note_seen(5)
    assert fusion.wants(1, cold=True)
    assert not fusion.wants(1, cold=False)
    assert fusion.wants(8, cold=False)
    fusion.note_seen(2)  # fewer than min_seen (3) tips reported
    assert fusion.wants(9, cold=False)
    with pytest.raises(ConfigError, match="every_contour and cold_every must be >= 1, got 0"):
        FusionConfig(every=0)
    with pytest.raises(ConfigError, match="hold must be >= 0 frames, got -1"):
        FusionConfig(hold=-1)
    # a weak fit last frame (rms above weak_rms_px, still accepted): run before it fails
    fusion.note_seen(5)
    assert not fusion.wants(10, cold=False, fit_rms=0.3)
    assert fusion.wants(10, cold=False, fit_rms=0.45)
    with pytest.raises(ConfigError, match="weak_rms_px must be >= 0 px, got -1"):
        FusionConfig(weak_rms_px=-1)


def test_schedule_waits_longer_while_the_contour_measures_every_tip() -> None:
    model, _, kp = _pose()
    fusion = DetectorFusion(default_rig(), ProjectingDetector([kp]), model, FusionConfig(every=4))
    fusion.wants(4, cold=False)
    fusion.detect(*_images(), "right", tracked=kp)  # ran on frame 4
    fusion.note_seen(5, contour=5)  # every tip measured by the contour
    assert not fusion.wants(8, cold=False)  # the 4th frame is skipped
    assert not fusion.wants(15, cold=False)
    assert fusion.wants(16, cold=False)  # every_contour (12) frames after the last run
    fusion.note_seen(5, contour=4)  # one tip from the fit: every 4th frame again
    assert fusion.wants(8, cold=False)
    fusion.note_seen(4, contour=4)  # a tip unreported: at once
    assert fusion.wants(9, cold=False)
    off = DetectorFusion(
        default_rig(), ProjectingDetector([kp]), model, FusionConfig(every_contour=4)
    )
    off.note_seen(5, contour=5)
    assert off.wants(8, cold=False)
    with pytest.raises(ConfigError, match="every_contour and cold_every must be >= 1, got 4, 0"):
        FusionConfig(every_contour=0)


def test_schedule_while_cold_and_after_misses() -> None:
    model, _, kp = _pose()
    rig = default_rig()
    # both views searched at once (the split search has its own test)
    cfg = FusionConfig(every=50, cold_every=2, misses=2, miss_wait=5, split_search=False)
    fusion = DetectorFusion(rig, ProjectingDetector([kp]), model, cfg)
    fusion.note_seen(5)
    assert fusion.wants(1, cold=True)
    fusion.detect(*_images(), "right")
    assert not fusion.wants(2, cold=True)  # every 2nd frame while cold
    assert fusion.wants(3, cold=True)
    # a detector that never finds the hand in both views: after 2 misses, every 5th frame
    blind = DetectorFusion(rig, ProjectingDetector([kp], (True, False)), model, cfg)
    for frame in (1, 3):
        assert blind.wants(frame, cold=True)
        assert blind.detect(*_images(), "right").detection is None
    assert not blind.wants(5, cold=True) and not blind.wants(7, cold=True)
    assert blind.wants(8, cold=True)


def test_a_tracked_crop_that_misses_is_not_searched_whole() -> None:
    model, _, kp = _pose()
    det = ProjectingDetector([kp])
    fusion = DetectorFusion(default_rig(), det, model)
    fusion.wants(1, cold=False)
    fusion.detect(*_images(), "right", tracked=kp)
    assert det.searches == [False, False]  # the tracked hand's crop only
    fusion.wants(2, cold=True)
    fusion.detect(*_images(), "right")
    assert det.searches[2:] == [True, True]  # lost: the whole image


def test_transfer_searches_a_lost_hand_in_the_left_view_and_carries_it_right() -> None:
    model, _, kp = _pose(seed=5)
    rig = default_rig()
    det = ProjectingDetector([kp])
    fusion = DetectorFusion(rig, det, model, FusionConfig(transfer=True))
    fusion.wants(1, cold=True)
    centre = kp.mean(axis=0)  # as the tracker's triangulated blob centroids would give
    res = fusion.detect(*_images(), "right", centre=centre)
    assert res.detection is not None
    assert det.hints[0] is None and det.hints[1] is not None  # one whole-image search
    # the left find cast out to the centre's depth lands on the hand in the right image
    # (within the disparity of the hand's depth spread about its centre)
    err = np.linalg.norm(det.hints[1].keypoints - rig.project(kp)[1], axis=1)
    depth_spread = float(np.ptp(kp[:, 2]))  # [m]
    assert np.median(err) < rig.left.fx * rig.baseline * depth_spread / centre[2] ** 2
    behind = centre - np.array([0.0, 0.0, 1.0])
    assert fusion.transfer([res.detection.left], behind) is None
    # without a centre, or without transfer and split search, both views are searched
    fusion = DetectorFusion(rig, det, model, FusionConfig(transfer=True, split_search=False))
    fusion.wants(2, cold=True)
    fusion.detect(*_images(), "right")
    assert det.hints[2:] == [None, None]
    default = DetectorFusion(rig, det, model, FusionConfig(split_search=False))
    default.wants(1, cold=True)
    default.detect(*_images(), "right", centre=centre)
    assert det.hints[4:] == [None, None]


def test_a_lost_hand_is_searched_in_one_view_per_frame() -> None:
    model, _, kp = _pose(seed=5)
    rig = default_rig()
    centre = kp.mean(axis=0)
    det = ProjectingDetector([kp])
    # split_search is the default (a new track's first run: `start_whole`, tested below)
    budgeted = FusionConfig(start_whole=False)
    fusion = DetectorFusion(rig, det, model, budgeted)
    assert fusion.wants(1, cold=True)
    res = fusion.detect(*_images(), "right", centre=centre)
    # the first frame: the left image searched whole, the right one not at all
    assert res.detection is None and res.reason == "one_view"
    assert det.hints == [None] and det.searches == [True]
    # the next frame runs whatever the schedule (warm, every tip seen, not a k-th frame)
    fusion.note_seen(5)
    assert fusion.wants(2, cold=False)
    res = fusion.detect(*_images(), "right", centre=centre)
    assert res.detection is not None
    np.testing.assert_allclose(res.detection.keypoints, kp, atol=1e-6)
    # both views cropped: the left around its find, the right around it moved across
    assert len(det.hints) == 3 and det.hints[1] is not None and det.hints[2] is not None
    err = np.linalg.norm(det.hints[2].keypoints - rig.project(kp)[1], axis=1)
    assert np.median(err) < rig.left.fx * rig.baseline * float(np.ptp(kp[:, 2])) / centre[2] ** 2
    # a view whose search finds nothing: the other view searches first on the next run
    half_blind = ProjectingDetector([kp], (False, True))
    fusion = DetectorFusion(rig, half_blind, model, budgeted)
    for frame in (1, 2):
        assert fusion.wants(frame, cold=True)
        assert fusion.detect(*_images(), "right", centre=centre).detection is None
    assert half_blind.hints == [None, None]  # the left image, then the right one
    assert fusion.wants(3, cold=True)
    fusion.detect(*_images(), "right", centre=centre)
    left_hint = half_blind.hints[2]  # the right find moved into the left view
    assert left_hint is not None
    err = np.linalg.norm(left_hint.keypoints - rig.project(kp)[0], axis=1)
    assert np.median(err) < rig.left.fx * rig.baseline * float(np.ptp(kp[:, 2])) / centre[2] ** 2
    # a frame without a run between the halves: the search starts afresh
    cfg = FusionConfig(every=50, start_whole=False)
    fusion = DetectorFusion(rig, ProjectingDetector([kp]), model, cfg)
    fusion.note_seen(5)
    fusion.wants(1, cold=True)
    fusion.detect(*_images(), "right", centre=centre)
    assert not fusion.wants(3, cold=False)
    # off: both views searched whole at once
    both = ProjectingDetector([kp])
    fusion = DetectorFusion(rig, both, model, FusionConfig(split_search=False))
    fusion.wants(1, cold=True)
    assert fusion.detect(*_images(), "right", centre=centre).detection is not None
    assert both.hints == [None, None]
    # by default a new track's first run searches both views whole, the next ones not
    det = ProjectingDetector([kp])
    fusion = DetectorFusion(rig, det, model)
    for frame in (1, 2):
        fusion.wants(frame, cold=True)
        assert fusion.detect(*_images(), "right", centre=centre).detection is not None
        fusion.reset() if frame == 1 else None
    assert det.hints == [None, None, None, None]  # after the reset: a new track
    fusion.wants(10, cold=True)  # lost later on (its last detection too old for a crop)
    fusion.detect(*_images(), "right", centre=centre)
    assert det.hints[4:] == [None] and det.searches[4:] == [True]  # the budget: a find


def test_a_lost_hands_crop_that_misses_is_searched_on_the_next_frame() -> None:
    model, _, kp = _pose(seed=5)
    rig = default_rig()
    centre = kp.mean(axis=0)
    det = ProjectingDetector([kp], (True, False))  # the hand seen in the left view only
    # (3 runs without a pairing before backing off: the find and the crops are two)
    fusion = DetectorFusion(rig, det, model, FusionConfig(misses=3, start_whole=False))
    fusion.wants(1, cold=True)
    fusion.detect(*_images(), "right", centre=centre)  # the left image searched
    assert det.cams == [0]
    fusion.wants(2, cold=True)
    fusion.detect(*_images(), "right", centre=centre)
    # both views cropped (the right from the left find), the empty right crop not
    # searched whole on this frame
    assert det.cams[1:] == [0, 1] and det.fallbacks[1:] == [False, False]
    assert all(h is not None for h in det.hints[1:])
    # the next frame runs whatever the schedule (warm, every tip seen) and searches the
    # right image, the left one cropped around its detection
    fusion.note_seen(5)
    assert fusion.wants(3, cold=False)
    fusion.detect(*_images(), "right", centre=centre)
    assert sorted(zip(det.cams[3:], [h is None for h in det.hints[3:]], strict=True)) == [
        (0, False),
        (1, True),
    ]
    # by default (2 runs) the find and the crops were the attempt: it backs off
    cfg = FusionConfig(start_whole=False)
    fusion = DetectorFusion(rig, ProjectingDetector([kp], (True, False)), model, cfg)
    for frame in (1, 2):
        assert fusion.wants(frame, cold=True)
        fusion.detect(*_images(), "right", centre=centre)
    assert not fusion.wants(3, cold=True) and fusion.wants(12, cold=True)


def test_a_finds_crop_comes_before_the_fits_projection() -> None:
    model, _, kp = _pose(seed=5)
    rig = default_rig()
    det = ProjectingDetector([kp], (True, False))
    # one run without a hand in both views: the tracked hand's crops are searched too
    fusion = DetectorFusion(rig, det, model, FusionConfig(misses=1, start_whole=False))
    fusion.wants(1, cold=True)
    fusion.detect(*_images(), "right", centre=kp.mean(axis=0))  # the left image's find
    assert fusion.wants(2, cold=False)
    fusion.detect(*_images(), "right", tracked=kp + 0.01, warm=True, centre=kp.mean(axis=0))
    left = [h for c, h in zip(det.cams[1:], det.hints[1:], strict=True) if c == 0]
    assert len(left) == 1 and left[0] is not None
    np.testing.assert_allclose(left[0].keypoints, rig.project(kp)[0], atol=1e-9)  # the find


def test_detect_crops_around_the_tracked_hand_then_its_last_detection() -> None:
    model, _, kp = _pose()
    det = ProjectingDetector([kp])
    fusion = DetectorFusion(default_rig(), det, model)
    fusion.wants(1, cold=False)
    res = fusion.detect(*_images(), "right", tracked=kp + 0.005)
    assert res.detection is not None
    np.testing.assert_allclose(res.detection.keypoints, kp, atol=1e-6)
    uv_l = default_rig().project(kp + 0.005)[0]
    assert det.hints[0] is not None
    np.testing.assert_allclose(det.hints[0].keypoints, uv_l)  # the tracked hand's projection
    fusion.wants(2, cold=False)
    fusion.detect(*_images(), "right", tracked=kp + 0.005)
    assert det.hints[2] is res.detection.left  # the last frame's detection of that view
    fusion.wants(3, cold=False)
    fusion.detect(*_images(), "right", tracked=kp + 0.005, warm=True)
    assert det.hints[4] is not None and det.hints[4] is not res.detection.left
    np.testing.assert_allclose(det.hints[4].keypoints, uv_l)  # a warm fit's crop first


def test_a_hand_in_one_view_gives_no_detection() -> None:
    model, _, kp = _pose()
    fusion = DetectorFusion(default_rig(), ProjectingDetector([kp], (True, False)), model)
    fusion.wants(1, cold=True)
    res = fusion.detect(*_images(), "right")
    assert res.detection is None and res.reason == "one_view"


def test_a_cold_start_is_seeded_with_the_detected_pose() -> None:
    model, pose, kp = _pose(seed=3)
    fusion = DetectorFusion(default_rig(), ProjectingDetector([kp]), model)
    hand = fusion.step(*_images(), "right", frame=1, cold=True, tracked=None)
    assert hand is not None and hand.seed is not None
    seed = hand.seed
    np.testing.assert_allclose(seed.wrist_pose, pose.wrist_pose, atol=1e-6)
    np.testing.assert_allclose(model.forward(seed)[TIPS], kp[TIPS], atol=1e-3)


def test_anchors_only_unmeasured_tips_near_the_prediction() -> None:
    _, _, kp = _pose()
    det = pair_detections(default_rig(), *[[d] for d in _views(kp)]).detection
    assert det is not None
    hand = DetectedHand(det, None, FusionConfig().anchor_gate)
    tips = kp[TIPS] + 0.001
    measured = np.array([True, True, False, False, False])
    expect = kp[TIPS].copy()
    expect[4] += 0.1  # the little finger predicted far away: its detection is no anchor
    anchor, anchored = hand.anchors(tips, measured, expect)
    assert anchored.tolist() == [True, True, True, True, False]
    np.testing.assert_allclose(anchor[:2], tips[:2])  # measured tips stay the contour's
    np.testing.assert_allclose(anchor[2:4], kp[[12, 16]], atol=1e-9)


def test_resolve_fills_unseen_tips_and_names_the_source() -> None:
    model, _, kp = _pose()
    # an exact detector: its tips are the distal points, no offset to learn (`tip_offset`)
    exact = FusionConfig(tip_offset=None, outline_depth=False)
    fusion = DetectorFusion(default_rig(), ProjectingDetector([kp]), model, exact)
    det = pair_detections(default_rig(), *[[d] for d in _views(kp)]).detection
    tips = np.full((5, 3), np.nan)
    tips[:2] = kp[[4, 8]]
    seen = np.array([True, True, False, False, False])
    src = ("contour", "fit", "none", "predicted", "predicted")
    res = fusion.resolve(det, tips, seen, np.array([1.0, 0.5, 0, 0.2, 0.2]), src, None)
    assert res.source == ("contour", "fit", "detector", "detector", "detector")
    np.testing.assert_allclose(res.tips, kp[TIPS], atol=1e-9)
    assert res.confidence[2] == DETECTOR_CONFIDENCE
    # An accepted fit far from a detected tip: the fit's silhouette wins, tip not filled.
    fitted = kp[TIPS].copy()
    fitted[3] += 0.05
    res = fusion.resolve(det, tips, seen, np.zeros(5), src, fitted)
    assert res.source[3] == "predicted" and res.source[2] == "detector"
    # No detection: nothing changes.
    res = fusion.resolve(None, tips, seen, np.zeros(5), src, None)
    assert res.source == src


def test_a_detected_tip_is_held_with_the_palm_between_runs() -> None:
    model, pose, kp = _pose()
    fusion = DetectorFusion(default_rig(), ProjectingDetector([kp]), model, FusionConfig(hold=2))
    det = pair_detections(default_rig(), *[[d] for d in _views(kp)]).detection
    palm = np.asarray(pose.wrist_pose)
    seen = np.array([True, True, False, False, False])
    tips = np.where(seen[:, None], kp[TIPS], np.nan)
    src = ("contour", "contour", "predicted", "predicted", "predicted")
    conf = np.array([1.0, 1.0, 0.2, 0.2, 0.2])
    fusion.wants(1, cold=False)
    fusion.resolve(det, tips, seen, conf, src, None, None, palm)
    # next frame, no detection: the hand moved 2 cm; the held tips move with the palm
    # and confirm the accepted fit's tips near them (only with a fit)
    moved = palm.copy()
    moved[:3, 3] += [0.02, 0.0, 0.0]
    shift = np.array([0.02, 0.0, 0.0])
    fusion.wants(2, cold=False)
    res = fusion.resolve(None, tips + shift, seen, conf, src, None, None, moved)
    assert res.source == src  # no fit: nothing held
    fitted = kp[TIPS] + shift + 0.004
    res = fusion.resolve(None, tips + shift, seen, conf, src, fitted, None, moved)
    assert res.source == ("contour", "contour", "detector", "detector", "detector")
    np.testing.assert_allclose(res.tips[2:], fitted[2:], atol=1e-9)
    assert res.confidence[2] == HELD_CONFIDENCE
    # an accepted fit far from a held tip: not filled
    fitted = kp[TIPS] + shift
    fitted[3] += 0.05
    fusion.wants(3, cold=False)
    res = fusion.resolve(None, tips, seen, conf, src, fitted, None, moved)
    assert res.source[3] == "predicted" and res.source[2] == "detector"
    np.testing.assert_allclose(res.tips[2], fitted[2])  # the agreeing fit's value
    fusion.wants(4, cold=False)  # older than hold (2 frames): nothing held
    res = fusion.resolve(None, tips, seen, conf, src, kp[TIPS] + shift, None, moved)
    assert res.source == src


def test_detected_anchors_weigh_by_the_detections_sigma() -> None:
    _, _, kp = _pose()
    det = pair_detections(default_rig(), *[[d] for d in _views(kp)]).detection
    assert det is not None
    hand = DetectedHand(det, None, 0.03, sigma_scale=0.5)
    measured = np.array([True, False, False, False, False])
    anchored = np.array([True, True, True, False, False])
    sigma = hand.tip_sigma(measured, anchored, 0.01)
    assert sigma[0] == 0.01 and sigma[3] == 0.01 and sigma[4] == 0.01
    np.testing.assert_allclose(sigma[1:3], np.maximum(0.5 * det.sigma[[8, 12]], 0.01))
    assert (sigma[1:3] > 0.01).all()  # a 0.5 m triangulation is looser than a contour tip
    assert (DetectedHand(det, None, 0.03).tip_sigma(measured, anchored, 0.01) == 0.01).all()


def _views(kp: np.ndarray) -> tuple[Detection, Detection]:
    uv_l, uv_r = default_rig().project(kp)
    return detection_from_keypoints(uv_l, "right"), detection_from_keypoints(uv_r, "right")


def test_two_hands_keep_the_tracked_one() -> None:
    model, _, a = _pose(seed=1, offset=(-0.1, 0.0, 0.5))
    _, _, b = _pose(seed=2, offset=(0.12, 0.04, 0.55))
    # a lost hand's left find carried into the right view: the one at the tracked centre
    fusion = DetectorFusion(default_rig(), ProjectingDetector([a, b]), model)
    hint = fusion.transfer(_views(a)[:1] + _views(b)[:1], b.mean(axis=0))
    assert hint is not None
    uv_a, uv_b = (default_rig().project(h)[1].mean(axis=0) for h in (a, b))
    c = hint.keypoints.mean(axis=0)
    assert np.linalg.norm(c - uv_b) < np.linalg.norm(c - uv_a)
    fusion = DetectorFusion(default_rig(), ProjectingDetector([a, b]), model)
    res = fusion.detect(*_images(), "right", tracked=b + 0.01)
    assert res.detection is not None and res.candidates >= 2
    np.testing.assert_allclose(res.detection.keypoints, b, atol=1e-6)


class GarbageDetector:
    """A broken backend: NaN keypoints, then keypoints far outside the image."""

    name = "garbage"

    def __init__(self) -> None:
        self.calls = 0

    def detect(
        self, image: np.ndarray, hint: Detection | None = None, search: bool = True
    ) -> list[Detection]:
        self.calls += 1
        bad = np.full((21, 2), np.nan) if self.calls % 2 else np.full((21, 2), 1e6)
        return [Detection(bad, np.ones(21), "right", 1.0, 1.0, np.zeros(4))]

    def close(self) -> None:
        pass


def test_tracker_with_garbage_detector_tracks_as_without() -> None:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import SyntheticSource
    from handbridge.vision import HandTracker, TrackerConfig

    rig = default_rig()
    with SyntheticSource(rig=rig, sequence="waving", frames=4, seed=21) as src:
        frames = [f.without_truth() for f in src]
    plain = HandTracker(rig, TrackerConfig())
    garbage = GarbageDetector()
    fused = HandTracker(rig, TrackerConfig(), detector=garbage)
    for f in frames:
        a, b = plain.observe(f), fused.observe(f)
        np.testing.assert_allclose(a.tips, b.tips, equal_nan=True)
        assert "detected" not in b.flags
        assert "detector" not in b.tips_source
    assert garbage.calls >= 1  # it ran (cold start: one view), and all it gave was dropped


def test_filled_tip_moves_to_the_most_distal_contour_point_near_it() -> None:
    model, _, kp = _pose()
    # an exact detector: its tips are the distal points, no offset to learn (`tip_offset`)
    exact = FusionConfig(tip_offset=None, outline_depth=False)
    fusion = DetectorFusion(default_rig(), ProjectingDetector([kp]), model, exact)
    det = pair_detections(default_rig(), *[[d] for d in _views(kp)]).detection
    assert det is not None
    u = kp[12] - kp[11]
    u /= np.linalg.norm(u)
    # The middle finger's outline behind its tip (and a far point of another finger).
    contour = np.array([kp[12] - 0.002 * u, kp[12] - 0.006 * u, kp[12] + 0.03 * u, kp[8]])
    seen = np.zeros(5, bool)
    src = ("predicted",) * 5
    res = fusion.resolve(det, np.full((5, 3), np.nan), seen, np.zeros(5), src, None, contour)
    np.testing.assert_allclose(res.tips[2], kp[12] - 0.002 * u, atol=1e-9)
    np.testing.assert_allclose(res.tips[1], kp[8], atol=1e-9)
    np.testing.assert_allclose(res.tips[3], kp[16], atol=1e-9)  # no contour near: detected
    # by default only the outline point's depth, on the detected tip's ray (`outline_tip`)
    fusion = DetectorFusion(
        default_rig(), ProjectingDetector([kp]), model, FusionConfig(tip_offset=None)
    )
    res = fusion.resolve(det, np.full((5, 3), np.nan), seen, np.zeros(5), src, None, contour)
    np.testing.assert_allclose(res.tips[2], kp[12] * (contour[0, 2] / kp[12, 2]), atol=1e-9)
    np.testing.assert_allclose(res.tips[1], kp[8], atol=1e-9)


def test_rescue_runs_once_a_frame_and_not_while_backing_off() -> None:
    model, _, kp = _pose()
    rig = default_rig()
    cfg = FusionConfig(every=50, split_search=False)
    fusion = DetectorFusion(rig, ProjectingDetector([kp]), model, cfg)
    fusion.note_seen(5)
    assert not fusion.wants(3, cold=False)  # skipped by the schedule
    det = fusion.rescue(*_images(), "right", None)
    assert det is not None and fusion.runs == 1
    assert fusion.rescue(*_images(), "right", None) is None  # once per frame
    # a lost hand's rescue with the split search: one view now, both on the next frame
    split = DetectorFusion(
        rig, ProjectingDetector([kp]), model, FusionConfig(every=50, start_whole=False)
    )
    split.note_seen(5)
    assert not split.wants(3, cold=False)
    assert split.rescue(*_images(), "right", None) is None and split.runs == 1
    assert split.wants(4, cold=False)
    off = DetectorFusion(rig, ProjectingDetector([kp]), model, FusionConfig(rescue=False))
    off.wants(3, cold=False)
    assert off.rescue(*_images(), "right", None) is None and off.runs == 0
    blind = DetectorFusion(rig, ProjectingDetector([kp], (True, False)), model, cfg)
    for frame in (1, 2):
        blind.wants(frame, cold=True)
        blind.detect(*_images(), "right")
    blind.wants(3, cold=False)
    assert blind.rescue(*_images(), "right", None) is None and blind.runs == 2


class FindingDetector(ProjectingDetector):
    """`ProjectingDetector` with a palm-detector-like ``find``: placeholder hands
    (confidence 0) where it would detect."""

    def __init__(self, hands: list[np.ndarray], views: tuple[bool, bool] = (True, True)) -> None:
        super().__init__(hands, views)
        self.finds: list[int] = []  # the view of each `find`, in call order
        self.log: list[tuple[str, int]] = []  # ("detect" | "find", view), in call order

    def detect(
        self,
        image: np.ndarray,
        hint: Detection | None = None,
        search: bool = True,
        fallback: bool | None = None,
    ) -> list[Detection]:
        out = super().detect(image, hint, search, fallback)
        self.log.append(("detect", self.cams[-1]))
        return out

    def find(self, image: np.ndarray) -> list[Detection]:
        cam = int(image[0, 0, 0] == RIGHT_MARK)
        self.finds.append(cam)
        self.log.append(("find", cam))
        if not self.views[cam]:
            return []
        return [
            detection_from_keypoints(self.rig.project(h)[cam], "right", 1.0, [0.0] * 21)
            for h in self.hands
        ]


def test_a_lost_hands_search_runs_no_landmarks_that_cannot_pair() -> None:
    model, _, kp = _pose(seed=5)
    rig = default_rig()
    centre = kp.mean(axis=0)
    # the hand recognised in the left view only (a grasp the landmark model does not know
    # in the right one); 3 runs before backing off
    det = FindingDetector([kp], (True, False))
    fusion = DetectorFusion(rig, det, model, FusionConfig(misses=3))
    assert fusion.wants(1, cold=True)
    fusion.detect(*_images(), "right", centre=centre)  # a new track: both views whole
    assert sorted(det.log) == [("detect", 0), ("detect", 1)]
    # both views cropped (the right from the left detection moved across): the right one,
    # which held no hand, first; held none again: the left crop is not run (no pair)
    assert fusion.wants(2, cold=True)
    assert fusion.detect(*_images(), "right", centre=centre).detection is None
    assert det.log[2:] == [("detect", 1)] and det.hints[2] is not None
    # the right view is searched (the palm detector); the left crop waits for the next run
    assert fusion.wants(3, cold=True)
    fusion.detect(*_images(), "right", centre=centre)
    assert det.log[3:] == [("find", 1)]
    # a hand in both views is still found by the budgeted search: a find, then both crops
    det = FindingDetector([kp])
    fusion = DetectorFusion(rig, det, model, FusionConfig(start_whole=False))
    assert fusion.wants(1, cold=True)
    assert fusion.detect(*_images(), "right", centre=centre).detection is None
    assert fusion.wants(2, cold=True)
    res = fusion.detect(*_images(), "right", centre=centre)
    assert res.detection is not None
    np.testing.assert_allclose(res.detection.keypoints, kp, atol=1e-6)
    assert det.log[0] == ("find", 0) and sorted(det.log[1:]) == [("detect", 0), ("detect", 1)]
