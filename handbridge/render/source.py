"""`SyntheticSource`: rendered stereo frames with exact ground truth, as a frame source.

    from handbridge.render import SyntheticConfig, SyntheticSource

    with SyntheticSource(SyntheticConfig(sequence="pinch_grasp", frames=30)) as source:
        for frame in source:            # StereoFrame, BGR images, per-camera times
            truth = frame.truth         # GroundTruth (pose, keypoints, uv, visibility, masks)

The tracker must be given ``frame.without_truth()`` or simply never read ``truth``.
Units: metres, radians, seconds, pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, TypeAlias

import numpy as np

from handbridge.errors import CalibrationError, ConfigError, choices
from handbridge.hand import SIDES, HandModel, HandPose, Side
from handbridge.render.effects import SensorEffects
from handbridge.render.frames import (
    FrameSource,
    HandTables,
    check_scene_fields,
    hand_summary,
    scene_summary,
    to_camera,
    with_overrides,
)
from handbridge.render.hand_mjcf import HandGeometry
from handbridge.render.pick import PickScript
from handbridge.render.scene import (
    BACKGROUND_MIN_DEPTH,
    DEFAULT_LEFT_TO_WORLD,
    Background,
)
from handbridge.render.sequences import OBJECT_FOR, SEQUENCES, Motion, make_motion
from handbridge.stereo import StereoFrame, StereoRig, default_rig

HAND_LENGTH_RANGE: Final = (0.12, 0.25)
"""Accepted hand lengths [m] (the issue asks 0.15-0.21 to work; a margin either side)."""
MAX_FRAMES: Final = 100_000
"""Most frames one synthetic sequence may have (1.9 h at 15 fps; per-frame times and
ground truth are held in memory, a few kB a frame)."""
FOREGROUND_DEPTH: Final = BACKGROUND_MIN_DEPTH - 0.01
"""Depth [m] below which a pixel of a scene without objects shows the hand."""


@dataclass(frozen=True)
class SyntheticConfig:
    """What to render."""

    sequence: str = "waving"
    """One of `SEQUENCES`."""
    frames: int = 30
    """Number of frames (before drops), >= 1."""
    fps: float = 15.0
    """Frame rate [1/s] (15 as in the thesis)."""
    with_object: bool = False
    """Perform the action with its object (see `OBJECT_FOR`)."""
    side: Side = "right"
    """``"right"`` or ``"left"`` hand."""
    hand_length: float = 0.18
    """Wrist to middle fingertip [m]."""
    skin_tone: str | tuple[float, float, float] = "medium"
    """Preset name (see `SKIN_TONES`), ``"#rrggbb"`` or ``"r,g,b"``."""
    background: Background = "plain"
    """``"plain"``, ``"clutter"`` or ``"distractor"``."""
    effects: SensorEffects = field(default_factory=SensorEffects)
    """Sensor effects (noise, blur, drift, drops, time offset)."""
    seed: int = 0
    """Seeds the random sequence, the clutter layout and the effects."""
    masks: bool = True
    """Make per-pixel hand masks (else ``mask_*`` are None). Without objects and blur they come
    from the colour pass's own depth buffer (everything nearer than `FOREGROUND_DEPTH` is hand);
    otherwise from a segmentation pass of the foreground cut to the hand's rectangle. Visibility
    never needs them: it is ray cast against the same geometry."""
    start_time: float = 0.0
    """Time of frame 0 [s]."""
    left_to_world: np.ndarray = field(default_factory=lambda: DEFAULT_LEFT_TO_WORLD.copy())
    """(4, 4) pose of the left camera in the world."""
    clutter_items: int = 24
    """Number of clutter geoms for ``"clutter"``."""
    pick: PickScript | None = None
    """The object and table of ``pick_and_lift`` (`handbridge.render.pick`)."""

    def __post_init__(self) -> None:
        if (self.sequence == "pick_and_lift") != (self.pick is not None):
            raise ConfigError(
                "a pick script goes with sequence 'pick_and_lift' and only with it; got "
                f"sequence {self.sequence!r} and pick {self.pick!r:.60}"
            )
        if self.sequence not in SEQUENCES:
            raise ConfigError(f"unknown sequence {self.sequence!r}; valid: {choices(SEQUENCES)}")
        if self.with_object and self.sequence not in OBJECT_FOR:
            raise ConfigError(
                f"sequence {self.sequence!r} has no object variant; with an object: "
                f"{choices(OBJECT_FOR)}"
            )
        if isinstance(self.frames, bool) or not isinstance(self.frames, int | np.integer):
            raise ConfigError(f"frames must be an integer >= 1; got {self.frames!r}")
        if self.frames <= 0:
            raise ConfigError(f"frames must be >= 1; got {self.frames}")
        if self.frames > MAX_FRAMES:
            raise ConfigError(
                f"frames must be <= {MAX_FRAMES} (about 2 hours at 15 fps); got "
                f"{self.frames}: render a longer sequence in parts"
            )
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"fps must be > 0; got {self.fps!r}")
        if self.side not in SIDES:
            raise ConfigError(f"unknown side {self.side!r}; valid: {choices(SIDES)}")
        lo, hi = HAND_LENGTH_RANGE
        if not (np.isfinite(self.hand_length) and lo <= self.hand_length <= hi):
            raise ConfigError(f"hand_length must be in [{lo}, {hi}] m; got {self.hand_length!r}")
        check_scene_fields(self.skin_tone, self.background, self.effects, self.start_time)

    def summary(self) -> dict[str, Any]:
        """JSON-able description (for ``meta.json``)."""
        e = self.effects
        return {
            "sequence": self.sequence,
            "frames": int(self.frames),
            "fps": float(self.fps),
            "with_object": self.with_object,
            "side": self.side,
            "hand_length": float(self.hand_length),
            **scene_summary(self),
            "pick": None
            if self.pick is None
            else {
                "object": self.pick.object,
                "scale": self.pick.scale,
                "table_to_left": [list(r) for r in self.pick.table_to_left],
            },
            "effects": {k: getattr(e, k) for k in e.__dataclass_fields__},
        }


RigLike: TypeAlias = StereoRig | str | Path | None
"""A `StereoRig`, a rig file's path, or None for the default rig (see `load_rig`)."""


