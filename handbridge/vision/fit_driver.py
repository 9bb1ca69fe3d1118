"""The silhouette model fit run by the tracker over frames (`FitDriver`): warm fits
from a constant-velocity prediction of the last fits, a cold search spread over frames
from a fixed layout of starts when there is none, and the fit's tips and palm merged
into the frame's `HandEstimate`.

Cold starts: the last accepted fit (held ``fit.hold`` s), the IK of the measured tips at
the palm estimate, the palm estimate and turns of it, and orientations of a frame along
the left blob's major axis (`_blob_rotations`), each with the generic postures. A fitted
tip counts as seen only where the images support it (on both hand masks; beside an
object, where it forms the hand's outline, `SilhouetteFitter.tip_evidence`); crossed
neighbouring fingers are not seen; a finger no contour point belongs to is predicted
like the fingers seen (``fit.blind_synergy``), and where that prediction's tip lies on
both hand masks and on a part cut off by the object (a fingertip beyond the object the
fit's finger misses) the next warm fit starts from it. A fingertip sliver under a part's
size (``TrackerConfig.sliver_area``) stays in a view's silhouette only where the other
view shows skin at the depths of the predicted fingers' ends (`_paired_slivers`).
Units: metres, radians, pixels, seconds.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from functools import partial
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handbridge.errors import HandbridgeError
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.jit import njit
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
from handbridge.vision.sliver_tips import sliver_tips, with_sliver_tips
from handbridge.vision.tracker_config import TrackerConfig
from handbridge.vision.views import View, ViewProcessor

if TYPE_CHECKING:
    from handbridge.vision.detector.fusion import DetectedHand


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
        self._sliver = partial(sliver_tips, rig, config.sliver_tips)
        self.shape: FitShape | None = None  # the outline's shape (`set_shape`)
        self.set_model(model)
        # this frame's fit and the silhouettes it explains, or None (see `update`)
        # and the triangulated contour (M, 3) [m]
        self.last_fit: tuple[tuple[Silhouette, Silhouette], FitResult, np.ndarray] | None = None
        # per tip, why this frame's fit reports it or not (`VERDICTS`; diagnostics)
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
        self.reset()

    def set_model(self, model: HandModel) -> None:
        """Fit ``model`` from now on (e.g. rescaled to the measured hand); the warm
        starts and the cold-search state are kept."""
        self.model = model
        self.fitter = SilhouetteFitter(self.rig, model, self.config.fit, self.shape)
        self._tip_radii = np.asarray(model.finger_radii, dtype=np.float64)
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
        # this frame's cold search: the poses of its other refined starts (`ColdStep`)
        self.cold_others: tuple[HandPose, ...] = ()
        self.cold_round = 0

    def forget_warm_start(self) -> None:
        """A new hand track (or none): the next fit does not start from the last one
        (the held fit and the cold search stay)."""
        self.prev = None

    # -------------------------------------------------------------------- starts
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
        step = self.fitter.fit_starts(views, poses, angles, tips, measured, exclude=recent)
        self.cold_others = step.others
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

    # ------------------------------------------------------------------ evidence
    def supported(
        self,
        fit_kp: np.ndarray,
        views: tuple[View, View],
        occluders: tuple[np.ndarray | None, np.ndarray | None],
        end: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(5,) bool each: whether each fitted tip's tip-sphere centre, or the point
        ``fit.support_end`` of its radius from the centre toward the tip (a fingertip
        showing only its end beyond an object), falls on the hand mask (within a pixel)
        in both images (a tip hidden by an object is not supported), and whether an
        occluder pixel lies within ``fit.support_near`` tip radii of it in either image
        (beside an object: `SilhouetteFitter.tip_evidence` decides). Without ``end``
        the centre alone counts."""
        d = fit_kp[list(TIP_INDICES)] - fit_kp[[3, 7, 11, 15, 19]]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        centres = fit_kp[list(TIP_INDICES)] - d * self._tip_radii[:, None]
        # a fingertip beyond an object may show only its end (a sliver): the point
        # ``fit.support_end`` of the way from the sphere's centre to the tip counts too
        frac = self.config.fit.support_end if end else 0.0
        ends = centres + frac * d * self._tip_radii[:, None]
        ok = np.ones(5, bool)
        near = np.zeros(5, bool)
        projected = zip(self.fitter.project(centres), self.fitter.project(ends), strict=True)
        for k, ((uv, uv_end), v, occ) in enumerate(zip(projected, views, occluders, strict=True)):
            sil = v.silhouette
            if sil is None:
                return np.zeros(5, bool), near
            o = np.asarray(v.origin)
            p = np.nan_to_num(np.rint(uv - o), nan=-10).astype(np.int64)
            pe = np.nan_to_num(np.rint(uv_end - o), nan=-10).astype(np.int64)
            on = np.ones(5, bool)
            _on_mask(p, sil, on)
            on_end = np.ones(5, bool)
            _on_mask(pe, sil, on_end)
            ok &= on | on_end
            if occ is not None:
                f = float(self.rig.left.fx if k == 0 else self.rig.right.fx)
                r_m = self.config.fit.support_near * self._tip_radii  # [m]
                rad = np.ceil(f * r_m / np.maximum(centres[:, 2], 0.05))
                _near_occluder(p, occ, rad.astype(np.int64), near)
        return ok, near

    def on_hand(self, fit_kp: np.ndarray, views: tuple[View, View]) -> np.ndarray:
        """(5,) bool: fitted tips whose tip-sphere centre falls on the hand's own mask
        (``View.mask``, without the parts cut off by an object; within a pixel) in both
        views."""
        hand = tuple(View(mask=v.mask, origin=v.origin) for v in views)
        return self.supported(fit_kp, (hand[0], hand[1]), (None, None), end=False)[0]

    def joints_on_masks(self, fit_kp: np.ndarray, views: tuple[View, View]) -> np.ndarray:
        """(5,) bool: fingers (FINGERS order) of keypoints ``fit_kp`` (21, 3) [m] whose
        two distal joints (thumb: mcp and ip; fingers: pip and dip) both fall on the
        hand silhouette (within a pixel) in both views."""
        ok = np.ones(5, bool)
        for joint in (2, 3):
            pts = fit_kp[[4 * f + joint for f in range(5)]]
            for uv, v in zip(self.fitter.project(pts), views, strict=True):
                sil = v.silhouette
                if sil is None:
                    return np.zeros(5, bool)
                p = np.nan_to_num(np.rint(uv - np.asarray(v.origin)), nan=-10).astype(np.int64)
                _on_mask(p, sil, ok)
        return ok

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
        """
        fitter = self.fitter
        cfg = self.config.fit
        self.last_fit = None
        self.cold_others = ()
        tips, seen, conf = est.tips, est.seen, est.confidence
        palm_bad = est.palm_confidence < 0.5 or "palm_unreliable" in est.flags
        mode = self.config.model_fit_mode
        self.last_verdict = _verdicts(seen, "no_fit")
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
                self.last_verdict = _verdicts(seen, "cold_wait")
                return est
            starts = self.cold_starts(vl, vr, est.palm_pose, tips, t)
            if starts is None:
                return est
        # a sliver seen in one view only (a skin speck beside an object, or a fingertip
        # the other view hides) leaves the silhouettes
        # (at the depths of the predicted fingers' ends, else about the palm estimate's)
        if pred is not None:
            ends = list(TIP_INDICES) + [i - 1 for i in TIP_INDICES]
            z = self.model.forward(pred[0])[ends, 2]
            depths = (float(z.min()) - _SLIVER_MARGIN, float(z.max()) + _SLIVER_MARGIN)
        elif np.isfinite(est.palm_pose).all():
            z0 = float(est.palm_pose[2, 3])
            depths = (z0 - _SLIVER_NEARER, z0 + _SLIVER_MARGIN)
        else:
            depths = (np.nan, np.nan)
        vl, vr = _paired_slivers(self.rig, (vl, vr), depths)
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
        if pred is not None:
            expect = self.model.forward(pred[0])[list(TIP_INDICES)]
            if measured.any():  # anchors only where they agree with the prediction
                measured &= np.linalg.norm(tips - expect, axis=1) <= cfg.anchor_gate
            anchor, anchored, sigma = tips, measured, None
            if detected is not None:  # detected tips where the contour measured none,
                # weighted by the detection's own uncertainty
                anchor, anchored = detected.anchors(tips, measured, expect)
                sigma = detected.tip_sigma(measured, anchored, cfg.tip_sigma)
            fit = fitter.fit(
                views,
                pred[0],
                warm=True,
                tips=anchor,
                tips_seen=anchored,
                prior=pred[1],
                tip_sigma=sigma,
            )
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
            self.last_verdict = _verdicts(seen, "fit_rejected")
            return est
        self.fails = 0
        self.wait = 0
        self.cold_tried = None
        self.cold_round = 0
        self.last, self.last_time = fit.pose, t
        self.older, self.older_time = self.prev, self.prev_time
        self.prev = fit.pose
        self.prev_time = t
        support, beside = self.supported(fit.keypoints, (vl, vr), occ)
        if refit:  # the first fit of this frame failed: only tips the outline shows
            beside = beside | ~seen
        verdict = np.where(seen, "contour", np.where(support, "fit", "mask")).astype(object)
        if beside.any():  # a tip next to an object: only where the outline shows it
            # (the fit cannot tell a finger behind the object from one curled in front
            # of the palm; the outline and the stereo depth can)
            support &= ~beside | fitter.tip_evidence(fit.keypoints, views, contour3d)
            verdict[~seen & (verdict == "fit") & ~support] = "occluder"
        crossed = _crossed_fingers(fit.keypoints, fit.pose.wrist_pose, cfg.cross_tol)
        if crossed.any():
            # neighbouring fingers swapped (e.g. ring and little around a held cylinder:
            # the outline fits either way): neither tip is seen, and the next warm start
            # takes their abductions at zero (the prior then pulls them apart); but of
            # two crossed fingers one whose tip forms the outline in both views while
            # the other's forms under half of it (a finger in front of its neighbour,
            # in random poses) is kept
            if cfg.cross_outline:
                counts = fitter.tip_outline_counts(fit.keypoints, views).min(axis=0)
                shown = fitter.tip_evidence(fit.keypoints, views, contour3d)
                crossed &= ~_crossed_winners(
                    fit.keypoints, fit.pose.wrist_pose, cfg.cross_tol, counts, shown
                )
            support &= ~crossed
            verdict[~seen & (verdict == "fit") & crossed] = "crossed"
            q = fit.pose.angles.copy()
            q[4 * np.flatnonzero(crossed)] = 0.0
            self.prev = HandPose(side=fit.pose.side, wrist_pose=fit.pose.wrist_pose, angles=q)
            self.older = None
        if part is not None and partial:
            # a partial fit (a hand partly hidden): only its fitted fingers, only where
            # the tracker measured nothing; its palm only for an unreliable one
            support &= part.fingers
            verdict[~seen & (verdict == "fit") & ~part.fingers] = "partial"
            mode = "fill"
            est = est.flagged("model_partial")
        outlined = np.zeros(5, bool)
        withheld = ~seen & (verdict == "occluder")
        if cfg.report_outlined and withheld.any():
            # the occluder test is fragile (clutter of non-background colours near the
            # tip counts as an object): a tip on both hand masks it withholds is still
            # reported, less confident, where its whole finger lies on the outline in
            # both views (a tip off a mask stays withheld: where the fit puts it the
            # images show no hand, e.g. behind a held object)
            outlined = withheld & fitter.outlined_fingers(fit.keypoints, views)
            if outlined.any():
                # only a tip whose sphere centre lies on the hand's own mask in both
                # views: not one on a part cut off by an object, nor one only whose end
                # lies on a mask (a thumb behind a held cylinder, fitted 10-17 mm off
                # in depth; a fingertip beyond the object forms the outline instead)
                outlined &= self.on_hand(fit.keypoints, (vl, vr))
            verdict[outlined] = "outlined"
        pairs = _overlapping_tips(fit.keypoints, self._tip_radii, cfg.overlap_tips)
        if pairs:
            # two fitted tips in one place (a thumb fitted through a held cylinder onto
            # the index tip showing beyond it): the images show one fingertip there,
            # the finger whose distal capsule less than half as many contour points
            # lie on as on the other's is not reported from it
            own = np.zeros(5, np.int64)
            for k, v in enumerate(views):
                prim, dist = fitter.nearest_primitives(fit.keypoints, v.contour, k)
                hit = prim[np.abs(dist) <= cfg.support_px]
                own += np.bincount(hit[hit < 15], minlength=15)[2::3]
            # only a finger fitted through an object (a joint off a hand mask; fingers
            # touching, one in front of the other, lie on the masks)
            lose = (
                _overlap_losers(pairs, own) & ~seen & ~self.joints_on_masks(fit.keypoints, (vl, vr))
            )
            support &= ~lose
            outlined &= ~lose
            verdict[lose & np.isin(verdict, ("fit", "outlined"))] = "overlap"
        ask = ~seen & ~support & ~outlined & np.isin(verdict, ("occluder", "mask"))  # slivers
        cut, shown = self._sliver((vl, vr), views, fit.keypoints, self._tip_radii, ask)
        verdict[shown] = "sliver"
        self.last_verdict = tuple(str(v) for v in verdict)
        est = self._merged(est, fit, views, support, mode, palm_bad, outlined, (vl, vr))
        return with_sliver_tips(est, cut, shown, MODEL_FIT_CONFIDENCE)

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
            if blind[1:].any():
                q = _synergy_angles(fit.pose.angles, blind, support)
                pose = HandPose(side=fit.pose.side, wrist_pose=fit.pose.wrist_pose, angles=q)
                fit_tips = self.model.forward(pose)[list(TIP_INDICES)]
                if masks is not None and any(v.whole is not None for v in masks):
                    # a blind finger whose synergy tip lies on both hand masks and on
                    # a part cut off by an object in one view (a fingertip showing
                    # beyond the object the fit's finger misses; not a finger curled
                    # in front of the palm): the next warm start takes the synergy's
                    # angles for it
                    kp = self.model.forward(pose)
                    on, _ = self.supported(kp, masks, (None, None))
                    on_part = np.zeros(5, bool)
                    for k, v in enumerate(masks):
                        if v.whole is not None and v.mask is not None:
                            pair = list(masks)
                            pair[k] = View(mask=v.whole & ~v.mask, origin=v.origin)
                            on_part |= self.supported(kp, (pair[0], pair[1]), (None, None))[0]
                    restart = blind & on & on_part
                    if restart[1:].any():
                        q0 = _synergy_angles(fit.pose.angles, restart, support)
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


VERDICTS: tuple[str, ...] = (
    "contour",
    "fit",
    "outlined",
    "sliver",
    "mask",
    "occluder",
    "crossed",
    "overlap",
    "partial",
    "fit_rejected",
    "cold_wait",
    "no_fit",
)
"""Why `FitDriver.update` reports a tip or not (``last_verdict``): measured by the
contour; reported from the fit; reported from the fit though the occluder test withheld
it (on both hand masks), its finger on the outline in both views (``fit.report_outlined``);
measured at the far end of a sliver beyond an object (`sliver_tips`); withheld by the
fit's evidence (its tip-sphere centre off a hand mask, beside an object without the
outline showing it, crossed with a neighbour, fitted into another finger's tip with
fewer contour points of its own, not a fitted finger of a partial fit); no accepted fit
this frame (rejected, waiting after a failed cold search, not run)."""


_SLIVER_MARGIN = 0.03
"""[m] how far beyond the depths of the predicted fingers' ends (tips and distal
joints; or farther than the palm estimate) a sliver's match in the other view is
sought."""
_SLIVER_NEARER = 0.12
"""[m] without a prediction: how much nearer the cameras than the palm estimate (a
fingertip lies up to a hand length nearer)."""
_SLIVER_STEP = 0.005
"""[m] the depth step of that search."""
_SLIVER_PAIRED = 0.5
"""The fraction of a sliver's pixels that must fall on the other view's silhouette at
one of those depths."""


def _paired_slivers(
    rig: StereoRig, views: tuple[View, View], depths: tuple[float, float]
) -> tuple[View, View]:
    """``views`` without the slivers (``View.slivers``) that the other view does not
    show: at least `_SLIVER_PAIRED` of a sliver's pixels, moved as a point at its
    centroid moves between the views at some depth [m] (camera z) within ``depths``
    (near, far; NaN: none is kept), in steps of `_SLIVER_STEP`, must fall on the other
    view's silhouette."""
    out = list(views)
    for a in (0, 1):
        va, vb = views[a], views[1 - a]
        if va.slivers is None or va.whole is None:
            continue
        n, lab = cv2.connectedComponents(va.slivers.view(np.uint8), connectivity=8)
        drop = np.zeros_like(va.slivers)
        for j in range(1, n):
            ys, xs = np.nonzero(lab == j)
            keep = False
            sil_b = vb.silhouette
            if np.isfinite(depths).all() and sil_b is not None:
                ua = np.column_stack([xs, ys]) + np.asarray(va.origin, dtype=np.float64)
                cam = rig.left if a == 0 else rig.right
                ray = np.linalg.solve(cam.K, np.array([*ua.mean(axis=0), 1.0]))
                n_z = max(int(np.ceil((depths[1] - depths[0]) / _SLIVER_STEP)), 1) + 1
                z = np.linspace(max(depths[0], 0.05), max(depths[1], 0.05), n_z)
                pts = ray[None] * (z / ray[2])[:, None]
                if a == 1:  # right camera frame -> left camera frame
                    pts = (pts - rig.T) @ rig.R
                uv_b = rig.project(pts)[1 - a]
                hb, wb = sil_b.shape
                for off in uv_b - ua.mean(axis=0):
                    q = np.rint(ua + off - np.asarray(vb.origin)).astype(np.int64)
                    ok = (q[:, 0] >= 0) & (q[:, 0] < wb) & (q[:, 1] >= 0) & (q[:, 1] < hb)
                    hits = int(sil_b[q[ok, 1], q[ok, 0]].sum())
                    if hits >= _SLIVER_PAIRED * len(xs):
                        keep = True
                        break
            if not keep:
                drop |= lab == j
        if drop.any():
            whole = va.whole & ~drop
            grown = cv2.dilate(drop.view(np.uint8), np.ones((3, 3), np.uint8)) > 0
            o = np.asarray(va.origin)
            parts = []
            for c in va.parts:
                p0 = np.rint(c[0] - o).astype(np.int64)
                inside = 0 <= p0[1] < grown.shape[0] and 0 <= p0[0] < grown.shape[1]
                if not (inside and grown[p0[1], p0[0]]):
                    parts.append(c)
            rest = va.slivers & ~drop
            out[a] = replace(
                va,
                parts=parts,
                whole=whole if parts else None,
                slivers=rest if rest.any() else None,
            )
    return out[0], out[1]


