"""The synthetic stereo scene: two rig cameras, lights, a background, objects and the hand.

Geometry is split into geom groups so the ground-truth pass can draw the foreground
alone: group `HAND_GROUP` (the hand), `OBJECT_GROUP` (grasp objects and test markers),
`BACKGROUND_GROUP` (wall, clutter, distractor). Every background geom lies at least
`BACKGROUND_MIN_DEPTH` in front of the left camera, beyond the hand's workspace, so it
can never occlude the hand: the hand mask and keypoint visibility computed from the
foreground alone equal those of the full scene (a test checks this).

Frames: the world is z-up; ``left_to_world`` places the left camera (OpenCV axes).
Units: metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final, Literal, Union, get_args

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, RenderError, check_fractions, choices
from handbridge.render.camera import MujocoCamera, rig_cameras
from handbridge.transforms import quat_from_matrix, transform_from

if TYPE_CHECKING:
    import mujoco

    from handbridge.render.hand_mjcf import HandGeometry
    from handbridge.stereo import StereoRig

Background = Literal["plain", "clutter", "distractor"]
BACKGROUNDS: Final[tuple[str, ...]] = get_args(Background)

ObjectKind = Literal["cylinder", "ball", "box", "mug"]
OBJECT_KINDS: Final[tuple[str, ...]] = get_args(ObjectKind)

HAND_GROUP: Final = 0
OBJECT_GROUP: Final = 1
BACKGROUND_GROUP: Final = 2

BACKGROUND_MIN_DEPTH: Final = 0.95
"""Nearest depth [m] (left camera z) of any background geom; the hand stays closer."""

WALL_DEPTH: Final = 1.45
"""Depth [m] of the background wall in front of the left camera."""

DEFAULT_LEFT_TO_WORLD: Final = np.array(
    [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0, 1.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""Left camera 1 m above the world origin, looking horizontally along world +y (z-up)."""

LABEL_NONE: Final = 0
"""Segmentation label of background pixels (and anything not hand or object)."""

_WALL_RGB = (0.55, 0.60, 0.66)
_CLUTTER_RGB = (
    (0.15, 0.30, 0.70),
    (0.10, 0.55, 0.30),
    (0.20, 0.65, 0.70),
    (0.45, 0.30, 0.65),
    (0.85, 0.88, 0.90),
    (0.12, 0.12, 0.14),
    (0.35, 0.45, 0.40),
)
"""Non-skin colours (blues, greens, cyan, violet, white, black, grey-green)."""

_OBJECT_RGB: Final[dict[str, tuple[float, float, float]]] = {
    "cylinder": (0.15, 0.35, 0.80),
    "ball": (0.15, 0.65, 0.30),
    "box": (0.25, 0.55, 0.75),
    "mug": (0.30, 0.45, 0.80),
}

MUG_HANDLE: Final = (
    ((0.95, 0.0, 1.60), (1.55, 0.0, 1.47)),
    ((1.55, 0.0, 1.47), (1.55, 0.0, 0.58)),
    ((1.55, 0.0, 0.58), (0.95, 0.0, 0.44)),
)
"""The mug's handle: three capsules from-to, in units of (radius, -, half height) from the
bottom centre, as in ``scenes/objects/mug.xml``; capsule radius 0.125 x the radius."""


