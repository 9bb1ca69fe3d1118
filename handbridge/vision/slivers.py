"""Slivers seen in one view only: a fingertip sliver under a part's size
(``TrackerConfig.sliver_area``) stays in a view's silhouette only where the other view
shows skin at the depths of the predicted fingers' ends (`paired_slivers`); a skin speck
beside an object, or a fingertip the other view hides, leaves it. Units: metres,
pixels.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from handbridge.stereo import StereoRig
from handbridge.vision.views import View

SLIVER_MARGIN = 0.03
"""[m] how far beyond the depths of the predicted fingers' ends (tips and distal
joints; or farther than the palm estimate) a sliver's match in the other view is
sought."""
SLIVER_NEARER = 0.12
"""[m] without a prediction: how much nearer the cameras than the palm estimate (a
fingertip lies up to a hand length nearer)."""
SLIVER_STEP = 0.005
"""[m] the depth step of that search."""
SLIVER_PAIRED = 0.5
"""The fraction of a sliver's pixels that must fall on the other view's silhouette at
one of those depths."""


def paired_slivers(
    rig: StereoRig, views: tuple[View, View], depths: tuple[float, float]
) -> tuple[View, View]:
    """``views`` without the slivers (``View.slivers``) that the other view does not
    show: at least `SLIVER_PAIRED` of a sliver's pixels, moved as a point at its
    centroid moves between the views at some depth [m] (camera z) within ``depths``
    (near, far; NaN: none is kept), in steps of `SLIVER_STEP`, must fall on the other
    view's silhouette."""
    out = list(views)
    for a in (0, 1):
        va, vb = views[a], views[1 - a]
        if va.slivers is None or va.whole is None:
            continue
        n, lab = cv2.connectedComponents(va.slivers.view(np.uint8), connectivity=8)
        drop = np.zeros_like(va.slivers)
        for j in range(1, n):
            ys, xs = np.nonzero(lab == j)
            keep = False
            sil_b = vb.silhouette
            if np.isfinite(depths).all() and sil_b is not None:
                ua = np.column_stack([xs, ys]) + np.asarray(va.origin, dtype=np.float64)
                cam = rig.left if a == 0 else rig.right
                ray = np.linalg.solve(cam.K, np.array([*ua.mean(axis=0), 1.0]))
                n_z = max(int(np.ceil((depths[1] - depths[0]) / SLIVER_STEP)), 1) + 1
                z = np.linspace(max(depths[0], 0.05), max(depths[1], 0.05), n_z)
                pts = ray[None] * (z / ray[2])[:, None]
                if a == 1:  # right camera frame -> left camera frame
                    pts = (pts - rig.T) @ rig.R
                uv_b = rig.project(pts)[1 - a]
                hb, wb = sil_b.shape
                for off in uv_b - ua.mean(axis=0):
                    q = np.rint(ua + off - np.asarray(vb.origin)).astype(np.int64)
                    ok = (q[:, 0] >= 0) & (q[:, 0] < wb) & (q[:, 1] >= 0) & (q[:, 1] < hb)
                    hits = int(sil_b[q[ok, 1], q[ok, 0]].sum())
                    if hits >= SLIVER_PAIRED * len(xs):
                        keep = True
                        break
            if not keep:
                drop |= lab == j
        if drop.any():
            whole = va.whole & ~drop
            grown = cv2.dilate(drop.view(np.uint8), np.ones((3, 3), np.uint8)) > 0
            o = np.asarray(va.origin)
            parts = []
            for c in va.parts:
                p0 = np.rint(c[0] - o).astype(np.int64)
                inside = 0 <= p0[1] < grown.shape[0] and 0 <= p0[0] < grown.shape[1]
                if not (inside and grown[p0[1], p0[0]]):
                    parts.append(c)
            rest = va.slivers & ~drop
            out[a] = replace(
                va,
                parts=parts,
                whole=whole if parts else None,
                slivers=rest if rest.any() else None,
            )
    return out[0], out[1]


__all__ = ["SLIVER_MARGIN", "SLIVER_NEARER", "SLIVER_PAIRED", "SLIVER_STEP", "paired_slivers"]
