"""Two hands rendered in one scene: exact ground truth per hand, the other hand as an
occluder, disjoint masks, the same motion with one hand, the two-hand file layout."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from handbridge.errors import ConfigError, RecordingError
from handbridge.hand import TIP_INDICES, HandModel
from handbridge.render import (
    BIMANUAL_OBJECT,
    BIMANUAL_SEQUENCES,
    HAND_SIDES,
    BimanualConfig,
    BimanualSource,
    BimanualTruth,
    GroundTruth,
    make_bimanual_motion,
)
from handbridge.render.bimanual_sequences import BIMANUAL_PERIOD
from handbridge.render.frames import tip_probes
from handbridge.render.truth import (
    HANDS_NPZ_KEYS,
    GroundTruthWriter,
    groundtruth_hand,
    hand_count,
    load_groundtruth,
    stack_truth,
    visibility,
)
from handbridge.stereo import StereoFrame, default_rig


def _truths(**kw) -> tuple[BimanualSource, list[BimanualTruth]]:
    source = BimanualSource(BimanualConfig(**kw))
    with source:
        out = []
        for frame in source:
            assert isinstance(frame.truth, BimanualTruth)
            out.append(frame.truth)
    return source, out


@pytest.mark.parametrize("sequence", BIMANUAL_SEQUENCES)
def test_truth_is_each_hands_fk_and_the_rigs_projection(sequence: str) -> None:
    source, truths = _truths(sequence=sequence, frames=3, fps=1.3, seed=1,
                             hand_lengths=(0.16, 0.2), masks=False)  # fmt: skip
    rig = source.rig
    for t in truths:
        assert t.hand_sides == HAND_SIDES == ("left", "right")
        for k, h in enumerate(t.hands):
            model = source.hand_models[k]
            assert h.pose.side == HAND_SIDES[k] == model.side
            assert model.hand_length == (0.16, 0.2)[k]
            np.testing.assert_allclose(h.keypoints_world, model.forward(h.pose), atol=1e-12)
            w2l = h.world_to_left
            np.testing.assert_allclose(
                h.keypoints_left, h.keypoints_world @ w2l[:3, :3].T + w2l[:3, 3], atol=1e-12
            )
            np.testing.assert_allclose(h.uv_left, rig.left.project(h.keypoints_left), atol=1e-9)
            np.testing.assert_allclose(h.uv_right, rig.right.project(h.keypoints_right),
                                       atol=1e-9)  # fmt: skip
            assert (h.object_pose is not None) == (sequence in BIMANUAL_OBJECT)
        assert t.tips_left.shape == (2, 5, 3)
        np.testing.assert_array_equal(t.tips_left[1], t.hands[1].tips_left)
    # The two hands are different hands, not one drawn twice.
    assert not np.allclose(truths[0].hands[0].keypoints_left, truths[0].hands[1].keypoints_left)


@pytest.mark.parametrize("sequence", BIMANUAL_SEQUENCES)
def test_both_hands_stay_in_view_and_seeds_differ(sequence: str) -> None:
    rig = default_rig()
    models = (HandModel.default("left", 0.16), HandModel.default("right", 0.2))
    times = np.arange(0.0, BIMANUAL_PERIOD[sequence], 0.1)
    kps = []
    for seed in range(3):
        motion = make_bimanual_motion(sequence, models, np.random.default_rng(seed),
                                      right_camera_centre=rig.right_center)  # fmt: skip
        kp = motion.keypoints(motion.sample(times))  # (N, 2, 21, 3) world
        w2l = np.linalg.inv(motion.left_to_world)
        kp_left = kp @ w2l[:3, :3].T + w2l[:3, 3]
        assert kp_left[..., 2].min() > 0.35 and kp_left[..., 2].max() < 0.72
        for intr, pts in ((rig.left, kp_left), (rig.right, kp_left @ rig.R.T + rig.T)):
            uv = intr.project(pts.reshape(-1, 3))
            assert np.all(intr.in_image(uv)), f"{sequence} seed {seed} leaves the image"
        kps.append(kp_left)
    for a in range(3):
        for b in range(a + 1, 3):
            assert np.abs(kps[a] - kps[b]).max() > 0.02, (sequence, a, b)


def test_hands_never_interpenetrate_and_touching_touches() -> None:
    for sequence in BIMANUAL_SEQUENCES:
        source = BimanualSource(BimanualConfig(sequence=sequence, seed=2, hand_lengths=(0.16, 0.2)))
        times = np.arange(0.0, BIMANUAL_PERIOD[sequence], 0.25)
        gaps = np.array([source.clearance(float(t)) for t in times])
        assert gaps.min() > -0.0005, f"{sequence}: hands interpenetrate by {-gaps.min():.4f} m"
        if sequence == "handover":
            bar = np.array([list(source.object_clearance(float(t)).values()) for t in times])
            assert bar.min() > -0.001, f"a hand goes {-bar.min():.4f} m into the bar"
            assert np.mean(np.abs(bar) < 0.001) > 0.3  # held: touching it
        if sequence == "touching":
            touching = np.abs(gaps) < 0.0005
            assert 0.15 < touching.mean() < 0.9, touching.mean()
            assert gaps.max() > 0.03  # and they part again


def _overlap_frames() -> tuple[list[StereoFrame], dict[int, list[StereoFrame]]]:
    kw = {"sequence": "crossing", "frames": 8, "fps": 2.0, "seed": 0, "background": "clutter"}
    with BimanualSource(BimanualConfig(**kw)) as source:
        both = list(source)
    alone = {}
    for k, side in enumerate(HAND_SIDES):
        with BimanualSource(BimanualConfig(only_hand=side, **kw)) as source:
            alone[k] = list(source)
    return both, alone


def test_the_other_hand_occludes_and_masks_are_disjoint() -> None:
    frames, alone_frames = _overlap_frames()
    alone = {k: [f.truth for f in v] for k, v in alone_frames.items()}
    overlapping = hidden = 0
    for i, frame in enumerate(frames):
        t = frame.truth
        assert isinstance(t, BimanualTruth)
        # Everything but the hands is the same picture with one hand or two.
        anywhere = t.hands[0].mask_left | t.hands[1].mask_left
        for k in range(2):
            anywhere |= alone[k][i].mask_left
        same = np.all(frame.left == alone_frames[0][i].left, axis=2)
        assert np.all(same | anywhere)
        assert np.mean(same[~anywhere]) == 1.0
        z = [float(h.keypoints_left[:, 2].mean()) for h in t.hands]
        front, back = (0, 1) if z[0] < z[1] else (1, 0)
        for cam in ("left", "right"):
            m2 = [getattr(h, f"mask_{cam}") for h in t.hands]
            m1 = [getattr(alone[k][i], f"mask_{cam}") for k in range(2)]
            assert not np.any(m2[0] & m2[1]), "a pixel belongs to one hand"
            covered = m1[front] & m1[back]
            overlapping += int(covered.sum() > 200)
            # Where the front hand is, the back hand is not seen; elsewhere it is as alone.
            assert np.array_equal(m2[front], m1[front])
            assert np.array_equal(m2[back], m1[back] & ~m1[front])
            uv = getattr(t.hands[back], f"uv_{cam}")
            vis2 = getattr(t.hands[back], f"visible_{cam}")
            vis1 = getattr(alone[back][i], f"visible_{cam}")
            px = np.rint(uv).astype(int)
            behind = m1[front][px[:, 1], px[:, 0]]
            assert not np.any(vis2 & behind), "a keypoint behind the other hand is not visible"
            hidden += int(np.sum(vis1 & behind))
            # Away from the front hand's silhouette, visibility is the same as alone.
            np.testing.assert_array_equal(vis2[~behind], vis1[~behind])
            # What only the other hand hides is flagged as hidden by it, and nothing else.
            by_other = getattr(t, f"hidden_by_other_{cam}")
            assert not by_other[front].any()
            np.testing.assert_array_equal(by_other[back], vis1 & ~vis2)
    assert overlapping >= 3, "the hands must overlap in some views"
    assert hidden >= 10, "keypoints seen alone must be hidden by the other hand"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crossing_hides_the_back_hand_and_occlusion_hides_part_of_it(seed: int) -> None:
    most = {}
    for sequence in ("crossing", "occlusion"):
        period = BIMANUAL_PERIOD[sequence]
        kw = {"sequence": sequence, "frames": 12, "fps": 12 / period, "seed": seed}
        _, truths = _truths(masks=False, **kw)
        by_other = np.array([t.hidden_by_other_left.sum(axis=1) for t in truths])  # (T, 2)
        z = np.array([[h.keypoints_left[:, 2].mean() for h in t.hands] for t in truths])
        back = int(np.argmax(z.mean(axis=0)))
        assert not by_other[:, 1 - back].any(), "the front hand is never hidden by the back one"
        most[sequence] = int(by_other[:, back].max())
        assert by_other[:, back].min() == 0  # and in some frames not at all
    assert most["crossing"] >= 10, most  # passing in front: half the back hand or more hidden
    assert 3 <= most["occlusion"] <= 18, most  # sweeping over part of it


def test_ray_visibility_agrees_with_the_rendered_labels_of_both_hands() -> None:
    agree, seen = [], []
    for sequence in ("crossing", "occlusion"):
        with BimanualSource(BimanualConfig(sequence=sequence, frames=6, fps=1.7, seed=3)) as src:
            for index in range(6):
                t = src.render_frame(index).truth
                assert isinstance(t, BimanualTruth)
                for cam, intr in ((0, src.rig.left), (1, src.rig.right)):
                    shot = src.renderer.truth(cam)
                    for k, h in enumerate(t.hands):
                        kp = h.keypoints_left if cam == 0 else h.keypoints_right
                        probe = tip_probes(kp, src._tables[k].slack)
                        image_vis = visibility(
                            intr.project(probe), probe[:, 2], shot.labels, shot.depth, (0, 0),
                            src._tables[k].incident, src._tables[k].slack,
                            (intr.width, intr.height),
                        )  # fmt: skip
                        vis = h.visible_left if cam == 0 else h.visible_right
                        agree.append(image_vis == vis)
                        seen.append(vis)
    assert np.mean(agree) > 0.97
    assert 0.2 < np.mean(seen) < 0.95  # the hands hide part of each other


def test_effects_apply_to_two_hands() -> None:
    from handbridge.render.effects import SensorEffects

    fx = SensorEffects(noise_sigma=2.0, motion_blur_samples=3, time_offset=0.01, drop_rate=0.3)
    with BimanualSource(BimanualConfig(sequence="crossing", frames=6, effects=fx, seed=1)) as src:
        frames = list(src)
        motion = src.motion
    assert 0 < len(frames) < 6 and len(frames) == len(src)
    for f in frames:
        t = f.truth
        assert isinstance(t, BimanualTruth)
        assert t.t_right == pytest.approx(t.t_left + 0.01)
        at_right = motion.keypoints(motion.sample([t.t_right]))[0]
        w2r = src.world_to_right
        for k in range(2):
            want = at_right[k] @ w2r[:3, :3].T + w2r[:3, 3]
            np.testing.assert_allclose(t.hands[k].keypoints_right, want, atol=1e-12)
            assert t.hands[k].mask_left is not None and t.hands[k].mask_left.any()


def test_only_hand_is_the_same_motion_with_one_hand() -> None:
    kw = {"sequence": "handover", "frames": 4, "fps": 1.5, "seed": 4, "background": "clutter"}
    _, both = _truths(**kw)
    for k, side in enumerate(HAND_SIDES):
        with BimanualSource(BimanualConfig(only_hand=side, **kw)) as source:
            frames = list(source)
        assert len(source.scene.layout.hand_mocaps) == 1
        for f, t in zip(frames, both, strict=True):
            assert isinstance(f.truth, GroundTruth)
            assert f.truth.pose.side == side
            np.testing.assert_array_equal(f.truth.keypoints_left, t.hands[k].keypoints_left)
            np.testing.assert_array_equal(f.truth.pose.angles, t.hands[k].pose.angles)
            np.testing.assert_array_equal(f.truth.object_pose, t.hands[k].object_pose)


def test_groundtruth_file_of_two_hands(tmp_path: Path) -> None:
    _, truths = _truths(sequence="occlusion", frames=3, fps=2.0)
    writer = GroundTruthWriter(tmp_path)
    for t in truths:
        writer.add(t.hands, t.extras())
    path = writer.write(tmp_path / "groundtruth.npz")
    data = load_groundtruth(path)
    assert hand_count(data) == 2 and list(data["hand_sides"]) == ["left", "right"]
    assert set(HANDS_NPZ_KEYS) == set(data)
    assert data["keypoints_left"].shape == (3, 2, 21, 3)
    assert data["tips_left"].shape == (3, 2, 5, 3)
    assert data["visible_left"].shape == (3, 2, 21)
    assert data["joint_angles"].shape == (3, 2, 20)
    assert data["mask_left"].shape == (3, 2, 480, 640)
    assert data["world_to_left"].shape == (4, 4) and data["object_pose"].shape == (3, 4, 4)
    assert data["hidden_by_other_right"].shape == (3, 2, 21)
    assert data["hidden_by_other_left"].any()  # the occlusion sequence: one hand hides some
    for i, t in enumerate(truths):
        for k in range(2):
            np.testing.assert_array_equal(data["mask_right"][i, k], t.hands[k].mask_right)
    np.testing.assert_array_equal(
        data["tips_left"][:, 1], data["keypoints_left"][:, 1, TIP_INDICES]
    )
    one = groundtruth_hand(data, 1)
    reference = stack_truth([dataclasses.replace(t.hands[1]) for t in truths])
    assert set(one) == set(reference)
    for key, value in reference.items():
        np.testing.assert_array_equal(one[key], value, err_msg=key)
    with pytest.raises(RecordingError, match=r"valid: 0\.\.1"):
        groundtruth_hand(data, 2)
    bad = dict(data)
    bad["hand_sides"] = np.array(["left", "right", "left"])
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(RecordingError, match="hand axis"):
        load_groundtruth(tmp_path / "bad.npz")
    with pytest.raises(RecordingError, match="has 1 hands"):
        writer = GroundTruthWriter(tmp_path)
        writer.add(truths[0].hands)
        writer.add(truths[1].hands[0])


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"sequence": "waving"}, r"unknown bimanual sequence 'waving' \(a one-hand sequence"),
        ({"sequence": "juggling"}, r"valid: .*handover"),
        ({"hand_lengths": (0.18,)}, r"2 lengths"),
        ({"hand_lengths": (0.18, 0.4)}, r"right hand length must be in"),
        ({"only_hand": "both"}, r"only_hand must be None or one of .*left"),
        ({"frames": 0}, r"frames must be in"),
        ({"background": "beach"}, r"unknown background 'beach'; valid"),
    ],
)
def test_bad_config_names_the_value_and_the_choices(fields: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        BimanualConfig(**fields)


def test_two_hands_of_one_side_on_request() -> None:
    """For testing a tracker with two right hands: slot k moves as hand k, truth says so."""
    kw = {"sequence": "crossing", "frames": 2, "fps": 2.0, "seed": 1, "masks": False}
    _, normal = _truths(**kw)
    source, same = _truths(sides=("right", "right"), **kw)
    assert source.hand_sides == ("right", "right")
    for a, b in zip(normal, same, strict=True):
        assert b.hand_sides == ("right", "right") and b.hands[0].pose.side == "right"
        fk = source.hand_models[0].forward(b.hands[0].pose)
        np.testing.assert_allclose(b.hands[0].keypoints_world, fk, atol=1e-12)
        # Same place (the palm centre's slot), other side: not the same keypoints.
        np.testing.assert_array_equal(b.hands[1].keypoints_left, a.hands[1].keypoints_left)
        assert not np.allclose(b.hands[0].keypoints_left, a.hands[0].keypoints_left)
    with pytest.raises(ConfigError, match=r"sides must be 2 sides, each one of"):
        BimanualConfig(sides=("right", "middle"))  # type: ignore[arg-type]


def test_motion_needs_a_left_and_a_right_hand() -> None:
    models = (HandModel.default("right"), HandModel.default("right"))
    with pytest.raises(ConfigError, match=r"sides \('left', 'right'\).*got \('right', 'right'\)"):
        make_bimanual_motion("crossing", models)
    with pytest.raises(ConfigError, match="unknown bimanual sequence"):
        make_bimanual_motion("waving", (HandModel.default("left"), HandModel.default("right")))
