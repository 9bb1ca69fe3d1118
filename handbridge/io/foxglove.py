"""Foxglove's well-known schemas in captures: images, calibration, the hand as a 3D scene.

Foxglove (and any tool that knows its schemas) draws a channel only when its schema is
one of Foxglove's; a capture's own channels (``handbridge.*``) show as tables there. So a
capture also carries, alongside its own channels, JSON messages in the published JSON
schemas (kept verbatim in ``handbridge/io/schemas/foxglove/``, MIT licence, from
github.com/foxglove/schemas at dd8b4f3):

- ``/foxglove/{left,right}/image``, ``foxglove.CompressedImage``: the camera image
  (JPEG, or the capture's own bytes when they are PNG or JPEG);
- ``/foxglove/{left,right}/calibration``, ``foxglove.CameraCalibration``: K, D, R, P of
  that camera (from the rig);
- ``/foxglove/tf``, ``foxglove.FrameTransforms``: ``left -> right`` (the rig) and
  ``left -> hand`` (the wrist pose);
- ``/foxglove/scene``, ``foxglove.SceneUpdate``: ``human_hand`` (21 keypoints and the
  bones), ``tracked_tips`` (the tracker's tips: green seen, grey predicted) and
  ``robot_tips`` (the robot's fingertip sites at its commanded joints, mapped back into
  the hand frame by the retarget config's scaling).

Frames follow the project's: ``left`` is the left camera (OpenCV axes), the root;
``hand`` is the hand frame of `HandPose.wrist_pose`. A frame without a hand deletes the
hand entities. Nothing here is read back by handbridge: replay and export use the
capture's own channels, so old captures (without these) work as before.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import logging
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

SCHEMA_NAMES: tuple[str, ...] = (
    "CompressedImage",
    "CameraCalibration",
    "FrameTransforms",
    "SceneUpdate",
)
"""The Foxglove schemas a capture uses (files ``schemas/foxglove/<name>.json``)."""
TOPIC_TF = "/foxglove/tf"
TOPIC_SCENE = "/foxglove/scene"
FOXGLOVE_TOPICS: dict[str, str] = {
    "/foxglove/left/image": "CompressedImage",
    "/foxglove/right/image": "CompressedImage",
    "/foxglove/left/calibration": "CameraCalibration",
    "/foxglove/right/calibration": "CameraCalibration",
    TOPIC_TF: "FrameTransforms",
    TOPIC_SCENE: "SceneUpdate",
}
"""Topic -> Foxglove schema name."""

_SEEN = {"r": 0.2, "g": 0.85, "b": 0.3, "a": 1.0}
_PREDICTED = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.8}
_HAND = {"r": 0.95, "g": 0.75, "b": 0.55, "a": 1.0}
_ROBOT = {"r": 0.2, "g": 0.45, "b": 0.95, "a": 1.0}
_IDENTITY_Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


@functools.cache
def foxglove_schema(name: str) -> dict[str, Any]:
    """The published JSON schema ``foxglove.<name>`` (a package data file)."""
    if name not in SCHEMA_NAMES:
        raise KeyError(f"no Foxglove schema {name!r}; known: {', '.join(SCHEMA_NAMES)}")
    files = importlib.resources.files("handbridge.io") / "schemas" / "foxglove"
    schema: dict[str, Any] = json.loads((files / f"{name}.json").read_text())
    return schema


def _stamp(t: float) -> dict[str, int]:
    ns = round(t * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _vec(p: np.ndarray) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _quat(rotation: np.ndarray) -> dict[str, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _pose(p: np.ndarray) -> dict[str, Any]:
    return {"position": _vec(p), "orientation": dict(_IDENTITY_Q)}


def _spheres(points: np.ndarray, diameter: float, colors: list[dict[str, float]]) -> list[Any]:
    d = {"x": diameter, "y": diameter, "z": diameter}
    return [
        {"pose": _pose(p), "size": dict(d), "color": c}
        for p, c in zip(points, colors, strict=True)
        if np.isfinite(p).all()
    ]


def _entity(t: float, entity_id: str, **primitives: Any) -> dict[str, Any]:
    return {
        "timestamp": _stamp(t),
        "frame_id": "left",
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
        **primitives,
    }


def _deletion(t: float, entity_id: str) -> dict[str, Any]:
    return {"timestamp": _stamp(t), "type": 0, "id": entity_id}


def _transform(t: float, parent: str, child: str, child_to_parent: np.ndarray) -> dict[str, Any]:
    return {
        "timestamp": _stamp(t),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": _vec(child_to_parent[:3, 3]),
        "rotation": _quat(child_to_parent[:3, :3]),
    }


def calibration_record(t: float, frame_id: str, camera: Any) -> dict[str, Any]:
    """``foxglove.CameraCalibration`` of one camera (`CameraIntrinsics`) at time t [s]."""
    K = np.asarray(camera.K, dtype=float)  # (3, 3) [px]
    dist = [float(v) for v in np.asarray(camera.dist, dtype=float).ravel()]
    P = np.hstack([K, np.zeros((3, 1))])  # (3, 4): each camera in its own frame
    return {
        "timestamp": _stamp(t),
        "frame_id": frame_id,
        "width": int(camera.width),
        "height": int(camera.height),
        "distortion_model": "plumb_bob" if len(dist) <= 5 else "rational_polynomial",
        "D": dist,
        "K": [float(v) for v in K.ravel()],
        "R": [float(v) for v in np.eye(3).ravel()],
        "P": [float(v) for v in P.ravel()],
    }


def image_record(t: float, frame_id: str, data: bytes, image_format: str) -> dict[str, Any]:
    """``foxglove.CompressedImage``: encoded bytes ("jpeg" or "png") at time t [s]."""
    import base64

    return {
        "timestamp": _stamp(t),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": image_format,
    }


class FoxgloveChannels:
    """Foxglove messages for what a `CaptureWriter` writes (module docstring: which).

    Args:
        metadata: the capture's metadata (``rig``, ``loop``, ``robot``, ``side``), from
            which the calibration, the hand model and the robot are built.
        jpeg_quality: JPEG quality of the images (1..100) when the capture's own images
            are not PNG or JPEG.
    """

    def __init__(self, metadata: Mapping[str, str], jpeg_quality: int = 90):
        self.jpeg_quality = jpeg_quality
        self.rig: Any = None
        if "rig" in metadata:
            from handbridge.stereo import StereoRig

            try:
                self.rig = StereoRig.from_record(json.loads(metadata["rig"]))
            except (KeyError, TypeError, ValueError) as exc:
                log.warning("capture rig unreadable, no camera calibration channels: %s", exc)
        try:
            loop = json.loads(metadata.get("loop", "{}"))
        except ValueError:
            loop = {}
        self._hand_length = float(loop.get("hand_length", 0.18))
        self._robot_name = metadata.get("robot")
        self._model: Any = None
        self._robot: Any = None  # (RobotHand, RetargetConfig) or False when unavailable
        self._wrist: np.ndarray | None = None  # hand_to_left of the last pose (4, 4)

    # -- images, calibration, the rig's transform

    def frame(
        self, side: str, t: float, image: np.ndarray, data: bytes, image_format: str
    ) -> Iterator[tuple[str, dict[str, Any]]]:
        """(topic, record) for one camera image: the image, its calibration, the rig."""
        if image_format not in ("jpeg", "png"):
            import cv2

            ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if not ok:  # pragma: no cover (OpenCV encodes any uint8 BGR image)
                return
            data, image_format = bytes(encoded.tobytes()), "jpeg"
        yield f"/foxglove/{side}/image", image_record(t, side, data, image_format)
        if self.rig is not None:
            camera = self.rig.left if side == "left" else self.rig.right
            yield f"/foxglove/{side}/calibration", calibration_record(t, side, camera)
            if side == "left":
                right_to_left = np.eye(4)
                R, T = np.asarray(self.rig.R), np.asarray(self.rig.T).ravel()
                right_to_left[:3, :3] = R.T  # X_left = R^T (X_right - T)
                right_to_left[:3, 3] = -R.T @ T
                yield TOPIC_TF, {"transforms": [_transform(t, "left", "right", right_to_left)]}

    # -- the hand, the tracker's tips, the robot's tips

    def value(self, topic: str, value: Any, t: float) -> Iterator[tuple[str, dict[str, Any]]]:
        """(topic, record) for a value written on one of the capture's value topics."""
        if topic == "/hand/observation":
            yield from self._observation(value, t)
        elif topic == "/hand/pose":
            yield from self._hand(value, t)
        elif topic == "/robot/command":
            yield from self._robot_tips(value, t)

    def _observation(self, obs: Any, t: float) -> Iterator[tuple[str, dict[str, Any]]]:
        if not obs.has_hand:
            self._wrist = None
            deletions = [_deletion(t, i) for i in ("human_hand", "tracked_tips", "robot_tips")]
            yield TOPIC_SCENE, {"deletions": deletions, "entities": []}
            return
        colors = [_SEEN if s else _PREDICTED for s in np.asarray(obs.tips_seen)]
        spheres = _spheres(np.asarray(obs.tips), 0.012, colors)
        yield (
            TOPIC_SCENE,
            {"deletions": [], "entities": [_entity(t, "tracked_tips", spheres=spheres)]},
        )

    def _hand(self, pose: Any, t: float) -> Iterator[tuple[str, dict[str, Any]]]:
        from handbridge.hand import BONES, HandModel

        wrist = np.asarray(pose.wrist_pose, dtype=float)  # hand_to_left (4, 4)
        if not np.isfinite(wrist).all():
            return
        if self._model is None or self._model.side != pose.side:
            self._model = HandModel.default(side=pose.side, hand_length=self._hand_length)
        keypoints = np.asarray(self._model.forward(pose), dtype=float)  # (21, 3) left frame
        self._wrist = wrist
        lines = [
            {
                "type": 2,  # LINE_LIST
                "pose": _pose(np.zeros(3)),
                "thickness": 0.004,
                "scale_invariant": False,
                "points": [_vec(keypoints[i]) for bone in BONES for i in bone],
                "color": _HAND,
                "colors": [],
                "indices": [],
            }
        ]
        spheres = _spheres(keypoints, 0.008, [_HAND] * len(keypoints))
        yield TOPIC_TF, {"transforms": [_transform(t, "left", "hand", wrist)]}
        yield (
            TOPIC_SCENE,
            {
                "deletions": [],
                "entities": [_entity(t, "human_hand", spheres=spheres, lines=lines)],
            },
        )

    def _robot_model(self) -> Any:
        if self._robot is None:
            self._robot = False
            try:
                from handbridge.errors import HandbridgeError
                from handbridge.retarget.config import load_config
                from handbridge.retarget.registry import shipped_configs

                configs = shipped_configs()
                if self._robot_name not in configs:
                    raise KeyError(f"robot {self._robot_name!r} has no shipped config")
                config = load_config(configs[str(self._robot_name)])
                if not config.fingertips or not config.palm_body:
                    raise KeyError(f"robot {self._robot_name!r} has no fingertip sites")
                self._robot = (config.build_robot(), config)
            except (ImportError, KeyError, HandbridgeError) as exc:
                log.info("no robot fingertips in the Foxglove scene: %s", exc)
        return self._robot

    def _robot_tips(self, command: Any, t: float) -> Iterator[tuple[str, dict[str, Any]]]:
        if self._wrist is None or self._robot_name is None:
            return
        model = self._robot_model()
        if not model:
            return
        robot, config = model
        q = np.asarray(command.q, dtype=float)
        palm = robot.site_positions(q, config.tip_sites, frame_body=config.palm_body)  # (k, 3)
        in_hand = config.scaling.invert(palm)  # (k, 3) hand frame [m]
        wrist = self._wrist
        in_left = in_hand @ wrist[:3, :3].T + wrist[:3, 3]
        spheres = _spheres(in_left, 0.014, [_ROBOT] * len(in_left))
        yield (
            TOPIC_SCENE,
            {"deletions": [], "entities": [_entity(t, "robot_tips", spheres=spheres)]},
        )


__all__ = [
    "FOXGLOVE_TOPICS",
    "SCHEMA_NAMES",
    "TOPIC_SCENE",
    "TOPIC_TF",
    "FoxgloveChannels",
    "calibration_record",
    "foxglove_schema",
    "image_record",
]
