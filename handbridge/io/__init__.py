"""Input and output: frame sources, capture recording and export, the network bridge, sinks.

Heavy dependencies (OpenCV, mcap, pyzmq, h5py) are imported inside the functions that
use them, so importing this package is cheap.
"""

from handbridge.io.bridge import (
    BRIDGE_VERSION,
    DEFAULT_ENDPOINT,
    KINDS,
    BridgeMessage,
    BridgeStats,
    CurveKeys,
    Publisher,
    Subscriber,
    make_keys,
    parse_endpoint,
)
from handbridge.io.capture import (
    CAPTURE_VERSION,
    CaptureConfig,
    CaptureMessage,
    CaptureReader,
    CaptureSummary,
    CaptureWriter,
)
from handbridge.io.sources import (
    IMAGE_SUFFIXES,
    CameraSource,
    CameraSyncStats,
    CaptureLike,
    FakeCapture,
    FrameSource,
    ImageFolderSource,
    PlaybackCameras,
    RecordingSource,
    VideoSource,
    open_source,
)

__all__ = [
    "BRIDGE_VERSION",
    "CAPTURE_VERSION",
    "DEFAULT_ENDPOINT",
    "IMAGE_SUFFIXES",
    "KINDS",
    "BridgeMessage",
    "BridgeStats",
    "CameraSource",
    "CameraSyncStats",
    "CaptureConfig",
    "CaptureLike",
    "CaptureMessage",
    "CaptureReader",
    "CaptureSummary",
    "CaptureWriter",
    "CurveKeys",
    "FakeCapture",
    "FrameSource",
    "ImageFolderSource",
    "PlaybackCameras",
    "Publisher",
    "RecordingSource",
    "Subscriber",
    "VideoSource",
    "make_keys",
    "open_source",
    "parse_endpoint",
]
