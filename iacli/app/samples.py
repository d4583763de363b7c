"""Sample sets of simulated logs: one robot of the box, several logs, every format, the
ground truth (``iacli simulate``, scripts/make_detect_samples.py).

The simulator (:mod:`iacli.simulation`) makes the logs; this module writes them, rounded so
that every format carries the same numbers, with ``ground_truth.json``: the true robot, the
simulator's self-checks and the envelope check of the written numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from iacli.config import Config
from iacli.dynamics.model import RobotModel, build_model
from iacli.logs.base import LogChunk
from iacli.simulation import (
    Collision,
    NoiseSettings,
    ParamsMode,
    SimResult,
    SimulationError,
    TrueParams,
    draw_true_params,
    simulate,
)

if TYPE_CHECKING:
    from iacli.dynamics.envelope import Method

FloatArray = NDArray[np.float64]

# --------------------------------------------------------------------------- envelope check


@dataclass(frozen=True)
class EnvelopeCheck:
    """A simulated log against the detector's envelope (per-sample form: unfiltered;
    momentum form: the detector's filtered bounds).

    ``margin`` (T, n): ``min(effort - lower, upper - effort)`` in the log's unit (> 0:
    inside). ``free_margin_min``: per joint, over the free-motion samples;
    ``false_alarms``: free samples with some joint outside. ``exits``: per collision, the
    first sample at or after ``t_start`` (up to ``t_end`` + recovery) with some joint
    outside, ``delay`` = that time - ``t_start`` (s; ``None``: never), the joints outside
    then, and the number of samples outside.
    """

    margin: FloatArray
    free_margin_min: dict[str, float]
    false_alarms: int
    exits: list[dict[str, Any]]
    method: str


def envelope_check(cfg: Config | RobotModel, result: SimResult, method: Method = "exact",
                   *, recovery: float | None = None) -> EnvelopeCheck:
    """The envelope of ``result.log`` as the detector computes it (measured q, qd; qdd in
    desired + ``acceleration_error``), false alarms and detection delays."""
    from iacli.dynamics.envelope import torque_envelope

    lg = result.log
    assert lg.desired_acceleration is not None
    env = torque_envelope(cfg, lg.position, lg.velocity,
                          (lg.desired_acceleration, lg.desired_acceleration), method=method,
                          unit=result.unit)
    margin = np.minimum(lg.effort - env.lower, env.upper - lg.effort)
    return check_margin(margin, result, method, recovery=recovery)


def check_margin(margin: FloatArray, result: SimResult, method: Method, *,
                 recovery: float | None = None) -> EnvelopeCheck:
    """:class:`EnvelopeCheck` of the margins (T, n) (signal to the nearer bound, < 0
    outside; NaN: not evaluated) of ``result.log``'s samples."""
    lg = result.log
    free, names = result.free, result.joints
    fm = (np.nanmin(np.where(np.isnan(margin), np.inf, margin)[free], axis=0)
          if np.any(free) else np.full(len(names), np.nan))
    rec = result.truth["recovery_excluded_s"] if recovery is None else recovery
    exits = []
    for c in result.truth["collisions"]:
        span = (lg.t >= c["t_start"] - 1e-12) & (lg.t <= c["t_end"] + rec)
        idx = np.flatnonzero(span & np.any(margin < 0, axis=1))
        first = float(lg.t[idx[0]]) if idx.size else None
        exits.append({"kind": c["kind"], "t_start": c["t_start"], "t_end": c["t_end"],
                      "first_exit": first,
                      "delay": None if first is None else first - c["t_start"],
                      "joints": ([names[j] for j in np.flatnonzero(margin[idx[0]] < 0)]
                                 if idx.size else []),
                      "samples_outside": int(idx.size)})
    return EnvelopeCheck(margin, {j: float(fm[k]) for k, j in enumerate(names)},
                         int(np.sum(np.any(margin[free] < 0, axis=1))), exits, method)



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
    alarms, free-motion margins, detection delay per collision): the per-sample envelope
    (:func:`~iacli.simulation.envelope_check`) for a ``per_sample`` config, else the
    detector itself (:func:`detector_check`). Returns the truth document.
    """
    import json
    import shutil

    from iacli.logs.write import write_csv, write_log

    unknown = [f for f in formats if f not in SUFFIX]
    if unknown:
        raise SimulationError(f"unknown log format(s) {', '.join(unknown)} "
                              f"(use {', '.join(SUFFIX)})")
    rm = model if model is not None else build_model(cfg)
    _check_velocity_error(cfg, NoiseSettings().velocity)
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
        _check_written(rm, res, strict)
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
        per_sample = cfg.detection.form == "per_sample"
        for method in ("exact", "ianea") if per_sample else ("exact",):   # momentum: exact
            chk = (envelope_check(rm, res, method) if per_sample
                   else detector_check(rm, res, method))
            checks[method] = {"false_alarms": chk.false_alarms,
                              "free_margin_min": chk.free_margin_min, "exits": chk.exits}
        docs[stem] = {"files": files, "rounding": f"{digits} significant digits, every value",
                      "envelope_check": checks, **truth}
    doc = {"generator": "iacli.simulation.write_sample_set", "seed": seed, "t0": t0,
           "logs": docs}
    (out / "ground_truth.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n",
                                           encoding="utf-8")
    return doc


def _check_velocity_error(cfg: Config, noise: float) -> None:
    """The momentum form (``detection.form`` not ``per_sample``) needs ``velocity_error``
    to bound the simulated velocity noise: say so before simulating."""
    if cfg.detection.form == "per_sample":
        return
    eps = cfg.terms.velocity_error_bound()
    low = [j for j, e in zip(cfg.joints, eps, strict=True) if e < noise]
    if low:
        raise SimulationError(
            f"velocity_error.{low[0]}: {eps[cfg.joints.index(low[0])]:g} rad/s is below the "
            f"simulated velocity noise ({noise:g} rad/s, plus the rounding of the written "
            f"values) on {len(low)} joint(s): declare velocity_error (e.g. {{all: "
            f"{1.05 * noise:.3g}}}) for the momentum form, or detection.form: per_sample")


def _check_written(rm: RobotModel, res: SimResult, strict: bool) -> None:
    """The momentum form's velocity-error self-check on the *written* (rounded) velocities:
    the rounding adds to the simulated noise (in the truth's checks; raises with
    ``strict``)."""
    if rm.config.detection.form == "per_sample":
        return
    eps = np.array(rm.config.terms.velocity_error_bound())
    err = np.max(np.abs(res.log.velocity - res.qd_true), axis=0)     # configured order
    ok = bool(np.all(err <= eps))
    res.truth["checks"]["ok"]["velocity_noise_inside_velocity_error"] = ok
    res.truth["checks"]["written_velocity_error_max"] = float(err.max())
    if strict and not ok:
        j = int(np.argmax(err - eps))
        raise SimulationError(
            f"velocity_error.{rm.config.joints[j]}: {eps[j]:.3g} rad/s is below the written "
            f"log's velocity error {err[j]:.4g} rad/s (simulated noise plus the rounding to "
            "the written digits): declare a larger velocity_error")


class _Blocks:
    """A detector sink keeping the margins of every processed sample."""

    def __init__(self, t: int, n: int) -> None:
        self.margin = np.full((t, n), np.nan)

    def push(self, b: Any) -> None:
        m = np.minimum(b.signal - b.lower, b.upper - b.signal)
        if b.checked is not None:     # a segment's first sample: not compared
            m[~b.checked] = np.nan
        self.margin[b.index] = m


def detector_check(rm: RobotModel, result: SimResult, method: Method = "exact"
                   ) -> EnvelopeCheck:
    """The simulated log through :class:`~iacli.detection.detector.Detector` in the
    config's form, as ``iacli detect`` runs it: margins of the filtered signal to the
    filtered bounds (signal unit; NaN where a sample was skipped), false alarms on the
    free samples, the first exit per collision."""
    from iacli.detection.detector import Detector
    from iacli.logs.base import MemoryLog

    lg = result.log
    sink = _Blocks(len(lg.t), len(result.joints))
    with_index = replace(lg, index=np.arange(len(lg.t), dtype=np.int64))
    Detector(rm, method).run(MemoryLog(with_index), sinks=(sink,))
    return check_margin(sink.margin, result, method)
