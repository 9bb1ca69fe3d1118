"""The detector contract, its sanitising, the factory, palm decoding and stereo pairing.

These use no backend (a fake detector and projected model keypoints) and always run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import handbridge.vision.detector as det_pkg
from handbridge.errors import ConfigError, HandbridgeError
from handbridge.hand import HandModel
from handbridge.stereo import default_rig
from handbridge.vision.detector import (
    CheckedDetector,
    Detection,
    DetectorUnavailable,
    UnknownDetector,
    detection_from_keypoints,
    make_detector,
    pair_detections,
    sanitize,
)
from handbridge.vision.detector.palm import anchor_centers, decode_palms

SHAPE = (480, 640, 3)


def _hand_left(offset: tuple[float, float, float] = (0.0, 0.0, 0.5), seed: int = 0) -> np.ndarray:
    """(21, 3) [m] keypoints of a model hand in the left camera frame, facing the rig."""
    model = HandModel.default(side="right", hand_length=0.18)
    rng = np.random.default_rng(seed)
    pose = model.random_pose(rng)
    hand_to_left = np.eye(4)
    # Hand +z (toward the fingers) along image -v (up), palm normal toward the camera.
    hand_to_left[:3, :3] = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]).T
    hand_to_left[:3, 3] = offset
    return model.forward(pose.with_wrist_pose(hand_to_left))


def _views(points: np.ndarray, side: str = "right") -> tuple[Detection, Detection]:
    rig = default_rig()
    uv_l, uv_r = rig.project(points)
    return detection_from_keypoints(uv_l, side), detection_from_keypoints(uv_r, side)  # type: ignore[arg-type]


class FakeDetector:
    """Returns what it is given, per call (left image first, then right)."""

    name = "fake"

    def __init__(self, outputs: list[list[Detection]]) -> None:
        self.outputs = list(outputs)
        self.hints: list[Detection | None] = []

    def detect(
        self, image: np.ndarray, hint: Detection | None = None, search: bool = True
    ) -> list[Detection]:
        self.hints.append(hint)
        return self.outputs.pop(0)

    def close(self) -> None:
        pass


def test_public_names_exist() -> None:
    missing = [n for n in det_pkg.__all__ if not hasattr(det_pkg, n)]
    assert not missing


def test_detection_validates_shapes_and_side() -> None:
    with pytest.raises(HandbridgeError, match=r"keypoints must have shape \(21, 2\)"):
        Detection(np.zeros((20, 2)), np.ones(21), "right", 1.0, 1.0, np.zeros(4))
    with pytest.raises(HandbridgeError, match="side 'up' invalid"):
        Detection(np.zeros((21, 2)), np.ones(21), "up", 1.0, 1.0, np.zeros(4))  # type: ignore[arg-type]


def test_sanitize_rejects_nan_and_far_outside_and_repairs_scores() -> None:
    left, _ = _views(_hand_left())
    assert sanitize(left, SHAPE) is not None
    kp = left.keypoints.copy()
    kp[7, 0] = np.nan
    assert sanitize(Detection(kp, left.confidence, "right", 1, 1, left.box), SHAPE) is None
    far = left.keypoints + np.array([2000.0, 0.0])
    assert sanitize(Detection(far, left.confidence, "right", 1, 1, left.box), SHAPE) is None
    conf = np.full(21, 7.0)
    conf[3] = np.nan
    assert sanitize(Detection(left.keypoints, conf, "right", 1, 1, left.box), SHAPE) is None
    ok = sanitize(Detection(left.keypoints, np.full(21, 3.0), "right", 2.0, -1.0, left.box), SHAPE)
    assert ok is not None
    assert ok.confidence.max() == 1.0 and ok.score == 0.0 and ok.side_score == 1.0


def test_sanitize_zeroes_confidence_of_keypoints_just_outside() -> None:
    left, _ = _views(_hand_left())
    kp = left.keypoints.copy()
    kp[8] = [-3.0, kp[8, 1]]  # the index tip just past the left border
    out = sanitize(Detection(kp, np.ones(21), "right", 1, 1, left.box), SHAPE)
    assert out is not None
    assert out.confidence[8] == 0.0 and out.confidence[0] == 1.0
    assert out.box[0] == -3.0


def test_checked_detector_drops_garbage_and_counts_it() -> None:
    left, _ = _views(_hand_left())
    bad = Detection(np.full((21, 2), np.inf), np.ones(21), "right", 1, 1, np.zeros(4))
    low = Detection(left.keypoints, np.ones(21), "right", 1.0, 0.4, left.box)
    checked = CheckedDetector(FakeDetector([[bad, low, left]]))
    out = checked.detect(np.zeros(SHAPE, np.uint8))
    assert [d.score for d in out] == [1.0, 0.4]
    assert checked.rejected == 1
    with pytest.raises(HandbridgeError, match="uint8 BGR image"):
        checked.detect(np.zeros((480, 640), np.uint8))


def test_factory_names_the_valid_options() -> None:
    assert make_detector("none") is None
    with pytest.raises(
        UnknownDetector, match="unknown detector 'yolo'; valid: 'auto', 'mediapipe', 'none'"
    ):
        make_detector("yolo")
    assert issubclass(UnknownDetector, ConfigError)


def test_factory_without_models_falls_back_or_says_how(
    monkeypatch: pytest.MonkeyPatch, tmp_path: object
) -> None:
    monkeypatch.setenv("HANDBRIDGE_CACHE", str(tmp_path))  # an empty cache: no model files
    assert make_detector("auto") is None
    with pytest.raises(DetectorUnavailable, match=r"handbridge.vision.detector install"):
        make_detector("mediapipe")


def test_anchor_layout_matches_the_model_output() -> None:
    a = anchor_centers()
    assert a.shape == (2016, 2)
    # 24x24 cells x 2 anchors at stride 8, then 12x12 cells x 6 anchors at stride 16.
    np.testing.assert_allclose(a[0], [0.5 / 24, 0.5 / 24])
    np.testing.assert_allclose(a[1], a[0])
    np.testing.assert_allclose(a[2], [1.5 / 24, 0.5 / 24])
    np.testing.assert_allclose(a[1152], [0.5 / 12, 0.5 / 12])
    np.testing.assert_allclose(a[1152 + 6], [1.5 / 12, 0.5 / 12])


def test_decode_palms_merges_overlapping_boxes_by_score() -> None:
    raw = np.zeros((2016, 18))
    logits = np.full(2016, -10.0)
    a = anchor_centers()
    i, j = 300, 301  # same cell, two anchors: overlapping boxes
    raw[i, 2:4] = raw[j, 2:4] = 40.0  # 40 px boxes
    raw[i, 0] = 2.0
    raw[j, 0] = -2.0
    logits[i], logits[j] = 3.0, 3.0
    k = 1500  # far away
    raw[k, 2:4] = 30.0
    logits[k] = 1.0
    out = decode_palms(raw, logits)
    assert len(out.scores) == 2
    np.testing.assert_allclose(out.centers[0], a[i], atol=1e-9)  # equal weights: mean
    np.testing.assert_allclose(out.sizes[0], [40 / 192, 40 / 192])
    assert out.scores[0] > out.scores[1]
    empty = decode_palms(raw, np.full(2016, -10.0))
    assert len(empty.scores) == 0


def test_pairing_triangulates_projected_keypoints() -> None:
    pts = _hand_left()
    left, right = _views(pts)
    res = pair_detections(default_rig(), [left], [right])
    assert res.reason == "paired" and res.detection is not None
    np.testing.assert_allclose(res.detection.keypoints, pts, atol=1e-6)
    assert res.detection.valid.all()
    # 4 px in each view at 0.5 m, f = 416 px, 12 cm baseline: a few mm, more in depth.
    assert 0.002 < float(np.median(res.detection.sigma)) < 0.03


def test_hand_in_one_view_is_reported_not_an_error() -> None:
    left, _ = _views(_hand_left())
    rig = default_rig()
    assert pair_detections(rig, [left], []).reason == "one_view"
    assert pair_detections(rig, [], []).reason == "no_hand"
    assert pair_detections(rig, [], [left]).detection is None


def test_pairs_off_their_epipolar_lines_are_not_one_hand() -> None:
    pts = _hand_left()
    left, right = _views(pts)
    shifted = detection_from_keypoints(right.keypoints + np.array([0.0, 40.0]), "right")
    res = pair_detections(default_rig(), [left], [shifted])
    assert res.reason == "no_match" and res.detection is None


def test_sides_both_views_are_sure_of_must_agree() -> None:
    pts = _hand_left()
    left, right = _views(pts)
    other = Detection(right.keypoints, right.confidence, "left", 0.95, 1.0, right.box)
    assert pair_detections(default_rig(), [left], [other]).reason == "no_match"
    unsure = Detection(right.keypoints, right.confidence, "left", 0.55, 1.0, right.box)
    assert pair_detections(default_rig(), [left], [unsure]).reason == "paired"


def test_two_hands_keep_the_one_nearest_the_tracked_hand() -> None:
    a = _hand_left((-0.12, 0.0, 0.5), seed=1)
    b = _hand_left((0.12, 0.05, 0.55), seed=2)
    la, ra = _views(a)
    lb, rb = _views(b)
    rig = default_rig()
    near_b = pair_detections(rig, [la, lb], [rb, ra], near=b[0] + 0.01)
    assert near_b.candidates >= 2 and near_b.detection is not None
    np.testing.assert_allclose(near_b.detection.keypoints, b, atol=1e-6)
    near_a = pair_detections(rig, [la, lb], [rb, ra], near=a[0])
    assert near_a.detection is not None
    np.testing.assert_allclose(near_a.detection.keypoints, a, atol=1e-6)


def test_stereo_config_names_bad_values() -> None:
    from handbridge.vision.detector import StereoDetectionConfig

    with pytest.raises(ConfigError, match="max_epipolar must be > 0 px, got -1"):
        StereoDetectionConfig(max_epipolar=-1)


def test_model_install_checks_the_wheel(tmp_path: Path) -> None:
    import zipfile

    from handbridge.vision.detector.models import MODEL_FILES, install_from_wheel

    wrong = tmp_path / "mediapipe-0.10.21-x.whl"
    with zipfile.ZipFile(wrong, "w") as zf:
        for m in MODEL_FILES:
            zf.writestr(m.member, b"not the model")
    with pytest.raises(DetectorUnavailable, match="checksum differs"):
        install_from_wheel(wrong, tmp_path / "cache")
    assert not list((tmp_path / "cache").glob("*.tflite"))
    empty = tmp_path / "mediapipe-0.10.30-x.whl"
    with zipfile.ZipFile(empty, "w") as zf:
        zf.writestr("mediapipe/__init__.py", b"")
    with pytest.raises(DetectorUnavailable, match="later wheels do not bundle the models"):
        install_from_wheel(empty, tmp_path / "cache")


def test_a_backend_without_the_search_argument_still_works() -> None:
    class Old:
        name = "old"

        def __init__(self) -> None:
            self.calls = 0

        def detect(self, image: np.ndarray, hint: Detection | None = None) -> list[Detection]:
            self.calls += 1
            return []

        def close(self) -> None:
            pass

    old = Old()
    checked = CheckedDetector(old)
    assert checked.detect(np.zeros((8, 8, 3), np.uint8), None, search=False) == []
    assert old.calls == 1
