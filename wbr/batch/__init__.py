"""Whole datasets: every clip × robot solved on a pool of workers, resumable, failures isolated.

``run_batch(BatchConfig(...))`` finds the clips (``inputs``), skips those OUTDIR's manifest
shows done with the same options (``run``), runs the rest on local worker processes
(``local``) or Ray actors (``ray_pool``), all through one task function (``task``) and one
scheduler (``scheduler``), and appends a record per clip × robot to ``OUTDIR/manifest.jsonl``
(``manifest``). Importing this package loads no robot, solver or Ray.
"""

from wbr.batch.manifest import MANIFEST_NAME, ClipRecord, latest_by_output, read_manifest
from wbr.batch.options import SolveOptions
from wbr.batch.run import BatchConfig, BatchResult, run_batch

__all__ = [
    "MANIFEST_NAME",
    "BatchConfig",
    "BatchResult",
    "ClipRecord",
    "SolveOptions",
    "latest_by_output",
    "read_manifest",
    "run_batch",
]
