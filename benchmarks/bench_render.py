"""Synthetic stereo rendering speed: stereo frames per second at 640x480, headless.

Runs, in one process on the default rig (640x480):

- baseline: `mujoco.Renderer` used the plain way (``mj_forward``, then one
  ``update_scene`` + ``render`` per camera) on the same hand + clutter scene, and (few
  frames) on that scene with MuJoCo's default visual quality (multisampling, shadows);
- rgb: `StereoRenderer` colour images only (hand + clutter);
- source, no masks: `SyntheticSource` frames with ground truth, visibility by ray casting;
- source, masks: `SyntheticSource` frames with hand masks and visibility from the
  rendered segmentation (the default);
- source, masks + noise + drift: the same with sensor effects.

Prints median and p95 time per stereo frame, frames per second, the ratio to the
baseline and the peak RSS. Usage: ``python benchmarks/bench_render.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable

from handbridge.glbackend import select_gl_backend


def _time(fn: Callable[[int], object], n: int, warmup: int = 5) -> list[float]:
    for i in range(warmup):
        fn(i)
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="timed frames per row")
    args = parser.parse_args()
    backend = select_gl_backend()

    import mujoco
    import numpy as np

    from handbridge.render import SensorEffects, SyntheticConfig, SyntheticSource
    from handbridge.render.renderer import StereoRenderer

    n = args.frames
    rows: list[tuple[str, list[float]]] = []
    base = SyntheticConfig(sequence="random", frames=n + 10, background="clutter", seed=1)

    # Baselines: mujoco.Renderer used the plain way (update_scene + render per camera,
    # mj_forward) on the same scene, and on the scene with MuJoCo's default visual quality.
    with SyntheticSource(base) as src:
        motion, geo = src.motion, src.geometry
        samples = motion.sample(np.arange(n + 10) / base.fps)
        kps = motion.keypoints(samples)
        default_quality = src.scene.xml.replace(
            '<quality offsamples="0" shadowsize="0" numslices="12" numstacks="6" numquads="1"/>',
            "",
        ).replace('castshadow="false"', 'castshadow="true"')
        for label, xml, count in (
            ("baseline: mujoco.Renderer, same scene", src.scene.xml, n),
            ("mujoco.Renderer, default quality", default_quality, max(5, n // 10)),
        ):
            model = mujoco.MjModel.from_xml_string(xml)
            data = mujoco.MjData(model)
            hand_ids = [
                int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)])
                for b in ["hand/palm"] + [f"hand/{s.name}" for s in geo.segments]
            ]
            with mujoco.Renderer(model, 480, 640) as r:

                def baseline(
                    i: int, r: mujoco.Renderer = r, model=model, data=data, ids=hand_ids
                ) -> None:
                    pos, quat = geo.mocap_poses(kps[i], samples.wrist_poses[i])
                    data.mocap_pos[ids] = pos
                    data.mocap_quat[ids] = quat
                    mujoco.mj_forward(model, data)
                    for cam in ("left", "right"):
                        r.update_scene(data, cam)
                        r.render()

                rows.append((label, _time(baseline, count, warmup=2)))

        renderer = StereoRenderer(src.scene)
        try:
            buf = [np.empty((480, 640, 3), np.uint8) for _ in range(2)]

            def rgb(i: int) -> None:
                src._pose_at(float(samples.times[i]))
                renderer.rgb(0, buf[0])
                renderer.rgb(1, buf[1])

            rows.append(("rgb only (StereoRenderer)", _time(rgb, n)))
        finally:
            renderer.close()

    for label, cfg in (
        ("source + truth, no masks (ray visibility)", dict(masks=False)),
        ("source + truth + masks (default)", {}),
        (
            "source + truth + masks + noise 3 + drift",
            dict(effects=SensorEffects(noise_sigma=3.0, drift=0.1, white_balance_drift=0.05)),
        ),
    ):
        import dataclasses

        config = dataclasses.replace(base, **cfg)  # type: ignore[arg-type]
        with SyntheticSource(config) as src:

            def frame(i: int, src: SyntheticSource = src) -> None:
                src.render_frame(i)

            rows.append((label, _time(frame, n)))

    ref = float(np.median(rows[0][1]))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"synthetic stereo render, 640x480 x2, hand + clutter, MUJOCO_GL={backend}, {n} frames")
    print(f"{'case':46s} {'median ms':>10s} {'p95 ms':>8s} {'pairs/s':>8s} {'vs base':>8s}")
    for label, ts in rows:
        med = float(np.median(ts))
        p95 = float(np.percentile(ts, 95))
        print(f"{label:46s} {med * 1e3:10.2f} {p95 * 1e3:8.2f} {1 / med:8.1f} {ref / med:7.2f}x")
    print(f"peak RSS {rss:.0f} MiB")


if __name__ == "__main__":
    main()
