"""Pick runs replayed from recorded hand poses: tune the robot's grasp without tracking.

In the closed loop the tracker sees only the rendered human, never the robot, so its
output (the tracked `HandPose` of each frame, or none) is the same whatever the robot
does. ``record`` runs a pick once (``closed``: render -> track -> IK; ``truth``: the
ground-truth poses of `bench_pick`'s bypass) and saves each frame's pose and hand-frame
keypoints; ``replay`` feeds them to a fresh retarget + wrist + grasp + simulation loop of
the same pick and scores it with `handbridge.sim.pick.PickScorer`. A replay gives the
same scores as the run it was recorded from (the loop is deterministic), in the time of
a truth run (~10x faster than a closed one), so `handbridge.sim.grasp.GraspConfig` and
the wrist stage can be tuned on many closed runs; ``--grasp NAME=VALUE`` overrides a
`GraspConfig` field for a replay.

    python benchmarks/pick_replay.py record --robots shadow --objects cube --seeds 4 --seed0 301
    python benchmarks/pick_replay.py replay --robots shadow --objects cube --seeds 4 --seed0 301
    python benchmarks/pick_replay.py replay --robots shadow --objects cube --grasp force=4
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_pick

from handbridge.pipeline import use_checkout_models
from handbridge.stereo import StereoFrame

FOLDER = Path("/tmp/pick_replay")
"""Where recordings go by default (one ``ROBOT_OBJECT_SEED_MODE.npz`` per run)."""


class Recording(NamedTuple):
    """The hand poses of one pick run, frame by frame (``n`` frames)."""

    side: str
    """The hand's side ("left" or "right")."""
    times: np.ndarray
    """(n,) [s] frame timestamps."""
    indices: np.ndarray
    """(n,) frame indices."""
    wrists: np.ndarray
    """(n, 4, 4) [m] ``hand_to_left`` per frame; NaN where no pose came."""
    angles: np.ndarray
    """(n, 20) [rad] joint angles per frame; NaN where no pose came."""
    keypoints: np.ndarray
    """(n, 21, 3) [m] hand-frame keypoints of the IK's hand model per frame; NaN where no
    pose came."""

    def save(self, path: Path) -> None:
        """Write it as ``.npz``."""
        np.savez_compressed(path, **self._asdict())

    @classmethod
    def load(cls, path: Path) -> Recording:
        """Read one written by `save`."""
        with np.load(path) as z:
            return cls(side=str(z["side"]), **{k: z[k] for k in z.files if k != "side"})


class _Recorder:
    """A sink that keeps each frame's pose and keypoints."""

    def __init__(self, ik: Any) -> None:
        self.ik = ik
        self.rows: list[tuple[float, int, Any, Any]] = []

    def consume(self, result: Any) -> None:
        pose = result.pose
        kp = None if pose is None else self.ik.model(pose.side).forward_hand(pose.angles)
        self.rows.append((result.frame.timestamp, result.frame.index, pose, kp))

    def close(self) -> None:
        """Nothing to release."""

    def recording(self, side: str) -> Recording:
        n = len(self.rows)
        wrists, angles = np.full((n, 4, 4), np.nan), np.full((n, 20), np.nan)
        keypoints = np.full((n, 21, 3), np.nan)
        for i, (_, _, pose, kp) in enumerate(self.rows):
            if pose is not None:
                wrists[i], angles[i], keypoints[i] = pose.wrist_pose, pose.angles, kp
        return Recording(
            side=side,
            times=np.array([r[0] for r in self.rows], dtype=float),
            indices=np.array([r[1] for r in self.rows], dtype=int),
            wrists=wrists,
            angles=angles,
            keypoints=keypoints,
        )


class _Keypoints:
    """A hand model stand-in whose ``forward_hand`` gives the recorded keypoints."""

    def __init__(self) -> None:
        self.now = np.zeros((21, 3))

    def forward_hand(self, angles: Any) -> np.ndarray:
        return self.now


class _ReplayFeed:
    """Source, tracker and IK of a replay: blank frames whose recorded pose ``solve``
    returns (None where the recording has none)."""

    def __init__(self, recording: Recording) -> None:
        self.recording = recording
        self.keypoints = _Keypoints()
        self.pose: Any = None

    def __len__(self) -> int:
        return len(self.recording.times)

    def __iter__(self) -> Iterator[StereoFrame]:
        from handbridge.hand import HandPose

        rec = self.recording
        blank = np.zeros((2, 2, 3), np.uint8)
        for i, (t, index) in enumerate(zip(rec.times, rec.indices, strict=True)):
            lost = not np.all(np.isfinite(rec.angles[i]))
            self.pose = None if lost else HandPose(rec.side, rec.wrists[i], rec.angles[i])  # type: ignore[arg-type]
            self.keypoints.now = rec.keypoints[i]
            yield StereoFrame(blank, blank, float(t), float(t), int(index))

    def observe(self, frame: Any) -> Any:
        return frame

    def solve(self, observation: Any) -> Any:
        return self.pose

    def model(self, side: str) -> Any:
        return self.keypoints