@dataclass(frozen=True)
class SceneObject:
    """A grasp object, a mocap body posed by the sequence.

    Attributes:
        kind: ``"cylinder"`` (a cup: size = (radius, half height)), ``"ball"`` (size =
            (radius,)), ``"box"`` (size = half extents (3,)) or ``"mug"`` (a solid
            cylinder with a handle along +x, size = (radius, half height), its frame at
            the bottom centre).
        size: MuJoCo geom size [m].
        rgb: colour in [0, 1] (not a skin tone).
    """

    kind: ObjectKind
    size: tuple[float, ...]
    rgb: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.kind not in OBJECT_KINDS:
            raise ConfigError(f"unknown object kind {self.kind!r}; valid: {choices(OBJECT_KINDS)}")
        want = {"cylinder": 2, "ball": 1, "box": 3, "mug": 2}[self.kind]
        if len(self.size) != want or not all(s > 0 for s in self.size):
            raise ConfigError(f"{self.kind} needs {want} positive size values [m]; got {self.size}")

    @property
    def mujoco_type(self) -> str:
        """The MJCF geom type."""
        return {"cylinder": "cylinder", "ball": "sphere", "box": "box", "mug": "cylinder"}[
            self.kind
        ]

    def mjcf_geoms(self, name: str, material: str, group: int) -> str:
        """The object's geoms (names ``name``, then ``name/handle<k>`` for the mug)."""
        common = f'material="{material}" group="{group}" contype="0" conaffinity="0"'
        if self.kind != "mug":
            return (
                f'<geom name="{name}" type="{self.mujoco_type}" size="{_fmt(self.size)}" {common}/>'
            )
        r, h = self.size
        parts = [
            f'<geom name="{name}" type="cylinder" size="{_fmt(self.size)}" '
            f'pos="0 0 {h:.9g}" {common}/>'
        ]
        scale = np.array([r, 1.0, h])
        for k, (a, b) in enumerate(MUG_HANDLE):
            ends = np.concatenate([np.multiply(a, scale), np.multiply(b, scale)])
            parts.append(
                f'<geom name="{name}/handle{k}" type="capsule" size="{0.125 * r:.9g}" '
                f'fromto="{_fmt(ends)}" {common}/>'
            )
        return "".join(parts)


@dataclass(frozen=True)
class SceneConfig:
    """How the scene looks (not where the hand goes)."""

    background: Background = "plain"
    """``"plain"`` wall, ``"clutter"`` (non-skin textured boxes and cylinders in front of the
    wall), or ``"distractor"`` (plain wall and a skin-coloured blob the size of a face, off to
    one side)."""
    clutter_items: int = 24
    """Number of clutter geoms for ``"clutter"``."""
    light_intensity: float = 0.6
    """Diffuse intensity of the key light in [0, 1]."""
    ambient: float = 0.35
    """Ambient light in [0, 1]."""
    left_to_world: np.ndarray = field(default_factory=lambda: DEFAULT_LEFT_TO_WORLD.copy())
    """(4, 4) pose of the left camera (OpenCV axes) in the world [m]."""

    def __post_init__(self) -> None:
        if self.background not in BACKGROUNDS:
            raise ConfigError(
                f"unknown background {self.background!r}; valid: {choices(BACKGROUNDS)}"
            )
        if self.clutter_items < 0:
            raise ConfigError(f"clutter_items must be >= 0; got {self.clutter_items}")
        check_fractions(self, ("light_intensity", "ambient"))
        l2w = np.array(self.left_to_world, dtype=np.float64)
        if l2w.shape != (4, 4):
            raise ConfigError(f"left_to_world must be (4, 4); got {l2w.shape}")
        l2w.setflags(write=False)
        object.__setattr__(self, "left_to_world", l2w)


def _fmt(values: ArrayLike) -> str:
    return " ".join(f"{v:.9g}" for v in np.asarray(values, dtype=np.float64).ravel())


def _geom_at(
    name: str, gtype: str, size: ArrayLike, pose_cam: np.ndarray, l2w: np.ndarray, extra: str
) -> str:
    """A background geom with its pose given in the left camera frame."""
    world = l2w @ pose_cam
    q = quat_from_matrix(world[:3, :3])
    return (
        f'<geom name="{name}" type="{gtype}" size="{_fmt(size)}" pos="{_fmt(world[:3, 3])}" '
        f'quat="{_fmt(q)}" group="{BACKGROUND_GROUP}" contype="0" conaffinity="0" {extra}/>'
    )


