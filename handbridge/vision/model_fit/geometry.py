"""The capsule hand model: its primitives, parameters and projection into the cameras.

The fit's model is the hand model's 21 keypoints dressed as capsules: three per finger
(radii from ``finger_radii`` by `SEGMENT_RADIUS_SCALE`, the thumb's metacarpal by
`THUMB_METACARPAL_SCALE`; a distal capsule ends one tip radius short of the tip), a palm
of rim and fan capsules of ``palm_half_thickness`` and a thenar capsule. The numpy
`_Geometry` builds them for batches of keypoints (the reference and the cold-start
centres); the compiled kernels build the same points from the fit's parameters
(`_hand_points`) and project them (`_project_points`). `_nearest_capsules` measures
points against capsules, in the image or in space.

Parameters of a fit, ``x`` (21,): a rotation vector relative to a base rotation ``r0``
(3) [rad], the wrist position (3) [m] and the 15 free joint angles [rad] (`_FREE`; each
distal joint follows its driver by the model's coupling). Units: metres, radians, pixels.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from handbridge.hand import TIP_INDICES, HandModel
from handbridge.jit import njit
from handbridge.stereo import StereoRig
from handbridge.stereo.camera import distort_point

SEGMENT_RADIUS_SCALE = (1.25, 1.12, 1.0)
"""Proximal, middle, distal capsule radius as a multiple of the finger's tip radius."""

THUMB_METACARPAL_SCALE = 1.45
"""The thumb's CMC-MCP capsule (and the thenar capsule) radius / thumb tip radius."""

_TIPS = np.array(TIP_INDICES)
_FREE = np.array([4 * f + j for f in range(5) for j in range(3)])  # (15,) free angles
_COUPLED = np.array([4 * f + 3 for f in range(5)])  # dip / thumb ip
_DRIVER = np.array([4 * f + 2 for f in range(5)])  # pip / thumb mcp


class CapsuleModel(NamedTuple):
    """The hand model's constants as the compiled kernels take them (`capsule_model`).

    Attributes:
        links: (5, 3) [m] phalanx lengths per finger.
        rots: (5, 3, 3) finger base rotations (right hand).
        bases: (5, 3) [m] finger bases of the right hand (hand frame).
        coup: (5,) distal couplings (distal angle / middle angle).
        mirror: -1.0 for a left hand, else 1.0.
        tip_r: (5,) [m] tip radii.
        u: (A,) axis sample positions in [0, 1].
        seg_r: (28,) [m] capsule radii (15 finger, 12 palm, thenar).
        in_r: (15 A + 13,) [m] radii of the inside samples.
        wrist: (2,) the palm outline's wrist points, toward the index and toward the
            little finger, as fractions of the index-little MCP distance
            (`FitShape.wrist_width`).
        fingers: (N,) per model point the finger (0..4) whose angles move it, -1 for
            the palm's (`_point_fingers`; built once, the kernels index by it).
        finger_rows: (5, 3 A + 7) per finger the model points it moves (`_finger_rows`).
    """

    links: np.ndarray
    rots: np.ndarray
    bases: np.ndarray
    coup: np.ndarray
    mirror: float
    tip_r: np.ndarray
    u: np.ndarray
    seg_r: np.ndarray
    in_r: np.ndarray
    wrist: np.ndarray
    fingers: np.ndarray
    finger_rows: np.ndarray


WRIST_SPLIT = (0.42, 0.38)
"""The palm outline's wrist points toward the index and toward the little finger, as
fractions of the index-little MCP distance, at the default `FitShape.wrist_width` (0.8)."""


