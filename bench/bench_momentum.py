"""The momentum form against the paper's per-sample form on a simulated torque-sensor arm.

    python bench/bench_momentum.py [--duration 20] [--seeds 2] [--out figures.json]

A Panda-like set-up (what ../shared/reference/real-robots.md measured on a real Franka
Panda): the Panda arm of example-robot-data as shipped (the finger joints locked; the second
mimics the first), joint torque sensors at 1 kHz with 0.1 N·m noise, measured
velocity with noise up to 0.02 rad/s (a real Panda's p99), a box of +-10 % masses, +-1 cm
COMs and +-20 % inertias on links 1-7, friction in intervals. iacli's simulator draws the
true robot in the box (random and vertex parameters) and logs a free motion.

Printed, per form, on joints 1-4: the mean width of the guaranteed band (N·m) and its
share per term (momentum form), false alarms on the free-motion logs, and the smallest
contact bump caught (a raised-cosine ramp up 0.2 s / hold 0.2 s / down 0.2 s added to the
measured torque at 3 times of each log, both signs; bisection to 0.1 N·m) with its delay.
Forms: ``momentum`` (velocity_error 0.02 rad/s); ``per_sample`` with the measured
(differentiated) acceleration, whose honest ``acceleration_error`` is 2 x 0.02 / 0.001 s
plus the change of the true acceleration over a step (the paper's form on a real robot);
``per_sample`` with the desired acceleration and an ``acceleration_error`` that covers the
simulator's tracking error (measured from the simulation: an oracle no real log has).
Same-run baseline: pinocchio.rnea per sample.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "scripts"))
import ur10_study  # noqa: E402
from bench_detect import rnea_baseline  # noqa: E402

PANDA_REL = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
ARM = tuple(f"panda_joint{i}" for i in range(1, 8))
BIG = ARM[:4]
VEL_NOISE = 0.02       # rad/s
TAU_NOISE = 0.1        # N·m
DT = 0.001


def panda_arm_urdf(tmp: Path) -> Path | None:
    """The Panda URDF of example-robot-data as shipped (its finger joints are locked: the
    second one mimics the first), or None. ``tmp`` is unused (kept for callers)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    src = Path(str(dist.locate_file(PANDA_REL)))
    return src if src.is_file() else None


def config(tmp: Path, urdf: Path, form: str, accel: str = "auto",
           accel_err: np.ndarray | None = None) -> Path:
    links = {f"panda_link{i}": {"mass": {"scale": [0.9, 1.1]},
                                "com": {a: [-0.01, 0.01] for a in "xyz"},
                                "inertia": {"scale": [0.8, 1.2]}} for i in range(1, 8)}
    data: dict[str, Any] = {
        "robot": {"urdf": str(urdf), "joints": list(ARM)},
        "limits": {"torque": {"all": [-87, 87], "panda_joint5": [-12, 12],
                              "panda_joint6": [-12, 12], "panda_joint7": [-12, 12]}},
        "friction": {"viscous": {"all": [0.0, 1.0]}, "coulomb": {"all": [0.0, 1.0]},
                     "coulomb_extra": {"all": [-0.3, 0.3]},
                     "zero_velocity_band": {"all": [-0.03, 0.03]}},
        # covers the torque sensor's noise (0.1) and the simulated disturbance (0.3 x 0.3)
        "disturbance": {"all": [-0.3, 0.3]},
        "uncertainty": {"links": links},
        "detection": {"form": form, "signal": "torque", "effort_timing": "held",
                      "acceleration": accel,
                      "filter": {"type": "lowpass", "order": 1, "cutoff_hz": 5.0}},
    }
    if form == "momentum":
        data["velocity_error"] = {"all": VEL_NOISE}
    else:
        assert accel_err is not None
        data["acceleration_error"] = {j: [-float(e), float(e)]
                                      for j, e in zip(ARM, accel_err, strict=True)}
    p = tmp / f"panda_{form}_{accel}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def smallest(det: Any, chunk: Any, j: int, t0: float, sign: float
             ) -> tuple[float, float | None]:
    """Smallest |A| (N·m, torque signal) caught at ``t0``, to 0.1 N·m, and its delay."""
    return ur10_study.smallest(det, chunk, j, t0, sign, hi=80.0, tol=0.1, joints=ARM,
                               gain=(1.0,) * len(ARM))


