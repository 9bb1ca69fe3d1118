"""Grasp-quality speed: the per-frame epsilon (expanding polytope) against the full hull.

Plain script: ``python benchmarks/bench_quality.py [--reps N]``. Three tables:

1. Distinct contacts (4, 8, 12, 16, 20) on a cylinder or a sphere, a fresh random grasp each
   repetition (seeded): the wrench points, the hull's facets, the expanding polytope's
   added wrenches and facets, the median and p95 time of each path, the ratio, and the
   largest epsilon difference between the two.
2. MuJoCo-like contact sets: k raw contacts reported as patches of 1-4 contacts within
   2 mm on one finger link (as MuJoCo reports box and mesh pairs), merged per link before
   the cones, the way `HandSimulation` does; time of merge + epsilon against the old path
   (merge + full hull).
3. The scripted Allegro cylinder grasp from the tests, in the simulation: the per-frame
   quality and the whole `step` with the default config against ``SimConfig(volume=True)``.

Every time is measured in this process, after a warm-up (the compiled kernels load from
numba's disk cache, or compile on the very first run). Times are the calling thread's CPU
time (``time.thread_time``: robust on a shared, loaded machine, where a 1 ms call is often
preempted) with the wall-clock median and p95 of the new path beside them. Peak RSS at
the end.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))

from scipy.spatial import ConvexHull  # noqa: E402

from handbridge.sim.epsilon import epsilon_search  # noqa: E402
from handbridge.sim.quality import (  # noqa: E402
    contact_wrenches,
    grasp_quality,
    merge_contacts,
    wrench_space_quality,
)

RADIUS = 0.03
"""Object radius [m] (torque scale)."""


def stats(samples: list[float]) -> tuple[float, float]:
    """(median, p95) in ms of samples in s."""
    a = np.asarray(samples) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


class Timer:
    """Wall and thread-CPU samples [s] of repeated calls."""

    def __init__(self) -> None:
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def __call__(self, fn: Callable[[], object]) -> object:
        w0, c0 = time.perf_counter(), time.thread_time()
        out = fn()
        self.cpu.append(time.thread_time() - c0)
        self.wall.append(time.perf_counter() - w0)
        return out


def surface_contacts(rng: np.random.Generator, k: int, shape: str) -> tuple[np.ndarray, ...]:
    """k contacts spread over a sphere or around a cylinder (axis z, |z| < 5 cm):
    points [m] and inward normals."""
    if shape == "sphere":
        d = rng.normal(size=(k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return RADIUS * d, -d
    t = rng.uniform(0, 2 * np.pi, k)
    radial = np.column_stack([np.cos(t), np.sin(t), np.zeros(k)])
    pts = RADIUS * radial + np.column_stack([np.zeros((k, 2)), rng.uniform(-0.05, 0.05, k)])
    return pts, -radial


def bench_distinct(reps: int, rng: np.random.Generator) -> None:
    print("1. k distinct contacts (8 edges each), a new random grasp per repetition, mu 0.5")
    print("   times in ms: CPU median (p95); wall median (p95) for the expanding polytope")
    print(
        f"{'k':>3}{'shape':>9}{'wrenches':>9}{'hull facets':>12}{'EPA pts':>8}{'EPA facets':>11}"
        f"{'hull cpu':>16}{'EPA cpu':>16}{'EPA wall':>16}{'x faster':>9}{'max |d eps|':>12}"
    )
    for k in (4, 8, 12, 16, 20):
        for shape in ("cylinder", "sphere"):
            hull, epa = Timer(), Timer()
            facets, added, poly, diff = [], [], [], 0.0
            for _ in range(reps):
                pts, nrm = surface_contacts(rng, k, shape)
                w = contact_wrenches(pts, nrm, 0.5, np.zeros(3), RADIUS)
                full = hull(lambda w=w: wrench_space_quality(w))
                fast = epa(lambda w=w: wrench_space_quality(w, volume=False))
                diff = max(diff, abs(full.epsilon - fast.epsilon))  # type: ignore[attr-defined]
                facets.append(len(ConvexHull(w).simplices))
                search = epsilon_search(w)
                added.append(search.points)
                poly.append(search.facets)
            print(
                f"{k:>3}{shape:>9}{8 * k:>9}{np.median(facets):>12.0f}{np.median(added):>8.0f}"
                f"{np.median(poly):>11.0f}{cell(hull.cpu, 1):>16}{cell(epa.cpu):>16}"
                f"{cell(epa.wall):>16}{stats(hull.cpu)[0] / stats(epa.cpu)[0]:>9.0f}{diff:>12.1e}"
            )


def cell(samples: list[float], digits: int = 3) -> str:
    """'median (p95)' in ms."""
    med, p95 = stats(samples)
    return f"{med:.{digits}f} ({p95:.{digits}f})"


def mujoco_like_contacts(
    rng: np.random.Generator, k: int, shape: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """k raw contacts as MuJoCo reports them: patches of 1-4 contacts within 2 mm, one
    patch per finger link; points [m], inward normals, link ids."""
    sizes: list[int] = []
    while sum(sizes) < k:
        sizes.append(int(min(rng.integers(1, 5), k - sum(sizes))))
    centres, normals = surface_contacts(rng, len(sizes), shape)
    link = np.repeat(np.arange(len(sizes)), sizes)
    pts = centres[link] + rng.uniform(-0.002, 0.002, size=(k, 3))
    nrm = normals[link] + rng.normal(scale=0.02, size=(k, 3))
    return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), link


def bench_mujoco_like(reps: int, rng: np.random.Generator) -> None:
    print("\n2. k raw MuJoCo-like contacts (patches of 1-4 per link), merged per link (5 mm)")
    print("   times in ms of merge + quality: CPU median (p95); wall median (p95) for the new")
    print(
        f"{'k':>3}{'shape':>9}{'merged':>7}{'old: hull cpu':>16}{'new: EPA cpu':>16}"
        f"{'new wall':>16}{'x faster':>9}{'max |d eps|':>12}"
    )
    for k in (4, 8, 12, 16, 20):
        for shape in ("cylinder", "sphere"):
            old, new = Timer(), Timer()
            merged_n, diff = [], 0.0
            for _ in range(reps):
                pts, nrm, link = mujoco_like_contacts(rng, k, shape)

                def quality(volume: bool, pts=pts, nrm=nrm, link=link):  # type: ignore[no-untyped-def]
                    m = merge_contacts(pts, nrm, 0.5, link, 0.005)
                    return grasp_quality(
                        m.points, m.normals, m.mu, np.zeros(3), RADIUS, volume=volume
                    )

                full = old(lambda quality=quality: quality(True))
                fast = new(lambda quality=quality: quality(False))
                merged_n.append(len(merge_contacts(pts, nrm, 0.5, link, 0.005).points))
                diff = max(diff, abs(full.epsilon - fast.epsilon))  # type: ignore[attr-defined]
            print(
                f"{k:>3}{shape:>9}{np.median(merged_n):>7.0f}{cell(old.cpu, 2):>16}"
                f"{cell(new.cpu):>16}{cell(new.wall):>16}"
                f"{stats(old.cpu)[0] / stats(new.cpu)[0]:>9.0f}{diff:>12.1e}"
            )


def bench_allegro(frames: int) -> None:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.retarget import RobotHand
    from handbridge.sim import HandSimulation, SimConfig

    robot = RobotHand.load("wonik_allegro")
    s = math.sqrt(0.5)
    closed = {"thj0": 1.4, "thj1": 0.6, "thj2": 0.8, "thj3": 0.8}
    for f in ("ff", "mf", "rf"):
        closed |= {f + "j0": 0.0, f + "j1": 1.2, f + "j2": 1.2, f + "j3": 1.0}
    print("\n3. Allegro closing on a cylinder (scripted grasp of the tests), per frame")
    print("   ms: quality alone (CPU median (p95)), whole step (CPU median (p95))")
    print(f"{'config':<20}{'quality cpu':>18}{'step cpu':>18}{'contacts':>9}  epsilon")
    rows = {}
    for label, volume in (("volume=True (old)", True), ("default (epsilon)", False)):
        sim = HandSimulation(
            robot, "cylinder", SimConfig(object_pose=(-0.02, 0, 0.643, s, -s, 0, 0), volume=volume)
        )
        for i in range(40):
            sim.step({k: min(1.0, i / 30) * v for k, v in closed.items()})
        quality, step = Timer(), Timer()
        for _ in range(frames):
            state = step(sim.step)
            quality(lambda sim=sim, v=volume: sim.grasp_quality(volume=v))
        rows[label] = (quality, step, state)
    for label, (quality, step, st) in rows.items():
        print(
            f"{label:<20}{cell(quality.cpu):>18}{cell(step.cpu, 2):>18}"
            f"{st.num_contacts:>9}  {st.grasp_epsilon:.6f}"  # type: ignore[attr-defined]
        )
    old, new = rows["volume=True (old)"][0], rows["default (epsilon)"][0]
    print(f"quality: {stats(old.cpu)[0] / stats(new.cpu)[0]:.0f}x faster per frame (CPU median)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=20, help="grasps per table row")
    parser.add_argument("--no-sim", action="store_true", help="skip the simulation table")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    warm = contact_wrenches(*surface_contacts(rng, 4, "sphere"), 0.5, np.zeros(3), RADIUS)
    wrench_space_quality(warm, volume=False)  # load or compile the kernels
    merge_contacts(np.zeros((2, 3)), [[0, 0, 1], [0, 0, 1]], 0.5, [0, 0], 0.005)
    bench_distinct(args.reps, rng)
    bench_mujoco_like(args.reps, rng)
    if not args.no_sim:
        bench_allegro(max(10, args.reps))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS: {rss:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
