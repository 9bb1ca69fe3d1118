"""Stereo video to robot commands: VideoSource -> tracker -> IK -> retargeter.

Give two synchronised videos (left, right) or one side-by-side video, recorded with the
rig in --rig (default: the built-in 640x480 rig). Without videos, it first renders a short
side-by-side clip to a temporary folder, so it runs anywhere.

    python examples/video_to_robot.py left.mp4 right.mp4 --rig calib/mine.yaml
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from handbridge.glbackend import select_gl_backend
from handbridge.pipeline import use_checkout_models


def render_clip(folder: Path, frames: int) -> Path:
    """A side-by-side mp4 of a synthetic sequence (stand-in for a real recording)."""
    import cv2
    import numpy as np

    from handbridge.render.source import SyntheticSource

    path = folder / "stereo_sbs.mp4"
    with SyntheticSource(sequence="rotating", frames=frames, masks=False) as source:
        w, h = source.rig.left.width, source.rig.left.height
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 15.0, (2 * w, h))
        for frame in source:
            writer.write(np.hstack([frame.left, frame.right]))
        writer.release()
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("videos", nargs="*", type=Path)
    parser.add_argument("--rig", type=Path, default=None)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--robot", default="allegro")
    args = parser.parse_args()

    select_gl_backend()
    use_checkout_models()  # ../shared/menagerie when MENAGERIE_ROOT is unset
    from handbridge.io.sources import VideoSource
    from handbridge.pipeline import LoopConfig, build_loop
    from handbridge.stereo import StereoRig

    with tempfile.TemporaryDirectory() as tmp:
        videos = args.videos or [render_clip(Path(tmp), args.frames)]
        rig = StereoRig.load(args.rig) if args.rig else None
        loop = build_loop(LoopConfig(robot=args.robot, simulate=False), rig)
        source = VideoSource(*videos)  # SourceError on missing/mismatched files
        pipeline = loop.pipeline(source)
        for result in pipeline.run(args.frames):
            command = result.command
            held = "held" if command is None or command.held else "live"
            print(f"frame {result.index:3d}  {held}  latency {result.latency * 1e3:5.1f} ms")
        loop.close()
        report = pipeline.report()
        print(
            f"{report.frames} frames, hand in {report.hand_frames}; p95 latency "
            f"{report.latency.p95 * 1e3:.1f} ms"
        )
        if report.end_reason:
            print("source ended:", report.end_reason)


if __name__ == "__main__":
    main()
