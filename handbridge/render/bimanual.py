"""`BimanualSource`: rendered stereo frames of two hands with exact ground truth for both.

    from handbridge.render import BimanualConfig, BimanualSource

    with BimanualSource(BimanualConfig(sequence="handover", frames=30)) as source:
        for frame in source:                  # StereoFrame, as SyntheticSource gives
            truth = frame.truth               # BimanualTruth
            left, right = truth.hands         # one GroundTruth per hand (hand axis)
            truth.tips_left                   # (2, 5, 3) [m], hand 0 the user's left

Both hands are in one MuJoCo scene (`HandGeometry` with its own name prefix each); each
is posed by its own `HandPose` every frame (`handbridge.render.bimanual_sequences`).
Ground truth per hand is a `GroundTruth` exactly as for one hand: keypoints are the FK of
its pose, pixels the rig's projection, and visibility the same ray test, in which the
OTHER hand and the object are occluders like any other geometry (a keypoint hidden
behind the other hand is not visible). Masks are per hand, from one segmentation pass
(each pixel has one label, so the masks of the two hands never overlap: where one hand
is in front, the pixel is its).

``only_hand`` renders one hand of the same bimanual motion alone (the other hand left
out of the scene, everything else the same: motion, object, background, effects); its
frames carry that hand's plain `GroundTruth`, as `SyntheticSource` would.

Units: metres, radians, seconds, pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from handbridge.errors import ConfigError, RenderError, choices
from handbridge.hand import SIDES, TIP_INDICES, HandModel, HandPose, Side
from handbridge.hand.joints import HAND_SIDES
from handbridge.render.bimanual_sequences import (
    BIMANUAL_SEQUENCES,
    BimanualMotion,
    BimanualSample,
    BimanualSequenceName,
    make_bimanual_motion,
)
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
from handbridge.render.scene import (
    DEFAULT_LEFT_TO_WORLD,
    Background,
)
from handbridge.render.sequences import SEQUENCES
from handbridge.render.source import HAND_LENGTH_RANGE, MAX_FRAMES, RigLike, load_rig
from handbridge.render.truth import GroundTruth
from handbridge.stereo import StereoFrame

HAND_PREFIXES: Final = ("hand_left/", "hand_right/")
"""Scene name prefix of each hand's bodies and geoms (hand axis order)."""


