"""Sample sets of simulated logs: one robot of the box, several logs, every format, the
ground truth (``iacli simulate``, scripts/make_detect_samples.py).

The simulator (:mod:`iacli.simulation`) makes the logs; this module writes them, rounded so
that every format carries the same numbers, with ``ground_truth.json``: the true robot, the
simulator's self-checks and the envelope check of the written numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli.config import Config
from iacli.dynamics.model import RobotModel, build_model
from iacli.logs.base import LogChunk
from iacli.simulation import (
    Collision,
    ParamsMode,
    SimulationError,
    TrueParams,
    draw_true_params,
    envelope_check,
    simulate,
)

FloatArray = NDArray[np.float64]

#: File name suffix per log format (rosbag2 formats are directories ``<stem>_<fmt>``).
SUFFIX = {"csv": ".csv", "ros1": ".bag", "mcap": ".mcap", "ros2-mcap": "", "ros2-sqlite3": ""}


def rounded(chunk: LogChunk, digits: int) -> LogChunk:
    """The chunk with every value rounded to ``digits`` significant digits (so that every
    format written from it carries the same numbers)."""
    from iacli.logs.base import FIELDS

    def rnd(a: FloatArray | None) -> FloatArray | None:
        if a is None:
            return None
        return np.asarray(np.char.mod(f"%.{digits}g", np.asarray(a, np.float64))
                          .astype(np.float64))

    values: dict[str, Any] = {f: rnd(getattr(chunk, f)) for f in ("t", *FIELDS)}
    return replace(chunk, **values)


def write_sample_set(
    cfg: Config, out: Path, logs: Sequence[tuple[str, Sequence[Collision]]], *,
    formats: Sequence[str] = ("csv",), seed: int = 0, t0: float = 1.0,
    duration: float = 10.0, true_params: ParamsMode | TrueParams = "random",
    digits: int = 6, strict: bool = True, model: RobotModel | None = None,
) -> dict[str, Any]:
    """Simulate one robot (same parameters, motion and noise) per ``(stem, collisions)`` of
    ``logs``, write each in ``formats`` into ``out`` (names ``stem`` + :data:`SUFFIX`) and
    ``ground_truth.json``. Values are rounded to ``digits`` significant digits first; the
    truth includes the envelope check of the written numbers (exact and IANEA: false
    alarms, free-motion margins, detection delay per collision). Returns the truth document.
    """
    import json
    import shutil

    from iacli.logs.write import write_csv, write_log

    unknown = [f for f in formats if f not in SUFFIX]
    if unknown:
        raise SimulationError(f"unknown log format(s) {', '.join(unknown)} "
                              f"(use {', '.join(SUFFIX)})")
    rm = model if model is not None else build_model(cfg)
    if isinstance(true_params, str):
        true_params = draw_true_params(rm, true_params, rng=np.random.default_rng(seed))
    out.mkdir(parents=True, exist_ok=True)
    unit = cfg.detection.signal
    note = ("effort is the motor current in A; joint torque = current x motors.torque_per_amp"
            if unit == "current" else "effort is the joint torque in N·m")
    docs: dict[str, Any] = {}
    for stem, collisions in logs:
        res = simulate(cfg, seed=seed, t0=t0, duration=duration, true_params=true_params,
                       collisions=collisions, model=rm, strict=strict)
        res = replace(res, log=rounded(res.log, digits))
        files = []
        for fmt in formats:
            path = out / (f"{stem}{SUFFIX[fmt]}" if SUFFIX[fmt] else f"{stem}_{fmt}")
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
            if fmt == "csv":
                write_csv(path, res.log, cfg.joints, unit_note=note, digits=digits)
            else:
                write_log(path, res.log, cfg.joints, fmt, unit_note=note)
            files.append(path.name)
        truth = dict(res.truth)
        truth.pop("wall_time_s", None)
        checks = {}
        for method in ("exact", "ianea"):
            chk = envelope_check(rm, res, method)
            checks[method] = {"false_alarms": chk.false_alarms,
                              "free_margin_min": chk.free_margin_min, "exits": chk.exits}
        docs[stem] = {"files": files, "rounding": f"{digits} significant digits, every value",
                      "envelope_check": checks, **truth}
    doc = {"generator": "iacli.simulation.write_sample_set", "seed": seed, "t0": t0,
           "logs": docs}
    (out / "ground_truth.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n",
                                           encoding="utf-8")
    return doc