def _facing_camera(position: ArrayLike, spin: float = 0.0) -> np.ndarray:
    """(4, 4) pose in the left camera frame whose +z faces the camera, spun about it."""
    c, s = np.cos(spin), np.sin(spin)
    # z toward the camera (-optical axis); x, y spun in the image plane.
    R = np.array([[c, -s, 0.0], [-s, -c, 0.0], [0.0, 0.0, -1.0]])
    return transform_from(R, position)


def _visible_extent(rig: StereoRig, depth: float) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) [m] of the left camera's view at ``depth``, widened for the right."""
    K = rig.left.K
    x0 = (-0.5 - K[0, 2]) / K[0, 0] * depth
    x1 = (rig.left.width - 0.5 - K[0, 2]) / K[0, 0] * depth
    y0 = (-0.5 - K[1, 2]) / K[1, 1] * depth
    y1 = (rig.left.height - 0.5 - K[1, 2]) / K[1, 1] * depth
    centre_right = -rig.R.T @ rig.T
    return (
        min(x0, x0 + centre_right[0]),
        max(x1, x1 + centre_right[0]),
        min(y0, y0 + centre_right[1]),
        max(y1, y1 + centre_right[1]),
    )


def _background_xml(
    rig: StereoRig,
    config: SceneConfig,
    rng: np.random.Generator,
    skin_rgb: tuple[float, float, float],
) -> tuple[str, str]:
    """(asset xml, worldbody xml) of the wall and the chosen background."""
    l2w = config.left_to_world
    x0, x1, y0, y1 = _visible_extent(rig, WALL_DEPTH)
    half = 1.5 * max(x1 - x0, y1 - y0) + 1.0
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, WALL_DEPTH + 0.01])
    assets = [f'<material name="bg/wall" rgba="{_fmt(_WALL_RGB)} 1" specular="0"/>']
    bodies = [
        _geom_at("bg/wall", "box", (half, half, 0.01), _facing_camera(centre), l2w,
                 'material="bg/wall"')
    ]  # fmt: skip
    if config.background == "clutter":
        textures = (
            ("checker", (0.15, 0.30, 0.70), (0.85, 0.88, 0.90)),
            ("checker", (0.10, 0.45, 0.25), (0.08, 0.08, 0.10)),
            ("gradient", (0.20, 0.65, 0.70), (0.10, 0.15, 0.40)),
        )
        names = []
        for i, (builtin, a, b) in enumerate(textures):
            assets.append(
                f'<texture name="bg/tex{i}" type="2d" builtin="{builtin}" rgb1="{_fmt(a)}" '
                f'rgb2="{_fmt(b)}" width="64" height="64"/>'
                f'<material name="bg/tex{i}" texture="bg/tex{i}" texrepeat="3 3" specular="0"/>'
            )
            names.append(f"bg/tex{i}")
        for i, rgb in enumerate(_CLUTTER_RGB):
            assets.append(f'<material name="bg/flat{i}" rgba="{_fmt(rgb)} 1" specular="0.1"/>')
            names.append(f"bg/flat{i}")
        cx0, cx1, cy0, cy1 = _visible_extent(rig, 1.2)
        for i in range(config.clutter_items):
            z = float(rng.uniform(BACKGROUND_MIN_DEPTH + 0.15, WALL_DEPTH - 0.1))
            p = np.array([rng.uniform(cx0, cx1), rng.uniform(cy0, cy1), z])
            material = names[int(rng.integers(len(names)))]
            spin = float(rng.uniform(0, np.pi))
            if rng.random() < 0.7:
                size = (rng.uniform(0.04, 0.16), rng.uniform(0.03, 0.12), 0.015)
                bodies.append(
                    _geom_at(f"bg/clutter{i}", "box", size, _facing_camera(p, spin), l2w,
                             f'material="{material}"')
                )  # fmt: skip
            else:
                pose = _facing_camera(p, spin) @ np.array(
                    [[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]]
                )
                csize = (rng.uniform(0.03, 0.07), rng.uniform(0.05, 0.14))
                bodies.append(
                    _geom_at(f"bg/clutter{i}", "cylinder", csize, pose, l2w,
                             f'material="{material}"')
                )  # fmt: skip
    elif config.background == "distractor":
        # A face-sized skin-coloured blob up and to the side, behind the workspace.
        dx0, dx1, dy0, dy1 = _visible_extent(rig, 1.05)
        side = -1 if rng.random() < 0.5 else 1
        p = np.array(
            [
                (dx0 + dx1) / 2 + side * 0.3 * (dx1 - dx0),
                dy0 + 0.3 * (dy1 - dy0),
                1.05,
            ]
        )
        assets.append(f'<material name="bg/skin" rgba="{_fmt(skin_rgb)} 1" specular="0.15"/>')
        bodies.append(
            _geom_at("bg/distractor", "ellipsoid", (0.075, 0.095, 0.07), _facing_camera(p), l2w,
                     'material="bg/skin"')
        )  # fmt: skip
    return "".join(assets), "".join(bodies)


