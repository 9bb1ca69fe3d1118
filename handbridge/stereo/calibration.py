"""Stereo calibration from chessboard image pairs (OpenCV's pipeline, made checkable).

Steps: chessboard corners in every image (``findChessboardCorners`` + ``cornerSubPix``);
each camera's intrinsics from every image in which that camera saw the board
(``calibrateCamera``); then R, T from the pairs where both did (``stereoCalibrate`` with
the intrinsics fixed). A pair whose corners were found in a reversed order in one image
(OpenCV may start from either end of a board) is repaired, or rejected when the two
views cannot be made consistent. Units: the square size sets the metric scale [m];
errors are RMS reprojection distances [px].
"""

from __future__ import annotations

import glob as globlib
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import CalibrationError
from handbridge.stereo.camera import CameraIntrinsics
from handbridge.stereo.rig import StereoRig
from handbridge.transforms import rotation_angle_deg

log = logging.getLogger(__name__)

IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")
MIN_PAIRS = 3
"""Fewest usable pairs a stereo calibration accepts."""

_CONSISTENT_DEG = 10.0  # per-view relative rotations within this agree with the consensus


@dataclass(frozen=True)
class Chessboard:
    """A planar chessboard target.

    Attributes:
        cols: inner corners along a board row (OpenCV's pattern width), >= 2.
        rows: inner corners along a board column (pattern height), >= 2.
        square: side of one square [m], > 0.
    """

    cols: int = 9
    rows: int = 6
    square: float = 0.025

    def __post_init__(self) -> None:
        if self.cols < 2 or self.rows < 2:
            raise CalibrationError(
                f"a chessboard needs >= 2 inner corners each way; got {self.cols}x{self.rows}"
            )
        if not self.square > 0:
            raise CalibrationError(f"chessboard square size must be > 0 m; got {self.square!r}")

    @classmethod
    def parse(cls, spec: str, square: float = 0.025) -> Chessboard:
        """A board from ``"COLSxROWS"`` inner corners (``"9x6"``) and the square [m].

        Raises:
            CalibrationError: when the spec is not of the form ``9x6``.
        """
        m = re.fullmatch(r"\s*(\d+)\s*[xX*]\s*(\d+)\s*", spec)
        if not m:
            raise CalibrationError(
                f"board spec {spec!r} must be COLSxROWS inner corners, e.g. '9x6'"
            )
        return cls(int(m.group(1)), int(m.group(2)), float(square))

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)`` as OpenCV's ``patternSize``."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        """Number of inner corners."""
        return self.cols * self.rows

    def object_points(self) -> np.ndarray:
        """(cols*rows, 3) corner positions on the board plane z = 0 [m], OpenCV's order."""
        grid = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2)
        pts = np.zeros((self.n_corners, 3))
        pts[:, :2] = grid * self.square
        return pts


class StereoCalibration(NamedTuple):
    """The result of a stereo calibration.

    Attributes:
        rig: the calibrated rig.
        rms_left: RMS reprojection error of the left camera's own calibration [px].
        rms_right: the same for the right camera [px].
        rms_stereo: RMS over both images of the stereo calibration [px].
        used: names of the pairs used for the stereo extrinsics.
        rejected: ``(name, reason)`` of every pair left out of the extrinsics.
        per_view_rms: (len(used), 2) stereo RMS per pair, left and right [px].
        views_left: number of left images used for the left intrinsics.
        views_right: number of right images used for the right intrinsics.
    """

    rig: StereoRig
    rms_left: float
    rms_right: float
    rms_stereo: float
    used: tuple[str, ...]
    rejected: tuple[tuple[str, str], ...]
    per_view_rms: np.ndarray
    views_left: int
    views_right: int

    def summary(self) -> dict[str, Any]:
        """Plain numbers for printing or JSON."""
        return {
            "rms_left_px": self.rms_left,
            "rms_right_px": self.rms_right,
            "rms_stereo_px": self.rms_stereo,
            "pairs_used": len(self.used),
            "pairs_rejected": [{"pair": n, "reason": r} for n, r in self.rejected],
            "views_left": self.views_left,
            "views_right": self.views_right,
            "baseline_m": self.rig.baseline,
            "rotation_deg": rotation_angle_deg(self.rig.R),
        }


# --------------------------------------------------------------------- corners
def _gray(image: ArrayLike | str | Path) -> np.ndarray:
    import cv2

    if isinstance(image, str | Path):
        img = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise CalibrationError(f"cannot read image {image}")
        return np.asarray(img)
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 3:
        return np.asarray(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY))
    if a.ndim == 2:
        return a
    raise CalibrationError(f"image must be (H, W) gray or (H, W, 3) BGR; got shape {a.shape}")