class FitShape(NamedTuple):
    """How the fitted hand's outline departs from the hand model's (the user's own hand:
    `handbridge.vision.hand_shape` measures it). 1.0 and 0.8 are the model as it is.

    Attributes:
        radius_scale: factor on every finger capsule's radius (and the thenar's).
        palm_scale: factor on the palm's rim and fan capsule radius
            (``palm_half_thickness``: the palm's margin beyond its outline points and
            its half thickness).
        wrist_width: the palm's width at the wrist (its two outline points there) as a
            fraction of the index-little MCP distance, split toward the index and the
            little finger as `WRIST_SPLIT`.
    """

    radius_scale: float = 1.0
    palm_scale: float = 1.0
    wrist_width: float = 0.8

    def wrist(self) -> np.ndarray:
        """(2,) the wrist points' fractions toward the index and the little finger."""
        split = np.asarray(WRIST_SPLIT, dtype=np.float64)
        return split * (self.wrist_width / float(split.sum()))


class Cameras(NamedTuple):
    """The rig as the compiled kernels take it (`cameras`).

    Attributes:
        cams: (2, 4) [px] (fx, fy, cx, cy) of the left and right camera.
        dists: (2, 12) OpenCV distortion coefficients (zero padded).
        rot_r: (3, 3) left-to-right rotation.
        tr_r: (3,) [m] left-to-right translation.
    """

    cams: np.ndarray
    dists: np.ndarray
    rot_r: np.ndarray
    tr_r: np.ndarray


class Capsules(NamedTuple):
    """Capsules in space (`_nearest_capsules` with constant radii).

    Attributes:
        a, b: (S, 3) [m] start and end points.
        radii: (S,) [m].
    """

    a: np.ndarray
    b: np.ndarray
    radii: np.ndarray


class ProjectedCapsules(NamedTuple):
    """Capsules projected into one view (`_nearest_capsules`).

    Attributes:
        a, b: (S, 2) [px] end pixels.
        ra, rb: (S,) [px] radii at the two ends.
    """

    a: np.ndarray
    b: np.ndarray
    ra: np.ndarray
    rb: np.ndarray


def _rotvecs(r: np.ndarray) -> np.ndarray:
    """(B, 3, 3) rotations -> (B, 3) rotation vectors [rad] (angles up to pi).

    Not `handbridge.transforms.rotvec_from_matrix`: that one serves angles below pi; this
    one recovers the axis near pi (OpenCV's Rodrigues), which the fit's starts need."""
    tr = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(tr)
    w = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    s = np.sin(th)
    out = w * np.where(s > 1e-6, th / np.maximum(2.0 * s, 1e-12), 0.5)[:, None]
    near_pi = th > np.pi - 1e-3
    for i in np.flatnonzero(near_pi):  # the axis from the symmetric part
        rv, _ = cv2.Rodrigues(np.ascontiguousarray(r[i]))
        out[i] = rv.reshape(3)
    return out


def _rodrigues(rv: np.ndarray) -> np.ndarray:
    """(B, 3) rotation vectors -> (B, 3, 3).

    The same map as `handbridge.transforms.matrix_from_rotvec`, rounded differently (the
    unit axis first); kept so that the fit's results stay bit for bit what they were."""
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

    def __init__(self, model: HandModel, axis_samples: int, shape: FitShape | None = None) -> None:
        shape = shape or FitShape()
        r = np.asarray(model.finger_radii, dtype=np.float64) * shape.radius_scale
        t = float(model.palm_half_thickness) * shape.palm_scale
        self.wrist = shape.wrist()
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
                (kp[:, 0] + self.wrist[0] * width * across)[:, None],
                (kp[:, 0] - self.wrist[1] * width * across)[:, None],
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


def capsule_model(model: HandModel, geometry: _Geometry) -> CapsuleModel:
    """The kernels' `CapsuleModel` of ``model`` with ``geometry``'s radii and axis
    samples."""
    g = geometry
    n_u = len(g.u)
    return CapsuleModel(
        np.ascontiguousarray(model.link_lengths, dtype=np.float64),
        np.ascontiguousarray(model._rotations, dtype=np.float64),
        np.ascontiguousarray(model.right_base_positions, dtype=np.float64),
        np.asarray(model.couplings, dtype=np.float64).copy(),
        -1.0 if model.side == "left" else 1.0,
        g.tip_r.copy(),
        g.u.copy(),
        np.concatenate([g.finger_r, g.palm_r, [g.thenar_r]]),
        np.concatenate([np.repeat(g.finger_r, len(g.u)), np.full(13, g.palm_r[0])]),
        g.wrist.copy(),
        _point_fingers(n_u),
        np.stack([_finger_rows(n_u, f) for f in range(5)]),
    )


