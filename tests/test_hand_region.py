"""Hand regions from keypoints: the dilated hull, the wrist cut, the per-view gate, and
the tracker's use of it with a (fake) detector."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from test_vision_support import SKIN_TONES_BGR, hand_pose_facing, render_pair

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import HandModel
from handbridge.stereo import StereoFrame, default_rig
from handbridge.vision import SkinModel, TrackerConfig
from handbridge.vision.detector import Detection, detection_from_keypoints
from handbridge.vision.hand_region import HandRegionConfig, RegionGate, hand_region
from handbridge.vision.skin import AdaptiveSkin
from handbridge.vision.views import ViewProcessor


def open_hand(centre: tuple[float, float] = (320.0, 300.0), scale: float = 1.0) -> np.ndarray:
    """(21, 2) [px] keypoints of an open right hand, fingers up, wrist at the bottom."""
    cu, cv = centre
    kp = np.zeros((21, 2))
    kp[0] = (0, 0)
    kp[1:5] = [(-25, -15), (-45, -35), (-60, -55), (-72, -75)]  # thumb out to the side
    for f, x in enumerate((-30, -10, 10, 30)):
        base = 5 + 4 * f
        length = (1.0, 1.08, 1.0, 0.8)[f]
        kp[base : base + 4] = [(x * (1 + 0.25 * k), -(70 + 30 * k * length)) for k in range(4)]
    return kp * scale + (cu, cv)


def test_region_holds_the_hand_and_cuts_the_forearm() -> None:
    kp = open_hand()
    r = hand_region(kp, HandRegionConfig(margin=1.0, wrist_offset=0.1))
    assert r.contains(kp).all()
    np.testing.assert_allclose(r.normal, [0.0, -1.0], atol=0.05)  # into the hand: up
    forearm = kp[0] + (0.0, 40.0)  # below the wrist
    far = kp[0] + (200.0, -100.0)
    assert not r.contains(np.array([forearm, far])).any()
    mask = r.mask((480, 640))
    assert mask[int(kp[9, 1]), int(kp[9, 0])] and not mask[int(forearm[1]), int(forearm[0])]
    # just beside a fingertip, within the dilation: in; beyond it: out
    tip = kp[12]
    assert r.contains(tip + np.array([0.0, -0.9 * r.radius])).all()
    assert not r.contains(tip + np.array([0.0, -1.2 * r.radius])).any()
    u0, v0, u1, v1 = r.box((640, 480))
    assert mask[:, :u0].sum() == 0 and mask[:, u1:].sum() == 0 and mask[:v0].sum() == 0
    assert mask[v1:].sum() == 0


def test_downsampled_and_windowed_masks_agree_with_the_full_mask() -> None:
    r = hand_region(open_hand())
    full = r.mask((480, 640))
    window = r.mask((100, 120), origin=(250, 150))
    np.testing.assert_array_equal(window, full[150:250, 250:370])
    small = r.mask((120, 160), scale=4.0)
    # a downsampled pixel's centre is the full-resolution block's centre
    ref = full[1::4, 1::4] | full[2::4, 2::4]
    assert np.mean(small != ref[: small.shape[0], : small.shape[1]]) < 0.01


def test_bad_keypoints_and_settings_raise() -> None:
    with pytest.raises(VisionError, match=r"shape \(21, 2\)"):
        hand_region(np.zeros((20, 2)))
    kp = open_hand()
    kp[3, 0] = np.nan
    with pytest.raises(VisionError, match="NaN"):
        hand_region(kp)
    with pytest.raises(VisionError, match="collapsed"):
        hand_region(np.full((21, 2), 100.0))
    with pytest.raises(ConfigError, match=r"margin must be in 0\.\.10 finger widths, got -1"):
        HandRegionConfig(margin=-1.0)
    with pytest.raises(ConfigError, match="max_age must be >= 0"):
        HandRegionConfig(max_age=-1)


def test_gate_prefers_a_fresh_detection_then_the_tracked_projection() -> None:
    gate = RegionGate(HandRegionConfig(max_age=2))
    det, tracked = open_hand(), open_hand((100.0, 300.0))
    assert gate.region(0, 1) is None
    gate.note_tracked(0, tracked)  # no detection yet: the projection alone does not gate
    assert gate.region(0, 1) is None
    gate.note_detection(0, det, frame=1)
    gate.note_tracked(0, tracked)
    assert gate.region(0, 1) is not None and gate.region(0, 1).contains(tracked[:1]).all()
    for frame in (2, 3):  # the detection gates the next max_age frames
        assert gate.fresh(0, frame) and gate.region(0, frame).contains(det[:1]).all()
    assert not gate.fresh(0, 4) and gate.region(0, 4).contains(tracked[:1]).all()
    gate.note_tracked(0, None)
    assert gate.region(0, 4) is None
    gate.note_detection(1, np.full((21, 2), np.nan), frame=1)  # garbage: no region
    assert gate.region(1, 2) is None
    gate.reset()
    assert gate.region(0, 2) is None


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A drawn skin-coloured hand, its forearm, and a skin-coloured desk touching the
    forearm; the hand's keypoints and its own mask."""
    kp = open_hand((300.0, 300.0))
    img = np.full((480, 640, 3), (90, 90, 90), np.uint8)
    hand = np.zeros((480, 640), np.uint8)
    palm = cv2.convexHull(kp[[0, 1, 5, 9, 13, 17]].astype(np.int32))
    cv2.fillConvexPoly(hand, palm, 1)
    for f in range(5):
        chain = [0, *range(1 + 4 * f, 5 + 4 * f)]
        for a, b in itertools.pairwise(chain):
            cv2.line(hand, tuple(kp[a].astype(int)), tuple(kp[b].astype(int)), 1, 16)
    arm = np.zeros_like(hand)
    cv2.line(arm, (300, 300), (330, 479), 1, 60)
    desk = np.zeros_like(hand)
    desk[420:, :] = 1
    skin = SKIN_TONES_BGR[0]
    for m in (arm, desk, hand):
        img[m.astype(bool)] = skin
    return img, kp, hand.astype(bool)


