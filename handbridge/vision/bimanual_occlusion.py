"""The tips of the hand behind flagged not seen where the front hand covers them (step 5
of `bimanual.BimanualTracker.observe`): never measured on the wrong hand.

Units: metres (left camera frame), pixels.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from handbridge.stereo import StereoRig
from handbridge.vision.observation import HandObservation
from handbridge.vision.tracker import HandTracker


def hide_occluded_tips(
    hands: tuple[HandObservation, HandObservation],
    trackers: tuple[HandTracker, HandTracker],
    rig: StereoRig,
    occlusion_radius: float,
) -> tuple[HandObservation, HandObservation]:
    """The hand behind with its tips on the front hand's mask flagged not seen: within
    ``occlusion_radius`` times its widest finger's radius of a front-hand pixel."""
    if not (hands[0].has_hand and hands[1].has_hand):
        return hands
    z = [float(h.palm_pose[2, 3]) for h in hands]
    front = 0 if z[0] <= z[1] else 1
    back = 1 - front
    fv = trackers[front].last_views
    hb = hands[back]
    if fv is None or not hb.tips_seen.any():
        return hands
    radius = float(np.max(trackers[back].model.finger_radii))
    uvs = rig.project(np.asarray(hb.tips))
    covered = np.zeros(5, bool)
    for k, (view, uv) in enumerate(zip(fv, uvs, strict=True)):
        if view.mask is None:
            continue
        f = float(rig.left.fx if k == 0 else rig.right.fx)
        r = f * radius * occlusion_radius / np.maximum(hb.tips[:, 2], 0.05)
        covered |= _on_mask(view.mask, view.origin, uv, r)
    hide = covered & hb.tips_seen
    if not hide.any():
        return hands
    source = tuple("predicted" if h else s for h, s in zip(hide, hb.tips_source, strict=True))
    out = replace(
        hb,
        tips_seen=hb.tips_seen & ~hide,
        tips_confidence=np.where(hide, np.minimum(hb.tips_confidence, 0.3), hb.tips_confidence),
        tips_source=source,
        flags=tuple(dict.fromkeys((*hb.flags, "hand_occluded"))),
    )
    return (out, hands[1]) if back == 0 else (hands[0], out)


def _on_mask(
    mask: np.ndarray, origin: tuple[int, int], uv: np.ndarray, radius: np.ndarray
) -> np.ndarray:
    """(N,) bool: whether a pixel of ``mask`` (region at ``origin``) lies within
    ``radius`` (N,) [px] of each point ``uv`` (N, 2) [px] (a square window)."""
    h, w = mask.shape
    out = np.zeros(len(uv), bool)
    for i, (p, r) in enumerate(zip(uv, radius, strict=True)):
        if not np.isfinite(p).all() or not np.isfinite(r):
            continue
        u, v = int(np.rint(p[0])) - origin[0], int(np.rint(p[1])) - origin[1]
        ri = max(int(np.ceil(r)), 0)
        u0, u1 = max(u - ri, 0), min(u + ri + 1, w)
        v0, v1 = max(v - ri, 0), min(v + ri + 1, h)
        if u0 < u1 and v0 < v1:
            out[i] = bool(mask[v0:v1, u0:u1].any())
    return out


__all__ = ["hide_occluded_tips"]
