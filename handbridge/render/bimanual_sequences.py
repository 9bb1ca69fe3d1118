"""Scripted motions of two hands at once: each its own action, handovers, crossings, touches.

A `BimanualMotion` is a function of continuous time, like the single-hand `Motion`, giving
both hands' wrist poses and joint angles (hand axis: 0 = the user's left hand, 1 = the
right, `HAND_SIDES`) and the pose of the one object some sequences have.

Placement: the user faces the cameras, palms toward them as in the single-hand sequences,
so the user's right hand appears on the image's LEFT (x < 0 in the left camera frame) and
the left hand on the right, each `HAND_SPREAD` from the workspace centre (the single-hand
one, `WORKSPACE_DEPTH` deep). Sequences that cross the hands swap that.

Sequences (`BIMANUAL_SEQUENCES`):

- ``wave_and_pinch``: one hand waves while the other reaches for a ball and pinches it
  (the single-hand ``waving`` and ``pinch_grasp`` with its ball, each moved to its side).
- ``handover``: a bar held by one hand is carried to the middle, grasped by the other
  (both hold it for a moment), released by the first and carried away; then it comes back.
- ``crossing``: the hands swap sides, one passing in front of the other in depth.
- ``occlusion``: one hand, near the cameras, sweeps partly in front of the other.
- ``touching``: fingertips of the two hands meet (a steeple) and part again; at contact
  the nearest finger surfaces of the two hands are exactly touching.

A seed (the generator passed in) varies which hand does what, phases, places, tilts and
postures, so several seeds give different motions of the same kind.

Frames: built in the left camera frame (OpenCV axes), returned in the world
(``left_to_world``). Units: metres, radians, seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Literal, NamedTuple, get_args

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, choices
from handbridge.hand import HandModel
from handbridge.hand.joints import HAND_SIDES
from handbridge.render.scene import DEFAULT_LEFT_TO_WORLD, SceneObject
from handbridge.render.sequences import (
    MotionSample,
    Postures,
    hand_orientation,
    make_motion,
    sample_in_world,
    smoothstep,
    workspace_centre,
)
from handbridge.transforms import matrix_from_axis_angle, transform_from

BimanualSequenceName = Literal["wave_and_pinch", "handover", "crossing", "occlusion", "touching"]
BIMANUAL_SEQUENCES: Final[tuple[str, ...]] = get_args(BimanualSequenceName)


BIMANUAL_OBJECT: Final[dict[str, str]] = {"wave_and_pinch": "ball", "handover": "cylinder"}
"""The object kind of the sequences that have one (the others have none)."""

BIMANUAL_PERIOD: Final[dict[str, float]] = {
    "wave_and_pinch": 10.0,
    "handover": 10.0,
    "crossing": 6.0,
    "occlusion": 5.0,
    "touching": 4.0,
}
"""Loop period [s] of each sequence."""

HAND_SPREAD: Final = 0.12
"""Lateral distance [m] of each hand's home from the workspace centre."""

HAND_SIGN: Final = (1.0, -1.0)
"""Side of the image (sign of x in the left camera frame) of each hand's home."""

CROSS_DEPTHS: Final = (0.47, 0.63)
"""Depths [m] of the front and the back hand's palm centre when they cross or occlude."""


class BimanualSample(NamedTuple):
    """A bimanual motion sampled at N times.

    Attributes:
        times: (N,) [s].
        wrist_poses: (N, 2, 4, 4) hand_to_world per hand (hand axis as `HAND_SIDES`).
        angles: (N, 2, 20) joint angles [rad] in `JOINT_NAMES` order.
        object_poses: (N, 4, 4) object_to_world, or None without an object.
    """

    times: np.ndarray
    wrist_poses: np.ndarray
    angles: np.ndarray
    object_poses: np.ndarray | None

    def hand(self, k: int) -> MotionSample:
        """Hand ``k``'s part as a single-hand `MotionSample` (the object included)."""
        return MotionSample(self.times, self.wrist_poses[:, k], self.angles[:, k],
                            self.object_poses)  # fmt: skip


BimanualFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray | None]]
"""times (N,) -> hand_to_left (N, 2, 4, 4), angles (N, 2, 20), object_to_left or None."""


@dataclass(frozen=True, eq=False)
class BimanualMotion:
    """A scripted motion of two hands (and maybe one object). Build with
    `make_bimanual_motion`.

    Attributes:
        name: one of `BIMANUAL_SEQUENCES`.
        models: the two hand models (left, right).
        scene_object: the object, or None.
        left_to_world: (4, 4) where the left camera is.
        period: loop period [s].
    """

    name: str
    models: tuple[HandModel, HandModel]
    scene_object: SceneObject | None
    left_to_world: np.ndarray
    period: float
    _fn: BimanualFn

    def sample(self, times: ArrayLike) -> BimanualSample:
        """The motion at ``times (N,) [s]``."""
        return BimanualSample(*sample_in_world(self._fn, times, self.left_to_world))

    def keypoints(self, sample: BimanualSample) -> np.ndarray:
        """(N, 2, 21, 3) world keypoints [m] of a sample (each hand's FK)."""
        return np.stack(
            [
                self.models[k].forward_batch(sample.wrist_poses[:, k], sample.angles[:, k])
                for k in range(2)
            ],
            axis=1,
        )


def check_models(models: tuple[HandModel, HandModel], any_sides: bool = False) -> None:
    """Raise `ConfigError` unless ``models`` are a left and a right hand, in that order
    (or, with ``any_sides``, two hand models of any sides)."""
    sides = tuple(m.side for m in models)
    if len(models) != 2:
        raise ConfigError(f"a bimanual motion needs 2 hand models; got {len(models)}")
    if not any_sides and sides != HAND_SIDES:
        raise ConfigError(
            f"a bimanual motion needs hand models of sides {HAND_SIDES} (hand 0 the user's "
            f"left); got {sides}"
        )


def make_bimanual_motion(
    name: str,
    models: tuple[HandModel, HandModel],
    rng: np.random.Generator | None = None,
    right_camera_centre: ArrayLike = (0.12, 0.0, 0.0),
    left_to_world: ArrayLike = DEFAULT_LEFT_TO_WORLD,
    any_sides: bool = False,
) -> BimanualMotion:
    """The bimanual motion called ``name`` for the (left, right) hand ``models``.

    Args:
        name: one of `BIMANUAL_SEQUENCES`.
        models: hand models of the user's left and right hand (sizes may differ).
        rng: generator that varies the motion (seeded default when None).
        right_camera_centre: (3,) right camera centre in the left camera frame [m].
        left_to_world: (4, 4) left camera pose in the world.
        any_sides: accept models of any sides (e.g. two right hands, to test what a
            tracker does with them); hand k still moves as the hand in slot k.

    Raises:
        ConfigError: an unknown name (lists the valid ones), or models not (left, right).
    """
    if name not in BIMANUAL_SEQUENCES:
        raise ConfigError(
            f"unknown bimanual sequence {name!r}; valid: {choices(BIMANUAL_SEQUENCES)}"
        )
    check_models(models, any_sides)
    gen = rng if rng is not None else np.random.default_rng(0)
    ctx = _Ctx(models, workspace_centre(right_camera_centre), gen, BIMANUAL_PERIOD[name],
               np.asarray(right_camera_centre, dtype=np.float64))  # fmt: skip
    builders: dict[str, Callable[[_Ctx], tuple[BimanualFn, SceneObject | None]]] = {
        "wave_and_pinch": _wave_and_pinch,
        "handover": _handover,
        "crossing": _crossing,
        "occlusion": _occlusion,
        "touching": _touching,
    }
    fn, obj = builders[name](ctx)
    l2w = np.array(left_to_world, dtype=np.float64)
    return BimanualMotion(name, models, obj, l2w, BIMANUAL_PERIOD[name], fn)


