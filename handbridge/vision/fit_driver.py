"""The silhouette model fit run by the tracker over frames (`FitDriver`): warm fits
from a constant-velocity prediction of the last fits, a cold search spread over frames
from a fixed layout of starts when there is none, and the fit's tips and palm merged
into the frame's `HandEstimate`.

Cold starts: the last accepted fit (held ``fit.hold`` s), the IK of the measured tips at
the palm estimate, the palm estimate and turns of it, and orientations of a frame along
the left blob's major axis (`_blob_rotations`), each with the generic postures. Which of
an accepted fit's tips are reported is `handbridge.vision.tip_verdict`'s (`TipJudge`);
a finger no contour point belongs to is predicted from its nearest fingers seen
(``fit.blind_synergy``: their proportions, its tip at their tips' depth), and where
that prediction's tip lies on both hand masks and on a part cut off by the object (a
fingertip beyond the object the fit's finger misses) the next warm fit starts from it.
Slivers the other view does not show leave the silhouettes first (`handbridge.vision.slivers`).
Units: metres, radians, pixels, seconds.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handbridge.errors import HandbridgeError
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.stereo import StereoRig
from handbridge.vision.estimate import HandEstimate
from handbridge.vision.model_fit import (
    MODEL_FIT_CONFIDENCE,
    MODEL_HIDDEN_CONFIDENCE,
    MODEL_OUTLINED_CONFIDENCE,
    FitResult,
    FitShape,
    Silhouette,
    SilhouetteFitter,
    prepare_silhouette,
)
from handbridge.vision.sliver_tips import with_sliver_tips
from handbridge.vision.slivers import SLIVER_MARGIN, SLIVER_NEARER, paired_slivers
from handbridge.vision.tip_verdict import TipJudge, initial_verdicts
from handbridge.vision.tracker_config import TrackerConfig
from handbridge.vision.views import View, ViewProcessor

if TYPE_CHECKING:
    from handbridge.vision.detector.fusion import DetectedHand


# [px] a warm fit on the hand blob alone (`FitDriver.alone_retry`) stands in for the
# rejected fit on the hand with its parts only this close (under the 0.5 px that accepts
# a fit): on the tuning renders (handover seed 51) looser ones held a palm 5 cm off
ALONE_RMS_PX = 0.3


def _cube_rotations() -> np.ndarray:
    """(24, 3, 3) the rotations that map the coordinate axes onto themselves."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            r = np.zeros((3, 3))
            r[np.arange(3), perm] = signs
            if np.linalg.det(r) > 0:
                out.append(r)
    return np.array(out)


_CUBE_ROTATIONS = _cube_rotations()


