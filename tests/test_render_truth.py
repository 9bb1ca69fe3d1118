"""Ground truth of rendered frames: masks, visibility, keypoints, left hands, hand sizes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handbridge.hand import TIP_INDICES, HandModel
from handbridge.render import GroundTruth, SyntheticConfig, SyntheticSource
from handbridge.render.frames import tip_probes
from handbridge.render.truth import visibility
from handbridge.stereo import StereoFrame


def _frames(**kw) -> list[StereoFrame]:
    with SyntheticSource(SyntheticConfig(**kw)) as source:
        return list(source)


def _contour_distance(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Distance [px] from points to the mask's boundary (pixel-edge contour)."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    pts = np.vstack([c.reshape(-1, 2) for c in contours]).astype(np.float64)
    d = np.linalg.norm(pts[None, :, :] - uv[:, None, :], axis=2).min(axis=1)
    return d


def _mask_distance(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Distance [px] from points to the mask's area (union of its pixel squares; 0 inside).

    Pixel (r, c) covers [c - 0.5, c + 0.5] x [r - 0.5, r + 0.5] (OpenCV pixel centres).
    """
    ys, xs = np.nonzero(mask)
    centres = np.stack([xs, ys], axis=1).astype(np.float64)
    out = np.empty(len(uv))
    for i, p in enumerate(np.asarray(uv, dtype=np.float64)):
        near = centres[np.abs(centres - p).max(axis=1) < 4.0]
        if near.size == 0:
            out[i] = np.inf
            continue
        gap = np.maximum(np.abs(near - p) - 0.5, 0.0)
        out[i] = np.linalg.norm(gap, axis=1).min()
    return out


@pytest.mark.parametrize(
    ("sequence", "obj", "side"),
    [("random", False, "right"), ("power_grasp", True, "left"), ("pinch_grasp", True, "right")],
)
def test_visible_tips_lie_in_the_hand_mask(sequence: str, obj: bool, side: str) -> None:
    frames = _frames(
        sequence=sequence,
        frames=12,
        fps=3.0,
        with_object=obj,
        side=side,
        background="clutter",
        seed=3,
    )
    checked = strict = 0
    for frame in frames:
        g = frame.truth
        assert isinstance(g, GroundTruth)
        for uv, vis, mask in (
            (g.uv_left, g.visible_left, g.mask_left),
            (g.uv_right, g.visible_right, g.mask_right),
        ):
            assert mask is not None and mask.any()
            tips = np.array(TIP_INDICES)[vis[list(TIP_INDICES)]]
            if tips.size:
                # A tip is the most distal surface point, often right on the silhouette:
                # it lies inside the rasterised mask's area to within half a pixel.
                assert np.all(_mask_distance(mask, uv[tips]) <= 0.5), (frame.index, tips)
                px = np.rint(uv[tips]).astype(int)
                strict += int(mask[px[:, 1], px[:, 0]].sum())
                checked += tips.size
            # Every visible keypoint lies in the mask (to within half a pixel).
            assert np.all(_mask_distance(mask, uv[vis]) <= 0.5)
    assert checked > 20
    assert strict / checked > 0.7  # most tips' own pixel is a hand pixel


def test_extended_finger_tips_lie_on_the_mask_contour() -> None:
    # Waving: fingers extended, palm toward the cameras, fingers across the view.
    frames = _frames(sequence="waving", frames=6, fps=4.0, seed=1)
    for frame in frames:
        g = frame.truth
        for uv, vis, mask in (
            (g.uv_left, g.visible_left, g.mask_left),
            (g.uv_right, g.visible_right, g.mask_right),
        ):
            tips = [8, 12, 16, 20]  # index..little extended
            assert vis[tips].all()
            d = _contour_distance(mask, uv[tips])
            assert d.max() <= 1.5, (frame.index, d)


@pytest.mark.parametrize(
    ("sequence", "obj", "background"),
    [("power_grasp", True, "distractor"), ("random", False, "clutter")],
)
def test_masks_match_the_full_scene_segmentation(sequence: str, obj: bool, background: str) -> None:
    # With an object: the cropped foreground segmentation pass. Without: the colour
    # pass's depth buffer. Both must equal the hand in a full-scene segmentation.
    cfg = SyntheticConfig(
        sequence=sequence, frames=4, fps=1.0, with_object=obj, background=background, seed=2
    )
    with SyntheticSource(cfg) as source:
        n_hand = len(source.geometry.geom_names())
        for index in range(4):
            frame = source.render_frame(index)
            for cam, mask in ((0, frame.truth.mask_left), (1, frame.truth.mask_right)):
                full = source.renderer.segmentation(cam)
                hand = (full >= 1) & (full <= n_hand)
                assert hand.sum() > 300
                assert np.count_nonzero(hand != mask) <= 2


