"""The workspace map: where the human wrist, seen by the left camera, puts the robot hand.

A point ``p_left`` [m] in the left camera frame (OpenCV axes) maps into the robot's world
(z up) as::

    p_world = offset + scale * rotation @ (p_left - centre_left)

``rotation`` is rigid (a proper rotation), ``scale`` > 0 turns human distances into robot
distances (hand to object: the human's 10 cm reach is the robot's ``scale`` x 10 cm), and
``centre_left`` -> ``offset`` fixes one point: by default the middle of the human's
workspace (0.55 m in front of the cameras) lands 20 cm above the centre of the table of
``scenes/table.xml``. The human hand frame maps to a *scaled* hand frame in the world
(axes ``rotation @ hand_to_left``, lengths times ``scale``); the retarget config's
`HandScaling` (``p_palm = R_s (s p_hand) + t_s``) places the robot palm in it, and the
robot's own kinematics place its root (model frame) from the palm. With ``scale`` equal to
the config's hand scale (the default), the robot's fingertip targets land where the
mapped human fingertips are.

`WristMapper` is the runtime side: it holds the map and the clutch, a re-centring that
changes the map (a world offset and a turn of the hand) so that the human wrist maps where
the robot is now, without moving the robot.

Units: m, rad. Transforms are (4, 4) ``a_to_b`` matrices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError
from handbridge.transforms import transform_from

LEVEL_CAMERA: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.0, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, -1.0, 0.0),
)
"""A level left camera looking along world +y: its x right is world +x, its y down is
world -z, its z forward is world +y (the synthetic renderer's default camera)."""


def check_rigid(pose: ArrayLike, name: str) -> np.ndarray:
    """A (4, 4) rigid transform as a float array, or a `ConfigError` naming ``name``."""
    m = np.asarray(pose, dtype=float)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise ConfigError(f"{name} must be a finite (4, 4) transform; got shape {m.shape}")
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise ConfigError(f"{name} is not a rigid transform: its rotation block is not a rotation")
    if not np.allclose(m[3], (0.0, 0.0, 0.0, 1.0)):
        raise ConfigError(f"{name} is not a rigid transform: last row {m[3].tolist()}")
    return m


@dataclass(frozen=True)
class WorkspaceMap:
    """Left camera frame -> robot world: ``p_world = offset + scale * rotation @
    (p_left - centre_left)``."""

    rotation: tuple[tuple[float, float, float], ...] = LEVEL_CAMERA
    """(3, 3) proper rotation, left camera axes in the robot world (columns); the default
    is a level camera looking along world +y."""
    scale: float | None = None
    """Robot metres per human metre (> 0); None: the robot config's hand scale (robot /
    human hand size), so fingertips and objects keep their relative places."""
    centre_left: tuple[float, float, float] = (0.06, 0.0, 0.55)
    """(3,) [m] the human point that maps to `offset`, in the left camera frame: the middle
    of the synthetic workspace (between the cameras, 0.55 m in front)."""
    offset: tuple[float, float, float] = (0.0, 0.0, 0.60)
    """(3,) [m] where `centre_left` lands in the robot world: 20 cm above the table centre
    (the table top is z = 0.40 m)."""

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise ConfigError(f"workspace rotation must be a finite 3x3 matrix; got {rot.shape}")
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise ConfigError(
                "workspace rotation is not a rigid rotation (R R^T = I, det +1 needed); got "
                f"{np.round(rot, 4).tolist()}"
            )
        if self.scale is not None and not (math.isfinite(self.scale) and self.scale > 0):
            raise ConfigError(
                f"workspace scale must be > 0 (or None: the robot's); got {self.scale}"
            )
        for name in ("centre_left", "offset"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ConfigError(f"workspace {name} must be 3 finite numbers [m]; got {v}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        object.__setattr__(self, "rotation", tuple(tuple(float(x) for x in r) for r in rot))
        if self.scale is not None:
            object.__setattr__(self, "scale", float(self.scale))

    @classmethod
    def from_transform(
        cls, left_to_world: ArrayLike, scale: float | None = None, **kw: Any
    ) -> WorkspaceMap:
        """The map of a rigid (4, 4) ``left_to_world`` (its rotation and translation) and
        a scale about the left camera's origin.

        Raises:
            ConfigError: not a rigid transform, scale <= 0.
        """
        m = check_rigid(left_to_world, "left_to_world")
        return cls(rotation=tuple(map(tuple, m[:3, :3].tolist())), scale=scale,
                   centre_left=(0.0, 0.0, 0.0), offset=tuple(m[:3, 3].tolist()), **kw)  # fmt: skip

    def with_scale(self, scale: float) -> WorkspaceMap:
        """This map with an explicit scale (> 0)."""
        return WorkspaceMap(self.rotation, scale, self.centre_left, self.offset)

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) the rotation."""
        return np.array(self.rotation)

    def points(self, points_left: ArrayLike) -> np.ndarray:
        """(..., 3) [m] left-camera points -> (..., 3) [m] robot-world points."""
        s = self._scale()
        p = np.asarray(points_left, dtype=float) - np.array(self.centre_left)
        return np.asarray(np.array(self.offset) + s * p @ self.matrix.T)

    def points_to_left(self, points_world: ArrayLike) -> np.ndarray:
        """Inverse of `points`: (..., 3) [m] world -> (..., 3) [m] left camera frame."""
        s = self._scale()
        p = np.asarray(points_world, dtype=float) - np.array(self.offset)
        return np.asarray(np.array(self.centre_left) + (p @ self.matrix) / s)

    def pose(self, a_to_left: ArrayLike) -> np.ndarray:
        """(4, 4) a frame in the left camera -> the same frame in the world (its origin
        mapped by `points`, its axes turned by the rotation; lengths scale with it)."""
        m = np.asarray(a_to_left, dtype=float)
        return transform_from(self.matrix @ m[:3, :3], self.points(m[:3, 3]))

    def pose_to_left(self, a_to_world: ArrayLike) -> np.ndarray:
        """Inverse of `pose`."""
        m = np.asarray(a_to_world, dtype=float)
        return transform_from(self.matrix.T @ m[:3, :3], self.points_to_left(m[:3, 3]))

    def _scale(self) -> float:
        if self.scale is None:
            raise ConfigError(
                "workspace scale is None (the robot's): resolve it with with_scale() first"
            )
        return self.scale


def root_in_hand(scaling: Any, robot: Any, palm_body: str) -> np.ndarray:
    """(4, 4) the robot root (model frame) in the scaled human hand frame.

    The retarget config's scaling says where the human hand frame sits in the robot's palm
    frame (``p_palm = R_s (s p_hand) + t_s``: the scaled hand frame is the palm frame turned
    by R_s and moved by t_s); the robot's kinematics at its neutral pose say where the palm
    is in the root frame (a wrist the retargeter freezes, e.g. Shadow's, stays there).

    Args:
        scaling: the config's `HandScaling` (``matrix``, ``translation``).
        robot: the `RobotHand` (``model``, ``neutral()``, ``qpos_from_q``, ``body_id``).
        palm_body: the config's palm body.

    Raises:
        ConfigError: the scaling's rotation is a reflection (no rigid root pose follows).
    """
    r_s = np.asarray(scaling.matrix, dtype=float)
    if np.linalg.det(r_s) < 0:
        raise ConfigError(
            "the robot config's scaling.rotation is a reflection; the floating base needs a "
            "proper rotation from the human hand frame to the palm frame"
        )
    hand_to_palm = np.eye(4)  # scaled hand frame -> palm frame
    hand_to_palm[:3, :3] = r_s
    hand_to_palm[:3, 3] = np.asarray(scaling.translation, dtype=float)
    import mujoco

    model = robot.model
    data = mujoco.MjData(model)
    robot.qpos_from_q(robot.neutral(), data.qpos)
    mujoco.mj_kinematics(model, data)
    palm = robot.body_id(palm_body) if palm_body else 1
    palm_to_root = transform_from(data.xmat[palm].reshape(3, 3), data.xpos[palm])
    # root -> hand = (hand -> palm)^-1 (palm -> root)^-1
    return np.asarray(np.linalg.inv(hand_to_palm) @ np.linalg.inv(palm_to_root))


def _rotation_angle(r: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0)))


class WristMapper:
    """Human wrist (left camera) -> robot root target (world), with a clutch.

    Args:
        workspace: the map, its scale resolved (`WorkspaceMap.with_scale`).
        root_in_hand: (4, 4) the robot root in the scaled hand frame (`root_in_hand`).
    """

    def __init__(self, workspace: WorkspaceMap, root_in_hand: ArrayLike) -> None:
        if workspace.scale is None:
            raise ConfigError("WristMapper needs a workspace map with its scale resolved")
        self.workspace = workspace
        self.root_in_hand = check_rigid(root_in_hand, "root_in_hand")
        # The map's tuples as arrays, made once: `target` runs every frame, and making
        # them there cost more than its arithmetic (the same as `WorkspaceMap.pose`'s).
        self._rotation = workspace.matrix
        self._rotation_t = self._rotation.T
        self._centre = np.array(workspace.centre_left)
        self._origin = np.array(workspace.offset)
        self._scale = float(workspace.scale)
        self.reset()

    def reset(self) -> None:
        """Forget any re-centring: the map as configured."""
        self._offset = np.zeros(3)  # [m] world shift added by re-centring
        self._turn = np.eye(3)  # world rotation applied to the root's orientation

    @property
    def correction(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) [m] world offset and (3, 3) orientation turn set by the last re-centring."""
        return self._offset.copy(), self._turn.copy()

    def target(self, hand_to_left: ArrayLike) -> np.ndarray:
        """(4, 4) ``root_to_world`` the robot root should take for this wrist pose."""
        m = np.asarray(hand_to_left, dtype=float)
        hand = np.zeros((4, 4))  # the hand frame in the world: `WorkspaceMap.pose`
        hand[:3, :3] = self._rotation @ m[:3, :3]
        hand[:3, 3] = self._origin + self._scale * (m[:3, 3] - self._centre) @ self._rotation_t
        hand[3, 3] = 1.0
        root = hand @ self.root_in_hand
        root[:3, :3] = self._turn @ root[:3, :3]
        root[:3, 3] += self._offset
        return root

    def recentre(self, hand_to_left: ArrayLike, root_to_world: ArrayLike) -> None:
        """Change the correction so that ``hand_to_left`` maps to ``root_to_world`` (where
        the robot is): the robot does not move, later human motion moves it from there."""
        self.reset()
        plain = self.target(hand_to_left)
        want = check_rigid(root_to_world, "root_to_world")
        self._offset = want[:3, 3] - plain[:3, 3]
        self._turn = want[:3, :3] @ plain[:3, :3].T

    def wrist_error(self, root_to_world: ArrayLike, hand_to_left: ArrayLike) -> tuple[float, float]:
        """Position [m] and rotation [rad] distance between a root pose and the target of
        a wrist pose."""
        want = self.target(hand_to_left)
        got = np.asarray(root_to_world, dtype=float)
        dp = float(np.linalg.norm(got[:3, 3] - want[:3, 3]))
        return dp, _rotation_angle(got[:3, :3].T @ want[:3, :3])


def _collision_points(model: Any, data: Any) -> dict[int, np.ndarray]:
    """Per body: (k, 3) [m] its collision geoms' points in the root frame (a mesh's
    vertices, a primitive's bounding-box corners), at the kinematics of ``data``."""
    import mujoco

    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    out: dict[int, list[np.ndarray]] = {}
    for g in range(model.ngeom):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue  # visual only
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = model.geom_dataid[g]
            start = model.mesh_vertadr[mesh]
            local = model.mesh_vert[start : start + model.mesh_vertnum[mesh]]
        else:
            aabb = model.geom_aabb[g]
            local = corners * aabb[3:] + aabb[:3]
        world = local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        out.setdefault(int(model.geom_bodyid[g]), []).append(world)
    return {b: np.vstack(v) for b, v in out.items()}


def forearm_tilt(
    config: Any, robot: Any, most: float = 0.5, step: float = 0.005
) -> tuple[float, np.ndarray]:
    """The turn of the robot in the scaled hand frame that keeps its forearm off the table.

    In a side grasp (the hand's +y, index side, up) the hand's lowest part must be a
    finger: a robot with a forearm (Shadow's reaches 33 mm further down the hand's -y
    than its little finger) would rest it on the table and hold the fingers above the
    object. The turn is about the hand's x axis (the palm normal), fingers down and
    forearm up, by the smallest angle (in steps of ``step`` up to ``most`` [rad]) at
    which no collision point of the robot's other links (palm, wrist, forearm) lies
    lower along the hand's -y than the lowest point of its fingers, both at the neutral
    pose; 0 for a hand whose fingers are its lowest part (Allegro, LEAP). It turns
    about the centroid of the fingers' first links (the knuckles), where the grasped
    object is, so the object stays in the hand.

    Args:
        config: the robot's `RetargetConfig` (``scaling``, ``palm_body``, ``tip_sites``).
        robot: its `RobotHand`.

    Returns:
        The angle [rad] and the pivot (3,) [m] in the scaled hand frame.
    """
    import mujoco

    model = robot.model
    data = mujoco.MjData(model)
    robot.qpos_from_q(robot.neutral(), data.qpos)
    mujoco.mj_kinematics(model, data)
    hand = root_in_hand(config.scaling, robot, config.palm_body)
    chains: list[set[int]] = []
    for site in config.tip_sites:
        body, chain = int(model.site_bodyid[model.site(site).id]), set()
        while body > 0:
            chain.add(body)
            body = int(model.body_parentid[body])
        chains.append(chain)
    fingers = {b for c in chains for b in c if sum(b in k for k in chains) == 1}
    points = {
        b: p @ hand[:3, :3].T + hand[:3, 3] for b, p in _collision_points(model, data).items()
    }
    finger = np.vstack([p for b, p in points.items() if b in fingers])
    other = [p for b, p in points.items() if b not in fingers]
    knuckles = [
        b for b in fingers if int(model.body_parentid[b]) not in fingers
    ]  # first link of each finger
    pivot = hand[:3, :3] @ np.mean([data.xpos[b] for b in knuckles], axis=0) + hand[:3, 3]
    angle = 0.0
    if other:
        rest = np.vstack(other)
        for angle in np.arange(0.0, most + 1e-12, step):
            c, s = math.cos(angle), math.sin(angle)
            if np.min(c * rest[:, 1] - s * rest[:, 2]) >= np.min(
                c * finger[:, 1] - s * finger[:, 2]
            ):
                break
    return float(angle), pivot


def tilt_about(angle: float, pivot: ArrayLike) -> np.ndarray:
    """(4, 4) a turn by ``angle`` [rad] about the x axis through ``pivot`` (3,) [m]."""
    c, s = math.cos(angle), math.sin(angle)
    out = np.eye(4)
    out[:3, :3] = ((1.0, 0.0, 0.0), (0.0, c, -s), (0.0, s, c))
    p = np.asarray(pivot, dtype=float)
    out[:3, 3] = p - out[:3, :3] @ p
    return out


def wrist_mapper(
    workspace: WorkspaceMap | None, config: Any, robot: Any, forearm_clearance: bool = True
) -> WristMapper:
    """The `WristMapper` of a robot: ``workspace`` (None: `WorkspaceMap()`) with its scale
    resolved to the retarget config's hand scale when None, and the robot's root offset,
    turned by `forearm_tilt` unless ``forearm_clearance`` is False.

    Args:
        workspace: the map.
        config: the robot's `RetargetConfig` (``scaling``, ``palm_body``).
        robot: its `RobotHand`.
        forearm_clearance: turn a robot whose forearm reaches below its fingers.
    """
    ws = workspace if workspace is not None else WorkspaceMap()
    if ws.scale is None:
        ws = ws.with_scale(float(config.scaling.scale))
    root = root_in_hand(config.scaling, robot, config.palm_body)
    if forearm_clearance:
        angle, pivot = forearm_tilt(config, robot)
        if angle > 0.0:
            root = tilt_about(angle, pivot) @ root
    return WristMapper(ws, root)


__all__ = [
    "LEVEL_CAMERA",
    "WorkspaceMap",
    "WristMapper",
    "check_rigid",
    "forearm_tilt",
    "root_in_hand",
    "tilt_about",
    "wrist_mapper",
]
