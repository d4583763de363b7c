"""Figures of `iacli scale` for the closing notes and docs/scaling.md.

    python bench/bench_scale.py

1. LWA-4P, the paper's set-up (configs/lwa4p_payload.yaml): nominal factor, robust factor
   (split, exact), their ratio, next to the paper's 2.15 -> 1.53 (0.71); at the samples
   and with the whole-motion guarantee.
2. Wall time of `iacli scale configs/lwa4p_payload.yaml` including start-up (best of 3),
   next to the same-run start-up of `iacli --help`.
3. UR5 (example-robot-data) with an uncertain 0-5 kg payload: robust TOPP-RA duration
   against robust uniform scaling.
"""

from __future__ import annotations

import importlib.metadata
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from iacli import load_config
from iacli.dynamics.model import build_model
from iacli.scaling.topp import topp_scale
from iacli.scaling.uniform import slab_rows, uniform_scale
from iacli.trajectory import waypoint_slabs, waypoint_trajectory

ROOT = Path(__file__).resolve().parents[1]


def lwa4p() -> None:
    cfg = load_config(ROOT / "configs" / "lwa4p_payload.yaml")
    sp = cfg.trajectory
    assert sp is not None
    traj = waypoint_trajectory(sp.waypoints, sp.durations, cfg.joints, samples=sp.samples)
    model = build_model(cfg)
    rows = slab_rows(model, traj, waypoint_slabs(sp.waypoints, sp.durations, traj.time))
    print("1. LWA-4P, paper sec. IV-A (paper: nominal 2.15, robust 1.53, ratio 0.71)")
    for label, r in (("at the samples", None), ("whole motion", rows)):
        split = uniform_scale(model, traj, "split", rows=r)
        exact = uniform_scale(model, traj, "exact", rows=r)
        print(f"   {label:<15} nominal {exact.c_nominal:.4f}  split {split.c:.4f}  "
              f"exact {exact.c:.4f}  exact/nominal {exact.c / exact.c_nominal:.3f}  "
              f"durations {traj.duration / exact.c_nominal:.3f} -> "
              f"{exact.scaled_duration:.3f} s  critical {exact.margins.joint}")
    t = topp_scale(model, traj, exact.c)
    print(f"   robust TOPP-RA: {t.trajectory.duration:.3f} s "
          f"({t.trajectory.duration / exact.scaled_duration:.3f} x robust uniform), "
          f"max torque/limit {t.max_ratio:.6f} at {t.recheck_samples} samples")


def wall_time() -> None:
    exe = shutil.which("iacli") or str(Path(sys.executable).with_name("iacli"))

    def best(args: list[str]) -> float:
        b = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run([exe, *args], check=True, capture_output=True, cwd=ROOT)
            b = min(b, time.perf_counter() - t0)
        return b

    help_t = best(["--help"])
    for meth in ("exact", "topp"):
        t = best(["scale", "configs/lwa4p_payload.yaml", "--method", meth])
        print(f"2. wall time `iacli scale configs/lwa4p_payload.yaml --method {meth}`: "
              f"{t:.2f} s (start-up of `iacli --help` in the same run: {help_t:.2f} s)")


def ur5() -> None:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        print("3. UR5: skipped (pip install example-robot-data)")
        return
    urdf = Path(str(dist.locate_file(
        "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")))
    data = {
        "robot": {"urdf": str(urdf)},
        "limits": {"torque": {"all": [-150, 150], "wrist_1_joint": [-28, 28],
                              "wrist_2_joint": [-28, 28], "wrist_3_joint": [-28, 28]}},
        "uncertainty": {"payload": {"link": "tool0", "mass": [0.0, 5.0],
                                    "com": {"z": [0.0, 0.1]}}},
        "trajectory": {"type": "quintic", "q0": [0.0, -1.2, 1.2, -1.6, -1.57, 0.0],
                       "qf": [1.8, -2.2, 2.0, -0.8, -1.0, 1.5], "duration": 3.0,
                       "samples": 601},
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ur5.yaml"
        path.write_text(yaml.safe_dump(data), encoding="utf-8")
        cfg = load_config(path)
        sp = cfg.trajectory
        assert sp is not None
        traj = waypoint_trajectory(sp.waypoints, sp.durations, cfg.joints, samples=sp.samples)
        model = build_model(cfg)
        rows = slab_rows(model, traj, waypoint_slabs(sp.waypoints, sp.durations, traj.time))
        uni = uniform_scale(model, traj, "exact", rows=rows)
        t0 = time.perf_counter()
        t = topp_scale(model, traj, uni.c)
        dt = time.perf_counter() - t0
    print(f"3. UR5, payload 0-5 kg (COM 0-10 cm on tool0), URDF effort limits: robust "
          f"uniform {uni.scaled_duration:.3f} s (c = {uni.c:.4f}, nominal c "
          f"{uni.c_nominal:.4f}); robust TOPP-RA {t.trajectory.duration:.3f} s = "
          f"{t.trajectory.duration / uni.scaled_duration:.3f} x uniform (target <= 0.85), "
          f"max torque/limit {t.max_ratio:.6f} at {t.recheck_samples} samples, {dt:.2f} s")
    _ = np


def main() -> None:
    lwa4p()
    wall_time()
    ur5()


if __name__ == "__main__":
    main()
