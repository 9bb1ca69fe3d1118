"""Stereo association of fingertips: the left and right tip candidates linked through
the contour correspondence and triangulated (`TipAssociation.link`), then named thumb..
little (`TipAssociation.identify`) from the contour order of five tips, or from the
filtered 3D tips' prediction, or (when asked) from a coarse hand frame.

A tip's 3D point is its triangulated tip-circle centre plus the tip radius along the
finger (the crossing of the planes its two image axis lines span, `tip_axis`); the
radius is the one its two circle fits measure (`tip_radius`). Units: metres for 3D
points (left camera frame), pixels in the images.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from handbridge.hand import HandModel
from handbridge.stereo import StereoRig
from handbridge.stereo.sphere_image import arc_fit_offsets
from handbridge.vision.filters import PointFilter
from handbridge.vision.fingertips import TipCandidates, order_five
from handbridge.vision.matching import ContourMatch, epipolar_lines, tip_link_cost
from handbridge.vision.palm import CoarseFrame, coarse_frame, identify_by_frame
from handbridge.vision.tip_axis import TipAxisConfig, tip_directions
from handbridge.vision.tip_radius import TipRadiusConfig, tip_radius
from handbridge.vision.tracker_config import TrackerConfig
from handbridge.vision.views import View


class StereoTips(NamedTuple):
    """The left view's tip candidates linked to the right view's and triangulated.

    Attributes:
        tips: (K, 3) [m] per left candidate (NaN where not linked).
        valid: (K,) bool linked, finite, off the image border, at the hand's depth.
        right: (K,) the right candidate linked to each left one (-1: none).
        contour3d: (M, 3) [m] the triangulated matched contour points ((0, 3) when
            fewer than 8 matched).
    """

    tips: np.ndarray
    valid: np.ndarray
    right: np.ndarray
    contour3d: np.ndarray


class Identities(NamedTuple):
    """The measured tips in FINGERS order (thumb..little).

    Attributes:
        tips: (5, 3) [m] (NaN where not measured).
        seen: (5,) bool measured this frame.
        left, right: (5,) each finger's candidate index in the left / right view (-1).
        coarse: the coarse hand frame when it was needed (fewer than five tips), or None.
    """

    tips: np.ndarray
    seen: np.ndarray
    left: np.ndarray
    right: np.ndarray
    coarse: CoarseFrame | None


class TipAssociation:
    """Links, triangulates and names the fingertips of a stereo pair.

    Args:
        rig: the stereo rig.
        model: the tracked hand's model (tip radii, finger bases, length).
        config: the tracker's settings.
        radius: how the fingertip radius is measured.
        axis: how the finger direction the radius is added along is found.
    """

    def __init__(
        self,
        rig: StereoRig,
        model: HandModel,
        config: TrackerConfig,
        radius: TipRadiusConfig | None = None,
        axis: TipAxisConfig | None = None,
    ) -> None:
        self.rig = rig
        self.config = config
        self.radius = radius or TipRadiusConfig()
        self.axis = axis or TipAxisConfig()
        self._F = np.asarray(rig.fundamental, dtype=np.float64)
        self._sizes = ((rig.left.width, rig.left.height), (rig.right.width, rig.right.height))
        self._tip_radii = np.asarray(model.finger_radii, dtype=np.float64)
        self._base_y = np.asarray(model.base_positions, dtype=np.float64)[:, 1]
        self._hand_length = model.hand_length

    def link(self, vl: View, vr: View, match: ContourMatch, depth: float) -> StereoTips:
        """Link left and right tip candidates and triangulate them, with the matched
        contour points (``match``'s valid pairs, when at least 8; one triangulation
        costs less than two); ``depth`` [m] is the hand's (a tip far from it is not
        valid)."""
        good = match.valid
        # matched points lie on each other's epipolar lines: the midpoint is optimal
        if good.sum() >= 8:
            pl, pr = match.left[good], match.right[good]
        else:
            pl, pr = np.zeros((0, 2)), np.zeros((0, 2))
        tl, tr = vl.tips, vr.tips
        k = len(tl.samples)
        out = np.full((k, 3), np.nan)
        valid = np.zeros(k, bool)
        link_r = np.full(k, -1)

        def contour_only() -> StereoTips:
            c3 = np.zeros((0, 3)) if len(pl) == 0 else self.rig.triangulate(pl, pr, "midpoint")
            return StereoTips(out, valid, link_r, c3)

        if k == 0 or len(tr.samples) == 0:
            return contour_only()
        n = len(vr.contour)
        # via the contour correspondence (left tip sample -> matched right sample) and
        # the epipolar distance of the circle centres as a second opinion
        order = np.argsort(match.left_index)
        cost = tip_link_cost(
            match.left_index[order],
            match.right_index[order],
            tl.samples,
            tr.samples,
            n,
            epipolar_lines(self._F, tl.centre),
            tr.centre,
            self.config.tip_link_tolerance,
        )
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] < 1e9:
                link_r[r] = c
        ok = link_r >= 0
        if not ok.any():
            return contour_only()
        il = np.flatnonzero(ok)
        ir = link_r[ok]
        # tip-sphere centres and, behind them, points on the finger axes (for the
        # direction along which the tip radius is added), in one triangulation
        axis_l = tl.centre[il] - tl.axis[il] * 3.0 * tl.radius[il, None]
        axis_r = tr.centre[ir] - tr.axis[ir] * 3.0 * tr.radius[ir, None]
        both = self.rig.triangulate(
            np.vstack([tl.centre[il], axis_l, pl]),
            np.vstack([tr.centre[ir], axis_r, pr]),
            "midpoint",
        )
        m = len(il)
        centres, axes, contour3d = both[:m], both[m : 2 * m], both[2 * m :]
        # under perspective a cap-arc circle is not centred on the tip sphere's image:
        # the offsets, which differ between the views (+0.2 px of disparity, ~1 mm
        # nearer), are taken off the circle centres and the axis points behind them
        off_l, off_r = self._arc_offsets(centres, tl, tr, il, ir)
        again = self.rig.triangulate(
            np.vstack([tl.centre[il] - off_l, axis_l - off_l]),
            np.vstack([tr.centre[ir] - off_r, axis_r - off_r]),
            "midpoint",
        )
        centres, axes = again[:m], again[m:]
        d3 = centres - axes
        d3 /= np.maximum(np.linalg.norm(d3, axis=1, keepdims=True), 1e-9)
        # the finger's direction: the crossing of the planes its two image lines span
        d3 = tip_directions(
            self.rig, tl.centre[il] - off_l, tl.axis[il], tr.centre[ir] - off_r,
            tr.axis[ir], d3, self.axis,
        )  # fmt: skip
        r = tip_radius(
            self.rig,
            centres,
            tl.radius[il],
            tr.radius[ir],
            float(np.mean(self._tip_radii[1:])),
            self.radius,
        )
        out[il] = centres + d3 * r[:, None]
        out[il, :] = np.where(np.isfinite(out[il]), out[il], np.nan)
        valid[il] = np.isfinite(out[il]).all(axis=1)
        # tips at the image border are cut: do not trust them
        for (w, h), view, sel in ((self._sizes[0], vl, il), (self._sizes[1], vr, ir)):
            c = view.tips.apex[sel]
            mrg = self.config.border_margin + 2
            bad = (
                (c[:, 0] < mrg)
                | (c[:, 1] < mrg)
                | (c[:, 0] > w - 1 - mrg)
                | (c[:, 1] > h - 1 - mrg)
            )
            valid[il[bad]] = False
        # the depth must agree with the hand's
        valid &= np.abs(np.nan_to_num(out[:, 2], nan=-1.0) - depth) < 0.25
        return StereoTips(out, valid, link_r, contour3d)

    def _arc_offsets(
        self,
        centres: np.ndarray,
        tl: TipCandidates,
        tr: TipCandidates,
        il: np.ndarray,
        ir: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Both views' cap-arc circle offsets (`stereo.sphere_image.arc_fit_offsets`) of
        the linked tips, for spheres at ``centres`` of the radius their two circles
        measure there."""
        z_left = centres[:, 2]
        z_right = self.rig.to_right(np.nan_to_num(centres))[:, 2]
        radius = 0.5 * (
            tl.radius[il] * z_left / float(self.rig.left.fx)
            + tr.radius[ir] * z_right / float(self.rig.right.fx)
        )
        return arc_fit_offsets(
            self.rig, centres, radius, tl.direction[il], tr.direction[ir],
            self.config.fingertips.fit_half_arc,
        )  # fmt: skip

    def identify(
        self, stereo: StereoTips, vl: View, t: float, tip_filter: PointFilter
    ) -> Identities:
        """Put the measured tips in FINGERS order.

        Five candidates in contour order (`order_five`, at least four valid) name
        themselves (the filtered tips break the thumb/little tie); fewer are named by
        the tip filter's fresh predictions (``tip_filter`` is predicted to ``t`` [s]
        when ``filter_tips``), or, with ``coarse_identities`` and no fresh prediction,
        by the coarse hand frame.
        """
        tips3d, valid, tips_r = stereo.tips, stereo.valid, stereo.right
        cfg = self.config
        out = np.full((5, 3), np.nan)
        seen = np.zeros(5, bool)
        pred = tip_filter.predict(t) if cfg.filter_tips else tip_filter.x.copy()
        # identities by prediction only from fresh predictions (measured within the
        # filter's max_gap): a tip held where it was lost long ago would capture
        # whatever candidate comes near it (a neighbouring finger of a turned hand)
        have_pred = tip_filter.initialised & (t - tip_filter.last <= cfg.filters.max_gap)
        k = len(tips3d)
        five = order_five(vl.tips.samples, len(vl.contour)) if k == 5 else None
        if five is not None and valid[five].sum() >= 4:
            out[:] = tips3d[five]
            seen[:] = valid[five]
            return _swap_if_needed(Identities(out, seen, five, tips_r[five], None), tip_filter)
        # fewer tips: identities from the predicted (filtered) 3D tips
        use = np.flatnonzero(valid)
        ids_l = np.full(5, -1)
        ids_r = np.full(5, -1)
        coarse = coarse_frame(stereo.contour3d, tips3d[use], cfg.side, self._hand_length)
        if len(use) == 0:
            return Identities(out, seen, ids_l, ids_r, coarse)
        if not have_pred.any():
            # identities from the coarse frame only when asked, and when the thumb
            # anchors them (off by default: on occluded hands it names wrong points)
            if not cfg.coarse_identities or coarse is None or coarse.thumb < 0 or len(use) < 3:
                return Identities(out, seen, ids_l, ids_r, coarse)
            ids = identify_by_frame(tips3d[use], coarse, self._base_y)
            for r, c in enumerate(ids.tolist()):
                if c >= 0 and not seen[c]:
                    out[c] = tips3d[use[r]]
                    seen[c] = True
                    ids_l[c] = use[r]
                    ids_r[c] = tips_r[use[r]]
            return Identities(out, seen, ids_l, ids_r, coarse)
        p = np.where(have_pred[:, None], pred, 1e3)
        d = np.linalg.norm(tips3d[use][:, None, :] - p[None, :, :], axis=2)
        cost = np.where(d <= cfg.max_tip_jump, d, 1e9)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] < 1e9:
                out[c] = tips3d[use[r]]
                seen[c] = True
                ids_l[c] = use[r]
                ids_r[c] = tips_r[use[r]]
        return Identities(out, seen, ids_l, ids_r, coarse)


def _swap_if_needed(ids: Identities, tip_filter: PointFilter) -> Identities:
    """The contour order gives thumb..little or its reverse only by the gap rule; the
    filtered tips break the tie when the gap rule disagrees with them."""
    if not tip_filter.initialised.all():
        return ids
    tips, seen = ids.tips, ids.seen
    pred = tip_filter.x
    fwd = np.nansum(np.linalg.norm(tips - pred, axis=1)[seen])
    rev = np.nansum(np.linalg.norm(tips[::-1] - pred, axis=1)[seen[::-1]])
    if rev < 0.5 * fwd:
        return Identities(
            tips[::-1].copy(), seen[::-1].copy(), ids.left[::-1], ids.right[::-1], None
        )
    return ids


__all__ = ["Identities", "StereoTips", "TipAssociation"]
