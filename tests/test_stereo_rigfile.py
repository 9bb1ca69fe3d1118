"""Rig files: OpenCV FileStorage and ROS camera_info round trips; every bad file is named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from handbridge.errors import CalibrationError
from handbridge.stereo import StereoRig, build_default_rig, build_thesis_rig

MAT = "!!opencv-matrix\n  rows: {r}\n  cols: {c}\n  dt: d\n  data: [{d}]\n"


def _mat(a: np.ndarray | list[list[float]]) -> str:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    # OpenCV spells non-finite numbers .Nan / .Inf
    d = ", ".join(repr(float(x)) if np.isfinite(x) else ".Nan" for x in a.ravel())
    return MAT.format(r=a.shape[0], c=a.shape[1], d=d)


def _write(path: Path, **entries: object) -> Path:
    lines = ["%YAML:1.0", "---"]
    for key, value in entries.items():
        if isinstance(value, str | int | float):
            lines.append(f"{key}: {value}")
        else:
            lines.append(f"{key}: {_mat(value)}")  # type: ignore[arg-type]
    path.write_text("\n".join(lines) + "\n")
    return path


def _good() -> dict[str, object]:
    K = [[415.7, 0, 319.5], [0, 415.7, 239.5], [0, 0, 1]]
    return {
        "image_width": 640,
        "image_height": 480,
        "K1": K,
        "D1": [[0.0, 0, 0, 0, 0]],
        "K2": K,
        "D2": [[0.0, 0, 0, 0, 0]],
        "R": np.eye(3),
        "T": [[-0.12], [0.0], [0.0]],
    }


@pytest.mark.parametrize("suffix", [".yaml", ".yml", ".xml", ".json"])
def test_opencv_round_trip_is_exact(suffix: str, tmp_path: Path) -> None:
    rig = build_thesis_rig()
    path = rig.save(tmp_path / f"rig{suffix}")
    back = StereoRig.load(path)
    assert back.allclose(rig, atol_px=0.0, atol_m=0.0)


def test_handwritten_file_and_key_variants(tmp_path: Path) -> None:
    entries = _good()
    rig = StereoRig.load(_write(tmp_path / "a.yaml", **entries))
    assert rig.left.size == (640, 480) and rig.baseline == pytest.approx(0.12)
    # OpenCV's stereo_calib sample names the camera matrices M1/M2; imageSize as a list
    del entries["image_width"], entries["image_height"]
    entries["M1"] = entries.pop("K1")
    entries["M2"] = entries.pop("K2")
    entries["imageSize"] = "[ 640, 480 ]"
    rig2 = StereoRig.load(_write(tmp_path / "b.yaml", **entries))
    assert rig2.allclose(rig)


def test_right_camera_of_another_size(tmp_path: Path) -> None:
    from handbridge.stereo import CameraIntrinsics

    left = CameraIntrinsics.from_fovy(60, 640, 480)
    right = CameraIntrinsics.from_fovy(60, 320, 240)
    rig = StereoRig.parallel(left, 0.1, right=right)
    back = StereoRig.load(rig.save(tmp_path / "r.yaml"))
    assert back.right.size == (320, 240) and back.left.size == (640, 480)


def _bad(tmp_path: Path, **changes: object) -> Path:
    entries = _good()
    for key, value in changes.items():
        if value is None:
            del entries[key]
        else:
            entries[key] = value
    return _write(tmp_path / "bad.yaml", **entries)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"K2": None}, r"missing key 'K2'"),
        ({"T": None}, r"missing key 'T'"),
        ({"D1": None}, r"missing key 'D1'"),
        ({"image_width": None}, r"missing key 'image_width'"),
        ({"K1": np.eye(2)}, r"K1 has shape \(2, 2\); want \(3, 3\)"),
        ({"T": [[1.0, 2.0]]}, r"T has shape \(1, 2\)"),
        ({"D1": np.zeros((3, 3))}, r"D1 has shape \(3, 3\)"),
        ({"R": np.eye(3) * 2}, r"extrinsics \(R, T\): R is not a rotation matrix"),
        ({"R": [[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]}, r"non-orthonormal"),
        ({"T": [[0.0], [0.0], [0.0]]}, r"extrinsics \(R, T\): zero baseline"),
        (
            {"K1": [[-415.7, 0, 319.5], [0, 415.7, 239.5], [0, 0, 1]]},
            r"left camera \(K1, D1\): focal length must be > 0 px; got fx = -415.7",
        ),
        (
            {"K2": [[415.7, 0, 319.5], [0, 0.0, 239.5], [0, 0, 1]]},
            r"right camera \(K2, D2\): focal length must be > 0 px",
        ),
        ({"K1": [[float("nan"), 0, 319.5], [0, 415.7, 239.5], [0, 0, 1]]}, "K1 is not finite"),
        ({"T": [[float("nan")], [0.0], [0.0]]}, "T is not finite"),
        ({"D2": [[0.1, 0.2, 0.3]]}, "3 distortion coefficients; valid counts"),
        ({"image_width": -640}, "image size must be positive integers"),
        ({"K1": "12"}, "key 'K1' is not a matrix"),
    ],
)
def test_bad_opencv_files_raise_naming_the_problem(
    changes: dict[str, object], match: str, tmp_path: Path
) -> None:
    path = _bad(tmp_path, **changes)
    with pytest.raises(CalibrationError, match=match) as info:
        StereoRig.load(path)
    assert str(path) in str(info.value)


def test_unreadable_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match=r"rig file not found: .*nope.yaml"):
        StereoRig.load(tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("K1: [1, 2\n  bad: indentation\n")
    with pytest.raises(CalibrationError, match=r"broken.yaml: not a readable OpenCV FileStorage"):
        StereoRig.load(broken)
    words = tmp_path / "words.yaml"
    words.write_text(
        "%YAML:1.0\n---\nK1: !!opencv-matrix\n  rows: 1\n  cols: 2\n  dt: d\n  data: [nan, x]\n"
    )
    with pytest.raises(CalibrationError, match=r"words.yaml: key 'K1' is not a matrix"):
        StereoRig.load(words)
    with pytest.raises(CalibrationError, match=r"unsupported rig file suffix '.txt'"):
        build_default_rig().save(tmp_path / "rig.txt")


# ---------------------------------------------------------------------- ROS
def test_ros_round_trip(tmp_path: Path) -> None:
    rig = build_thesis_rig()
    rig.save_ros(tmp_path / "left.yaml", tmp_path / "right.yaml")
    doc = yaml.safe_load((tmp_path / "right.yaml").read_text())
    assert doc["projection_matrix"]["data"][3] < 0  # P[0, 3] = -fx' B for the right camera
    back = StereoRig.from_ros(tmp_path / "left.yaml", tmp_path / "right.yaml")
    assert back.allclose(rig, atol_px=1e-9, atol_m=1e-12)
    with pytest.raises(CalibrationError, match=r"ROS camera_info file .*from_ros"):
        StereoRig.load(tmp_path / "left.yaml")


def _ros_doc(P03: float = -415.7 * 0.12) -> dict[str, object]:
    return {
        "image_width": 640,
        "image_height": 480,
        "camera_name": "cam",
        "camera_matrix": {
            "rows": 3,
            "cols": 3,
            "data": [415.7, 0, 319.5, 0, 415.7, 239.5, 0, 0, 1],
        },
        "distortion_model": "plumb_bob",
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0.0] * 5},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": [1.0, 0, 0, 0, 1, 0, 0, 0, 1]},
        "projection_matrix": {
            "rows": 3,
            "cols": 4,
            "data": [415.7, 0, 319.5, P03, 0, 415.7, 239.5, 0, 0, 0, 1, 0],
        },
    }


def test_ros_handwritten_pair_gives_the_default_geometry(tmp_path: Path) -> None:
    left, right = tmp_path / "l.yaml", tmp_path / "r.yaml"
    left.write_text(yaml.safe_dump(_ros_doc(0.0)))
    right.write_text(yaml.safe_dump(_ros_doc()))
    rig = StereoRig.from_ros(left, right)
    assert np.allclose(rig.T, [-0.12, 0, 0]) and np.allclose(rig.R, np.eye(3))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.pop("camera_matrix"), "missing key 'camera_matrix'"),
        (lambda d: d["camera_matrix"].update(rows=2), "camera_matrix is 2x3; want 3x3"),
        (lambda d: d["projection_matrix"]["data"].pop(), "projection_matrix has 11 values"),
        (lambda d: d.update(distortion_model="equidistant"), "'equidistant' is not supported"),
        (
            lambda d: d["rectification_matrix"].update(data=[1.0, 0.2, 0, 0, 1, 0, 0, 0, 1]),
            "rectification_matrix is not a rotation matrix",
        ),
        (lambda d: d["camera_matrix"]["data"].__setitem__(0, -1.0), "focal length must be > 0"),
        (lambda d: d["camera_matrix"]["data"].__setitem__(2, float("nan")), "not finite"),
        (lambda d: d["projection_matrix"]["data"].__setitem__(3, 0.0), "zero baseline"),
    ],
)
def test_bad_ros_files_raise_naming_the_problem(edit, match: str, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    left, right = tmp_path / "l.yaml", tmp_path / "r.yaml"
    left.write_text(yaml.safe_dump(_ros_doc(0.0)))
    doc = _ros_doc()
    edit(doc)
    right.write_text(yaml.safe_dump(doc))
    with pytest.raises(CalibrationError, match=match) as info:
        StereoRig.from_ros(left, right)
    assert "r.yaml" in str(info.value)


def test_ros_not_yaml(tmp_path: Path) -> None:
    left = tmp_path / "l.yaml"
    left.write_text("camera_matrix: [unclosed\n")
    with pytest.raises(CalibrationError, match=r"l.yaml: not valid YAML"):
        StereoRig.from_ros(left, left)
    left.write_text("- just\n- a list\n")
    with pytest.raises(CalibrationError, match="not a ROS camera_info mapping"):
        StereoRig.from_ros(left, left)
