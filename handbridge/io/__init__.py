"""Input and output: frame sources, capture recording and export, the network bridge."""

from handbridge.io.sources import (
    IMAGE_SUFFIXES,
    SOURCE_KINDS,
    CameraSource,
    CameraSyncStats,
    CaptureLike,
    FakeCapture,
    FrameSource,
    ImageFolderSource,
    ImagePair,
    RecordingSource,
    VideoSource,
    open_source,
)

__all__ = [
    "IMAGE_SUFFIXES",
    "SOURCE_KINDS",
    "CameraSource",
    "CameraSyncStats",
    "CaptureLike",
    "FakeCapture",
    "FrameSource",
    "ImageFolderSource",
    "ImagePair",
    "RecordingSource",
    "VideoSource",
    "open_source",
]
