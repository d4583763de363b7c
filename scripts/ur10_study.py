"""The detector on the real UR10 free-motion logs: false alarms and the smallest contact bump
it catches, in the momentum form and in the paper's per-sample form, with the same box.

Data: ../shared/data/real-logs/ur10-ext-observer (mikhel1984/ext_observer, MIT): a UR10
moving freely at ~100 Hz, columns time, q (6), qd (6), motor current (6), more. Model: the
UR10 URDF of example-robot-data (no friction, approximate inertials) with a *guess* box
(:data:`GUESS`: what a user writes before calibrating: URDF masses +-10 %, COMs +-2 cm,
inertias +-20 % on the heavy links, friction intervals wide enough for any UR joint).

Bumps: a raised-cosine ramp up (0.2 s), hold (0.2 s) and ramp down (0.2 s) of amplitude A
(N·m, both signs), added to the measured current of one joint (A / torque_per_amp) at
several times of the log; the smallest A caught at every position is found by bisection.

    python scripts/ur10_study.py [--shared ../shared] [--out figures.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
K = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)     # N·m/A (ur/test.cpp of the data set)
URDF_REL = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur10_robot.urdf"
LOGS = ("no_torque.csv", "3times.csv")

GUESS: dict[str, Any] = {
    "motors": {"torque_per_amp": dict(zip(JOINTS, K, strict=True))},
    "friction": {
        "viscous": {"all": [0.0, 5.0], "shoulder_pan_joint": [0.0, 35.0],
                    "shoulder_lift_joint": [0.0, 35.0], "elbow_joint": [0.0, 25.0]},
        "coulomb": {"all": [0.0, 5.0], "shoulder_pan_joint": [0.0, 25.0],
                    "shoulder_lift_joint": [0.0, 25.0], "elbow_joint": [0.0, 15.0]},
        "coulomb_extra": {"all": [-2.0, 2.0], "shoulder_pan_joint": [-12.0, 12.0],
                          "shoulder_lift_joint": [-15.0, 15.0], "elbow_joint": [-6.0, 6.0]},
        "zero_velocity_band": {"all": [-0.01, 0.01]},
    },
    "disturbance": {"all": [-2.0, 2.0], "shoulder_pan_joint": [-5.0, 5.0],
                    "shoulder_lift_joint": [-5.0, 5.0], "elbow_joint": [-4.0, 4.0]},
    "velocity_error": {"all": 0.01},
    # the per-sample form differentiates the 100 Hz velocity: noise ~1 rad/s^2 plus the lag
    "acceleration_error": {"all": [-4.0, 4.0]},
    "uncertainty": {"links": {
        link: {"mass": {"scale": [0.9, 1.1]},
               "com": {"x": [-0.02, 0.02], "y": [-0.02, 0.02], "z": [-0.02, 0.02]},
               "inertia": {"scale": [0.8, 1.2]}}
        for link in ("upper_arm_link", "forearm_link")}},
    "detection": {"signal": "current", "filter": {"type": "lowpass", "order": 1,
                                                  "cutoff_hz": 5}},
}


def ur10_urdf() -> Path | None:
    """The UR10 URDF of the installed example-robot-data, or None."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    p = Path(str(dist.locate_file(URDF_REL)))
    return p if p.is_file() else None


def write_config(tmp: Path, urdf: Path, extra: dict[str, Any] | None = None) -> Path:
    data = {"robot": {"urdf": str(urdf)}, **GUESS, **(extra or {})}
    p = tmp / "ur10_guess.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def read_log(path: Path) -> Any:
    """The data set's CSV as a LogChunk (effort: motor current, A)."""
    from iacli.logs.base import LogChunk

    a = np.loadtxt(path, delimiter=",")
    return LogChunk(a[:, 0].copy(), a[:, 1:7].copy(), a[:, 7:13].copy(), a[:, 13:19].copy())


def bump(t: np.ndarray, t0: float, ramp: float = 0.2, hold: float = 0.2) -> np.ndarray:
    """Unit raised-cosine bump starting at ``t0`` (s)."""
    x = np.zeros_like(t)
    up = (t >= t0) & (t < t0 + ramp)
    x[up] = 0.5 - 0.5 * np.cos(np.pi * (t[up] - t0) / ramp)
    x[(t >= t0 + ramp) & (t < t0 + ramp + hold)] = 1.0
    dn = (t >= t0 + ramp + hold) & (t < t0 + 2 * ramp + hold)
    x[dn] = 0.5 + 0.5 * np.cos(np.pi * (t[dn] - t0 - ramp - hold) / ramp)
    return x