def cameras(rig: StereoRig) -> Cameras:
    """The kernels' `Cameras` of ``rig``."""
    cams = []
    dists = np.zeros((2, 12))
    for i, cam in enumerate((rig.left, rig.right)):
        cams.append((cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]))
        dists[i, : cam.dist.size] = cam.dist
    return Cameras(
        np.array(cams, dtype=np.float64),
        dists,
        np.ascontiguousarray(rig.R, dtype=np.float64),
        np.ascontiguousarray(rig.T, dtype=np.float64).reshape(3),
    )


# ---------------------------------------------------------------------------- kernels
# Layout of the model points (`_hand_points`): the 2 ends of every capsule (S capsules:
# 15 finger, 12 palm, 1 thenar), then the inside samples (15 * axis_samples along the
# finger axes, the 7 palm outline points, the 6 rim-to-centre midpoints), then the five
# fingertips. The model's constants travel as a `CapsuleModel`, the cameras' as
# `Cameras` (both built once per fitter, `capsule_model` and `cameras`).
_N_SEG = 28
_PALM_RIM = np.array([[0, 1], [1, 2], [2, 3], [3, 5], [5, 4], [4, 0]])


@njit
def _rotation(x: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """(3, 3) ``r0 @ exp([x[:3]]_x)`` (rotation vector ``x[:3]`` relative to ``r0``).

    `handbridge.transforms.matrix_from_rotvec` is the same map in numpy; this compiled
    kernel keeps its own, written out, because the fit's compiled residuals call it."""
    th = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    e = np.eye(3)
    if th >= 1e-12:
        kx, ky, kz = x[0] / th, x[1] / th, x[2] / th
        s, c = np.sin(th), 1.0 - np.cos(th)
        e[0, 0] = 1.0 - c * (ky * ky + kz * kz)
        e[0, 1] = -s * kz + c * kx * ky
        e[0, 2] = s * ky + c * kx * kz
        e[1, 0] = s * kz + c * kx * ky
        e[1, 1] = 1.0 - c * (kx * kx + kz * kz)
        e[1, 2] = -s * kx + c * ky * kz
        e[2, 0] = -s * ky + c * kx * kz
        e[2, 1] = s * kx + c * ky * kz
        e[2, 2] = 1.0 - c * (kx * kx + ky * ky)
    return r0 @ e


@njit
def _hand_points(x: np.ndarray, model: CapsuleModel, finger: int, out: np.ndarray) -> None:
    """Model points (see the layout above) [m] in the hand frame.

    Args:
        x: (21,) parameters; only the 15 free angles ``x[6:]`` [rad] are used.
        model: the hand's `CapsuleModel` (finger chains, radii, axis samples).
        finger: -1 writes every point; 0..4 only the points that move with that finger.
        out: (2 * 28 + 15 * A + 13 + 5, 3) written in place.
    """
    links, rots, bases, coup, mirror, tip_r, u, _, _, wrist, _, _ = model
    kp = np.zeros((21, 3))  # only the finger's keypoints when ``finger`` >= 0
    for f in range(5):
        if finger >= 0 and f != finger:
            continue
        abd = x[6 + 3 * f]
        phi = 0.0
        pz = 0.0
        px = 0.0
        kp[1 + 4 * f, :] = bases[f]
        sa, ca = np.sin(abd), np.cos(abd)
        for j in range(3):
            phi += x[7 + 3 * f + j] if j < 2 else x[8 + 3 * f] * coup[f]
            pz += links[f, j] * np.cos(phi)
            px += links[f, j] * np.sin(phi)
            p1, p2 = pz * sa, pz * ca
            for d in range(3):
                kp[2 + 4 * f + j, d] = (
                    rots[f, d, 0] * px + rots[f, d, 1] * p1 + rots[f, d, 2] * p2 + bases[f, d]
                )
    for k in range(21):
        kp[k, 0] *= mirror
    n_u = len(u)
    ins = 2 * _N_SEG
    for f in range(5):
        if finger >= 0 and f != finger:
            continue
        for j in range(3):
            s = 3 * f + j
            for d in range(3):
                out[2 * s, d] = kp[1 + 4 * f + j, d]
                out[2 * s + 1, d] = kp[2 + 4 * f + j, d]
            if j == 2:  # distal: far sphere centre at tip - r * direction
                n = 0.0
                for d in range(3):
                    n += (out[2 * s + 1, d] - out[2 * s, d]) ** 2
                n = max(np.sqrt(n), 1e-9)
                for d in range(3):
                    out[2 * s + 1, d] -= (kp[4 + 4 * f, d] - kp[3 + 4 * f, d]) / n * tip_r[f]
            for i in range(n_u):
                for d in range(3):
                    out[ins + s * n_u + i, d] = (
                        out[2 * s, d] * (1.0 - u[i]) + out[2 * s + 1, d] * u[i]
                    )
        for d in range(3):
            out[ins + 15 * n_u + 13 + f, d] = kp[4 + 4 * f, d]
    if finger >= 0:
        return
    # palm outline: 4 MCPs, wrist toward index, wrist toward little, centre
    ol = np.empty((7, 3))
    for d in range(3):
        ol[0, d] = kp[5, d]
        ol[1, d] = kp[9, d]
        ol[2, d] = kp[13, d]
        ol[3, d] = kp[17, d]
        ac = kp[5, d] - kp[17, d]
        ol[4, d] = kp[0, d] + wrist[0] * ac
        ol[5, d] = kp[0, d] - wrist[1] * ac
        ol[6, d] = (ol[0, d] + ol[1, d] + ol[2, d] + ol[3, d] + ol[4, d] + ol[5, d]) / 6.0
    for k in range(6):
        s = 15 + k
        for d in range(3):
            out[2 * s, d] = ol[_PALM_RIM[k, 0], d]
            out[2 * s + 1, d] = ol[_PALM_RIM[k, 1], d]
            out[2 * (21 + k), d] = ol[6, d]
            out[2 * (21 + k) + 1, d] = ol[k, d]
    for d in range(3):
        out[2 * 27, d] = ol[4, d]
        out[2 * 27 + 1, d] = kp[1, d]
    base = ins + 15 * n_u
    for k in range(7):
        for d in range(3):
            out[base + k, d] = ol[k, d]
    for k in range(6):
        for d in range(3):
            out[base + 7 + k, d] = 0.5 * (ol[k, d] + ol[6, d])


@njit
def _pixel(
    x: float, y: float, cam: np.ndarray, dist: np.ndarray, lens: bool
) -> tuple[float, float]:
    """Pixel [px] of the normalised point (x, y) = (X/Z, Y/Z): OpenCV's 12-coefficient
    distortion when ``lens``, then ``cam`` = (fx, fy, cx, cy)."""
    if lens:
        x, y = distort_point(x, y, dist)
    return cam[0] * x + cam[2], cam[1] * y + cam[3]


@njit
def _project_points(
    p: np.ndarray, cam: np.ndarray, dist: np.ndarray, rot: np.ndarray, tr: np.ndarray,
    uv: np.ndarray, z: np.ndarray, jp: np.ndarray,
) -> None:  # fmt: skip
    """Pixels ``uv`` (N, 2), depths ``z`` (N,) [m] and projection Jacobians ``jp``
    (N, 2, 3) [px/m] (with respect to the left-frame point; skipped when ``jp`` has no
    rows) of left-frame points ``p`` (N, 3) in one camera: ``X = rot p + tr``, OpenCV's
    12-coefficient distortion (skipped when all zero), ``cam`` = (fx, fy, cx, cy).
    Points behind the camera get NaN pixels."""
    lens = False
    for k in range(12):
        if dist[k] != 0.0:
            lens = True
    want = len(jp) > 0
    for i in range(len(p)):
        xx = rot[0, 0] * p[i, 0] + rot[0, 1] * p[i, 1] + rot[0, 2] * p[i, 2] + tr[0]
        yy = rot[1, 0] * p[i, 0] + rot[1, 1] * p[i, 1] + rot[1, 2] * p[i, 2] + tr[1]
        zz = rot[2, 0] * p[i, 0] + rot[2, 1] * p[i, 1] + rot[2, 2] * p[i, 2] + tr[2]
        z[i] = zz
        if zz <= 0.0:
            uv[i, 0] = np.nan
            uv[i, 1] = np.nan
            continue
        x = xx / zz
        y = yy / zz
        u0, v0 = _pixel(x, y, cam, dist, lens)
        uv[i, 0] = u0
        uv[i, 1] = v0
        if not want:
            continue
        # d(u, v)/d(x, y) (analytic without a lens model, else forward differences)
        if lens:
            h = 1e-7
            ux, vx = _pixel(x + h, y, cam, dist, lens)
            uy, vy = _pixel(x, y + h, cam, dist, lens)
            a00, a01 = (ux - u0) / h, (uy - u0) / h
            a10, a11 = (vx - v0) / h, (vy - v0) / h
        else:
            a00, a01, a10, a11 = cam[0], 0.0, 0.0, cam[1]
        # d(x, y)/dX_cam, then through rot
        iz = 1.0 / zz
        for d in range(3):
            dx = (rot[0, d] - x * rot[2, d]) * iz
            dy = (rot[1, d] - y * rot[2, d]) * iz
            jp[i, 0, d] = a00 * dx + a01 * dy
            jp[i, 1, d] = a10 * dx + a11 * dy


@njit
def _finger_rows(n_u: int, f: int) -> np.ndarray:
    """Indices of the model points that move with finger ``f`` (layout above)."""
    out = np.empty(6 + 3 * n_u + 1, np.int64)
    k = 0
    for j in range(3):
        s = 3 * f + j
        out[k] = 2 * s
        out[k + 1] = 2 * s + 1
        k += 2
        for i in range(n_u):
            out[k] = 2 * _N_SEG + s * n_u + i
            k += 1
    out[k] = 2 * _N_SEG + 15 * n_u + 13 + f
    return out


@njit
def _point_fingers(n_u: int) -> np.ndarray:
    """(N,) the finger (0..4) whose three angles move each model point (layout above),
    -1 for the points that only the wrist moves (the palm's and the thenar's)."""
    out = np.full(2 * _N_SEG + 15 * n_u + 13 + 5, -1, np.int64)
    for f in range(5):
        out[_finger_rows(n_u, f)] = f
    return out


@njit
def _nearest_capsules(
    p: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    ra: np.ndarray,
    rb: np.ndarray,
    centres: np.ndarray,
    reach: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """For points ``p`` (N, D) and capsules from ``a`` to ``b`` (S, D) whose radius goes
    from ``ra`` to ``rb`` (S,) along them (D = 2: projected, D = 3: in space): the index
    (N,) of the nearest capsule surface and the signed distance (N,) to it (negative
    inside), in the units of ``p``; NaN for a NaN point. With ``centres`` (K, D) (K > 0),
    only points within ``reach`` (K,) of one of them are searched (the others: index -1,
    distance NaN)."""
    n, s_n, dim = len(p), len(a), p.shape[1]
    near = np.full(n, -1, np.int64)
    dist = np.full(n, np.inf)
    for i in range(n):
        if len(centres):
            inside = False
            for c in range(len(centres)):
                q = 0.0
                for k in range(dim):
                    q += (p[i, k] - centres[c, k]) ** 2
                if q <= reach[c] * reach[c]:
                    inside = True
            if not inside:
                dist[i] = np.nan
                continue
        for s in range(s_n):
            bb = 0.0
            db = 0.0
            for k in range(dim):
                e = b[s, k] - a[s, k]
                bb += e * e
                db += (p[i, k] - a[s, k]) * e
            t = min(max(db / max(bb, 1e-12), 0.0), 1.0)
            q = 0.0
            for k in range(dim):
                e = p[i, k] - a[s, k] - t * (b[s, k] - a[s, k])
                q += e * e
            q = np.sqrt(q) - (ra[s] + (rb[s] - ra[s]) * t)
            if q < dist[i]:
                dist[i] = q
                near[i] = s
        if not np.isfinite(dist[i]):
            dist[i] = np.nan  # a NaN point
    return near, dist


_EVERYWHERE = {d: (np.zeros((0, d)), np.zeros(0)) for d in (2, 3)}
"""`_nearest_capsules` search centres and reaches that search every point (D = 2, 3)."""


def _points(points: ArrayLike, dim: int) -> np.ndarray:
    """(N, dim) float64 C-contiguous copy (or view) of ``points`` for the kernels."""
    return np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, dim))


