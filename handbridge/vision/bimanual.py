"""`BimanualTracker`: a stereo pair in, both hands' `HandObservation` out.

Per frame, in the order `BimanualTracker.observe` runs them:

1. per view, the skin blobs once (the two hands share each camera's skin model and blob
   search: `views.ViewProcessor`);
2. where both tracked hands' predicted centres fall in one blob (hands touching or
   overlapping in that image), the blob is shared out between them (`blob_split`): at
   the gap or neck between them where it has one (`gap_split`), else by their
   predictions, the overlap to the hand nearer in depth; a blob pair of two hands'
   extent in both views (two hands holding one object: one blob grouped from both
   hands' parts) is cut at its gap or neck in both views whether the hands are
   tracked or not (of two hands' extent in one view only: cut there, `split_one_view`),
   so that each hand gets blobs of its own and a track can start on them;
3. every left/right blob pair that may be a hand triangulated (`hand_assignment`), and
   the pairs assigned to the two hands' predicted centres (no blob twice, gated); a hand
   whose tracker found no hand on its blobs ``barren_frames`` frames in a row is
   dropped on a pair too small for a hand at its depth (``start_size``: one hand's blob
   paired with the other's, a phantom near the cameras that holds both hands' blobs);
   a hand not found is held (identity kept) for ``assignment.hold`` s; a new hand takes
   a free slot only: never on a blob pair of two hands' extent (``start_extent``: two hands
   side by side in one blob start no track), nor on blobs too small for a hand at the
   depth they triangulate to (``start_size``: a phantom pairing one hand's blob in one
   view with the other hand's in the other), nor within ``start_clearance`` of a
   tracked hand, nor on a pair outside the best pairing of the free blobs into two
   hands (a pair across the hands); a hand found again in its slot keeps its id. Its
   side first from its place in the image (``assignment.layout``), then from the
   detector's handedness where it runs, else the side whose model fits it better over
   ``side_frames`` frames (`side_test`; both hands best fitted by one side:
   ``side_conflict``); until then it is not reported (``side_pending``);
4. each hand measured by its own `HandTracker` (its model of its side, its filters and
   model fit) on its blobs, the other hand's pixels excluded from its region (in the
   model fit they count as occluder), the two hands at once (the right one in a
   thread of its own: ``threads``), the shared skin model adapted after both; a lost
   hand's cold search step waits after a far miss (or a second 2-3 px miss on the same
   pixels) while its blobs stay put (`cold_pause`: merged with or cut by the other
   hand, they do not show it as one hand), and so does a side test's spare after its
   own far miss; a palm further than the hand's length from its blobs, or jumped from
   its prediction, is not this hand this frame; of two palms within ``min_separation``
   (two fits of one hand) the one further from its own prediction is dropped; a palm
   the model fit did not confirm is not reported (held: its blobs keep its identity),
   as it may lie on the other hand, unless the other hand's fit was accepted, neither
   hand's blobs are shared, the palms lie ``unconfirmed_apart`` apart and its palm was
   measured this frame, or its identity was kept since its last accepted fit (measured
   on blobs of its own, never within ``unconfirmed_apart`` of the other hand: it cannot
   have changed hands);
5. the tips of the hand behind that lie on the front hand's mask in an image flagged not
   seen (``hand_occluded``): never measured on the wrong hand.

Steps 3 and 4's rules live in mixins of `BimanualTracker`: new tracks and dropped
pairs in `bimanual_starts`, side decisions in `bimanual_sides`, whether a measurement is
its hand's in `bimanual_identity`; the frame itself and the two hands' measurement (the
``threads`` path: `BimanualTracker.observe`, `_measure_hand`) stay here.

Hand 0 is the user's left hand, hand 1 the right. The tracker never reads
``frame.truth``. Units: metres (left camera frame), pixels, seconds.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import HandModel
from handbridge.hand.joints import HAND_SIDES
from handbridge.stereo import StereoFrame, StereoRig
from handbridge.vision.bimanual_blobs import (
    exclusion,
    may_adapt,
    split_merged,
    split_wide,
)
from handbridge.vision.bimanual_config import BimanualConfig, check_hands
from handbridge.vision.bimanual_identity import IdentityMixin
from handbridge.vision.bimanual_occlusion import hide_occluded_tips
from handbridge.vision.bimanual_starts import StartsMixin
from handbridge.vision.blob_split import ViewHands, split_one_view
from handbridge.vision.blobs import Blob
from handbridge.vision.cold_pause import ColdPause, ColdPauseConfig
from handbridge.vision.detector.base import KeypointDetector
from handbridge.vision.hand_assignment import (
    Candidate,
    HandSlot,
    assign_hands,
    stereo_candidates,
)
from handbridge.vision.observation import BimanualObservation, HandObservation
from handbridge.vision.side_budget import SpareBudget
from handbridge.vision.side_test import SideTest
from handbridge.vision.skin import SkinModel
from handbridge.vision.tracker import HandTracker, check_image

# ``BimanualConfig.cold_pause`` None: no pause after a far miss (a share's misses may
# still pause the search)
NEVER_FAR = ColdPauseConfig(miss_px=math.inf, near_px=math.inf)


class BimanualTracker(IdentityMixin, StartsMixin):
    """Stereo tracker of two hands. ``observe(frame) -> BimanualObservation``.

    Args:
        rig: the calibrated stereo rig of the images.
        config: settings.
        skin: skin model (the shipped default when None).
        models: the left and the right hand's models (default: of ``tracker``'s
            ``hand_length``), each of its side.
        detector: a learned keypoint detector to fuse (one per hand's tracker), or None.
        threads: measure the second hand in a thread of its own while the first is
            measured (frames without a detector): the same outputs, in less wall time
            where a second core is free (the kernels, OpenCV and most numpy work release
            the GIL). In the two-hand loop: `BimanualLoopConfig.threads`.

    Raises:
        ConfigError: a model of the wrong side.
    """

    def __init__(
        self,
        rig: StereoRig,
        config: BimanualConfig | None = None,
        skin: SkinModel | None = None,
        models: tuple[HandModel | None, HandModel | None] = (None, None),
        detector: KeypointDetector | None = None,
        threads: bool = False,
    ) -> None:
        self.rig = rig
        self.config = cfg = config or BimanualConfig()
        for m, s in zip(models, HAND_SIDES, strict=True):
            if m is not None and m.side != s:
                raise ConfigError(f"hand model for the {s} hand is a {m.side!r} hand")
        left = HandTracker(
            rig, replace(cfg.tracker, side="left"), skin=skin, model=models[0], detector=detector
        )
        right = HandTracker(
            rig,
            replace(cfg.tracker, side="right"),
            model=models[1],
            detector=detector,
            views=left.views,
        )
        self.trackers: tuple[HandTracker, HandTracker] = (left, right)
        # the other side's trackers, for the side test of new tracks
        spares = tuple(
            HandTracker(rig, replace(cfg.tracker, side=s), model=models[i], views=left.views)
            for i, s in enumerate(HAND_SIDES)
        )
        for tr in (left, right, *spares):  # a hand's parts may be the other's pixels
            tr.fit_alone_too()
        # the spares' cold search waits after a far miss too (`SideTest`'s pause)
        spare_pause = (
            None if cfg.cold_pause is None or not cfg.spare_pause else ColdPause(cfg.cold_pause)
        )
        self.sides = SideTest(
            (spares[0], spares[1]),
            cfg.side_frames,
            pause=spare_pause,
            floor_px=cfg.side_floor_px,
            mirror_px=cfg.side_mirror_px,
        )
        self.spare_budget = SpareBudget()  # spare fits a settled side test skips
        # a lost hand's cold search waiting for its blobs to change (`cold_pause`), or
        # after its misses on shares of a merged blob (`share_misses`)
        self.cold_pause = ColdPause(cfg.cold_pause or NEVER_FAR, cfg.share_misses)
        self.conflict = False  # the side test called both hands the same side
        self._retesting = False  # both side tests run again (`_retest_sides`)
        self._found_conflict = False  # the tests run again called a conflict
        self._retests = 0  # side tests run again since a hand's last accepted fit
        self.slots = (HandSlot("left"), HandSlot("right"))
        self._views = left.views
        for vp in self._views:  # two hands' parts grouped per hand (`part_groups`)
            vp.per_hand = cfg.group_per_hand
        self._sizes = ((rig.left.width, rig.left.height), (rig.right.width, rig.right.height))
        self._focal = float(rig.left.fx)
        # x [m] of the point between the cameras (a lone new hand's side by layout)
        self._middle = 0.5 * float(rig.right_center[0])
        self._frames = 0
        self._next_id = 0
        self._last_ids = [-1, -1]  # each slot's last track id (a re-found hand keeps it)
        self.frames_seen = [0, 0]  # frames each hand was measured in
        self._unconfirmed = [0, 0]  # each slot's frames in a row without an accepted fit
        # each slot's identity kept since its last accepted fit (`_keep_identities`)
        self._kept = [False, False]
        # each slot's frames in a row measured on its blobs without a hand (`_barren_pair`)
        self._barren = [0, 0]
        # the second hand's thread (`_measure_hand`)
        self._pool = ThreadPoolExecutor(1, "bimanual-hand") if threads else None

    @property
    def models(self) -> tuple[HandModel, HandModel]:
        """The left and the right hand's models."""
        return (self.trackers[0].model, self.trackers[1].model)

    def close(self) -> None:
        """Stop the second hand's thread (``threads``): the hands are measured one after
        the other from now on (the same outputs). Idempotent."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def reset(self) -> None:
        """Forget both hands' tracks, filters, fits and the skin adaptation."""
        for tr, slot in zip(self.trackers, self.slots, strict=True):
            tr.reset()
            slot.drop()
        self._barren = [0, 0]
        self._clear_pauses()

    def observe(self, frame: StereoFrame) -> BimanualObservation:
        """Measure both hands in one stereo pair (see the module docstring)."""
        t_start = time.perf_counter()
        self._frames += 1
        for tr in (*self.trackers, *self.sides.spares):
            tr.count_frame()
        t, idx = float(frame.timestamp), int(frame.index)
        timings: dict[str, float] = {}
        if frame.left is None and frame.right is None:
            raise VisionError("stereo frame has neither a left nor a right image")
        if frame.left is None or frame.right is None:
            return self._none(idx, t, ("no_hand", "missing_frame"), timings, t_start)
        left = check_image(frame.left, self._sizes[0], "left")
        right = check_image(frame.right, self._sizes[1], "right")
        if abs(float(frame.t_right) - float(frame.t_left)) > self.config.tracker.max_skew:
            return self._none(idx, t, ("no_hand", "missing_frame"), timings, t_start)

        # 1-2. blobs per view, merged hands split
        t0 = time.perf_counter()
        views = [
            ViewHands(self._views[k].blobs(img, self._frames), self._views[k].labels)
            for k, img in enumerate((left, right))
        ]
        timings["skin_blobs"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        # both hands' predicted centres in both images, projected once for the two views
        preds = np.array([s.predict(t) for s in self.slots])  # (2, 3)
        both = all(s.tracked for s in self.slots) and np.isfinite(preds).all()
        uvs = self.rig.project(preds) if both else None
        merged = any(
            [
                split_merged(k, views[k], uvs, self.slots, self._views[k], self.config)
                for k in (0, 1)
            ]
        )

        # 3. candidates and the hands' identities
        acfg = self.config.assignment
        cands = stereo_candidates(views[0].blobs, views[1].blobs, self.rig, acfg)
        length = max(float(m.hand_length) for m in self.models)
        if split_wide(views, cands, length, self._focal, self._views, self.config) or (
            split_one_view(
                views, self.rig, acfg, self.config.tracker.detect_scale, length, self._views
            )
        ):
            merged = True
            cands = stereo_candidates(views[0].blobs, views[1].blobs, self.rig, acfg)
        # a blob that one hand hides the other in is the front hand's
        barred: tuple[set[int], set[int]] = (set(), set())
        for k, c in enumerate(cands):
            for vh, j in ((views[0], c.left), (views[1], c.right)):
                if j in vh.front:
                    barred[1 - vh.front[j]].add(k)
        chosen = list(assign_hands(self.slots, cands, t, acfg, barred))
        for s in (0, 1):
            if chosen[s] >= 0 and self._barren_pair(s, views, cands[chosen[s]]):
                # its track on no hand's blobs is dropped: they are free for both hands
                chosen[s] = -1
                self.slots[s].drop()
                self.trackers[s].forget()
                self.sides.stop(s)
                self._unconfirmed[s] = 0
                self._barren[s] = 0
        new = [False, False]
        free_slots = [s for s in (0, 1) if not self.slots[s].tracked]
        if free_slots:
            chosen, new = self._new_hands(views, cands, chosen, free_slots, t)
        for s in (0, 1):  # the hands whose blobs were found: their gates start over
            self.slots[s].seen = t if chosen[s] >= 0 else self.slots[s].seen
        timings["tracking"] = time.perf_counter() - t0

        # 4. each hand measured on its blobs, the other hand's pixels excluded
        obs: list[HandObservation | None] = [None, None]
        adapt = may_adapt(views, cands, chosen, self.config.tracker)
        measured: list[tuple[HandObservation, Candidate] | None] = [None, None]
        jobs: list[_HandJob] = []
        for s in (0, 1):
            slot, tr = self.slots[s], self.trackers[s]
            if chosen[s] < 0:
                continue
            c = cands[chosen[s]]
            if new[s]:
                slot.start(self._track_id(s), c.centre, t)
                self._unconfirmed[s] = 0
                self._kept[s] = False
                tr.forget()
                if self._side_known(s, new):
                    self.sides.stop(s)  # the other hand's side holds: this one is the other
                else:
                    self.sides.start(s)
                self.conflict = self._retesting = False
                self.cold_pause.clear(s)
            flags: tuple[str, ...] = ("new_track",) if new[s] else ()
            if merged:
                flags = (*flags, "hands_merged")
            other = cands[chosen[1 - s]] if chosen[1 - s] >= 0 else None
            mine, theirs = (
                (c.left, c.right),
                (None, None) if other is None else (other.left, other.right),
            )
            exclude = (
                exclusion(views[0], mine[0], theirs[0], self.config.tracker, self._sizes[0]),
                exclusion(views[1], mine[1], theirs[1], self.config.tracker, self._sizes[1]),
            )
            blobs = (views[0].blobs[c.left], views[1].blobs[c.right])
            # its cold search step, when due, waits while its blobs stay as at a far miss,
            # or after misses on a share of a blob merged with a fitted hand
            due = tr.cold_due(t)
            alone = views[0].own(c.left) and views[1].own(c.right)
            beside = self.trackers[1 - s].fit_rms is not None
            cold = new[s] or not self.cold_pause.waits(s, due, c.centre, not alone, beside)
            on_share = not alone and not new[s] and other is not None
            share_px = self.config.share_rms_px if on_share else 0.0
            job = _HandJob(s, c, blobs, flags, exclude, new[s], due and cold, cold, alone, share_px)
            jobs.append(job)
        frame_in = _FrameIn(left, right, idx, t)
        # the two hands at once where no detector (one instance for both) runs: both
        # measure on the skin model as the frame found it (the one state of the views
        # they would both write: it adapts after both, in slot order)
        together = self._pool is not None and len(jobs) == 2
        if together and all(tr.fusion is None for tr in self.trackers):
            later = self._pool.submit(self._measure_hand, frame_in, jobs[1])  # type: ignore[union-attr]
            try:
                first = self._measure_hand(frame_in, jobs[0])
            finally:
                second = later.result()
            raws = [first, second]
        else:
            raws = [self._measure_hand(frame_in, job) for job in jobs]
        results = []
        for job, (raw, off) in zip(jobs, raws, strict=True):
            if adapt:  # the skin model from each hand's measurement, as it measured it
                self.trackers[job.slot].adapt_skin(raw)
            results.append(None if off else raw)
        for job, o in zip(jobs, results, strict=True):
            s, tr = job.slot, self.trackers[job.slot]
            if job.cold_run:
                self.cold_pause.ran(s, tr.tried_rms, job.cand.centre, job.cand.area)
            beside = self.trackers[1 - s].fit_rms is not None
            self.cold_pause.measured(s, tr.fit_rms is not None, job.cold_run, not job.alone, beside)
            if o is not None:
                measured[job.slot] = (o, job.cand)
            found = o is not None and o.has_hand
            self._barren[job.slot] = 0 if found or job.new else self._barren[job.slot] + 1
        for s in self._duplicates(measured, t):
            # both hands' palms on one hand: the one that jumped from its prediction
            # is not found this frame
            self.trackers[s].forget()
            measured[s] = None
        apart = [self._apart(s, views, cands, chosen, t) for s in (0, 1)]
        trusted = self._trusted(measured, views)
        trusted = [a or (self._kept[s] and apart[s]) for s, a in enumerate(trusted)]
        self._keep_identities(measured, chosen, apart)
        for s in (0, 1):
            m = measured[s]
            if m is None:
                continue
            o, c = m
            slot = self.slots[s]
            bl, br = views[0].blobs[c.left], views[1].blobs[c.right]
            alone = views[0].own(c.left) and views[1].own(c.right)
            # the wrist of an accepted model fit (a filtered or predicted palm drifts)
            wrist = np.asarray(o.palm_pose[:3, 3]) if "model_fitted" in o.flags else None
            if alone and wrist is not None:
                slot.anchor = c.centre - wrist
            obs[s] = o
            # the hand's centre: from its fitted wrist where it has one (a blob shared
            # with the other hand, or cut by it, biases its centroid), else its blobs'
            if wrist is not None and slot.anchor is not None:
                slot.update(wrist + slot.anchor, t)
            elif alone:
                slot.update(c.centre, t)
            if o.has_hand:
                slot.depth = float(o.palm_pose[2, 3])
            # a blob holding this hand alone predicts its ellipse when the hands merge
            slot.shapes = (
                bl if views[0].own(c.left) else slot.shapes[0],
                br if views[1].own(c.right) else slot.shapes[1],
            )
            # a palm the model fit did not confirm (the contour's estimate, or a
            # prediction) may lie on the other hand (beside it, behind it, or not
            # found yet): its blobs keep its identity, but it is not reported
            unconfirmed = o.has_hand and "model_fitted" not in o.flags
            fitted = "model_fitted" in o.flags
            self._unconfirmed[s] = 0 if fitted else self._unconfirmed[s] + 1
            self._retests = 0 if fitted else self._retests
            if unconfirmed and not trusted[s]:
                held = HandObservation.no_hand(idx, t, HAND_SIDES[s], ("no_hand", "held"))
                obs[s] = replace(held, track_id=o.track_id, timings=dict(o.timings))
            else:
                self.frames_seen[s] += 1
        self._retest_sides()
        # a hand not found: held while its hold lasts, then dropped
        for s in (0, 1):
            slot, tr = self.slots[s], self.trackers[s]
            if obs[s] is not None:
                continue
            tr.miss(t)
            if slot.tracked and t - slot.time > acfg.hold:
                slot.drop()
                tr.forget()
                self.sides.stop(s)
                self._unconfirmed[s] = 0
            flags = ("no_hand", "held") if slot.tracked else ("no_hand",)
            o = HandObservation.no_hand(idx, t, HAND_SIDES[s], flags, {})
            obs[s] = replace(o, track_id=slot.track_id) if slot.tracked else o

        # a new hand's side: the side whose model fits it better
        if self._decide_sides():
            obs = [obs[1], obs[0]]
            obs = [
                replace(o, side=HAND_SIDES[s]) if o is not None else None for s, o in enumerate(obs)
            ]
        if self.conflict:
            obs = [
                replace(o, flags=(*o.flags, "side_conflict")) if o is not None else None
                for o in obs
            ]
        # a new track whose side test runs on: its identity is not known yet, so it is
        # not reported (the second hand not yet found, rather than on the wrong side)
        for s in (0, 1):
            seen = obs[s]
            if seen is not None and seen.has_hand and self.sides.running[s]:
                pending = HandObservation.no_hand(
                    idx, t, HAND_SIDES[s], ("no_hand", "side_pending"), dict(seen.timings)
                )
                obs[s] = replace(pending, track_id=seen.track_id)

        # 5. the tips of the hand behind, where the front hand covers them
        t0 = time.perf_counter()
        hands = hide_occluded_tips(
            (obs[0], obs[1]),  # type: ignore[arg-type]
            self.trackers,
            self.rig,
            self.config.occlusion_radius,
        )
        timings["occlusion"] = time.perf_counter() - t0
        for h in hands:
            for name, v in h.timings.items():
                if name != "total":
                    timings[name] = timings.get(name, 0.0) + v
        timings["total"] = time.perf_counter() - t_start
        frame_flags = ("hands_merged",) if merged else ()
        return BimanualObservation(idx, t, hands, HAND_SIDES, frame_flags, timings)

    # ------------------------------------------------------------------ helpers
    def _none(
        self,
        idx: int,
        t: float,
        flags: tuple[str, ...],
        timings: dict[str, float],
        t_start: float,
    ) -> BimanualObservation:
        """A frame without images to measure: both hands predicted on, none measured."""
        hands = []
        for s in (0, 1):
            self.trackers[s].miss(t)
            o = HandObservation.no_hand(idx, t, HAND_SIDES[s], flags, {})
            slot = self.slots[s]
            hands.append(replace(o, track_id=slot.track_id) if slot.tracked else o)
        timings["total"] = time.perf_counter() - t_start
        return BimanualObservation(idx, t, (hands[0], hands[1]), HAND_SIDES, (), timings)

    def _measure_hand(self, frame: _FrameIn, job: _HandJob) -> tuple[HandObservation, bool]:
        """Slot ``job.slot``'s hand measured by its tracker on its blobs (and by its
        side test's spare), the skin model not adapted yet; and whether the palm is not
        on its blobs (`_off`: the observation is not this hand's). Touches only that
        slot's tracker, spare, test and budget: the two slots may run at once."""
        s, c, (bl, br) = job.slot, job.cand, job.blobs
        tr, slot = self.trackers[s], self.slots[s]
        left, right, idx, t = frame.left, frame.right, frame.idx, frame.t
        o = tr.measure(
            left,
            right,
            bl,
            br,
            idx,
            t,
            job.flags,
            {},
            exclude=job.exclude,
            adapt=False,
            track_id=slot.track_id,
            cold=job.cold,
            share_rms_px=job.share_rms_px,
        )
        if not self.spare_budget.skip(self.sides, s, tr):  # a settled test fits no spare
            self.sides.measure(
                s, tr, left, right, (bl, br), idx, t, job.flags, job.exclude, c.centre
            )
        if self._off(s, o, c, job.new, t, job.alone):
            # the hand's palm left its blobs or jumped from its prediction (a fit to a
            # sliver of a hidden hand, or to the other hand's blob): not this hand
            # this frame; its fit starts over
            tr.forget()
            return o, True
        return o, False

    def summary(self) -> dict[str, Any]:
        """Frames each hand was measured in, and which hands never appeared."""
        return {
            "frames": self._frames,
            "frames_with_hand": dict(zip(HAND_SIDES, self.frames_seen, strict=True)),
            "hands_never_seen": [
                s for s, n in zip(HAND_SIDES, self.frames_seen, strict=True) if n == 0
            ],
        }


class _FrameIn(NamedTuple):
    """This frame's checked images, index and time [s]."""

    left: np.ndarray
    right: np.ndarray
    idx: int
    t: float


class _HandJob(NamedTuple):
    """One hand's measurement this frame: its slot, candidate, blobs (left, right),
    flags, the other hand's pixels per view (or None), whether its track is new, whether
    its model fit runs a cold search step this frame, whether it may (`ColdPause`),
    whether its blobs hold this hand alone (in both views), and up to what rms [px] its
    warm fit is accepted (`BimanualConfig.share_rms_px` on a share, else 0)."""

    slot: int
    cand: Candidate
    blobs: tuple[Blob, Blob]
    flags: tuple[str, ...]
    exclude: tuple[np.ndarray | None, np.ndarray | None]
    new: bool
    cold_run: bool
    cold: bool
    alone: bool
    share_rms_px: float


__all__ = [
    "BimanualConfig",
    "BimanualObservation",
    "BimanualTracker",
    "check_hands",
]