@dataclass(frozen=True)
class BimanualConfig:
    """What to render with two hands."""

    sequence: BimanualSequenceName = "wave_and_pinch"
    """One of `BIMANUAL_SEQUENCES`."""
    frames: int = 30
    """Number of frames (before drops), >= 1."""
    fps: float = 15.0
    """Frame rate [1/s]."""
    hand_lengths: tuple[float, float] = (0.18, 0.18)
    """Wrist to middle fingertip [m] of the (left, right) hand."""
    skin_tone: str | tuple[float, float, float] = "medium"
    """Both hands' skin: a preset (see `SKIN_TONES`), ``"#rrggbb"``, ``"r,g,b"``."""
    background: Background = "plain"
    """``"plain"``, ``"clutter"`` or ``"distractor"``."""
    effects: SensorEffects = field(default_factory=SensorEffects)
    """Sensor effects (noise, blur, drift, drops, time offset)."""
    seed: int = 0
    """Seeds the motion (which hand does what, phases, places), the clutter layout and the
    effects."""
    masks: bool = True
    """Make per-hand masks (else ``mask_*`` are None)."""
    start_time: float = 0.0
    """Time of frame 0 [s]."""
    left_to_world: np.ndarray = field(default_factory=lambda: DEFAULT_LEFT_TO_WORLD.copy())
    """(4, 4) pose of the left camera in the world."""
    clutter_items: int = 24
    """Number of clutter geoms for ``"clutter"``."""
    only_hand: Side | None = None
    """None for both hands, or ``"left"``/``"right"``: render that hand of the same motion alone
    (frames carry its single-hand `GroundTruth`); it names the slot on the hand axis (0
    ``"left"``, 1 ``"right"``)."""
    sides: tuple[Side, Side] = ("left", "right")
    """The side of the hand model in each slot; ``("left", "right")`` but for testing what a
    tracker does with two hands of one side, e.g. ``("right", "right")`` (slot k still moves as
    hand k)."""

    def __post_init__(self) -> None:
        sides = tuple(self.sides)
        if len(sides) != 2 or any(side not in SIDES for side in sides):
            raise ConfigError(
                f"sides must be 2 sides, each one of {choices(SIDES)}; got {self.sides!r}"
            )
        object.__setattr__(self, "sides", sides)
        if self.sequence not in BIMANUAL_SEQUENCES:
            hint = (
                " (a one-hand sequence: render it with one hand)"
                if (self.sequence in SEQUENCES)
                else ""
            )
            raise ConfigError(
                f"unknown bimanual sequence {self.sequence!r}{hint}; valid: "
                f"{choices(BIMANUAL_SEQUENCES)}"
            )
        if isinstance(self.frames, bool) or not isinstance(self.frames, int | np.integer):
            raise ConfigError(f"frames must be an integer >= 1; got {self.frames!r}")
        if not 1 <= self.frames <= MAX_FRAMES:
            raise ConfigError(f"frames must be in [1, {MAX_FRAMES}]; got {self.frames}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"fps must be > 0; got {self.fps!r}")
        lengths = tuple(self.hand_lengths)
        lo, hi = HAND_LENGTH_RANGE
        if len(lengths) != 2:
            raise ConfigError(
                f"hand_lengths must be 2 lengths [m] (left, right); got {self.hand_lengths!r}"
            )
        for side, length in zip(HAND_SIDES, lengths, strict=True):
            if not (np.isfinite(length) and lo <= length <= hi):
                raise ConfigError(f"{side} hand length must be in [{lo}, {hi}] m; got {length!r}")
        object.__setattr__(self, "hand_lengths", (float(lengths[0]), float(lengths[1])))
        check_scene_fields(self.skin_tone, self.background, self.effects, self.start_time)
        if self.only_hand is not None and self.only_hand not in HAND_SIDES:
            raise ConfigError(
                f"only_hand must be None or one of {choices(HAND_SIDES)}; got {self.only_hand!r}"
            )

    @property
    def hands_rendered(self) -> tuple[int, ...]:
        """Indices on the hand axis of the hands in the scene."""
        return (0, 1) if self.only_hand is None else (HAND_SIDES.index(self.only_hand),)

    def summary(self) -> dict[str, Any]:
        """JSON-able description (for ``meta.json``)."""
        e = self.effects
        return {
            "sequence": self.sequence,
            "hands": 2,
            "hand_sides": list(self.sides),
            "only_hand": self.only_hand,
            "frames": int(self.frames),
            "fps": float(self.fps),
            "hand_lengths": list(self.hand_lengths),
            **scene_summary(self),
            "effects": {k: getattr(e, k) for k in e.__dataclass_fields__},
        }


@dataclass(frozen=True, eq=False)
class BimanualTruth:
    """What was rendered in one stereo frame of two hands.

    Attributes:
        index: frame number in the sequence.
        hands: one `GroundTruth` per hand, hand axis as `hand_sides` (0 = the user's
            left hand); each with its own pose, keypoints, pixels, visibility (the other
            hand counted as an occluder) and masks (disjoint between the hands).
        hand_sides: ``("left", "right")``.
        hidden_by_other_left: (2, 21) bool, keypoint hidden in the left image by the
            other hand (the first surface on its ray is the other hand's); None if unknown.
        hidden_by_other_right: (2, 21) bool, the same in the right image.
    """

    index: int
    hands: tuple[GroundTruth, GroundTruth]
    hand_sides: tuple[str, str] = HAND_SIDES
    hidden_by_other_left: np.ndarray | None = None
    hidden_by_other_right: np.ndarray | None = None

    def extras(self) -> dict[str, np.ndarray]:
        """The per-frame arrays beyond the hands' `GroundTruth` s, for the file
        (`GroundTruthWriter.add`)."""
        out = {}
        for name in ("hidden_by_other_left", "hidden_by_other_right"):
            value = getattr(self, name)
            if value is not None:
                out[name] = np.asarray(value)
        return out

    @property
    def sequence(self) -> str:
        """The sequence name."""
        return self.hands[0].sequence

    @property
    def t_left(self) -> float:
        """Left capture time [s]."""
        return self.hands[0].t_left

    @property
    def t_right(self) -> float:
        """Right capture time [s]."""
        return self.hands[0].t_right

    @property
    def object_pose(self) -> np.ndarray | None:
        """(4, 4) object_to_world, or None without an object."""
        return self.hands[0].object_pose

    def stacked(self, name: str) -> np.ndarray:
        """A per-hand `GroundTruth` array, hand axis first (``"uv_left"`` -> (2, 21, 2))."""
        return np.stack([np.asarray(getattr(h, name)) for h in self.hands])

    @property
    def keypoints_left(self) -> np.ndarray:
        """(2, 21, 3) keypoints in the left camera frame [m]."""
        return self.stacked("keypoints_left")

    @property
    def tips_left(self) -> np.ndarray:
        """(2, 5, 3) fingertips in the left camera frame [m], thumb..little."""
        return self.keypoints_left[:, list(TIP_INDICES)]

    @property
    def visible_left(self) -> np.ndarray:
        """(2, 21) bool, keypoint seen in the left image."""
        return self.stacked("visible_left")

    @property
    def visible_right(self) -> np.ndarray:
        """(2, 21) bool, keypoint seen in the right image."""
        return self.stacked("visible_right")


class BimanualSource(FrameSource):
    """Rendered stereo frames of two hands with ground truth; iterate for `StereoFrame` s.

    Args:
        config: what to render (default: ``wave_and_pinch``, 30 frames at 15 fps).
        rig: the stereo rig (a `StereoRig`, a rig file, or None for the default rig).
        **overrides: fields of `BimanualConfig` replacing those of ``config``.

    ``frame.truth`` is a `BimanualTruth` (or, with ``only_hand``, that hand's
    `GroundTruth`). The GL context is made on first use and freed by `close`.
    """

    def __init__(
        self, config: BimanualConfig | None = None, rig: RigLike = None, **overrides: Any
    ) -> None:
        self.config = config = with_overrides(BimanualConfig, config, overrides)
        self.rig = load_rig(rig)
        self.hand_models: tuple[HandModel, HandModel] = (
            HandModel.default(side=config.sides[0], hand_length=config.hand_lengths[0]),
            HandModel.default(side=config.sides[1], hand_length=config.hand_lengths[1]),
        )
        self.geometries = tuple(
            HandGeometry.from_model(m, config.skin_tone, prefix=p)
            for m, p in zip(self.hand_models, HAND_PREFIXES, strict=True)
        )
        seeds = np.random.SeedSequence(config.seed).spawn(3)
        self.motion: BimanualMotion = make_bimanual_motion(
            config.sequence,
            self.hand_models,
            rng=np.random.default_rng(seeds[0]),
            right_camera_centre=self.rig.right_center,
            left_to_world=config.left_to_world,
            any_sides=config.sides != HAND_SIDES,
        )
        self.rendered = config.hands_rendered
        hands = tuple(self.geometries[k] for k in self.rendered)
        self._init_scene(config, hands, self.motion.scene_object, seeds)
        layout = self.scene.layout
        n_labels = int(layout.geom_labels.max(initial=0))
        self._tables = {
            k: HandTables(self.geometries[k], layout.hand_labels[i], n_labels)
            for i, k in enumerate(self.rendered)
        }

    # ------------------------------------------------------------------ lifecycle
    @property
    def hand_sides(self) -> tuple[str, str]:
        """The side of each hand on the hand axis: ``("left", "right")`` (`sides`)."""
        return self.config.sides

    # ------------------------------------------------------------------ posing
    def _pose_hands(self, t: float) -> tuple[np.ndarray, BimanualSample]:
        """Pose the rendered hands at ``t`` [s]: (2, 21, 3) world keypoints, the sample."""
        sample = self.motion.sample([t])
        kp = self.motion.keypoints(sample)[0]  # (2, 21, 3)
        for i, k in enumerate(self.rendered):
            pos, quat = self.geometries[k].mocap_poses(kp[k], sample.wrist_poses[0, k])
            self.scene.set_hand(pos, quat, hand=i)
        return kp, sample

    def _ray_visibility(
        self, k: int, kp_world: np.ndarray, cam: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Visibility of hand ``k``'s keypoints by rays from the camera centre, every hand
        and object geom an occluder: ``(visible (21,), hidden_by_other (21,))``, the second
        true where the ray's first surface is the other hand's."""
        visible, labels, in_img = self._cast_rays(self._tables[k], kp_world, cam)
        other = np.zeros(21, dtype=bool)
        for j, tj in self._tables.items():
            if j != k:
                other |= (labels >= tj.labels[0]) & (labels <= tj.labels[1])
        return visible, np.asarray(other & in_img & ~visible)

    def clearance(self, t: float, distmax: float = 0.05) -> float:
        """Smallest signed distance [m] between the two hands' surfaces at time ``t`` [s]
        (negative: they interpenetrate by that much; ``distmax`` when farther apart).

        Raises:
            RenderError: with ``only_hand`` (one hand in the scene).
        """
        if len(self.rendered) != 2:
            raise RenderError("clearance needs both hands in the scene (only_hand is set)")
        names = [g.geom_names() for g in self.geometries]
        return self._distance(t, names[0], names[1], distmax)

    def object_clearance(self, t: float, distmax: float = 0.05) -> dict[int, float]:
        """Per rendered hand, the smallest signed distance [m] between it and the object
        at time ``t`` [s] (empty without an object)."""
        import mujoco

        model = self.scene.model
        if not self.scene.layout.object_mocap.size:
            return {}
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "obj/0")
        obj = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g))
               for g in np.flatnonzero(model.geom_bodyid == body)]  # fmt: skip
        return {
            k: self._distance(t, self.geometries[k].geom_names(), tuple(obj), distmax)
            for k in self.rendered
        }

    def _distance(self, t: float, a: tuple[str, ...], b: tuple[str, ...], distmax: float) -> float:
        import mujoco

        self._pose_at(t)
        model, data = self.scene.model, self.scene.data

        def ids(names: tuple[str, ...]) -> list[int]:
            return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]

        dist = [mujoco.mj_geomDistance(model, data, i, j, distmax, None)
                for i in ids(a) for j in ids(b)]  # fmt: skip
        return float(min(dist))

    # ------------------------------------------------------------------ frames
    def render_frame(self, index: int) -> StereoFrame:
        """Render frame ``index`` (0-based; dropped frames can still be asked for)."""
        from handbridge.render.renderer import PixelRect

        cfg = self.config
        t_cam = self._frame_times(index)
        renderer = self.renderer
        offsets = cfg.effects.exposure_offsets()
        images: list[np.ndarray] = []
        kp_at: list[np.ndarray] = []
        samples: list[BimanualSample] = []
        vis: list[dict[int, np.ndarray]] = []
        by_other: list[np.ndarray] = []
        masks: list[dict[int, np.ndarray | None]] = []
        for cam, w2c, intr in self._cameras():
            image = self._exposure(cam, t_cam[cam], offsets)
            kp_world, sample = self._pose_at(t_cam[cam])
            kp_at.append(kp_world)
            samples.append(sample)
            cam_masks: dict[int, np.ndarray | None] = dict.fromkeys(self.rendered)
            if cfg.masks:
                rects = []
                for k in self.rendered:
                    kp_cam = to_camera(kp_world[k], w2c)
                    wrist_cam = w2c @ sample.wrist_poses[0, k]
                    rects.append(self._hand_rect(cam, self._tables[k], kp_cam, wrist_cam))
                known = [r for r in rects if r is not None]
                rect = None
                if known and len(known) == len(rects):
                    lo = np.min([r[:2] for r in known], axis=0)
                    hi = np.max([r[2:] for r in known], axis=0)
                    rect = PixelRect(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
                shot = renderer.truth(cam, rect)
                r = shot.rect
                for k in self.rendered:
                    first, last = self._tables[k].labels
                    mask = np.zeros((intr.height, intr.width), dtype=bool)
                    if shot.labels.size:
                        mask[r.y0 : r.y1, r.x0 : r.x1] = (shot.labels >= first) & (
                            shot.labels <= last
                        )
                    cam_masks[k] = mask
            images.append(self._effects.apply(image, t_cam[cam], cam))
            masks.append(cam_masks)
            rays = {k: self._ray_visibility(k, kp_world[k], cam) for k in self.rendered}
            vis.append({k: r[0] for k, r in rays.items()})
            by_other.append(np.stack([rays[k][1] if k in rays else np.zeros(21, bool)
                                      for k in range(2)]))  # fmt: skip
        left = samples[0]
        truths: dict[int, GroundTruth] = {}
        for k in self.rendered:
            truths[k] = self._ground_truth(
                index,
                HandPose(cfg.sides[k], left.wrist_poses[0, k], left.angles[0, k]),
                (kp_at[0][k], kp_at[1][k]),
                (vis[0][k], vis[1][k]),
                (masks[0][k], masks[1][k]),
                t_cam,
                None if left.object_poses is None else left.object_poses[0],
                cfg.sequence,
            )
        truth: BimanualTruth | GroundTruth
        if len(self.rendered) == 1:
            truth = truths[self.rendered[0]]
        else:
            truth = BimanualTruth(index, (truths[0], truths[1]), cfg.sides,
                                  by_other[0], by_other[1])  # fmt: skip
        return StereoFrame(images[0], images[1], t_cam[0], t_cam[1], index, truth)

    def metadata(self) -> dict[str, Any]:
        """JSON-able description of the render (config, rig, hands, object, versions)."""
        hands = [
            {**hand_summary(m), "rendered": k in self.rendered}
            for k, m in enumerate(self.hand_models)
        ]
        return self._metadata(self.config.summary(), "hands", hands, self.motion.scene_object)


__all__ = ["HAND_PREFIXES", "BimanualConfig", "BimanualSource", "BimanualTruth"]
