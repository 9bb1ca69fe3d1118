"""The closed loop on a synthetic sequence: render -> track -> IK -> retarget -> simulate.

Prints the tracking accuracy against the renderer's ground truth and the time per stage.

    python examples/synthetic_loop.py --sequence power_grasp --frames 45
"""

from __future__ import annotations

import argparse

from handbridge.glbackend import select_gl_backend
from handbridge.pipeline import use_checkout_models


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", default="waving")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--robot", default="allegro")
    args = parser.parse_args()

    select_gl_backend()  # before anything imports mujoco
    use_checkout_models()  # ../shared/menagerie when MENAGERIE_ROOT is unset
    from handbridge.io.sinks import TruthScorer
    from handbridge.pipeline import LoopConfig, build_loop
    from handbridge.render.source import SyntheticSource

    loop = build_loop(LoopConfig(robot=args.robot))
    source = SyntheticSource(rig=loop.rig, sequence=args.sequence, frames=args.frames, masks=False)
    scorer = TruthScorer(loop.ik)
    pipeline = loop.pipeline(source, [scorer])
    for result in pipeline.run():
        if result.index % 10 == 0:
            q = [] if result.command is None else [round(float(v), 3) for v in result.command.q[:4]]
            print(f"frame {result.index:3d}  hand={result.pose is not None}  q[:4] = {q} rad")
    loop.close()

    for name, s in scorer.summary().items():  # metres and radians
        k, unit = (
            (180 / 3.141592653589793, "deg")
            if "rotation" in name or "angles" in name
            else (1e3, "mm")
        )
        print(f"{name:<16} median {s.median * k:7.2f}  p95 {s.p95 * k:7.2f}  {unit}")
    report = pipeline.report()
    for s in report.stages:
        print(f"{s.stage:<10} median {s.median * 1e3:6.2f} ms  p95 {s.p95 * 1e3:6.2f} ms")
    print(f"latency frame -> command: p95 {report.latency.p95 * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