def load_rig(rig: RigLike) -> StereoRig:
    """The rig itself, one read from a file, or the default rig for None.

    Raises:
        CalibrationError: when the file cannot be read (names the path).
    """
    if rig is None:
        return default_rig()
    if isinstance(rig, StereoRig):
        return rig
    path = Path(rig)
    if not path.is_file():
        raise CalibrationError(f"rig file {str(path)!r} does not exist or is not a file")
    return StereoRig.load(path)


class SyntheticSource(FrameSource):
    """Rendered stereo frames with ground truth; iterate for `StereoFrame` s.

    Args:
        config: what to render (defaults: waving, 30 frames at 15 fps).
        rig: the stereo rig (a `StereoRig`, a rig file, or None for the default rig).
        **overrides: fields of `SyntheticConfig` replacing those of ``config``.

    The GL context is made on first use and freed by `close` (or ``with``). Dropped
    frames are skipped (their index is missing); ``len()`` counts delivered frames.
    """

    def __init__(
        self, config: SyntheticConfig | None = None, rig: RigLike = None, **overrides: Any
    ) -> None:
        self.config = config = with_overrides(SyntheticConfig, config, overrides)
        self.rig = load_rig(rig)
        self.hand_model = HandModel.default(side=config.side, hand_length=config.hand_length)
        self.geometry = HandGeometry.from_model(self.hand_model, config.skin_tone)
        seeds = np.random.SeedSequence(config.seed).spawn(3)
        duration = config.start_time + config.frames / config.fps + 1.0
        self.motion: Motion = make_motion(
            config.sequence,
            self.hand_model,
            config.with_object,
            rng=np.random.default_rng(seeds[0]),
            right_camera_centre=self.rig.right_center,
            left_to_world=config.left_to_world,
            duration=duration,
            pick=config.pick,
        )
        self._init_scene(config, self.geometry, self.motion.scene_object, seeds)
        self._n_hand = len(self.geometry.geom_names())
        self._table = HandTables(self.geometry, (1, self._n_hand), self._n_hand)

    # ------------------------------------------------------------------ frames
    def _pose_hands(self, t: float) -> tuple[np.ndarray, Any]:
        """Pose the hand at ``t`` [s]: its world keypoints and the motion's sample."""
        sample = self.motion.sample([t])
        wrist, angles = sample.wrist_poses[0], sample.angles[0]
        kp = np.asarray(self.hand_model.forward_batch(wrist[None], angles[None])[0])
        pos, quat = self.geometry.mocap_poses(kp, wrist)
        self.scene.set_hand(pos, quat)
        return kp, sample

    def render_frame(self, index: int) -> StereoFrame:
        """Render frame ``index`` (0-based; dropped frames can still be asked for)."""
        cfg = self.config
        t_cam = self._frame_times(index)
        renderer = self.renderer
        offsets = cfg.effects.exposure_offsets()
        blurred = cfg.effects.blurred
        n_hand = self._n_hand
        images: list[np.ndarray] = []
        kp_at: list[np.ndarray] = []
        samples = []
        vis: list[np.ndarray] = []
        masks: list[np.ndarray | None] = []
        # Hand masks straight from the colour pass's depth buffer when nothing but the
        # hand is nearer than the background (no object) and the image is one render.
        depth_masks = cfg.masks and not self.scene.layout.object_mocap.size and not blurred
        for cam, w2c, intr in self._cameras():
            kp_world, sample = self._pose_at(t_cam[cam])
            kp_at.append(kp_world)
            samples.append(sample)
            kp_cam = to_camera(kp_world, w2c)
            wrist_cam = w2c @ sample.wrist_poses[0]
            rect = self._hand_rect(cam, self._table, kp_cam, wrist_cam) if cfg.masks else None
            mask = None
            if depth_masks and rect is not None and not renderer.distorted(cam):
                image, depth, r = renderer.rgb_depth(cam, rect)
                mask = np.zeros((intr.height, intr.width), dtype=bool)
                if depth is not None and r is not None:
                    mask[r.y0 : r.y1, r.x0 : r.x1] = depth < FOREGROUND_DEPTH
            else:
                image = self._exposure(cam, t_cam[cam], offsets)
                if cfg.masks:
                    self._pose_at(t_cam[cam])
                    shot = renderer.truth(cam, rect)
                    mask = np.zeros((intr.height, intr.width), dtype=bool)
                    r = shot.rect
                    if shot.labels.size:
                        hand = (shot.labels >= 1) & (shot.labels <= n_hand)
                        mask[r.y0 : r.y1, r.x0 : r.x1] = hand
            images.append(self._effects.apply(image, t_cam[cam], cam))
            masks.append(mask)
            vis.append(self._cast_rays(self._table, kp_world, cam)[0])
        left = samples[0]
        truth = self._ground_truth(
            index,
            HandPose(cfg.side, left.wrist_poses[0], left.angles[0]),
            (kp_at[0], kp_at[1]),
            (vis[0], vis[1]),
            (masks[0], masks[1]),
            t_cam,
            None if left.object_poses is None else left.object_poses[0],
            cfg.sequence,
        )
        return StereoFrame(images[0], images[1], t_cam[0], t_cam[1], index, truth)

    def metadata(self) -> dict[str, Any]:
        """JSON-able description of the render (config, rig, objects, versions)."""
        hand = hand_summary(self.hand_model)
        return self._metadata(self.config.summary(), "hand", hand, self.motion.scene_object)


__all__ = [
    "HAND_LENGTH_RANGE",
    "MAX_FRAMES",
    "RigLike",
    "SyntheticConfig",
    "SyntheticSource",
    "load_rig",
]
