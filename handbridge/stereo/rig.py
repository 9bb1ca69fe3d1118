"""`StereoRig`: two calibrated cameras and the rigid motion between them.

Convention (OpenCV ``stereoCalibrate``): ``X_right = R @ X_left + T`` for a point in the
left camera frame X_left [m]; the right camera's centre is ``-R^T T`` in the left frame.
The left camera frame is the rig's reference frame: triangulated points and tracked
poses are expressed in it. Cameras use OpenCV axes (x right, y down, z forward).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import CalibrationError
from handbridge.serial import array_from_record, array_to_record
from handbridge.stereo import epipolar
from handbridge.stereo.camera import CameraIntrinsics, as_points
from handbridge.stereo.triangulation import (
    check_method,
    triangulate_linear,
    triangulate_midpoint,
    triangulate_midpoint_pinhole,
)
from handbridge.transforms import rotation_angle_deg, transform_from

if TYPE_CHECKING:
    from handbridge.stereo.rectify import Rectification

ROTATION_TOL = 1e-6
"""Largest accepted ``|R^T R - I|`` (max abs entry) and ``|det R - 1|`` of a rig's R."""

MIN_BASELINE = 1e-6
"""Smallest accepted baseline [m]; below it depth is undefined."""
MAX_BASELINE = 10.0
"""Largest plausible distance between the two camera centres [m]."""


class Reprojection(NamedTuple):
    """Per-point reprojection errors of a triangulated set.

    Attributes:
        left: (N,) distance between projected and measured left pixels [px].
        right: (N,) the same in the right image [px].
    """

    left: np.ndarray
    right: np.ndarray

    @property
    def rms(self) -> float:
        """Root mean square over both images [px] (OpenCV's stereo RMS definition)."""
        both = np.concatenate([self.left, self.right])
        return float(np.sqrt(np.mean(both**2))) if both.size else 0.0


def check_rotation(R: ArrayLike, name: str = "R") -> np.ndarray:
    """``R`` as a float64 (3, 3) rotation matrix, or a `CalibrationError` saying why not."""
    Rm = np.asarray(R, dtype=np.float64)
    if Rm.shape != (3, 3):
        raise CalibrationError(f"{name} has shape {Rm.shape}; want (3, 3)")
    if not np.all(np.isfinite(Rm)):
        raise CalibrationError(f"{name} is not finite: {Rm.tolist()}")
    ortho = float(np.max(np.abs(Rm.T @ Rm - np.eye(3))))
    det = float(np.linalg.det(Rm))
    if ortho > ROTATION_TOL or abs(det - 1.0) > ROTATION_TOL:
        raise CalibrationError(
            f"{name} is not a rotation matrix (non-orthonormal: max |R^T R - I| = {ortho:.3g}, "
            f"det = {det:.6g}; want orthonormal with det +1 within {ROTATION_TOL:g})"
        )
    return Rm


