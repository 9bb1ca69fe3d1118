"""Scripted hand motions: smooth wrist poses, joint angles and object poses over time.

The six actions of the thesis evaluation (waving, rotating, pushing, pinch grasp, power
grasp, moving an object), each with and without an object (waving without only), and
``random`` (smooth random poses within the joint ranges, seeded). A motion is a function
of continuous time, so any frame rate samples the same movement and a camera can be
rendered at its own capture time (time offsets, motion blur).

Placement: the hand is centred between the two cameras, `WORKSPACE_DEPTH` in front of
the left camera (its keypoints stay 0.4-0.7 m deep along the left optical axis), palm
toward the cameras unless the action needs otherwise. Objects are sized and placed from
the hand model's own grasp pose so that they touch the closing fingers.

Frames: poses are built in the left camera frame (OpenCV axes) and returned in the world
(``left_to_world``). Units: metres, radians, seconds.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final, Literal, NamedTuple, get_args

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, choices
from handbridge.hand import HandModel
from handbridge.render.scene import DEFAULT_LEFT_TO_WORLD, SceneObject
from handbridge.transforms import (
    matrix_from_axis_angle,
    matrix_from_rotvec,
    rotvec_from_matrix,
    transform_from,
)

if TYPE_CHECKING:
    from handbridge.render.pick import PickScript

SequenceName = Literal[
    "waving",
    "rotating",
    "pushing",
    "pinch_grasp",
    "power_grasp",
    "moving_object",
    "random",
    "pick_and_lift",
]
SEQUENCES: Final[tuple[str, ...]] = get_args(SequenceName)

OBJECT_FOR: Final[dict[str, str]] = {
    "rotating": "ball",
    "pushing": "box",
    "pinch_grasp": "ball",
    "power_grasp": "cylinder",
    "moving_object": "cylinder",
}
"""The object each action can be performed with (waving and random have none)."""

WORKSPACE_DEPTH: Final = 0.55
"""Depth [m] of the hand's centre in front of the left camera."""

PERIOD: Final[dict[str, float]] = {
    "waving": 2.0,
    "rotating": 4.0,
    "pushing": 4.0,
    "pinch_grasp": 5.0,
    "power_grasp": 5.0,
    "moving_object": 6.0,
    "pick_and_lift": 9.0,
}
"""Period [s] of each scripted action (they loop smoothly)."""

DEPTH_RANGE: Final = (0.4, 0.7)
"""Depth [m] along the left optical axis within which every keypoint stays."""

RANDOM_KEYFRAME_INTERVAL: Final = 0.8
"""Seconds between the random sequence's keyframes."""


class MotionSample(NamedTuple):
    """A motion sampled at N times.

    Attributes:
        times: (N,) [s].
        wrist_poses: (N, 4, 4) hand_to_world.
        angles: (N, 20) joint angles [rad] in `JOINT_NAMES` order.
        object_poses: (N, 4, 4) object_to_world, or None without an object.
    """

    times: np.ndarray
    wrist_poses: np.ndarray
    angles: np.ndarray
    object_poses: np.ndarray | None


# ---------------------------------------------------------------------- small math
def smoothstep(u: ArrayLike) -> np.ndarray:
    """Minimum-jerk ramp 0 -> 1 on [0, 1] (zero velocity and acceleration at both ends)."""
    x = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return np.asarray(x**3 * (10.0 - 15.0 * x + 6.0 * x * x))


def _ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return smoothstep((t - t0) / (t1 - t0))


def hand_orientation(side: str, fingers: ArrayLike, palm_normal: ArrayLike) -> np.ndarray:
    """(3, 3) hand_to_ref rotation with +z along ``fingers`` and the palm facing ``palm_normal``.

    For a right hand the palm (volar) normal is the hand frame's +x; for a left hand
    (the mirror) it is -x.
    """
    z = np.asarray(fingers, dtype=np.float64)
    z = z / np.linalg.norm(z)
    n = np.asarray(palm_normal, dtype=np.float64)
    n = n - np.dot(n, z) * z
    n = n / np.linalg.norm(n)
    x = n if side == "right" else -n
    return np.column_stack([x, np.cross(z, x), z])


