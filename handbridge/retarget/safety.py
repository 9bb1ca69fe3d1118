"""Hard guarantees on every retargeting output: joint limits and no deep penetration.

`SafetyGuard.enforce` clips a command into the joint limits, then asks MuJoCo's own
collision detection (``mj_kinematics`` + ``mj_collision``: every geom pair the model lets
collide, by contype/conaffinity, parent/child filtering and excludes) for the deepest
penetration. Deeper than the tolerance (1 mm by default), the command is moved back along
the segment toward the last safe command, by bisection, to the furthest point that is
within tolerance (the joints of the penetrating bodies first). A "last safe command" that
is not safe itself is first replaced by the safe pose nearest it toward the neutral pose,
so the result always is within tolerance and a grasping hand never snaps open. Units: rad, m.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError
from handbridge.jit import njit
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.settings import SafetySettings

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
        self._pair_filter = PairFilter(self.model, self.guarded_pairs)
        self._fromto = np.empty(6)
        self._g1_list: list[int] = self._pair_filter.g1.tolist()
        self._g2_list: list[int] = self._pair_filter.g2.tolist()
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
        # The broad phase's kernel loads (numba's disk cache, ~20 ms) here, not on the first
        # frame: the kinematics are the neutral's already.
        self.min_distance(neutral)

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
        (the last safe command) until it penetrates no deeper than the tolerance.

        Only the joints that carry the penetrating bodies move back first; the other
        fingers keep their new targets. Should ``q_safe`` itself be deeper than the
        tolerance (a command from elsewhere: another safety stage, a recording, a frozen
        joint), the back-off goes toward the safe pose nearest ``q_safe`` on its way to
        the neutral pose (`safe_anchor`), never to the neutral pose itself: a hand in
        the middle of a grasp does not snap open.
        """
        qa = np.asarray(q, dtype=float)
        qc = np.clip(qa, self.lower, self.upper)
        clipped = bool(np.any(np.abs(qc - qa) > CLIP_REPORT))
        tol = self.settings.penetration_tolerance
        depth = self.penetration(qc)
        if depth <= tol:
            return SafetyResult(qc, clipped, False, depth, 1.0)
        mask = self._joints_in_contact(tol)
        qs = self.safe_anchor(q_safe)
        out, lo = self._back_off(qc, qs, mask)
        return SafetyResult(out, clipped, True, self.penetration(out), lo)

    def safe_anchor(self, q_safe: ArrayLike) -> np.ndarray:
        """(n,) [rad] ``q_safe`` clipped into the limits when it is within the tolerance;
        otherwise the furthest point from the neutral pose toward it that is (the joints
        in its contacts moved first, then every joint), so always a safe pose."""
        qs = np.clip(np.asarray(q_safe, dtype=float), self.lower, self.upper)
        tol = self.settings.penetration_tolerance
        if self.penetration(qs) <= tol:
            return qs
        out, _ = self._back_off(qs, self.neutral, self._joints_in_contact(tol))
        return out

    def _back_off(
        self, q: np.ndarray, q_safe: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """The furthest point from the safe ``q_safe`` (n,) toward ``q`` (n,) within the
        tolerance, moving only the joints of ``mask`` (n,) when that is enough, else every
        joint; with the fraction of the way kept. ``q_safe`` must be safe: moving every
        joint back to it always is."""
        tol = self.settings.penetration_tolerance
        for m in (mask, np.ones_like(mask)):
            if not m.any() or self.penetration(np.where(m, q_safe, q)) > tol:
                continue  # even fully backed off, these joints cannot fix it
            lo, hi = 0.0, 1.0
            for _ in range(self.settings.backoff_steps):
                mid = 0.5 * (lo + hi)
                if self.penetration(np.where(m, q_safe + mid * (q - q_safe), q)) <= tol:
                    lo = mid
                else:
                    hi = mid
            return np.where(m, q_safe + lo * (q - q_safe), q), lo
        return q_safe.copy(), 0.0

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
        capped at `DISTANCE_RANGE`; pairs whose bounding spheres or boxes are farther than the
        nearest pair found are skipped."""
        if len(self.guarded_pairs) == 0:
            return DISTANCE_RANGE
        qa = np.asarray(q, dtype=float)
        if self._evaluated is None or not np.array_equal(self._evaluated, qa):
            self._kinematics(qa)
        near, lower = self._pair_filter.near_bounds(self.data, DISTANCE_RANGE)
        g1, g2 = self._g1_list, self._g2_list
        model, data, fromto = self.model, self.data, self._fromto
        geom_distance = mujoco.mj_geomDistance
        best = DISTANCE_RANGE
        # Nearest first by the box bound: once a bound reaches the best distance found,
        # no later pair can be nearer.
        for i, bound in zip(near.tolist(), lower.tolist(), strict=True):
            if bound >= best:
                break
            d = geom_distance(model, data, g1[i], g2[i], DISTANCE_RANGE, fromto)
            if d < best:
                best = d
        return float(best)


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


@njit
def _box_centres(pos: np.ndarray, rot: np.ndarray, box: np.ndarray) -> np.ndarray:
    """World centres (n, 3) [m] of n oriented boxes: frame origins ``pos`` (n, 3),
    rotations ``rot`` (n, 3, 3), local boxes ``box`` (n, 6) = (centre, half sizes)."""
    n = pos.shape[0]
    out = np.empty((n, 3))
    for g in range(n):
        for r in range(3):
            c = pos[g, r]
            for k in range(3):
                c += rot[g, r, k] * box[g, k]
            out[g, r] = c
    return out


@njit
def _near_pairs(
    xpos: np.ndarray,
    xmat: np.ndarray,
    body_xpos: np.ndarray,
    body_xmat: np.ndarray,
    body_box: np.ndarray,
    aabb: np.ndarray,
    rbound: np.ndarray,
    group_bodies: np.ndarray,
    group_start: np.ndarray,
    g1: np.ndarray,
    g2: np.ndarray,
    index: np.ndarray,
    margin: float,
    out: np.ndarray,
    bound: np.ndarray,
) -> int:
    """Broad phase over geom pairs: writes into ``out`` the indices ``index[i]`` of the
    pairs (``g1[i]``, ``g2[i]``) that may be within ``margin`` [m]; returns how many.

    The pairs come grouped by body pair: group ``k`` is pairs ``group_start[k]`` to
    ``group_start[k + 1]``, between bodies ``group_bodies[k]`` (2,). A group is skipped
    when the bodies' boxes (``body_box`` (B, 6): centre and half-sizes in the body frame,
    holding every geom of the body; posed by ``body_xpos`` (B, 3) [m], ``body_xmat``
    (B, 9); half-size -1 for a body with an unbounded geom: never skipped), or the spheres
    about them, are farther apart than ``margin``; a pair, when the geoms' bounding spheres
    (``rbound``; skipped when either is 0, unbounded) are, or their oriented bounding
    boxes (each geom's local AABB ``aabb`` (G, 6) at pose ``xpos`` (G, 3) [m], ``xmat``
    (G, 9)) are. Every test is conservative: a pair left out is farther apart than
    ``margin``. ``bound[j]`` [m] receives a lower bound on the distance of survivor
    ``out[j]`` (the widest gap between the geoms' boxes along the axes tested, or -inf)."""
    ng = xpos.shape[0]
    rot = xmat.reshape(ng, 3, 3)
    center = _box_centres(xpos, rot, aabb)
    half = aabb[:, 3:]
    nb = body_xpos.shape[0]
    brot = body_xmat.reshape(nb, 3, 3)
    bhalf = body_box[:, 3:]
    bcenter = _box_centres(body_xpos, brot, body_box)
    bradius = np.sqrt(bhalf[:, 0] ** 2 + bhalf[:, 1] ** 2 + bhalf[:, 2] ** 2)
    # Boxes of the geoms (rows < ng) and of the bodies (rows ng + body), one table, so
    # that one inline separating-axis test serves both (a call per test costs more).
    box_c = np.empty((ng + nb, 3))
    box_r = np.empty((ng + nb, 3, 3))
    box_h = np.empty((ng + nb, 3))
    box_c[:ng] = center
    box_r[:ng] = rot
    box_h[:ng] = half
    box_c[ng:] = bcenter
    box_r[ng:] = brot
    box_h[ng:] = bhalf
    # Half extents of every box along the world axes (its world-aligned bounding box):
    # the first three separating axes, tested for every pair, cost two flops each.
    box_e = np.empty((ng + nb, 3))
    for r in range(ng + nb):
        for i in range(3):
            box_e[r, i] = (
                box_h[r, 0] * abs(box_r[r, i, 0])
                + box_h[r, 1] * abs(box_r[r, i, 1])
                + box_h[r, 2] * abs(box_r[r, i, 2])
            )
    n = 0
    for grp in range(group_bodies.shape[0]):
        ba = group_bodies[grp, 0]
        bb = group_bodies[grp, 1]
        bounded = body_box[ba, 3] >= 0 and body_box[bb, 3] >= 0
        # Test -1 is the body pair (skipped when a body is unbounded); then each pair.
        for i in range(group_start[grp] - 1, group_start[grp + 1]):
            if i < group_start[grp]:
                if not bounded:
                    continue
                p, q = ng + ba, ng + bb
                # Spheres about the body boxes first: far bodies need no axis test.
                dx = box_c[p, 0] - box_c[q, 0]
                dy = box_c[p, 1] - box_c[q, 1]
                dz = box_c[p, 2] - box_c[q, 2]
                reach = bradius[ba] + bradius[bb] + margin
                if dx * dx + dy * dy + dz * dz > reach * reach:
                    break  # the bodies are apart: so are all their pairs
            else:
                p, q = g1[i], g2[i]
                if rbound[p] > 0.0 and rbound[q] > 0.0:
                    dx = xpos[p, 0] - xpos[q, 0]
                    dy = xpos[p, 1] - xpos[q, 1]
                    dz = xpos[p, 2] - xpos[q, 2]
                    reach = rbound[p] + rbound[q] + margin
                    if dx * dx + dy * dy + dz * dz > reach * reach:
                        continue
            apart = False
            lower = -np.inf
            for k in range(3):  # the world axes
                gap = abs(box_c[q, k] - box_c[p, k]) - box_e[p, k] - box_e[q, k]
                if gap > margin:
                    apart = True
                    break
                lower = max(lower, gap)
            if not apart:
                for k in range(3, 18):  # the boxes' axes and their cross products
                    if k < 6:
                        x, y, z = box_r[p, 0, k - 3], box_r[p, 1, k - 3], box_r[p, 2, k - 3]
                    elif k < 9:
                        x, y, z = box_r[q, 0, k - 6], box_r[q, 1, k - 6], box_r[q, 2, k - 6]
                    else:
                        u, v = (k - 9) // 3, (k - 9) % 3
                        x = box_r[p, 1, u] * box_r[q, 2, v] - box_r[p, 2, u] * box_r[q, 1, v]
                        y = box_r[p, 2, u] * box_r[q, 0, v] - box_r[p, 0, u] * box_r[q, 2, v]
                        z = box_r[p, 0, u] * box_r[q, 1, v] - box_r[p, 1, u] * box_r[q, 0, v]
                    norm = np.sqrt(x * x + y * y + z * z)
                    if norm < 1e-9:  # parallel edges: no axis
                        continue
                    gap = abs(
                        x * (box_c[q, 0] - box_c[p, 0])
                        + y * (box_c[q, 1] - box_c[p, 1])
                        + z * (box_c[q, 2] - box_c[p, 2])
                    )
                    for e in range(3):
                        gap -= box_h[p, e] * abs(
                            x * box_r[p, 0, e] + y * box_r[p, 1, e] + z * box_r[p, 2, e]
                        )
                        gap -= box_h[q, e] * abs(
                            x * box_r[q, 0, e] + y * box_r[q, 1, e] + z * box_r[q, 2, e]
                        )
                    if gap > margin * norm:
                        apart = True
                        break
                    lower = max(lower, gap / norm)
            if i < group_start[grp]:
                if apart:
                    break  # the bodies are apart: so are all their pairs
            elif not apart:
                out[n] = index[i]
                bound[n] = lower
                n += 1
    return n


class PairFilter:
    """A fixed list of geom pairs and the conservative broad phase `_near_pairs` over it.

    Args:
        model: The model the geom ids belong to.
        pairs: (P, 2) geom ids.
    """

    def __init__(self, model: mujoco.MjModel, pairs: np.ndarray) -> None:
        p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self.model = model
        self.g1 = np.ascontiguousarray(p[:, 0])
        self.g2 = np.ascontiguousarray(p[:, 1])
        bodies = model.geom_bodyid[p].astype(np.int64).reshape(-1, 2)
        order = np.lexsort((bodies[:, 1], bodies[:, 0]))
        self._index = order.astype(np.int64)
        self._g1s = np.ascontiguousarray(self.g1[order])
        self._g2s = np.ascontiguousarray(self.g2[order])
        sb = bodies[order]
        new = np.ones(len(sb), dtype=bool)
        if len(sb):
            new[1:] = np.any(sb[1:] != sb[:-1], axis=1)
        starts = np.flatnonzero(new)
        self._group_bodies = np.ascontiguousarray(sb[starts]).reshape(-1, 2)
        self._group_start = np.append(starts, len(sb)).astype(np.int64)
        # A box about each body, in its frame, that holds every geom's oriented box.
        rb = model.geom_rbound
        nb = model.nbody
        lo = np.full((nb, 3), np.inf)
        hi = np.full((nb, 3), -np.inf)
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        for g in range(model.ngeom):
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            box = model.geom_aabb[g]
            corners = model.geom_pos[g] + (box[:3] + signs * box[3:]) @ rot.reshape(3, 3).T
            b = int(model.geom_bodyid[g])
            lo[b] = np.minimum(lo[b], corners.min(axis=0))
            hi[b] = np.maximum(hi[b], corners.max(axis=0))
        body_box = np.zeros((nb, 6))
        known = np.all(np.isfinite(lo) & np.isfinite(hi), axis=1)  # bodies with geoms
        body_box[known, :3] = 0.5 * (lo[known] + hi[known])
        body_box[known, 3:] = 0.5 * (hi[known] - lo[known])
        unbounded = np.zeros(nb, dtype=bool)
        unbounded[model.geom_bodyid[rb <= 0]] = True
        body_box[unbounded | ~known, 3:] = -1.0  # never skipped by the body test
        self._body_box = body_box
        self._aabb = np.ascontiguousarray(model.geom_aabb, dtype=float)
        self._rbound = np.ascontiguousarray(rb, dtype=float)
        self._out = np.empty(len(p), dtype=np.int64)
        self._bound = np.empty(len(p))

    def __len__(self) -> int:
        return len(self.g1)

    def near(self, data: mujoco.MjData, margin: float) -> np.ndarray:
        """(S,) indices of the pairs that may be within ``margin`` [m] at ``data``'s pose
        (after ``mj_kinematics``), ascending; every pair closer than that is among them."""
        return np.sort(self._out[: self._broad_phase(data, margin)])

    def near_bounds(self, data: mujoco.MjData, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """The pairs of `near` nearest first by a lower bound on their distance: (S,)
        indices and (S,) [m] those bounds (from the boxes; -inf where none)."""
        n = self._broad_phase(data, margin)
        order = np.argsort(self._bound[:n], kind="stable")
        return self._out[:n][order], self._bound[:n][order]

    def _broad_phase(self, data: mujoco.MjData, margin: float) -> int:
        n = _near_pairs(
            data.geom_xpos,
            data.geom_xmat,
            data.xpos,
            data.xmat,
            self._body_box,
            self._aabb,
            self._rbound,
            self._group_bodies,
            self._group_start,
            self._g1s,
            self._g2s,
            self._index,
            float(margin),
            self._out,
            self._bound,
        )
        return int(n)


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
    "PairFilter",
    "SafetyGuard",
    "SafetyResult",
    "boxes_within",
    "guarded_geom_pairs",
]
