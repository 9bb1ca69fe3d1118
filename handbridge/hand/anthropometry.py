"""Anthropometric tables that scale the hand model from one number, the hand length.

Hand length is the distance [m] from the wrist keypoint to the tip of the extended middle
finger. Segment lengths come from a published ratio table; the palm layout, the joint
ranges and the soft-tissue sizes are documented model choices, each with its source or
its reason.
"""

from __future__ import annotations

from typing import Final

import numpy as np

BUCHHOLZ_1992: Final[dict[str, tuple[float, ...]]] = {
    "thumb": (0.251, 0.196, 0.158),
    "index": (0.374, 0.265, 0.143, 0.097),
    "middle": (0.373, 0.277, 0.170, 0.108),
    "ring": (0.336, 0.259, 0.165, 0.107),
    "little": (0.295, 0.206, 0.117, 0.093),
}
"""Segment lengths as fractions of hand length.

Buchholz, B., Armstrong, T. J., Goldstein, S. A. (1992), "Anthropometric data for
describing the kinematics of the human hand", Ergonomics 35(3), 261-273, segment-length
coefficients (joint centre to joint centre; the distal segment to the fingertip), as
reproduced in later hand-model literature. Thumb: metacarpal, proximal, distal phalanx.
Other fingers: metacarpal, proximal, middle, distal phalanx.
"""

DEFAULT_HAND_LENGTH: Final = 0.18
HAND_LENGTH_RANGE: Final = (0.1, 0.3)
"""Plausible hand lengths, wrist to the extended middle fingertip [m] (children to the
largest adults); a model or keypoints outside are refused as wrong units."""
"""Hand length [m] of the default model (a mid-sized adult hand)."""

# The middle MCP sits on +z at hand length minus the middle finger's three phalanges, so
# that the extended middle fingertip lies exactly one hand length from the wrist.
_MIDDLE_MCP_Z: Final = 1.0 - sum(BUCHHOLZ_1992["middle"][1:])

PALM_LAYOUT: Final[dict[str, tuple[float, float, float]]] = {
    # Model choice (Buchholz et al. give segment lengths, not a palm layout):
    # - the index and middle MCPs span the plane x = 0 (this is what fixes the hand
    #   frame's y axis, as in ../shared/data); the ring and little MCPs lie a little volar
    #   of it, the transverse metacarpal arch of a relaxed hand (the 4th and 5th
    #   carpometacarpal joints flex);
    # - MCP z follows the metacarpal-length differences of BUCHHOLZ_1992 relative to the
    #   middle finger (carpometacarpal joints of fingers 2-5 taken on one line);
    # - lateral MCP spacing about 0.1 hand length (a finger's breadth at the knuckle);
    # - the thumb CMC radial and distal of the wrist and a little volar of the palm plane
    #   (the thenar eminence), near where MediaPipe places it.
    "thumb": (0.04, 0.15, 0.13),
    "index": (0.0, 0.12, _MIDDLE_MCP_Z + (0.374 - 0.373)),
    "middle": (0.0, 0.0, _MIDDLE_MCP_Z),
    "ring": (0.03, -0.10, _MIDDLE_MCP_Z - (0.373 - 0.336)),
    "little": (0.06, -0.19, _MIDDLE_MCP_Z - (0.373 - 0.295)),
}
"""Finger base (thumb CMC, MCPs) positions in the right-hand frame, as fractions of hand
length: (x volar, y toward the thumb, z toward the middle MCP)."""

METACARPAL_CONVERGENCE: Final = 0.35
"""How far proximal of the wrist [hand lengths] the axes of metacarpals 2-5 meet.

Model choice: the metacarpal bases on the carpus are about half as far apart as their
heads, so their axes meet roughly one metacarpal length proximal of the carpometacarpal
row, about a third of a hand length proximal of the wrist. The extended finger at zero
abduction continues that axis, which fans the fingers out slightly."""

FINGERTIP_RADIUS: Final[dict[str, float]] = {
    # Model choice: half the breadth of the distal phalanx of an adult hand (about 16-20
    # mm for the thumb, 14-17 mm for the fingers at hand length 0.18-0.19 m).
    "thumb": 0.055,
    "index": 0.045,
    "middle": 0.046,
    "ring": 0.043,
    "little": 0.038,
}
"""Radius of the fingertip sphere (rendering, tip detection), fraction of hand length."""

PALM_HALF_THICKNESS: Final = 0.08
"""Half the palm thickness at the metacarpal heads (~30 mm thick at hand length 0.18 m),
fraction of hand length. Model choice for rendering."""


