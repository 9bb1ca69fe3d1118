"""Grasp quality as GraspIt! computes it: the grasp wrench space and its epsilon and volume.

Each contact between the hand and the object pushes with a force inside its Coulomb friction
cone. The cone is linearised by `edges` unit-normal-force vectors on its rim (8 by default,
as in GraspIt's point contact with friction); a soft-finger contact (MuJoCo's ``condim``
4: torsional friction, a torque about the normal up to the torsion coefficient times the
normal force) adds two torsional edges, each contact with its own coefficient. Each edge
force ``f`` at the contact point ``p`` becomes the object wrench
``w = (f, (p - c) x f / L)`` about the object's centre ``c``, the torque divided by a
characteristic length ``L`` (GraspIt uses the object's maximum radius) so that forces and
torques are commensurate and the quality does not depend on the unit of length.

The grasp wrench space (GWS) is the convex hull of the union of all edge wrenches (the L1
"sum of normal forces <= 1" wrench space of Ferrari and Canny). The grasp is in force
closure when the origin lies strictly inside the hull; its epsilon quality is the radius of
the largest ball about the origin that fits in the hull (the minimum over hull facets of
the facet's distance to the origin), and its volume quality is the hull's 6-D volume. Both
are zero without force closure, as in GraspIt's reports.

Two ways to the epsilon. The full hull (Qhull, `scipy.spatial.ConvexHull`) gives epsilon
and volume, but a 6-D hull of k contacts' 8k edge wrenches has thousands of facets (about
1,700 for 5 contacts, 20,000 for 20) and costs tens to hundreds of milliseconds. Epsilon
alone needs only the facets near the origin: an expanding polytope (EPA, as used for
penetration depths) grows a polytope Q from a simplex of wrenches, always pushing out its
facet nearest the origin with the wrench farthest along that facet's normal, until that
facet supports the whole set. Q lies inside the hull, so its nearest facet bounds epsilon
from below; the support along the facet's normal bounds it from above; when the two meet
(within 1e-11 of the wrench scale) the facet is the hull's nearest and its offset is the
exact epsilon, after tens of added wrenches and a few hundred (5 contacts) to a few
thousand (20 contacts all round a sphere) facets. It is the default when the volume is not
asked for; numerical trouble falls back to the hull.

Units: points [m], normals unit, mu [-], torsion [m], length [m]; epsilon is in units of
the (unit) normal force, volume in those units to the sixth power.
"""

from __future__ import annotations

import logging
import math
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull, QhullError

from handbridge.errors import SimulationError
from handbridge.jit import njit

_log = logging.getLogger(__name__)

DEFAULT_EDGES = 8
"""Friction-cone edges per contact (GraspIt's linearisation)."""

CLOSURE_TOLERANCE = 1e-9
"""An epsilon at or below this (in unit-force wrench units) counts as no force closure."""

EPA_TOLERANCE = 1e-11
"""Relative gap (to the largest wrench coordinate) at which the expanding polytope stops:
its lower and upper bounds on epsilon then differ by at most this times the wrench scale."""

FLAT_TOLERANCE = 1e-10
"""Relative thickness (to the largest wrench coordinate) below which a wrench set counts as
flat (not spanning 6-D): no force closure."""

_EPA_MAX_POINTS = 4095
"""Ridge keys pack five 12-bit wrench indices into an int64: larger sets use the hull."""


class GraspQuality(NamedTuple):
    """Quality of one grasp.

    Attributes:
        epsilon: Ferrari-Canny L1 epsilon: radius of the largest origin-centred ball inside
            the grasp wrench space (unit normal force per contact); 0 without closure.
        volume: 6-D volume of the grasp wrench space; 0 without closure, NaN when it was
            not asked for (``volume=False``).
        force_closure: whether the origin lies strictly inside the wrench space.
    """

    epsilon: float
    volume: float
    force_closure: bool


NO_CLOSURE = GraspQuality(0.0, 0.0, False)
"""The quality of a grasp that cannot resist every wrench (including no contacts at all)."""


