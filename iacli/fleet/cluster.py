"""A Dask client for ``--scheduler``: a running scheduler's address, or a LocalCluster.

``local`` / ``local:N``: a :class:`distributed.LocalCluster` of N worker processes (default:
the CPUs available to this process), one thread each; anything else is the address of a
running scheduler (``tcp://host:8786``, ``tls://...``, ``host:8786``). Dask is an optional
dependency (``pip install 'iacli[dask]'``), imported only here.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from iacli.errors import UsageError

if TYPE_CHECKING:
    from iacli.calibration.mapper import OnDone

log = logging.getLogger(__name__)

_LOCAL = re.compile(r"local(?::(\d+))?")
CONNECT_TIMEOUT_S = 10
"""How long to wait for a remote scheduler before giving up."""
WORKER_ENV = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}
"""Environment of a LocalCluster's worker processes: one BLAS / OpenMP thread each."""
MAX_LOCAL_WORKERS = 256
"""``local:N`` above this is refused (a LocalCluster of one machine)."""


def local_workers(spec: str) -> int | None:
    """N of ``local[:N]`` (``local``: the available CPUs), ``None`` for an address;
    :class:`~iacli.errors.UsageError` for ``local:0``, ``local:x`` or N above
    :data:`MAX_LOCAL_WORKERS`; a warning when N exceeds the CPUs."""
    if not spec.startswith("local"):
        return None
    m = _LOCAL.fullmatch(spec)
    if m is None or (m.group(1) is not None and int(m.group(1)) < 1):
        raise UsageError(f"--scheduler {spec}: expected local, local:N with N >= 1, or a "
                         "scheduler address such as tcp://host:8786")
    cpus = _cpus()
    if m.group(1) is None:
        return cpus
    n = int(m.group(1))
    if n > MAX_LOCAL_WORKERS:
        raise UsageError(f"--scheduler {spec}: at most {MAX_LOCAL_WORKERS} local worker "
                         "processes; for more, start a scheduler and workers (dask scheduler,"
                         " dask worker) and give its address")
    if n > cpus:
        log.warning("--scheduler %s: %d worker processes on %d CPUs (each task keeps a "
                    "core busy)", spec, n, cpus)
    return n


def _cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                       # not on Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def dask_client(spec: str) -> Iterator[Any]:
    """A connected :class:`distributed.Client` for ``spec`` (module doc), closed (and the
    LocalCluster shut down) on exit."""
    n = local_workers(spec)
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise UsageError(f"--scheduler {spec}: needs Dask (pip install 'iacli[dask]', "
                         "or dask[distributed])") from None
    if not logging.getLogger("iacli").isEnabledFor(logging.DEBUG):
        # (after the import, which sets its own levels) Dask's lines are not iacli's: a
        # log's failure is its one line in the summary
        for name in ("distributed", "dask"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
    if n is not None:
        # a worker that dies is replaced and its task rerun once; then the task fails.
        # No MALLOC_TRIM_THRESHOLD_ (Dask's default sets it to 64 KiB, which turns off
        # glibc's adaptive mmap threshold: every large numpy temporary is mapped and
        # unmapped again, and a log took 35 % longer in a worker than in this process)
        with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                              "distributed.nanny.pre-spawn-environ": WORKER_ENV}), \
                LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                             dashboard_address=":0", silence_logs=logging.CRITICAL) as cluster, \
                Client(cluster) as client:
            log.info("LocalCluster of %d worker processes", n)
            from iacli.fleet.worker_logging import WorkerLogging

            client.register_plugin(WorkerLogging(logging.getLogger("iacli").getEffectiveLevel()))
            yield client
        return
    try:
        client = Client(spec, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--scheduler {spec}: cannot connect ({exc})") from None
    try:
        log.info("connected to %s (%d workers)", spec,
                 len(client.scheduler_info().get("workers", {})))
        yield client
    finally:
        client.close()


@contextmanager
def cluster_mapper(spec: str | None, name: str = "task", on_done: OnDone | None = None
                   ) -> Iterator[Any]:
    """A :class:`~iacli.calibration.mapper.Mapper`: this process's for ``spec`` ``None``,
    else one task per item on the cluster of ``spec`` (:func:`dask_client`,
    :func:`~iacli.fleet.runner.cluster_map`), shut down on exit; ``on_done(phase, done,
    total)`` after each item."""
    if spec is None:
        from iacli.calibration.mapper import SerialMap

        yield SerialMap(on_done)
        return
    from iacli.fleet.runner import cluster_map

    with dask_client(spec) as client:
        yield cluster_map(client, name, on_done)