def find_chessboard(
    image: ArrayLike | str | Path, board: Chessboard, window: int | None = None
) -> np.ndarray | None:
    """Sub-pixel chessboard corners of one image, or None when the board is not found.

    Args:
        image: (H, W) gray or (H, W, 3) BGR image, or an image path.
        board: the target.
        window: half-size of the ``cornerSubPix`` search window [px]; default 11 (as
            OpenCV's samples), shrunk to 40 % of the smallest corner spacing so the
            window never reaches a neighbouring corner.

    Returns:
        (cols*rows, 2) corners [px] in OpenCV's order, or None.
    """
    import cv2

    gray = _gray(image)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
    if not found or corners is None or len(corners) != board.n_corners:
        return None
    c = corners.reshape(board.rows, board.cols, 2).astype(np.float64)
    spacing = min(
        float(np.linalg.norm(np.diff(c, axis=0), axis=2).min()),
        float(np.linalg.norm(np.diff(c, axis=1), axis=2).min()),
    )
    half = window if window is not None else int(np.clip(0.4 * spacing, 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-4)
    refined = cv2.cornerSubPix(gray, corners.astype(np.float32), (half, half), (-1, -1), criteria)
    return np.asarray(refined, dtype=np.float64).reshape(-1, 2)


# --------------------------------------------------------------------- pairs
def pair_files(
    pairs_dir: str | Path | None = None,
    left_glob: str | None = None,
    right_glob: str | None = None,
) -> list[tuple[Path, Path]]:
    """Image pairs from a folder (``left*``/``right*`` with equal suffixes) or two globs.

    With ``pairs_dir``: every image ``left<S>`` pairs with ``right<S>`` (e.g.
    ``left01.jpg`` with ``right01.jpg``). With globs: both sorted, paired in order.

    Raises:
        CalibrationError: no images, unmatched names, or unequal glob counts.
    """
    if pairs_dir is not None:
        d = Path(pairs_dir)
        if not d.is_dir():
            raise CalibrationError(f"pairs folder not found: {d}")
        files = {p.name: p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES}
        lefts = sorted(n for n in files if n.lower().startswith("left"))
        rights = {n[5:]: files[n] for n in files if n.lower().startswith("right")}
        pairs = []
        unmatched = []
        for n in lefts:
            r = rights.pop(n[4:], None)
            if r is None:
                unmatched.append(n)
            else:
                pairs.append((files[n], r))
        unmatched += [p.name for p in rights.values()]
        if unmatched:
            raise CalibrationError(
                f"{d}: images without a partner: {', '.join(sorted(unmatched))} "
                f"(want left<S> with right<S>, e.g. left01.jpg and right01.jpg)"
            )
        if not pairs:
            raise CalibrationError(
                f"{d}: no left*/right* image pairs ({', '.join(IMAGE_SUFFIXES)})"
            )
        return pairs
    if left_glob is None or right_glob is None:
        raise CalibrationError("give a pairs folder, or both a left glob and a right glob")
    ls = sorted(Path(p) for p in globlib.glob(left_glob))
    rs = sorted(Path(p) for p in globlib.glob(right_glob))
    if not ls or len(ls) != len(rs):
        raise CalibrationError(
            f"left glob {left_glob!r} matches {len(ls)} files, right glob {right_glob!r} "
            f"matches {len(rs)}; want the same non-zero number"
        )
    return list(zip(ls, rs, strict=True))


# --------------------------------------------------------------------- calibration
def _calibrate_camera(
    obj: list[np.ndarray], img: list[np.ndarray], size: tuple[int, int], flags: int, side: str
) -> tuple[CameraIntrinsics, float]:
    import cv2

    if len(img) < MIN_PAIRS:
        raise CalibrationError(
            f"the board was found in only {len(img)} {side} images; need >= {MIN_PAIRS}"
        )
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-12)
    rms, K, D, _, _ = cv2.calibrateCamera(
        [o.astype(np.float32) for o in obj],
        [i.astype(np.float32).reshape(-1, 1, 2) for i in img],
        size,
        None,
        None,
        flags=flags,
        criteria=criteria,
    )
    return CameraIntrinsics(K, np.asarray(D).reshape(-1), *size), float(rms)