def window(chunk: Any, t_a: float, t_b: float) -> Any:
    """The samples of ``chunk`` in [t_a, t_b) (a log of its own: the filter starts there)."""
    k = (chunk.t >= t_a) & (chunk.t < t_b)
    return dataclasses.replace(
        chunk, t=chunk.t[k], position=chunk.position[k], velocity=chunk.velocity[k],
        effort=chunk.effort[k],
        **{f: None if getattr(chunk, f) is None else getattr(chunk, f)[k]
           for f in ("desired_position", "desired_velocity", "desired_acceleration",
                     "index")})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()

    from iacli import load_config
    from iacli.detection.detector import Detector
    from iacli.dynamics.model import build_model
    from iacli.logs.base import MemoryLog
    from iacli.simulation import NoiseSettings, simulate

    tmp = Path(tempfile.mkdtemp(prefix="iacli-panda-"))
    urdf = panda_arm_urdf(tmp)
    if urdf is None:
        raise SystemExit("example-robot-data (the Panda URDF) is not installed")
    cfg_m = load_config(config(tmp, urdf, "momentum"))
    model_m = build_model(cfg_m)
    print(f"baseline: pinocchio.rnea (nominal), Python loop: {rnea_baseline(model_m):.2f} "
          f"us/sample")
    noise = NoiseSettings(velocity=VEL_NOISE, effort=TAU_NOISE, disturbance_fraction=0.3)
    sims = [simulate(cfg_m, duration=args.duration, dt=DT, t0=1.0, seed=s, noise=noise,
                     true_params=mode, model=model_m)
            for s in range(args.seeds) for mode in ("random", "vertex")]
    # the honest acceleration errors of the per-sample form, per joint (rad/s^2)
    meas = np.max([2 * VEL_NOISE / DT + np.max(np.abs(np.diff(s.qdd_true, axis=0)), axis=0)
                   for s in sims], axis=0)
    track = 1.01 * np.max([np.max(np.abs(s.qdd_true - s.log.desired_acceleration), axis=0)
                           for s in sims if s.log.desired_acceleration is not None], axis=0)
    forms = {"momentum": model_m,
             "per_sample measured": build_model(load_config(
                 config(tmp, urdf, "per_sample", "measured", meas))),
             "per_sample desired (oracle error)": build_model(load_config(
                 config(tmp, urdf, "per_sample", "desired", track)))}
    print(f"{len(sims)} simulated logs of {args.duration:g} s at {1 / DT:g} Hz; "
          f"acceleration_error on joints 1-4 [rad/s^2]: measured "
          + "/".join(f"{x:.1f}" for x in meas[:4]) + ", desired "
          + "/".join(f"{x:.1f}" for x in track[:4]))
    figures: dict[str, Any] = {}
    for name, model in forms.items():
        det = Detector(model)
        alarms = 0
        width = np.zeros(len(ARM))
        shares: dict[str, np.ndarray] = {}
        t0 = time.perf_counter()
        samples = 0
        for s in sims:
            res = det.run(MemoryLog(s.log))
            alarms += len(res.events)
            samples += res.samples
            width += np.array(res.width_mean) / len(sims)
            for k, v in res.width_share.items():
                shares[k] = shares.get(k, np.zeros(len(ARM))) + np.array(v) / len(sims)
        rate = samples / (time.perf_counter() - t0)
        bumps: dict[str, list[float]] = {}
        delays: list[float] = []
        for j in range(len(BIG)):
            worst = {+1.0: 0.0, -1.0: 0.0}
            for s in sims[:2]:
                for tb in (5.0, 10.0, 15.0):
                    tb = 1.0 + tb * args.duration / 20.0
                    chunk = window(s.log, tb - 3.0, tb + 1.5)
                    for sign in worst:
                        a, d = smallest(det, chunk, j, tb, sign)
                        worst[sign] = max(worst[sign], a)
                        if d is not None:
                            delays.append(d)
            bumps[ARM[j]] = [worst[1.0], worst[-1.0]]
        figures[name] = {"width_mean": dict(zip(ARM, width.tolist(), strict=True)),
                         "false_alarms": alarms, "samples_per_s": rate,
                         "smallest_bump_caught": bumps,
                         "delay_s_median": float(np.median(delays)) if delays else None,
                         "width_share": {k: dict(zip(ARM, v.tolist(), strict=True))
                                         for k, v in shares.items()}}
        print(f"\n{name}: false alarms {alarms} on {samples} samples; {rate:.0f} samples/s")
        print("  joint          width [N·m]   smallest bump caught (+ / -) [N·m]")
        for j, jn in enumerate(BIG):
            print(f"  {jn:<14} {width[j]:9.2f}     {bumps[jn][0]:6.1f} / {bumps[jn][1]:6.1f}")
        if delays:
            print(f"  delay of the smallest bumps: median {1e3 * np.median(delays):.0f} ms")
        if shares:
            print("  half-width share per term, mean [N·m]: "
                  + "; ".join(f"{k} " + "/".join(f"{x:.2f}" for x in v[:4])
                              for k, v in shares.items()))
    if args.out:
        args.out.write_text(json.dumps(figures, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
