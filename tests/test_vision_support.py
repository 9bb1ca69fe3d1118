"""Drawing helpers for the vision tests: a GL-free stereo "renderer" of the hand model.

Each bone of the hand model is drawn as a capsule (thick line with round caps, the
projected width of its radius at its depth) and the palm as a filled polygon, in skin
colour over a plain or cluttered background. Good enough for silhouette-based tests of
the tracker (the real renderer is `handbridge.render`, tested by its own suite).
"""

from __future__ import annotations

import cv2
import numpy as np

from handbridge.hand import BONES, TIP_INDICES, HandModel
from handbridge.stereo import StereoFrame, StereoRig, default_rig

SKIN_TONES_BGR = ((120, 150, 215), (95, 125, 185), (70, 95, 150), (150, 180, 230))
NONSKIN_BGR = (
    (200, 120, 40),
    (60, 160, 60),
    (160, 160, 40),
    (180, 60, 150),
    (90, 90, 90),
    (230, 230, 230),
    (30, 30, 30),
    (200, 200, 120),
)


def background(rng: np.random.Generator, h: int, w: int, kind: str = "plain") -> np.ndarray:
    """A (h, w, 3) BGR background: plain grey-blue, or cluttered non-skin shapes."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (150, 120, 100)
    if kind == "clutter":
        for _ in range(30):
            c = NONSKIN_BGR[int(rng.integers(len(NONSKIN_BGR)))]
            x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
            s = int(rng.integers(15, 80))
            if rng.random() < 0.5:
                cv2.rectangle(img, (x, y), (x + s, y + s // 2), c, -1)
            else:
                cv2.circle(img, (x, y), s // 2, c, -1)
    return img


def draw_hand(
    img: np.ndarray,
    keypoints_cam: np.ndarray,
    K: np.ndarray,
    model: HandModel,
    colour: tuple[int, int, int],
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Draw the hand (keypoints in this camera's frame) into img; returns the (h, w) mask."""
    h, w = img.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    f = K[0, 0]
    kp = keypoints_cam.copy()
    # tip keypoints are the distal surface point: the capsule ends one radius before
    radii = np.full(21, 0.0)
    for fi, ti in enumerate(TIP_INDICES):
        r = float(model.finger_radii[fi])
        d = kp[ti] - kp[ti - 1]
        kp[ti] = kp[ti] - r * d / np.linalg.norm(d)
        radii[ti - 3 : ti + 1] = r
    uv = kp[:, :2] / kp[:, 2:3] * f + K[:2, 2]
    sc = 16  # sub-pixel drawing with cv2's shift
    pts = np.round(uv * sc).astype(np.int64)
    # palm polygon: wrist, thumb cmc, index mcp..little mcp, with rounded border
    palm_idx = [0, 1, 5, 9, 13, 17]
    hull = cv2.convexHull(pts[palm_idx].astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1, cv2.LINE_8, 4)
    rp = max(int(np.rint(f * 0.008 / kp[0, 2])), 1)
    cv2.polylines(mask, [hull], True, 1, 2 * rp, cv2.LINE_8, 4)
    for a, b in BONES:
        if a == 0 and b in (5, 9, 13, 17):
            continue
        r = radii[b] if radii[b] > 0 else 0.009
        rad = max(int(np.rint(f * r / kp[b, 2] * sc)), 1)
        th = max(int(np.rint(2 * f * r / kp[b, 2])), 1)
        cv2.line(mask, tuple(pts[a].tolist()), tuple(pts[b].tolist()), 1, th, cv2.LINE_8, 4)
        cv2.circle(mask, tuple(pts[b].tolist()), rad, 1, -1, cv2.LINE_8, 4)
    m = mask.astype(bool)
    shade = np.asarray(colour, np.float64)
    noise = rng.normal(0, 4, (int(m.sum()), 3)) if rng is not None else 0.0
    img[m] = np.clip(shade + noise, 0, 255).astype(np.uint8)
    return m


def hand_pose_facing(
    model: HandModel,
    depth: float = 0.55,
    angles: np.ndarray | None = None,
    offset: tuple[float, float] = (0.0, 0.0),
    roll: float = 0.0,
) -> np.ndarray:
    """A wrist pose (4, 4) in the left camera frame: palm toward the camera, fingers up."""
    # hand z (fingers) -> camera -y (up); the palm (volar) side faces the camera
    z = np.array([0.0, -1.0, 0.0])
    n = np.array([0.0, 0.0, -1.0])
    x = n if model.side == "right" else -n
    R = np.column_stack([x, np.cross(z, x), z])
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = Rz @ R
    pose[:3, 3] = [0.06 + offset[0], 0.08 + offset[1], depth]
    return pose


def render_pair(
    rig: StereoRig,
    model: HandModel,
    wrist_pose: np.ndarray,
    angles: np.ndarray,
    rng: np.random.Generator,
    bg: str = "plain",
    colour: tuple[int, int, int] = SKIN_TONES_BGR[0],
    index: int = 0,
    t: float = 0.0,
) -> tuple[StereoFrame, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """A stereo frame of the hand, its (21, 3) keypoints (left frame) and the two masks."""
    from handbridge.hand import HandPose

    pose = HandPose(model.side, wrist_pose, angles, np.zeros(5), np.zeros(5, bool))
    kp = model.forward(pose)
    images, masks = [], []
    for cam, K in ((0, rig.left.K), (1, rig.right.K)):
        img = background(rng, rig.left.height, rig.left.width, bg)
        kc = kp if cam == 0 else kp @ rig.R.T + rig.T
        masks.append(draw_hand(img, kc, K, model, colour, rng))
        images.append(img)
    return StereoFrame(images[0], images[1], t, t, index), kp, (masks[0], masks[1])


def test_render_pair_draws_the_hand_where_it_projects(rng: np.random.Generator) -> None:
    rig = default_rig()
    model = HandModel.default()
    frame, kp, (ml, mr) = render_pair(
        rig, model, hand_pose_facing(model), model.neutral_pose().angles, rng
    )
    uvl, uvr = rig.project(kp)
    for uv, m in ((uvl, ml), (uvr, mr)):
        r = np.round(uv).astype(int)
        assert m[r[:, 1], r[:, 0]].mean() > 0.8  # a few palm-edge keypoints may fall outside
        tips = r[list(TIP_INDICES)]  # on the silhouette's edge: within a pixel of the mask
        near = cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        assert near[tips[:, 1], tips[:, 0]].all()
    assert frame.left.shape == (480, 640, 3)
