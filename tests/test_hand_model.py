"""HandModel: forward kinematics, frames and signs, mirror, scaling, fitting, config."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handbridge.errors import ConfigError, HandModelError
from handbridge.hand import (
    BONES,
    JOINT_NAMES,
    TIP_INDICES,
    HandModel,
    HandModelConfig,
    HandPose,
    load_hand_config,
    random_rigid_transforms,
)
from handbridge.hand.config import DEFAULT_HAND_CONFIG_FILE
from handbridge.hand.joints import JOINT_INDEX


def _with(model: HandModel, **angles: float) -> np.ndarray:
    q = np.clip(np.zeros(20), model.limits[:, 0], model.limits[:, 1])
    for name, value in angles.items():
        q[JOINT_INDEX[name]] = value
    return model.forward_hand(q)


def test_neutral_hand_frame_and_lengths() -> None:
    model = HandModel.default(hand_length=0.18)
    kp = model.forward(model.neutral_pose())
    assert kp.shape == (21, 3)
    assert np.allclose(kp[0], 0.0)
    # The middle MCP on +z and the extended middle tip one hand length from the wrist.
    assert np.allclose(kp[9, :2], 0.0, atol=1e-15)
    assert kp[12] == pytest.approx([0.0, 0.0, 0.18], abs=1e-12)
    # The index MCP spans the y-z plane with the middle (+y toward the thumb side).
    assert kp[5, 0] == pytest.approx(0.0, abs=1e-15) and kp[5, 1] > 0
    assert kp[4, 1] > kp[8, 1] > kp[12, 1] > kp[16, 1] > kp[20, 1]  # thumb ... little
    assert np.all(kp[list(TIP_INDICES), 2] > kp[[1, 5, 9, 13, 17], 2])


def test_joint_signs() -> None:
    model = HandModel.default()
    flat = _with(model)
    # Flexion curls toward the palm normal +x (as the real data in ../shared/data shows).
    assert _with(model, index_pip=1.0)[8, 0] > flat[8, 0] + 0.01
    assert _with(model, index_mcp_flex=1.0)[6, 0] > 0.02
    # Abduction is positive toward the thumb side (+y), for every finger.
    for f, tip in zip(("index", "middle", "ring", "little"), (8, 12, 16, 20), strict=True):
        assert _with(model, **{f"{f}_mcp_abd": 0.2})[tip, 1] > flat[tip, 1] + 0.005
    # Thumb: palmar abduction lifts it to the palm side, flexion brings it toward the
    # little-finger MCP (the opposite palm corner).
    assert _with(model, thumb_cmc_abd=1.0)[4, 0] > flat[4, 0] + 0.03
    little = flat[17]
    d0 = np.linalg.norm(flat[4] - little)
    assert np.linalg.norm(_with(model, thumb_cmc_flex=0.8)[4] - little) < d0 - 0.02


def test_keypoints_look_like_the_real_data(real_keypoints: np.ndarray) -> None:
    model = HandModel.default().fit(real_keypoints, "segments")
    res = model.inverse_keypoints_batch(real_keypoints)
    # Same frame and signs: the fitted palm is close to the data's own frame, and the
    # data's curled fingers come out as positive flexion.
    rot = res.palm_poses[:, :3, :3]
    angle = np.arccos(np.clip((np.trace(rot, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.median(np.rad2deg(angle)) < 5.0
    assert np.all(np.median(res.angles[:, [6, 10, 14, 18]], axis=0) > np.deg2rad(10))
    assert np.all(np.median(real_keypoints[:, list(TIP_INDICES[1:]), 0], axis=0) > 0)


def test_forward_batch_matches_forward_and_bones_keep_length(rng: np.random.Generator) -> None:
    model = HandModel.default()
    w = random_rigid_transforms(rng, 50)
    q = model.random_angles(rng, 50)
    kp = model.forward_batch(w, q)
    for i in (0, 17, 49):
        assert np.allclose(model.forward(HandPose("right", w[i], q[i])), kp[i], atol=1e-15)
    bones = np.array(BONES)
    lengths = np.linalg.norm(kp[:, bones[:, 1]] - kp[:, bones[:, 0]], axis=-1)
    assert np.allclose(lengths, model.bone_lengths, atol=1e-12)


def test_random_pose_within_ranges_and_coupled(rng: np.random.Generator) -> None:
    model = HandModel.default(coupling=0.6)
    q = model.random_angles(rng, 1000)
    assert not model.violations(q).any()
    assert np.allclose(q[:, 3::4], 0.6 * q[:, 2::4])
    assert model.limits[JOINT_INDEX["index_dip"]] == pytest.approx(
        0.6 * model.limits[JOINT_INDEX["index_pip"]]
    )
    pose = model.random_pose(rng)
    assert not model.violations(pose.angles).any()
    with pytest.raises(HandModelError, match=r"numpy\.random\.Generator"):
        model.random_pose(np.random.RandomState(0))  # type: ignore[arg-type]


def test_left_hand_is_the_mirror(rng: np.random.Generator) -> None:
    right = HandModel.default()
    left = HandModel.default(side="left")
    q = right.random_angles(rng, 20)
    kr, kl = right.forward_hand(q), left.forward_hand(q)
    assert np.array_equal(kl, kr * [-1.0, 1.0, 1.0])
    assert np.array_equal(left.base_positions, right.base_positions * [-1.0, 1.0, 1.0])
    assert right.mirror().side == "left" and right.mirror().mirror().side == "right"
    frames = left.finger_frames
    assert np.allclose(np.linalg.det(frames[:, :3, :3]), 1.0)
    with pytest.raises(HandModelError, match="'left' pose given to a 'right' hand model"):
        right.forward(HandPose("left", np.eye(4), q[0]))


def test_scaled_scales_every_length(rng: np.random.Generator) -> None:
    model = HandModel.default(hand_length=0.18)
    big = model.scaled(0.2)
    q = model.random_angles(rng, 5)
    assert np.allclose(big.forward_hand(q), model.forward_hand(q) * (0.2 / 0.18), atol=1e-15)
    assert big.finger_radii == pytest.approx(model.finger_radii * 0.2 / 0.18)
    with pytest.raises(HandModelError, match="positive length"):
        model.scaled(-1.0)


def test_fit_scale_recovers_hand_length(rng: np.random.Generator) -> None:
    truth = HandModel.default(hand_length=0.205)
    kp = truth.forward_batch(random_rigid_transforms(rng, 30), truth.random_angles(rng, 30))
    fitted = HandModel.default(hand_length=0.16).fit(kp, "scale")
    assert fitted.hand_length == pytest.approx(0.205, rel=1e-12)


def test_fit_segments_recovers_geometry(rng: np.random.Generator) -> None:
    links = HandModel.default().link_lengths * rng.uniform(0.85, 1.15, size=(5, 3))
    bases = HandModel.default().right_base_positions * rng.uniform(0.9, 1.1, size=(5, 3))
    bases[1, 0] = 0.0  # the index MCP spans the frame's y-z plane (hand frame definition)
    bases[2, :2] = 0.0  # the middle MCP on +z
    truth = HandModel.build(link_lengths=links, base_positions=bases)
    kp = truth.forward_batch(random_rigid_transforms(rng, 25), truth.random_angles(rng, 25))
    fitted = HandModel.default().fit(kp, "segments")
    assert np.allclose(fitted.link_lengths, links, atol=1e-12)
    assert np.allclose(fitted.right_base_positions, bases, atol=1e-12)
    assert fitted.hand_length == pytest.approx(truth.hand_length, abs=1e-12)


def test_fit_rejects_bad_input() -> None:
    model = HandModel.default()
    with pytest.raises(HandModelError, match="unknown fit mode 'bones'"):
        model.fit(np.zeros((21, 3)), "bones")  # type: ignore[arg-type]
    with pytest.raises(HandModelError, match="no frame with finite keypoints"):
        model.fit(np.full((3, 21, 3), np.nan))
    with pytest.raises(HandModelError, match=r"shape \(21, 3\) or \(N, 21, 3\)"):
        model.fit(np.zeros((4, 20, 3)))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"coupling": 1.5}, r"coupling of the thumb must lie in \[0, 1\]"),
        ({"joint_ranges": {"index_pip": (1.0, 0.5)}}, "index_pip must have lower < upper"),
        ({"joint_ranges": {"index_pipp": (0.0, 1.0)}}, "unknown joint.*'index_pipp'"),
        ({"joint_ranges": {"index_mcp_abd": (-1.7, 0.3)}}, r"abduction limits"),
        ({"joint_ranges": {"index_pip": (0.0, 3.0)}, "coupling": 1.0}, "stops shrinking"),
        ({"side": "both"}, "side must be one of"),
        ({"hand_length": 0.0}, r"hand_length must be a length in \[0.1, 0.3\] m"),
    ],
)
def test_bad_models_are_rejected(kwargs: dict, message: str) -> None:
    with pytest.raises(HandModelError, match=message):
        HandModel.default(**kwargs)


def test_shipped_config_builds_the_default_model() -> None:
    cfg = load_hand_config(DEFAULT_HAND_CONFIG_FILE)
    model = cfg.build()
    default = HandModel.default()
    assert model.side == default.side and model.hand_length == default.hand_length
    assert np.allclose(model.limits, default.limits, atol=1e-12)
    assert np.array_equal(model.link_lengths, default.link_lengths)
    assert np.array_equal(model.couplings, default.couplings)


def test_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown key.*'hand_size'"):
        HandModelConfig.from_dict({"hand_size": 0.2})
    with pytest.raises(ConfigError, match=r"coupled joint.*'ring_dip'"):
        HandModelConfig(joint_ranges_deg={"ring_dip": (0.0, 60.0)})
    with pytest.raises(ConfigError, match="one number or five"):
        HandModelConfig(coupling=(0.5, 0.5))
    with pytest.raises(ConfigError, match="side must be one of"):
        HandModelConfig.from_dict({"side": "up"})
    bad = tmp_path / "bad.yaml"
    bad.write_text("side: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_hand_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_hand_config(tmp_path / "missing.yaml")
    five = HandModelConfig.from_dict({"coupling": [1.0, 0.5, 0.5, 0.5, 0.5]}).build()
    assert five.couplings.tolist() == [1.0, 0.5, 0.5, 0.5, 0.5]
    assert JOINT_NAMES[3] == "thumb_ip"