@dataclass(frozen=True, eq=False)
class StereoRig:
    """A calibrated stereo pair.

    Attributes:
        left: intrinsics of the left (reference) camera.
        right: intrinsics of the right camera.
        R: (3, 3) rotation from the left camera frame to the right one.
        T: (3,) translation [m]: ``X_right = R @ X_left + T``.

    Raises:
        CalibrationError: when R is not a rotation, T is not a finite 3-vector, or the
            baseline is (near) zero.
    """

    left: CameraIntrinsics
    right: CameraIntrinsics
    R: np.ndarray
    T: np.ndarray

    def __post_init__(self) -> None:
        for side in ("left", "right"):
            if not isinstance(getattr(self, side), CameraIntrinsics):
                raise CalibrationError(
                    f"{side} must be a CameraIntrinsics; got {type(getattr(self, side)).__name__}"
                )
        R = check_rotation(self.R).copy()
        T = np.asarray(self.T, dtype=np.float64)
        if T.size != 3 or T.ndim > 2:
            raise CalibrationError(f"T has shape {T.shape}; want (3,) or (3, 1)")
        T = T.reshape(3).copy()
        if not np.all(np.isfinite(T)):
            raise CalibrationError(f"T is not finite: {T.tolist()}")
        b = float(np.linalg.norm(T))
        if not b <= MAX_BASELINE:
            raise CalibrationError(
                f"baseline |T| = {b:.3g} m is implausible (want <= {MAX_BASELINE:g} m); is T "
                "in metres? (T = " + ", ".join(f"{v:.3g}" for v in T) + ")"
            )
        if b < MIN_BASELINE:
            raise CalibrationError(
                f"zero baseline: |T| = {b:.3g} m (want > {MIN_BASELINE:g} m); the two camera "
                f"centres coincide, so depth is undefined"
            )
        R.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "T", T)

    # ----------------------------------------------------------------- constructors
    @classmethod
    def parallel(
        cls, camera: CameraIntrinsics, baseline: float, right: CameraIntrinsics | None = None
    ) -> StereoRig:
        """Two cameras with parallel axes, the right one ``baseline`` [m] along the left's +x.

        ``R = I``, ``T = (-baseline, 0, 0)``.
        """
        return cls(camera, right or camera, np.eye(3), np.array([-float(baseline), 0.0, 0.0]))

    @classmethod
    def load(cls, path: str | Path) -> StereoRig:
        """Read an OpenCV FileStorage rig file (YAML/XML/JSON: K1 D1 K2 D2 R T, image size).

        Raises:
            CalibrationError: naming the path and the problem (missing file or key, wrong
                shape, not a rotation, zero baseline, bad focal length, NaN).
        """
        from handbridge.stereo.rigfile import load_opencv

        return load_opencv(path)

    def save(self, path: str | Path) -> Path:
        """Write the rig as OpenCV FileStorage (format from the suffix: .yaml/.yml/.xml/.json).

        Returns:
            The path written.
        """
        from handbridge.stereo.rigfile import save_opencv

        return save_opencv(self, path)

    @classmethod
    def from_ros(cls, left_yaml: str | Path, right_yaml: str | Path) -> StereoRig:
        """Read a pair of ROS ``camera_info`` YAML files (as ``camera_calibration`` writes).

        R and T are derived from the rectification and projection matrices as ROS's
        stereo model does. Raises `CalibrationError` naming the file and the problem.
        """
        from handbridge.stereo.rigfile import load_ros

        return load_ros(left_yaml, right_yaml)

    def save_ros(self, left_yaml: str | Path, right_yaml: str | Path) -> None:
        """Write a pair of ROS ``camera_info`` YAML files (rectified with alpha 0)."""
        from handbridge.stereo.rigfile import save_ros

        save_ros(self, left_yaml, right_yaml)

    # ----------------------------------------------------------------- geometry
    @property
    def baseline(self) -> float:
        """Distance between the two camera centres [m]."""
        return float(np.linalg.norm(self.T))

    @cached_property
    def essential(self) -> np.ndarray:
        """(3, 3) essential matrix ``E = [T]x R``: ``x_R^T E x_L = 0`` (normalised coords)."""
        E = epipolar.essential_matrix(self.R, self.T)
        E.setflags(write=False)
        return E

    @cached_property
    def fundamental(self) -> np.ndarray:
        """(3, 3) fundamental matrix ``K_R^-T E K_L^-1`` (unit Frobenius norm).

        ``p_R^T F p_L = 0`` for ideal (undistorted) pixels ``p = (u, v, 1)``.
        """
        F = epipolar.fundamental_matrix(self.left.K, self.right.K, self.essential)
        F.setflags(write=False)
        return F

    @property
    def left_to_right(self) -> np.ndarray:
        """(4, 4) transform mapping left-camera coordinates to right-camera ones."""
        return transform_from(self.R, self.T)

    @property
    def right_to_left(self) -> np.ndarray:
        """(4, 4) transform mapping right-camera coordinates to left-camera ones."""
        return transform_from(self.R.T, -self.R.T @ self.T)

    @property
    def right_center(self) -> np.ndarray:
        """(3,) centre of the right camera in the left camera frame [m]."""
        return np.asarray(-self.R.T @ self.T)

    @property
    def projection_left(self) -> np.ndarray:
        """(3, 4) ``K_L [I | 0]`` (pixels of left-frame points, ignoring distortion)."""
        return np.asarray(self.left.K @ np.eye(3, 4))

    @property
    def projection_right(self) -> np.ndarray:
        """(3, 4) ``K_R [R | T]`` (pixels of left-frame points, ignoring distortion)."""
        return np.asarray(self.right.K @ np.concatenate([self.R, self.T[:, None]], axis=1))

    def to_right(self, X_left: ArrayLike) -> np.ndarray:
        """(N, 3) left-frame points [m] expressed in the right camera frame [m]."""
        X = as_points(X_left, 3, "X_left")
        return np.asarray(X @ self.R.T + self.T)

    def depth_std(self, Z: ArrayLike, sigma_disparity: float = 1.0) -> np.ndarray:
        """First-order depth noise ``Z^2 / (f B) * sigma_d`` [m] at depth Z [m].

        f is the mean of the left camera's fx and the right's; sigma_d [px] is the
        disparity noise (``sqrt(2) * sigma`` for independent noise sigma in each image).
        """
        f = 0.5 * (self.left.fx + self.right.fx)
        return np.asarray(np.square(Z) / (f * self.baseline) * sigma_disparity)

    # ----------------------------------------------------------------- points
    def project(self, X_left: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Project left-frame points into both images, with distortion.

        Args:
            X_left: (N, 3) points in the left camera frame [m].

        Returns:
            ``(uv_left, uv_right)``, each (N, 2) [px]; NaN rows behind a camera.
        """
        X = as_points(X_left, 3, "X_left")
        return self.left.project(X), self.right.project(self.to_right(X))

    def undistort(self, uv_left: ArrayLike, uv_right: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Ideal (undistorted, same K) pixels of measured left and right pixels [px]."""
        return self.left.undistort_points(uv_left), self.right.undistort_points(uv_right)

    def triangulate(
        self, uv_left: ArrayLike, uv_right: ArrayLike, method: str = "optimal"
    ) -> np.ndarray:
        """3D points from N corresponding measured pixels.

        Pixels are undistorted first. Methods (`TriangulationMethod`): ``optimal`` moves
        each pair the least (in pixels) onto its epipolar lines (Hartley-Sturm, solved
        with Lindstrom's iteration) and intersects the rays, the maximum-likelihood
        estimate under isotropic pixel noise; ``linear`` is the homogeneous DLT;
        ``midpoint`` the middle of the rays' common perpendicular.

        Args:
            uv_left: (N, 2) left pixels [px].
            uv_right: (N, 2) right pixels [px].
            method: ``"optimal"``, ``"linear"`` or ``"midpoint"``.

        Returns:
            (N, 3) points in the left camera frame [m]; NaN for rays that do not meet in
            front (parallel rays, points at infinity).
        """
        m = check_method(method)
        pl = as_points(uv_left, 2, "uv_left")
        pr = as_points(uv_right, 2, "uv_right")
        if len(pl) != len(pr):
            raise CalibrationError(f"{len(pl)} left pixels but {len(pr)} right pixels")
        if m == "optimal":
            il, ir = self.undistort(pl, pr)
            il, ir = epipolar.optimal_correction(self.fundamental, il, ir)
            xl = self.left.pixels_to_normalized(il, undistort=False)
            xr = self.right.pixels_to_normalized(ir, undistort=False)
            X = triangulate_midpoint(xl, xr, self.R, self.T)
        elif m == "midpoint" and not (self.left.has_distortion or self.right.has_distortion):
            X = triangulate_midpoint_pinhole(
                pl, pr, self.left.K_inv, self.right.K_inv, self.R, self.T
            )  # one compiled call, the same bits
        else:
            xl = self.left.pixels_to_normalized(pl)
            xr = self.right.pixels_to_normalized(pr)
            tri = triangulate_linear if m == "linear" else triangulate_midpoint
            X = tri(xl, xr, self.R, self.T)
        behind = self.behind_cameras(X)
        finite = int(np.isfinite(X).all(axis=1).sum())
        if behind.any() and 2 * int(behind.sum()) > finite:
            # Most points behind the cameras is no outlier: the views are swapped.
            warnings.warn(
                f"{int(behind.sum())} of {finite} triangulated points lie behind a camera: "
                "are the left and right pixels swapped (or the rig's T reversed)? "
                "rig.behind_cameras(X) flags each point",
                stacklevel=2,
            )
        return X

    def behind_cameras(self, X_left: ArrayLike) -> np.ndarray:
        """(N,) bool: finite points [m, left frame] at depth <= 0 in either camera."""
        X = as_points(X_left, 3, "X_left")
        z_right = X @ self.R[2] + self.T[2]
        with np.errstate(invalid="ignore"):
            result: np.ndarray = np.isfinite(X).all(axis=1) & ((X[:, 2] <= 0) | (z_right <= 0))
        return result

    def reprojection_error(
        self, X_left: ArrayLike, uv_left: ArrayLike, uv_right: ArrayLike
    ) -> Reprojection:
        """Distances between the projections of X and the measured pixels.

        Args:
            X_left: (N, 3) points in the left camera frame [m].
            uv_left: (N, 2) measured left pixels [px].
            uv_right: (N, 2) measured right pixels [px].
        """
        pl, pr = self.project(X_left)
        ml = as_points(uv_left, 2, "uv_left")
        mr = as_points(uv_right, 2, "uv_right")
        if not len(pl) == len(ml) == len(mr):
            raise CalibrationError(
                f"{len(pl)} points, {len(ml)} left pixels and {len(mr)} right pixels"
            )
        return Reprojection(np.linalg.norm(pl - ml, axis=1), np.linalg.norm(pr - mr, axis=1))

    # ----------------------------------------------------------------- epipolar
    def epipolar_lines_right(self, uv_left: ArrayLike) -> np.ndarray:
        """Epipolar lines ``F p_L`` of left pixels in the (undistorted) right image.

        Args:
            uv_left: (N, 2) measured left pixels [px] (undistorted first).

        Returns:
            (N, 3) lines ``(a, b, c)`` with ``a^2 + b^2 = 1`` in ideal right pixels.
        """
        return epipolar.epipolar_lines(self.fundamental, self.left.undistort_points(uv_left))

    def epipolar_lines_left(self, uv_right: ArrayLike) -> np.ndarray:
        """Epipolar lines ``F^T p_R`` of right pixels in the (undistorted) left image."""
        return epipolar.epipolar_lines(self.fundamental.T, self.right.undistort_points(uv_right))

    def epipolar_distance(
        self, uv_left: ArrayLike, uv_right: ArrayLike, symmetric: bool = False
    ) -> np.ndarray:
        """Distance of each right pixel to its left pixel's epipolar line [px].

        Args:
            uv_left: (N, 2) left pixels [px].
            uv_right: (N, 2) right pixels [px].
            symmetric: return the mean of the right-image and left-image distances.

        Returns:
            (N,) distances [px] (in undistorted pixels).
        """
        il, ir = self.undistort(uv_left, uv_right)
        if len(il) != len(ir):
            raise CalibrationError(f"{len(il)} left pixels but {len(ir)} right pixels")
        d = epipolar.point_line_distance(epipolar.epipolar_lines(self.fundamental, il), ir)
        if symmetric:
            dl = epipolar.point_line_distance(epipolar.epipolar_lines(self.fundamental.T, ir), il)
            d = 0.5 * (d + dl)
        return d

    def epipolar_distance_matrix(self, uv_left: ArrayLike, uv_right: ArrayLike) -> np.ndarray:
        """All-pairs epipolar distances for contour matching.

        Args:
            uv_left: (N, 2) left pixels [px].
            uv_right: (M, 2) right pixels [px].

        Returns:
            (N, M) distance of right pixel j to the epipolar line of left pixel i [px].
        """
        il, ir = self.undistort(uv_left, uv_right)
        lines = epipolar.epipolar_lines(self.fundamental, il)
        return epipolar.point_line_distance_matrix(lines, ir)

    def rectify(self, alpha: float = 0.0, size: tuple[int, int] | None = None) -> Rectification:
        """Rectifying rotations, projections and remap tables (OpenCV ``stereoRectify``).

        Args:
            alpha: 0 keeps only valid pixels, 1 keeps every source pixel.
            size: rectified image size ``(width, height)`` [px]; default the left's.
        """
        from handbridge.stereo.rectify import rectify

        return rectify(self, alpha=alpha, size=size)

    # ----------------------------------------------------------------- misc
    def allclose(self, other: StereoRig, atol_px: float = 1e-9, atol_m: float = 1e-12) -> bool:
        """Same intrinsics (K within atol_px [px]), R within 1e-12 and T within atol_m [m]."""
        return (
            self.left.allclose(other.left, atol_px)
            and self.right.allclose(other.right, atol_px)
            and bool(np.allclose(self.R, other.R, rtol=0.0, atol=1e-12))
            and bool(np.allclose(self.T, other.T, rtol=0.0, atol=atol_m))
        )

    def to_record(self) -> dict[str, Any]:
        """A JSON-able record (lossless)."""
        return {
            "left": self.left.to_record(),
            "right": self.right.to_record(),
            "R": array_to_record(self.R),
            "T": array_to_record(self.T),
        }

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> StereoRig:
        """Inverse of `to_record`.

        Raises:
            CalibrationError: a record that is not a rig (missing keys, wrong types).
        """
        from handbridge.errors import RecordingError

        if not isinstance(record, dict):
            raise CalibrationError(f"rig record is a {type(record).__name__}, not a mapping")
        try:
            return cls(
                CameraIntrinsics.from_record(record["left"]),
                CameraIntrinsics.from_record(record["right"]),
                array_from_record(record["R"]),
                array_from_record(record["T"]),
            )
        except CalibrationError:
            raise
        except KeyError as exc:
            raise CalibrationError(f"rig record lacks the key {exc.args[0]!r}") from None
        except (TypeError, ValueError, AttributeError, IndexError, RecordingError) as exc:
            raise CalibrationError(f"malformed rig record: {exc}") from None

    def summary(self) -> dict[str, Any]:
        """Plain-number description (what ``handbridge calib show --json`` prints)."""
        return {
            "left": self.left.summary(),
            "right": self.right.summary(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "baseline_m": self.baseline,
            "rotation_deg": rotation_angle_deg(self.R),
            "right_center_m": self.right_center.tolist(),
            "fundamental": self.fundamental.tolist(),
        }

    def __repr__(self) -> str:
        return (
            f"StereoRig(left={self.left!r}, right={self.right!r}, "
            f"baseline={self.baseline:.4f} m, rotation={rotation_angle_deg(self.R):.3f} deg)"
        )


__all__ = [
    "MIN_BASELINE",
    "ROTATION_TOL",
    "Reprojection",
    "StereoRig",
    "check_rotation",
]
