"""``iacli calibrate`` on a simulated torque-sensor arm at 1 kHz: width after calibration
against the true model's noise.

The Panda-like set-up of bench/bench_momentum.py (the Panda of example-robot-data, joint
torque sensors with 0.1 N·m noise, velocity noise up to 0.02 rad/s, masses +-10 %, COMs
+-1 cm, inertias +-20 % on links 1-7, friction intervals, momentum form, 5 Hz first-order
filter). One robot drawn in the box; two free-motion logs calibrate (momentum rows, level 2
then level 1, margin 10 %, declared noise bound), two are held out.

Printed per joint on the held-out logs: the mean filtered width before and after, its
shares (parameters, per-sample term, friction band, velocity error) after, and the true
model's noise: the filtered measurement error of the true robot (torque-sensor noise plus
the simulated disturbance, through the same filter), as its largest deviation from its mean
(the half-width any sound band must at least have with exact parameters; the sensor noise
is redrawn with the simulator's distribution, uniform in +-0.1 N·m).

    python scripts/panda_calibration_study.py [--duration 10]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "scripts"))
import bench_momentum as bm  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0)
    a = ap.parse_args(argv)

    from iacli import load_config
    from iacli.calibration import CalibrationOptions, calibrate
    from iacli.config_write import dump_config
    from iacli.detection.detector import Detector
    from iacli.detection.momentum import RecursiveFilter
    from iacli.dynamics.model import build_model
    from iacli.logs.base import MemoryLog
    from iacli.logs.write import write_log
    from iacli.simulation import NoiseSettings, draw_true_params, simulate

    tmp = Path(tempfile.mkdtemp(prefix="iacli-panda-cal-"))
    urdf = bm.panda_arm_urdf(tmp)
    if urdf is None:
        raise SystemExit("example-robot-data (the Panda URDF) is not installed")
    cfg_path = bm.config(tmp, urdf, "momentum")
    cfg = load_config(cfg_path)
    model = build_model(cfg)
    tp = draw_true_params(model, "random", rng=np.random.default_rng(3))
    noise = NoiseSettings(velocity=bm.VEL_NOISE, effort=bm.TAU_NOISE, disturbance_fraction=0.3)
    sims = [simulate(cfg, duration=a.duration, dt=bm.DT, t0=1.0, seed=s, noise=noise,
                     true_params=tp, model=model) for s in range(4)]
    paths = []
    for k, s in enumerate(sims[:2]):
        p = tmp / f"free{k}.csv"
        write_log(p, s.log, cfg.joints, "csv")
        paths.append(p)
    t0 = time.perf_counter()
    res = calibrate(cfg, paths, CalibrationOptions())
    secs = time.perf_counter() - t0
    out = tmp / "cal.yaml"
    out.write_text(dump_config(res.config, out), encoding="utf-8")
    after_model = build_model(load_config(out))
    filt = RecursiveFilter(cfg.detection.filter, 1.0 / bm.DT)
    n = cfg.n
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("before", "after", "noise")}
    shares: dict[str, list[np.ndarray]] = {}
    events = 0
    rng = np.random.default_rng(0)
    for s in sims[2:]:
        rb = Detector(model).run(MemoryLog(s.log))
        ra = Detector(after_model).run(MemoryLog(s.log))
        events += len(ra.events)
        rows["before"].append(np.array(rb.width_mean))
        rows["after"].append(np.array(ra.width_mean))
        for k, v in (ra.width_share or {}).items():
            shares.setdefault(k, []).append(np.array(v))
        # the true model's measurement error: the true disturbance plus the sensor noise
        # (uniform in +-TAU_NOISE, redrawn with the simulator's distribution)
        err = s.disturbance + rng.uniform(-bm.TAU_NOISE, bm.TAU_NOISE, s.disturbance.shape)
        ef, _ = filt.apply(np.asarray(err), None)
        rows["noise"].append(np.max(np.abs(ef - ef.mean(axis=0)), axis=0))
    mean = {k: np.mean(v, axis=0) for k, v in rows.items()}
    print(f"Panda-like arm, 1 kHz, {len(sims[0].log.t)} samples per log; calibrated on 2 logs "
          f"in {secs:.1f} s; {sum(q.identified for q in res.quantities)} of "
          f"{len(res.quantities)} quantities identified; held-out events {events}")
    print(f"{'joint':14s} {'declared':>9s} {'calibrated':>10s} {'ratio':>6s} "
          f"{'2 x noise':>9s}  shares after (half-widths, N·m)")
    for j in range(n):
        sh = ", ".join(f"{k} {np.mean(v, axis=0)[j]:.2f}" for k, v in shares.items())
        print(f"{cfg.joints[j]:14s} {mean['before'][j]:9.2f} {mean['after'][j]:10.2f} "
              f"{mean['after'][j] / mean['before'][j]:6.2f} {2 * mean['noise'][j]:9.3f}  {sh}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
