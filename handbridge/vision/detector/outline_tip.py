"""A filled tip's depth from its own finger's triangulated outline.

On a frame without an accepted fit, a tip the contour does not report and whose cap is
not measured in both views (`tip_cap`) takes the detector's value. Where the hand's
triangulated contour has points of the tip's own finger near the detected tip (within
``FusionConfig.refine_radius``), the most distal of them along the detected finger says
how deep the tip lies: the outline's depth comes from the silhouettes' edges, the
detected tip's from the detector's two 2D tips (a pixel of disparity is 5 mm at half a
metre). The outline point itself is often on the finger's side or a neighbour's edge,
off the tip across the finger, so `outline_tips` keeps where the tip lies in the image
and takes only the depth: the tip is the point of its view's ray at the outline's depth,
that view's cap centre plus one radius along the finger where the cap forms one view's
outline (`tip_cap.fit_cap`; both views' caps average), else the detected tip moved along
the left camera's ray. ``depth_only`` False moves the tip to the outline point (before).

Tuning (the resolve step replayed on the fused tracker's frames of 7 capsule hands,
`bench_capsule_fit`-style cases other than bench_vs_mediapipe's, 466 filled tips; the
median of all reported tips [mm]): to the outline point 2.01, the outline's depth on the
detected tip's ray 1.98, with one view's cap 1.97 (the filled tips 2.98 -> 2.85); our
own renders (4 cases) unchanged.
"""

from __future__ import annotations

import numpy as np

from handbridge.hand import TIP_INDICES
from handbridge.stereo import StereoRig
from handbridge.vision.detector.fill_value import point_on_ray
from handbridge.vision.detector.stereo import StereoDetection
from handbridge.vision.detector.tip_cap import TipCapConfig, contour_spacing, fit_cap

_TIPS = np.array(TIP_INDICES)


def outline_points(
    tips: np.ndarray,
    dip: np.ndarray,
    contour3d: np.ndarray,
    radius: float,
    which: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Each ``which`` (5,) bool tip's most distal point of its own finger's outline.

    Args:
        tips: (5, 3) [m] the detected tips (moved to the distal points, `tip_offset`).
        dip: (5, 3) [m] the detected DIPs (their fingers' distal segments run to ``tips``).
        contour3d: (M, 3) [m] the triangulated contour (left camera frame).
        radius: [m] only outline points within this distance of a tip.
        which: (5,) bool the tips to look for.

    Returns:
        ``(points (5, 3) [m], found (5,) bool)``: of the outline points within ``radius``
        nearer the tip's distal segment than any other's, the most distal along it
        (``tips`` where none is found).
    """
    value = np.array(tips, dtype=np.float64)
    found = np.zeros(5, bool)
    finger = tips - dip
    finger /= np.maximum(np.linalg.norm(finger, axis=1, keepdims=True), 1e-9)
    for i in np.flatnonzero(which):
        near = contour3d[np.linalg.norm(contour3d - tips[i], axis=1) <= radius]
        if len(near):
            # only points nearer this finger's distal segment than any other's
            # (a neighbouring finger's outline lies within the radius too)
            own = np.argmin(segment_distances(near, dip, tips), axis=1) == i
            if own.any():
                value[i] = near[own][np.argmax(near[own] @ finger[i])]
                found[i] = True
    return value, found


def outline_tips(
    rig: StereoRig,
    det: StereoDetection,
    tips: np.ndarray,
    contour3d: np.ndarray,
    radius: float,
    which: np.ndarray,
    contours: tuple[np.ndarray, np.ndarray] | None = None,
    cap: TipCapConfig | None = None,
    depth_only: bool = True,
) -> np.ndarray:
    """The ``which`` (5,) bool tips placed by their fingers' outline (module docstring).

    Args:
        rig: the stereo rig.
        det: the frame's detection (its tips moved to the distal points, `tip_offset`).
        tips: (5, 3) [m] the detected tips' values so far (left camera frame).
        contour3d: (M, 3) [m] the triangulated contour.
        radius: [m] `FusionConfig.refine_radius`.
        which: (5,) bool the tips to place.
        contours: the left and right views' (N, 2) [px] hand contours, for a cap in one
            view (None: no cap looked for).
        cap: the cap fit's gates (None: no cap looked for).
        depth_only: take only the outline's depth (False: the outline point).

    Returns:
        (5, 3) [m] the tips, those with an outline point of their own finger moved.
    """
    tips = np.asarray(tips, dtype=np.float64)
    kp = np.asarray(det.keypoints, dtype=np.float64)
    points, found = outline_points(tips, kp[_TIPS - 1], contour3d, radius, which)
    if not depth_only:
        return points
    out = np.array(tips)
    views = (np.asarray(det.left.keypoints), np.asarray(det.right.keypoints))
    cams = (rig.left, rig.right)
    lines = steps = None
    if cap is not None and contours is not None and found.any():
        lines = [np.asarray(c, dtype=np.float64).reshape(-1, 2) for c in contours]
        steps = [contour_spacing(c) for c in lines]
    for i in np.flatnonzero(found & (tips[:, 2] > 1e-6)):
        t = _TIPS[i]
        finger = kp[t] - kp[t - 1]
        norm = float(np.linalg.norm(finger))
        depth = (float(points[i, 2]), float(rig.to_right(points[i][None])[0, 2]))
        capped = []
        if cap is not None and lines is not None and steps is not None:
            for v in (0, 1):
                if not (norm > 1e-9 and depth[v] > 0):
                    continue
                c = fit_cap(
                    lines[v],
                    views[v][t],
                    views[v][t] - views[v][t - 1],
                    depth[v],
                    float(cams[v].fx),
                    cap,
                    steps[v],
                )
                if c is not None:
                    centre = point_on_ray(rig, v, c.centre, depth[v])
                    capped.append(centre + c.radius * depth[v] / cams[v].fx * finger / norm)
        if capped:
            out[i] = np.mean(capped, axis=0)
        else:  # on the left camera's ray through the detected tip
            out[i] = tips[i] * (depth[0] / tips[i, 2])
    return out


def segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, K) distances [m] of (N, 3) points to the K segments a[k] -> b[k] (NaN: inf)."""
    ab = b - a  # (K, 3)
    ap = points[:, None, :] - a[None]  # (N, K, 3)
    s = np.clip(
        np.einsum("nkj,kj->nk", ap, ab) / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-12), 0, 1
    )
    d = np.linalg.norm(ap - s[..., None] * ab[None], axis=2)
    return np.asarray(np.nan_to_num(d, nan=np.inf))
