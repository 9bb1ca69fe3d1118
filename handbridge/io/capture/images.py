"""Camera images in a capture: zstd (raw BGR, lossless, fast), png, jpeg."""

from __future__ import annotations

from typing import Literal

import numpy as np

from handbridge.errors import RecordingError, choices

ImageFormat = Literal["zstd", "png", "jpeg"]
IMAGE_FORMATS: tuple[str, ...] = ("zstd", "png", "jpeg")
"""Camera image encodings: "zstd" (raw BGR bytes, zstd level 1: lossless and fast, ~1 ms a
640x480 image, handbridge-specific), "png" (lossless, standard, 5-50 ms), "jpeg" (lossy,
small, standard; replays approximately)."""
MAX_IMAGE_SIDE = 8192
"""Largest image width or height [px] the reader accepts (bounds decompression)."""


def encode_image(image: np.ndarray, image_format: str, jpeg_quality: int = 90) -> bytes:
    """(H, W, 3) uint8 BGR image -> bytes in ``image_format`` (see `IMAGE_FORMATS`)."""
    if image_format == "zstd":
        import zstandard

        return bytes(zstandard.ZstdCompressor(level=1).compress(image.tobytes()))
    import cv2

    if image_format == "png":
        ok, encoded = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    elif image_format == "jpeg":
        ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    else:
        raise RecordingError(
            f"image format {image_format!r} unknown; valid: {choices(IMAGE_FORMATS)}"
        )
    if not ok:
        raise RecordingError(f"OpenCV cannot encode a {image.shape} image as {image_format}")
    return bytes(encoded.tobytes())


def decode_image(data: bytes, image_format: str, width: int, height: int) -> np.ndarray | None:
    """Bytes from `encode_image` -> (H, W, 3) uint8 BGR, or None if they do not decode."""
    if image_format == "zstd":
        import zstandard

        if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE):
            return None
        size = width * height * 3
        try:
            raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except zstandard.ZstdError:
            return None
        if len(raw) != size:
            return None
        return np.frombuffer(raw, np.uint8).reshape(height, width, 3).copy()
    import cv2

    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None or (width and (image.shape[1], image.shape[0]) != (width, height)):
        return None
    return np.ascontiguousarray(image)
