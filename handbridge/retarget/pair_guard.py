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
commands keep their hands at least ``pair_clearance - penetration_tolerance`` apart (the
model's geom margins are raised to it so that MuJoCo reports such near contacts). The
simulated hands lag their commands (soft base welds, finger servos); the gap is what keeps
them from pressing into each other. Within a hand nothing changes.

Hands are indexed as the tracker's hand axis: 0 the user's LEFT hand, 1 the right.
Root poses are (7,) position [m] + quaternion (w, x, y, z) of each robot's model frame in
the world. Units: rad, m.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Final, NamedTuple

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError, RobotModelError
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.settings import SafetySettings

"""The side of each hand index (hand 0 is the user's left hand)."""

PAIR_PREFIXES: tuple[str, str] = ("left/", "right/")
"""Name prefix of each hand's robot inside a pair model."""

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
    return q / np.linalg.norm(q)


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
        settings: tolerance [m] and bisection steps.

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
        try:
            self.model = spec.compile()
        except ValueError as exc:
            names = " + ".join(r.name for r in self.robots)
            raise RobotModelError(f"the robot pair {names} does not compile: {exc}") from None
        m = self.model
        self.clearance = float(settings.pair_clearance)
        """[m] the gap kept between the hands on top of the tolerance."""
        if self.clearance > 0:  # near contacts (dist < margin) are reported too
            m.geom_margin[:] = np.maximum(m.geom_margin, self.clearance)
        self.data = mujoco.MjData(m)
        self._root_adr = [int(m.jnt_qposadr[m.joint(p + "root_free").id]) for p in PAIR_PREFIXES]
        self._qpos_map = [
            self._map_qpos(r, p) for r, p in zip(self.robots, PAIR_PREFIXES, strict=True)
        ]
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

    def _kinematics(self, q: Sequence[np.ndarray], roots: np.ndarray) -> None:
        d = self.data
        for h in range(2):
            robot = self.robots[h]
            d.qpos[self._qpos_map[h]] = robot.qpos_from_q(q[h])
            a = self._root_adr[h]
            d.qpos[a : a + 3] = roots[h, :3]
            d.qpos[a + 3 : a + 7] = _unit_quat(roots[h, 3:])
        mujoco.mj_kinematics(self.model, d)

    def penetration(self, q: Sequence[ArrayLike], roots: ArrayLike) -> PairPenetration:
        """The deepest penetrations within and between the hands at joint commands ``q``
        (left (n_l,), right (n_r,)) [rad] and root poses ``roots`` (2, 7)."""
        qa = [np.asarray(v, dtype=float) for v in q]
        self._kinematics(qa, np.asarray(roots, dtype=float))
        mujoco.mj_collision(self.model, self.data)
        return self._depths()

    def deepest(self, q: Sequence[ArrayLike], roots: ArrayLike) -> float:
        """[m] the deepest penetration of any kind at ``q``, ``roots``, a contact between
        the hands counted `clearance` deeper (the model holds the two hands only: every
        contact is within or between them); the guard keeps it within the tolerance."""
        self._kinematics([np.asarray(v, dtype=float) for v in q], np.asarray(roots, float))
        mujoco.mj_collision(self.model, self.data)
        return self._excess()

    def _needed(self) -> np.ndarray:
        """(ncon,) [m] the gap each contact of the last check must keep: `clearance`
        between the hands, 0 within one."""
        d, n = self.data, self.data.ncon
        if self.clearance == 0:
            return np.zeros(n)
        hands = self.geom_hand[d.contact.geom[:n]]
        return np.where(hands[:, 0] != hands[:, 1], self.clearance, 0.0)

    def _excess(self) -> float:
        """[m] how far the last check's deepest contact is inside its needed gap (0: none)."""
        n = self.data.ncon
        if n == 0:
            return 0.0
        return float(max(0.0, float(np.max(self._needed() - self.data.contact.dist[:n]))))

    def _depths(self) -> PairPenetration:
        d, n = self.data, self.data.ncon
        within = np.zeros(2)
        if n == 0:
            return PairPenetration(within, 0.0)
        depth = np.maximum(-d.contact.dist[:n], 0.0)
        hands = self.geom_hand[d.contact.geom[:n]]  # (n, 2)
        same = hands[:, 0] == hands[:, 1]
        for h in range(2):
            sel = same & (hands[:, 0] == h)
            if sel.any():
                within[h] = float(depth[sel].max())
        between = float(depth[~same].max()) if (~same).any() else 0.0
        return PairPenetration(within, between)

    def _hands_in_deep_contacts(self, tol: float) -> np.ndarray:
        """(2,) bool: hands with a geom in a contact of the last check deeper than ``tol``."""
        d, n = self.data, self.data.ncon
        out = np.zeros(2, dtype=bool)
        deep = d.contact.dist[:n] < self._needed() - tol
        for g in d.contact.geom[:n][deep].reshape(-1):
            if self.geom_hand[g] >= 0:
                out[self.geom_hand[g]] = True
        return out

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
        most `SWEEP_STEP`; where it penetrates deeper than the tolerance (a hand passing
        through the other to its far side), both hands stop at the last safe point before
        it. None when the way is clear."""
        tol = self.settings.penetration_tolerance
        travel = float(np.max(np.linalg.norm(rc[:, :3] - rs[:, :3], axis=1)))  # [m]
        steps = int(np.ceil(travel / SWEEP_STEP))
        if steps <= 1:
            return None
        path = RootPath(rs, rc)

        def pose(a: float) -> tuple[list[np.ndarray], np.ndarray]:
            return [qs[h] + a * (qc[h] - qs[h]) for h in range(2)], path.at(a)

        clear = 0.0
        for k in range(1, steps):
            a = k / steps
            if self.deepest(*pose(a)) <= tol:
                clear = a
                continue
            return self._backed_off(pose, clear, a, np.ones(2, dtype=bool))
        return None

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
    "PAIR_PREFIXES",
    "SWEEP_STEP",
    "PairGuard",
    "PairPenetration",
    "PairSafetyResult",
    "RootPath",
    "interpolate_roots",
]
