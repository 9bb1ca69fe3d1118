"""Stereo contour matching speed: DTW (compiled, banded) vs the affine-ICP baseline.

Two 400-point contours of a bent five-lobed 3D curve seen by the default rig; each method
is timed on the same pair in the same process. Prints median, p95, ratio vs ICP, the 3D
accuracy of the matches (distance of triangulated matches to the true curve) and peak RSS.

    python benchmarks/bench_matching.py [--points 400] [--repeats 200]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import resource
import time

import cv2
import numpy as np
from scipy.spatial import cKDTree

from handbridge.stereo import default_rig
from handbridge.vision.contours import signed_area
from handbridge.vision.matching import MatchConfig, match_contours, resample_count


def contours(points: int, bend: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rig = default_rig()
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    r = 0.05 + 0.035 * np.clip(np.cos(5 * t), 0, None) ** 3
    x, y = r * np.cos(t), 1.6 * r * np.sin(t)
    X = np.column_stack([x + 0.06, y, 0.5 + bend * np.sin(2 * t) + 0.15 * x])
    uvl, uvr = rig.project(X)
    if signed_area(uvl) < 0:
        X, uvl, uvr = X[::-1], uvl[::-1], uvr[::-1]
    return X, resample_count(uvl, points), resample_count(uvr, points)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--points", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rig = default_rig()
    F = rig.fundamental
    print(f"contours: {args.points} x {args.points} points, {args.repeats} repeats, one thread")
    print(
        f"{'case':>12} {'method':>6} {'median ms':>10} {'p95 ms':>8} {'vs icp':>7} "
        f"{'3D err mm':>10} {'valid':>6}"
    )
    for bend in (0.0, 0.04):
        X, left, right = contours(args.points, bend)
        tree = cKDTree(X)
        res = {}
        for method in ("icp", "dtw"):
            cfg = MatchConfig(method=method)  # type: ignore[arg-type]
            m = match_contours(left, right, F, cfg)
            ts = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                match_contours(left, right, F, cfg)
                ts.append(time.perf_counter() - t0)
            P = rig.triangulate(m.left, m.right)
            err = float(np.median(tree.query(P)[0]) * 1e3)
            res[method] = (
                float(np.median(ts) * 1e3),
                float(np.percentile(ts, 95) * 1e3),
                err,
                float(m.valid.mean()),
            )
        for method in ("icp", "dtw"):
            med, p95, err, val = res[method]
            print(
                f"{'planar' if bend == 0 else 'bent 4 cm':>12} {method:>6} {med:10.3f} {p95:8.3f} "
                f"{med / res['icp'][0]:7.2f} {err:10.3f} {val:6.2f}"
            )
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {rss:.0f} MiB")


if __name__ == "__main__":
    main()
