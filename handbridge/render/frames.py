"""What `SyntheticSource` and `BimanualSource` share: the frame timing, the renderer's
lifecycle, iteration, and the per-frame pieces that do not depend on the number of hands
(the scene's set-up, posing, exposure, hand rectangles, visibility rays, one hand's
`GroundTruth`, the metadata).

Units: metres, radians, seconds, pixels.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, Final, TypeVar

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import ConfigError, RenderError, choices
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.render.effects import EffectsState, SensorEffects, average_images
from handbridge.render.hand_mjcf import HandGeometry, parse_skin_tone
from handbridge.render.scene import (
    BACKGROUNDS,
    HAND_GROUP,
    OBJECT_GROUP,
    Hands,
    Scene,
    SceneConfig,
)
from handbridge.render.truth import VISIBILITY_TOLERANCE, GroundTruth
from handbridge.stereo import StereoFrame, StereoRig

if TYPE_CHECKING:
    from handbridge.render.bimanual import BimanualConfig
    from handbridge.render.renderer import PixelRect, StereoRenderer
    from handbridge.render.scene import SceneObject
    from handbridge.render.source import SyntheticConfig
    from handbridge.stereo import CameraIntrinsics

TIP_PROBE_DEPTH: Final = 0.5
"""Fraction of the tip radius inside the tip at which a fingertip's visibility is tested."""

C = TypeVar("C")


def with_overrides(cls: type[C], config: C | None, overrides: dict[str, Any]) -> C:
    """``config`` (or ``cls()``) with the fields in ``overrides`` replaced.

    Raises:
        ConfigError: naming any key that is not a field of ``cls``.
    """
    if overrides:
        fields = cls.__dataclass_fields__  # type: ignore[attr-defined]
        unknown = set(overrides) - set(fields)
        if unknown:
            raise ConfigError(
                f"unknown {cls.__name__} field(s) {sorted(unknown)}; valid: {choices(fields)}"
            )
        config = dataclasses.replace(config or cls(), **overrides)  # type: ignore[type-var]
    return config or cls()


def check_scene_fields(
    skin_tone: str | tuple[float, float, float],
    background: str,
    effects: SensorEffects,
    start_time: float,
) -> None:
    """Check the config fields every source has: skin tone, background, effects, start time.

    Raises:
        ConfigError: naming the first bad field.
    """
    parse_skin_tone(skin_tone)
    if background not in BACKGROUNDS:
        raise ConfigError(f"unknown background {background!r}; valid: {choices(BACKGROUNDS)}")
    if not isinstance(effects, SensorEffects):
        raise ConfigError(f"effects must be a SensorEffects; got {type(effects).__name__}")
    if not np.isfinite(start_time):
        raise ConfigError(f"start_time must be finite; got {start_time!r}")


def scene_summary(config: SyntheticConfig | BimanualConfig) -> dict[str, Any]:
    """The JSON-able scene fields of a source's config (its ``summary`` holds them)."""
    return {
        "skin_tone": list(parse_skin_tone(config.skin_tone)),
        "background": config.background,
        "seed": int(config.seed),
        "masks": config.masks,
        "start_time": float(config.start_time),
        "left_to_world": np.asarray(config.left_to_world).tolist(),
        "clutter_items": int(config.clutter_items),
    }


def to_camera(points: np.ndarray, world_to_cam: np.ndarray) -> np.ndarray:
    """``(..., 3)`` world points in the camera frame of ``world_to_cam (4, 4)``."""
    return points @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]


def hand_rect(
    intr: CameraIntrinsics,
    outline: np.ndarray,
    max_radius: float,
    kp_cam: np.ndarray,
    wrist_cam: np.ndarray,
) -> PixelRect | None:
    """Pixel rectangle holding a hand's image (pinhole): its keypoints ``kp_cam`` and palm
    ``outline`` (wrist frame, posed by ``wrist_cam``), widened by its thickest geom."""
    from handbridge.render.renderer import PixelRect

    outline = outline @ wrist_cam[:3, :3].T + wrist_cam[:3, 3]
    pts = np.vstack([kp_cam, outline])
    if np.any(pts[:, 2] <= 0.01):
        return None
    uv = pts[:, :2] / pts[:, 2:3] * (intr.fx, intr.fy) + (intr.cx, intr.cy)
    margin = max_radius * max(intr.fx, intr.fy) / float(pts[:, 2].min()) + 3.0
    lo = np.floor(uv.min(axis=0) - margin).astype(int)
    hi = np.ceil(uv.max(axis=0) + margin).astype(int) + 1
    return PixelRect(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))


