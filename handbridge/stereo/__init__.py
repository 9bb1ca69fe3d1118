"""Stereo geometry: cameras, the rig (K, dist, R, T), epipolar geometry, triangulation,
rectification, rig files and chessboard calibration.

Conventions: OpenCV camera axes (x right, y down, z forward), ``X_right = R @ X_left + T``,
the left camera frame is the reference; units m, rad, px.
"""

from handbridge.stereo.calibration import (
    Chessboard,
    StereoCalibration,
    calibrate_from_corners,
    calibrate_stereo,
    find_chessboard,
    pair_files,
)
from handbridge.stereo.camera import CameraIntrinsics
from handbridge.stereo.defaults import build_default_rig, build_thesis_rig, default_rig
from handbridge.stereo.epipolar import (
    epipolar_lines,
    essential_matrix,
    fundamental_matrix,
    optimal_correction,
    point_line_distance,
    point_line_distance_matrix,
    sampson_distance,
    skew,
)
from handbridge.stereo.frame import StereoFrame
from handbridge.stereo.rectify import Rectification
from handbridge.stereo.rig import Reprojection, StereoRig
from handbridge.stereo.rigfile import load_opencv, load_ros, save_opencv, save_ros
from handbridge.stereo.triangulation import (
    TRIANGULATION_METHODS,
    TriangulationMethod,
    triangulate_linear,
    triangulate_midpoint,
)
from handbridge.transforms import rotation_angle_deg

__all__ = [
    "TRIANGULATION_METHODS",
    "CameraIntrinsics",
    "Chessboard",
    "Rectification",
    "Reprojection",
    "StereoCalibration",
    "StereoFrame",
    "StereoRig",
    "TriangulationMethod",
    "build_default_rig",
    "build_thesis_rig",
    "calibrate_from_corners",
    "calibrate_stereo",
    "default_rig",
    "epipolar_lines",
    "essential_matrix",
    "find_chessboard",
    "fundamental_matrix",
    "load_opencv",
    "load_ros",
    "optimal_correction",
    "pair_files",
    "point_line_distance",
    "point_line_distance_matrix",
    "rotation_angle_deg",
    "sampson_distance",
    "save_opencv",
    "save_ros",
    "skew",
    "triangulate_linear",
    "triangulate_midpoint",
]
