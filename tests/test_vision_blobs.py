"""Blobs as ellipses from moments; contours; the observation value type; the API."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import handbridge.vision as vision
from handbridge.errors import RecordingError, VisionError
from handbridge.vision.blobs import find_blobs, seeded_components
from handbridge.vision.contours import extract_contour, signed_area
from handbridge.vision.observation import HandObservation, ViewData


def test_ellipse_recovered_from_moments() -> None:
    m = np.zeros((240, 320), np.uint8)
    cv2.ellipse(m, (150, 120), (60, 25), 30, 0, 360, 1, -1)
    cv2.circle(m, (290, 20), 5, 1, -1)  # small speck, below min_area
    blobs = find_blobs(m, min_area=500)
    assert len(blobs) == 1
    b = blobs[0]
    np.testing.assert_allclose(b.centroid, (150, 120), atol=0.5)
    assert abs(b.a - 60) < 1.5 and abs(b.b - 25) < 1.5
    assert abs(np.degrees(b.angle) - 30) < 1.0


def test_seeded_components_is_hysteresis(rng: np.random.Generator) -> None:
    """A component is seeded iff it holds a pixel >= high (checked per component)."""
    noise = rng.random((120, 160)).astype(np.float32)
    prob = cv2.GaussianBlur(noise, (0, 0), 2.0)
    prob = cv2.normalize(prob, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    for low, high in ((90, 200), (120, 160), (150, 151)):
        labels, stats, seeded = seeded_components(prob, low, high)
        assert len(seeded) == len(stats) and not seeded[0]
        want = [bool(prob[labels == k].max() >= high) for k in range(1, len(stats))]
        assert seeded[1:].tolist() == want
        assert len(stats) > 2 and any(want) and not all(want)


def test_component_statistics_equal_opencv(rng: np.random.Generator) -> None:
    """`seeded_components` labels with `cv2.connectedComponents` and counts each label's
    box and area in its own pass (`_label_stats`): the labels and statistics of
    `cv2.connectedComponentsWithStats`, 16- and 32-bit labels alike; the background's
    statistics are zeros when it has no pixel (OpenCV's are undefined there)."""
    from handbridge.vision.blobs import _label_stats

    sizes = [(120, 160), (37, 5), (1, 9), (300, 500)]  # the last needs 32-bit labels
    for k, (h, w) in enumerate(sizes * 3):
        noise = rng.random((h, w)).astype(np.float32)
        prob = cv2.GaussianBlur(noise, (0, 0), 1.0 + k % 3)
        prob = cv2.normalize(prob, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        low, high = 100 + 10 * (k % 4), 180
        labels, stats, seeded = seeded_components(prob, low, high)
        lowm = (prob >= low).astype(np.uint8)
        ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
        n, want_labels, want, _ = cv2.connectedComponentsWithStats(
            lowm, connectivity=8, ltype=ltype
        )
        assert labels.dtype == want_labels.dtype and stats.dtype == want.dtype
        np.testing.assert_array_equal(labels, want_labels)
        np.testing.assert_array_equal(stats, want)
        assert len(seeded) == n
    full = np.full((20, 30), 255, np.uint8)  # no background pixel
    stats, seeded = _label_stats(full, np.ones((20, 30), np.uint16), 2, 200)
    assert stats[0].tolist() == [0] * 5 and stats[1].tolist() == [0, 0, 30, 20, 600]
    assert seeded.tolist() == [False, True]


def test_half_resolution_blobs_are_in_full_resolution_pixels() -> None:
    m = np.zeros((480, 640), np.uint8)
    cv2.ellipse(m, (400, 200), (80, 40), 0, 0, 360, 1, -1)
    full = find_blobs(m, 1000)[0]
    half = find_blobs(m[::2, ::2], 1000, scale=2.0)[0]
    np.testing.assert_allclose(half.centroid, full.centroid, atol=1.0)
    assert abs(half.a - full.a) < 2 and abs(half.area - full.area) / full.area < 0.02


def test_contour_is_subpixel_and_positive() -> None:
    m = np.zeros((200, 200), np.uint8)
    cv2.circle(m, (100, 100), 50, 1, -1)
    c = extract_contour(m, offset=(10, 20), step=1.0)
    assert signed_area(c) > 0
    r = np.linalg.norm(c - (110, 120), axis=1)
    edge = np.sqrt(m.sum() / np.pi)  # radius of the disk the pixels cover
    assert abs(r.mean() - edge) < 0.15 and r.std() < 0.3  # on the pixel edge, not the centres


def test_observation_round_trip_and_no_hand() -> None:
    obs = HandObservation(
        index=3,
        timestamp=0.2,
        has_hand=True,
        track_id=1,
        side="left",
        tips=np.arange(15.0).reshape(5, 3),
        tips_seen=[1, 0, 1, 1, 1],
        tips_confidence=np.ones(5),
        palm_pose=np.eye(4),
        palm_confidence=0.5,
        contour3d=np.ones((4, 3)),
        views=(
            ViewData(np.ones((6, 2)), np.zeros((5, 2)), np.ones(5, bool), np.arange(5.0)),
            ViewData.empty(),
        ),
        flags=("predicted",),
        timings={"total": 0.004},
    )
    back = HandObservation.from_record(obs.to_record())
    np.testing.assert_array_equal(back.tips, obs.tips)
    np.testing.assert_array_equal(back.views[0].contour, obs.views[0].contour)
    assert back.flags == ("predicted",) and back.side == "left" and back.timings == obs.timings
    empty = HandObservation.no_hand(4, 0.3)
    assert not empty.has_hand and np.isnan(empty.tips).all() and "no_hand" in empty.flags
    with pytest.raises(VisionError, match="unknown observation flag"):
        HandObservation.no_hand(0, 0.0, flags=("lost",))
    with pytest.raises(RecordingError):
        HandObservation.from_record({"index": 1})


def test_public_api_names_exist() -> None:
    for name in vision.__all__:
        assert hasattr(vision, name), name


def test_box_moments_equal_opencv_moments(rng: np.random.Generator) -> None:
    from handbridge.vision.blobs import _box_moments

    mask = np.zeros((120, 160), np.uint8)
    for _ in range(6):
        c = (int(rng.integers(10, 150)), int(rng.integers(10, 110)))
        ax = (int(rng.integers(3, 25)), int(rng.integers(3, 25)))
        cv2.ellipse(mask, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    which = np.arange(1, n)
    got = _box_moments(labels, np.ascontiguousarray(stats[which, :4], dtype=np.int64), which)
    for q, lab in enumerate(which):
        x, y, w, h = stats[lab, :4]
        mo = cv2.moments((labels[y : y + h, x : x + w] == lab).astype(np.uint8), True)
        ref = [mo[k] for k in ("m00", "m10", "m01", "mu20", "mu02", "mu11")]
        np.testing.assert_allclose(got[q], ref, rtol=1e-12, atol=1e-9)
