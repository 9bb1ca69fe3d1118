"""Model-based refinement: fit the capsule hand model to both hand silhouettes.

Where the contour-curvature tracker measures no fingertips (fingers touching, a fist, a
hand seen edge-on), the hand model can still be fitted to what both cameras see. The fit
optimises the wrist pose (hand_to_left, 6 DOF) and 15 free joint angles (per finger
abduction, flexion and the middle joint; the distal joint follows the model's coupling)
so that, in each image,

- points along every projected bone axis and on the palm lie inside the hand mask, at
  least ``inside_margin`` of their projected radius from its edge (residual: the signed
  distance transform of the mask sampled bilinearly at the projected point, one-sided;
  pixels marked as a possible occluder count as inside, so a finger hidden behind an
  object is not pushed out of it),
- every (sub-sampled) silhouette contour point lies on the projected surface of some
  primitive (residual: min over the projected capsules of the point-to-segment distance
  minus the capsule's projected radius, signed; contour points on an occluder's edge
  are left out),

plus weak priors toward the initial (predicted) pose and, where the tracker measured some
tips, 3D residuals to those tips (``tip_sigma`` in a warm fit, where the tracker keeps
only tips within ``anchor_gate`` of the prediction; the stronger ``cold_tip_sigma`` in
a cold search, where they guide the generic postures). The silhouette residuals take a Cauchy loss
(``loss_scale_px``) so that a stretch of contour the model cannot explain (an object
edge, a skin-coloured background patch) does not drag the whole hand.

The solver is a small Levenberg-Marquardt with box bounds on the angles, compiled with
numba (`handbridge.jit.njit`): one kernel returns the residuals and their Jacobian
(analytic in the image terms, forward differences of the cheap model geometry), so a
warm-started fit of ``max_nfev`` iterations costs well under a millisecond. A warm fit
still above ``search_rms_px`` tries a grid of angles finger by finger (fixes e.g. a thumb
caught on the wrong side); above ``restart_rms_px`` a cold retry follows: the generic
postures (`SilhouetteFitter.hypotheses`: four flexions, three of them also with the
thumb opposed) at the start and at its half turn about the hand's long axis, ranked by
their starting cost, ``cold_per_frame`` refined. Without a previous fit, `fit_starts`
runs one step of a cold search spread over frames: the caller's starts (the tracker's:
last fit, IK of its tips, palm estimate and turns of it, ``cold_rolls`` turns about the
blob's long axis both ways and the other axis-aligned orientations of the blob frame,
each posture's silhouette centre, `SilhouetteFitter.centre_offsets`, at the
triangulated blob centroids) ranked by their starting cost on every
``screen_stride``-th contour point, the best ``cold_per_frame`` not yet tried refined,
so that no frame spends more than ~15 ms.
The signed distance is sampled on a half-resolution grid (``sdf_scale``), the contour
term at full resolution. Fits above ``max_rms_px`` are rejected (nothing output) unless
they pass as partial fits of a hand partly hidden by an object (`SilhouetteFitter.partial`:
rms within ``partial_rms_px``, the palm's contour points fitted, the triangulated contour
on the model's surface): then only the palm and the fingers whose own contour points fit
are used. Beside an object a fitted tip counts as seen only where it forms the hand's
own outline and the triangulated contour agrees (`SilhouetteFitter.tip_evidence`). The
capsule geometry follows the hand model (the same keypoints, ``finger_radii``,
``palm_half_thickness``); segment radii use the renderer's documented ratios as plain
numbers (the vision stage never imports the renderer).

Fitted tips are estimates, not measurements: the tracker reports them with
`MODEL_FIT_CONFIDENCE` (measured tips have 1.0, Kalman-held ones 0.3; fitted tips that the
images do not support, `MODEL_HIDDEN_CONFIDENCE`, flagged not seen) and a timing key
``"model_fit"``. Units: metres, radians, pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import HandModel, HandPose
from handbridge.jit import njit
from handbridge.stereo import StereoRig
from handbridge.stereo.camera import distort_point

MODEL_FIT_CONFIDENCE: float = 0.5
"""tips_confidence of a tip (and palm_confidence of a palm) taken from the model fit."""

MODEL_HIDDEN_CONFIDENCE: float = 0.2
"""tips_confidence of a fitted tip that the images do not support (hidden by an object):
a prediction, reported with ``tips_seen`` False."""

SEGMENT_RADIUS_SCALE = (1.25, 1.12, 1.0)
"""Proximal, middle, distal capsule radius as a multiple of the finger's tip radius."""

THUMB_METACARPAL_SCALE = 1.45
"""The thumb's CMC-MCP capsule (and the thenar capsule) radius / thumb tip radius."""

_TIPS = np.array([4, 8, 12, 16, 20])
_FREE = np.array([4 * f + j for f in range(5) for j in range(3)])  # (15,) free angles
_COUPLED = np.array([4 * f + 3 for f in range(5)])  # dip / thumb ip
_DRIVER = np.array([4 * f + 2 for f in range(5)])  # pip / thumb mcp


@dataclass(frozen=True)
class ModelFitConfig:
    """Settings of the silhouette fit.

    Attributes:
        max_nfev: Levenberg-Marquardt iterations (Jacobians) per warm-started fit.
        first_nfev: iterations per hypothesis of a cold fit (no usable previous fit).
        contour_samples: silhouette contour points per view used as residuals.
        axis_samples: points per finger capsule axis for the inside-the-mask term.
        inside_margin: an axis point should lie this fraction of its projected radius
            inside the mask edge.
        inside_weight, contour_weight: residual weights (both terms in px).
        angle_sigma: [rad] prior toward the initial (previous) joint angles.
        rotation_sigma: [rad], translation_sigma: [m] prior toward the initial wrist pose.
        tip_sigma: [m] of the residual to a measured 3D tip in a warm-started fit (the
            prediction is close: the silhouette decides, a contour tip on a knuckle
            does not pull the finger).
        cold_tip_sigma: [m] the same in a cold fit (the measured tips guide the search
            from generic postures toward the hand's).
        max_rms_px: a fit whose rms silhouette residual exceeds this is rejected (good
            fits on clean silhouettes reach 0.1-0.2 px; wrong local minima 0.3-2 px).
        seed_rms_px: a rejected fit up to this rms still warm-starts the next frame
            (it is not output).
        restart_rms_px: a warm-started fit worse than this is retried from the generic
            postures (as without a previous fit) and the better fit kept.
        search_rms_px: a warm fit worse than this tries, finger by finger, a grid of
            flexion (and for the thumb abduction) values with the rest of the hand kept,
            one batched evaluation; the better variants are combined and refined.
        cold_wait: frames to wait after a rejected cold fit before trying cold again
            (a cold fit costs ``(cold_keep + 2) * first_nfev`` iterations).
        loss_scale_px: [px] scale of the Cauchy loss on the silhouette residuals
            (0: plain least squares).
        cold_keep: a cold fit refines this many of its starts (those of lowest
            starting cost), which bounds its cost.
        cold_per_frame: starts refined per frame by a cold search spread over frames
            (`SilhouetteFitter.fit_starts`), and by the cold retry of a failed warm fit.
        cold_rounds: frames a spread cold search goes on (down the ranking of its
            starts) before it waits ``cold_wait`` frames.
        cold_retry: frames after which a start the spread cold search refined without
            success may be refined again (the tracker's search; the hand has moved).
        hold: [s] the tracker keeps the last accepted fit this long as a cold start
            (its pose, and its angles at the palm estimate) after the fit is lost.
        cold_turn: [rad] the tracker's cold starts include the palm estimate turned by
            this about each of its axes.
        cold_rolls: the tracker's cold starts from the blob turn the hand this many
            times (evenly) about the blob's long axis, both ways along it.
        cold_recentre: [m] a palm estimate whose hand centre lies further than this from
            the triangulated blob centroids (a palm held from older frames) seeds the
            cold starts with its orientation only, moved to the blob.
        polish_rms_px: a cold fit runs the finger search only up to this rms.
        screen_stride: candidates (cold starts, finger grid values) are ranked on every
            ``screen_stride``-th contour point (cheaper; refinement uses all).
        sdf_scale: image pixels per cell of the signed distance grid (1 or 2; see
            `prepare_silhouette`).
        partial_rms_px: a fit rejected on ``max_rms_px`` but within this rms may still
            count as a partial fit (`SilhouetteFitter.partial`): a hand partly hidden by
            an object, whose palm fits and some fingers do not (0: never).
        partial_palm_rms_px: a partial fit's palm contour residuals must be within
            this rms [px] in both views.
        partial_depth: [m] the median distance of the triangulated contour points to
            the fitted model's surface must be within this (a mirrored or turned hand
            can fit the outlines about as well, not their depth).
        part_rms_px, part_points: a partial fit's finger counts as fitted when at least
            ``part_points`` contour points of each view are nearest to it and their
            rms is within ``part_rms_px``.
        support_px, support_points, support_depth: a fitted tip next to an object
            counts as seen only where it forms the hand's outline: ``support_points``
            outline points within ``support_px`` [px] of it in both views, and the
            triangulated contour near it within ``support_depth`` [m] of its surface
            (`SilhouetteFitter.tip_evidence`). "Next to an object": an occluder pixel
            within ``support_near`` tip radii (about a finger's length) of the tip in
            either view (farther tips need only lie on the hand masks).
        anchor_gate: [m] a warm-started fit takes a measured tip as an anchor only
            within this of the predicted tip (a contour tip on a knuckle is left out).
        cross_tol: [m] the tracker reports neither tip of two neighbouring fingers
            whose fitted tips lie across each other by more than this along the palm's
            width (the other order than their knuckles: fingers do not cross), and
            warm-starts them from zero abduction.
        blind_synergy: the tracker predicts a hidden finger (index..little) that no
            contour point belongs to in either view (its pose is not observed at all,
            e.g. behind a held cylinder) with the mean flexion of the fingers seen in
            that frame and zero abduction (fingers close together in a grasp), not
            with the fit's unconstrained angles; the fit itself warm-starts the next
            frame.
    """

    max_nfev: int = 8
    first_nfev: int = 10
    contour_samples: int = 64
    axis_samples: int = 3
    inside_margin: float = 0.5
    inside_weight: float = 1.0
    contour_weight: float = 1.0
    angle_sigma: float = 0.6
    rotation_sigma: float = 0.5
    translation_sigma: float = 0.05
    tip_sigma: float = 0.01
    cold_tip_sigma: float = 0.004
    anchor_gate: float = 0.003
    cross_tol: float = 0.005
    blind_synergy: bool = True
    max_rms_px: float = 0.5
    seed_rms_px: float = 2.0
    restart_rms_px: float = 0.6
    cold_wait: int = 5
    search_rms_px: float = 0.2
    loss_scale_px: float = 0.0
    cold_keep: int = 4
    cold_per_frame: int = 4
    cold_rounds: int = 8
    cold_retry: int = 10
    hold: float = 2.0
    cold_turn: float = 0.5
    cold_rolls: int = 12
    cold_recentre: float = 0.03
    screen_stride: int = 3
    polish_rms_px: float = 1.0
    sdf_scale: int = 2
    partial_rms_px: float = 1.0
    partial_palm_rms_px: float = 0.7
    partial_depth: float = 0.001
    part_rms_px: float = 0.5
    part_points: int = 3
    support_px: float = 1.0
    support_points: int = 2
    support_depth: float = 0.003
    support_near: float = 8.0

    def __post_init__(self) -> None:
        if not (
            self.support_px > 0.0
            and self.support_points >= 1
            and self.support_depth > 0.0
            and self.support_near >= 0.0
            and self.anchor_gate > 0.0
            and self.cross_tol >= 0.0
            and isinstance(self.blind_synergy, bool)
        ):
            raise ConfigError(
                f"support_px > 0, support_points >= 1, support_depth > 0, support_near "
                f">= 0, anchor_gate > 0, cross_tol >= 0 and a bool blind_synergy needed, "
                f"got {self.support_px}, {self.support_points}, {self.support_depth}, "
                f"{self.support_near}, {self.anchor_gate}, {self.cross_tol}, "
                f"{self.blind_synergy!r}"
            )
        if self.cold_rolls < 4:
            raise ConfigError(f"cold_rolls must be >= 4, got {self.cold_rolls}")
        if self.cold_retry < 1 or self.cold_recentre <= 0.0:
            raise ConfigError(
                f"cold_retry must be >= 1 and cold_recentre > 0, got {self.cold_retry}, "
                f"{self.cold_recentre}"
            )
        if not (
            self.partial_rms_px >= 0.0
            and self.partial_palm_rms_px > 0.0
            and self.partial_depth > 0.0
            and self.part_rms_px > 0.0
            and self.part_points >= 1
        ):
            raise ConfigError(
                f"partial_rms_px >= 0, partial_palm_rms_px > 0, partial_depth > 0, "
                f"part_rms_px > 0 and part_points >= 1 needed, got {self.partial_rms_px}, "
                f"{self.partial_palm_rms_px}, {self.partial_depth}, {self.part_rms_px}, "
                f"{self.part_points}"
            )
        if self.cold_keep < 1 or self.cold_per_frame < 1 or self.cold_rounds < 1:
            raise ConfigError(
                f"cold_keep, cold_per_frame and cold_rounds must be >= 1, got "
                f"{self.cold_keep}, {self.cold_per_frame}, {self.cold_rounds}"
            )
        if self.sdf_scale not in (1, 2):
            raise ConfigError(f"sdf_scale must be 1 or 2, got {self.sdf_scale!r}")
        if self.max_nfev < 1 or self.first_nfev < 1:
            raise ConfigError(
                f"max_nfev and first_nfev must be >= 1, got {self.max_nfev}, {self.first_nfev}"
            )
        if self.contour_samples < 8 or self.axis_samples < 2:
            raise ConfigError(
                f"contour_samples >= 8 and axis_samples >= 2 needed, got "
                f"{self.contour_samples}, {self.axis_samples}"
            )
        for name in (
            "angle_sigma",
            "rotation_sigma",
            "translation_sigma",
            "tip_sigma",
            "cold_tip_sigma",
        ):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.loss_scale_px < 0.0:
            raise ConfigError(f"loss_scale_px must be >= 0, got {self.loss_scale_px}")
        if self.max_rms_px <= 0.0 or self.seed_rms_px <= 0.0 or self.inside_margin < 0.0:
            raise ConfigError(
                f"max_rms_px > 0, seed_rms_px > 0 and inside_margin >= 0 needed, got "
                f"{self.max_rms_px}, {self.seed_rms_px}, {self.inside_margin}"
            )