@dataclass(frozen=True, eq=False)
class SceneLayout:
    """Names and indices of what the sequence drives in a compiled scene.

    Attributes:
        cameras: the two MuJoCo cameras (left, right).
        hand_geoms: hand geom names, label i + 1 for the i-th.
        hand_mocap: (16,) mocap ids of the hand bodies (palm, then segments).
        object_mocap: mocap id of each object (in the order given).
        marker_mocap: mocap ids of the marker spheres.
        geom_labels: (ngeom,) int label per model geom: 0 none, 1.. hand geoms,
            `object_label` objects, `marker_label` + i marker i.
        object_label: label of object geoms.
        marker_label: label of the first marker.
        hand_mocaps: per hand in the scene, its (16,) mocap ids (``hand_mocap`` is the
            first's).
        hand_labels: per hand, its labels as ``(first, last)`` inclusive (hand i's
            geoms follow hand i - 1's).
    """

    cameras: tuple[MujocoCamera, MujocoCamera]
    hand_geoms: tuple[str, ...]
    hand_mocap: np.ndarray
    object_mocap: np.ndarray
    marker_mocap: np.ndarray
    geom_labels: np.ndarray
    object_label: int
    marker_label: int
    hand_mocaps: tuple[np.ndarray, ...] = ()
    hand_labels: tuple[tuple[int, int], ...] = ()


Hands = Union["HandGeometry", tuple["HandGeometry", ...], None]
"""One hand, several hands (each with its own name prefix), or none."""


def as_hands(hand: Hands) -> tuple[HandGeometry, ...]:
    """The hands of a `Hands` argument as a tuple (checked for distinct prefixes)."""
    if hand is None:
        return ()
    hands = hand if isinstance(hand, tuple) else (hand,)
    prefixes = [h.prefix for h in hands]
    if len(set(prefixes)) != len(prefixes):
        raise RenderError(f"hands in one scene need distinct name prefixes; got {prefixes}")
    return hands