def _verdicts(seen: np.ndarray, other: str) -> tuple[str, ...]:
    """Per tip: "contour" where ``seen`` (5,) bool, else ``other``."""
    return tuple("contour" if s else other for s in seen)


def _synergy_angles(q: np.ndarray, blind: np.ndarray, shown: np.ndarray) -> np.ndarray:
    """(20,) joint angles [rad] ``q`` with every ``blind`` (5,) bool finger (index..little;
    the thumb never) given the mean flexion (mcp, pip, dip) of the ``shown`` (5,) bool
    fingers (index..little) and zero abduction; unchanged without a shown finger."""
    out = np.array(q, dtype=np.float64)
    src = [f for f in range(1, 5) if shown[f]]
    if not src:
        return out
    flex = np.mean([out[4 * f + 1 : 4 * f + 4] for f in src], axis=0)
    for f in range(1, 5):
        if blind[f]:
            out[4 * f] = 0.0
            out[4 * f + 1 : 4 * f + 4] = flex
    return out


def _overlapping_tips(kp: np.ndarray, radii: np.ndarray, frac: float) -> list[tuple[int, int]]:
    """The pairs (i, j), i < j, of fingers (FINGERS order) of keypoints ``kp`` (21, 3)
    [m] whose tip spheres (``radii`` (5,) [m], centred a radius back from the tip along
    the distal segment) lie closer than ``frac`` times the sum of their radii: fitted
    into each other (touching fingertips, as in a pinch, lie a sum apart); none with
    ``frac`` 0."""
    tips = kp[list(TIP_INDICES)]
    d = tips - kp[[3, 7, 11, 15, 19]]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    c = tips - d * radii[:, None]
    out = []
    for i in range(5):
        for j in range(i + 1, 5):
            if np.linalg.norm(c[i] - c[j]) < frac * (radii[i] + radii[j]):
                out.append((i, j))
    return out