# ---------------------------------------------------------------------- helpers
@dataclass(frozen=True, eq=False)
class _Ctx:
    models: tuple[HandModel, HandModel]
    centre: np.ndarray
    rng: np.random.Generator
    period: float
    right_camera_centre: np.ndarray

    def home(self, k: int, spread: float = HAND_SPREAD) -> np.ndarray:
        """(3,) home of hand k's palm centre in the left camera frame [m]."""
        return self.centre + np.array([HAND_SIGN[k] * spread, 0.0, 0.0])

    def jitter(self, scale: ArrayLike) -> np.ndarray:
        """(3,) uniform offset within +-scale [m]."""
        return np.asarray(self.rng.uniform(-1.0, 1.0, 3) * np.asarray(scale, dtype=np.float64))

    def phase(self) -> float:
        """A random time shift [s] within one period."""
        return float(self.rng.uniform(0.0, self.period))


def _ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return smoothstep((t - t0) / (t1 - t0))


def _translated(hand_cam: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses moved by ``offset`` ((3,) or (N, 3)) [m] in the camera frame."""
    out = np.array(hand_cam, dtype=np.float64)
    out[:, :3, 3] += offset
    return out


def _wrist_for_palm(model: HandModel, R: np.ndarray, palm_centre: np.ndarray) -> np.ndarray:
    """(N, 3) wrist positions putting the palm centre (0.4 L along +z) at ``palm_centre``."""
    return np.asarray(
        palm_centre - np.einsum("nij,j->ni", R, np.array([0.0, 0.0, 0.4 * model.hand_length]))
    )


def _facing(side: str, yaw: ArrayLike = 0.0, pitch: ArrayLike = 0.0) -> np.ndarray:
    """(N, 3, 3) or (3, 3): fingers up, palm toward the cameras, turned by yaw and pitch."""
    R0 = hand_orientation(side, (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
    return np.asarray(
        matrix_from_axis_angle((0, 1, 0), yaw) @ matrix_from_axis_angle((1, 0, 0), pitch) @ R0
    )


def _finger_play(post: Postures, t: np.ndarray, period: float, phase: float) -> np.ndarray:
    """(N, 20) fingers opening and curling gently (open <-> relaxed)."""
    s = 0.5 + 0.5 * np.sin(2 * np.pi * (t + phase) / period)[:, None]
    return post.clip((1 - s) * post.open + s * post.relaxed)


# ---------------------------------------------------------------------- sequences
def _wave_and_pinch(c: _Ctx) -> tuple[BimanualFn, SceneObject | None]:
    waver = int(c.rng.integers(2))
    pincher = 1 - waver
    identity = np.eye(4)
    rc = c.right_camera_centre
    wave = make_motion("waving", c.models[waver], left_to_world=identity, right_camera_centre=rc)
    pinch = make_motion("pinch_grasp", c.models[pincher], with_object=True,
                        left_to_world=identity, right_camera_centre=rc)  # fmt: skip
    offsets = [np.zeros(3), np.zeros(3)]
    for k in (waver, pincher):
        offsets[k] = c.home(k, HAND_SPREAD + 0.01) - c.centre + c.jitter((0.015, 0.02, 0.03))
    shifts = [0.0, 0.0]
    shifts[waver] = c.phase()
    shifts[pincher] = c.phase()

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        sw = wave.sample(t + shifts[waver])
        sp = pinch.sample(t + shifts[pincher])
        hands = np.empty((len(t), 2, 4, 4))
        angles = np.empty((len(t), 2, 20))
        hands[:, waver] = _translated(sw.wrist_poses, offsets[waver])
        hands[:, pincher] = _translated(sp.wrist_poses, offsets[pincher])
        angles[:, waver] = sw.angles
        angles[:, pincher] = sp.angles
        if sp.object_poses is None:  # pragma: no cover - pinch_grasp with_object has one
            raise ConfigError("pinch_grasp lost its ball")
        return hands, angles, _translated(sp.object_poses, offsets[pincher])

    return fn, pinch.scene_object


def _crossing(c: _Ctx) -> tuple[BimanualFn, SceneObject | None]:
    front = int(c.rng.integers(2))
    P = c.period
    shift = c.phase()
    amp = HAND_SPREAD + float(c.rng.uniform(-0.01, 0.02))
    heights = [float(c.rng.uniform(-0.03, 0.03)) for _ in range(2)]
    yaws = [float(c.rng.uniform(-0.3, 0.3)) for _ in range(2)]
    plays = [float(c.rng.uniform(0.0, 3.0)) for _ in range(2)]
    posts = [Postures(m) for m in c.models]

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, None]:
        w = 2 * np.pi * (t + shift) / P
        hands = np.empty((len(t), 2, 4, 4))
        angles = np.empty((len(t), 2, 20))
        for k in range(2):
            depth = CROSS_DEPTHS[0] if k == front else CROSS_DEPTHS[1]
            x = c.centre[0] + HAND_SIGN[k] * amp * np.cos(w)
            palm = np.column_stack([x, np.full_like(x, c.centre[1] + heights[k]),
                                    np.full_like(x, depth)])  # fmt: skip
            R = _facing(c.models[k].side, yaws[k] + 0.15 * np.sin(w), 0.1 * np.cos(2 * w))
            R = np.broadcast_to(R, (len(t), 3, 3))
            hands[:, k] = transform_from(R, _wrist_for_palm(c.models[k], R, palm))
            angles[:, k] = _finger_play(posts[k], t, 2.5, plays[k])
        return hands, angles, None

    return fn, None


def _occlusion(c: _Ctx) -> tuple[BimanualFn, SceneObject | None]:
    front = int(c.rng.integers(2))
    back = 1 - front
    P = c.period
    shift = c.phase()
    back_x = c.centre[0] + HAND_SIGN[back] * float(c.rng.uniform(0.0, 0.03))
    low = float(c.rng.uniform(0.02, 0.05))  # the front hand sits lower: it covers the palm
    near = float(c.rng.uniform(0.035, 0.055))  # closest lateral offset: partly covering
    plays = [float(c.rng.uniform(0.0, 3.0)) for _ in range(2)]
    posts = [Postures(m) for m in c.models]

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, None]:
        w = 2 * np.pi * (t + shift) / P
        n = len(t)
        hands = np.empty((n, 2, 4, 4))
        angles = np.empty((n, 2, 20))
        # Back hand: nearly still, turning a little about its long axis.
        Rb = _facing(c.models[back].side, 0.25 * np.sin(0.5 * w), 0.1)
        Rb = np.broadcast_to(Rb, (n, 3, 3))
        palm_b = np.tile([back_x, c.centre[1], CROSS_DEPTHS[1]], (n, 1))
        hands[:, back] = transform_from(Rb, _wrist_for_palm(c.models[back], Rb, palm_b))
        # Front hand: sweeps in from its side until it covers part of the back hand.
        reach = 0.5 - 0.5 * np.cos(w)  # 0 out at its side, 1 nearest
        x = back_x + HAND_SIGN[front] * (0.15 - (0.15 - near) * reach)
        palm_f = np.column_stack([x, np.full(n, c.centre[1] + low), np.full(n, CROSS_DEPTHS[0])])
        Rf = np.broadcast_to(_facing(c.models[front].side, 0.0, 0.15 * np.sin(w)), (n, 3, 3))
        hands[:, front] = transform_from(Rf, _wrist_for_palm(c.models[front], Rf, palm_f))
        for k in range(2):
            angles[:, k] = _finger_play(posts[k], t, 3.0, plays[k])
        return hands, angles, None

    return fn, None


# ---------------------------------------------------------------------- touching
def _segments_world(model: HandModel, pose: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, ...]:
    """Finger capsules of one posed hand: (15, 3) starts, (15, 3) ends, (15,) radii [m].

    Ends of distal segments are moved in by the tip radius, as `HandGeometry` builds them.
    """
    from handbridge.render.hand_mjcf import (
        FINGER_CHAINS,
        SEGMENT_RADIUS_SCALE,
        THUMB_METACARPAL_SCALE,
    )

    kp = model.forward_batch(pose[None], q[None])[0]
    a, b, r = [], [], []
    for f, chain in enumerate(FINGER_CHAINS):
        for s in range(3):
            scale = THUMB_METACARPAL_SCALE if (f == 0 and s == 0) else SEGMENT_RADIUS_SCALE[s]
            rad = float(model.finger_radii[f]) * scale
            p0, p1 = kp[chain[s]], kp[chain[s + 1]]
            if s == 2:
                d = p1 - p0
                p1 = p1 - rad * d / np.linalg.norm(d)
            a.append(p0)
            b.append(p1)
            r.append(rad)
    return np.array(a), np.array(b), np.array(r)


def segment_distances(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Shortest distances [m] between segments ``a0-a1`` (M, 3) and ``b0-b1`` (K, 3): (M, K).

    Clamped closest points on both segments (vectorised over all pairs).
    """
    d1 = (a1 - a0)[:, None, :]
    d2 = (b1 - b0)[None, :, :]
    r = a0[:, None, :] - b0[None, :, :]
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    denom = a * e - b * b
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.maximum(denom, 1e-12), 0, 1), 0.0)
    tt = (b * s + f) / np.maximum(e, 1e-12)
    t_c = np.clip(tt, 0.0, 1.0)
    s = np.where(tt < 0, np.clip(-c / np.maximum(a, 1e-12), 0, 1), s)
    s = np.where(tt > 1, np.clip((b - c) / np.maximum(a, 1e-12), 0, 1), s)
    p = a0[:, None, :] + s[..., None] * d1
    q = b0[None, :, :] + t_c[..., None] * d2
    return np.asarray(np.linalg.norm(p - q, axis=-1))


