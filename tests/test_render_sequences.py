"""Scripted sequences: every action and variant, smoothness, limits, objects in the hand."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import HandModel
from handbridge.render import OBJECT_FOR, SEQUENCES, make_motion
from handbridge.render.scene import DEFAULT_LEFT_TO_WORLD
from handbridge.render.sequences import DEPTH_RANGE, pinch_ball, power_cylinder

VARIANTS = [(name, False) for name in SEQUENCES] + [(name, True) for name in OBJECT_FOR]


@pytest.mark.parametrize(("name", "with_object"), VARIANTS)
@pytest.mark.parametrize(("side", "length"), [("right", 0.21), ("left", 0.15)])
def test_every_sequence_is_smooth_in_range_and_in_front(
    name: str, with_object: bool, side: str, length: float
) -> None:
    model = HandModel.default(side=side, hand_length=length)
    motion = make_motion(name, model, with_object, rng=np.random.default_rng(5), duration=8.0)
    t = np.arange(0.0, 8.0, 1.0 / 60.0)
    s = motion.sample(t)
    assert s.wrist_poses.shape == (len(t), 4, 4) and s.angles.shape == (len(t), 20)
    assert not model.violations(s.angles, tol=1e-9).any()
    kp = motion.keypoints(s)
    w2l = np.linalg.inv(DEFAULT_LEFT_TO_WORLD)
    depth = (kp @ w2l[:3, :3].T + w2l[:3, 3])[..., 2]
    assert depth.min() >= DEPTH_RANGE[0] and depth.max() <= DEPTH_RANGE[1], (
        depth.min(),
        depth.max(),
    )
    # Smooth: at 60 Hz no keypoint jumps more than 2.5 cm and no joint more than 0.1 rad.
    assert np.linalg.norm(np.diff(kp, axis=0), axis=-1).max() < 0.025
    assert np.abs(np.diff(s.angles, axis=0)).max() < 0.1
    assert (s.object_poses is not None) == with_object
    if with_object:
        assert motion.scene_object is not None
        assert motion.scene_object.kind == OBJECT_FOR[name]


def test_random_is_seeded() -> None:
    model = HandModel.default()
    t = np.linspace(0, 5, 40)
    a = make_motion("random", model, rng=np.random.default_rng(1), duration=5).sample(t)
    b = make_motion("random", model, rng=np.random.default_rng(1), duration=5).sample(t)
    c = make_motion("random", model, rng=np.random.default_rng(2), duration=5).sample(t)
    assert np.array_equal(a.angles, b.angles) and np.array_equal(a.wrist_poses, b.wrist_poses)
    assert not np.allclose(a.angles, c.angles)


def test_fps_samples_the_same_motion() -> None:
    model = HandModel.default()
    m = make_motion("waving", model)
    np.testing.assert_array_equal(m.sample([0.4]).angles[0], m.sample([0.0, 0.2, 0.4]).angles[2])


@pytest.mark.parametrize("side", ["right", "left"])
def test_objects_touch_the_grasping_fingers(side: str) -> None:
    model = HandModel.default(side=side)
    from handbridge.render.sequences import Postures

    post = Postures(model)
    q = post.pinch(gap=0.03)
    centre, radius = pinch_ball(model, q)
    kp = model.forward_hand(q)
    r = model.finger_radii
    for tip, rad in ((4, r[0]), (8, r[1])):
        d = kp[tip] - kp[tip - 1]
        c = kp[tip] - rad * d / np.linalg.norm(d)
        assert abs(np.linalg.norm(c - centre) - (radius + rad)) < 2e-3
    assert 0.008 < radius < 0.025
    q = post.cup
    axis, radius = power_cylinder(model, q, model.palm_half_thickness)
    assert 0.015 < radius < 0.05
    assert np.sign(axis[0]) == (1 if side == "right" else -1)  # on the palm side


def test_bad_sequence_requests() -> None:
    model = HandModel.default()
    with pytest.raises(ConfigError, match=r"unknown sequence 'juggling'.*'waving'"):
        make_motion("juggling", model)
    with pytest.raises(ConfigError, match=r"no object variant.*'pinch_grasp'"):
        make_motion("waving", model, with_object=True)
