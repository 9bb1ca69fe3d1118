"""Capture files: round trip, schemas, validation, and a capture killed with SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from handbridge.errors import ConfigError, RecordingError
from handbridge.io.capture import (
    TOPIC_COMMAND,
    TOPIC_FRAME,
    TOPIC_LEFT_IMAGE,
    CaptureConfig,
    CaptureReader,
    CaptureWriter,
    schema_for_record,
    validate_record,
)
from handbridge.io.sources import RecordingSource
from handbridge.serial import array_from_record, array_to_record
from handbridge.stereo.frame import StereoFrame

REPO = Path(__file__).resolve().parent.parent


def _frame(i: int, rng: np.random.Generator) -> StereoFrame:
    left = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    right = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    return StereoFrame(left, right, 0.1 * i, 0.1 * i + 0.002, i)


def _record(i: int, rng: np.random.Generator) -> dict:
    return {
        "index": i,
        "q": array_to_record(rng.normal(size=16)),
        "success": bool(i % 2),
        "note": None if i % 3 else "x",
    }


def test_round_trip_is_bit_exact(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "c.mcap"
    written = []
    with CaptureWriter(path, {"robot": "allegro", "extra": {"a": 1}}, CaptureConfig("png")) as w:
        for i in range(5):
            frame = _frame(i, rng)
            w.write_frame(frame)
            record = _record(i, rng)
            written.append((frame, record))
            w.write_record(TOPIC_COMMAND, record, frame.timestamp, i)
    reader = CaptureReader(path)
    assert reader.metadata["robot"] == "allegro"
    assert json.loads(reader.metadata["extra"]) == {"a": 1}
    got = list(reader.messages([TOPIC_COMMAND]))
    assert [m.sequence for m in got] == list(range(5))
    for (frame, record), message in zip(written, got, strict=True):
        assert message.record == record
        assert np.array_equal(
            array_from_record(message.record["q"]), array_from_record(record["q"])
        )
        assert message.log_time == round(frame.timestamp * 1e9)
    frames = list(RecordingSource(path))
    assert len(frames) == 5
    for (frame, _), back in zip(written, frames, strict=True):
        # PNG is lossless: identical images, times and indices.
        assert np.array_equal(back.left, frame.left) and np.array_equal(back.right, frame.right)
        assert (back.t_left, back.t_right, back.index) == (frame.t_left, frame.t_right, frame.index)
    summary = reader.summary
    assert summary.image_pairs == 5 and summary.truncated is None and summary.frames == 5
    assert summary.counts[TOPIC_COMMAND] == 5 and summary.counts[TOPIC_LEFT_IMAGE] == 5


def test_zstd_images_are_lossless_and_bad_data_is_caught(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    from handbridge.io.capture import decode_image, encode_image

    image = rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)
    path = tmp_path / "z.mcap"
    with CaptureWriter(path, config=CaptureConfig("zstd")) as w:
        w.write_frame(StereoFrame(image, image[::-1].copy(), 0.5, 0.5, 3))
    (frame,) = list(RecordingSource(path))
    assert np.array_equal(frame.left, image) and np.array_equal(frame.right, image[::-1])
    data = encode_image(image, "zstd")
    assert decode_image(data, "zstd", 40, 30) is not None
    assert decode_image(data, "zstd", 40, 29) is None, "size must match the data"
    assert decode_image(data[:-5], "zstd", 40, 30) is None
    assert decode_image(data, "zstd", 100_000, 30) is None, "bounded decompression"
    with (
        CaptureWriter(tmp_path / "g.mcap") as w,
        pytest.raises(RecordingError, match=r"want \(H, W, 3\) uint8"),
    ):
        w.write_frame(StereoFrame(image[..., 0], image[..., 0], 0.0, 0.0, 0))


def test_jpeg_images_are_small_and_close(tmp_path: Path) -> None:
    path = tmp_path / "j.mcap"
    image = np.zeros((48, 64, 3), np.uint8)
    image[:, :, 2] = np.linspace(0, 255, 64, dtype=np.uint8)[None]
    with CaptureWriter(path, config=CaptureConfig("jpeg", jpeg_quality=95)) as w:
        w.write_frame(StereoFrame(image, image, 0.0, 0.0, 0))
    (frame,) = list(RecordingSource(path))
    assert np.abs(frame.left.astype(int) - image).max() < 12


def test_schema_is_written_and_checked(tmp_path: Path, rng: np.random.Generator) -> None:
    record = _record(0, rng)
    schema = schema_for_record("t", record)
    assert schema["required"] == sorted(record)
    assert validate_record(schema, record) is None
    assert "missing keys" in (validate_record(schema, {"index": 1}) or "")
    bad = dict(record, q={"dtype": "float64", "shape": [-1], "b64": ""})
    assert "bad shape" in (validate_record(schema, bad) or "")
    assert "JSON string" in (validate_record(schema, dict(record, success="yes")) or "")
    assert "not an object" in (validate_record(schema, [1, 2]) or "")

    from mcap.reader import make_reader

    path = tmp_path / "s.mcap"
    with CaptureWriter(path) as w:
        w.write_record(TOPIC_FRAME, {"index": 0, "timings": {"track": 0.001}}, 0.0, 0)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    (sch,) = summary.schemas.values()
    assert sch.encoding == "jsonschema"
    assert json.loads(sch.data)["properties"]["timings"]["type"] == ["null", "object"]
    (ch,) = summary.channels.values()
    assert ch.topic == TOPIC_FRAME and ch.message_encoding == "json"


def _forge(path: Path, payloads: list[bytes]) -> None:
    """A capture whose TOPIC_COMMAND messages carry the given raw payloads."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("handbridge", {"format": "handbridge-capture", "version": "1"})
        schema = schema_for_record("c", {"index": 0, "q": array_to_record(np.zeros(2))})
        sid = w.register_schema("c", "jsonschema", json.dumps(schema).encode())
        cid = w.register_channel(TOPIC_COMMAND, "json", sid)
        for i, p in enumerate(payloads):
            w.add_message(cid, i, p, i, i)
        w.finish()