class Silhouette(NamedTuple):
    """One view's hand silhouette prepared for the fit.

    Attributes:
        sdf: (h, w) [px] signed distance to the mask edge, positive inside, on a grid of
            ``scale`` image pixels per cell covering the ROI.
        origin: (2,) [px] image position (u, v) of the centre of cell (0, 0).
        contour: (C, 2) [px] sub-sampled silhouette contour in image pixels.
        scale: image pixels per grid cell (1: full resolution).
        outline: (N, 2) [px] every contour point off the occluder (the hand's own edge,
            not sub-sampled), or None (not kept).
    """

    sdf: np.ndarray
    origin: np.ndarray
    contour: np.ndarray
    scale: float = 1.0
    outline: np.ndarray | None = None


class FitResult(NamedTuple):
    """A fitted hand.

    Attributes:
        pose: the fitted `HandPose` (wrist_pose = hand_to_left camera).
        keypoints: (21, 3) [m] fitted keypoints in the left camera frame.
        tips: (5, 3) [m] fitted fingertips (FINGERS order), left camera frame.
        rms_px: rms of the silhouette residuals [px].
        accepted: rms_px within the configured bound and the fit is finite.
        nfev: function evaluations spent (all hypotheses).
    """

    pose: HandPose
    keypoints: np.ndarray
    tips: np.ndarray
    rms_px: float
    accepted: bool
    nfev: int


class ColdStep(NamedTuple):
    """One step of a spread cold search (`SilhouetteFitter.fit_starts`).

    Attributes:
        fit: the best fit of the starts refined, or None.
        refined: (n,) indices of the starts refined in this step.
    """

    fit: FitResult | None
    refined: np.ndarray


class PartialFit(NamedTuple):
    """The verdict on a fit rejected on its rms (`SilhouetteFitter.partial`).

    Attributes:
        accepted: the palm and the depth agree: the pose may be used (the palm, and
            the fingers in ``fingers``).
        fingers: (5,) bool fingers (FINGERS order) whose contour points fit.
        palm_rms_px: (2,) [px] rms of the palm's contour residuals per view.
        depth: [m] median distance of the triangulated contour points to the model's
            surface (inf without points).
    """

    accepted: bool
    fingers: np.ndarray
    palm_rms_px: np.ndarray
    depth: float


def off_occluder(
    contour: np.ndarray, origin: ArrayLike, occluder: np.ndarray, margin: int = 3
) -> np.ndarray:
    """(N,) bool: the contour points (N, 2) [px, image] further than ``margin`` [px]
    from every pixel of ``occluder`` (h, w) bool (the region's, top-left pixel at
    ``origin``): the hand's own edge, not an object's. Points outside the region count
    as off it."""
    k = 2 * margin + 1
    near = cv2.dilate(np.ascontiguousarray(occluder).view(np.uint8), np.ones((k, k), np.uint8))
    uv = np.rint(contour - np.asarray(origin, dtype=np.float64).reshape(2)).astype(np.intp)
    h, w = near.shape
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    hit = np.zeros(len(contour), bool)
    hit[ok] = near[uv[ok, 1], uv[ok, 0]] > 0
    return ~hit


def prepare_silhouette(
    mask: ArrayLike,
    origin: ArrayLike,
    contour: ArrayLike,
    samples: int = 64,
    occluder: ArrayLike | None = None,
    occluder_margin: int = 3,
    occluder_pad: int = 24,
    scale: int = 1,
) -> Silhouette:
    """A view's signed distance transform and contour samples.

    Args:
        mask: (h, w) bool hand mask of an image region.
        origin: (u, v) [px] of the region's top-left pixel in the image.
        contour: (N, 2) [px] the hand contour in image pixels (closed, ordered).
        samples: contour points kept (evenly spaced by index).
        occluder: (h, w) bool pixels that may hide the hand (non-skin foreground), or
            None. They count as inside for the signed distance (a model part behind
            them is not pushed out), and contour points within ``occluder_margin`` [px]
            of them are dropped (that edge is the occluder's, not the hand's); at least
            8 contour points are kept. An occluder reaching the region's border is
            continued ``occluder_pad`` [px] beyond that side (the signed distance grid
            grows).
        scale: 1 or 2: the signed distance is computed on a grid of ``scale`` pixels
            per cell (2: the mask is reduced by 2x2 blocks, a block inside when at least
            half of it is, a quarter of the cost; the contour term stays at full
            resolution).
    """
    if scale not in (1, 2):
        raise VisionError(f"silhouette scale must be 1 or 2, got {scale!r}")
    m = np.asarray(mask)
    c = np.asarray(contour, dtype=np.float64)
    if m.ndim != 2 or m.size == 0 or not m.any():
        raise VisionError(f"silhouette mask must be a non-empty 2D mask, got shape {m.shape}")
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 8:
        raise VisionError(f"silhouette contour must be (N >= 8, 2), got {c.shape}")
    o = np.asarray(origin, dtype=np.float64).reshape(2)
    outline = c
    m8: np.ndarray = np.ascontiguousarray(m if m.dtype == bool else m > 0).view(np.uint8)
    if occluder is not None:
        occ = np.asarray(occluder, dtype=bool)
        if occ.shape != m.shape:
            raise VisionError(f"occluder mask {occ.shape} differs from the hand mask {m.shape}")
        occ8 = np.ascontiguousarray(occ).view(np.uint8)
        if cv2.countNonZero(occ8):
            keep = off_occluder(c, o, occ, occluder_margin)
            outline = c[keep]
            if keep.sum() >= 8:
                c = outline
            m8 = cv2.bitwise_or(m8, occ8)
            sides = [occ8[0].any(), occ8[-1].any(), occ8[:, 0].any(), occ8[:, -1].any()]
            if any(sides):
                # an occluder cut by the region's border may hide the hand beyond it:
                # continue it outward (``occluder_pad`` px, on those sides only) so that
                # is not "outside"
                t, b, le, ri = (occluder_pad if x else 0 for x in sides)
                m8 = cv2.bitwise_or(
                    cv2.copyMakeBorder(m8, t, b, le, ri, cv2.BORDER_CONSTANT, value=0),
                    cv2.copyMakeBorder(occ8, t, b, le, ri, cv2.BORDER_REPLICATE),
                )
                o = o - np.array([le, t], dtype=np.float64)
    if scale == 2:
        # 2x2 block counts (0..4); the grid is the mean of the signed distances of the
        # blocks at least half inside and of those more than half inside (no tie bias),
        # in pixels (x2: the mean's 0.5 and the scale cancel exactly)
        o = o + 0.5  # cell (0, 0) covers pixels 0 and 1: its centre is at 0.5
        h, w = m8.shape
        if h % 2 or w % 2:
            m8 = cv2.copyMakeBorder(m8, 0, h % 2, 0, w % 2, cv2.BORDER_CONSTANT, value=0)
        planes = _block_planes(np.ascontiguousarray(m8))
        d = [cv2.distanceTransform(planes[i], cv2.DIST_L2, 5) for i in range(4)]
        sdf = cv2.add(cv2.subtract(d[0], d[1]), cv2.subtract(d[2], d[3]))[1:-1, 1:-1]
    else:
        sdf = _signed_distance(m8 > 0)
    idx = np.linspace(0, len(c), min(samples, len(c)), endpoint=False).astype(int)
    return Silhouette(
        sdf.astype(np.float64), o, np.ascontiguousarray(c[idx]), float(scale), outline
    )


@njit
def _block_planes(m8: np.ndarray) -> np.ndarray:
    """(4, h/2 + 2, w/2 + 2) uint8 masks of the 2x2 blocks of ``m8`` (h, w) uint8 0/1
    (h and w even), with a one-cell border of "outside" around each: at least two
    pixels of the block inside, its complement, at least three inside, its complement
    (the inputs of the distance transforms of `prepare_silhouette` at scale 2)."""
    h, w = m8.shape
    h2, w2 = h // 2, w // 2
    out = np.empty((4, h2 + 2, w2 + 2), np.uint8)
    for k in range(4):
        v = k & 1  # the complements' border is inside (it is outside of the mask)
        out[k, 0, :] = v
        out[k, h2 + 1, :] = v
        out[k, :, 0] = v
        out[k, :, w2 + 1] = v
    for i in range(h2):
        r0 = m8[2 * i]
        r1 = m8[2 * i + 1]
        for j in range(w2):
            n = r0[2 * j] + r0[2 * j + 1] + r1[2 * j] + r1[2 * j + 1]
            a2 = np.uint8(n >= 2)
            a3 = np.uint8(n >= 3)
            out[0, i + 1, j + 1] = a2
            out[1, i + 1, j + 1] = 1 - a2
            out[2, i + 1, j + 1] = a3
            out[3, i + 1, j + 1] = 1 - a3
    return out


