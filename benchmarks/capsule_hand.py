"""A hand model that is not handbridge's: a benchmark input only (never used by the
tracker, its tests or its tuning).

Built from the real motion of ``../shared/data/human_hand_keypoints_right.npy`` (621
frames of 21 measured keypoints in the hand frame):

- the palm is one rigid, convex body: the convex hull of the mean palm keypoints (wrist,
  thumb CMC, the four MCPs), thickened +-11 mm along the palm normal, posed each frame
  by the rigid (Kabsch) fit of those keypoints;
- each finger is a chain of capsules from its base along the measured bone directions,
  with constant bone lengths (the median over the recording), so that the drawn hand is
  one rigid-limbed body; the distal capsule ends exactly at the tip keypoint (a tip is
  the finger's most distal point);
- a wrist capsule and a dark cloth sleeve continue the forearm along the hand's -z;
- everything is scaled to a hand length (wrist to middle fingertip, bones summed) of
  ``hand_length`` (19 cm by default), and the wrist moves on a smooth path 0.42-0.58 m in
  front of the rig, turning up to ~30 degrees about each axis.

It is rendered by MuJoCo into the same stereo rig as handbridge's renderer (its
background and lights), and its ground truth is the drawn keypoints (left camera frame)
with each tip's visibility in each camera from a ray cast against the same geometry.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
KEYPOINTS = DATA / "human_hand_keypoints_right.npy"
PALM = np.array([0, 1, 5, 9, 13, 17])
CHAINS = ((1, 2, 3, 4), (5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16), (17, 18, 19, 20))
TIPS = np.array([4, 8, 12, 16, 20])  # not handbridge.hand.TIP_INDICES: this model is its own
# Radii [m] of a 19 cm hand: thumb metacarpal, proximal, middle, distal; per finger.
RADII = np.array(
    [
        [0.0125, 0.0100, 0.0090],
        [0.0098, 0.0088, 0.0080],
        [0.0100, 0.0090, 0.0082],
        [0.0095, 0.0085, 0.0078],
        [0.0085, 0.0077, 0.0070],
    ]
)
PALM_HALF_THICKNESS = 0.011
SLEEVE_RGB = (0.16, 0.20, 0.34)
SKIN_RGB = (0.80, 0.58, 0.45)


@dataclass(frozen=True)
class CapsuleTruth:
    """What was drawn in one frame.

    Attributes:
        keypoints_left: (21, 3) [m] drawn keypoints, left camera frame.
        visible_left: (21,) bool (only the tips are tested; other entries False).
        visible_right: (21,) bool.
        uv_left: (21, 2) [px].
        uv_right: (21, 2) [px].
    """

    keypoints_left: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    uv_left: np.ndarray
    uv_right: np.ndarray

    @property
    def tips_left(self) -> np.ndarray:
        """(5, 3) [m] drawn tips."""
        return self.keypoints_left[TIPS]


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4x4 rigid transform taking (N, 3) src onto dst (least squares)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = cd - r @ cs
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def hand_keypoints(hand_length: float = 0.19) -> np.ndarray:
    """(T, 21, 3) [m] the drawn hand in its own frame, every frame of the recording."""
    raw = np.load(KEYPOINTS)
    mean_palm = raw[:, PALM].mean(axis=0)
    bones = {(a, b): float(np.median(np.linalg.norm(raw[:, b] - raw[:, a], axis=1)))
             for chain in CHAINS for a, b in pairwise(chain)}  # fmt: skip
    length = np.linalg.norm(mean_palm[3]) + sum(
        bones[(a, b)] for a, b in ((9, 10), (10, 11), (11, 12))
    )
    scale = hand_length / length
    out = np.zeros_like(raw)
    for t, frame in enumerate(raw):
        palm_to_hand = _kabsch(mean_palm, frame[PALM])
        kp = np.zeros((21, 3))
        kp[PALM] = mean_palm @ palm_to_hand[:3, :3].T + palm_to_hand[:3, 3]
        for chain in CHAINS:
            for a, b in pairwise(chain):
                kp[b] = kp[a] + bones[(a, b)] * _unit(frame[b] - frame[a])
        out[t] = kp * scale
    return out


def wrist_path(t: np.ndarray) -> np.ndarray:
    """(T, 4, 4) hand_to_left at times t [s]: palm toward the rig, fingers up, moving."""
    base = np.column_stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    out = np.zeros((len(t), 4, 4))
    for i, s in enumerate(t):
        r = (
            base
            @ _rot(2, 0.45 * np.sin(0.6 * s))
            @ _rot(1, 0.5 * np.sin(0.45 * s + 0.7))
            @ _rot(0, 0.35 * np.sin(0.8 * s + 2.0))
        )
        out[i, :3, :3] = r
        out[i, :3, 3] = (
            0.05 * np.sin(0.7 * s),
            0.03 + 0.04 * np.sin(0.5 * s + 1.3),
            0.50 + 0.08 * np.sin(0.35 * s),
        )
        out[i, 3, 3] = 1.0
    return out


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """Scalar-first quaternion turning +z onto unit d."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -0.999999:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


