"""The guard of a pair of robot hands: no pose that penetrates, within or between hands.

Each hand's own `handbridge.retarget.safety.SafetyGuard` keeps it inside its joint limits
and free of self-penetration in its own model frame. Two hands in one world can still run
into each other, so `PairGuard` holds one MuJoCo model of both (each robot on a free
joint at its root pose, names prefixed ``left/`` and ``right/``) and asks MuJoCo's own
collision detection (``mj_kinematics`` + ``mj_collision``) for the deepest penetration of
every geom pair the model lets collide: within the left hand, within the right hand, and
between them. Deeper than the tolerance, the pair's command (both hands' joints and root
poses) is moved back toward the last safe pair command by bisection, first only the
joints of the hands in the deep contacts, then their roots too, then everything; the last
safe command is within tolerance, so the result always is.

Between the hands the guard also keeps a clearance (``SafetySettings.pair_clearance``):
a contact between the two hands counts as ``pair_clearance`` deeper than it is, so pair
commands keep their hands at least ``pair_clearance - penetration_tolerance`` apart. The
geom pairs between the hands are explicit contact pairs (`between_hands_pairs`) whose
margin is raised to the clearance so that MuJoCo reports such near contacts; within a
hand the robots' own margins stay, so near contacts inside a hand, which cannot matter,
are not computed. The simulated hands lag their commands (soft base welds, finger
servos); the gap is what keeps them from pressing into each other.

The way from the last safe command to a new one is checked where the roots travel more
than `SWEEP_STEP`: in steps of at most `SWEEP_STEP`, except, on ways of at least
`BROAD_PHASE_STEPS` steps, where a broad phase proves a stretch of the way clear between
the hands: every geom pair between them keeps its
bounding spheres at least the clearance apart on it (`PairGuard.free_fraction`: the
spheres' distance now, against a bound on how far any point of a geom can move along the
way, from the root's travel and turn and each joint's change times its reach). The
steps it skips are not checked within a hand either: as for one hand, a hand's own
geoms are checked at each command, not between commands.

Hands are indexed as the tracker's hand axis: 0 the user's LEFT hand, 1 the right.
Root poses are (7,) position [m] + quaternion (w, x, y, z) of each robot's model frame in
the world. Units: rad, m.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Final, NamedTuple

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError, RobotModelError
from handbridge.hand.joints import HAND_SIDES
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.settings import SafetySettings

PAIR_PREFIXES: Final[tuple[str, str]] = (f"{HAND_SIDES[0]}/", f"{HAND_SIDES[1]}/")
"""Name prefix of each hand's robot inside a pair model (the guard's and the pair
simulation's, `handbridge.sim.pair`), in the order of the hand axis (hand 0 left)."""

DEFAULT_SOLREF: Final[tuple[float, float]] = (0.02, 1.0)
"""MuJoCo's default contact ``solref`` (time constant [s], damping ratio)."""

_ROBOT_OPTIONS = ("cone", "impratio", "integrator", "solver", "jacobian")


class PairPenetration(NamedTuple):
    """Deepest penetrations [m] (0 when none) of a pair pose.

    Attributes:
        within: (2,) inside each hand (hand 0 left).
        between: between the two hands.
    """

    within: np.ndarray
    between: float

    @property
    def deepest(self) -> float:
        """[m] the deepest of all."""
        return float(max(float(np.max(self.within)), self.between))


SWEEP_STEP: Final = 0.01
"""[m] the largest root step between the poses at which `PairGuard.enforce` checks the
way from the last safe pair command to a new one (thinner than a robot finger)."""

BROAD_PHASE_STEPS: Final = 4
"""Ways of at least this many `SWEEP_STEP` steps try the broad phase before the steps
(`PairGuard.free_fraction`); shorter ways are only stepped: the broad phase costs about
as much as three or four checks of a pose (its per-pair bound over every geom pair
between the hands), more than the one to three checks it could spare there."""


