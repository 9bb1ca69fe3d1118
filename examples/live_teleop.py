"""Live teleoperation: two cameras -> robot hand in MuJoCo, with the safety filter.

With real cameras (device indices) it pairs frames by timestamp, tracks the hand and
drives the simulated robot; on tracking loss the robot holds, then eases to neutral.
--fake plays a rendered sequence through two stand-in cameras (no hardware needed).

    python examples/live_teleop.py --cameras 0 1 --rig calib/mine.yaml
    python examples/live_teleop.py --fake
"""

from __future__ import annotations

import argparse
from pathlib import Path

from handbridge.glbackend import select_gl_backend
from handbridge.pipeline import use_checkout_models


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", nargs=2, type=int, default=(0, 1))
    parser.add_argument("--fake", action="store_true", help="stand-in cameras")
    parser.add_argument("--rig", type=Path, default=None)
    parser.add_argument("--frames", type=int, default=None)
    args = parser.parse_args()

    select_gl_backend()
    use_checkout_models()  # ../shared/menagerie when MENAGERIE_ROOT is unset
    from handbridge.io.sources import CameraSource, PlaybackCameras
    from handbridge.pipeline import LoopConfig, build_loop
    from handbridge.retarget.teleop_safety import SafetyConfig
    from handbridge.stereo import StereoRig, default_rig

    rig = StereoRig.load(args.rig) if args.rig else default_rig()
    config = LoopConfig(safety=SafetyConfig(max_velocity=2.0, hold_time=0.5, ease_time=1.5))
    loop = build_loop(config, rig)
    if args.fake:
        from handbridge.render.source import SyntheticSource

        frames = SyntheticSource(rig=rig, sequence="waving", frames=args.frames or 30, masks=False)
        cams = PlaybackCameras(frames, 15.0, (rig.left.width, rig.left.height))
        source = CameraSource(0, 1, timestamps="device", capture_factory=cams.capture)
    else:
        source = CameraSource(*args.cameras, width=rig.left.width, height=rig.left.height)
    pipeline = loop.pipeline(source)
    try:
        for result in pipeline.run(args.frames):
            state = result.state
            print(
                f"frame {result.index:4d}  {result.safety:<8}  skew "
                f"{result.frame.skew * 1e3:5.1f} ms  t_sim {state.time:6.3f} s"
            )
    except KeyboardInterrupt:
        pass
    finally:
        loop.close()
    print("pairing:", source.stats)
    if source.end_reason:
        print("cameras stopped:", source.end_reason)


if __name__ == "__main__":
    main()
