"""The hand as MuJoCo geometry: follows the model's keypoints, tips exactly at the keypoints."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import HandModel
from handbridge.render import HandGeometry, Scene, SceneConfig, StereoRenderer, parse_skin_tone
from handbridge.render.hand_mjcf import quats_z_to
from handbridge.stereo import default_rig
from handbridge.transforms import matrix_from_quat


def _posed_scene(side: str, rng: np.random.Generator):
    model = HandModel.default(side=side, hand_length=0.19)
    geo = HandGeometry.from_model(model, "tan")
    scene = Scene.build(default_rig(), geo, SceneConfig())
    wrist = np.eye(4)
    wrist[:3, 3] = (0.05, 0.5, 1.0)
    pose = model.random_pose(rng, wrist)
    kp = model.forward(pose)
    scene.set_hand(*geo.mocap_poses(kp, pose.wrist_pose))
    scene.forward()
    return model, geo, scene, kp


@pytest.mark.parametrize("side", ["right", "left"])
def test_segments_follow_the_keypoints_and_tips_end_at_them(side, rng) -> None:
    import mujoco

    model, geo, scene, kp = _posed_scene(side, rng)
    m, d = scene.model, scene.data
    for seg in geo.segments:
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"hand/{seg.name}")
        r, half = m.geom_size[gid][:2]
        axis = d.geom_xmat[gid].reshape(3, 3)[:, 2]
        start = d.geom_xpos[gid] - half * axis
        end = d.geom_xpos[gid] + half * axis
        np.testing.assert_allclose(start, kp[seg.parent], atol=1e-9)
        bone = kp[seg.child] - kp[seg.parent]
        if seg.distal:
            # Most distal surface point = end-sphere centre + r along the bone = the tip.
            np.testing.assert_allclose(
                end + r * bone / np.linalg.norm(bone), kp[seg.child], atol=1e-9
            )
        else:
            np.testing.assert_allclose(end, kp[seg.child], atol=1e-9)
    # Radii from the model.
    tip_r = [s.radius for s in geo.segments if s.distal]
    np.testing.assert_allclose(tip_r, model.finger_radii)


def test_depth_is_metres_along_the_optical_axis(rng) -> None:
    _model, _geo, scene, kp = _posed_scene("right", rng)
    with StereoRenderer(scene) as renderer:
        shot = renderer.truth(0)
    hand = shot.labels > 0
    w2l = np.linalg.inv(SceneConfig().left_to_world)
    z = (kp @ w2l[:3, :3].T + w2l[:3, 3])[:, 2]
    assert hand.any()
    seen = shot.depth[hand]
    assert z.min() - 0.03 < seen.min() and seen.max() < z.max() + 0.001


def test_quats_z_to(rng) -> None:
    d = rng.normal(size=(20, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[0] = (0, 0, -1)
    d[1] = (0, 0, 1)
    R = np.array([matrix_from_quat(q) for q in quats_z_to(d)])
    np.testing.assert_allclose(R[:, :, 2], d, atol=1e-12)


def test_skin_tones() -> None:
    assert parse_skin_tone("#ff8000") == (1.0, 128 / 255, 0.0)
    assert parse_skin_tone("0.5, 0.4, 0.3") == (0.5, 0.4, 0.3)
    with pytest.raises(ConfigError, match=r"unknown skin tone 'green'.*'medium'"):
        parse_skin_tone("green")
    with pytest.raises(ConfigError, match=r"\[0, 1\]"):
        parse_skin_tone((2.0, 0.0, 0.0))
