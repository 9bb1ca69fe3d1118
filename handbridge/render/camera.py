"""OpenCV cameras as MuJoCo cameras: the one place where the two camera conventions meet.

OpenCV's camera frame has x right, y down, z forward (the optical axis). A MuJoCo camera
looks down its own -z with y up, so the OpenCV frame is (x, -y, -z) of MuJoCo's:

    R_world_mujococam = R_world_opencvcam @ OPENCV_TO_MUJOCO_CAMERA

Intrinsics go through MuJoCo's sensor model (``resolution``, ``sensorsize``,
``focalpixel``, ``principalpixel``), which honours fx and fy separately. MuJoCo puts the
principal point at ``(W/2 - 0.5 - px, H/2 - 0.5 - py)`` in OpenCV's integer-pixel-centre
convention (measured; both offsets act with the opposite sign to what one might guess),
so ``px = W/2 - 0.5 - cx`` and ``py = H/2 - 0.5 - cy``. Skew cannot be rendered and is
refused; lens distortion is applied after rendering by `DistortionWarp` (MuJoCo renders
pinhole images only).

Units: metres, pixels; quaternions scalar-first (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RenderError

if TYPE_CHECKING:
    from handbridge.stereo import CameraIntrinsics, StereoRig

OPENCV_TO_MUJOCO_CAMERA = np.diag([1.0, -1.0, -1.0])
"""(3, 3) rotation taking MuJoCo-camera axes to OpenCV-camera axes (and back: it is its
own inverse): a vector v_mujoco in the MuJoCo camera frame is ``M @ v_mujoco`` in OpenCV's."""

PIXEL_PITCH = 1e-5
"""Sensor pixel size handed to MuJoCo [m]; any positive value gives the same image."""

SKEW_TOL = 1e-9
"""Largest |K[0, 1]| [px] accepted (MuJoCo cameras have no skew)."""


