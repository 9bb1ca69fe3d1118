"""handbridge fingertip retargeting side by side with dex-retargeting's vector retargeting.

Same frames (the 621 real frames of ../shared/data), same robot models (the dex-urdf URDFs
of ../shared/peers, loaded by MuJoCo for handbridge and by pinocchio for dex-retargeting),
same scaling (dex's stock teleop scaling factor, wrist/palm-origin vectors, no filters),
in one process on one core. For both methods the fingertip error is dex's own objective,
|p_tip(q) - p_origin(q) - scale * v_human| [mm], evaluated by MuJoCo forward kinematics
on the same model; penetration is measured by MuJoCo's collision detection on the same
model (body pairs already in contact at the zero pose, URDF mesh artefacts, excluded for
both). Both move the same joints. The error is also given over the frames where neither
output penetrates (the same frames for both: where both solve the same problem). Runs
only when ``dex_retargeting`` is importable (it also needs torch and six).

Then pinches, against dex-retargeting's DexPilot mode (its ``*_dexpilot.yml`` teleop
configs, on the same URDFs): exact synthetic approaches from the open hand to thumb-index
and thumb-middle pinches made with the human model
(`handbridge.retarget.pinch_poses`), both fed the same keypoints; the gap between the
thumb's and the finger's distal links (MuJoCo geom distance on the same model, median
over the frames where the human tips are within 2 cm), the deepest penetration between
any robot geoms, and the time per frame, in one run.

    python benchmarks/bench_retarget_vs_dex.py [IK_ITERATIONS_PER_FRAME (default: as shipped)]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import dataclasses
import resource
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # this checkout's handbridge, not an installed one
SHARED = REPO.parent / "shared"
URDF_DIR = SHARED / "peers" / "dex-urdf"
DATA = SHARED / "data" / "human_hand_keypoints_right.npy"
FINGER_OF_TIP = {4: "thumb", 8: "index", 12: "middle", 16: "ring", 20: "little"}
ROBOTS = {  # dex config, URDF, joints handbridge freezes, guard every pair (as shipped)
    "allegro": ("allegro_hand_right.yml", "allegro_hand/allegro_hand_right.urdf", (), False),
    # No joint frozen on Shadow: dex-retargeting moves its wrist (WRJ1, WRJ2) to fit the
    # palm-relative vectors, which are compared in the root frame; so does handbridge
    # here (its shipped config freezes the wrist: there targets are palm-relative).
    "shadow": ("shadow_hand_right.yml", "shadow_hand/shadow_hand_right.urdf", (), False),
    "leap": ("leap_hand_right.yml", "leap_hand/leap_hand_right.urdf", (), True),
}


class Pair(NamedTuple):
    """One robot set up for both libraries (see `setup`)."""

    dex: Any  # dex_retargeting SeqRetargeting
    mine: Any  # handbridge FingertipRetargeter
    tip_kp: np.ndarray  # (k,) human tip keypoint indices
    task_idx: np.ndarray  # dex's task keypoints
    origin_idx: np.ndarray  # dex's origin keypoints
    to_mine: np.ndarray  # dex joint order -> handbridge joint order
    error: Callable[[np.ndarray, np.ndarray], np.ndarray]  # (q, v) -> (k,) [m]
    excluded: int  # body pairs in contact at the zero pose, excluded for both


def setup(
    robot: str, iterations: int | None = None, freeze: tuple[str, ...] | None = None, **ik: Any
) -> Pair:
    """Both retargeters of ``robot`` (a key of `ROBOTS`) on the same URDF, same scaling.

    ``freeze`` replaces the joints `ROBOTS` freezes, ``ik`` overrides handbridge IK
    settings (for experiments; the benchmark uses neither).
    """
    import dex_retargeting
    import mujoco
    import yourdfpy
    from dex_retargeting.retargeting_config import RetargetingConfig

    from handbridge.retarget import build_retargeter, config_for, config_from_dict
    from handbridge.retarget.robot import RobotHand, SiteSpec, urdf_fixed_links

    RetargetingConfig.set_default_urdf_dir(str(URDF_DIR))
    cfg_dir = Path(dex_retargeting.__file__).parent / "configs" / "teleop"
    yml, urdf_rel, frozen, all_pairs = ROBOTS[robot]
    freeze = frozen if freeze is None else freeze
    urdf = URDF_DIR / urdf_rel
    dex_cfg = RetargetingConfig.load_from_file(cfg_dir / yml, override={"low_pass_alpha": -1})
    dex = dex_cfg.build()
    origin_idx, task_idx = (np.asarray(a) for a in dex_cfg.target_link_human_indices)
    origins, tasks = dex_cfg.target_origin_link_names, dex_cfg.target_task_link_names
    scale = float(dex_cfg.scaling_factor)
    tips = [(i, n) for i, n in zip(task_idx, tasks, strict=True) if i in FINGER_OF_TIP]
    origin = origins[0]

    fixed = urdf_fixed_links(urdf)
    hand = RobotHand.from_file(urdf, name=f"{robot}_urdf")
    hand, excluded = hand.exclude_resting_contacts()
    sites = [SiteSpec(f"tip_{FINGER_OF_TIP[i]}", fixed[n].parent, fixed[n].pos) for i, n in tips]
    hand = hand.with_sites(sites)
    # Guard like the shipped configs: each finger's links against the other fingers'
    # links, and the fingertips against the palm.
    groups = hand.finger_bodies([site.name for site in sites])
    pairs = [[list(a), [b for g in groups[i + 1 :] for b in g]] for i, a in enumerate(groups)]
    pairs = [p for p in pairs if p[1]]
    shared = hand.model.body(int(hand.model.body_parentid[hand.body_id(groups[0][-1])])).name
    if shared != "world":
        pairs.append([[g[0] for g in groups], [shared]])
    body_names = set(hand.body_names)
    if origin in body_names:
        palm, offset = origin, np.zeros(3)
    else:  # a fixed link, merged into its parent (the root is MuJoCo's world)
        link = fixed.get(origin)
        palm = link.parent if link and link.parent in body_names else "world"
        offset = np.array(link.pos) if link else np.zeros(3)
    ud = yourdfpy.URDF.load(str(urdf), build_scene_graph=True, load_meshes=False)
    rot_root_palm = ud.get_transform(palm if palm != "world" else ud.base_link, ud.base_link)
    rotation = rot_root_palm[:3, :3].T  # human vectors are in the root frame
    shipped = config_for(robot, "right")  # collision settings as in the shipped config
    config = config_from_dict(
        {
            "name": f"{robot}_urdf",
            "robot": {"file": str(urdf)},
            "palm_body": palm,
            "fingertips": {FINGER_OF_TIP[i]: {"site": f"tip_{FINGER_OF_TIP[i]}"} for i, _ in tips},
            "scaling": {
                "scale": scale,
                "rotation": rotation.tolist(),
                "translation": offset.tolist(),
            },
            "freeze": {j: 0.0 for j in freeze},
            "collision": {
                "pairs": pairs,
                "all_pairs": all_pairs,
                "min_distance": shipped.collision.min_distance,
                "detection_distance": shipped.collision.detection_distance,
            },
            "ik": {
                **dataclasses.asdict(shipped.ik),
                "max_iterations": iterations or shipped.ik.max_iterations,
                **ik,
            },
        }
    )
    mine = build_retargeter(config, "fingertip", robot=hand)  # IK settings as shipped
    tip_kp = np.array([i for i, _ in tips])
    site_ids = np.array([hand.site_id(f"tip_{FINGER_OF_TIP[i]}") for i in tip_kp])
    data = mujoco.MjData(hand.model)
    palm_id = hand.body_id(palm)

    def objective_error(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """[m] dex's objective per tip: |p_tip - p_origin - scale * v|."""
        hand.qpos_from_q(q, data.qpos)
        mujoco.mj_kinematics(hand.model, data)
        rot = data.xmat[palm_id].reshape(3, 3)
        org = data.xpos[palm_id] + rot @ offset
        return np.asarray(np.linalg.norm(data.site_xpos[site_ids] - org - scale * v, axis=1))

    to_mine = hand.joint_indices(list(dex.joint_names))
    return Pair(dex, mine, tip_kp, task_idx, origin_idx, to_mine, objective_error, excluded)


