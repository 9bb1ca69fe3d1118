"""Two robot hands from two human hands: safety within and between the hands, and speed.

The real keypoints (621 frames of one right hand) drive the right robot; their mirror
(x -> -x in the hand frame) drives the left robot, its wrist the mirror image of the
right's in the plane between them (`handbridge.retarget.pair.facing_wrists`):

- ``beside``: palms toward the cameras, wrists 0.25 m apart, still;
- ``touch``: palms toward each other, the wrists sweeping from 0.30 m apart to 0 (the
  human hands pressed into each other, the robots commanded into each other) and back.

Per robot pair and placement: frames outside the joint limits, the deepest penetration
within each hand and between the hands of the commands sent (measured by MuJoCo's
collision detection on a model of the pair of its own, not by what the commands say),
frames deeper than 1 mm, frames the pair guard backed off; the wall time of the pair's
retargeting per frame against one right hand alone in the same process (ratio); the
pair simulation's step (both hands on floating bases in the table scene) and the deepest
penetration between and within its simulated hands, and retarget +
simulate per frame (p95; the perception of two hands is not in it); and the same as CPU
time of the benchmark's thread (`time.thread_time`), which a loaded machine inflates
far less than wall time.

The second table runs the whole two-hand loop (`handbridge.pipeline_bimanual`) on
bimanual renders (each sequence, seeds 0 and 1 or ``--render-seeds``): frames each hand
was tracked, limit violations and penetrations of the commands sent (judged as above),
and the stage times: tracking, the robot side (IK + retarget + safety + pair guard; wall,
and CPU time of the loop's thread less what the tracker and the simulation took of it),
the pair simulation (wall and CPU), the latency from frame arrival to the pair command
(p95), and the process CPU time of a whole frame (every stage, all threads; the source's
rendering not included); then the same pooled over all renders.

    MENAGERIE_ROOT=../shared/menagerie python benchmarks/bench_bimanual_robots.py \
        [--frames N] [--pairs allegro,shadow,leap,shadow+allegro] [--renders FRAMES]
        [--render-seeds 0,1]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
DATA = REPO.parent / "shared" / "data" / "human_hand_keypoints_right.npy"
MENAGERIE = REPO.parent / "shared" / "menagerie"
TOL = 1e-3


def _stats(x: list[float]) -> tuple[float, float]:
    a = np.asarray(x) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


def run_case(pair: str, placement: str, kp2: np.ndarray, wrists: np.ndarray) -> dict:
    from handbridge.retarget import build_retargeter
    from handbridge.retarget.pair import PairRetargeter, pair_configs
    from handbridge.retarget.pair_guard import PairGuard
    from handbridge.sim import SimConfig
    from handbridge.sim.base import matrix_from_pose7
    from handbridge.sim.pair import PairSimulation

    right, _, left = pair.partition("+")
    configs = pair_configs(right, left or None)
    pr = PairRetargeter(configs)
    single = build_retargeter(configs[1])  # the baseline: the right hand alone
    judge = PairGuard(pr.robots, configs[1].safety)  # a model of its own
    pr.reset(wrists[0])
    sim = PairSimulation(
        pr.robots,
        np.stack([matrix_from_pose7(r) for r in pr.roots]),
        "table",
        SimConfig(),
        [c.name for c in configs],
    )
    t_pair, t_one, t_sim, t_e2e = [], [], [], []
    c_one, c_e2e = [], []  # CPU time of this thread [s]: what the load does not inflate
    within, between, limits, backoff, sim_between, sim_within = [], [], 0, 0, [], []
    cpu = time.thread_time
    for i in range(len(kp2)):
        t0, u0 = time.perf_counter(), cpu()
        single.retarget(kp2[i, 1], None, i)
        t1, u1 = time.perf_counter(), cpu()
        cmd = pr.retarget(kp2[i], wrists[i], None, i)
        t2 = time.perf_counter()
        state = sim.step(cmd)
        t3, u3 = time.perf_counter(), cpu()
        c_one.append(u1 - u0)
        c_e2e.append(u3 - u1)
        t_one.append(t1 - t0)
        t_pair.append(t2 - t1)
        t_sim.append(t3 - t2)
        t_e2e.append(t3 - t1)
        q = [c.q for c in cmd.commands]
        pen = judge.penetration(q, np.stack([c.base_pose for c in cmd.commands]))
        within.append(float(pen.within.max()))
        between.append(pen.between)
        limits += not judge.within_limits(q)
        backoff += bool(cmd.pair_backoff.any())
        sim_between.append(state.between)
        sim_within.append(float(np.max(state.within)))
    sim.close()
    w, b = np.asarray(within), np.asarray(between)
    return {
        "pair": pair,
        "placement": placement,
        "frames": len(kp2),
        "limit_violations": limits,
        "within_max_mm": float(w.max() * 1e3),
        "within_frames_gt_1mm": int((w > TOL).sum()),
        "between_max_mm": float(b.max() * 1e3),
        "between_frames_gt_1mm": int((b > TOL).sum()),
        "pair_backoff_frames": backoff,
        "one": _stats(t_one),
        "pair_t": _stats(t_pair),
        "sim": _stats(t_sim),
        "e2e": _stats(t_e2e),
        "cpu_one": _stats(c_one),
        "cpu_e2e": _stats(c_e2e),
        "sim_between_max_mm": float(np.max(sim_between) * 1e3),
        "sim_within_max_mm": float(np.max(sim_within) * 1e3),
    }


def run_renders(frames: int, pair: str, seeds: tuple[int, ...] = (0, 1)) -> list[dict]:
    from handbridge.pipeline_bimanual import BimanualLoop, BimanualLoopConfig
    from handbridge.render.bimanual import BimanualSource
    from handbridge.render.bimanual_sequences import BIMANUAL_SEQUENCES
    from handbridge.retarget.pair_guard import PairGuard

    right, _, left = pair.partition("+")
    loop = BimanualLoop(BimanualLoopConfig(robot=right, robot_left=left or None))
    judge = PairGuard(loop.pair.robots, loop.pair.guard.settings)
    inside = {"track": 0.0, "sim": 0.0}  # this thread's CPU time [s] in each, this frame

    def counted(fn: Any, key: str) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            c0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                inside[key] += time.thread_time() - c0

        return wrapper

    loop.tracker.observe = counted(loop.tracker.observe, "track")  # type: ignore[method-assign]
    if loop.simulation is not None:
        loop.simulation.step = counted(loop.simulation.step, "sim")  # type: ignore[method-assign]
    # warm-up, not measured: the first frames load compiled kernels and caches
    loop.reset()
    warm = BimanualSource(sequence=BIMANUAL_SEQUENCES[0], frames=3, seed=999, rig=loop.rig)
    for _ in loop.pipeline(warm).run():
        pass
    rows = []
    for sequence in BIMANUAL_SEQUENCES:
        for seed in seeds:
            loop.reset()
            source = BimanualSource(sequence=sequence, frames=frames, seed=seed, rig=loop.rig)
            pipe = loop.pipeline(source)
            worst, sim_worst, limits, tracked = 0.0, 0.0, 0, [0, 0]
            robot_side, cpu, robot_cpu, sim_cpu = [], [], [], []
            for frame in source:
                c0, u0 = time.process_time(), time.thread_time()
                inside.update(track=0.0, sim=0.0)
                r = pipe.step(frame, time.perf_counter())
                cpu.append(time.process_time() - c0)
                robot_cpu.append(time.thread_time() - u0 - inside["track"] - inside["sim"])
                sim_cpu.append(inside["sim"])
                q = [c.q for c in r.command.commands]
                roots = np.stack([c.base_pose for c in r.command.commands])
                worst = max(worst, judge.penetration(q, roots).deepest)
                if r.state is not None:
                    sim_worst = max(sim_worst, r.state.between, float(np.max(r.state.within)))
                limits += not judge.within_limits(q)
                for h in range(2):
                    tracked[h] += r.safety[h] == "tracking"
                t = r.timings
                robot_side.append(t["ik"] + t["retarget"] + t["safety"])
            source.close()
            summ = pipe.summary()
            rows.append(
                {
                    "sequence": sequence,
                    "seed": seed,
                    "frames": pipe.frames,
                    "tracked": tracked,
                    "limits": limits,
                    "worst_mm": worst * 1e3,
                    "sim_worst_mm": sim_worst * 1e3,
                    "track": (summ["track"].median * 1e3, summ["track"].p95 * 1e3),
                    "robot": _stats(robot_side),
                    "sim": (summ["sim"].median * 1e3, summ["sim"].p95 * 1e3),
                    "latency_p95": summ["latency"].p95 * 1e3,
                    "cpu": _stats(cpu),
                    "robot_cpu": _stats(robot_cpu),
                    "sim_cpu": _stats(sim_cpu),
                    "robot_all": robot_side,
                    "robot_cpu_all": robot_cpu,
                    "sim_all": [float(x) for x in pipe.times.values("sim")],
                    "sim_cpu_all": sim_cpu,
                    "latency_all": [float(x) for x in pipe.times.values("latency")],
                    "cpu_all": cpu,
                }
            )
            print(f"  done {sequence} seed {seed}", file=sys.stderr)
    loop.close()
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None, help="first N frames (all: 621)")
    parser.add_argument("--pairs", default="allegro,shadow,leap,shadow+allegro")
    parser.add_argument(
        "--renders", type=int, default=0, help="frames per bimanual render (0: skip them)"
    )
    parser.add_argument("--render-pair", default="allegro", help="robot pair on the renders")
    parser.add_argument(
        "--render-seeds", default="0,1", help="comma list of render seeds (each sequence)"
    )
    args = parser.parse_args()
    if MENAGERIE.is_dir():
        os.environ.setdefault("MENAGERIE_ROOT", str(MENAGERIE))
    if not DATA.is_file():
        print(f"bench_bimanual_robots: needs {DATA}")
        return 0
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.retarget.pair import MIRROR, check_pair_keypoints, facing_wrists

    kp = np.load(DATA)[: args.frames]
    kp2 = check_pair_keypoints(np.stack([kp @ MIRROR, kp], axis=1))
    n = len(kp2)
    placements = {
        "beside": facing_wrists(np.full(n, 0.25)),
        "touch": facing_wrists(0.30 * np.abs(np.linspace(-1.0, 1.0, n)), palms="each_other"),
    }
    load = os.getloadavg()[0]
    print(f"bimanual robots: {n} frames, load average {load:.1f} on {os.cpu_count()} cores")
    rows = []
    for pair in [p for p in args.pairs.split(",") if p]:  # --pairs "": renders only
        for name, wrists in placements.items():
            rows.append(run_case(pair, name, kp2, wrists))
            r = rows[-1]
            print(f"  done {pair} {name}", file=sys.stderr)
    print(
        "| pair (right+left) | placement | limit viol. | within max [mm] (>1 mm frames) | "
        "between max [mm] (>1 mm frames) | pair back-offs | one hand med/p95 [ms] | "
        "pair med/p95 [ms] | ratio med | sim pair med/p95 [ms] | retarget+sim p95 [ms] | "
        "sim contact between / within max [mm] | CPU one hand med/p95 [ms] | "
        "CPU retarget+sim pair med/p95 [ms] |"
    )
    print("|" + "---|" * 14)
    for r in rows:
        print(
            f"| {r['pair']} | {r['placement']} | {r['limit_violations']} | "
            f"{r['within_max_mm']:.3f} ({r['within_frames_gt_1mm']}) | "
            f"{r['between_max_mm']:.3f} ({r['between_frames_gt_1mm']}) | "
            f"{r['pair_backoff_frames']} | {r['one'][0]:.2f} / {r['one'][1]:.2f} | "
            f"{r['pair_t'][0]:.2f} / {r['pair_t'][1]:.2f} | "
            f"{r['pair_t'][0] / r['one'][0]:.2f} | {r['sim'][0]:.2f} / {r['sim'][1]:.2f} | "
            f"{r['e2e'][1]:.2f} | {r['sim_between_max_mm']:.2f} / {r['sim_within_max_mm']:.2f} | "
            f"{r['cpu_one'][0]:.2f} / {r['cpu_one'][1]:.2f} | "
            f"{r['cpu_e2e'][0]:.2f} / {r['cpu_e2e'][1]:.2f} |"
        )
    if args.renders:
        seeds = tuple(int(x) for x in args.render_seeds.split(",") if x.strip())
        rows = run_renders(args.renders, args.render_pair, seeds)
        print(
            f"\ntwo-hand loop on bimanual renders ({args.render_pair} pair, {args.renders} frames)"
        )
        print(
            "| sequence | seed | frames | tracked L/R | limit viol. | max penetration [mm] | "
            "sim max penetration [mm] | "
            "track med/p95 [ms] | IK+retarget+safety med/p95 [ms] | robot side CPU med/p95 "
            "[ms] | sim med/p95 [ms] | sim CPU med/p95 [ms] | latency p95 [ms] | "
            "CPU per frame med/p95 [ms] |"
        )
        print("|" + "---|" * 14)
        for r in rows:
            print(
                f"| {r['sequence']} | {r['seed']} | {r['frames']} | {r['tracked'][0]}/"
                f"{r['tracked'][1]} | {r['limits']} | {r['worst_mm']:.3f} | "
                f"{r['sim_worst_mm']:.2f} | "
                f"{r['track'][0]:.1f} / {r['track'][1]:.1f} | {r['robot'][0]:.2f} / "
                f"{r['robot'][1]:.2f} | {r['robot_cpu'][0]:.2f} / {r['robot_cpu'][1]:.2f} | "
                f"{r['sim'][0]:.2f} / {r['sim'][1]:.2f} | "
                f"{r['sim_cpu'][0]:.2f} / {r['sim_cpu'][1]:.2f} | "
                f"{r['latency_p95']:.1f} | {r['cpu'][0]:.1f} / {r['cpu'][1]:.1f} |"
            )

        def pooled(key: str) -> str:
            values = [v for r in rows for v in r[key]]
            med, p95 = _stats(values)
            return f"{med:.2f} / {p95:.2f}"

        print(
            f"\nall renders pooled ({sum(r['frames'] for r in rows)} frames), med / p95 [ms]: "
            f"robot side wall {pooled('robot_all')}, CPU {pooled('robot_cpu_all')}; "
            f"sim wall {pooled('sim_all')}, CPU {pooled('sim_cpu_all')}; latency (frame "
            f"arrival to pair command) {pooled('latency_all')}; process CPU per frame "
            f"{pooled('cpu_all')}; limit violations {sum(r['limits'] for r in rows)}, "
            f"deepest {max(r['worst_mm'] for r in rows):.3f} mm (simulated hands "
            f"{max(r['sim_worst_mm'] for r in rows):.2f} mm)"
        )
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
