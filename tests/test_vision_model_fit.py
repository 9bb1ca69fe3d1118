"""Silhouette model fit: signed distances, convergence on drawn silhouettes, tracker use."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.stereo import default_rig
from handbridge.vision import TrackerConfig
from handbridge.vision.model_fit import (
    MODEL_FIT_CONFIDENCE,
    ColdStep,
    FitResult,
    ModelFitConfig,
    SilhouetteFitter,
    prepare_silhouette,
    sample_sdf,
)
from handbridge.vision.model_fit.geometry import _FREE


def _square(n: int = 40) -> np.ndarray:
    m = np.zeros((n, n), bool)
    m[10:30, 10:30] = True
    return m


def test_signed_distance_is_positive_inside_negative_outside() -> None:
    m = _square()
    contour = np.array([[10, 10], [29, 10], [29, 29], [10, 29]] * 4, float) + 100.0
    sil = prepare_silhouette(m, (100, 100), contour, samples=16)
    v = sample_sdf(sil, np.array([[119.5, 119.5], [100.0 + 5, 100.0 + 20], [100.0 - 30, 120.0]]))
    assert v[0] > 8.0  # centre of a 20 px square: ~10 px inside
    assert -6.5 < v[1] < -3.5  # 5 px left of the square
    assert v[2] < -35.0  # outside the region: continues with the distance to it
    assert len(sil.contour) == 16
    # bilinear: continuous between pixels
    a, b = sample_sdf(sil, np.array([[115.0, 119.0], [115.5, 119.0]]))
    assert abs(a - b) < 1.0


def test_bad_silhouettes_and_configs_raise() -> None:
    with pytest.raises(VisionError, match="non-empty 2D mask"):
        prepare_silhouette(np.zeros((5, 5), bool), (0, 0), np.zeros((10, 2)))
    with pytest.raises(VisionError, match="contour"):
        prepare_silhouette(_square(), (0, 0), np.zeros((3, 2)))
    with pytest.raises(ConfigError, match="max_nfev"):
        ModelFitConfig(max_nfev=0)
    with pytest.raises(ConfigError, match="angle_sigma"):
        ModelFitConfig(angle_sigma=0.0)
    with pytest.raises(ConfigError, match="model_fit_mode 'always' unknown"):
        TrackerConfig(model_fit=True, model_fit_mode="always")  # type: ignore[arg-type]
    fitter = SilhouetteFitter(default_rig(), HandModel.default())
    left = HandPose(side="left", wrist_pose=np.eye(4), angles=np.zeros(20))
    sil = prepare_silhouette(_square(), (0, 0), np.zeros((10, 2)))
    with pytest.raises(VisionError, match="'left' hand"):
        fitter.fit((sil, sil), left)


def _pose(model: HandModel) -> HandPose:
    """A loosely closed hand, palm toward the cameras, 0.5 m away (left camera frame)."""
    q = np.zeros(20)
    for f in range(1, 5):
        q[4 * f + 1] = 0.6
        q[4 * f + 2] = 0.9
        q[4 * f + 3] = model.couplings[f] * 0.9
    q[1] = 0.3
    w = np.eye(4)
    # hand x (palm normal) toward the cameras, z (fingers) up in the image
    w[:3, :3] = np.column_stack([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)])
    w[:3, 3] = (0.06, 0.08, 0.5)
    return HandPose(side="right", wrist_pose=w, angles=q)


def _draw(
    fitter: SilhouetteFitter,
    pose: HandPose,
    samples: int = 64,
    hidden: tuple[int, ...] = (),
    occluding: tuple[int, ...] = (),
) -> tuple:
    """Silhouettes of the capsule model drawn with OpenCV in both images (``samples``
    contour points kept); the capsules ``hidden`` (indices of the geometry's primitives)
    are left out of the hand, and those of ``occluding`` drawn as an occluder instead."""
    rig = fitter.rig
    kp = fitter.model.forward(pose)[None]
    segs, radii, _, _ = fitter.geometry.primitives(kp)
    ends = segs[0].reshape(-1, 3)
    out = []
    for k in range(2):
        uv = rig.project(ends)[k].reshape(-1, 2, 2)
        z = (ends if k == 0 else rig.to_right(ends))[:, 2].reshape(-1, 2)
        f = rig.left.fx if k == 0 else rig.right.fx
        m = np.zeros((rig.left.height, rig.left.width), np.uint8)
        occ = np.zeros_like(m)
        for i, ((a, b), r, zz) in enumerate(zip(uv, radii, z, strict=True)):
            if i in hidden and i not in occluding:
                continue
            rp = round(float(f * r / zz.mean()))
            pa, pb = tuple(int(v) for v in np.rint(a)), tuple(int(v) for v in np.rint(b))
            img = occ if i in occluding else m
            cv2.line(img, pa, pb, 1, 2 * rp + 1)
            cv2.circle(img, pa, rp, 1, -1)
            cv2.circle(img, pb, rp, 1, -1)
        palm = np.rint(rig.project(kp[0, [5, 9, 13, 17, 0]])[k]).astype(np.int32)
        cv2.fillPoly(m, [palm], 1)
        m[occ > 0] = 0
        cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(cs, key=len)[:, 0].astype(float)
        o = occ > 0 if occluding else None
        out.append(prepare_silhouette(m > 0, (0, 0), c, samples, occluder=o))
    return tuple(out)


def test_fit_recovers_a_drawn_hand_from_a_perturbed_start() -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model, ModelFitConfig(max_nfev=12))
    truth = _pose(model)
    views = _draw(fitter, truth)
    w = truth.wrist_pose.copy()
    w[:3, 3] += (0.008, -0.006, 0.01)
    c, s = np.cos(0.12), np.sin(0.12)
    w[:3, :3] = w[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    start = HandPose(side="right", wrist_pose=w, angles=truth.angles * 0.7)
    fit = fitter.fit(views, start, warm=True)
    tips_true = model.forward(truth)[list(TIP_INDICES)]
    err0 = np.linalg.norm(model.forward(start)[list(TIP_INDICES)] - tips_true, axis=1)
    err = np.linalg.norm(fit.tips - tips_true, axis=1)
    assert fit.accepted and fit.rms_px < 1.5
    assert np.median(err) < 0.4 * np.median(err0)
    assert np.median(err) < 0.006
    assert np.linalg.norm(fit.pose.wrist_pose[:3, 3] - truth.wrist_pose[:3, 3]) < 0.008


def test_tracker_fills_unmeasured_tips_from_the_fit() -> None:
    pytest.importorskip("mujoco")
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.vision import HandTracker

    rig = default_rig()
    cfg = SyntheticConfig(sequence="pushing", frames=6, seed=0)
    on_cfg = TrackerConfig(side=cfg.side, hand_length=cfg.hand_length)
    assert on_cfg.model_fit and on_cfg.model_fit_mode == "replace"  # the default
    on = HandTracker(rig, on_cfg)
    off = HandTracker(
        rig, TrackerConfig(side=cfg.side, hand_length=cfg.hand_length, model_fit=False)
    )
    errs = []
    filled = 0
    with SyntheticSource(cfg, rig=rig) as src:
        for fr in src:
            a = off.observe(fr.without_truth())
            b = on.observe(fr.without_truth())
            assert not a.tips_seen.any()  # fingers together: nothing measured without it
            assert "model_fit" in b.timings
            if b.tips_seen.all():
                filled += 1
                assert np.allclose(b.tips_confidence, MODEL_FIT_CONFIDENCE)
                assert "palm_unreliable" not in b.flags
                errs.append(np.linalg.norm(b.tips - fr.truth.tips_left, axis=1))
            else:  # a rejected fit adds nothing
                assert not b.tips_seen.any()
    assert filled >= 4
    assert np.median(np.concatenate(errs)) < 0.005


def _thumb_bent(model: HandModel) -> HandPose:
    """`_pose` with the thumb bent toward the palm, as in a grasp."""
    base = _pose(model)
    q = base.angles.copy()
    q[:4] = (0.9, 0.5, 0.5, model.couplings[0] * 0.5)
    return HandPose(side="right", wrist_pose=base.wrist_pose, angles=q)


def _thumb_far_off() -> tuple[HandModel, SilhouetteFitter, HandPose, tuple, HandPose]:
    """A drawn hand whose warm start has the thumb across the palm: the model, the fitter,
    the true pose, its views and the start."""
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    truth = _thumb_bent(model)
    views = _draw(fitter, truth)
    q0 = truth.angles.copy()
    q0[:4] = (1.2, 1.0, 1.0, model.couplings[0] * 1.0)  # the thumb across the palm
    start = HandPose(side="right", wrist_pose=truth.wrist_pose, angles=q0)
    return model, fitter, truth, views, start


def test_finger_search_recovers_a_thumb_started_far_off() -> None:
    model, fitter, truth, views, start = _thumb_far_off()
    thumb_true = model.forward(truth)[4]
    off = np.linalg.norm(model.forward(start)[4] - thumb_true)
    fit = fitter.fit(views, start, warm=True)
    assert off > 0.03  # the start is far off
    assert np.linalg.norm(fit.tips[0] - thumb_true) < 0.006
    assert fit.rms_px < 1.0  # drawn silhouettes are coarser than rendered ones
    # without the search (and the cold restart) the local fit stays in the wrong valley
    plain = SilhouetteFitter(
        default_rig(), model, ModelFitConfig(search_rms_px=100.0, restart_rms_px=100.0)
    ).fit(views, start, warm=True)
    assert np.linalg.norm(plain.tips[0] - thumb_true) > 0.015


def test_compiled_residuals_and_jacobian_match_the_numpy_reference() -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    truth = _pose(model)
    views = _draw(fitter, truth)
    w = truth.wrist_pose
    from handbridge.vision.model_fit.geometry import _FREE

    x = np.concatenate(
        [[0.01, -0.02, 0.03], w[:3, 3] + (0.003, 0.0, 0.002), truth.angles[_FREE] * 0.8]
    )
    prior = x + 0.01
    tips = model.forward(truth)[list(TIP_INDICES)] + 0.002
    seen = np.array([True, False, True, False, False])
    res, jac = fitter.residuals_jacobian(x, w[:3, :3], views, prior, tips, seen)
    ref = fitter.residuals(x[None], w[:3, :3], views, prior, tips, seen)[0]
    n = len(res) - 15
    tip_rows = n + np.array([0, 1, 2, 6, 7, 8])
    assert np.allclose(res[:n], ref[:n], atol=1e-9)
    assert np.allclose(res[tip_rows], ref[n:], atol=1e-9)
    assert np.all(res[n + 3 : n + 6] == 0.0)
    # the Jacobian against central differences of the reference
    h = 1e-6
    num = np.zeros((len(ref), 21))
    for j in range(21):
        e = np.zeros(21)
        e[j] = h
        rp = fitter.residuals((x + e)[None], w[:3, :3], views, prior, tips, seen)[0]
        rm = fitter.residuals((x - e)[None], w[:3, :3], views, prior, tips, seen)[0]
        num[:, j] = (rp - rm) / (2 * h)
    ana = np.vstack([jac[:n], jac[tip_rows]])
    scale = np.abs(num).max(axis=1) + 1e-3
    # contour rows leave out the radius taper's dependence on the closest-point
    # parameter (a few percent); everything else is exact to rounding
    assert np.all(np.abs(ana - num).max(axis=1) / scale < 0.06)
    assert np.median(np.abs(ana - num).max(axis=1) / scale) < 1e-4


def test_occluder_relaxes_the_inside_term_and_drops_its_contour() -> None:
    m = _square()
    occ = np.zeros_like(m)
    occ[10:30, 30:38] = True  # an object right of the square
    contour = np.array(
        [[x, 10.0] for x in range(10, 30)]
        + [[29.0, y] for y in range(10, 30)]
        + [[x, 29.0] for x in range(29, 9, -1)]
        + [[10.0, y] for y in range(29, 9, -1)]
    )
    plain = prepare_silhouette(m, (0, 0), contour, samples=200)
    sil = prepare_silhouette(m, (0, 0), contour, samples=200, occluder=occ)
    assert len(plain.contour) == 80
    assert len(sil.contour) < 80 and not np.any(sil.contour[:, 0] >= 27)  # right edge gone
    p = np.array([[33.0, 20.0]])  # inside the occluder: no longer outside
    assert sample_sdf(plain, p)[0] < -3.0 and sample_sdf(sil, p)[0] > 0.0
    with pytest.raises(VisionError, match="occluder mask"):
        prepare_silhouette(m, (0, 0), contour, occluder=np.zeros((3, 3), bool))


def test_warm_fit_is_cheap_and_a_cold_fit_is_bounded() -> None:
    model = HandModel.default()
    # drawn silhouettes fit to ~0.4 px: search and restart only above 1 px here
    fitter = SilhouetteFitter(
        default_rig(), model, ModelFitConfig(search_rms_px=1.0, restart_rms_px=1.0)
    )
    truth = _pose(model)
    views = _draw(fitter, truth)
    fitter.fit(views, truth, warm=True)  # compile
    warm = fitter.fit(views, truth, warm=True)
    assert warm.accepted and warm.nfev <= 4 * (fitter.config.max_nfev + 1)
    far = truth.wrist_pose.copy()
    far[:3, 3] += (0.02, 0.0, 0.0)
    cold = fitter.fit(
        views, HandPose(side="right", wrist_pose=far, angles=np.zeros(20)), warm=False
    )
    cfg = fitter.config
    bound = (
        8 * 4 + 4 * (cfg.cold_keep * cfg.first_nfev + 2 * cfg.first_nfev + 2 * cfg.max_nfev) + 200
    )
    assert cold.nfev <= bound


def test_compiled_projection_matches_the_rig() -> None:
    rig = default_rig()
    fitter = SilhouetteFitter(rig, HandModel.default())
    pts = np.random.default_rng(3).normal(size=(20, 3)) * 0.1 + (0.0, 0.0, 0.5)
    pts[0, 2] = -0.2  # behind both cameras
    for a, b in zip(fitter.project(pts), rig.project(pts), strict=True):
        assert np.allclose(a, b, equal_nan=True, atol=1e-9)
    assert np.isnan(fitter.project(pts)[0][0]).all()


def test_half_resolution_signed_distance_matches_full_resolution() -> None:
    m = np.zeros((90, 70), bool)
    cv2.ellipse(m.view(np.uint8), (35, 45), (22, 34), 20.0, 0, 360, 1, -1)
    cs, _ = cv2.findContours(m.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = cs[0][:, 0].astype(float) + np.array([200.0, 100.0])
    full = prepare_silhouette(m, (200, 100), c, 32)
    half = prepare_silhouette(m, (200, 100), c, 32, scale=2)
    assert half.scale == 2.0 and half.sdf.shape == (45, 35)
    assert np.array_equal(full.contour, half.contour)  # the contour term stays exact
    uv = np.random.default_rng(4).uniform((200, 100), (270, 190), (3000, 2))
    a, b = sample_sdf(full, uv), sample_sdf(half, uv)
    near = np.abs(a) < 8.0
    assert near.sum() > 500
    assert abs(np.mean(b[near] - a[near])) < 0.3  # no bias toward inside or outside
    assert np.percentile(np.abs(b[near] - a[near]), 90) < 1.0
    far = uv - (400.0, 0.0)  # outside the region: continued, in pixels, at both scales
    assert np.allclose(sample_sdf(full, far), sample_sdf(half, far), atol=1.5)
    with pytest.raises(VisionError, match="scale must be 1 or 2, got 3"):
        prepare_silhouette(m, (0, 0), c, scale=3)
    with pytest.raises(ConfigError, match="sdf_scale"):
        ModelFitConfig(sdf_scale=4)


def test_compiled_residuals_match_the_reference_at_half_resolution() -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    truth = _pose(model)
    views = tuple(
        prepare_silhouette(s.sdf > 0, s.origin, s.contour, 64, scale=2)
        for s in _draw(fitter, truth)
    )
    from handbridge.vision.model_fit.geometry import _FREE

    w = truth.wrist_pose
    x = np.concatenate([[0.02, 0.0, -0.01], w[:3, 3] + (0.02, 0.01, 0.0), truth.angles[_FREE]])
    res, _ = fitter.residuals_jacobian(x, w[:3, :3], views, x)
    ref = fitter.residuals(x[None], w[:3, :3], views, x, np.zeros((5, 3)), np.zeros(5, bool))[0]
    n = len(ref)
    assert np.allclose(res[:n], ref, atol=1e-9)
    assert np.any(res[: 2 * len(fitter._hand.in_r)] > 0.0)  # some inside rows active


def _far_starts_and_a_near_one(truth: HandPose, seed: int) -> tuple[list, list]:
    """Ten cold starts: nine far off (turned 1.5 rad about a random axis, shifted ~3 cm,
    open hand), the tenth (index 9) the truth's neighbour (4-5 mm off, angles x 0.8)."""
    rng = np.random.default_rng(seed)
    poses, angles = [], []
    for _ in range(9):
        w = truth.wrist_pose.copy()
        rv = rng.normal(size=3)
        w[:3, :3] = w[:3, :3] @ cv2.Rodrigues(rv / np.linalg.norm(rv) * 1.5)[0]
        w[:3, 3] += rng.normal(size=3) * 0.03
        poses.append(w)
        angles.append(np.zeros(20))
    near = truth.wrist_pose.copy()
    near[:3, 3] += (0.004, -0.003, 0.005)
    poses.append(near)
    angles.append(truth.angles * 0.8)
    return poses, angles


def test_spread_cold_search_goes_down_the_ranking_and_finds_the_pose() -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(
        default_rig(),
        model,
        ModelFitConfig(cold_per_frame=2, search_rms_px=1.0, cold_screen=0, cold_stop_rms_px=0.0),
    )
    truth = _pose(model)
    views = _draw(fitter, truth)
    poses, angles = _far_starts_and_a_near_one(truth, seed=7)
    tried = np.zeros(len(poses), bool)
    first = fitter.fit_starts(views, poses, angles)
    assert len(first.refined) == 2 and first.fit is not None
    tried[first.refined] = True
    second = fitter.fit_starts(views, poses, angles, exclude=tried)
    assert not np.any(tried[second.refined])  # the next frame goes further down
    best = min((s.fit for s in (first, second) if s.fit is not None), key=lambda f: f.rms_px)
    assert 9 in np.concatenate([first.refined, second.refined])  # ranked high
    assert best.accepted
    err = np.linalg.norm(best.tips - model.forward(truth)[list(TIP_INDICES)], axis=1)
    assert np.median(err) < 0.006
    assert fitter.fit_starts(views, poses, angles, exclude=np.ones(10, bool)).fit is None
    with pytest.raises(VisionError, match="10 poses but 3 angle rows"):
        fitter.fit_starts(views, poses, angles[:3])


def test_cold_search_screens_its_cheapest_starts_by_a_few_iterations() -> None:
    """With ``cold_screen`` the step runs ``screen_nfev`` iterations from its cheapest
    starts and refines the best after them: only the refined starts count as tried (a
    start merely screened is screened again next frame), the start near the truth is
    found with one refined start per frame, and the other refined starts' poses come
    back for the size search."""
    model = HandModel.default()
    cfg = ModelFitConfig(
        cold_per_frame=2, search_rms_px=1.0, cold_screen=6, screen_nfev=3, cold_stop_rms_px=0.0
    )
    fitter = SilhouetteFitter(default_rig(), model, cfg)
    truth = _pose(model)
    views = _draw(fitter, truth)
    poses, angles = _far_starts_and_a_near_one(truth, seed=11)
    step = fitter.fit_starts(views, poses, angles)
    assert len(step.screened) == 6 and 9 in step.screened
    assert 9 in step.refined and len(step.refined) <= 3  # the best two and the cheapest
    assert step.fit is not None and step.fit.accepted
    err = np.linalg.norm(step.fit.tips - model.forward(truth)[list(TIP_INDICES)], axis=1)
    assert np.median(err) < 0.006
    assert 1 <= len(step.others) <= 2  # the other refined start (and the cheapest one)
    tried = np.isin(np.arange(10), step.refined)
    rest = fitter.fit_starts(views, poses, angles, exclude=tried)
    assert len(rest.screened) == 6 and not tried[rest.screened].any()
    assert not tried[rest.refined].any()
    with pytest.raises(ConfigError, match="cold_screen"):
        ModelFitConfig(cold_screen=-1)


def _cold_steps(
    model: HandModel, truth: HandPose, configs: list[ModelFitConfig], n: int
) -> list[ColdStep]:
    """One cold step per config over the first ``n`` of `_far_starts_and_a_near_one`'s
    starts (seed 11), on the silhouettes of the hand drawn at ``truth``."""
    poses, angles = _far_starts_and_a_near_one(truth, seed=11)
    steps = []
    for cfg in configs:
        fitter = SilhouetteFitter(default_rig(), model, cfg)
        steps.append(fitter.fit_starts(_draw(fitter, truth), poses[:n], angles[:n]))
    return steps


def test_cold_search_stops_at_the_first_refined_start_that_fits() -> None:
    """A step of the spread cold search refines its ranked starts in turn and stops at
    the first whose refined rms is within ``cold_stop_rms_px`` (polished and accepted):
    the start near the truth, ranked first (0.40 px refined on this drawing), is the
    only one refined, and the step returns the fit that refining all five ranked starts
    finds, at about half the residual evaluations."""
    model = HandModel.default()
    truth = _pose(model)
    stop, full = _cold_steps(
        model,
        truth,
        [ModelFitConfig(search_rms_px=1.0, cold_stop_rms_px=px) for px in (0.5, 0.0)],
        10,
    )
    assert list(stop.refined) == [9] and len(full.refined) == 5 and 9 in full.refined
    assert stop.fit is not None and stop.fit.accepted and stop.others == ()
    assert full.fit is not None and stop.fit.rms_px == pytest.approx(full.fit.rms_px)
    assert stop.fit.nfev < 0.7 * full.fit.nfev
    tips = model.forward(truth)[list(TIP_INDICES)]
    assert np.median(np.linalg.norm(stop.fit.tips - tips, axis=1)) < 0.006
    with pytest.raises(ConfigError, match="cold_stop_rms_px"):
        ModelFitConfig(cold_stop_rms_px=-0.1)


def test_cold_search_refines_nothing_when_no_start_comes_near() -> None:
    """A step whose best screened start is still above ``cold_hopeless_px`` after the
    screen (nine starts turned 1.5 rad and moved 3 cm from the drawn hand: > 3.5 px)
    refines none of them and returns no fit, while its ranked starts count as tried as
    before (the next frame goes on down the ranking); refining them anyway ends at a
    fit rejected even as a seed of the next frame (> ``seed_rms_px``)."""
    model = HandModel.default()
    truth = _pose(model)
    cfg = ModelFitConfig(cold_screen=6)
    none, full = _cold_steps(
        model,
        truth,
        [replace(cfg, cold_hopeless_px=px) for px in (3.5, 0.0)],
        9,
    )
    assert none.fit is None and none.others == ()
    assert len(none.refined) == 5 and list(none.refined) == list(full.refined)
    assert full.fit is not None and full.fit.rms_px > cfg.seed_rms_px
    with pytest.raises(ConfigError, match="cold_hopeless_px"):
        ModelFitConfig(cold_hopeless_px=-1.0)


def _reference_half_sdf(m8: np.ndarray) -> np.ndarray:
    """The half-resolution signed distance [px] as resize + two signed distances."""

    def signed(inside: np.ndarray) -> np.ndarray:
        b = cv2.copyMakeBorder(inside.view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        d_in = cv2.distanceTransform(b, cv2.DIST_L2, 5)
        d_out = cv2.distanceTransform((b == 0).view(np.uint8), cv2.DIST_L2, 5)
        return np.asarray(cv2.subtract(d_in, d_out)[1:-1, 1:-1])

    h, w = m8.shape
    m4 = cv2.copyMakeBorder(m8 * 4, 0, h % 2, 0, w % 2, cv2.BORDER_CONSTANT, value=0)
    count = cv2.resize(m4, (m4.shape[1] // 2, m4.shape[0] // 2), interpolation=cv2.INTER_AREA)
    return (0.5 * (signed(count >= 2) + signed(count >= 3)) * 2.0).astype(np.float64)


@pytest.mark.parametrize("shape", [(60, 44), (61, 45), (40, 33)])
def test_half_resolution_block_planes_match_the_resize_reference(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(shape[0])
    mask = np.zeros(shape, np.uint8)
    cv2.ellipse(
        mask, (shape[1] // 2, shape[0] // 2), (shape[1] // 3, shape[0] // 3), 20, 0, 360, 1, -1
    )
    mask |= (rng.random(shape) < 0.05).astype(np.uint8)  # odd pixels and partial blocks
    contour = np.column_stack([np.arange(10.0), np.arange(10.0)]) + 5.0
    sil = prepare_silhouette(mask > 0, (7.0, 3.0), contour, scale=2)
    np.testing.assert_array_equal(sil.sdf, _reference_half_sdf(mask))
    np.testing.assert_array_equal(sil.origin, [7.5, 3.5])


def _surface_points(fitter: SilhouetteFitter, pose: HandPose) -> np.ndarray:
    """(N, 3) [m] points on the capsule surface of ``pose`` facing the left camera."""
    kp = fitter.model.forward(pose)[None]
    segs, radii, _, _ = fitter.geometry.primitives(kp)
    out = []
    for (a, b), r in zip(segs[0], radii, strict=True):
        axis = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
        for u in np.linspace(0.1, 0.9, 5):
            p = a + u * (b - a)
            d = -p - np.dot(-p, axis) * axis  # toward the camera, across the axis
            out.append(p + r * d / np.linalg.norm(d))
    pts = np.array(out)
    # those on the outer surface (not inside a neighbouring capsule)
    return pts[np.abs(fitter.surface_distance(kp[0], pts)) < 1e-6]


def test_partial_fit_takes_the_palm_and_the_fingers_that_fit() -> None:
    """A hand with one finger off is a partial fit without that finger; the same
    outline explained by a hand turned about its long axis fails on the depth."""
    model = HandModel.default()
    # drawn capsules (rounded radii, a polygon palm) leave ~1 px: looser bounds
    cfg = ModelFitConfig(partial_rms_px=5.0, partial_palm_rms_px=1.5, part_rms_px=1.3)
    fitter = SilhouetteFitter(default_rig(), model, cfg)
    truth = _pose(model)
    views = _draw(fitter, truth)
    points = _surface_points(fitter, truth)
    assert len(points) > 32

    def judged(pose: HandPose):  # type: ignore[no-untyped-def]
        kp = model.forward(pose)
        x = np.concatenate([np.zeros(3), pose.wrist_pose[:3, 3], pose.angles[_FREE]])
        res, _ = fitter.residuals_jacobian(x, pose.wrist_pose[:3, :3], views, x)
        n_sil = len(res) - 36
        rms = float(np.sqrt(np.mean(res[:n_sil] ** 2)))
        fit = FitResult(pose, kp, kp[list(TIP_INDICES)], rms, False, 0)
        return fit, fitter.partial(fit, views, points)

    fit, part = judged(truth)
    assert part.accepted and part.depth < 1e-4 and part.fingers[1:].all()
    q = truth.angles.copy()
    q[[5, 6, 7]] = (-0.3, 0.0, 0.0)  # the index straightened
    fit, part = judged(HandPose(side="right", wrist_pose=truth.wrist_pose, angles=q))
    assert fit.rms_px > fitter.config.max_rms_px
    assert part.accepted and not part.fingers[1] and part.fingers[2:].any()
    w = truth.wrist_pose.copy()
    w[:3, :3] = w[:3, :3] @ np.diag([-1.0, -1.0, 1.0])  # palm away: the outline mirrored
    fit, part = judged(HandPose(side="right", wrist_pose=w, angles=truth.angles))
    assert not part.accepted and part.depth > fitter.config.partial_depth
    assert not part.fingers.any()
    # no triangulated contour: nothing vouches for the depth
    assert not fitter.partial(fit, views, np.zeros((0, 3))).accepted


def test_generic_postures_include_an_opposed_thumb_and_their_centres_follow_the_palm() -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    hyp = fitter.hypotheses()
    lim = model.limits
    assert hyp.shape == (7, 20)
    assert ((hyp >= lim[:, 0] - 1e-12) & (hyp <= lim[:, 1] + 1e-12)).all()
    np.testing.assert_allclose(hyp[:, 3::4], hyp[:, 2::4] * model.couplings, atol=1e-12)
    # the last three: the flexed ones with the thumb abducted toward the palm
    np.testing.assert_allclose(hyp[4:, 4:], hyp[1:4, 4:])
    assert (hyp[4:, 0] > hyp[:4, 0].max() + 0.3).all()
    centres = fitter.centre_offsets(hyp)
    assert centres.shape == (7, 3)
    # hand frame: z from the wrist toward the fingers (middle knuckle at 0.44 hand
    # lengths); the silhouette centre lies on the palm, nearer the wrist as the
    # fingers close
    z = centres[:, 2] / model.hand_length
    assert ((z > 0.2) & (z < 0.45)).all()
    assert z[0] > z[1] > z[2] > z[3]
    assert (np.abs(centres[:, 1]) < 0.01).all()  # across the palm: near its middle


def test_tip_evidence_needs_the_outline_and_an_agreeing_depth() -> None:
    """A fingertip counts as seen beside an object when it forms the outline; one curled
    in front of the palm does not, nor one that the triangulated contour contradicts."""
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    q = np.zeros(20)
    q[[13, 14, 15, 17, 18, 19]] = (1.5, 1.7, 1.1, 1.5, 1.7, 1.1)  # ring and little curled
    truth = HandPose(side="right", wrist_pose=_pose(model).wrist_pose, angles=q)
    views = _draw(fitter, truth)
    assert all(len(v.outline) > 4 * len(v.contour) for v in views)  # all kept
    kp = model.forward(truth)
    points = _surface_points(fitter, truth)
    seen = fitter.tip_evidence(kp, views, points)
    assert seen[1:3].all() and not seen[3:].any()
    # the index tip's contour triangulated 6 mm deeper than the fitted tip
    near, _ = fitter.surface_nearest(kp, points)
    off = points.copy()
    off[near == 5] += (0.0, 0.0, 0.006)
    assert (near == 5).sum() >= 3
    seen_off = fitter.tip_evidence(kp, views, off)
    assert not seen_off[1] and seen_off[2]
    # no outline in a view (all of it the object's edge): nothing is seen
    cut = (views[0], views[1]._replace(outline=np.zeros((0, 2))))
    assert not fitter.tip_evidence(kp, cut, points).any()


def test_outlined_fingers_are_those_whose_own_contour_fits_in_both_views() -> None:
    """The fingers of the drawn hand lie on its outline; a finger moved off it (the
    index straightened) does not, nor any finger in a view that has no contour point
    near it (the right view's contour cut to the palm's)."""
    model = HandModel.default()
    # drawn capsules (rounded radii, a polygon palm) leave ~1 px: a looser bound
    fitter = SilhouetteFitter(default_rig(), model, ModelFitConfig(part_rms_px=1.3))
    truth = _pose(model)
    views = _draw(fitter, truth)
    kp = model.forward(truth)
    assert fitter.outlined_fingers(kp, views).all()
    q = truth.angles.copy()
    q[[5, 6, 7]] = (-0.3, 0.0, 0.0)
    off = model.forward(HandPose(side="right", wrist_pose=truth.wrist_pose, angles=q))
    moved = fitter.outlined_fingers(off, views)
    assert not moved[1] and moved[[0, 2, 3, 4]].sum() >= 2
    idx, _ = fitter.nearest_primitives(kp, views[1].contour, 1)
    palm_only = views[1]._replace(contour=np.ascontiguousarray(views[1].contour[idx >= 15]))
    assert not fitter.outlined_fingers(kp, (views[0], palm_only)).any()


def test_nearest_primitives_and_surface_nearest_agree_with_the_distances() -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    truth = _pose(model)
    kp = model.forward(truth)
    points = _surface_points(fitter, truth)
    near, d = fitter.surface_nearest(kp, points)
    np.testing.assert_allclose(d, fitter.surface_distance(kp, points))
    assert np.abs(d).max() < 1e-6 and near.min() >= 0 and near.max() < 28
    views = _draw(fitter, truth)
    idx, r = fitter.nearest_primitives(kp, views[0].contour, 0)
    rms, count = fitter.part_residuals(kp, views)
    assert count[:, 0].sum() == len(views[0].contour)
    palm = idx >= 15  # part_residuals groups the same nearest primitives
    assert count[5, 0] == palm.sum()
    assert rms[5, 0] == pytest.approx(np.sqrt(np.mean(r[palm] ** 2)))
    assert np.median(np.abs(r)) < 1.5  # the drawn outline lies on the projected model
    assert (idx >= 0).all() and (idx < 28).all()


def test_new_fit_settings_are_validated() -> None:
    for bad in (
        {"support_px": 0.0},
        {"support_points": 0},
        {"support_depth": -1.0},
        {"support_near": -1.0},
        {"anchor_gate": 0.0},
        {"cross_tol": -0.001},
        {"blind_synergy": "yes"},
        {"report_outlined": 1},
        {"cold_rolls": 2},
        {"cold_tip_sigma": 0.0},
    ):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            ModelFitConfig(**bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_nearest_capsule_matches_the_numpy_reference(dim: int) -> None:
    from handbridge.vision.model_fit.geometry import _nearest_capsules

    rng = np.random.default_rng(dim)
    p = rng.normal(size=(50, dim))
    p[7] = np.nan
    a, b = rng.normal(size=(9, dim)), rng.normal(size=(9, dim))
    b[3] = a[3]  # a sphere
    ra, rb = rng.uniform(0.05, 0.3, 9), rng.uniform(0.05, 0.3, 9)
    d = p[:, None] - a[None]
    e = b - a
    t = np.clip((d * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-12), 0.0, 1.0)
    q = np.linalg.norm(d - t[..., None] * e, axis=-1) - (ra + (rb - ra) * t)
    near, dist = _nearest_capsules(p, a, b, ra, rb, np.zeros((0, dim)), np.zeros(0))
    ok = np.isfinite(p).all(axis=1)
    np.testing.assert_array_equal(near[ok], np.argmin(q[ok], axis=1))
    np.testing.assert_allclose(dist[ok], q[ok].min(axis=1), atol=1e-12)
    assert np.isnan(dist[~ok]).all()
    # searched only near the given centres: the same answers there, none elsewhere
    centres, reach = p[:2], np.array([0.8, 0.5])
    near2, dist2 = _nearest_capsules(p, a, b, ra, rb, centres, reach)
    close = ok & (np.linalg.norm(p[:, None] - centres[None], axis=-1) <= reach).any(axis=1)
    assert 2 <= close.sum() < ok.sum()
    np.testing.assert_array_equal(near2[close], near[close])
    np.testing.assert_allclose(dist2[close], dist[close])
    assert (near2[~close] == -1).all() and np.isnan(dist2[~close]).all()


def test_a_looser_tip_anchor_pulls_the_fit_less() -> None:
    # An anchor 40 mm off the drawn index tip: at 1 mm sigma it drags the finger off the
    # silhouette, at 100 mm (a loose detector tip) the silhouette keeps it.
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model, ModelFitConfig(max_nfev=12))
    truth = _pose(model)
    views = _draw(fitter, truth)
    tips = model.forward(truth)[list(TIP_INDICES)]
    anchor = tips.copy()
    anchor[1] += (0.04, 0.0, 0.0)
    only = np.array([False, True, False, False, False])
    pulled = []
    for sigma in (None, 0.001, 0.1):
        fit = fitter.fit(
            views,
            truth,
            warm=True,
            tips=anchor if sigma else None,
            tips_seen=only if sigma else None,
            tip_sigma=np.full(5, sigma) if sigma else None,
        )
        pulled.append(float(np.linalg.norm(fit.tips[1] - tips[1])))
    free, tight, loose = pulled
    assert tight > loose + 0.005 and tight > free + 0.005, pulled


def test_finger_search_leaves_a_hidden_thumb_where_it_was() -> None:
    """A grasp's thumb behind the object (no contour point is its): the finger search
    must not swing it beside the fingers, where it takes a few contour points of one
    view, since no outline says where it is (the old search did: 57 mm off)."""
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    truth = _thumb_bent(model)
    q = truth.angles
    views = _draw(fitter, truth, hidden=(0, 1, 2), occluding=(0, 1, 2))  # the object
    fit = fitter.fit(views, truth, warm=True)
    _, count = fitter.part_residuals(model.forward(truth), views)
    assert count[0].sum() == 0  # no contour point is the thumb's
    assert fit.accepted
    assert abs(fit.pose.angles[0] - q[0]) < 0.2
    assert np.linalg.norm(fit.tips[0] - model.forward(truth)[4]) < 0.01


def test_finger_search_leaves_a_hidden_little_finger_for_a_gain_within_its_margin() -> None:
    """A little finger behind the object (no contour point is its) leaves the cost
    nearly flat: a variant a hair cheaper than the fit must not swing it (the old search,
    any gain winning, curled it on to 41 mm off; ``search_margin`` 0 does the same)."""
    model = HandModel.default()
    q = _pose(model).angles.copy()
    q[17:20] = (0.9, 1.08, model.couplings[4] * 1.08)
    truth = HandPose(side="right", wrist_pose=_pose(model).wrist_pose, angles=q)
    tip = model.forward(truth)[20]
    off = []
    for margin in (0.02, 0.0):
        fitter = SilhouetteFitter(default_rig(), model, ModelFitConfig(search_margin=margin))
        views = _draw(fitter, truth, hidden=(12, 13, 14), occluding=(12, 13, 14))
        _, count = fitter.part_residuals(model.forward(truth), views)
        assert count[4].sum() == 0  # no contour point is the little finger's
        fit = fitter.fit(views, truth, warm=True)
        assert fit.accepted
        off.append(float(np.linalg.norm(fit.tips[4] - tip)))
    kept, swung = off
    assert kept < 0.01 and swung > 0.02, off


def test_search_margin_outside_its_range_is_refused() -> None:
    for bad in (-0.01, 1.0):
        with pytest.raises(ConfigError, match="search_margin"):
            ModelFitConfig(search_margin=bad)
