"""Synthetic chessboard images seen by a known camera, to test calibration end to end.

The board is drawn as a texture, warped by the exact homography of the board plane into
a supersampled ideal (pinhole) image, bent by the camera's lens distortion through a
remap table computed once per camera, and area-averaged down to the camera's size.
Corner positions therefore follow the camera model to ~0.05 px.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import CalibrationError
from handbridge.stereo.calibration import Chessboard
from handbridge.stereo.camera import CameraIntrinsics


class ChessboardRenderer:
    """Renders a `Chessboard` into one camera's images.

    Args:
        camera: the camera (its distortion is applied).
        board: the target; a white margin of one square surrounds the squares.
        supersample: integer oversampling factor of the ideal image (anti-aliasing).
        square_px: texture resolution [px per square].
        background: gray level outside the board (0-255).
    """

    def __init__(
        self,
        camera: CameraIntrinsics,
        board: Chessboard,
        supersample: int = 2,
        square_px: int = 64,
        background: int = 110,
    ) -> None:
        import cv2

        if supersample < 1 or square_px < 4:
            raise CalibrationError(
                f"supersample must be >= 1 and square_px >= 4; got {supersample}, {square_px}"
            )
        self.camera = camera
        self.board = board
        self.s = int(supersample)
        self.background = int(background)
        nx, ny = board.cols + 1, board.rows + 1  # squares
        margin = 1
        ii, jj = np.meshgrid(np.arange(nx + 2 * margin), np.arange(ny + 2 * margin))
        black = ((ii - margin + jj - margin) % 2 == 0) & (
            (ii >= margin) & (ii < nx + margin) & (jj >= margin) & (jj < ny + margin)
        )
        cells = np.where(black, 0, 255).astype(np.uint8)
        self.texture = np.asarray(
            cv2.resize(cells, None, fx=square_px, fy=square_px, interpolation=cv2.INTER_NEAREST)
        )
        # texture pixel (a, b) -> board plane (X, Y, 1) [m]; inner corner (0, 0) at the origin
        k = board.square / square_px
        off = 0.5 * k - (1 + margin) * board.square
        self.texture_to_board = np.array([[k, 0.0, off], [0.0, k, off], [0.0, 0.0, 1.0]])
        s = self.s
        self.K_hi = camera.K.copy()
        self.K_hi[:2, :2] *= s
        self.K_hi[:2, 2] = camera.K[:2, 2] * s + (s - 1) / 2.0
        self.size_hi = (camera.width * s, camera.height * s)
        self.maps: tuple[np.ndarray, np.ndarray] | None = None
        if camera.has_distortion:
            # ideal coordinates of every distorted pixel, on the camera's own grid (the map
            # is smooth), then linearly upsampled: cv2.resize's pixel-centre convention is
            # exactly u = (u_hi - (s - 1) / 2) / s
            u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
            uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
            ideal = camera.normalized_to_pixels(camera.pixels_to_normalized(uv), distort=False)
            ideal_hi = (ideal * s + (s - 1) / 2.0).astype(np.float32)
            mx = ideal_hi[:, 0].reshape(camera.height, camera.width)
            my = ideal_hi[:, 1].reshape(camera.height, camera.width)
            self.maps = (
                np.asarray(cv2.resize(mx, self.size_hi, interpolation=cv2.INTER_LINEAR)),
                np.asarray(cv2.resize(my, self.size_hi, interpolation=cv2.INTER_LINEAR)),
            )

    def render(self, board_to_camera: ArrayLike) -> np.ndarray:
        """(H, W) uint8 gray image of the board at ``board_to_camera`` (4, 4) [m]."""
        import cv2

        M = np.asarray(board_to_camera, dtype=np.float64)
        if M.shape != (4, 4):
            raise CalibrationError(f"board_to_camera must be (4, 4); got {M.shape}")
        H = self.K_hi @ M[:3][:, [0, 1, 3]] @ self.texture_to_board
        hi = cv2.warpPerspective(
            self.texture,
            H,
            self.size_hi,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=self.background,
        )
        if self.maps is not None:
            hi = cv2.remap(
                hi,
                *self.maps,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=self.background,
            )
        if self.s == 1:
            return np.asarray(hi)
        return np.asarray(cv2.resize(hi, self.camera.size, interpolation=cv2.INTER_AREA))

    def corners(self, board_to_camera: ArrayLike) -> np.ndarray:
        """(cols*rows, 2) exact projected inner corners [px] in OpenCV's order."""
        M = np.asarray(board_to_camera, dtype=np.float64)
        X = self.board.object_points() @ M[:3, :3].T + M[:3, 3]
        return self.camera.project(X)


__all__ = ["ChessboardRenderer"]