def tangent_bases(normals: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents per unit normal, (t1, t2) with (t1, t2, n) right-handed.

    Args:
        normals: (k, 3) unit contact normals.

    Returns:
        t1, t2: (k, 3) each.
    """
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    # Cross with the world axis least aligned with n: never near-parallel.
    helper = np.zeros_like(n)
    helper[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
    t1 = np.cross(helper, n)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def _check_contacts(
    points: ArrayLike, normals: ArrayLike, mu: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.ascontiguousarray(points, dtype=float)
    n = np.asarray(normals, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or n.shape != p.shape:
        raise SimulationError(
            f"contact points and normals must both be (k, 3); got {p.shape} and {n.shape}"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
        raise SimulationError("contact points and normals must be finite (got NaN or inf)")
    norms = np.linalg.norm(n, axis=1)
    if np.any(norms < 1e-9):
        raise SimulationError("contact normals must be non-zero vectors")
    m = np.broadcast_to(np.asarray(mu, dtype=float), (len(p),)).copy()
    if np.any(~np.isfinite(m)) or np.any(m < 0):
        raise SimulationError(f"friction coefficients must be finite and >= 0; got {mu!r}")
    return p, n / norms[:, None], m


def contact_wrenches(
    points: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    center: ArrayLike,
    length: float,
    edges: int = DEFAULT_EDGES,
    torsion: ArrayLike = 0.0,
) -> np.ndarray:
    """The primitive wrenches of linearised friction cones, GraspIt-style.

    Args:
        points: (k, 3) contact points [m] on the object.
        normals: (k, 3) contact normals pointing INTO the object (the direction the hand
            pushes); normalised here.
        mu: Coulomb friction coefficient [-], a scalar or (k,).
        center: (3,) the object's reference point (centre of mass) [m].
        length: characteristic length [m] dividing the torques (GraspIt: object's max radius).
        edges: friction-cone edges per contact (>= 3).
        torsion: soft-finger torsional friction [m] (torque about the normal per unit
            normal force), a scalar or (k,); 0 for GraspIt's hard point contact.

    Returns:
        (k * (edges + 2 if any torsion > 0 else edges), 6) wrenches (force, torque /
        length), each with a unit normal force, contact by contact (a hard contact's two
        spin rows, when others have torsion, are its normal force alone).
    """
    p, n, m = _check_contacts(points, normals, mu)
    c = np.asarray(center, dtype=float).reshape(3)
    if not (np.isfinite(length) and length > 0):
        raise SimulationError(f"characteristic length must be a positive number [m]; got {length}")
    if int(edges) != edges or edges < 3:
        raise SimulationError(f"friction-cone edges must be an integer >= 3; got {edges}")
    tor = _check_torsion(torsion, len(p))
    theta = 2.0 * np.pi * np.arange(int(edges)) / int(edges)
    return _edge_wrenches(p, n, m, c, float(length), np.cos(theta), np.sin(theta), tor)


def _check_torsion(torsion: ArrayLike, k: int) -> np.ndarray:
    """The torsion coefficients [m] as a (k,) array; finite and >= 0, else an error."""
    t = np.asarray(torsion, dtype=float)
    if t.ndim > 1 or (t.ndim == 1 and len(t) != k):
        raise SimulationError(f"torsion must be a scalar or ({k},), one per contact; got {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(t >= 0)):
        raise SimulationError(f"torsion must be finite and >= 0 [m]; got {torsion!r}")
    return np.ascontiguousarray(np.broadcast_to(t, (k,)))


@njit
def _edge_wrenches(
    p: np.ndarray,
    n: np.ndarray,
    mu: np.ndarray,
    c: np.ndarray,
    length: float,
    cos: np.ndarray,
    sin: np.ndarray,
    torsion: np.ndarray,
) -> np.ndarray:
    """The rows of `contact_wrenches`: per contact, its ``len(cos)`` rim forces
    n + mu (cos t1 + sin t2) with their torques about c over length, then (any torsion
    > 0) the two spin wrenches (n, ((p - c) x n +- torsion[i] n) / length). Tangents as
    `tangent_bases`. (k * (e [+ 2]), 6)."""
    k, e = len(p), len(cos)
    per = e + 2 if np.any(torsion > 0) else e
    out = np.empty((k * per, 6))
    t1, t2, r, f = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(k):
        a = 0
        for j in range(1, 3):
            if abs(n[i, j]) < abs(n[i, a]):
                a = j
        # t1 = e_a x n, normalised; t2 = n x t1
        h = np.zeros(3)
        h[a] = 1.0
        t1[0] = h[1] * n[i, 2] - h[2] * n[i, 1]
        t1[1] = h[2] * n[i, 0] - h[0] * n[i, 2]
        t1[2] = h[0] * n[i, 1] - h[1] * n[i, 0]
        norm = np.sqrt(t1[0] ** 2 + t1[1] ** 2 + t1[2] ** 2)
        for d in range(3):
            t1[d] /= norm
        t2[0] = n[i, 1] * t1[2] - n[i, 2] * t1[1]
        t2[1] = n[i, 2] * t1[0] - n[i, 0] * t1[2]
        t2[2] = n[i, 0] * t1[1] - n[i, 1] * t1[0]
        for d in range(3):
            r[d] = p[i, d] - c[d]
        for q in range(per):
            row = i * per + q
            if q < e:
                for d in range(3):
                    f[d] = n[i, d] + mu[i] * (cos[q] * t1[d] + sin[q] * t2[d])
                spin = 0.0
            else:
                for d in range(3):
                    f[d] = n[i, d]
                spin = torsion[i] if q == e else -torsion[i]
            out[row, 0], out[row, 1], out[row, 2] = f[0], f[1], f[2]
            out[row, 3] = (r[1] * f[2] - r[2] * f[1] + spin * f[0]) / length
            out[row, 4] = (r[2] * f[0] - r[0] * f[2] + spin * f[1]) / length
            out[row, 5] = (r[0] * f[1] - r[1] * f[0] + spin * f[2]) / length
    return out


class MergedContacts(NamedTuple):
    """Contacts after merging the repeats of one patch (see `merge_contacts`).

    Attributes:
        points: (c, 3) mean contact point of each cluster [m].
        normals: (c, 3) unit mean normal of each cluster.
        mu: (c,) mean friction coefficient of each cluster [-].
        counts: (c,) contacts merged into each cluster.
        torsion: (c,) mean torsional friction of each cluster [m].
    """

    points: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    counts: np.ndarray
    torsion: np.ndarray


@njit
def _merge_clusters(
    points: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    torsion: np.ndarray,
    groups: np.ndarray,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Leader clustering: each contact not yet taken in turn leads a cluster of the
    untaken contacts of its group within ``radius`` [m] of it (no chaining: a line of
    contacts along a phalanx stays several clusters). Returns per cluster the mean point
    (c, 3), the summed normal (c, 3), the mean friction (c,), the count (c,) and the mean
    torsion (c,)."""
    k = len(points)
    labels = np.full(k, -1, np.int64)
    n = 0
    r2 = radius * radius
    for i in range(k):
        if labels[i] >= 0:
            continue
        labels[i] = n
        for j in range(i + 1, k):
            if labels[j] < 0 and groups[j] == groups[i]:
                d = 0.0
                for a in range(3):
                    d += (points[j, a] - points[i, a]) ** 2
                if d <= r2:
                    labels[j] = n
        n += 1
    pos, nsum = np.zeros((n, 3)), np.zeros((n, 3))
    mean_mu, counts, mean_tor = np.zeros(n), np.zeros(n, np.int64), np.zeros(n)
    for i in range(k):
        c = labels[i]
        counts[c] += 1
        mean_mu[c] += mu[i]
        mean_tor[c] += torsion[i]
        for a in range(3):
            pos[c, a] += points[i, a]
            nsum[c, a] += normals[i, a]
    for c in range(n):
        mean_mu[c] /= counts[c]
        mean_tor[c] /= counts[c]
        for a in range(3):
            pos[c, a] /= counts[c]
    return pos, nsum, mean_mu, counts, mean_tor


def merge_contacts(
    points: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    groups: ArrayLike,
    radius: float,
    torsion: ArrayLike = 0.0,
) -> MergedContacts:
    """Merge the contacts MuJoCo reports several times for one patch into one each.

    A geom pair can give several contacts for one touching patch (up to 4 for box-box,
    more for meshes), and several geoms of one finger link can touch at one place; their
    friction cones are physically one contact's. Clusters: contacts of the same group
    (robot body) within ``radius`` of the cluster's first contact; each becomes one contact
    at the mean point with the normalised mean normal and the mean friction and torsion
    (the patch's torsional capacity is its coefficient times its total normal force). A cluster
    whose normals cancel out (pinched between opposite faces) is dropped.

    Args:
        points: (k, 3) contact points [m].
        normals: (k, 3) contact normals into the object.
        mu: friction coefficients [-], scalar or (k,).
        groups: (k,) integer group of each contact (e.g. its robot body id).
        radius: merge radius [m]; 0 merges only exact repeats.
        torsion: torsional friction [m], scalar or (k,).

    Returns:
        The merged contacts.
    """
    p, n, m = _check_contacts(points, normals, mu)
    g = np.asarray(groups, dtype=np.int64).reshape(-1)
    if len(g) != len(p):
        raise SimulationError(f"groups must be ({len(p)},), one per contact; got {len(g)}")
    if not (math.isfinite(radius) and radius >= 0):
        raise SimulationError(f"merge radius must be a finite number >= 0 [m]; got {radius}")
    tor = _check_torsion(torsion, len(p))
    if len(p) == 0:
        return MergedContacts(p, n, m, np.zeros(0, dtype=np.int64), tor)
    pos, nsum, mean_mu, counts, mean_tor = _merge_clusters(p, n, m, tor, g, float(radius))
    norms = np.linalg.norm(nsum, axis=1)
    ok = norms > 1e-9 * counts
    return MergedContacts(
        pos[ok], nsum[ok] / norms[ok, None], mean_mu[ok], counts[ok], mean_tor[ok]
    )


# ----------------------------------------------------------------- expanding polytope
_EPA_OK, _EPA_FLAT, _EPA_FAILED, _EPA_BELOW = 0, 1, 2, 3
_FIBONACCI = -7046029254386353131  # 2**64 / golden ratio, as a wrapping int64


@njit
def _dot_rows(a: np.ndarray, i: int, b: np.ndarray, j: int) -> float:
    """Dot product of the rows a[i] and b[j] of two (., 6) arrays (indices, not row views:
    views cost reference counting in the hot loops)."""
    s = 0.0
    for k in range(6):
        s += a[i, k] * b[j, k]
    return s


@njit
def _grown(a: np.ndarray, size: int) -> np.ndarray:
    """A copy of ``a`` with room for ``size`` rows (the new rows uninitialised)."""
    out = np.empty((size, *a.shape[1:]), a.dtype)
    out[: len(a)] = a
    return out


@njit
def _orthogonalise(v: np.ndarray, basis: np.ndarray, n: int) -> float:
    """Remove from the 6-vector ``v``, in place, its parts along the first ``n``
    orthonormal rows of ``basis`` (Gram-Schmidt, done twice for round-off); its norm."""
    for _ in range(2):
        for j in range(n):
            d = 0.0
            for k in range(6):
                d += v[k] * basis[j, k]
            for k in range(6):
                v[k] -= d * basis[j, k]
    r = 0.0
    for k in range(6):
        r += v[k] * v[k]
    return float(np.sqrt(r))


@njit
def _plane_through(
    w: np.ndarray, fv: np.ndarray, t: int, interior: np.ndarray, fn: np.ndarray
) -> tuple[float, float]:
    """Fit facet t's hyperplane to its six wrenches ``w[fv[t]]``.

    Gram-Schmidt (twice, for orthogonality) on the edges from the first vertex; the normal
    is what is left of (vertex - interior) after removing the facet's span, so it points
    away from ``interior``. Writes the unit normal into ``fn[t]`` and returns (offset,
    smallest Gram-Schmidt residual); the residual is ~0 for a flat (rank < 5) facet.
    """
    basis = np.empty((5, 6))
    v = np.empty(6)
    i0 = fv[t, 0]
    smallest = np.inf
    for i in range(6):
        for k in range(6):
            v[k] = w[fv[t, i + 1], k] - w[i0, k] if i < 5 else w[i0, k] - interior[k]
        r = _orthogonalise(v, basis, i)
        smallest = min(smallest, r)
        if r == 0.0:
            return 0.0, 0.0
        for k in range(6):
            if i < 5:
                basis[i, k] = v[k] / r
            else:
                fn[t, k] = v[k] / r
    b = 0.0
    for i in range(6):
        b += _dot_rows(fn, t, w, fv[t, i])
    return b / 6.0, smallest


@njit
def _heap_push(hb: np.ndarray, hf: np.ndarray, n: int, b: float, f: int) -> int:
    """Push (offset b, facet f) on the binary min-heap (hb, hf) of size n; the new size."""
    i = n
    hb[i], hf[i] = b, f
    while i > 0:
        parent = (i - 1) // 2
        if hb[parent] <= hb[i]:
            break
        hb[i], hb[parent] = hb[parent], hb[i]
        hf[i], hf[parent] = hf[parent], hf[i]
        i = parent
    return n + 1


@njit
def _heap_pop(hb: np.ndarray, hf: np.ndarray, n: int) -> tuple[int, int]:
    """Remove the heap's smallest offset; returns (its facet, the new size)."""
    top = hf[0]
    n -= 1
    hb[0], hf[0] = hb[n], hf[n]
    i = 0
    while True:
        left, small = 2 * i + 1, i
        if left < n and hb[left] < hb[small]:
            small = left
        if left + 1 < n and hb[left + 1] < hb[small]:
            small = left + 1
        if small == i:
            break
        hb[i], hb[small] = hb[small], hb[i]
        hf[i], hf[small] = hf[small], hf[i]
        i = small
    return top, n


@njit
def _inner_radius(
    w: np.ndarray, gap: float, flat: float, below: float
) -> tuple[float, float, int, int, int]:
    """Epsilon of conv(w), the inner radius about the origin, by an expanding polytope.

    Keeps a polytope Q spanned by some of the wrenches, so Q lies inside P = conv(w), as
    simplicial facets (vertices ascending, a neighbour across each ridge, an outward unit
    normal n and offset b: n . x <= b inside). Q's facet F of least offset bounds P's inner
    radius from below (support functions: h_Q <= h_P, and min h_Q over unit directions is
    that least offset); P's support h_P(n_F) bounds it from above. When they meet within
    ``gap``, F is P's facet nearest the origin; otherwise the support wrench is added to Q
    (beneath-beyond: the facets it sees, a connected region found breadth first, are
    replaced by cones from their horizon ridges) and F is sought again. A new facet's plane
    is the one through the wrench in the pencil of its ridge's two old planes (30 flops
    instead of a fit); F's plane is refitted to its vertices before it certifies anything.
    A negative radius means the origin is outside P.

    Args:
        w: (m, 6) wrenches, m <= 4095 (contiguous float64).
        gap: the stopping gap between the bounds (units of w).
        flat: thickness below which the set or a facet counts as flat (units of w).
        below: stop as soon as the upper bound is at or below this (-inf: never).

    Returns:
        (lower, upper, status, wrenches added, facets of Q): status `_EPA_OK`, `_EPA_FLAT`
        (w spans less than 6-D), `_EPA_BELOW` (epsilon <= upper <= below; lower not
        known) or `_EPA_FAILED` (numerical trouble: use the full hull).
    """
    m = w.shape[0]
    # Initial simplex: greedily the wrench farthest from the affine hull of those chosen.
    chosen = np.empty(7, np.int64)
    mean = np.zeros(6)
    for i in range(m):
        for k in range(6):
            mean[k] += w[i, k] / m
    far = -1.0
    for i in range(m):
        d = 0.0
        for k in range(6):
            d += (w[i, k] - mean[k]) ** 2
        if d > far:
            chosen[0], far = i, d
    basis = np.zeros((6, 6))
    v = np.empty(6)
    for step in range(6):
        best, far = -1, -1.0
        for i in range(m + 1):
            p = best if i == m else i  # the last pass recomputes the winner's residual
            for k in range(6):
                v[k] = w[p, k] - w[chosen[0], k]
            r = _orthogonalise(v, basis, step)
            if i < m and r > far:
                best, far = i, r
        if far <= flat:
            return 0.0, 0.0, _EPA_FLAT, 0, 0
        for k in range(6):
            basis[step, k] = v[k] / far
        chosen[step + 1] = best
    interior = np.zeros(6)  # stays strictly inside Q as Q grows
    for i in range(7):
        for k in range(6):
            interior[k] += w[chosen[i], k] / 7.0
    srt = np.sort(chosen)

    cap = 256
    fv = np.empty((cap, 6), np.int64)  # facet vertices, ascending
    nb = np.empty((cap, 6), np.int64)  # nb[f, j]: the facet across the ridge without fv[f, j]
    fn = np.empty((cap, 6))  # (cap, 6) unit outward normals
    fb = np.empty(cap)  # offsets
    alive = np.zeros(cap, np.bool_)
    refit = np.zeros(cap, np.bool_)  # plane fitted to the facet's own vertices
    seen = np.full(cap, -1, np.int64)  # the round that last tested the facet's visibility
    sees = np.zeros(cap, np.bool_)  # ... and what it found
    hb = np.empty(2 * cap)  # heap of (offset, facet), dead facets skipped when popped
    hf = np.empty(2 * cap, np.int64)
    nh = 0
    for a in range(7):
        c = 0
        for i in range(7):
            if i != a:
                fv[a, c] = srt[i]
                nb[a, c] = i  # facets a and i share the ridge without srt[a] and srt[i]
                c += 1
        b, res = _plane_through(w, fv, a, interior, fn)
        if res <= flat:
            return 0.0, 0.0, _EPA_FAILED, 0, 0
        fb[a], alive[a], refit[a] = b, True, True
        nh = _heap_push(hb, hf, nh, b, a)
    nf, nalive = 7, 7
    queue = np.empty(256, np.int64)
    hor = np.empty((256, 3), np.int64)  # horizon ridges: (seen facet, its index, unseen facet)
    keys = np.empty(1280, np.int64)
    owner = np.empty(1280, np.int64)
    size, shift = 1024, 54  # 2 ** (64 - shift) slots
    table = np.full(size, -1, np.int64)  # hash table pairing new facets across new ridges
    slot_owner = np.empty(size, np.int64)
    used = np.empty(size, np.int64)
    added, rounds = 0, 0
    upper = np.inf
    while added <= m and rounds <= 4 * m + 64:
        rounds += 1
        f_min = -1
        while nh > 0:
            f, nh = _heap_pop(hb, hf, nh)
            if alive[f]:
                f_min = f
                break
        if f_min < 0:
            return 0.0, 0.0, _EPA_FAILED, added, nalive
        s, h = -1, -np.inf
        for i in range(m):
            d = _dot_rows(w, i, fn, f_min)
            if d > h:
                s, h = i, d
        upper = min(upper, h)  # any unit direction's support bounds epsilon from above
        if upper <= below:
            return upper, upper, _EPA_BELOW, added, nalive
        if h - fb[f_min] <= 1e3 * gap and not refit[f_min]:
            # A pencil plane is derived from its neighbours' (cheap, but rounding
            # accumulates): refit it to its own vertices before it certifies anything.
            b, res = _plane_through(w, fv, f_min, interior, fn)
            if res <= flat:
                return 0.0, 0.0, _EPA_FAILED, added, nalive
            fb[f_min], refit[f_min] = b, True
            if nh + 1 > len(hb):
                hb, hf = _grown(hb, 2 * len(hb)), _grown(hf, 2 * len(hf))
            nh = _heap_push(hb, hf, nh, b, f_min)
            continue
        if h - fb[f_min] <= gap:
            return fb[f_min], h, _EPA_OK, added, nalive
        added += 1
        # The facets w[s] sees: the connected region around F, breadth first (the queue
        # keeps them all for retiring), and the horizon ridges on its border.
        seen[f_min], sees[f_min] = rounds, True
        queue[0] = f_min
        head, tail, nhor = 0, 1, 0
        while head < tail:
            f = queue[head]
            head += 1
            for j in range(6):
                g = nb[f, j]
                if seen[g] != rounds:
                    seen[g] = rounds
                    sees[g] = _dot_rows(w, s, fn, g) - fb[g] > gap
                    if sees[g]:
                        if tail >= len(queue):
                            queue = _grown(queue, 2 * len(queue))
                        queue[tail] = g
                        tail += 1
                if not sees[g]:
                    if nhor >= len(hor):
                        hor = _grown(hor, 2 * len(hor))
                    hor[nhor, 0], hor[nhor, 1], hor[nhor, 2] = f, j, g
                    nhor += 1
        if nf + nhor > cap:
            new = 2 * cap
            while nf + nhor > new:
                new *= 2
            fv, nb, fn, fb = _grown(fv, new), _grown(nb, new), _grown(fn, new), _grown(fb, new)
            alive, refit, sees = _grown(alive, new), _grown(refit, new), _grown(sees, new)
            seen = _grown(seen, new)
            cap = new
        if nh + nhor + 1 > len(hb):
            hb, hf = _grown(hb, 2 * (nh + nhor + 1)), _grown(hf, 2 * (nh + nhor + 1))
        if 5 * nhor > len(keys):
            keys, owner = np.empty(10 * nhor, np.int64), np.empty(10 * nhor, np.int64)
        while size < 4 * 5 * nhor:
            size, shift = 2 * size, shift - 1
            table = np.full(size, -1, np.int64)
            slot_owner, used = np.empty(size, np.int64), np.empty(size, np.int64)
        # One new facet per horizon ridge: the ridge plus w[s].
        nkeys = 0
        for r in range(nhor):
            f, j, g = hor[r, 0], hor[r, 1], hor[r, 2]
            t = nf + r
            c = 0
            placed = False
            for i in range(6):
                if i == j:
                    continue
                u = fv[f, i]
                if not placed and s < u:
                    fv[t, c] = s
                    c += 1
                    placed = True
                fv[t, c] = u
                c += 1
            if not placed:
                fv[t, 5] = s
            # Its plane: through the ridge (f's plane, which sees w[s], and g's, which does
            # not) and through w[s]; non-negative weights keep it facing outward.
            dv = _dot_rows(w, s, fn, f) - fb[f]
            dg = min(0.0, _dot_rows(w, s, fn, g) - fb[g])
            nrm = 0.0
            for k in range(6):
                fn[t, k] = -dg * fn[f, k] + dv * fn[g, k]
                nrm += fn[t, k] * fn[t, k]
            nrm = np.sqrt(nrm)
            if nrm > 1e-6 * (dv - dg):
                for k in range(6):
                    fn[t, k] /= nrm
                fb[t] = (-dg * fb[f] + dv * fb[g]) / nrm
                refit[t] = False
            else:  # the two planes nearly opposite: fit this one to its vertices
                fb[t], res = _plane_through(w, fv, t, interior, fn)
                if res <= flat:
                    return 0.0, 0.0, _EPA_FAILED, added, nalive
                refit[t] = True
            alive[t], seen[t] = True, -1
            for i in range(6):
                if fv[t, i] == s:
                    nb[t, i] = g
                if nb[g, i] == f:
                    nb[g, i] = t
            for i in range(6):
                if fv[t, i] == s:
                    continue
                key = 0
                for i2 in range(6):
                    if i2 != i:
                        key = (key << 12) | fv[t, i2]
                keys[nkeys], owner[nkeys] = key, 6 * t + i
                nkeys += 1
            if upper <= 0.0 or fb[t] <= upper + gap:
                # A facet beyond a positive upper bound can never be the nearest: while
                # the origin is inside P the nearest is below it, and once it is known to
                # be outside (upper <= 0) the nearest has a negative offset.
                nh = _heap_push(hb, hf, nh, fb[t], t)
        # Pair the new facets across their ridges through w[s]: each key occurs twice.
        unpaired, nused = 0, 0
        for q in range(nkeys):
            key = keys[q]
            slot = ((key * _FIBONACCI) >> shift) & (size - 1)  # the product's top bits
            while table[slot] != -1 and table[slot] != key:
                slot = (slot + 1) & (size - 1)
            if table[slot] == -1:
                table[slot], slot_owner[slot] = key, owner[q]
                used[nused] = slot
                nused += 1
                unpaired += 1
            elif slot_owner[slot] < 0:
                unpaired = -m  # a third facet on one ridge
                break
            else:
                ta, ia = slot_owner[slot] // 6, slot_owner[slot] % 6
                tb, ib = owner[q] // 6, owner[q] % 6
                nb[ta, ia], nb[tb, ib] = tb, ta
                slot_owner[slot] = -1
                unpaired -= 1
        for q in range(nused):
            table[used[q]] = -1
        if unpaired != 0:
            return 0.0, 0.0, _EPA_FAILED, added, nalive
        for q in range(tail):
            alive[queue[q]] = False
        nalive += nhor - tail
        nf += nhor
    return 0.0, 0.0, _EPA_FAILED, added, nalive


class EpsilonSearch(NamedTuple):
    """What the expanding polytope found (see `epsilon_search`).

    Attributes:
        epsilon: the inner radius of the wrench set's hull about the origin (its lower
            bound); negative when the origin is outside, 0 for a flat set.
        upper: the upper bound it met (epsilon <= upper <= epsilon + gap).
        points: wrenches added to the initial simplex.
        facets: facets of the final polytope.
        status: ``"ok"``, ``"flat"`` (the set spans less than 6-D) or ``"failed"``
            (numerical trouble; `wrench_space_quality` then uses the full hull).
    """

    epsilon: float
    upper: float
    points: int
    facets: int
    status: Literal["ok", "flat", "failed"]


_STATUS: tuple[Literal["ok", "flat", "failed"], ...] = ("ok", "flat", "failed")


def _as_wrenches(wrenches: ArrayLike) -> np.ndarray:
    w = np.ascontiguousarray(wrenches, dtype=float)
    if w.ndim != 2 or w.shape[1] != 6:
        raise SimulationError(f"wrenches must be (m, 6); got shape {w.shape}")
    return w


def epsilon_search(wrenches: ArrayLike) -> EpsilonSearch:
    """Epsilon of a wrench set's convex hull by the expanding polytope, with diagnostics.

    Args:
        wrenches: (m, 6) primitive wrenches, 7 <= m <= 4095, finite.

    Returns:
        The bounds, the work done and whether it succeeded.
    """
    w = _as_wrenches(wrenches)
    if not (7 <= len(w) <= _EPA_MAX_POINTS) or not np.all(np.isfinite(w)):
        raise SimulationError(
            f"epsilon_search needs 7..{_EPA_MAX_POINTS} finite wrenches; got {len(w)}"
        )
    scale = float(np.max(np.abs(w)))
    if scale == 0.0:
        return EpsilonSearch(0.0, 0.0, 0, 0, "flat")
    lower, upper, status, points, facets = _inner_radius(
        w, EPA_TOLERANCE * scale, FLAT_TOLERANCE * scale, -np.inf
    )
    return EpsilonSearch(float(lower), float(upper), int(points), int(facets), _STATUS[status])


def _hull_quality(w: np.ndarray, tolerance: float) -> GraspQuality:
    """Epsilon and volume from the full Qhull hull (w spans 6-D)."""
    try:
        hull = ConvexHull(w)
    except QhullError:
        # Precision trouble on a nearly flat set: joggled input gives a close answer.
        try:
            hull = ConvexHull(w, qhull_options="QJ")
        except QhullError:
            return NO_CLOSURE
    # Facets: normal . x + offset <= 0 inside, unit normals; -offset = distance of the origin.
    epsilon = float(np.min(-hull.equations[:, -1]))
    if epsilon <= tolerance:
        return NO_CLOSURE
    return GraspQuality(epsilon, float(hull.volume), True)


def wrench_space_quality(
    wrenches: ArrayLike, tolerance: float = CLOSURE_TOLERANCE, volume: bool = True
) -> GraspQuality:
    """Epsilon, volume and force closure of the convex hull of a wrench set.

    Args:
        wrenches: (m, 6) primitive wrenches (any units; see `contact_wrenches`).
        tolerance: epsilon at or below which the origin counts as on or outside the hull.
        volume: also compute the volume, from the full hull (Qhull; slow: tens to hundreds
            of ms for 5-20 contacts); False: epsilon alone by the expanding polytope (a
            millisecond or less), the volume NaN for a grasp in force closure.

    Returns:
        The quality; `NO_CLOSURE` when the set is empty, does not span 6-D (a degenerate,
        flat hull: e.g. two point contacts cannot resist torque about the line joining
        them) or does not contain the origin strictly inside.
    """
    w = _as_wrenches(wrenches)
    if len(w) < 7 or not np.all(np.isfinite(w)):
        return NO_CLOSURE
    scale = float(np.max(np.abs(w)))
    if scale == 0.0:
        return NO_CLOSURE
    if not volume and len(w) <= _EPA_MAX_POINTS:
        lower, _, status, _, _ = _inner_radius(
            w, EPA_TOLERANCE * scale, FLAT_TOLERANCE * scale, tolerance
        )
        if status in (_EPA_FLAT, _EPA_BELOW) or (status == _EPA_OK and lower <= tolerance):
            return NO_CLOSURE
        if status == _EPA_OK:
            return GraspQuality(float(lower), math.nan, True)
        _log.debug("expanding polytope failed on %d wrenches; using the full hull", len(w))
    if np.linalg.matrix_rank(w[1:] - w[0], tol=FLAT_TOLERANCE * scale) < 6:
        return NO_CLOSURE
    return _hull_quality(w, tolerance)


def grasp_quality(
    points: ArrayLike,
    normals: ArrayLike,
    mu: ArrayLike,
    center: ArrayLike,
    length: float | None = None,
    edges: int = DEFAULT_EDGES,
    torsion: ArrayLike = 0.0,
    volume: bool = True,
) -> GraspQuality:
    """GraspIt's epsilon (Ferrari-Canny L1) and volume qualities of a set of contacts.

    Args:
        points: (k, 3) contact points on the object [m].
        normals: (k, 3) contact normals pointing into the object.
        mu: friction coefficient [-], scalar or (k,).
        center: (3,) the object's centre of mass [m] (torque reference).
        length: characteristic length [m] scaling torques; None uses the largest distance
            of a contact from `center` (pass the object's maximum radius, as GraspIt does,
            to compare grasps of one object).
        edges: friction-cone edges per contact.
        torsion: soft-finger torsional friction [m], scalar or (k,); 0 (hard point
            contacts) by default.
        volume: also the volume (full hull, slow); False: epsilon alone (fast), the
            volume NaN under force closure. See `wrench_space_quality`.

    Returns:
        `GraspQuality(epsilon, volume, force_closure)`; `NO_CLOSURE` for no contacts.
    """
    if np.asarray(points).size == 0:
        return NO_CLOSURE
    p, normals, mu = _check_contacts(points, normals, mu)
    if length is None:
        length = float(np.max(np.linalg.norm(p - np.asarray(center, dtype=float), axis=1)))
        if length <= 0:
            return NO_CLOSURE
    w = contact_wrenches(p, normals, mu, center, length, edges, torsion)
    return wrench_space_quality(w, volume=volume)


__all__ = [
    "CLOSURE_TOLERANCE",
    "DEFAULT_EDGES",
    "EPA_TOLERANCE",
    "FLAT_TOLERANCE",
    "NO_CLOSURE",
    "EpsilonSearch",
    "GraspQuality",
    "MergedContacts",
    "contact_wrenches",
    "epsilon_search",
    "grasp_quality",
    "merge_contacts",
    "tangent_bases",
    "wrench_space_quality",
]
