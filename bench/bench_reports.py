"""Size and time of ``iacli detect --out`` at each report level (LWA-4P, 6 joints).

    python bench/bench_reports.py [--samples 100000] [--contacts 5] [--workdir DIR]

Builds the periodic free-motion log of bench_detect.py (2 ms samples, current signal) with
``--contacts`` contacts of 60 ms (3 A on joint 3, spread over the log), then runs
``iacli detect --out`` with ``--report full``, ``full --decimate 10``, ``events`` and
``summary``, and prints per level the size of every report file scaled to 1e5 samples, the
samples written and the wall time; in the same run ``--out``-less detection (the report's
cost is the difference) and pinocchio.rnea's nominal torque in a Python loop (us/sample).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detect import CONFIG, DT, periodic_log, rnea_baseline

from iacli import load_config
from iacli.dynamics.model import build_model
from iacli.logs.write import write_log

LEVELS = (("full", ()), ("full, --decimate 10", ("--decimate", "10")),
          ("events", ("--report", "events")), ("summary", ("--report", "summary")))


def _detect(log: Path, out: Path | None, extra: tuple[str, ...]) -> float:
    cmd = [sys.executable, "-m", "iacli", "detect", str(CONFIG), str(log), "--quiet",
           "--jobs", "1", *(("--out", str(out)) if out is not None else ()), *extra]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if res.returncode not in (0, 1):
        raise SystemExit(f"iacli detect failed ({res.returncode}): {res.stderr.strip()}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--contacts", type=int, default=5)
    ap.add_argument("--workdir", type=Path, default=None)
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="iacli-bench-reports-"))
    work.mkdir(parents=True, exist_ok=True)
    model = build_model(load_config(CONFIG))
    log = work / f"contacts_{args.samples}.csv"
    if not log.exists():
        chunk = periodic_log(model, args.samples)
        span = round(0.06 / DT)
        for k in range(args.contacts):
            a = (k + 1) * args.samples // (args.contacts + 1)
            chunk.effort[a:a + span, 2] += 3.0
        write_log(log, chunk, model.config.joints, "csv")
    scale = 1e5 / args.samples
    base = _detect(log, None, ())
    print(f"log: {args.samples} samples, {args.contacts} contacts; rnea baseline "
          f"{rnea_baseline(model):.2f} us/sample; detect without --out {base:.1f} s")
    print(f"{'level':<22} {'written':>9} {'envelope.csv':>13} {'report.mcap':>12} "
          f"{'PNGs':>8} {'json+md':>8}  {'time':>6}   (MB per 1e5 samples)")
    for name, extra in LEVELS:
        out = work / f"rep_{name.replace(' ', '').replace(',', '_')}"
        dt = _detect(log, out, extra)
        rep = json.loads((out / "report.json").read_text())

        def mb(pattern: str, out: Path = out) -> float:
            return sum(f.stat().st_size for f in out.glob(pattern)) / 1e6 * scale

        print(f"{name:<22} {rep['report']['samples_written']:>9} {mb('envelope.csv'):>13.2f} "
              f"{mb('report.mcap'):>12.2f} {mb('*.png'):>8.2f} "
              f"{mb('report.*[dn]') + mb('foxglove-layout.json'):>8.3f}  {dt:>5.1f}s   "
              f"events {len(rep['events'])}, pages {len(rep['report']['event_pages'])}")


if __name__ == "__main__":
    main()
