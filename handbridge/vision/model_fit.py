"""Model-based refinement: fit the capsule hand model to both hand silhouettes.

Where the contour-curvature tracker measures no fingertips (fingers touching, a fist, a
hand seen edge-on), the hand model can still be fitted to what both cameras see. The fit
optimises the wrist pose (hand_to_left, 6 DOF) and 15 free joint angles (per finger
abduction, flexion and the middle joint; the distal joint follows the model's coupling)
with ``scipy.optimize.least_squares`` (a few trust-region iterations, warm-started from
the previous frame's fit) so that, in each image,

- points along every projected bone axis and on the palm lie inside the hand mask, at
  least ``inside_margin`` of their projected radius from its edge (residual: the signed
  distance transform of the mask sampled bilinearly at the projected point, one-sided),
- every (sub-sampled) silhouette contour point lies on the projected surface of some
  primitive (residual: min over the projected capsules of the point-to-segment distance
  minus the capsule's projected radius, signed),

plus weak priors toward the initial (previous) pose and, where the tracker measured some
tips, 3D residuals to those tips. The Jacobian is forward differences, all 21
perturbations in one batched evaluation. A warm fit still above ``search_rms_px`` tries a
grid of angles finger by finger (one batched evaluation; fixes e.g. a thumb caught on the
wrong side); above ``restart_rms_px`` a cold fit from four generic postures, each also with
the palm turned half about its long axis, follows (costly: several hundred ms). Fits above
``max_rms_px`` are rejected (nothing output). The capsule geometry follows the hand model (the same
keypoints, ``finger_radii``, ``palm_half_thickness``); segment radii use the renderer's
documented ratios as plain numbers (the vision stage never imports the renderer).

Fitted tips are estimates, not measurements: the tracker reports them with
`MODEL_FIT_CONFIDENCE` (measured tips have 1.0, Kalman-held ones 0.3) and a timing key
``"model_fit"``. Units: metres, radians, pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import HandModel, HandPose
from handbridge.stereo import StereoRig

MODEL_FIT_CONFIDENCE: float = 0.5
"""tips_confidence of a tip (and palm_confidence of a palm) taken from the model fit."""

SEGMENT_RADIUS_SCALE = (1.25, 1.12, 1.0)
"""Proximal, middle, distal capsule radius as a multiple of the finger's tip radius."""

THUMB_METACARPAL_SCALE = 1.45
"""The thumb's CMC-MCP capsule (and the thenar capsule) radius / thumb tip radius."""

_TIPS = np.array([4, 8, 12, 16, 20])
_FREE = np.array([4 * f + j for f in range(5) for j in range(3)])  # (15,) free angles
_COUPLED = np.array([4 * f + 3 for f in range(5)])  # dip / thumb ip
_DRIVER = np.array([4 * f + 2 for f in range(5)])  # pip / thumb mcp