def quat_from_matrix(R: ArrayLike) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a (3, 3) rotation matrix."""
    m = np.asarray(R, dtype=np.float64)
    q = np.empty(4)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[:] = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    if q[0] < 0.0:
        q = -q
    return np.asarray(q / np.linalg.norm(q))


def matrix_from_quat(q: ArrayLike) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _check_pose(matrix: ArrayLike, what: str) -> np.ndarray:
    T = np.asarray(matrix, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise RenderError(f"{what} must be a finite (4, 4) rigid transform; got shape {T.shape}")
    R = T[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or abs(np.linalg.det(R) - 1.0) > 1e-6:
        raise RenderError(f"{what} has a rotation block that is not a proper rotation")
    if np.max(np.abs(T[3] - (0.0, 0.0, 0.0, 1.0))) > 1e-12:
        raise RenderError(f"{what} last row must be (0, 0, 0, 1); got {T[3].tolist()}")
    return T


@dataclass(frozen=True)
class MujocoCamera:
    """A MuJoCo camera (MJCF ``<camera>``) equivalent to an OpenCV pinhole camera.

    Attributes:
        name: camera name in the model.
        pos: (3,) camera centre in the world [m].
        quat: (4,) orientation of the MuJoCo camera frame in the world (w, x, y, z).
        width: image width [px].
        height: image height [px].
        focalpixel: (fx, fy) focal lengths [px].
        principalpixel: (px, py) MuJoCo's principal-point offsets [px] (see module doc).
    """

    name: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    width: int
    height: int
    focalpixel: tuple[float, float]
    principalpixel: tuple[float, float]

    @property
    def sensorsize(self) -> tuple[float, float]:
        """Sensor size [m] handed to MuJoCo (``PIXEL_PITCH`` per pixel)."""
        return (self.width * PIXEL_PITCH, self.height * PIXEL_PITCH)

    def mjcf(self) -> str:
        """The ``<camera .../>`` element, numbers written with 17 significant digits."""

        def fmt(values: tuple[float, ...]) -> str:
            return " ".join(f"{v:.17g}" for v in values)

        return (
            f'<camera name="{self.name}" pos="{fmt(self.pos)}" quat="{fmt(self.quat)}" '
            f'resolution="{self.width} {self.height}" sensorsize="{fmt(self.sensorsize)}" '
            f'focalpixel="{fmt(self.focalpixel)}" principalpixel="{fmt(self.principalpixel)}"/>'
        )


def mujoco_camera(
    name: str,
    K: ArrayLike,
    width: int,
    height: int,
    camera_to_world: ArrayLike,
) -> MujocoCamera:
    """The MuJoCo camera that renders what an OpenCV pinhole camera sees.

    Args:
        name: camera name in the model.
        K: (3, 3) intrinsic matrix [px] (no skew).
        width: image width [px].
        height: image height [px].
        camera_to_world: (4, 4) pose of the OpenCV camera frame in the world [m].

    Raises:
        RenderError: for a bad K (skew, non-positive focal length), size, or pose.
    """
    Km = np.asarray(K, dtype=np.float64)
    if Km.shape != (3, 3) or not np.all(np.isfinite(Km)):
        raise RenderError(f"camera {name!r}: K must be a finite (3, 3) matrix; got {Km.shape}")
    if abs(Km[0, 1]) > SKEW_TOL:
        raise RenderError(
            f"camera {name!r}: K has skew {Km[0, 1]:.3g} px; MuJoCo cameras cannot render "
            "skew (want K[0, 1] = 0)"
        )
    fx, fy, cx, cy = Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2]
    if fx <= 0 or fy <= 0:
        raise RenderError(f"camera {name!r}: focal lengths must be > 0; got fx={fx}, fy={fy}")
    if int(width) <= 0 or int(height) <= 0:
        raise RenderError(f"camera {name!r}: image size must be > 0; got {width}x{height}")
    pose = _check_pose(camera_to_world, f"camera {name!r} pose")
    R_world_mj = pose[:3, :3] @ OPENCV_TO_MUJOCO_CAMERA
    q = quat_from_matrix(R_world_mj)
    return MujocoCamera(
        name=name,
        pos=(float(pose[0, 3]), float(pose[1, 3]), float(pose[2, 3])),
        quat=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        width=int(width),
        height=int(height),
        focalpixel=(float(fx), float(fy)),
        principalpixel=(float(width / 2 - 0.5 - cx), float(height / 2 - 0.5 - cy)),
    )


def right_to_world(left_to_world: ArrayLike, left_to_right: ArrayLike) -> np.ndarray:
    """(4, 4) pose of the right camera in the world from the left one and the rig motion."""
    return np.asarray(left_to_world, dtype=np.float64) @ np.linalg.inv(
        np.asarray(left_to_right, dtype=np.float64)
    )


def rig_cameras(
    rig: StereoRig, left_to_world: ArrayLike, names: tuple[str, str] = ("left", "right")
) -> tuple[MujocoCamera, MujocoCamera]:
    """The rig's two cameras as MuJoCo cameras, the left camera at ``left_to_world``.

    Args:
        rig: the stereo rig (intrinsics, ``X_right = R X_left + T``).
        left_to_world: (4, 4) pose of the left OpenCV camera frame in the world [m].
        names: MuJoCo names of the left and right cameras.
    """
    l2w = _check_pose(left_to_world, "left_to_world")
    r2w = right_to_world(l2w, rig.left_to_right)
    return (
        mujoco_camera(names[0], rig.left.K, rig.left.width, rig.left.height, l2w),
        mujoco_camera(names[1], rig.right.K, rig.right.width, rig.right.height, r2w),
    )


def opencv_pose_of_mujoco_camera(cam_xpos: ArrayLike, cam_xmat: ArrayLike) -> np.ndarray:
    """(4, 4) OpenCV camera_to_world from MuJoCo's ``data.cam_xpos`` / ``data.cam_xmat``."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(cam_xmat, dtype=np.float64).reshape(3, 3) @ OPENCV_TO_MUJOCO_CAMERA
    T[:3, 3] = np.asarray(cam_xpos, dtype=np.float64).reshape(3)
    return T


class DistortionWarp:
    """Resampling of a pinhole render into the image of a camera with lens distortion.

    MuJoCo renders an ideal pinhole image with the camera's K. For every pixel of the
    distorted output image this holds where it falls in that pinhole image (the
    undistorted pixel), so ``cv2.remap`` makes the distorted image in one call. Built
    once per camera; `None`-free: a camera without distortion needs no warp.
    """

    def __init__(self, intrinsics: CameraIntrinsics) -> None:
        import cv2

        w, h = intrinsics.width, intrinsics.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        uv = np.stack([u.ravel(), v.ravel()], axis=1)
        ideal = intrinsics.undistort_points(uv).reshape(h, w, 2)
        self.map_x = np.ascontiguousarray(ideal[..., 0], dtype=np.float32)
        self.map_y = np.ascontiguousarray(ideal[..., 1], dtype=np.float32)
        self._cv2 = cv2

    def apply(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        """The distorted image (bilinear, or nearest for labels and depth)."""
        interp = self._cv2.INTER_NEAREST if nearest else self._cv2.INTER_LINEAR
        return np.asarray(
            self._cv2.remap(
                image, self.map_x, self.map_y, interp, borderMode=self._cv2.BORDER_REPLICATE
            )
        )


__all__ = [
    "OPENCV_TO_MUJOCO_CAMERA",
    "DistortionWarp",
    "MujocoCamera",
    "matrix_from_quat",
    "mujoco_camera",
    "opencv_pose_of_mujoco_camera",
    "quat_from_matrix",
    "rig_cameras",
    "right_to_world",
]
