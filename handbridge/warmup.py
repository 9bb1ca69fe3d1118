"""Compile handbridge's numba kernels ahead of the first run (``python -m handbridge.warmup``).

The per-frame kernels (`handbridge.jit`) compile on their first call and are cached on
disk, so only the first process after an install pays for it: about a minute of CPU on
a 2-core machine, which would otherwise land on the first frames of the first demo or
teleoperation. ``bash .ci/setup`` runs this module once after installing; running it
again is cheap (everything loads from the cache).

Two worker processes share the work, each driving real stages on a few frames so every
kernel is compiled with the argument types it gets in use:

- ``perception``: the stereo tracker (skin, contours, fingertips, DTW matching,
  triangulation, palm, Kalman filters, the silhouette model fit) on rendered frames of
  a grasp, where the fit runs cold and warm;
- ``robot``: the closed-form hand IK (one hand and batched), the fingertip retargeter
  (its per-finger search and its QP) with its collision checks on each shipped right-hand
  robot, the simulation and the grasp-quality search.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

TASKS = ("perception", "robot")
"""The warm-up tasks, one worker process each."""


def _perception(frames: int) -> float:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import SyntheticSource
    from handbridge.stereo import default_rig
    from handbridge.vision.tracker import HandTracker, TrackerConfig

    t0 = time.perf_counter()
    rig = default_rig()
    source = SyntheticSource(sequence="pinch_grasp", frames=frames, masks=False)
    tracker = HandTracker(rig, TrackerConfig())
    for frame in source:
        tracker.observe(frame.without_truth())
    source.close()
    return time.perf_counter() - t0


def _robot(frames: int) -> float:
    from handbridge.hand import TIP_INDICES, HandModel, random_rigid_transforms
    from handbridge.pipeline import LoopConfig, build_loop

    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    model = HandModel.default()
    wrists = random_rigid_transforms(rng, frames)
    poses = [model.random_pose(rng, wrist) for wrist in wrists]
    tips = np.array([model.forward(p)[list(TIP_INDICES)] for p in poses])
    for k in range(frames):  # one hand at a time, then batched
        model.inverse(tips[k], wrists[k])
    model.inverse_batch(tips, wrists)
    for robot in ("allegro", "shadow", "leap"):
        loop = build_loop(LoopConfig(robot=robot, simulate=robot == "allegro", scene="cylinder"))
        for k, pose in enumerate(poses):
            command = loop.retargeter.retarget(np.asarray(model.forward_hand(pose.angles)), k / 30)
            if loop.simulation is not None:
                loop.simulation.step(command.as_dict())
        loop.close()
    # The QP path on every finger (the finger search hands it only fingers that come too
    # close, which random poses may not): its compiled Jacobian, QP terms and bounds.
    from handbridge.retarget import build_retargeter, config_for

    cfg = config_for("allegro", "right")
    qp = build_retargeter(cfg.replace(ik=dataclasses.replace(cfg.ik, finger_search=False)))
    for k, pose in enumerate(poses[:5]):
        qp.retarget(np.asarray(model.forward_hand(pose.angles)), k / 30)
    from handbridge.sim.quality import grasp_quality, merge_contacts

    # contacts all round a ball (force closure): merging, cones and the epsilon search
    normals = rng.normal(size=(12, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = -0.03 * normals
    merged = merge_contacts(points, normals, 0.8, np.arange(12) % 6, 0.005)
    grasp_quality(merged.points, merged.normals, merged.mu, np.zeros(3), volume=False)
    return time.perf_counter() - t0


def _run(task: str, frames: int) -> tuple[str, float]:
    work = {"perception": _perception, "robot": _robot}[task]
    return task, work(frames)


def warm_up(frames: int = 6, workers: int = 2) -> dict[str, float]:
    """Compile every kernel (see the module docstring); seconds per task."""
    if workers < 1 or frames < 2:
        from handbridge.errors import ConfigError

        raise ConfigError(f"need workers >= 1 and frames >= 2, got {workers}, {frames}")
    # spawned, not forked: a fork of a process that already runs threads (renderers,
    # writers) can inherit a held lock and hang
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(_run, task, frames) for task in TASKS]
        return dict(f.result() for f in futures)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m handbridge.warmup", description=__doc__)
    parser.add_argument("--frames", type=int, default=6, help="frames per task")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    args = parser.parse_args(argv)
    from handbridge.pipeline import use_checkout_models

    use_checkout_models()  # robot models as the CLI finds them (MENAGERIE_ROOT)
    t0 = time.perf_counter()
    times = warm_up(args.frames, args.workers)
    parts = ", ".join(f"{task} {seconds:.0f} s" for task, seconds in times.items())
    print(f"handbridge: kernels compiled in {time.perf_counter() - t0:.0f} s ({parts})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
