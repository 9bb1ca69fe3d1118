"""Batch work over many captures: independent, resumable tasks on Ray (or in-process).

Ray is optional (the ``[batch]`` extra); importing this package never imports it.
"""

from handbridge.batch.runner import (
    CONNECT_TIMEOUT,
    BatchConfig,
    BatchError,
    BatchReport,
    plan,
    run_batch,
)
from handbridge.batch.tasks import OPS, ItemResult, TaskOptions, output_path, run_item

__all__ = [
    "CONNECT_TIMEOUT",
    "OPS",
    "BatchConfig",
    "BatchError",
    "BatchReport",
    "ItemResult",
    "TaskOptions",
    "output_path",
    "plan",
    "run_batch",
    "run_item",
]
