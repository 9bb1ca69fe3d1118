"""Pinch preservation: when the human thumb and a fingertip meet, the robot's meet too.

Fingertip retargeting alone does not close a pinch: the scaled targets of thumb and index
sit where the robot's thumb cannot reach (its base sits elsewhere in the palm), so the
best-effort tips stay centimetres apart. Per thumb-finger pair, DexPilot-style, with a
hysteresis: a pair pinches once the human tips come within ``pinch.enter`` and lets go
beyond ``pinch.exit``. The fingers are solved independently (`FingerSearch`), so the pair
term is a change of the two targets, in the robot's pinch frame: after the frame's
ordinary solve, each pinching pair's targets are put on the line through the two tips
the robot reached (for a pair that pinched the frame before, the tips it ended with
then: a finger that cannot reach the midpoint draws it its way over the frames), about
their midpoint, apart by the robot's pad contact distance (the two pad radii, half-widths
of the distal geometry, at first), a `CLEARANCE`, and ``scale`` times the human gap
beyond ``pinch.human_contact``; the frame is solved once more from there. The gap MuJoCo
then measures between the two distal links (geom distance) corrects the separation aimed
at in the next frame (fingertip sites sit at the pad centre in one model, at the very tip
in another). The collision guard keeps the pads from penetrating; `finger_gaps` measures
what was reached. An open hand (no pair within ``enter``) is solved as before. Units: m.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from handbridge.errors import RobotModelError
from handbridge.hand.joints import FINGERS, TIP_INDICES
from handbridge.retarget.config import RetargetConfig
from handbridge.retarget.derive import tip_geometry
from handbridge.retarget.fingertip import FingertipRetargeter
from handbridge.retarget.robot import RobotHand

GAP_CAP = 0.1
"""[m] geom distances are measured up to this."""

SEP_MAX = 0.2
"""[m] the largest site separation a pinch aims at."""

CLEARANCE = 0.002
"""[m] the least gap a pinch aims the pads at (at least ``collision.min_distance``)."""


def distal_bodies(robot: RobotHand, site: str) -> list[int]:
    """Body ids of the distal link of the finger ``site`` is on: the site's body and its
    jointless ancestors up to the last jointed body (Allegro: ``ff_tip`` and
    ``ff_distal``)."""
    m = robot.model
    b = int(m.site_bodyid[robot.site_id(site)])
    out = [b]
    while m.body_jntnum[b] == 0 and int(m.body_parentid[b]) > 0:
        b = int(m.body_parentid[b])
        out.append(b)
    return out


def _collision_geoms(m: mujoco.MjModel, bodies: Sequence[int]) -> list[int]:
    return [
        g
        for g in range(m.ngeom)
        if int(m.geom_bodyid[g]) in bodies and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]


def tip_radius(robot: RobotHand, site: str, q: np.ndarray | None = None) -> float:
    """[m] the pad radius of fingertip ``site``: the half-width across the finger's last
    link of the furthest-reaching geom of the site's body (`derive.tip_geometry`), at pose
    ``q`` (default: neutral)."""
    m = robot.model
    data = mujoco.MjData(m)
    robot.qpos_from_q(robot.neutral() if q is None else q, data.qpos)
    mujoco.mj_kinematics(m, data)
    body = int(m.site_bodyid[robot.site_id(site)])
    anchors: list[np.ndarray] = []
    b = body
    while b > 0 and len(anchors) < 2:
        if m.body_jntnum[b]:
            last = int(m.body_jntadr[b] + m.body_jntnum[b] - 1)
            anchors.insert(0, data.xanchor[last].copy())
        b = int(m.body_parentid[b])
    if not anchors:
        return 0.0
    try:
        return float(tip_geometry(m, body, data, anchors, robot.source)[1])
    except RobotModelError:  # no geometry on the site's body
        return 0.0


def finger_gaps(
    robot: RobotHand, config: RetargetConfig, qs: np.ndarray, finger: str, cap: float = 0.2
) -> np.ndarray:
    """(N,) [m] MuJoCo geom distance between the thumb's and ``finger``'s distal links at
    each pose of ``qs`` (N, n) (negative: penetration)."""
    m = robot.model
    data = mujoco.MjData(m)
    sites: dict[str, str] = dict(zip(config.fingers, config.tip_sites, strict=True))
    ga = _collision_geoms(m, distal_bodies(robot, sites["thumb"]))
    gb = _collision_geoms(m, distal_bodies(robot, sites[finger]))
    fromto = np.zeros(6)
    out = np.empty(len(qs))
    for i, q in enumerate(np.asarray(qs, dtype=float)):
        robot.qpos_from_q(q, data.qpos)
        mujoco.mj_kinematics(m, data)
        out[i] = min(mujoco.mj_geomDistance(m, data, a, b, cap, fromto) for a in ga for b in gb)
    return out


class PinchFingertipRetargeter(FingertipRetargeter):
    """Fingertip retargeting that keeps pinches (see the module docstring).

    Attributes:
        active: (P,) bool the thumb-finger pairs pinching at the last frame, in
            `pair_fingers` order.
        pair_fingers: The non-thumb fingers paired with the thumb.
    """

    def __init__(self, config: RetargetConfig, robot: RobotHand | None = None) -> None:
        super().__init__(config, robot)
        fingers = config.fingers
        self._thumb = fingers.index("thumb") if "thumb" in fingers else -1
        others = [i for i, f in enumerate(fingers) if f != "thumb"]
        self.pair_fingers: tuple[str, ...] = tuple(fingers[i] for i in others)
        self._pair_idx = np.array(others, dtype=int)
        self._human_tips = np.array([TIP_INDICES[FINGERS.index(f)] for f in fingers], int)
        radii = [tip_radius(self.robot, s, self.neutral) for s in config.tip_sites]
        self._radius = np.array(radii)
        # The pads are aimed this far apart (the guard's own clearance: the QP keeps it).
        self._clearance = max(config.collision.min_distance, CLEARANCE)
        # Per pair: the site separation aimed at, corrected each frame by the gap MuJoCo
        # measures between the distal links (site conventions differ between models).
        self._sep = np.full(len(others), np.nan)
        m = self.ik_robot.model
        sites = config.tip_sites
        self._distal_geoms = [_collision_geoms(m, distal_bodies(self.ik_robot, s)) for s in sites]
        self.active = np.zeros(len(others), dtype=bool)
        self._pinched: np.ndarray | None = None  # (k, 3) [m] tips after the last pinch solve

    def _reset_solver(self) -> None:
        super()._reset_solver()
        if hasattr(self, "active"):
            self.active[:] = False
            self._pinched = None
            self._sep[:] = np.nan

    def _gap(self, a: int, b: int) -> float:
        """[m] MuJoCo geom distance between fingers ``a`` and ``b``'s distal links at the
        IK model's current pose."""
        m, d = self.ik_robot.model, self.configuration.data
        fromto = np.zeros(6)
        return min(
            (
                mujoco.mj_geomDistance(m, d, g1, g2, GAP_CAP, fromto)
                for g1 in self._distal_geoms[a]
                for g2 in self._distal_geoms[b]
            ),
            default=GAP_CAP,
        )

    def human_distances(self, keypoints: np.ndarray) -> np.ndarray:
        """(P,) [m] human thumb-to-finger tip distances of one (21, 3) frame."""
        kp = np.asarray(keypoints, dtype=float)
        thumb = kp[TIP_INDICES[0]]
        return np.asarray(np.linalg.norm(kp[self._human_tips[self._pair_idx]] - thumb, axis=1))

    def _solve(
        self, targets: np.ndarray, keypoints: np.ndarray
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        q, flags = super()._solve(targets, keypoints)
        settings = self.config.pinch
        if not settings.enabled or self._thumb < 0 or not len(self._pair_idx):
            return q, flags
        dh = self.human_distances(keypoints)
        was = self.active.copy()
        self.active = np.where(self.active, dh <= settings.exit, dh < settings.enter)
        if not self.active.any():
            self._pinched = None
            self._sep[:] = np.nan
            return q, flags
        # The tips reached, in the palm frame (the IK model sits at the solution).
        world = self.configuration.data.site_xpos[self._ik_sites]
        reached = (world - self._palm_pos) @ self._palm_rot
        adjusted = targets.copy()
        t = self._thumb
        thumb_targets = []
        for k in np.flatnonzero(self.active):
            f = int(self._pair_idx[k])
            # A pair that pinched last frame meets about where its tips ended up then: a
            # finger that cannot reach the midpoint pulls it its way, frame by frame.
            held = self._pinched if was[k] and self._pinched is not None else reached
            mid = 0.5 * (held[t] + held[f])
            u = reached[f] - reached[t]
            if np.linalg.norm(u) < 1e-6:
                u = targets[f] - targets[t]
            u = u / max(float(np.linalg.norm(u)), 1e-9)
            excess = max(0.0, float(dh[k]) - settings.human_contact)
            wanted = self._clearance + self.config.scaling.scale * excess
            if not was[k] or not np.isfinite(self._sep[k]):
                self._sep[k] = self._radius[t] + self._radius[f] + wanted
            sep = float(self._sep[k])
            adjusted[f] = mid + 0.5 * sep * u
            thumb_targets.append(mid - 0.5 * sep * u)
        adjusted[t] = np.mean(thumb_targets, axis=0)
        q2, flags2 = super()._solve(adjusted, keypoints)
        world = self.configuration.data.site_xpos[self._ik_sites]
        self._pinched = (world - self._palm_pos) @ self._palm_rot
        for k in np.flatnonzero(self.active):  # the gap reached corrects the next frame's aim
            f = int(self._pair_idx[k])
            excess = max(0.0, float(dh[k]) - settings.human_contact)
            wanted = self._clearance + self.config.scaling.scale * excess
            gap = self._gap(t, f)
            self._sep[k] = float(np.clip(self._sep[k] - (gap - wanted), 0.0, SEP_MAX))
        return q2, tuple(dict.fromkeys((*flags, *flags2)))


def pinch_report(
    robot: RobotHand,
    config: RetargetConfig,
    keypoints: np.ndarray,
    qs: np.ndarray,
    enter: float | None = None,
) -> dict[str, dict[str, float]]:
    """Per thumb-finger pair, over the frames where the human tips are within ``enter``
    (default ``pinch.enter``): frames, median human tip distance, median robot tip-site
    distance and median distal-link gap (MuJoCo geom distance) [mm]."""
    limit = config.pinch.enter if enter is None else enter
    kp = np.asarray(keypoints, dtype=float)
    sites = dict(zip(config.fingers, config.tip_sites, strict=True))
    out: dict[str, dict[str, float]] = {}
    if "thumb" not in sites:
        return out
    for finger in config.fingers:
        if finger == "thumb":
            continue
        tip = TIP_INDICES[FINGERS.index(finger)]
        dh = np.linalg.norm(kp[:, 4] - kp[:, tip], axis=1)
        sel = np.flatnonzero(np.isfinite(dh) & (dh < limit))
        entry: dict[str, float] = {"frames": float(len(sel))}
        if len(sel):
            q = np.asarray(qs)[sel]
            pos = [robot.site_positions(qq, [sites["thumb"], sites[finger]]) for qq in q]
            entry["human_mm"] = float(np.median(dh[sel])) * 1000
            entry["robot_tips_mm"] = float(np.median([np.linalg.norm(a - b) for a, b in pos]))
            entry["robot_tips_mm"] *= 1000
            entry["robot_gap_mm"] = float(np.median(finger_gaps(robot, config, q, finger))) * 1000
        out[f"thumb-{finger}"] = entry
    return out


__all__ = [
    "PinchFingertipRetargeter",
    "distal_bodies",
    "finger_gaps",
    "pinch_report",
    "tip_radius",
]