def _blob_rotations(rolls: int) -> np.ndarray:
    """(2 rolls + 16, 3, 3) orientations of a cold start relative to a blob frame (long
    axis z along the blob's major axis, x toward the cameras): ``rolls`` turns about
    z, also with z reversed (the forearm rotates the hand about its long axis), then the
    16 axis-aligned orientations whose long axis leaves the major axis (a hand seen end
    on, or across)."""
    out = []
    for flip in (np.eye(3), np.diag([1.0, -1.0, -1.0])):
        for k in range(rolls):
            a = 2.0 * np.pi * k / rolls
            c, s = np.cos(a), np.sin(a)
            out.append(flip @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    out += [g for g in _CUBE_ROTATIONS if abs(g[2, 2]) < 0.5]
    return np.array(out)


class FitDriver:
    """The tracker's use of the silhouette fit, frame after frame (see the module
    docstring).

    Args:
        rig: the stereo rig.
        model: the tracked hand's model.
        config: the tracker's settings (``fit``, ``model_fit_mode``, ``filters``).
        views: the left and right `ViewProcessor` (their occluders).
    """

    def __init__(
        self,
        rig: StereoRig,
        model: HandModel,
        config: TrackerConfig,
        views: tuple[ViewProcessor, ViewProcessor],
    ) -> None:
        self.rig = rig
        self.config = config
        self._views = views
        self.shape: FitShape | None = None  # the outline's shape (`set_shape`)
        self.set_model(model)
        # this frame's fit and the silhouettes it explains, or None (see `update`)
        # and the triangulated contour (M, 3) [m]
        self.last_fit: tuple[tuple[Silhouette, Silhouette], FitResult, np.ndarray] | None = None
        # per tip, why this frame's fit reports it or not (`tip_verdict.VERDICTS`; diagnostics)
        self.last_verdict: tuple[str, ...] = ("no_fit",) * 5
        self.blob_turns = _blob_rotations(config.fit.cold_rolls)
        # Turns of the palm estimate for cold starts: none, its half turns about each of
        # its axes (a coarse frame's axes may come with the wrong signs: the long axis
        # reversed puts the wrist at the fingers), small turns about them.
        turns = [np.eye(3), np.diag([-1.0, -1.0, 1.0])]
        turns += [np.diag([-1.0, 1.0, -1.0]), np.diag([1.0, -1.0, -1.0])]
        for ax in range(3):
            for sgn in (-1.0, 1.0):
                rv = np.zeros(3)
                rv[ax] = sgn * config.fit.cold_turn
                turns.append(cv2.Rodrigues(rv)[0])
        self.cold_turns = turns
        # whether a warm fit the hand with its parts rejects, after a fit on the hand
        # blob alone (a cold one), is fitted again on the blob alone, its parts as
        # occluder: the two-hand tracker sets it (a hand's parts may be the other's); a
        # setting of the tracker, kept over `reset`
        self.alone_retry = False
        self.reset()

    def set_model(self, model: HandModel) -> None:
        """Fit ``model`` from now on (e.g. rescaled to the measured hand); the warm
        starts and the cold-search state are kept."""
        self.model = model
        self.fitter = SilhouetteFitter(self.rig, model, self.config.fit, self.shape)
        radii = np.asarray(model.finger_radii, dtype=np.float64)
        self.judge = TipJudge(self.rig, self.config, self.fitter, radii)  # tip verdicts
        # the generic postures of cold starts and each one's silhouette centre (hand
        # frame: where a cold start meets the blobs)
        self.hyp = self.fitter.hypotheses()
        self.centres = self.fitter.centre_offsets(self.hyp)

    def set_shape(self, shape: FitShape) -> None:
        """Fit the outline ``shape`` from now on (the hand's measured shape,
        `handbridge.vision.hand_shape`); the warm starts and the cold search are kept."""
        self.shape = shape
        self.set_model(self.model)

    def reset(self) -> None:
        """Forget every model-fit state: warm starts, held fit, cold-search progress."""
        self.prev: HandPose | None = None  # the last fit (warm start, prior centre)
        self.prev_time = -np.inf
        self.older: HandPose | None = None  # the fit before (velocity)
        self.older_time = -np.inf
        self.wait = 0  # frames to wait before the next cold search
        self.fails = 0  # rejected fits in a row
        # the last accepted fit, held over a gap as a cold start; the spread cold search
        self.last: HandPose | None = None
        self.last_time = -np.inf
        self.cold_tried: np.ndarray | None = None  # (K,) frame of each start's try
        # this frame's cold search step, where it refined no start: its best screened
        # start's rms [px] (`ColdStep.screen_px`)
        self.cold_miss_px: float | None = None
        # whether a cold step may refine none of its starts when even the best screens
        # badly (`SilhouetteFitter.fit_starts`' give_up): the tracker clears it while the
        # hand's size is still being measured
        self.give_up = True
        # whether the hand's last accepted fit was on its blob alone (a cold step's, or
        # a warm fit's retry on the blob alone)
        self.fitted_alone = False
        # this frame's cold search: the poses of its other refined starts (`ColdStep`)
        self.cold_others: tuple[HandPose, ...] = ()
        self.cold_round = 0

    def forget_warm_start(self) -> None:
        """A new hand track (or none): the next fit does not start from the last one
        (the held fit and the cold search stay)."""
        self.prev = None

    # -------------------------------------------------------------------- starts
    def predicts(self, t: float) -> bool:
        """Whether `prediction` at ``t`` [s] gives a warm start (not None), without
        making it: a last fit within ``max_gap``."""
        return self.prev is not None and not t - self.prev_time > self.config.filters.max_gap

    def prediction(self, t: float) -> tuple[HandPose, HandPose] | None:
        """Warm start (constant-velocity prediction) and prior centre (the last fit)."""
        prev = self.prev
        if prev is None or t - self.prev_time > self.config.filters.max_gap:
            return None
        older = self.older
        if older is None or self.prev_time - self.older_time <= 0.0:
            return prev, prev
        ratio = min((t - self.prev_time) / (self.prev_time - self.older_time), 2.0)
        w0, w1 = older.wrist_pose, prev.wrist_pose
        rel = w0[:3, :3].T @ w1[:3, :3]
        rv, _ = cv2.Rodrigues(rel)
        step, _ = cv2.Rodrigues(rv * ratio)
        w = np.eye(4)
        w[:3, :3] = w1[:3, :3] @ step
        w[:3, 3] = w1[:3, 3] + ratio * (w1[:3, 3] - w0[:3, 3])
        lim = np.asarray(self.model.limits, dtype=np.float64)
        q = np.clip(prev.angles + ratio * (prev.angles - older.angles), lim[:, 0], lim[:, 1])
        pred = HandPose(side=prev.side, wrist_pose=w, angles=q)
        return pred, prev

    def cold_starts(
        self,
        vl: View,
        vr: View,
        palm_pose: np.ndarray,
        tips: np.ndarray,
        t: float,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Starts of a cold fit: wrist poses (K, 4, 4) and angles (K, 20), or None.

        A fixed layout (a missing seed is a NaN pose, skipped by the fitter), so that a
        search spread over frames can tell which starts it has tried: the last accepted
        fit (held up to ``fit.hold`` s: its own pose, and its angles at the palm
        estimate), the IK of the tracker's tips at the palm estimate, the palm estimate,
        its half turns about its three axes and six turns of ``fit.cold_turn`` about them
        with the generic postures (a turned estimate whose posture's silhouette centre
        lies more than ``fit.cold_recentre`` from the triangulated blob centroids is
        moved there), and the orientations of a frame whose long axis follows the left
        blob's major axis (`_blob_rotations`: ``fit.cold_rolls`` turns about it both
        ways, and the axis-aligned ones across it) with the generic postures, each
        posture's silhouette centre (`SilhouetteFitter.centre_offsets`) at the
        triangulated blob centroids.
        """
        hyp = self.hyp
        n_h = len(hyp)
        turns = self.cold_turns
        k = 3 + n_h * len(turns) + n_h * len(self.blob_turns)
        poses = np.full((k, 4, 4), np.nan)
        angles = np.zeros((k, 20))
        palm_ok = bool(np.isfinite(palm_pose).all())
        last = self.last
        if last is not None and 0.0 <= t - self.last_time <= self.config.fit.hold:
            poses[0], angles[0] = last.wrist_pose, last.angles
            if palm_ok:
                poses[1], angles[1] = palm_pose, last.angles
        if palm_ok and np.isfinite(tips).all():
            try:
                ik = self.model.inverse(tips, palm_pose)
                poses[2], angles[2] = palm_pose, ik.angles
            except HandbridgeError:
                pass
        c3 = None
        if vl.blob is not None and vr.blob is not None:
            c3 = self.rig.triangulate(
                np.array([vl.blob.centroid]), np.array([vr.blob.centroid]), "midpoint"
            )[0]
            if not (np.isfinite(c3).all() and c3[2] > 0.05):
                c3 = None
        centres = self.centres  # (n_h, 3) each posture's silhouette centre
        i = 3
        for g in turns:
            if palm_ok:
                r = palm_pose[:3, :3] @ g
                w = np.tile(palm_pose, (n_h, 1, 1))
                w[:, :3, :3] = r
                if c3 is not None:
                    # a posture's centre away from the blobs' (a half turn about a short
                    # axis moves it a hand length; a palm held from older frames lags):
                    # the turned orientation, moved to the blobs
                    off = w[:, :3, 3] + centres @ r.T - c3
                    far = np.linalg.norm(off, axis=1) > self.config.fit.cold_recentre
                    w[far, :3, 3] = c3 - centres[far] @ r.T
                poses[i : i + n_h] = w
            angles[i : i + n_h] = hyp
            i += n_h
        if c3 is not None and vl.blob is not None:
            ang = float(vl.blob.ellipse[4])
            z = np.array([np.cos(ang), np.sin(ang), 0.0])
            x = np.array([0.0, 0.0, -1.0])
            base = np.column_stack([x, np.cross(z, x), z])
            for g in self.blob_turns:
                r = base @ g
                poses[i : i + n_h] = np.eye(4)
                poses[i : i + n_h, :3, :3] = r
                poses[i : i + n_h, :3, 3] = c3 - centres @ r.T
                angles[i : i + n_h] = hyp
                i += n_h
        if not np.isfinite(poses).all(axis=(1, 2)).any():
            return None
        return poses, angles

    def cold_step(
        self,
        views: tuple[Silhouette, Silhouette],
        starts: tuple[np.ndarray, np.ndarray],
        tips: np.ndarray,
        measured: np.ndarray,
        frame: int,
    ) -> FitResult | None:
        """One frame (number ``frame``) of the cold search spread over frames: the
        ``cold_per_frame`` best starts not tried in the last ``cold_retry`` frames are
        refined (the hand moves: a start that failed some frames ago may hold now);
        after ``cold_rounds`` frames without an accepted fit it pauses ``cold_wait``
        frames and goes on down the ranking; with every start recently tried it starts
        over (after the pause)."""
        poses, angles = starts
        tried = self.cold_tried  # (K,) frame each start was last refined
        if tried is None or len(tried) != len(poses):
            tried = np.full(len(poses), -(2**62), np.int64)
            self.cold_round = 0
        recent = frame - tried < self.config.fit.cold_retry
        step = self.fitter.fit_starts(
            views, poses, angles, tips, measured, exclude=recent, give_up=self.give_up
        )
        self.cold_others = step.others
        self.cold_miss_px = step.screen_px
        tried[step.refined] = frame
        recent[step.refined] = True
        self.cold_tried = tried
        self.cold_round += 1
        if step.fit is None or not step.fit.accepted:
            finite = np.isfinite(poses).all(axis=(1, 2))
            if recent[finite].all():  # all tried: start over from the top of the ranking
                self.cold_tried = None
            if self.cold_round >= self.config.fit.cold_rounds or self.cold_tried is None:
                # a pause, then on down the ranking (the top starts failed already)
                self.cold_round = 0
                self.wait = self.config.fit.cold_wait
        return step.fit

    # ---------------------------------------------------------------------- frame
    def update(
        self,
        est: HandEstimate,
        vl: View,
        vr: View,
        images: tuple[np.ndarray, np.ndarray],
        contour3d: np.ndarray,
        t: float,
        frame: int,
        detected: DetectedHand | None = None,
        refit: bool = False,
        share_rms_px: float = 0.0,
    ) -> HandEstimate:
        """The frame's estimate with tips and palm from the silhouette model fit (see
        ``TrackerConfig.model_fit``).

        With ``detected`` (the keypoint detector's hand this frame) a cold start is
        seeded from its pose (the spread cold search runs only when that fit fails),
        and detected tips the contour does not measure are anchors (`DetectedHand`).

        Warm-started from a constant-velocity prediction of the last two fits; a tip the
        images do not support (hidden by an object) is never reported as seen from the
        fit: a measured one stays measured, an unmeasured one takes the fit's predicted
        value, flagged not seen. A fit rejected on its rms may pass as a partial fit
        (`SilhouetteFitter.partial`, checked against ``contour3d`` (M, 3) [m], the
        triangulated contour): it fills only unmeasured tips of its fitted fingers and
        an unreliable palm, flagged ``"model_partial"``.

        ``refit``: this frame's fit again after its first was rejected (from a pose the
        hand-size search fitted at a new size, `HandTracker`): a tip the contour did not
        measure is reported from it only where the outline shows it (as for a tip beside
        an object, `SilhouetteFitter.tip_evidence`).

        ``share_rms_px`` [px]: the warm fit is accepted up to this rms (the hand on its
        share of a blob merged with the other hand; 0: ``fit.max_rms_px`` alone).
        """
        fitter = self.fitter
        cfg = self.config.fit
        self.last_fit = None
        self.cold_others = ()
        self.cold_miss_px = None
        tips, seen, conf = est.tips, est.seen, est.confidence
        palm_bad = est.palm_confidence < 0.5 or "palm_unreliable" in est.flags
        mode = self.config.model_fit_mode
        self.last_verdict = initial_verdicts(seen, "no_fit")
        if seen.all() and not palm_bad and mode != "replace":
            return est
        if vl.mask is None or vr.mask is None or len(vl.contour) < 8 or len(vr.contour) < 8:
            return est
        pred = self.prediction(t)
        starts = None
        seed = detected.seed if detected is not None and pred is None else None
        if pred is None and seed is None:
            if self.wait > 0:  # the last cold search failed: wait a few frames
                self.wait -= 1
                self.last_verdict = initial_verdicts(seen, "cold_wait")
                return est
            starts = self.cold_starts(vl, vr, est.palm_pose, tips, t)
            if starts is None:
                return est
        # a sliver seen in one view only (a skin speck beside an object, or a fingertip
        # the other view hides) leaves the silhouettes
        # (at the depths of the predicted fingers' ends, else about the palm estimate's)
        kp_pred = None if pred is None else self.model.forward(pred[0])  # predicted keypoints
        if kp_pred is not None:
            ends = list(TIP_INDICES) + [i - 1 for i in TIP_INDICES]
            z = kp_pred[ends, 2]
            depths = (float(z.min()) - SLIVER_MARGIN, float(z.max()) + SLIVER_MARGIN)
        elif np.isfinite(est.palm_pose).all():
            z0 = float(est.palm_pose[2, 3])
            depths = (z0 - SLIVER_NEARER, z0 + SLIVER_MARGIN)
        else:
            depths = (np.nan, np.nan)
        vl, vr = paired_slivers(self.rig, (vl, vr), depths)
        # a cold search fits the hand blob alone (its parts beyond an object count as
        # occluder): on the eval's grasps, starts from the generic postures reach an
        # accepted fit sooner so; warm fits explain the parts too
        whole = pred is not None
        occ = (
            self._views[0].occluder(images[0], vl, frame, whole),
            self._views[1].occluder(images[1], vr, frame, whole),
        )
        ml, mr = (vl.silhouette, vr.silhouette) if whole else (vl.mask, vr.mask)
        if ml is None or mr is None:  # pragma: no cover - checked above
            return est
        n, sc = cfg.contour_samples, cfg.sdf_scale
        views = (
            prepare_silhouette(ml, vl.origin, vl.outline(whole), n, occ[0], scale=sc),
            prepare_silhouette(mr, vr.origin, vr.outline(whole), n, occ[1], scale=sc),
        )
        measured = seen & (conf >= 1.0)
        fit: FitResult | None
        cold_alone = not whole  # the fit is on the blob alone (a cold one)
        if pred is not None and kp_pred is not None:
            expect = kp_pred[list(TIP_INDICES)]
            if measured.any():  # anchors only where they agree with the prediction
                measured &= np.linalg.norm(tips - expect, axis=1) <= cfg.anchor_gate
            anchor, anchored, sigma = tips, measured, None
            if detected is not None:  # detected tips where the contour measured none,
                # weighted by the detection's own uncertainty
                anchor, anchored = detected.anchors(tips, measured, expect)
                sigma = detected.tip_sigma(measured, anchored, cfg.tip_sigma)
            # the warm fit from the prediction, on the given silhouettes
            warm_fit = functools.partial(
                fitter.fit,
                init=pred[0],
                warm=True,
                tips=anchor,
                tips_seen=anchored,
                prior=pred[1],
                tip_sigma=sigma,
            )
            fit = warm_fit(views)
            bl, br = vl.mask, vr.mask  # the hand blobs alone
            retry_alone = (
                not fit.accepted
                and self.alone_retry
                and self.fitted_alone
                and bool(vl.parts or vr.parts)
            )
            if retry_alone and bl is not None and br is not None:
                # the blob alone, as the cold search that found the hand fitted it
                occ_alone = (
                    self._views[0].occluder(images[0], vl, frame, False),
                    self._views[1].occluder(images[1], vr, frame, False),
                )
                ol, orr = occ_alone
                alone = (
                    prepare_silhouette(bl, vl.origin, vl.outline(False), n, ol, scale=sc),
                    prepare_silhouette(br, vr.origin, vr.outline(False), n, orr, scale=sc),
                )
                retry = warm_fit(alone)
                if retry.accepted and retry.rms_px <= ALONE_RMS_PX:
                    fit, views, occ = retry, alone, occ_alone
                    cold_alone = True
            if (
                not fit.accepted
                and fit.rms_px <= share_rms_px
                and bool(np.isfinite(fit.keypoints).all())
            ):
                # a share's cut through a blob merged with the other hand is not the
                # hand's outline: its warm fit holds to a looser bound
                fit = fit._replace(accepted=True)
        elif seed is not None and detected is not None:
            # a cold start seeded by the detection: one warm fit from its pose; the
            # spread cold search only when that fails
            anchor, anchored = detected.anchors(tips, measured, None)
            sigma = detected.tip_sigma(measured, anchored, cfg.tip_sigma)
            fit = fitter.fit(
                views, seed, warm=True, tips=anchor, tips_seen=anchored, prior=seed, tip_sigma=sigma
            )
            if not fit.accepted and self.wait == 0:
                starts = self.cold_starts(vl, vr, est.palm_pose, tips, t)
                cold = (
                    None if starts is None else self.cold_step(views, starts, tips, measured, frame)
                )
                if cold is not None and cold.rms_px < fit.rms_px:
                    fit = cold
        elif starts is not None:
            fit = self.cold_step(views, starts, tips, measured, frame)
        else:  # pragma: no cover - a cold frame always has starts here
            return est
        if fit is not None:
            self.last_fit = (views, fit, contour3d)
        part = None
        if fit is not None and not fit.accepted and fit.rms_px <= cfg.partial_rms_px:
            part = fitter.partial(fit, views, contour3d)
        partial = part is not None and part.accepted
        if fit is None or not (fit.accepted or partial):
            # a first near miss seeds the next frame's fit (not output); a clear miss or
            # a second one in a row waits (cold fits cost more)
            self.fails += 1
            near = fit is not None and bool(fit.rms_px <= cfg.seed_rms_px) and self.fails < 2
            self.prev = fit.pose if near and fit is not None else None
            self.older = None
            self.prev_time = t
            self.last_verdict = initial_verdicts(seen, "fit_rejected")
            return est
        self.fails = 0
        self.wait = 0
        self.fitted_alone = cold_alone
        self.cold_tried = None
        self.cold_round = 0
        self.last, self.last_time = fit.pose, t
        self.older, self.older_time = self.prev, self.prev_time
        self.prev = fit.pose
        self.prev_time = t
        judged = self.judge.judge(
            fit, part if partial else None, seen, views, (vl, vr), occ, contour3d, refit, images
        )
        if judged.crossed.any():
            # neighbouring fingers swapped: the next warm start takes their abductions
            # at zero (the prior then pulls them apart)
            q = fit.pose.angles.copy()
            q[4 * np.flatnonzero(judged.crossed)] = 0.0
            self.prev = HandPose(side=fit.pose.side, wrist_pose=fit.pose.wrist_pose, angles=q)
            self.older = None
        if part is not None and partial:  # a partial fit fills only unmeasured tips
            mode = "fill"
            est = est.flagged("model_partial")
        self.last_verdict = judged.verdict
        est = self._merged(
            est, fit, views, judged.support, mode, palm_bad, judged.outlined, (vl, vr)
        )
        return with_sliver_tips(est, judged.cut, judged.shown, MODEL_FIT_CONFIDENCE)

    def _merged(
        self,
        est: HandEstimate,
        fit: FitResult,
        views: tuple[Silhouette, Silhouette],
        support: np.ndarray,
        mode: str,
        palm_bad: bool,
        outlined: np.ndarray | None = None,
        masks: tuple[View, View] | None = None,
    ) -> HandEstimate:
        """``est`` with the accepted ``fit``'s tips where ``support`` (5,) bool and the
        mode allow (the others the images do not show keep the fit's value, flagged
        not seen), and its palm where the mode or an unreliable palm asks; the tips of
        ``outlined`` (5,) bool (withheld by the evidence tests, their finger on the
        outline) are reported with `MODEL_OUTLINED_CONFIDENCE`."""
        seen, tips, conf = est.seen, est.tips, est.confidence
        outlined = np.zeros(5, bool) if outlined is None else outlined & ~seen
        fill = (np.ones(5, bool) if mode == "replace" else ~seen) & support
        fill |= outlined
        # a tip the images do not show (hidden by the object) keeps the fit's value,
        # which the silhouette and the occluder still bound, flagged not seen
        hidden = ~seen & ~fill
        fit_tips = fit.tips
        if self.config.fit.blind_synergy and hidden[1:].any() and support[1:].any():
            # a hidden finger no contour point belongs to (its pose is not observed at
            # all: behind a held object) is predicted like the fingers seen: fingers
            # close together in a grasp; the fit itself warm-starts the next frame
            # unless a part cut off by the object shows where the prediction puts the tip
            _, count = self.fitter.part_residuals(fit.keypoints, views)
            blind = hidden & (count[:5].max(axis=1) == 0)
            # the fingers the fit's pose is observed by: shown, or contour points on them
            observed = (support | (count[:5].max(axis=1) > 0)) & ~blind
            if blind[1:].any():
                q = _synergy_angles(fit.pose.angles, blind, observed, self.model)
                pose = HandPose(side=fit.pose.side, wrist_pose=fit.pose.wrist_pose, angles=q)
                fit_tips = self.model.forward(pose)[list(TIP_INDICES)]
                if masks is not None and any(v.whole is not None for v in masks):
                    # a blind finger whose synergy tip lies on both hand masks and on
                    # a part cut off by an object in one view (a fingertip showing
                    # beyond the object the fit's finger misses; not a finger curled
                    # in front of the palm): the next warm start takes the synergy's
                    # angles for it
                    kp = self.model.forward(pose)
                    on, _ = self.judge.supported(kp, masks, (None, None))
                    on_part = np.zeros(5, bool)
                    for k, v in enumerate(masks):
                        if v.whole is not None and v.mask is not None:
                            pair = list(masks)
                            pair[k] = View(mask=v.whole & ~v.mask, origin=v.origin)
                            on_part |= self.judge.supported(kp, (pair[0], pair[1]), (None, None))[0]
                    restart = blind & on & on_part
                    if restart[1:].any():
                        q0 = _synergy_angles(fit.pose.angles, restart, observed, self.model)
                        self.prev = HandPose(
                            side=fit.pose.side, wrist_pose=fit.pose.wrist_pose, angles=q0
                        )
                        self.older = None
        tips = np.where((fill | hidden)[:, None], fit_tips, tips)
        conf = np.where(fill, MODEL_FIT_CONFIDENCE, np.where(hidden, MODEL_HIDDEN_CONFIDENCE, conf))
        conf = np.where(outlined, MODEL_OUTLINED_CONFIDENCE, conf)
        seen = seen | fill
        est = replace(est, tips=tips, seen=seen, confidence=conf)
        if fill.any() or palm_bad or mode != "fill":
            est = est.flagged("model_fitted")
        if palm_bad or mode != "fill":
            est = replace(
                est, palm_pose=fit.pose.wrist_pose.copy(), palm_confidence=MODEL_FIT_CONFIDENCE
            ).unflagged("palm_unreliable")
        if seen.all():
            return est.unflagged("predicted")
        if "predicted" not in est.flags:
            return est.flagged("predicted")
        return est


_SYNERGY_SCALES = np.linspace(0.5, 1.0, 11)
"""Fractions of its neighbours' flexion a blind finger's synergy tries (see
`_synergy_angles`)."""


def _synergy_angles(
    q: np.ndarray, blind: np.ndarray, shown: np.ndarray, model: HandModel
) -> np.ndarray:
    """(20,) joint angles [rad] ``q`` with every ``blind`` (5,) bool finger (index..little;
    the thumb never) predicted from its nearest ``shown`` (5,) bool neighbours
    (index..little, the fingers the images observe; both where two are as near): zero
    abduction and their mean flexion (mcp, pip, dip) times the fraction in
    `_SYNERGY_SCALES` whose fingertip lies nearest their tips' mean depth in front of the
    palm (the fingers of a grasp wrap one object, their tips on its surface: a shorter
    finger, such as the little beside the ring, curls less to reach it). Unchanged
    without a shown finger."""
    out = np.array(q, dtype=np.float64)
    src = np.array([f for f in range(1, 5) if shown[f]])
    todo = [f for f in range(1, 5) if blind[f] and not shown[f]]
    if not len(src) or not todo:
        return out
    sgn = 1.0 if model.side == "right" else -1.0  # the palm side along the hand's x
    depth = sgn * model.forward_hand(out)[list(TIP_INDICES), 0]
    trial = np.repeat(out[None], len(_SYNERGY_SCALES), axis=0)
    want = {}
    for f in todo:
        gap = np.abs(src - f)
        near = src[gap == gap.min()]
        flex = np.mean([out[4 * g + 1 : 4 * g + 4] for g in near], axis=0)
        want[f] = float(np.mean(depth[near]))
        trial[:, 4 * f] = 0.0
        trial[:, 4 * f + 1 : 4 * f + 4] = _SYNERGY_SCALES[:, None] * flex[None]
    lim = np.asarray(model.limits, dtype=np.float64)
    trial = np.clip(trial, lim[:, 0], lim[:, 1])
    tips = sgn * model.forward_hand(trial)[:, list(TIP_INDICES), 0]
    for f in todo:
        k = int(np.argmin(np.abs(tips[:, f] - want[f])[::-1]))  # ties: the larger fraction
        out[4 * f : 4 * f + 4] = trial[len(trial) - 1 - k, 4 * f : 4 * f + 4]
    return out


__all__ = ["FitDriver"]
