"""`CameraIntrinsics`: the pinhole camera with OpenCV's distortion model.

Conventions (OpenCV): camera axes x right, y down, z forward (the optical axis); pixel
coordinates (u, v) with the centre of the top-left pixel at (0, 0); distortion
coefficients in OpenCV's order ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4]]])``.
Units: metres for 3D points, pixels for image points and for ``K``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import CalibrationError
from handbridge.jit import njit
from handbridge.readonly import frozen_array
from handbridge.serial import array_from_record, array_to_record

DIST_LENGTHS: tuple[int, ...] = (0, 4, 5, 8, 12)
"""Supported numbers of distortion coefficients (OpenCV's, without the tilted sensor)."""

_UNDISTORT_ITERATIONS = 20
_UNDISTORT_TOL = 5e-13  # normalised image units; ~5e-10 px for f ~ 1000 px


def as_points(points: ArrayLike, dim: int, name: str) -> np.ndarray:
    """``points`` as a float64 (N, dim) array; a single point (dim,) becomes (1, dim).

    Raises:
        CalibrationError: when the shape is not (N, dim) or (dim,).
    """
    a = np.asarray(points, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == dim:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != dim:
        raise CalibrationError(f"{name} must have shape (N, {dim}); got {np.shape(points)}")
    return a


@njit
def distort_point(x: float, y: float, dist: np.ndarray) -> tuple[float, float]:
    """OpenCV's lens model on one normalised point (x, y) = (X/Z, Y/Z) [1]: radial
    (k1..k6, rational), tangential (p1, p2) and thin prism (s1..s4) terms, ``dist`` the
    12 coefficients in OpenCV's order (k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4).
    The one implementation of the model: `Camera.distort_normalized` and the compiled
    projections (the silhouette fit's) call it."""
    k1, k2, p1, p2, k3, k4 = dist[0], dist[1], dist[2], dist[3], dist[4], dist[5]
    k5, k6, s1, s2, s3, s4 = dist[6], dist[7], dist[8], dist[9], dist[10], dist[11]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    return xd, yd


@njit
def _distort_rows(p: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """`distort_point` on every row of (N, 2) normalised points."""
    out = np.empty_like(p)
    for i in range(len(p)):
        out[i, 0], out[i, 1] = distort_point(p[i, 0], p[i, 1], dist)
    return out


@njit
def pinhole_pixels(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) [px] the pixels of points ``X`` (N, 3) [m] through a camera matrix ``K``
    (3, 3) without distortion; NaN rows for Z <= 0 (`CameraIntrinsics.project`'s numpy
    operations, in its order)."""
    out = np.empty((len(X), 2))
    for i in range(len(X)):
        z = X[i, 2] if X[i, 2] > 0 else np.nan
        out[i, 0] = K[0, 0] * (X[i, 0] / z) + K[0, 2]
        out[i, 1] = K[1, 1] * (X[i, 1] / z) + K[1, 2]
    return out


@njit
def _pinhole_normalized(uv: np.ndarray, k_inv: np.ndarray) -> np.ndarray:
    """(N, 2) normalised coordinates of pixels ``uv`` (N, 2) [px] through the inverse
    camera matrix ``k_inv`` (3, 3) (no distortion)."""
    out = np.empty((len(uv), 2))
    for i in range(len(uv)):
        out[i, 0] = k_inv[0, 0] * uv[i, 0] + k_inv[0, 2]
        out[i, 1] = k_inv[1, 1] * uv[i, 1] + k_inv[1, 2]
    return out


IMAGE_SIZE_RANGE: tuple[int, int] = (8, 32768)
"""Plausible image width and height [px]."""
FOCAL_RANGE: tuple[float, float] = (0.02, 100.0)
"""Plausible focal length, as a multiple of the larger image side (fields of view of about
178 to 0.6 degrees)."""


@dataclass(frozen=True, eq=False)
class CameraIntrinsics:
    """Intrinsic calibration of one camera.

    Attributes:
        K: (3, 3) camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px] (no skew,
            as in OpenCV's model).
        dist: (k,) distortion coefficients in OpenCV order, k in `DIST_LENGTHS`
            (empty: no distortion).
        width: image width [px].
        height: image height [px].

    Raises:
        CalibrationError: on a malformed K (shape, non-finite, non-positive focal
            length, bottom row not ``[0, 0, 1]``), an unsupported number of distortion
            coefficients, or a non-positive image size.
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise CalibrationError(f"camera matrix K has shape {K.shape}; want (3, 3)")
        if not np.all(np.isfinite(K)):
            raise CalibrationError(f"camera matrix K is not finite: {K.tolist()}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CalibrationError(
                f"focal length must be > 0 px; got fx = {K[0, 0]:g}, fy = {K[1, 1]:g}"
            )
        if not np.allclose(K[1, 0], 0) or not np.allclose(K[2], [0.0, 0.0, 1.0]):
            raise CalibrationError(
                f"camera matrix K must be upper triangular with last row [0, 0, 1]; "
                f"got {K.tolist()}"
            )
        if abs(K[0, 1]) > 1e-9 * K[0, 0]:
            raise CalibrationError(
                f"camera matrix K has skew K[0, 1] = {K[0, 1]:g}; OpenCV's camera model "
                f"(and so this one) has none: want 0"
            )
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if dist.size not in DIST_LENGTHS:
            raise CalibrationError(
                f"{dist.size} distortion coefficients; valid counts: "
                f"{', '.join(map(str, DIST_LENGTHS))} (OpenCV order k1 k2 p1 p2 k3 ...)"
            )
        if not np.all(np.isfinite(dist)):
            raise CalibrationError(f"distortion coefficients are not finite: {dist.tolist()}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
                raise CalibrationError(f"image {name} must be a positive integer; got {value!r}")
            lo, hi = IMAGE_SIZE_RANGE
            if not lo <= value <= hi:
                raise CalibrationError(f"image {name} {value} px is implausible; want {lo}-{hi} px")
        side = max(int(self.width), int(self.height))
        lo_f, hi_f = FOCAL_RANGE
        for name, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
            if not lo_f * side <= f <= hi_f * side:
                raise CalibrationError(
                    f"focal length {name} = {f:.6g} px is implausible for a {self.width}x"
                    f"{self.height} image; want {lo_f * side:.4g}-{hi_f * side:.4g} px "
                    f"({lo_f}-{hi_f} x the larger image side)"
                )
        for name, c, n in (("cx", K[0, 2], self.width), ("cy", K[1, 2], self.height)):
            if not -n <= c <= 2 * n:
                raise CalibrationError(
                    f"principal point {name} = {c:.6g} px lies far outside the {n} px image"
                )
        K = K.copy()
        K[0, 1] = K[1, 0] = K[2, 0] = K[2, 1] = 0.0
        K[2, 2] = 1.0
        object.__setattr__(self, "K", frozen_array(K, None, "K"))
        if not np.any(dist):
            dist = np.zeros(0)
        object.__setattr__(self, "dist", frozen_array(dist, None, "dist"))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> CameraIntrinsics:
        """An ideal camera from its vertical field of view (as MuJoCo's ``fovy``).

        f = (H/2) / tan(fovy/2) [px] in x and y; principal point (W/2 - 0.5, H/2 - 0.5);
        no distortion.

        Raises:
            CalibrationError: when fovy is not inside (0, 180) deg.
        """
        if not 0.0 < fovy_deg < 180.0:
            raise CalibrationError(f"fovy must be inside (0, 180) deg; got {fovy_deg!r}")
        f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
        K = np.array([[f, 0.0, width / 2.0 - 0.5], [0.0, f, height / 2.0 - 0.5], [0, 0, 1.0]])
        return cls(K, np.zeros(0), width, height)

    # ----------------------------------------------------------------- properties
    @property
    def fx(self) -> float:
        """Focal length along x [px]."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along y [px]."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x [px]."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y [px]."""
        return float(self.K[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """Image size ``(width, height)`` [px], as OpenCV takes it."""
        return (self.width, self.height)

    @property
    def has_distortion(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return self.dist.size > 0

    @property
    def K_inv(self) -> np.ndarray:
        """(3, 3) inverse camera matrix [1/px] (read-only, computed on first use)."""
        k_inv: np.ndarray | None = self.__dict__.get("_k_inv")
        if k_inv is None:
            fx, fy, cx, cy = self.fx, self.fy, self.cx, self.cy
            k_inv = np.array(
                [[1.0 / fx, 0.0, -cx / fx], [0.0, 1.0 / fy, -cy / fy], [0.0, 0.0, 1.0]]
            )
            k_inv = frozen_array(k_inv, None, "K_inv")
            object.__setattr__(self, "_k_inv", k_inv)
        return k_inv

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Approximate (horizontal, vertical) field of view [deg], ignoring distortion."""
        return (
            math.degrees(2 * math.atan(self.width / (2 * self.fx))),
            math.degrees(2 * math.atan(self.height / (2 * self.fy))),
        )

    # ----------------------------------------------------------------- distortion
    def _dist12(self) -> np.ndarray:
        d = np.zeros(12)
        d[: self.dist.size] = self.dist
        return d

    def distort_normalized(self, xy: ArrayLike) -> np.ndarray:
        """Apply the distortion model to normalised image points.

        Args:
            xy: (N, 2) ideal normalised coordinates (X/Z, Y/Z) [1].

        Returns:
            (N, 2) distorted normalised coordinates [1].
        """
        p = as_points(xy, 2, "xy")
        if not self.has_distortion:
            return p.copy()
        return _distort_rows(np.ascontiguousarray(p, dtype=np.float64), self._dist12())

    def normalized_to_pixels(self, xy: ArrayLike, distort: bool = True) -> np.ndarray:
        """Pixels of normalised image points; ``distort`` applies the lens model first.

        Args:
            xy: (N, 2) normalised coordinates [1].
            distort: apply the distortion (True) or map ideal coordinates through K only.

        Returns:
            (N, 2) pixel coordinates [px].
        """
        p = self.distort_normalized(xy) if distort else as_points(xy, 2, "xy")
        K = self.K
        u = K[0, 0] * p[:, 0] + K[0, 2]
        v = K[1, 1] * p[:, 1] + K[1, 2]
        return np.stack([u, v], axis=1)

    def pixels_to_normalized(self, uv: ArrayLike, undistort: bool = True) -> np.ndarray:
        """Normalised ideal coordinates (X/Z, Y/Z) of pixels (inverse of the lens model).

        The inverse distortion is solved per point by Newton's method to ~1e-13 in
        normalised units, starting from OpenCV's iterative estimate.

        Args:
            uv: (N, 2) pixel coordinates in the (distorted) image [px].
            undistort: invert the distortion (True), or only K.

        Returns:
            (N, 2) normalised coordinates [1]; NaN where the inversion did not converge.
        """
        p = as_points(uv, 2, "uv")
        Ki = self.K_inv
        if not undistort or not self.has_distortion:
            return _pinhole_normalized(np.ascontiguousarray(p), Ki)
        xd = np.stack(
            [Ki[0, 0] * p[:, 0] + Ki[0, 2], Ki[1, 1] * p[:, 1] + Ki[1, 2]],
            axis=1,
        )
        if not undistort or not self.has_distortion or len(p) == 0:
            return xd
        import cv2

        start = cv2.undistortPoints(
            p.reshape(-1, 1, 2),
            self.K,
            self.dist,
            criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-10),
        ).reshape(-1, 2)
        return self._newton_undistort(xd, np.asarray(start, dtype=np.float64))

    def _newton_undistort(self, xd: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Solve distort(x) = xd for x by Newton steps with a finite-difference Jacobian.

        Only points not yet converged are iterated (usually none: OpenCV's start is
        within ~1e-13 already).
        """
        x = np.where(np.isfinite(x), x, xd)
        h = 1e-7
        ex = np.array([h, 0.0])
        ey = np.array([0.0, h])
        r = self.distort_normalized(x) - xd
        for _ in range(_UNDISTORT_ITERATIONS):
            todo = np.flatnonzero(~(np.max(np.abs(r), axis=1) < _UNDISTORT_TOL))
            if todo.size == 0:
                break
            xt, rt = x[todo], r[todo]
            jx = (self.distort_normalized(xt + ex) - self.distort_normalized(xt - ex)) / (2 * h)
            jy = (self.distort_normalized(xt + ey) - self.distort_normalized(xt - ey)) / (2 * h)
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                det = np.where(np.abs(det) > 1e-12, det, np.nan)
                dx = (jy[:, 1] * rt[:, 0] - jy[:, 0] * rt[:, 1]) / det
                dy = (-jx[:, 1] * rt[:, 0] + jx[:, 0] * rt[:, 1]) / det
            x[todo] = xt - np.stack([dx, dy], axis=1)
            r[todo] = self.distort_normalized(x[todo]) - xd[todo]
        bad = ~(np.max(np.abs(r), axis=1) < 1e-9)
        x[bad] = np.nan
        return x

    # ----------------------------------------------------------------- points
    def project(self, X_cam: ArrayLike) -> np.ndarray:
        """Project 3D points in this camera's frame to pixels, with distortion.

        Args:
            X_cam: (N, 3) points in the camera frame [m] (OpenCV axes).

        Returns:
            (N, 2) pixel coordinates [px]; NaN rows for points with Z <= 0 (behind the
            camera).
        """
        X = as_points(X_cam, 3, "X_cam")
        if not self.has_distortion:
            return pinhole_pixels(np.ascontiguousarray(X), self.K)
        z = X[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = X[:, :2] / np.where(z > 0, z, np.nan)[:, None]
        return self.normalized_to_pixels(xy)

    def undistort_points(self, uv: ArrayLike) -> np.ndarray:
        """Ideal (distortion-free) pixel coordinates of measured pixels, same K.

        Args:
            uv: (N, 2) measured pixels [px].

        Returns:
            (N, 2) pixels of the ideal pinhole camera with this K [px]; with no
            distortion, a copy of ``uv``.
        """
        return self.normalized_to_pixels(self.pixels_to_normalized(uv), distort=False)

    def rays(self, uv: ArrayLike) -> np.ndarray:
        """Unit viewing rays of pixels in the camera frame.

        Args:
            uv: (N, 2) measured pixels [px].

        Returns:
            (N, 3) unit direction vectors (z > 0) [1].
        """
        xy = self.pixels_to_normalized(uv)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def in_image(self, uv: ArrayLike, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: pixels inside the image, at least ``margin`` [px] from the border."""
        p = as_points(uv, 2, "uv")
        lo = -0.5 + margin
        return (
            (p[:, 0] >= lo)
            & (p[:, 1] >= lo)
            & (p[:, 0] <= self.width - 0.5 - margin)
            & (p[:, 1] <= self.height - 0.5 - margin)
        )

    def undistort_image(self, image: np.ndarray) -> np.ndarray:
        """The image as the ideal pinhole camera with the same K would see it."""
        if not self.has_distortion:
            return np.array(image, copy=True)
        import cv2

        return np.asarray(cv2.undistort(image, self.K, self.dist))

    # ----------------------------------------------------------------- misc
    def scaled(self, factor: float) -> CameraIntrinsics:
        """The same camera with the image resized by ``factor`` (pixel-centre aware).

        Raises:
            CalibrationError: when the factor is not positive or the size is not integral.
        """
        w, h = self.width * factor, self.height * factor
        if factor <= 0 or abs(w - round(w)) > 1e-9 or abs(h - round(h)) > 1e-9:
            raise CalibrationError(
                f"scale factor {factor!r} must be > 0 and give an integral image size "
                f"(from {self.width}x{self.height})"
            )
        K = self.K.copy()
        K[:2, :2] *= factor
        K[:2, 2] = (K[:2, 2] + 0.5) * factor - 0.5
        return CameraIntrinsics(K, self.dist, round(w), round(h))

    def allclose(self, other: CameraIntrinsics, atol_px: float = 1e-9) -> bool:
        """Same image size, K within ``atol_px`` [px] and equal distortion (to 1e-12)."""
        d1, d2 = self._dist12(), other._dist12()
        return (
            self.size == other.size
            and bool(np.allclose(self.K, other.K, rtol=0.0, atol=atol_px))
            and bool(np.allclose(d1, d2, rtol=0.0, atol=1e-12))
        )

    def to_record(self) -> dict[str, Any]:
        """A JSON-able record (lossless)."""
        return {
            "K": array_to_record(self.K),
            "dist": array_to_record(self.dist),
            "width": self.width,
            "height": self.height,
        }

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> CameraIntrinsics:
        """Inverse of `to_record`."""
        return cls(
            array_from_record(record["K"]),
            array_from_record(record["dist"]),
            int(record["width"]),
            int(record["height"]),
        )

    def summary(self) -> dict[str, Any]:
        """Plain-number description (for ``calib show --json``)."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "dist": self.dist.tolist(),
            "fov_deg": list(self.fov_deg),
        }

    def __repr__(self) -> str:
        return (
            f"CameraIntrinsics({self.width}x{self.height}, fx={self.fx:.2f}, fy={self.fy:.2f}, "
            f"cx={self.cx:.2f}, cy={self.cy:.2f}, dist={np.round(self.dist, 5).tolist()})"
        )


__all__ = [
    "DIST_LENGTHS",
    "FOCAL_RANGE",
    "IMAGE_SIZE_RANGE",
    "CameraIntrinsics",
    "as_points",
    "pinhole_pixels",
]
