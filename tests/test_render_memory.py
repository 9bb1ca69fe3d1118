"""`render` memory: masks are streamed to disk, not held; the frame count is bounded."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.render.source import MAX_FRAMES, SyntheticConfig, SyntheticSource
from handbridge.render.truth import GroundTruthWriter, load_groundtruth, stack_truth


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_masks_are_streamed_and_memory_stays_flat(tmp_path: Path) -> None:
    with SyntheticSource(sequence="waving", frames=2) as source:
        truths = [frame.truth for frame in source]
    rng = np.random.default_rng(3)
    h, w = truths[0].mask_left.shape
    writer = GroundTruthWriter(tmp_path)
    masks = []
    for i in range(8):  # a few frames kept to compare, bit for bit
        m = rng.random((h, w)) < 0.1
        masks.append(m)
        writer.add(dataclasses.replace(truths[i % 2], index=i, mask_left=m, mask_right=~m))
    start = _rss_mb()
    frame = dataclasses.replace(truths[0], mask_left=masks[0], mask_right=masks[1])
    for i in range(8, 208):  # 200 more 640x480 frames: 123 MB of masks if they were held
        writer.add(dataclasses.replace(frame, index=i))
    grown = _rss_mb() - start
    assert grown < 30, f"memory grew {grown:.0f} MB over 200 frames"
    path = writer.write(tmp_path / "groundtruth.npz")
    assert not list(tmp_path.glob(".mask_*.raw")), "the scratch files are removed"
    data = load_groundtruth(path)
    assert data["mask_left"].shape == (208, h, w) and data["mask_left"].dtype == bool
    for i in range(8):
        assert np.array_equal(data["mask_left"][i], masks[i])
        assert np.array_equal(data["mask_right"][i], ~masks[i])
    assert np.array_equal(data["mask_right"][-1], masks[1])
    reference = stack_truth(truths)
    assert np.array_equal(data["joint_angles"][:2], reference["joint_angles"])


def test_frames_are_bounded() -> None:
    with pytest.raises(ConfigError, match=f"frames must be <= {MAX_FRAMES}"):
        SyntheticConfig(frames=1_000_000_000)