def _view_rotation(obj: np.ndarray, uv: np.ndarray, cam: CameraIntrinsics) -> np.ndarray | None:
    import cv2

    ok, rvec, _ = cv2.solvePnP(obj, uv.reshape(-1, 1, 2), cam.K, cam.dist)
    return np.asarray(cv2.Rodrigues(rvec)[0]) if ok else None


def _consistent_order(
    obj: np.ndarray,
    left: list[np.ndarray],
    right: list[np.ndarray],
    cam_l: CameraIntrinsics,
    cam_r: CameraIntrinsics,
) -> list[np.ndarray | None]:
    """Right corners re-ordered to match the left, or None where no order is consistent.

    Each pair gives a left-to-right rotation ``R_r R_l^T`` from the two board poses; the
    consensus is the view that most others agree with (within 10 deg). An outlier is
    retried with its right corners reversed (a board detected from the other end).
    """
    rl = [_view_rotation(obj, u, cam_l) for u in left]
    rr = [_view_rotation(obj, u, cam_r) for u in right]
    rel = [
        a @ b.T if a is not None and b is not None else None for a, b in zip(rr, rl, strict=True)
    ]
    valid = {i: r for i, r in enumerate(rel) if r is not None}
    if not valid:
        return [None] * len(left)

    def agree(i: int) -> int:
        return sum(rotation_angle_deg(valid[i].T @ rj) < _CONSISTENT_DEG for rj in valid.values())

    ref = valid[max(valid, key=agree)]
    out: list[np.ndarray | None] = []
    for i, uv in enumerate(right):
        r = valid.get(i)
        if r is not None and rotation_angle_deg(ref.T @ r) < _CONSISTENT_DEG:
            out.append(uv)
            continue
        flipped = uv[::-1].copy()
        rf = _view_rotation(obj, flipped, cam_r)
        rlf = rl[i]
        if (
            rf is not None
            and rlf is not None
            and rotation_angle_deg(ref.T @ rf @ rlf.T) < _CONSISTENT_DEG
        ):
            out.append(flipped)
        else:
            out.append(None)
    return out


def calibrate_from_corners(
    board: Chessboard,
    corners_left: Sequence[np.ndarray | None],
    corners_right: Sequence[np.ndarray | None],
    size_left: tuple[int, int],
    size_right: tuple[int, int] | None = None,
    names: Sequence[str] | None = None,
    camera_flags: int = 0,
) -> StereoCalibration:
    """Calibrate a rig from detected corners (None where the board was not found).

    Args:
        board: the target (sets the metric scale).
        corners_left: per pair, (cols*rows, 2) left corners [px] or None.
        corners_right: per pair, right corners [px] or None.
        size_left: left image size ``(width, height)`` [px].
        size_right: right image size [px]; default ``size_left``.
        names: a name per pair for the report; default ``pair0``, ``pair1``, ...
        camera_flags: OpenCV ``calibrateCamera`` flags (e.g. ``cv2.CALIB_FIX_K3``).

    Raises:
        CalibrationError: fewer than `MIN_PAIRS` usable views or pairs, or corners of
            the wrong shape.
    """
    import cv2

    n = len(corners_left)
    if len(corners_right) != n:
        raise CalibrationError(f"{n} left corner sets but {len(corners_right)} right ones")
    names = list(names) if names is not None else [f"pair{i}" for i in range(n)]
    if len(names) != n:
        raise CalibrationError(f"{len(names)} names for {n} pairs")
    size_right = size_right or size_left
    obj = board.object_points()
    for side, sets in (("left", corners_left), ("right", corners_right)):
        for name, c in zip(names, sets, strict=True):
            if c is not None and np.shape(c) != (board.n_corners, 2):
                raise CalibrationError(
                    f"{side} corners of {name} have shape {np.shape(c)}; "
                    f"want ({board.n_corners}, 2)"
                )
    ls = [np.asarray(c, dtype=np.float64) for c in corners_left if c is not None]
    rs = [np.asarray(c, dtype=np.float64) for c in corners_right if c is not None]
    cam_l, rms_l = _calibrate_camera([obj] * len(ls), ls, size_left, camera_flags, "left")
    cam_r, rms_r = _calibrate_camera([obj] * len(rs), rs, size_right, camera_flags, "right")

    rejected: list[tuple[str, str]] = []
    both: list[int] = []
    for i in range(n):
        cl, cr = corners_left[i], corners_right[i]
        if cl is None and cr is None:
            rejected.append((names[i], "board not found in either image"))
        elif cl is None:
            rejected.append((names[i], "board not found in the left image"))
        elif cr is None:
            rejected.append((names[i], "board not found in the right image"))
        else:
            both.append(i)
    left_pts = [np.asarray(corners_left[i], dtype=np.float64) for i in both]
    right_raw = [np.asarray(corners_right[i], dtype=np.float64) for i in both]
    right_fixed = _consistent_order(obj, left_pts, right_raw, cam_l, cam_r)
    used: list[int] = []
    L: list[np.ndarray] = []
    Rt: list[np.ndarray] = []
    for i, lp, rp in zip(both, left_pts, right_fixed, strict=True):
        if rp is None:
            rejected.append((names[i], "left and right board poses disagree (corner order)"))
            continue
        used.append(i)
        L.append(lp)
        Rt.append(rp)
    if len(used) < MIN_PAIRS:
        raise CalibrationError(
            f"only {len(used)} pairs show the board in both images; need >= {MIN_PAIRS} "
            f"(rejected: {'; '.join(f'{a}: {b}' for a, b in rejected)})"
        )
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-12)
    res = cv2.stereoCalibrateExtended(  # type: ignore[call-overload]
        [obj.astype(np.float32)] * len(used),
        [p.astype(np.float32).reshape(-1, 1, 2) for p in L],
        [p.astype(np.float32).reshape(-1, 1, 2) for p in Rt],
        cam_l.K.copy(),
        _cv_dist(cam_l),
        cam_r.K.copy(),
        _cv_dist(cam_r),
        size_left,
        None,
        None,
        flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=criteria,
    )
    rms_s, R, T, per_view = float(res[0]), res[5], res[6], res[11]
    rig = StereoRig(cam_l, cam_r, np.asarray(R), np.asarray(T).reshape(3))
    log.info(
        "stereo calibration: %d pairs, rms left %.3f right %.3f stereo %.3f px",
        len(used),
        rms_l,
        rms_r,
        rms_s,
    )
    return StereoCalibration(
        rig,
        rms_l,
        rms_r,
        rms_s,
        tuple(names[i] for i in used),
        tuple(rejected),
        np.asarray(per_view, dtype=np.float64).reshape(len(used), 2),
        len(ls),
        len(rs),
    )


