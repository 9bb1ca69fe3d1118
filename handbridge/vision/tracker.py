"""`HandTracker`: a stereo pair in, a `HandObservation` out.

Per frame: skin probability and hysteresis at half resolution to find hand blobs in each
image; blob tracking in time and between the cameras; in each image, the hand's region
at full resolution, its sub-pixel contour resampled to a fixed number of points,
fingertip candidates (k-curvature, circle fits); stereo contour matching (DTW or ICP)
and triangulation of the contour; fingertips from the triangulated tip-circle centres
plus the tip radius along the finger; identities (thumb..little) from the contour order
or from the filtered 3D tips; the palm pose; Kalman filtering in 3D; and online skin
adaptation from the segmented hand.

The tracker never reads ``frame.truth``. Bad images raise `VisionError`; losing the hand
(or a missing image) gives an observation without a hand, flagged, never an exception.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from handbridge.errors import ConfigError, HandbridgeError, VisionError
from handbridge.hand import HandModel, HandPose
from handbridge.jit import njit
from handbridge.stereo import StereoFrame, StereoRig
from handbridge.vision.blobs import (
    Blob,
    blobs_from_components,
    ellipse_from_moments,
    seeded_components,
)
from handbridge.vision.contours import extract_contour
from handbridge.vision.filters import FilterConfig, PointFilter, frame_from_points, frame_points
from handbridge.vision.fingertips import (
    FingertipConfig,
    TipCandidates,
    detect_fingertips,
    order_five,
)
from handbridge.vision.matching import (
    ContourMatch,
    MatchConfig,
    match_contours,
    resample_count,
    tip_link_cost,
)
from handbridge.vision.model_fit import (
    MODEL_FIT_CONFIDENCE,
    MODEL_HIDDEN_CONFIDENCE,
    FitResult,
    ModelFitConfig,
    Silhouette,
    SilhouetteFitter,
    prepare_silhouette,
)
from handbridge.vision.observation import HandObservation, ViewData
from handbridge.vision.palm import (
    CoarseFrame,
    PalmConfig,
    PalmEstimate,
    coarse_frame,
    estimate_palm,
    identify_by_frame,
    knuckle_direction,
)
from handbridge.vision.skin import AdaptiveSkin, SkinConfig, SkinModel
from handbridge.vision.tracking import StereoBlobTracker, TrackingConfig

_GAP_STEPS = np.linspace(0.0, 1.0, 24)[1:-1, None]
"""Fractions of the way between two blob centroids sampled to judge the pixels between."""


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of the whole tracker.

    Attributes:
        method: stereo contour matching, "dtw" or "icp".
        side: handedness of the tracked hand, "right" or "left".
        hand_length: [m] of the tracked hand (scales the hand model and the geometry).
        contour_points: samples of each hand contour (matched with DTW/ICP).
        min_hand_area: smallest hand blob [px^2, full resolution].
        roi_margin: [px] added around the hand blob for the full-resolution pass.
        border_margin: [px]; tips closer to the border are not trusted.
        max_skew: [s] larger left/right capture time differences count as a missing frame.
        filter_tips: run the 3D Kalman filter on tips and palm.
        adapt: online skin adaptation.
        coarse_identities: name fingertips from the coarse (contour principal axes) frame
            when no five-tip frame has started the identities yet.
        palm_refine: re-estimate the palm once with the tip-line tilt of its own IK pose,
            when the fingers are flexed (mean MCP/PIP flexion of index..little above
            ``palm_refine_flexion`` [rad]); an open hand keeps the neutral tip line.
        detect_scale: hand blobs are detected in images downsampled by this factor.
        adapt_every: the skin model adapts on every n-th frame.
        tip_link_tolerance: [contour samples] between a left tip's matched right point
            and a right tip, to call them the same tip.
        max_tip_jump: [m] a tip measured further from its prediction is not identified
            by prediction; only predictions of tips measured within the filter's
            ``max_gap`` name candidates (an older one is re-acquired from a five-tip
            frame).
        group_parts: skin parts of one hand cut off by an object (fingers beyond a
            held cylinder, a wrist below a box) join the hand blob's silhouette for the
            model fit (its region grows to hold them) when their boxes are within this
            multiple of the blob box's longer side and the pixels between them are
            mostly neither skin nor a background colour; the tracked contour, its tips
            and the palm rim use the hand blob alone. 0: off.
        merge_parts: parts whose area is at least this fraction of the hand blob's (a
            hand cut into comparable pieces, e.g. behind a box) also merge with it into
            one blob for tracking and stereo association (the union's moments).
        part_area: smallest part joined to a hand, as a fraction of ``min_hand_area``.
        model_fit: (on by default) fit the capsule hand model to both silhouettes
            (`handbridge.vision.model_fit`, compiled, warm-started from a
            constant-velocity prediction of the last fits; about a millisecond a frame)
            and take tips and palm from it as ``model_fit_mode`` says, with confidence
            `MODEL_FIT_CONFIDENCE`; a fitted tip not supported by both hand masks (hidden
            by an object), or beside an object not forming the hand's outline
            (`SilhouetteFitter.tip_evidence`), and not measured keeps the fit's
            predicted value, flagged not seen (``tips_seen`` False,
            `MODEL_HIDDEN_CONFIDENCE`); timing key
            ``"model_fit"``.
            False: the contour-curvature tracker alone.
        model_fit_mode: with ``model_fit``: "replace" (default: fit every frame, measured
            tips as anchors; all supported tips and the palm from the fit), "fill" (fit
            only when a tip is unmeasured or the palm unreliable; fill those), "palm" (as
            "fill", and an accepted fit also replaces a measured palm).
    """

    method: Literal["dtw", "icp"] = "dtw"
    side: Literal["right", "left"] = "right"
    hand_length: float = 0.18
    contour_points: int = 320
    min_hand_area: float = 1500.0
    roi_margin: int = 12
    border_margin: int = 3
    max_skew: float = 0.02
    filter_tips: bool = True
    adapt: bool = True
    tip_link_tolerance: int = 12
    coarse_identities: bool = False
    palm_refine: bool = False
    palm_refine_flexion: float = 0.25
    detect_scale: int = 4
    adapt_every: int = 3
    max_tip_jump: float = 0.03
    group_parts: float = 1.0
    merge_parts: float = 0.3
    part_area: float = 0.05
    skin: SkinConfig = field(default_factory=SkinConfig)
    fingertips: FingertipConfig = field(default_factory=FingertipConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    filters: FilterConfig = field(default_factory=FilterConfig)
    palm: PalmConfig = field(default_factory=PalmConfig)
    model_fit: bool = True
    model_fit_mode: Literal["fill", "palm", "replace"] = "replace"
    fit: ModelFitConfig = field(default_factory=ModelFitConfig)

    def __post_init__(self) -> None:
        if self.method not in ("dtw", "icp"):
            raise ConfigError(f"tracker method {self.method!r} unknown; valid: 'dtw', 'icp'")
        if self.side not in ("right", "left"):
            raise ConfigError(f"tracker side {self.side!r} unknown; valid: 'left', 'right'")
        if not 0.1 <= self.hand_length <= 0.3:
            raise ConfigError(f"hand_length {self.hand_length} m out of range 0.1..0.3")
        if not 64 <= self.contour_points <= 4000:
            raise ConfigError(f"contour_points must be in 64..4000, got {self.contour_points}")
        if self.model_fit_mode not in ("fill", "palm", "replace"):
            raise ConfigError(
                f"model_fit_mode {self.model_fit_mode!r} unknown; valid: 'fill', 'palm', 'replace'"
            )
        if self.detect_scale not in (1, 2, 4) or self.adapt_every < 1:
            raise ConfigError(
                f"detect_scale must be 1, 2 or 4 and adapt_every >= 1, got "
                f"{self.detect_scale}, {self.adapt_every}"
            )
        if self.group_parts < 0.0 or not 0.0 < self.part_area <= 1.0 or self.merge_parts < 0.0:
            raise ConfigError(
                f"group_parts >= 0, part_area in (0, 1] and merge_parts >= 0 needed, got "
                f"{self.group_parts}, {self.part_area}, {self.merge_parts}"
            )
        if self.min_hand_area <= 0 or self.roi_margin < 0 or self.border_margin < 0:
            raise ConfigError("min_hand_area > 0, roi_margin >= 0, border_margin >= 0 needed")


def _cube_rotations() -> np.ndarray:
    """(24, 3, 3) the rotations that map the coordinate axes onto themselves."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            r = np.zeros((3, 3))
            r[np.arange(3), perm] = signs
            if np.linalg.det(r) > 0:
                out.append(r)
    return np.array(out)


_CUBE_ROTATIONS = _cube_rotations()


def _blob_rotations(rolls: int) -> np.ndarray:
    """(2 rolls + 16, 3, 3) orientations of a cold start relative to a blob frame (long
    axis z along the blob's major axis, x toward the cameras): ``rolls`` turns about
    z, also with z reversed (the forearm rotates the hand about its long axis), then the
    16 axis-aligned orientations whose long axis leaves the major axis (a hand seen end
    on, or across)."""
    out = []
    for flip in (np.eye(3), np.diag([1.0, -1.0, -1.0])):
        for k in range(rolls):
            a = 2.0 * np.pi * k / rolls
            c, s = np.cos(a), np.sin(a)
            out.append(flip @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    out += [g for g in _CUBE_ROTATIONS if abs(g[2, 2]) < 0.5]
    return np.array(out)


@dataclass
class _View:
    """One image's per-frame results."""

    blob: Blob | None = None
    mask: np.ndarray | None = None  # ROI mask
    origin: tuple[int, int] = (0, 0)
    contour: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    tips: TipCandidates = field(default_factory=TipCandidates.empty)
    leaving: bool = False
    roi: np.ndarray | None = None  # the image region the mask covers
    # skin parts cut off the hand by an object (see ``TrackerConfig.group_parts``):
    # their contours (full-image px) and the ROI mask of the hand with them (None: no
    # parts, ``mask``); the tracked contour, palm rim and tips use the hand alone
    parts: list[np.ndarray] = field(default_factory=list)
    whole: np.ndarray | None = None

    @property
    def silhouette(self) -> np.ndarray | None:
        """The ROI mask of the hand with its parts (the fit's silhouette)."""
        return self.whole if self.whole is not None else self.mask


def check_image(image: object, rig_size: tuple[int, int], name: str) -> np.ndarray:
    """Validate one camera image against the rig; returns it as an ndarray.

    Raises:
        VisionError: naming the problem (not an array, empty, grayscale, BGRA, dtype,
            non-finite values, size different from the rig's).
    """
    if not isinstance(image, np.ndarray):
        raise VisionError(f"{name} image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise VisionError(f"{name} image is empty (shape {image.shape})")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        raise VisionError(
            f"{name} image is grayscale {image.shape}; the tracker needs (H, W, 3) BGR"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        what = "BGRA" if image.ndim == 3 and image.shape[2] == 4 else f"shape {image.shape}"
        raise VisionError(f"{name} image is {what}; the tracker needs (H, W, 3) BGR uint8")
    if image.dtype != np.uint8:
        if np.issubdtype(image.dtype, np.floating) and not np.isfinite(image).all():
            raise VisionError(f"{name} image holds NaN or infinite values")
        raise VisionError(f"{name} image has dtype {image.dtype}; the tracker needs uint8")
    sample = image[::16, ::16]  # a grayscale picture stored as BGR (B = G = R): no colour
    if (
        sample.max() > sample.min()
        and np.array_equal(sample[..., 0], sample[..., 1])
        and np.array_equal(sample[..., 1], sample[..., 2])
    ):
        raise VisionError(
            f"{name} image is grayscale (B = G = R everywhere); skin segmentation needs colour"
        )
    w, h = rig_size
    if image.shape[:2] != (h, w):
        raise VisionError(
            f"{name} image is {image.shape[1]}x{image.shape[0]} but the rig's {name} camera "
            f"is {w}x{h}"
        )
    return image


class HandTracker:
    """Stereo hand tracker (one hand). ``observe(frame) -> HandObservation``.

    Args:
        rig: the calibrated stereo rig of the images.
        config: settings.
        skin: skin model (the shipped default when None).
        model: human hand model for the geometry (default for ``config.side`` and
            ``config.hand_length`` when None).
    """

    def __init__(
        self,
        rig: StereoRig,
        config: TrackerConfig | None = None,
        skin: SkinModel | None = None,
        model: HandModel | None = None,
    ) -> None:
        self.rig = rig
        self.config = cfg = config or TrackerConfig()
        self.model = model or HandModel.default(side=cfg.side, hand_length=cfg.hand_length)
        base = skin or SkinModel.default()
        self.skin = (AdaptiveSkin(base, cfg.skin), AdaptiveSkin(base, cfg.skin))
        self.blobs = StereoBlobTracker(cfg.tracking)
        self.match_config = MatchConfig(method=cfg.method)
        self.tip_filter = PointFilter(5, cfg.filters)
        self.palm_filter = PointFilter(3, cfg.filters)
        self._palm_prev: np.ndarray | None = None
        self._F = np.asarray(rig.fundamental, dtype=np.float64)
        self._sizes = ((rig.left.width, rig.left.height), (rig.right.width, rig.right.height))
        self._tip_radii = np.asarray(self.model.finger_radii, dtype=np.float64)
        self._kernels: dict[int, np.ndarray] = {}
        # boxes of this frame's blobs merged from parts (per view)
        self._grouped: tuple[dict[tuple[int, int, int, int], tuple[int, int, int, int]], ...] = (
            {},
            {},
        )
        self._frames = 0
        self._lo = int(np.ceil(cfg.skin.t_min * 255.0))
        self._hi = int(np.ceil(cfg.skin.t_max * 255.0))
        kp = self.model.forward(self.model.neutral_pose())  # hand frame (identity wrist)
        self._base_y = np.asarray(self.model.base_positions, dtype=np.float64)[:, 1]
        self._base_hand = np.asarray(self.model.base_positions, dtype=np.float64)  # (5, 3)
        self._reach = np.linalg.norm(kp[[4, 8, 12, 16, 20]] - self._base_hand, axis=1)
        from handbridge.hand import JOINT_NAMES

        self._flex_idx = np.array(
            [
                JOINT_NAMES.index(f"{f}_{j}")
                for f in ("index", "middle", "ring", "little")
                for j in ("mcp_flex", "pip")
            ]
        )
        self._tip_line = knuckle_direction(kp[[4, 8, 12, 16, 20]], np.ones(5, bool))
        self._tip_ids_l = np.full(5, -1)
        self._tip_ids_r = np.full(5, -1)
        self._fitter = SilhouetteFitter(rig, self.model, cfg.fit) if cfg.model_fit else None
        self._reset_fit()
        # the generic postures of cold starts and each one's silhouette centre (hand
        # frame: where a cold start meets the blobs); none without a fit
        self._fit_hyp = np.zeros((0, 20))
        self._fit_centres = np.zeros((0, 3))
        if self._fitter is not None:
            self._fit_hyp = self._fitter.hypotheses()
            self._fit_centres = self._fitter.centre_offsets(self._fit_hyp)
        self._blob_turns = _blob_rotations(cfg.fit.cold_rolls)
        # Turns of the palm estimate for cold starts: none, its half turns about each of
        # its axes (a coarse frame's axes may come with the wrong signs: the long axis
        # reversed puts the wrist at the fingers), small turns about them.
        turns = [np.eye(3), np.diag([-1.0, -1.0, 1.0])]
        turns += [np.diag([-1.0, 1.0, -1.0]), np.diag([1.0, -1.0, -1.0])]
        for ax in range(3):
            for sgn in (-1.0, 1.0):
                rv = np.zeros(3)
                rv[ax] = sgn * self.config.fit.cold_turn
                turns.append(cv2.Rodrigues(rv)[0])
        self._cold_turns = turns

    def _reset_fit(self) -> None:
        """Forget every model-fit state: warm starts, held fit, cold-search progress."""
        self._fit_prev: HandPose | None = None
        self._fit_time = -np.inf
        self._fit_older: HandPose | None = None  # the fit before (velocity)
        self._fit_older_time = -np.inf
        self._fit_palette: list[np.ndarray | None] = [None, None]  # background colours
        self._palette_frame = [-1, -1]
        self._fit_wait = 0
        self._fit_fails = 0
        # the last accepted fit, held over a gap as a cold start; the spread cold search
        self._fit_last: HandPose | None = None
        self._fit_last_time = -np.inf
        self._cold_tried: np.ndarray | None = None  # (K,) frame of each start's try
        self._cold_round = 0

    def reset(self) -> None:
        """Forget the track, the filters, the model-fit state and the skin adaptation."""
        self._reset_fit()
        self.blobs.reset()
        self.tip_filter.reset()
        self.palm_filter.reset()
        self._palm_prev = None
        for s in self.skin:
            s.reset()

    # ------------------------------------------------------------------------ per view
    def _blobs(self, k: int, image: np.ndarray) -> list[Blob]:
        cfg = self.config
        h, w = image.shape[:2]
        d = cfg.detect_scale
        small = cv2.resize(image, (w // d, h // d), interpolation=cv2.INTER_NEAREST)
        prob = self.skin[k].probability(small)
        labels, stats, seeded = seeded_components(prob, self._lo, self._hi)
        if cfg.group_parts <= 0.0:
            return blobs_from_components(labels, stats, seeded, cfg.min_hand_area, scale=float(d))
        parts = blobs_from_components(
            labels, stats, seeded, cfg.part_area * cfg.min_hand_area, scale=float(d)
        )
        self._grouped[k].clear()
        blobs = [b for b in parts if b.area >= cfg.min_hand_area]
        if len(parts) >= 2 and blobs:
            merged = self._group(k, image, small, prob, labels, parts)
            if merged:
                # a hand cut into comparable pieces is one blob for tracking
                absorbed = {id(x) for g in merged.values() for x in g[1:]}
                blobs = [merged[id(b)][0] if id(b) in merged else b for b in blobs]
                blobs = [b for b in blobs if id(b) not in absorbed]
        return blobs

    def _group(
        self,
        k: int,
        image: np.ndarray,
        small: np.ndarray,
        prob: np.ndarray,
        labels: np.ndarray,
        parts: list[Blob],
    ) -> dict[int, tuple[Blob, ...]]:
        """Find the skin parts of each hand blob cut off by an object (see
        ``TrackerConfig.group_parts``): ``self._grouped[k]`` maps a blob's box to the
        box around it and its parts.

        A smaller blob is a part of a larger one (of at least ``min_hand_area``) when
        their boxes are within ``group_parts`` times the larger box's longer side and
        the pixels between their centroids that are on neither blob are mostly an
        object: neither skin nor a background colour. Returns, by ``id`` of a hand
        blob with parts of at least ``merge_parts`` of its area, the merged blob
        followed by the parts it absorbed.
        """
        cfg = self.config
        d = float(cfg.detect_scale)
        bg = self._palette(k, image)
        taken = [False] * len(parts)
        out: dict[int, tuple[Blob, ...]] = {}
        for i, big in enumerate(parts):  # largest first
            if taken[i] or big.area < cfg.min_hand_area:
                continue
            taken[i] = True
            group = [big]
            reach = cfg.group_parts * max(big.bbox[2], big.bbox[3])
            for j in range(i + 1, len(parts)):
                b = parts[j]
                if taken[j] or _box_gap(big.bbox, b.bbox) > reach:
                    continue
                s = _GAP_STEPS
                c0 = (np.asarray(big.centroid) - 0.5 * (d - 1.0)) / d
                c1 = (np.asarray(b.centroid) - 0.5 * (d - 1.0)) / d
                uv = np.rint(c0 + s * (c1 - c0)).astype(np.intp)
                hh, ww = labels.shape
                uv[:, 0] = np.clip(uv[:, 0], 0, ww - 1)
                uv[:, 1] = np.clip(uv[:, 1], 0, hh - 1)
                lab = labels[uv[:, 1], uv[:, 0]]
                gap = (lab != big.label) & (lab != b.label)
                if gap.sum() < 2:
                    continue
                px = small[uv[gap, 1], uv[gap, 0]].astype(np.int64) >> 4
                code = px[:, 0] << 8 | px[:, 1] << 4 | px[:, 2]
                obj = (prob[uv[gap, 1], uv[gap, 0]] < self._lo) & ~bg[code]
                if obj.mean() >= 0.6:
                    taken[j] = True
                    group.append(b)
            if len(group) > 1:
                box = _union_box([b.bbox for b in group])
                self._grouped[k][big.bbox] = box
                if sum(b.area for b in group[1:]) >= cfg.merge_parts * big.area:
                    m = _merge_blobs(group)
                    self._grouped[k][m.bbox] = box
                    out[id(big)] = (m, *group[1:])
        return out

    def _palette(self, k: int, image: np.ndarray) -> np.ndarray:
        """(4096,) bool: the background colours of view ``k`` (those of the image
        border, 16 levels per channel, widened by one level; code r*256 + g*16 + b of the
        channels as stored), refreshed every ``adapt_every * 4`` frames."""
        bg = self._fit_palette[k]
        if bg is None or (
            self._frames % (4 * self.config.adapt_every) == 0
            and self._palette_frame[k] != self._frames
        ):
            border = np.concatenate(
                [image[:3, ::4].reshape(-1, 3), image[-3:, ::4].reshape(-1, 3),
                 image[::4, :3].reshape(-1, 3), image[::4, -3:].reshape(-1, 3)]
            )  # fmt: skip
            q = border >> 4
            occ = np.zeros((18, 18, 18), bool)
            occ[q[:, 0] + 1, q[:, 1] + 1, q[:, 2] + 1] = True
            grown = occ.copy()
            for ax in range(3):
                grown |= np.roll(occ, 1, axis=ax) | np.roll(occ, -1, axis=ax)
            bg = np.ascontiguousarray(grown[1:17, 1:17, 1:17]).reshape(-1)
            self._fit_palette[k] = bg
            self._palette_frame[k] = self._frames
        return bg

    def _region(self, k: int, image: np.ndarray, blob: Blob, depth: float) -> _View:
        cfg = self.config
        h, w = image.shape[:2]
        group = self._grouped[k].get(blob.bbox)
        u0, v0, bw, bh = blob.bbox if group is None else group
        m = cfg.roi_margin
        x0, y0 = max(u0 - m, 0), max(v0 - m, 0)
        x1, y1 = min(u0 + bw + m, w), min(v0 + bh + m, h)
        roi = image[y0:y1, x0:x1]
        prob = self.skin[k].probability(roi)
        # the hand: the largest seeded (hysteresis) component in the region
        lab, stats, seeded = seeded_components(prob, self._lo, self._hi)
        seeded[0] = False
        if not seeded.any():
            return _View(blob=blob)
        areas = np.where(seeded, stats[:, cv2.CC_STAT_AREA], -1)
        main = int(np.argmax(areas))
        hand = lab == main
        contour = extract_contour(hand, offset=(x0, y0), step=1.0)
        parts: list[np.ndarray] = []
        whole = None
        if group is not None:
            # the hand cut apart by an object: its other seeded parts join the fit's
            # silhouette, not the tracked contour
            for j in np.flatnonzero(areas >= cfg.part_area * cfg.min_hand_area).tolist():
                if j == main:
                    continue
                part = lab == j
                c = extract_contour(part, offset=(x0, y0), step=1.0)
                if len(c) >= 8:
                    parts.append(c)
                    whole = (hand if whole is None else whole) | part
        view = _View(blob=blob, mask=hand, origin=(x0, y0), parts=parts, whole=whole)
        if len(contour) < 32:
            return view
        contour = resample_count(contour, cfg.contour_points)
        perim = float(np.hypot(*np.diff(np.vstack([contour, contour[:1]]), axis=0).T).sum())
        step = perim / len(contour)
        f = float(self.rig.left.fx if k == 0 else self.rig.right.fx)
        r_px = f * float(self._tip_radii.max()) / max(depth, 0.05)
        view.contour = contour
        view.tips = detect_fingertips(contour, r_px, step, cfg.fingertips)
        view.leaving = blob.touches_border(w, h, cfg.border_margin)
        view.roi = roi
        return view

    def _adapt(self, k: int, roi: np.ndarray, hand: np.ndarray) -> None:
        ker = self._kernel(3)
        # the hand's filled outline: washed-out patches inside it are skin too
        hand8 = np.ascontiguousarray(hand).view(np.uint8)  # 0/1 bytes, no copy
        m8 = hand8.copy()
        cs, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if cs:
            cv2.drawContours(m8, [max(cs, key=cv2.contourArea)], -1, 1, -1)
        inner = cv2.erode(m8, ker, iterations=2).view(bool)  # 0/1 bytes
        outer = cv2.dilate(hand8, ker, iterations=3) == 0
        self.skin[k].update(roi, inner, outer)

    def _kernel(self, radius: int) -> np.ndarray:
        ker = self._kernels.get(radius)
        if ker is None:
            ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
            self._kernels[radius] = ker
        return ker

    def _palm_rim(self, view: _View, depth: float, k: int) -> np.ndarray:
        """(N,) bool: contour samples on the palm (fingers cut away by an opening)."""
        if view.mask is None or len(view.contour) == 0:
            return np.zeros(len(view.contour), bool)
        f = float(self.rig.left.fx if k == 0 else self.rig.right.fx)
        # fingers are at most ~2 tip radii wide: an opening twice that wide removes them
        rad = max(int(np.rint(1.4 * f * float(self._tip_radii.max()) / max(depth, 0.05))), 2)
        small = view.mask[::2, ::2].astype(np.uint8)
        rs = max(rad // 2, 1)
        palm = cv2.morphologyEx(small, cv2.MORPH_OPEN, self._kernel(rs))
        palm = cv2.dilate(palm, self._kernel(1))
        c = view.contour
        uv = ((c - np.asarray(view.origin)) / 2.0).round().astype(int)
        hh, ww = palm.shape
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < ww) & (uv[:, 1] >= 0) & (uv[:, 1] < hh)
        on = np.zeros(len(c), bool)
        on[ok] = palm[uv[ok, 1], uv[ok, 0]] > 0
        return on

    # ---------------------------------------------------------------------- per frame
    def observe(self, frame: StereoFrame) -> HandObservation:
        """Measure the hand in one stereo pair (see the module docstring)."""
        t_start = time.perf_counter()
        self._frames += 1
        timings: dict[str, float] = {}
        cfg = self.config
        side = cfg.side
        t = float(frame.timestamp)
        idx = int(frame.index)
        if frame.left is None and frame.right is None:
            raise VisionError("stereo frame has neither a left nor a right image")
        if frame.left is None or frame.right is None:  # one camera's image did not come
            self.tip_filter.predict(t)
            self.palm_filter.predict(t)
            return HandObservation.no_hand(idx, t, side, ("no_hand", "missing_frame"), timings)
        left = check_image(frame.left, self._sizes[0], "left")
        right = check_image(frame.right, self._sizes[1], "right")
        if abs(float(frame.t_right) - float(frame.t_left)) > cfg.max_skew:
            self.tip_filter.predict(t)
            self.palm_filter.predict(t)
            return HandObservation.no_hand(idx, t, side, ("no_hand", "missing_frame"), timings)

        t0 = time.perf_counter()
        bl = self._blobs(0, left)
        br = self._blobs(1, right)
        timings["skin_blobs"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        pair, new_track, several = self.blobs.step(bl, br, t, self._F)
        timings["tracking"] = time.perf_counter() - t0
        flags: list[str] = []
        if several:
            flags.append("two_hands")
        if pair is None or self.blobs.track is None:
            self.tip_filter.predict(t)
            self.palm_filter.predict(t)
            if self.blobs.track is None:
                self.tip_filter.reset()
                self.palm_filter.reset()
                self._palm_prev = None
                self._fit_prev = None
            timings["total"] = time.perf_counter() - t_start
            return HandObservation.no_hand(idx, t, side, ("no_hand", *flags), timings)
        if new_track:
            flags.append("new_track")
            self.tip_filter.reset()
            self.palm_filter.reset()
            self._palm_prev = None
            self._fit_prev = None
        blob_l, blob_r = bl[pair[0]], br[pair[1]]
        c3 = self.rig.triangulate(
            np.array([blob_l.centroid]), np.array([blob_r.centroid]), "midpoint"
        )[0]
        depth = float(c3[2]) if np.isfinite(c3[2]) and c3[2] > 0.05 else 0.5

        t0 = time.perf_counter()
        vl = self._region(0, left, blob_l, depth)
        vr = self._region(1, right, blob_r, depth)
        timings["contours_tips"] = time.perf_counter() - t0
        if vl.leaving or vr.leaving:
            flags.append("leaving_view")
        if len(vl.contour) == 0 or len(vr.contour) == 0:
            timings["total"] = time.perf_counter() - t_start
            return HandObservation.no_hand(idx, t, side, ("no_hand", *flags), timings)

        t0 = time.perf_counter()
        match = match_contours(vl.contour, vr.contour, self._F, self.match_config)
        timings["matching"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        good = match.valid
        # matched points lie on each other's epipolar lines: the midpoint is optimal
        pairs = (match.left[good], match.right[good]) if good.sum() >= 8 else None
        tips3d, seen, tips_l, tips_r, contour3d = self._tips(vl, vr, match, depth, pairs)
        timings["triangulation"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        tips3d, seen, coarse = self._identify(tips3d, seen, vl, tips_l, tips_r, t, contour3d)
        # palm rim: matched left samples on the palm, with valid 3D
        rim_mask = (
            self._palm_rim(vl, depth, 0)[match.left_index[good]]
            if good.sum()
            else np.zeros(0, bool)
        )
        rim = contour3d[rim_mask] if len(contour3d) else np.zeros((0, 3))
        known = seen | self.tip_filter.initialised
        tips_for_palm = np.where(seen[:, None], tips3d, self.tip_filter.x)
        palm = estimate_palm(
            tips_for_palm,
            known,
            rim,
            self.model.hand_length,
            self._palm_prev,
            cfg.palm,
            self._tip_line,
        )
        if palm.valid and cfg.palm_refine and known[1:].all():
            # the tip line's tilt depends on the flexion: re-estimate it from the IK of
            # this first palm pose, then the palm again
            palm = self._refine_palm(palm, tips_for_palm, known, rim)
        if not palm.valid and coarse is not None:
            pose = np.eye(4)
            pose[:3, :3] = coarse.rotation
            pose[:3, 3] = coarse.centre - coarse.rotation @ (
                np.asarray(cfg.palm.contour_centroid) * self.model.hand_length
            )
            palm = PalmEstimate(pose, 0.2, True)
            flags.append("palm_unreliable")
        timings["palm"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        if palm.valid and palm.confidence >= 0.5:
            seen = seen & self._reachable(tips3d, palm.pose)
        out_tips, out_seen, conf, palm_pose, palm_conf = self._filter(tips3d, seen, palm, t, flags)
        timings["filter"] = time.perf_counter() - t0
        timings["total"] = time.perf_counter() - t_start
        if "leaving_view" in flags:
            palm_conf = min(palm_conf, 0.3)  # a cut silhouette: the palm is not trusted
            if "palm_unreliable" not in flags:
                flags.append("palm_unreliable")
        if self._fitter is not None and "leaving_view" not in flags:
            t0 = time.perf_counter()
            out_tips, out_seen, conf, palm_pose, palm_conf = self._model_fit(
                vl,
                vr,
                (left, right),
                t,
                out_tips,
                out_seen,
                conf,
                palm_pose,
                palm_conf,
                flags,
                contour3d,
            )
            timings["model_fit"] = time.perf_counter() - t0
            timings["total"] = time.perf_counter() - t_start
        views = (
            self._view_data(vl, self._tip_ids_l, out_seen),
            self._view_data(vr, self._tip_ids_r, out_seen),
        )
        confident = palm_conf >= 0.5 and "leaving_view" not in flags and int(out_seen.sum()) >= 3
        # the left view adapts on every adapt_every-th frame, the right one a frame later
        # (with adapt_every >= 2 no frame pays for both)
        turn = [k for k in (0, 1) if (self._frames - k) % cfg.adapt_every == 0]
        if cfg.adapt and confident and turn:
            # learn colours only from a confidently tracked hand (a wrong region learnt
            # as skin would spread)
            t0 = time.perf_counter()
            for k in turn:
                v = vl if k == 0 else vr
                sil = v.silhouette
                if v.roi is not None and sil is not None:
                    self._adapt(k, v.roi, sil)
            timings["adapt"] = time.perf_counter() - t0
            timings["total"] = time.perf_counter() - t_start
        return HandObservation(
            index=idx,
            timestamp=t,
            has_hand=bool(np.isfinite(palm_pose).all()),
            track_id=self.blobs.track.track_id if self.blobs.track else -1,
            side=side,
            tips=out_tips,
            tips_seen=out_seen,
            tips_confidence=conf,
            palm_pose=palm_pose,
            palm_confidence=palm_conf,
            contour3d=contour3d,
            views=views,
            flags=tuple(dict.fromkeys(flags)),
            timings=timings,
        )

    # ---------------------------------------------------------------------- model fit
    def _occluder(
        self, k: int, image: np.ndarray, view: _View, whole: bool = True
    ) -> np.ndarray | None:
        """(h, w) bool: pixels of view ``k``'s region that may hide the hand, or None.

        Non-skin pixels whose colour is not among the background colours (those of the
        image border, 16 levels per channel, widened by one level; refreshed every
        ``adapt_every * 4`` frames) form the occluder, opened so that the hand's own
        anti-aliased rim does not count; computed at half resolution.
        """
        sil = view.silhouette if whole else view.mask
        if view.roi is None or sil is None:
            return None
        fg = _occluder_half(view.roi, sil, self._palette(k, image))
        if fg is None:
            return None
        fg8 = cv2.morphologyEx(fg, cv2.MORPH_OPEN, self._kernel(1))
        if not fg8.any():
            return None
        h, w = sil.shape
        full = cv2.resize(
            fg8, (2 * fg8.shape[1], 2 * fg8.shape[0]), interpolation=cv2.INTER_NEAREST
        )
        return (full[:h, :w] > 0) & ~sil

    def _fit_prediction(self, t: float) -> tuple[HandPose, HandPose] | None:
        """Warm start (constant-velocity prediction) and prior centre (the last fit)."""
        prev = self._fit_prev
        if prev is None or t - self._fit_time > self.config.filters.max_gap:
            return None
        older = self._fit_older
        if older is None or self._fit_time - self._fit_older_time <= 0.0:
            return prev, prev
        ratio = min((t - self._fit_time) / (self._fit_time - self._fit_older_time), 2.0)
        w0, w1 = older.wrist_pose, prev.wrist_pose
        rel = w0[:3, :3].T @ w1[:3, :3]
        rv, _ = cv2.Rodrigues(rel)
        step, _ = cv2.Rodrigues(rv * ratio)
        w = np.eye(4)
        w[:3, :3] = w1[:3, :3] @ step
        w[:3, 3] = w1[:3, 3] + ratio * (w1[:3, 3] - w0[:3, 3])
        lim = np.asarray(self.model.limits, dtype=np.float64)
        q = np.clip(prev.angles + ratio * (prev.angles - older.angles), lim[:, 0], lim[:, 1])
        pred = HandPose(side=prev.side, wrist_pose=w, angles=q)
        return pred, prev

    def _cold_starts(
        self,
        vl: _View,
        vr: _View,
        palm_pose: np.ndarray,
        tips: np.ndarray,
        t: float,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Starts of a cold fit: wrist poses (K, 4, 4) and angles (K, 20), or None.

        A fixed layout (a missing seed is a NaN pose, skipped by the fitter), so that a
        search spread over frames can tell which starts it has tried: the last accepted
        fit (held up to ``fit.hold`` s: its own pose, and its angles at the palm
        estimate), the IK of the tracker's tips at the palm estimate, the palm estimate,
        its half turns about its three axes and six turns of ``fit.cold_turn`` about them
        with the generic postures (a turned estimate whose posture's silhouette centre
        lies more than ``fit.cold_recentre`` from the triangulated blob centroids is
        moved there), and the orientations of a frame whose long axis follows the left
        blob's major axis (`_blob_rotations`: ``fit.cold_rolls`` turns about it both
        ways, and the axis-aligned ones across it) with the generic postures, each
        posture's silhouette centre (`SilhouetteFitter.centre_offsets`) at the
        triangulated blob centroids.
        """
        hyp = self._fit_hyp
        n_h = len(hyp)
        turns = self._cold_turns
        k = 3 + n_h * len(turns) + n_h * len(self._blob_turns)
        poses = np.full((k, 4, 4), np.nan)
        angles = np.zeros((k, 20))
        palm_ok = bool(np.isfinite(palm_pose).all())
        last = self._fit_last
        if last is not None and 0.0 <= t - self._fit_last_time <= self.config.fit.hold:
            poses[0], angles[0] = last.wrist_pose, last.angles
            if palm_ok:
                poses[1], angles[1] = palm_pose, last.angles
        if palm_ok and np.isfinite(tips).all():
            try:
                ik = self.model.inverse(tips, palm_pose)
                poses[2], angles[2] = palm_pose, ik.angles
            except HandbridgeError:
                pass
        c3 = None
        if vl.blob is not None and vr.blob is not None:
            c3 = self.rig.triangulate(
                np.array([vl.blob.centroid]), np.array([vr.blob.centroid]), "midpoint"
            )[0]
            if not (np.isfinite(c3).all() and c3[2] > 0.05):
                c3 = None
        centres = self._fit_centres  # (n_h, 3) each posture's silhouette centre
        i = 3
        for g in turns:
            if palm_ok:
                r = palm_pose[:3, :3] @ g
                w = np.tile(palm_pose, (n_h, 1, 1))
                w[:, :3, :3] = r
                if c3 is not None:
                    # a posture's centre away from the blobs' (a half turn about a short
                    # axis moves it a hand length; a palm held from older frames lags):
                    # the turned orientation, moved to the blobs
                    off = w[:, :3, 3] + centres @ r.T - c3
                    far = np.linalg.norm(off, axis=1) > self.config.fit.cold_recentre
                    w[far, :3, 3] = c3 - centres[far] @ r.T
                poses[i : i + n_h] = w
            angles[i : i + n_h] = hyp
            i += n_h
        if c3 is not None and vl.blob is not None:
            ang = float(vl.blob.ellipse[4])
            z = np.array([np.cos(ang), np.sin(ang), 0.0])
            x = np.array([0.0, 0.0, -1.0])
            base = np.column_stack([x, np.cross(z, x), z])
            for g in self._blob_turns:
                r = base @ g
                poses[i : i + n_h] = np.eye(4)
                poses[i : i + n_h, :3, :3] = r
                poses[i : i + n_h, :3, 3] = c3 - centres @ r.T
                angles[i : i + n_h] = hyp
                i += n_h
        if not np.isfinite(poses).all(axis=(1, 2)).any():
            return None
        return poses, angles

    def _fitter_project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Left and right pixels (N, 2) of left-frame points (N, 3) [m] (the rig's
        model, through the fit's compiled projection: no per-call validation)."""
        if self._fitter is None:
            return self.rig.project(pts)
        return self._fitter.project(pts)

    def _supported(
        self,
        fit_kp: np.ndarray,
        views: tuple[_View, _View],
        occluders: tuple[np.ndarray | None, np.ndarray | None],
    ) -> tuple[np.ndarray, np.ndarray]:
        """(5,) bool each: whether each fitted tip's tip-sphere centre falls on the hand
        mask (within a pixel) in both images (a tip hidden by an object is not
        supported), and whether an occluder pixel lies within ``fit.support_near`` tip
        radii of it in either image (beside an object: `SilhouetteFitter.tip_evidence`
        decides)."""
        d = fit_kp[[4, 8, 12, 16, 20]] - fit_kp[[3, 7, 11, 15, 19]]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        centres = fit_kp[[4, 8, 12, 16, 20]] - d * self._tip_radii[:, None]
        ok = np.ones(5, bool)
        near = np.zeros(5, bool)
        for k, (uv, v, occ) in enumerate(
            zip(self._fitter_project(centres), views, occluders, strict=True)
        ):
            sil = v.silhouette
            if sil is None:
                return np.zeros(5, bool), near
            p = np.nan_to_num(np.rint(uv - np.asarray(v.origin)), nan=-10).astype(np.int64)
            _on_mask(p, sil, ok)
            if occ is not None:
                f = float(self.rig.left.fx if k == 0 else self.rig.right.fx)
                r_m = self.config.fit.support_near * self._tip_radii  # [m]
                rad = np.ceil(f * r_m / np.maximum(centres[:, 2], 0.05))
                _near_occluder(p, occ, rad.astype(np.int64), near)
        return ok, near

    def _cold_step(
        self,
        views: tuple[Silhouette, Silhouette],
        starts: tuple[np.ndarray, np.ndarray],
        tips: np.ndarray,
        measured: np.ndarray,
    ) -> FitResult | None:
        """One frame of the cold search spread over frames: the ``cold_per_frame`` best
        starts not tried in the last ``cold_retry`` frames are refined (the hand moves:
        a start that failed some frames ago may hold now); after ``cold_rounds`` frames
        without an accepted fit it pauses ``cold_wait`` frames and goes on down the
        ranking; with every start recently tried it starts over (after the pause)."""
        fitter = self._fitter
        if fitter is None:
            return None
        poses, angles = starts
        tried = self._cold_tried  # (K,) frame each start was last refined
        if tried is None or len(tried) != len(poses):
            tried = np.full(len(poses), -(2**62), np.int64)
            self._cold_round = 0
        recent = self._frames - tried < self.config.fit.cold_retry
        step = fitter.fit_starts(views, poses, angles, tips, measured, exclude=recent)
        tried[step.refined] = self._frames
        recent[step.refined] = True
        self._cold_tried = tried
        self._cold_round += 1
        if step.fit is None or not step.fit.accepted:
            finite = np.isfinite(poses).all(axis=(1, 2))
            if recent[finite].all():  # all tried: start over from the top of the ranking
                self._cold_tried = None
            if self._cold_round >= self.config.fit.cold_rounds or self._cold_tried is None:
                # a pause, then on down the ranking (the top starts failed already)
                self._cold_round = 0
                self._fit_wait = self.config.fit.cold_wait
        return step.fit

    def _model_fit(
        self,
        vl: _View,
        vr: _View,
        images: tuple[np.ndarray, np.ndarray],
        t: float,
        tips: np.ndarray,
        seen: np.ndarray,
        conf: np.ndarray,
        palm_pose: np.ndarray,
        palm_conf: float,
        flags: list[str],
        contour3d: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """Tips and palm from the silhouette model fit (see ``TrackerConfig.model_fit``).

        Warm-started from a constant-velocity prediction of the last two fits; a tip the
        images do not support (hidden by an object) is never reported as seen from the
        fit: a measured one stays measured, an unmeasured one takes the fit's predicted
        value, flagged not seen. A fit rejected on its rms may pass as a partial fit
        (`SilhouetteFitter.partial`, checked against ``contour3d`` (M, 3) [m], the
        triangulated contour): it fills only unmeasured tips of its fitted fingers and
        an unreliable palm, flagged ``"model_partial"``.
        """
        fitter = self._fitter
        palm_bad = palm_conf < 0.5 or "palm_unreliable" in flags
        mode = self.config.model_fit_mode
        if fitter is None or (seen.all() and not palm_bad and mode != "replace"):
            return tips, seen, conf, palm_pose, palm_conf
        if vl.mask is None or vr.mask is None or len(vl.contour) < 8 or len(vr.contour) < 8:
            return tips, seen, conf, palm_pose, palm_conf
        pred = self._fit_prediction(t)
        starts = None
        if pred is None:
            if self._fit_wait > 0:  # the last cold search failed: wait a few frames
                self._fit_wait -= 1
                return tips, seen, conf, palm_pose, palm_conf
            starts = self._cold_starts(vl, vr, palm_pose, tips, t)
            if starts is None:
                return tips, seen, conf, palm_pose, palm_conf
        n = self.config.fit.contour_samples
        sc = self.config.fit.sdf_scale
        # a cold search fits the hand blob alone (its parts beyond an object count as
        # occluder): on the eval's grasps, starts from the generic postures reach an
        # accepted fit sooner so; warm fits explain the parts too
        whole = pred is not None
        occ = (
            self._occluder(0, images[0], vl, whole),
            self._occluder(1, images[1], vr, whole),
        )
        ml, mr = (vl.silhouette, vr.silhouette) if whole else (vl.mask, vr.mask)
        if ml is None or mr is None:  # pragma: no cover - checked above
            return tips, seen, conf, palm_pose, palm_conf
        views = (
            prepare_silhouette(ml, vl.origin, _outline(vl, whole), n, occ[0], scale=sc),
            prepare_silhouette(mr, vr.origin, _outline(vr, whole), n, occ[1], scale=sc),
        )
        measured = seen & (conf >= 1.0)
        fit: FitResult | None
        if pred is not None:
            if measured.any():  # anchors only where they agree with the prediction
                expect = self.model.forward(pred[0])[[4, 8, 12, 16, 20]]
                measured &= np.linalg.norm(tips - expect, axis=1) <= self.config.fit.anchor_gate
            fit = fitter.fit(
                views, pred[0], warm=True, tips=tips, tips_seen=measured, prior=pred[1]
            )
        elif starts is not None:
            fit = self._cold_step(views, starts, tips, measured)
        else:  # pragma: no cover - a cold frame always has starts here
            return tips, seen, conf, palm_pose, palm_conf
        part = None
        if fit is not None and not fit.accepted and fit.rms_px <= self.config.fit.partial_rms_px:
            part = fitter.partial(fit, views, contour3d)
        partial = part is not None and part.accepted
        if fit is None or not (fit.accepted or partial):
            # a first near miss seeds the next frame's fit (not output); a clear miss or
            # a second one in a row waits (cold fits cost more)
            self._fit_fails += 1
            near = (
                fit is not None
                and bool(fit.rms_px <= self.config.fit.seed_rms_px)
                and self._fit_fails < 2
            )
            self._fit_prev = fit.pose if near and fit is not None else None
            self._fit_older = None
            self._fit_time = t
            return tips, seen, conf, palm_pose, palm_conf
        self._fit_fails = 0
        self._fit_wait = 0
        self._cold_tried = None
        self._cold_round = 0
        self._fit_last, self._fit_last_time = fit.pose, t
        self._fit_older, self._fit_older_time = self._fit_prev, self._fit_time
        self._fit_prev = fit.pose
        self._fit_time = t
        support, beside = self._supported(fit.keypoints, (vl, vr), occ)
        if beside.any():  # a tip next to an object: only where the outline shows it
            # (the fit cannot tell a finger behind the object from one curled in front
            # of the palm; the outline and the stereo depth can)
            support &= ~beside | fitter.tip_evidence(fit.keypoints, views, contour3d)
        crossed = _crossed_fingers(fit.keypoints, fit.pose.wrist_pose, self.config.fit.cross_tol)
        if crossed.any():
            # neighbouring fingers swapped (e.g. ring and little around a held cylinder:
            # the outline fits either way): neither tip is seen, and the next warm start
            # takes their abductions at zero (the prior then pulls them apart)
            support &= ~crossed
            q = fit.pose.angles.copy()
            q[4 * np.flatnonzero(crossed)] = 0.0
            self._fit_prev = HandPose(side=fit.pose.side, wrist_pose=fit.pose.wrist_pose, angles=q)
            self._fit_older = None
        if part is not None and partial:
            # a partial fit (a hand partly hidden): only its fitted fingers, only where
            # the tracker measured nothing; its palm only for an unreliable one
            support &= part.fingers
            mode = "fill"
            flags.append("model_partial")
        fill = (np.ones(5, bool) if mode == "replace" else ~seen) & support
        # a tip the images do not show (hidden by the object) keeps the fit's value,
        # which the silhouette and the occluder still bound, flagged not seen
        hidden = ~seen & ~fill
        fit_tips = fit.tips
        if self.config.fit.blind_synergy and hidden[1:].any() and support[1:].any():
            # a hidden finger no contour point belongs to (its pose is not observed at
            # all: behind a held object) is predicted like the fingers seen: fingers
            # close together in a grasp; the fit itself warm-starts the next frame
            _, count = fitter.part_residuals(fit.keypoints, views)
            blind = hidden & (count[:5].max(axis=1) == 0)
            if blind[1:].any():
                q = _synergy_angles(fit.pose.angles, blind, support)
                pose = HandPose(side=fit.pose.side, wrist_pose=fit.pose.wrist_pose, angles=q)
                fit_tips = self.model.forward(pose)[[4, 8, 12, 16, 20]]
        tips = np.where((fill | hidden)[:, None], fit_tips, tips)
        conf = np.where(fill, MODEL_FIT_CONFIDENCE, np.where(hidden, MODEL_HIDDEN_CONFIDENCE, conf))
        seen = seen | fill
        if fill.any() or palm_bad or mode != "fill":
            flags.append("model_fitted")
        if palm_bad or mode != "fill":
            palm_pose = fit.pose.wrist_pose.copy()
            palm_conf = MODEL_FIT_CONFIDENCE
            if "palm_unreliable" in flags:
                flags.remove("palm_unreliable")
        if seen.all() and "predicted" in flags:
            flags.remove("predicted")
        elif not seen.all() and "predicted" not in flags:
            flags.append("predicted")
        return tips, seen, conf, palm_pose, palm_conf

    # ---------------------------------------------------------------------- tips
    def _tips(
        self,
        vl: _View,
        vr: _View,
        match: ContourMatch,
        depth: float,
        pairs: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Link left and right tip candidates and triangulate them.

        ``pairs`` (left (M, 2), right (M, 2) [px]) are matched contour points,
        triangulated in the same call (one call costs less than two).

        Returns (K, 3) tips, (K,) bool valid, (K,) left and (K,) right candidate indices,
        K = number of left candidates (unordered identities), and the (M, 3) [m]
        triangulated contour points ((0, 3) without ``pairs``).
        """
        tl, tr = vl.tips, vr.tips
        k = len(tl.samples)
        out = np.full((k, 3), np.nan)
        valid = np.zeros(k, bool)
        link_r = np.full(k, -1)
        pl = pairs[0] if pairs is not None else np.zeros((0, 2))
        pr = pairs[1] if pairs is not None else np.zeros((0, 2))

        def contour_only() -> np.ndarray:
            if len(pl) == 0:
                return np.zeros((0, 3))
            return self.rig.triangulate(pl, pr, "midpoint")

        if k == 0 or len(tr.samples) == 0:
            return out, valid, np.arange(k), link_r, contour_only()
        n = len(vr.contour)
        # via the contour correspondence (left tip sample -> matched right sample) and
        # the epipolar distance of the circle centres as a second opinion
        order = np.argsort(match.left_index)
        cost = tip_link_cost(
            match.left_index[order],
            match.right_index[order],
            tl.samples,
            tr.samples,
            n,
            _lines(self._F, tl.centre),
            tr.centre,
            self.config.tip_link_tolerance,
        )
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] < 1e9:
                link_r[r] = c
        ok = link_r >= 0
        if not ok.any():
            return out, valid, np.arange(k), link_r, contour_only()
        il = np.flatnonzero(ok)
        ir = link_r[ok]
        # tip-sphere centres and, behind them, points on the finger axes (for the
        # direction along which the tip radius is added), in one triangulation
        axis_l = tl.centre[il] - tl.direction[il] * 3.0 * tl.radius[il, None]
        axis_r = tr.centre[ir] - tr.direction[ir] * 3.0 * tr.radius[ir, None]
        both = self.rig.triangulate(
            np.vstack([tl.centre[il], axis_l, pl]),
            np.vstack([tr.centre[ir], axis_r, pr]),
            "midpoint",
        )
        m = len(il)
        centres, axes, contour3d = both[:m], both[m : 2 * m], both[2 * m :]
        d3 = centres - axes
        d3 /= np.maximum(np.linalg.norm(d3, axis=1, keepdims=True), 1e-9)
        out[il] = centres + d3 * float(np.mean(self._tip_radii[1:]))
        out[il, :] = np.where(np.isfinite(out[il]), out[il], np.nan)
        valid[il] = np.isfinite(out[il]).all(axis=1)
        # tips at the image border are cut: do not trust them
        for (w, h), view, sel in ((self._sizes[0], vl, il), (self._sizes[1], vr, ir)):
            c = view.tips.apex[sel]
            mrg = self.config.border_margin + 2
            bad = (
                (c[:, 0] < mrg)
                | (c[:, 1] < mrg)
                | (c[:, 0] > w - 1 - mrg)
                | (c[:, 1] > h - 1 - mrg)
            )
            valid[il[bad]] = False
        # the depth must agree with the hand's
        valid &= np.abs(np.nan_to_num(out[:, 2], nan=-1.0) - depth) < 0.25
        return out, valid, np.arange(k), link_r, contour3d

    def _identify(
        self,
        tips3d: np.ndarray,
        valid: np.ndarray,
        vl: _View,
        tips_l: np.ndarray,
        tips_r: np.ndarray,
        t: float,
        contour3d: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, CoarseFrame | None]:
        """Put the measured tips in FINGERS order: (5, 3), (5,) seen, and the coarse
        frame when it was needed."""
        out = np.full((5, 3), np.nan)
        seen = np.zeros(5, bool)
        pred = self.tip_filter.predict(t) if self.config.filter_tips else self.tip_filter.x.copy()
        # identities by prediction only from fresh predictions (measured within the
        # filter's max_gap): a tip held where it was lost long ago would capture
        # whatever candidate comes near it (a neighbouring finger of a turned hand)
        have_pred = self.tip_filter.initialised & (
            t - self.tip_filter.last <= self.config.filters.max_gap
        )
        k = len(tips3d)
        five = order_five(vl.tips.samples, len(vl.contour)) if k == 5 else None
        if five is not None and valid[five].sum() >= 4:
            out[:] = tips3d[five]
            seen[:] = valid[five]
            self._tip_ids_l = five
            self._tip_ids_r = tips_r[five]
            self._tip_identity = "order"
            o, sn = self._swap_if_needed(out, seen)
            return o, sn, None
        # fewer tips: identities from the predicted (filtered) 3D tips
        use = np.flatnonzero(valid)
        self._tip_ids_l = np.full(5, -1)
        self._tip_ids_r = np.full(5, -1)
        coarse = coarse_frame(contour3d, tips3d[use], self.config.side, self.model.hand_length)
        if len(use) == 0:
            return out, seen, coarse
        if not have_pred.any():
            # identities from the coarse frame only when asked, and when the thumb
            # anchors them (off by default: on occluded hands it names wrong points)
            if (
                not self.config.coarse_identities
                or coarse is None
                or coarse.thumb < 0
                or len(use) < 3
            ):
                return out, seen, coarse
            ids = identify_by_frame(tips3d[use], coarse, self._base_y)
            for r, c in enumerate(ids.tolist()):
                if c >= 0 and not seen[c]:
                    out[c] = tips3d[use[r]]
                    seen[c] = True
                    self._tip_ids_l[c] = use[r]
                    self._tip_ids_r[c] = tips_r[use[r]]
            return out, seen, coarse
        p = np.where(have_pred[:, None], pred, 1e3)
        d = np.linalg.norm(tips3d[use][:, None, :] - p[None, :, :], axis=2)
        cost = np.where(d <= self.config.max_tip_jump, d, 1e9)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] < 1e9:
                out[c] = tips3d[use[r]]
                seen[c] = True
                self._tip_ids_l[c] = use[r]
                self._tip_ids_r[c] = tips_r[use[r]]
        return out, seen, coarse

    def _refine_palm(
        self, palm: PalmEstimate, tips: np.ndarray, known: np.ndarray, rim: np.ndarray
    ) -> PalmEstimate:
        """The palm again, with the tip-line tilt of its own IK pose (flexed fingers)."""
        cfg = self.config
        try:
            ik = self.model.inverse(tips, palm.pose)
        except HandbridgeError:
            return palm
        if float(np.mean(ik.angles[self._flex_idx])) < cfg.palm_refine_flexion:
            return palm  # an open hand: the neutral tip line holds
        kp = self.model.forward_hand(ik.angles)
        line = knuckle_direction(kp[[4, 8, 12, 16, 20]], np.ones(5, bool))
        again = estimate_palm(
            tips, known, rim, self.model.hand_length, self._palm_prev, cfg.palm, line
        )
        return again if again.valid else palm

    def _reachable(self, tips: np.ndarray, palm_pose: np.ndarray) -> np.ndarray:
        """(5,) bool: each tip within its finger's reach of its base (plausibility)."""
        base = palm_pose[:3, :3] @ self._base_hand.T + palm_pose[:3, 3:4]  # (3, 5)
        d = np.linalg.norm(tips - base.T, axis=1)
        return np.nan_to_num(d, nan=np.inf) <= 1.35 * self._reach  # gross errors only

    def _swap_if_needed(self, tips: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The contour order gives thumb..little or its reverse only by the gap rule; the
        filtered tips break the tie when the gap rule disagrees with them."""
        if not self.tip_filter.initialised.all():
            return tips, seen
        pred = self.tip_filter.x
        fwd = np.nansum(np.linalg.norm(tips - pred, axis=1)[seen])
        rev = np.nansum(np.linalg.norm(tips[::-1] - pred, axis=1)[seen[::-1]])
        if rev < 0.5 * fwd:
            self._tip_ids_l = self._tip_ids_l[::-1]
            self._tip_ids_r = self._tip_ids_r[::-1]
            return tips[::-1].copy(), seen[::-1].copy()
        return tips, seen

    def _filter(
        self, tips: np.ndarray, seen: np.ndarray, palm: PalmEstimate, t: float, flags: list[str]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        cfg = self.config
        conf = np.where(seen, 1.0, 0.0)
        if cfg.filter_tips:
            accepted = self.tip_filter.update(tips, seen)
            out = self.tip_filter.x.copy()
            conf = np.where(accepted, 1.0, np.where(self.tip_filter.initialised, 0.3, 0.0))
            seen = accepted
        else:
            out = tips.copy()
        if not seen.all():
            flags.append("predicted")
        length = 0.5 * cfg.hand_length
        self.palm_filter.predict(t)
        if palm.valid and palm.confidence < 0.5 and self.palm_filter.initialised.all():
            # a coarse palm does not overwrite a filtered measured one: predict instead
            palm = PalmEstimate(palm.pose, 0.0, False)
        if palm.valid:
            pts = frame_points(palm.pose, length)
            if cfg.filter_tips:
                acc = self.palm_filter.update(pts, np.ones(3, bool))
                if acc.all():
                    pose = frame_from_points(self.palm_filter.x)
                else:
                    pose = palm.pose
                    self.palm_filter.reset()
                    self.palm_filter.time = t
                    self.palm_filter.update(pts, np.ones(3, bool))
            else:
                pose = palm.pose
            self._palm_prev = pose
            return out, seen, conf, pose, float(palm.confidence)
        if "palm_unreliable" not in flags:
            flags.append("palm_unreliable")
        if self.palm_filter.initialised.all():
            pose = frame_from_points(self.palm_filter.x)
            self._palm_prev = pose
            return out, seen, conf, pose, 0.0
        return out, seen, conf, np.full((4, 4), np.nan), 0.0

    @staticmethod
    def _view_data(view: _View, ids: np.ndarray, seen: np.ndarray) -> ViewData:
        """2D data of one view; ``ids`` (5,) is each finger's candidate index in it."""
        tips = np.full((5, 2), np.nan)
        ell = view.blob.ellipse if view.blob is not None else np.full(5, np.nan)
        n = len(view.tips.samples)
        for f, i in enumerate(np.asarray(ids, dtype=int).tolist()):
            if 0 <= i < n:
                tips[f] = view.tips.apex[i]
        return ViewData(view.contour, tips, np.isfinite(tips).all(axis=1) & seen, ell)


def _synergy_angles(q: np.ndarray, blind: np.ndarray, shown: np.ndarray) -> np.ndarray:
    """(20,) joint angles [rad] ``q`` with every ``blind`` (5,) bool finger (index..little;
    the thumb never) given the mean flexion (mcp, pip, dip) of the ``shown`` (5,) bool
    fingers (index..little) and zero abduction; unchanged without a shown finger."""
    out = np.array(q, dtype=np.float64)
    src = [f for f in range(1, 5) if shown[f]]
    if not src:
        return out
    flex = np.mean([out[4 * f + 1 : 4 * f + 4] for f in src], axis=0)
    for f in range(1, 5):
        if blind[f]:
            out[4 * f] = 0.0
            out[4 * f + 1 : 4 * f + 4] = flex
    return out


def _crossed_fingers(kp: np.ndarray, wrist: np.ndarray, tol: float) -> np.ndarray:
    """(5,) bool: the fingers (index..little; the thumb never) of keypoints ``kp``
    (21, 3) [m] whose tip lies across a neighbour's by more than ``tol`` [m] along the
    palm's width (hand frame y of ``wrist`` (4, 4)): in the other order than their
    knuckles."""
    kh = (kp - wrist[:3, 3]) @ wrist[:3, :3]
    mcp = kh[[5, 9, 13, 17], 1]
    tip = kh[[8, 12, 16, 20], 1]
    out = np.zeros(5, bool)
    for f in range(3):
        s = np.sign(mcp[f] - mcp[f + 1])
        if s * (tip[f] - tip[f + 1]) < -tol:
            out[f + 1] = out[f + 2] = True
    return out


@njit
def _on_mask(p: np.ndarray, mask: np.ndarray, ok: np.ndarray) -> None:
    """One view's part of `HandTracker._supported`, in place on ``ok`` (5,) bool: a tip
    stays supported when one of the 3x3 pixels around its tip-sphere centre ``p``
    (5, 2) int64 (region pixels, u, v) is on ``mask`` (h, w) bool."""
    h, w = mask.shape
    for i in range(len(ok)):
        hit = False
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                x, y = p[i, 0] + dx, p[i, 1] + dy
                if 0 <= x < w and 0 <= y < h and mask[y, x]:
                    hit = True
        ok[i] = ok[i] and hit


@njit
def _near_occluder(p: np.ndarray, occ: np.ndarray, rad: np.ndarray, near: np.ndarray) -> None:
    """One view's occluder part of `HandTracker._supported`, in place on ``near`` (5,)
    bool: set where a pixel of ``occ`` (h, w) bool lies in the square of half-side
    ``rad`` (5,) [px] about the tip-sphere centre ``p`` (5, 2) int64 (region pixels;
    the square clipped to the region)."""
    oh, ow = occ.shape
    for i in range(len(near)):
        if near[i]:
            continue
        x0, y0, r = p[i, 0], p[i, 1], rad[i]
        ya, yb = min(max(y0 - r, 0), oh), min(max(y0 + r + 1, 0), oh)
        xa, xb = min(max(x0 - r, 0), ow), min(max(x0 + r + 1, 0), ow)
        for y in range(ya, yb):
            for x in range(xa, xb):
                if occ[y, x]:
                    near[i] = True
                    break
            if near[i]:
                break


@njit
def _occluder_cells(roi: np.ndarray, mask: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """(ceil(h/2), ceil(w/2)) uint8: 1 where the even-indexed pixel of ``roi`` (h, w, 3)
    uint8 has a colour (16 levels per channel, code r*256 + g*16 + b) that ``bg``
    (4096,) bool does not mark as background and is not on ``mask`` (h, w) bool."""
    h, w = mask.shape
    out = np.zeros(((h + 1) // 2, (w + 1) // 2), np.uint8)
    for y in range(0, h, 2):
        for x in range(0, w, 2):
            if mask[y, x]:
                continue
            code = (
                (np.int64(roi[y, x, 0]) >> 4) << 8
                | (np.int64(roi[y, x, 1]) >> 4) << 4
                | np.int64(roi[y, x, 2]) >> 4
            )
            if not bg[code]:
                out[y // 2, x // 2] = 1
    return out


def _occluder_half(roi: np.ndarray, mask: np.ndarray, bg: np.ndarray) -> np.ndarray | None:
    """Half-resolution occluder candidates of a region (see `_occluder_cells`), or None
    when there are none."""
    fg = _occluder_cells(roi, mask, bg)
    return fg if cv2.countNonZero(fg) else None


def _outline(view: _View, whole: bool = True) -> np.ndarray:
    """(N, 2) [px] the hand's silhouette contour for the fit: the tracked contour
    followed (with ``whole``) by those of the parts cut off by an object (each
    closed)."""
    if not view.parts or not whole:
        return view.contour
    return np.concatenate([view.contour, *view.parts])


def _box_gap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
    """Gap [px] between two boxes (u0, v0, w, h): the larger of the horizontal and
    vertical gaps, 0 when they overlap."""
    gx = max(b[0] - (a[0] + a[2]), a[0] - (b[0] + b[2]), 0)
    gy = max(b[1] - (a[1] + a[3]), a[1] - (b[1] + b[3]), 0)
    return float(max(gx, gy))


def _union_box(boxes: list[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
    """The box (u0, v0, w, h) [px] around boxes (u0, v0, w, h)."""
    u0 = min(b[0] for b in boxes)
    v0 = min(b[1] for b in boxes)
    u1 = max(b[0] + b[2] for b in boxes)
    v1 = max(b[1] + b[3] for b in boxes)
    return (u0, v0, u1 - u0, v1 - v0)


def _merge_blobs(blobs: list[Blob]) -> Blob:
    """One blob with the pixel moments of the union of ``blobs`` (disjoint pixels),
    the box around them all and the first blob's label."""
    area = sum(b.area for b in blobs)
    c = np.sum([np.asarray(b.centroid) * b.area for b in blobs], axis=0) / area  # (2,)
    cov = np.zeros((2, 2))
    for b in blobs:
        ca, sa = np.cos(b.angle), np.sin(b.angle)
        r = np.array([[ca, -sa], [sa, ca]])
        own = r @ np.diag([(0.5 * b.a) ** 2, (0.5 * b.b) ** 2]) @ r.T  # a = 2 sqrt(l1)
        dc = np.asarray(b.centroid) - c
        cov += b.area * (own + np.outer(dc, dc))
    (cu, cv), a, bb, ang = ellipse_from_moments(
        area, area * c[0], area * c[1], cov[0, 0], cov[1, 1], cov[0, 1]
    )
    return Blob(area, (cu, cv), a, bb, ang, _union_box([b.bbox for b in blobs]), blobs[0].label)


def _lines(f: np.ndarray, pts: np.ndarray) -> np.ndarray:
    from handbridge.vision.matching import epipolar_lines

    return epipolar_lines(f, pts)
