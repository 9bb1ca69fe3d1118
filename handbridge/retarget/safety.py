"""Hard guarantees on every retargeting output: joint limits and no deep penetration.

`SafetyGuard.enforce` clips a command into the joint limits, then asks MuJoCo's own
collision detection (``mj_kinematics`` + ``mj_collision``: every geom pair the model lets
collide, by contype/conaffinity, parent/child filtering and excludes) for the deepest
penetration. Deeper than the tolerance (1 mm by default), the command is moved back along
the segment toward the last safe command, by bisection, to the furthest point that is
within tolerance; the last safe command is itself within tolerance, so the result always
is. Units: rad, m.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError
from handbridge.retarget.config import SafetySettings
from handbridge.retarget.robot import RobotHand

DISTANCE_RANGE = 0.005
"""[m] guarded-pair distances are measured up to this; farther pairs report it (capped)."""

BOX_TEST_MIN_PAIRS = 24
"""Fewer candidate pairs than this skip the bounding-box pre-test (`boxes_within`)."""

CLIP_REPORT = 1e-9
"""[rad] clipping by less than this (solver round-off) is done but not flagged."""


class SafetyResult(NamedTuple):
    """What `SafetyGuard.enforce` did.

    Attributes:
        q: (n,) [rad] the safe command, inside the limits.
        clipped: The input left the joint limits and was clipped.
        backoff: The clipped input penetrated too deep and was moved back.
        penetration: [m] deepest penetration at ``q`` (0 when none).
        alpha: Fraction of the way from the last safe command to the input that was kept.
    """

    q: np.ndarray
    clipped: bool
    backoff: bool
    penetration: float
    alpha: float


class SafetyGuard:
    """Checks and repairs commands of one robot; keeps its own `mujoco.MjData`.

    Args:
        robot: The robot hand (full model, every joint).
        settings: Tolerance and bisection steps.
        guarded_pairs: (P, 2) geom ids whose distance `min_distance` reports.

    Raises:
        RetargetConfigError: The neutral pose itself penetrates deeper than the tolerance
            (there would be no safe command to fall back to).
    """

    def __init__(
        self,
        robot: RobotHand,
        settings: SafetySettings,
        guarded_pairs: np.ndarray | None = None,
    ) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = mujoco.MjData(self.model)
        self.settings = settings
        self.lower = robot.limits[:, 0].copy()
        self.upper = robot.limits[:, 1].copy()
        pairs = np.zeros((0, 2), int) if guarded_pairs is None else np.asarray(guarded_pairs, int)
        self.guarded_pairs = pairs.reshape(-1, 2)
        rb = self.model.geom_rbound
        self._pair_rsum = rb[self.guarded_pairs[:, 0]] + rb[self.guarded_pairs[:, 1]]
        self._fromto = np.empty(6)
        self._evaluated: np.ndarray | None = None
        self._chain = self._joint_chains()
        neutral = robot.neutral()
        depth = self.penetration(neutral)
        if depth > settings.penetration_tolerance:
            raise RetargetConfigError(
                f"{robot.source}: the neutral pose already penetrates {depth * 1e3:.2f} mm "
                f"(> {settings.penetration_tolerance * 1e3:.2f} mm); no safe fallback exists"
            )
        self.neutral = neutral

    def _joint_chains(self) -> np.ndarray:
        """(nbody, n) bool: which joints move each body (its ancestors' joints)."""
        m = self.model
        index = {int(j): i for i, j in enumerate(self.robot._joint_ids)}
        chain = np.zeros((m.nbody, self.robot.n_joints), dtype=bool)
        for b in range(1, m.nbody):
            chain[b] = chain[m.body_parentid[b]]
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                chain[b, index[j]] = True
        return chain

    def _kinematics(self, q: np.ndarray) -> None:
        self.robot.qpos_from_q(q, self.data.qpos)
        mujoco.mj_kinematics(self.model, self.data)
        self._evaluated = q.copy()

    def penetration(self, q: ArrayLike) -> float:
        """[m] deepest penetration between any two geoms that may collide at ``q`` (n,)."""
        qa = np.asarray(q, dtype=float)
        self._kinematics(qa)
        mujoco.mj_collision(self.model, self.data)
        n = self.data.ncon
        if n == 0:
            return 0.0
        return float(max(0.0, -np.min(self.data.contact.dist[:n])))

    def within_limits(self, q: ArrayLike) -> bool:
        """Whether ``q`` (n,) is inside the joint limits (no tolerance)."""
        qa = np.asarray(q, dtype=float)
        return bool(np.all(qa >= self.lower) and np.all(qa <= self.upper))

    def enforce(self, q: ArrayLike, q_safe: ArrayLike) -> SafetyResult:
        """Clip ``q`` (n,) [rad] into the limits and back it off toward ``q_safe`` (n,)
        (a command known to be safe) until it penetrates no deeper than the tolerance."""
        qa = np.asarray(q, dtype=float)
        qc = np.clip(qa, self.lower, self.upper)
        clipped = bool(np.any(np.abs(qc - qa) > CLIP_REPORT))
        tol = self.settings.penetration_tolerance
        depth = self.penetration(qc)
        if depth <= tol:
            return SafetyResult(qc, clipped, False, depth, 1.0)
        qs = np.clip(np.asarray(q_safe, dtype=float), self.lower, self.upper)
        # First move back only the joints that carry the penetrating bodies: the other
        # fingers keep their new targets. If that is not enough, move back every joint.
        mask = self._joints_in_contact(tol)
        for m in (mask, np.ones_like(mask)):
            if not m.any():
                continue
            if self.penetration(np.where(m, qs, qc)) > tol:
                continue  # even fully backed off, these joints cannot fix it
            lo, hi = 0.0, 1.0
            for _ in range(self.settings.backoff_steps):
                mid = 0.5 * (lo + hi)
                if self.penetration(np.where(m, qs + mid * (qc - qs), qc)) <= tol:
                    lo = mid
                else:
                    hi = mid
            out = np.where(m, qs + lo * (qc - qs), qc)
            depth = self.penetration(out)
            if depth <= tol:
                return SafetyResult(out, clipped, True, depth, lo)
        out = self.neutral.copy()  # the "safe" command was not safe (new model or data)
        return SafetyResult(out, clipped, True, self.penetration(out), 0.0)

    def _joints_in_contact(self, tol: float) -> np.ndarray:
        """(n,) bool: joints on the kinematic chains of bodies in the current contacts
        deeper than ``tol`` (of the last `penetration` call)."""
        d, m = self.data, self.model
        mask = np.zeros(self.robot.n_joints, dtype=bool)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist < -tol:
                mask |= self._chain[m.geom_bodyid[c.geom1]]
                mask |= self._chain[m.geom_bodyid[c.geom2]]
        return mask

    def site_positions(self, q: ArrayLike, site_ids: np.ndarray, body_id: int) -> np.ndarray:
        """(k, 3) [m] sites at ``q`` in the frame of body ``body_id`` (reuses the last
        kinematics when ``q`` is the pose evaluated last)."""
        qa = np.asarray(q, dtype=float)
        if self._evaluated is None or not np.array_equal(self._evaluated, qa):
            self._kinematics(qa)
        d = self.data
        rot = d.xmat[body_id].reshape(3, 3)
        return (d.site_xpos[site_ids] - d.xpos[body_id]) @ rot

    def min_distance(self, q: ArrayLike) -> float:
        """[m] smallest distance between the guarded pairs at ``q`` (negative: penetration),
        capped at `DISTANCE_RANGE`; pairs whose bounding spheres are farther are skipped."""
        if len(self.guarded_pairs) == 0:
            return DISTANCE_RANGE
        qa = np.asarray(q, dtype=float)
        if self._evaluated is None or not np.array_equal(self._evaluated, qa):
            self._kinematics(qa)
        xpos = self.data.geom_xpos
        g1, g2 = self.guarded_pairs[:, 0], self.guarded_pairs[:, 1]
        gap = np.linalg.norm(xpos[g1] - xpos[g2], axis=1) - self._pair_rsum
        near = np.flatnonzero(gap < DISTANCE_RANGE)
        near = near[boxes_within(self.model, self.data, g1[near], g2[near], DISTANCE_RANGE)]
        best = DISTANCE_RANGE
        for i in near:
            d = mujoco.mj_geomDistance(
                self.model, self.data, int(g1[i]), int(g2[i]), DISTANCE_RANGE, self._fromto
            )
            best = min(best, float(d))
        return best


def boxes_within(
    model: mujoco.MjModel, data: mujoco.MjData, g1: np.ndarray, g2: np.ndarray, margin: float
) -> np.ndarray:
    """(P,) bool: whether the world-aligned bounding boxes of geoms ``g1[i]`` and ``g2[i]``
    (from each geom's local AABB) are within ``margin`` [m] of each other on every axis, a
    conservative test: pairs it rejects are farther apart than ``margin``."""
    if len(g1) < BOX_TEST_MIN_PAIRS:  # the test costs more than the queries it saves
        return np.ones(len(g1), dtype=bool)
    # World-aligned boxes of every geom once (few geoms, many pairs), then gather.
    rot = data.geom_xmat.reshape(-1, 3, 3)
    aabb = model.geom_aabb
    center = data.geom_xpos + np.einsum("nij,nj->ni", rot, aabb[:, :3])
    half = np.einsum("nij,nj->ni", np.abs(rot), aabb[:, 3:])
    gap = np.abs(center[g1] - center[g2]) - half[g1] - half[g2]
    return np.asarray(np.all(gap <= margin, axis=1))


def guarded_geom_pairs(
    robot: RobotHand, body_pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]
) -> np.ndarray:
    """(P, 2) unique geom id pairs between the collision geoms of each pair of body groups,
    keeping only pairs MuJoCo may let collide (`RobotHand.collision_pairs`)."""
    m = robot.model
    allowed = {tuple(p) for p in robot.collision_pairs().tolist()}
    colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    by_body: dict[int, list[int]] = {}
    for g in np.flatnonzero(colliding):
        by_body.setdefault(int(m.geom_bodyid[g]), []).append(int(g))
    out: set[tuple[int, int]] = set()
    for group_a, group_b in body_pairs:
        ga = [g for b in group_a for g in by_body.get(robot.body_id(b), [])]
        gb = [g for b in group_b for g in by_body.get(robot.body_id(b), [])]
        for a in ga:
            for b in gb:
                key = (min(a, b), max(a, b))
                if key in allowed:
                    out.add(key)
    return np.array(sorted(out), dtype=int).reshape(-1, 2)


__all__ = [
    "DISTANCE_RANGE",
    "SafetyGuard",
    "SafetyResult",
    "boxes_within",
    "guarded_geom_pairs",
]