def _pick(robot: str, obj: str, seed: int) -> tuple[Any, Any]:
    """The synthetic source and the built loop of one pick (`bench_pick.pick_loop`)."""
    return bench_pick.pick_loop(robot, obj, seed)


def _pipeline(loop: Any, feed: Any, sinks: list[Any]) -> Any:
    from handbridge.pipeline import Pipeline

    return Pipeline(
        feed, feed, feed, loop.retargeter, loop.simulation, sinks,
        safety=loop.config.safety, robot=loop.robot, wrist=loop.wrist, grasp=loop.grasp,
    )  # fmt: skip


def record(robot: str, obj: str, seed: int, mode: str = "closed") -> tuple[Recording, dict]:
    """Run one pick (``closed`` or ``truth``); its recording and its scores."""
    from handbridge.sim.pick import PickScorer

    source, loop = _pick(robot, obj, seed)
    scorer = PickScorer(loop.simulation, loop.wrist.mapper)
    if mode == "truth":
        feed: Any = bench_pick._TruthFeed(source)
        recorder = _Recorder(feed)
        pipe = _pipeline(loop, feed, [scorer, recorder])
    elif mode == "closed":
        recorder = _Recorder(loop.ik)
        pipe = loop.pipeline(source, [scorer, recorder])
    else:
        raise ValueError(f"mode must be 'closed' or 'truth'; got {mode!r}")
    pipe.run_all()
    loop.close()
    source.close()
    return recorder.recording(source.config.side), scorer.summary().as_dict()


def replay(robot: str, obj: str, seed: int, recording: Recording, grasp: Any = None) -> dict:
    """The scores of the pick ``robot``/``obj``/``seed`` driven by ``recording``, with
    `GraspConfig` ``grasp`` (None: the loop's own)."""
    from handbridge.sim.pick import PickScorer

    source, loop = _pick(robot, obj, seed)
    if grasp is not None and loop.grasp is not None:
        loop.grasp.settings = grasp
    scorer = PickScorer(loop.simulation, loop.wrist.mapper)
    _pipeline(loop, _ReplayFeed(recording), [scorer]).run_all()
    loop.close()
    source.close()
    return scorer.summary().as_dict()


def grasp_config(overrides: list[str]) -> Any:
    """A `GraspConfig` with ``NAME=VALUE`` overrides (numbers, or true / false)."""
    from handbridge.sim.grasp import GraspConfig

    kw: dict[str, Any] = {}
    names = {f.name: f for f in dataclasses.fields(GraspConfig)}
    for item in overrides:
        name, _, value = item.partition("=")
        if name not in names:
            raise SystemExit(
                f"--grasp {item!r}: no GraspConfig field {name!r}; one of {sorted(names)}"
            )
        low = value.lower()
        kw[name] = low == "true" if low in ("true", "false") else float(value)
        if name == "grasp_fingers":
            kw[name] = int(kw[name])
    return GraspConfig(**kw)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("command", choices=("record", "replay"))
    p.add_argument("--robots", default="allegro,shadow,leap")
    p.add_argument("--objects", default="cube,cylinder,sphere")
    p.add_argument("--seeds", type=int, default=1, help="how many seeds, from --seed0 on")
    p.add_argument("--seed0", type=int, default=bench_pick.SEED0)
    p.add_argument("--mode", default="closed", choices=("closed", "truth"))
    p.add_argument("--folder", type=Path, default=FOLDER, help=f"recordings (default {FOLDER})")
    p.add_argument("--grasp", action="append", default=[], help="NAME=VALUE of GraspConfig")
    args = p.parse_args(argv)
    use_checkout_models()
    grasp = grasp_config(args.grasp) if args.grasp else None
    args.folder.mkdir(parents=True, exist_ok=True)
    lifted = good = runs = 0
    for robot in args.robots.split(","):
        for obj in args.objects.split(","):
            for seed in range(args.seed0, args.seed0 + args.seeds):
                path = args.folder / f"{robot}_{obj}_{seed}_{args.mode}.npz"
                if args.command == "record":
                    rec, r = record(robot, obj, seed, args.mode)
                    rec.save(path)
                else:
                    if not path.exists():
                        raise SystemExit(f"no recording {path}: run `record` with these options")
                    r = replay(robot, obj, seed, Recording.load(path), grasp)
                runs += 1
                lifted += r["lifted"]
                good += r["lifted"] and r["grasp_epsilon_median"] > 0
                print(
                    f"{args.command:<7}{args.mode:<7}{robot:<8}{obj:<9}{seed:>5}"
                    f"{'yes' if r['lifted'] else 'no':>5}{r['object_lift_m'] * 100:>6.1f} cm"
                    f"  eps {r['grasp_epsilon_median']:.3f}  held {r['held_frames']:>3}"
                    f"  wrist {r['wrist_error_mm']:.1f} mm"
                    f"  pen r-o {r['max_penetration_mm']['robot_object']:.2f} mm",
                    flush=True,
                )
    print(f"lifted {lifted}/{runs}; lifted with epsilon > 0 while held {good}/{runs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
