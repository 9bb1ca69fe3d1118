"""mink's collision avoidance limit with a compiled broad phase and compiled rows.

`BoxFilteredCollisionLimit` is the constraint of the fingertip IK between the guarded
geoms (fingertips, phalanges, the palm). It extends mink 1.3 through three private
methods of `mink.CollisionAvoidanceLimit` (``_construct_geom_id_pairs``,
``_collision_pairs_to_geom_id_pairs``, ``_broadphase_survivors``) and its helper
``compute_contact_normal_jacobian``; ``tests/test_retarget_collision_limit.py`` fails when
mink changes any of them. Units: m.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np
from mink.limits.collision_avoidance_limit import compute_contact_normal_jacobian

from handbridge.retarget.qp_kernels import JointLayout, pair_rows
from handbridge.retarget.safety import PairFilter


class BoxFilteredCollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's `CollisionAvoidanceLimit` with a tighter, compiled broad phase
    (`handbridge.retarget.safety.PairFilter`: bounding spheres, as mink's, and world-
    aligned bounding boxes from each geom's local AABB, ``model.geom_aabb``). Both tests
    are conservative, so no pair that could produce a constraint is dropped; the
    constraint is unchanged, the per-pair distance queries (the cost of an IK step on hands
    with many close boxes or meshes) are fewer. It extends mink 1.3's broad-phase hook
    (``_broadphase_survivors``); a test checks that the constraint equals mink's own.
    `active_rows` gives only the active rows (what the direct daqp path uses).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        *args: object,
        allowed: np.ndarray | None = None,
        **kwargs: object,
    ) -> None:
        # allowed: (A, 2) geom id pairs that may collide (`RobotHand.collision_pairs`, by
        # MuJoCo's own filters); when given, it replaces mink's filters (which drop the
        # children of a palm welded to the world, pairs MuJoCo does collide).
        self._allowed = (
            None if allowed is None else {tuple(p) for p in np.asarray(allowed).tolist()}
        )
        super().__init__(model, *args, **kwargs)  # type: ignore[arg-type]
        pairs = np.array(self.geom_id_pairs, dtype=int).reshape(-1, 2)
        self._filter = PairFilter(model, pairs)
        self._bodies = model.geom_bodyid[pairs].astype(int)  # (P, 2)
        self._fromtos = np.zeros((len(pairs), 6))
        self._dists = np.zeros(len(pairs))
        self._active = np.zeros(len(pairs), dtype=np.int64)
        self._g1_list: list[int] = self._filter.g1.tolist()
        self._g2_list: list[int] = self._filter.g2.tolist()
        self._fromto_rows = list(self._fromtos)  # (6,) views, one per pair
        self._joints = JointLayout.of(model)  # for the compiled rows

    def _construct_geom_id_pairs(self, geom_pairs: object) -> list[tuple[int, int]]:
        if self._allowed is None:
            return list(super()._construct_geom_id_pairs(geom_pairs))
        out = set()
        for group_a, group_b in self._collision_pairs_to_geom_id_pairs(geom_pairs):  # type: ignore[arg-type]
            for a in group_a:
                for b in group_b:
                    key = (min(a, b), max(a, b))
                    if key in self._allowed:
                        out.add(key)
        return sorted(out)

    def _broadphase_survivors(self, data: mujoco.MjData) -> np.ndarray:
        return self._filter.near(data, self.collision_detection_distance)

    def _distances(self, data: mujoco.MjData, pairs: np.ndarray | None = None) -> int:
        """Distances of the pairs within the detection distance at ``data``'s pose (only
        those ``pairs`` (P,) bool marks, when given), into ``_dists``, their nearest
        points into ``_fromtos`` and their indices into ``_active``; returns how many."""
        model = self.model
        distmax = self.collision_detection_distance
        near = self._broadphase_survivors(data)
        if pairs is not None:
            near = near[pairs[near]]
        # Python ints and preallocated row views: the per-pair Python work, not MuJoCo's
        # query, was most of this loop's cost.
        g1l, g2l, rows_ft, active = self._g1_list, self._g2_list, self._fromto_rows, self._active
        dist = self._dists
        geom_distance = mujoco.mj_geomDistance
        n = 0
        for idx in near.tolist():
            d = geom_distance(model, data, g1l[idx], g2l[idx], distmax, rows_ft[n])
            if abs(d - distmax) >= 1e-12:
                dist[n] = d
                active[n] = idx
                n += 1
        return n

    @property
    def pair_bodies(self) -> np.ndarray:
        """(P, 2) body ids of the guarded pairs, in `geom_id_pairs` order."""
        return np.asarray(self._bodies)

    def pairs_below(self, data: mujoco.MjData, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """The guarded pairs closer than ``distance`` [m] at ``data``'s pose (after
        ``mj_kinematics``): (r,) their indices, ascending, and (r,) [m] their distances."""
        near = self._filter.near(data, distance)
        dist = self.distances_of(data, near, distance)
        keep = dist < distance - 1e-12
        return near[keep], dist[keep]

    def distances_of(
        self, data: mujoco.MjData, pairs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        """(r,) [m] distances of the guarded ``pairs`` (indices) at ``data``'s pose, capped
        at ``cap`` (default the detection distance)."""
        model, g1l, g2l, ft = self.model, self._g1_list, self._g2_list, self._fromtos[0]
        cap = self.collision_detection_distance if cap is None else cap
        geom_distance = mujoco.mj_geomDistance
        return np.array(
            [geom_distance(model, data, g1l[i], g2l[i], cap, ft) for i in pairs.tolist()],
            dtype=float,
        )

    def active_rows(
        self, data: mujoco.MjData, pairs: np.ndarray | None = None, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The pairs within the detection distance at ``data``'s pose (after
        ``mj_kinematics`` and ``mj_comPos``; only those ``pairs`` (P,) bool marks, when
        given): (r, nv) rows ``G`` such that ``G @ dq`` is the rate at which each pair
        closes [m per unit dq], and (r,) their distances [m] (negative: penetrating).
        mink's constraint is ``G v <= gain * (d - d_min) / dt``. With ``out`` (P, nv) the
        rows are its first r rows and the distances a view of a buffer the next call
        reuses (no allocation: an IK step's own buffers)."""
        model = self.model
        g1, g2 = self._filter.g1, self._filter.g2
        fromto, dist = self._fromtos, self._dists
        n = self._distances(data, pairs)
        act = self._active[:n]
        rows = np.zeros((n, model.nv)) if out is None else out[:n]
        joints = self._joints
        if joints.hinge_only:  # (zeroes the rows it writes)
            pair_rows(
                fromto,
                dist,
                act,
                self._bodies,
                joints,
                data.xaxis,
                data.xanchor,
                rows,
            )
        else:  # mink's own per-pair Jacobians (ball or free joints)
            for r in range(n):
                row = compute_contact_normal_jacobian(
                    model,
                    data,
                    int(g1[act[r]]),
                    int(g2[act[r]]),
                    fromto[r],
                    self._normal,
                    self._jac1,
                    self._jac2,
                )
                rows[r] = -row if dist[r] >= 0 else row
        return rows, dist[:n] if out is not None else dist[:n].copy()


__all__ = ["BoxFilteredCollisionLimit"]
