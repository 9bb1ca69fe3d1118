"""The human hand as MuJoCo geometry, generated from a `HandModel` and posed kinematically.

The hand is a set of mocap bodies, so posing it needs no physics and no joints of its own:
the hand model's forward kinematics gives the 21 keypoints, and every finger segment is
a capsule laid between two consecutive keypoints. Because the geometry follows the
keypoints, segment lengths, joint axes, coupling and left/right mirroring are exactly the
model's (nothing about the kinematics is restated here).

- Palm: one mocap body at the wrist pose (the hand frame), holding a convex slab through
  the wrist and the finger bases (thickness ``2 * palm_half_thickness``) and capsules of
  radius ``palm_half_thickness`` along its rim to round its edges, and the thenar capsule
  from the wrist side to the thumb CMC.
- Fingers: three segments each (thumb: CMC-MCP, MCP-IP, IP-tip; others: MCP-PIP,
  PIP-DIP, DIP-tip). A segment body sits at its proximal keypoint with +z along the bone.
  The distal capsule has the finger's tip radius r and its far end-sphere centred at
  ``tip - r * bone_direction``, so the most distal surface point is exactly the tip
  keypoint.

Units: metres; quaternions (w, x, y, z).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, RenderError, choices

if TYPE_CHECKING:
    from handbridge.hand import HandModel

SKIN_TONES: Final[dict[str, tuple[float, float, float]]] = {
    "light": (0.96, 0.80, 0.69),
    "fair": (0.92, 0.74, 0.62),
    "medium": (0.85, 0.64, 0.50),
    "tan": (0.76, 0.55, 0.40),
    "brown": (0.56, 0.38, 0.26),
    "dark": (0.38, 0.25, 0.17),
}
"""Named skin tones, linear RGB in [0, 1]."""

SEGMENT_RADIUS_SCALE: Final = (1.25, 1.12, 1.0)
"""Radius of the proximal, middle and distal segment as a multiple of the tip radius."""

THUMB_METACARPAL_SCALE: Final = 1.45
"""The thumb's first segment (CMC-MCP, the metacarpal) is thicker: this times its tip radius."""

PREFIX: Final = "hand/"
"""Name prefix of every hand body and geom in the scene."""

FINGER_NAMES: Final = ("thumb", "index", "middle", "ring", "little")
FINGER_CHAINS: Final = tuple((1 + 4 * f, 2 + 4 * f, 3 + 4 * f, 4 + 4 * f) for f in range(5))


def parse_skin_tone(value: str | ArrayLike) -> tuple[float, float, float]:
    """An RGB triple in [0, 1] from a preset name, ``"#rrggbb"``, ``"r,g,b"`` or a sequence.

    Raises:
        ConfigError: naming the value and the presets.
    """
    if isinstance(value, str):
        text = value.strip().lower()
        if text in SKIN_TONES:
            return SKIN_TONES[text]
        try:
            if text.startswith("#") and len(text) == 7:
                rgb = tuple(int(text[i : i + 2], 16) / 255.0 for i in (1, 3, 5))
            else:
                rgb = tuple(float(x) for x in text.split(","))
        except ValueError:
            rgb = ()
        if len(rgb) != 3:
            raise ConfigError(
                f"unknown skin tone {value!r}; valid: {choices(SKIN_TONES)}, '#rrggbb' or 'r,g,b'"
            )
    else:
        rgb = tuple(float(x) for x in np.asarray(value, dtype=np.float64).reshape(-1))
    if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
        raise ConfigError(f"skin tone must be 3 values in [0, 1]; got {value!r}")
    return (rgb[0], rgb[1], rgb[2])


