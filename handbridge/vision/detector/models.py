"""The MediaPipe Hands model files: where they live and how they get there.

``mediapipe`` 0.10.21 is the last wheel that ships its palm-detection and hand-landmark
TFLite models inside the package. That wheel pins ``numpy<2`` and pulls
``opencv-contrib-python``, which conflict with handbridge's numpy 2 and OpenCV 5, so
handbridge does not install it: at set-up time the two model files are taken out of the
wheel (downloaded from the package registry with ``pip download``, or read from a wheel
already on disk) into the user cache, checked against their SHA-256, and run by the
LiteRT interpreter (``ai-edge-litert``). Nothing is downloaded at run time::

    python -m handbridge.vision.detector install [--wheel mediapipe-0.10.21-...whl]
    python -m handbridge.vision.detector status
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from handbridge.cache import cache_root
from handbridge.errors import HandbridgeError

MEDIAPIPE_VERSION: Final = "0.10.21"
"""The mediapipe wheel the model files come from."""


@dataclass(frozen=True)
class ModelFile:
    """One model file inside the mediapipe wheel.

    Attributes:
        name: file name in the cache.
        member: path inside the wheel.
        sha256: hex digest of the file.
    """

    name: str
    member: str
    sha256: str


PALM_MODEL: Final = ModelFile(
    "palm_detection_full.tflite",
    "mediapipe/modules/palm_detection/palm_detection_full.tflite",
    "1b14e9422c6ad006cde6581a46c8b90dd573c07ab7f3934b5589e7cea3f89a54",
)
LANDMARK_MODEL: Final = ModelFile(
    "hand_landmark_full.tflite",
    "mediapipe/modules/hand_landmark/hand_landmark_full.tflite",
    "11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3",
)
LANDMARK_LITE_MODEL: Final = ModelFile(
    "hand_landmark_lite.tflite",
    "mediapipe/modules/hand_landmark/hand_landmark_lite.tflite",
    "048edd3645c9bf7397d19a9f6e3a42957d6e414c9bea6598030a2e9b624156e6",
)
"""The smaller landmark model (half the full one's time), for crops around a tracked
hand (`MediaPipeConfig.track_model`)."""
MODEL_FILES: Final = (PALM_MODEL, LANDMARK_MODEL, LANDMARK_LITE_MODEL)

INSTALL_HINT: Final = (
    "install the detector with: pip install 'handbridge[vision]' -c constraints.txt && "
    "python -m handbridge.vision.detector install"
)


class DetectorUnavailable(HandbridgeError):
    """The keypoint detector's runtime or model files are not installed."""


def cache_dir() -> Path:
    """Folder of the model files, in handbridge's user cache (`handbridge.cache`)."""
    return cache_root() / f"mediapipe-{MEDIAPIPE_VERSION}"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def model_path(model: ModelFile) -> Path:
    """Path of an installed, intact model file.

    Raises:
        DetectorUnavailable: when it is missing or its checksum differs (says how to
            install it).
    """
    path = cache_dir() / model.name
    if not path.is_file():
        raise DetectorUnavailable(f"model file {str(path)!r} is missing; {INSTALL_HINT}")
    if _sha256(path) != model.sha256:
        raise DetectorUnavailable(
            f"model file {str(path)!r} is corrupt (checksum differs); {INSTALL_HINT}"
        )
    return path


def missing_models() -> list[str]:
    """Names of the model files not installed (empty when all are there and intact)."""
    out = []
    for m in MODEL_FILES:
        try:
            model_path(m)
        except DetectorUnavailable:
            out.append(m.name)
    return out


def install_from_wheel(wheel: Path, dest: Path | None = None) -> list[Path]:
    """Copy the model files out of a mediapipe wheel into the cache, checked.

    Raises:
        DetectorUnavailable: when the wheel lacks a file or a checksum differs.
    """
    dest = dest or cache_dir()
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        for m in MODEL_FILES:
            if m.member not in names:
                raise DetectorUnavailable(
                    f"{wheel.name} has no {m.member}: use the mediapipe {MEDIAPIPE_VERSION} "
                    "wheel (later wheels do not bundle the models)"
                )
            tmp = dest / (m.name + ".part")
            with zf.open(m.member) as src, tmp.open("wb") as dst:
                shutil.copyfileobj(src, dst)
            if _sha256(tmp) != m.sha256:
                tmp.unlink()
                raise DetectorUnavailable(f"{m.member} in {wheel.name}: checksum differs")
            tmp.replace(dest / m.name)
            out.append(dest / m.name)
    return out


def download_wheel(folder: Path) -> Path:
    """Fetch the mediapipe wheel (no dependencies) from the package registry with pip.

    Raises:
        DetectorUnavailable: when pip fails (its output is in the message).
    """
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--no-deps",
        "--only-binary=:all:",
        f"mediapipe=={MEDIAPIPE_VERSION}",
        "-d",
        str(folder),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wheels = sorted(folder.glob(f"mediapipe-{MEDIAPIPE_VERSION}-*.whl"))
    if res.returncode != 0 or not wheels:
        raise DetectorUnavailable(
            f"'pip download mediapipe=={MEDIAPIPE_VERSION}' failed: {res.stderr.strip()[-400:]}"
        )
    return wheels[0]


def main(argv: list[str] | None = None) -> int:
    """``python -m handbridge.vision.detector install|status``."""
    ap = argparse.ArgumentParser(
        prog="python -m handbridge.vision.detector",
        description="Install the MediaPipe Hands model files into the user cache "
        "(set-up time only; handbridge never downloads at run time).",
        epilog="example: python -m handbridge.vision.detector install",
    )
    ap.add_argument("action", choices=("install", "status"))
    ap.add_argument("--wheel", type=Path, help="a mediapipe 0.10.21 wheel already on disk")
    args = ap.parse_args(argv)
    if args.action == "status":
        missing = missing_models()
        print(f"cache: {cache_dir()}")
        print("missing: " + ", ".join(missing) if missing else "models: installed")
        return 1 if missing else 0
    try:
        if args.wheel is not None:
            paths = install_from_wheel(args.wheel)
        else:
            with tempfile.TemporaryDirectory() as tmp:
                paths = install_from_wheel(download_wheel(Path(tmp)))
    except (DetectorUnavailable, OSError, zipfile.BadZipFile) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"installed {p}")
    return 0