def _cv_dist(cam: CameraIntrinsics) -> np.ndarray:
    d = np.zeros(max(5, cam.dist.size))
    d[: cam.dist.size] = cam.dist
    return d


def calibrate_stereo(
    pairs: Sequence[tuple[ArrayLike | str | Path, ArrayLike | str | Path]],
    board: Chessboard,
    names: Sequence[str] | None = None,
    camera_flags: int = 0,
) -> StereoCalibration:
    """Calibrate a rig from chessboard image pairs (paths or arrays).

    Args:
        pairs: ``(left, right)`` images per pair: paths, (H, W) gray or (H, W, 3) BGR.
        board: the target; its square size sets the metric scale [m].
        names: a name per pair for the report (default: the left file name or pairN).
        camera_flags: OpenCV ``calibrateCamera`` flags.

    Raises:
        CalibrationError: unreadable images, images of differing sizes within one
            camera, or too few usable pairs.
    """
    if names is None:
        names = [
            Path(a).name if isinstance(a, str | Path) else f"pair{i}"
            for i, (a, _) in enumerate(pairs)
        ]
    corners_l: list[np.ndarray | None] = []
    corners_r: list[np.ndarray | None] = []
    sizes: dict[str, set[tuple[int, int]]] = {"left": set(), "right": set()}
    for left, right in pairs:
        for side, img, out in (("left", left, corners_l), ("right", right, corners_r)):
            gray = _gray(img)
            sizes[side].add((gray.shape[1], gray.shape[0]))
            out.append(find_chessboard(gray, board))
    for side, s in sizes.items():
        if len(s) > 1:
            raise CalibrationError(f"{side} images differ in size: {sorted(s)}")
    if not pairs:
        raise CalibrationError(f"no image pairs given; need >= {MIN_PAIRS}")
    (size_l,), (size_r,) = sizes["left"], sizes["right"]
    return calibrate_from_corners(
        board, corners_l, corners_r, size_l, size_r, names=names, camera_flags=camera_flags
    )


__all__ = [
    "IMAGE_SUFFIXES",
    "MIN_PAIRS",
    "Chessboard",
    "StereoCalibration",
    "calibrate_from_corners",
    "calibrate_stereo",
    "find_chessboard",
    "pair_files",
]