def capsules_at(geometry: _Geometry, keypoints: ArrayLike) -> Capsules:
    """The hand's capsules at ``keypoints`` (21, 3) [m] (left camera frame)."""
    segs, radii, _, _ = geometry.primitives(
        np.asarray(keypoints, dtype=np.float64).reshape(1, 21, 3)
    )
    return Capsules(np.ascontiguousarray(segs[0, :, 0]), np.ascontiguousarray(segs[0, :, 1]), radii)


def project_points(points: ArrayLike, cameras: Cameras) -> tuple[np.ndarray, np.ndarray]:
    """Left and right pixels (N, 2) [px] of left-frame points (N, 3) [m], as
    ``rig.project`` (compiled; NaN behind a camera)."""
    p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    cams, dists, rr, tr = cameras
    out = []
    for v, (rot, t) in enumerate(((np.eye(3), np.zeros(3)), (rr, tr))):
        uv = np.empty((len(p), 2))
        _project_points(p, cams[v], dists[v], rot, t, uv, np.empty(len(p)), np.empty((0, 2, 3)))
        out.append(uv)
    return out[0], out[1]


def project_capsules(
    capsules: Capsules, cameras: Cameras
) -> tuple[ProjectedCapsules, ProjectedCapsules]:
    """``capsules`` projected into the left and right view."""
    a, b, radii = capsules
    ends = np.stack([a, b], axis=1).reshape(-1, 3)
    z = (ends[:, 2], ends @ cameras.rot_r[2] + float(cameras.tr_r[2]))
    out = []
    for v, uv in enumerate(project_points(ends, cameras)):
        uv = uv.reshape(-1, 2, 2)  # a NaN capsule is never the nearest
        f = float(cameras.cams[v, 0])
        re = f * radii[:, None] / np.maximum(z[v].reshape(-1, 2), 0.05)  # (S, 2)
        out.append(
            ProjectedCapsules(
                np.ascontiguousarray(uv[:, 0]),
                np.ascontiguousarray(uv[:, 1]),
                np.ascontiguousarray(re[:, 0]),
                np.ascontiguousarray(re[:, 1]),
            )
        )
    return out[0], out[1]


__all__ = [
    "SEGMENT_RADIUS_SCALE",
    "THUMB_METACARPAL_SCALE",
    "WRIST_SPLIT",
    "Cameras",
    "CapsuleModel",
    "Capsules",
    "FitShape",
    "ProjectedCapsules",
    "cameras",
    "capsule_model",
    "capsules_at",
    "project_capsules",
    "project_points",
]