def _signed_distance(inside: np.ndarray) -> np.ndarray:
    """(h, w) float32 signed distance [cells] of a bool mask, positive inside; the
    grid's border counts as outside."""
    m8 = cv2.copyMakeBorder(inside.view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    d_in = cv2.distanceTransform(m8, cv2.DIST_L2, 5)
    d_out = cv2.distanceTransform((m8 == 0).view(np.uint8), cv2.DIST_L2, 5)
    return np.asarray(cv2.subtract(d_in, d_out)[1:-1, 1:-1])


def sample_sdf(sil: Silhouette, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of the signed distance [px] at image points ``uv`` (..., 2).

    Outside the region the value continues as (edge value - distance to the region).
    NaN points give a large negative value.
    """
    h, w = sil.sdf.shape
    sc = float(sil.scale)
    p = (uv - sil.origin) / sc
    x = np.nan_to_num(p[..., 0], nan=-1e4)
    y = np.nan_to_num(p[..., 1], nan=-1e4)
    xc = np.clip(x, 0.0, w - 1.001)
    yc = np.clip(y, 0.0, h - 1.001)
    x0 = xc.astype(np.intp)
    y0 = yc.astype(np.intp)
    fx = xc - x0
    fy = yc - y0
    s = sil.sdf
    v = (
        s[y0, x0] * (1 - fx) * (1 - fy)
        + s[y0, x0 + 1] * fx * (1 - fy)
        + s[y0 + 1, x0] * (1 - fx) * fy
        + s[y0 + 1, x0 + 1] * fx * fy
    )
    return np.asarray(v - sc * np.hypot(x - xc, y - yc))


def _rotvecs(r: np.ndarray) -> np.ndarray:
    """(B, 3, 3) rotations -> (B, 3) rotation vectors [rad] (angles up to pi)."""
    tr = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(tr)
    w = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    s = np.sin(th)
    out = w * np.where(s > 1e-6, th / np.maximum(2.0 * s, 1e-12), 0.5)[:, None]
    near_pi = th > np.pi - 1e-3
    for i in np.flatnonzero(near_pi):  # the axis from the symmetric part
        rv, _ = cv2.Rodrigues(np.ascontiguousarray(r[i]))
        out[i] = rv.reshape(3)
    return out


def _rodrigues(rv: np.ndarray) -> np.ndarray:
    """(B, 3) rotation vectors -> (B, 3, 3)."""
    th = np.linalg.norm(rv, axis=1)
    k = rv / np.maximum(th, 1e-12)[:, None]
    kx = np.zeros((len(rv), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s = np.sin(th)[:, None, None]
    c = (1 - np.cos(th))[:, None, None]
    return np.asarray(np.eye(3) + s * kx + c * (kx @ kx))


class _Geometry:
    """Capsule primitives of the hand model, computed from batched keypoints."""

    def __init__(self, model: HandModel, axis_samples: int) -> None:
        r = np.asarray(model.finger_radii, dtype=np.float64)
        t = float(model.palm_half_thickness)
        segs: list[tuple[int, int]] = []
        radii: list[float] = []
        for f in range(5):
            chain = (1 + 4 * f, 2 + 4 * f, 3 + 4 * f, 4 + 4 * f)
            scale = (
                (THUMB_METACARPAL_SCALE, SEGMENT_RADIUS_SCALE[1], 1.0)
                if f == 0
                else SEGMENT_RADIUS_SCALE
            )
            for j in range(3):
                segs.append((chain[j], chain[j + 1]))
                radii.append(float(r[f] * scale[j]))
        self.finger_segs = np.array(segs)  # (15, 2) keypoint indices
        self.finger_r = np.array(radii)  # (15,)
        self.tip_r = r  # distal capsules end at tip - r * direction
        # palm outline: 4 MCPs, wrist toward index, wrist toward little (indices into the
        # outline array), rim + fan from the palm centre, radius t; thenar: thick
        rim = [(0, 1), (1, 2), (2, 3), (3, 5), (5, 4), (4, 0)]
        self.palm_segs = np.array(rim + [(6, k) for k in range(6)])  # 6 = centre
        self.palm_r = np.full(len(self.palm_segs), t)
        self.thenar_r = float(r[0] * THUMB_METACARPAL_SCALE)
        self.u = np.linspace(0.0, 1.0, axis_samples)

    def primitives(self, kp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Segments (B, S, 2, 3) [m], radii (S,) [m], inside samples (B, P, 3) [m] and
        their radii (P,) [m]."""
        b = len(kp)
        a = kp[:, self.finger_segs[:, 0]]
        e = kp[:, self.finger_segs[:, 1]].copy()
        # distal capsules: far sphere centre at tip - r * direction
        dist = np.arange(2, 15, 3)
        d = e[:, dist] - a[:, dist]
        d /= np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-9)
        e[:, dist] -= d * self.tip_r[None, :, None]
        across = kp[:, 5] - kp[:, 17]
        width = np.linalg.norm(across, axis=1, keepdims=True)
        across = across / np.maximum(width, 1e-9)
        outline = np.concatenate(
            [
                kp[:, [5, 9, 13, 17]],
                (kp[:, 0] + 0.42 * width * across)[:, None],
                (kp[:, 0] - 0.38 * width * across)[:, None],
            ],
            axis=1,
        )
        outline = np.concatenate([outline, outline.mean(axis=1, keepdims=True)], axis=1)
        pa = outline[:, self.palm_segs[:, 0]]
        pb = outline[:, self.palm_segs[:, 1]]
        ta = outline[:, 4:5]
        tb = kp[:, 1:2]
        seg_a = np.concatenate([a, pa, ta], axis=1)
        seg_b = np.concatenate([e, pb, tb], axis=1)
        radii = np.concatenate([self.finger_r, self.palm_r, [self.thenar_r]])
        segs = np.stack([seg_a, seg_b], axis=2)  # (B, S, 2, 3)
        # inside samples: along the finger axes, the palm outline and centre
        u = self.u[None, None, :, None]
        pts_f = (a[:, :, None] * (1 - u) + e[:, :, None] * u).reshape(b, -1, 3)
        r_f = np.repeat(self.finger_r, len(self.u))
        mids = 0.5 * (outline[:, :6] + outline[:, 6:7])
        pts = np.concatenate([pts_f, outline, mids], axis=1)
        r_p = np.concatenate([r_f, np.full(13, self.palm_r[0])])
        return segs, radii, pts, r_p


# ---------------------------------------------------------------------------- kernels
# Layout of the model points (``_points``): the 2 ends of every capsule (S capsules:
# 15 finger, 12 palm, 1 thenar), then the inside samples (15 * axis_samples along the
# finger axes, the 7 palm outline points, the 6 rim-to-centre midpoints), then the five
# fingertips. Geometry constants travel as ``geo`` (see `SilhouetteFitter._geo`).
_N_SEG = 28
_PALM_RIM = np.array([[0, 1], [1, 2], [2, 3], [3, 5], [5, 4], [4, 0]])


@njit
def _rotation(x: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """(3, 3) ``r0 @ exp([x[:3]]_x)`` (rotation vector ``x[:3]`` relative to ``r0``)."""
    th = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    e = np.eye(3)
    if th >= 1e-12:
        kx, ky, kz = x[0] / th, x[1] / th, x[2] / th
        s, c = np.sin(th), 1.0 - np.cos(th)
        e[0, 0] = 1.0 - c * (ky * ky + kz * kz)
        e[0, 1] = -s * kz + c * kx * ky
        e[0, 2] = s * ky + c * kx * kz
        e[1, 0] = s * kz + c * kx * ky
        e[1, 1] = 1.0 - c * (kx * kx + kz * kz)
        e[1, 2] = -s * kx + c * ky * kz
        e[2, 0] = -s * ky + c * kx * kz
        e[2, 1] = s * kx + c * ky * kz
        e[2, 2] = 1.0 - c * (kx * kx + ky * ky)
    return r0 @ e


@njit
def _hand_points(
    x: np.ndarray,
    links: np.ndarray,
    rots: np.ndarray,
    bases: np.ndarray,
    coup: np.ndarray,
    mirror: float,
    tip_r: np.ndarray,
    u: np.ndarray,
    finger: int,
    out: np.ndarray,
) -> None:
    """Model points (see the layout above) [m] in the hand frame.

    Args:
        x: (21,) parameters; only the 15 free angles ``x[6:]`` [rad] are used.
        links: (5, 3) [m]; rots: (5, 3, 3) finger base rotations; bases: (5, 3) [m]
            finger bases of the right hand; coup: (5,) distal couplings; mirror: -1.0 for
            a left hand, else 1.0; tip_r: (5,) [m] tip radii; u: (A,) axis sample
            positions in [0, 1].
        finger: -1 writes every point; 0..4 only the points that move with that finger.
        out: (2 * 28 + 15 * A + 13 + 5, 3) written in place.
    """
    kp = np.empty((21, 3))
    kp[0, :] = 0.0
    for f in range(5):
        abd = x[6 + 3 * f]
        phi = 0.0
        pz = 0.0
        px = 0.0
        kp[1 + 4 * f, :] = bases[f]
        sa, ca = np.sin(abd), np.cos(abd)
        for j in range(3):
            phi += x[7 + 3 * f + j] if j < 2 else x[8 + 3 * f] * coup[f]
            pz += links[f, j] * np.cos(phi)
            px += links[f, j] * np.sin(phi)
            p1, p2 = pz * sa, pz * ca
            for d in range(3):
                kp[2 + 4 * f + j, d] = (
                    rots[f, d, 0] * px + rots[f, d, 1] * p1 + rots[f, d, 2] * p2 + bases[f, d]
                )
    for k in range(21):
        kp[k, 0] *= mirror
    n_u = len(u)
    ins = 2 * _N_SEG
    for f in range(5):
        if finger >= 0 and f != finger:
            continue
        for j in range(3):
            s = 3 * f + j
            for d in range(3):
                out[2 * s, d] = kp[1 + 4 * f + j, d]
                out[2 * s + 1, d] = kp[2 + 4 * f + j, d]
            if j == 2:  # distal: far sphere centre at tip - r * direction
                n = 0.0
                for d in range(3):
                    n += (out[2 * s + 1, d] - out[2 * s, d]) ** 2
                n = max(np.sqrt(n), 1e-9)
                for d in range(3):
                    out[2 * s + 1, d] -= (kp[4 + 4 * f, d] - kp[3 + 4 * f, d]) / n * tip_r[f]
            for i in range(n_u):
                for d in range(3):
                    out[ins + s * n_u + i, d] = (
                        out[2 * s, d] * (1.0 - u[i]) + out[2 * s + 1, d] * u[i]
                    )
        for d in range(3):
            out[ins + 15 * n_u + 13 + f, d] = kp[4 + 4 * f, d]
    if finger >= 0:
        return
    # palm outline: 4 MCPs, wrist toward index, wrist toward little, centre
    ol = np.empty((7, 3))
    for d in range(3):
        ol[0, d] = kp[5, d]
        ol[1, d] = kp[9, d]
        ol[2, d] = kp[13, d]
        ol[3, d] = kp[17, d]
        ac = kp[5, d] - kp[17, d]
        ol[4, d] = kp[0, d] + 0.42 * ac
        ol[5, d] = kp[0, d] - 0.38 * ac
        ol[6, d] = (ol[0, d] + ol[1, d] + ol[2, d] + ol[3, d] + ol[4, d] + ol[5, d]) / 6.0
    for k in range(6):
        s = 15 + k
        for d in range(3):
            out[2 * s, d] = ol[_PALM_RIM[k, 0], d]
            out[2 * s + 1, d] = ol[_PALM_RIM[k, 1], d]
            out[2 * (21 + k), d] = ol[6, d]
            out[2 * (21 + k) + 1, d] = ol[k, d]
    for d in range(3):
        out[2 * 27, d] = ol[4, d]
        out[2 * 27 + 1, d] = kp[1, d]
    base = ins + 15 * n_u
    for k in range(7):
        for d in range(3):
            out[base + k, d] = ol[k, d]
    for k in range(6):
        for d in range(3):
            out[base + 7 + k, d] = 0.5 * (ol[k, d] + ol[6, d])


@njit
def _pixel(
    x: float, y: float, cam: np.ndarray, dist: np.ndarray, lens: bool
) -> tuple[float, float]:
    """Pixel [px] of the normalised point (x, y) = (X/Z, Y/Z): OpenCV's 12-coefficient
    distortion when ``lens``, then ``cam`` = (fx, fy, cx, cy)."""
    if lens:
        x, y = distort_point(x, y, dist)
    return cam[0] * x + cam[2], cam[1] * y + cam[3]


@njit
def _project_points(
    p: np.ndarray, cam: np.ndarray, dist: np.ndarray, rot: np.ndarray, tr: np.ndarray,
    uv: np.ndarray, z: np.ndarray, jp: np.ndarray,
) -> None:  # fmt: skip
    """Pixels ``uv`` (N, 2), depths ``z`` (N,) [m] and projection Jacobians ``jp``
    (N, 2, 3) [px/m] (with respect to the left-frame point; skipped when ``jp`` has no
    rows) of left-frame points ``p`` (N, 3) in one camera: ``X = rot p + tr``, OpenCV's
    12-coefficient distortion (skipped when all zero), ``cam`` = (fx, fy, cx, cy).
    Points behind the camera get NaN pixels."""
    lens = False
    for k in range(12):
        if dist[k] != 0.0:
            lens = True
    want = len(jp) > 0
    for i in range(len(p)):
        xx = rot[0, 0] * p[i, 0] + rot[0, 1] * p[i, 1] + rot[0, 2] * p[i, 2] + tr[0]
        yy = rot[1, 0] * p[i, 0] + rot[1, 1] * p[i, 1] + rot[1, 2] * p[i, 2] + tr[1]
        zz = rot[2, 0] * p[i, 0] + rot[2, 1] * p[i, 1] + rot[2, 2] * p[i, 2] + tr[2]
        z[i] = zz
        if zz <= 0.0:
            uv[i, 0] = np.nan
            uv[i, 1] = np.nan
            continue
        x = xx / zz
        y = yy / zz
        u0, v0 = _pixel(x, y, cam, dist, lens)
        uv[i, 0] = u0
        uv[i, 1] = v0
        if not want:
            continue
        # d(u, v)/d(x, y) (analytic without a lens model, else forward differences)
        if lens:
            h = 1e-7
            ux, vx = _pixel(x + h, y, cam, dist, lens)
            uy, vy = _pixel(x, y + h, cam, dist, lens)
            a00, a01 = (ux - u0) / h, (uy - u0) / h
            a10, a11 = (vx - v0) / h, (vy - v0) / h
        else:
            a00, a01, a10, a11 = cam[0], 0.0, 0.0, cam[1]
        # d(x, y)/dX_cam, then through rot
        iz = 1.0 / zz
        for d in range(3):
            dx = (rot[0, d] - x * rot[2, d]) * iz
            dy = (rot[1, d] - y * rot[2, d]) * iz
            jp[i, 0, d] = a00 * dx + a01 * dy
            jp[i, 1, d] = a10 * dx + a11 * dy


@njit
def _sdf_at(
    sdf: np.ndarray, ox: float, oy: float, sc: float, u: float, v: float
) -> tuple[float, float, float]:
    """Bilinear signed distance [px] at image point (u, v) and its gradient (d/du, d/dv),
    continued outside the region as (edge value - distance to it), as `sample_sdf`
    (grid of ``sc`` pixels per cell, cell (0, 0) centred at (ox, oy))."""
    h, w = sdf.shape
    x = (u - ox) / sc
    y = (v - oy) / sc
    if not (np.isfinite(x) and np.isfinite(y)):
        x = -1e4
        y = -1e4
    xc = min(max(x, 0.0), w - 1.001)
    yc = min(max(y, 0.0), h - 1.001)
    x0 = int(xc)
    y0 = int(yc)
    fx = xc - x0
    fy = yc - y0
    s00 = sdf[y0, x0]
    s01 = sdf[y0, x0 + 1]
    s10 = sdf[y0 + 1, x0]
    s11 = sdf[y0 + 1, x0 + 1]
    val = s00 * (1 - fx) * (1 - fy) + s01 * fx * (1 - fy) + s10 * (1 - fx) * fy + s11 * fx * fy
    gx = ((s01 - s00) * (1 - fy) + (s11 - s10) * fy) / sc
    gy = ((s10 - s00) * (1 - fx) + (s11 - s01) * fx) / sc
    dx = x - xc
    dy = y - yc
    dd = np.sqrt(dx * dx + dy * dy)
    if dd > 0.0:
        val -= sc * dd
        if dx != 0.0:
            gx = -dx / dd
        if dy != 0.0:
            gy = -dy / dd
    return val, gx, gy


@njit
def _finger_rows(n_u: int, f: int) -> np.ndarray:
    """Indices of the model points that move with finger ``f`` (layout above)."""
    out = np.empty(6 + 3 * n_u + 1, np.int64)
    k = 0
    for j in range(3):
        s = 3 * f + j
        out[k] = 2 * s
        out[k + 1] = 2 * s + 1
        k += 2
        for i in range(n_u):
            out[k] = 2 * _N_SEG + s * n_u + i
            k += 1
    out[k] = 2 * _N_SEG + 15 * n_u + 13 + f
    return out


@njit
def _residuals_jacobian(
    x: np.ndarray, r0: np.ndarray, prior: np.ndarray, inv_sigma: np.ndarray,
    tips: np.ndarray, tips_w: np.ndarray, links: np.ndarray, rots: np.ndarray,
    bases: np.ndarray, coup: np.ndarray, mirror: float, tip_r: np.ndarray, u: np.ndarray,
    seg_r: np.ndarray, in_r: np.ndarray, cams: np.ndarray, dists: np.ndarray,
    rot_r: np.ndarray, tr_r: np.ndarray, sdf_l: np.ndarray, sdf_r: np.ndarray,
    origins: np.ndarray, cont_l: np.ndarray, cont_r: np.ndarray, weights: np.ndarray,
    steps: np.ndarray, want_jac: bool, res: np.ndarray, jac: np.ndarray,
) -> None:  # fmt: skip
    """Residuals (M,) and, with ``want_jac``, their Jacobian (M, 21) in one pass.

    Residuals, in order: per view (left, right) the inside term of every inside sample
    (``weights[0] * max(weights[2] * projected radius - sdf, 0)`` [px]), then per view
    every contour point's signed distance to the nearest projected capsule surface
    (``weights[1] *`` [px]); the 21 prior terms ``(x - prior) * inv_sigma``; 15 tip terms
    ``(tip - tips) * tips_w`` (zero weight: unmeasured).

    The Jacobian is analytic in the image quantities (the signed distance's bilinear
    gradient, the point-to-segment distance's derivative with respect to the projected
    capsule ends and radii) chained with forward differences (``steps``, (21,)) of the
    model geometry (the projected model points and depths; cheap and smooth: a wrist
    parameter moves the hand-frame points rigidly, an angle moves one finger's points).
    """
    n_in = len(in_r)
    n_u = len(u)
    n_pts = 2 * _N_SEG + n_in + 5
    hp = np.empty((n_pts, 3))
    _hand_points(x, links, rots, bases, coup, mirror, tip_r, u, -1, hp)
    rw = _rotation(x, r0)
    pts = np.empty((n_pts, 3))
    for i in range(n_pts):
        for d in range(3):
            pts[i, d] = rw[d, 0] * hp[i, 0] + rw[d, 1] * hp[i, 1] + rw[d, 2] * hp[i, 2] + x[3 + d]
    cam_rot = np.empty((2, 3, 3))
    cam_rot[0] = np.eye(3)
    cam_rot[1] = rot_r
    cam_tr = np.zeros((2, 3))
    cam_tr[1] = tr_r
    uv = np.empty((2, n_pts, 2))
    zz = np.empty((2, n_pts))
    jpr = np.empty((2, n_pts if want_jac else 0, 2, 3))
    for v in range(2):
        _project_points(pts, cams[v], dists[v], cam_rot[v], cam_tr[v], uv[v], zz[v], jpr[v])
    # d(model point)/d(parameter) in 3D: the wrist position exactly, the rotation and each
    # angle by forward differences (an angle moves only its finger's points)
    dp = np.zeros((21 if want_jac else 0, n_pts, 3))
    duv = np.zeros((21 if want_jac else 0, 2, n_pts, 2))
    dz = np.zeros((21 if want_jac else 0, 2, n_pts))
    if want_jac:
        for d in range(3):
            dp[3 + d, :, d] = 1.0
        xp = x.copy()
        for j in range(3):
            xp[:] = x
            xp[j] += steps[j]
            rj = _rotation(xp, r0)
            for i in range(n_pts):
                for d in range(3):
                    dp[j, i, d] = (
                        (rj[d, 0] - rw[d, 0]) * hp[i, 0]
                        + (rj[d, 1] - rw[d, 1]) * hp[i, 1]
                        + (rj[d, 2] - rw[d, 2]) * hp[i, 2]
                    ) / steps[j]
        hq = hp.copy()
        for j in range(6, 21):
            xp[:] = x
            xp[j] += steps[j]
            f = (j - 6) // 3
            _hand_points(xp, links, rots, bases, coup, mirror, tip_r, u, f, hq)
            for i in _finger_rows(n_u, f):
                for d in range(3):
                    dp[j, i, d] = (
                        rw[d, 0] * (hq[i, 0] - hp[i, 0])
                        + rw[d, 1] * (hq[i, 1] - hp[i, 1])
                        + rw[d, 2] * (hq[i, 2] - hp[i, 2])
                    ) / steps[j]
        # chain through each point's projection Jacobian
        for v in range(2):
            for i in range(n_pts):
                if not np.isfinite(uv[v, i, 0]):
                    continue
                jp = jpr[v, i]
                rz = cam_rot[v, 2]
                for j in range(21):
                    a0, a1, a2 = dp[j, i, 0], dp[j, i, 1], dp[j, i, 2]
                    if a0 == 0.0 and a1 == 0.0 and a2 == 0.0:
                        continue
                    duv[j, v, i, 0] = jp[0, 0] * a0 + jp[0, 1] * a1 + jp[0, 2] * a2
                    duv[j, v, i, 1] = jp[1, 0] * a0 + jp[1, 1] * a1 + jp[1, 2] * a2
                    dz[j, v, i] = rz[0] * a0 + rz[1] * a1 + rz[2] * a2
    if want_jac:
        jac[:, :] = 0.0
    row = 0
    w_in, w_c, margin = weights[0], weights[1], weights[2]
    ins0 = 2 * _N_SEG
    for v in range(2):
        sdf = sdf_l if v == 0 else sdf_r
        ox, oy, osc = origins[v, 0], origins[v, 1], origins[v, 2]
        fl = cams[v, 0]
        for i in range(n_in):
            p = ins0 + i
            z0 = max(zz[v, p], 0.05)
            rp = fl * in_r[i] / z0
            val, gx, gy = _sdf_at(sdf, ox, oy, osc, uv[v, p, 0], uv[v, p, 1])
            r = margin * rp - val
            if r > 0.0:
                res[row] = w_in * r
                if want_jac and np.isfinite(uv[v, p, 0]):
                    for j in range(21):
                        drp = -rp / z0 * dz[j, v, p]
                        du, dv = duv[j, v, p, 0], duv[j, v, p, 1]
                        jac[row, j] = w_in * (margin * drp - gx * du - gy * dv)
            else:
                res[row] = 0.0
            row += 1
    sx = np.empty(_N_SEG)
    sy = np.empty(_N_SEG)
    sbx = np.empty(_N_SEG)
    sby = np.empty(_N_SEG)
    sinv = np.empty(_N_SEG)
    sra = np.empty(_N_SEG)
    srb = np.empty(_N_SEG)
    sok = np.empty(_N_SEG, np.bool_)
    for v in range(2):
        cont = cont_l if v == 0 else cont_r
        fl = cams[v, 0]
        for s in range(_N_SEG):
            ax, ay = uv[v, 2 * s, 0], uv[v, 2 * s, 1]
            ex, ey = uv[v, 2 * s + 1, 0], uv[v, 2 * s + 1, 1]
            sok[s] = np.isfinite(ax) and np.isfinite(ex)
            sx[s], sy[s] = ax, ay
            sbx[s], sby[s] = ex - ax, ey - ay
            sinv[s] = 1.0 / max(sbx[s] * sbx[s] + sby[s] * sby[s], 1e-9)
            sra[s] = fl * seg_r[s] / max(zz[v, 2 * s], 0.05)
            srb[s] = fl * seg_r[s] / max(zz[v, 2 * s + 1], 0.05)
        for c in range(len(cont)):
            cx, cy = cont[c, 0], cont[c, 1]
            best = 1e30
            bs, bt = -1, 0.0
            for s in range(_N_SEG):
                if not sok[s]:
                    continue
                dx, dy = cx - sx[s], cy - sy[s]
                t = min(max((dx * sbx[s] + dy * sby[s]) * sinv[s], 0.0), 1.0)
                qx, qy = t * sbx[s] - dx, t * sby[s] - dy
                rr = sra[s] + (srb[s] - sra[s]) * t
                # |q| - rr < best  <=>  |q|^2 < (best + rr)^2 (best + rr >= 0)
                lim = best + rr
                if lim > 0.0 and qx * qx + qy * qy >= lim * lim:
                    continue
                dc = np.sqrt(qx * qx + qy * qy) - rr
                if dc < best:
                    best = dc
                    bs, bt = s, t
            if bs < 0:
                res[row] = 1e3
                row += 1
                continue
            res[row] = w_c * best
            if want_jac:
                qx = sx[bs] + bt * sbx[bs] - cx
                qy = sy[bs] + bt * sby[bs] - cy
                dd = max(np.sqrt(qx * qx + qy * qy), 1e-9)
                bnx, bny = qx / dd, qy / dd
                pa, pb = 2 * bs, 2 * bs + 1
                za, zb = max(zz[v, pa], 0.05), max(zz[v, pb], 0.05)
                ra, rb = sra[bs], srb[bs]
                for j in range(21):
                    dax, day = duv[j, v, pa, 0], duv[j, v, pa, 1]
                    dbx, dby = duv[j, v, pb, 0], duv[j, v, pb, 1]
                    dra = -ra / za * dz[j, v, pa]
                    drb = -rb / zb * dz[j, v, pb]
                    g = (1.0 - bt) * (bnx * dax + bny * day) + bt * (bnx * dbx + bny * dby)
                    g -= (1.0 - bt) * dra + bt * drb
                    jac[row, j] = w_c * g
            row += 1
    for j in range(21):
        res[row] = (x[j] - prior[j]) * inv_sigma[j]
        if want_jac:
            jac[row, j] = inv_sigma[j]
        row += 1
    for f in range(5):
        for d in range(3):
            res[row] = (pts[n_pts - 5 + f, d] - tips[f, d]) * tips_w[f]
            if want_jac and tips_w[f] > 0.0:
                for j in range(21):
                    jac[row, j] = dp[j, n_pts - 5 + f, d] * tips_w[f]
            row += 1


@njit
def _solve_spd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with ``a x = b`` for a symmetric positive definite (n, n) ``a`` (Cholesky)."""
    n = len(b)
    ll = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= ll[i, k] * ll[j, k]
            if i == j:
                ll[i, i] = np.sqrt(max(s, 1e-300))
            else:
                ll[i, j] = s / ll[j, j]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= ll[i, k] * y[k]
        y[i] = s / ll[i, i]
    out = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= ll[k, i] * out[k]
        out[i] = s / ll[i, i]
    return out


@njit
def _robust_cost(res: np.ndarray, n_sil: int, scale: float) -> float:
    """Sum of the Cauchy loss ``s^2 log(1 + (r/s)^2)`` of the first ``n_sil`` residuals
    (squares when ``scale`` <= 0) plus the squares of the rest."""
    c = 0.0
    for i in range(len(res)):
        r2 = res[i] * res[i]
        if i < n_sil and scale > 0.0:
            c += scale * scale * np.log1p(r2 / (scale * scale))
        else:
            c += r2
    return c


@njit
def _lm_fit(
    x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, iters: int, loss_scale: float,
    r0: np.ndarray, prior: np.ndarray, inv_sigma: np.ndarray, tips: np.ndarray,
    tips_w: np.ndarray, links: np.ndarray, rots: np.ndarray, bases: np.ndarray,
    coup: np.ndarray, mirror: float, tip_r: np.ndarray, u: np.ndarray, seg_r: np.ndarray,
    in_r: np.ndarray, cams: np.ndarray, dists: np.ndarray, rot_r: np.ndarray,
    tr_r: np.ndarray, sdf_l: np.ndarray, sdf_r: np.ndarray, origins: np.ndarray,
    cont_l: np.ndarray, cont_r: np.ndarray, weights: np.ndarray, steps: np.ndarray,
) -> tuple[np.ndarray, float, int]:  # fmt: skip
    """Levenberg-Marquardt with box bounds (projected steps) and, for ``loss_scale`` > 0,
    a Cauchy loss on the silhouette residuals (iteratively reweighted).

    At most ``iters`` Jacobians; stops early when a step no longer lowers the cost by
    1e-4 of it. Returns the parameters (21,), the rms [px] of the plain silhouette
    residuals there and the number of residual evaluations.
    """
    n_in = len(in_r)
    n_sil = 2 * n_in + len(cont_l) + len(cont_r)
    m = n_sil + 21 + 15
    res = np.empty(m)
    jac = np.empty((m, 21))
    res_n = np.empty(m)
    jac_n = np.empty((m, 21))
    x = np.minimum(np.maximum(x0, lo), hi)
    _residuals_jacobian(x, r0, prior, inv_sigma, tips, tips_w, links, rots, bases, coup,
                        mirror, tip_r, u, seg_r, in_r, cams, dists, rot_r, tr_r, sdf_l,
                        sdf_r, origins, cont_l, cont_r, weights, steps, True, res, jac)  # fmt: skip
    cost = _robust_cost(res, n_sil, loss_scale)
    nfev = 1
    lam = 1e-3
    gain = 0.0
    wts = np.ones(m)
    for _ in range(iters):
        if loss_scale > 0.0:
            for i in range(n_sil):
                wts[i] = 1.0 / (1.0 + (res[i] / loss_scale) ** 2)
        sw = np.sqrt(wts)
        jw = jac * sw[:, None]
        a = jw.T @ jw
        g = jw.T @ (res * sw)
        improved = False
        for _attempt in range(4):
            aa = a.copy()
            for p in range(21):
                aa[p, p] += lam * (a[p, p] + 1e-9)
            step = _solve_spd(aa, -g)
            xn = np.minimum(np.maximum(x + step, lo), hi)
            _residuals_jacobian(xn, r0, prior, inv_sigma, tips, tips_w, links, rots, bases,
                                coup, mirror, tip_r, u, seg_r, in_r, cams, dists, rot_r,
                                tr_r, sdf_l, sdf_r, origins, cont_l, cont_r, weights, steps,
                                True, res_n, jac_n)  # fmt: skip
            nfev += 1
            cn = _robust_cost(res_n, n_sil, loss_scale)
            if cn < cost:
                improved = True
                gain = cost - cn
                x = xn
                res[:] = res_n
                jac[:, :] = jac_n
                cost = cn
                lam = max(lam * 0.3, 1e-7)
                break
            lam *= 8.0
        if not improved or gain <= 1e-4 * cost:
            break
    rms = 0.0
    for i in range(n_sil):
        rms += res[i] * res[i]
    return x, np.sqrt(rms / max(n_sil, 1)), nfev


@njit
def _silhouette_costs(
    xs: np.ndarray, loss_scale: float, r0: np.ndarray, prior: np.ndarray,
    inv_sigma: np.ndarray, tips: np.ndarray, tips_w: np.ndarray, links: np.ndarray,
    rots: np.ndarray, bases: np.ndarray, coup: np.ndarray, mirror: float,
    tip_r: np.ndarray, u: np.ndarray, seg_r: np.ndarray, in_r: np.ndarray,
    cams: np.ndarray, dists: np.ndarray, rot_r: np.ndarray, tr_r: np.ndarray,
    sdf_l: np.ndarray, sdf_r: np.ndarray, origins: np.ndarray, cont_l: np.ndarray,
    cont_r: np.ndarray, weights: np.ndarray, steps: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """(B,) robust silhouette cost (see `_robust_cost`, priors and tips left out) of each
    parameter vector in ``xs`` (B, 21)."""
    n_in = len(in_r)
    n_sil = 2 * n_in + len(cont_l) + len(cont_r)
    m = n_sil + 21 + 15
    res = np.empty(m)
    jac = np.empty((1, 21))
    out = np.empty(len(xs))
    for b in range(len(xs)):
        _residuals_jacobian(xs[b], r0, prior, inv_sigma, tips, tips_w, links, rots, bases,
                            coup, mirror, tip_r, u, seg_r, in_r, cams, dists, rot_r, tr_r,
                            sdf_l, sdf_r, origins, cont_l, cont_r, weights, steps, False,
                            res, jac)  # fmt: skip
        out[b] = _robust_cost(res[:n_sil], n_sil, loss_scale)
    return out


@njit
def _nearest_capsules(
    p: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    ra: np.ndarray,
    rb: np.ndarray,
    centres: np.ndarray,
    reach: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """For points ``p`` (N, D) and capsules from ``a`` to ``b`` (S, D) whose radius goes
    from ``ra`` to ``rb`` (S,) along them (D = 2: projected, D = 3: in space): the index
    (N,) of the nearest capsule surface and the signed distance (N,) to it (negative
    inside), in the units of ``p``; NaN for a NaN point. With ``centres`` (K, D) (K > 0),
    only points within ``reach`` (K,) of one of them are searched (the others: index -1,
    distance NaN)."""
    n, s_n, dim = len(p), len(a), p.shape[1]
    near = np.full(n, -1, np.int64)
    dist = np.full(n, np.inf)
    for i in range(n):
        if len(centres):
            inside = False
            for c in range(len(centres)):
                q = 0.0
                for k in range(dim):
                    q += (p[i, k] - centres[c, k]) ** 2
                if q <= reach[c] * reach[c]:
                    inside = True
            if not inside:
                dist[i] = np.nan
                continue
        for s in range(s_n):
            bb = 0.0
            db = 0.0
            for k in range(dim):
                e = b[s, k] - a[s, k]
                bb += e * e
                db += (p[i, k] - a[s, k]) * e
            t = min(max(db / max(bb, 1e-12), 0.0), 1.0)
            q = 0.0
            for k in range(dim):
                e = p[i, k] - a[s, k] - t * (b[s, k] - a[s, k])
                q += e * e
            q = np.sqrt(q) - (ra[s] + (rb[s] - ra[s]) * t)
            if q < dist[i]:
                dist[i] = q
                near[i] = s
        if not np.isfinite(dist[i]):
            dist[i] = np.nan  # a NaN point
    return near, dist


@njit
def _outline_counts(
    c: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    ra: np.ndarray,
    rb: np.ndarray,
    distal: np.ndarray,
    support_px: float,
) -> np.ndarray:
    """(F,) how many outline points ``c`` (N, 2) [px] lie within ``support_px`` of the
    projected capsules ``distal`` (F,) (capsules as in `_nearest_capsules`) and nearest
    to them; only points near those capsules' far ends are searched."""
    f_n = len(distal)
    centres = np.empty((f_n, 2))
    reach = np.empty(f_n)
    for f in range(f_n):
        centres[f] = b[distal[f]]
        reach[f] = 2.0 * rb[distal[f]] + support_px + 1.0
    near, r = _nearest_capsules(c, a, b, ra, rb, centres, reach)
    out = np.zeros(f_n, np.int64)
    for i in range(len(c)):
        if near[i] >= 0 and abs(r[i]) <= support_px:
            for f in range(f_n):
                if near[i] == distal[f]:
                    out[f] += 1
    return out


@njit
def _depth_medians(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, radii: np.ndarray, distal: np.ndarray
) -> np.ndarray:
    """(F,) [m] the median distance to the surface of the 3D points ``p`` (N, 3) lying
    nearest to each capsule ``distal`` (F,) and within 1 cm of it (capsules as in
    `_nearest_capsules`, constant radii); NaN where fewer than three."""
    f_n = len(distal)
    centres = np.empty((f_n, 3))
    reach = np.empty(f_n)
    for f in range(f_n):
        centres[f] = b[distal[f]]
        reach[f] = 2.0 * radii[distal[f]] + 0.01
    near, d = _nearest_capsules(p, a, b, radii, radii, centres, reach)
    out = np.full(f_n, np.nan)
    for f in range(f_n):
        sel = np.abs(d[near == distal[f]])
        sel = sel[sel < 0.01]
        if len(sel) >= 3:
            out[f] = np.median(sel)
    return out


_EVERYWHERE = {d: (np.zeros((0, d)), np.zeros(0)) for d in (2, 3)}
"""`_nearest_capsules` search centres and reaches that search every point (D = 2, 3)."""


def _points(points: ArrayLike, dim: int) -> np.ndarray:
    """(N, dim) float64 C-contiguous copy (or view) of ``points`` for the kernels."""
    return np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, dim))


