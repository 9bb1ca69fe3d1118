"""Names and indices of the human hand (handbridge.hand.joints) and the public API."""

from __future__ import annotations

import handbridge.hand as hand
from handbridge.hand import joints


def test_public_api_names_exist() -> None:
    for module in (hand, joints):
        missing = [name for name in module.__all__ if not hasattr(module, name)]
        assert missing == []


def test_keypoint_names_follow_mediapipe() -> None:
    names = joints.KEYPOINT_NAMES
    assert len(names) == 21
    assert names[:5] == ("wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip")
    assert names[5:9] == ("index_mcp", "index_pip", "index_dip", "index_tip")
    assert names[17:] == ("little_mcp", "little_pip", "little_dip", "little_tip")
    assert tuple(names[i] for i in joints.TIP_INDICES) == tuple(f"{f}_tip" for f in joints.FINGERS)
    assert joints.TIP_INDICES == (4, 8, 12, 16, 20)
    assert joints.BASE_INDICES == (1, 5, 9, 13, 17)


def test_joint_names_are_four_per_finger() -> None:
    names = joints.JOINT_NAMES
    assert len(names) == 20 and len(set(names)) == 20
    assert names[:4] == ("thumb_cmc_abd", "thumb_cmc_flex", "thumb_mcp", "thumb_ip")
    assert names[4:8] == ("index_mcp_abd", "index_mcp_flex", "index_pip", "index_dip")
    for f in joints.FINGERS:
        idx = joints.finger_joint_indices(f)
        assert all(names[i].startswith(f + "_") for i in idx)


def test_bones_form_a_tree_rooted_at_the_wrist() -> None:
    bones = joints.BONES
    assert len(bones) == 20
    children = [c for _, c in bones]
    assert sorted(children) == list(range(1, 21))  # every keypoint but the wrist, once
    parent = dict((c, p) for p, c in bones)
    for tip in joints.TIP_INDICES:
        chain = [tip]
        while chain[-1] != 0:
            chain.append(parent[chain[-1]])
        assert len(chain) == 5  # tip, two middle points, base, wrist
