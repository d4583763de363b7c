"""``iacli calibrate`` on the real UR10 free-motion logs: width ratio, false alarms on held-out
data and the smallest contact bump caught, before and after calibration.

Data and box: as scripts/ur10_study.py (the guess box :data:`ur10_study.GUESS`). The long log
``no_torque.csv`` (5.3 s) is split in time: the first half calibrates, the second half
(``held``) and ``3times.csv`` are held out. Bumps (ur10_study's raised-cosine contact, both
signs) are injected into the held-out half at three times. For comparison the same is done
*in sample* (calibrated on the whole of ``no_torque.csv``, bumps on it too: optimistic).

Calibration: the default momentum rows, level 2 then level 1, margin 10 %, with the declared
noise bound (guaranteed: the true parameters stay inside when the declared per-sample terms
hold) and with ``--noise fit`` (the smallest bound the data allow: tighter, not guaranteed).

    python scripts/ur10_calibration_study.py [--shared ../shared] [--out figures.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import ur10_study as ur

ROOT = Path(__file__).resolve().parents[1]


def split(chunk: Any, frac: float = 0.5) -> tuple[Any, Any]:
    """The log cut in time at ``frac`` of its samples."""
    k = int(frac * len(chunk.t))
    take = {f.name: getattr(chunk, f.name) for f in dataclasses.fields(chunk)}
    a = {n: (v[:k] if isinstance(v, np.ndarray) else v) for n, v in take.items()}
    b = {n: (v[k:] if isinstance(v, np.ndarray) else v) for n, v in take.items()}
    return type(chunk)(**a), type(chunk)(**b)


def bumps(det: Any, chunk: Any, offsets: tuple[float, ...],
          joints: tuple[int, ...] = (0, 1, 2, 3)) -> dict[str, float]:
    """Smallest bump (N·m) caught at every offset (s from the chunk's start), per joint and
    sign."""
    out = {}
    for j in joints:
        for sign in (1.0, -1.0):
            amps = [ur.smallest(det, chunk, j, float(chunk.t[0]) + o, sign)[0]
                    for o in offsets]
            out[f"{ur.JOINTS[j]} {'+' if sign > 0 else '-'}"] = max(amps)
    return out


def _runs(det: Any, chunks: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for name, ch in chunks.items():
        r = ur.run(det, ch)
        out[name] = {"events": len(r.events),
                     "width_mean_Nm": [w * k for w, k in zip(r.width_mean, ur.K, strict=True)]}
    return out


def study(shared: Path) -> dict[str, Any]:
    from iacli import load_config
    from iacli.calibration import CalibrationOptions, calibrate
    from iacli.config_write import dump_config
    from iacli.detection.detector import Detector
    from iacli.dynamics.model import build_model
    from iacli.logs.write import write_log

    urdf = ur.ur10_urdf()
    if urdf is None:
        raise SystemExit("example-robot-data (the UR10 URDF) is not installed")
    src = shared / "data" / "real-logs" / "ur10-ext-observer"
    full = ur.read_log(src / "no_torque.csv")
    first, held = split(full)
    chunks = {"no_torque first half (calibration)": first,
              "no_torque second half (held out)": held,
              "3times.csv (held out)": ur.read_log(src / "3times.csv")}
    out: dict[str, Any] = {"box": ur.GUESS, "cases": {}}
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        cfg = load_config(ur.write_config(tmp, urdf))
        paths = {}
        for key, ch in (("first", first), ("full", full)):
            paths[key] = tmp / f"{key}.csv"
            write_log(paths[key], ch, cfg.joints, "csv")
        declared = Detector(build_model(cfg))
        out["declared"] = {"runs": _runs(declared, {**chunks,
                                                    "no_torque.csv (calibration)": full}),
                           "bumps_held_out_Nm": bumps(declared, held, (0.3, 0.9, 1.5)),
                           "bumps_in_sample_Nm": bumps(declared, full, (1.0, 2.0, 3.0, 4.0))}
        for noise in ("declared", "fit"):
            for where in ("first", "full"):
                t0 = time.perf_counter()
                res = calibrate(cfg, [paths[where]], CalibrationOptions(noise=noise))
                secs = time.perf_counter() - t0
                p = tmp / f"cal_{noise}_{where}.yaml"
                p.write_text(dump_config(res.config, p), encoding="utf-8")
                det = Detector(build_model(load_config(p)))
                case: dict[str, Any] = {
                    "seconds": secs, "samples": res.used,
                    "identified": [q.key for q in res.quantities if q.identified],
                    "quantities": len(res.quantities),
                    "changed": {q.key: [q.declared, q.calibrated] for q in res.quantities
                                if q.changed}}
                if where == "first":
                    case["runs"] = _runs(det, chunks)
                    case["bumps_held_out_Nm"] = bumps(det, held, (0.3, 0.9, 1.5))
                else:
                    case["runs"] = _runs(det, {"no_torque.csv (calibration)": full})
                    case["bumps_in_sample_Nm"] = bumps(det, full, (1.0, 2.0, 3.0, 4.0))
                out["cases"][f"noise {noise}, calibrated on {where}"] = case
    return out


def _print(res: dict[str, Any]) -> None:
    dec = res["declared"]
    print("== declared box")
    for name, r in dec["runs"].items():
        print(f"  {name}: {r['events']} events, width "
              + " / ".join(f"{w:.1f}" for w in r["width_mean_Nm"]) + " N·m")
    print("  bumps held out: " + ", ".join(f"{k} {v:.1f}" for k, v in
                                          dec["bumps_held_out_Nm"].items()))
    print("  bumps in sample: " + ", ".join(f"{k} {v:.1f}" for k, v in
                                           dec["bumps_in_sample_Nm"].items()))
    for key, case in res["cases"].items():
        print(f"== {key}: {case['seconds']:.1f} s, {case['samples']} samples, "
              f"{len(case['identified'])} of {case['quantities']} quantities identified")
        for name, r in case["runs"].items():
            base = dec["runs"][name]
            ratio = np.array(r["width_mean_Nm"]) / np.array(base["width_mean_Nm"])
            print(f"  {name}: {r['events']} events, width "
                  + " / ".join(f"{w:.1f}" for w in r["width_mean_Nm"]) + " N·m, ratio "
                  + " / ".join(f"{x:.2f}" for x in ratio))
        for k in ("bumps_held_out_Nm", "bumps_in_sample_Nm"):
            if k in case:
                print(f"  {k}: " + ", ".join(f"{a} {v:.1f}" for a, v in case[k].items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    res = study(a.shared)
    _print(res)
    if a.out is not None:
        a.out.write_text(json.dumps(res, indent=1, default=float), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