def _overlap_losers(pairs: list[tuple[int, int]], own: np.ndarray) -> np.ndarray:
    """(5,) bool: of each pair (i, j) of overlapping tips, the finger whose distal
    capsule has less than half as many contour points ``own`` (5,) on it as the
    other's (touching tips, as in a pinch, each form their own outline: neither)."""
    lose = np.zeros(5, bool)
    for i, j in pairs:
        lose[i] |= 2 * own[i] < own[j]
        lose[j] |= 2 * own[j] < own[i]
    return lose


def _crossed_winners(
    kp: np.ndarray, wrist: np.ndarray, tol: float, counts: np.ndarray, shown: np.ndarray
) -> np.ndarray:
    """(5,) bool: the crossed fingers (`_crossed_pairs`) whose tip the images show
    (``shown`` (5,) bool, `SilhouetteFitter.tip_evidence`) with more than twice the
    outline points ``counts`` (5,) (the fewer of the two views') of every neighbour it
    crosses."""
    win = np.zeros(5, bool)
    lose = np.zeros(5, bool)
    for i, j in _crossed_pairs(kp, wrist, tol):
        for a, b in ((i, j), (j, i)):
            if shown[a] and counts[a] > 2 * counts[b]:
                win[a] = True
            else:
                lose[a] = True
    return win & ~lose


