"""Regenerate the collision-detection samples in samples/lwa4p/detect/ (deterministic).

    python scripts/make_detect_samples.py [--out DIR] [--formats csv,mcap,ros1,ros2-mcap]

Simulates the Schunk LWA-4P of configs/lwa4p_detect_paper.yaml (iacli.simulation) carrying a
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
import logging
from pathlib import Path

import numpy as np

from iacli import load_config
from iacli.app.samples import SUFFIX, write_sample_set
from iacli.dynamics.model import RobotModel, build_model
from iacli.simulation import Collision, TrueParams, draw_true_params

log = logging.getLogger("make_detect_samples")
ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "lwa4p_detect_paper.yaml"
OUT = ROOT / "samples" / "lwa4p" / "detect"
SEED = 2017
T0 = 1.0
HIT = Collision("hit", T0 + 2.0, T0 + 2.07, (0.0, 0.0, 30.0, 25.0, 0.0, 0.0))
PUSH = Collision("push", T0 + 6.0, T0 + 8.0, (0.0, 0.0, -25.0, 20.0, 0.0, 0.0), ramp=0.25)


def payload_params(model: RobotModel) -> TrueParams:
    """A robot of the box with the paper's payload: link 6 of 2.8 kg in total."""
    tp = draw_true_params(model, "random", rng=np.random.default_rng(SEED))
    box = next(b for b in model.bodies if b.name == "arm_6_link")
    return tp.with_body("arm_6_link", mass=2.8, com=box.com_nom + np.array([0.0, 0.0, 0.03]),
                        inertia=1.8 * box.ic_ref)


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
    cfg = load_config(CONFIG)
    model = build_model(cfg)
    tp = payload_params(model)
    write_sample_set(cfg, args.out, [("lwa4p_collision", [HIT, PUSH])], formats=formats,
                     seed=SEED, t0=T0, true_params=tp, model=model)
    collision_doc = (args.out / "ground_truth.json").read_text(encoding="utf-8")
    doc = write_sample_set(cfg, args.out, [("lwa4p_free", [])],
                           formats=formats if args.all_formats else ["csv"], seed=SEED, t0=T0,
                           true_params=tp, model=model)
    import json

    merged = json.loads(collision_doc)
    merged["logs"].update(doc["logs"])
    merged["generator"] = "scripts/make_detect_samples.py"
    for stem, entry in merged["logs"].items():
        for key in ("config", "urdf"):
            if isinstance(entry.get(key), str) and entry[key].startswith(str(ROOT)):
                entry[key] = str(Path(entry[key]).relative_to(ROOT))
        exact = entry["envelope_check"]["exact"]
        if exact["false_alarms"]:
            raise SystemExit(f"{stem}: {exact['false_alarms']} false alarms in free motion")
        for e in exact["exits"]:
            log.info("%s: %s at %.3f s detected after %s s", stem, e["kind"], e["t_start"],
                     "never" if e["delay"] is None else f"{e['delay']:.3f}")
    (args.out / "ground_truth.json").write_text(json.dumps(merged, indent=1, allow_nan=False)
                                                + "\n", encoding="utf-8")
    size = sum(p.stat().st_size for p in args.out.rglob("*") if p.is_file())
    log.info("wrote %s (%.2f MB in total)", args.out, size / 1e6)
    if size > 6e6:
        log.warning("the samples exceed 6 MB")


if __name__ == "__main__":
    main()
