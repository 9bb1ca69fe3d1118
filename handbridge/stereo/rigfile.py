"""Rig files: OpenCV FileStorage (YAML/XML/JSON) and ROS ``camera_info`` YAML pairs.

OpenCV FileStorage keys are those of OpenCV's stereo calibration: ``K1 D1 K2 D2 R T``
(``M1``/``M2`` accepted for the camera matrices, as ``stereo_calib.cpp`` writes them) and
the image size as ``image_width``/``image_height`` (what OpenCV's calibration sample
writes) or ``imageSize: [w, h]``; a right camera of another size adds
``image_width_right``/``image_height_right``. ``E`` and ``F`` are written for the reader's
convenience and ignored on load (they follow from the rest).

Every problem raises `CalibrationError` naming the file and the problem.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from handbridge.errors import CalibrationError
from handbridge.stereo.camera import CameraIntrinsics
from handbridge.stereo.rig import StereoRig, check_rotation

FILESTORAGE_SUFFIXES: tuple[str, ...] = (".yaml", ".yml", ".xml", ".json")
REQUIRED_KEYS: tuple[str, ...] = ("K1", "D1", "K2", "D2", "R", "T")
ROS_KEYS: tuple[str, ...] = (
    "image_width",
    "image_height",
    "camera_matrix",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
)
ROS_DISTORTION_MODELS: tuple[str, ...] = ("plumb_bob", "rational_polynomial")

_T = TypeVar("_T")


def _checked(path: Path, what: str, build: Callable[[], _T]) -> _T:
    """Run ``build``; re-raise a `CalibrationError` prefixed with the path and context."""
    try:
        return build()
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {what}: {exc}") from None


def _existing(path: str | Path) -> Path:
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"rig file not found: {p}")
    return p


# --------------------------------------------------------------------- OpenCV
def load_opencv(path: str | Path) -> StereoRig:
    """Read a stereo rig from an OpenCV FileStorage file (see the module docstring).

    Raises:
        CalibrationError: missing file, unreadable file, missing key, wrong shape, bad
            values (each message names the path and the key).
    """
    import cv2

    p = _existing(path)
    if _looks_like_ros(p):
        raise CalibrationError(
            f"{p}: this is a ROS camera_info file (one camera); read a pair with "
            f"StereoRig.from_ros(left_yaml, right_yaml)"
        )
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        cause = exc.__cause__ or exc
        reason = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise CalibrationError(f"{p}: not a readable OpenCV FileStorage file ({reason})") from None
    try:
        if not fs.isOpened():
            raise CalibrationError(f"{p}: OpenCV cannot open it as FileStorage")

        def node_matrix(names: tuple[str, ...]) -> tuple[str, np.ndarray]:
            for name in names:
                node = fs.getNode(name)
                if not node.empty():
                    break
            else:
                raise CalibrationError(
                    f"{p}: missing key {names[0]!r} (a rig file needs "
                    f"{', '.join(REQUIRED_KEYS)} and image_width/image_height or imageSize)"
                )
            try:
                m = node.mat() if node.isMap() else None
            except cv2.error:
                m = None
            if m is None:
                raise CalibrationError(
                    f"{p}: key {name!r} is not a matrix (want an !!opencv-matrix of numbers; "
                    f"NaN/inf are written .Nan/.Inf)"
                )
            return name, np.asarray(m, dtype=np.float64)

        def matrix(names: tuple[str, ...], shapes: tuple[tuple[int, ...], ...]) -> np.ndarray:
            name, m = node_matrix(names)
            if m.shape not in shapes:
                want = " or ".join(str(s) for s in shapes)
                raise CalibrationError(f"{p}: {name} has shape {m.shape}; want {want}")
            if not np.all(np.isfinite(m)):
                raise CalibrationError(f"{p}: {name} is not finite (NaN or inf): {m.tolist()}")
            return m

        def dist(names: tuple[str, ...]) -> np.ndarray:
            name, m = node_matrix(names)
            if m.ndim != 2 or min(m.shape) > 1:
                raise CalibrationError(f"{p}: {name} has shape {m.shape}; want (1, k) or (k, 1)")
            return m.reshape(-1)

        K1 = matrix(("K1", "M1", "cameraMatrix1"), ((3, 3),))
        D1 = dist(("D1", "distCoeffs1"))
        K2 = matrix(("K2", "M2", "cameraMatrix2"), ((3, 3),))
        D2 = dist(("D2", "distCoeffs2"))
        R = matrix(("R",), ((3, 3),))
        T = matrix(("T",), ((3, 1), (1, 3), (3,)))
        size_left = _opencv_size(fs, p, "")
        size_right = _opencv_size(fs, p, "_right", default=size_left)
    finally:
        fs.release()
    left = _checked(p, "left camera (K1, D1)", lambda: CameraIntrinsics(K1, D1, *size_left))
    right = _checked(p, "right camera (K2, D2)", lambda: CameraIntrinsics(K2, D2, *size_right))
    return _checked(p, "extrinsics (R, T)", lambda: StereoRig(left, right, R, T.reshape(3)))


def _opencv_size(
    fs: Any, p: Path, suffix: str, default: tuple[int, int] | None = None
) -> tuple[int, int]:
    w_node, h_node = fs.getNode(f"image_width{suffix}"), fs.getNode(f"image_height{suffix}")
    if not w_node.empty() and not h_node.empty():
        values = [w_node.real(), h_node.real()]
    elif suffix == "" and not fs.getNode("imageSize").empty():
        node = fs.getNode("imageSize")
        if node.isSeq():
            values = [node.at(i).real() for i in range(node.size())]
        else:
            m = node.mat()
            values = [] if m is None else np.asarray(m, dtype=np.float64).reshape(-1).tolist()
        if len(values) != 2:
            raise CalibrationError(f"{p}: imageSize must be [width, height]; got {values}")
    elif default is not None:
        return default
    else:
        raise CalibrationError(
            f"{p}: missing key 'image_width'/'image_height' (or 'imageSize': [width, height])"
        )
    w, h = values
    if not (np.isfinite(w) and np.isfinite(h) and w == int(w) and h == int(h) and w > 0 < h):
        raise CalibrationError(f"{p}: image size must be positive integers; got {w!r} x {h!r}")
    return int(w), int(h)


def _looks_like_ros(p: Path) -> bool:
    """A YAML mapping with ROS camera_info keys (OpenCV cannot parse PyYAML's output)."""
    if p.suffix.lower() not in (".yaml", ".yml"):
        return False
    import yaml

    try:
        text = p.read_text()
        if text.startswith("%YAML"):
            return False
        doc = yaml.safe_load(text)
    except (yaml.YAMLError, UnicodeDecodeError):
        return False
    return isinstance(doc, dict) and "camera_matrix" in doc


def _dist5(d: np.ndarray) -> np.ndarray:
    """OpenCV writes at least the five plumb-bob coefficients."""
    out = np.zeros(max(5, d.size))
    out[: d.size] = d
    return out


def save_opencv(rig: StereoRig, path: str | Path) -> Path:
    """Write ``rig`` as OpenCV FileStorage; the format follows the suffix.

    Raises:
        CalibrationError: on an unsupported suffix or an unwritable path.
    """
    import cv2

    p = Path(path)
    if p.suffix.lower() not in FILESTORAGE_SUFFIXES:
        raise CalibrationError(
            f"{p}: unsupported rig file suffix {p.suffix!r}; valid: "
            f"{', '.join(FILESTORAGE_SUFFIXES)}"
        )
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    except (cv2.error, SystemError) as exc:
        raise CalibrationError(f"{p}: cannot write ({exc})") from None
    if not fs.isOpened():
        raise CalibrationError(f"{p}: cannot open for writing")
    try:
        fs.write("image_width", rig.left.width)
        fs.write("image_height", rig.left.height)
        if rig.right.size != rig.left.size:
            fs.write("image_width_right", rig.right.width)
            fs.write("image_height_right", rig.right.height)
        fs.write("K1", rig.left.K)
        fs.write("D1", _dist5(rig.left.dist).reshape(1, -1))
        fs.write("K2", rig.right.K)
        fs.write("D2", _dist5(rig.right.dist).reshape(1, -1))
        fs.write("R", rig.R)
        fs.write("T", rig.T.reshape(3, 1))
        fs.write("E", rig.essential)
        fs.write("F", rig.fundamental)
        fs.write("baseline", rig.baseline)
    finally:
        fs.release()
    return p


# --------------------------------------------------------------------- ROS
def _ros_matrix(doc: dict[str, Any], key: str, shape: tuple[int, int], p: Path) -> np.ndarray:
    node = doc.get(key)
    if not isinstance(node, dict) or "data" not in node:
        raise CalibrationError(f"{p}: key {key!r} must be a mapping with rows, cols, data")
    try:
        data = np.asarray(node["data"], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise CalibrationError(f"{p}: {key}.data is not a list of numbers") from None
    rows, cols = node.get("rows", shape[0]), node.get("cols", shape[1])
    if (rows, cols) != shape and not (key == "distortion_coefficients" and rows == 1):
        raise CalibrationError(f"{p}: {key} is {rows}x{cols}; want {shape[0]}x{shape[1]}")
    if data.size != rows * cols:
        raise CalibrationError(
            f"{p}: {key} has {data.size} values but rows x cols = {rows} x {cols}"
        )
    if not np.all(np.isfinite(data)):
        raise CalibrationError(f"{p}: {key} is not finite (NaN or inf): {data.tolist()}")
    return data.reshape(rows, cols)


def _read_ros(path: str | Path) -> tuple[CameraIntrinsics, np.ndarray, np.ndarray, Path]:
    import yaml

    p = _existing(path)
    try:
        doc = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{p}: not valid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise CalibrationError(f"{p}: not a ROS camera_info mapping")
    missing = [k for k in ROS_KEYS if k not in doc]
    if missing:
        raise CalibrationError(
            f"{p}: missing key {missing[0]!r} (a ROS camera_info file needs {', '.join(ROS_KEYS)})"
        )
    model = doc.get("distortion_model", "plumb_bob")
    if model not in ROS_DISTORTION_MODELS:
        raise CalibrationError(
            f"{p}: distortion_model {model!r} is not supported; valid: "
            f"{', '.join(ROS_DISTORTION_MODELS)}"
        )
    K = _ros_matrix(doc, "camera_matrix", (3, 3), p)
    node = doc["distortion_coefficients"]
    n = len(node.get("data", [])) if isinstance(node, dict) else 0
    D = _ros_matrix(doc, "distortion_coefficients", (1, n), p).reshape(-1)
    Rr = _ros_matrix(doc, "rectification_matrix", (3, 3), p)
    P = _ros_matrix(doc, "projection_matrix", (3, 4), p)
    w, h = doc["image_width"], doc["image_height"]
    cam = _checked(p, "camera_matrix", lambda: CameraIntrinsics(K, D, w, h))
    Rr = _checked(p, "rectification_matrix", lambda: check_rotation(Rr, "rectification_matrix"))
    if abs(np.linalg.det(P[:, :3])) < 1e-12:
        raise CalibrationError(f"{p}: projection_matrix has a singular left 3x3 block")
    return cam, Rr, P, p


def load_ros(left_yaml: str | Path, right_yaml: str | Path) -> StereoRig:
    """A rig from two ROS ``camera_info`` YAML files.

    ROS's stereo model: ``R_i`` (rectification_matrix) rotates camera i's frame into the
    common rectified frame orientation and ``P_i = K'_i [I | t_i]`` projects from a
    common rectified frame (``t_right = (-B, 0, 0)`` for a horizontal rig: ``P[0, 3] =
    -fx' B``). Hence ``R = R_right^T R_left`` and ``T = R_right^T (t_right - t_left)``.

    Raises:
        CalibrationError: naming the file and the problem.
    """
    left, R1, P1, pl = _read_ros(left_yaml)
    right, R2, P2, pr = _read_ros(right_yaml)
    t1 = np.linalg.solve(P1[:, :3], P1[:, 3])
    t2 = np.linalg.solve(P2[:, :3], P2[:, 3])
    R = R2.T @ R1
    T = R2.T @ (t2 - t1)
    return _checked(
        pr, f"stereo extrinsics derived with {pl.name}", lambda: StereoRig(left, right, R, T)
    )


def save_ros(
    rig: StereoRig, left_yaml: str | Path, right_yaml: str | Path, alpha: float = 0.0
) -> None:
    """Write ``rig`` as two ROS ``camera_info`` YAML files (rectified with ``alpha``)."""
    import yaml

    rect = rig.rectify(alpha=alpha)
    for path, cam, Rr, P, name in (
        (left_yaml, rig.left, rect.R1, rect.P1, "left"),
        (right_yaml, rig.right, rect.R2, rect.P2, "right"),
    ):
        d = _dist5(cam.dist)
        doc = {
            "image_width": cam.width,
            "image_height": cam.height,
            "camera_name": name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": cam.K.reshape(-1).tolist()},
            "distortion_model": "plumb_bob" if d.size == 5 else "rational_polynomial",
            "distortion_coefficients": {"rows": 1, "cols": d.size, "data": d.tolist()},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": Rr.reshape(-1).tolist()},
            "projection_matrix": {"rows": 3, "cols": 4, "data": P.reshape(-1).tolist()},
        }
        if d.size not in (5, 8):
            raise CalibrationError(
                f"ROS camera_info holds 5 (plumb_bob) or 8 (rational_polynomial) "
                f"coefficients; the {name} camera has {d.size}"
            )
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(yaml.safe_dump(doc, sort_keys=False))


__all__ = [
    "FILESTORAGE_SUFFIXES",
    "REQUIRED_KEYS",
    "ROS_DISTORTION_MODELS",
    "ROS_KEYS",
    "load_opencv",
    "load_ros",
    "save_opencv",
    "save_ros",
]
