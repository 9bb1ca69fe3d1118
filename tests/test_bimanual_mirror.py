"""A side test's frame whose own fit is accepted at 0.30 px runs no spare fit
(`BimanualConfig.side_mirror_px` 0.33: under the 0.36 px at which a model of the other
side was ever accepted on a hand); a fit at 0.40 px still has the spare fitted."""

from __future__ import annotations

from types import SimpleNamespace

from test_bimanual import RIG

from handbridge.vision.bimanual import BimanualTracker


def test_an_own_fit_under_any_mirror_fit_runs_no_spare() -> None:
    sides = BimanualTracker(RIG).sides
    assert sides.beyond_spare(SimpleNamespace(fit_rms=0.30))  # type: ignore[arg-type]
    assert not sides.beyond_spare(SimpleNamespace(fit_rms=0.40))  # type: ignore[arg-type]
    assert not sides.beyond_spare(SimpleNamespace(fit_rms=None))  # type: ignore[arg-type]
