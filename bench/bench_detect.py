"""End-to-end benchmark of ``iacli detect`` on a long 6-DoF log (LWA-4P).

    python bench/bench_detect.py [--samples 1000000] [--workdir DIR] [--jobs 2]

Builds a periodic free-motion log (every joint a sum of two sines, effort = the nominal
model's current, desired position/velocity/acceleration from the controller), writes it as
CSV and as a rosbag2 MCAP bag (cached in --workdir), then prints for each format and method
the samples/s of reading + envelope + filtering + events (library call, no report files),
with 1 and --jobs worker processes; in the same run, pinocchio.rnea's nominal torque in a
Python loop (us/sample) as the baseline. Then the peak RSS of the ``iacli detect`` command
for two log lengths (memory must not grow with the log), and the detection figures on the
shipped simulated samples (samples/lwa4p/detect: detection rate, delay, false alarms).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from iacli import load_config, torque_envelope
from iacli.detection.detector import Detector, log_spec
from iacli.dynamics.model import build_model
from iacli.logs import open_log
from iacli.logs.base import LogChunk
from iacli.logs.write import write_log

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "lwa4p_detect.yaml"
PAPER = ROOT / "configs" / "lwa4p_detect_paper.yaml"     # the per-sample form (eq. 20)
DT = 0.002
PERIOD = 10_000        # samples of one motion period (20 s)


def periodic_log(model: object, samples: int) -> LogChunk:
    """A free-motion log of ``samples`` samples repeating one 20 s period."""
    t1 = np.arange(PERIOD) * DT
    w = 2 * np.pi / (PERIOD * DT) * np.array([1, 2, 3, 1, 2, 4])
    amp = np.array([0.8, 0.5, 0.6, 0.7, 0.9, 1.0])
    q = amp * (np.sin(w * t1[:, None]) + 0.3 * np.sin(2 * w * t1[:, None] + 1.0))
    qd = amp * w * (np.cos(w * t1[:, None]) + 0.6 * np.cos(2 * w * t1[:, None] + 1.0))
    qdd = -amp * w**2 * (np.sin(w * t1[:, None]) + 1.2 * np.sin(2 * w * t1[:, None] + 1.0))
    env = torque_envelope(model, q, qd, qdd, unit="current")  # type: ignore[arg-type]
    reps = -(-samples // PERIOD)

    def tile(a: np.ndarray) -> np.ndarray:
        return np.tile(a, (reps, 1))[:samples]

    t = np.arange(samples) * DT + 1.0
    return LogChunk(t, tile(q), tile(qd), tile(env.nominal), tile(q), tile(qd), tile(qdd))


def rnea_baseline(model: object, n: int = 50_000) -> float:
    pm = model.pin_model  # type: ignore[attr-defined]
    d = pm.createData()
    rng = np.random.default_rng(0)
    q, v, a = (rng.uniform(-1, 1, (n, pm.nv)) for _ in range(3))
    t0 = time.perf_counter()
    for k in range(n):
        pin.rnea(pm, d, q[k], v[k], a[k])
    return (time.perf_counter() - t0) / n * 1e6


def ensure_logs(work: Path, model: object, samples: int) -> dict[str, Path]:
    work.mkdir(parents=True, exist_ok=True)
    out = {"csv": work / f"free_{samples}.csv", "ros2-mcap": work / f"free_{samples}_mcap"}
    if all(p.exists() for p in out.values()):
        return out
    t0 = time.perf_counter()
    chunk = periodic_log(model, samples)
    joints = model.config.joints  # type: ignore[attr-defined]
    for fmt, p in out.items():
        if not p.exists():
            write_log(p, chunk, joints, fmt)
    print(f"(wrote {samples}-sample logs in {time.perf_counter() - t0:.1f} s: "
          f"{', '.join(str(p) for p in out.values())})")
    return out


def peak_rss_mb(args: list[str]) -> tuple[float, float]:
    """Peak RSS (MB) and wall time of a child process (fresh interpreter each)."""
    code = ("import resource, subprocess, sys, time; t0 = time.perf_counter(); "
            "r = subprocess.run(sys.argv[1:]); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, "
            "time.perf_counter() - t0, r.returncode)")
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         check=True)
    kb, wall, rc = res.stdout.split()[-3:]
    if rc not in ("0", "1"):
        raise SystemExit(f"iacli detect failed (exit {rc}): {res.stderr.strip()}")
    return float(kb) / 1024.0, float(wall)


def simulated_figures(model: object) -> None:
    base = ROOT / "samples" / "lwa4p" / "detect"
    truth_p = base / "ground_truth.json"
    if not truth_p.exists():
        print("\n(no simulated samples in samples/lwa4p/detect)")
        return
    truth = json.loads(truth_p.read_text())
    print("\nsimulated samples (samples/lwa4p/detect, exact):")
    det = Detector(model, "exact")  # type: ignore[arg-type]
    cfg = model.config  # type: ignore[attr-defined]
    for stem, entry in truth.get("logs", {}).items():
        for fname in entry["files"]:
            path = base / fname
            res = det.run(open_log(path, log_spec(cfg)))
            spans = [(c["t_start"], c["t_end"]) for c in entry.get("collisions", [])]
            delays = []
            for a, b in spans:
                hit = [e for e in res.events if a <= e.t_start <= b + 0.5]
                if hit:
                    delays.append(hit[0].t_start - a)
            false_alarms = sum(1 for e in res.events
                               if not any(a <= e.t_start <= b + 0.5 for a, b in spans))
            print(f"  {fname:<24} collisions {len(spans)}, detected {len(delays)}, delays "
                  f"{', '.join(f'{1e3 * d:.0f} ms' for d in delays) or '-'}, false alarms "
                  f"{false_alarms}, events {len(res.events)} ({stem})")
    print("  free-motion simulations (iacli.simulation, 6 s each), exact:")
    from iacli.simulation import simulate

    alarms = samples = 0
    for seed in range(6):
        for mode in ("random", "vertex", "nominal"):
            sim = simulate(cfg, duration=6.0, seed=100 + seed, true_params=mode, t0=1.0,
                           model=model)  # type: ignore[arg-type]
            from iacli.logs.base import MemoryLog

            res = det.run(MemoryLog(sim.log))
            alarms += len(res.events)
            samples += res.samples
    print(f"    18 logs (seeds 100-105 x random/vertex/nominal parameters), {samples} samples: "
          f"{alarms} false alarms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--short", type=int, default=200_000, help="shorter log for memory")
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "iacli-bench")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--skip-memory", action="store_true")
    args = ap.parse_args()
    cfg = load_config(CONFIG)
    model = build_model(cfg)
    base = rnea_baseline(model)
    print(f"baseline: pinocchio.rnea (nominal), Python loop: {base:.2f} us/sample")
    logs = ensure_logs(args.workdir, model, args.samples)
    print(f"\n{args.samples} samples, 6 joints, signal {cfg.detection.signal}, filter "
          f"{cfg.detection.filter.kind}; end to end (read + envelope + filter + events):")
    paper = build_model(load_config(PAPER))
    for fmt, path in logs.items():
        for form, method in (("momentum", "exact"), ("per_sample", "exact"),
                             ("per_sample", "ianea")):
            # per_sample: worker processes; momentum: the compiled per-sample kernels split
            # each block over threads (the recursion itself is sequential)
            for jobs in sorted({1, args.jobs}):
                det = Detector(model if form == "momentum" else paper, method, jobs,
                               form=form)
                t0 = time.perf_counter()
                res = det.run(open_log(path, log_spec(cfg)))
                dt = time.perf_counter() - t0
                rate = res.samples / dt
                print(f"  {fmt:<10} {form:<10} {method:<6} jobs {jobs}: {rate:10.0f} samples/s "
                      f"({1e6 / rate:6.2f} us/sample = {1e6 / rate / base:5.2f} x rnea); "
                      f"events {len(res.events)}, samples {res.samples}")
    if not args.skip_memory:
        print("\npeak RSS of `iacli detect CONFIG LOG --quiet` (exact, jobs 1):")
        short = ensure_logs(args.workdir, model, args.short)
        for n_s, lg in ((args.short, short), (args.samples, logs)):
            for fmt in ("csv", "ros2-mcap"):
                mb, wall = peak_rss_mb([sys.executable, "-m", "iacli", "detect", str(CONFIG),
                                        str(lg[fmt]), "--quiet", "--jobs", "1"])
                print(f"  {fmt:<10} {n_s:>8} samples: {mb:7.1f} MB, {wall:6.1f} s wall")
    simulated_figures(model)


if __name__ == "__main__":
    main()
