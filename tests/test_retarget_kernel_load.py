"""A fingertip retargeter loads its compiled kernels when it is built, not on the first
frames that need them (numba loads each from its disk cache on its first call in a
process, 20-30 ms of CPU each: a hand's first retarget frames were the slowest)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Run in a fresh process: in this one another test may have called the kernels already.
PROBE = """
import json
from handbridge.retarget import build_retargeter, config_for
from handbridge.retarget import finger_search, qp_kernels, safety
build_retargeter(config_for("allegro", "right"))
kernels = {
    "finger search": finger_search._solve_fingers,
    "qp problem": qp_kernels.qp_problem,
    "row bounds": qp_kernels.row_bounds,
    "collision rows": qp_kernels.pair_rows,
    "broad phase": safety._near_pairs,
}
print(json.dumps({name: len(k.overloads) for name, k in kernels.items()}))
"""


def test_kernels_loaded_when_the_retargeter_is_built() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert all(n >= 1 for n in loaded.values()), loaded
