"""Evidence for ``iacli calibrate`` (docs/calibrate.md): before/after on simulated robots.

    python scripts/calibration_study.py [--robots lwa4p,ur5] [--duration 20] [--seed 7]

Per robot (the LWA-4P of configs/lwa4p_guess.yaml; the UR5 of example-robot-data with a
loose hand-set box: payload 0-5 kg, friction, rotor inertia, [d] = +-3 N·m), one true
robot is drawn inside the declared box, then simulated (iacli.simulation: controller,
noise, acceleration error):

- 2 free-motion logs to calibrate on, 4 held-out free-motion logs, and the same 4 held-out
  motions with a hit and a push (25 N·m);
- calibrated with level 2 (declared noise bound, the default), level 1 only, and level 2
  with ``noise="fit"``, margin 10 %;
- every config replayed through the detector: mean filtered envelope width per joint on
  the held-out logs, false alarms on the held-out free logs, collisions detected and the
  detection delay, and whether the calibrated box still contains the true robot.

Prints Markdown tables. Takes 2-4 minutes per robot on 2 cores.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import logging
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from iacli import load_config
from iacli.calibration import CalibrationOptions, calibrate
from iacli.config_write import dump_config
from iacli.detection.detector import Detector, log_spec
from iacli.dynamics.model import build_model
from iacli.logs import open_log
from iacli.logs.write import write_log
from iacli.reports.calibrate_report import short_key
from iacli.simulation import default_collisions, draw_true_params, outside_box, simulate

ROOT = Path(__file__).resolve().parents[1]
UR5_REL = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"


def ur5_config(tmp: Path) -> Path:
    dist = importlib.metadata.distribution("example-robot-data")
    urdf = Path(str(dist.locate_file(UR5_REL)))
    eff = {"shoulder_pan_joint": 150, "shoulder_lift_joint": 150, "elbow_joint": 150,
           "wrist_1_joint": 28, "wrist_2_joint": 28, "wrist_3_joint": 28}
    data: dict[str, Any] = {
        "robot": {"urdf": str(urdf)},
        "limits": {"torque": {j: [-e, e] for j, e in eff.items()}},
        # reflected rotor inertias and friction of a UR5's size, guessed wide
        "motors": {"rotor_inertia": {"all": [0.2, 0.6], "wrist_1_joint": [0.05, 0.15],
                                     "wrist_2_joint": [0.05, 0.15],
                                     "wrist_3_joint": [0.05, 0.15]}},
        "friction": {"viscous": {"all": [0.5, 2.0]},
                     "coulomb": {"all": [2.0, 6.0], "wrist_1_joint": [0.5, 1.5],
                                 "wrist_2_joint": [0.5, 1.5], "wrist_3_joint": [0.5, 1.5]},
                     "coulomb_extra": {"all": [-0.3, 0.3]},
                     "zero_velocity_band": {"all": [-0.01, 0.01]}},
        "disturbance": {"all": [-3.0, 3.0]},
        "acceleration_error": {"all": [-0.2, 0.2]},
        # the simulator's velocity noise (2e-4 rad/s) plus rounding: the momentum form's
        "velocity_error": {"all": 2.1e-4},
        "uncertainty": {"payload": {"name": "gripper", "link": "tool0", "mass": [0.0, 5.0],
                                    "com": {"z": [0.0, 0.1]}}},
        "detection": {"signal": "torque", "filter": {"type": "lowpass", "cutoff_hz": 10}},
    }
    p = tmp / "ur5_guess.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def study(name: str, cfg_path: Path, tmp: Path, duration: float, seed: int) -> None:
    cfg = load_config(cfg_path)
    rm = build_model(cfg)
    tp = draw_true_params(rm, "random", rng=np.random.default_rng(seed))
    logs: dict[str, list[Path]] = {"cal": [], "hold": [], "coll": []}
    colls = default_collisions(cfg, duration, 1.0)
    t0 = time.perf_counter()
    for k in range(6):
        res = simulate(cfg, duration=duration, t0=1.0, seed=100 + k, true_params=tp, model=rm)
        p = tmp / f"{name}_free{k}.csv"
        write_log(p, res.log, cfg.joints, "csv")
        logs["cal" if k < 2 else "hold"].append(p)
        if k >= 2:
            res = simulate(cfg, duration=duration, t0=1.0, seed=100 + k, true_params=tp,
                           model=rm, collisions=colls)
            p = tmp / f"{name}_coll{k}.csv"
            write_log(p, res.log, cfg.joints, "csv")
            logs["coll"].append(p)
    print(f"\n## {name}: {len(logs['cal'])} calibration logs, {len(logs['hold'])} held-out "
          f"free logs, {len(logs['coll'])} collision logs of {duration:g} s "
          f"(simulated in {time.perf_counter() - t0:.0f} s)\n")
    configs: dict[str, Path] = {"declared": cfg_path}
    notes: dict[str, str] = {}
    for label, opt in (("level 2", CalibrationOptions()),
                       ("level 1", CalibrationOptions(level=1)),
                       ("level 2, noise fit", CalibrationOptions(noise="fit"))):
        t1 = time.perf_counter()
        res = calibrate(cfg, logs["cal"], opt)
        out = tmp / f"{name}_{label.replace(' ', '_').replace(',', '')}.yaml"
        out.write_text(dump_config(res.config, out))
        configs[label] = out
        # coulomb_extra + disturbance is sized as one per-sample term: not checked part by part
        miss = [m.split(": ", 1)[-1] for m in outside_box(build_model(res.config), tp)
                if not m.startswith("true params: coulomb_extra.")]
        ident = [short_key(q.key) for q in res.quantities
                 if q.identified and not q.key.startswith("disturbance")]
        notes[label] = (f"{time.perf_counter() - t1:.1f} s, "
                        f"{res.level2.lp_count if res.level2 else 0} + {res.level1.lp_count} LPs;"
                        f" true robot inside: {'yes' if not miss else 'NO: ' + ', '.join(miss)};"
                        f" identified: {', '.join(ident) or 'none'}")
    rows = []
    for label, path in configs.items():
        c = load_config(path)
        det = Detector(build_model(c))
        widths = []
        fa = 0
        for p in logs["hold"]:
            r = det.run(open_log(p, log_spec(c)))
            widths.append(r.width_mean)
            fa += len(r.events)
        found = 0
        delays: dict[str, list[float]] = {"hit": [], "push": []}
        for p in logs["coll"]:
            r = det.run(open_log(p, log_spec(c)))
            for col in colls:
                hits = [e for e in r.events if e.t_start <= col.t_end and e.t_end >= col.t_start]
                if hits:
                    found += 1
                    delays[col.kind].append(min(e.t_start for e in hits) - col.t_start)
        rows.append((label, np.mean(widths, axis=0), fa, found, delays))
    unit = "A" if cfg.detection.signal == "current" else "N·m"
    print(f"| config | mean width per joint ({unit}), held-out | false alarms (held-out free)"
          " | collisions found | delay hit / push (ms, median) |")
    print("|---|---|---|---|---|")
    for label, w, fa, found, delays in rows:
        d = " / ".join(f"{1e3 * float(np.median(v)):.0f}" if v else "-"
                       for v in delays.values())
        print(f"| {label} | {', '.join(f'{x:.3g}' for x in w)} | {fa} | "
              f"{found}/{2 * len(logs['coll'])} | {d} |")
    base = rows[0][1]
    print("\nwidth ratio calibrated / declared (mean over joints): " + "; ".join(
        f"{label} {float(np.mean(w / base)):.3f}" for label, w, *_ in rows[1:]))
    for label, note in notes.items():
        print(f"- {label}: {note}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", default="lwa4p,ur5")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for robot in args.robots.split(","):
            if robot == "lwa4p":
                study("LWA-4P", ROOT / "configs" / "lwa4p_guess.yaml", tmp, args.duration,
                      args.seed)
            elif robot == "ur5":
                study("UR5", ur5_config(tmp), tmp, args.duration, args.seed)
            else:
                print(f"unknown robot {robot!r}", file=sys.stderr)
                return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
