"""iacli's log lines on Dask workers (a worker plugin; imported only with Dask)."""

from __future__ import annotations

import logging
from typing import Any

from distributed import WorkerPlugin


class WorkerLogging(WorkerPlugin):  # type: ignore[misc]
    """A Dask worker plugin: iacli's log lines on a worker as in the CLI (``iacli:
    WARNING: ...`` on the worker's stderr, which a LocalCluster's workers share with this
    process; ``level``: the client's), not Python's bare last-resort lines."""

    def __init__(self, level: int) -> None:
        self.level = level

    def setup(self, worker: Any) -> None:
        lg = logging.getLogger("iacli")
        if not any(getattr(h, "_iacli_worker", False) for h in lg.handlers):
            h = logging.StreamHandler()
            h.setFormatter(logging.Formatter("iacli: %(levelname)s: %(message)s"))
            h._iacli_worker = True  # type: ignore[attr-defined]
            lg.addHandler(h)
        lg.setLevel(self.level)
        lg.propagate = False

    def teardown(self, worker: Any) -> None:
        pass
