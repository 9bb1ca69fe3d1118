"""The MediaPipe backend on renders: it finds the hand in each view, says its side, and
its keypoints lie near the true projections. Skipped (saying why) when the ``[vision]``
extra or its model files are not installed."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_detector

from handbridge.glbackend import select_gl_backend
from handbridge.hand import TIP_INDICES
from handbridge.render.source import SyntheticConfig, SyntheticSource
from handbridge.stereo import default_rig
from handbridge.vision.detector import make_detector, pair_detections

require_detector()


@pytest.fixture(scope="module")
def detector():  # type: ignore[no-untyped-def]
    det = make_detector("mediapipe")
    assert det is not None
    yield det
    det.close()


@pytest.mark.parametrize("side", ["right", "left"])
def test_finds_the_rendered_hand_in_both_views(detector, side: str) -> None:  # type: ignore[no-untyped-def]
    select_gl_backend()
    rig = default_rig()
    cfg = SyntheticConfig(sequence="rotating", frames=2, side=side, seed=5)  # type: ignore[arg-type]
    with SyntheticSource(cfg, rig=rig) as src:
        frames = list(src)
    for fr in frames:
        left, right = detector.detect(fr.left), detector.detect(fr.right)
        assert left and right
        assert left[0].side == side and right[0].side == side
        err = np.linalg.norm(left[0].keypoints - fr.truth.uv_left, axis=1)
        assert np.median(err) < 8.0, err
        # From a hint (last view's keypoints) the crop alone finds it again.
        again = detector.detect(fr.left, hint=left[0])
        assert (
            again and np.median(np.linalg.norm(again[0].keypoints - fr.truth.uv_left, axis=1)) < 8.0
        )
        pair = pair_detections(rig, left, right, side=side)  # type: ignore[arg-type]
        assert pair.reason == "paired" and pair.detection is not None
        tips = pair.detection.keypoints[list(TIP_INDICES)]
        err3 = np.linalg.norm(tips - fr.truth.keypoints_left[list(TIP_INDICES)], axis=1)
        assert np.median(err3) < 0.03, err3


def test_no_hand_in_a_blank_image(detector) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    img = rng.integers(0, 40, size=(480, 640, 3), dtype=np.uint8)
    assert detector.detect(img) == []


def test_a_crop_that_misses_is_not_searched_whole_when_asked() -> None:
    from handbridge.vision.detector import detection_from_keypoints

    det = make_detector("mediapipe")
    assert det is not None
    select_gl_backend()
    rig = default_rig()
    with SyntheticSource(SyntheticConfig(sequence="waving", frames=1, seed=7), rig=rig) as src:
        fr = next(iter(src))
    # a hint on the empty top-left corner: the crop holds no hand
    far = detection_from_keypoints(fr.truth.uv_left * 0.2, "right")
    assert det.detect(fr.left, hint=far, search=False) == []
    assert det.detect(fr.left, hint=far)  # with the whole-image search, found


def test_the_palm_find_as_a_hint_gives_the_whole_searchs_detection(detector) -> None:  # type: ignore[no-untyped-def]
    from handbridge.vision.detector.mediapipe import Roi, hint_from_roi, roi_from_keypoints

    # a placeholder hand's crop is the roi it was made from, turned any way
    for turn in (0.0, 0.7, -2.5, 3.0):
        roi = Roi(np.array([300.0, 200.0]), 180.0, turn)
        back = roi_from_keypoints(hint_from_roi(roi, 2.0, -0.1).keypoints, 2.0, -0.1)
        np.testing.assert_allclose(back.center, roi.center, atol=1e-9)
        assert back.side == pytest.approx(roi.side) and back.rotation == pytest.approx(turn)
    select_gl_backend()
    with SyntheticSource(SyntheticConfig(sequence="waving", frames=1, seed=11)) as src:
        fr = next(iter(src))
    found = detector.find(fr.left)  # the palm detector alone
    assert len(found) == 1 and not found[0].confidence.any()  # placeholders, not keypoints
    whole = detector.detect(fr.left)
    again = detector.detect(fr.left, hint=found[0], search=True)
    assert whole and again
    np.testing.assert_allclose(again[0].keypoints, whole[0].keypoints, atol=0.05)


def test_track_model_is_checked() -> None:
    from handbridge.errors import ConfigError
    from handbridge.vision.detector.mediapipe import MediaPipeConfig

    with pytest.raises(ConfigError, match="track_model 'tiny' unknown; valid: 'full', 'lite'"):
        MediaPipeConfig(track_model="tiny")  # type: ignore[arg-type]


def test_the_views_on_two_threads_give_the_same_detections_as_on_one() -> None:
    import threading

    from handbridge.vision.detector.mediapipe import MediaPipeConfig

    select_gl_backend()
    with SyntheticSource(SyntheticConfig(sequence="pinch_grasp", frames=2, seed=11)) as src:
        frames = list(src)
    parallel = make_detector("mediapipe")
    serial = make_detector("mediapipe", MediaPipeConfig(parallel_views=False))
    assert parallel is not None and serial is not None
    for fr in frames:
        a = parallel.detect_views((fr.left, fr.right), (None, None))
        b = serial.detect_views((fr.left, fr.right), (None, None))
        assert [len(v) for v in a] == [len(v) for v in b] == [1, 1]
        for da, db in zip(a, b, strict=True):
            np.testing.assert_array_equal(da[0].keypoints, db[0].keypoints)
            assert da[0].side == db[0].side and da[0].score == db[0].score
        hints = (a[0][0], a[1][0])  # tracking crops, each view from its own hint
        c = parallel.detect_views((fr.left, fr.right), hints, search=False)
        d = serial.detect(fr.right, hints[1], search=False)
        np.testing.assert_array_equal(c[1][0].keypoints, d[0].keypoints)
    names = {t.name for t in threading.enumerate()}
    assert any(n.startswith("detector-view") for n in names)  # the right view's thread ran
    parallel.close()
    assert not any(t.name.startswith("detector-view") for t in threading.enumerate())
