"""Regenerate the collision-detection samples in samples/lwa4p/detect/ (deterministic).

    python scripts/make_detect_samples.py [--out DIR] [--formats csv,mcap,ros1,ros2-mcap]

Simulates the Schunk LWA-4P of configs/lwa4p_detect.yaml (iacli.simulation) carrying a
payload inside the box (link 6: 2.8 kg in total as in the paper's sec. IV-B, COM 3 cm
further along the flange axis, inertia 180 %), 10 s at 2 ms, the log clock starting at
t0 = 1 s (ROS stamps must be > 0):

- ``lwa4p_collision``: a hit on joints 3 and 4 2 s into the log (70 ms half-sine, 30 / 25
  N·m) and a push 6-8 s into the log (0.5 s ramps, -25 / 20 N·m);
- ``lwa4p_free``: the same robot, motion and noise without collisions.

Every value is rounded to 6 significant digits first, so all formats carry the same
numbers. CSV is written here in the layout of ``iacli.logs.write.write_csv`` with ``%.6g``
(its ``%.17g`` would double the size); the other formats go through
``iacli.logs.write.write_log``. ``ground_truth.json`` holds, per log, the simulator's truth
(true parameters, controller, noise, collisions with exact start and end, self-checks) and
the envelope check of the shipped numbers (false alarms, margins, detection delays, with
the exact and the IANEA envelope). Default formats: csv for both logs and mcap for the
collision log (together < 6 MB); a 10 s ros1 bag is ~4.5 MB, a rosbag2-MCAP ~6.9 MB.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from iacli import load_config
from iacli.dynamics.model import RobotModel, build_model
from iacli.logs.base import FIELDS, LogChunk
from iacli.simulation import (
    Collision,
    SimResult,
    TrueParams,
    draw_true_params,
    envelope_check,
    simulate,
)

log = logging.getLogger("make_detect_samples")
ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "lwa4p_detect.yaml"
OUT = ROOT / "samples" / "lwa4p" / "detect"
SEED = 2017
T0 = 1.0
HIT = Collision("hit", T0 + 2.0, T0 + 2.07, (0.0, 0.0, 30.0, 25.0, 0.0, 0.0))
PUSH = Collision("push", T0 + 6.0, T0 + 8.0, (0.0, 0.0, -25.0, 20.0, 0.0, 0.0), ramp=0.25)
DIGITS = 6
UNIT_NOTE = ("effort is the motor current in A (commanded current + measurement noise); "
             "joint torque = current x motors.torque_per_amp")
SUFFIX = {"csv": ".csv", "ros1": ".bag", "mcap": ".mcap", "ros2-mcap": "", "ros2-sqlite3": ""}


def payload_params(model: RobotModel) -> TrueParams:
    """A robot of the box with the paper's payload: link 6 of 2.8 kg in total."""
    tp = draw_true_params(model, "random", rng=np.random.default_rng(SEED))
    box = next(b for b in model.bodies if b.name == "arm_6_link")
    return tp.with_body("arm_6_link", mass=2.8, com=box.com_nom + np.array([0.0, 0.0, 0.03]),
                        inertia=1.8 * box.ic_ref)


def rounded(chunk: LogChunk, digits: int = DIGITS) -> LogChunk:
    """The chunk with every value rounded to ``digits`` significant digits."""
    def rnd(a: np.ndarray | None) -> np.ndarray | None:
        if a is None:
            return None
        text = np.char.mod(f"%.{digits}g", np.asarray(a, dtype=np.float64))
        return np.asarray(text.astype(np.float64))

    out = {f: rnd(getattr(chunk, f)) for f in ("t", *FIELDS)}
    return replace(chunk, **out)


def write_csv_compact(path: Path, chunk: LogChunk, joints: tuple[str, ...]) -> None:
    """``write_csv``'s layout (``time``, then ``<joint>/<field>`` per field) with %.6g."""
    import pandas as pd

    cols: dict[str, np.ndarray] = {"time": chunk.t}
    for f in FIELDS:
        arr = getattr(chunk, f)
        if arr is not None:
            for k, j in enumerate(joints):
                cols[f"{j}/{f}"] = arr[:, k]
    with path.open("w", newline="", encoding="utf-8") as fh:
        fh.write(f"# unit_note: {UNIT_NOTE}\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format=f"%.{DIGITS}g",
                                  lineterminator="\n")


def write_formats(out: Path, stem: str, chunk: LogChunk, joints: tuple[str, ...],
                  formats: list[str]) -> list[str]:
    names = []
    for fmt in formats:
        path = out / f"{stem}{SUFFIX[fmt]}" if SUFFIX[fmt] else out / f"{stem}_{fmt}"
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
        if fmt == "csv":
            write_csv_compact(path, chunk, joints)
        else:
            from iacli.logs.write import write_log

            write_log(path, chunk, joints, fmt, unit_note=UNIT_NOTE)
        names.append(path.name)
    return names


def describe(model: RobotModel, res: SimResult, files: list[str]) -> dict[str, Any]:
    """Ground truth of one shipped log, with the envelope check of the rounded numbers."""
    truth = dict(res.truth)
    truth.pop("wall_time_s", None)
    truth["config"] = str(CONFIG.relative_to(ROOT))
    envelope = {}
    for method in ("exact", "ianea"):
        chk = envelope_check(model, res, method)  # type: ignore[arg-type]
        envelope[method] = {"false_alarms": chk.false_alarms,
                            "free_margin_min": chk.free_margin_min, "exits": chk.exits}
    return {"files": files, "rounding": f"{DIGITS} significant digits, every value",
            "envelope_check": envelope, **truth}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--formats", default="csv,mcap",
                    help="comma-separated: csv, ros1, ros2-mcap, ros2-sqlite3, mcap (the "
                         "free-motion log is always csv only unless --all-formats)")
    ap.add_argument("--all-formats", action="store_true",
                    help="write the free-motion log in every format too")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    unknown = [f for f in formats if f not in SUFFIX]
    if unknown:
        ap.error(f"unknown format(s) {', '.join(unknown)}")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_config(CONFIG)
    model = build_model(cfg)
    tp = payload_params(model)
    logs: dict[str, Any] = {}
    for stem, collisions in (("lwa4p_collision", [HIT, PUSH]), ("lwa4p_free", [])):
        res = simulate(cfg, seed=SEED, t0=T0, true_params=tp, collisions=collisions,
                       model=model, strict=True)
        res = replace(res, log=rounded(res.log))
        fmts = formats if collisions or args.all_formats else ["csv"]
        files = write_formats(out, stem, res.log, cfg.joints, fmts)
        logs[stem] = describe(model, res, files)
        exact = logs[stem]["envelope_check"]["exact"]
        if exact["false_alarms"]:
            raise SystemExit(f"{stem}: {exact['false_alarms']} false alarms in free motion")
        for e in exact["exits"]:
            log.info("%s: %s at %.3f s detected after %s s", stem, e["kind"], e["t_start"],
                     "never" if e["delay"] is None else f"{e['delay']:.3f}")
        log.info("%s: free-motion margin min %.4f A, wrote %s", stem,
                 min(exact["free_margin_min"].values()), ", ".join(files))
    doc = {"generator": "scripts/make_detect_samples.py", "seed": SEED, "t0": T0, "logs": logs}
    (out / "ground_truth.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n",
                                           encoding="utf-8")
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    log.info("wrote %s (%.2f MB in total)", out, size / 1e6)
    if size > 6e6:
        log.warning("the samples exceed 6 MB")


if __name__ == "__main__":
    main()