class CapsuleHandSource:
    """Stereo frames of the capsule hand; iterate for (StereoFrame, CapsuleTruth)."""

    def __init__(
        self,
        rig: object,
        frames: int = 60,
        stride: int = 5,
        fps: float = 15.0,
        hand_length: float = 0.19,
        background: str = "plain",
        seed: int = 7,
    ) -> None:
        import mujoco

        from handbridge.render.camera import rig_cameras
        from handbridge.render.scene import (
            DEFAULT_LEFT_TO_WORLD,
            HAND_GROUP,
            OBJECT_GROUP,
            Scene,
            SceneConfig,
            SceneLayout,
            scene_xml,
        )

        self.rig = rig
        self.kp_hand = hand_keypoints(hand_length)[::stride][:frames]
        self.times = np.arange(len(self.kp_hand)) / fps
        self.hand_to_left = wrist_path(self.times)
        self.scale = hand_length / 0.19
        self.left_to_world = DEFAULT_LEFT_TO_WORLD.copy()
        cfg = SceneConfig(background=background, left_to_world=self.left_to_world)  # type: ignore[arg-type]
        xml = scene_xml(rig, None, cfg, rng=np.random.default_rng(seed))  # type: ignore[arg-type]
        mean_palm = self.kp_hand[:, PALM].mean(axis=0)
        self.mean_palm = mean_palm
        normal = _unit(np.cross(mean_palm[2] - mean_palm[0], mean_palm[5] - mean_palm[0]))
        verts = np.vstack([mean_palm + PALM_HALF_THICKNESS * self.scale * normal,
                           mean_palm - PALM_HALF_THICKNESS * self.scale * normal])  # fmt: skip
        vtext = " ".join(f"{v:.9g}" for v in verts.ravel())
        common = f'group="{HAND_GROUP}" contype="0" conaffinity="0"'
        assets = (
            f'<mesh name="ch/palm" vertex="{vtext}"/>'
            f'<material name="ch/skin" rgba="{SKIN_RGB[0]} {SKIN_RGB[1]} {SKIN_RGB[2]} 1" '
            'specular="0.2" shininess="0.3"/>'
            f'<material name="ch/sleeve" rgba="{SLEEVE_RGB[0]} {SLEEVE_RGB[1]} {SLEEVE_RGB[2]} 1"'
            ' specular="0.05"/>'
        )
        s = self.scale
        bodies = [
            '<body name="ch/palm" mocap="true">',
            f'<geom name="ch/palm" type="mesh" mesh="ch/palm" material="ch/skin" {common}/>',
            f'<geom name="ch/wrist" type="capsule" fromto="0 0 0.01 0 0 -0.03" size="{0.024 * s}"'
            f' material="ch/skin" {common}/>',
            f'<geom name="ch/sleeve" type="capsule" fromto="0 0 -0.045 0 0 -0.30" '
            f'size="{0.036 * s}" material="ch/sleeve" {common}/>',
            "</body>",
        ]
        self.segments: list[tuple[int, int, float]] = []
        for f, chain in enumerate(CHAINS):
            for k, (a, b) in enumerate(pairwise(chain)):
                r = float(RADII[f, k] * s)
                self.segments.append((a, b, r))
                bodies.append(
                    f'<body name="ch/{a}_{b}" mocap="true"><geom name="ch/{a}_{b}" '
                    f'type="capsule" size="{r:.6g} 0.01" material="ch/skin" {common}/></body>'
                )
        xml = xml.replace("</asset>", assets + "</asset>", 1)
        xml = xml.replace("</worldbody>", "".join(bodies) + "</worldbody>", 1)
        model = mujoco.MjModel.from_xml_string(xml)
        # Capsule half-lengths are set per frame (model.geom_size) from the drawn bones.
        names = ["ch/palm", "ch/wrist", "ch/sleeve"] + [f"ch/{a}_{b}" for a, b, _ in self.segments]
        labels = np.zeros(model.ngeom, dtype=np.int32)
        gid = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names}
        for i, n in enumerate(names):
            labels[gid[n]] = i + 1
        self.geom_id = gid

        def bid(name: str) -> int:
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            return int(model.body_mocapid[body])

        self.palm_mocap = bid("ch/palm")
        self.seg_mocap = [bid(f"ch/{a}_{b}") for a, b, _ in self.segments]
        layout = SceneLayout(
            cameras=rig_cameras(rig, self.left_to_world),  # type: ignore[arg-type]
            hand_geoms=tuple(names),
            hand_mocap=np.array([self.palm_mocap, *self.seg_mocap], dtype=np.int64),
            object_mocap=np.zeros(0, np.int64),
            marker_mocap=np.zeros(0, np.int64),
            geom_labels=labels,
            object_label=len(names) + 1,
            marker_label=len(names) + 2,
        )
        self.scene = Scene(model, layout, xml, rig)  # type: ignore[arg-type]
        self.groups = np.zeros(6, dtype=np.uint8)
        self.groups[[HAND_GROUP, OBJECT_GROUP]] = 1
        self.tip_geoms = {
            tip: (gid[f"ch/{chain[-2]}_{chain[-1]}"], gid[f"ch/{chain[-3]}_{chain[-2]}"])
            for tip, chain in zip(TIPS, CHAINS, strict=True)
        }
        self.tip_radius = {tip: r for (a, b, r) in self.segments for tip in TIPS if b == tip}

    def __len__(self) -> int:
        return len(self.kp_hand)

    def _pose(self, i: int) -> np.ndarray:
        """Pose frame i; returns its (21, 3) world keypoints."""
        import mujoco

        model, data = self.scene.model, self.scene.data
        h2w = self.left_to_world @ self.hand_to_left[i]
        kp = self.kp_hand[i] @ h2w[:3, :3].T + h2w[:3, 3]
        palm_to_world = h2w @ _kabsch(self.mean_palm, self.kp_hand[i][PALM])
        from handbridge.transforms import quat_from_matrix

        data.mocap_pos[self.palm_mocap] = palm_to_world[:3, 3]
        data.mocap_quat[self.palm_mocap] = quat_from_matrix(palm_to_world[:3, :3])
        for (a, b, r), mid in zip(self.segments, self.seg_mocap, strict=True):
            d = kp[b] - kp[a]
            n = float(np.linalg.norm(d))
            u = d / n
            end = kp[b] - r * u if b in TIPS else kp[b]  # the tip cap ends at the keypoint
            start = kp[a]
            half = max(0.5 * float(np.linalg.norm(end - start)), 1e-4)
            data.mocap_pos[mid] = 0.5 * (start + end)
            data.mocap_quat[mid] = _quat_z_to(u)
            model.geom_size[self.geom_id[f"ch/{a}_{b}"], 1] = half
        mujoco.mj_kinematics(model, data)
        return kp

    def _visible(self, kp_world: np.ndarray, cam: int) -> np.ndarray:
        import mujoco

        model, data = self.scene.model, self.scene.data
        w2l = np.linalg.inv(self.left_to_world)
        w2c = w2l if cam == 0 else self.rig.left_to_right @ w2l  # type: ignore[attr-defined]
        centre = np.linalg.inv(w2c)[:3, 3]
        vis = np.zeros(21, dtype=bool)
        intr = self.rig.left if cam == 0 else self.rig.right  # type: ignore[attr-defined]
        for tip in TIPS:
            u = _unit(kp_world[tip] - kp_world[tip - 1])
            probe = kp_world[tip] - 0.5 * self.tip_radius[tip] * u
            vec = probe - centre
            dist = float(np.linalg.norm(vec))
            geomid = np.array([-1], dtype=np.int32)
            hit = mujoco.mj_ray(model, data, centre, vec / dist, self.groups, 1, -1, geomid)
            uv = intr.project((w2c[:3, :3] @ kp_world[tip] + w2c[:3, 3])[None])
            inside = bool(np.isfinite(uv).all() and intr.in_image(uv)[0])
            ok_geom = int(geomid[0]) in self.tip_geoms[tip]
            vis[tip] = inside and ok_geom and hit >= dist - 2.0 * self.tip_radius[tip]
        return vis

    def __iter__(self) -> Iterator[tuple[object, CapsuleTruth]]:
        from handbridge.render.renderer import StereoRenderer
        from handbridge.stereo import StereoFrame

        with StereoRenderer(self.scene) as renderer:  # type: ignore[arg-type]
            for i in range(len(self)):
                kp_world = self._pose(i)
                left, right = renderer.rgb(0), renderer.rgb(1)
                w2l = np.linalg.inv(self.left_to_world)
                kp_left = kp_world @ w2l[:3, :3].T + w2l[:3, 3]
                uv_l, uv_r = self.rig.project(kp_left)  # type: ignore[attr-defined]
                truth = CapsuleTruth(
                    kp_left, self._visible(kp_world, 0), self._visible(kp_world, 1), uv_l, uv_r
                )
                t = float(self.times[i])
                yield StereoFrame(left, right, t, t, i), truth
