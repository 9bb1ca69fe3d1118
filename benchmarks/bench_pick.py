"""Pick and lift, closed loop and from ground truth, over objects x robots x seeds.

Each run plays the synthetic ``pick_and_lift`` sequence (9 s at 15 fps) through the loop
and scores it with `handbridge.sim.pick.PickScorer`:

- ``closed``: render -> track -> human IK -> retarget + wrist -> simulate;
- ``truth``: the tracker bypassed: the rendered ground-truth pose (wrist in the left camera
  frame, joint angles) goes straight to the retargeter and the wrist (no images rendered).

It prints one row per run (lifted, lift, epsilon, wrist errors out of contact, deepest
penetrations), the lifted rate per mode, and the latency the floating base adds: the
wrist stage (map + limits) and a simulation frame with and without the floating base,
timed in this process. Seeds default to 101.. (the tests use 0-7).

    python benchmarks/bench_pick.py                       # 3 objects x 3 robots x 1 seed
    python benchmarks/bench_pick.py --seeds 2 --modes truth --robots allegro
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from handbridge.glbackend import select_gl_backend

select_gl_backend()

from handbridge.pipeline import LoopConfig, build_loop, use_checkout_models  # noqa: E402
from handbridge.stereo import StereoFrame  # noqa: E402

MARGIN_MM = 1.0
"""[mm] the simulation's contact margin (`SimConfig.contact_margin`), the acceptance's
bound on penetration."""

SEED0 = 101
"""First seed of the benchmark (the tests use seeds 0-7)."""


class _Snapshots:
    """Saves the robot panel at the grasp, lift, hold and release (a sink, for looking)."""

    TIMES = (2.4, 3.2, 4.4, 5.6, 7.2)

    def __init__(self, simulation: Any, stem: Path) -> None:
        self.simulation = simulation
        self.stem = stem
        self.images: list[np.ndarray] = []

    def consume(self, result: Any) -> None:
        if any(abs(result.t - t) < 0.5 / 15 for t in self.TIMES):
            self.images.append(
                np.vstack(
                    [self.simulation.render(320, 240), self.simulation.render(320, 240, "top")]
                )
            )

    def close(self) -> None:
        import cv2

        if self.images:
            cv2.imwrite(str(self.stem), np.hstack(self.images)[:, :, ::-1])


class _TruthFeed:
    """The tracker bypass: a source of blank frames whose ground-truth pose the ``solve``
    of the same object returns (sampled from the motion, nothing rendered)."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.pose: Any = None

    def __len__(self) -> int:
        return len(self.source)

    def __iter__(self) -> Any:
        from handbridge.hand import HandPose

        src = self.source
        blank = np.zeros((2, 2, 3), np.uint8)
        for i in range(src.config.frames):
            t = float(src.times_left[i])
            s = src.motion.sample([t])
            pose = HandPose(src.config.side, s.wrist_poses[0], s.angles[0])
            self.pose = pose.with_wrist_pose(src.world_to_left @ s.wrist_poses[0])
            yield StereoFrame(blank, blank, t, t, i)

    def observe(self, frame: Any) -> Any:
        return frame

    def solve(self, observation: Any) -> Any:
        return self.pose

    def model(self, side: str) -> Any:
        return self.source.hand_model


def pick_loop(robot: str, obj: str, seed: int) -> tuple[Any, Any]:
    """The synthetic source and the built loop of one pick run, the robot placed."""
    from handbridge.render.source import SyntheticSource
    from handbridge.scenarios import object_start, pick_setup, place_robot

    pick = pick_setup("pick_and_lift", obj, robot, "right")
    if pick is None:  # pick_and_lift always has one; this narrows the type
        raise RuntimeError("pick_and_lift has no pick setup")
    source = SyntheticSource(
        sequence="pick_and_lift", frames=135, pick=pick.script, seed=seed, masks=False
    )
    ws = pick.workspace
    config = LoopConfig(
        robot=robot,
        scene=obj,
        object_pose=object_start(source, ws),
        frame_time=1.0 / source.config.fps,
    )
    config = dataclasses.replace(config, wrist=dataclasses.replace(config.wrist, workspace=ws))
    loop = build_loop(config, source.rig)
    place_robot(loop, source)
    return source, loop