_Best = tuple[float, np.ndarray, np.ndarray]
"""A fit: (rms_px, parameters (21,), base rotation (3, 3))."""


class SilhouetteFitter:
    """Fit the capsule hand model to two silhouettes (see the module docstring).

    Args:
        rig: the stereo rig of the images.
        model: the hand model (side, size, radii).
        config: fit settings.
    """

    def __init__(
        self, rig: StereoRig, model: HandModel, config: ModelFitConfig | None = None
    ) -> None:
        self.rig = rig
        self.model = model
        self.config = cfg = config or ModelFitConfig()
        self.geometry = _Geometry(model, cfg.axis_samples)
        lim = np.asarray(model.limits, dtype=np.float64)
        self._lo = lim[_FREE, 0]
        self._hi = lim[_FREE, 1]
        self._k = np.asarray(model.couplings, dtype=np.float64)
        self._f = (float(rig.left.fx), float(rig.right.fx))
        g = self.geometry
        cams = []
        dists = np.zeros((2, 12))
        for i, cam in enumerate((rig.left, rig.right)):
            cams.append((cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]))
            dists[i, : cam.dist.size] = cam.dist
        self._geo = (
            np.ascontiguousarray(model.link_lengths, dtype=np.float64),
            np.ascontiguousarray(model._rotations, dtype=np.float64),
            np.ascontiguousarray(model.right_base_positions, dtype=np.float64),
            self._k.copy(),
            -1.0 if model.side == "left" else 1.0,
            g.tip_r.copy(),
            g.u.copy(),
            np.concatenate([g.finger_r, g.palm_r, [g.thenar_r]]),
            np.concatenate([np.repeat(g.finger_r, len(g.u)), np.full(13, g.palm_r[0])]),
            np.array(cams, dtype=np.float64),
            dists,
            np.ascontiguousarray(rig.R, dtype=np.float64),
            np.ascontiguousarray(rig.T, dtype=np.float64).reshape(3),
        )
        self._inv_sigma = 1.0 / np.concatenate(
            [
                np.full(3, cfg.rotation_sigma),
                np.full(3, cfg.translation_sigma),
                np.full(15, cfg.angle_sigma),
            ]
        )
        self._weights = np.array([cfg.inside_weight, cfg.contour_weight, cfg.inside_margin])
        self._steps = np.concatenate([np.full(3, 1e-6), np.full(3, 1e-7), np.full(15, 1e-6)])
        self._bounds = (
            np.concatenate([np.full(6, -np.inf), self._lo]),
            np.concatenate([np.full(6, np.inf), self._hi]),
        )
        self._hyp = self.hypotheses()

    def project(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Left and right pixels (N, 2) [px] of left-frame points (N, 3) [m], as
        ``rig.project`` (compiled; NaN behind a camera)."""
        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        _, _, _, _, _, _, _, _, _, cams, dists, rr, tr = self._geo
        out = []
        for v, (rot, t) in enumerate(((np.eye(3), np.zeros(3)), (rr, tr))):
            uv = np.empty((len(p), 2))
            _project_points(p, cams[v], dists[v], rot, t, uv, np.empty(len(p)), np.empty((0, 2, 3)))
            out.append(uv)
        return out[0], out[1]

    # ------------------------------------------------------------------ parameters
    def angles_from_free(self, qf: np.ndarray) -> np.ndarray:
        """(B, 15) free angles -> (B, 20) joint angles (coupled distal joints)."""
        q = np.zeros((len(qf), 20))
        q[:, _FREE] = qf
        q[:, _COUPLED] = q[:, _DRIVER] * self._k
        return q

    def hypotheses(self) -> np.ndarray:
        """(7, 20) generic starting postures: the fingers open, slightly, half and fully
        flexed with the thumb at rest, and the three flexed ones with the thumb opposed
        (abducted toward the palm, as in a pinch or a grasp)."""
        flex = np.array([4 * f + j for f in range(1, 5) for j in (1, 2)])
        sel = np.isin(_FREE, flex)
        out = []
        for s in (0.0, 0.25, 0.5, 0.8):
            qf = np.clip(np.zeros(15), self._lo, self._hi)
            qf[sel] = np.clip(s * self._hi[sel], self._lo[sel], self._hi[sel])
            out.append(qf)
        for qf in out[1:4]:
            qo = qf.copy()
            # thumb (cmc_abd, cmc_flex, mcp): 60 % of the abduction range, a little
            # flexion at the base and the mcp (fractions of their ranges)
            qo[:3] = self._lo[:3] + np.array([0.6, 0.5, 0.25]) * (self._hi[:3] - self._lo[:3])
            out.append(qo)
        return self.angles_from_free(np.array(out))

    def centre_offsets(self, angles: ArrayLike) -> np.ndarray:
        """(K, 3) [m] the centre of the model's silhouette in the hand frame for each
        posture (K, 20) [rad]: the mean of points along every capsule, weighted by the
        capsule's outline area (2 r L + pi r^2). A cold start puts it at the triangulated
        blob centroids (the blob's centre lies near the palm, not at the fingers)."""
        q = np.asarray(angles, dtype=np.float64).reshape(-1, 20)
        kp = np.stack(
            [
                self.model.forward(HandPose(side=self.model.side, wrist_pose=np.eye(4), angles=a))
                for a in q
            ]
        )
        segs, radii, _, _ = self.geometry.primitives(kp)
        u = np.linspace(0.1, 0.9, 5)[None, None, :, None]
        pts = segs[:, :, None, 0] * (1.0 - u) + segs[:, :, None, 1] * u  # (K, S, 5, 3)
        length = np.linalg.norm(segs[:, :, 1] - segs[:, :, 0], axis=2)  # (K, S)
        w = 2.0 * radii[None] * length + np.pi * radii[None] ** 2
        return np.asarray((pts.mean(axis=2) * w[..., None]).sum(axis=1) / w.sum(axis=1)[:, None])

    def _pose(self, x: np.ndarray, r0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.tile(np.eye(4), (len(x), 1, 1))
        w[:, :3, :3] = r0 @ _rodrigues(x[:, :3])
        w[:, :3, 3] = x[:, 3:6]
        return w, self.angles_from_free(x[:, 6:])

    # ------------------------------------------------------------------ residuals
    def residuals(
        self,
        x: np.ndarray,
        r0: np.ndarray,
        views: tuple[Silhouette, Silhouette],
        prior: np.ndarray,
        tips: np.ndarray,
        tips_seen: np.ndarray,
    ) -> np.ndarray:
        """(B, M) residuals of (B, 21) parameter vectors (rotvec, t, free angles).

        The vectorised numpy reference of the compiled kernel that the fit uses
        (`residuals_jacobian`); same residuals, tip rows only for ``tips_seen``.
        """
        cfg = self.config
        w, q = self._pose(x, r0)
        kp = self.model.forward_batch(w, q)  # (B, 21, 3) left camera
        segs, radii, pts, r_pts = self.geometry.primitives(kp)
        b, s = segs.shape[:2]
        n_p = pts.shape[1]
        allp = np.concatenate([pts.reshape(-1, 3), segs.reshape(-1, 3)])
        xr = allp @ self.rig.R.T + self.rig.T
        uv_l, uv_r = self.rig.project(allp)
        out = []
        for k, (sil, uv, z) in enumerate(
            ((views[0], uv_l, allp[:, 2]), (views[1], uv_r, xr[:, 2]))
        ):
            f = self._f[k]
            zz = np.maximum(z, 0.05)
            uv_p = uv[: b * n_p].reshape(b, n_p, 2)
            rp = f * r_pts[None, :] / zz[: b * n_p].reshape(b, n_p)
            sd = sample_sdf(sil, uv_p)
            out.append(cfg.inside_weight * np.maximum(cfg.inside_margin * rp - sd, 0.0))
        for k, (sil, uv, z) in enumerate(
            ((views[0], uv_l, allp[:, 2]), (views[1], uv_r, xr[:, 2]))
        ):
            f = self._f[k]
            zz = np.maximum(z, 0.05)
            ends = np.nan_to_num(uv[b * n_p :].reshape(b, s, 2, 2), nan=1e4)
            re = f * radii[None, :, None] / zz[b * n_p :].reshape(b, s, 2)
            ax, ay = ends[:, None, :, 0, 0], ends[:, None, :, 0, 1]  # (B, 1, S)
            bx = ends[:, None, :, 1, 0] - ax
            by = ends[:, None, :, 1, 1] - ay
            cx = sil.contour[None, :, 0, None] - ax  # (B, C, S)
            cy = sil.contour[None, :, 1, None] - ay
            den = np.maximum(bx * bx + by * by, 1e-9)
            tt = np.clip((cx * bx + cy * by) / den, 0.0, 1.0)
            d = np.sqrt(np.square(cx - tt * bx) + np.square(cy - tt * by))
            rr = re[:, None, :, 0] + (re[:, None, :, 1] - re[:, None, :, 0]) * tt
            out.append(cfg.contour_weight * np.min(d - rr, axis=2))
        pr = (x - prior) * self._inv_sigma
        out.append(pr)
        if tips_seen.any():
            dt = (kp[:, _TIPS[tips_seen]] - tips[tips_seen]) / cfg.tip_sigma
            out.append(dt.reshape(b, -1))
        return np.concatenate(out, axis=1)

    def _kernel_args(
        self,
        views: tuple[Silhouette, Silhouette],
        r0: np.ndarray,
        prior: np.ndarray,
        tips: np.ndarray,
        tips_seen: np.ndarray,
        tip_sigma: float | None = None,
    ) -> tuple[Any, ...]:
        """The compiled kernels' arguments after the parameters (one start); measured
        tips weigh 1 / ``tip_sigma`` (default ``config.tip_sigma``)."""
        sigma = self.config.tip_sigma if tip_sigma is None else tip_sigma
        tw = np.where(tips_seen, 1.0 / sigma, 0.0)
        tp = np.where(tips_seen[:, None], tips, 0.0)
        links, rots, bases, coup, mirror, tip_r, u, seg_r, in_r, cams, dists, rr, tr = self._geo
        origins = np.array(
            [[*views[0].origin, views[0].scale], [*views[1].origin, views[1].scale]],
            dtype=np.float64,
        )  # (2, 3): cell (0, 0) centre [px], pixels per cell
        return (
            np.ascontiguousarray(r0, dtype=np.float64), prior, self._inv_sigma, tp, tw,
            links, rots, bases, coup, mirror, tip_r, u, seg_r, in_r, cams, dists, rr, tr,
            views[0].sdf, views[1].sdf, origins, views[0].contour, views[1].contour,
            self._weights, self._steps,
        )  # fmt: skip

    def residuals_jacobian(
        self,
        x: ArrayLike,
        r0: ArrayLike,
        views: tuple[Silhouette, Silhouette],
        prior: ArrayLike,
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (M,) and Jacobian (M, 21) of one parameter vector (compiled).

        Rows as `residuals` except that all 15 tip rows are present (zero for tips not in
        ``tips_seen``). ``x``: (21,) rotation vector relative to ``r0`` (3, 3), wrist
        position [m], free angles [rad].
        """
        xx = np.asarray(x, dtype=np.float64).reshape(21)
        tp = np.zeros((5, 3)) if tips is None else np.asarray(tips, dtype=np.float64)
        ts = np.zeros(5, bool) if tips_seen is None else np.asarray(tips_seen, bool)
        args = self._kernel_args(
            views, np.asarray(r0, dtype=np.float64), np.asarray(prior, np.float64), tp, ts
        )
        n_sil = 2 * len(self._geo[8]) + len(views[0].contour) + len(views[1].contour)
        res = np.empty(n_sil + 36)
        jac = np.empty((n_sil + 36, 21))
        kernel_args: tuple[Any, ...] = (*args, True, res, jac)
        _residuals_jacobian(xx, *kernel_args)
        return res, jac

    # ------------------------------------------------------------------------ fit
    def fit(
        self,
        views: tuple[Silhouette, Silhouette],
        init: HandPose,
        warm: bool = True,
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
        prior: HandPose | None = None,
        cold_starts: ArrayLike | None = None,
    ) -> FitResult:
        """Fit the model to the two silhouettes.

        Args:
            views: left and right `Silhouette`.
            init: starting pose (wrist_pose = hand_to_left [m]); also the prior's centre
                unless ``prior`` is given.
            warm: True when ``init`` is a prediction from the previous frames' fits (one
                start, ``max_nfev`` iterations; the finger search above
                ``search_rms_px``, the generic postures above ``restart_rms_px``).
                Cold: the generic `hypotheses` postures, each also with the palm turned
                half about its long axis, ``first_nfev`` iterations each; the best fit is
                refined and kept.
            tips: (5, 3) [m] measured tips (left camera frame), optional anchors.
            tips_seen: (5,) bool which of ``tips`` are measured.
            prior: centre of the joint-angle prior (default ``init``).
            cold_starts: (K, 4, 4) wrist poses for a cold fit instead of ``init``'s and
                its half turn; each is tried with every generic posture, the
                ``cold_keep`` best by their starting cost are refined.
        """
        cfg = self.config
        if init.side != self.model.side:
            raise VisionError(f"init pose is a {init.side!r} hand, the model {self.model.side!r}")
        tp = np.zeros((5, 3)) if tips is None else np.asarray(tips, dtype=np.float64)
        ts = np.zeros(5, bool) if tips_seen is None else np.asarray(tips_seen, bool).copy()
        ts &= np.isfinite(tp).all(axis=1)
        w0 = np.asarray(init.wrist_pose, dtype=np.float64)
        q_init = np.asarray((prior or init).angles, dtype=np.float64)
        best: _Best | None = None
        nfev = 0
        if warm:
            best, nfev = self._run(
                [(w0[:3, :3], w0[:3, 3], np.asarray(init.angles))],
                q_init,
                views,
                tp,
                ts,
                cfg.max_nfev,
            )
            if best is not None and best[0] > cfg.search_rms_px:
                found, n = self._finger_search(best, views, tp, ts)
                nfev += n
                if found is not None and found[0] < best[0]:
                    best = found
        if best is None or best[0] > cfg.restart_rms_px:
            if cold_starts is None:
                flip = np.diag([-1.0, -1.0, 1.0])  # half turn about the hand's long axis
                wf = w0.copy()
                wf[:3, :3] = w0[:3, :3] @ flip
                poses = np.stack([w0, wf])
            else:
                poses = np.asarray(cold_starts, dtype=np.float64).reshape(-1, 4, 4)
            hyp = self._hyp
            all_p = np.repeat(poses, len(hyp), axis=0)
            all_q = np.tile(hyp, (len(poses), 1))
            # a warm fit that failed refines fewer starts (bounded frame time)
            keep = cfg.cold_keep if best is None else min(cfg.cold_keep, cfg.cold_per_frame)
            cost0 = self._start_costs(all_p, all_q, views, tp, ts)
            order = np.argsort(cost0)[:keep]
            starts = [(all_p[i, :3, :3], all_p[i, :3, 3], all_q[i]) for i in order]
            cold, n = self._run(starts, q_init, views, tp, ts, cfg.first_nfev, cfg.cold_tip_sigma)
            nfev += n + len(all_p)
            if cold is not None:
                cold, n = self._polish(cold, views, tp, ts)
                nfev += n
            if cold is not None and (best is None or cold[0] < best[0]):
                best = cold
        if best is None:  # pragma: no cover - there is always a start
            raise VisionError("model fit had no starting pose")
        return self._result(best, nfev)

    def fit_starts(
        self,
        views: tuple[Silhouette, Silhouette],
        poses: ArrayLike,
        angles: ArrayLike,
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
        exclude: ArrayLike | None = None,
        refine: int | None = None,
    ) -> ColdStep:
        """One step of a cold search spread over frames.

        Every start not in ``exclude`` is scored by its starting silhouette cost (one
        compiled batch); the ``refine`` best (default ``cold_per_frame``) are refined
        (``first_nfev`` iterations, the prior centred on each start), the best of them
        polished (longer refinement, the finger search). The caller keeps the refined
        indices and excludes them on the next frame, so successive frames go down the
        ranking instead of repeating one costly search.

        Args:
            views: left and right `Silhouette`.
            poses: (K, 4, 4) wrist poses (hand_to_left [m]).
            angles: (K, 20) joint angles [rad] of each start.
            tips, tips_seen: measured tips as anchors (see `fit`).
            exclude: (K,) bool starts not to refine (already tried).
            refine: starts refined in this call.

        Returns:
            `ColdStep`: the best fit (None when every start is excluded) and the indices
            refined.
        """
        cfg = self.config
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        q = np.asarray(angles, dtype=np.float64).reshape(-1, 20)
        if len(p) != len(q):
            raise VisionError(f"fit_starts: {len(p)} poses but {len(q)} angle rows")
        tp = np.zeros((5, 3)) if tips is None else np.asarray(tips, dtype=np.float64)
        ts = np.zeros(5, bool) if tips_seen is None else np.asarray(tips_seen, bool).copy()
        ts &= np.isfinite(tp).all(axis=1)
        ex = np.zeros(len(p), bool) if exclude is None else np.asarray(exclude, bool)
        cand = np.flatnonzero(~ex & np.isfinite(p).all(axis=(1, 2)))
        if len(cand) == 0:
            return ColdStep(None, np.zeros(0, np.intp))
        keep = cfg.cold_per_frame if refine is None else max(int(refine), 1)
        cost0 = self._start_costs(p[cand], q[cand], views, tp, ts)
        order = cand[np.argsort(cost0)[:keep]]
        starts = [(p[i, :3, :3], p[i, :3, 3], q[i]) for i in order]
        best, nfev = self._run(starts, None, views, tp, ts, cfg.first_nfev, cfg.cold_tip_sigma)
        nfev += len(cand)
        if best is None:
            return ColdStep(None, order)
        best, n = self._polish(best, views, tp, ts)
        return ColdStep(self._result(best, nfev + n), order)

    def _polish(
        self, best: _Best, views: tuple[Silhouette, Silhouette], tp: np.ndarray, ts: np.ndarray
    ) -> tuple[_Best, int]:
        """A cold fit refined longer (when within ``seed_rms_px``), then the finger
        search when between ``search_rms_px`` and ``polish_rms_px`` (a start further off
        is not one finger away); the better fit and the evaluations spent."""
        cfg = self.config
        _, xc, rc = best
        if best[0] > cfg.seed_rms_px:
            return best, 0
        wc, qc = self._pose(xc[None], rc)
        more, nfev = self._run(
            [(wc[0, :3, :3], wc[0, :3, 3], qc[0])], qc[0], views, tp, ts, 2 * cfg.first_nfev
        )
        if more is not None and more[0] < best[0]:
            best = more
        if cfg.search_rms_px < best[0] <= cfg.polish_rms_px:
            found, n = self._finger_search(best, views, tp, ts)
            nfev += n
            if found is not None and found[0] < best[0]:
                best = found
        return best, nfev

    def part_residuals(
        self, keypoints: ArrayLike, views: tuple[Silhouette, Silhouette]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Contour residuals by hand part: (6, 2) rms [px] and (6, 2) counts of the
        contour points of each view (columns left, right) whose nearest projected
        primitive belongs to each part (rows: thumb..little, palm with thenar).

        Each contour point's residual is its signed distance to the nearest capsule
        surface, as in the fit (NaN rms where a part has no point).

        Args:
            keypoints: (21, 3) [m] the hand's keypoints (left camera frame).
            views: left and right `Silhouette`.
        """
        part = np.where(np.arange(_N_SEG) < 15, np.arange(_N_SEG) // 3, 5)
        rms = np.full((6, 2), np.nan)
        count = np.zeros((6, 2), np.intp)
        caps = self._projected_capsules(*self._capsules(keypoints))
        for v, sil in enumerate(views):
            near, r = _nearest_capsules(_points(sil.contour, 2), *caps[v], *_EVERYWHERE[2])
            for g in range(6):
                m = part[near] == g
                count[g, v] = int(m.sum())
                if count[g, v]:
                    rms[g, v] = float(np.sqrt(np.mean(r[m] ** 2)))
        return rms, count

    def nearest_primitives(
        self, keypoints: ArrayLike, points: ArrayLike, view: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """For image points (N, 2) [px] of view ``view`` (0 left, 1 right): the index
        (N,) of the nearest projected primitive of the hand at ``keypoints`` (21, 3) [m]
        (0..14: finger capsules, thumb first, proximal to distal; then the palm's) and
        the signed distance (N,) [px] to its projected surface (negative inside)."""
        caps = self._projected_capsules(*self._capsules(keypoints))[view]
        return _nearest_capsules(_points(points, 2), *caps, *_EVERYWHERE[2])

    def _capsules(self, keypoints: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hand's capsules at ``keypoints`` (21, 3) [m]: start and end points (S, 3)
        each [m] and radii (S,) [m] (`_nearest_capsules`, constant radii)."""
        segs, radii, _, _ = self.geometry.primitives(
            np.asarray(keypoints, dtype=np.float64).reshape(1, 21, 3)
        )
        return np.ascontiguousarray(segs[0, :, 0]), np.ascontiguousarray(segs[0, :, 1]), radii

    def _projected_capsules(
        self, a: np.ndarray, b: np.ndarray, radii: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Capsules from ``a`` to ``b`` (S, 3) [m] of radii (S,) [m] projected into each
        view: their end pixels (S, 2) each and end radii (S,) each [px]
        (`_nearest_capsules`)."""
        ends = np.stack([a, b], axis=1).reshape(-1, 3)
        z = (ends[:, 2], ends @ self.rig.R[2] + float(self.rig.T.reshape(3)[2]))
        out = []
        for v, uv in enumerate(self.project(ends)):
            uv = uv.reshape(-1, 2, 2)  # a NaN capsule is never the nearest
            re = self._f[v] * radii[:, None] / np.maximum(z[v].reshape(-1, 2), 0.05)  # (S, 2)
            out.append(
                (
                    np.ascontiguousarray(uv[:, 0]),
                    np.ascontiguousarray(uv[:, 1]),
                    np.ascontiguousarray(re[:, 0]),
                    np.ascontiguousarray(re[:, 1]),
                )
            )
        return out

    def tip_evidence(
        self,
        keypoints: ArrayLike,
        views: tuple[Silhouette, Silhouette],
        points: ArrayLike,
    ) -> np.ndarray:
        """(5,) bool: which fitted tips the images show, for a hand beside an object.

        A tip counts as seen when, in both views, at least ``support_points`` points of
        the hand's own outline (`Silhouette.outline`, the object's edge left out; the
        sub-sampled contour where none was kept) lie within ``support_px`` of its
        distal capsule's projected surface and nearest to it (the tip forms the
        outline: a fingertip curled in front of the palm or behind the object does
        not), and the triangulated contour ``points`` (M, 3) [m] does not contradict
        it: where at least three points lie nearest to that capsule (within 1 cm),
        their median distance to its surface is within ``support_depth``.

        Args:
            keypoints: (21, 3) [m] the fitted hand's keypoints (left camera frame).
            views: left and right `Silhouette`.
            points: (M, 3) [m] triangulated contour points (NaN rows ignored).
        """
        cfg = self.config
        a, b, radii = self._capsules(keypoints)
        distal = 3 * np.arange(5) + 2
        ok = np.ones(5, bool)
        for sil, caps in zip(views, self._projected_capsules(a, b, radii), strict=True):
            c = sil.contour if sil.outline is None else sil.outline
            if len(c) == 0:
                return np.zeros(5, bool)
            counts = _outline_counts(_points(c, 2), *caps, distal, cfg.support_px)
            ok &= counts >= cfg.support_points
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        depth = _depth_medians(_points(p[np.isfinite(p).all(axis=1)], 3), a, b, radii, distal)
        return ok & ~(depth > cfg.support_depth)  # NaN (too few points): no say

    def surface_distance(self, keypoints: ArrayLike, points: ArrayLike) -> np.ndarray:
        """(N,) [m] distance of each 3D point (N, 3) (left camera frame) to the surface
        of the hand model at ``keypoints`` (21, 3) [m] (nearest capsule; negative
        inside; NaN points give NaN)."""
        return self.surface_nearest(keypoints, points)[1]

    def surface_nearest(
        self, keypoints: ArrayLike, points: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """For 3D points (N, 3) [m] (left camera frame): the index (N,) of the nearest
        capsule of the hand at ``keypoints`` (21, 3) [m] (numbered as in
        `nearest_primitives`) and the distance (N,) [m] to its surface (negative
        inside)."""
        a, b, radii = self._capsules(keypoints)
        return _nearest_capsules(_points(points, 3), a, b, radii, radii, *_EVERYWHERE[3])

    def partial(
        self, fit: FitResult, views: tuple[Silhouette, Silhouette], points: ArrayLike
    ) -> PartialFit:
        """Judge a fit rejected on ``max_rms_px`` as a partial fit of a hand partly
        hidden by an object (see ``ModelFitConfig.partial_rms_px``).

        Accepted when its rms is within ``partial_rms_px``, the palm's contour residuals
        within ``partial_palm_rms_px`` in both views (at least 8 points each) and the
        median distance of ``points`` (N, 3) [m], the triangulated contour (at least
        32 finite), to the model's surface within ``partial_depth``; ``fingers`` names
        the fingers whose own contour points fit (``part_rms_px``, ``part_points``).
        """
        cfg = self.config
        rms, count = self.part_residuals(fit.keypoints, views)
        fingers = (count[:5].min(axis=1) >= cfg.part_points) & (
            np.nan_to_num(rms[:5], nan=np.inf).max(axis=1) <= cfg.part_rms_px
        )
        palm = rms[5]
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        p = p[np.isfinite(p).all(axis=1)]
        depth = (
            float(np.median(np.abs(self.surface_distance(fit.keypoints, p))))
            if len(p) >= 32
            else np.inf
        )
        ok = bool(
            np.isfinite(fit.keypoints).all()
            and fit.rms_px <= cfg.partial_rms_px
            and count[5].min() >= 8
            and np.nan_to_num(palm, nan=np.inf).max() <= cfg.partial_palm_rms_px
            and depth <= cfg.partial_depth
        )
        return PartialFit(ok, fingers & ok, palm, depth)

    def _result(self, best: _Best, nfev: int) -> FitResult:
        """The `FitResult` of a fit (accepted on ``max_rms_px``)."""
        cost, x, r0 = best
        w, q = self._pose(x[None], r0)
        pose = HandPose(
            side=self.model.side,
            wrist_pose=w[0],
            angles=q[0],
            residuals=np.zeros(5),
            clamped=np.zeros(5, bool),
        )
        kp = self.model.forward(pose)
        ok = bool(np.isfinite(kp).all() and cost <= self.config.max_rms_px)
        return FitResult(pose, kp, kp[_TIPS].copy(), cost, ok, nfev)

    def _variants(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per finger: the free-angle columns and a grid of values for them."""
        out = []
        for f in range(5):
            cols = np.array([1, 2]) if f else np.array([0, 1, 2])
            lo, hi = self._lo[3 * f + cols], self._hi[3 * f + cols]
            axes = [
                np.linspace(a + 0.1 * (b - a), b - 0.1 * (b - a), 3 if f else 5)
                for a, b in zip(lo, hi, strict=True)
            ]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(cols))
            out.append((6 + 3 * f + cols, grid))
        return out

    def _finger_search(
        self,
        best: _Best,
        views: tuple[Silhouette, Silhouette],
        tp: np.ndarray,
        ts: np.ndarray,
    ) -> tuple[_Best | None, int]:
        """Grid values finger by finger around a fit, the winners combined and refined."""
        _, x, r0 = best
        variants = self._variants()
        xs = [x[None]]
        for cols, grid in variants:
            v = np.repeat(x[None], len(grid), axis=0)
            v[:, cols] = grid
            xs.append(v)
        xb = np.ascontiguousarray(np.concatenate(xs))
        args = self._kernel_args(self._screening(views), r0, x.copy(), tp, ts)
        cost = _silhouette_costs(xb, self.config.loss_scale_px, *args)
        x_new = x.copy()
        k = 1
        changed = False
        for cols, grid in variants:
            j = int(np.argmin(cost[k : k + len(grid)]))
            if cost[k + j] < cost[0]:
                x_new[cols] = grid[j]
                changed = True
            k += len(grid)
        if not changed:
            return None, len(xb)
        q = self.angles_from_free(x_new[None, 6:])[0]
        w = np.eye(4)
        w[:3, :3] = r0 @ _rodrigues(x_new[None, :3])[0]
        w[:3, 3] = x_new[3:6]
        found, n = self._run([(w[:3, :3], w[:3, 3], q)], q, views, tp, ts, self.config.max_nfev)
        return found, n + len(xb)

    def _start_vector(self, t0: np.ndarray, q0: np.ndarray) -> np.ndarray:
        eps = 1e-6
        return np.concatenate([np.zeros(3), t0, np.clip(q0[_FREE], self._lo + eps, self._hi - eps)])

    def _screening(self, views: tuple[Silhouette, Silhouette]) -> tuple[Silhouette, Silhouette]:
        """The views with every ``screen_stride``-th contour point, for ranking
        candidates (starts, finger grid values) before they are refined."""
        k = self.config.screen_stride
        if k <= 1:
            return views
        return (
            views[0]._replace(contour=np.ascontiguousarray(views[0].contour[::k])),
            views[1]._replace(contour=np.ascontiguousarray(views[1].contour[::k])),
        )

    def _start_costs(
        self,
        poses: np.ndarray,
        angles: np.ndarray,
        views: tuple[Silhouette, Silhouette],
        tp: np.ndarray,
        ts: np.ndarray,
    ) -> np.ndarray:
        """(K,) starting silhouette cost of each start (wrist pose (K, 4, 4), angles
        (K, 20)) on the screening views, one compiled batch (rotations as rotation
        vectors about identity)."""
        eps = 1e-6
        xs = np.empty((len(poses), 21))
        xs[:, :3] = _rotvecs(poses[:, :3, :3])
        xs[:, 3:6] = poses[:, :3, 3]
        xs[:, 6:] = np.clip(angles[:, _FREE], self._lo + eps, self._hi - eps)
        args = self._kernel_args(self._screening(views), np.eye(3), xs[0].copy(), tp, ts)
        return np.asarray(_silhouette_costs(xs, self.config.loss_scale_px, *args))

    def _run(
        self,
        starts: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
        q_init: np.ndarray | None,
        views: tuple[Silhouette, Silhouette],
        tp: np.ndarray,
        ts: np.ndarray,
        iters: int,
        tip_sigma: float | None = None,
    ) -> tuple[_Best | None, int]:
        """Levenberg-Marquardt from each start; the best (rms_px, x, r0) and the
        residual evaluations. The angle prior is centred on ``q_init`` (None: on each
        start's own angles); measured tips weigh as in `_kernel_args`."""
        lo, hi = self._bounds
        best: _Best | None = None
        nfev = 0
        for r0, t0, q0 in starts:
            x0 = self._start_vector(t0, q0)
            prior = x0.copy()
            if q_init is not None:
                prior[6:] = np.clip(q_init[_FREE], self._lo, self._hi)
            args = self._kernel_args(views, r0, prior, tp, ts, tip_sigma)
            x, rms, n = _lm_fit(x0, lo, hi, iters, self.config.loss_scale_px, *args)
            nfev += int(n)
            if np.isfinite(rms) and (best is None or rms < best[0]):
                best = (float(rms), np.asarray(x), np.asarray(r0, dtype=np.float64))
        return best, nfev


__all__ = [
    "MODEL_FIT_CONFIDENCE",
    "MODEL_HIDDEN_CONFIDENCE",
    "ColdStep",
    "FitResult",
    "ModelFitConfig",
    "PartialFit",
    "Silhouette",
    "SilhouetteFitter",
    "prepare_silhouette",
    "sample_sdf",
]
