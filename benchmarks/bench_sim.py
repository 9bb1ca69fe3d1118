"""Simulation speed: time per frame of `HandSimulation.step`, grasp quality, rendering.

Plain script: ``python benchmarks/bench_sim.py [--frames N]``. Prints tables with medians,
p95s, a ratio against a baseline run in the same process (bare ``mujoco.mj_step`` of the
same substeps for the step; the full 6-D hull, i.e. ``volume=True``, for the per-frame
epsilon), the real-time factor, and the peak RSS. ``benchmarks/bench_quality.py`` has the
detailed grasp-quality tables. Frames are 1/30 s of simulated time at a 2 ms timestep (17 substeps).
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))

from handbridge.glbackend import select_gl_backend  # noqa: E402

select_gl_backend()

import mujoco  # noqa: E402

from handbridge.retarget import RobotHand  # noqa: E402
from handbridge.sim import HandSimulation, SimConfig, grasp_quality  # noqa: E402


def stats(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


def closing_targets(names: tuple[str, ...], limits: np.ndarray, t: float) -> dict[str, float]:
    """A smooth open-close cycle: every joint moves between 25% and 75% of its range."""
    phase = 0.5 - 0.25 * math.cos(2 * math.pi * t / 2.0)
    return {n: float(lo + (hi - lo) * phase) for n, (lo, hi) in zip(names, limits, strict=True)}


def bench_step(robot: RobotHand, scene: str, frames: int) -> tuple[float, float, float, float]:
    sim = HandSimulation(robot, scene)
    times = []
    for i in range(frames):
        cmd = closing_targets(sim.joint_names, sim.limits, i * sim.config.frame_time)
        t0 = time.perf_counter()
        sim.step(cmd)
        times.append(time.perf_counter() - t0)
    # Baseline: the bare physics of the same model and substeps, no mapping/contacts/quality.
    model, data = sim.model, mujoco.MjData(sim.model)
    base = []
    for _ in range(frames):
        t0 = time.perf_counter()
        mujoco.mj_step(model, data, nstep=sim.config.substeps)
        base.append(time.perf_counter() - t0)
    med, p95 = stats(times)
    return med, p95, med / stats(base)[0], sim.config.frame_time * 1e3 / med


def bench_quality(
    reps: int, rng: np.random.Generator
) -> list[tuple[int, float, float, float, float]]:
    """Per k: epsilon alone (median, p95) and the full hull (median, p95) [ms]."""
    rows = []
    grasp_quality([[0, 0, 0.04]] * 4, [[0, 0, -1]] * 4, 0.5, np.zeros(3), 0.04, volume=False)
    for k in (4, 8, 12, 16, 20):
        fast, full = [], []
        for _ in range(reps):
            d = rng.normal(size=(k, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            t0 = time.perf_counter()
            grasp_quality(0.04 * d, -d, 0.5, np.zeros(3), 0.04, volume=False)
            t1 = time.perf_counter()
            grasp_quality(0.04 * d, -d, 0.5, np.zeros(3), 0.04, volume=True)
            fast.append(t1 - t0)
            full.append(time.perf_counter() - t1)
        rows.append((k, *stats(fast), *stats(full)))
    return rows


def bench_grasp_frame(robot: RobotHand, frames: int) -> tuple[float, float, int, float]:
    s = math.sqrt(0.5)
    sim = HandSimulation(
        robot, "cylinder", SimConfig(object_pose=(-0.02, 0, 0.643, s, -s, 0.0, 0.0))
    )
    closed = {"thj0": 1.4, "thj1": 0.6, "thj2": 0.8, "thj3": 0.8}
    for f in ("ff", "mf", "rf"):
        closed |= {f + "j0": 0.0, f + "j1": 1.2, f + "j2": 1.2, f + "j3": 1.0}
    for i in range(40):
        state = sim.step({k: min(1.0, i / 30) * v for k, v in closed.items()})
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        state = sim.step()
        times.append(time.perf_counter() - t0)
    return (*stats(times), state.num_contacts, state.grasp_epsilon)


def bench_render(robot: RobotHand, reps: int) -> tuple[float, float]:
    with HandSimulation(robot, "mug") as sim:
        sim.render(640, 480)
        samples = []
        for _ in range(reps):
            t0 = time.perf_counter()
            sim.render(640, 480)
            samples.append(time.perf_counter() - t0)
    return stats(samples)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frames per measurement")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    hands = {n: RobotHand.load(n) for n in ("wonik_allegro", "shadow_hand", "leap_hand")}

    print("step(command): one 1/30 s frame = 17 x 2 ms physics steps (500 Hz)")
    print(f"{'robot':<15}{'scene':<10}{'median ms':>10}{'p95 ms':>9}{'x bare':>8}{'RT factor':>11}")
    for name, robot in hands.items():
        for scene in ("empty", "mug"):
            med, p95, ratio, rt = bench_step(robot, scene, args.frames)
            print(f"{name:<15}{scene:<10}{med:>10.2f}{p95:>9.2f}{ratio:>8.2f}{rt:>10.1f}x")

    print("\ngrasp_quality on a sphere (8 edges per contact): epsilon per frame vs full hull")
    print(
        f"{'contacts':>8}{'eps med ms':>11}{'p95':>8}{'hull med ms':>12}{'p95':>8}{'x faster':>9}"
    )
    rows = bench_quality(max(5, args.frames // 10), rng)
    for k, med, p95, hmed, hp95 in rows:
        print(f"{k:>8}{med:>11.3f}{p95:>8.3f}{hmed:>12.2f}{hp95:>8.2f}{hmed / med:>9.0f}")

    med, p95, ncon, eps = bench_grasp_frame(hands["wonik_allegro"], max(10, args.frames // 3))
    print(
        f"\nAllegro holding a cylinder: {med:.2f} ms median, {p95:.2f} ms p95 per frame "
        f"({ncon} contacts, epsilon {eps:.3f}, per-frame quality on)"
    )

    med, p95 = bench_render(hands["wonik_allegro"], max(5, args.frames // 10))
    print(
        f"render 640x480 (no shadows, no MSAA, MUJOCO_GL={os.environ.get('MUJOCO_GL')}): "
        f"{med:.1f} ms median, {p95:.1f} ms p95"
    )

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS: {rss:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
