"""Image edges along a fitted fingertip's outline (`outline_edges`): evidence for a tip
the silhouette does not constrain.

A fingertip curled in front of the palm or of a neighbouring finger lies inside the
hand's silhouette in both views: no outline point belongs to it, and the fit's value
for it is only as good as its prior (in tuning, half of such tips the occluder test
withheld were over 10 mm off). But where the finger lies in front of the skin behind
it, the image shows the finger's own edge (shading, a shadow, the depth step). The
fitted tip's distal capsule is projected into each view; along its end cap and its
sides the image's gradient across the outline is searched for its strongest point
within ``search_px``; the fraction of those samples whose strongest point lies within
``tol_px`` of the projected outline (and is a real edge, ``min_gradient``) is the
tip's support in that view. A tip placed where the finger is lines up with its edges
in both views; one placed elsewhere inside the silhouette meets edges at random.
Units: pixels; gradients in grey levels per pixel (a 3x3 Sobel of the channel mean).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import TIP_INDICES
from handbridge.stereo import StereoRig

_DISTAL = [3, 7, 11, 15, 19]  # each finger's last joint before the tip (21-keypoint order)
_STEP_PX = 0.5  # the profile's step across the outline


def _template() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The outline samples in a tip's own image frame (along the bone, across it): for
    each, the fraction of the way from the distal joint to the sphere's centre, its
    offset from that point in sphere radii, and its outward normal. Nine over the end
    cap's half circle, five pairs along the sides (30-100 % of the way)."""
    angles = np.linspace(-np.pi / 2, np.pi / 2, 9)
    cap = np.column_stack([np.cos(angles), np.sin(angles)])
    along = np.linspace(0.3, 1.0, 5)
    sides = np.array([[0.0, s] for _ in along for s in (1.0, -1.0)])
    where = np.concatenate([np.ones(len(cap)), np.repeat(along, 2)])
    normals = np.concatenate([cap, sides])
    return where, normals.copy(), normals


_WHERE, _OFFSET, _NORMAL = _template()


@dataclass(frozen=True)
class TipEdgeConfig:
    """When a fitted tip the occluder test withholds is reported because the images show
    its outline's edges in both views (verdict ``"edges"``, `TipJudge.judge`)."""

    enabled: bool = True
    """Report such tips at all (False: the occluder test's verdict stands)."""
    fraction: float = 0.68
    """The fraction of the outline samples whose strongest edge lies on the projected
    outline, in each view (tuning, random, waving and rotating renders of seeds
    6201-6228: withheld tips over 10 mm off had a median of 0.11, those within 10 mm
    0.47; at 0.68 about one in seven of the latter and none of the former passed;
    tracked, the 29 tips so reported were 4.2 mm off (median), p90 7.5 mm, two 13-16 mm)
    (in (0, 1])."""
    search_px: float = 6.0
    """[px] how far across the outline, each way, the strongest edge is searched (> 0)."""
    tol_px: float = 1.5
    """[px] how close to the projected outline it must lie (> 0, < ``search_px``)."""
    min_gradient: float = 20.0
    """[grey levels / px] the weakest gradient that counts as an edge (tuning: 10-40
    gave the same counts) (>= 0)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction <= 1.0:
            raise ConfigError(f"TipEdgeConfig.fraction must be in (0, 1], got {self.fraction!r}")
        if not self.search_px > 0.0:
            raise ConfigError(f"TipEdgeConfig.search_px must be > 0, got {self.search_px!r}")
        if not 0.0 < self.tol_px < self.search_px:
            raise ConfigError(
                f"TipEdgeConfig.tol_px must be in (0, search_px={self.search_px!r}), "
                f"got {self.tol_px!r}"
            )
        if not self.min_gradient >= 0.0:
            raise ConfigError(f"TipEdgeConfig.min_gradient must be >= 0, got {self.min_gradient!r}")


def outline_edges(
    rig: StereoRig,
    keypoints: np.ndarray,
    radii: np.ndarray,
    images: tuple[np.ndarray, np.ndarray],
    which: np.ndarray,
    config: TipEdgeConfig,
) -> np.ndarray:
    """(5,) the lower of the two views' edge support of each fitted tip (FINGERS order;
    NaN where not ``which``).

    Args:
        rig: the stereo rig.
        keypoints: (21, 3) [m] the fitted hand (left camera frame).
        radii: (5,) [m] the fingers' radii (each tip sphere's).
        images: the left and right images, (h, w, 3) or (h, w).
        which: (5,) bool the tips to measure.
        config: the search's settings.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape != (21, 3) or np.asarray(radii).shape != (5,):
        raise VisionError(
            f"outline_edges takes (21, 3) keypoints and (5,) radii, got {kp.shape} "
            f"and {np.asarray(radii).shape}"
        )
    out = np.full(5, np.nan)
    ids = np.flatnonzero(np.asarray(which, bool))
    if not len(ids):
        return out
    tips = kp[list(TIP_INDICES)]
    d = tips - kp[_DISTAL]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    centres = tips - d * np.asarray(radii, dtype=np.float64)[:, None]
    projected = rig.project(np.concatenate([centres, kp[_DISTAL]]))
    support = np.full((5, 2), np.nan)
    for v, (img, cam) in enumerate(zip(images, (rig.left, rig.right), strict=True)):
        uv = projected[v]
        for i in ids:
            r_px = float(cam.fx) * float(radii[i]) / max(float(centres[i, 2]), 0.05)
            support[i, v] = _view_support(img, uv[i], uv[5 + i], r_px, config)
    out[ids] = support[ids].min(axis=1)
    return out


