"""``iacli calibrate`` time on 20,000 samples x 6 joints (issue 12's target: <= 60 s on 2 cores).

    python bench/bench_calibrate.py [--samples 20000] [--form momentum,per_sample]
                                    [--logs 8 --scheduler local:2]

The LWA-4P of configs/lwa4p_guess.yaml (one uncertain body, friction in intervals, motor
current): one robot drawn in the box, simulated free motion at 500 Hz (iacli.simulation:
controller, noise), written to CSV, calibrated with the defaults (level 2 then level 1,
margin 10 %, declared noise bound). Printed per row form: the wall time of
:func:`iacli.calibration.calibrate` (reading and rows included), its linear programs, and a
same-run baseline: ``samples`` pinocchio ``rnea`` calls in a Python loop.

``--logs K`` cuts the motion into K logs; ``--scheduler`` (e.g. ``local:2``) calibrates them
once here and once on that Dask cluster (one task per log's rows and per linear program;
the cluster's start-up time printed apart) and checks that both give the same quantities.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from bench_detect import rnea_baseline  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--form", default="momentum,per_sample")
    ap.add_argument("--logs", type=int, default=1)
    ap.add_argument("--scheduler", default=None)
    a = ap.parse_args(argv)

    from iacli import load_config
    from iacli.calibration import CalibrationOptions, calibrate
    from iacli.dynamics.model import build_model
    from iacli.logs.write import write_log
    from iacli.simulation import draw_true_params, simulate

    cfg = load_config(ROOT / "configs" / "lwa4p_guess.yaml")
    model = build_model(cfg)
    dt = 0.002
    tp = draw_true_params(model, "random", rng=np.random.default_rng(7))
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "free.csv"
        sim = simulate(cfg, duration=a.samples * dt, dt=dt, seed=11, true_params=tp,
                       model=model)
        write_log(log, sim.log, cfg.joints, "csv")
        logs = split_csv(log, a.logs)
        print(f"LWA-4P, {len(sim.log.t)} samples x {cfg.n} joints, 500 Hz, {len(logs)} log(s)")
        times: dict[str, float] = {}
        for form in a.form.split(","):
            t0 = time.perf_counter()
            res = calibrate(cfg, logs, CalibrationOptions(form=form))
            secs = times[form] = time.perf_counter() - t0
            lps = res.level1.lp_count + (res.level2.lp_count if res.level2 else 0)
            ident = sum(q.identified for q in res.quantities)
            print(f"  {form:10s} {secs:6.1f} s  ({lps} LPs, {ident} of "
                  f"{len(res.quantities)} quantities identified)")
            if a.scheduler:
                times[f"{form} on {a.scheduler}"] = on_cluster(cfg, logs, form, a.scheduler,
                                                               res.quantities)
    us = rnea_baseline(model)
    base = us * a.samples / 1e6
    print(f"  baseline: pinocchio rnea {us:.2f} us/sample -> {base:.3f} s for {a.samples} "
          "samples; calibration = " + ", ".join(f"{f} {t / base:.0f}x" for f, t in
                                                times.items()) + " that")
    return 0


def split_csv(path: Path, k: int) -> list[Path]:
    """``path`` (an iacli CSV: header lines, then one row per sample) cut into ``k`` logs."""
    if k <= 1:
        return [path]
    lines = path.read_text().splitlines(keepends=True)
    head = list(itertools.takewhile(lambda ln: not (ln[:1].isdigit() or ln[:1] == "-"),
                                    lines))
    body = lines[len(head):]
    out = []
    for i in range(k):
        p = path.with_name(f"{path.stem}_{i}.csv")
        p.write_text("".join(head + body[i * len(body) // k:(i + 1) * len(body) // k]))
        out.append(p)
    return out


def on_cluster(cfg: Any, logs: list[Path], form: str, spec: str, expected: Any) -> float:
    """Calibration time on the Dask cluster ``spec`` (start-up printed apart)."""
    from iacli.calibration import CalibrationOptions, calibrate
    from iacli.fleet.cluster import dask_client
    from iacli.fleet.runner import cluster_map

    t0 = time.perf_counter()
    with dask_client(spec) as client:
        t1 = time.perf_counter()
        # warm every worker (imports, kernels loaded): one log each
        calibrate(cfg, logs[:max(1, len(client.scheduler_info()["workers"]))],
                  CalibrationOptions(form=form), cluster_map(client))
        t2 = time.perf_counter()
        res = calibrate(cfg, logs, CalibrationOptions(form=form), cluster_map(client))
        secs = time.perf_counter() - t2
    same = "same quantities" if res.quantities == expected else "QUANTITIES DIFFER"
    print(f"  {form:10s} {secs:6.1f} s on {spec} ({same}; cluster start {t1 - t0:.1f} s, "
          f"first task on each worker {t2 - t1:.1f} s)")
    return secs


if __name__ == "__main__":
    sys.exit(main())