class _BroadPhase(NamedTuple):
    """The geom pairs between the hands (`between_hands_pairs`) and the reach of their
    geoms, for `PairGuard.free_fraction` and `PairGuard.way_rates`.

    Attributes:
        geom1, geom2: (npair,) each pair's left and right geom.
        spheres: (npair,) [m] the sum of their bounding spheres' radii.
        geoms: per hand, its geoms in a pair (unique, sorted).
        inverse: per hand, (npair,) the row in ``geoms`` of each pair's geom.
        reach: per hand, [m] bound on each geom centre's distance from the hand's root.
        joint_reach: per hand, (geoms, n_q) [m] bound on each geom centre's distance from
            the axis of each commanded joint that moves it (0 for the others).
    """

    geom1: np.ndarray
    geom2: np.ndarray
    spheres: np.ndarray
    geoms: list[np.ndarray]
    inverse: list[np.ndarray]
    reach: list[np.ndarray]
    joint_reach: list[np.ndarray]


_NO_CONTACTS: Final = (np.zeros(0), np.zeros((0, 2), dtype=int), np.zeros((0, 2), dtype=int))
"""(dist, geoms, hands) of a check without contacts."""


class PairSafetyResult(NamedTuple):
    """What `PairGuard.enforce` did.

    Attributes:
        q: the two safe joint commands (n_left,), (n_right,) [rad].
        roots: (2, 7) the safe root poses.
        backoff: (2,) bool: the hand was moved back toward its last safe command.
        penetration: at the safe pose.
        alpha: fraction of the way from the last safe command to the input that was kept.
    """

    q: tuple[np.ndarray, np.ndarray]
    roots: np.ndarray
    backoff: np.ndarray
    penetration: PairPenetration
    alpha: float


def _unit_quat(q: np.ndarray) -> np.ndarray:
    return q / math.sqrt(float(q.dot(q)))  # np.linalg.norm's value, without its overhead


def _colliding(a: mujoco.MjsGeom, b: mujoco.MjsGeom) -> bool:
    return bool((a.contype & b.conaffinity) or (b.contype & a.conaffinity))


GeomOfBody = tuple[mujoco.MjsBody, mujoco.MjsGeom]
"""A geom of a spec and the body it is on."""


def named_colliding_geoms(spec: mujoco.MjSpec, prefix: str) -> list[GeomOfBody]:
    """The geoms (with their bodies) of the bodies of ``spec`` whose names start with
    ``prefix`` that collide with anything (contype or conaffinity); unnamed ones among
    them get names (``prefix`` + ``handbridge_geom<k>``)."""
    out: list[GeomOfBody] = []
    count = 0
    for body in spec.bodies:
        if body.name.startswith(prefix):
            for g in body.geoms:
                if not g.name:
                    g.name = f"{prefix}handbridge_geom{count}"
                    count += 1
                if g.contype or g.conaffinity:
                    out.append((body, g))
    return out


def add_explicit_pairs(
    spec: mujoco.MjSpec,
    candidates: Sequence[tuple[GeomOfBody, GeomOfBody]],
    solref: Sequence[float] = DEFAULT_SOLREF,
    margin: float = 0.0,
) -> int:
    """Make the geom pairs ``candidates`` of ``spec`` explicit contact pairs where
    MuJoCo's contype / conaffinity lets them collide, excluding the dynamic contacts
    between their bodies (so each body pair given must come with all its geom pairs):
    ``solref`` (time constant [s], damping ratio), a margin of at least ``margin`` [m],
    and friction, condim, solimp, margin and gap as MuJoCo combines them for the geoms.
    The geoms need names. Returns the number of pairs added."""
    excluded: set[tuple[str, str]] = set()
    pairs = 0
    for (b1, g1), (b2, g2) in candidates:
        if not _colliding(g1, g2):
            continue
        if (b1.name, b2.name) not in excluded:
            spec.add_exclude(bodyname1=b1.name, bodyname2=b2.name)
            excluded.add((b1.name, b2.name))
        slide, spin, roll = np.maximum(np.asarray(g1.friction), np.asarray(g2.friction))
        spec.add_pair(
            geomname1=g1.name,
            geomname2=g2.name,
            condim=max(int(g1.condim), int(g2.condim)),
            friction=[slide, slide, spin, roll, roll],
            solref=list(solref),
            solimp=0.5 * (np.asarray(g1.solimp) + np.asarray(g2.solimp)),
            margin=max(float(g1.margin), float(g2.margin), float(margin)),
            gap=max(float(g1.gap), float(g2.gap)),
        )
        pairs += 1
    return pairs