def _view_support(
    image: np.ndarray, centre: np.ndarray, joint: np.ndarray, r_px: float, cfg: TipEdgeConfig
) -> float:
    """One view's edge support of one tip: the tip sphere's projected centre ``centre``
    (2,) [px], its distal joint's ``joint`` (2,), the sphere's radius ``r_px``; NaN
    when the projection is degenerate or leaves the image."""
    axis = centre - joint
    length = float(np.linalg.norm(axis))
    if not (np.isfinite(axis).all() and length > 1e-6 and r_px > 0.0):
        return float("nan")
    ax = axis / length
    frame = np.array([ax, [-ax[1], ax[0]]])  # rows: along the bone, across it
    pts = joint + _WHERE[:, None] * axis + r_px * (_OFFSET @ frame)
    nrms = _NORMAL @ frame
    offs = np.arange(-cfg.search_px, cfg.search_px + 0.5 * _STEP_PX, _STEP_PX)
    prof = pts[:, None] + offs[None, :, None] * nrms[:, None]  # (S, P, 2)
    h, w = image.shape[:2]
    coords = prof.reshape(-1, 2).T.copy()  # (2, S * P): contiguous rows reduce fast
    lo = np.floor(coords.min(axis=1)).astype(int) - 3
    hi = np.ceil(coords.max(axis=1)).astype(int) + 4
    if lo[0] < 0 or lo[1] < 0 or hi[0] > w or hi[1] > h:
        return float("nan")
    crop = image[lo[1] : hi[1], lo[0] : hi[0]]
    grey = crop.astype(np.float32) if crop.ndim == 2 else _channel_mean(crop)
    grey = cv2.GaussianBlur(grey, (3, 3), 0.8)
    grad = cv2.merge(
        [cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)]
    )
    local = (prof - lo).astype(np.float32)
    g = cv2.remap(grad, local[..., 0], local[..., 1], cv2.INTER_LINEAR)  # (S, P, 2)
    across = np.abs(g[..., 0] * nrms[:, None, 0] + g[..., 1] * nrms[:, None, 1])
    best = offs[np.argmax(across, axis=1)]
    on = (np.abs(best) <= cfg.tol_px) & (across.max(axis=1) > cfg.min_gradient)
    return float(on.mean())


def _channel_mean(crop: np.ndarray) -> np.ndarray:
    """(h, w) float32 mean of the channels of ``crop`` (h, w, c): the same values as
    ``crop.mean(axis=2, dtype=np.float32)`` (a sum of 8-bit channels is exact in
    float32), several times faster on a small crop than numpy's reduction over its
    short last axis."""
    grey = crop[..., 0].astype(np.float32)
    for c in range(1, crop.shape[2]):
        grey += crop[..., c]
    grey /= np.float32(crop.shape[2])
    return grey


__all__ = ["TipEdgeConfig", "outline_edges"]
