"""`HandTracker`: a stereo pair in, a `HandObservation` out.

A frame's path through the stages, in the order `HandTracker.observe` runs them:

1. per view (`views.ViewProcessor`): skin probability and hysteresis at half resolution
   to find hand blobs in each image (with a detector fused, only inside each view's hand
   region, `hand_region.RegionGate`: the detector's recent keypoints, else the tracked
   hand's projection; also in step 3);
2. blob tracking in time and between the cameras (`tracking.StereoBlobTracker`);
3. per view: the hand's region at full resolution, its sub-pixel contour resampled to a
   fixed number of points, fingertip candidates (k-curvature, circle fits);
4. stereo contour matching (DTW or ICP, `matching`), then the tip candidates linked
   between the views and triangulated with the contour (`association.TipAssociation`);
5. identities (thumb..little) from the contour order or from the filtered 3D tips;
6. the palm pose (`estimate.PalmSolver`) and Kalman filtering in 3D
   (`estimate.HandFilter`), giving the frame's frozen `estimate.HandEstimate`;
7. with a keypoint detector, where it pays (`detector.fusion.DetectorFusion`): both
   views' hands found, paired and triangulated, a seed and anchors for the fit;
8. the silhouette model fit (`fit_driver.FitDriver`), which refines that estimate; each
   tip's source named, tips neither the contour nor the fit supports filled from the
   detection; with ``estimate_size``, the hand's length measured on that fit
   (`hand_size.HandSizeEstimator`; the stages' model rescaled when it moves);
9. online skin adaptation from the segmented hand.

The tracker never reads ``frame.truth``. Bad images raise `VisionError`; losing the hand
(or a missing image) gives an observation without a hand, flagged, never an exception.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import HandModel
from handbridge.stereo import StereoFrame, StereoRig
from handbridge.vision.association import TipAssociation
from handbridge.vision.blobs import Blob
from handbridge.vision.detector.base import KeypointDetector
from handbridge.vision.detector.fill_check import rejected_keypoints
from handbridge.vision.detector.fusion import DetectedHand, DetectorFusion, FusionConfig
from handbridge.vision.estimate import HandFilter, PalmSolver
from handbridge.vision.fit_driver import FitDriver
from handbridge.vision.hand_region import HandRegion, RegionGate
from handbridge.vision.hand_shape import HandShapeEstimator
from handbridge.vision.hand_size import HandSizeEstimator
from handbridge.vision.matching import MatchConfig, match_contours
from handbridge.vision.observation import HandObservation
from handbridge.vision.skin import AdaptiveSkin, SkinModel
from handbridge.vision.tracker_config import TrackerConfig
from handbridge.vision.tracking import StereoBlobTracker
from handbridge.vision.views import View, ViewProcessor


def check_image(image: object, rig_size: tuple[int, int], name: str) -> np.ndarray:
    """Validate one camera image against the rig; returns it as an ndarray.

    Raises:
        VisionError: naming the problem (not an array, empty, grayscale, BGRA, dtype,
            non-finite values, size different from the rig's).
    """
    if not isinstance(image, np.ndarray):
        raise VisionError(f"{name} image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise VisionError(f"{name} image is empty (shape {image.shape})")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        raise VisionError(
            f"{name} image is grayscale {image.shape}; the tracker needs (H, W, 3) BGR"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        what = "BGRA" if image.ndim == 3 and image.shape[2] == 4 else f"shape {image.shape}"
        raise VisionError(f"{name} image is {what}; the tracker needs (H, W, 3) BGR uint8")
    if image.dtype != np.uint8:
        if np.issubdtype(image.dtype, np.floating) and not np.isfinite(image).all():
            raise VisionError(f"{name} image holds NaN or infinite values")
        raise VisionError(f"{name} image has dtype {image.dtype}; the tracker needs uint8")
    sample = image[::16, ::16]  # a grayscale picture stored as BGR (B = G = R): no colour
    if (
        sample.max() > sample.min()
        and np.array_equal(sample[..., 0], sample[..., 1])
        and np.array_equal(sample[..., 1], sample[..., 2])
    ):
        raise VisionError(
            f"{name} image is grayscale (B = G = R everywhere); skin segmentation needs colour"
        )
    w, h = rig_size
    if image.shape[:2] != (h, w):
        raise VisionError(
            f"{name} image is {image.shape[1]}x{image.shape[0]} but the rig's {name} camera "
            f"is {w}x{h}"
        )
    return image


class HandTracker:
    """Stereo hand tracker (one hand). ``observe(frame) -> HandObservation``.

    Args:
        rig: the calibrated stereo rig of the images.
        config: settings.
        skin: skin model (the shipped default when None).
        model: human hand model for the geometry (default for ``config.side`` and
            ``config.hand_length`` when None).
        detector: a learned keypoint detector to fuse (`handbridge.vision.detector`), or
            None for the contour tracker and the model fit alone.
        fusion: when the detector runs and how its keypoints count.
        views: the two cameras' `ViewProcessor` to share with another tracker (two
            hands in one image: one skin model and one blob search per camera), or None
            for this tracker's own (built from ``skin``).
    """

    def __init__(
        self,
        rig: StereoRig,
        config: TrackerConfig | None = None,
        skin: SkinModel | None = None,
        model: HandModel | None = None,
        detector: KeypointDetector | None = None,
        fusion: FusionConfig | None = None,
        views: tuple[ViewProcessor, ViewProcessor] | None = None,
    ) -> None:
        self.rig = rig
        self.config = cfg = config or TrackerConfig()
        model = model or HandModel.default(side=cfg.side, hand_length=cfg.hand_length)
        self.model = model
        tip_radius = float(np.asarray(self.model.finger_radii, dtype=np.float64).max())
        if views is None:
            base = skin or SkinModel.default()
            self.skin = (AdaptiveSkin(base, cfg.skin), AdaptiveSkin(base, cfg.skin))
            views = (
                ViewProcessor(cfg, self.skin[0], float(rig.left.fx), tip_radius),
                ViewProcessor(cfg, self.skin[1], float(rig.right.fx), tip_radius),
            )
        else:
            self.skin = (views[0].skin, views[1].skin)
        self._views = views
        # the last measured frame's views (region, mask, contour, tips), or None
        self.last_views: tuple[View, View] | None = None
        self.blobs = StereoBlobTracker(cfg.tracking)
        self.match_config = MatchConfig(method=cfg.method)
        self._association = TipAssociation(rig, self.model, cfg)
        self._palm = PalmSolver(self.model, cfg)
        self._filter = HandFilter(cfg)
        self.tip_filter = self._filter.tips  # the tips' and the palm's Kalman filters
        self.palm_filter = self._filter.palm
        self._fit = FitDriver(rig, self.model, cfg, self._views) if cfg.model_fit else None
        # the detector's stage (None without a detector); its ``runs`` counts its runs
        self.fusion = (
            None if detector is None else DetectorFusion(rig, detector, self.model, fusion)
        )
        # each view's hand region gating its skin (``TrackerConfig.gate``), or None
        self.gate = None if detector is None or cfg.gate is None else RegionGate(cfg.gate)
        self._F = np.asarray(rig.fundamental, dtype=np.float64)
        self._sizes = ((rig.left.width, rig.left.height), (rig.right.width, rig.right.height))
        self._frames = 0
        self.sizer = HandSizeEstimator(rig, model, cfg.size, cfg.fit) if cfg.estimate_size else None
        # the hand's outline shape, measured alongside its size (None: the model's own)
        self.shaper = (
            HandShapeEstimator(rig, cfg.size.shape, cfg.fit)
            if cfg.estimate_size and cfg.model_fit and cfg.size.shape is not None
            else None
        )

    @property
    def fit_rms(self) -> float | None:
        """[px] rms of this frame's model fit when it was accepted, else None."""
        last = self._fit.last_fit if self._fit is not None else None
        if last is None or not last[1].accepted:
            return None
        return float(last[1].rms_px)

    @property
    def tried_rms(self) -> float | None:
        """[px] rms of this frame's model fit, accepted or not, or of the best start a
        cold search step screened where it refined none (None: none ran)."""
        if self._fit is None:
            return None
        last = self._fit.last_fit
        return self._fit.cold_miss_px if last is None else float(last[1].rms_px)

    @property
    def views(self) -> tuple[ViewProcessor, ViewProcessor]:
        """The two cameras' per-view processors (shareable with another tracker)."""
        return self._views

    def set_model(self, model: HandModel) -> None:
        """Track with ``model`` from now on (e.g. rescaled to the hand's measured size):
        every stage's geometry and the fitter are rebuilt; the track, the filters and
        the fit's warm start are kept.

        Raises:
            ConfigError: the model is of the other side.
        """
        if model.side != self.config.side:
            raise ConfigError(
                f"hand model is a {model.side!r} hand, the tracker tracks a "
                f"{self.config.side!r} one"
            )
        self.model = model
        tip_radius = float(np.asarray(model.finger_radii, dtype=np.float64).max())
        for view in self._views:
            view.set_tip_radius(tip_radius)
        self._association = TipAssociation(self.rig, model, self.config)
        self._palm = PalmSolver(model, self.config)
        if self._fit is not None:
            self._fit.set_model(model)
        if self.fusion is not None:
            self.fusion.model = model  # its seeds: the detection's IK on this model

    def _update_size(self) -> bool:
        """Offer this frame's fit to the size estimate; rescale the model when it moved
        (see ``TrackerConfig.estimate_size``). True when the model was rescaled and the
        next fit starts from this frame's fit at the new size."""
        offer = self._fit.last_fit if self._fit is not None else None
        if self.sizer is None:
            return False
        if (
            self.shaper is not None
            and self._fit is not None
            and offer is not None
            and self.sizer.settled
        ):
            self.shaper.offer(offer[0], offer[1], self.model)
            shape = self.shaper.reshape()
            if shape is not None:  # the fit and the size search take the new outline
                self._fit.set_shape(shape)
                self.sizer.set_shape(shape)
        others = self._fit.cold_others if self._fit is not None else ()
        sample = None if offer is None else self.sizer.offer(*offer, others=others)
        if sample is None:
            self.sizer.missed()  # no measurement: toward a probe of another size
        length = self.sizer.rescale(self.model.hand_length)
        if length is not None:
            self.set_model(self.model.scaled(length))
            if sample is not None and self._fit is not None:
                # the next frame starts from this frame's fit at about the new size (a
                # pose fitted at the old size sits the palm off by the difference)
                self._fit.prev, self._fit.older = sample.pose, None
                return True
        return False

    def reset(self) -> None:
        """Forget the track, the filters, the model-fit state and the skin adaptation
        (the hand-size estimate is kept: it is the user's hand, not the track's;
        ``sizer.reset()`` forgets it)."""
        if self._fit is not None:
            self._fit.reset()
        self.blobs.reset()
        self._filter.reset()
        if self.fusion is not None:
            self.fusion.reset()
        if self.gate is not None:
            self.gate.reset()
        for view in self._views:
            view.reset()

    def _forget_track(self) -> None:
        """A new hand track (or none): the filters and the fit's warm start go."""
        self._filter.reset()
        if self._fit is not None:
            self._fit.forget_warm_start()

    def observe(self, frame: StereoFrame) -> HandObservation:
        """Measure the hand in one stereo pair (see the module docstring)."""
        t_start = time.perf_counter()
        self._frames += 1
        timings: dict[str, float] = {}
        cfg = self.config
        side = cfg.side
        t = float(frame.timestamp)
        idx = int(frame.index)
        if frame.left is None and frame.right is None:
            raise VisionError("stereo frame has neither a left nor a right image")
        if frame.left is None or frame.right is None:  # one camera's image did not come
            self._filter.predict(t)
            return HandObservation.no_hand(idx, t, side, ("no_hand", "missing_frame"), timings)
        left = check_image(frame.left, self._sizes[0], "left")
        right = check_image(frame.right, self._sizes[1], "right")
        if abs(float(frame.t_right) - float(frame.t_left)) > cfg.max_skew:
            self._filter.predict(t)
            return HandObservation.no_hand(idx, t, side, ("no_hand", "missing_frame"), timings)

        # 1-2. hand blobs in each image, tracked in time and paired between the cameras
        t0 = time.perf_counter()
        gl, gr = self._regions(t)
        bl = self._views[0].blobs(left, self._frames, gl)
        br = self._views[1].blobs(right, self._frames, gr)
        timings["skin_blobs"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        pair, new_track, several = self.blobs.step(bl, br, t, self._F)
        timings["tracking"] = time.perf_counter() - t0
        flags: tuple[str, ...] = ("two_hands",) if several else ()
        if pair is None or self.blobs.track is None:
            self._filter.predict(t)
            if self.blobs.track is None:
                self._forget_track()
            timings["total"] = time.perf_counter() - t_start
            return HandObservation.no_hand(idx, t, side, ("no_hand", *flags), timings)
        if new_track:
            flags = (*flags, "new_track")
            self._forget_track()
        return self.measure(
            left, right, bl[pair[0]], br[pair[1]], idx, t, flags, timings, t_start, gates=(gl, gr)
        )

    def count_frame(self) -> None:
        """Count one more frame (`observe` does; a caller of `measure` calls it once per
        frame, before `measure` or `miss`)."""
        self._frames += 1

    def miss(self, t: float) -> None:
        """A frame at ``t`` [s] without this hand (for a caller of `measure`): the
        filters predict on; the track is kept."""
        self._filter.predict(t)

    def cold_due(self, t: float) -> bool:
        """Whether this tracker's model fit at ``t`` [s] would run a cold search step
        (no recent fit to predict from, no pause after a failed search)."""
        return self._fit is not None and self._fit.wait == 0 and not self._fit.predicts(t)

    def forget(self) -> None:
        """This hand's track ended (for a caller of `measure`): the filters and the
        fit's warm start go."""
        self._forget_track()

    def fit_alone_too(self) -> None:
        """A warm fit rejected on the hand with its parts is fitted again on the hand
        blob alone (`FitDriver.alone_retry`; for the two-hand tracker)."""
        if self._fit is not None:
            self._fit.alone_retry = True

    def measure(
        self,
        left: np.ndarray,
        right: np.ndarray,
        blob_l: Blob,
        blob_r: Blob,
        idx: int,
        t: float,
        flags: tuple[str, ...] = (),
        timings: dict[str, float] | None = None,
        t_start: float | None = None,
        *,
        exclude: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
        gates: tuple[HandRegion | None, HandRegion | None] = (None, None),
        adapt: bool = True,
        track_id: int | None = None,
        cold: bool = True,
        share_rms_px: float = 0.0,
    ) -> HandObservation:
        """Stages 3-9 of a frame for the hand of blobs ``blob_l``/``blob_r`` (chosen by
        `observe`'s blob tracking, or by a caller tracking several hands).

        Args:
            left, right: the checked images.
            blob_l, blob_r: the hand's blob in each view.
            idx, t: the frame's index and time [s].
            flags, timings, t_start: so far this frame (`time.perf_counter` at start).
            exclude: per view, an (H, W) bool mask of pixels that are not this hand's
                (another hand's), or None.
            gates: per view, the hand region that gated this frame's blobs
                (`TrackerConfig.gate`), or None.
            adapt: allow this frame's skin adaptation from this hand (False: the
                caller may adapt it after, `adapt_skin`).
            track_id: the observation's track id (default: the blob tracker's).
            cold: allow a cold search step of the model fit this frame (False: it
                waits this frame and goes on from where it was on the next).
            share_rms_px: [px] the warm fit is accepted up to this rms (`FitDriver.update`).
        """
        cfg = self.config
        side = cfg.side
        timings = {} if timings is None else timings
        t_start = time.perf_counter() if t_start is None else t_start
        c3 = self.rig.triangulate(
            np.array([blob_l.centroid]), np.array([blob_r.centroid]), "midpoint"
        )[0]
        depth = float(c3[2]) if np.isfinite(c3[2]) and c3[2] > 0.05 else 0.5

        # 3. the hand's region, contour and fingertip candidates in each image
        t0 = time.perf_counter()
        tip_radius = float(np.asarray(self.model.finger_radii, dtype=np.float64).max())
        # (this hand's radius: the views may be shared with a tracker of another size)
        vl = self._views[0].region(left, blob_l, depth, exclude[0], gates[0], tip_radius)
        vr = self._views[1].region(right, blob_r, depth, exclude[1], gates[1], tip_radius)
        on_rim = self._views[0].palm_rim(vl, depth, tip_radius)  # palm rim samples
        self.last_views = (vl, vr)
        timings["contours_tips"] = time.perf_counter() - t0
        if vl.leaving or vr.leaving:
            flags = (*flags, "leaving_view")
        if len(vl.contour) == 0 or len(vr.contour) == 0:
            timings["total"] = time.perf_counter() - t_start
            return HandObservation.no_hand(idx, t, side, ("no_hand", *flags), timings)

        # 4. stereo: the contours matched, the tips linked and triangulated
        t0 = time.perf_counter()
        match = match_contours(vl.contour, vr.contour, self._F, self.match_config)
        timings["matching"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        stereo = self._association.link(vl, vr, match, depth)
        contour3d = stereo.contour3d
        timings["triangulation"] = time.perf_counter() - t0

        # 5-6. tips named, the palm from them and from the palm's rim
        t0 = time.perf_counter()
        ids = self._association.identify(stereo, vl, t, self.tip_filter)
        good = match.valid
        # palm rim: matched left samples on the palm, with valid 3D
        rim_mask = on_rim[match.left_index[good]] if good.sum() else np.zeros(0, bool)
        rim = contour3d[rim_mask] if len(contour3d) else np.zeros((0, 3))
        known = ids.seen | self.tip_filter.initialised
        tips_for_palm = np.where(ids.seen[:, None], ids.tips, self.tip_filter.x)
        palm = self._palm.solve(tips_for_palm, known, rim, self._filter.palm_prev)
        if not palm.valid and ids.coarse is not None:
            palm = self._palm.from_coarse(ids.coarse)
            flags = (*flags, "palm_unreliable")
        timings["palm"] = time.perf_counter() - t0

        # 6. Kalman filtering in 3D: the frame's estimate
        t0 = time.perf_counter()
        seen = ids.seen
        if palm.valid and palm.confidence >= 0.5:
            seen = seen & self._palm.reachable(ids.tips, palm.pose)
        est = self._filter.update(ids.tips, seen, palm, t, flags)
        timings["filter"] = time.perf_counter() - t0
        timings["total"] = time.perf_counter() - t_start
        leaving = "leaving_view" in est.flags
        if leaving:  # a cut silhouette: the palm is not trusted
            est = replace(est, palm_confidence=min(est.palm_confidence, 0.3))
            if "palm_unreliable" not in est.flags:
                est = est.flagged("palm_unreliable")

        # 7. the keypoint detector, where it pays
        detected = None
        if self.fusion is not None:
            t0 = time.perf_counter()
            detected = self._detect(left, right, t, c3)
            if detected is not None:
                est = est.flagged("detected")
                if self.gate is not None:
                    for k, d in enumerate((detected.detection.left, detected.detection.right)):
                        self.gate.note_detection(k, d.keypoints, self._frames)
            timings["detector"] = time.perf_counter() - t0

        # 8. the silhouette model fit refines the estimate; each tip's source
        seen_before = est.seen
        held = False  # a cold search step waits this frame (`FitDriver.update`'s pause)
        if not cold and self._fit is not None and self._fit.wait == 0:
            self._fit.wait, held = 1, True
        if self._fit is not None and not leaving:
            t0 = time.perf_counter()
            # while the size is unknown a cold step must refine even a poorly screened
            # start: at the wrong size the true pose screens badly, and the size search
            # starts from that refined fit
            self._fit.give_up = self.sizer is None or self.sizer.known
            before = est
            est = self._fit.update(
                est, vl, vr, (left, right), contour3d, t, self._frames, detected,
                share_rms_px=share_rms_px,
            )  # fmt: skip
            timings["model_fit"] = time.perf_counter() - t0
            if self.sizer is not None:  # the hand's size, measured on this frame's fit
                t0 = time.perf_counter()
                rescaled = self._update_size()
                timings["hand_size"] = time.perf_counter() - t0
                if rescaled and "fit_rejected" in self._fit.last_verdict:
                    # this frame's fit was rejected at the old size (e.g. a cold start
                    # around a held object at the default length) and the size search
                    # fitted it at another: fit this frame again from that pose at the
                    # new size (this frame's values from this frame's images)
                    t0 = time.perf_counter()
                    est = self._fit.update(
                        before,
                        vl,
                        vr,
                        (left, right),
                        contour3d,
                        t,
                        self._frames,
                        detected,
                        refit=True,
                        share_rms_px=share_rms_px,
                    )
                    timings["model_fit"] += time.perf_counter() - t0
        if held and self._fit is not None and self._fit.wait == 1:
            self._fit.wait = 0  # no cold step was due: the pause is not kept
        if (
            self.fusion is not None
            and detected is None
            and self._fit is not None
            and not leaving
            and "model_fitted" not in est.flags
            and not est.seen.all()
        ):  # the fit was rejected on a frame the detector skipped: run it now to fill
            t0 = time.perf_counter()
            rescued = self.fusion.rescue(left, right, side, self._tracked(t), c3)
            if rescued is not None:
                detected = DetectedHand(rescued, None, 0.0)
                est = est.flagged("detected")
            timings["detector"] = timings.get("detector", 0.0) + time.perf_counter() - t0
        finite = np.isfinite(est.tips).all(axis=1)
        sources = tuple(
            "contour" if s and b else "fit" if s else "predicted" if f else "none"
            for s, b, f in zip(est.seen, seen_before, finite, strict=True)
        )
        if self.fusion is not None:
            fitted = est.tips if "model_fitted" in est.flags else None
            res = self.fusion.resolve(
                None if detected is None else detected.detection,
                est.tips,
                est.seen,
                est.confidence,
                sources,
                fitted,
                contour3d,
                est.palm_pose,
                rejected_keypoints(None if leaving else self._fit),
                (vl.contour, vr.contour),
            )
            est = replace(est, tips=res.tips, confidence=res.confidence, seen=res.seen)
            sources = res.source
        timings["total"] = time.perf_counter() - t_start

        obs = HandObservation(
            index=idx,
            timestamp=t,
            has_hand=bool(np.isfinite(est.palm_pose).all()),
            track_id=(self.blobs.track.track_id if self.blobs.track else -1)
            if track_id is None
            else track_id,
            side=side,
            tips=est.tips,
            tips_seen=est.seen,
            tips_confidence=est.confidence,
            palm_pose=est.palm_pose,
            palm_confidence=est.palm_confidence,
            contour3d=contour3d,
            views=(vl.data(ids.left, est.seen), vr.data(ids.right, est.seen)),
            flags=tuple(dict.fromkeys(est.flags)),
            timings=timings,
            tips_source=sources,
        )
        if adapt:  # 9. the skin model adapted from this hand
            self.adapt_skin(obs)
        return obs

    def adapt_skin(self, obs: HandObservation) -> None:
        """Step 9 of `measure` for its observation ``obs`` of this frame (`measure` with
        ``adapt=False`` leaves it to the caller: two hands' trackers sharing the views
        both measure first): the skin model adapts from a confidently tracked hand only
        (a wrong region learnt as skin would spread); the left view on every
        ``adapt_every``-th frame, the right one a frame later (with ``adapt_every`` >= 2
        no frame pays both)."""
        cfg, views = self.config, self.last_views
        leaving = "leaving_view" in obs.flags
        confident = obs.palm_confidence >= 0.5 and not leaving and int(obs.tips_seen.sum()) >= 3
        turn = [k for k in (0, 1) if (self._frames - k) % cfg.adapt_every == 0]
        if cfg.adapt and confident and turn and views is not None:
            t0 = time.perf_counter()
            for k in turn:
                self._views[k].adapt(views[k])
            spent = time.perf_counter() - t0
            obs.timings["adapt"] = spent
            obs.timings["total"] = obs.timings.get("total", 0.0) + spent

    def _regions(self, t: float) -> tuple[HandRegion | None, HandRegion | None]:
        """This frame's hand region of each view (``TrackerConfig.gate``), or Nones: the
        detector's recent keypoints, else the fit's predicted hand projected."""
        gate = self.gate
        if gate is None:
            return None, None
        n = self._frames
        if not (gate.fresh(0, n) and gate.fresh(1, n)):
            pred = None if self._fit is None else self._fit.prediction(t)
            uv = (None, None) if pred is None else self.rig.project(self.model.forward(pred[0]))
            for k in (0, 1):
                gate.note_tracked(k, uv[k])
        return gate.region(0, n), gate.region(1, n)

    def _detect(
        self, left: np.ndarray, right: np.ndarray, t: float, centre: np.ndarray
    ) -> DetectedHand | None:
        """This frame's detection, when the detector's schedule asks for one; the crop
        follows the fit's prediction (or its last fit, held over a gap), else the hand
        blobs' triangulated ``centre`` (3,) [m] carries one view's find to the other."""
        if self.fusion is None:
            return None
        pred = None if self._fit is None else self._fit.prediction(t)
        tracked = self.model.forward(pred[0]) if pred is not None else self._tracked(t)
        # the last frame's fit (`FitDriver.last_fit` until this frame's update)
        last = None if self._fit is None else self._fit.last_fit
        rms = float(last[1].rms_px) if last is not None and np.isfinite(last[1].rms_px) else 0.0
        return self.fusion.step(
            left, right, self.config.side, self._frames, pred is None, tracked, rms, centre
        )

    def _tracked(self, t: float) -> np.ndarray | None:
        """(21, 3) [m] the last accepted fit's keypoints, held ``fit.hold`` s, or None."""
        fit = self._fit
        if fit is not None and fit.last is not None and t - fit.last_time <= self.config.fit.hold:
            return self.model.forward(fit.last)
        return None


__all__ = ["HandTracker", "TrackerConfig", "check_image"]
