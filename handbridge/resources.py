"""The data shipped inside the package, found with `importlib.resources`.

Everything handbridge reads at run time lives under ``handbridge/data/`` and is installed
with the package (a wheel, ``pip install .`` or an editable install alike):

- ``skin_default.npz``: the default skin colour model (`handbridge.vision.SkinModel`);
- ``human_hand.yaml``: the human hand model defaults (`handbridge.hand.load_hand_config`);
- ``robots/<robot>[_<side>].yaml``: the per-robot retarget configs;
- ``calib/*.yaml``: the shipped stereo rigs (OpenCV FileStorage YAML);
- ``scenes/table.xml``, ``scenes/objects/*.xml``: the MJCF simulation scenes.

The files are read by path (MuJoCo and OpenCV open file names), so the package must be
installed as files on disk, which pip always does.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from handbridge.errors import HandbridgeError

DATA_PACKAGE = "handbridge"
"""The package whose ``data/`` folder holds the shipped files."""


def data_path(*parts: str) -> Path:
    """The path of a shipped data file or folder, e.g. ``data_path("robots")``.

    Args:
        parts: path components below ``handbridge/data/``.

    Raises:
        HandbridgeError: when the package is not installed as files on disk (a zip
            import), so the data have no path MuJoCo or OpenCV could open.
    """
    root = resources.files(DATA_PACKAGE) / "data"
    if not isinstance(root, Path):
        raise HandbridgeError(
            f"handbridge's data folder {root!s} is not on the file system (a zipped "
            "install?); install handbridge with pip so its data files are unpacked"
        )
    return root.joinpath(*parts)


__all__ = ["DATA_PACKAGE", "data_path"]
