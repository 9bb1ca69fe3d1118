"""Why each fitted tip is reported or withheld (`TipJudge`): the evidence the images
give an accepted silhouette fit's tips, and the verdict per tip (`VERDICTS`).

A fitted tip counts as seen only where the images support it (on both hand masks;
beside an object, where it forms the hand's outline, `SilhouetteFitter.tip_evidence`);
crossed neighbouring fingers are not seen (`handbridge.vision.crossed`). A tip the
occluder test withholds is still reported, less confident, where its finger lies on the
outline in both views, where it forms the outline in one view
(`handbridge.vision.one_view`), or where the images show its outline's edges in both
views (`handbridge.vision.tip_edges`). Of two tips fitted into each other the one with
fewer contour points of its own is not reported; a withheld tip that one view shows
only as a sliver beyond an object is measured at the sliver's far end
(`handbridge.vision.sliver_tips`). Units: metres, pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from handbridge.hand import TIP_INDICES
from handbridge.jit import njit
from handbridge.stereo import StereoRig
from handbridge.vision.crossed import crossed_fingers, crossed_winners
from handbridge.vision.model_fit import FitResult, PartialFit, Silhouette, SilhouetteFitter
from handbridge.vision.one_view import one_view_tips
from handbridge.vision.sliver_tips import sliver_tips
from handbridge.vision.tip_edges import outline_edges
from handbridge.vision.views import View

if TYPE_CHECKING:
    from handbridge.vision.tracker_config import TrackerConfig


class TipJudgement(NamedTuple):
    """The verdict on an accepted fit's five tips (FINGERS order)."""

    support: np.ndarray
    """(5,) bool: tips the images support (reported from the fit where the contour
    measured none)."""
    outlined: np.ndarray
    """(5,) bool: tips the occluder test withheld, reported less confident (their
    finger on the outline in both views, or the tip on the outline in one)."""
    verdict: tuple[str, ...]
    """Per tip, one of `VERDICTS`."""
    cut: np.ndarray
    """(5, 3) [m] tips measured at a sliver's far end (`sliver_tips`; NaN elsewhere)."""
    shown: np.ndarray
    """(5,) bool: the tips of ``cut`` that are reported."""
    crossed: np.ndarray
    """(5,) bool: fingers crossed with a neighbour (not seen; the next warm start takes
    their abductions at zero)."""


class TipJudge:
    """The evidence for an accepted fit's tips and the verdict per tip.

    Args:
        rig: the stereo rig.
        config: the tracker's settings (``fit``, ``sliver_tips``).
        fitter: the silhouette fitter whose fits are judged.
        tip_radii: (5,) [m] the model's finger radii.
    """

    def __init__(
        self,
        rig: StereoRig,
        config: TrackerConfig,
        fitter: SilhouetteFitter,
        tip_radii: np.ndarray,
    ) -> None:
        self.rig = rig
        self.config = config
        self.fitter = fitter
        self._tip_radii = tip_radii
        self._sliver = partial(sliver_tips, rig, config.sliver_tips)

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
            p = _pixels(uv, o)
            pe = _pixels(uv_end, o)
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
                _on_mask(_pixels(uv, np.asarray(v.origin)), sil, ok)
        return ok

    def judge(
        self,
        fit: FitResult,
        part: PartialFit | None,
        seen: np.ndarray,
        views: tuple[Silhouette, Silhouette],
        masks: tuple[View, View],
        occ: tuple[np.ndarray | None, np.ndarray | None],
        contour3d: np.ndarray,
        refit: bool,
        images: tuple[np.ndarray, np.ndarray],
    ) -> TipJudgement:
        """The verdict on the accepted ``fit``'s tips (`FitDriver.update`): ``part`` the
        accepted partial fit it passed as (or None), ``seen`` (5,) bool the tips the
        contour measured, ``views`` the silhouettes it explains, ``masks`` the frame's
        views (vl, vr), ``occ`` their occluders, ``contour3d`` (M, 3) [m] the
        triangulated contour; ``refit``: the first fit of this frame failed (only tips
        the outline shows); ``images`` the frame's left and right images."""
        fitter = self.fitter
        cfg = self.config.fit
        vl, vr = masks
        # the questions asked more than once of this fit (the same answers each time)
        asked = _Asked(
            lambda: fitter.tip_evidence(fit.keypoints, views, contour3d),
            lambda: fitter.tip_outline_counts(fit.keypoints, views),
            lambda: self.on_hand(fit.keypoints, (vl, vr)),
        )
        support, beside = self.supported(fit.keypoints, (vl, vr), occ)
        if refit:  # the first fit of this frame failed: only tips the outline shows
            beside = beside | ~seen
        verdict = np.where(seen, "contour", np.where(support, "fit", "mask")).astype(object)
        if beside.any():  # a tip next to an object: only where the outline shows it
            # (the fit cannot tell a finger behind the object from one curled in front
            # of the palm; the outline and the stereo depth can)
            support &= ~beside | asked.shown()
            verdict[~seen & (verdict == "fit") & ~support] = "occluder"
        crossed = crossed_fingers(fit.keypoints, fit.pose.wrist_pose, cfg.cross_tol)
        if crossed.any():
            # neighbouring fingers swapped (e.g. ring and little around a held cylinder:
            # the outline fits either way): neither tip is seen, and the next warm start
            # takes their abductions at zero (the prior then pulls them apart); but of
            # two crossed fingers one whose tip forms the outline in both views while
            # the other's forms under half of it (a finger in front of its neighbour,
            # in random poses) is kept
            if cfg.cross_outline:
                counts = asked.tip_counts().min(axis=0)
                shown = asked.shown()
                crossed &= ~crossed_winners(
                    fit.keypoints, fit.pose.wrist_pose, cfg.cross_tol, counts, shown
                )
            support &= ~crossed
            verdict[~seen & (verdict == "fit") & crossed] = "crossed"
        if part is not None:
            # a partial fit (a hand partly hidden): only its fitted fingers, only where
            # the tracker measured nothing; its palm only for an unreliable one
            support &= part.fingers
            verdict[~seen & (verdict == "fit") & ~part.fingers] = "partial"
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
                outlined &= asked.on_hand()
            verdict[outlined] = "outlined"
        one = self.config.one_view
        withheld &= ~outlined
        if one.enabled and withheld.any():
            # a tip the occluder test withholds that forms the outline in one view (its
            # finger across that view's line of sight; the other view shows it inside
            # the silhouette): enough outline points on its distal capsule, and contour
            # points on its finger, in that view; its sphere centre on the hand's own
            # mask in both views (as for an outlined finger)
            tip = asked.tip_counts()  # (2, 5)
            _, finger = fitter.part_residuals(fit.keypoints, views)  # (6, 2)
            one_view = withheld & one_view_tips(tip, finger[:5].T, one)
            if one_view.any():
                one_view &= asked.on_hand()
            outlined |= one_view
            verdict[one_view] = "one_view"
            withheld &= ~one_view
        edges = self.config.tip_edges
        if edges.enabled and withheld.any():
            # a tip the occluder test withholds inside the silhouette (in front of the
            # palm or a neighbour): where the images show its outline's edges in both
            # views (`tip_edges`), on the hand's own mask in both views
            support_e = outline_edges(
                self.rig, fit.keypoints, self._tip_radii, images, withheld, edges
            )
            shown_e = withheld & (np.nan_to_num(support_e, nan=0.0) >= edges.fraction)
            if shown_e.any():
                shown_e &= asked.on_hand()
            outlined |= shown_e
            verdict[shown_e] = "edges"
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
            verdict[lose & np.isin(verdict, ("fit", "outlined", "one_view", "edges"))] = "overlap"
        ask = ~seen & ~support & ~outlined & np.isin(verdict, ("occluder", "mask"))  # slivers
        cut, shown = self._sliver((vl, vr), views, fit.keypoints, self._tip_radii, ask)
        verdict[shown] = "sliver"
        return TipJudgement(support, outlined, tuple(str(v) for v in verdict), cut, shown, crossed)


