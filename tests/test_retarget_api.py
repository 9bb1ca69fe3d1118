"""The public API of handbridge.retarget."""

from __future__ import annotations

import handbridge.retarget as retarget


def test_all_names_exist() -> None:
    missing = [n for n in retarget.__all__ if not hasattr(retarget, n)]
    assert not missing
    assert len(set(retarget.__all__)) == len(retarget.__all__)
