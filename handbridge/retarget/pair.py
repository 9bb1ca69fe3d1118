"""Two robot hands from two human hands: a retargeter per hand, one world, one guard.

`PairRetargeter` holds a `Retargeter` per hand (hand 0 the user's LEFT hand, as the
tracker's hand axis), each from its own config (the left and right model of one robot,
or two different robots), and a `WristMapper` per hand that puts the robot's root where
the human wrist maps (one `WorkspaceMap` and one scale for both, so the hands keep their
relative placement). Per frame each hand is retargeted alone (limits, self-penetration),
then `PairGuard` checks both in one model: nothing within or between the hands may
penetrate deeper than the tolerance. A hand without keypoints holds its last command and
root; the other hand goes on.

`pair_configs` resolves the two robots and says clearly when a pair cannot be built;
`check_hands` validates a hand count; `mirrored_wrists` and `facing_wrists` place a right
hand and its mirror as the left (the real keypoints have one right hand).

Units: m, rad, s. Wrist poses are (4, 4) ``hand_to_left`` (left camera frame); roots
(7,) position + quaternion (w, x, y, z) in the robot world.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, HandModelError, RetargetConfigError, choices
from handbridge.hand.joints import HAND_COUNTS, HAND_SIDES
from handbridge.retarget.command import RobotCommand
from handbridge.retarget.config import Method, RetargetConfig
from handbridge.retarget.fingertip import FingertipRetargeter
from handbridge.retarget.pair_guard import PairGuard, PairPenetration
from handbridge.retarget.retargeter import Retargeter, build_retargeter
from handbridge.retarget.workspace import WorkspaceMap, WristMapper, wrist_mapper

MIRROR = np.diag([-1.0, 1.0, 1.0])
"""x -> -x: a left hand is the mirror of a right one (hand frame and camera frame)."""


def check_hands(hands: Any) -> int:
    """``hands`` as an int if it is one of `HAND_COUNTS`, else a `ConfigError` naming it."""
    if (
        isinstance(hands, bool)
        or not isinstance(hands, int | np.integer)
        or hands not in HAND_COUNTS
    ):
        raise ConfigError(f"--hands {hands!r} is not supported; valid: {choices(HAND_COUNTS)}")
    return int(hands)


def pair_configs(
    robot: str, robot_left: str | None = None, derive: bool = False
) -> tuple[RetargetConfig, RetargetConfig]:
    """The (left, right) configs of a robot pair: ``robot``'s left and right models, or
    ``robot_left`` for the left hand and ``robot`` for the right.

    Raises:
        RetargetConfigError: a robot without the side it is asked for (lists the robots
            that come in both sides), or a config file for the other side.
    """
    from handbridge.retarget.catalog import resolve_config
    from handbridge.retarget.robot import menagerie_hands

    both = sorted(n for n, s in menagerie_hands().items() if set(s) >= set(HAND_SIDES))
    out = []
    for side, name in (("left", robot_left or robot), ("right", robot)):
        try:
            cfg = resolve_config(name, side, derive)  # type: ignore[arg-type]
        except RetargetConfigError as exc:
            raise RetargetConfigError(
                f"cannot build the {side} hand of the robot pair from {name!r}: {exc}; robots "
                f"with both sides: {choices(both)} (or give --robot-left another robot)"
            ) from None
        if cfg.robot.side != side:
            raise RetargetConfigError(
                f"the {side} hand of the pair from {name!r} is {cfg.name!r}, a "
                f"{cfg.robot.side} robot: two hands of the same side; robots with both "
                f"sides: {choices(both)}, or a {side} config or model file"
            )
        out.append(cfg)
    return out[0], out[1]


def check_pair_keypoints(keypoints: ArrayLike, what: str = "keypoints") -> np.ndarray:
    """(N, 2, 21, 3) [m] keypoints of two hands (hand 0 left) as floats; their geometry
    must say hand 0 is a left hand and hand 1 a right hand (where it decides).

    Raises:
        HandModelError: another shape, or two hands of the same side (or swapped).
    """
    from handbridge.hand.keypoint_checks import check_hand_keypoints

    kp = np.asarray(keypoints, dtype=float)
    if kp.ndim != 4 or kp.shape[1:] != (2, 21, 3):
        raise HandModelError(
            f"{what} of two hands must have shape (N, 2, 21, 3) [m] (hand 0 the left hand), "
            f"got {kp.shape}"
        )
    seen = [check_hand_keypoints(kp[:, h], f"{what} hand {h}").handedness for h in range(2)]
    if seen[0] is not None and seen[0] == seen[1]:
        raise HandModelError(
            f"{what}: both hands look like {seen[0]} hands (thumb side); two hands need one "
            "left (hand 0) and one right (hand 1)"
        )
    if seen[0] == "right" or seen[1] == "left":
        raise HandModelError(
            f"{what}: hand 0 looks like a {seen[0]} hand and hand 1 like a {seen[1]} hand; "
            "hand 0 must be the left hand (swap the hand axis)"
        )
    return kp


def hand_rotation(side: str, fingers: ArrayLike, palm_normal: ArrayLike) -> np.ndarray:
    """(3, 3) hand_to_left rotation: +z along ``fingers``, the palm facing ``palm_normal``
    (a right hand's palm normal is its +x, a left hand's its -x)."""
    z = np.asarray(fingers, dtype=float)
    z = z / np.linalg.norm(z)
    n = np.asarray(palm_normal, dtype=float)
    n = n - np.dot(n, z) * z
    x = n / np.linalg.norm(n) if side == "right" else -n / np.linalg.norm(n)
    return np.column_stack([x, np.cross(z, x), z])


def mirrored_wrists(right_to_left: ArrayLike, plane_x: float) -> np.ndarray:
    """(N, 2, 4, 4) hand_to_left wrists of a right hand (N, 4, 4) and its mirror image
    in the plane x = ``plane_x`` [m] of the left camera frame as the left hand (hand 0):
    the left hand's keypoints are the right's with x negated (`MIRROR`)."""
    r = np.asarray(right_to_left, dtype=float).reshape(-1, 4, 4)
    left = np.repeat(np.eye(4)[None], len(r), axis=0)
    left[:, :3, :3] = MIRROR @ r[:, :3, :3] @ MIRROR
    left[:, :3, 3] = r[:, :3, 3] @ MIRROR
    left[:, 0, 3] += 2.0 * plane_x
    return np.stack([left, r], axis=1)


def facing_wrists(
    gaps: ArrayLike, centre: ArrayLike = (0.06, 0.0, 0.55), palms: str = "camera"
) -> np.ndarray:
    """(N, 2, 4, 4) wrists of two mirrored hands, fingers up, ``gaps`` (N,) [m] apart
    (wrist to wrist, along the camera's x) about ``centre`` (3,) [m]: palms toward the
    ``camera`` (as the renderer's hands) or toward ``each_other``. The user faces the
    cameras, so the right hand is on the image's left (-x)."""
    g = np.asarray(gaps, dtype=float).reshape(-1)
    c = np.asarray(centre, dtype=float)
    if palms not in ("camera", "each_other"):
        raise ConfigError(f"palms {palms!r} unknown; valid: 'camera', 'each_other'")
    normal = (0.0, 0.0, -1.0) if palms == "camera" else (1.0, 0.0, 0.0)
    rot = hand_rotation("right", (0.0, -1.0, 0.0), normal)
    right = np.repeat(np.eye(4)[None], len(g), axis=0)
    right[:, :3, :3] = rot
    right[:, :3, 3] = c
    right[:, 0, 3] -= 0.5 * g
    return mirrored_wrists(right, float(c[0]))


@dataclass(frozen=True)
class PairCommand:
    """The commands of both robot hands for one frame.

    Attributes:
        commands: (left, right) `RobotCommand`s, each with its root as ``base_pose``;
            a hand the pair guard moved back carries the ``backoff`` flag.
        between: [m] deepest penetration between the two hands at these commands.
        within: (2,) [m] deepest penetration inside each hand (left, right).
        pair_backoff: (2,) bool: the pair guard moved the hand back this frame.
        time: [s] wall time of the whole pair (both retargeters and the guard).
        index: frame index.
    """

    commands: tuple[RobotCommand, RobotCommand]
    between: float
    within: np.ndarray
    pair_backoff: np.ndarray
    time: float
    index: int

    def __post_init__(self) -> None:
        if len(self.commands) != 2:
            raise RetargetConfigError(f"PairCommand needs 2 commands, got {len(self.commands)}")
        for name, dtype in (("within", float), ("pair_backoff", bool)):
            a = np.array(getattr(self, name), dtype=dtype).reshape(2)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "commands", tuple(self.commands))


class PairRetargeter:
    """Two human hands -> two robot hands in one world (see the module docstring).

    Args:
        configs: the (left, right) retarget configs (`pair_configs`).
        method: retarget method of both (None: each config's default).
        workspace: the map from the left camera to the robot world (None: the default);
            with no scale, the mean of the two configs' hand scales.
        forearm_clearance: turn a robot whose forearm reaches below its fingers, as for one
            hand (`wrist_mapper`: Shadow's tilt, mirrored for the left hand; 0 for Allegro
            and LEAP).
    """

    def __init__(
        self,
        configs: Sequence[RetargetConfig],
        method: Method | None = None,
        workspace: WorkspaceMap | None = None,
        forearm_clearance: bool = True,
    ) -> None:
        if len(configs) != 2:
            raise RetargetConfigError(
                f"a robot pair needs 2 configs (left, right), got {len(configs)}"
            )
        for cfg, side in zip(configs, HAND_SIDES, strict=True):
            if cfg.robot.side != side:
                raise RetargetConfigError(
                    f"hand {HAND_SIDES.index(side)} of the pair must be a {side} robot; got "
                    f"{cfg.name!r} ({cfg.robot.side}): two hands of the same side"
                )
        self.configs = tuple(configs)
        self.retargeters: tuple[Retargeter, Retargeter] = (
            build_retargeter(configs[0], method),
            build_retargeter(configs[1], method),
        )
        ws = workspace if workspace is not None else WorkspaceMap()
        if ws.scale is None:
            ws = ws.with_scale(float(np.mean([c.scaling.scale for c in configs])))
        self.workspace = ws
        self.mappers: tuple[WristMapper, WristMapper] = (
            wrist_mapper(ws, configs[0], self.retargeters[0].robot, forearm_clearance),
            wrist_mapper(ws, configs[1], self.retargeters[1].robot, forearm_clearance),
        )
        settings = min((c.safety for c in configs), key=lambda s: s.penetration_tolerance)
        self.guard = PairGuard([r.robot for r in self.retargeters], settings)
        self.reset()

    @property
    def robots(self) -> tuple[Any, Any]:
        """The (left, right) `RobotHand`s."""
        return self.retargeters[0].robot, self.retargeters[1].robot

    def reset(self, wrists: ArrayLike | None = None) -> None:
        """Forget both hands' history; the roots start where ``wrists`` (2, 4, 4)
        hand_to_left map (None: the default side-by-side start, `facing_wrists` 0.3 m).

        Raises:
            RetargetConfigError: the two neutral hands at that start penetrate, within a
                hand or between them, deeper than the tolerance, or come nearer each other
                than the pair guard's clearance less the tolerance (the start is the first
                safe command the guard falls back to: it must pass the guard's own check).
        """
        for r in self.retargeters:
            r.reset()
        self._first = 0  # the hand retargeted first: the one with a restart due
        w = facing_wrists([0.3])[0] if wrists is None else np.asarray(wrists, dtype=float)
        from handbridge.retarget.teleop_safety import pose7

        self._roots = np.stack([pose7(m.target(w[h])) for h, m in enumerate(self.mappers)])
        self._q = [r.neutral.copy() for r in self.retargeters]
        excess = self.guard.deepest(self._q, self._roots)  # what `secure` keeps
        tol = self.guard.settings.penetration_tolerance
        if excess > tol:
            pen = self.guard.penetration(self._q, self._roots)
            gap = max(self.guard.clearance - tol, 0.0)
            raise RetargetConfigError(
                f"the two robot hands at their start pose are {excess * 1e3:.2f} mm inside "
                f"what the pair guard allows (> {tol * 1e3:.2f} mm: penetration within "
                f"{pen.within.max() * 1e3:.2f} mm, between {pen.between * 1e3:.2f} mm, and "
                f"the hands must keep {gap * 1e3:.2f} mm apart, safety.pair_clearance "
                f"{self.guard.clearance * 1e3:.2f} mm less the tolerance): place the hands "
                "farther apart"
            )
        self._frame = 0

    @property
    def roots(self) -> np.ndarray:
        """(2, 7) the last safe root poses."""
        return self._roots.copy()

    def retarget(
        self,
        keypoints: Sequence[ArrayLike | None],
        wrists: Sequence[ArrayLike | None],
        t: float | None = None,
        index: int | None = None,
    ) -> PairCommand:
        """Retarget one frame of two hands.

        Args:
            keypoints: per hand (left, right): (21, 3) [m] keypoints in that hand's frame,
                or None / NaN: the hand is missing, it holds its last command.
            wrists: per hand (4, 4) hand_to_left, or None / NaN: its root holds.
            t: [s] timestamp (each retargeter's filter).
            index: frame index.
        """
        start = time.perf_counter()
        idx = self._frame if index is None else int(index)
        self._frame += 1
        raw = self.solve(keypoints, t, idx)
        roots = self._roots.copy()
        from handbridge.retarget.teleop_safety import pose7

        for h in range(2):
            w = wrists[h]
            if not raw[h].held and w is not None and np.all(np.isfinite(np.asarray(w, float))):
                roots[h] = pose7(self.mappers[h].target(w))
        return self.secure(raw, [c.q for c in raw], roots, start)

    def solve(
        self, keypoints: Sequence[ArrayLike | None], t: float | None, index: int
    ) -> tuple[RobotCommand, RobotCommand]:
        """Each hand retargeted alone (its limits and self-penetration guarded): the
        (left, right) commands, before the pair guard (a hand without keypoints: held).

        The hands share their stall restarts (the slow frames, `FingertipRetargeter`):
        at most one hand restarts per frame; the other's stalled fingers keep their
        constrained-QP result and that hand goes first on the next frame, where it
        restarts if it still stalls."""
        out: list[RobotCommand | None] = [None, None]
        restarted = False
        for h in (self._first, 1 - self._first):
            r = self.retargeters[h]
            if not isinstance(r, FingertipRetargeter):
                out[h] = r.retarget(keypoints[h], t, index)
                continue
            runs, deferred = r.restarts, r.deferred
            r.may_restart = not restarted
            try:
                out[h] = r.retarget(keypoints[h], t, index)
            finally:
                r.may_restart = True
            restarted |= r.restarts > runs
            if r.deferred > deferred:
                self._first = h
        left, right = out
        assert left is not None and right is not None
        return left, right

    def secure(
        self,
        commands: Sequence[RobotCommand],
        q: Sequence[ArrayLike],
        roots: ArrayLike,
        start: float | None = None,
        held: Sequence[bool] | None = None,
    ) -> PairCommand:
        """The pair guard on what is about to be sent: joint targets ``q`` (left, right)
        [rad] and root poses ``roots`` (2, 7) (after the teleoperation safety, in a
        loop), moved back toward the last pair command sent where they penetrate; the
        (left, right) ``commands`` give everything else of each hand's command.

        Args:
            start: `time.perf_counter` [s] when the frame's retargeting began (None: now).
            held: (left, right) whether the teleoperation safety holds the hand (not
                tracking): its command's ``held``, and ``success`` only if not held (None:
                as in ``commands``).
        """
        t0 = time.perf_counter() if start is None else start
        safe = self.guard.enforce(q, roots, self._q, self._roots)
        out = []
        for h in range(2):
            qh = safe.q[h]
            if safe.backoff[h]:
                self.retargeters[h].accept(qh)
            flags = commands[h].flags
            moved = not np.array_equal(qh, np.asarray(q[h], dtype=float))
            if safe.backoff[h] and moved and "backoff" not in flags:
                flags = (*flags, "backoff")
            fields: dict[str, Any] = {}
            if held is not None:
                fields["held"] = bool(held[h])
                fields["success"] = commands[h].success and not held[h]
            out.append(
                dataclasses.replace(
                    commands[h],
                    q=qh,
                    base_pose=safe.roots[h],
                    penetration=float(safe.penetration.within[h]),
                    flags=flags,
                    **fields,
                )
            )
        self._q = [safe.q[0].copy(), safe.q[1].copy()]
        self._roots = safe.roots.copy()
        return PairCommand(
            (out[0], out[1]),
            safe.penetration.between,
            safe.penetration.within,
            safe.backoff,
            time.perf_counter() - t0,
            commands[1].index,
        )

    def retarget_sequence(
        self, keypoints: ArrayLike, wrists: ArrayLike | None = None
    ) -> list[PairCommand]:
        """Retarget (N, 2, 21, 3) [m] frames (hand 0 left; NaN: that hand missing) with
        (N, 2, 4, 4) wrists (None: the default start, held still)."""
        kp = np.asarray(keypoints, dtype=float)
        if kp.ndim != 4 or kp.shape[1:] != (2, 21, 3):
            raise HandModelError(f"keypoints must have shape (N, 2, 21, 3) [m], got {kp.shape}")
        w = facing_wrists(np.full(len(kp), 0.3)) if wrists is None else np.asarray(wrists, float)
        if w.shape != (len(kp), 2, 4, 4):
            raise HandModelError(
                f"wrists must have shape ({len(kp)}, 2, 4, 4) (hand_to_left), got {w.shape}"
            )
        self.reset(w[0])
        return [self.retarget(kp[i], w[i], None, i) for i in range(len(kp))]

    def measure(self, command: PairCommand) -> PairPenetration:
        """What MuJoCo's collision detection measures at a pair command (within and
        between), independent of what the command reports."""
        q = [c.q for c in command.commands]
        roots = np.stack([c.base_pose for c in command.commands])
        return self.guard.penetration(q, roots)


__all__ = [
    "MIRROR",
    "PairCommand",
    "PairRetargeter",
    "check_hands",
    "check_pair_keypoints",
    "facing_wrists",
    "hand_rotation",
    "mirrored_wrists",
    "pair_configs",
]
