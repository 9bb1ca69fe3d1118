"""The shipped rigs: the synthetic renderer's default rig and a thesis-like 800x600 rig.

`default_rig()` is the rig of ``data/calib/default.yaml``: two 640x480 cameras with a vertical
field of view of 60 deg (f = 415.69 px), parallel optical axes (R = I), the right camera
12 cm along the left camera's +x (T = (-0.12, 0, 0)), no distortion. The file is package
data (`handbridge.resources`); `build_default_rig()` builds the identical rig in code, and
a test keeps the two equal.
"""

from __future__ import annotations

import numpy as np

from handbridge.resources import data_path
from handbridge.stereo.camera import CameraIntrinsics
from handbridge.stereo.rig import StereoRig
from handbridge.transforms import matrix_from_euler_xyz_deg

CALIB_DIR = data_path("calib")
"""The shipped rigs' folder (``handbridge/data/calib``, package data)."""

DEFAULT_RIG_FILE = CALIB_DIR / "default.yaml"
THESIS_RIG_FILE = CALIB_DIR / "thesis_800x600.yaml"

DEFAULT_WIDTH, DEFAULT_HEIGHT = 640, 480
DEFAULT_FOVY_DEG = 60.0
DEFAULT_BASELINE = 0.12
"""Default rig baseline [m]."""


def build_default_rig() -> StereoRig:
    """The default rig built in code (what ``data/calib/default.yaml`` holds)."""
    cam = CameraIntrinsics.from_fovy(DEFAULT_FOVY_DEG, DEFAULT_WIDTH, DEFAULT_HEIGHT)
    return StereoRig.parallel(cam, DEFAULT_BASELINE)


def default_rig() -> StereoRig:
    """The default rig: ``data/calib/default.yaml`` if present, else `build_default_rig()`."""
    if DEFAULT_RIG_FILE.is_file():
        return StereoRig.load(DEFAULT_RIG_FILE)
    return build_default_rig()


def build_thesis_rig() -> StereoRig:
    """A rig like the thesis's: two 800x600 cameras on a stereo head, imperfectly aligned.

    Romero's set-up (thesis 5.1) used two Allied Vision Marlin F-080C cameras at 800x600
    on a Yorick head whose adapted mounts left the cameras "not perfectly aligned"; the
    thesis does not report its calibration, so the numbers here are illustrative: f ~ 820
    px (about 40 deg vertical field of view), mild barrel distortion, a 16 cm baseline,
    1.5 deg of toe-in and small tilt and roll errors.
    """
    K1 = np.array([[822.0, 0.0, 402.3], [0.0, 821.2, 297.8], [0.0, 0.0, 1.0]])
    K2 = np.array([[818.5, 0.0, 396.9], [0.0, 817.9, 302.1], [0.0, 0.0, 1.0]])
    D1 = np.array([-0.172, 0.118, 0.0004, -0.0003, -0.021])
    D2 = np.array([-0.165, 0.109, -0.0002, 0.0005, -0.018])
    R = matrix_from_euler_xyz_deg(0.35, -1.5, 0.25)
    C = np.array([0.16, 0.002, -0.001])  # right camera centre in the left frame [m]
    return StereoRig(
        CameraIntrinsics(K1, D1, 800, 600), CameraIntrinsics(K2, D2, 800, 600), R, -R @ C
    )


__all__ = [
    "CALIB_DIR",
    "DEFAULT_BASELINE",
    "DEFAULT_FOVY_DEG",
    "DEFAULT_HEIGHT",
    "DEFAULT_RIG_FILE",
    "DEFAULT_WIDTH",
    "THESIS_RIG_FILE",
    "build_default_rig",
    "build_thesis_rig",
    "default_rig",
]
