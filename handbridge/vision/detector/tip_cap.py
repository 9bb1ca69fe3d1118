"""A detected fingertip measured on its cap's outline in both views.

On a frame without an accepted fit, a tip the contour does not report takes the
detector's value. Triangulated, the detector's 2D tips (2-3 px off in each view,
independently) put it 4-5 mm off in depth at half a metre (a pixel of disparity is 5 mm
there). Yet where the tip forms the hand's outline in both views the outline measures
it better, as the contour's own tips do: the fingertip's silhouette is the outline of a
sphere's cap, and a circle fitted to that arc has the projection of the sphere's centre
as its centre, the same 3D point in both cameras (`fingertips`). The contour's tip
detector misses many such tips (a tip not sharp at every scale, a candidate not
associated with a finger when the fit is rejected); the detection says where to look.

`fit_cap`, per view: the apex is the outline point farthest along the detected finger
(its DIP to tip, in that view) within ``snap_px`` of the detected tip (moved to the
distal point, `tip_offset`); a circle is fitted to the outline arc around it, first over
the expected tip radius at that depth, then over ``half_arc`` of its own radius. It is
refused unless its radius is plausible for a fingertip at that depth and its centre lies
behind the apex. `cap_tips` triangulates the two views' centres (refused when they lie
off each other's epipolar lines) and places the tip one sphere radius beyond the centre
along the detected finger.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from handbridge.errors import ConfigError, check_at_least, check_positive
from handbridge.hand import TIP_INDICES
from handbridge.stereo import StereoRig
from handbridge.vision.detector.stereo import StereoDetection
from handbridge.vision.fingertips import fit_circles

_TIPS = np.array(TIP_INDICES)


@dataclass(frozen=True)
class TipCapConfig:
    """How a detected tip is measured on the outline."""

    snap_px: float = 6.0
    """[px] the apex is the most distal outline point (along the detected finger in that
    view) within this distance of the detected tip."""
    radius_guess: float = 0.008
    """[m] the expected fingertip radius: the first circle fit's half arc (at the tip's
    depth), and the scale of ``radius_range``."""
    half_arc: float = 1.25
    """The second circle fit's half arc, in multiples of the first fit's radius."""
    radius_range: tuple[float, float] = (0.4, 2.0)
    """A fitted radius outside (low, high) times ``radius_guess`` (at the tip's depth) is
    no fingertip: refused."""
    min_behind: float = 0.3
    """The circle's centre lies at least this many of its radii behind the apex along the
    finger (else the arc is no cap seen end on): refused."""
    max_epipolar_px: float = 2.0
    """[px] the two views' circle centres farther than this off each other's epipolar lines
    (symmetric distance) are not one sphere: refused."""

    def __post_init__(self) -> None:
        check_positive(
            self, ("snap_px", "radius_guess", "half_arc", "max_epipolar_px"), "TipCapConfig."
        )
        check_at_least(self.min_behind, 0, "TipCapConfig.min_behind")
        low, high = self.radius_range
        if not (0 < low < high and np.isfinite(high)):
            raise ConfigError(
                f"TipCapConfig.radius_range must be (low, high) with 0 < low < high, got "
                f"{self.radius_range!r}"
            )


class CapFit(NamedTuple):
    """A tip's cap in one view.

    Attributes:
        centre: (2,) [px] the fitted circle's centre.
        radius: [px] its radius.
        apex: (2,) [px] the outline point it was fitted around.
    """

    centre: np.ndarray
    radius: float
    apex: np.ndarray


def _circle(contour: np.ndarray, i: int, half: int) -> tuple[np.ndarray, float]:
    """The circle fitted to the closed ``contour``'s samples within ``half`` of ``i``."""
    idx = (i + np.arange(-half, half + 1)) % len(contour)
    centres, radii = fit_circles(contour[idx][None])
    return centres[0], float(radii[0])


def contour_spacing(contour: np.ndarray) -> float:
    """[px] the median distance between a contour's consecutive samples (0: none)."""
    if len(contour) < 2:
        return 0.0
    return float(np.median(np.linalg.norm(np.diff(contour, axis=0), axis=1)))


def fit_cap(
    contour: np.ndarray,
    tip: np.ndarray,
    axis: np.ndarray,
    depth: float,
    focal: float,
    config: TipCapConfig,
    step: float | None = None,
) -> CapFit | None:
    """The cap of a detected tip on one view's outline, or None where there is none.

    Args:
        contour: (N, 2) [px] the view's closed hand contour (uniform arc spacing).
        tip: (2,) [px] the detected tip in this view.
        axis: (2,) the detected finger's direction in this view (DIP to tip).
        depth: [m] the tip's depth in this camera.
        focal: [px] this camera's focal length.
        config: gates.
        step: [px] the contour's sample spacing (None: measured here).
    """
    c = np.asarray(contour, dtype=np.float64).reshape(-1, 2)
    n = float(np.linalg.norm(axis))
    if len(c) < 12 or not (np.isfinite(tip).all() and n > 1e-9 and depth > 0):
        return None
    ax = np.asarray(axis, dtype=np.float64) / n
    near = np.flatnonzero(np.linalg.norm(c - tip, axis=1) <= config.snap_px)
    if not len(near):
        return None
    i = int(near[np.argmax(c[near] @ ax)])
    if step is None:
        step = contour_spacing(c)
    if not step > 0:
        return None
    expect = config.radius_guess * focal / depth  # [px]
    low, high = (r * expect for r in config.radius_range)
    # the contour's half length at most: a circle on the whole outline is no cap
    most = max(3, (len(c) - 1) // 2)
    centre, radius = _circle(c, i, min(most, max(3, round(expect / step))))
    if not low < radius < high:
        return None
    centre, radius = _circle(c, i, min(most, max(3, round(config.half_arc * radius / step))))
    if not low < radius < high or (c[i] - centre) @ ax < config.min_behind * radius:
        return None
    return CapFit(centre, radius, c[i].copy())


def cap_tips(
    rig: StereoRig,
    det: StereoDetection,
    contours: tuple[np.ndarray, np.ndarray],
    config: TipCapConfig,
    which: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The detected tips measured on their caps in both views.

    Args:
        rig: the stereo rig.
        det: the frame's detection (its tips moved to the distal points, `tip_offset`).
        contours: the left and right views' (N, 2) [px] hand contours.
        config: gates.
        which: (5,) bool the tips to measure (None: all valid ones).

    Returns:
        ``(tips (5, 3) [m], measured (5,) bool)``: the measured tips (left camera frame;
        NaN where not measured).
    """
    out = np.full((5, 3), np.nan)
    done = np.zeros(5, bool)
    kp = np.asarray(det.keypoints, dtype=np.float64)
    want = np.asarray(det.valid, dtype=bool)[_TIPS]
    if which is not None:
        want &= np.asarray(which, dtype=bool)
    if not want.any():
        return out, done
    cams = (rig.left, rig.right)
    lines = [np.asarray(c, dtype=np.float64).reshape(-1, 2) for c in contours]
    steps = [contour_spacing(c) for c in lines]
    views = (np.asarray(det.left.keypoints), np.asarray(det.right.keypoints))
    depth = (kp[_TIPS, 2], rig.to_right(kp[_TIPS])[:, 2])
    caps: list[tuple[int, CapFit, CapFit]] = []
    for f in np.flatnonzero(want):
        t = _TIPS[f]
        left, right = (
            fit_cap(
                lines[v],
                views[v][t],
                views[v][t] - views[v][t - 1],
                float(depth[v][f]),
                float(cams[v].fx),
                config,
                steps[v],
            )
            for v in (0, 1)
        )
        if left is not None and right is not None:
            caps.append((int(f), left, right))
    if not caps:
        return out, done
    # all the frame's caps at once: the centres' epipolar distances and triangulation
    cl = np.array([c[1].centre for c in caps])
    cr = np.array([c[2].centre for c in caps])
    epi = rig.epipolar_distance(cl, cr, symmetric=True)
    centres = rig.triangulate(cl, cr)
    z = np.column_stack([centres[:, 2], rig.to_right(centres)[:, 2]])
    for (k, left, right), e, centre, (zl, zr) in zip(caps, epi, centres, z, strict=True):
        t = _TIPS[k]
        finger = kp[t] - kp[t - 1]
        norm = float(np.linalg.norm(finger))
        ok = np.isfinite(centre).all() and zl > 0 and zr > 0 and norm > 1e-9
        if e > config.max_epipolar_px or not ok:
            continue
        radius = 0.5 * (left.radius * zl / cams[0].fx + right.radius * zr / cams[1].fx)
        out[k] = centre + radius * finger / norm
        done[k] = True
    return out, done