def scene_xml(
    rig: StereoRig,
    hand: Hands,
    config: SceneConfig,
    objects: tuple[SceneObject, ...] = (),
    markers: int = 0,
    marker_radius: float = 0.006,
    rng: np.random.Generator | None = None,
) -> str:
    """The MJCF of the whole scene.

    Args:
        rig: the stereo rig whose cameras render the scene.
        hand: the hand geometry, a tuple of them (two hands), or None for no hand.
        config: background and lights.
        objects: grasp objects (mocap bodies, named ``obj/0``, ``obj/1``...).
        markers: number of white marker spheres (mocap ``marker/i``) for tests.
        marker_radius: marker sphere radius [m].
        rng: generator for the clutter layout (seeded default when None).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    cams = rig_cameras(rig, config.left_to_world)
    width = max(c.width for c in cams)
    height = max(c.height for c in cams)
    hands = as_hands(hand)
    skin = hands[0].rgb if hands else (0.85, 0.64, 0.50)
    bg_assets, bg_bodies = _background_xml(rig, config, rng, skin)
    l2w = config.left_to_world
    # Key light from above, behind and left of the cameras; directions in the camera frame.
    key_dir = l2w[:3, :3] @ np.array([0.35, 0.6, 1.0])
    fill_dir = l2w[:3, :3] @ np.array([-0.5, -0.2, 1.0])
    li = config.light_intensity
    parts = [
        '<mujoco model="handbridge_synthetic_stereo">',
        '<compiler angle="radian"/>',
        "<visual>",
        '<quality offsamples="0" shadowsize="0" numslices="12" numstacks="6" numquads="1"/>',
        f'<global offwidth="{width}" offheight="{height}"/>',
        '<map znear="0.01" zfar="20"/>',
        '<headlight active="0" ambient="0 0 0" diffuse="0 0 0" specular="0 0 0"/>',
        "</visual>",
        '<statistic extent="1" center="0 0 0"/>',
        "<asset>",
        bg_assets,
        "".join(h.mjcf_assets() for h in hands),
        '<material name="marker" rgba="1 1 1 1" emission="1" specular="0"/>',
        *(
            f'<material name="obj/{i}" rgba="{_fmt(obj.rgb or _OBJECT_RGB[obj.kind])} 1" '
            'specular="0.3"/>'
            for i, obj in enumerate(objects)
        ),
        "</asset>",
        "<worldbody>",
        f'<light name="key" directional="true" dir="{_fmt(key_dir)}" castshadow="false" '
        f'diffuse="{li} {li} {li}" ambient="{config.ambient} {config.ambient} {config.ambient}" '
        'specular="0.15 0.15 0.15"/>',
        f'<light name="fill" directional="true" dir="{_fmt(fill_dir)}" castshadow="false" '
        f'diffuse="{0.4 * li} {0.4 * li} {0.4 * li}" ambient="0 0 0" specular="0 0 0"/>',
        cams[0].mjcf(),
        cams[1].mjcf(),
        bg_bodies,
        "".join(h.mjcf_bodies(HAND_GROUP) for h in hands),
    ]
    for i, obj in enumerate(objects):
        parts.append(
            f'<body name="obj/{i}" mocap="true" pos="0 0 -10">'
            f"{obj.mjcf_geoms(f'obj/{i}', f'obj/{i}', OBJECT_GROUP)}</body>"
        )
    for i in range(markers):
        parts.append(
            f'<body name="marker/{i}" mocap="true" pos="0 0 -10">'
            f'<geom name="marker/{i}" type="sphere" size="{marker_radius:.9g}" '
            f'material="marker" group="{OBJECT_GROUP}" contype="0" conaffinity="0"/></body>'
        )
    parts += ["</worldbody>", "</mujoco>"]
    return "\n".join(parts)


def compile_scene(
    xml: str,
    hand: Hands,
    n_objects: int,
    markers: int,
    cameras: tuple[MujocoCamera, MujocoCamera],
) -> tuple[mujoco.MjModel, SceneLayout]:
    """Compile the scene MJCF and index what will be posed."""
    import mujoco

    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise RenderError(f"the synthetic scene does not compile: {exc}") from None

    def mocap_id(body: str) -> int:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        return int(model.body_mocapid[bid])

    hands = as_hands(hand)
    hand_geoms = tuple(n for h in hands for n in h.geom_names())
    hand_labels = []
    first = 1
    for h in hands:
        hand_labels.append((first, first + len(h.geom_names()) - 1))
        first += len(h.geom_names())
    labels = np.zeros(model.ngeom, dtype=np.int32)
    for i, name in enumerate(hand_geoms):
        labels[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)] = i + 1
    object_label = len(hand_geoms) + 1
    marker_label = object_label + 1
    for i in range(n_objects):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj/{i}")
        labels[model.geom_bodyid == body] = object_label  # the mug's handle too
    for i in range(markers):
        labels[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"marker/{i}")] = marker_label + i
    mocaps = tuple(np.array([mocap_id(b) for b in h.body_names()], dtype=np.int64) for h in hands)
    layout = SceneLayout(
        cameras=cameras,
        hand_geoms=hand_geoms,
        hand_mocap=mocaps[0] if mocaps else np.zeros(0, dtype=np.int64),
        object_mocap=np.array([mocap_id(f"obj/{i}") for i in range(n_objects)], dtype=np.int64),
        marker_mocap=np.array([mocap_id(f"marker/{i}") for i in range(markers)], dtype=np.int64),
        geom_labels=labels,
        object_label=object_label,
        marker_label=marker_label,
        hand_mocaps=mocaps,
        hand_labels=tuple(hand_labels),
    )
    return model, layout


class Scene:
    """A compiled synthetic stereo scene and its state.

    Build with `Scene.build`; pose the hand with `set_hand`, objects with `set_object`,
    markers with `set_markers`, then render (see `StereoRenderer`).
    """

    def __init__(
        self, model: mujoco.MjModel, layout: SceneLayout, xml: str, rig: StereoRig
    ) -> None:
        import mujoco

        self.rig = rig
        self.model = model
        self.data = mujoco.MjData(model)
        self.layout = layout
        self.xml = xml
        self._mujoco = mujoco
        mujoco.mj_kinematics(model, self.data)
        mujoco.mj_camlight(model, self.data)

    @classmethod
    def build(
        cls,
        rig: StereoRig,
        hand: Hands,
        config: SceneConfig | None = None,
        objects: tuple[SceneObject, ...] = (),
        markers: int = 0,
        marker_radius: float = 0.006,
        rng: np.random.Generator | None = None,
    ) -> Scene:
        """Generate and compile the scene for ``rig`` (see `scene_xml` for the arguments)."""
        config = config or SceneConfig()
        xml = scene_xml(rig, hand, config, objects, markers, marker_radius, rng)
        cams = rig_cameras(rig, config.left_to_world)
        model, layout = compile_scene(xml, hand, len(objects), markers, cams)
        return cls(model, layout, xml, rig)

    def set_hand(self, pos: np.ndarray, quat: np.ndarray, hand: int = 0) -> None:
        """Pose the 16 mocap bodies of hand ``hand``: ``pos (16, 3) [m]``, ``quat (16, 4)``."""
        ids = self.layout.hand_mocap if hand == 0 else self.layout.hand_mocaps[hand]
        self.data.mocap_pos[ids] = pos
        self.data.mocap_quat[ids] = quat

    def set_object(self, index: int, pose_world: np.ndarray | None) -> None:
        """Pose object ``index`` (4, 4 in the world), or hide it far below when None."""
        mid = self.layout.object_mocap[index]
        if pose_world is None:
            self.data.mocap_pos[mid] = (0.0, 0.0, -10.0)
            return
        self.data.mocap_pos[mid] = pose_world[:3, 3]
        self.data.mocap_quat[mid] = quat_from_matrix(pose_world[:3, :3])

    def set_markers(self, points_world: ArrayLike) -> None:
        """Place the marker spheres at ``points_world (M, 3) [m]``."""
        pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        if len(pts) != len(self.layout.marker_mocap):
            raise RenderError(
                f"scene has {len(self.layout.marker_mocap)} markers; got {len(pts)} points"
            )
        self.data.mocap_pos[self.layout.marker_mocap] = pts

    def forward(self) -> None:
        """Propagate mocap poses to geom poses (kinematics only, no dynamics)."""
        self._mujoco.mj_kinematics(self.model, self.data)


__all__ = [
    "BACKGROUNDS",
    "BACKGROUND_GROUP",
    "BACKGROUND_MIN_DEPTH",
    "DEFAULT_LEFT_TO_WORLD",
    "HAND_GROUP",
    "OBJECT_GROUP",
    "OBJECT_KINDS",
    "WALL_DEPTH",
    "Background",
    "Hands",
    "ObjectKind",
    "Scene",
    "SceneConfig",
    "SceneLayout",
    "SceneObject",
    "as_hands",
    "compile_scene",
    "scene_xml",
]