def main() -> int:
    try:
        import dex_retargeting  # noqa: F401
        import torch
    except ImportError as exc:
        print(
            "bench_retarget_vs_dex: dex-retargeting is not importable here "
            f"({exc}); install it with `pip install dex-retargeting torch six` to run this "
            "comparison (it is not a handbridge dependency)."
        )
        return 0
    if not URDF_DIR.is_dir() or not DATA.is_file():
        print(f"bench_retarget_vs_dex: needs {URDF_DIR} and {DATA}")
        return 0
    warnings.filterwarnings("ignore")
    torch.set_num_threads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    keypoints = np.load(DATA, allow_pickle=False)
    rows = []
    iterations = int(sys.argv[1]) if len(sys.argv) > 1 else None
    methods = ("dex-retargeting vector", "handbridge fingertip")
    for robot in ROBOTS:
        pair = setup(robot, iterations)
        dex, mine = pair.dex, pair.mine
        lo, hi = mine.robot.limits.T
        # Warm up both (compiled kernels, caches), then start over.
        for k in keypoints[:20]:
            dex.retarget(k[pair.task_idx] - k[pair.origin_idx])
            mine.retarget(k)
        dex.reset()
        mine.reset()
        acc: dict[str, dict[str, list]] = {m: {"t": [], "e": [], "p": [], "v": []} for m in methods}
        for k in keypoints:  # interleaved, so that both see the same machine load
            v = k[pair.tip_kp] - k[0]
            ref = k[pair.task_idx] - k[pair.origin_idx]
            t0 = time.perf_counter()
            qd = dex.retarget(ref)
            t_dex = time.perf_counter() - t0
            q_dex = mine.neutral.copy()
            q_dex[pair.to_mine] = qd
            cmd = mine.retarget(k)
            for method, q, t in ((methods[0], q_dex, t_dex), (methods[1], cmd.q, cmd.time)):
                acc[method]["t"].append(t)
                acc[method]["e"].append(pair.error(q, v))
                acc[method]["p"].append(mine.guard.penetration(q))
                # Beyond 1e-6 rad (float round-off): dex-retargeting lands ~1 mrad outside
                # some URDF limits (it works in float32 with its own copy of the limits).
                acc[method]["v"].append(bool(np.any((q < lo - 1e-6) | (q > hi + 1e-6))))
        results = {
            m: (
                np.array(a["t"]) * 1e3,
                np.array(a["e"]) * 1e3,
                np.array(a["p"]),
                int(np.sum(a["v"])),
            )
            for m, a in acc.items()
        }
        base_t = np.median(results["dex-retargeting vector"][0])
        # Frames where neither output penetrates: there both solve the same problem.
        clean = np.all([r[2] <= 1e-3 for r in results.values()], axis=0)
        for method, (t, e, p, viol) in results.items():
            rows.append(
                (
                    robot,
                    method,
                    np.median(t),
                    np.percentile(t, 95),
                    base_t / np.median(t),
                    np.median(e),
                    np.percentile(e, 95),
                    int((p > 1e-3).sum()),
                    viol,
                    pair.excluded,
                    np.median(e[clean]),
                    int(clean.sum()),
                )
            )
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"621 real frames, one core, no filters, handbridge "
        f"{iterations or 'shipped'} IK iterations/frame; "
        "error = dex's objective on the tips [mm]"
    )
    head = (
        f"{'robot':8s} {'method':24s} {'t med ms':>9s} {'t p95':>7s} {'speedup':>8s} "
        f"{'err med':>8s} {'err p95':>8s} {'pen>1mm':>8s} {'lim viol':>8s} {'excl':>5s} "
        f"{'err med, no pen':>15s}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r[0]:8s} {r[1]:24s} {r[2]:9.3f} {r[3]:7.2f} {r[4]:7.1f}x {r[5]:8.2f} "
            f"{r[6]:8.2f} {r[7]:8d} {r[8]:8d} {r[9]:5d} {r[10]:8.2f} ({r[11]:3d} f)"
        )
    print(
        f"peak RSS: {rss:.0f} MiB   (speedup: dex median time / this median time; "
        "'err med, no pen': over the frames where neither output penetrates > 1 mm)"
    )
    pinch_vs_dexpilot()
    return 0


