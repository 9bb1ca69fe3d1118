"""The pick-and-lift sequence: the hand reaches an object on a table, grasps it, lifts it.

The object rests on a (virtual, not drawn) table whose frame the caller gives in the left
camera frame (`PickScript.table_to_left`: origin on the table top under the object, +z up,
+y away from the cameras), in human metres: the robot's object
(``handbridge/data/scenes/objects``) shrunk by `PickScript.scale`, so that the robot's
scene, mapped by the workspace map, holds the real object at the same place. The grasp
depends on the object (`GRASP_FOR`):

- ``power`` (every object by default): a side grasp, index side up (the palm turned
  `POWER_TILT` down for the short cube and mug), the body in front of the palm, each
  fingertip (and the thumb's, on the other side) curled until it reaches `SQUEEZE` of the
  radius inside the body (the robot's position servos grip by pressing);
- ``pinch`` (`PickScript.grasp`): fingers down, palm toward the cameras, thumb and index
  opposed across the object's middle (their line horizontal), the other fingers curled.
  Not the default for the cube and the ball: mapped onto Allegro, Shadow and LEAP the
  robots' shorter thumbs land on top of the object, not across it (0 of 18 lifted).

Timeline (`PICK_PERIOD` = 9 s): still (0.8 s), reach (1.6 s), close (0.8 s), lift
`LIFT_HEIGHT` (1.2 s), hold (1.5 s), lower (1.2 s), open (0.6 s), back (1.2 s). The object
moves with the hand from the end of the close to the start of the open. A seeded
generator varies the object's place on the table (+-1.5 cm) and the approach (+-0.15 rad).

Units: metres, radians, seconds. Poses: (N, 4, 4) in the left camera frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final, Literal, NamedTuple, get_args

import numpy as np

from handbridge.errors import ConfigError, choices
from handbridge.render.scene import SceneObject
from handbridge.transforms import check_transform, matrix_from_axis_angle, transform_from

if TYPE_CHECKING:
    from handbridge.hand import HandModel
    from handbridge.render.sequences import Postures

PickObject = Literal["cube", "cylinder", "sphere", "mug"]
PICK_OBJECTS: Final[tuple[str, ...]] = get_args(PickObject)

GraspKind = Literal["power", "pinch"]

GRASP_FOR: Final[dict[str, GraspKind]] = {
    "cube": "power",
    "sphere": "power",
    "cylinder": "power",
    "mug": "power",
}
"""The grasp each object is picked with by default."""


class ObjectShape(NamedTuple):
    """A robot-world object of ``handbridge/data/scenes/objects`` (a test checks them).

    Attributes:
        kind: the render kind (`SceneObject.kind`).
        size: the render size [m] (box: half extents; cylinder/mug: radius, half height;
            ball: radius).
        rest_height: height [m] of the body frame above the table top when it rests.
        radius: half the width the grasp closes on [m].
    """

    kind: str
    size: tuple[float, ...]
    rest_height: float
    radius: float


OBJECT_SHAPES: Final[dict[str, ObjectShape]] = {
    "cube": ObjectShape("box", (0.025, 0.025, 0.025), 0.025, 0.025),
    "cylinder": ObjectShape("cylinder", (0.03, 0.06), 0.06, 0.03),
    "sphere": ObjectShape("ball", (0.035,), 0.035, 0.035),
    "mug": ObjectShape("mug", (0.04, 0.045), 0.0, 0.04),
}
"""The objects of ``data/scenes/objects/*.xml`` (body frame: the cube's, cylinder's and
sphere's centre, the mug's bottom face centre; the mug's handle along its +x)."""

PICK_PERIOD: Final = 9.0
"""Length of the pick sequence [s]."""

LIFT_HEIGHT: Final = 0.10
"""How high the human lifts the object [m] (human metres)."""

SQUEEZE: Final = 0.4
"""How far the closed fingers reach into the object, as a fraction of its radius (a real
grasp presses; the robot's position servos need a target inside the object to grip)."""

REACH_OPEN: Final = 0.75
"""How open the hand reaches for a power grasp: the blend of the open hand (1) and the
grasp (0). Opened wide, a robot's thicker fingers pass around the object with a
tracker's few mm of error (at 0.55, 4 of 4 LEAP cylinders were knocked over closed loop)."""

POWER_TILT: Final[dict[str, float]] = {"cube": 0.3, "mug": 0.3}
"""[rad] how far a power grasp of a short object turns the palm down from vertical (about
the fingers): the finger row, stacked upright, is taller than a cube and a mug's grip
height allows above the table; tilted, the fingers wrap the side lower (truth, seeds
201-203 outside the benchmark's and the tests': Allegro cube and mug 0/6 -> 6/6 lifted,
LEAP mug 3/3 -> 1/3, the rest unchanged)."""

APPROACH_RISE: Final = 0.10
"""How far above its grasp pose the hand starts a pinch [m] (human metres; 4 cm more
before it moves 3 cm forward):
a robot hand starts with its fingers in its reference pose (straight, longer than the
human's) and must clear the object until they have followed the human's."""

_T = {"still": 0.8, "reach": 2.4, "close": 3.2, "lift": 4.4, "hold": 5.9, "lower": 7.1,
      "open": 7.7, "back": 8.9}  # fmt: skip
"""End time [s] of each phase."""


@dataclass(frozen=True)
class PickScript:
    """What the pick sequence needs from its caller.

    Attributes:
        object: one of `PICK_OBJECTS`.
        scale: robot metres per human metre (the workspace map's scale, > 0); the human's
            object is the robot's shrunk by it.
        table_to_left: (4, 4) the table frame in the left camera frame (rigid; origin on
            the table top where the object rests, +z up) [m].
        grasp: ``"power"`` or ``"pinch"``; None: the object's (`GRASP_FOR`).
    """

    object: PickObject
    scale: float
    table_to_left: tuple[tuple[float, ...], ...]
    grasp: GraspKind | None = None

    def __post_init__(self) -> None:
        if self.object not in PICK_OBJECTS:
            raise ConfigError(
                f"unknown pick object {self.object!r}; valid: {choices(PICK_OBJECTS)}"
            )
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ConfigError(f"pick scale must be > 0; got {self.scale}")
        m = check_transform(self.table_to_left, "table_to_left", ConfigError)
        object.__setattr__(self, "table_to_left", tuple(map(tuple, m.tolist())))
        if self.grasp is not None and self.grasp not in get_args(GraspKind):
            raise ConfigError(
                f"unknown grasp {self.grasp!r}; valid: {choices(get_args(GraspKind))}"
            )

    @property
    def grasp_kind(self) -> GraspKind:
        """The grasp this script picks with."""
        return self.grasp if self.grasp is not None else GRASP_FOR[self.object]

    @property
    def shape(self) -> ObjectShape:
        """The robot-world object."""
        return OBJECT_SHAPES[self.object]

    def scene_object(self) -> SceneObject:
        """The human-world (shrunk) object to render."""
        s = self.shape
        return SceneObject(s.kind, tuple(v / self.scale for v in s.size))  # type: ignore[arg-type]


def _power(
    model: HandModel, post: Postures, radius: float, squeeze: float
) -> tuple[np.ndarray, np.ndarray]:
    """(20,) a power grasp of an upright cylinder of ``radius`` [m] (its axis along the
    hand's y), the fingertips ``squeeze`` x radius inside it, and (3,) a point of that
    axis in the hand frame.

    The axis lies in front of the palm (the cylinder a tenth of its radius clear of the
    palm slab: a robot palm is thicker than the scaled human one), near the finger bases;
    each finger is curled (a blend from the open hand to a tight fist) just until its
    fingertip reaches the squeezed cylinder (a robot hand follows the fingertips), and the
    thumb's (cmc_flex, mcp) are chosen so that its tip reaches it on the other side.
    """
    kp0 = model.forward_hand(post.open)
    sgn = 1.0 if model.side == "right" else -1.0
    bases = kp0[[5, 9, 13, 17]]
    axis = np.array(
        [
            sgn * (model.palm_half_thickness + 1.1 * radius),
            float(np.mean(bases[:, 1])),
            0.85 * float(np.mean(bases[:, 2])),
        ]
    )
    q = post.cup.copy()
    radii = model.finger_radii
    tight = np.minimum(post.hi, 1.6 * post.fist)  # a fist curled further, within range
    for f in range(1, 5):
        cols = slice(4 * f, 4 * f + 4)
        chain = [1 + 4 * f + i for i in range(4)]
        want = radius * (1.0 - squeeze) + model.finger_radii[f]
        for c in np.linspace(0.0, 1.0, 41):
            trial = q.copy()
            trial[cols] = (1.0 - c) * post.open[cols] + c * tight[cols]
            trial = post.clip(trial)
            kp = model.forward_hand(trial)[chain]
            # the tip sphere's centre: a robot follows the fingertips, not the phalanges
            tip = kp[-1] - (kp[-1] - kp[-2]) / np.linalg.norm(kp[-1] - kp[-2]) * radii[f]
            if np.linalg.norm((tip - axis)[[0, 2]]) <= want:
                break
        q = trial
    # The thumb closes on the other side: (cmc_flex, mcp) whose tip reaches the cylinder.
    want = radius * (1.0 - squeeze) + radii[0]
    best: tuple[float, np.ndarray] | None = None
    for flex in np.linspace(post.lo[1], post.hi[1], 15):
        for mcp in np.linspace(post.lo[2], post.hi[2], 15):
            trial = q.copy()
            trial[1], trial[2] = flex, mcp
            trial = post.clip(trial)
            kp = model.forward_hand(trial)
            tip = kp[4] - (kp[4] - kp[3]) / np.linalg.norm(kp[4] - kp[3]) * radii[0]
            err = abs(float(np.linalg.norm((tip - axis)[[0, 2]])) - want)
            err += 0.5 * abs(float(tip[1] - axis[1]) + 0.01)  # at the fingers' height
            if best is None or err < best[0]:
                best = (err, trial)
    assert best is not None
    return post.clip(best[1]), axis


def forward_of(yaw: float) -> np.ndarray:
    """(3,) the horizontal direction away from the cameras, turned by ``yaw`` [rad]."""
    return np.array([-math.sin(yaw), math.cos(yaw), 0.0])


def _pinch_orientation(
    model: HandModel, q: np.ndarray, ball: np.ndarray, yaw: float, rest: float
) -> tuple[np.ndarray, float]:
    """(3, 3) hand_to_table with the fingers pointing down (and a little forward), the
    thumb-index line horizontal, the palm toward the cameras, every keypoint clear of the
    table with the grasp centre ``ball`` (3,) (hand frame) at height ``rest`` [m]; and the
    height [m] the grasp centre needs for that clearance (``rest`` when the best
    orientation has it)."""
    kp = model.forward_hand(q)  # (21, 3) hand frame
    up = np.array([0.0, 0.0, 1.0])
    forward = forward_of(yaw)
    thumb, index = kp[4], kp[8]
    best: tuple[float, np.ndarray] | None = None
    for pitch in np.radians(np.arange(30.0, 90.0, 5.0)):
        fingers = math.cos(pitch) * forward - math.sin(pitch) * up
        for roll in np.radians(np.arange(0.0, 360.0, 3.0)):
            # hand z along the fingers; roll the palm about them
            side = np.cross(fingers, up)
            side /= np.linalg.norm(side)
            down = np.cross(side, fingers)
            x = math.cos(roll) * side + math.sin(roll) * down
            r = np.column_stack([x, np.cross(fingers, x), fingers])
            if np.linalg.det(r) < 0:
                continue
            opposition = r @ (index - thumb)
            palm = r[:, 0] if model.side == "right" else -r[:, 0]
            level = abs(opposition[2]) / np.linalg.norm(opposition)
            toward = float(palm @ forward)  # < 0: the palm faces the cameras
            low = float(np.min((kp - ball) @ r.T[:, 2]))  # lowest keypoint below the ball
            clear = rest - float(np.max(model.finger_radii)) - 0.003
            cost = level + 0.3 * toward + max(0.0, -low - clear) * 30.0
            if best is None or cost < best[0]:
                best = (cost, r)
    if best is None:
        raise ConfigError("no palm-down pinch orientation found")
    r = best[1]
    radii = float(np.max(model.finger_radii))
    lowest = float(np.min((kp - ball) @ r.T[:, 2]))
    return r, max(rest, -lowest + radii + 0.003)


def make_pick(model: HandModel, post: Postures, script: PickScript, rng: np.random.Generator):
    """The pick motion's function ``t (N,) -> (hand_to_left (N, 4, 4), angles (N, 20),
    object_to_left (N, 4, 4))`` and its `SceneObject`."""
    from handbridge.render.sequences import hand_orientation, pinch_ball, smoothstep

    shape = script.shape
    s = script.scale
    radius = shape.radius / s  # human metres
    rest = shape.rest_height / s
    table = np.asarray(script.table_to_left, dtype=float)
    up = np.array([0.0, 0.0, 1.0])
    spot = np.array([*rng.uniform(-0.015, 0.015, size=2), 0.0])
    yaw = float(rng.uniform(-0.15, 0.15))
    grasp = script.grasp_kind
    obj_r = np.eye(3)
    if grasp == "power":
        q_grasp, axis_point = _power(model, post, radius, SQUEEZE)
        sgn = 1.0 if model.side == "right" else -1.0
        fingers = matrix_from_axis_angle(up, yaw) @ np.array([-0.55 * sgn, 0.82, 0.0])
        fingers /= np.linalg.norm(fingers)
        palm_normal = sgn * np.cross(up, fingers)
        tilt = POWER_TILT.get(script.object, 0.0)
        palm_normal = math.cos(tilt) * palm_normal - math.sin(tilt) * up
        r_hand = hand_orientation(model.side, fingers, palm_normal)
        # the body's height (the mug's frame is at its bottom, the others' at their centre)
        height = 2.0 * (shape.size[1] if script.object == "mug" else shape.rest_height) / s
        kp = model.forward_hand(q_grasp)
        below = float(np.max((axis_point - kp) @ r_hand.T[:, 2]))  # lowest point below
        bottom = 0.0  # the table top, in the table frame
        grip = bottom + min(max(0.55 * height, below + 0.012), height - 0.008)
        wrist_grasp = spot + up * grip - r_hand @ axis_point
        palm_normal = r_hand[:, 0] * (1.0 if model.side == "right" else -1.0)
        approach = -palm_normal * 0.07 + up * 0.04
        if script.object == "mug":  # the handle toward the wrist, clear of the fingers
            handle = -r_hand[:, 2]
            handle[2] = 0.0
            handle /= np.linalg.norm(handle)
            obj_r = np.column_stack([handle, np.cross(up, handle), up])
    else:
        q_grasp = post.pinch(gap=2.0 * radius * (1.0 - SQUEEZE))
        ball, _ = pinch_ball(model, q_grasp)
        r_hand, height = _pinch_orientation(model, q_grasp, ball, yaw, rest)
        # (height > rest only where no orientation clears the table: the tips then meet
        # above the object's middle)
        wrist_grasp = spot + up * height - r_hand @ ball
        kp = model.forward_hand(q_grasp)
        opposition = r_hand @ (kp[8] - kp[4])
        opposition[2] = 0.0
        opposition /= np.linalg.norm(opposition)
        obj_r = np.column_stack([opposition, np.cross(up, opposition), up])
        approach = up * (APPROACH_RISE + 0.04) - forward_of(yaw) * 0.03
    obj_rest = transform_from(obj_r, spot + up * rest)
    # Reach and let go half closed: an open hand's spread fingers would sweep the table
    # (in a pinch the other three fingers stay curled; thumb and index open).
    q_open = post.clip(REACH_OPEN * post.open + (1.0 - REACH_OPEN) * q_grasp)
    if grasp == "pinch":
        q_open = post.clip(0.55 * post.open + 0.45 * q_grasp)
        q_open[8:] = q_grasp[8:]
    T = _T

    def ramp(t: np.ndarray, a: float, b: float) -> np.ndarray:
        return smoothstep((t - a) / (b - a))

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ph = np.clip(t, 0.0, PICK_PERIOD)
        reach = ramp(ph, T["still"], T["reach"]) - ramp(ph, T["open"], T["back"])
        close = ramp(ph, T["reach"], T["close"]) - ramp(ph, T["lower"], T["open"])
        lift = LIFT_HEIGHT * (ramp(ph, T["close"], T["lift"]) - ramp(ph, T["hold"], T["lower"]))
        n = len(t)
        wrist = wrist_grasp + np.outer(1.0 - reach, approach) + np.outer(lift, up)
        hand_table = np.zeros((n, 4, 4))
        hand_table[:, :3, :3] = r_hand
        hand_table[:, :3, 3] = wrist
        hand_table[:, 3, 3] = 1.0
        q = post.clip((1.0 - close)[:, None] * q_open + close[:, None] * q_grasp)
        obj = np.broadcast_to(obj_rest, (n, 4, 4)).copy()
        obj[:, :3, 3] += np.outer(lift, up)
        return table @ hand_table, q, table @ obj

    return fn, script.scene_object()


__all__ = [
    "APPROACH_RISE",
    "GRASP_FOR",
    "LIFT_HEIGHT",
    "OBJECT_SHAPES",
    "PICK_OBJECTS",
    "PICK_PERIOD",
    "REACH_OPEN",
    "SQUEEZE",
    "GraspKind",
    "ObjectShape",
    "PickObject",
    "PickScript",
    "make_pick",
]
