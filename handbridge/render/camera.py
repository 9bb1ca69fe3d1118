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
from handbridge.transforms import check_transform, quat_from_matrix, transform_from

if TYPE_CHECKING:
    from handbridge.stereo import CameraIntrinsics, StereoRig

OPENCV_TO_MUJOCO_CAMERA = np.diag([1.0, -1.0, -1.0])
"""(3, 3) rotation taking MuJoCo-camera axes to OpenCV-camera axes (and back: it is its
own inverse): a vector v_mujoco in the MuJoCo camera frame is ``M @ v_mujoco`` in OpenCV's."""

PIXEL_PITCH = 1e-5
"""Sensor pixel size handed to MuJoCo [m]; any positive value gives the same image."""

SKEW_TOL = 1e-9
"""Largest |K[0, 1]| [px] accepted (MuJoCo cameras have no skew)."""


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
    pose = check_transform(camera_to_world, f"camera {name!r} pose", RenderError)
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

    A camera with lens distortion becomes the pinhole camera of `render_intrinsics`
    (its render is warped to the distorted image by `DistortionWarp`).

    Args:
        rig: the stereo rig (intrinsics, ``X_right = R X_left + T``).
        left_to_world: (4, 4) pose of the left OpenCV camera frame in the world [m].
        names: MuJoCo names of the left and right cameras.
    """
    l2w = check_transform(left_to_world, "left_to_world", RenderError)
    r2w = right_to_world(l2w, rig.left_to_right)
    kl, wl, hl, _ = render_intrinsics(rig.left)
    kr, wr, hr, _ = render_intrinsics(rig.right)
    return (
        mujoco_camera(names[0], kl, wl, hl, l2w),
        mujoco_camera(names[1], kr, wr, hr, r2w),
    )


def opencv_pose_of_mujoco_camera(cam_xpos: ArrayLike, cam_xmat: ArrayLike) -> np.ndarray:
    """(4, 4) OpenCV camera_to_world from MuJoCo's ``data.cam_xpos`` / ``data.cam_xmat``."""
    return transform_from(
        np.asarray(cam_xmat, dtype=np.float64).reshape(3, 3) @ OPENCV_TO_MUJOCO_CAMERA,
        np.asarray(cam_xpos, dtype=np.float64).reshape(3),
    )


MAX_RENDER_GROWTH = 2.0
"""Largest factor by which a distorted camera's pinhole render may exceed its image."""


def render_intrinsics(intrinsics: CameraIntrinsics) -> tuple[np.ndarray, int, int, tuple[int, int]]:
    """The pinhole camera MuJoCo renders for a (possibly distorted) camera.

    Without distortion it is the camera itself. With distortion the undistorted image
    covers a different region than the image (barrel distortion sees more), so the
    render is a pinhole camera with the same focal lengths over the bounding box of the
    undistorted image border, at most `MAX_RENDER_GROWTH` times the image.

    Returns:
        ``(K (3, 3), width, height, (x0, y0))``: the render's intrinsics and size, and
        the render's pixel (0, 0) in the ideal pixel coordinates of the camera's K.
    """
    K = np.array(intrinsics.K, dtype=np.float64)
    w, h = intrinsics.width, intrinsics.height
    if not intrinsics.has_distortion:
        return K, w, h, (0, 0)
    xs = np.arange(w, dtype=np.float64)
    ys = np.arange(h, dtype=np.float64)
    border = np.vstack(
        [
            np.column_stack([xs, np.full(w, -0.5)]),
            np.column_stack([xs, np.full(w, h - 0.5)]),
            np.column_stack([np.full(h, -0.5), ys]),
            np.column_stack([np.full(h, w - 0.5), ys]),
        ]
    )
    ideal = intrinsics.undistort_points(border)
    ideal = ideal[np.all(np.isfinite(ideal), axis=1)]
    lo = np.floor(ideal.min(axis=0)) - 1
    hi = np.ceil(ideal.max(axis=0)) + 1
    grow = (MAX_RENDER_GROWTH - 1.0) / 2.0
    lo = np.minimum(np.maximum(lo, (-grow * w, -grow * h)), 0.0)
    hi = np.maximum(np.minimum(hi, ((1 + grow) * w, (1 + grow) * h)), (w - 1, h - 1))
    x0, y0 = int(lo[0]), int(lo[1])
    K[0, 2] -= x0
    K[1, 2] -= y0
    return K, int(hi[0]) - x0 + 1, int(hi[1]) - y0 + 1, (x0, y0)


class DistortionWarp:
    """Resampling of a pinhole render into the image of a camera with lens distortion.

    MuJoCo renders an ideal pinhole image (see `render_intrinsics`). For every pixel of
    the distorted output image this holds where it falls in that render, so
    ``cv2.remap`` makes the distorted image in one call. Built once per camera; a camera
    without distortion needs none.
    """

    def __init__(self, intrinsics: CameraIntrinsics) -> None:
        import cv2

        w, h = intrinsics.width, intrinsics.height
        _, _, _, (x0, y0) = render_intrinsics(intrinsics)
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        uv = np.stack([u.ravel(), v.ravel()], axis=1)
        ideal = intrinsics.undistort_points(uv).reshape(h, w, 2)
        self.map_x = np.ascontiguousarray(ideal[..., 0] - x0, dtype=np.float32)
        self.map_y = np.ascontiguousarray(ideal[..., 1] - y0, dtype=np.float32)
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
    "mujoco_camera",
    "opencv_pose_of_mujoco_camera",
    "render_intrinsics",
    "rig_cameras",
    "right_to_world",
]
