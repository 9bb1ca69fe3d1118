"""HandTracker end to end on drawn stereo pairs: accuracy, identities, bad input, loss."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from test_vision_fingertips import spread_angles
from test_vision_support import (
    SKIN_TONES_BGR,
    background,
    draw_hand,
    hand_pose_facing,
    render_pair,
)

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import TIP_INDICES, HandModel
from handbridge.stereo import StereoFrame, default_rig
from handbridge.vision import HandTracker, SkinModel, TrackerConfig
from handbridge.vision.association import StereoTips


@pytest.fixture(scope="module")
def skin() -> SkinModel:
    """A skin model trained on drawn hands (the shipped one is trained on renders)."""
    rng = np.random.default_rng(1)
    rig = default_rig()
    model = HandModel.default()
    samples = []
    for i in range(6):
        fr, _, (ml, mr) = render_pair(
            rig,
            model,
            hand_pose_facing(model, offset=(0.02 * (i - 3), 0.0)),
            spread_angles(model),
            rng,
            bg=("plain", "clutter")[i % 2],
            colour=SKIN_TONES_BGR[i % len(SKIN_TONES_BGR)],
        )
        samples += [(fr.left, ml), (fr.right, mr)]
    return SkinModel.train(samples)


def _sequence(
    rng: np.random.Generator, n: int, bg: str = "clutter"
) -> list[tuple[StereoFrame, np.ndarray]]:
    rig = default_rig()
    model = HandModel.default()
    out = []
    for i in range(n):
        pose = hand_pose_facing(model, offset=(0.004 * i, -0.002 * i))
        fr, kp, _ = render_pair(
            rig, model, pose, spread_angles(model), rng, bg=bg, index=i, t=i / 15
        )
        out.append((fr, kp))
    return out


@pytest.mark.parametrize("method", ["dtw", "icp"])
def test_tracks_five_tips_and_the_palm(
    rng: np.random.Generator, skin: SkinModel, method: str
) -> None:
    tracker = HandTracker(default_rig(), TrackerConfig(method=method), skin=skin)
    errs, seen_all = [], []
    obs = None
    for fr, kp in _sequence(rng, 5):
        obs = tracker.observe(fr)
        assert obs.has_hand
        seen_all.append(obs.all_tips_seen)
        errs.append(np.linalg.norm(obs.tips - kp[list(TIP_INDICES)], axis=1))
    assert obs is not None and all(seen_all)
    # the overlay data: each view's tips sit on the projections of the true tips
    uvl, uvr = default_rig().project(kp[list(TIP_INDICES)])
    for view, uv in zip(obs.views, (uvl, uvr), strict=True):
        assert view.tips_seen.all()
        assert np.linalg.norm(view.tips - uv, axis=1).max() < 3.0
        assert len(view.contour) > 100 and np.isfinite(view.ellipse).all()
    e = np.concatenate(errs)
    assert np.median(e) < 5e-3, e
    assert obs.track_id == 0 and obs.side == "right"
    # the palm pose serves the IK: the model's own inverse accepts it
    pose = tracker.model.inverse(obs.tips, obs.palm_pose)
    assert np.isfinite(pose.angles).all()
    assert set(obs.timings) >= {"skin_blobs", "matching", "palm", "total"}


def test_no_hand_gives_a_no_hand_observation(rng: np.random.Generator, skin: SkinModel) -> None:
    tracker = HandTracker(default_rig(), skin=skin)
    img = np.full((480, 640, 3), (150, 120, 100), np.uint8)
    obs = tracker.observe(StereoFrame(img, img.copy(), 0.0, 0.0, 0))
    assert not obs.has_hand and "no_hand" in obs.flags and np.isnan(obs.palm_pose).all()


def test_bad_images_raise_vision_errors(skin: SkinModel) -> None:
    tracker = HandTracker(default_rig(), skin=skin)
    good = np.zeros((480, 640, 3), np.uint8)
    cases = [
        (np.zeros((240, 320, 3), np.uint8), "320x240 but the rig's left camera is 640x480"),
        (np.zeros((480, 640), np.uint8), "grayscale"),
        (np.zeros((480, 640, 4), np.uint8), "BGRA"),
        (np.zeros((0, 0, 3), np.uint8), "empty"),
        (np.full((480, 640, 3), np.nan), "NaN"),
        (np.zeros((480, 640, 3), np.float32), "dtype float32"),
        ("left.png", "numpy array"),
    ]
    for bad, msg in cases:
        with pytest.raises(VisionError, match=msg):
            tracker.observe(StereoFrame(bad, good, 0.0, 0.0, 0))  # type: ignore[arg-type]
    with pytest.raises(VisionError, match="neither"):
        tracker.observe(StereoFrame(None, None, 0.0, 0.0, 0))  # type: ignore[arg-type]


def test_missing_right_image_is_flagged_not_a_crash(
    rng: np.random.Generator, skin: SkinModel
) -> None:
    tracker = HandTracker(default_rig(), skin=skin)
    seq = _sequence(rng, 3)
    tracker.observe(seq[0][0])
    fr = seq[1][0]
    obs = tracker.observe(StereoFrame(fr.left, None, fr.t_left, fr.t_right, 1))  # type: ignore[arg-type]
    assert not obs.has_hand and "missing_frame" in obs.flags
    obs = tracker.observe(seq[2][0])  # and the track goes on
    assert obs.has_hand and obs.track_id == 0


def test_two_hands_are_flagged(rng: np.random.Generator, skin: SkinModel) -> None:
    rig = default_rig()
    model = HandModel.default()
    fr, _, _ = render_pair(
        rig, model, hand_pose_facing(model, offset=(-0.12, 0)), spread_angles(model), rng
    )
    # a second hand further right in both images
    pose2 = hand_pose_facing(model, offset=(0.1, 0.0))
    from handbridge.hand import HandPose

    kp2 = model.forward(
        HandPose("right", pose2, spread_angles(model), np.zeros(5), np.zeros(5, bool))
    )
    draw_hand(fr.left, kp2, rig.left.K, model, SKIN_TONES_BGR[0])
    draw_hand(fr.right, kp2 @ rig.R.T + rig.T, rig.right.K, model, SKIN_TONES_BGR[0])
    obs = HandTracker(rig, skin=skin).observe(fr)
    assert "two_hands" in obs.flags


def test_hand_leaving_the_view_is_flagged(rng: np.random.Generator, skin: SkinModel) -> None:
    rig = default_rig()
    model = HandModel.default()
    tracker = HandTracker(rig, skin=skin)
    flags = []
    for i, dx in enumerate(np.arange(0.0, 0.56, 0.04)):
        fr, kp, _ = render_pair(
            rig,
            model,
            hand_pose_facing(model, offset=(dx, 0)),
            spread_angles(model),
            rng,
            index=i,
            t=i / 15,
        )
        obs = tracker.observe(fr)
        flags.append(obs.flags)
        if obs.has_hand and "leaving_view" not in obs.flags:
            err = np.linalg.norm(obs.tips - kp[list(TIP_INDICES)], axis=1)[obs.tips_seen]
            assert (err < 0.02).all()
    assert any("leaving_view" in f for f in flags)
    assert "no_hand" in flags[-1]


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="'dtw', 'icp'"):
        TrackerConfig(method="orb")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="'left', 'right'"):
        TrackerConfig(side="both")  # type: ignore[arg-type]


def test_stale_predictions_do_not_name_candidates(skin: SkinModel) -> None:
    """Only a fresh prediction (measured within the filter's max_gap) names a tip
    candidate near it; a tip held where it was lost long ago does not."""
    from handbridge.vision.views import View as _View

    tips0 = np.array(
        [
            [0.05, 0.06, 0.55],
            [0.0, 0.03, 0.65],
            [0.0, 0.0, 0.66],
            [0.0, -0.02, 0.65],
            [0.0, -0.04, 0.62],
        ]
    )
    view = _View(contour=np.zeros((320, 2)))
    cand = tips0[[1]] + 0.01
    for t, named in ((2.0, [False] * 5), (0.3, [False, True, False, False, False])):
        tr = HandTracker(default_rig(), skin=skin)
        tr.tip_filter.predict(0.0)
        tr.tip_filter.update(tips0, np.ones(5, bool))
        stereo = StereoTips(cand, np.ones(1, bool), np.zeros(1, int), np.zeros((0, 3)))
        out, ok, *_ = tr._association.identify(stereo, view, t, tr.tip_filter)
        assert ok.tolist() == named
        if any(named):
            np.testing.assert_allclose(out[1], cand[0])


def test_cold_starts_have_a_fixed_layout_with_the_trackers_seeds() -> None:
    from handbridge.hand import HandPose
    from handbridge.vision.views import View as _View

    tracker = HandTracker(default_rig(), TrackerConfig())
    model = tracker.model
    q = np.zeros(20)
    q[[5, 6, 9, 10]] = 0.5
    truth = HandPose(side="right", wrist_pose=hand_pose_facing(model, 0.5), angles=q)
    palm = truth.wrist_pose
    tips = model.forward(truth)[list(TIP_INDICES)]
    empty = _View()
    # no fit yet, no blobs: the IK seed and the palm estimate with its turns
    poses, angles = tracker._fit.cold_starts(empty, empty, palm, tips, 1.0)
    k = len(poses)
    assert poses.shape == (k, 4, 4) and angles.shape == (k, 20)
    assert np.isnan(poses[:2]).all()  # no last fit held
    assert np.allclose(poses[2], palm)
    ik_tips = model.forward(HandPose(side="right", wrist_pose=poses[2], angles=angles[2]))
    assert np.allclose(ik_tips[list(TIP_INDICES)], tips, atol=2e-3)
    # the palm estimate, its three half turns and six small turns, every posture each
    n_h = len(tracker._fit.hyp)
    end = 3 + 10 * n_h
    assert np.isfinite(poses[3:end]).all() and np.isnan(poses[end:]).all()  # no blobs
    flip = poses[3 + n_h * 3]  # the half turn about the short x axis: the long axis reversed
    assert np.allclose(flip[:3, :3], palm[:3, :3] @ np.diag([1.0, -1.0, -1.0]))
    # a last accepted fit is held (fit.hold s) and seeds the first two slots
    tracker._fit.last, tracker._fit.last_time = truth, 0.5
    poses2, angles2 = tracker._fit.cold_starts(empty, empty, palm, tips, 1.0)
    assert len(poses2) == k and np.allclose(poses2[0], palm)
    assert np.allclose(angles2[1], truth.angles)
    later = tracker._fit.cold_starts(empty, empty, palm, tips, 0.5 + tracker.config.fit.hold + 0.1)
    assert later is not None and np.isnan(later[0][:2]).all()  # too old: dropped
    # nothing known at all: no starts
    tracker._fit.last = None
    assert tracker._fit.cold_starts(empty, empty, np.full((4, 4), np.nan), tips, 1.0) is None


def test_blob_rotations_turn_about_the_long_axis_both_ways() -> None:
    from handbridge.vision.fit_driver import _blob_rotations

    g = _blob_rotations(12)
    assert g.shape == (12 * 2 + 16, 3, 3)
    np.testing.assert_allclose(
        g @ g.transpose(0, 2, 1), np.broadcast_to(np.eye(3), g.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(g), 1.0)
    # rolls keep the long axis, the flipped ones reverse it, the rest leave it
    np.testing.assert_allclose(g[:12, :, 2], np.tile([0.0, 0.0, 1.0], (12, 1)), atol=1e-12)
    np.testing.assert_allclose(g[12:24, :, 2], np.tile([0.0, 0.0, -1.0], (12, 1)), atol=1e-12)
    assert (np.abs(g[24:, 2, 2]) < 1e-12).all()
    flat = np.round(g.reshape(len(g), 9), 9)
    assert len(np.unique(flat, axis=0)) == len(g)


def test_cold_starts_from_the_blobs_put_each_postures_centre_at_the_blobs() -> None:
    from handbridge.vision.blobs import Blob
    from handbridge.vision.views import View as _View

    rig = default_rig()
    tracker = HandTracker(rig, TrackerConfig())
    centre = np.array([0.03, -0.02, 0.55])
    uv_l, uv_r = rig.project(centre[None])
    views = [
        _View(
            blob=Blob(900.0, (float(uv[0, 0]), float(uv[0, 1])), 40.0, 20.0, 0.4, (0, 0, 9, 9), 1)
        )
        for uv in (uv_l, uv_r)
    ]
    starts = tracker._fit.cold_starts(
        views[0], views[1], np.full((4, 4), np.nan), np.zeros((5, 3)), 1.0
    )
    assert starts is not None
    poses, angles = starts
    n_h = len(tracker._fit.hyp)
    first = 3 + 10 * n_h
    assert np.isnan(poses[:first]).all()  # no palm estimate, no held fit
    blob = poses[first:]
    assert len(blob) == n_h * len(tracker._fit.blob_turns) and np.isfinite(blob).all()
    centres = tracker._fit.fitter.centre_offsets(angles[first:])
    at = blob[:, :3, 3] + np.einsum("kij,kj->ki", blob[:, :3, :3], centres)
    np.testing.assert_allclose(at, np.broadcast_to(centre, at.shape), atol=1e-3)
    # the long axis along the blob's major axis (0.4 rad in the image), both ways
    z = blob[::n_h, :3, 2][:24]
    np.testing.assert_allclose(np.abs(z @ [np.cos(0.4), np.sin(0.4), 0.0]), 1.0, atol=1e-9)


def test_supported_tips_lie_on_the_masks_and_know_whether_an_object_is_near() -> None:
    from handbridge.hand import HandPose
    from handbridge.vision.views import View as _View

    rig = default_rig()
    tracker = HandTracker(rig, TrackerConfig())
    model = tracker.model
    q = np.zeros(20)
    truth = HandPose(side="right", wrist_pose=hand_pose_facing(model, 0.5), angles=q)
    kp = model.forward(truth)
    h, w = rig.left.height, rig.left.width
    views = (_View(mask=np.ones((h, w), bool)), _View(mask=np.ones((h, w), bool)))
    ok, near = tracker._fit.judge.supported(kp, views, (None, None))
    assert ok.all() and not near.any()
    # an occluder pixel by the index tip (left image): tips within support_near tip
    # radii of it are "next to an object"
    uv = rig.project(kp[list(TIP_INDICES)])[0]
    occ = np.zeros((h, w), bool)
    x, y = np.rint(uv[1]).astype(int)
    occ[y, x] = True
    ok, near = tracker._fit.judge.supported(kp, views, (occ, None))
    reach = (
        tracker.config.fit.support_near
        * rig.left.fx
        * model.finger_radii
        / kp[list(TIP_INDICES), 2]
    )
    want = np.abs(uv - uv[1]).max(axis=1) <= reach + 2.0
    assert ok.all() and near[1]
    np.testing.assert_array_equal(near, want)
    # off the mask in one image: not supported
    off = views[1].mask.copy()
    off[:, : int(uv[:, 0].max()) + 40] = False
    ok, _ = tracker._fit.judge.supported(kp, (views[0], _View(mask=off)), (None, None))
    assert not ok.any()


def test_blind_fingers_take_the_flexion_of_their_nearest_fingers_seen() -> None:
    from handbridge.vision.fit_driver import _SYNERGY_SCALES, _synergy_angles

    rng = np.random.default_rng(5)
    q = rng.uniform(0.1, 1.2, 20)
    model = HandModel.default()
    blind = np.array([True, False, False, True, True])  # thumb, ring, little not observed
    shown = np.array([False, True, True, False, False])  # index and middle seen
    out = _synergy_angles(q, blind, shown, model)
    for f in (3, 4):  # the middle is the nearest finger seen of both
        assert out[4 * f] == 0.0
        frac = out[4 * f + 1 : 4 * f + 4] / q[9:12]
        np.testing.assert_allclose(frac, frac[0])
        assert np.isclose(_SYNERGY_SCALES, frac[0]).any()
    np.testing.assert_array_equal(out[:12], q[:12])  # the thumb and the fingers seen stay
    # nothing seen: nothing to copy
    np.testing.assert_array_equal(_synergy_angles(q, blind, np.zeros(5, bool), model), q)


def test_crossed_fingers_are_neighbours_whose_tips_swapped_sides() -> None:
    from handbridge.hand import HandPose
    from handbridge.vision.crossed import crossed_fingers

    model = HandModel.default(side="right")
    w = hand_pose_facing(model, 0.5)
    q = np.zeros(20)
    kp = model.forward(HandPose(side="right", wrist_pose=w, angles=q))
    assert not crossed_fingers(kp, w, 0.005).any()
    # ring abducted toward the little finger and the little finger toward the ring, as
    # far as they go: the tips cross (the knuckles keep their order)
    lim = model.limits
    q[12], q[16] = lim[12, 0], lim[16, 1]
    kp = model.forward(HandPose(side="right", wrist_pose=w, angles=q))
    kh = (kp - w[:3, 3]) @ w[:3, :3]
    assert (kh[16, 1] - kh[20, 1]) * (kh[13, 1] - kh[17, 1]) < 0
    assert crossed_fingers(kp, w, 0.005).tolist() == [False, False, False, True, True]
    # the same for a left hand (mirrored frame)
    left = HandModel.default(side="left")
    kp = left.forward(HandPose(side="left", wrist_pose=w, angles=q))
    assert crossed_fingers(kp, w, 0.005).tolist() == [False, False, False, True, True]


def test_reset_forgets_everything_a_fresh_tracker_does_not_know(
    rng: np.random.Generator, skin: SkinModel
) -> None:
    """After reset() the tracker behaves exactly like a new one (fit state included)."""
    frames = [fr for fr, _ in _sequence(rng, 6)]
    first, later = frames[:3], frames[3:]
    fresh = HandTracker(default_rig(), TrackerConfig(), skin=skin)
    used = HandTracker(default_rig(), TrackerConfig(), skin=skin)
    for fr in later:  # history: tracks, filters, warm and held fits, adaptation
        used.observe(fr)
    # (the drawn hands are not the fitted model: the fit keeps searching, cold)
    assert used._fit.cold_tried is not None, "the history should leave a cold search to forget"
    used.reset()
    assert used._fit.last is None and used._fit.cold_tried is None and used._fit.prev is None
    for fr in first:
        a, b = fresh.observe(fr), used.observe(fr)
        assert a.flags == b.flags
        np.testing.assert_array_equal(a.tips_seen, b.tips_seen)
        np.testing.assert_allclose(a.tips, b.tips, equal_nan=True)
        np.testing.assert_allclose(a.palm_pose, b.palm_pose, equal_nan=True)


def test_compiled_support_and_occluder_kernels_match_numpy_references() -> None:
    from handbridge.vision.tip_verdict import _near_occluder, _on_mask
    from handbridge.vision.views import _occluder_cells

    rng = np.random.default_rng(3)
    h, w = 41, 37
    mask = rng.random((h, w)) < 0.5
    p = np.array([[0, 0], [-1, 5], [36, 40], [18, 20], [60, -3]], np.int64)
    # reference: some pixel of the 3x3 neighbourhood (inside the region) on the mask
    off = np.array([(dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    q = p[:, None, :] + off[None]
    inb = (q[..., 0] >= 0) & (q[..., 0] < w) & (q[..., 1] >= 0) & (q[..., 1] < h)
    qc = np.where(inb[..., None], q, 0)
    want = (mask[qc[..., 1], qc[..., 0]] & inb).any(axis=1)
    assert want.any() and not want.all()
    got = np.ones(5, bool)
    _on_mask(p, mask, got)
    np.testing.assert_array_equal(got, want)
    got = np.array([False, True, True, True, True])
    _on_mask(p, mask, got)
    np.testing.assert_array_equal(got, want & [False, True, True, True, True])
    # an occluder pixel in the square of half-side rad (clipped to the region)
    occ = rng.random((h, w)) < 0.04
    rad = np.array([2, 3, 1, 4, 2], np.int64)
    ref = np.array(
        [
            occ[max(y - r, 0) : max(y + r + 1, 0), max(x - r, 0) : max(x + r + 1, 0)].any()
            for (x, y), r in zip(p, rad, strict=True)
        ]
    )
    assert ref.any() and not ref.all()
    near = np.zeros(5, bool)
    _near_occluder(p, occ, rad, near)
    np.testing.assert_array_equal(near, ref)

    roi = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    bg = rng.random(4096) < 0.5
    small = (roi[::2, ::2] >> 4).astype(np.intp)
    code = (small[..., 0] << 8) | (small[..., 1] << 4) | small[..., 2]
    ref = ~bg[code] & ~mask[::2, ::2]
    np.testing.assert_array_equal(_occluder_cells(roi, mask, bg), ref.astype(np.uint8))


def _bar_across_the_fingers(
    frame: StereoFrame, kp: np.ndarray, colour: tuple[int, int, int]
) -> tuple[StereoFrame, np.ndarray]:
    """The frame with a bar of ``colour`` drawn across the fingers between the knuckles
    and the tips in both images (the tips stay visible beyond it), and the tips' left
    pixels."""
    rig = default_rig()
    images = []
    uv_tips = None
    for img, (k, rot, tr) in zip(
        (frame.left.copy(), frame.right.copy()),
        ((rig.left.K, np.eye(3), np.zeros(3)), (rig.right.K, rig.R, rig.T)),
        strict=True,
    ):
        kc = kp @ rot.T + tr
        uv = (kc @ k.T)[:, :2] / kc[:, 2:3]
        mid = 0.45 * uv[[5, 9, 13, 17]] + 0.55 * uv[[8, 12, 16, 20]]  # along the fingers
        d = uv[17] - uv[5]
        d /= np.linalg.norm(d)
        a, b = mid[0] - 25 * d, mid[3] + 25 * d
        cv2.line(img, tuple(int(v) for v in a), tuple(int(v) for v in b), colour, 14)
        images.append(img)
        if uv_tips is None:
            uv_tips = uv[list(TIP_INDICES)]
    assert uv_tips is not None
    return StereoFrame(images[0], images[1], frame.t_left, frame.t_right, 0), uv_tips


@pytest.mark.parametrize("group", [0.75, 0.0])
def test_skin_parts_cut_off_by_an_object_join_the_fit_silhouette(
    rng: np.random.Generator, skin: SkinModel, group: float
) -> None:
    """Fingertips beyond a bar of an object colour are a separate skin blob: they join
    the hand's silhouette (not its tracked contour); grouping off leaves them out."""
    rig = default_rig()
    model = HandModel.default()
    fr, kp, _ = render_pair(rig, model, hand_pose_facing(model), spread_angles(model), rng)
    fr, uv_tips = _bar_across_the_fingers(fr, kp, (200, 120, 40))
    tracker = HandTracker(rig, TrackerConfig(group_parts=group), skin=skin)
    blobs = tracker._views[0].blobs(fr.left, tracker._frames)
    assert blobs
    view = tracker._views[0].region(fr.left, blobs[0], float(kp[0, 2]))
    assert view.mask is not None and view.silhouette is not None
    x0, y0 = view.origin
    h, w = view.silhouette.shape

    def on(mask: np.ndarray) -> int:
        n = 0
        for u, v in np.rint(uv_tips - [x0, y0]).astype(int):
            n += int(0 <= u < w and 0 <= v < h and mask[v, u])
        return n

    tips_on_silhouette = on(view.silhouette)
    if group > 0.0:
        assert view.parts and view.whole is not None
        assert tips_on_silhouette >= 3
        # the tracked hand alone does not reach them
        assert on(view.mask) < tips_on_silhouette
    else:
        assert not view.parts and view.whole is None


def test_skin_beside_the_hand_over_background_is_not_a_part(
    rng: np.random.Generator, skin: SkinModel
) -> None:
    """A skin patch next to the hand with only background between is no part of it."""
    rig = default_rig()
    model = HandModel.default()
    fr, kp, _ = render_pair(rig, model, hand_pose_facing(model), spread_angles(model), rng)
    uv = (kp @ rig.left.K.T)[:, :2] / kp[:, 2:3]
    u = int(uv[:, 0].max()) + 25
    v = int(uv[:, 1].mean())
    img = fr.left.copy()
    cv2.circle(img, (u, v), 14, SKIN_TONES_BGR[0], -1)
    tracker = HandTracker(rig, skin=skin)
    blobs = tracker._views[0].blobs(img, tracker._frames)
    view = tracker._views[0].region(img, blobs[0], float(kp[0, 2]))
    assert not view.parts and view.whole is None


def test_cold_search_retries_a_start_after_cold_retry_frames() -> None:
    """A start refined without success is excluded for ``fit.cold_retry`` frames only."""
    from handbridge.vision.model_fit import ColdStep, ModelFitConfig

    cfg = TrackerConfig(fit=ModelFitConfig(cold_retry=3, cold_rounds=100, cold_per_frame=1))
    tracker = HandTracker(default_rig(), cfg)
    fitter = tracker._fit.fitter
    assert fitter is not None
    poses = np.tile(np.eye(4), (4, 1, 1))
    angles = np.zeros((4, 20))
    excluded = []

    def fake_fit_starts(views, p, q, tips, seen, exclude=None, refine=None, give_up=True):  # type: ignore[no-untyped-def]
        ex = np.asarray(exclude, bool)
        excluded.append(ex.copy())
        return ColdStep(None, np.flatnonzero(~ex)[:1])  # "refines" the first eligible

    fitter.fit_starts = fake_fit_starts  # type: ignore[method-assign]
    for _ in range(5):
        tracker._frames += 1
        frame = tracker._frames
        tracker._fit.cold_step(None, (poses, angles), np.zeros((5, 3)), np.zeros(5, bool), frame)  # type: ignore[arg-type]
    first = [int(np.flatnonzero(~e)[0]) for e in excluded]
    assert first == [0, 1, 2, 0, 1]  # start 0 is eligible again 3 frames after its try


def test_merged_blob_has_the_moments_of_the_union() -> None:
    """Two disjoint blobs merged as one: the ellipse and box of the union's pixels."""
    from handbridge.vision.blobs import find_blobs
    from handbridge.vision.views import _merge_blobs

    m = np.zeros((120, 160), np.uint8)
    cv2.ellipse(m, (50, 40), (30, 12), 20.0, 0, 360, 255, -1)
    cv2.rectangle(m, (90, 70), (130, 100), 255, -1)
    parts = find_blobs(m, min_area=50)
    assert len(parts) == 2
    union = _merge_blobs(parts)
    ys, xs = np.nonzero(m)
    assert union.area == pytest.approx(len(xs))
    assert np.allclose(union.centroid, (xs.mean(), ys.mean()), atol=1e-6)
    lam = np.linalg.eigvalsh(np.cov(np.stack([xs, ys]), bias=True))
    assert union.a == pytest.approx(2.0 * np.sqrt(lam[1]), rel=1e-6)
    assert union.b == pytest.approx(2.0 * np.sqrt(lam[0]), rel=1e-6)
    u0, v0, w, h = union.bbox
    assert u0 <= xs.min() and v0 <= ys.min() and u0 + w > xs.max() and v0 + h > ys.max()
    assert union.label == parts[0].label


def _sliver_scene(object_colour: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A plain image with a skin ellipse (the hand), a bar of ``object_colour`` across
    its right end and the end beyond the bar (a fingertip sliver of about 45 px^2), and
    the sliver's mask."""
    img = background(np.random.default_rng(0), 480, 640)
    cv2.ellipse(img, (320, 240), (45, 28), 0.0, 0.0, 360.0, SKIN_TONES_BGR[0], -1)
    skin = np.zeros((480, 640), bool)
    skin[np.all(img == SKIN_TONES_BGR[0], axis=2)] = True
    cv2.rectangle(img, (355, 200), (362, 280), object_colour, -1)
    sliver = skin & np.all(img == SKIN_TONES_BGR[0], axis=2)
    sliver[:, :363] = False
    return img, sliver


@pytest.mark.parametrize("grouped", [True, False])
def test_a_fingertip_sliver_beyond_an_object_joins_the_fit_silhouette(
    skin: SkinModel, grouped: bool
) -> None:
    """The end of a finger showing beyond a held object is a sliver of some 45 px^2: it
    joins the hand's silhouette, found by the detect-scale grouping or not (a sliver
    beside the hand box: an object borders it); beyond a bar of background colour it
    does not."""
    img, sliver = _sliver_scene((200, 120, 40))
    assert 30 <= sliver.sum() <= 70
    tracker = HandTracker(default_rig(), skin=skin)
    view_proc = tracker._views[0]
    blobs = view_proc.blobs(img, tracker._frames)
    assert blobs
    if not grouped:
        view_proc._grouped.clear()  # the grouping at detect_scale missed it
    view = view_proc.region(img, blobs[0], 0.5)
    assert view.silhouette is not None and view.mask is not None
    x0, y0 = view.origin
    h, w = view.silhouette.shape
    want = sliver[y0 : y0 + h, x0 : x0 + w]
    assert want.sum() == sliver.sum()  # within the region
    assert view.parts
    assert (view.silhouette & want).sum() >= 0.9 * want.sum()
    assert not (view.mask & want).any()
    # the same sliver beyond a bar of the background's colour: no object, no part
    img, sliver = _sliver_scene((150, 120, 100))
    tracker = HandTracker(default_rig(), skin=skin)
    view_proc = tracker._views[0]
    blobs = view_proc.blobs(img, tracker._frames)
    view = view_proc.region(img, blobs[0], 0.5)
    assert not view.parts and view.whole is None


def test_a_tip_showing_only_its_end_lies_on_the_mask() -> None:
    """A fitted tip whose sphere centre is hidden (off the mask) but whose end shows is
    supported (``support_end``); with the end hidden too it is not."""
    from handbridge.hand import HandPose
    from handbridge.vision.views import View as _View

    rig = default_rig()
    tracker = HandTracker(rig, TrackerConfig())
    model = tracker.model
    truth = HandPose(side="right", wrist_pose=hand_pose_facing(model, 0.5), angles=np.zeros(20))
    kp = model.forward(truth)
    tips = kp[list(TIP_INDICES)]
    d = tips - kp[[3, 7, 11, 15, 19]]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.asarray(model.finger_radii)[:, None]
    cfg = tracker.config.fit
    h, w = rig.left.height, rig.left.width
    masks = []
    for k in range(2):
        m = np.zeros((h, w), bool)
        # a disc of 1.5 px about the point 0.8 of the radius toward the tip's end
        for uv in rig.project(tips - d * r + 0.8 * d * r)[k]:
            cv2.circle(m.view(np.uint8), tuple(int(v) for v in np.rint(uv)), 1, 1, -1)
        masks.append(m)
    views = (_View(mask=masks[0]), _View(mask=masks[1]))
    centres = rig.project(tips - d * r)
    for k in range(2):  # the centres themselves lie off the masks
        for uv in np.rint(centres[k]).astype(int):
            assert not masks[k][uv[1] - 1 : uv[1] + 2, uv[0] - 1 : uv[0] + 2].any()
    assert cfg.support_end > 0.0
    ok, _ = tracker._fit.judge.supported(kp, views, (None, None))
    assert ok.all()
    # the centre alone: not on the masks
    ok, _ = tracker._fit.judge.supported(kp, views, (None, None), end=False)
    assert not ok.any()
    # the outline rule asks for the centre on the hand's own mask, not on a part cut
    # off by an object
    full = np.ones((h, w), bool)
    on_part = (_View(mask=np.zeros((h, w), bool), whole=full), _View(mask=full))
    assert tracker._fit.judge.supported(kp, on_part, (None, None))[0].all()
    assert not tracker._fit.judge.on_hand(kp, on_part).any()
    assert tracker._fit.judge.on_hand(kp, (_View(mask=full), _View(mask=full))).all()
    t0 = HandTracker(rig, TrackerConfig(fit=replace(cfg, support_end=0.0)))
    ok, _ = t0._fit.judge.supported(kp, views, (None, None))
    assert not ok.any()


def test_a_blind_finger_whose_predicted_tip_shows_warm_starts_from_the_prediction() -> None:
    """A finger no contour point belongs to takes the synergy of the fingers seen; where
    that tip lies on both hand masks and on a part cut off by an object (a fingertip
    beyond the object that the fit's finger misses) the next warm fit starts from the
    synergy's angles, else (off the masks, or on the palm) from the fit's."""
    from handbridge.hand import HandPose
    from handbridge.vision.estimate import HandEstimate
    from handbridge.vision.fit_driver import _synergy_angles
    from handbridge.vision.model_fit import FitResult, Silhouette
    from handbridge.vision.views import View as _View

    rig = default_rig()
    tracker = HandTracker(rig, TrackerConfig())
    drv = tracker._fit
    assert drv is not None
    model = tracker.model
    q = np.zeros(20)
    for f in (2, 3, 4):  # middle..little curled as round a cylinder; the index straight
        q[4 * f + 1 : 4 * f + 4] = (0.9, 0.9, 0.6)
    wrist = hand_pose_facing(model, 0.5)
    pose = HandPose(side=model.side, wrist_pose=wrist, angles=q)
    kp = model.forward(pose)
    fit = FitResult(pose, kp, kp[list(TIP_INDICES)], 0.1, True, 1)
    pts = kp[[0, 4, 12, 16, 20]]  # the contour: the wrist, the thumb and curled tips
    sils = tuple(Silhouette(np.zeros((4, 4)), np.zeros(2), uv, 1.0) for uv in rig.project(pts))
    _, count = drv.fitter.part_residuals(kp, sils)
    assert count[1].max() == 0  # the index blind
    est = HandEstimate(np.full((5, 3), np.nan), np.zeros(5, bool), np.zeros(5), wrist, 1.0, ())
    support = np.array([False, False, True, True, True])
    h, w = rig.left.height, rig.left.width
    none, full = np.zeros((h, w), bool), np.ones((h, w), bool)
    cases = {
        # on a part cut off by an object in the left view, on the hand in the right
        "part": (_View(mask=none, whole=full), _View(mask=full)),
        # on the hand in both views, no part (a finger curled in front of the palm)
        "palm": (_View(mask=full), _View(mask=full)),
        "off": (_View(mask=none), _View(mask=none)),
    }
    for case, masks in cases.items():
        drv.prev = pose
        out = drv._merged(est, fit, sils, support, "fill", False, None, masks)  # type: ignore[arg-type]
        # the blind index reports the synergy's tip (not seen) either way
        assert not out.seen[1] and not np.allclose(out.tips[1], kp[8])
        got = drv.prev.angles
        if case == "part":
            want = _synergy_angles(q, np.array([False, True] + [False] * 3), support, model)
            np.testing.assert_allclose(got[4:8], want[4:8])
            assert got[4] == 0.0 and np.allclose(got[5:8] / got[5], (1.0, 1.0, 2 / 3))
        else:
            np.testing.assert_array_equal(got, q)


def test_tips_fitted_into_each_other_keep_the_one_the_outline_shows() -> None:
    """Two fitted tips whose spheres touch or interpenetrate (the thumb fitted through a
    held cylinder onto the index tip beyond it) are a pair; of a pair, the finger with
    less than half the other's contour points on its distal capsule is not reported;
    tips a finger's width apart are no pair."""
    from handbridge.hand import HandPose
    from handbridge.vision.tip_verdict import _overlap_losers, _overlapping_tips

    model = HandModel.default()
    kp = model.forward(
        HandPose(side="right", wrist_pose=hand_pose_facing(model, 0.5), angles=np.zeros(20))
    )
    radii = np.asarray(model.finger_radii, dtype=np.float64)
    assert _overlapping_tips(kp, radii, 1.05) == []  # an open hand
    moved = kp.copy()
    shift = kp[8] - kp[4]  # the thumb's distal segment moved onto the index tip
    moved[3:5] += shift + np.array([0.0, 0.0, 0.004])
    assert _overlapping_tips(moved, radii, 1.05) == [(0, 1)]
    assert _overlapping_tips(moved, radii, 0.0) == []
    lose = _overlap_losers([(0, 1)], np.array([1, 8, 10, 10, 3]))
    np.testing.assert_array_equal(lose, [True, False, False, False, False])
    # both form the outline (fingertips touching in a pinch): neither
    assert not _overlap_losers([(0, 1)], np.array([6, 8, 10, 10, 3])).any()
    # only a finger fitted through an object loses: its joints off a hand mask
    from handbridge.vision.views import View as _View

    rig = default_rig()
    drv = HandTracker(rig, TrackerConfig())._fit
    assert drv is not None
    h, w = rig.left.height, rig.left.width
    full = (_View(mask=np.ones((h, w), bool)), _View(mask=np.ones((h, w), bool)))
    assert drv.judge.joints_on_masks(moved, full).all()
    holed = np.ones((h, w), bool)
    u, v = np.rint(rig.project(moved[[3]])[0][0]).astype(int)
    holed[v - 3 : v + 4, u - 3 : u + 4] = False  # an object over the thumb's ip joint
    on = drv.judge.joints_on_masks(moved, (_View(mask=holed), full[1]))
    np.testing.assert_array_equal(on, [False, True, True, True, True])


def _first_power_grasp_frame(
    hand_length: float, start_time: float, seed: int
) -> tuple[HandTracker, np.ndarray, np.ndarray, np.ndarray]:
    """Frame 0 of a right hand of ``hand_length`` [m] closing round a held cylinder,
    tracked without being told the size: the tracker, which tips are visible in both
    views and which are reported (5,), and every tip's error (5,) [m]."""
    pytest.importorskip("mujoco")
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import SyntheticConfig, SyntheticSource

    rig = default_rig()
    cfg = SyntheticConfig(
        sequence="power_grasp",
        side="right",
        hand_length=hand_length,
        with_object=True,
        start_time=start_time,
        frames=1,
        seed=seed,
    )
    tracker = HandTracker(rig, TrackerConfig(side="right", estimate_size=True))
    with SyntheticSource(cfg, rig=rig) as src:
        fr = next(iter(src))
    obs = tracker.observe(fr.without_truth())
    tips = list(TIP_INDICES)
    vis = fr.truth.visible_left[tips] & fr.truth.visible_right[tips]
    assert vis.sum() >= 3
    assert obs.has_hand
    reported = np.array([s in ("contour", "fit", "detector") for s in obs.tips_source])
    err = np.linalg.norm(obs.tips - fr.truth.keypoints_left[tips], axis=1)
    return tracker, vis, reported, err


def test_a_cold_start_around_an_object_at_the_wrong_size_is_fitted_on_its_own_frame() -> None:
    """Frame 0 of a 0.16 m hand round a held cylinder (the tracker not told its size):
    the cold fit at the default length is rejected, the size search fits the frame at
    about the true length, and the frame is fitted again from that pose at the new
    size: its visible tips are reported on frame 0 itself, from frame 0's images."""
    tracker, vis, reported, err = _first_power_grasp_frame(0.16, start_time=1.9, seed=1)
    assert (reported & vis).sum() == vis.sum()
    assert np.all(err[reported & vis] < 0.005)
    assert tracker.model.hand_length < 0.175  # rescaled toward the true length


def test_the_first_frame_of_a_large_hands_power_grasp_reports_its_visible_tips() -> None:
    """Frame 0 of a 0.21 m right hand closing round a held cylinder, the size not given
    (no detector): the cold search at the default 0.18 m screens its starts by a few
    iterations each, the size search measures from each refined start and the frame is
    fitted again at the length found: its three visible tips are reported on frame 0,
    within 5 mm (before, the cold fit stayed at 0.8 px and nothing was reported)."""
    tracker, vis, reported, err = _first_power_grasp_frame(0.21, start_time=2.2, seed=7)
    assert (reported & vis).sum() == vis.sum()
    assert np.all(err[reported] < 0.005)
    assert 0.2 < tracker.model.hand_length < 0.22  # rescaled toward the true length


def test_an_unknown_large_hand_pushing_in_clutter_is_found_within_three_frames() -> None:
    """A 0.22 m left hand pushing a box on clutter with pixel noise, the size not given:
    frame 0's cold fit at the default 0.18 m is rejected and its size search finds no
    length; the next frame's cold step must still reach the starts the first one only
    screened (counted as tried they were out of the search for ``cold_retry`` frames,
    and no tip was reported in 30 frames): tips are reported within three frames, a few
    mm off, at about the true length."""
    pytest.importorskip("mujoco")
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.effects import SensorEffects
    from handbridge.render.source import SyntheticConfig, SyntheticSource

    rig = default_rig()
    cfg = SyntheticConfig(
        sequence="pushing",
        frames=3,
        side="left",
        hand_length=0.22,
        background="clutter",
        effects=SensorEffects(noise_sigma=2.0),
        seed=512,
    )
    tracker = HandTracker(rig, TrackerConfig(side="left", estimate_size=True))
    errs = []
    with SyntheticSource(cfg, rig=rig) as src:
        for fr in src:
            obs = tracker.observe(fr.without_truth())
            if obs.has_hand and obs.tips_seen.any():
                seen = obs.tips_seen
                errs.append(np.linalg.norm(obs.tips[seen] - fr.truth.tips_left[seen], axis=1))
    assert errs, "no tip reported in three frames"
    assert np.median(np.concatenate(errs)) < 0.003
    assert 0.21 < tracker.model.hand_length < 0.23