def _touching(c: _Ctx) -> tuple[BimanualFn, SceneObject | None]:
    P = c.period
    shift = c.phase()
    posts = [Postures(m) for m in c.models]
    lean = float(c.rng.uniform(0.45, 0.75))  # how far the fingers lean toward the middle
    tilt = float(c.rng.uniform(-0.25, 0.25))  # the steeple leans toward or away from the cameras
    flex = float(c.rng.uniform(0.05, 0.3))
    q = [p.build(abd=(0.1, 0.0, -0.08, -0.15), flex=flex, mid=flex, thumb=(0.3, 0.1, 0.1))
         for p in posts]  # fmt: skip
    R = []
    for k in range(2):
        s = HAND_SIGN[k]
        fingers = np.array([-s * lean, -1.0, tilt])
        R.append(hand_orientation(c.models[k].side, fingers, (-s, 0.0, -0.35)))
    lift = c.jitter((0.0, 0.03, 0.03))

    def placed(k: int, gap: float) -> np.ndarray:
        palm = c.centre + lift + np.array([HAND_SIGN[k] * gap / 2, 0.0, 0.0])
        return transform_from(R[k], _wrist_for_palm(c.models[k], R[k][None], palm[None])[0])

    def clearance(gap: float) -> float:
        s0 = _segments_world(c.models[0], placed(0, gap), q[0])
        s1 = _segments_world(c.models[1], placed(1, gap), q[1])
        d = segment_distances(s0[0], s0[1], s1[0], s1[1]) - s0[2][:, None] - s1[2][None, :]
        return float(d.min())

    lo, hi = 0.0, 0.5  # palm-centre gaps [m] that overlap and that stay clear
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clearance(mid) < 0.0 else (lo, mid)
    contact = hi
    apart = float(c.rng.uniform(0.05, 0.09))
    hold = float(c.rng.uniform(0.6, 1.2))

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, None]:
        ph = np.mod(t + shift, P)
        close = _ramp(ph, 0.3, 1.3) - _ramp(ph, 1.3 + hold, 2.3 + hold)
        gap = contact + apart * (1.0 - close)
        hands = np.empty((len(t), 2, 4, 4))
        for k in range(2):
            base = placed(k, contact)
            hands[:, k] = np.broadcast_to(base, (len(t), 4, 4))
            hands[:, k, 0, 3] += HAND_SIGN[k] * (gap - contact) / 2
        angles = np.stack([np.broadcast_to(q[k], (len(t), 20)) for k in range(2)], axis=1)
        return hands, np.array(angles), None

    return fn, None


