"""Closed-form IK of the hand: round trips, root choice, clamping, mirror, real data."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from handbridge.errors import HandModelError
from handbridge.hand import (
    FINGERS,
    JOINT_NAMES,
    TIP_INDICES,
    HandModel,
    HandPose,
    random_rigid_transforms,
)
from handbridge.hand.ik import coupling_method, pip_from_reach, reach_rhs
from handbridge.hand.joints import JOINT_INDEX
from handbridge.hand.model import IKBatch

TIPS = list(TIP_INDICES)


def numpy_inverse(
    model: HandModel, tips: np.ndarray, wrist: np.ndarray, previous: np.ndarray | None = None
) -> IKBatch:
    """The reference: the vectorised numpy solution (`solve_fingers`) of `inverse_batch`."""
    sol = model._solve_hand_frame(model._to_hand_frame(tips, wrist), previous)
    return IKBatch(sol.angles.reshape(-1, 20), sol.residuals, sol.clamped)


@pytest.mark.parametrize(
    ("coupling", "method", "angle_tol"),
    [(1.0, "quadratic", 1e-8), (0.5, "cubic", 1e-8), (2.0 / 3.0, "quintic", 1e-6),
     (0.6, "numeric", 1e-6)],
)  # fmt: skip
def test_fk_ik_fk_round_trip(
    coupling: float, method: str, angle_tol: float, rng: np.random.Generator
) -> None:
    model = HandModel.default(coupling=coupling)
    assert coupling_method(coupling) == method
    n = 10_000
    wrist = random_rigid_transforms(rng, n)
    q = model.random_angles(rng, n)
    kp = model.forward_batch(wrist, q)
    for res in (model.inverse_batch(kp[:, TIPS], wrist), numpy_inverse(model, kp[:, TIPS], wrist)):
        assert np.max(np.abs(res.angles - q)) < angle_tol
        tips = model.forward_batch(wrist, res.angles)[:, TIPS]
        assert np.max(np.abs(tips - kp[:, TIPS])) < 1e-6
        assert np.max(res.residuals) < 1e-9 and not res.clamped.any()


@pytest.mark.parametrize("coupling", [1.0, 0.5, 2.0 / 3.0, 0.6, 0.0])
def test_pip_from_reach_matches_brentq(coupling: float, rng: np.random.Generator) -> None:
    links = np.array([[0.047, 0.026, 0.018]] * 300)
    a, b, c = links.T
    beta = rng.uniform(0.0, 1.8, 300)
    rhs = reach_rhs(beta, a, b, c, coupling)
    got, clamped = pip_from_reach(rhs, links, coupling, np.zeros(300), np.full(300, 1.83))
    ref = [
        brentq(lambda t, r=r: reach_rhs(t, 0.047, 0.026, 0.018, coupling) - r, 0.0, 1.83,
               xtol=1e-15)
        for r in rhs
    ]  # fmt: skip
    assert np.max(np.abs(got - ref)) < 1e-9
    assert np.max(np.abs(got - beta)) < 1e-9 and not clamped.any()


@pytest.mark.parametrize("coupling", [1.0, 0.5, 2.0 / 3.0, 0.6])
def test_compiled_paths_match_numpy(coupling: float, rng: np.random.Generator) -> None:
    model = HandModel.default(coupling=coupling)
    wrist = random_rigid_transforms(rng, 300)
    # Reachable tips, and points anywhere around the hand (mostly out of reach).
    tips = model.forward_batch(wrist, model.random_angles(rng, 300))[:, TIPS]
    tips[150:] = wrist[150:, None, :3, 3] + rng.uniform(-0.25, 0.25, size=(150, 5, 3))
    batch = numpy_inverse(model, tips, wrist)
    compiled = model.inverse_batch(tips, wrist)
    assert np.allclose(compiled.angles, batch.angles, rtol=0, atol=1e-11)
    assert np.allclose(compiled.residuals, batch.residuals, rtol=0, atol=1e-12)
    assert np.array_equal(compiled.clamped, batch.clamped)
    for i in range(300):
        one = model.inverse(tips[i], wrist[i])
        assert np.allclose(one.angles, batch.angles[i], rtol=0, atol=1e-11)
        assert np.allclose(one.residuals, batch.residuals[i], rtol=0, atol=1e-12)
        assert np.array_equal(one.clamped, batch.clamped[i])
    assert batch.clamped[150:].mean() > 0.5


@pytest.mark.parametrize(("coupling", "side"), [(1.0, "right"), (0.5, "left"), (2.0 / 3.0, "right"),
                                             (2.0 / 3.0, "left"), (0.6, "right")])  # fmt: skip
def test_compiled_paths_match_numpy_with_previous(
    coupling: float, side: str, rng: np.random.Generator
) -> None:
    # PIP ranges on both sides of 0: the previous pose picks the sign of B.
    ranges = {f"{f}_pip": (-0.6, 1.8) for f in FINGERS[1:]} | {"thumb_mcp": (-0.4, 1.0)}
    model = HandModel.default(side=side, coupling=coupling, joint_ranges=ranges)  # type: ignore[arg-type]
    n = 240
    wrist = random_rigid_transforms(rng, n)
    q = model.random_angles(rng, n)
    tips = model.forward_batch(wrist, q)[:, TIPS]
    # Out of reach: anywhere around the hand.
    tips[80:160] = wrist[80:160, None, :3, 3] + rng.uniform(-0.25, 0.25, size=(80, 5, 3))
    # On the abduction axis x_f through the finger base: the abduction comes from previous.
    frames = model.finger_frames
    on_axis = frames[:, :3, 3] + rng.uniform(0.01, 0.05, (80, 5, 1)) * frames[:, :3, 0]
    tips[160:] = np.einsum("nij,nfj->nfi", wrist[160:, :3, :3], on_axis) + wrist[160:, None, :3, 3]
    prev = model.random_angles(rng, n)
    prev[:, 2::4] *= rng.choice([-1.0, 1.0], size=(n, 5))  # either sign of B
    batch = numpy_inverse(model, tips, wrist, prev)
    plain = numpy_inverse(model, tips, wrist)
    compiled = model.inverse_batch(tips, wrist, previous=prev)
    assert np.allclose(compiled.angles, batch.angles, rtol=0, atol=1e-11)
    assert np.allclose(compiled.residuals, batch.residuals, rtol=0, atol=1e-12)
    assert np.array_equal(compiled.clamped, batch.clamped)
    for i in range(n):
        one = model.inverse(tips[i], wrist[i], previous=HandPose(side, np.eye(4), prev[i]))  # type: ignore[arg-type]
        assert np.allclose(one.angles, batch.angles[i], rtol=0, atol=1e-11)
        assert np.allclose(one.residuals, batch.residuals[i], rtol=0, atol=1e-12)
        assert np.array_equal(one.clamped, batch.clamped[i])
        bare = model.inverse(tips[i], wrist[i])
        assert np.allclose(bare.angles, plain.angles[i], rtol=0, atol=1e-11)
    # The cases were exercised: both PIP signs, clamped tips, abduction taken from previous.
    pips = batch.angles[:160, 2::4]
    assert (pips < -1e-3).any() and (pips > 1e-3).any()
    assert batch.clamped[80:160].mean() > 0.5
    abd = batch.angles[160:, 0::4]
    lim = model.limits[0::4]
    assert np.allclose(abd, np.clip(prev[160:, 0::4], lim[:, 0], lim[:, 1]), atol=1e-12)


def test_single_hand_result_is_read_only_and_checked(rng: np.random.Generator) -> None:
    model = HandModel.default()
    wrist = random_rigid_transforms(rng, 1)[0]
    tips = model.forward(HandPose("right", wrist, model.random_angles(rng, 1)[0]))[TIPS]
    # Any memory layout of the inputs gives the same pose.
    pose = model.inverse(np.asfortranarray(tips), np.asfortranarray(wrist))
    assert np.array_equal(pose.angles, model.inverse(tips.copy(), wrist.copy()).angles)
    for a in (pose.wrist_pose, pose.angles, pose.residuals, pose.clamped):
        assert not a.flags.writeable
    assert pose.wrist_pose is not wrist and np.array_equal(pose.wrist_pose, wrist)
    assert pose.angles.shape == (20,) and pose.residuals.shape == (5,)
    assert pose.clamped.dtype == bool and pose.clamped.shape == (5,)
    bad = {
        "has non-finite entries": np.where(np.eye(4) > 0, np.inf, 0.0),
        r"last row must be \(0, 0, 0, 1\)": np.vstack([np.eye(4)[:3], [0.0, 0.0, 1e-3, 1.0]]),
        "rotation is not a proper rotation": np.diag([1.0, 1.0, 1.001, 1.0]),
    }
    for message, palm in bad.items():
        with pytest.raises(HandModelError, match=f"palm_pose {message}"):
            model.inverse(tips, palm)
    with pytest.raises(HandModelError, match=r"palm_pose must be a \(4, 4\) matrix"):
        model.inverse(tips, np.eye(3))
    with pytest.raises(HandModelError, match="a 'left' pose given to a 'right' hand model"):
        model.inverse(tips, wrist, previous=HandPose("left", np.eye(4), np.zeros(20)))


def test_unreachable_tip_is_clamped_to_the_nearest_point() -> None:
    model = HandModel.default()
    # Straight out along the middle finger, 3 cm beyond the tip: the straight finger.
    tips = model.forward_hand(np.clip(np.zeros(20), *model.limits.T))[TIPS]
    tips[2, 2] += 0.03
    pose = model.inverse(tips, np.eye(4))
    assert pose.clamped.tolist() == [False, False, True, False, False]
    assert pose.residuals[2] == pytest.approx(0.03, abs=1e-12)
    assert pose.angle("middle_pip") == 0.0
    assert not model.violations(pose.angles).any()


def test_no_nan_for_degenerate_or_wild_tips(rng: np.random.Generator) -> None:
    model = HandModel.default()
    tips = np.concatenate(
        [
            np.tile(model.base_positions, (1, 1, 1)),  # every tip at its finger base
            rng.normal(scale=1.0, size=(200, 5, 3)),  # anywhere, metres away
            np.zeros((1, 5, 3)),  # all at the wrist
        ]
    )
    res = model.inverse_batch(tips, np.tile(np.eye(4), (tips.shape[0], 1, 1)))
    assert np.all(np.isfinite(res.angles)) and np.all(np.isfinite(res.residuals))
    assert not model.violations(res.angles).any()
    # A tip at its base is as near as the curled finger can get: clamped.
    assert res.clamped[0].all()
    for i in range(tips.shape[0]):  # the single-hand path too
        one = model.inverse(tips[i], np.eye(4))
        assert np.isfinite(one.angles).all() and np.isfinite(one.residuals).all()
        assert not model.violations(one.angles).any()
        assert np.array_equal(one.clamped, res.clamped[i])
    with pytest.raises(HandModelError, match="non-finite"):
        model.inverse(np.full((5, 3), np.nan), np.eye(4))
    with pytest.raises(HandModelError, match=r"tips must have shape \(5, 3\)"):
        model.inverse(np.zeros((4, 3)), np.eye(4))
    with pytest.raises(HandModelError, match="palm_pose rotation is not a proper rotation"):
        model.inverse(tips[1], np.diag([1.0, -1.0, 1.0, 1.0]))


def test_previous_solution_picks_the_root_sign(rng: np.random.Generator) -> None:
    # With a PIP range on both sides of 0, B and -B reach the same distance.
    ranges = {"index_pip": (-0.5, 1.8)}
    model = HandModel.default(coupling=1.0, joint_ranges=ranges)
    q = np.clip(np.zeros(20), *model.limits.T)
    q[JOINT_INDEX["index_mcp_flex"]] = 0.3
    q[JOINT_INDEX["index_pip"]], q[JOINT_INDEX["index_dip"]] = -0.3, -0.3
    pose = HandPose("right", np.eye(4), q)
    tips = model.forward(pose)[TIPS]
    plain = model.inverse(tips, np.eye(4))
    assert plain.angle("index_pip") == pytest.approx(0.3, abs=1e-9)  # the flexed root
    assert plain.residuals[1] < 1e-12  # ... which reaches the tip as well
    near = model.inverse(tips, np.eye(4), previous=pose)
    assert near.angle("index_pip") == pytest.approx(-0.3, abs=1e-9)
    assert np.allclose(near.angles, q, atol=1e-9)
    batch = model.inverse_batch(tips[None], np.eye(4)[None], previous=q[None])
    assert np.allclose(batch.angles[0], q, atol=1e-9)


def test_inverse_keypoints_recovers_palm_and_angles(rng: np.random.Generator) -> None:
    model = HandModel.default()
    wrist = random_rigid_transforms(rng, 200)
    q = model.random_angles(rng, 200)
    kp = model.forward_batch(wrist, q)
    for finger_plane in (True, False):
        res = model.inverse_keypoints_batch(kp, finger_plane=finger_plane)
        assert np.allclose(res.palm_poses, wrist, atol=1e-12)
        assert np.max(np.abs(res.angles - q)) < 1e-8
    one = model.inverse_keypoints(kp[3])
    assert np.allclose(one.wrist_pose, wrist[3], atol=1e-12)
    assert np.allclose(one.angles, q[3], atol=1e-8)


def test_left_hand_mirror_round_trip(rng: np.random.Generator) -> None:
    right, left = HandModel.default(), HandModel.default(side="left")
    wrist = random_rigid_transforms(rng, 500)
    q = left.random_angles(rng, 500)
    kp_left = left.forward_batch(wrist, q)
    res = left.inverse_keypoints_batch(kp_left)
    assert np.allclose(res.palm_poses, wrist, atol=1e-12)
    assert np.max(np.abs(res.angles - q)) < 1e-8
    # The left keypoints are the right ones mirrored in the hand frame: mirroring them
    # back gives the right hand the same angles.
    hand_left = left.forward_hand(q)
    res_r = right.inverse_keypoints_batch(hand_left * [-1.0, 1.0, 1.0])
    assert np.max(np.abs(res_r.angles - q)) < 1e-8
    one = left.inverse(kp_left[0][TIPS], wrist[0])
    assert one.side == "left" and np.allclose(one.angles, q[0], atol=1e-8)


@pytest.mark.parametrize("finger_plane", [True, False])
def test_real_keypoints_within_ranges(real_keypoints: np.ndarray, finger_plane: bool) -> None:
    model = HandModel.default().fit(real_keypoints, "segments")
    res = model.inverse_keypoints_batch(real_keypoints, finger_plane=finger_plane)
    assert res.angles.shape == (621, 20) and res.residuals.shape == (621, 5)
    assert np.all(np.isfinite(res.angles)) and np.all(np.isfinite(res.residuals))
    assert not model.violations(res.angles).any(), "every frame inside the joint ranges"
    # MediaPipe's monocular estimates are noisy and of other proportions than any rigid
    # model; measured (segments fit, finger plane): median 1.4-5.3 mm, p95 11-46 mm.
    median = np.median(res.residuals, axis=0)
    assert np.all(median < 0.008), dict(zip(FINGERS, median, strict=True))
    assert np.median(res.residuals[:, 1:3]) < 0.003  # index and middle
    # A clamped tip is one that needed a joint at its limit.
    assert np.all(res.joint_clamped.reshape(-1, 5, 4).any(-1)[res.clamped])
    assert JOINT_NAMES[JOINT_INDEX["ring_pip"]] == "ring_pip"


@pytest.mark.parametrize("finger_plane", [True, False])
def test_single_keypoint_path_matches_batch(real_keypoints: np.ndarray, finger_plane: bool) -> None:
    for side in ("right", "left"):
        model = HandModel.default(side=side).fit(real_keypoints, "segments")
        kp = real_keypoints[::7] * ([-1.0, 1.0, 1.0] if side == "left" else 1.0)
        batch = model.inverse_keypoints_batch(kp, finger_plane=finger_plane)
        for i in range(kp.shape[0]):
            one = model.inverse_keypoints(kp[i], finger_plane=finger_plane)
            assert np.allclose(one.wrist_pose, batch.palm_poses[i], atol=1e-14)
            assert np.allclose(one.angles, batch.angles[i], rtol=0, atol=1e-10)
            assert np.allclose(one.residuals, batch.residuals[i], rtol=0, atol=1e-12)
            assert np.array_equal(one.clamped, batch.clamped[i])