def _crossed_pairs(kp: np.ndarray, wrist: np.ndarray, tol: float) -> list[tuple[int, int]]:
    """The pairs (f, f + 1) of neighbouring fingers (FINGERS order, index..little) of
    keypoints ``kp`` (21, 3) [m] whose tips lie across each other by more than ``tol``
    [m] along the palm's width (hand frame y of ``wrist`` (4, 4)): in the other order
    than their knuckles."""
    kh = (kp - wrist[:3, 3]) @ wrist[:3, :3]
    mcp = kh[[5, 9, 13, 17], 1]
    tip = kh[[8, 12, 16, 20], 1]
    out = []
    for f in range(3):
        s = np.sign(mcp[f] - mcp[f + 1])
        if s * (tip[f] - tip[f + 1]) < -tol:
            out.append((f + 1, f + 2))
    return out


def _crossed_fingers(kp: np.ndarray, wrist: np.ndarray, tol: float) -> np.ndarray:
    """(5,) bool: the fingers (index..little; the thumb never) of keypoints ``kp``
    (21, 3) [m] in a pair of `_crossed_pairs` (tips across each other by more than
    ``tol`` [m] along the palm's width of ``wrist`` (4, 4))."""
    out = np.zeros(5, bool)
    for i, j in _crossed_pairs(kp, wrist, tol):
        out[i] = out[j] = True
    return out