def run(robot: str, obj: str, seed: int, mode: str, video: Path | None = None) -> dict:
    """One pick run; its scores and timings."""
    from handbridge.pipeline import Pipeline
    from handbridge.sim.pick import PickScorer

    source, loop = pick_loop(robot, obj, seed)
    scorer = PickScorer(loop.simulation, loop.wrist.mapper)
    sinks: list[Any] = [scorer]
    if video is not None:
        sinks.append(_Snapshots(loop.simulation, video))
    if mode == "truth":
        feed = _TruthFeed(source)
        pipe = Pipeline(
            feed, feed, feed, loop.retargeter, loop.simulation, sinks,
            safety=loop.config.safety, robot=loop.robot, wrist=loop.wrist, grasp=loop.grasp,
        )  # fmt: skip
    else:
        pipe = loop.pipeline(source, sinks)
    t0 = time.perf_counter()
    report = pipe.run_all()
    wall = time.perf_counter() - t0
    loop.close()
    source.close()
    out = scorer.summary().as_dict()
    stages = {s.stage: s.median for s in report.stages}
    out.update(robot=robot, object=obj, seed=seed, mode=mode, wall_s=wall, stages=stages)
    return out


def latency(robot: str, frames: int = 100, repeats: int = 5) -> dict[str, float]:
    """Median cost [s] of process CPU time (the machine is shared) per frame of the wrist
    stage (it adds to the frame -> command latency) and of a simulation frame with a fixed
    and with a floating base (it comes after the command), the hand in the air; and of a
    floating-base frame near the object (``near``: its physics steps split, see
    `handbridge.sim.refine`).

    The fixed hand is mounted where the floating one starts and is held (the target of the
    wrist's mean pose), so the two frames differ only by the base: the same scene, pose,
    joint targets and contacts. The stages are timed in one process, interleaved frame by
    frame (the simulations in a rotating order), over ``repeats`` runs of ``frames``
    frames (each from a reset, its first `_WARMUP` frames not counted); each figure is the
    median over the runs of a run's median (``_p95``: the 95th percentile of all frames).
    """
    from handbridge.retarget.registry import config_for
    from handbridge.retarget.teleop_safety import WristFollower
    from handbridge.retarget.workspace import wrist_mapper
    from handbridge.sim import HandSimulation, SimConfig
    from handbridge.sim.refine import RefineConfig

    config = config_for(robot, "right")
    hand = config.build_robot()

    def wrist_at(t: float) -> np.ndarray:
        """The human wrist (left camera frame) at time ``t`` [s]: small circles in the air."""
        w = np.eye(4)
        w[:3, 3] = (0.06 + 0.03 * math.sin(t), _WRIST_HEIGHT, 0.55 + 0.02 * math.cos(t))
        return w

    start = wrist_mapper(None, config, hand).target(wrist_at(math.pi / 2))
    mount = tuple(map(tuple, start.tolist()))
    sims = {
        base: HandSimulation(hand, "cylinder", SimConfig(base=base, mount=mount))
        for base in ("fixed", "floating")
    }
    # Always "near" (any gap): the cost of a frame whose steps are split.
    near = SimConfig(base="floating", mount=mount, refine=RefineConfig(distance=10.0))
    sims["near"] = HandSimulation(hand, "cylinder", near)
    names = sims["fixed"].joint_names
    command = dict(zip(names, sims["fixed"].limits.mean(axis=1), strict=True))
    order = list(sims)
    runs: dict[str, list[list[float]]] = {k: [] for k in ("wrist", *order)}
    for _ in range(repeats):
        for sim in sims.values():
            sim.reset()
        follower = WristFollower(wrist_mapper(None, config, hand), start)
        times: dict[str, list[float]] = {k: [] for k in runs}
        for k in range(_WARMUP + frames):
            t = math.pi / 2 + k / 30.0
            wrist = wrist_at(t)
            t0 = time.process_time()
            out = follower.step(wrist, t)
            times["wrist"].append(time.process_time() - t0)
            for j in range(len(order)):
                base = order[(k + j) % len(order)]
                sim = sims[base]
                t0 = time.process_time()
                if sim.floating:
                    sim.set_base_target(out.pose)
                sim.step(command)
                times[base].append(time.process_time() - t0)
        for key, v in times.items():
            runs[key].append(v[_WARMUP:])
    out: dict[str, float] = {}
    for key, v in runs.items():
        out[key] = float(np.median([np.median(r) for r in v]))
        out[key + "_p95"] = float(np.percentile(np.concatenate(v), 95))
    return out


_WARMUP = 5
"""Frames of each `latency` run not timed (first calls fill caches)."""