def quats_z_to(directions: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z) rotating +z onto each unit direction in (N, 3).

    Twist about the direction is zero (the shortest rotation); capsules do not care.
    """
    d = np.asarray(directions, dtype=np.float64)
    q = np.stack([1.0 + d[:, 2], -d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)
    norm = np.linalg.norm(q, axis=1)
    flip = norm < 1e-9  # direction is -z: rotate by pi about x
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    norm[flip] = 1.0
    return np.asarray(q / norm[:, None])


@dataclass(frozen=True, eq=False)
class Segment:
    """One finger segment capsule.

    Attributes:
        name: geom name without the prefix, ``"<finger>_<1|2|3>"`` (1 proximal).
        parent: keypoint index at the body origin.
        child: keypoint index at the far end.
        radius: capsule radius [m].
        distal: whether the far end is the fingertip (capsule stops at tip - radius).
    """

    name: str
    parent: int
    child: int
    radius: float
    distal: bool


@dataclass(frozen=True, eq=False)
class HandGeometry:
    """Render geometry of one hand model, independent of any pose.

    Attributes:
        side: ``"right"`` or ``"left"``.
        keypoints_hand: (21, 3) keypoints of the neutral pose in the hand frame [m]
            (segment lengths come from here).
        finger_radii: (5,) fingertip radius per finger [m].
        palm_half_thickness: half thickness of the palm slab [m].
        rgb: skin colour, linear RGB in [0, 1].
        segments: the 15 finger segments, finger by finger, proximal first.
        prefix: name prefix of every body, geom, mesh and material of this hand
            (`PREFIX` for one hand; a second hand in the same scene needs its own).
    """

    side: str
    keypoints_hand: np.ndarray
    finger_radii: np.ndarray
    palm_half_thickness: float
    rgb: tuple[float, float, float] = SKIN_TONES["medium"]
    segments: tuple[Segment, ...] = field(default=())
    prefix: str = PREFIX

    def __post_init__(self) -> None:
        if not self.prefix or not self.prefix.endswith("/") or '"' in self.prefix:
            raise RenderError(
                f"prefix must be a name ending in '/', like {PREFIX!r}; got {self.prefix!r}"
            )
        kp = np.array(self.keypoints_hand, dtype=np.float64)
        radii = np.array(self.finger_radii, dtype=np.float64).reshape(-1)
        if kp.shape != (21, 3) or not np.all(np.isfinite(kp)):
            raise RenderError(f"keypoints_hand must be finite (21, 3); got {kp.shape}")
        if radii.shape != (5,) or np.any(radii <= 0):
            raise RenderError(f"finger_radii must be 5 positive radii [m]; got {radii}")
        if self.palm_half_thickness <= 0:
            raise RenderError(f"palm_half_thickness must be > 0; got {self.palm_half_thickness}")
        segments = []
        for f, chain in enumerate(FINGER_CHAINS):
            for s, (a, b) in enumerate(itertools.pairwise(chain)):
                scale = SEGMENT_RADIUS_SCALE[s]
                if f == 0 and s == 0:
                    scale = THUMB_METACARPAL_SCALE
                segments.append(
                    Segment(f"{FINGER_NAMES[f]}_{s + 1}", a, b, float(radii[f] * scale), s == 2)
                )
        lengths = np.linalg.norm(
            kp[[g.child for g in segments]] - kp[[g.parent for g in segments]], axis=1
        )
        for g, length in zip(segments, lengths, strict=True):
            if g.distal and length <= g.radius:
                raise RenderError(
                    f"segment {g.name} is {length * 1e3:.1f} mm long, not longer than its tip "
                    f"radius {g.radius * 1e3:.1f} mm"
                )
        for name, value in (("keypoints_hand", kp), ("finger_radii", radii)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "segments", tuple(segments))
        object.__setattr__(self, "rgb", parse_skin_tone(self.rgb))

    @classmethod
    def from_model(
        cls, model: HandModel, skin_tone: str | ArrayLike = "medium", prefix: str = PREFIX
    ) -> HandGeometry:
        """The geometry of ``model`` (neutral pose, radii, palm thickness) in a skin tone,
        its names starting with ``prefix``."""
        neutral = model.neutral_pose()
        identity = neutral.with_wrist_pose(np.eye(4))
        return cls(
            side=model.side,
            keypoints_hand=np.asarray(model.forward(identity)),
            finger_radii=np.asarray(model.finger_radii, dtype=np.float64),
            palm_half_thickness=float(model.palm_half_thickness),
            rgb=parse_skin_tone(skin_tone),
            prefix=prefix,
        )

    # ------------------------------------------------------------------ geometry
    @property
    def segment_lengths(self) -> np.ndarray:
        """(15,) bone length of each segment [m] (keypoint to keypoint)."""
        kp = self.keypoints_hand
        return np.asarray(
            np.linalg.norm(
                kp[[g.child for g in self.segments]] - kp[[g.parent for g in self.segments]],
                axis=1,
            )
        )

    def palm_points(self) -> np.ndarray:
        """(M, 3) outline of the palm slab's mid-surface in the hand frame [m].

        The four finger MCPs, and two points at the wrist spread across the palm
        (toward the index and little side).
        """
        kp = self.keypoints_hand
        mcps = kp[[5, 9, 13, 17]]
        width = float(np.linalg.norm(kp[5] - kp[17]))
        across = kp[5] - kp[17]
        across = across / np.linalg.norm(across)
        wrist = kp[0]
        return np.vstack([mcps, wrist + 0.42 * width * across, wrist - 0.38 * width * across])

    def palm_normal(self) -> np.ndarray:
        """(3,) unit palm normal in the hand frame (the hand frame's x axis)."""
        return np.array([1.0, 0.0, 0.0])

    def mjcf_assets(self) -> str:
        """``<asset>`` children: the palm slab mesh and the skin material."""
        t = self.palm_half_thickness
        outline = self.palm_points()
        n = self.palm_normal()
        # Slab slightly thinner than the rim capsules so the rim rounds the edges.
        verts = np.vstack([outline + 0.999 * t * n, outline - 0.999 * t * n])
        vtext = " ".join(f"{v:.9g}" for v in verts.ravel())
        r, g, b = self.rgb
        return (
            f'<mesh name="{self.prefix}palm" vertex="{vtext}"/>'
            f'<material name="{self.prefix}skin" rgba="{r:.4f} {g:.4f} {b:.4f} 1" '
            f'specular="0.15" shininess="0.2"/>'
        )

    def _palm_capsules(self) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        kp = self.keypoints_hand
        outline = self.palm_points()
        t = self.palm_half_thickness
        rim = [
            ("palm_knuckles_1", outline[0], outline[1]),
            ("palm_knuckles_2", outline[1], outline[2]),
            ("palm_knuckles_3", outline[2], outline[3]),
            ("palm_ulnar", outline[3], outline[5]),
            ("palm_heel", outline[5], outline[4]),
            ("palm_radial", outline[4], outline[0]),
        ]
        caps = [(name, a, b, t) for name, a, b in rim]
        thumb_r = float(self.finger_radii[0] * THUMB_METACARPAL_SCALE)
        caps.append(("palm_thenar", outline[4], kp[1], thumb_r))
        return caps

    def mjcf_bodies(self, group: int = 0) -> str:
        """``<worldbody>`` children: the palm and the 15 segment mocap bodies."""
        common = f'material="{self.prefix}skin" group="{group}" contype="0" conaffinity="0"'
        parts = [f'<body name="{self.prefix}palm" mocap="true">']
        parts.append(
            f'<geom name="{self.prefix}palm" type="mesh" mesh="{self.prefix}palm" {common}/>'
        )
        for name, a, b, r in self._palm_capsules():
            ft = " ".join(f"{v:.9g}" for v in (*a, *b))
            parts.append(
                f'<geom name="{self.prefix}{name}" type="capsule" size="{r:.9g}" fromto="{ft}" '
                f"{common}/>"
            )
        parts.append("</body>")
        for seg, length in zip(self.segments, self.segment_lengths, strict=True):
            span = length - seg.radius if seg.distal else length
            parts.append(
                f'<body name="{self.prefix}{seg.name}" mocap="true">'
                f'<geom name="{self.prefix}{seg.name}" type="capsule" '
                f'size="{seg.radius:.9g} {span / 2:.9g}" pos="0 0 {span / 2:.9g}" {common}/>'
                "</body>"
            )
        return "".join(parts)

    def body_names(self) -> tuple[str, ...]:
        """The 16 mocap body names (with prefix), in `mocap_poses` order."""
        return (f"{self.prefix}palm", *(f"{self.prefix}{s.name}" for s in self.segments))

    def geom_names(self) -> tuple[str, ...]:
        """Every hand geom name (with prefix), palm geoms first."""
        palm = [f"{self.prefix}palm"] + [f"{self.prefix}{c[0]}" for c in self._palm_capsules()]
        return tuple(palm + [f"{self.prefix}{s.name}" for s in self.segments])

    def incident_geoms(self) -> tuple[tuple[str, ...], ...]:
        """Per keypoint (21), the geoms whose surface bounds it from the camera.

        A keypoint is visible when the surface seen at its pixel belongs to one of these
        (and lies no farther than `keypoint_depth_slack` in front of it).
        """
        palm = tuple(n for n in self.geom_names() if n.startswith(f"{self.prefix}palm"))
        out: list[tuple[str, ...]] = [palm]
        for f in range(5):
            seg = [f"{self.prefix}{FINGER_NAMES[f]}_{s}" for s in (1, 2, 3)]
            out.append((*palm, seg[0]))
            out.append((seg[0], seg[1]))
            out.append((seg[1], seg[2]))
            out.append((seg[2],))
        return tuple(out)

    def keypoint_depth_slack(self) -> np.ndarray:
        """(21,) how far [m] in front of a keypoint the visible surface may lie.

        The keypoints sit on the bone axes (inside the flesh) except the tips, which are
        on the surface; the slack is the local flesh radius.
        """
        slack = np.empty(21)
        slack[0] = self.palm_half_thickness
        for f, chain in enumerate(FINGER_CHAINS):
            radii = [s.radius for s in self.segments[3 * f : 3 * f + 3]]
            slack[chain[0]] = max(radii[0], self.palm_half_thickness)
            slack[chain[1]] = max(radii[0], radii[1])
            slack[chain[2]] = max(radii[1], radii[2])
            slack[chain[3]] = radii[2]
        return slack

    # ------------------------------------------------------------------ posing
    def mocap_poses(
        self, keypoints_world: ArrayLike, hand_to_world: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mocap positions and orientations of the 16 hand bodies for one pose.

        Args:
            keypoints_world: (21, 3) the pose's keypoints in the world [m] (from FK).
            hand_to_world: (4, 4) the pose's wrist pose in the world.

        Returns:
            ``(pos (16, 3) [m], quat (16, 4))``: the palm first, then the segments in
            `segments` order.
        """
        from handbridge.transforms import quat_from_matrix

        kp = np.asarray(keypoints_world, dtype=np.float64)
        h2w = np.asarray(hand_to_world, dtype=np.float64)
        parents = [s.parent for s in self.segments]
        children = [s.child for s in self.segments]
        bone = kp[children] - kp[parents]
        dirs = bone / np.linalg.norm(bone, axis=1, keepdims=True)
        pos = np.vstack([h2w[:3, 3], kp[parents]])
        quat = np.vstack([quat_from_matrix(h2w[:3, :3]), quats_z_to(dirs)])
        return pos, quat


__all__ = [
    "PREFIX",
    "SKIN_TONES",
    "HandGeometry",
    "Segment",
    "parse_skin_tone",
    "quats_z_to",
]