def run(det: Any, chunk: Any) -> Any:
    from iacli.logs.base import MemoryLog

    return det.run(MemoryLog(chunk))


def caught(det: Any, chunk: Any, j: int, t0: float, amp: float,
           joints: tuple[str, ...] = JOINTS, gain: tuple[float, ...] = K) -> float | None:
    """Delay (s) of the first event on joint ``j`` within the bump (+0.3 s), or None; the
    bump of ``amp`` N·m enters the logged effort as ``amp / gain[j]`` (N·m/A; 1: torque)."""
    eff = chunk.effort.copy()
    eff[:, j] += amp / gain[j] * bump(chunk.t, t0)
    res = run(det, dataclasses.replace(chunk, effort=eff))
    for ev in res.events:
        if joints[j] in ev.joints and t0 <= ev.t_end and ev.t_start <= t0 + 0.9:
            return max(0.0, float(ev.t_start) - t0)
    return None


def smallest(det: Any, chunk: Any, j: int, t0: float, sign: float,
             hi: float = 200.0, tol: float = 0.5, **kw: Any) -> tuple[float, float | None]:
    """Smallest |A| (N·m) caught at ``t0`` (bisection to ``tol``) and its delay; ``kw``:
    :func:`caught`'s ``joints`` and ``gain``."""
    if caught(det, chunk, j, t0, sign * hi, **kw) is None:
        return math.inf, None
    lo = 0.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if caught(det, chunk, j, t0, sign * mid, **kw) is None:
            lo = mid
        else:
            hi = mid
    return hi, caught(det, chunk, j, t0, sign * hi, **kw)


def study(shared: Path, joints: tuple[int, ...] = (0, 1, 2, 3),
          positions: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)) -> dict[str, Any]:
    import tempfile

    from iacli import load_config
    from iacli.detection.detector import Detector
    from iacli.dynamics.model import build_model

    urdf = ur10_urdf()
    if urdf is None:
        raise SystemExit("example-robot-data (the UR10 URDF) is not installed")
    logs = {name: read_log(shared / "data" / "real-logs" / "ur10-ext-observer" / name)
            for name in LOGS}
    out: dict[str, Any] = {"box": GUESS, "forms": {}}
    with tempfile.TemporaryDirectory() as tmp:
        model = build_model(load_config(write_config(Path(tmp), urdf)))
    for form in ("momentum", "per_sample"):
        det = Detector(model, form=form)
        fo: dict[str, Any] = {"logs": {}, "bumps": {}}
        for name, chunk in logs.items():
            t0 = time.perf_counter()
            res = run(det, chunk)
            fo["logs"][name] = {
                "samples": res.samples, "events": len(res.events),
                "width_mean_Nm": [w * k for w, k in zip(res.width_mean, K, strict=True)],
                "share_Nm": res.width_share, "seconds": time.perf_counter() - t0}
        base = logs["no_torque.csv"]
        for j in joints:
            for sign in (1.0, -1.0):
                found = [smallest(det, base, j, base.t[0] + p, sign) for p in positions]
                amps = [a for a, _ in found]
                delays = [d for _, d in found if d is not None]
                fo["bumps"][f"{JOINTS[j]} {'+' if sign > 0 else '-'}"] = {
                    "smallest_caught_everywhere_Nm": max(amps),
                    "per_position_Nm": amps,
                    "delay_s_max": max(delays) if delays else None}
        out["forms"][form] = fo
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    res = study(a.shared)
    for form, fo in res["forms"].items():
        print(f"== {form}")
        for name, lg in fo["logs"].items():
            print(f"  {name}: {lg['samples']} samples, {lg['events']} events, mean width "
                  + " / ".join(f"{w:.1f}" for w in lg["width_mean_Nm"]) + " N·m")
            for k, v in (lg["share_Nm"] or {}).items():
                print(f"      {k:15s} " + " / ".join(f"{x:.2f}" for x in v))
        for key, b in fo["bumps"].items():
            d = b["delay_s_max"]
            print(f"  bump {key:22s} caught from {b['smallest_caught_everywhere_Nm']:.1f} N·m "
                  f"(per position {', '.join(f'{x:.1f}' for x in b['per_position_Nm'])}), "
                  f"delay <= {d if d is None else round(d, 3)} s")
    if a.out is not None:
        a.out.write_text(json.dumps(res, indent=1, default=float), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