def test_invalid_messages_raise_or_are_dropped(tmp_path: Path) -> None:
    good = json.dumps({"index": 0, "q": array_to_record(np.ones(2))}).encode()
    path = tmp_path / "bad.mcap"
    _forge(path, [good, b"{not json", json.dumps({"index": 2}).encode(), good])
    with pytest.raises(
        RecordingError, match=r"invalid message on /robot/command frame 1: not JSON"
    ):
        list(CaptureReader(path).messages())
    lenient = CaptureReader(path, strict=False)
    assert [m.sequence for m in lenient.messages()] == [0, 3]
    assert lenient.invalid == 2 and lenient.invalid_by_topic[TOPIC_COMMAND] == 2


def test_reader_refuses_what_is_not_a_capture(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="does not exist"):
        CaptureReader(tmp_path / "none.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not mcap at all")
    with pytest.raises(RecordingError, match="not a readable MCAP file"):
        CaptureReader(junk)
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("handbridge", {"format": "handbridge-capture", "version": "99"})
        w.finish()
    with pytest.raises(RecordingError, match=r"version '99'.*reads versions 1"):
        CaptureReader(other)
    with pytest.raises(RecordingError, match="holds no camera images"):
        path = tmp_path / "noimg.mcap"
        with CaptureWriter(path) as cw:
            cw.write_record(TOPIC_FRAME, {"index": 0}, 0.0, 0)
        RecordingSource(path)


def test_writer_refuses_to_lose_data(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    CaptureWriter(path).close()
    with pytest.raises(RecordingError, match="already exists"):
        CaptureWriter(path)
    with pytest.raises(RecordingError, match="does not exist"):
        CaptureWriter(tmp_path / "no" / "c.mcap")
    with CaptureWriter(path, overwrite=True) as w:
        with pytest.raises(RecordingError, match="time >= 0"):
            w.write_record(TOPIC_FRAME, {"index": 0}, -1.0, 0)
        with pytest.raises(RecordingError, match="not JSON-able"):
            w.write_record(TOPIC_FRAME, {"index": object()}, 0.0, 0)
    with pytest.raises(RecordingError, match="is closed"):
        w.write_record(TOPIC_FRAME, {"index": 0}, 0.0, 0)
    with pytest.raises(
        ConfigError, match=r"image_format 'gif' unknown; valid: 'jpeg', 'png', 'zstd'"
    ):
        CaptureConfig("gif")  # type: ignore[arg-type]


def test_truncated_file_reads_up_to_last_complete_chunk(tmp_path: Path, rng) -> None:
    path = tmp_path / "t.mcap"
    with CaptureWriter(path, config=CaptureConfig(chunk_size=4096, flush_interval=1e9)) as w:
        for i in range(40):
            w.write_record(TOPIC_COMMAND, _record(i, rng), 0.01 * i, i)
            if i % 10 == 9:
                w.flush()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for keep in (len(data) - 40, len(data) // 2, len(data) // 3):
        cut.write_bytes(data[:keep])
        reader = CaptureReader(cut)
        got = [m.sequence for m in reader.messages()]
        assert got == list(range(len(got))), "a prefix of what was written, in order"
        assert reader.truncated is not None and "last" in reader.truncated
        assert reader.summary.truncated is not None
    assert len(got) < 40


_KILLED_WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from handbridge.io.capture import CaptureWriter, CaptureConfig
    from handbridge.stereo.frame import StereoFrame
    from handbridge.serial import array_to_record
    rng = np.random.default_rng(1)
    w = CaptureWriter(sys.argv[1], {"robot": "allegro"},
                      CaptureConfig(flush_interval=1e9, chunk_size=1 << 30))
    i = 0
    while True:
        img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        w.write_frame(StereoFrame(img, img, i * 0.01, i * 0.01, i))
        w.write_record("/robot/command", {"index": i, "q": array_to_record(np.full(4, i))},
                       i * 0.01, i)
        i += 1
        if i % 5 == 0:
            w.flush()
            print(i, flush=True)
        time.sleep(0.001)
    """
)


def test_capture_killed_with_sigkill_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        flushed = 0
        assert proc.stdout is not None
        while flushed < 20:
            line = proc.stdout.readline()
            assert line, "writer died early"
            flushed = int(line)
        # Let it write some frames into the next (unflushed) chunk, then kill it.
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    reader = CaptureReader(path)
    assert reader.metadata["robot"] == "allegro"
    commands = [m.record["index"] for m in reader.messages([TOPIC_COMMAND])]
    assert len(commands) >= flushed and commands == list(range(len(commands)))
    assert reader.truncated is not None
    frames = list(RecordingSource(path))
    assert len(frames) >= flushed and [f.index for f in frames] == list(range(len(frames)))
