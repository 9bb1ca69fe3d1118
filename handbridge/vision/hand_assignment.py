"""Which blobs are which hand: two hands' identities across the cameras and over time.

Each frame, every left/right blob pair that could be one hand (epipolar distance, area
ratio, a depth in range) is a `Candidate` with its triangulated centre. Each hand
(`HandSlot`: hand 0 the user's left, hand 1 the right) predicts its centre from its last
measured centre and velocity; `assign_hands` picks, for the hands being tracked, the
candidates (no blob used twice) that minimise the summed distance to the predictions,
each within the hand's gate, which grows with the time since it was last measured. A
hand not found is held (its identity kept, its slot reserved) for ``hold`` seconds and
only then dropped: another candidate is never given to it beyond its gate, and a new
hand never takes a held hand's slot. Units: metres, seconds, pixels.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from handbridge.errors import ConfigError, choices
from handbridge.hand.joints import Side
from handbridge.stereo import StereoRig
from handbridge.vision.blobs import Blob, pair_measures

Layout = Literal["facing", "behind"]
LAYOUTS: tuple[Layout, ...] = ("facing", "behind")
"""Where the cameras look from: ``facing`` the user (the user's left hand appears on the
image's right, +x of the left camera), or from ``behind`` the hands (over the shoulder
or head-mounted: the left hand on the image's left)."""


@dataclass(frozen=True)
class AssignmentConfig:
    """Settings of the two hands' identities.

    Attributes:
        gate: [m] largest distance of a candidate from a tracked hand's predicted centre.
        gate_speed: [m/s] the gate grows by this times the time since the hand was last
            measured (a held hand may have moved).
        hold: [s] a hand not measured is held (identity kept) this long, then dropped.
        max_epipolar: [px] largest centroid-to-epipolar-line distance of a candidate.
        max_area_ratio: largest area ratio of a candidate's two blobs.
        depth_range: (near, far) [m] of a candidate's triangulated centre.
        jump: [m] a tracked hand's palm further than this from its prediction (plus
            ``gate_speed`` times the time since it was measured) is not this hand this
            frame (a fit to the other hand or to a sliver of a hidden one).
        layout: where the cameras look from, for the side of a hand that appears
            alone or of two that appear together (see `LAYOUTS`).
        start_ratio: a new hand's two blobs differ in area by at most this ratio (a
            blob holding both hands in one view, paired with one hand's in the other,
            starts no track).
        start_extent: a new hand's blobs' semi-major axis [px] is at most this times
            the hand's length projected at the candidate's depth (one hand's blob
            measures 0.4 to 0.6 of it; two hands side by side in one blob, 0.9 and
            more: no track starts on them, the second hand is not yet found).
        start_size: [m] a new hand's blobs' semi-major axes, both views, back-projected
            at the candidate's depth, measure at least this (the smallest hand's
            silhouette, a fist seen along the forearm, is about 7 cm across): a pair of
            one hand's blob in one view with the other hand's in the other triangulates
            far nearer than the hands, where its blobs are too small for any hand.
        start_clearance: [m] a new hand's centre lies at least this far from every
            tracked hand's predicted centre (a blob pair next to a held hand is that
            hand's fragment, or a pairing of one view's blob of it with the other
            hand's: it starts no track while the held hand may still be re-found).
        start_apart: [m] two new hands' blob centres lie at least this far apart: two
            candidates nearer each other are parts of one hand (its palm above and its
            fingers below a held bar lie 8 to 10 cm apart) and start no two tracks (two
            hands' centres, touching or crossing in depth: 15 cm and more).
    """

    gate: float = 0.09
    gate_speed: float = 0.3
    hold: float = 0.6
    max_epipolar: float = 25.0
    max_area_ratio: float = 3.0
    depth_range: tuple[float, float] = (0.12, 2.5)
    jump: float = 0.05
    layout: Layout = "facing"
    start_ratio: float = 1.35
    start_extent: float = 0.75
    start_size: float = 0.03
    start_clearance: float = 0.16
    start_apart: float = 0.12

    def __post_init__(self) -> None:
        if self.jump <= 0:
            raise ConfigError(f"assignment jump must be > 0, got {self.jump}")
        if self.gate <= 0 or self.gate_speed < 0 or self.hold < 0:
            rule = "gate > 0, gate_speed >= 0 and hold >= 0"
            raise _needed(f"assignment {rule}", self.gate, self.gate_speed, self.hold)
        if self.max_epipolar <= 0 or self.max_area_ratio < 1:
            rule = "max_epipolar > 0 and max_area_ratio >= 1"
            raise _needed(f"assignment {rule}", self.max_epipolar, self.max_area_ratio)
        near, far = self.depth_range
        if not 0 < near < far:
            raise ConfigError(f"assignment depth_range must be 0 < near < far, got {near}, {far}")
        if not 1.0 <= self.start_ratio <= self.max_area_ratio:
            raise ConfigError(
                f"start_ratio must be in [1, max_area_ratio = {self.max_area_ratio}], got "
                f"{self.start_ratio}"
            )
        if self.start_size < 0:
            raise ConfigError(f"start_size must be >= 0 [m], got {self.start_size}")
        if self.start_extent <= 0 or self.start_clearance < 0 or self.start_apart < 0:
            rule = "start_extent > 0, start_clearance >= 0 and start_apart >= 0"
            raise _needed(rule, self.start_extent, self.start_clearance, self.start_apart)
        if self.layout not in LAYOUTS:
            raise ConfigError(f"layout {self.layout!r} unknown; valid: {choices(LAYOUTS)}")


def _needed(rule: str, *values: float) -> ConfigError:
    """The error of settings that break ``rule``, with their values."""
    return ConfigError(f"{rule} needed, got {', '.join(str(v) for v in values)}")


class Candidate(NamedTuple):
    """A left/right blob pair that may be one hand.

    Attributes:
        left: index of the left view's blob.
        right: index of the right view's blob.
        centre: (3,) [m] triangulated blob centroids, left camera frame.
        epipolar: [px] symmetric centroid-to-epipolar-line distance.
        area: [px^2] the two blobs' summed area.
        ratio: the larger blob's area over the smaller's (>= 1).
        columns: (u of the left blob's centroid, u of the right's) [px] (NaN: unknown).
    """

    left: int
    right: int
    centre: np.ndarray
    epipolar: float
    area: float
    ratio: float = 1.0
    columns: tuple[float, float] = (np.nan, np.nan)

    @property
    def cost(self) -> float:
        """[px] how unlike one hand the pair is: the epipolar distance plus 20 px per
        unit of area ratio above 1 (a hand has about the same area in both views)."""
        return self.epipolar + 20.0 * (self.ratio - 1.0)


def stereo_candidates(
    left: list[Blob], right: list[Blob], rig: StereoRig, config: AssignmentConfig
) -> list[Candidate]:
    """Every left/right blob pair within the epipolar, area-ratio and depth limits."""
    if not left or not right:
        return []
    pairs = pair_measures(left, right, rig.fundamental)
    d, ratio = pairs.epipolar, pairs.area_ratio
    ii, jj = np.nonzero((d <= config.max_epipolar) & (ratio <= config.max_area_ratio))
    if len(ii) == 0:
        return []
    with warnings.catch_warnings():
        # a pair across two hands may triangulate behind the cameras: expected here,
        # and rejected by the depth range below
        warnings.simplefilter("ignore", UserWarning)
        c3 = rig.triangulate(pairs.left_centroids[ii], pairs.right_centroids[jj], "midpoint")
    near, far = config.depth_range
    out = []
    for k, (i, j) in enumerate(zip(ii.tolist(), jj.tolist(), strict=True)):
        if np.isfinite(c3[k]).all() and near <= c3[k, 2] <= far:
            area = float(left[i].area + right[j].area)
            cols = (float(pairs.left_centroids[i, 0]), float(pairs.right_centroids[j, 0]))
            out.append(Candidate(i, j, c3[k], float(d[i, j]), area, float(ratio[i, j]), cols))
    return out


@dataclass
class HandSlot:
    """One hand's identity over time (mutable: the assignment's state).

    Attributes:
        side: the hand's side (slot 0 "left", slot 1 "right").
        track_id: the current track's id (-1: no track).
        centre: (3,) [m] the last measured blob centre.
        velocity: (3,) [m/s].
        time: [s] when last measured.
        started: [s] when the track started.
        shapes: the last blob of each view that held this hand alone (its shape
            predicts the hand's ellipse when two hands merge), or None.
        depth: [m] the hand's last depth (its palm's, else its centre's).
        anchor: (3,) [m] the blob centre minus the fitted wrist, last measured with
            the hand's blobs its own (its centre then follows the fitted wrist), or None.
        seen: [s] when its blobs were last assigned to it (`assign_hands`), its palm
            measured on them or not: its gate grows from then (`gate`).
    """

    side: Side
    track_id: int = -1
    centre: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    time: float = -np.inf
    started: float = -np.inf
    shapes: tuple[Blob | None, Blob | None] = (None, None)
    depth: float = np.nan
    anchor: np.ndarray | None = None
    seen: float = -np.inf

    @property
    def tracked(self) -> bool:
        """Whether the hand has a track (measured or held)."""
        return self.track_id >= 0

    def predict(self, t: float) -> np.ndarray:
        """(3,) [m] the predicted centre at ``t`` [s] (velocity over at most 0.2 s)."""
        return self.centre + self.velocity * min(max(t - self.time, 0.0), 0.2)

    def gate(self, t: float, config: AssignmentConfig) -> float:
        """[m] this hand's gate at ``t`` [s]: it grows with the time since the hand's
        blobs were last seen (assigned to it), not since its palm was last measured: a
        hand whose blobs were found at its prediction while its fits were rejected has
        not gone anywhere, and a grown gate would take the other hand's blob the first
        frame its own merges with it."""
        since = t - max(self.time, self.seen)
        return config.gate + config.gate_speed * min(max(since, 0.0), config.hold)

    def jump_limit(self, t: float, config: AssignmentConfig) -> float:
        """[m] how far this hand's palm may lie from its prediction at ``t`` [s]."""
        return config.jump + config.gate_speed * min(max(t - self.time, 0.0), config.hold)

    def start(self, track_id: int, centre: np.ndarray, t: float) -> None:
        """A new track at ``centre`` (3,) [m], time ``t`` [s]."""
        self.track_id = track_id
        self.centre = np.asarray(centre, np.float64).copy()
        self.velocity = np.zeros(3)
        self.time = self.started = self.seen = t
        self.shapes = (None, None)
        self.depth = float(centre[2])
        self.anchor = None

    def update(self, centre: np.ndarray, t: float) -> None:
        """Measured at ``centre`` (3,) [m] at ``t`` [s]."""
        c = np.asarray(centre, np.float64)
        dt = t - self.time
        if 0.0 < dt <= 0.15:
            self.velocity = 0.5 * self.velocity + 0.5 * (c - self.centre) / dt
        else:
            self.velocity = np.zeros(3)
        self.centre = c.copy()
        self.time = t
        self.depth = float(c[2])

    def drop(self) -> None:
        """End the track."""
        self.track_id = -1
        self.time = self.seen = -np.inf
        self.shapes = (None, None)
        self.anchor = None


def assign_hands(
    slots: tuple[HandSlot, HandSlot],
    candidates: list[Candidate],
    t: float,
    config: AssignmentConfig,
    barred: tuple[set[int], set[int]] = (set(), set()),
) -> tuple[int, int]:
    """Candidate index of each tracked hand (-1: none), no blob used twice.

    The tracked hands' candidates minimise the summed distance to their predicted
    centres, each within its gate and nearer its own prediction than the other's; a
    hand left without one costs its gate (so two
    assignments are preferred to one whenever both are within their gates).
    ``barred``: per hand, candidates it may not take (e.g. the blob of the hand in
    front of it).
    """
    best = (-1, -1)
    options: list[list[int]] = []
    costs: list[dict[int, float]] = []
    preds = [s.predict(t) if s.tracked else None for s in slots]
    cen = np.array([c.centre for c in candidates]).reshape(-1, 3)
    dists = [
        np.full(len(candidates), np.inf) if p is None else np.linalg.norm(cen - p, axis=1)
        for p in preds
    ]
    for h, s in enumerate(slots):
        opts = [-1]
        cost: dict[int, float] = {-1: s.gate(t, config) if s.tracked else 0.0}
        if s.tracked:
            g = s.gate(t, config)
            for k in range(len(candidates)):
                dist = float(dists[h][k])
                # a candidate nearer the other hand's prediction is not this hand's
                # (a held hand's grown gate must not take the other hand's blob)
                if k in barred[h] or dist > g or dist > float(dists[1 - h][k]):
                    continue
                opts.append(k)
                cost[k] = dist
        options.append(opts)
        costs.append(cost)
    best_cost = np.inf
    for a, b in itertools.product(options[0], options[1]):
        if a >= 0 and b >= 0:
            ca, cb = candidates[a], candidates[b]
            if ca.left == cb.left or ca.right == cb.right:
                continue
        total = costs[0][a] + costs[1][b]
        if total < best_cost:
            best_cost, best = total, (a, b)
    return best


def new_hands(
    candidates: list[Candidate],
    taken: tuple[int, ...],
    count: int,
    min_area: float,
    max_ratio: float = np.inf,
    apart: float = 0.0,
) -> list[int]:
    """Up to ``count`` candidates for new hands: sharing no blob with ``taken``
    (indices, -1 ignored) nor with each other, of summed area at least ``min_area``
    [px^2] and area ratio at most ``max_ratio``, their centres at least ``apart`` [m]
    from each other (two parts of one hand are not two hands), in the same order
    along u in both views (`crossed`); the most of them, then the least summed
    `Candidate.cost` (the two blobs of one hand pair best; a pair across two hands is
    unlike in area and height)."""
    used_l = {candidates[k].left for k in taken if k >= 0}
    used_r = {candidates[k].right for k in taken if k >= 0}
    pool = [
        k
        for k, c in enumerate(candidates)
        if c.left not in used_l
        and c.right not in used_r
        and c.area >= min_area
        and c.ratio <= max_ratio
    ]
    best: list[int] = []
    best_key = (0, 0.0)
    for n in range(1, min(count, len(pool)) + 1):
        for combo in itertools.combinations(pool, n):
            cs = [candidates[k] for k in combo]
            if len({c.left for c in cs}) < n or len({c.right for c in cs}) < n:
                continue
            if any(
                np.linalg.norm(a.centre - b.centre) < apart or crossed(a, b)
                for a, b in itertools.combinations(cs, 2)
            ):
                continue
            key = (-n, sum(c.cost for c in cs))
            if not best or key < best_key:
                best, best_key = list(combo), key
    return best


def crossed(a: Candidate, b: Candidate) -> bool:
    """Whether two candidates' blobs lie in opposite orders along u in the two views
    (`Candidate.columns`): one of them pairs one hand's blob in one view with the
    other hand's in the other (it triangulates far nearer than either hand, its
    disparity grown by the hands' distance apart); two hands' own pairs flip only
    where their centroids lie nearer along u than their disparities differ (nearly
    overlapping in the image, far apart in depth)."""
    du = (a.columns[0] - b.columns[0], a.columns[1] - b.columns[1])
    return bool(du[0] * du[1] < 0.0)


def sides_by_layout(centres: list[np.ndarray], layout: Layout, middle: float = 0.0) -> list[int]:
    """The hand slot (0 left, 1 right) of each new hand by its place in the image.

    Two new hands: the one further along +x (the left camera's right) is the user's
    left hand when the cameras face the user, the right one from behind. One: by the
    side of ``middle`` [m] (the x of the point between the cameras, where the user's
    body faces them) it lies on.
    """
    sign = 1.0 if layout == "facing" else -1.0
    if len(centres) >= 2:
        xs = [sign * float(c[0]) for c in centres[:2]]
        return [0, 1] if xs[0] >= xs[1] else [1, 0]
    if len(centres) == 1:
        return [0 if sign * (float(centres[0][0]) - middle) >= 0.0 else 1]
    return []


def one_hand_extent(
    left: Blob, right: Blob, depth: float, focal: float, hand_length: float
) -> float:
    """The larger of the two blobs' semi-major axes [px] over the hand's length
    ``hand_length`` [m] projected at ``depth`` [m] with focal length ``focal`` [px]:
    0.4 to 0.6 for one hand's blob, about 1 or more for two hands side by side."""
    scale = focal * hand_length / max(float(depth), 1e-3)
    return max(float(left.a), float(right.a)) / scale


def blob_size(left: Blob, right: Blob, depth: float, focal: float) -> float:
    """The smaller of the two blobs' semi-major axes [px] back-projected at ``depth``
    [m] with focal length ``focal`` [px]: the size [m] the pair implies at the depth it
    triangulates to (half a hand's silhouette, 4 to 11 cm, for one hand's pair)."""
    return min(float(left.a), float(right.a)) * max(float(depth), 0.0) / focal


__all__ = [
    "LAYOUTS",
    "AssignmentConfig",
    "Candidate",
    "HandSlot",
    "Layout",
    "assign_hands",
    "blob_size",
    "crossed",
    "new_hands",
    "one_hand_extent",
    "sides_by_layout",
    "stereo_candidates",
]