# ---------------------------------------------------------------------- hand postures
class Postures:
    """Named joint-angle vectors of one hand model (all within its ranges)."""

    def __init__(self, model: HandModel) -> None:
        self.model = model
        self.lo = model.limits[:, 0]
        self.hi = model.limits[:, 1]
        self.k = model.couplings

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Angles clipped to the ranges with coupled joints (row 4f+3) = K x row 4f+2."""
        q = np.array(q, dtype=np.float64)
        q[..., 2::4] = np.clip(q[..., 2::4], self.lo[2::4], self.hi[2::4])
        q[..., 3::4] = q[..., 2::4] * self.k
        return np.asarray(np.clip(q, self.lo, self.hi))

    def build(
        self,
        abd: ArrayLike = 0.0,
        flex: ArrayLike = 0.0,
        mid: ArrayLike = 0.0,
        thumb: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> np.ndarray:
        """(20,) angles: per-finger ``abd``, ``flex``, ``mid`` for index..little (scalars
        broadcast) and the thumb's (cmc_abd, cmc_flex, mcp)."""
        q = np.zeros(20)
        q[4:20:4] = np.broadcast_to(np.asarray(abd, dtype=np.float64), (4,))
        q[5:20:4] = np.broadcast_to(np.asarray(flex, dtype=np.float64), (4,))
        q[6:20:4] = np.broadcast_to(np.asarray(mid, dtype=np.float64), (4,))
        q[0:3] = thumb
        return self.clip(q)

    @property
    def open(self) -> np.ndarray:
        """Flat hand, fingers slightly spread."""
        return self.build(abd=(0.12, 0.0, -0.1, -0.2), flex=0.05, mid=0.08, thumb=(0.2, 0.0, 0.1))

    @property
    def relaxed(self) -> np.ndarray:
        """A resting hand, fingers gently curled."""
        return self.build(abd=(0.06, 0.0, -0.05, -0.1), flex=0.3, mid=0.35, thumb=(0.45, 0.2, 0.2))

    @property
    def fist(self) -> np.ndarray:
        """A closed power-grasp posture (fingers wrapped)."""
        return self.build(abd=(0.05, 0.0, -0.05, -0.1), flex=0.75, mid=1.2, thumb=(0.9, 0.5, 0.5))

    @property
    def cup(self) -> np.ndarray:
        """Fingers wrapped around a cup-sized cylinder (power grasp)."""
        return self.build(abd=(0.05, 0.0, -0.05, -0.1), flex=0.55, mid=0.85, thumb=(0.9, 0.5, 0.5))

    def pinch(self, gap: float) -> np.ndarray:
        """Thumb and index tips ``gap`` [m] apart between the tip spheres (others curled).

        Found by least squares on the thumb (cmc_abd, cmc_flex, mcp) through the model's
        forward kinematics, so it holds for any hand size and side.
        """
        from scipy.optimize import least_squares

        base = self.build(abd=(0.0, 0.0, -0.05, -0.1), flex=(0.55, 0.75, 0.8, 0.85),
                          mid=(0.55, 1.0, 1.05, 1.1), thumb=(0.8, 0.3, 0.2))  # fmt: skip
        radii = self.model.finger_radii
        want = gap + radii[0] + radii[1]

        def centres(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            kp = self.model.forward_hand(q)
            out = []
            for tip, dip in ((4, 3), (8, 7)):
                d = kp[tip] - kp[dip]
                out.append(kp[tip] - d / np.linalg.norm(d) * radii[0 if tip == 4 else 1])
            return out[0], out[1]

        def residual(x: np.ndarray) -> np.ndarray:
            q = base.copy()
            q[0:3] = x
            q = self.clip(q)
            ct, ci = centres(q)
            # Tip spheres `want` apart, the thumb facing the index pad (along the palm normal).
            return np.array([np.linalg.norm(ct - ci) - want, 0.3 * (ct[2] - ci[2])])

        lo, hi = self.lo[0:3], self.hi[0:3]
        sol = least_squares(residual, np.clip(base[0:3], lo, hi), bounds=(lo, hi))
        q = base.copy()
        q[0:3] = sol.x
        return self.clip(q)


def pinch_ball(model: HandModel, q: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (hand frame) [m] and radius [m] of the ball held between thumb and index."""
    kp = model.forward_hand(q)
    r = model.finger_radii
    c = []
    for tip, dip, rad in ((4, 3, r[0]), (8, 7, r[1])):
        d = kp[tip] - kp[dip]
        c.append(kp[tip] - d / np.linalg.norm(d) * rad)
    gap = float(np.linalg.norm(c[1] - c[0]))
    radius = max(0.5 * (gap - r[0] - r[1]), 0.004)
    u = (c[1] - c[0]) / gap
    return c[0] + u * (r[0] + radius), radius


def power_cylinder(
    model: HandModel, q: np.ndarray, palm_half_thickness: float
) -> tuple[np.ndarray, float]:
    """Axis point (hand frame) [m] and radius [m] of the biggest cylinder held in the curl
    of ``q``, its axis along the hand's y axis.

    Seen along y, the axis must lie on the palm side of the palm slab and on the inner
    side of each of the middle finger's phalanges; among those points (a grid) the one
    farthest from the index..little phalanges and the palm wins. Distances between a
    line parallel to y and a segment are 2D distances in the x-z plane, so the
    clearance is exact and the search vectorised.
    """
    kp = model.forward_hand(q)
    xz = kp[:, [0, 2]]
    sgn = 1.0 if model.side == "right" else -1.0
    segs_a, segs_b, radii = [], [], []
    for f in range(1, 5):
        ch = [1 + 4 * f + i for i in range(4)]
        for s_, (i, j) in enumerate(itertools.pairwise(ch)):
            segs_a.append(xz[i])
            segs_b.append(xz[j])
            radii.append(model.finger_radii[f] * (1.25, 1.12, 1.0)[s_])
    A, B, R = np.array(segs_a), np.array(segs_b), np.array(radii)
    L = model.hand_length
    gx = sgn * np.linspace(palm_half_thickness, 0.6 * L, 90)
    gz = np.linspace(0.0, 1.0 * L, 90)
    P = np.stack(np.meshgrid(gx, gz, indexing="ij"), axis=-1).reshape(-1, 2)
    AB = B - A
    rel = P[:, None, :] - A[None]
    u = np.clip(np.sum(rel * AB, axis=-1) / np.sum(AB * AB, axis=-1), 0.0, 1.0)
    dist = np.linalg.norm(rel - u[..., None] * AB, axis=-1) - R
    clearance = np.minimum(dist.min(axis=1), np.abs(P[:, 0]) - palm_half_thickness)
    mid = slice(6, 9)  # the middle finger's three phalanges among the segments
    cross = AB[mid, 0] * rel[:, mid, 1] - AB[mid, 1] * rel[:, mid, 0]
    chain = xz[[9, 10, 11, 12]]
    inside = np.all(sgn * cross < 0.0, axis=1)
    inside &= (P[:, 1] >= chain[0, 1] - 0.1 * L) & (P[:, 1] <= chain[:, 1].max())
    inside &= np.abs(P[:, 0]) <= np.abs(chain[:, 0]).max()
    if not np.any(inside):
        raise ConfigError("the grasp posture does not curl the fingers; no cylinder fits")
    best = int(np.argmax(np.where(inside, clearance, -np.inf)))
    y = float(np.mean(kp[[5, 9, 13, 17], 1]))
    x, z = P[best]
    return np.array([x, y, z]), float(np.clip(clearance[best], 0.008, 0.06))


# ---------------------------------------------------------------------- motions
def sample_in_world(
    fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray | None]],
    times: ArrayLike,
    left_to_world: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """A motion function (poses in the left camera frame) sampled at ``times (N,) [s]``,
    its poses carried into the world: ``(times, wrist poses (N, ..., 4, 4), angles,
    object poses (N, 4, 4) or None)``, one hand or two alike."""
    t = np.atleast_1d(np.asarray(times, dtype=np.float64))
    hands_cam, angles, obj_cam = fn(t)
    wrist = np.einsum("ij,...jk->...ik", left_to_world, hands_cam)
    obj = None if obj_cam is None else np.einsum("ij,njk->nik", left_to_world, obj_cam)
    return t, wrist, angles, obj


@dataclass(frozen=True, eq=False)
class Motion:
    """A scripted motion of one hand (and maybe one object).

    Build with `make_motion`. Attributes:
        name: the action (one of `SEQUENCES`).
        model: the hand model it animates.
        scene_object: the object, or None.
        left_to_world: (4, 4) where the left camera is.
        period: loop period [s] (inf for ``random``).
    """

    name: str
    model: HandModel
    scene_object: SceneObject | None
    left_to_world: np.ndarray
    period: float
    _fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray | None]]

    def sample(self, times: ArrayLike) -> MotionSample:
        """The motion at ``times (N,) [s]`` (any times, not only frame times)."""
        return MotionSample(*sample_in_world(self._fn, times, self.left_to_world))

    def keypoints(self, sample: MotionSample) -> np.ndarray:
        """(N, 21, 3) world keypoints [m] of a sample (the model's FK)."""
        return np.asarray(self.model.forward_batch(sample.wrist_poses, sample.angles))


def workspace_centre(baseline_centre: ArrayLike) -> np.ndarray:
    """(3,) hand centre in the left camera frame: between the cameras, `WORKSPACE_DEPTH` deep."""
    c = 0.5 * np.asarray(baseline_centre, dtype=np.float64)
    return np.array([c[0], c[1], WORKSPACE_DEPTH])


def make_motion(
    name: str,
    model: HandModel,
    with_object: bool = False,
    rng: np.random.Generator | None = None,
    right_camera_centre: ArrayLike = (0.12, 0.0, 0.0),
    left_to_world: ArrayLike = DEFAULT_LEFT_TO_WORLD,
    duration: float = 10.0,
    pick: PickScript | None = None,
) -> Motion:
    """The motion called ``name`` for ``model``.

    Args:
        name: one of `SEQUENCES`.
        model: the hand model (its side, size, ranges and couplings are used).
        with_object: perform the action with its object (see `OBJECT_FOR`).
        rng: generator for ``random`` (ignored by the scripted actions).
        right_camera_centre: (3,) right camera centre in the left camera frame [m].
        left_to_world: (4, 4) left camera pose in the world.
        duration: how long ``random`` must be defined [s] (keyframes are drawn for it).
        pick: the object and table of ``pick_and_lift`` (`handbridge.render.pick`); it
            always has its object, and ``rng`` varies its place.

    Raises:
        ConfigError: unknown name, or an object asked for an action without one, or
            ``pick_and_lift`` without its script.
    """
    if name not in SEQUENCES:
        raise ConfigError(f"unknown sequence {name!r}; valid: {choices(SEQUENCES)}")
    if name == "pick_and_lift":
        if pick is None:
            raise ConfigError(
                "sequence 'pick_and_lift' needs a PickScript (the object and the table)"
            )
        from handbridge.render.pick import make_pick

        gen = rng if rng is not None else np.random.default_rng(0)
        fn_pick, obj_pick = make_pick(model, Postures(model), pick, gen)
        return Motion(
            name, model, obj_pick, np.array(left_to_world, dtype=np.float64), PERIOD[name],
            fn_pick,
        )  # fmt: skip
    if with_object and name not in OBJECT_FOR:
        raise ConfigError(
            f"sequence {name!r} has no object variant; with an object: {choices(OBJECT_FOR)}"
        )
    l2w = np.array(left_to_world, dtype=np.float64)
    centre = workspace_centre(right_camera_centre)
    post = Postures(model)
    side = model.side
    L = model.hand_length
    t_half = model.palm_half_thickness
    builders = {
        "waving": _waving,
        "rotating": _rotating,
        "pushing": _pushing,
        "pinch_grasp": _grasp,
        "power_grasp": _grasp,
        "moving_object": _moving,
        "random": _random,
    }
    ctx = _Context(name, model, post, side, L, t_half, centre, with_object, rng, duration)
    fn, obj = builders[name](ctx)
    return Motion(name, model, obj, l2w, PERIOD.get(name, float("inf")), fn)


@dataclass(frozen=True, eq=False)
class _Context:
    name: str
    model: HandModel
    post: Postures
    side: str
    L: float
    t_half: float
    centre: np.ndarray
    with_object: bool
    rng: np.random.Generator | None
    duration: float

    def wrist_at(self, R: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """(N, 3) wrist positions putting the palm centre (0.4 L along +z) at ``centre``."""
        return np.asarray(centre - np.einsum("nij,j->ni", R, np.array([0.0, 0.0, 0.4 * self.L])))

    def facing(self, yaw: float = 0.0, pitch: float = 0.0) -> np.ndarray:
        """Fingers up, palm toward the cameras, turned by yaw (about image up) and pitch."""
        R0 = hand_orientation(self.side, (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
        return np.asarray(
            matrix_from_axis_angle((0, 1, 0), yaw) @ matrix_from_axis_angle((1, 0, 0), pitch) @ R0
        )

    def holding(self) -> np.ndarray:
        """Holding a cup seen from the front: index side up, fingers away and across."""
        s = 1.0 if self.side == "right" else -1.0
        z = np.array([-0.55 * s, 0.15, 0.82])
        z /= np.linalg.norm(z)
        y = np.array([0.0, -1.0, 0.0]) - np.dot((0.0, -1.0, 0.0), z) * z
        y /= np.linalg.norm(y)
        return np.column_stack([np.cross(y, z), y, z])


MotionFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray | None]]


def _waving(c: _Context) -> tuple[MotionFn, SceneObject | None]:
    R0 = c.facing()
    P = PERIOD["waving"]

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, None]:
        w = 2 * np.pi * t / P
        # Side-to-side wave about the optical axis, pivoting at the wrist.
        R = matrix_from_axis_angle((0, 0, 1), 0.45 * np.sin(w)) @ R0
        p = c.centre + np.outer(np.sin(w), (0.03, 0.0, 0.0)) + np.outer(np.cos(2 * w), (0, 0.01, 0))
        wrist = c.wrist_at(R, p)
        s = 0.5 + 0.5 * np.sin(2 * w)[:, None]
        q = c.post.clip((1 - s) * c.post.open + s * c.post.relaxed * 0.6)
        return transform_from(R, wrist), q, None

    return fn, None


def _rotating(c: _Context) -> tuple[MotionFn, SceneObject | None]:
    R0 = c.facing(pitch=0.2)
    P = PERIOD["rotating"]
    q_hold = c.post.relaxed
    obj = None
    ball_hand = None
    if c.with_object:
        q_hold = c.post.pinch(gap=0.035)
        ball_hand, radius = pinch_ball(c.model, q_hold)
        obj = SceneObject("ball", (radius,))

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        w = 2 * np.pi * t / P
        # Forearm rotation (pronation/supination) about the hand's long axis.
        R = R0 @ matrix_from_axis_angle((0, 0, 1), 1.2 * np.sin(w))
        wrist = c.wrist_at(R, c.centre + np.outer(np.sin(2 * w), (0.0, 0.01, 0.0)))
        hand = transform_from(R, wrist)
        q = np.broadcast_to(q_hold, (len(t), 20)).copy()
        objp = None
        if ball_hand is not None:
            objp = hand @ transform_from(np.eye(3), ball_hand)
        return hand, q, objp

    return fn, obj


def _pushing(c: _Context) -> tuple[MotionFn, SceneObject | None]:
    # Palm toward image right (+x), turned 35 deg toward the cameras; pushes along +x.
    R = hand_orientation(c.side, (0.0, -1.0, 0.0), (1.0, 0.0, -0.7))
    P = PERIOD["pushing"]
    normal = R[:, 0] if c.side == "right" else -R[:, 0]
    stroke = 0.12
    start = c.centre - np.array([0.07, 0.0, 0.0])
    obj = None
    box_half = np.array([0.035, 0.05, 0.035])
    if c.with_object:
        obj = SceneObject("box", tuple(box_half))
    q_push = c.post.build(abd=0.0, flex=0.1, mid=0.1, thumb=(0.3, 0.0, 0.1))
    # Box frame: x along the palm normal, z up in the image.
    up = np.array([0.0, -1.0, 0.0]) - np.dot((0.0, -1.0, 0.0), normal) * normal
    up /= np.linalg.norm(up)
    box_R = np.column_stack([normal, np.cross(up, normal), up])
    palm_centre = start + normal * (c.t_half + 0.001)
    box_start = palm_centre + normal * box_half[0]

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        ph = np.mod(t, P)
        fwd = _ramp(ph, 0.3, 2.0) - _ramp(ph, 2.4, 3.7)
        centre = start + np.outer(fwd, (stroke, 0.0, 0.0))
        Rn = np.broadcast_to(R, (len(t), 3, 3))
        wrist = c.wrist_at(Rn, centre)
        q = np.broadcast_to(q_push, (len(t), 20)).copy()
        hand = transform_from(Rn, wrist)
        objp = None
        if obj is not None:
            # The box starts with a face touching the palm and is pushed along with it;
            # it stays put while the hand draws back, and is back at the start when the
            # loop restarts (out of contact, so the jump is never touched).
            pushed = _ramp(ph, 0.3, 2.0)
            pos = box_start + np.outer(pushed, (stroke, 0.0, 0.0))
            objp = transform_from(np.broadcast_to(box_R, (len(t), 3, 3)), pos)
        return hand, q, objp

    return fn, obj


def _grasp(c: _Context) -> tuple[MotionFn, SceneObject | None]:
    P = PERIOD[c.name]
    if c.name == "pinch_grasp":
        R = c.facing(yaw=-0.6 if c.side == "right" else 0.6, pitch=0.5)
        q_grasp = c.post.pinch(gap=0.03)
        obj_hand, radius = pinch_ball(c.model, q_grasp)
        obj = SceneObject("ball", (radius,))
        obj_R = np.eye(3)
    else:
        R = c.holding()
        q_grasp = c.post.cup
        obj_hand, radius = power_cylinder(c.model, q_grasp, c.t_half)
        width = float(np.linalg.norm(c.model.base_positions[1] - c.model.base_positions[4]))
        obj = SceneObject("cylinder", (radius, 0.45 * width + 0.02))
        obj_R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # cylinder z -> hand y
    q_open = c.post.open
    up = np.array([0.0, -0.05, 0.0])
    approach = np.array([0.0, 0.0, -0.06])  # toward the cameras before closing in

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        ph = np.mod(t, P)
        reach = _ramp(ph, 0.0, 1.2) - _ramp(ph, 4.0, 5.0)  # 0 away, 1 at the object
        close = _ramp(ph, 1.2, 2.0) - _ramp(ph, 3.4, 4.0)
        lift = _ramp(ph, 2.0, 2.7) - _ramp(ph, 2.7, 3.4)
        Rn = np.broadcast_to(R, (len(t), 3, 3))
        grasp_centre = c.centre + np.outer(lift, up)
        wrist_grasp = c.wrist_at(Rn, grasp_centre)
        wrist = wrist_grasp + np.outer(1.0 - reach, approach)
        q = c.post.clip((1 - close)[:, None] * q_open + close[:, None] * q_grasp)
        hand = transform_from(Rn, wrist)
        objp = None
        if c.with_object:
            held = transform_from(Rn, wrist_grasp) @ transform_from(obj_R, obj_hand)
            objp = held
        return hand, q, objp

    return fn, obj if c.with_object else None


def _moving(c: _Context) -> tuple[MotionFn, SceneObject | None]:
    P = PERIOD["moving_object"]
    R0 = c.holding()
    q_grasp = c.post.cup
    obj_hand, radius = power_cylinder(c.model, q_grasp, c.t_half)
    height = 0.45 * float(np.linalg.norm(c.model.base_positions[1] - c.model.base_positions[4]))
    obj = SceneObject("cylinder", (radius, height + 0.02))
    obj_R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        w = 2 * np.pi * t / P
        R = matrix_from_axis_angle((0, 0, 1), 0.25 * np.sin(w)) @ R0
        centre = c.centre + np.column_stack(
            [0.08 * np.sin(w), 0.05 * np.sin(2 * w), 0.06 * np.sin(w + 0.8)]
        )
        hand = transform_from(R, c.wrist_at(R, centre))
        q = np.broadcast_to(q_grasp, (len(t), 20)).copy()
        objp = hand @ transform_from(obj_R, obj_hand) if c.with_object else None
        return hand, q, objp

    return fn, obj if c.with_object else None


def _random(c: _Context) -> tuple[MotionFn, SceneObject | None]:
    rng = c.rng if c.rng is not None else np.random.default_rng(0)
    n = int(np.ceil(c.duration / RANDOM_KEYFRAME_INTERVAL)) + 2
    R0 = c.facing()
    # Keyframe angles uniform within the ranges, shrunk 15 % from the limits.
    q_key = c.model.random_angles(rng, n)
    mid = 0.5 * (c.post.lo + c.post.hi)
    q_key = c.post.clip(mid + 0.85 * (q_key - mid))
    rv = rng.normal(size=(n, 3))
    rv *= (rng.uniform(0.0, 0.6, size=n) / np.linalg.norm(rv, axis=1))[:, None]
    R_key = matrix_from_rotvec(rv) @ R0
    p_key = c.centre + rng.uniform(-1, 1, size=(n, 3)) * (0.07, 0.05, 0.06)
    # Keep every keyframe's keypoints within DEPTH_RANGE (shrunk 2 cm for the blends).
    lo, hi = DEPTH_RANGE[0] + 0.02, DEPTH_RANGE[1] - 0.02
    for _ in range(3):
        wrist = transform_from(R_key, c.wrist_at(R_key, p_key))
        z = c.model.forward_batch(wrist, q_key)[..., 2]
        p_key[:, 2] += np.maximum(lo - z.min(axis=1), 0.0) - np.maximum(z.max(axis=1) - hi, 0.0)
    dt = RANDOM_KEYFRAME_INTERVAL

    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, None]:
        k = np.clip((t // dt).astype(np.int64), 0, n - 2)
        s = smoothstep(t / dt - k)[:, None]
        q = c.post.clip((1 - s) * q_key[k] + s * q_key[k + 1])
        p = (1 - s) * p_key[k] + s * p_key[k + 1]
        Ra, Rb = R_key[k], R_key[k + 1]
        rel = np.einsum("nji,njk->nik", Ra, Rb)
        R = Ra @ matrix_from_rotvec(rotvec_from_matrix(rel) * s)
        return transform_from(R, c.wrist_at(R, p)), q, None

    return fn, None


__all__ = [
    "DEPTH_RANGE",
    "OBJECT_FOR",
    "PERIOD",
    "SEQUENCES",
    "WORKSPACE_DEPTH",
    "Motion",
    "MotionSample",
    "Postures",
    "SequenceName",
    "hand_orientation",
    "make_motion",
    "pinch_ball",
    "power_cylinder",
    "sample_in_world",
    "smoothstep",
]
