"""Synthetic stereo rendering speed: stereo frames per second at 640x480, headless.

Cases, on the default rig (640x480), the ``random`` sequence, hand + cluttered
background:

- baseline: `mujoco.Renderer` used the plain way (``mj_forward``, then one
  ``update_scene`` + ``render`` per camera) on the same scene;
- rgb only: `StereoRenderer` colour images of both cameras;
- source, no masks: `SyntheticSource` frames with ground truth, visibility by ray casting;
- source, masks: `SyntheticSource` frames with hand masks and visibility from the
  rendered segmentation (the default);
- source, masks + noise + drift: the same with sensor effects;
- (few frames, not interleaved) `mujoco.Renderer` on the scene with MuJoCo's default
  visual quality (4x multisampling, shadows).

The timed cases run interleaved in chunks of frames, so a machine shared with other
work slows them alike. Prints median and p95 time per stereo frame, frames per second
(from the median, and from the fastest chunk: what an idle machine gives), the ratio to
the baseline, and the peak RSS. Usage: ``python benchmarks/bench_render.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time
from collections.abc import Callable

from handbridge.glbackend import select_gl_backend

CHUNK = 10
"""Frames timed per case before moving to the next one."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200, help="timed frames per case")
    args = parser.parse_args()
    backend = select_gl_backend()

    import mujoco
    import numpy as np

    from handbridge.render import SensorEffects, SyntheticConfig, SyntheticSource
    from handbridge.render.renderer import StereoRenderer

    n = max(CHUNK, args.frames // CHUNK * CHUNK)
    base = SyntheticConfig(sequence="random", frames=n + 20, background="clutter", seed=1)
    closers: list[Callable[[], None]] = []
    cases: list[tuple[str, Callable[[int], object]]] = []

    ref_src = SyntheticSource(base)
    closers.append(ref_src.close)
    geo = ref_src.geometry
    samples = ref_src.motion.sample(np.arange(n + 20) / base.fps)
    kps = ref_src.motion.keypoints(samples)

    def plain_renderer(xml: str) -> Callable[[int], object]:
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        ids = [
            int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)])
            for b in ["hand/palm"] + [f"hand/{s.name}" for s in geo.segments]
        ]
        r = mujoco.Renderer(model, 480, 640)
        closers.append(r.close)

        def step(i: int) -> None:
            pos, quat = geo.mocap_poses(kps[i], samples.wrist_poses[i])
            data.mocap_pos[ids] = pos
            data.mocap_quat[ids] = quat
            mujoco.mj_forward(model, data)
            for cam in ("left", "right"):
                r.update_scene(data, cam)
                r.render()

        return step

    cases.append(("baseline: mujoco.Renderer, same scene", plain_renderer(ref_src.scene.xml)))
    renderer = StereoRenderer(ref_src.scene)
    closers.append(renderer.close)
    buf = [np.empty((480, 640, 3), np.uint8) for _ in range(2)]

    def rgb(i: int) -> None:
        ref_src._pose_at(float(samples.times[i]))
        renderer.rgb(0, buf[0])
        renderer.rgb(1, buf[1])

    cases.append(("rgb only (StereoRenderer)", rgb))
    for label, changes in (
        ("source + truth, no masks (ray visibility)", {"masks": False}),
        ("source + truth + masks (default)", {}),
        (
            "source + truth + masks + noise 3 + drift",
            {"effects": SensorEffects(noise_sigma=3.0, drift=0.1, white_balance_drift=0.05)},
        ),
    ):
        src = SyntheticSource(dataclasses.replace(base, **changes))  # type: ignore[arg-type]
        closers.append(src.close)
        cases.append((label, src.render_frame))

    times: list[list[float]] = [[] for _ in cases]
    chunks: list[list[float]] = [[] for _ in cases]
    for _, fn in cases:  # warm up: contexts, caches
        for i in range(3):
            fn(i)
    for start in range(0, n, CHUNK):
        for c, (_, fn) in enumerate(cases):
            t_chunk = time.perf_counter()
            for i in range(start, start + CHUNK):
                t0 = time.perf_counter()
                fn(i)
                times[c].append(time.perf_counter() - t0)
            chunks[c].append((time.perf_counter() - t_chunk) / CHUNK)

    default_quality = ref_src.scene.xml.replace(
        '<quality offsamples="0" shadowsize="0" numslices="12" numstacks="6" numquads="1"/>', ""
    ).replace('castshadow="false"', 'castshadow="true"')
    slow = plain_renderer(default_quality)
    slow(0)
    slow_times = []
    for i in range(10):
        t0 = time.perf_counter()
        slow(i)
        slow_times.append(time.perf_counter() - t0)
    for close in reversed(closers):
        close()

    ref = float(np.median(times[0]))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(
        f"synthetic stereo render, 640x480 x2, hand + clutter, MUJOCO_GL={backend}, "
        f"{n} frames per case, interleaved in chunks of {CHUNK}"
    )
    cols = ("median ms", 9), ("p95 ms", 7), ("pairs/s", 8), ("best", 6), ("vs base", 7)
    print(f"{'case':44s} " + " ".join(f"{name:>{width}s}" for name, width in cols))
    rows = [(label, ts, ch) for (label, _), ts, ch in zip(cases, times, chunks, strict=True)]
    rows.append(("mujoco.Renderer, default quality (10 frames)", slow_times, slow_times))
    for label, ts, ch in rows:
        med = float(np.median(ts))
        print(
            f"{label:44s} {med * 1e3:9.2f} {np.percentile(ts, 95) * 1e3:7.2f} "
            f"{1 / med:8.1f} {1 / min(ch):6.1f} {ref / med:6.2f}x"
        )
    print(f"peak RSS {rss:.0f} MiB   (best: pairs/s of the fastest chunk)")


if __name__ == "__main__":
    main()
