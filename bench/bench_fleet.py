"""Many logs at once: ``iacli detect LOG...`` here, with ``--jobs 2``, and on a Dask
LocalCluster (``--scheduler local:2``), on one machine.

    python bench/bench_fleet.py [--logs 64] [--samples 100000] [--workdir DIR]

One periodic free-motion log of the LWA-4P (bench_detect.py, CSV, 2 ms samples), linked
``--logs`` times under different names; each mode replays all of them through the library
call the command makes (:func:`iacli.fleet.detect.detect_logs`, no report files) and prints
logs/s and samples/s; for the cluster also its start-up (workers importing iacli and loading
the compiled kernels, once per run), the scheduler overhead per log (wall time minus the
tasks' own time over the workers) and the peak RSS of each worker. Same-run baseline:
pinocchio.rnea's nominal torque in a Python loop (us/sample).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detect import CONFIG, periodic_log, rnea_baseline

from iacli import load_config
from iacli.dynamics.model import build_model
from iacli.fleet.cluster import dask_client
from iacli.fleet.detect import detect_logs, detector_for
from iacli.logs.write import write_log


def _logs(work: Path, n_logs: int, samples: int) -> list[Path]:
    model = build_model(load_config(CONFIG))
    src = work / f"free_{samples}.csv"
    if not src.exists():
        write_log(src, periodic_log(model, samples), model.config.joints, "csv")
    paths = []
    for k in range(n_logs):
        p = work / "fleet" / f"log_{k:03d}.csv"
        p.parent.mkdir(exist_ok=True)
        if not p.exists():
            os.link(src, p)
        paths.append(p)
    return paths


def _report(name: str, wall: float, n_logs: int, samples: int, extra: str = "") -> None:
    print(f"{name:<26} {wall:7.1f} s  {n_logs / wall:6.2f} logs/s  "
          f"{n_logs * samples / wall / 1e3:7.1f}k samples/s{extra}")


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", type=int, default=64)
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--workdir", type=Path,
                    default=Path(tempfile.gettempdir()) / "iacli-bench-fleet")
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    logs = _logs(args.workdir, args.logs, args.samples)
    model = build_model(load_config(CONFIG))
    print(f"{args.logs} logs x {args.samples} samples (LWA-4P, momentum form); rnea "
          f"baseline {rnea_baseline(model):.2f} us/sample")
    detect_logs(CONFIG, logs[:1], jobs=1)                 # compile / load the kernels
    for name, jobs in (("local, --jobs 1", 1), ("local, --jobs 2", 2)):
        detector_for(CONFIG, "exact", jobs)
        t0 = time.perf_counter()
        out = detect_logs(CONFIG, logs, jobs=jobs)
        wall = time.perf_counter() - t0
        assert all(o.status == "ok" for o in out), [o.error for o in out if o.error]
        _report(name, wall, args.logs, args.samples)
    t0 = time.perf_counter()
    with dask_client("local:2") as client:
        client.run(lambda: detector_for(CONFIG, "exact", 1))   # imports, kernels, model
        start = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = detect_logs(CONFIG, logs, jobs=1, client=client)
        wall = time.perf_counter() - t0
        assert all(o.status == "ok" for o in out), [o.error for o in out if o.error]
        busy = sum(o.elapsed_s for o in out) / 2
        rss = client.run(_peak_rss_mb)
    _report("--scheduler local:2", wall, args.logs, args.samples,
            f"  (start-up {start:.1f} s, overhead {1e3 * (wall - busy) / args.logs:.0f} "
            f"ms/log, peak RSS per worker {', '.join(f'{v:.0f}' for v in rss.values())} MB)")


if __name__ == "__main__":
    main()