@dataclass(frozen=True)
class ModelFitConfig:
    """Settings of the silhouette fit.

    Attributes:
        max_nfev: least-squares function evaluations per fit (warm-started frames).
        first_nfev: evaluations per hypothesis when no previous fit exists.
        contour_samples: silhouette contour points per view used as residuals.
        axis_samples: points per finger capsule axis for the inside-the-mask term.
        inside_margin: an axis point should lie this fraction of its projected radius
            inside the mask edge.
        inside_weight, contour_weight: residual weights (both terms in px).
        angle_sigma: [rad] prior toward the initial (previous) joint angles.
        rotation_sigma: [rad], translation_sigma: [m] prior toward the initial wrist pose.
        tip_sigma: [m] of the residual to a measured 3D tip.
        max_rms_px: a fit whose rms silhouette residual exceeds this is rejected (good
            fits on clean silhouettes reach 0.1-0.2 px; wrong local minima 0.3-2 px).
        seed_rms_px: a rejected fit up to this rms still warm-starts the next frame
            (it is not output).
        restart_rms_px: a warm-started fit worse than this is retried from the generic
            postures (as without a previous fit) and the better fit kept.
        search_rms_px: a warm fit worse than this tries, finger by finger, a grid of
            flexion (and for the thumb abduction) values with the rest of the hand kept,
            one batched evaluation; the better variants are combined and refined.
        cold_wait: frames to wait after a rejected cold fit before trying cold again
            (a cold fit costs ``8 * first_nfev`` evaluations).
    """

    max_nfev: int = 6
    first_nfev: int = 8
    contour_samples: int = 64
    axis_samples: int = 3
    inside_margin: float = 0.5
    inside_weight: float = 1.0
    contour_weight: float = 1.0
    angle_sigma: float = 0.6
    rotation_sigma: float = 0.5
    translation_sigma: float = 0.05
    tip_sigma: float = 0.004
    max_rms_px: float = 0.5
    seed_rms_px: float = 2.0
    restart_rms_px: float = 0.6
    cold_wait: int = 5
    search_rms_px: float = 0.25

    def __post_init__(self) -> None:
        if self.max_nfev < 1 or self.first_nfev < 1:
            raise ConfigError(
                f"max_nfev and first_nfev must be >= 1, got {self.max_nfev}, {self.first_nfev}"
            )
        if self.contour_samples < 8 or self.axis_samples < 2:
            raise ConfigError(
                f"contour_samples >= 8 and axis_samples >= 2 needed, got "
                f"{self.contour_samples}, {self.axis_samples}"
            )
        for name in ("angle_sigma", "rotation_sigma", "translation_sigma", "tip_sigma"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_rms_px <= 0.0 or self.seed_rms_px <= 0.0 or self.inside_margin < 0.0:
            raise ConfigError(
                f"max_rms_px > 0, seed_rms_px > 0 and inside_margin >= 0 needed, got "
                f"{self.max_rms_px}, {self.seed_rms_px}, {self.inside_margin}"
            )


class Silhouette(NamedTuple):
    """One view's hand silhouette prepared for the fit.

    Attributes:
        sdf: (h, w) [px] signed distance to the mask edge, positive inside, of the ROI.
        origin: (2,) [px] image position (u, v) of the ROI's top-left pixel.
        contour: (C, 2) [px] sub-sampled silhouette contour in image pixels.
    """

    sdf: np.ndarray
    origin: np.ndarray
    contour: np.ndarray


class FitResult(NamedTuple):
    """A fitted hand.

    Attributes:
        pose: the fitted `HandPose` (wrist_pose = hand_to_left camera).
        keypoints: (21, 3) [m] fitted keypoints in the left camera frame.
        tips: (5, 3) [m] fitted fingertips (FINGERS order), left camera frame.
        rms_px: rms of the silhouette residuals [px].
        accepted: rms_px within the configured bound and the fit is finite.
        nfev: function evaluations spent (all hypotheses).
    """

    pose: HandPose
    keypoints: np.ndarray
    tips: np.ndarray
    rms_px: float
    accepted: bool
    nfev: int


def prepare_silhouette(
    mask: ArrayLike, origin: ArrayLike, contour: ArrayLike, samples: int = 64
) -> Silhouette:
    """A view's signed distance transform and contour samples.

    Args:
        mask: (h, w) bool hand mask of an image region.
        origin: (u, v) [px] of the region's top-left pixel in the image.
        contour: (N, 2) [px] the hand contour in image pixels (closed, ordered).
        samples: contour points kept (evenly spaced by index).
    """
    m = np.asarray(mask)
    c = np.asarray(contour, dtype=np.float64)
    if m.ndim != 2 or m.size == 0 or not m.any():
        raise VisionError(f"silhouette mask must be a non-empty 2D mask, got shape {m.shape}")
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 8:
        raise VisionError(f"silhouette contour must be (N >= 8, 2), got {c.shape}")
    m8 = (m > 0).astype(np.uint8)
    m8 = np.pad(m8, 1)  # the region's border counts as outside
    inside = cv2.distanceTransform(m8, cv2.DIST_L2, 5)
    outside = cv2.distanceTransform(1 - m8, cv2.DIST_L2, 5)
    sdf = (inside - outside)[1:-1, 1:-1].astype(np.float64)
    idx = np.linspace(0, len(c), min(samples, len(c)), endpoint=False).astype(int)
    return Silhouette(sdf, np.asarray(origin, dtype=np.float64).reshape(2), c[idx])


def sample_sdf(sil: Silhouette, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of the signed distance [px] at image points ``uv`` (..., 2).

    Outside the region the value continues as (edge value - distance to the region).
    NaN points give a large negative value.
    """
    h, w = sil.sdf.shape
    p = uv - sil.origin
    x = np.nan_to_num(p[..., 0], nan=-1e4)
    y = np.nan_to_num(p[..., 1], nan=-1e4)
    xc = np.clip(x, 0.0, w - 1.001)
    yc = np.clip(y, 0.0, h - 1.001)
    x0 = xc.astype(np.intp)
    y0 = yc.astype(np.intp)
    fx = xc - x0
    fy = yc - y0
    s = sil.sdf
    v = (
        s[y0, x0] * (1 - fx) * (1 - fy)
        + s[y0, x0 + 1] * fx * (1 - fy)
        + s[y0 + 1, x0] * (1 - fx) * fy
        + s[y0 + 1, x0 + 1] * fx * fy
    )
    return np.asarray(v - np.hypot(x - xc, y - yc))


def _rodrigues(rv: np.ndarray) -> np.ndarray:
    """(B, 3) rotation vectors -> (B, 3, 3)."""
    th = np.linalg.norm(rv, axis=1)
    k = rv / np.maximum(th, 1e-12)[:, None]
    kx = np.zeros((len(rv), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s = np.sin(th)[:, None, None]
    c = (1 - np.cos(th))[:, None, None]
    return np.asarray(np.eye(3) + s * kx + c * (kx @ kx))


class _Geometry:
    """Capsule primitives of the hand model, computed from batched keypoints."""

    def __init__(self, model: HandModel, axis_samples: int) -> None:
        r = np.asarray(model.finger_radii, dtype=np.float64)
        t = float(model.palm_half_thickness)
        segs: list[tuple[int, int]] = []
        radii: list[float] = []
        for f in range(5):
            chain = (1 + 4 * f, 2 + 4 * f, 3 + 4 * f, 4 + 4 * f)
            scale = (
                (THUMB_METACARPAL_SCALE, SEGMENT_RADIUS_SCALE[1], 1.0)
                if f == 0
                else SEGMENT_RADIUS_SCALE
            )
            for j in range(3):
                segs.append((chain[j], chain[j + 1]))
                radii.append(float(r[f] * scale[j]))
        self.finger_segs = np.array(segs)  # (15, 2) keypoint indices
        self.finger_r = np.array(radii)  # (15,)
        self.tip_r = r  # distal capsules end at tip - r * direction
        # palm outline: 4 MCPs, wrist toward index, wrist toward little (indices into the
        # outline array), rim + fan from the palm centre, radius t; thenar: thick
        rim = [(0, 1), (1, 2), (2, 3), (3, 5), (5, 4), (4, 0)]
        self.palm_segs = np.array(rim + [(6, k) for k in range(6)])  # 6 = centre
        self.palm_r = np.full(len(self.palm_segs), t)
        self.thenar_r = float(r[0] * THUMB_METACARPAL_SCALE)
        self.u = np.linspace(0.0, 1.0, axis_samples)

    def primitives(self, kp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Segments (B, S, 2, 3) [m], radii (S,) [m], inside samples (B, P, 3) [m] and
        their radii (P,) [m]."""
        b = len(kp)
        a = kp[:, self.finger_segs[:, 0]]
        e = kp[:, self.finger_segs[:, 1]].copy()
        # distal capsules: far sphere centre at tip - r * direction
        dist = np.arange(2, 15, 3)
        d = e[:, dist] - a[:, dist]
        d /= np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-9)
        e[:, dist] -= d * self.tip_r[None, :, None]
        across = kp[:, 5] - kp[:, 17]
        width = np.linalg.norm(across, axis=1, keepdims=True)
        across = across / np.maximum(width, 1e-9)
        outline = np.concatenate(
            [
                kp[:, [5, 9, 13, 17]],
                (kp[:, 0] + 0.42 * width * across)[:, None],
                (kp[:, 0] - 0.38 * width * across)[:, None],
            ],
            axis=1,
        )
        outline = np.concatenate([outline, outline.mean(axis=1, keepdims=True)], axis=1)
        pa = outline[:, self.palm_segs[:, 0]]
        pb = outline[:, self.palm_segs[:, 1]]
        ta = outline[:, 4:5]
        tb = kp[:, 1:2]
        seg_a = np.concatenate([a, pa, ta], axis=1)
        seg_b = np.concatenate([e, pb, tb], axis=1)
        radii = np.concatenate([self.finger_r, self.palm_r, [self.thenar_r]])
        segs = np.stack([seg_a, seg_b], axis=2)  # (B, S, 2, 3)
        # inside samples: along the finger axes, the palm outline and centre
        u = self.u[None, None, :, None]
        pts_f = (a[:, :, None] * (1 - u) + e[:, :, None] * u).reshape(b, -1, 3)
        r_f = np.repeat(self.finger_r, len(self.u))
        mids = 0.5 * (outline[:, :6] + outline[:, 6:7])
        pts = np.concatenate([pts_f, outline, mids], axis=1)
        r_p = np.concatenate([r_f, np.full(13, self.palm_r[0])])
        return segs, radii, pts, r_p


class SilhouetteFitter:
    """Fit the capsule hand model to two silhouettes (see the module docstring).

    Args:
        rig: the stereo rig of the images.
        model: the hand model (side, size, radii).
        config: fit settings.
    """

    def __init__(
        self, rig: StereoRig, model: HandModel, config: ModelFitConfig | None = None
    ) -> None:
        self.rig = rig
        self.model = model
        self.config = config or ModelFitConfig()
        self.geometry = _Geometry(model, self.config.axis_samples)
        lim = np.asarray(model.limits, dtype=np.float64)
        self._lo = lim[_FREE, 0]
        self._hi = lim[_FREE, 1]
        self._k = np.asarray(model.couplings, dtype=np.float64)
        self._f = (float(rig.left.fx), float(rig.right.fx))

    # ------------------------------------------------------------------ parameters
    def angles_from_free(self, qf: np.ndarray) -> np.ndarray:
        """(B, 15) free angles -> (B, 20) joint angles (coupled distal joints)."""
        q = np.zeros((len(qf), 20))
        q[:, _FREE] = qf
        q[:, _COUPLED] = q[:, _DRIVER] * self._k
        return q

    def hypotheses(self) -> np.ndarray:
        """(4, 20) generic starting postures: open, slightly, half and fully flexed."""
        flex = np.array([4 * f + j for f in range(1, 5) for j in (1, 2)])
        sel = np.isin(_FREE, flex)
        out = []
        for s in (0.0, 0.25, 0.5, 0.8):
            qf = np.clip(np.zeros(15), self._lo, self._hi)
            qf[sel] = np.clip(s * self._hi[sel], self._lo[sel], self._hi[sel])
            out.append(self.angles_from_free(qf[None])[0])
        return np.array(out)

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
        """(B, M) residuals of (B, 21) parameter vectors (rotvec, t, free angles)."""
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
            # contour points to the projected capsules
            # (float32 about the contour's centre: ample for px, half the memory traffic)
            o = sil.contour.mean(axis=0)
            ends = np.nan_to_num((uv[b * n_p :] - o).reshape(b, s, 2, 2), nan=1e4)
            ends = ends.astype(np.float32)
            cont = (sil.contour - o).astype(np.float32)
            re = (f * radii[None, :, None] / zz[b * n_p :].reshape(b, s, 2)).astype(np.float32)
            ax, ay = ends[:, None, :, 0, 0], ends[:, None, :, 0, 1]  # (B, 1, S)
            bx = ends[:, None, :, 1, 0] - ax
            by = ends[:, None, :, 1, 1] - ay
            cx = cont[None, :, 0, None] - ax  # (B, C, S)
            cy = cont[None, :, 1, None] - ay
            den = np.maximum(bx * bx + by * by, np.float32(1e-9))
            tt = np.clip((cx * bx + cy * by) / den, 0.0, 1.0)
            d = np.sqrt(np.square(cx - tt * bx) + np.square(cy - tt * by))
            rr = re[:, None, :, 0] + (re[:, None, :, 1] - re[:, None, :, 0]) * tt
            dc = np.nan_to_num(np.min(d - rr, axis=2).astype(np.float64), nan=1e3)
            out.append(cfg.contour_weight * dc)
        pr = (x - prior) / np.concatenate(
            [
                np.full(3, cfg.rotation_sigma),
                np.full(3, cfg.translation_sigma),
                np.full(15, cfg.angle_sigma),
            ]
        )
        out.append(pr)
        if tips_seen.any():
            dt = (kp[:, _TIPS[tips_seen]] - tips[tips_seen]) / cfg.tip_sigma
            out.append(dt.reshape(b, -1))
        return np.concatenate(out, axis=1)

    def _silhouette_rms(self, r: np.ndarray, n_sil: int) -> float:
        return float(np.sqrt(np.mean(np.square(r[:n_sil]))))

    # ------------------------------------------------------------------------ fit
    def fit(
        self,
        views: tuple[Silhouette, Silhouette],
        init: HandPose,
        warm: bool = True,
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
    ) -> FitResult:
        """Fit the model to the two silhouettes.

        Args:
            views: left and right `Silhouette`.
            init: starting pose (wrist_pose = hand_to_left [m]); also the prior's centre.
            warm: True when ``init`` is the previous frame's fit (one start,
                ``max_nfev``; retried cold when worse than ``restart_rms_px``). Cold:
                the generic `hypotheses` postures, each also with the palm turned half
                about its long axis, ``first_nfev`` each; the best fit is kept.
            tips: (5, 3) [m] measured tips (left camera frame), optional anchors.
            tips_seen: (5,) bool which of ``tips`` are measured.
        """
        cfg = self.config
        if init.side != self.model.side:
            raise VisionError(f"init pose is a {init.side!r} hand, the model {self.model.side!r}")
        tp = np.zeros((5, 3)) if tips is None else np.asarray(tips, dtype=np.float64)
        ts = np.zeros(5, bool) if tips_seen is None else np.asarray(tips_seen, bool).copy()
        ts &= np.isfinite(tp).all(axis=1)
        w0 = np.asarray(init.wrist_pose, dtype=np.float64)
        q_init = np.asarray(init.angles, dtype=np.float64)
        best: tuple[float, np.ndarray, np.ndarray] | None = None
        nfev = 0
        if warm:
            best, nfev = self._run([(w0[:3, :3], q_init)], w0, q_init, views, tp, ts, cfg.max_nfev)
        if best is None or best[0] > cfg.restart_rms_px:
            flip = np.diag([-1.0, -1.0, 1.0])  # half turn about the hand's long axis
            starts = [(r0, q) for r0 in (w0[:3, :3], w0[:3, :3] @ flip) for q in self.hypotheses()]
            cold, n = self._run(starts, w0, q_init, views, tp, ts, cfg.first_nfev)
            nfev += n
            if cold is not None and cold[0] > cfg.search_rms_px:  # refine the winner longer
                _, xc, rc = cold
                wc, qc = self._pose(xc[None], rc)
                more, n = self._run(
                    [(wc[0, :3, :3], qc[0])], wc[0], q_init, views, tp, ts, 3 * cfg.first_nfev
                )
                nfev += n
                if more is not None and more[0] < cold[0]:
                    cold = more
            if cold is not None and (best is None or cold[0] < best[0]):
                best = cold
        if best is not None and best[0] > cfg.search_rms_px:
            found, n = self._finger_search(best, w0, q_init, views, tp, ts)
            nfev += n
            if found is not None and found[0] < best[0]:
                best = found
        if best is None:  # pragma: no cover - there is always a start
            raise VisionError("model fit had no starting pose")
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
        ok = bool(np.isfinite(kp).all() and cost <= cfg.max_rms_px)
        return FitResult(pose, kp, kp[_TIPS].copy(), cost, ok, nfev)

    def _variants(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per finger: the free-angle columns and a grid of values for them."""
        out = []
        for f in range(5):
            cols = np.array([1, 2]) if f else np.array([0, 1, 2])
            lo, hi = self._lo[3 * f + cols], self._hi[3 * f + cols]
            axes = [
                np.linspace(a + 0.1 * (b - a), b - 0.1 * (b - a), 3 if f else 5)
                for a, b in zip(lo, hi, strict=True)
            ]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(cols))
            out.append((6 + 3 * f + cols, grid))
        return out

    def _finger_search(
        self,
        best: tuple[float, np.ndarray, np.ndarray],
        w0: np.ndarray,
        q_init: np.ndarray,
        views: tuple[Silhouette, Silhouette],
        tp: np.ndarray,
        ts: np.ndarray,
    ) -> tuple[tuple[float, np.ndarray, np.ndarray] | None, int]:
        """Grid values finger by finger around a fit, the winners combined and refined."""
        _, x, r0 = best
        variants = self._variants()
        xs = [x[None]]
        for cols, grid in variants:
            v = np.repeat(x[None], len(grid), axis=0)
            v[:, cols] = grid
            xs.append(v)
        xb = np.concatenate(xs)
        prior = x.copy()
        rr = self.residuals(xb, r0, views, prior, tp, ts)
        n_sil = rr.shape[1] - 21 - 3 * int(ts.sum())
        cost = np.sum(np.square(rr[:, :n_sil]), axis=1)
        x_new = x.copy()
        k = 1
        changed = False
        for cols, grid in variants:
            j = int(np.argmin(cost[k : k + len(grid)]))
            if cost[k + j] < cost[0]:
                x_new[cols] = grid[j]
                changed = True
            k += len(grid)
        if not changed:
            return None, 1
        q = self.angles_from_free(x_new[None, 6:])[0]
        w = np.eye(4)
        w[:3, :3] = r0 @ _rodrigues(x_new[None, :3])[0]
        w[:3, 3] = x_new[3:6]
        found, n = self._run([(w[:3, :3], q)], w, q, views, tp, ts, self.config.max_nfev)
        return found, n + 1

    def _run(
        self,
        starts: list[tuple[np.ndarray, np.ndarray]],
        w0: np.ndarray,
        q_init: np.ndarray,
        views: tuple[Silhouette, Silhouette],
        tp: np.ndarray,
        ts: np.ndarray,
        max_nfev: int,
    ) -> tuple[tuple[float, np.ndarray, np.ndarray] | None, int]:
        """Least squares from each start; the best (rms_px, x, r0) and the evaluations."""
        eps = 1e-6
        lo = np.concatenate([np.full(6, -np.inf), self._lo])
        hi = np.concatenate([np.full(6, np.inf), self._hi])
        h = np.concatenate([np.full(3, 1e-3), np.full(3, 5e-4), np.full(15, 2e-3)])
        scale = np.concatenate([np.full(3, 0.1), np.full(3, 0.01), np.full(15, 0.2)])
        best: tuple[float, np.ndarray, np.ndarray] | None = None
        nfev = 0
        n_prior = 21 + 3 * int(ts.sum())
        for r0, q0 in starts:
            x0 = np.concatenate(
                [np.zeros(3), w0[:3, 3], np.clip(q0[_FREE], self._lo + eps, self._hi - eps)]
            )
            prior = x0.copy()
            prior[6:] = np.clip(q_init[_FREE], self._lo, self._hi)

            def fun(x: np.ndarray, r0: np.ndarray = r0, prior: np.ndarray = prior) -> np.ndarray:
                return self.residuals(x[None], r0, views, prior, tp, ts)[0]

            def jac(x: np.ndarray, r0: np.ndarray = r0, prior: np.ndarray = prior) -> np.ndarray:
                # forward differences, all 21 perturbations in one batched evaluation
                xs = np.repeat(x[None], 22, axis=0)
                step = np.where(x + h > hi, -h, h)
                xs[np.arange(1, 22), np.arange(21)] += step
                rr = self.residuals(xs, r0, views, prior, tp, ts)
                return np.asarray(((rr[1:] - rr[0]) / step[:, None]).T)

            sol = least_squares(
                fun, x0, jac=jac, bounds=(lo, hi), method="trf", max_nfev=max_nfev, x_scale=scale
            )
            nfev += int(sol.nfev)
            r = sol.fun
            cost = self._silhouette_rms(r, len(r) - n_prior)
            if best is None or cost < best[0]:
                best = (cost, sol.x, r0)
        return best, nfev


__all__ = [
    "MODEL_FIT_CONFIDENCE",
    "FitResult",
    "ModelFitConfig",
    "Silhouette",
    "SilhouetteFitter",
    "prepare_silhouette",
    "sample_sdf",
]
