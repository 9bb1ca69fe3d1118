"""HandPose: validation, named access and lossless records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handbridge.errors import HandModelError
from handbridge.hand import JOINT_NAMES, HandModel, HandPose


def _pose(rng: np.random.Generator) -> HandPose:
    model = HandModel.default()
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    w = np.eye(4)
    w[:3, :3], w[:3, 3] = q, rng.normal(size=3)
    return HandPose("right", w, model.random_angles(rng, 1)[0], rng.uniform(0, 1e-3, 5),
                    np.array([True, False, False, True, False]))  # fmt: skip


def test_record_round_trip_is_bit_exact(rng: np.random.Generator) -> None:
    pose = _pose(rng)
    back = HandPose.from_record(json.loads(json.dumps(pose.to_record())))
    assert back.side == pose.side
    for name in ("wrist_pose", "angles", "residuals", "clamped"):
        a, b = getattr(pose, name), getattr(back, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_named_access(rng: np.random.Generator) -> None:
    pose = _pose(rng)
    d = pose.as_dict()
    assert tuple(d) == JOINT_NAMES
    assert pose.angle("ring_pip") == d["ring_pip"] == pose.angles[14]
    assert np.array_equal(pose.finger_angles("index"), pose.angles[4:8])
    with pytest.raises(HandModelError, match=r"unknown joint 'ring_mcp'.*'index_dip'"):
        pose.angle("ring_mcp")
    with pytest.raises(HandModelError, match="unknown finger 'pinky'"):
        pose.finger_angles("pinky")


def test_arrays_are_read_only_copies(rng: np.random.Generator) -> None:
    angles = np.zeros(20)
    pose = HandPose("left", np.eye(4), angles)
    angles[0] = 1.0
    assert pose.angles[0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        pose.angles[0] = 2.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"side": "middle"}, "side must be one of 'left', 'right'"),
        ({"angles": np.zeros(19)}, r"angles must have shape \(20,\)"),
        ({"angles": np.full(20, np.nan)}, "not finite for joints"),
        ({"wrist_pose": np.eye(3)}, r"must be a \(4, 4\) matrix"),
        ({"wrist_pose": np.diag([1.0, 1.0, -1.0, 1.0])}, "not a proper rotation"),
        ({"wrist_pose": 2 * np.eye(4)}, "last row"),
        ({"residuals": np.zeros(4)}, r"residuals must have shape \(5,\)"),
    ],
)
def test_bad_values_are_rejected(kwargs: dict, message: str) -> None:
    args = {"side": "right", "wrist_pose": np.eye(4), "angles": np.zeros(20)} | kwargs
    with pytest.raises(HandModelError, match=message):
        HandPose(**args)


def test_bad_record_is_rejected() -> None:
    with pytest.raises(HandModelError, match="not a HandPose record"):
        HandPose.from_record({"type": "RobotCommand"})
    rec = HandPose("right", np.eye(4), np.zeros(20)).to_record()
    del rec["angles"]
    with pytest.raises(HandModelError, match="lacks the key 'angles'"):
        HandPose.from_record(rec)
