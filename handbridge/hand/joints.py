"""Names and indices of the human hand: fingers, keypoints (MediaPipe order), joints, bones.

These are the stable strings every stage maps by (robot configs, recordings, overlays);
never rely on a position in a list without going through these tables.

Keypoints follow MediaPipe Hands: 0 wrist; then for each finger (thumb, index, middle,
ring, little) four points from the base to the tip. For the thumb these are CMC, MCP, IP
and tip; for the other fingers MCP, PIP, DIP and tip. The tip is the most distal point of
the finger (where the distal link ends), as in MediaPipe.

Joints, four per finger, thumb to little (see `handbridge.hand.model` for axes and signs):

- thumb: ``thumb_cmc_abd``, ``thumb_cmc_flex``, ``thumb_mcp``, ``thumb_ip``
- others: ``<f>_mcp_abd``, ``<f>_mcp_flex``, ``<f>_pip``, ``<f>_dip``

The last joint of every finger (``<f>_dip``, ``thumb_ip``) is coupled to the one before
it (``= K * pip``); it is still named and reported.
"""

from __future__ import annotations

from typing import Final, Literal

Side = Literal["right", "left"]
"""Which hand: the model is right-handed; a left hand is its mirror."""

SIDES: Final[tuple[Side, ...]] = ("right", "left")

HAND_SIDES: Final[tuple[Side, Side]] = ("left", "right")
"""The side of each slot on a two-hand axis: hand 0 is the user's left hand, 1 the right."""

HAND_COUNTS: Final[tuple[int, ...]] = (1, 2)
"""How many hands a command, tracker or robot pair takes (``--hands``)."""

Finger = Literal["thumb", "index", "middle", "ring", "little"]

FINGERS: Final[tuple[Finger, ...]] = ("thumb", "index", "middle", "ring", "little")
"""The five fingers, in keypoint and joint order."""

_KEYPOINT_SUFFIXES: Final = {
    "thumb": ("cmc", "mcp", "ip", "tip"),
    **dict.fromkeys(FINGERS[1:], ("mcp", "pip", "dip", "tip")),
}

KEYPOINT_NAMES: Final[tuple[str, ...]] = (
    "wrist",
    *(f"{finger}_{suffix}" for finger in FINGERS for suffix in _KEYPOINT_SUFFIXES[finger]),
)
"""The 21 keypoints in MediaPipe order."""

NUM_KEYPOINTS: Final = 21
NUM_JOINTS: Final = 20
JOINTS_PER_FINGER: Final = 4

WRIST_INDEX: Final = 0

FINGER_KEYPOINTS: Final[tuple[tuple[int, int, int, int], ...]] = tuple(
    (1 + 4 * f, 2 + 4 * f, 3 + 4 * f, 4 + 4 * f) for f in range(5)
)
"""Per finger, the keypoint indices from the base (thumb CMC / MCP) to the tip."""

BASE_INDICES: Final[tuple[int, ...]] = (1, 5, 9, 13, 17)
"""Keypoint index of each finger's base: thumb CMC, index/middle/ring/little MCP."""

TIP_INDICES: Final[tuple[int, ...]] = (4, 8, 12, 16, 20)
"""Keypoint index of each fingertip."""

PALM_INDICES: Final[tuple[int, ...]] = (0, *BASE_INDICES)
"""The rigid palm points: wrist and the five finger bases (used to fit the palm pose)."""

_JOINT_SUFFIXES: Final = {
    "thumb": ("cmc_abd", "cmc_flex", "mcp", "ip"),
    **dict.fromkeys(FINGERS[1:], ("mcp_abd", "mcp_flex", "pip", "dip")),
}

JOINT_NAMES: Final[tuple[str, ...]] = tuple(
    f"{finger}_{suffix}" for finger in FINGERS for suffix in _JOINT_SUFFIXES[finger]
)
"""The 20 joint names, finger by finger (abduction, flexion, middle joint, coupled joint)."""

JOINT_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(JOINT_NAMES)}
KEYPOINT_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(KEYPOINT_NAMES)}

BONES: Final[tuple[tuple[int, int], ...]] = tuple(
    pair
    for chain in FINGER_KEYPOINTS
    for pair in ((WRIST_INDEX, chain[0]), (chain[0], chain[1]), (chain[1], chain[2]),
                 (chain[2], chain[3]))
)  # fmt: skip
"""The kinematic tree as (parent, child) keypoint index pairs: every finger base hangs
from the wrist (rigid palm), then the three links of the finger. 20 bones."""

PALM_EDGES: Final[tuple[tuple[int, int], ...]] = ((1, 5), (5, 9), (9, 13), (13, 17))
"""Extra edges across the palm for drawing (thumb base to index MCP, then MCP to MCP)."""


def finger_joint_indices(finger: Finger) -> tuple[int, int, int, int]:
    """The indices in `JOINT_NAMES` of one finger's four joints (abd, flex, middle, coupled)."""
    f = FINGERS.index(finger)
    return (4 * f, 4 * f + 1, 4 * f + 2, 4 * f + 3)


__all__ = [
    "BASE_INDICES",
    "BONES",
    "FINGERS",
    "FINGER_KEYPOINTS",
    "HAND_COUNTS",
    "HAND_SIDES",
    "JOINTS_PER_FINGER",
    "JOINT_INDEX",
    "JOINT_NAMES",
    "KEYPOINT_INDEX",
    "KEYPOINT_NAMES",
    "NUM_JOINTS",
    "NUM_KEYPOINTS",
    "PALM_EDGES",
    "PALM_INDICES",
    "SIDES",
    "TIP_INDICES",
    "WRIST_INDEX",
    "Finger",
    "Side",
    "finger_joint_indices",
]