def _on_hand(view, truth: np.ndarray) -> float:  # type: ignore[no-untyped-def]
    x0, y0 = view.origin
    h, w = view.mask.shape
    return float((view.mask & truth[y0 : y0 + h, x0 : x0 + w]).sum() / view.mask.sum())


def test_gated_view_keeps_the_hand_and_drops_forearm_and_desk() -> None:
    img, kp, hand = _scene()
    skin = SkinModel.train([(img, np.all(img == SKIN_TONES_BGR[0], axis=2))])
    # the drawn hand, widened by 3 px
    truth = cv2.dilate(hand.view(np.uint8), np.ones((7, 7), np.uint8)).view(bool)
    cfg = TrackerConfig(adapt=False)
    vp = ViewProcessor(cfg, AdaptiveSkin(skin, cfg.skin), 600.0, 0.009)
    (blob,) = vp.blobs(img, 1)[:1]
    ungated = vp.region(img, blob, 0.5)
    gate = hand_region(kp)
    blobs = vp.blobs(img, 1, gate)
    gated = vp.region(img, blobs[0], 0.5, gate=gate)
    assert gated.gate is gate and ungated.gate is None
    assert _on_hand(ungated, truth) < 0.5  # the desk and the forearm dominate
    assert _on_hand(gated, truth) > 0.9
    x0, y0 = gated.origin
    h, w = gated.mask.shape
    # and the gate keeps nearly all of the hand
    assert (gated.mask & hand[y0 : y0 + h, x0 : x0 + w]).sum() > 0.97 * hand.sum()
    assert len(gated.tips.apex) >= 4


class _ProjectingDetector:
    """Detects a fixed 3D hand by projecting it (into the camera whose image it is given)."""

    name = "projecting"

    def __init__(self, keypoints: np.ndarray, right: np.ndarray) -> None:
        self.uv = default_rig().project(keypoints)
        self.right = right
        self.calls = 0

    def detect(self, image: np.ndarray, hint: Detection | None = None) -> list[Detection]:
        cam = int(np.array_equal(image, self.right))
        self.calls += 1
        return [detection_from_keypoints(self.uv[cam], "right")]

    def close(self) -> None:
        pass


def test_tracker_gates_its_views_only_with_a_detector(rng: np.random.Generator) -> None:
    from handbridge.vision import HandTracker

    rig = default_rig()
    model = HandModel.default(side="right", hand_length=0.18)
    wrist = hand_pose_facing(model)
    frame, kp, _ = render_pair(rig, model, wrist, np.zeros(20), rng)
    # a forearm of skin below the wrist in both views
    arm = kp[0] + np.array([[0.0, y, 0.0] for y in np.linspace(0.0, 0.2, 20)])
    images = []
    for cam, img in enumerate((frame.left.copy(), frame.right.copy())):
        uv = rig.project(arm)[cam].astype(int)
        cv2.polylines(img, [uv.reshape(-1, 1, 2)], False, SKIN_TONES_BGR[0], 50)
        images.append(img)
    plain = HandTracker(rig, TrackerConfig())
    fused = HandTracker(rig, TrackerConfig(), detector=_ProjectingDetector(kp, images[1]))
    off = HandTracker(rig, TrackerConfig(gate=None), detector=_ProjectingDetector(kp, images[1]))
    assert plain.gate is None and off.gate is None and fused.gate is not None
    wrist_v = rig.project(kp[:1])[0][0, 1]
    lowest = {}
    for name, tr in (("plain", plain), ("fused", fused)):
        for i in range(3):
            obs = tr.observe(StereoFrame(images[0], images[1], i / 15, i / 15, i))
        lowest[name] = float(obs.views[0].contour[:, 1].max())
    assert lowest["plain"] > rig.left.height - 5  # the forearm runs off the image
    assert lowest["fused"] < wrist_v + 40  # gated: cut near the wrist


def test_a_hand_within_its_region_is_left_whole() -> None:
    img, kp, hand = _scene()
    img[~hand] = (90, 90, 90)  # no forearm, no desk: nothing spills out of the region
    skin = SkinModel.train([(img, hand)])
    cfg = TrackerConfig(adapt=False)
    vp = ViewProcessor(cfg, AdaptiveSkin(skin, cfg.skin), 600.0, 0.009)
    near = hand_region(kp + 30.0)  # keypoints a little off: the region's edge clips 2 %
    assert 0 < (hand & ~near.mask(hand.shape)).sum() < 0.1 * hand.sum()
    ungated = vp.region(img, vp.blobs(img, 1)[0], 0.5)
    gated = vp.region(img, vp.blobs(img, 1, near)[0], 0.5, gate=near)
    assert gated.gate is None
    assert gated.mask is not None and ungated.mask is not None
    np.testing.assert_array_equal(gated.mask, ungated.mask)
    with pytest.raises(ConfigError, match=r"spill must be in \[0, 1\), got 1.0"):
        HandRegionConfig(spill=1.0)
