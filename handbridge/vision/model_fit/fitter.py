"""`SilhouetteFitter`: the capsule hand model fitted to both hand silhouettes.

A fit optimises the wrist pose (6 DOF) and the 15 free joint angles from one or more
starts (`solver`, on the residuals of `residuals`), keeps the best and judges it
(`evidence`). Warm fits start from the previous frames' fits; above ``search_rms_px`` a
finger-by-finger grid search follows, above ``restart_rms_px`` a retry from the last fit
(``prior``), then a cold retry from the generic postures (`hypotheses`); `fit_starts`
runs one frame of a cold search spread over frames. See the package docstring for the
whole method.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import VisionError
from handbridge.hand import HandModel, HandPose
from handbridge.stereo import StereoRig
from handbridge.vision.model_fit import evidence
from handbridge.vision.model_fit.config import ModelFitConfig
from handbridge.vision.model_fit.evidence import PartialFit
from handbridge.vision.model_fit.finger_variants import (
    Grid,
    finger_grid,
    grid_fingers,
    take_winners,
    variant_batch,
)
from handbridge.vision.model_fit.fit_types import ColdStep, FitData, FitResult, _Best
from handbridge.vision.model_fit.geometry import (
    _COUPLED,
    _DRIVER,
    _EVERYWHERE,
    _FREE,
    _TIPS,
    FitShape,
    ProjectedCapsules,
    _Geometry,
    _nearest_capsules,
    _points,
    _rodrigues,
    _rotvecs,
    cameras,
    capsule_model,
    project_points,
)
from handbridge.vision.model_fit.hand_memo import HandMemo
from handbridge.vision.model_fit.residuals import (
    FitTerms,
    _n_silhouette,
    _residuals_jacobian,
    _silhouette_costs,
    fit_views,
)
from handbridge.vision.model_fit.silhouette import Silhouette, sample_sdf
from handbridge.vision.model_fit.solver import _lm_fit
from handbridge.vision.model_fit.variant_costs import _finger_variant_costs

MODEL_FIT_CONFIDENCE: float = 0.5
"""tips_confidence of a tip (and palm_confidence of a palm) taken from the model fit."""

MODEL_OUTLINED_CONFIDENCE: float = 0.35
"""tips_confidence of a fitted tip that the occluder test withholds but whose finger
lies on the outline in both views (``report_outlined``): reported, seen, less sure than
a supported fitted tip."""

MODEL_HIDDEN_CONFIDENCE: float = 0.2
"""tips_confidence of a fitted tip that the images do not support (hidden by an object):
a prediction, reported with ``tips_seen`` False."""


class SilhouetteFitter:
    """Fit the capsule hand model to two silhouettes (see the package docstring).

    Args:
        rig: the stereo rig of the images.
        model: the hand model (side, size, radii).
        config: fit settings.
        shape: how the fitted outline departs from the model's (radii, palm margin,
            wrist width; default: the model as it is).
    """

    def __init__(
        self,
        rig: StereoRig,
        model: HandModel,
        config: ModelFitConfig | None = None,
        shape: FitShape | None = None,
    ) -> None:
        self.rig = rig
        self.model = model
        self.config = cfg = config or ModelFitConfig()
        self.shape = shape or FitShape()
        self.geometry = _Geometry(model, cfg.axis_samples, self.shape)
        lim = np.asarray(model.limits, dtype=np.float64)
        self._lo = lim[_FREE, 0]
        self._hi = lim[_FREE, 1]
        self._k = np.asarray(model.couplings, dtype=np.float64)
        self._f = (float(rig.left.fx), float(rig.right.fx))
        self._hand = capsule_model(model, self.geometry)
        self._cameras = cameras(rig)
        self._inv_sigma = 1.0 / np.concatenate(
            [
                np.full(3, cfg.rotation_sigma),
                np.full(3, cfg.translation_sigma),
                np.full(15, cfg.angle_sigma),
            ]
        )
        self._weights = np.array([cfg.inside_weight, cfg.contour_weight, cfg.inside_margin])
        self._steps = np.concatenate([np.full(3, 1e-6), np.full(3, 1e-7), np.full(15, 1e-6)])
        self._bounds = (
            np.concatenate([np.full(6, -np.inf), self._lo]),
            np.concatenate([np.full(6, np.inf), self._hi]),
        )
        self._hyp = self.hypotheses()
        self._memo = HandMemo(self.geometry, self._cameras)  # the last judged hand's capsules
        # the finger search's grid (fixed by the limits): per finger its columns and
        # values, and which finger each row of the batch varies (-1: the base fit)
        self._grid = self._variants()
        self._grid_fingers = grid_fingers(self._grid)

    def project(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Left and right pixels (N, 2) [px] of left-frame points (N, 3) [m], as
        ``rig.project`` (compiled; NaN behind a camera)."""
        return project_points(points, self._cameras)

    # ------------------------------------------------------------------ parameters
    def angles_from_free(self, qf: np.ndarray) -> np.ndarray:
        """(B, 15) free angles -> (B, 20) joint angles (coupled distal joints)."""
        q = np.zeros((len(qf), 20))
        q[:, _FREE] = qf
        q[:, _COUPLED] = q[:, _DRIVER] * self._k
        return q

    def hypotheses(self) -> np.ndarray:
        """(7, 20) generic starting postures: the fingers open, slightly, half and fully
        flexed with the thumb at rest, and the three flexed ones with the thumb opposed
        (abducted toward the palm, as in a pinch or a grasp)."""
        flex = np.array([4 * f + j for f in range(1, 5) for j in (1, 2)])
        sel = np.isin(_FREE, flex)
        out = []
        for s in (0.0, 0.25, 0.5, 0.8):
            qf = np.clip(np.zeros(15), self._lo, self._hi)
            qf[sel] = np.clip(s * self._hi[sel], self._lo[sel], self._hi[sel])
            out.append(qf)
        for qf in out[1:4]:
            qo = qf.copy()
            # thumb (cmc_abd, cmc_flex, mcp): 60 % of the abduction range, a little
            # flexion at the base and the mcp (fractions of their ranges)
            qo[:3] = self._lo[:3] + np.array([0.6, 0.5, 0.25]) * (self._hi[:3] - self._lo[:3])
            out.append(qo)
        return self.angles_from_free(np.array(out))

    def centre_offsets(self, angles: ArrayLike) -> np.ndarray:
        """(K, 3) [m] the centre of the model's silhouette in the hand frame for each
        posture (K, 20) [rad]: the mean of points along every capsule, weighted by the
        capsule's outline area (2 r L + pi r^2). A cold start puts it at the triangulated
        blob centroids (the blob's centre lies near the palm, not at the fingers)."""
        q = np.asarray(angles, dtype=np.float64).reshape(-1, 20)
        kp = np.stack(
            [
                self.model.forward(HandPose(side=self.model.side, wrist_pose=np.eye(4), angles=a))
                for a in q
            ]
        )
        segs, radii, _, _ = self.geometry.primitives(kp)
        u = np.linspace(0.1, 0.9, 5)[None, None, :, None]
        pts = segs[:, :, None, 0] * (1.0 - u) + segs[:, :, None, 1] * u  # (K, S, 5, 3)
        length = np.linalg.norm(segs[:, :, 1] - segs[:, :, 0], axis=2)  # (K, S)
        w = 2.0 * radii[None] * length + np.pi * radii[None] ** 2
        return np.asarray((pts.mean(axis=2) * w[..., None]).sum(axis=1) / w.sum(axis=1)[:, None])

    def _pose(self, x: np.ndarray, r0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.tile(np.eye(4), (len(x), 1, 1))
        w[:, :3, :3] = r0 @ _rodrigues(x[:, :3])
        w[:, :3, 3] = x[:, 3:6]
        return w, self.angles_from_free(x[:, 6:])

    # ------------------------------------------------------------------ residuals
    def residuals(
        self,
        x: np.ndarray,
        r0: np.ndarray,
        views: tuple[Silhouette, Silhouette],
        prior: np.ndarray,
        tips: np.ndarray,
        tips_seen: np.ndarray,
    ) -> np.ndarray:
        """(B, M) residuals of (B, 21) parameter vectors (rotvec, t, free angles).

        The vectorised numpy reference of the compiled kernel that the fit uses
        (`residuals_jacobian`); same residuals, tip rows only for ``tips_seen``.
        """
        cfg = self.config
        w, q = self._pose(x, r0)
        kp = self.model.forward_batch(w, q)  # (B, 21, 3) left camera
        segs, radii, pts, r_pts = self.geometry.primitives(kp)
        b, s = segs.shape[:2]
        n_p = pts.shape[1]
        allp = np.concatenate([pts.reshape(-1, 3), segs.reshape(-1, 3)])
        xr = allp @ self.rig.R.T + self.rig.T
        uv_l, uv_r = self.rig.project(allp)
        out = []
        for k, (sil, uv, z) in enumerate(
            ((views[0], uv_l, allp[:, 2]), (views[1], uv_r, xr[:, 2]))
        ):
            f = self._f[k]
            zz = np.maximum(z, 0.05)
            uv_p = uv[: b * n_p].reshape(b, n_p, 2)
            rp = f * r_pts[None, :] / zz[: b * n_p].reshape(b, n_p)
            sd = sample_sdf(sil, uv_p)
            out.append(cfg.inside_weight * np.maximum(cfg.inside_margin * rp - sd, 0.0))
        for k, (sil, uv, z) in enumerate(
            ((views[0], uv_l, allp[:, 2]), (views[1], uv_r, xr[:, 2]))
        ):
            f = self._f[k]
            zz = np.maximum(z, 0.05)
            ends = np.nan_to_num(uv[b * n_p :].reshape(b, s, 2, 2), nan=1e4)
            re = f * radii[None, :, None] / zz[b * n_p :].reshape(b, s, 2)
            ax, ay = ends[:, None, :, 0, 0], ends[:, None, :, 0, 1]  # (B, 1, S)
            bx = ends[:, None, :, 1, 0] - ax
            by = ends[:, None, :, 1, 1] - ay
            cx = sil.contour[None, :, 0, None] - ax  # (B, C, S)
            cy = sil.contour[None, :, 1, None] - ay
            den = np.maximum(bx * bx + by * by, 1e-9)
            tt = np.clip((cx * bx + cy * by) / den, 0.0, 1.0)
            d = np.sqrt(np.square(cx - tt * bx) + np.square(cy - tt * by))
            rr = re[:, None, :, 0] + (re[:, None, :, 1] - re[:, None, :, 0]) * tt
            out.append(cfg.contour_weight * np.min(d - rr, axis=2))
        pr = (x - prior) * self._inv_sigma
        out.append(pr)
        if tips_seen.any():
            dt = (kp[:, _TIPS[tips_seen]] - tips[tips_seen]) / cfg.tip_sigma
            out.append(dt.reshape(b, -1))
        return np.concatenate(out, axis=1)

    def _terms(
        self,
        r0: np.ndarray,
        prior: np.ndarray,
        tips: np.ndarray,
        tips_seen: np.ndarray,
        tip_sigma: float | np.ndarray | None = None,
    ) -> FitTerms:
        """The kernels' `FitTerms` of one start; measured tips weigh 1 / ``tip_sigma``
        [m] (one value or (5,) per tip; default ``config.tip_sigma``)."""
        sigma = self.config.tip_sigma if tip_sigma is None else tip_sigma
        tw = np.where(tips_seen, 1.0 / np.maximum(sigma, 1e-6), 0.0).astype(np.float64)
        tp = np.where(tips_seen[:, None], tips, 0.0)
        r0c = np.ascontiguousarray(r0, dtype=np.float64)
        return FitTerms(r0c, prior, self._inv_sigma, tp, tw, self._weights, self._steps)

    def residuals_jacobian(
        self,
        x: ArrayLike,
        r0: ArrayLike,
        views: tuple[Silhouette, Silhouette],
        prior: ArrayLike,
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (M,) and Jacobian (M, 21) of one parameter vector (compiled).

        Rows as `residuals` except that all 15 tip rows are present (zero for tips not in
        ``tips_seen``). ``x``: (21,) rotation vector relative to ``r0`` (3, 3), wrist
        position [m], free angles [rad].
        """
        xx = np.asarray(x, dtype=np.float64).reshape(21)
        tp = np.zeros((5, 3)) if tips is None else np.asarray(tips, dtype=np.float64)
        ts = np.zeros(5, bool) if tips_seen is None else np.asarray(tips_seen, bool)
        r0a, pa = np.asarray(r0, dtype=np.float64), np.asarray(prior, np.float64)
        terms = self._terms(r0a, pa, tp, ts)
        kv = fit_views(views)
        n_sil = _n_silhouette(self._hand, kv)
        res = np.empty(n_sil + 36)
        jac = np.empty((n_sil + 36, 21))
        _residuals_jacobian(xx, terms, self._hand, self._cameras, kv, True, res, jac)
        return res, jac

    # ------------------------------------------------------------------------ fit
    def fit(
        self,
        views: tuple[Silhouette, Silhouette],
        init: HandPose,
        warm: bool = True,
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
        prior: HandPose | None = None,
        cold_starts: ArrayLike | None = None,
        tip_sigma: ArrayLike | None = None,
    ) -> FitResult:
        """Fit the model to the two silhouettes.

        Args:
            views: left and right `Silhouette`.
            init: starting pose (wrist_pose = hand_to_left [m]); also the prior's centre
                unless ``prior`` is given.
            warm: True when ``init`` is a prediction from the previous frames' fits (one
                start, ``max_nfev`` iterations; the finger search above
                ``search_rms_px``; above ``restart_rms_px`` a start at ``prior``
                (``restart_from_prior``), then the generic postures).
                Cold: the generic `hypotheses` postures, each also with the palm turned
                half about its long axis, ``first_nfev`` iterations each; the best fit is
                refined and kept.
            tips: (5, 3) [m] measured tips (left camera frame), optional anchors.
            tips_seen: (5,) bool which of ``tips`` are measured.
            prior: centre of the joint-angle prior (default ``init``).
            cold_starts: (K, 4, 4) wrist poses for a cold fit instead of ``init``'s and
                its half turn; each is tried with every generic posture, the
                ``cold_keep`` best by their starting cost are refined.
            tip_sigma: (5,) [m] per-tip sigma of the anchors in the warm fit (e.g. a
                detector's, looser than a contour tip's); default ``config.tip_sigma``.
        """
        cfg = self.config
        if init.side != self.model.side:
            raise VisionError(f"init pose is a {init.side!r} hand, the model {self.model.side!r}")
        data = FitData.of(views, tips, tips_seen)
        sig = None if tip_sigma is None else np.asarray(tip_sigma, np.float64).reshape(5)
        w0 = np.asarray(init.wrist_pose, dtype=np.float64)
        q_init = np.asarray((prior or init).angles, dtype=np.float64)
        best: _Best | None = None
        nfev = 0
        if warm:
            first = (w0[:3, :3], w0[:3, 3], np.asarray(init.angles))
            other: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
            if prior is not None and prior is not init:
                wp = np.asarray(prior.wrist_pose, dtype=np.float64)
                other = (wp[:3, :3], wp[:3, 3], np.asarray(prior.angles))
                if cfg.warm_start_pick:
                    cost0 = self._start_costs(
                        np.stack([w0, wp]), np.stack([first[2], other[2]]), data
                    )
                    nfev += 2
                    if cost0[1] < cost0[0]:
                        first, other = other, first
            best, n = self._run([first], q_init, data, cfg.max_nfev, sig)
            nfev += n
            if best is not None and best[0] > cfg.search_rms_px:
                found, n = self._finger_search(best, data, sig)
                nfev += n
                if found is not None and found[0] < best[0]:
                    best = found
            retry = best is None or best[0] > cfg.restart_rms_px
            if retry and cfg.restart_from_prior and other is not None:
                # a prediction the hand did not follow (it stopped or turned): the last
                # fit itself as the start (or the prediction, where the fit started
                # there); the cold retry only where it is not accepted
                held, n = self._run([other], q_init, data, cfg.max_nfev, sig)
                nfev += n
                if held is not None and (best is None or held[0] < best[0]):
                    best = held
                    retry = held[0] > cfg.max_rms_px
        else:
            retry = True
        # a cold restart's anchors are tighter (`cold_tip_sigma`), per-tip ones alike
        cold_sig = cfg.cold_tip_sigma if sig is None else sig * (cfg.cold_tip_sigma / cfg.tip_sigma)
        if best is None or retry:
            if cold_starts is None:
                flip = np.diag([-1.0, -1.0, 1.0])  # half turn about the hand's long axis
                wf = w0.copy()
                wf[:3, :3] = w0[:3, :3] @ flip
                poses = np.stack([w0, wf])
            else:
                poses = np.asarray(cold_starts, dtype=np.float64).reshape(-1, 4, 4)
            hyp = self._hyp
            all_p = np.repeat(poses, len(hyp), axis=0)
            all_q = np.tile(hyp, (len(poses), 1))
            # a warm fit that failed refines fewer starts (bounded frame time)
            keep = cfg.cold_keep if best is None else min(cfg.cold_keep, cfg.cold_per_frame)
            cost0 = self._start_costs(all_p, all_q, data)
            order = np.argsort(cost0)[:keep]
            starts = [(all_p[i, :3, :3], all_p[i, :3, 3], all_q[i]) for i in order]
            nfev += len(all_p)
            if best is None:
                cold, n = self._run(starts, q_init, data, cfg.first_nfev, cold_sig)
                nfev += n
            else:
                cold, n = self._retry(starts, q_init, data, cold_sig)
                nfev += n
                if cold is not None and cold[0] >= best[0]:
                    cold = None  # no better than the warm fit: not polished
            if cold is not None:
                cold, n = self._polish(cold, data, sig)
                nfev += n
            if cold is not None and (best is None or cold[0] < best[0]):
                best = cold
        if best is None:  # pragma: no cover - there is always a start
            raise VisionError("model fit had no starting pose")
        return self._result(best, nfev)

    def fit_starts(
        self,
        views: tuple[Silhouette, Silhouette],
        poses: ArrayLike,
        angles: ArrayLike,
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
        exclude: ArrayLike | None = None,
        refine: int | None = None,
        give_up: bool = True,
    ) -> ColdStep:
        """One step of a cold search spread over frames.

        Every start not in ``exclude`` is scored by its starting silhouette cost (one
        compiled batch); the ``cold_screen`` best run ``screen_nfev`` iterations each,
        and the ``refine`` (default ``cold_per_frame``) of lowest rms after them, and
        the start of least starting cost, are refined on in turn (``first_nfev``
        iterations, the prior centred on each start; with ``cold_screen`` 0 the ``refine``
        of lowest starting cost are), the best of them polished (longer refinement, the
        finger search), the others' poses returned (``ColdStep.others``). The first start
        whose refined rms is within ``cold_stop_rms_px`` is polished at once and, when
        accepted, ends the step (the starts after it are not refined, nor counted as
        tried). The caller keeps the
        indices refined and excludes them on the next frame, so successive frames go
        down the ranking instead of repeating one costly search; a start only screened
        stays in (a few iterations at a wrong hand size rank the true pose low: counted
        as tried it was out of the search while the size search waited for it).

        Args:
            views: left and right `Silhouette`.
            poses: (K, 4, 4) wrist poses (hand_to_left [m]).
            angles: (K, 20) joint angles [rad] of each start.
            tips, tips_seen: measured tips as anchors (see `fit`).
            exclude: (K,) bool starts not to refine (already tried).
            refine: starts refined in this call.
            give_up: whether a step whose best screened start stays above
                ``cold_hopeless_px`` refines none (False: the hand's size is not known
                yet, and at a wrong size even the true pose screens badly: its refined
                fit is what the size search starts from).

        Returns:
            `ColdStep`: the best fit (None when every start is excluded), the indices
            refined and screened.
        """
        cfg = self.config
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        q = np.asarray(angles, dtype=np.float64).reshape(-1, 20)
        if len(p) != len(q):
            raise VisionError(f"fit_starts: {len(p)} poses but {len(q)} angle rows")
        data = FitData.of(views, tips, tips_seen)
        ex = np.zeros(len(p), bool) if exclude is None else np.asarray(exclude, bool)
        cand = np.flatnonzero(~ex & np.isfinite(p).all(axis=(1, 2)))
        if len(cand) == 0:
            return ColdStep(None, np.zeros(0, np.intp))
        keep = cfg.cold_per_frame if refine is None else max(int(refine), 1)
        cost0 = self._start_costs(p[cand], q[cand], data)
        nfev = len(cand)
        if cfg.cold_screen > keep:
            # a few iterations from each of the cold_screen cheapest starts rank them
            # (the starting cost alone ranks the few that converge poorly); the best
            # go on from there
            order = cand[np.argsort(cost0)[: cfg.cold_screen]]
            screened, n = self._run_each(
                [(p[i, :3, :3], p[i, :3, 3], q[i]) for i in order],
                data,
                cfg.screen_nfev,
                cfg.cold_tip_sigma,
            )
            nfev += n
            live = [k for k in range(len(order)) if screened[k] is not None]
            ranked = sorted(live, key=lambda k: screened[k][0])  # type: ignore[index]
            # the start of least starting cost goes on too: at a wrong hand size a few
            # iterations favour distorted poses, which it may not be
            if live and live[0] == 0 and 0 not in ranked[:keep]:
                ranked.insert(keep, 0)
            ranked = ranked[: keep + 1]
            refined_idx = order[np.asarray(ranked, np.intp)]
            best_px = float(screened[ranked[0]][0]) if ranked else 0.0  # type: ignore[index]
            if give_up and ranked and best_px > cfg.cold_hopeless_px > 0.0:
                # no start comes near the silhouettes: none is refined, the ranked ones
                # count as tried (the next frame goes on down the ranking)
                return ColdStep(None, refined_idx, (), order, best_px)
            starts = [self._start_of(screened[k]) for k in ranked]  # type: ignore[arg-type]
        else:
            order = cand[np.argsort(cost0)[:keep]]
            refined_idx = order
            starts = [(p[i, :3, :3], p[i, :3, 3], q[i]) for i in order]
        if not starts:
            return ColdStep(None, refined_idx, (), order)
        refined: list[_Best | None] = []
        polished: tuple[_Best, _Best] | None = None  # a refined fit and its polish
        for start in starts:
            b, n = self._run([start], None, data, cfg.first_nfev, cfg.cold_tip_sigma)
            nfev += n
            refined.append(b)
            if b is not None and b[0] <= cfg.cold_stop_rms_px:
                # good enough: polished, it is accepted; the rest of the ranking waits
                # for a frame that needs it
                done, n = self._polish(b, data)
                nfev += n
                polished = (b, done)
                if done[0] <= cfg.max_rms_px:
                    refined_idx = refined_idx[: len(refined)]
                    break
        found = sorted((b for b in refined if b is not None), key=lambda b: b[0])
        if not found:
            return ColdStep(None, refined_idx, (), order)
        if polished is not None and polished[0] is found[0]:
            best = polished[1]
        else:
            best, n = self._polish(found[0], data)
            nfev += n
        others = tuple(self._result(b, 0).pose for b in found[1:])
        return ColdStep(self._result(best, nfev), refined_idx, others, order)

    def _retry(
        self,
        starts: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
        q_init: np.ndarray,
        data: FitData,
        tip_sigma: float | np.ndarray,
    ) -> tuple[_Best | None, int]:
        """The cold retry of a warm fit: `_run` from each start in turn (``first_nfev``
        iterations), stopping at the first within ``restart_stop_rms_px``; the best and
        the evaluations spent."""
        cfg = self.config
        best: _Best | None = None
        nfev = 0
        for start in starts:
            b, n = self._run([start], q_init, data, cfg.first_nfev, tip_sigma)
            nfev += n
            if b is not None and (best is None or b[0] < best[0]):
                best = b
            if best is not None and best[0] <= cfg.restart_stop_rms_px:
                break
        return best, nfev

    def _start_of(self, fit: _Best) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A start (rotation (3, 3), position (3,) [m], angles (20,) [rad]) at a fit."""
        w, qa = self._pose(fit[1][None], fit[2])
        return w[0, :3, :3], w[0, :3, 3], qa[0]

    def _polish(
        self,
        best: _Best,
        data: FitData,
        sig: np.ndarray | None = None,
    ) -> tuple[_Best, int]:
        """A cold fit refined longer (when within ``seed_rms_px``), then the finger
        search when between ``search_rms_px`` and ``polish_rms_px`` (a start further off
        is not one finger away); the better fit and the evaluations spent."""
        cfg = self.config
        _, xc, rc = best
        if best[0] > cfg.seed_rms_px:
            return best, 0
        wc, qc = self._pose(xc[None], rc)
        more, nfev = self._run(
            [(wc[0, :3, :3], wc[0, :3, 3], qc[0])], qc[0], data, 2 * cfg.first_nfev, sig
        )
        if more is not None and more[0] < best[0]:
            best = more
        if cfg.search_rms_px < best[0] <= cfg.polish_rms_px:
            found, n = self._finger_search(best, data, sig)
            nfev += n
            if found is not None and found[0] < best[0]:
                best = found
        return best, nfev

    def part_residuals(
        self, keypoints: ArrayLike, views: tuple[Silhouette, Silhouette]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Contour residuals by hand part: (6, 2) rms [px] and (6, 2) counts of the
        contour points of each view (columns left, right) whose nearest projected
        primitive belongs to each part (rows: thumb..little, palm with thenar).

        Each contour point's residual is its signed distance to the nearest capsule
        surface, as in the fit (NaN rms where a part has no point).

        Args:
            keypoints: (21, 3) [m] the hand's keypoints (left camera frame).
            views: left and right `Silhouette`.
        """
        return self._memo.part_residuals(keypoints, views)

    def outlined_fingers(
        self, keypoints: ArrayLike, views: tuple[Silhouette, Silhouette]
    ) -> np.ndarray:
        """(5,) bool: the fingers (FINGERS order) of the hand at ``keypoints`` (21, 3)
        [m] whose own contour points fit in both views: at least ``part_points`` per
        view nearest to the finger, their rms within ``part_rms_px`` (the partial
        fit's finger test, `evidence.partial_fit`)."""
        rms, count = self.part_residuals(keypoints, views)
        cfg = self.config
        return np.asarray(
            (count[:5].min(axis=1) >= cfg.part_points)
            & (np.nan_to_num(rms[:5], nan=np.inf).max(axis=1) <= cfg.part_rms_px)
        )

    def tip_outline_counts(
        self, keypoints: ArrayLike, views: tuple[Silhouette, Silhouette]
    ) -> np.ndarray:
        """(2, 5) per view and finger: the hand's outline points on the distal capsule
        of the hand at ``keypoints`` (21, 3) [m] (`evidence.tip_outline_counts`, within
        ``support_px``)."""
        return evidence.tip_outline_counts(
            self._projected(keypoints), views, self.config.support_px
        )

    def nearest_primitives(
        self, keypoints: ArrayLike, points: ArrayLike, view: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """For image points (N, 2) [px] of view ``view`` (0 left, 1 right): the index
        (N,) of the nearest projected primitive of the hand at ``keypoints`` (21, 3) [m]
        (0..14: finger capsules, thumb first, proximal to distal; then the palm's) and
        the signed distance (N,) [px] to its projected surface (negative inside)."""
        caps = self._projected(keypoints)[view]
        return _nearest_capsules(_points(points, 2), *caps, *_EVERYWHERE[2])

    def _projected(self, keypoints: ArrayLike) -> tuple[ProjectedCapsules, ProjectedCapsules]:
        """The capsules of the hand at ``keypoints`` (21, 3) [m] in the two views."""
        return self._memo.capsules(keypoints)[1]

    def tip_evidence(
        self,
        keypoints: ArrayLike,
        views: tuple[Silhouette, Silhouette],
        points: ArrayLike,
    ) -> np.ndarray:
        """(5,) bool: which fitted tips the images show, for a hand beside an object.

        A tip counts as seen when, in both views, at least ``support_points`` points of
        the hand's own outline (`Silhouette.outline`, the object's edge left out; the
        sub-sampled contour where none was kept) lie within ``support_px`` of its
        distal capsule's projected surface and nearest to it (the tip forms the
        outline: a fingertip curled in front of the palm or behind the object does
        not), and the triangulated contour ``points`` (M, 3) [m] does not contradict
        it: where at least three points lie nearest to that capsule (within 1 cm),
        their median distance to its surface is within ``support_depth``.

        Args:
            keypoints: (21, 3) [m] the fitted hand's keypoints (left camera frame).
            views: left and right `Silhouette`.
            points: (M, 3) [m] triangulated contour points (NaN rows ignored).
        """
        caps, projected = self._memo.capsules(keypoints)
        return evidence.tip_evidence(caps, projected, views, points, self.config)

    def surface_distance(self, keypoints: ArrayLike, points: ArrayLike) -> np.ndarray:
        """(N,) [m] distance of each 3D point (N, 3) (left camera frame) to the surface
        of the hand model at ``keypoints`` (21, 3) [m] (nearest capsule; negative
        inside; NaN points give NaN)."""
        return self.surface_nearest(keypoints, points)[1]

    def surface_nearest(
        self, keypoints: ArrayLike, points: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """For 3D points (N, 3) [m] (left camera frame): the index (N,) of the nearest
        capsule of the hand at ``keypoints`` (21, 3) [m] (numbered as in
        `nearest_primitives`) and the distance (N,) [m] to its surface (negative
        inside)."""
        a, b, radii = self._memo.capsules(keypoints)[0]
        return _nearest_capsules(_points(points, 3), a, b, radii, radii, *_EVERYWHERE[3])

    def partial(
        self, fit: FitResult, views: tuple[Silhouette, Silhouette], points: ArrayLike
    ) -> PartialFit:
        """Judge a fit rejected on ``max_rms_px`` as a partial fit of a hand partly
        hidden by an object (see ``ModelFitConfig.partial_rms_px``).

        Accepted when its rms is within ``partial_rms_px``, the palm's contour residuals
        within ``partial_palm_rms_px`` in both views (at least 8 points each) and the
        median distance of ``points`` (N, 3) [m], the triangulated contour (at least
        32 finite), to the model's surface within ``partial_depth``; ``fingers`` names
        the fingers whose own contour points fit (``part_rms_px``, ``part_points``).
        """
        rms, count = self.part_residuals(fit.keypoints, views)
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        p = p[np.isfinite(p).all(axis=1)]
        depth = (
            float(np.median(np.abs(self.surface_distance(fit.keypoints, p))))
            if len(p) >= 32
            else np.inf
        )
        finite = bool(np.isfinite(fit.keypoints).all())
        return evidence.partial_fit(rms, count, depth, fit.rms_px, finite, self.config)

    def _result(self, best: _Best, nfev: int) -> FitResult:
        """The `FitResult` of a fit (accepted on ``max_rms_px``)."""
        cost, x, r0 = best
        w, q = self._pose(x[None], r0)
        pose = HandPose(
            side=self.model.side,
            wrist_pose=w[0],
            angles=q[0],
            residuals=np.zeros(5),
            clamped=np.zeros(5, bool),
        )
        kp = self.model.forward(pose)
        ok = bool(np.isfinite(kp).all() and cost <= self.config.max_rms_px)
        return FitResult(pose, kp, kp[_TIPS].copy(), cost, ok, nfev)

    def _variants(self) -> Grid:
        """Per finger: the free-angle columns and a grid of values for them."""
        return finger_grid(self._lo, self._hi)

    def _finger_search(
        self,
        best: _Best,
        data: FitData,
        sig: np.ndarray | None = None,
    ) -> tuple[_Best | None, int]:
        """Grid values finger by finger around a fit, the winners combined and refined
        (anchors weighted by ``sig`` (5,) [m], default ``config.tip_sigma``)."""
        _, x, r0 = best
        fingers = self._grid_fingers  # which finger each vector varies (-1: none)
        xb = variant_batch(x, self._grid, fingers)
        terms = self._terms(r0, x.copy(), data.tips, data.tips_seen, sig)
        kv = fit_views(self._screening(data.views))
        loss = self.config.loss_scale_px
        # the variants share all but one finger: that finger's residuals are evaluated,
        # the rest reused (the same costs as `_silhouette_costs`)
        cost = _finger_variant_costs(x, xb, fingers, loss, terms, self._hand, self._cameras, kv)
        x_new = take_winners(
            x,
            xb,
            cost,
            self._grid,
            self.config.search_margin,
            lambda v: self._outline_counts(v, r0, data.views),
        )
        if x_new is None:
            return None, len(xb)
        q = self.angles_from_free(x_new[None, 6:])[0]
        w = np.eye(4)
        w[:3, :3] = r0 @ _rodrigues(x_new[None, :3])[0]
        w[:3, 3] = x_new[3:6]
        found, n = self._run([(w[:3, :3], w[:3, 3], q)], q, data, self.config.max_nfev, sig)
        return found, n + len(xb)

    def _outline_counts(
        self, x: np.ndarray, r0: np.ndarray, views: tuple[Silhouette, Silhouette]
    ) -> np.ndarray:
        """(5, 2) bool: per finger of the parameters ``x`` and view, whether contour
        points lie nearest it."""
        w, q = self._pose(x[None], r0)
        kp = self.model.forward(HandPose(side=self.model.side, wrist_pose=w[0], angles=q[0]))
        return np.asarray(self.part_residuals(kp, views)[1][:5] > 0)

    def _start_vector(self, t0: np.ndarray, q0: np.ndarray) -> np.ndarray:
        eps = 1e-6
        return np.concatenate([np.zeros(3), t0, np.clip(q0[_FREE], self._lo + eps, self._hi - eps)])

    def _screening(self, views: tuple[Silhouette, Silhouette]) -> tuple[Silhouette, Silhouette]:
        """The views with every ``screen_stride``-th contour point, for ranking
        candidates (starts, finger grid values) before they are refined."""
        k = self.config.screen_stride
        if k <= 1:
            return views
        return (
            views[0]._replace(contour=np.ascontiguousarray(views[0].contour[::k])),
            views[1]._replace(contour=np.ascontiguousarray(views[1].contour[::k])),
        )

    def _start_costs(
        self,
        poses: np.ndarray,
        angles: np.ndarray,
        data: FitData,
    ) -> np.ndarray:
        """(K,) starting silhouette cost of each start (wrist pose (K, 4, 4), angles
        (K, 20)) on the screening views, one compiled batch (rotations as rotation
        vectors about identity)."""
        eps = 1e-6
        xs = np.empty((len(poses), 21))
        xs[:, :3] = _rotvecs(poses[:, :3, :3])
        xs[:, 3:6] = poses[:, :3, 3]
        xs[:, 6:] = np.clip(angles[:, _FREE], self._lo + eps, self._hi - eps)
        terms = self._terms(np.eye(3), xs[0].copy(), data.tips, data.tips_seen)
        kv = fit_views(self._screening(data.views))
        loss = self.config.loss_scale_px
        return np.asarray(_silhouette_costs(xs, loss, terms, self._hand, self._cameras, kv))

    def _run_each(
        self,
        starts: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
        data: FitData,
        iters: int,
        tip_sigma: float | np.ndarray | None = None,
    ) -> tuple[list[_Best | None], int]:
        """`_run` from each start alone (the prior centred on each start's angles):
        per start its fit (None where not finite), and the residual evaluations."""
        out: list[_Best | None] = []
        nfev = 0
        for start in starts:
            best, n = self._run([start], None, data, iters, tip_sigma)
            out.append(best)
            nfev += n
        return out, nfev

    def _run(
        self,
        starts: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
        q_init: np.ndarray | None,
        data: FitData,
        iters: int,
        tip_sigma: float | np.ndarray | None = None,
    ) -> tuple[_Best | None, int]:
        """Levenberg-Marquardt from each start; the best (rms_px, x, r0) and the
        residual evaluations. The angle prior is centred on ``q_init`` (None: on each
        start's own angles); measured tips weigh as in `_terms`."""
        lo, hi = self._bounds
        best: _Best | None = None
        nfev = 0
        kv = fit_views(data.views)
        for r0, t0, q0 in starts:
            x0 = self._start_vector(t0, q0)
            prior = x0.copy()
            if q_init is not None:
                prior[6:] = np.clip(q_init[_FREE], self._lo, self._hi)
            terms = self._terms(r0, prior, data.tips, data.tips_seen, tip_sigma)
            loss = self.config.loss_scale_px
            x, rms, n, _ = _lm_fit(x0, lo, hi, iters, loss, terms, self._hand, self._cameras, kv)
            nfev += int(n)
            if np.isfinite(rms) and (best is None or rms < best[0]):
                best = (float(rms), np.asarray(x), np.asarray(r0, dtype=np.float64))
        return best, nfev


__all__ = [
    "MODEL_FIT_CONFIDENCE",
    "MODEL_HIDDEN_CONFIDENCE",
    "ColdStep",
    "FitResult",
    "SilhouetteFitter",
]