def _deg(lo: float, hi: float) -> tuple[float, float]:
    return (float(np.deg2rad(lo)), float(np.deg2rad(hi)))


FINGER_FLEXION_DEG: Final[dict[str, tuple[float, float]]] = {
    "mcp_flex": (-25.0, 95.0),
    "pip": (0.0, 105.0),
    "dip": (0.0, 85.0),
}
"""Flexion ranges [deg] of the four fingers' joints, the same for each finger."""
FINGER_ABDUCTION_DEG: Final[dict[str, tuple[float, float]]] = {
    "index": (-20.0, 20.0),
    "middle": (-15.0, 15.0),
    "ring": (-20.0, 15.0),
    "little": (-30.0, 15.0),
}
"""MCP abduction range [deg] of each finger (wider on the little finger's ulnar side)."""

JOINT_RANGES_DEG: Final[dict[str, tuple[float, float]]] = {
    # Sign conventions (see handbridge.hand.model): flexion positive toward the palm;
    # finger abduction positive toward the thumb (radial) side; thumb_cmc_abd positive
    # away from the palm plane toward the palm side (palmar abduction); thumb_cmc_flex
    # positive toward the little-finger MCP (opposition).
    #
    # Flexion/extension of the fingers: active ranges of Hume, M. C., Gellman, H.,
    # McKellop, H., Brumfield, R. H. (1990), "Functional range of motion of the joints of
    # the hand", J. Hand Surg. 15A(2), 240-243 (MCP ~100 deg, PIP ~105 deg, DIP ~85 deg
    # active flexion; thumb MCP ~56 deg, IP ~73 deg), with the MCP hyperextension and
    # the static abduction limits of the finger model of Cobos, S., Ferre, M., Sanchez
    # Uran, M. A., Ortego, J., Pena, C. (2008), "Efficient human hand kinematics for
    # manipulation tasks", IEEE/RSJ IROS, 2246-2251 (MCP abduction about +-15-20 deg;
    # wider on the little finger's ulnar side).
    # The coupled joints (<f>_dip, thumb_ip) take coupling x the range of the joint they
    # follow; the values here are for the uncoupled reading only and are not used by the
    # coupled model.
    "thumb_cmc_abd": (-10.0, 80.0),
    "thumb_cmc_flex": (-20.0, 55.0),
    "thumb_mcp": (0.0, 60.0),
    "thumb_ip": (0.0, 80.0),
    **{
        name: limits
        for finger, abduction in FINGER_ABDUCTION_DEG.items()
        for name, limits in (
            (f"{finger}_mcp_abd", abduction),
            *((f"{finger}_{joint}", flexion) for joint, flexion in FINGER_FLEXION_DEG.items()),
        )
    },
}
"""Joint ranges of motion [deg] of the right hand model, by joint name."""


def joint_ranges() -> dict[str, tuple[float, float]]:
    """`JOINT_RANGES_DEG` in radians."""
    return {name: _deg(lo, hi) for name, (lo, hi) in JOINT_RANGES_DEG.items()}


def segment_lengths(hand_length: float) -> np.ndarray:
    """(5, 3) the three moving links of each finger [m] for a hand of `hand_length` [m].

    Thumb: metacarpal, proximal, distal (its CMC is the finger base). Other fingers:
    proximal, middle, distal phalanx (their MCP is the base; the metacarpal is palm).
    """
    rows = [BUCHHOLZ_1992["thumb"]] + [
        BUCHHOLZ_1992[f][1:] for f in ("index", "middle", "ring", "little")
    ]
    return hand_length * np.array(rows, dtype=np.float64)


def base_positions(hand_length: float) -> np.ndarray:
    """(5, 3) finger base positions [m] in the right-hand frame for `hand_length` [m]."""
    rows = [PALM_LAYOUT[f] for f in ("thumb", "index", "middle", "ring", "little")]
    return hand_length * np.array(rows, dtype=np.float64)


__all__ = [
    "BUCHHOLZ_1992",
    "DEFAULT_HAND_LENGTH",
    "FINGERTIP_RADIUS",
    "FINGER_ABDUCTION_DEG",
    "FINGER_FLEXION_DEG",
    "HAND_LENGTH_RANGE",
    "JOINT_RANGES_DEG",
    "METACARPAL_CONVERGENCE",
    "PALM_HALF_THICKNESS",
    "PALM_LAYOUT",
    "base_positions",
    "joint_ranges",
    "segment_lengths",
]
