"""A two-hand tracker's warm fit that the hand with its parts rejects is fitted again
on the hand blob alone (`FitDriver.alone_retry`), as the cold search that found the
hand fitted it: handover seed 41 (0.19 / 0.17 m hands, plain), the left hand's
pieces grouped with it as its parts."""

from __future__ import annotations

from test_bimanual_bar import left_hand_fitted


def test_a_hand_found_on_its_blob_alone_is_fitted_on_from_it() -> None:
    """Frames 1-15: the left hand is reported with an accepted fit within 2 cm of its
    own wrist on at least 13 of them, and never elsewhere. Before (with pieces
    grouped with the hand as its parts), each accepted cold fit (on the
    blob alone, 0.16 px) was followed by two warm fits rejected on the hand with its
    parts (1.1-1.3 px): the hand was reported on 5 of those frames, and on one more
    from a held palm 6 cm off."""
    assert left_hand_fitted(seed=41, lengths=(0.19, 0.17), frames=16) >= 13