def between_hands_pairs(
    spec: mujoco.MjSpec,
    solref: Sequence[float] = DEFAULT_SOLREF,
    margin: float = 0.0,
) -> int:
    """Make the contacts between the two robots (bodies prefixed `PAIR_PREFIXES`) of a
    pair ``spec`` explicit pairs (`add_explicit_pairs`, with ``solref`` and ``margin``),
    excluding the dynamic ones between their bodies. Unnamed robot geoms get names.
    Returns the number of pairs added."""
    left, right = (named_colliding_geoms(spec, p) for p in PAIR_PREFIXES)
    candidates = [(a, b) for a in left for b in right]
    return add_explicit_pairs(spec, candidates, solref, margin)


class RootPath:
    """(2, 7) root poses between ``start`` and ``end`` (2, 7): positions linearly,
    orientations by slerp (the shorter way); the rotations are found once."""

    def __init__(self, start: np.ndarray, end: np.ndarray) -> None:
        self.start = np.array(start, dtype=float)
        self.start[:, 3:] /= np.linalg.norm(self.start[:, 3:], axis=1, keepdims=True)
        self.delta = np.asarray(end, dtype=float)[:, :3] - self.start[:, :3]
        self.velocity = np.empty((2, 3))  # [rad] rotation vectors, in the start frames
        inv, rel = np.empty(4), np.empty(4)
        for h in range(2):
            qa, qb = self.start[h, 3:], _unit_quat(np.asarray(end, dtype=float)[h, 3:])
            if float(np.dot(qa, qb)) < 0:
                qb = -qb
            mujoco.mju_negQuat(inv, qa)
            mujoco.mju_mulQuat(rel, inv, qb)
            mujoco.mju_quat2Vel(self.velocity[h], rel, 1.0)

    def at(self, fraction: float) -> np.ndarray:
        """(2, 7) the poses a ``fraction`` in [0, 1] of the way."""
        out = self.start.copy()
        out[:, :3] += fraction * self.delta
        for h in range(2):
            quat = out[h, 3:].copy()
            mujoco.mju_quatIntegrate(quat, self.velocity[h], fraction)
            out[h, 3:] = quat
        return out


def interpolate_roots(start: np.ndarray, end: np.ndarray, fraction: float) -> np.ndarray:
    """(2, 7) root poses a ``fraction`` in [0, 1] of the way from ``start`` to ``end``
    (2, 7) (`RootPath`)."""
    return RootPath(start, end).at(fraction)


