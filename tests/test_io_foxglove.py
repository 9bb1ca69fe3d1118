"""Foxglove channels in captures: read back with the `mcap` library and every message
validated against the published schema JSON kept in the repo (with `jsonschema`)."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.hand import TIP_INDICES, HandModel
from handbridge.io.capture import (
    TOPIC_COMMAND,
    TOPIC_OBSERVATION,
    TOPIC_POSE,
    CaptureConfig,
    CaptureReader,
    CaptureWriter,
)
from handbridge.io.export import demo_from_capture
from handbridge.io.foxglove import FOXGLOVE_TOPICS, SCHEMA_NAMES, foxglove_schema
from handbridge.retarget.command import RobotCommand
from handbridge.stereo import default_rig
from handbridge.stereo.frame import StereoFrame
from handbridge.vision.observation import HandObservation

jsonschema = pytest.importorskip("jsonschema", reason="optional resource: jsonschema ([test])")

SCHEMA_DIR = Path(__file__).resolve().parents[1] / "handbridge" / "io" / "schemas" / "foxglove"


def _capture(path: Path, robot: str, joints: tuple[str, ...], n: int = 4, **config: object) -> None:
    rig = default_rig()
    rng = np.random.default_rng(3)
    model = HandModel.default()
    meta = {"side": "right", "robot": robot, "rig": rig.to_record(), "loop": {"hand_length": 0.18}}
    with CaptureWriter(path, meta, CaptureConfig(**config)) as w:  # type: ignore[arg-type]
        for i in range(n):
            t = 0.1 + i / 15
            img = np.full((rig.left.height, rig.left.width, 3), 30 + 40 * i, np.uint8)
            w.write_frame(StereoFrame(img, img, t, t + 0.001, i))
            if i == 2:  # the hand is lost in this frame
                w.write_value(TOPIC_OBSERVATION, HandObservation.no_hand(i, t), t, i)
                continue
            pose = model.random_pose(rng)
            tips = model.forward(pose)[list(TIP_INDICES)]
            seen = np.array([True, True, False, True, True])
            obs = HandObservation(i, t, True, 0, "right", tips, seen, np.ones(5), pose.wrist_pose)
            w.write_value(TOPIC_OBSERVATION, obs, t, i)
            w.write_value(TOPIC_POSE, pose, t, i)
            q = np.zeros(len(joints))
            c = RobotCommand(robot, joints, q, np.zeros(4), 0.01, True, index=i)
            w.write_value(TOPIC_COMMAND, c, t, i)


def _foxglove_messages(path: Path) -> dict[str, list[tuple[dict, dict]]]:
    """topic -> [(schema stored in the file, decoded message)] for foxglove.* channels."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[dict, dict]]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema is None or not schema.name.startswith("foxglove."):
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            decoded = json.loads(message.data)
            out.setdefault(channel.topic, []).append((json.loads(schema.data), decoded))
    return out


def test_schema_files_are_the_published_ones() -> None:
    for name in SCHEMA_NAMES:
        schema = json.loads((SCHEMA_DIR / f"{name}.json").read_text())
        assert schema["title"] == f"foxglove.{name}"
        jsonschema.validators.validator_for(schema).check_schema(schema)
        assert foxglove_schema(name) == schema


def test_every_foxglove_message_validates_against_its_schema(tmp_path: Path) -> None:
    require_menagerie()
    from handbridge.retarget.registry import config_for

    config = config_for("allegro", "right")
    joints = tuple(config.build_robot().joint_names)
    path = tmp_path / "c.mcap"
    _capture(path, config.name, joints)
    messages = _foxglove_messages(path)
    assert set(messages) == set(FOXGLOVE_TOPICS)
    for topic, items in messages.items():
        repo_schema = foxglove_schema(FOXGLOVE_TOPICS[topic])
        validator = jsonschema.validators.validator_for(repo_schema)(repo_schema)
        for stored, message in items:
            assert stored == repo_schema, f"{topic}: the file carries the published schema"
            errors = [e.message for e in validator.iter_errors(message)]
            assert not errors, f"{topic}: {errors[:3]}"
    rig = default_rig()
    images = messages["/foxglove/left/image"]
    assert len(images) == 4 and images[0][1]["format"] == "jpeg"
    first = cv2.imdecode(np.frombuffer(base64.b64decode(images[1][1]["data"]), np.uint8), 1)
    assert first.shape == (rig.left.height, rig.left.width, 3) and abs(first.mean() - 70) < 2
    assert images[0][1]["timestamp"] == {"sec": 0, "nsec": 100_000_000}
    calib = messages["/foxglove/right/calibration"][0][1]
    assert np.allclose(np.reshape(calib["K"], (3, 3)), rig.right.K)
    assert (calib["width"], calib["height"]) == (rig.right.width, rig.right.height)
    tf = [m["transforms"][0] for _, m in messages["/foxglove/tf"]]
    right = next(t for t in tf if t["child_frame_id"] == "right")
    want = -rig.R.T @ rig.T.ravel()  # the right camera's centre in the left frame
    got = [right["translation"][a] for a in "xyz"]
    assert np.allclose(got, want)
    assert sum(t["child_frame_id"] == "hand" for t in tf) == 3
    entities: dict[str, list[dict]] = {}
    deletions = []
    for _, m in messages["/foxglove/scene"]:
        deletions += [d["id"] for d in m["deletions"]]
        for e in m["entities"]:
            entities.setdefault(e["id"], []).append(e)
    assert len(entities["human_hand"]) == 3 and len(entities["human_hand"][0]["spheres"]) == 21
    assert len(entities["human_hand"][0]["lines"][0]["points"]) == 40  # 20 bones
    tips = entities["tracked_tips"][0]["spheres"]
    assert [s["color"]["g"] > 0.8 for s in tips] == [True, True, False, True, True]
    robot = entities["robot_tips"]
    assert len(robot) == 3 and len(robot[0]["spheres"]) == len(config.tip_sites)
    assert set(deletions) == {"human_hand", "tracked_tips", "robot_tips"}


def test_the_validator_sees_a_broken_message() -> None:
    schema = foxglove_schema("CameraCalibration")
    validator = jsonschema.validators.validator_for(schema)(schema)
    bad = {"timestamp": {"sec": 0, "nsec": 2_000_000_000}, "K": [1.0] * 8, "width": -1}
    assert len(list(validator.iter_errors(bad))) == 3


def test_old_and_new_captures_read_and_export_alike(tmp_path: Path) -> None:
    joints = ("a", "b")
    _capture(tmp_path / "new.mcap", "fake_robot", joints)
    _capture(tmp_path / "old.mcap", "fake_robot", joints, foxglove=False)
    assert not _foxglove_messages(tmp_path / "old.mcap")
    new, old = CaptureReader(tmp_path / "new.mcap"), CaptureReader(tmp_path / "old.mcap")
    assert new.summary.invalid == 0 and new.summary.image_pairs == old.summary.image_pairs == 4
    for a, b in zip(new.frames(), old.frames(), strict=True):
        assert np.array_equal(a.left, b.left) and a.index == b.index
    d_new, d_old = (
        demo_from_capture(tmp_path / "new.mcap"),
        demo_from_capture(tmp_path / "old.mcap"),
    )
    assert np.array_equal(d_new.actions, d_old.actions)
    for key, value in d_old.obs.items():
        assert np.array_equal(d_new.obs[key], value, equal_nan=True)
