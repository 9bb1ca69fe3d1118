"""Load a `handbridge export --format lerobot` dataset with LeRobot's own dataset class.

Runs in a separate environment that has ``lerobot`` (it needs torch), not handbridge.
What worked on the 2-core development machine (Python 3.11; lerobot >= 0.5 needs 3.12,
0.4.4 reads format v3.0; its pins are older than the torch wheels on disk, hence
``--no-deps``; torchcodec needs FFmpeg's shared libraries, Debian's libavcodec59 ...):

    python3 -m venv /tmp/venv-lerobot && P=/tmp/venv-lerobot/bin/pip
    $P install torch==2.14.1 torchvision==0.29.1 'torchcodec==0.14.*'
    $P install --no-deps lerobot==0.4.4
    $P install 'numpy<2.3' 'datasets>=4,<5' 'pandas<3' 'av>=15,<16' 'huggingface-hub<0.36' \
        draccus==0.10.0 accelerate einops jsonlines 'packaging<26' termcolor gymnasium \
        deepdiff safetensors 'opencv-python-headless<4.13' 'Pillow<13'
    apt-get install libavcodec59 libavformat59 libavutil57 libswscale6 libswresample4 \
        libavdevice59 libavfilter8
    handbridge export take*.mcap --format lerobot --out /tmp/demos
    /tmp/venv-lerobot/bin/python benchmarks/lerobot_load.py /tmp/demos

Prints the lerobot version, episodes, frames, features, and for the first and the last
frame of every episode the decoded camera images (shape, value range, mean) next to the
parquet row, with the time each item took to load (median, p95).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import statistics
import time
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="dataset folder")
    parser.add_argument("--backend", default="torchcodec", help="LeRobot video backend")
    args = parser.parse_args()

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    version = importlib.metadata.version("lerobot")
    ds = LeRobotDataset(
        repo_id=f"local/{args.root.name}", root=args.root, video_backend=args.backend
    )
    meta = ds.meta
    print(f"lerobot {version}: LeRobotDataset({args.root})")
    print(f"  episodes {meta.total_episodes}, frames {meta.total_frames} (len {len(ds)}), ")
    print(f"  fps {meta.fps}, robot_type {meta.robot_type}, tasks {meta.total_tasks}")
    print(f"  camera keys {meta.camera_keys}")
    for key, ft in meta.features.items():
        print(f"  feature {key:<28} {ft['dtype']:<8} {tuple(ft['shape'])}")
    times = []
    print(f"  {'index':>6} {'episode':>7} {'frame':>5} {'t[s]':>6}  images (C,H,W) min..max mean")
    for ep in range(meta.total_episodes):
        start = int(meta.episodes[ep]["dataset_from_index"])
        end = int(meta.episodes[ep]["dataset_to_index"])
        for index in (start, end - 1):
            t0 = time.perf_counter()
            item = ds[index]
            times.append(time.perf_counter() - t0)
            parts = []
            for key in meta.camera_keys:
                img = item[key]
                parts.append(
                    f"{key.rsplit('.', 1)[-1]} {tuple(img.shape)} "
                    f"{float(img.min()):.2f}..{float(img.max()):.2f} {float(img.mean()):.3f}"
                )
            print(
                f"  {int(item['index']):>6} {int(item['episode_index']):>7} "
                f"{int(item['frame_index']):>5} {float(item['timestamp']):>6.3f}  "
                + "; ".join(parts)
                + f"  task {item['task']!r}"
            )
    times.sort()
    p95 = times[min(len(times) - 1, round(0.95 * (len(times) - 1)))]
    median = statistics.median(times)
    print(f"  load per item: median {median * 1e3:.1f} ms, p95 {p95 * 1e3:.1f} ms")
    state, action = ds[0]["observation.state"], ds[0]["action"]
    print(f"  observation.state {tuple(state.shape)} {state.dtype}; action {tuple(action.shape)}")
    stats = meta.stats
    print(f"  stats keys {sorted(stats)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