@njit
def _on_mask(p: np.ndarray, mask: np.ndarray, ok: np.ndarray) -> None:
    """One view's part of `FitDriver.supported`, in place on ``ok`` (5,) bool: a tip
    stays supported when one of the 3x3 pixels around its tip-sphere centre ``p``
    (5, 2) int64 (region pixels, u, v) is on ``mask`` (h, w) bool."""
    h, w = mask.shape
    for i in range(len(ok)):
        hit = False
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                x, y = p[i, 0] + dx, p[i, 1] + dy
                if 0 <= x < w and 0 <= y < h and mask[y, x]:
                    hit = True
        ok[i] = ok[i] and hit


@njit
def _near_occluder(p: np.ndarray, occ: np.ndarray, rad: np.ndarray, near: np.ndarray) -> None:
    """One view's occluder part of `FitDriver.supported`, in place on ``near`` (5,)
    bool: set where a pixel of ``occ`` (h, w) bool lies in the square of half-side
    ``rad`` (5,) [px] about the tip-sphere centre ``p`` (5, 2) int64 (region pixels;
    the square clipped to the region)."""
    oh, ow = occ.shape
    for i in range(len(near)):
        if near[i]:
            continue
        x0, y0, r = p[i, 0], p[i, 1], rad[i]
        ya, yb = min(max(y0 - r, 0), oh), min(max(y0 + r + 1, 0), oh)
        xa, xb = min(max(x0 - r, 0), ow), min(max(x0 + r + 1, 0), ow)
        for y in range(ya, yb):
            for x in range(xa, xb):
                if occ[y, x]:
                    near[i] = True
                    break
            if near[i]:
                break


__all__ = ["VERDICTS", "FitDriver"]
