"""mink's private collision-limit internals that `BoxFilteredCollisionLimit` builds on are
the ones it was written against (mink 1.3.0): a mink release that changes any of them
fails here, before it can change the constraint silently.

`handbridge.retarget.collision_limit.BoxFilteredCollisionLimit` overrides
``_construct_geom_id_pairs`` and ``_broadphase_survivors``, calls
``_collision_pairs_to_geom_id_pairs`` and ``compute_contact_normal_jacobian``, and reads
the ``_normal``, ``_jac1``, ``_jac2`` buffers that ``__init__`` makes;
``compute_qp_inequalities`` is what calls the broad-phase hook. When this test fails after
a mink upgrade: read the new sources, adapt the subclass (tests/test_retarget_fingertip.py
checks that its constraint equals mink's own), then record the new fingerprints here and
widen the pin in pyproject.toml and constraints.txt.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import inspect
from collections.abc import Callable
from typing import Any

import pytest
from mink.limits import collision_avoidance_limit as mink_collision

LIMIT = mink_collision.CollisionAvoidanceLimit

CHECKED_VERSION = "1.3.0"
"""The mink release whose sources the fingerprints below were taken from."""

FINGERPRINTS: dict[str, tuple[tuple[str, ...], str]] = {
    "CollisionAvoidanceLimit.__init__": (
        (
            "self",
            "model",
            "geom_pairs",
            "gain",
            "minimum_distance_from_collisions",
            "collision_detection_distance",
            "bound_relaxation",
            "broadphase",
        ),
        "2a62c298604cd260",
    ),
    "CollisionAvoidanceLimit.compute_qp_inequalities": (
        ("self", "configuration", "dt"),
        "ba08e0155db40422",
    ),
    "CollisionAvoidanceLimit._construct_geom_id_pairs": (
        ("self", "geom_pairs"),
        "20ab9297788ced60",
    ),
    "CollisionAvoidanceLimit._collision_pairs_to_geom_id_pairs": (
        ("self", "collision_pairs"),
        "f7ab4bce55803d85",
    ),
    "CollisionAvoidanceLimit._broadphase_survivors": (("self", "data"), "bb54fe8361899d9d"),
    "compute_contact_normal_jacobian": (
        ("model", "data", "geom1_id", "geom2_id", "fromto", "normal", "jac1", "jac2"),
        "650dceb01879ba1f",
    ),
}
"""Qualified name -> (parameter names, first 16 hex digits of the SHA-256 of its source)."""


def _function(qualname: str) -> Callable[..., Any]:
    owner: Any = mink_collision
    for part in qualname.split("."):
        owner = getattr(owner, part, None)
        if owner is None:
            pytest.fail(f"mink {importlib.metadata.version('mink')} has no {qualname}")
    return owner  # type: ignore[no-any-return]


@pytest.mark.parametrize("qualname", sorted(FINGERPRINTS))
def test_mink_internals_are_unchanged(qualname: str) -> None:
    params, digest = FINGERPRINTS[qualname]
    function = _function(qualname)
    assert tuple(inspect.signature(function).parameters) == params, qualname
    source = inspect.getsource(function)
    assert hashlib.sha256(source.encode()).hexdigest()[:16] == digest, (
        f"mink {importlib.metadata.version('mink')}'s {qualname} changed since mink "
        f"{CHECKED_VERSION}; see this module's docstring"
    )


def test_a_changed_source_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """The fingerprint sees a one-character change (the check can fail)."""
    original = inspect.getsource(LIMIT._broadphase_survivors)
    monkeypatch.setattr(inspect, "getsource", lambda _f: original + " ")
    with pytest.raises(AssertionError, match="changed"):
        test_mink_internals_are_unchanged("CollisionAvoidanceLimit._broadphase_survivors")