class PairGuard:
    """Checks and repairs the commands of two robot hands in one world.

    Args:
        robots: the left and right `RobotHand` (each retargeter's full model).
        settings: tolerance [m], bisection steps and the clearance between the hands.

    Raises:
        RobotModelError: a robot has an unnamed joint or the pair does not compile.
    """

    def __init__(self, robots: Sequence[RobotHand], settings: SafetySettings) -> None:
        if len(robots) != 2:
            raise RetargetConfigError(
                f"a pair guard needs 2 robots (left, right), got {len(robots)}"
            )
        self.robots = tuple(robots)
        self.settings = settings
        self.clearance = float(settings.pair_clearance)
        """[m] the gap kept between the hands on top of the tolerance."""
        spec = mujoco.MjSpec()
        for robot, prefix in zip(self.robots, PAIR_PREFIXES, strict=True):
            child = robot.spec.copy()
            for opt in _ROBOT_OPTIONS:  # one set for both: no attach-conflict warnings
                setattr(child.option, opt, getattr(self.robots[1].spec.option, opt))
                setattr(spec.option, opt, getattr(self.robots[1].spec.option, opt))
            for key in list(child.keys):  # sized for the robot alone
                child.delete(key)
            base = spec.worldbody.add_body(name=prefix + "root")
            base.add_freejoint(name=prefix + "root_free")
            spec.attach(child, prefix=prefix, frame=base.add_frame())
        # near contacts (dist < margin) between the hands are reported, not within one
        between_hands_pairs(spec, margin=self.clearance)
        try:
            self.model = spec.compile()
        except ValueError as exc:
            names = " + ".join(r.name for r in self.robots)
            raise RobotModelError(f"the robot pair {names} does not compile: {exc}") from None
        m = self.model
        self.data = mujoco.MjData(m)
        self._root_adr = [int(m.jnt_qposadr[m.joint(p + "root_free").id]) for p in PAIR_PREFIXES]
        self._qpos_map = [
            self._map_qpos(r, p) for r, p in zip(self.robots, PAIR_PREFIXES, strict=True)
        ]
        self._root_body = [int(m.body(p + "root").id) for p in PAIR_PREFIXES]
        hand_of_body = np.full(m.nbody, -1, dtype=int)
        for b in range(1, m.nbody):
            name = m.body(b).name
            for h, p in enumerate(PAIR_PREFIXES):
                if name.startswith(p):
                    hand_of_body[b] = h
        self.geom_hand = hand_of_body[m.geom_bodyid]
        """(ngeom,) which hand each geom belongs to (0 left, 1 right)."""
        self.lower = [r.limits[:, 0].copy() for r in self.robots]
        self.upper = [r.limits[:, 1].copy() for r in self.robots]
        # the qpos written per check: each robot's qpos0, its commanded joints, the roots
        self._qpos = m.qpos0.copy()
        for h, robot in enumerate(self.robots):
            self._qpos[self._qpos_map[h]] = robot.model.qpos0
        self._q_adr = [self._qpos_map[h][r.qpos_adr] for h, r in enumerate(self.robots)]
        self._contacts: tuple[np.ndarray, np.ndarray, np.ndarray] = _NO_CONTACTS
        self._broad = self._broad_phase()

    def _map_qpos(self, robot: RobotHand, prefix: str) -> np.ndarray:
        """(nq_robot,) the pair model's qpos address of each of the robot's qpos entries."""
        rm, m = robot.model, self.model
        out = np.empty(rm.nq, dtype=int)
        sizes = {
            int(mujoco.mjtJoint.mjJNT_FREE): 7,
            int(mujoco.mjtJoint.mjJNT_BALL): 4,
            int(mujoco.mjtJoint.mjJNT_SLIDE): 1,
            int(mujoco.mjtJoint.mjJNT_HINGE): 1,
        }
        for j in range(rm.njnt):
            name = rm.joint(j).name
            if not name:
                raise RobotModelError(f"{robot.source}: joint #{j} has no name; a pair needs names")
            a, n = int(rm.jnt_qposadr[j]), sizes[int(rm.jnt_type[j])]
            b = int(m.jnt_qposadr[m.joint(prefix + name).id])
            out[a : a + n] = np.arange(b, b + n)
        return out

    def _broad_phase(self) -> _BroadPhase | None:
        """The geom pairs between the hands and, per hand, the reach of each of their
        geoms (see `free_fraction`); None where a robot has a joint other than a hinge
        (no bound here: the way is checked in `SWEEP_STEP` steps only)."""
        m = self.model
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        robot_joints = [j for j in range(m.njnt) if m.jnt_bodyid[j] not in self._root_body]
        if any(int(m.jnt_type[j]) != hinge for j in robot_joints) or m.npair == 0:
            return None
        first, second = m.pair_geom1.astype(int), m.pair_geom2.astype(int)
        hand1, hand2 = self.geom_hand[first], self.geom_hand[second]
        if not np.all(np.sort(np.stack([hand1, hand2]), axis=0) == [[0], [1]]):
            return None  # only the pairs of `between_hands_pairs` (one geom per hand)
        geom1 = np.where(hand1 == 0, first, second)  # the left hand's geom of each pair
        geom2 = np.where(hand1 == 0, second, first)
        body_joints: dict[int, list[int]] = {}
        for j in robot_joints:
            body_joints.setdefault(int(m.jnt_bodyid[j]), []).append(j)
        anchor = np.linalg.norm(m.jnt_pos, axis=1)  # (njnt,) [m]

        def link(b: int) -> float:
            """[m] bound on |origin(b) - origin(parent)| in any pose (its joints' anchors
            off its origin move it by at most twice their offset)."""
            return float(np.linalg.norm(m.body_pos[b])) + 2.0 * sum(
                float(anchor[j]) for j in body_joints.get(b, [])
            )

        geoms: list[np.ndarray] = []
        inverse: list[np.ndarray] = []
        reach: list[np.ndarray] = []
        joint_reach: list[np.ndarray] = []
        for h, ids in enumerate((geom1, geom2)):
            unique, inv = np.unique(ids, return_inverse=True)
            column = {int(m.jnt_qposadr[j]): k for k, j in enumerate(robot_joints)}
            q_joint = [robot_joints[column[int(a)]] for a in self._q_adr[h]]  # q -> joint
            r = np.zeros(len(unique))
            a = np.zeros((len(unique), len(q_joint)))
            for row, g in enumerate(unique):
                chain = []  # the geom's body, its parent, ... up to the hand's root
                b = int(m.geom_bodyid[g])
                while b != self._root_body[h]:
                    chain.append(b)
                    b = int(m.body_parentid[b])
                below = float(np.linalg.norm(m.geom_pos[g]))  # from the origin of chain[i]
                for b in chain:
                    on_b = body_joints.get(b, [])
                    shift = 2.0 * sum(float(anchor[j]) for j in on_b)
                    for k, j in enumerate(q_joint):
                        if j in on_b:
                            a[row, k] = below + shift + float(anchor[j])
                    below += link(b)
                r[row] = below
            geoms.append(unique)
            inverse.append(inv)
            reach.append(r)
            joint_reach.append(a)
        spheres = m.geom_rbound[geom1] + m.geom_rbound[geom2]
        return _BroadPhase(geom1, geom2, spheres, geoms, inverse, reach, joint_reach)

    def _kinematics(self, q: Sequence[np.ndarray], roots: np.ndarray) -> None:
        buf = self._qpos
        for h in range(2):
            buf[self._q_adr[h]] = q[h]
            a = self._root_adr[h]
            buf[a : a + 3] = roots[h, :3]
            buf[a + 3 : a + 7] = _unit_quat(roots[h, 3:])
        self.data.qpos[:] = buf
        mujoco.mj_kinematics(self.model, self.data)

    def _collide(self) -> None:
        """`mj_collision` at the last kinematics; its contacts' distances [m], geoms
        (n, 2) and hands (n, 2) kept for the checks below."""
        d = self.data
        mujoco.mj_collision(self.model, d)
        if d.ncon == 0:
            self._contacts = _NO_CONTACTS
            return
        contact = d.contact
        geom = contact.geom
        self._contacts = (contact.dist, geom, self.geom_hand[geom])

    def penetration(self, q: Sequence[ArrayLike], roots: ArrayLike) -> PairPenetration:
        """The deepest penetrations within and between the hands at joint commands ``q``
        (left (n_l,), right (n_r,)) [rad] and root poses ``roots`` (2, 7)."""
        qa = [np.asarray(v, dtype=float) for v in q]
        self._kinematics(qa, np.asarray(roots, dtype=float))
        self._collide()
        return self._depths()

    def deepest(self, q: Sequence[ArrayLike], roots: ArrayLike) -> float:
        """[m] the deepest penetration of any kind at ``q``, ``roots``, a contact between
        the hands counted `clearance` deeper (the model holds the two hands only: every
        contact is within or between them); the guard keeps it within the tolerance."""
        self._kinematics([np.asarray(v, dtype=float) for v in q], np.asarray(roots, float))
        self._collide()
        return self._excess()

    def _needed(self) -> np.ndarray:
        """(ncon,) [m] the gap each contact of the last check must keep: `clearance`
        between the hands, 0 within one."""
        hands = self._contacts[2]
        return np.where(hands[:, 0] != hands[:, 1], self.clearance, 0.0)

    def _excess(self) -> float:
        """[m] how far the last check's deepest contact is inside its needed gap (0: none)."""
        dist = self._contacts[0]
        if len(dist) == 0:
            return 0.0
        return float(max(0.0, float(np.max(self._needed() - dist))))

    def _depths(self) -> PairPenetration:
        dist, _, hands = self._contacts
        within = np.zeros(2)
        if len(dist) == 0:
            return PairPenetration(within, 0.0)
        depth = np.maximum(-dist, 0.0)
        same = hands[:, 0] == hands[:, 1]
        for h in range(2):
            sel = same & (hands[:, 0] == h)
            if sel.any():
                within[h] = float(depth[sel].max())
        between = float(depth[~same].max()) if (~same).any() else 0.0
        return PairPenetration(within, between)

    def _hands_in_deep_contacts(self, tol: float) -> np.ndarray:
        """(2,) bool: hands with a geom in a contact of the last check deeper than ``tol``."""
        dist, _, hands = self._contacts
        out = np.zeros(2, dtype=bool)
        if len(dist) == 0:
            return out
        deep = hands[dist < self._needed() - tol].reshape(-1)
        for h in range(2):
            out[h] = bool(np.any(deep == h))
        return out

    def free_fraction(self, rates: np.ndarray) -> float:
        """How far along a way (a fraction of it) from the pose of the last kinematics no
        geom pair between the hands can come nearer than `clearance`: each pair's bounding
        spheres are apart by their distance now, and close in at most ``rates`` (npair,)
        [m] per whole way (`way_rates`); inf when nothing moves, 0 when a pair's spheres
        are already within the clearance. The spheres around each hand's geoms are tried
        first (a lower bound of every pair's gap, closing in at most the fastest pair's
        rate): when they give the whole way, the pairs are not looked at."""
        broad = self._broad
        assert broad is not None
        fastest = float(rates.max()) if len(rates) else 0.0
        xpos, rbound = self.data.geom_xpos, self.model.geom_rbound
        # the hands' spheres first (every pair's spheres are inside them): enough when far
        centre, radius = [], []
        for ids in broad.geoms:
            x = xpos[ids]
            c = x.mean(axis=0)
            d = x - c
            centre.append(c)
            radius.append(float(np.max(np.sqrt(np.einsum("ij,ij->i", d, d)) + rbound[ids])))
        apart = float(np.linalg.norm(centre[0] - centre[1])) - radius[0] - radius[1]
        apart -= self.clearance
        if apart > 0.0 and (fastest <= 0.0 or apart >= fastest):
            return math.inf if fastest <= 0.0 else apart / fastest
        d = xpos[broad.geom1] - xpos[broad.geom2]
        gap = np.sqrt(np.einsum("ij,ij->i", d, d)) - broad.spheres
        gap -= self.clearance
        if float(gap.min()) <= 0.0:
            return 0.0
        moving = rates > 0
        if not moving.any():
            return math.inf
        return float(np.min(gap[moving] / rates[moving]))

    def way_rates(
        self, qs: Sequence[np.ndarray], qc: Sequence[np.ndarray], path: RootPath
    ) -> np.ndarray | None:
        """(npair,) [m] a bound on how far the two geoms of each pair between the hands
        close in over the whole way from joints ``qs`` to ``qc`` along the roots'
        ``path``: for each geom, its root's travel, the root's turn [rad] times the
        geom's reach from the root, and each joint's change [rad] times the geom's reach
        from that joint's axis. None without a broad phase (a robot with other joints)."""
        broad = self._broad
        if broad is None:
            return None
        travel = np.linalg.norm(path.delta, axis=1)
        turn = np.linalg.norm(path.velocity, axis=1)
        per_pair = np.zeros(len(broad.geom1))
        for h in range(2):
            change = np.abs(np.asarray(qc[h], dtype=float) - np.asarray(qs[h], dtype=float))
            rate = travel[h] + turn[h] * broad.reach[h] + broad.joint_reach[h] @ change
            per_pair += rate[broad.inverse[h]]
        return per_pair

    def within_limits(self, q: Sequence[ArrayLike]) -> bool:
        """Whether both joint commands are inside their limits (no tolerance)."""
        return all(
            bool(np.all(np.asarray(v) >= lo) and np.all(np.asarray(v) <= hi))
            for v, lo, hi in zip(q, self.lower, self.upper, strict=True)
        )

    def _sweep(
        self,
        qs: list[np.ndarray],
        rs: np.ndarray,
        qc: list[np.ndarray],
        rc: np.ndarray,
    ) -> PairSafetyResult | None:
        """A safe end whose way there is not: where a root moves more than `SWEEP_STEP`
        since the last safe command (``qs``, ``rs``), the straight way to the new one
        (``qc``, ``rc``; the way the simulation's bases go) is checked at steps of at
        most `SWEEP_STEP` (k / steps of the way), skipping, on ways of at least
        `BROAD_PHASE_STEPS` steps, the steps the broad phase proves clear between the
        hands (`free_fraction`; not checked within a hand either; the last check, the
        new command's, is where the way is first bounded from); where it penetrates deeper
        than the tolerance (a hand passing through the other to its far side), both hands
        stop at the last safe point before it. None when the way is clear."""
        tol = self.settings.penetration_tolerance
        travel = float(np.max(np.linalg.norm(rc[:, :3] - rs[:, :3], axis=1)))  # [m]
        steps = int(np.ceil(travel / SWEEP_STEP))
        if steps <= 1:
            return None
        path = RootPath(rs, rc)
        rates = self.way_rates(qs, qc, path) if steps >= BROAD_PHASE_STEPS else None
        if rates is not None and self.free_fraction(rates) >= 1.0:
            return None  # from the end back to the start, the hands stay apart

        def pose(a: float) -> tuple[list[np.ndarray], np.ndarray]:
            return [qs[h] + a * (qc[h] - qs[h]) for h in range(2)], path.at(a)

        def skip() -> int:
            """Steps proven clear from the pose of the last kinematics (0: none)."""
            if rates is None:
                return 0
            free = self.free_fraction(rates) * steps
            return steps if free >= steps else math.floor(free)

        if rates is not None:
            self._kinematics(*pose(0.0))
        k, clear = 0, 0.0
        while True:
            k += max(1, skip())
            if k >= steps:
                return None  # the end is the command checked before the way
            a = k / steps
            if self.deepest(*pose(a)) > tol:
                return self._backed_off(pose, clear, a, np.ones(2, dtype=bool))
            clear = a

    def _backed_off(
        self,
        pose: Callable[[float], tuple[list[np.ndarray], np.ndarray]],
        lo_a: float,
        hi_a: float,
        backoff: np.ndarray,
    ) -> PairSafetyResult:
        """The pair command ``pose(a)`` furthest along from a safe ``lo_a`` toward an
        unsafe ``hi_a`` that is within the tolerance (bisection, `backoff_steps`), with
        its full penetration report; ``backoff`` (2,) the hands it moved."""
        tol = self.settings.penetration_tolerance
        for _ in range(self.settings.backoff_steps):
            mid = 0.5 * (lo_a + hi_a)
            if self.deepest(*pose(mid)) <= tol:
                lo_a = mid
            else:
                hi_a = mid
        qq, rr = pose(lo_a)
        pen = self.penetration(qq, rr)  # the full report of the pose sent
        return PairSafetyResult((qq[0], qq[1]), rr, backoff, pen, lo_a)

    def enforce(
        self,
        q: Sequence[ArrayLike],
        roots: ArrayLike,
        q_safe: Sequence[ArrayLike],
        roots_safe: ArrayLike,
    ) -> PairSafetyResult:
        """Clip both commands into their limits and move them back toward the last safe
        pair command (``q_safe``, ``roots_safe``: within the tolerance) until no contact,
        within or between the hands, penetrates deeper than the tolerance.

        Args:
            q: left (n_l,) and right (n_r,) joint commands [rad].
            roots: (2, 7) root poses.
            q_safe, roots_safe: the last safe pair command.
        """
        tol = self.settings.penetration_tolerance
        qc = [np.clip(np.asarray(v, dtype=float), lo, hi) for v, lo, hi in
              zip(q, self.lower, self.upper, strict=True)]  # fmt: skip
        rc = np.array(roots, dtype=float).reshape(2, 7)
        qs = [np.clip(np.asarray(v, dtype=float), lo, hi) for v, lo, hi in
              zip(q_safe, self.lower, self.upper, strict=True)]  # fmt: skip
        rs = np.array(roots_safe, dtype=float).reshape(2, 7)
        pen = self.penetration(qc, rc)
        if self._excess() <= tol:
            swept = self._sweep(qs, rs, qc, rc)
            if swept is not None:
                return swept
            return PairSafetyResult((qc[0], qc[1]), rc, np.zeros(2, dtype=bool), pen, 1.0)
        hands = self._hands_in_deep_contacts(tol)
        path = RootPath(rs, rc)
        # Back off as little as will do: the fingers of the hands in contact, then their
        # roots too, then both hands entirely (alpha 0 is the last safe command).
        stages = [(hands, np.zeros(2, dtype=bool)), (hands, hands), (np.ones(2, bool),) * 2]
        for joints, bases in stages:
            if not joints.any() and not bases.any():
                continue

            def pose(
                a: float, joints: np.ndarray = joints, bases: np.ndarray = bases
            ) -> tuple[list[np.ndarray], np.ndarray]:
                qq = [qs[h] + a * (qc[h] - qs[h]) if joints[h] else qc[h] for h in range(2)]
                rr = np.where(bases[:, None], path.at(a), rc) if bases.any() else rc
                return qq, rr

            if self.deepest(*pose(0.0)) > tol:
                continue  # even fully backed off, these parts cannot fix it
            return self._backed_off(pose, 0.0, 1.0, joints | bases)
        # The "safe" command was not safe (should not happen): the last safe is returned
        # as it is, with what it measures.
        pen = self.penetration(qs, rs)
        return PairSafetyResult((qs[0], qs[1]), rs, np.ones(2, dtype=bool), pen, 0.0)


__all__ = [
    "BROAD_PHASE_STEPS",
    "DEFAULT_SOLREF",
    "PAIR_PREFIXES",
    "SWEEP_STEP",
    "PairGuard",
    "PairPenetration",
    "PairSafetyResult",
    "RootPath",
    "between_hands_pairs",
    "interpolate_roots",
]