# ---------------------------------------------------------------------- handover
HANDOVER_BAR_HALF_LENGTH: Final = 0.12
"""Half length [m] of the bar handed over (each hand holds one half)."""

HANDOVER_GRIP_OFFSET: Final = 0.065
"""Distance [m] from the bar's centre to each hand's grip (hand centres 13 cm apart)."""


def thumb_on_bar(
    model: HandModel, q: np.ndarray, axis_point: np.ndarray, radius: float
) -> np.ndarray:
    """(20,) ``q`` with the thumb (cmc_abd, cmc_flex, mcp; ip coupled) moved to rest on a
    bar of ``radius`` [m] whose axis runs along the hand's y through ``axis_point`` (hand
    frame) instead of passing through it (`power_cylinder` fits index..little only).

    Among a grid of thumb postures within the ranges, the one whose nearest thumb capsule
    clears the bar by 0-1 mm and is nearest ``q``'s thumb wins (``q`` itself if it clears).
    """
    from handbridge.render.hand_mjcf import (
        FINGER_CHAINS,
        SEGMENT_RADIUS_SCALE,
        THUMB_METACARPAL_SCALE,
    )

    post = Postures(model)
    axes = [np.linspace(model.limits[j, 0], model.limits[j, 1], 14) for j in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    cand = np.repeat(q[None], len(grid) + 1, axis=0)
    cand[1:, 0:3] = grid
    cand = post.clip(cand)
    kp = model.forward_batch(np.broadcast_to(np.eye(4), (len(cand), 4, 4)), cand)  # (M, 21, 3)
    chain = list(FINGER_CHAINS[0])
    r_tip = float(model.finger_radii[0])
    radii = r_tip * np.array([THUMB_METACARPAL_SCALE, *SEGMENT_RADIUS_SCALE[1:]])
    a = kp[:, chain[:-1]][..., [0, 2]]  # (M, 3, 2) x-z plane: the bar is a point there
    b = kp[:, chain[1:]][..., [0, 2]]
    bone = b - a
    d = b - a
    b = (
        b
        - (radii[None, :, None] * d / np.linalg.norm(d, axis=-1, keepdims=True))
        * (np.arange(3) == 2)[None, :, None]
    )  # the distal capsule ends a tip radius short of the tip
    bone = b - a
    p = np.asarray(axis_point)[[0, 2]]
    u = np.clip(np.sum((p - a) * bone, -1) / np.sum(bone * bone, -1), 0.0, 1.0)
    dist = np.linalg.norm(a + u[..., None] * bone - p, axis=-1) - radii - radius
    clear = dist.min(axis=1)
    if clear[0] >= 0.0:
        return q
    ok = (clear >= 0.0) & (clear <= 0.001)
    if not np.any(ok):
        ok = clear >= 0.0
    change = np.linalg.norm(cand[:, 0:3] - q[0:3], axis=1)
    return np.asarray(cand[int(np.argmin(np.where(ok, change, np.inf)))])


def _handover(c: _Ctx) -> tuple[BimanualFn, SceneObject | None]:
    """A bar held across the image, hand over hand: fingers down, palms toward the
    cameras, thumbs outward; the bar lies in the curl of the fingers (`power_cylinder`)."""
    from handbridge.render.sequences import power_cylinder

    first = int(c.rng.integers(2))  # the hand holding the bar at the start
    H = 0.5 * c.period
    shift = c.phase()
    posts = [Postures(m) for m in c.models]
    q_cup = [p.cup for p in posts]
    q_open = [p.open for p in posts]
    held = [power_cylinder(c.models[k], q_cup[k], c.models[k].palm_half_thickness)
            for k in range(2)]  # fmt: skip
    axis_hand = [h[0] for h in held]  # (3,) bar axis point in each hand's frame
    radius = min(h[1] for h in held)  # the smaller hand's curl touches the bar
    q_cup = [thumb_on_bar(c.models[k], q_cup[k], axis_hand[k], radius) for k in range(2)]
    for k in range(2):  # the open hand keeps that thumb: it clears the bar coming and going
        q_open[k] = posts[k].clip(np.concatenate([q_cup[k][:4], q_open[k][4:]]))
    exchange = c.centre + c.jitter((0.02, 0.02, 0.02)) - np.array([0.0, 0.0, 0.03])
    R = []
    for k in range(2):
        s = HAND_SIGN[k]
        tilt = float(c.rng.uniform(-0.2, 0.2))
        z = np.array([0.0, 1.0, tilt])  # fingers down (image), tilted in depth
        z /= np.linalg.norm(z)
        y = np.array([s, 0.0, 0.0])  # thumb side outward: the little fingers face
        R.append(np.column_stack([np.cross(y, z), y, z]))
    travel = float(c.rng.uniform(0.05, 0.08))
    home = [exchange + np.array([HAND_SIGN[k] * travel, 0.0, 0.0]) for k in range(2)]
    back = [np.array([HAND_SIGN[k] * 0.03, -0.02, 0.06]) for k in range(2)]  # out, up, behind
    grip = [np.array([HAND_SIGN[k] * HANDOVER_GRIP_OFFSET, 0.0, 0.0]) for k in range(2)]

    def half(t: np.ndarray, g: int) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """Bar centre, grip points and grips (1 closed) over one half, hand g giving."""
        r = 1 - g
        bar = (home[g] + np.outer(_ramp(t, 0.0, 1.4), exchange - home[g])
               + np.outer(_ramp(t, 3.0, 4.4), home[r] - exchange))  # fmt: skip
        closed = [np.empty(len(t)), np.empty(len(t))]
        point = [np.empty((len(t), 3)), np.empty((len(t), 3))]
        closed[g] = 1.0 - _ramp(t, 2.6, 3.1)
        closed[r] = _ramp(t, 1.9, 2.4)
        # Giver: on the bar until it lets go, then backs off and goes home.
        away = (np.outer(_ramp(t, 2.8, 3.4), back[g])
                + np.outer(_ramp(t, 3.0, 4.4), home[g] - exchange))  # fmt: skip
        point[g] = np.where((t < 2.8)[:, None], bar + grip[g], exchange + grip[g] + away)
        # Receiver: from home (backed off) to the middle, onto the bar, then with it.
        come = (home[r] + grip[r] + back[r] + np.outer(_ramp(t, 0.4, 1.4), exchange - home[r])
                - np.outer(_ramp(t, 1.2, 1.9), back[r]))  # fmt: skip
        point[r] = np.where((t < 1.9)[:, None], come, bar + grip[r])
        return bar, point, closed

    bar_R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # bar z = image x

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ph = np.mod(t + shift, 2 * H)
        second = ph >= H
        tl = np.where(second, ph - H, ph)
        bar_a, point_a, closed_a = half(tl, first)
        bar_b, point_b, closed_b = half(tl, 1 - first)
        bar = np.where(second[:, None], bar_b, bar_a)
        hands = np.empty((len(t), 2, 4, 4))
        angles = np.empty((len(t), 2, 20))
        for k in range(2):
            closed = np.where(second, closed_b[k], closed_a[k])[:, None]
            point = np.where(second[:, None], point_b[k], point_a[k])
            wrist = point - R[k] @ axis_hand[k]
            hands[:, k] = transform_from(np.broadcast_to(R[k], (len(t), 3, 3)), wrist)
            angles[:, k] = posts[k].clip((1 - closed) * q_open[k] + closed * q_cup[k])
        obj = transform_from(np.broadcast_to(bar_R, (len(t), 3, 3)), bar)
        return hands, angles, obj

    return fn, SceneObject("cylinder", (radius, HANDOVER_BAR_HALF_LENGTH))


__all__ = [
    "BIMANUAL_OBJECT",
    "BIMANUAL_PERIOD",
    "BIMANUAL_SEQUENCES",
    "CROSS_DEPTHS",
    "HAND_SIGN",
    "HAND_SPREAD",
    "BimanualMotion",
    "BimanualSample",
    "BimanualSequenceName",
    "check_models",
    "make_bimanual_motion",
    "segment_distances",
    "thumb_on_bar",
]