def test_ray_visibility_agrees_with_image_visibility() -> None:
    cfg = SyntheticConfig(sequence="random", frames=16, fps=2.0, seed=7)
    agree = []
    seen = []
    with SyntheticSource(cfg) as source:
        for index in range(cfg.frames):
            frame = source.render_frame(index)
            g = frame.truth
            for cam, kp, vis, intr in (
                (0, g.keypoints_left, g.visible_left, source.rig.left),
                (1, g.keypoints_right, g.visible_right, source.rig.right),
            ):
                shot = source.renderer.truth(cam)
                probe = tip_probes(kp, source._table.slack)
                image_vis = visibility(
                    intr.project(probe),
                    probe[:, 2],
                    shot.labels,
                    shot.depth,
                    (0, 0),
                    source._table.incident,
                    source._table.slack,
                    (intr.width, intr.height),
                )
                agree.append(image_vis == vis)
                seen.append(vis)
    assert np.mean(agree) > 0.97
    assert 0.2 < np.mean(seen) < 0.98  # some keypoints hidden, most seen


@pytest.mark.parametrize(
    ("side", "length"), [("left", 0.15), ("left", 0.21), ("right", 0.15), ("right", 0.21)]
)
def test_left_hands_and_sizes_carry_correct_truth(side: str, length: float) -> None:
    with SyntheticSource(
        SyntheticConfig(sequence="rotating", frames=3, fps=2.0, side=side, hand_length=length)
    ) as source:
        model = HandModel.default(side=side, hand_length=length)
        rig = source.rig
        for frame in source:
            g = frame.truth
            assert g.pose.side == side
            np.testing.assert_allclose(model.forward(g.pose), g.keypoints_world, atol=1e-12)
            np.testing.assert_allclose(model.forward(g.pose_left), g.keypoints_left, atol=1e-12)
            uvl, uvr = rig.project(g.keypoints_left)
            np.testing.assert_allclose(uvl, g.uv_left, atol=1e-9)
            np.testing.assert_allclose(uvr, g.uv_right, atol=1e-9)
            # Middle finger extended length ~ hand length; depth in the workspace.
            assert g.keypoints_left[:, 2].min() > 0.35 and g.keypoints_left[:, 2].max() < 0.75
            assert g.mask_left.sum() > 500 and g.mask_right.sum() > 500
            assert np.all(_mask_distance(g.mask_left, g.uv_left[g.visible_left]) <= 0.5)
    # A left hand is the mirror: its thumb is on the other side of the middle finger.
    hand_frame = np.linalg.inv(g.pose.wrist_pose)
    kp_h = g.keypoints_world @ hand_frame[:3, :3].T + hand_frame[:3, 3]
    assert np.sign(kp_h[5, 1] - kp_h[17, 1]) > 0  # index side is +y for both sides


def test_truth_record_round_trip() -> None:
    frame = _frames(sequence="pinch_grasp", frames=1, with_object=True)[0]
    g = frame.truth
    back = GroundTruth.from_record(g.to_record())
    for name in ("keypoints_world", "uv_left", "visible_right", "mask_left", "object_pose"):
        assert np.array_equal(getattr(back, name), getattr(g, name))
    assert np.array_equal(back.pose.angles, g.pose.angles)


def test_two_sources_alive_at_once_render_independently() -> None:
    alone = _frames(sequence="waving", frames=2)[1]
    with (
        SyntheticSource(SyntheticConfig(sequence="waving", frames=2)) as a,
        SyntheticSource(
            SyntheticConfig(
                sequence="pinch_grasp", frames=2, with_object=True, background="clutter"
            )
        ) as b,
    ):
        a.render_frame(0)
        b.render_frame(1)
        again = a.render_frame(1)
    assert np.array_equal(again.left, alone.left)
    assert np.array_equal(again.truth.mask_right, alone.truth.mask_right)
