"""Speed of the stereo hot paths: triangulation (3 methods vs OpenCV) and epipolar distances.

Run: ``python benchmarks/bench_stereo.py``. Prints median and p95 time per call, points
per second, the ratio to OpenCV's ``triangulatePoints`` (same points, same process) and the
peak RSS. The rig is the thesis-like 800x600 rig (with lens distortion), so every method
includes the undistortion of the pixels; OpenCV's baseline does not undistort.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Callable

import cv2
import numpy as np

from handbridge.stereo import StereoRig, build_default_rig, build_thesis_rig


def _time(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), float(np.percentile(times, 95))


def _cases(
    rig: StereoRig, ul: np.ndarray, ur: np.ndarray, matrix: bool
) -> list[tuple[str, Callable[[], object]]]:
    """The timed calls; the first is the OpenCV baseline."""
    Pl, Pr = rig.projection_left, rig.projection_right
    rows: list[tuple[str, Callable[[], object]]] = [
        ("cv2.triangulatePoints", lambda: cv2.triangulatePoints(Pl, Pr, ul.T, ur.T)),
        ("triangulate optimal", lambda: rig.triangulate(ul, ur, "optimal")),
        ("triangulate linear", lambda: rig.triangulate(ul, ur, "linear")),
        ("triangulate midpoint", lambda: rig.triangulate(ul, ur, "midpoint")),
        ("epipolar_distance", lambda: rig.epipolar_distance(ul, ur)),
    ]
    if matrix:
        rows.append(("distance matrix NxN", lambda: rig.epipolar_distance_matrix(ul, ur)))
    return rows


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"{'rig':8s}{'what':22s}{'N':>7s}{'median':>11s}{'p95':>11s}{'Mpts/s':>9s}{'vs cv2':>8s}")
    for rig_name, rig in (("default", build_default_rig()), ("thesis", build_thesis_rig())):
        for n in (1, 100, 1000, 10000):
            z = rng.uniform(0.3, 1.5, n)
            X = np.stack([rng.uniform(-0.3, 0.3, n) * z, rng.uniform(-0.2, 0.2, n) * z, z], 1)
            ul, ur = rig.project(X)
            ul = ul + rng.normal(0, 0.5, ul.shape)
            ur = ur + rng.normal(0, 0.5, ur.shape)
            repeats = 200 if n <= 1000 else 30
            rows = _cases(rig, ul, ur, matrix=n <= 1000)
            base, _ = _time(rows[0][1], repeats)
            for name, fn in rows:
                med, p95 = _time(fn, repeats)
                print(
                    f"{rig_name:8s}{name:22s}{n:7d}{med * 1e6:9.1f}us{p95 * 1e6:9.1f}us"
                    f"{n / med / 1e6:9.2f}{med / base:8.2f}"
                )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {peak:.0f} MiB")


if __name__ == "__main__":
    main()
