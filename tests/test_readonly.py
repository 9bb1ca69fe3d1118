"""handbridge.readonly: the read-only helpers every immutable value uses."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import SimulationError
from handbridge.readonly import frozen_array, readonly


def test_readonly_is_in_place_and_refuses_writes() -> None:
    a = np.zeros(3)
    assert readonly(a) is a
    with pytest.raises(ValueError, match="read-only"):
        a[0] = 1.0


def test_frozen_array_copies_checks_the_shape_and_names_the_value() -> None:
    source = [1, 2, 3]
    a = frozen_array(source, (3,), "SimState.qpos", SimulationError)
    assert a.dtype == np.float64 and not a.flags.writeable
    assert frozen_array(np.ones((2, 2)), None, "any").shape == (2, 2)
    with pytest.raises(SimulationError, match=r"SimState.qpos must have shape \(2,\), got \(3,\)"):
        frozen_array(source, (2,), "SimState.qpos", SimulationError)