def pinch_vs_dexpilot() -> None:
    """Synthetic pinch approaches: handbridge fingertip (pinches kept) vs DexPilot."""
    import dex_retargeting
    from dex_retargeting.retargeting_config import RetargetingConfig

    from handbridge.retarget.pinch import finger_gaps
    from handbridge.retarget.pinch_poses import pinch_approach

    cfg_dir = Path(dex_retargeting.__file__).parent / "configs" / "teleop"
    approaches = {f: pinch_approach(f) for f in ("index", "middle")}
    print(
        "\npinch approaches (human model, open hand -> pads touching, 40 frames each); gap = "
        "MuJoCo geom distance thumb / finger distal links, median over human tips < 20 mm"
    )
    head = (
        f"{'robot':8s} {'method':24s} {'gap idx mm':>10s} {'gap mid mm':>10s} "
        f"{'pen mm':>7s} {'t med ms':>9s}"
    )
    print(head)
    print("-" * len(head))
    for robot in ROBOTS:
        pair = setup(robot)
        mine = pair.mine
        yml = ROBOTS[robot][0].replace(".yml", "_dexpilot.yml")
        dex_cfg = RetargetingConfig.load_from_file(cfg_dir / yml, override={"low_pass_alpha": -1})
        dex = dex_cfg.build()
        idx = dex.optimizer.target_link_human_indices
        origin, task = idx[0], idx[1]
        to_mine = mine.robot.joint_indices(list(dex.joint_names))
        out: dict[str, dict[str, Any]] = {}
        for method in ("dex-retargeting DexPilot", "handbridge fingertip"):
            gaps, pen, times = [], 0.0, []
            for finger, kp in approaches.items():
                dex.reset()
                mine.reset()
                qs = []
                for k in kp:
                    if method.startswith("dex"):
                        t0 = time.perf_counter()
                        qd = dex.retarget(k[task] - k[origin])
                        times.append(time.perf_counter() - t0)
                        q = mine.neutral.copy()
                        q[to_mine] = qd
                    else:
                        cmd = mine.retarget(k)
                        times.append(cmd.time)
                        q = cmd.q
                    qs.append(q)
                    pen = max(pen, mine.guard.penetration(q))
                tip = 8 if finger == "index" else 12
                sel = np.linalg.norm(kp[:, 4] - kp[:, tip], axis=1) < 0.02
                g = finger_gaps(mine.robot, mine.config, np.array(qs)[sel], finger)
                gaps.append(float(np.median(g)))
            out[method] = {"gaps": gaps, "pen": pen, "t": float(np.median(times))}
            print(
                f"{robot:8s} {method:24s} {gaps[0] * 1000:10.1f} {gaps[1] * 1000:10.1f} "
                f"{pen * 1000:7.2f} {out[method]['t'] * 1000:9.3f}"
            )


if __name__ == "__main__":
    sys.exit(main())
