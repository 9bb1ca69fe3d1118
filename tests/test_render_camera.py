"""Rig cameras in MuJoCo: conversion, and rendered markers against StereoRig.project."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import RenderError
from handbridge.render import Scene, SceneConfig, StereoRenderer, mujoco_camera, rig_cameras
from handbridge.render.camera import OPENCV_TO_MUJOCO_CAMERA, opencv_pose_of_mujoco_camera
from handbridge.stereo import CameraIntrinsics, StereoRig, default_rig
from handbridge.transforms import matrix_from_quat, quat_from_matrix

MARKERS = 10
MARKER_RADIUS = 0.006


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return matrix_from_quat(q / np.linalg.norm(q))


def test_quaternion_round_trip(rng: np.random.Generator) -> None:
    for _ in range(50):
        R = _random_rotation(rng)
        q = quat_from_matrix(R)
        assert q[0] >= 0
        np.testing.assert_allclose(matrix_from_quat(q), R, atol=1e-12)


def test_camera_pose_round_trips_through_mujoco(rng: np.random.Generator) -> None:
    import mujoco

    pose = np.eye(4)
    pose[:3, :3] = _random_rotation(rng)
    pose[:3, 3] = rng.normal(size=3)
    K = np.array([[400.0, 0, 150.2], [0, 410.0, 110.7], [0, 0, 1]])
    cam = mujoco_camera("c", K, 320, 240, pose)
    xml = f"<mujoco><worldbody>{cam.mjcf()}</worldbody></mujoco>"
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    back = opencv_pose_of_mujoco_camera(data.cam_xpos[0], data.cam_xmat[0])
    np.testing.assert_allclose(back, pose, atol=1e-9)
    # MuJoCo looks down its -z: the OpenCV optical axis is the MuJoCo camera's -z.
    mj_z = data.cam_xmat[0].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(-mj_z, pose[:3, 2], atol=1e-9)
    np.testing.assert_allclose(OPENCV_TO_MUJOCO_CAMERA @ OPENCV_TO_MUJOCO_CAMERA, np.eye(3))
    np.testing.assert_allclose(model.cam_resolution[0], (320, 240))


def test_bad_camera_is_refused() -> None:
    K = np.array([[400.0, 2.0, 160], [0, 400, 120], [0, 0, 1]])
    with pytest.raises(RenderError, match="skew"):
        mujoco_camera("c", K, 320, 240, np.eye(4))
    with pytest.raises(RenderError, match="rotation"):
        mujoco_camera("c", np.diag([400.0, 400, 1]), 320, 240, np.diag([1.0, 1, -1, 1]))


def _marker_centroid_errors(rig: StereoRig, rng: np.random.Generator) -> np.ndarray:
    """(2, MARKERS) distance [px] between rendered marker centroids and rig.project."""
    config = SceneConfig(background="clutter")
    scene = Scene.build(rig, None, config, markers=MARKERS, marker_radius=MARKER_RADIUS)
    # Random points in front of both cameras, 0.35-0.9 m deep, inside both images.
    pts: list[np.ndarray] = []
    while len(pts) < MARKERS:
        X = np.array([rng.uniform(-0.3, 0.4), rng.uniform(-0.25, 0.25), rng.uniform(0.35, 0.9)])
        uvl, uvr = rig.project(X[None])
        margin = 12.0
        ok = rig.left.in_image(uvl, margin)[0] and rig.right.in_image(uvr, margin)[0]
        far = all(
            min(
                np.linalg.norm(a - b) for a, b in zip(rig.project(p[None]), (uvl, uvr), strict=True)
            )
            > 15.0
            for p in pts
        )
        if ok and far:
            pts.append(X)
    X = np.array(pts)
    l2w = config.left_to_world
    scene.set_markers(X @ l2w[:3, :3].T + l2w[:3, 3])
    scene.forward()
    uv = rig.project(X)
    errors = np.zeros((2, MARKERS))
    with StereoRenderer(scene) as renderer:
        for cam in (0, 1):
            labels = renderer.segmentation(cam)
            ys, xs = np.nonzero(labels >= scene.layout.marker_label)
            ids = labels[ys, xs] - scene.layout.marker_label
            for i in range(MARKERS):
                sel = ids == i
                assert sel.sum() > 5, f"marker {i} not visible in camera {cam}"
                c = np.array([xs[sel].mean(), ys[sel].mean()])
                errors[cam, i] = np.linalg.norm(c - uv[cam][i])
    return errors


def test_markers_project_where_the_default_rig_says(rng: np.random.Generator) -> None:
    errors = _marker_centroid_errors(default_rig(), rng)
    assert errors.max() < 0.5, errors


def test_markers_project_for_a_rig_loaded_from_a_file(tmp_path, rng) -> None:
    # Another size, fx != fy, an off-centre principal point, verged cameras, 20 cm baseline.
    left = CameraIntrinsics(
        np.array([[330.0, 0, 170.3], [0, 336.0, 112.4], [0, 0, 1]]), np.zeros(0), 352, 256
    )
    right = CameraIntrinsics(
        np.array([[325.0, 0, 180.8], [0, 329.0, 131.1], [0, 0, 1]]), np.zeros(0), 352, 256
    )
    a = np.radians(-6.0)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rig = StereoRig(left, right, R, np.array([-0.2, 0.004, 0.01]))
    path = tmp_path / "rig.yaml"
    rig.save(path)
    loaded = StereoRig.load(path)
    cams = rig_cameras(loaded, SceneConfig().left_to_world)
    assert (cams[0].width, cams[0].height) == (352, 256)
    errors = _marker_centroid_errors(loaded, rng)
    assert errors.max() < 0.5, errors


def test_lens_distortion_is_rendered(rng: np.random.Generator) -> None:
    K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    cam = CameraIntrinsics(K, np.array([-0.25, 0.08, 0.001, -0.0005, 0.0]), 320, 240)
    rig = StereoRig.parallel(cam, 0.1)
    errors = _marker_centroid_errors(rig, rng)
    # Labels are resampled nearest-neighbour through the distortion and a distorted
    # blob's centroid is not exactly its centre's image: a looser bound than the pinhole.
    assert errors.max() < 0.75, errors
    assert np.median(errors) < 0.35, errors