def tip_probes(keypoints: np.ndarray, slack: np.ndarray) -> np.ndarray:
    """(21, 3) points tested for visibility: the keypoints, tips moved inside.

    A tip lies on the surface, often right on the silhouette, where its own pixel
    is as likely background as hand; its visibility (is it hidden?) is judged at
    `TIP_PROBE_DEPTH` of its radius inside the tip sphere instead.
    """
    probe = np.array(keypoints, dtype=np.float64)
    tips = np.array(TIP_INDICES)
    d = probe[tips] - probe[tips - 1]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    probe[tips] -= TIP_PROBE_DEPTH * slack[tips, None] * d
    return probe


def ray_visibility(
    scene: Scene,
    world_to_cam: np.ndarray,
    intr: CameraIntrinsics,
    kp_world: np.ndarray,
    probes: np.ndarray,
    incident: np.ndarray,
    slack: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visibility of one hand's keypoints by rays from the camera centre to ``probes``,
    every hand and object geom an occluder: ``(visible (21,), labels (21,), in_image
    (21,))``, ``labels`` the scene label of each ray's first surface (0 for none)."""
    import mujoco

    model, data = scene.model, scene.data
    centre = np.linalg.inv(world_to_cam)[:3, 3].copy()
    vec = probes - centre
    dist_kp = np.linalg.norm(vec, axis=1)
    vec = vec / dist_kp[:, None]
    groups = np.zeros(6, dtype=np.uint8)
    groups[[HAND_GROUP, OBJECT_GROUP]] = 1
    geomid = np.full(21, -1, dtype=np.int32)
    dist = np.full(21, -1.0)
    mujoco.mj_multiRay(model, data, centre, vec.ravel(), groups, 1, -1, geomid, dist,
                       None, 21, 100.0)  # fmt: skip
    labels = np.where(geomid >= 0, scene.layout.geom_labels[np.maximum(geomid, 0)], 0)
    ok_label = incident[np.arange(21), np.clip(labels, 0, incident.shape[1] - 1)]
    ok_depth = dist >= dist_kp - slack - VISIBILITY_TOLERANCE
    uv = intr.project(to_camera(kp_world, world_to_cam))
    in_img = np.all(np.isfinite(uv), axis=1)
    in_img[in_img] = intr.in_image(uv[in_img])
    visible = (geomid >= 0) & (labels > 0) & ok_label & ok_depth & in_img
    return np.asarray(visible), labels, in_img


class HandTables:
    """One hand's lookup tables for visibility and hand rectangles in a scene's labels.

    Args:
        geometry: the hand's geoms.
        labels: the first and last scene label of its geoms.
        n_labels: the largest label in the scene.
    """

    def __init__(self, geometry: HandGeometry, labels: tuple[int, int], n_labels: int) -> None:
        self.geometry = geometry
        self.labels = labels
        names = geometry.geom_names()
        label_of = {n: labels[0] + i for i, n in enumerate(names)}
        self.incident = np.zeros((21, n_labels + 1), dtype=bool)
        """(21, n_labels + 1): the labels each keypoint may be seen on."""
        for k, geoms in enumerate(geometry.incident_geoms()):
            self.incident[k, [label_of[g] for g in geoms]] = True
        self.slack = geometry.keypoint_depth_slack()
        """(21,) depth [m] a keypoint may lie in front of its seen surface."""
        self.outline = geometry.palm_points()
        """Palm outline points in the wrist frame [m]."""
        radius = max(geometry.palm_half_thickness, *(s.radius for s in geometry.segments))
        self.max_radius = float(radius)
        """Radius of the thickest geom [m]."""


def hand_summary(model: HandModel) -> dict[str, Any]:
    """A rendered hand's model for the metadata: side, length, finger radii, palm."""
    return {
        "side": model.side,
        "hand_length": model.hand_length,
        "finger_radii": model.finger_radii.tolist(),
        "palm_half_thickness": model.palm_half_thickness,
    }


class FrameSource(Closeable):
    """Rendered stereo frames of a `Scene` seen by a rig: timing, drops, renderer, iteration.

    A subclass calls `_init_scene` once it has its hands and motion, and gives
    `render_frame` and `_pose_hands`.
    """

    rig: StereoRig
    scene: Scene

    def _init_scene(
        self,
        config: SyntheticConfig | BimanualConfig,
        hands: Hands,
        scene_object: SceneObject | None,
        seeds: list[np.random.SeedSequence],
    ) -> None:
        """Build the scene of ``hands`` and the object (the layout seeded by ``seeds[1]``),
        and set the per-frame times, the drops (the effects seeded by ``seeds[2]``) and the
        camera poses of ``config.frames`` frames."""
        self.scene = Scene.build(
            self.rig,
            hands,
            SceneConfig(
                background=config.background,
                clutter_items=config.clutter_items,
                left_to_world=config.left_to_world,
            ),
            objects=() if scene_object is None else (scene_object,),
            rng=np.random.default_rng(seeds[1]),
        )
        effects = config.effects
        self._effects = EffectsState(effects, np.random.default_rng(seeds[2]))
        i = np.arange(config.frames)
        self.times_left = config.start_time + i / config.fps
        self.times_right = self.times_left + effects.time_offset
        self.dropped = self._effects.dropped(config.frames)
        self.world_to_left = np.linalg.inv(np.asarray(config.left_to_world, dtype=np.float64))
        self.world_to_right = self.rig.left_to_right @ self.world_to_left
        self._renderer: StereoRenderer | None = None
        self._posed: tuple[float, np.ndarray, Any] | None = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def renderer(self) -> StereoRenderer:
        """The offscreen renderer (made on first use)."""
        if self._renderer is None:
            from handbridge.render.renderer import StereoRenderer

            self._renderer = StereoRenderer(self.scene)
        return self._renderer

    def close(self) -> None:
        """Free the GL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __len__(self) -> int:
        return int(np.count_nonzero(~self.dropped))

    def __iter__(self) -> Iterator[StereoFrame]:
        for index in np.flatnonzero(~self.dropped):
            yield self.render_frame(int(index))

    @property
    def indices(self) -> np.ndarray:
        """Frame numbers that will be delivered (dropped ones left out)."""
        return np.flatnonzero(~self.dropped)

    def render_frame(self, index: int) -> StereoFrame:
        """Render frame ``index`` (0-based; dropped frames can still be asked for)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ frames
    def _pose_hands(self, t: float) -> tuple[np.ndarray, Any]:
        """Sample the motion at time ``t`` [s] and pose the hands in the scene; returns
        the world keypoints and the sample."""
        raise NotImplementedError

    def _pose_at(self, t: float) -> tuple[np.ndarray, Any]:
        """Pose the scene at time ``t`` [s] (cached): the hands, then the object; returns
        the world keypoints and the motion's sample."""
        if self._posed is not None and self._posed[0] == t:
            return self._posed[1], self._posed[2]
        kp, sample = self._pose_hands(t)
        if self.scene.layout.object_mocap.size:
            obj = None if sample.object_poses is None else sample.object_poses[0]
            self.scene.set_object(0, obj)
        self.scene.forward()
        self._posed = (t, kp, sample)
        return kp, sample

    def _hand_rect(
        self, cam: int, tables: HandTables, kp_cam: np.ndarray, wrist_cam: np.ndarray
    ) -> PixelRect | None:
        """Pixel rectangle holding a hand's image in camera ``cam`` (pinhole)."""
        intr = self.rig.left if cam == 0 else self.rig.right
        return hand_rect(intr, tables.outline, tables.max_radius, kp_cam, wrist_cam)

    def _cast_rays(
        self, tables: HandTables, kp_world: np.ndarray, cam: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`ray_visibility` of a hand's keypoints ``kp_world`` from camera ``cam``."""
        w2c, intr = self._cameras()[cam][1:]
        probes = tip_probes(kp_world, tables.slack)
        return ray_visibility(
            self.scene, w2c, intr, kp_world, probes, tables.incident, tables.slack
        )

    def _cameras(self) -> tuple[tuple[int, np.ndarray, CameraIntrinsics], ...]:
        """``(cam, world_to_cam, intrinsics)`` of the left (0) and right (1) camera."""
        return (
            (0, self.world_to_left, self.rig.left),
            (1, self.world_to_right, self.rig.right),
        )

    def _frame_times(self, index: int) -> tuple[float, float]:
        """(left, right) capture times [s] of frame ``index``.

        Raises:
            RenderError: when ``index`` is outside the sequence.
        """
        frames = len(self.times_left)
        if not 0 <= index < frames:
            raise RenderError(f"frame index {index} outside [0, {frames})")
        return float(self.times_left[index]), float(self.times_right[index])

    def _exposure(self, cam: int, t: float, offsets: np.ndarray) -> np.ndarray:
        """Camera ``cam``'s image exposed at ``t`` [s]: the mean of renders at ``t`` plus
        each of the exposure ``offsets`` [s] (one render without blur)."""
        subs = []
        for dt in offsets:
            self._pose_at(t + float(dt))
            subs.append(self.renderer.rgb(cam))
        return average_images(subs)

    def _ground_truth(
        self,
        index: int,
        pose: HandPose,
        kp_world: tuple[np.ndarray, np.ndarray],
        visible: tuple[np.ndarray, np.ndarray],
        masks: tuple[np.ndarray | None, np.ndarray | None],
        t_cam: tuple[float, float],
        object_pose: np.ndarray | None,
        sequence: str,
    ) -> GroundTruth:
        """One hand's `GroundTruth`; ``kp_world`` its world keypoints at the (left,
        right) capture time, ``visible`` and ``masks`` per camera."""
        kp_left = to_camera(kp_world[0], self.world_to_left)
        kp_right = to_camera(kp_world[1], self.world_to_right)
        return GroundTruth(
            index=index,
            pose=pose,
            keypoints_world=kp_world[0],
            keypoints_left=kp_left,
            keypoints_right=kp_right,
            uv_left=self.rig.left.project(kp_left),
            uv_right=self.rig.right.project(kp_right),
            visible_left=visible[0],
            visible_right=visible[1],
            mask_left=masks[0],
            mask_right=masks[1],
            world_to_left=self.world_to_left.copy(),
            t_left=t_cam[0],
            t_right=t_cam[1],
            object_pose=object_pose,
            sequence=sequence,
        )

    def _metadata(
        self, config: dict[str, Any], hand_key: str, hand: Any, obj: SceneObject | None
    ) -> dict[str, Any]:
        """JSON-able description of the render: ``config`` (the config's summary), the
        rig, ``hand`` under ``hand_key``, the object, the drops and the versions."""
        import mujoco

        import handbridge

        return {
            "config": config,
            "rig": self.rig.summary(),
            "rig_record": self.rig.to_record(),
            hand_key: hand,
            "object": None if obj is None else {"kind": obj.kind, "size": list(obj.size)},
            "frames_delivered": len(self),
            "dropped": np.flatnonzero(self.dropped).tolist(),
            "versions": {
                "handbridge": getattr(handbridge, "__version__", "unknown"),
                "mujoco": mujoco.__version__,
                "numpy": np.__version__,
            },
        }


__all__ = [
    "TIP_PROBE_DEPTH",
    "FrameSource",
    "HandTables",
    "check_scene_fields",
    "hand_rect",
    "hand_summary",
    "ray_visibility",
    "scene_summary",
    "tip_probes",
    "to_camera",
    "with_overrides",
]