_WRIST_HEIGHT = -0.05
"""[m] the human wrist's y in the left camera frame in `latency` (y points down): 5 cm above
the workspace centre, so every robot's hand is clear of the table and the object."""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--robots", default="allegro,shadow,leap")
    p.add_argument("--objects", default="cube,cylinder,sphere,mug")
    p.add_argument("--seeds", type=int, default=1, help="how many seeds, from --seed0 on")
    p.add_argument("--seed0", type=int, default=SEED0, help=f"the first seed (default {SEED0})")
    p.add_argument("--modes", default="closed,truth")
    p.add_argument("--snapshots", type=Path, default=None, help="folder for robot pictures")
    p.add_argument("--json", type=Path, default=None, help="write every row as JSON here")
    p.add_argument("--latency-only", action="store_true", help="only the latency table")
    args = p.parse_args(argv)
    use_checkout_models()
    rows = []
    header = (
        f"{'mode':<7}{'robot':<8}{'object':<9}{'seed':>5}{'lifted':>7}{'lift cm':>8}"
        f"{'eps med':>8}{'wrist mm':>9}{'deg':>6}{'true mm':>8}{'deg':>6}"
        f"{'pen r-o':>8}{'r-tab':>6}{'o-tab':>6}{'held':>5}{'s':>6}"
    )
    print(header)
    for mode in [] if args.latency_only else args.modes.split(","):
        for robot in args.robots.split(","):
            for obj in args.objects.split(","):
                for k in range(args.seeds):
                    seed = args.seed0 + k
                    video = None
                    if args.snapshots is not None:
                        args.snapshots.mkdir(parents=True, exist_ok=True)
                        video = args.snapshots / f"{mode}_{robot}_{obj}_{seed}.png"
                    r = run(robot, obj, seed, mode, video)
                    rows.append(r)
                    pen = r["max_penetration_mm"]
                    print(
                        f"{mode:<7}{robot:<8}{obj:<9}{seed:>5}{'yes' if r['lifted'] else 'no':>7}"
                        f"{r['object_lift_m'] * 100:>8.1f}{r['grasp_epsilon_median']:>8.3f}"
                        f"{r['wrist_error_mm']:>9.1f}{r['wrist_error_deg']:>6.2f}"
                        f"{r['wrist_truth_error_mm']:>8.1f}{r['wrist_truth_error_deg']:>6.2f}"
                        f"{pen['robot_object']:>8.1f}{pen['robot_scene']:>6.1f}"
                        f"{pen['object_scene']:>6.1f}{r['held_frames']:>5}{r['wall_s']:>6.0f}",
                        flush=True,
                    )
    print()
    for mode in [] if args.latency_only else args.modes.split(","):
        sel = [r for r in rows if r["mode"] == mode]
        lifted = sum(r["lifted"] for r in sel)
        wrist = [r["wrist_error_mm"] for r in sel if math.isfinite(r["wrist_error_mm"])]
        deg = [r["wrist_error_deg"] for r in sel if math.isfinite(r["wrist_error_deg"])]
        good = sum(r["lifted"] and r["grasp_epsilon_median"] > 0 for r in sel)
        pen = {
            k: max((r["max_penetration_mm"][k] for r in sel), default=math.nan)
            for k in ("robot_object", "object_scene")
        }
        print(
            f"{mode}: lifted with epsilon > 0 while held {good}/{len(sel)}; deepest "
            f"penetration robot-object {pen['robot_object']:.1f} mm, object-table "
            f"{pen['object_scene']:.1f} mm (contact margin {MARGIN_MM:.0f} mm)"
        )
        print(
            f"{mode}: lifted {lifted}/{len(sel)} ({100 * lifted / max(len(sel), 1):.0f} %); "
            f"wrist following median of run medians {np.median(wrist):.2f} mm / "
            f"{np.median(deg):.2f} deg"
        )
    print()
    print(f"{'latency per frame (CPU)':<34}{'median ms':>10}{'p95 ms':>9}{'ratio':>7}")
    for robot in args.robots.split(","):
        lat = latency(robot)
        for key, label in (
            ("wrist", "wrist stage (map + limits)"),
            ("fixed", "sim frame, fixed base"),
            ("floating", "sim frame, floating base"),
            ("near", "sim frame, near the object"),
        ):
            ratio = lat[key] / lat["fixed"]
            print(
                f"{robot + ': ' + label:<34}{lat[key] * 1e3:>10.3f}{lat[key + '_p95'] * 1e3:>9.3f}"
                f"{ratio:>7.2f}"
            )
        added = lat["wrist"] + lat["floating"] - lat["fixed"]
        print(f"{robot + ': added by the floating base':<34}{added * 1e3:>10.3f}")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
