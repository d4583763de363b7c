"""Reading speed and peak memory of the log readers (numbers quoted in docs/logs.md).

``python bench/bench_logs.py [--samples 100000 1000000] [--formats csv mcap ...]
[--desired] [--dir DIR]`` writes a 6-joint 1 kHz log per format with
:func:`iacli.logs.write.write_log` (skipped when the file exists in ``--dir``), then reads
each in a fresh Python process with ``chunks(65536)`` and prints samples/s and the peak
RSS growth during reading (``VmHWM`` after reading minus ``VmRSS`` before opening, with
the readers' libraries already imported and numba's compiled record scanner loaded, so
imports, numba's one-time ~55 MB and the interpreter are not counted; Linux only).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from iacli.logs.base import FloatArray, LogChunk
from iacli.logs.write import write_log

JOINTS = tuple(f"joint_{k}" for k in range(6))
SUFFIX = {"csv": ".csv", "mcap": ".mcap", "ros1": ".bag", "ros2-mcap": "_mcap",
          "ros2-sqlite3": "_db3"}

_CHILD = r"""
import json, sys, time
import pandas, rosbags.rosbag1, rosbags.rosbag2, mcap.reader, mcap_ros2.decoder, zstandard
import iacli.logs.bagio, iacli.logs.csvlog, iacli.logs.mcaplog, iacli.logs.rosbag
import iacli.logs.mcapopen
from iacli.logs import LogSpec, open_log
from iacli.logs.mcapscan import scan_messages
scan_messages(b"")  # numba's one-time load (~55 MB, shared with the exact engine)

def status_kb(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0

path = sys.argv[1]
spec = LogSpec(tuple(json.loads(sys.argv[2])))
base = status_kb("VmRSS")
t0 = time.perf_counter()
reader = open_log(path, spec)
n = 0
for chunk in reader.chunks(65536):
    n += len(chunk)
dt = time.perf_counter() - t0
peak = status_kb("VmHWM")  # not ru_maxrss: it survives exec() from a big parent
print(json.dumps({"samples": n, "seconds": dt, "peak_mb": (peak - base) / 1024,
                  "format": reader.report.format}))
"""


def make_chunk(n: int, desired: bool, seed: int = 0) -> LogChunk:
    """A 6-joint 1 kHz random walk starting at t = 1.7e9 s."""
    rng = np.random.default_rng(seed)
    t: FloatArray = 1.7e9 + np.arange(n, dtype=np.float64) * 1e-3
    pos: FloatArray = np.cumsum(rng.normal(size=(n, 6)) * 1e-3, axis=0)
    vel = rng.normal(size=(n, 6))
    eff = rng.normal(size=(n, 6))
    if desired:
        return LogChunk(t, pos, vel, eff, pos + 1e-3, vel, 0.1 * vel)
    return LogChunk(t, pos, vel, eff)


def run(samples: list[int], formats: list[str], desired: bool, folder: Path) -> list[dict[
        str, object]]:
    """Write (if needed) and read every (samples, format); return one result per pair."""
    out = []
    for n in samples:
        chunk: LogChunk | None = None
        for fmt in formats:
            path = folder / f"bench_{n}{'_d' if desired else ''}{SUFFIX[fmt]}"
            if not path.exists():
                chunk = chunk if chunk is not None else make_chunk(n, desired)
                write_log(path, chunk, JOINTS, fmt)
            res = subprocess.run([sys.executable, "-c", _CHILD, str(path),
                                  json.dumps(list(JOINTS))], capture_output=True, text=True,
                                 check=True)
            r = json.loads(res.stdout)
            r.update(file_format=fmt, n=n, desired=desired,
                     samples_per_s=r["samples"] / r["seconds"])
            out.append(r)
            sys.stdout.write(f"{fmt:13s} {n:>8d} samples{' +desired' if desired else ''}: "
                             f"{r['seconds']:6.2f} s, {r['samples_per_s']:9.0f} samples/s, "
                             f"peak RSS +{r['peak_mb']:6.1f} MB ({r['format']})\n")
            sys.stdout.flush()
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=float, nargs="+", default=[1e5, 1e6])
    ap.add_argument("--formats", nargs="+", default=["csv", "mcap", "ros2-mcap", "ros1"])
    ap.add_argument("--desired", action="store_true", help="also write controller states")
    ap.add_argument("--dir", type=Path, default=None, help="keep the logs here")
    args = ap.parse_args(argv)
    if args.dir is None:
        with tempfile.TemporaryDirectory() as d:
            run([int(s) for s in args.samples], args.formats, args.desired, Path(d))
    else:
        args.dir.mkdir(parents=True, exist_ok=True)
        run([int(s) for s in args.samples], args.formats, args.desired, args.dir)


if __name__ == "__main__":
    main()
