"""Stereo rectification for users who want row-aligned images (OpenCV ``stereoRectify``).

The tracker itself works on the original images (epipolar lines from F); rectification
is offered for disparity-based tools and for viewing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from handbridge.errors import CalibrationError

if TYPE_CHECKING:
    from handbridge.stereo.rig import StereoRig


class Rectification(NamedTuple):
    """Rectifying transforms of a rig.

    Attributes:
        R1: (3, 3) rotation from the left camera frame to the rectified left frame.
        R2: (3, 3) rotation from the right camera frame to the rectified right frame.
        P1: (3, 4) projection of rectified-left-frame points to rectified left pixels.
        P2: (3, 4) the same for the right image (``P2[0, 3] = -f' B`` for a horizontal rig).
        Q: (4, 4) disparity-to-depth matrix: ``Q @ (u, v, d, 1)`` -> homogeneous point in
            the rectified left frame [m].
        size: rectified image size ``(width, height)`` [px].
        map_left: ``(map_x, map_y)`` float32 (H, W) tables for ``cv2.remap`` of the left.
        map_right: the same for the right image.
        roi_left: ``(x, y, w, h)`` of the all-valid pixels in the rectified left image.
        roi_right: the same for the right.
        rig: the rectified rig (pinhole, no distortion, R = I, T along x or y).
    """

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    size: tuple[int, int]
    map_left: tuple[np.ndarray, np.ndarray]
    map_right: tuple[np.ndarray, np.ndarray]
    roi_left: tuple[int, int, int, int]
    roi_right: tuple[int, int, int, int]
    rig: StereoRig

    def remap(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectify an image pair (bilinear); returns ``(left_rect, right_rect)``."""
        import cv2

        return (
            np.asarray(cv2.remap(left, *self.map_left, cv2.INTER_LINEAR)),
            np.asarray(cv2.remap(right, *self.map_right, cv2.INTER_LINEAR)),
        )


def rectify(
    rig: StereoRig, alpha: float = 0.0, size: tuple[int, int] | None = None
) -> Rectification:
    """Rectify ``rig`` (see `StereoRig.rectify`).

    Raises:
        CalibrationError: when alpha is outside [0, 1] or -1 (OpenCV's automatic), or the
            two cameras' image sizes differ.
    """
    import cv2

    from handbridge.stereo.camera import CameraIntrinsics
    from handbridge.stereo.rig import StereoRig

    if not (0.0 <= alpha <= 1.0 or alpha == -1.0):
        raise CalibrationError(f"rectification alpha must be in [0, 1] or -1; got {alpha!r}")
    if rig.left.size != rig.right.size:
        raise CalibrationError(
            f"rectification needs equal image sizes; left {rig.left.size}, right {rig.right.size}"
        )
    src = rig.left.size
    out = tuple(size) if size is not None else src
    R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
        rig.left.K,
        rig.left.dist,
        rig.right.K,
        rig.right.dist,
        src,
        rig.R,
        rig.T.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=alpha,
        newImageSize=out,
    )
    m1 = cv2.initUndistortRectifyMap(rig.left.K, rig.left.dist, R1, P1, out, cv2.CV_32FC1)
    m2 = cv2.initUndistortRectifyMap(rig.right.K, rig.right.dist, R2, P2, out, cv2.CV_32FC1)
    w, h = int(out[0]), int(out[1])
    K1 = np.asarray(P1)[:, :3]
    K2 = np.asarray(P2)[:, :3]
    T = np.linalg.solve(K2, np.asarray(P2)[:, 3]) - np.linalg.solve(K1, np.asarray(P1)[:, 3])
    rect_rig = StereoRig(
        CameraIntrinsics(K1, np.zeros(0), w, h),
        CameraIntrinsics(K2, np.zeros(0), w, h),
        np.eye(3),
        T,
    )
    return Rectification(
        np.asarray(R1),
        np.asarray(R2),
        np.asarray(P1),
        np.asarray(P2),
        np.asarray(Q),
        (w, h),
        (np.asarray(m1[0]), np.asarray(m1[1])),
        (np.asarray(m2[0]), np.asarray(m2[1])),
        tuple(int(v) for v in roi1),  # type: ignore[arg-type]
        tuple(int(v) for v in roi2),  # type: ignore[arg-type]
        rect_rig,
    )


__all__ = ["Rectification", "rectify"]
