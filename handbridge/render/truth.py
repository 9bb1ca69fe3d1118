"""Ground truth of a rendered stereo frame, and its ``groundtruth.npz`` file layout.

Everything is exact by construction: the keypoints come from the hand model's forward
kinematics of the very pose that posed the rendered geometry, pixel positions from
`StereoRig.project` of the very rig the cameras were built from, masks from the rendered
images.

Visibility of keypoint k in a camera (exact, independent of pixels): k projects into the
image, and the ray from the camera centre to k first meets a hand geom bounding k
(``HandGeometry.incident_geoms``) no more than the local flesh radius
(+ `VISIBILITY_TOLERANCE`) in front of k. A fingertip lies on the surface, often on the
silhouette, so it is tested half its radius inside the tip. So a keypoint hidden by
another finger, by the palm or by an object is not visible, nor is a joint seen end-on
behind its own finger. `visibility` is the same test on rendered labels and depth (used
to cross-check the two).

Frames: ``world`` (the scene, z-up), ``left``/``right`` (the cameras, OpenCV axes).
Units: metres, pixels, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Final

import numpy as np

from handbridge.errors import RecordingError
from handbridge.hand import TIP_INDICES, HandPose
from handbridge.serial import array_from_record, array_to_record, reading_record

VISIBILITY_TOLERANCE: Final = 0.004
"""Extra depth slack [m] for visibility (pixel footprint, depth-buffer quantisation)."""


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """What was rendered in one stereo frame.

    Attributes:
        index: frame number in the sequence (dropped frames keep their number).
        pose: the hand pose, ``wrist_pose`` = hand_to_world, at the left capture time.
        keypoints_world: (21, 3) keypoints in the world [m] (left capture time).
        keypoints_left: (21, 3) in the left camera frame [m] (the tracker's frame).
        keypoints_right: (21, 3) in the right camera frame [m], at the right capture time.
        uv_left: (21, 2) projections in the left image [px].
        uv_right: (21, 2) projections in the right image [px] (right capture time).
        visible_left: (21,) bool, seen in the left image (see the module doc).
        visible_right: (21,) bool, seen in the right image.
        mask_left: (H, W) bool hand mask of the left image, or None (masks off).
        mask_right: (H, W) bool hand mask of the right image, or None.
        world_to_left: (4, 4) world -> left camera.
        t_left: left capture time [s] (mid-exposure).
        t_right: right capture time [s].
        object_pose: (4, 4) object_to_world, or None without an object.
        sequence: the sequence name.
    """

    index: int
    pose: HandPose
    keypoints_world: np.ndarray
    keypoints_left: np.ndarray
    keypoints_right: np.ndarray
    uv_left: np.ndarray
    uv_right: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    mask_left: np.ndarray | None
    mask_right: np.ndarray | None
    world_to_left: np.ndarray
    t_left: float
    t_right: float
    object_pose: np.ndarray | None
    sequence: str

    @property
    def wrist_pose_left(self) -> np.ndarray:
        """(4, 4) hand_to_left: the wrist pose in the left camera frame."""
        return np.asarray(self.world_to_left @ self.pose.wrist_pose)

    @property
    def pose_left(self) -> HandPose:
        """The pose with its wrist in the left camera frame (what the tracker estimates)."""
        return self.pose.with_wrist_pose(self.wrist_pose_left)

    @property
    def tips_left(self) -> np.ndarray:
        """(5, 3) fingertips in the left camera frame [m], thumb..little."""
        return np.asarray(self.keypoints_left[list(TIP_INDICES)])

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "keypoints_world", "keypoints_left", "keypoints_right", "uv_left", "uv_right",
        "visible_left", "visible_right", "world_to_left",
    )  # fmt: skip

    def to_record(self) -> dict[str, Any]:
        """JSON-able record (arrays bit-exact; masks included when present)."""
        rec: dict[str, Any] = {
            "index": self.index,
            "pose": self.pose.to_record(),
            "t_left": self.t_left,
            "t_right": self.t_right,
            "sequence": self.sequence,
        }
        for name in self._ARRAYS:
            rec[name] = array_to_record(getattr(self, name))
        for name in ("mask_left", "mask_right", "object_pose"):
            value = getattr(self, name)
            rec[name] = None if value is None else array_to_record(value)
        return rec

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> GroundTruth:
        """The inverse of `to_record`."""
        with reading_record("GroundTruth", (KeyError, TypeError)):
            kwargs: dict[str, Any] = {name: array_from_record(record[name]) for name in cls._ARRAYS}
            for name in ("mask_left", "mask_right", "object_pose"):
                value = record[name]
                kwargs[name] = None if value is None else array_from_record(value)
            return cls(
                index=int(record["index"]),
                pose=HandPose.from_record(record["pose"]),
                t_left=float(record["t_left"]),
                t_right=float(record["t_right"]),
                sequence=str(record["sequence"]),
                **kwargs,
            )


def visibility(
    uv: np.ndarray,
    depth_kp: np.ndarray,
    labels: np.ndarray,
    depth: np.ndarray,
    origin: tuple[int, int],
    incident: np.ndarray,
    slack: np.ndarray,
    size: tuple[int, int],
) -> np.ndarray:
    """(21,) bool visibility of keypoints from rendered labels and depth (the image-space
    twin of the ray test `SyntheticSource` uses; see the module doc).

    Args:
        uv: (21, 2) keypoint pixels [px].
        depth_kp: (21,) keypoint depths along the optical axis [m].
        labels: (h, w) labels of a rectangle of the image starting at ``origin``.
        depth: (h, w) rendered depth [m] of the same rectangle.
        origin: (x0, y0) of the rectangle in the image [px].
        incident: (21, n_labels) bool, which labels bound each keypoint.
        slack: (21,) flesh radius in front of each keypoint [m].
        size: (width, height) of the image [px].
    """
    px = np.rint(uv).astype(np.int64)
    finite = np.all(np.isfinite(uv), axis=1)
    px[~finite] = -1
    x = px[:, 0] - origin[0]
    y = px[:, 1] - origin[1]
    h, w = labels.shape
    inside = finite & (x >= 0) & (y >= 0) & (x < w) & (y < h)
    inside &= (px[:, 0] < size[0]) & (px[:, 1] < size[1]) & (depth_kp > 0)
    xi = np.where(inside, x, 0)
    yi = np.where(inside, y, 0)
    if h == 0 or w == 0:
        return np.zeros(len(uv), dtype=bool)
    seen_label = labels[yi, xi]
    seen_depth = depth[yi, xi].astype(np.float64)
    ok_label = incident[np.arange(len(uv)), np.clip(seen_label, 0, incident.shape[1] - 1)]
    ok_depth = seen_depth >= depth_kp - slack - VISIBILITY_TOLERANCE
    return np.asarray(inside & ok_label & ok_depth & (seen_label > 0))


NPZ_KEYS: Final[dict[str, str]] = {
    "frame_index": "(T,) int64 frame numbers (gaps where frames were dropped)",
    "timestamps_left": "(T,) [s] left capture times (mid-exposure)",
    "timestamps_right": "(T,) [s] right capture times",
    "keypoints_world": "(T, 21, 3) [m] world frame (z-up), at the left capture time",
    "keypoints_left": "(T, 21, 3) [m] left camera frame, OpenCV axes (the tracker's frame)",
    "keypoints_right": "(T, 21, 3) [m] right camera frame, at the right capture time",
    "uv_left": "(T, 21, 2) [px] left image",
    "uv_right": "(T, 21, 2) [px] right image",
    "visible_left": "(T, 21) bool keypoint visible in the left image",
    "visible_right": "(T, 21) bool keypoint visible in the right image",
    "joint_angles": "(T, 20) [rad] in joint_names order",
    "joint_names": "(20,) str",
    "keypoint_names": "(21,) str",
    "wrist_pose": "(T, 4, 4) hand_to_world (HandPose.wrist_pose of the rendered pose)",
    "wrist_pose_left": "(T, 4, 4) hand_to_left camera",
    "world_to_left": "(4, 4) world -> left camera",
    "object_pose": "(T, 4, 4) object_to_world (NaN without an object)",
    "mask_left": "(T, H, W) bool hand mask of the left image (only with masks)",
    "mask_right": "(T, H, W) bool hand mask of the right image (only with masks)",
}
"""Keys of ``groundtruth.npz`` and their shapes and units."""

SHARED_KEYS: Final = (
    "frame_index", "timestamps_left", "timestamps_right", "joint_names", "keypoint_names",
    "world_to_left", "object_pose",
)  # fmt: skip
"""Keys that describe the frame, not a hand: no hand axis in a file of several hands."""


def _with_hand_axis(key: str, doc: str) -> str:
    """``doc`` of a per-hand key with the hand axis after time: ``(T, n_hands, ...)``."""
    return doc if key in SHARED_KEYS else doc.replace("(T, ", "(T, n_hands, ", 1)


HANDS_NPZ_KEYS: Final[dict[str, str]] = {
    "hand_sides": "(n_hands,) str side of each hand on the hand axis ('left', 'right')",
    **{k: _with_hand_axis(k, v) for k, v in NPZ_KEYS.items()},
    "tips_left": "(T, n_hands, 5, 3) [m] fingertips in the left camera frame, thumb..little",
    "hidden_by_other_left": "(T, n_hands, 21) bool keypoint hidden in the left image by "
    "another hand (the first surface on its ray is that hand's)",
    "hidden_by_other_right": "(T, n_hands, 21) bool the same in the right image",
}
"""Keys of a ``groundtruth.npz`` of several hands (``hand_sides`` present): every per-hand
array of `NPZ_KEYS` gains a hand axis after time; `SHARED_KEYS` stay as they are."""

OPTIONAL_KEYS: Final = ("mask_left", "mask_right", "hidden_by_other_left", "hidden_by_other_right")
"""Keys a ground-truth file may lack (masks off; per-frame extras not given)."""


def stack_truth(truths: list[GroundTruth]) -> dict[str, np.ndarray]:
    """The arrays of `NPZ_KEYS` for a list of frames (T = len(truths) >= 1)."""
    from handbridge.hand import JOINT_NAMES, KEYPOINT_NAMES

    if not truths:
        raise RecordingError("no frames to stack")
    out: dict[str, np.ndarray] = {
        "frame_index": np.array([g.index for g in truths], dtype=np.int64),
        "timestamps_left": np.array([g.t_left for g in truths]),
        "timestamps_right": np.array([g.t_right for g in truths]),
        "joint_angles": np.stack([g.pose.angles for g in truths]),
        "joint_names": np.array(JOINT_NAMES),
        "keypoint_names": np.array(KEYPOINT_NAMES),
        "wrist_pose": np.stack([g.pose.wrist_pose for g in truths]),
        "wrist_pose_left": np.stack([g.wrist_pose_left for g in truths]),
        "world_to_left": truths[0].world_to_left,
        "object_pose": np.stack(
            [np.full((4, 4), np.nan) if g.object_pose is None else g.object_pose for g in truths]
        ),
    }
    for name in (
        "keypoints_world", "keypoints_left", "keypoints_right", "uv_left", "uv_right",
        "visible_left", "visible_right",
    ):  # fmt: skip
        out[name] = np.stack([getattr(g, name) for g in truths])
    if all(g.mask_left is not None and g.mask_right is not None for g in truths):
        out["mask_left"] = np.stack([g.mask_left for g in truths])  # type: ignore[misc]
        out["mask_right"] = np.stack([g.mask_right for g in truths])  # type: ignore[misc]
    return out


def stack_hands(
    hands: list[list[GroundTruth]],
    sides: tuple[str, ...],
    extras: list[dict[str, np.ndarray]] | None = None,
) -> dict[str, np.ndarray]:
    """The arrays of `HANDS_NPZ_KEYS` for several hands' frames.

    Args:
        hands: per hand (hand axis order), its frames (the same frames for every hand).
        sides: the side of each hand, e.g. ``("left", "right")``.
        extras: per frame, arrays of `HANDS_NPZ_KEYS` not in a `GroundTruth` (such as
            ``hidden_by_other_left`` (n_hands, 21)); stacked over time when every frame
            has them.
    """
    if len(hands) != len(sides) or not hands:
        raise RecordingError(f"{len(hands)} hands' frames for sides {sides}")
    per = [stack_truth(h) for h in hands]
    if any(not np.array_equal(p["frame_index"], per[0]["frame_index"]) for p in per):
        raise RecordingError("the hands' frames are not the same frames")
    out: dict[str, np.ndarray] = {"hand_sides": np.array(sides)}
    for key in per[0]:
        out[key] = per[0][key] if key in SHARED_KEYS else np.stack([p[key] for p in per], 1)
    out["tips_left"] = out["keypoints_left"][:, :, list(TIP_INDICES)]
    if extras:
        for key in extras[0]:
            if key not in HANDS_NPZ_KEYS:
                raise RecordingError(f"unknown extra {key!r}; valid: {sorted(HANDS_NPZ_KEYS)}")
            if all(key in e for e in extras):
                out[key] = np.stack([e[key] for e in extras])
    return out


def save_groundtruth(path: str | Path, truths: list[GroundTruth]) -> Path:
    """Write ``groundtruth.npz`` (compressed) for a list of frames; returns the path."""
    p = Path(path)
    np.savez_compressed(p, **stack_truth(truths))  # type: ignore[arg-type]
    return p


class GroundTruthWriter:
    """Collects frames for ``groundtruth.npz`` with bounded memory: masks go to disk.

    Each frame's masks ((H, W) bool, 0.3 MB each at 640x480) are appended to raw files
    in ``folder`` as they come; only the small per-frame values stay in memory. `write`
    streams the masks into the archive in chunks, so memory does not grow with the
    number of frames by more than a few kB a frame.

    Args:
        folder: a scratch folder (the render's staging folder); the raw files are
            removed by `write` and `close`.
    """

    _CHUNK = 64
    """Frames per chunk when copying masks into the archive."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self._truths: list[tuple[GroundTruth, ...]] = []
        self._files: dict[str, Any] = {}
        self._shape: tuple[int, ...] | None = None
        self._masks = True
        self._several = False
        self._extras: list[dict[str, np.ndarray]] = []
        self.sides: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self._truths)

    def add(
        self,
        truth: GroundTruth | tuple[GroundTruth, ...],
        extras: dict[str, np.ndarray] | None = None,
    ) -> None:
        """Keep one frame (its masks on disk): one hand's truth, or one per hand (every
        frame the same number of hands; masks then are (n_hands, H, W) a frame), with
        that frame's ``extras`` for several hands (see `stack_hands`)."""
        import dataclasses

        hands = truth if isinstance(truth, tuple) else (truth,)
        if self._truths and len(self._truths[0]) != len(hands):
            raise RecordingError(
                f"frame {hands[0].index} has {len(hands)} hands, earlier ones "
                f"{len(self._truths[0])}"
            )
        self._several = isinstance(truth, tuple)
        for name in ("mask_left", "mask_right"):
            masks = [getattr(h, name) for h in hands]
            if any(m is None for m in masks):
                self._masks = False
            if not self._masks:
                continue
            parts = [np.ascontiguousarray(m, dtype=bool) for m in masks]
            m = parts[0] if not self._several else np.stack(parts)
            if self._shape is None:
                self._shape = tuple(int(n) for n in m.shape)
            if m.shape != self._shape:
                raise RecordingError(
                    f"{name} of frame {hands[0].index} is {m.shape}, not {self._shape}"
                )
            if name not in self._files:
                self._files[name] = (self.folder / f".{name}.raw").open("wb")
            self._files[name].write(m.tobytes())
        self._truths.append(
            tuple(dataclasses.replace(h, mask_left=None, mask_right=None) for h in hands)
        )
        self._extras.append(dict(extras or {}))

    def write(self, path: str | Path) -> Path:
        """Write ``groundtruth.npz`` (compressed) of the frames added; returns the path."""
        import zipfile

        p = Path(path)
        if self._several:
            sides = self.sides or tuple(h.pose.side for h in self._truths[0])
            per_hand = [[f[k] for f in self._truths] for k in range(len(sides))]
            arrays = stack_hands(per_hand, sides, self._extras)
        else:
            arrays = stack_truth([f[0] for f in self._truths])
        try:
            with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
                for name, array in arrays.items():
                    with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                        np.lib.format.write_array(f, np.asanyarray(array), allow_pickle=False)
                if self._masks and self._shape is not None:
                    for name in ("mask_left", "mask_right"):
                        self._copy_masks(zf, name)
        finally:
            self.close()
        return p

    def _copy_masks(self, zf: Any, name: str) -> None:
        raw = self._files.pop(name)
        raw.close()
        if self._shape is None:  # never set: no mask was written
            return
        shape = (len(self._truths), *self._shape)
        frame_bytes = int(np.prod(self._shape))
        header = {"descr": np.lib.format.dtype_to_descr(np.dtype(bool)),
                  "fortran_order": False, "shape": shape}  # fmt: skip
        with zf.open(f"{name}.npy", "w", force_zip64=True) as f, Path(raw.name).open("rb") as src:
            np.lib.format.write_array_header_2_0(f, header)
            while chunk := src.read(frame_bytes * self._CHUNK):
                f.write(chunk)
        Path(raw.name).unlink(missing_ok=True)

    def close(self) -> None:
        """Close and remove the raw mask files (idempotent)."""
        for raw in self._files.values():
            raw.close()
            Path(raw.name).unlink(missing_ok=True)
        self._files.clear()


def load_groundtruth(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a ``groundtruth.npz`` (no pickles), one hand (`NPZ_KEYS`) or several
    (`HANDS_NPZ_KEYS`: ``hand_sides`` present, a hand axis after time).

    Raises:
        RecordingError: when the file cannot be read, lacks a required key, or its hand
            axis does not match ``hand_sides``.
    """
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise RecordingError(f"cannot read ground truth {str(path)!r}: {exc}") from None
    keys = HANDS_NPZ_KEYS if "hand_sides" in arrays else NPZ_KEYS
    missing = [k for k in keys if k not in OPTIONAL_KEYS and k not in arrays]
    if missing:
        raise RecordingError(f"ground truth {str(path)!r} lacks keys {missing}")
    if "hand_sides" in arrays:
        n = len(arrays["hand_sides"])
        bad = [k for k in keys if k in arrays and k not in SHARED_KEYS and k != "hand_sides"
               and (arrays[k].ndim < 2 or arrays[k].shape[1] != n)]  # fmt: skip
        if bad:
            raise RecordingError(
                f"ground truth {str(path)!r} has {n} hand_sides but arrays {bad} lack that "
                "hand axis after time"
            )
    return arrays


def hand_count(arrays: dict[str, np.ndarray]) -> int:
    """Number of hands in loaded ground truth (1 for the one-hand layout)."""
    return len(arrays["hand_sides"]) if "hand_sides" in arrays else 1


def groundtruth_hand(arrays: dict[str, np.ndarray], hand: int) -> dict[str, np.ndarray]:
    """One hand's arrays in the one-hand layout (`NPZ_KEYS`), from either layout.

    Raises:
        RecordingError: naming the valid hand indices.
    """
    n = hand_count(arrays)
    if not 0 <= hand < n:
        raise RecordingError(f"hand {hand} not in the ground truth; valid: 0..{n - 1}")
    if "hand_sides" not in arrays:
        return dict(arrays)
    return {k: (v if k in SHARED_KEYS else v[:, hand]) for k, v in arrays.items()
            if k in NPZ_KEYS}  # fmt: skip


__all__ = [
    "HANDS_NPZ_KEYS",
    "NPZ_KEYS",
    "OPTIONAL_KEYS",
    "SHARED_KEYS",
    "VISIBILITY_TOLERANCE",
    "GroundTruth",
    "GroundTruthWriter",
    "groundtruth_hand",
    "hand_count",
    "load_groundtruth",
    "save_groundtruth",
    "stack_hands",
    "stack_truth",
    "visibility",
]
