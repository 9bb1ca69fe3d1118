"""Programming by demonstration: capture a few demonstrations, export a dataset.

Records synthetic demonstrations to MCAP captures (images, observations, poses, robot
commands, simulator state), checks each replays exactly, and exports them as one
robomimic-style HDF5 file (actions = robot joint targets, obs = human pose + fingertips).

    python examples/capture_and_export.py --out demos.hdf5
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from handbridge.glbackend import select_gl_backend
from handbridge.pipeline import use_checkout_models


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="dataset (default: temporary)")
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args()

    select_gl_backend()
    use_checkout_models()  # ../shared/menagerie when MENAGERIE_ROOT is unset
    import h5py

    from handbridge.io.capture import CaptureConfig, CaptureReader, CaptureWriter
    from handbridge.io.export import export_hdf5
    from handbridge.io.sinks import CaptureSink
    from handbridge.pipeline import LoopConfig, build_loop
    from handbridge.render.source import SyntheticSource

    with tempfile.TemporaryDirectory() as tmp:
        captures = []
        for k, sequence in enumerate(("pinch_grasp", "power_grasp")):
            loop = build_loop(LoopConfig())
            path = Path(tmp) / f"demo_{k}.mcap"
            writer = CaptureWriter(path, loop.metadata(), CaptureConfig(image_format="png"))
            source = SyntheticSource(
                rig=loop.rig, sequence=sequence, frames=args.frames, masks=False
            )
            loop.pipeline(source, [CaptureSink(writer)]).run_all()
            loop.close()
            summary = CaptureReader(path).summary
            print(f"{path.name}: {summary.counts}")
            captures.append(path)
        out = args.out or Path(tmp) / "demos.hdf5"
        result = export_hdf5(captures, out, overwrite=True)
        print(f"exported {result.demos} demos, {result.samples} samples -> {out}")
        with h5py.File(out) as f:
            for name in (
                "data/demo_0/actions",
                "data/demo_0/obs/human_joint_angles",
                "data/demo_0/obs/fingertips",
            ):
                print(f"  {name:<36} {f[name].shape}")
            print("  robot:", f["robot"].attrs["name"], len(f["robot/joint_names"]), "joints")


if __name__ == "__main__":
    main()
