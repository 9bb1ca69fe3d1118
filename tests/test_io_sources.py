"""Frame sources: layouts, pairing, timestamps, and a clear error for every bad input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import handbridge.io as hio
from handbridge.errors import ConfigError, SourceError
from handbridge.io.sources import (
    CameraSource,
    FakeCapture,
    ImageFolderSource,
    VideoSource,
    open_source,
)
from handbridge.stereo.frame import StereoFrame


def _image(value: int, w: int = 32, h: int = 24) -> np.ndarray:
    image = np.zeros((h, w, 3), np.uint8)
    image[..., 0] = value
    image[..., 1] = np.arange(w, dtype=np.uint8)[None, :]
    return image


def _write_video(path: Path, values: list[int], w: int = 32, h: int = 24) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (w, h))
    assert writer.isOpened()
    for v in values:
        writer.write(_image(v, w, h))
    writer.release()
    return path


def test_all_names_exist() -> None:
    for name in hio.__all__:
        assert hasattr(hio, name), name


# ----------------------------------------------------------------- image folders


def test_folder_with_left_right_subfolders(tmp_path: Path) -> None:
    for side, offset in (("left", 0), ("right", 100)):
        (tmp_path / side).mkdir()
        for i in (1, 2, 10):
            cv2.imwrite(str(tmp_path / side / f"f{i}.png"), _image(i + offset))
    with ImageFolderSource(tmp_path, fps=10.0) as source:
        frames = list(source)
    assert len(frames) == 3
    # Natural order: f1, f2, f10.
    assert [int(f.left[0, 0, 0]) for f in frames] == [1, 2, 10]
    assert [int(f.right[0, 0, 0]) for f in frames] == [101, 102, 110]
    assert [f.t_left for f in frames] == pytest.approx([0.0, 0.1, 0.2])
    assert frames[2].index == 2 and frames[0].left.dtype == np.uint8


def test_folder_with_prefixed_files_and_two_folders(tmp_path: Path) -> None:
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"left{i:02d}.png"), _image(i))
        cv2.imwrite(str(tmp_path / f"right{i:02d}.png"), _image(50 + i))
    frames = list(ImageFolderSource(tmp_path))
    assert [int(f.right[0, 0, 0]) for f in frames] == [50, 51, 52]
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    for i in range(2):
        cv2.imwrite(str(a / f"x{i}.png"), _image(i))
        cv2.imwrite(str(b / f"y{i}.png"), _image(9 + i))
    assert len(list(ImageFolderSource(a, b))) == 2


def test_real_chessboard_pairs() -> None:
    from conftest import shared_path

    folder = shared_path("data", "stereo_chessboard")
    source = ImageFolderSource(folder)
    assert len(source) == 25 and source.size == (640, 512)
    first = next(iter(source))
    assert first.left.shape == (512, 640, 3)


def test_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="does not exist"):
        ImageFolderSource(tmp_path / "nope")
    with pytest.raises(SourceError, match="no stereo images"):
        ImageFolderSource(tmp_path)
    cv2.imwrite(str(tmp_path / "left1.png"), _image(1))
    cv2.imwrite(str(tmp_path / "left2.png"), _image(1))
    cv2.imwrite(str(tmp_path / "right1.png"), _image(1))
    with pytest.raises(SourceError, match=r"no partner.*'2.png'"):
        ImageFolderSource(tmp_path)
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    cv2.imwrite(str(a / "1.png"), _image(1))
    cv2.imwrite(str(a / "2.png"), _image(1))
    cv2.imwrite(str(b / "1.png"), _image(1))
    with pytest.raises(SourceError, match="holds 2 images but right folder"):
        ImageFolderSource(a, b)
    (b / "2.png").write_bytes(b"not a png at all")
    with pytest.raises(SourceError, match=r"cannot read image .*2\.png"):
        list(ImageFolderSource(a, b))
    cv2.imwrite(str(b / "1.png"), _image(1, w=40))
    with pytest.raises(SourceError, match="differ in size"):
        ImageFolderSource(a, b)
    with pytest.raises(ConfigError, match="fps"):
        ImageFolderSource(a, a, fps=0.0)


def test_folder_size_change_mid_sequence_keeps_earlier_frames(tmp_path: Path) -> None:
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    for i, w in enumerate((32, 32, 48)):
        for side in ("left", "right"):
            cv2.imwrite(str(tmp_path / side / f"{i}.png"), _image(i, w=w))
    got = []
    with pytest.raises(SourceError, match=r"is 48x24, the others are 32x24"):
        for frame in ImageFolderSource(tmp_path):
            got.append(frame.index)
    assert got == [0, 1]


def test_folder_refuses_symlink_outside(tmp_path: Path) -> None:
    outside = tmp_path / "outside.png"
    cv2.imwrite(str(outside), _image(3))
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    cv2.imwrite(str(tmp_path / "right" / "0.png"), _image(3))
    (tmp_path / "left" / "0.png").symlink_to(outside)
    with pytest.raises(SourceError, match="points outside its folder"):
        ImageFolderSource(tmp_path)


# ----------------------------------------------------------------- videos


def test_video_pair_and_side_by_side(tmp_path: Path) -> None:
    left = _write_video(tmp_path / "l.mp4", [10, 60, 110, 160])
    right = _write_video(tmp_path / "r.mp4", [200, 150, 100, 50])
    with VideoSource(left, right) as source:
        assert source.size == (32, 24) and len(source) == 4 and source.fps == 10.0
        frames = list(source)
    assert len(frames) == 4
    assert np.allclose([f.left[5, 5, 0] for f in frames], [10, 60, 110, 160], atol=6)
    assert np.allclose([f.right[5, 5, 0] for f in frames], [200, 150, 100, 50], atol=6)
    assert [f.t_left for f in frames] == pytest.approx([0, 0.1, 0.2, 0.3])

    sbs_path = tmp_path / "sbs.mp4"
    writer = cv2.VideoWriter(str(sbs_path), cv2.VideoWriter_fourcc(*"mp4v"), 5.0, (64, 24))
    for v in (30, 90):
        writer.write(np.concatenate([_image(v), _image(255 - v)], axis=1))
    writer.release()
    with VideoSource(sbs_path, fps=20.0) as sbs:
        assert sbs.layout == "side_by_side" and sbs.size == (32, 24)
        frames = list(sbs)
    assert len(frames) == 2 and frames[1].t_right == pytest.approx(0.05)
    assert abs(int(frames[0].left[5, 5, 0]) - 30) < 8
    assert abs(int(frames[0].right[5, 5, 0]) - 225) < 8


def test_video_errors(tmp_path: Path) -> None:
    good = _write_video(tmp_path / "good.mp4", [1, 2, 3])
    with pytest.raises(SourceError, match=r"video .*missing\.mp4' does not exist"):
        VideoSource(tmp_path / "missing.mp4", good)
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00garbage" * 64)
    with pytest.raises(SourceError, match=r"cannot open video .*bad\.mp4"):
        VideoSource(good, bad)
    bigger = _write_video(tmp_path / "big.mp4", [1, 2, 3], w=48)
    with pytest.raises(SourceError, match=r"differ in frame size.*32x24.*48x24"):
        VideoSource(good, bigger)
    shorter = _write_video(tmp_path / "short.mp4", [1, 2])
    with pytest.raises(SourceError, match=r"differ in length.*3 frames.*has 2"):
        VideoSource(good, shorter)
    odd = _write_video(tmp_path / "odd.mp4", [1], w=34)
    VideoSource(odd)  # 34 is even: fine
    odd = _write_video(tmp_path / "odd2.mp4", [1], w=35)
    if int(cv2.VideoCapture(str(odd)).get(cv2.CAP_PROP_FRAME_WIDTH)) % 2:
        with pytest.raises(SourceError, match="even width"):
            VideoSource(odd)


class _ShortCapture:
    """Wraps a capture so it stops after n frames although its header says more."""

    def __init__(self, inner: object, n: int) -> None:
        self.inner, self.n = inner, n

    def read(self) -> tuple[bool, object]:
        if self.n == 0:
            return False, None
        self.n -= 1
        return self.inner.read()  # type: ignore[attr-defined]

    def release(self) -> None:
        self.inner.release()  # type: ignore[attr-defined]


def test_video_ending_early_keeps_every_complete_pair(tmp_path: Path) -> None:
    left = _write_video(tmp_path / "l.mp4", [1, 2, 3, 4])
    right = _write_video(tmp_path / "r.mp4", [1, 2, 3, 4])
    source = VideoSource(left, right)
    source._captures[1] = _ShortCapture(source._captures[1], 2)
    frames = list(source)
    assert [f.index for f in frames] == [0, 1]
    assert source.end_reason is not None and "differ in length" in source.end_reason


# ----------------------------------------------------------------- cameras


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def set(self, t: float) -> None:
        self.now = t

    def __call__(self) -> float:
        return self.now


def _fake_pair(
    t_left: list[float], t_right: list[float], clock: _Clock | None = None
) -> CameraSource:
    images_l = [_image(i) for i in range(len(t_left))]
    images_r = [_image(100 + i) for i in range(len(t_right))]
    setter = clock.set if clock is not None else None
    captures = iter([FakeCapture(images_l, t_left, setter), FakeCapture(images_r, t_right, setter)])
    return CameraSource(
        0,
        1,
        sync_threshold=0.005,
        max_drops=5,
        timestamps="host" if clock is not None else "device",
        capture_factory=lambda _d: next(captures),
        clock=clock or _Clock(),
    )


def test_camera_pairs_by_dropping_the_earlier_camera() -> None:
    # Right camera lags by 2 frames of 30 Hz at first, and has a 1 ms offset.
    period = 1 / 30
    t_left = [i * period for i in range(10)]
    t_right = [(i - 2) * period + 0.001 for i in range(12)]
    source = _fake_pair(t_left, t_right)
    frames = list(source)
    assert all(abs(f.skew) <= 0.005 for f in frames)
    # First pair: left frame 0 with right frame 2 (right dropped twice).
    assert int(frames[0].right[0, 0, 0]) == 102 and int(frames[0].left[0, 0, 0]) == 0
    stats = source.stats
    assert stats.dropped_right == 2 and stats.dropped_left == 0 and stats.pairs == 10
    assert [f.index for f in frames] == list(range(10))
    # The left camera runs out first: a clean end with the reason, every pair kept.
    assert source.end_reason is not None and "left camera 0" in source.end_reason


def test_camera_host_timestamps_and_disconnect_mid_run() -> None:
    clock = _Clock()
    t = [i * 0.02 for i in range(6)]
    source = _fake_pair(t, [x + 0.001 for x in t[:4]], clock)
    frames = list(source)
    assert len(frames) == 4
    assert frames[0].t_left == 0.0 and frames[0].t_right == pytest.approx(0.001)
    assert "right camera 1 stopped delivering" in (source.end_reason or "")


def test_camera_unsynchronisable_and_open_errors() -> None:
    source = _fake_pair([0.0] * 10, [1.0 + 0.1 * i for i in range(10)])
    with pytest.raises(SourceError, match=r"cannot be synchronised.*threshold 5.0 ms"):
        list(source)

    class Closed(FakeCapture):
        def isOpened(self) -> bool:
            return False

    with pytest.raises(SourceError, match="cannot open the left camera 7"):
        CameraSource(7, 8, capture_factory=lambda d: Closed([_image(0)], [0.0]))
    sizes = iter([FakeCapture([_image(0)], [0.0]), FakeCapture([_image(0, w=40)], [0.0])])
    with pytest.raises(SourceError, match="different sizes: left 32x24, right 40x24"):
        CameraSource(0, 1, capture_factory=lambda d: next(sizes))
    with pytest.raises(ConfigError, match="sync_threshold"):
        CameraSource(
            0, 1, sync_threshold=-1.0, capture_factory=lambda d: FakeCapture([_image(0)], [0.0])
        )


def test_playback_cameras_need_pairing_and_end_cleanly() -> None:
    from handbridge.io.sources import PlaybackCameras

    frames = [StereoFrame(_image(i), _image(100 + i), i / 15, i / 15, i) for i in range(6)]
    cams = PlaybackCameras(frames, 15.0, (32, 24))
    source = CameraSource(0, 1, timestamps="device", capture_factory=cams.capture)
    got = list(source)
    assert [int(f.left[0, 0, 0]) for f in got] == list(range(6))
    assert [int(f.right[0, 0, 0]) for f in got] == [100 + i for i in range(6)]
    assert source.stats.dropped_right == 1  # the stale first right frame
    assert all(f.skew == pytest.approx(0.003) for f in got)
    assert "stopped delivering" in (source.end_reason or "")


def test_auto_timestamps_prefer_the_device_clock() -> None:
    t = [1.0 + i / 30 for i in range(5)]
    caps = iter([FakeCapture([_image(0)], t), FakeCapture([_image(1)], [x + 0.002 for x in t])])
    source = CameraSource(0, 1, capture_factory=lambda d: next(caps), clock=_Clock())
    frames = list(source)
    assert source.timestamps == "device" and frames[2].t_left == pytest.approx(t[2])

    class NoClock(FakeCapture):
        def get(self, prop: int) -> float:
            return 0.0 if prop == cv2.CAP_PROP_POS_MSEC else super().get(prop)

    clock = _Clock()
    caps2 = iter([NoClock([_image(0)], t, clock.set), NoClock([_image(1)], t, clock.set)])
    source = CameraSource(0, 1, capture_factory=lambda d: next(caps2), clock=clock)
    assert len(list(source)) == 5 and source.timestamps == "host"


def test_real_camera_that_does_not_exist() -> None:
    with pytest.raises(SourceError, match="cannot open the left camera"):
        CameraSource("/nonexistent/video-device-xyz", "/nonexistent/other")


# ----------------------------------------------------------------- open_source


def test_open_source_dispatch(tmp_path: Path) -> None:
    left = _write_video(tmp_path / "l.mp4", [1, 2])
    right = _write_video(tmp_path / "r.mp4", [1, 2])
    assert isinstance(open_source([left, right]), VideoSource)
    assert open_source([left]).layout == "side_by_side"  # type: ignore[attr-defined]
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    cv2.imwrite(str(tmp_path / "left" / "0.png"), _image(0))
    cv2.imwrite(str(tmp_path / "right" / "0.png"), _image(0))
    assert isinstance(open_source([tmp_path]), ImageFolderSource)
    with pytest.raises(SourceError, match="does not exist"):
        open_source([tmp_path / "x.mp4"])
    with pytest.raises(SourceError, match="mix a folder and a file"):
        open_source([tmp_path, left])
    with pytest.raises(SourceError, match="camera:LEFT,RIGHT"):
        open_source(["camera:zero"])
    with pytest.raises(SourceError, match="one or two inputs"):
        open_source([left, left, left])