VERDICTS: tuple[str, ...] = (
    "contour",
    "fit",
    "outlined",
    "one_view",
    "edges",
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
reported so too, its tip on the outline in one view (`one_view.OneViewConfig`), or its
outline's edges shown in both views (`tip_edges.TipEdgeConfig`);
measured at the far end of a sliver beyond an object (`sliver_tips`); withheld by the
fit's evidence (its tip-sphere centre off a hand mask, beside an object without the
outline showing it, crossed with a neighbour, fitted into another finger's tip with
fewer contour points of its own, not a fitted finger of a partial fit); no accepted fit
this frame (rejected, waiting after a failed cold search, not run)."""


class _Asked:
    """The answers `TipJudge.judge` may need more than once for one fit, each computed
    on its first question: the tips the images show (`SilhouetteFitter.tip_evidence`),
    the (2, 5) outline points on each distal capsule
    (`SilhouetteFitter.tip_outline_counts`), the tips on the hand's own masks
    (`TipJudge.on_hand`). The answers are copies (callers edit them in place)."""

    def __init__(
        self,
        shown: Callable[[], np.ndarray],
        tip_counts: Callable[[], np.ndarray],
        on_hand: Callable[[], np.ndarray],
    ) -> None:
        self._ask = {"shown": shown, "tip_counts": tip_counts, "on_hand": on_hand}
        self._got: dict[str, np.ndarray] = {}

    def _get(self, name: str) -> np.ndarray:
        if name not in self._got:
            self._got[name] = np.asarray(self._ask[name]())
        return self._got[name].copy()

    def shown(self) -> np.ndarray:
        return self._get("shown")

    def tip_counts(self) -> np.ndarray:
        return self._get("tip_counts")

    def on_hand(self) -> np.ndarray:
        return self._get("on_hand")


def _pixels(uv: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(N, 2) int64 region pixels of image points ``uv`` (N, 2) [px] (a view's
    ``origin`` subtracted, rounded); a non-finite point at (-10, -10), off every mask
    (the values of ``np.nan_to_num(np.rint(uv - origin), nan=-10)``, without its cost
    where every point is finite)."""
    r = np.rint(uv - origin)
    if not np.isfinite(r).all():
        r = np.nan_to_num(r, nan=-10)
    return r.astype(np.int64)


def initial_verdicts(seen: np.ndarray, other: str) -> tuple[str, ...]:
    """Per tip: "contour" where ``seen`` (5,) bool, else ``other``."""
    return tuple("contour" if s else other for s in seen)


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


@njit
def _on_mask(p: np.ndarray, mask: np.ndarray, ok: np.ndarray) -> None:
    """One view's part of `TipJudge.supported`, in place on ``ok`` (5,) bool: a tip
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
    """One view's occluder part of `TipJudge.supported`, in place on ``near`` (5,)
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


__all__ = ["VERDICTS", "TipJudge", "TipJudgement", "initial_verdicts"]
